"""Evaluation strata: scene geometry against PyBullet, blocked/clear starts, collision kinds."""
import json

import numpy as np
import pybullet as pb

from uav_sim.scene import body_distance, body_kind, build_scene, load_scene, segment_clearance


def test_body_distance_equals_pybullets_closest_points():
    """The pure-numpy distance to every static body of SC2 and SC3 (boxes, upright and lying
    cylinders) equals PyBullet's closest-point distance from a tiny probe sphere."""
    scene = load_scene('SC3')
    cid = pb.connect(pb.DIRECT)
    try:
        names, _ = build_scene(scene, pb, cid)
        ids = {name: uid for uid, name in names.items()}
        r = 1e-3
        probe = pb.createMultiBody(0.0, pb.createCollisionShape(pb.GEOM_SPHERE, radius=r,
                                                                physicsClientId=cid),
                                   basePosition=(50.0, 50.0, 50.0), physicsClientId=cid)
        rng = np.random.default_rng(3)
        checked = 0
        for body in scene.bodies:
            if body.shape == 'plane':
                continue
            pts = np.asarray(body.position) + rng.uniform(-1.5, 1.5, size=(40, 3))
            ours = body_distance(body, pts)
            for p, d in zip(pts, ours):
                if d < 0.02:      # PyBullet's penetration depth inside convex shapes differs
                    continue
                pb.resetBasePositionAndOrientation(probe, p.tolist(), (0, 0, 0, 1),
                                                   physicsClientId=cid)
                hits = pb.getClosestPoints(probe, ids[body.name], 5.0, physicsClientId=cid)
                assert hits, (body.name, p)
                assert abs(min(h[8] for h in hits) + r - d) < 2e-3, (body.name, p, d, hits[0][8])
                checked += 1
        assert checked > 300
    finally:
        pb.disconnect(cid)
    assert body_kind(scene, 'pipe_3') == 'obstacle' and body_kind(scene, 'person_1') == 'person'
    assert body_kind(scene, 'floor') == 'floor' and body_kind(scene, 'corner2') == 'arena'
    assert body_kind(scene, 'B4') == 'arena' and body_kind(scene, '') == ''


def test_blocked_start_collides_with_the_named_obstacle_and_is_stratified(tmp_path):
    """Real PyBullet flights of the obstacle-blind PID in SC2: a start whose straight line
    runs through pipe_3 is blocked and ends in a collision reported as pipe_3 (an obstacle); a
    clear one is not; the strata and the report say so."""
    from uav_agent.evaluation import metrics, protocol, report
    from uav_agent.evaluation.strata import CLEARANCE_M, stratify
    from uav_sim.airframe import load_airframe
    from uav_sim.world import World, WorldConfig
    scene = load_scene('SC2')
    pipe = np.array([0.7, 2.9, 1.2])
    through = (pipe - [2.0, 0.0, 0.0], pipe + [2.0, 0.0, 0.0])
    beside = (np.array([-2.0, -1.8, 1.5]), np.array([-2.0, 0.2, 1.5]))
    assert segment_clearance(scene, *through) < 0 < CLEARANCE_M
    assert segment_clearance(scene, *beside) > CLEARANCE_M
    specs = [protocol.EpisodeSpec(label=name, seed=0, start=(a, np.zeros(3)), target=b)
             for name, (a, b) in (('through', through), ('beside', beside))]
    world = World(WorldConfig(scenario='SC2', rangers=True))
    policy = protocol.PidPolicy(load_airframe('thesis'), world.dt)
    trajs = protocol.run_in_process(policy, specs, world)
    world.close()
    assert trajs[0].end_reason == 'collision' and trajs[0].collision_with == 'pipe_3'
    assert trajs[1].end_reason == 'time_limit' and trajs[1].collision_with == ''
    per, summary = metrics.evaluate_episodes(trajs)
    strata = stratify(trajs, per, scene)
    rows = {r['stratum']: r for r in strata['rows']}
    assert rows['straight line blocked'] == {'stratum': 'straight line blocked', 'episodes': 1,
                                             'success': 0, 'collision': 1, 'spl': 0.0}
    assert rows['straight line clear']['episodes'] == 1
    assert rows['straight line clear']['success'] == 1
    assert rows['start 0-3 m']['episodes'] == rows['start 3-6 m']['episodes'] == 1
    assert rows['all']['collision'] == 1 and rows['start >= 9 m']['episodes'] == 0
    assert strata['collisions'] == {'obstacle': 1, 'person': 0, 'floor': 0, 'arena': 0}
    path = report.write_report(tmp_path, summary, per, trajs, {'policy': 'pid'},
                               strata=strata)
    text = open(path).read()
    assert '| straight line blocked | 1 | 0 (0 %) | 1 (100 %) | 0.000 |' in text
    assert 'obstacle: 1, person: 0' in text
    data = json.loads((tmp_path / 'metrics.json').read_text())
    assert data['strata']['collisions']['obstacle'] == 1
    assert 'pipe_3' in (tmp_path / 'episodes.csv').read_text()


def test_evaluate_cli_writes_the_strata_section(tmp_path):
    """``evaluate`` (the console script's main) adds the strata to report and metrics."""
    from uav_agent.evaluation.cli import main
    assert main(['--policy', 'pid', '--scenario', 'SC1', '--episodes', '3',
                 '--out', str(tmp_path)]) == 0
    assert '## Strata' in (tmp_path / 'report.md').read_text()
    data = json.loads((tmp_path / 'metrics.json').read_text())
    assert data['strata']['rows'][0] == {**data['strata']['rows'][0], 'stratum': 'all',
                                         'episodes': 3}
