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
            inside = body_distance(body, np.asarray(body.position)[None])[0]
            assert -max(body.size) <= inside < 0, (body.name, inside)    # the centre: inside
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
    clear one is not; a start 0.6 m before the pipe hits it within the first second (an early
    end), the one 2 m before it after 1.45 s (not); the strata and the report say so."""
    from uav_agent.evaluation import metrics, protocol, report
    from uav_agent.evaluation.strata import CLEARANCE_M, EARLY_S, early_ends, stratify
    from uav_sim.airframe import load_airframe
    from uav_sim.world import World, WorldConfig
    scene = load_scene('SC2')
    pipe = np.array([0.7, 2.9, 1.2])
    through = (pipe - [2.0, 0.0, 0.0], pipe + [2.0, 0.0, 0.0])
    beside = (np.array([-2.0, -1.8, 1.5]), np.array([-2.0, 0.2, 1.5]))
    assert segment_clearance(scene, *through) < 0 < CLEARANCE_M
    assert segment_clearance(scene, *beside) > CLEARANCE_M
    close = (pipe - [0.6, 0.0, 0.0], pipe + [2.0, 0.0, 0.0])
    specs = [protocol.EpisodeSpec(label=name, seed=0, start=(a, np.zeros(3)), target=b)
             for name, (a, b) in (('through', through), ('beside', beside), ('close', close))]
    world = World(WorldConfig(scenario='SC2', rangers=True))
    policy = protocol.PidPolicy(load_airframe('thesis'), world.dt)
    trajs = protocol.run_in_process(policy, specs, world)
    world.close()
    assert trajs[0].end_reason == 'collision' and trajs[0].collision_with == 'pipe_3'
    assert trajs[1].end_reason == 'time_limit' and trajs[1].collision_with == ''
    assert trajs[2].end_reason == 'collision' and trajs[2].collision_with == 'pipe_3'
    assert trajs[0].t[-1] - trajs[0].t[0] > EARLY_S > trajs[2].t[-1] - trajs[2].t[0]
    assert early_ends(trajs) == {'collision': 1, 'too_far': 0, 'outside_arena': 0}
    assert early_ends(trajs, window_s=2.0)['collision'] == 2
    per_c, summary_c = metrics.evaluate_episodes(trajs[2:])
    closer = stratify(trajs[2:], per_c, scene)
    assert closer['early'] == {'window_s': EARLY_S, 'ends': early_ends(trajs[2:]),
                               'collisions': {'obstacle': 1, 'person': 0, 'floor': 0,
                                              'arena': 0}}
    text = open(report.write_report(tmp_path / 'close', summary_c, per_c, trajs[2:],
                                    {'policy': 'pid'}, strata=closer)).read()
    assert 'Terminal ends within 1 s of the start (the start\'s recovery): collision: 1, ' \
        'too_far: 0, outside_arena: 0 (collisions with obstacle: 1).' in text
    trajs = trajs[:2]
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
    assert 'Terminal ends within 1 s of the start (the start\'s recovery): collision: 0, ' \
        'too_far: 0, outside_arena: 0.' in text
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


def _state_at(world, position, rpy, target):
    from uav_sim.world import StartState
    world.reset(seed=0)
    return world.reset(start=StartState(position=np.array(position, dtype=float),
                                        rpy=np.array(rpy, dtype=float),
                                        linear_velocity=np.zeros(3),
                                        angular_velocity=np.zeros(3)),
                       target=np.array(target, dtype=float))


def test_reactive_avoidance_steps_the_shown_target_aside_only_for_obstacles():
    """uav_agent.avoidance on real PyBullet rangers: in the empty SC1 arena, level or tilted
    (the floor in view), the actor is shown the true target; in front of SC2's pipe_3 the
    shown target moves back from the pipe and to the target's side, and that side is kept
    while the pipe is in view even when a later target lies on the other side (with
    ``avoid_keep_side`` False, the teacher's rule, it follows that target); something seen
    only below does not choose the side; above box_1 the shown target rises; near the target
    the shift fades out; the PolicyConfig refuses a negative gain and a fade <= 0.3 m."""
    import pytest
    from uav_agent.avoidance import Avoider
    from uav_agent.errors import AgentConfigError
    from uav_agent.setpoint import PolicyConfig
    from uav_sim.world import World, WorldConfig
    avoider = Avoider(PolicyConfig(avoid_gain=0.5), 'thesis', position_clip=2.5)
    assert not Avoider(PolicyConfig(), 'thesis').enabled
    worlds = {sc: World(WorldConfig(scenario=sc, rangers=True)) for sc in ('SC1', 'SC2')}
    try:
        for rpy in ([0.0, 0.0, 0.0], [0.6, 0.0, 0.0], [0.0, -0.5, 1.0]):
            s = _state_at(worlds['SC1'], [0.0, 0.0, 0.8], rpy, [4.0, 0.0, 1.0])
            assert avoider.shift(s) is s and avoider.side == 0.0
        pipe = np.array([0.7, 2.9])
        for side_y in (1.0, -1.0):          # the target a little left, then right, of the pipe
            target = [4.0, 2.9 + side_y, 1.2]
            s = _state_at(worlds['SC2'], [pipe[0] - 0.8, 2.9, 1.2], [0, 0, 0], target)
            avoider.reset()
            shown = avoider.shift(s).target
            assert avoider.last_shift[0] < -0.1          # pushed back from the pipe ...
            assert avoider.last_shift[1] * side_y > 0.1  # ... and round it on the target's side
            assert avoider.side != 0.0
            assert np.linalg.norm(shown - s.position) < 2.5     # braked
            assert np.array_equal(s.target, target)     # the true target is untouched
        # kept while the pipe stays in view: a target now on the left does not flip it
        kept = avoider.side
        s = _state_at(worlds['SC2'], [pipe[0] - 0.8, 2.9, 1.2], [0, 0, 0], [4.0, 3.9, 1.2])
        avoider.shift(s)
        assert avoider.side == kept and avoider.last_shift[1] < -0.1
        afresh = Avoider(PolicyConfig(avoid_gain=0.5, avoid_keep_side=False), 'thesis',
                         position_clip=2.5)       # the teacher's rule: it follows the target
        afresh.side = kept
        afresh.shift(s)
        assert afresh.side == -kept and afresh.last_shift[1] > 0.1
        s = _state_at(worlds['SC2'], [1.3, -1.5, 1.45], [0, 0, 0], [1.3, 3.0, 1.45])
        avoider.reset()
        assert avoider.shift(s).target[2] > 1.45 + 0.1   # over box_1: shown higher
        assert avoider.side == 0.0                       # ... and no side chosen by it
        s = _state_at(worlds['SC2'], [pipe[0] - 0.8, 2.9, 1.2], [0, 0, 0],
                      [pipe[0] - 0.8 + 0.25, 2.9, 1.2])
        avoider.reset()
        assert np.allclose(avoider.shift(s).target, s.target)   # within 0.3 m: faded out
    finally:
        for world in worlds.values():
            world.close()
    with pytest.raises(AgentConfigError, match='avoid_gain'):
        PolicyConfig(avoid_gain=-1.0)
    with pytest.raises(AgentConfigError, match='avoid_fade must exceed 0.3'):
        PolicyConfig(avoid_gain=0.5, avoid_fade=0.2)


def test_the_avoidance_reads_the_real_rangers_when_the_actor_reads_them_as_zero():
    """``evaluate --zero rangers --avoid-gain 0.5`` (README, sensor ablations): in front of
    SC2's pipe_3 the actor's rangers read 0, yet the target it is shown steps aside, as with
    the rangers on: the avoidance reads the measured ranges, not the observation."""
    from uav_agent.evaluation import protocol
    from uav_agent.observation import SLICES
    from uav_sim.world import World, WorldConfig
    world = World(WorldConfig(scenario='SC2', rangers=True))
    try:
        s = _state_at(world, [0.7 - 0.8, 2.9, 1.2], [0, 0, 0], [4.0, 3.9, 1.2])
        shown, seen = {}, {}
        for zero in ((), ('rangers',)):
            policy = protocol.ActorPolicy('sc2', zero=zero, avoid_gain=0.5)
            inputs = []
            actor = policy.actor
            policy.actor = lambda x, actor=actor: (inputs.append(x.clone()), actor(x))[1]
            policy.reset(s)
            policy.act(s)
            shown[zero] = policy.avoider.last_shift.copy()
            seen[zero] = inputs[-1][0, SLICES['UAV_Ultrasonic_Sensors']]
    finally:
        world.close()
    assert (seen[('rangers',)] == 0).all() and (seen[()] > 0).any()
    assert np.linalg.norm(shown[()]) > 0.1
    assert np.allclose(shown[('rangers',)], shown[()])


def test_evaluate_avoid_gain_flies_the_actor_with_the_avoidance(tmp_path):
    """``evaluate --avoid-gain``: the report names the avoidance and the episodes differ from
    the raw actor's; ``--avoid-side afresh`` is named too; with the PID both are refused."""
    from uav_agent.evaluation.cli import main
    assert main(['--policy', 'pid', '--scenario', 'SC2', '--episodes', '1', '--avoid-gain',
                 '0.5', '--out', str(tmp_path / 'pid')]) == 2
    runs = {}
    for gain in ('0', '0.5'):
        out = tmp_path / gain
        assert main(['--policy', 'sc2', '--scenario', 'SC2', '--episodes', '3',
                     '--avoid-gain', gain, '--out', str(out)]) == 0
        runs[gain] = json.loads((out / 'metrics.json').read_text())
    assert 'reactive avoidance 0.5 m' in runs['0.5']['meta']['policy']
    assert 'reactive avoidance' not in runs['0']['meta']['policy']
    paths = [[e['travelled_path'] for e in runs[g]['episodes']] for g in ('0', '0.5')]
    assert paths[0] != paths[1]
    assert main(['--policy', 'sc2', '--scenario', 'SC2', '--episodes', '3', '--avoid-gain',
                 '0.5', '--avoid-side', 'afresh', '--out', str(tmp_path / 'afresh')]) == 0
    afresh = json.loads((tmp_path / 'afresh' / 'metrics.json').read_text())
    assert 'reactive avoidance 0.5 m, side afresh' in afresh['meta']['policy']
    assert main(['--policy', 'pid', '--scenario', 'SC2', '--episodes', '1', '--avoid-side',
                 'afresh', '--out', str(tmp_path / 'pid2')]) == 2


def test_trainer_checks_fly_the_policy_configs_avoidance():
    """``policy.avoid_gain`` of a config reaches the trainer's checks (``protocol.evaluate``,
    the loop of the periodic checks and final test): the packaged ``sc1`` started in front of
    SC2's pipe_3 flies another episode with it than without."""
    from uav_agent.evaluation import protocol
    from uav_agent.loop import WorldStepper
    from uav_agent.setpoint import PolicyConfig
    from uav_sim.world import World, WorldConfig
    actor = protocol.ActorPolicy('sc1')
    world = World(WorldConfig(scenario='SC2', rangers=True))
    starts = [(np.array([-1.3, 2.9, 1.2]), np.zeros(3))]
    try:
        results = {}
        for gain in (0.0, 0.5):
            world.reset(seed=0)         # the same target is drawn next for both
            results[gain] = protocol.evaluate(actor.act_fn, WorldStepper(world), actor.task,
                                              actor.pwm_map, starts,
                                              PolicyConfig(avoid_gain=gain))
    finally:
        world.close()
    assert results[0.0].mean_distance != results[0.5].mean_distance


def test_the_anchors_avoidance_teacher_shifts_observations_as_the_avoider_shifts_states():
    """uav_agent.avoidance.ObservationShift (``sac.anchor_avoid_gain``'s teacher, batched on
    observations) gives the position error the Avoider's shifted target gives, on the real
    rangers of sc2 flying SC2 test episodes (the Avoider reset at each state: a side chosen
    afresh, as the teacher does), within the fade and where the bottom ranger lifts the
    target too; every other input is untouched; where no ranger sees an obstacle the
    observation is unchanged; it refuses a knee and a fade beyond the clip."""
    import pytest
    import torch
    from dataclasses import replace
    from uav_agent import checkpoint
    from uav_agent.avoidance import Avoider, ObservationShift
    from uav_agent.errors import AgentConfigError
    from uav_agent.evaluation import protocol
    from uav_agent.observation import SLICES
    from uav_agent.setpoint import PolicyConfig
    from uav_sim.world import World, WorldConfig
    _, cfg, _, _ = checkpoint.load_actor('sc2')
    oc = cfg.observation
    policy = PolicyConfig(avoid_gain=0.5)
    teacher = ObservationShift(0.5, policy, oc)
    avoider = Avoider(policy, 'thesis', oc.position_clip)
    actor = protocol.ActorPolicy('sc2')
    world = World(WorldConfig(scenario='SC2', rangers=True))
    obs, want, seen, faded, lifted = [], [], 0, 0, 0
    try:
        for seed in (7, 8, 9, 10):
            state = world.reset(seed=seed)
            actor.reset(state)
            for _ in range(120):
                o = actor.task.builder.build(state).copy()
                avoider.reset()
                shown = avoider.shift(state)
                err = state.position - shown.target
                if np.linalg.norm(err) > oc.position_clip:
                    err = err * (oc.position_clip / np.linalg.norm(err))
                obs.append(o)
                want.append(err * oc.position_scale)
                seen += int(np.abs(avoider.last_shift).max() > 0.05)
                faded += int(np.abs(avoider.last_shift).max() > 0 and
                             np.linalg.norm(state.target - state.position) < policy.avoid_fade)
                lifted += int(abs(avoider.last_shift[2]) > 0.01)
                state = world.step(actor.act(state))
                if state.collision or not state.inside_arena:
                    break
    finally:
        world.close()
    obs = torch.tensor(np.array(obs), dtype=torch.float32)
    got = teacher(obs)
    assert seen >= 20                                     # the avoidance acted on many states
    assert faded >= 10 and lifted >= 10                   # ... fading near the target, and up
    np.testing.assert_allclose(got[:, 0:3].numpy(), np.array(want), atol=2e-4)
    assert torch.equal(got[:, 3:], obs[:, 3:])
    free = obs.clone()
    free[:, SLICES['UAV_Ultrasonic_Sensors']] = 0.0      # the rangers read nothing
    assert torch.equal(teacher(free), free)
    with pytest.raises(AgentConfigError, match='position_knee'):
        ObservationShift(0.5, policy, replace(oc, position_knee=1.0))
    with pytest.raises(AgentConfigError, match='avoid_fade'):
        ObservationShift(0.5, replace(policy, avoid_fade=3.0), oc)
