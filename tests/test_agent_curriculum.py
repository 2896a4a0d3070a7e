"""Curriculum stage SC1: the switch from the packaged SC0 actor, the stage's reward and
observation options, its protocol checks and final test, and its training graph."""
import contextlib
import csv
import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from uav_common.launch_config import load_launch

ROOT = Path(__file__).resolve().parents[1]
SC1_CONFIG = ROOT / 'config' / 'trainer_sc1.yaml'


def _sc1_config(**trainer):
    from uav_agent.config import agent_config_from_dict
    data = yaml.safe_load(SC1_CONFIG.read_text())
    data['trainer'].update(trainer)
    return agent_config_from_dict(data, source=str(SC1_CONFIG))


def _world_state(world, seed, offset):
    """A reset of ``world`` (seeded: start and target drawn) moved to target + offset."""
    from uav_sim.world import StartState
    target = world.reset(seed=seed).target
    start = StartState(position=np.asarray(target) + offset, rpy=np.array([0.3, -0.2, 0.5]),
                       linear_velocity=np.zeros(3), angular_velocity=np.zeros(3))
    return world.reset(start=start, target=target)


def test_switch_from_packaged_sc0_keeps_step0_actions_and_values_on_sc1_states():
    """The no-collapse test: on real SC1 states (rangers live, absolute position, arena limit)
    within the clip, the started actor's step-0 action equals the packaged SC0 actor's
    (|da| <= 1e-6) and so do the critics; beyond the clip it acts as SC0 would at 2.5 m."""
    from uav_agent.checkpoint import load_actor
    from uav_agent.learner import Learner
    from uav_agent.observation import ObservationBuilder
    from uav_agent.session import make_world
    cfg = _sc1_config()
    new = Learner(cfg)
    assert 'started from sc0' in new.start_from('sc0')
    sc0, sc0_cfg, _, _ = load_actor('sc0')
    world = make_world(cfg)
    b_new = ObservationBuilder(cfg.observation, new.pwm_map)
    b_old = ObservationBuilder(sc0_cfg.observation, new.pwm_map)
    obs_new, obs_old = [], []
    offsets = [np.array([1.2, -0.8, 0.4]), np.array([-0.3, 1.9, -0.5]),
               np.array([0.0, 0.0, 0.1])]
    for seed, off in enumerate(offsets):
        s = _world_state(world, seed, off)
        assert np.isfinite(s.ranges).any() or np.isinf(s.ranges).all()
        b_new.reset(s)
        b_old.reset(s)
        obs_new.append(b_new.build(s))
        obs_old.append(b_old.build(s))
    # a start 9.3 m away reads like the same direction at 2.5 m
    far = _world_state(world, 5, np.array([6.0, -7.0, 0.5]))
    b_new.reset(far)
    obs_new.append(b_new.build(far))
    e = far.position - far.target
    near_far = dataclasses.replace(far, position=far.target + e * 2.5 / np.linalg.norm(e))
    b_old.reset(near_far)
    obs_old.append(b_old.build(near_far))
    world.close()
    o_new, o_old = torch.from_numpy(np.stack(obs_new)), torch.from_numpy(np.stack(obs_old))
    assert (o_new[:, 22:] != 0).any()               # the SC1 groups do carry values
    with torch.no_grad():
        da = (new.sac.actor(o_new) - sc0(o_old)).abs().max().item()
        act = torch.zeros(len(o_new), 4)
        q_new = new.sac.q(torch.cat([o_new, act], -1))
    assert da <= 1e-6, da
    old = Learner(dataclasses.replace(cfg, observation=sc0_cfg.observation))
    old.start_from('sc0')
    with torch.no_grad():
        q_old = old.sac.q(torch.cat([o_old, act], -1))
    assert torch.allclose(q_new, q_old, atol=1e-4)


def test_started_learner_acts_with_its_actor_from_the_first_step():
    """Before ``learning_starts`` a fresh learner explores uniformly; a started one samples
    its (SC0-trained, low-entropy) actor, whose actions stay near its deterministic one."""
    from uav_agent.learner import Learner
    cfg = _sc1_config()
    obs = np.zeros(54, np.float32)
    obs[3:12] = np.eye(3).reshape(9)                       # level attitude
    fresh = Learner(cfg)
    assert fresh.env_steps < cfg.sac.learning_starts
    spread = np.ptp([fresh.act(obs) for _ in range(50)], axis=0)
    assert np.all(spread > 1.0)                            # uniform in [-1, 1]
    started = Learner(cfg)
    started.start_from('sc0')
    mean = started.act_deterministic(obs)
    acts = np.array([started.act(obs) for _ in range(50)])
    assert np.abs(acts - mean).max() < 0.3, np.abs(acts - mean).max()


def test_reward_distance_clip_and_terminal_penalty():
    from uav_agent.action import PwmMap, PwmMapConfig
    from uav_agent.errors import AgentConfigError
    from uav_agent.observation import ObservationBuilder, ObservationConfig
    from uav_agent.task import reward, Task, TaskConfig
    from uav_common.state import StepState
    far = StepState(position=np.array([10.0, 0.0, 1.7]), target=np.array([0.0, 0.0, 1.7]),
                    angular_velocity=np.zeros(3), collision=True, step=3)
    assert reward(TaskConfig(), far) == pytest.approx(1.5 - 10.0)          # eq. 4.3
    assert reward(TaskConfig(distance_clip=2.5), far) == pytest.approx(1.5 - 2.5)
    near = dataclasses.replace(far, position=np.array([1.0, 0.0, 1.7]), collision=False)
    assert reward(TaskConfig(distance_clip=2.5), near) == pytest.approx(0.5)  # unchanged
    builder = ObservationBuilder(ObservationConfig(), PwmMap(PwmMapConfig(), hover_pwm=9.0))
    task = Task(TaskConfig(distance_clip=2.5, terminal_penalty=100.0), builder)
    task.reset(dataclasses.replace(near, step=0))
    _, r, terminated, truncated, _ = task.step(far)
    assert terminated and not truncated and r == pytest.approx(1.5 - 2.5 - 100.0)
    for bad in ({'distance_clip': -1.0}, {'terminal_penalty': float('nan')}):
        with pytest.raises(AgentConfigError, match=next(iter(bad))):
            TaskConfig(**bad)


def test_reward_cross_track_term_is_the_speed_across_the_line_to_the_target():
    """``task.k_cross_track``: off by default; along the line to the target it costs nothing,
    across it k x the speed; the body velocity is turned into the world frame first."""
    import math
    from uav_agent.errors import AgentConfigError
    from uav_agent.task import reward, TaskConfig
    from uav_common.state import StepState
    yaw45 = np.array([0.0, 0.0, math.sin(math.pi / 8), math.cos(math.pi / 8)])   # x, y, z, w
    base = StepState(position=np.array([4.0, 0.0, 1.7]), target=np.array([0.0, 0.0, 1.7]),
                     angular_velocity=np.zeros(3), orientation=np.array([0.0, 0, 0, 1]))
    along = dataclasses.replace(base, linear_velocity=np.array([-2.0, 0.0, 0.0]))
    across = dataclasses.replace(base, linear_velocity=np.array([-2.0, 1.5, 0.0]))
    # body (1, 1, 0) of a vehicle yawed +45 deg is world (0, sqrt 2, 0): across the line (the
    # x axis) at sqrt 2 m/s (the transposed rotation would give (sqrt 2, 0, 0): along it)
    turned = dataclasses.replace(base, linear_velocity=np.array([1.0, 1.0, 0.0]),
                                 orientation=yaw45)
    thesis = reward(TaskConfig(), across)
    assert thesis == reward(TaskConfig(), along) == pytest.approx(1.5 - 4.0)
    cfg = TaskConfig(k_cross_track=0.5)
    assert reward(cfg, along) == pytest.approx(thesis)
    assert reward(cfg, across) == pytest.approx(thesis - 0.5 * 1.5)
    assert reward(cfg, turned) == pytest.approx(thesis - 0.5 * math.sqrt(2.0))
    at_target = dataclasses.replace(across, position=base.target.copy())
    assert reward(cfg, at_target) == pytest.approx(1.5)
    with pytest.raises(AgentConfigError, match='k_cross_track'):
        TaskConfig(k_cross_track=-1.0)


def test_trainer_sc1_straight_starts_from_sc1_and_its_task_charges_the_cross_track_speed():
    """config/trainer_sc1_straight.yaml (docs/curriculum.md, SC1): sc1's networks started as they
    are (same stage: step-0 actions equal), and the training task's reward is sc1's minus 1 x the
    speed across the line to the target, on the states sc1 flies."""
    from uav_agent.checkpoint import load_actor
    from uav_agent.config import load_agent_config
    from uav_agent.learner import Learner, make_task
    from uav_agent.session import make_world
    from uav_agent.task import cross_track_speed, reward
    cfg = load_agent_config(ROOT / 'config' / 'trainer_sc1_straight.yaml')
    assert cfg.task.k_cross_track == 1.0 and cfg.trainer.init_from == 'sc1'
    learner = Learner(cfg)
    assert 'started from sc1 (SC1' in learner.start_from(cfg.trainer.init_from)
    sc1, sc1_cfg, _, _ = load_actor('sc1')
    assert dataclasses.replace(sc1_cfg.task, k_cross_track=1.0) == cfg.task
    task = make_task(cfg, learner.pwm_map)
    world = make_world(cfg)
    try:
        state = world.reset(seed=7)
        obs = task.reset(state)
        crossed = []
        for _ in range(30):
            o = torch.from_numpy(obs[None].astype(np.float32))
            with torch.no_grad():
                a_new, a_old = learner.sac.actor(o).numpy()[0], sc1(o).numpy()[0]
            assert np.abs(a_new - a_old).max() <= 1e-6
            state = world.step(learner.pwm_map.to_pwm(a_new))
            obs, r, terminated, truncated, _ = task.step(state)
            v = cross_track_speed(state)
            ended = sc1_cfg.task.terminal_penalty if terminated else 0.0
            assert r == pytest.approx(reward(sc1_cfg.task, state) - v - ended)
            crossed.append(v)
            if terminated or truncated:
                break
    finally:
        world.close()
    assert max(crossed) > 0.05, crossed


def test_sc1_session_checks_seeded_draws_and_its_final_test_is_the_evaluate_protocol(
        tmp_path):
    """In-process SC1 run from the packaged actor: periodic checks on seeded world draws
    (success, SPL in evals.csv), the final test on the draws seeded 7, 8, ... -- the same
    episodes ``evaluate --scenario SC1 --episodes N`` flies, with the same outcomes."""
    from uav_agent.evaluation.cli import main as evaluate
    from uav_agent.loop import SeededStart
    from uav_agent.loop import WorldStepper
    from uav_agent.session import make_world, TrainingSession
    cfg = _sc1_config(total_steps=120, time_budget_s=0, eval_every_steps=60, eval_starts=2,
                      final_eval_starts=4, run_dir=str(tmp_path), run_name='sc1', log_every_s=0)
    cfg = dataclasses.replace(cfg, sac=dataclasses.replace(cfg.sac, learning_starts=60,
                                                           batch_size=32))
    logs = []
    world = make_world(cfg)
    session = TrainingSession(cfg, WorldStepper(world), log=logs.append)
    assert session._eval_starts == [SeededStart(1000), SeededStart(1001)]
    summary = session.run()
    world.close()
    run = tmp_path / 'sc1'
    rows = list(csv.DictReader(open(run / 'evals.csv')))
    assert [r['starts'] for r in rows] == ['sampled', 'sampled']
    assert all(0.0 <= float(r['success_rate']) <= 1.0 and 0.0 <= float(r['spl']) <= 1.0
               for r in rows)
    final = json.loads((run / 'final_eval.json').read_text())['last']
    assert final['starts'] == 'sampled' and final['episodes'] == 4 and 'continuous' not in final
    assert summary.final_eval['success'] == final['success']
    assert any('sampled starts' in line and 'SPL' in line for line in logs)
    assert evaluate(['--policy', str(run / 'actor.pt'), '--scenario', 'SC1', '--episodes', '4',
                     '--out', str(tmp_path / 'ev')]) == 0
    per = json.loads((tmp_path / 'ev' / 'metrics.json').read_text())
    rates = per['summary']['rates'] if 'summary' in per else per['rates']
    assert rates['survival_rate'] == pytest.approx(final['survived'] / 4)
    assert rates['success_rate'] == pytest.approx(final['success'] / 4)


def test_previous_stage_check_starts_with_the_previous_actor_on_its_own_check(tmp_path):
    """``trainer.previous_check``: at step 0 the SC1 run from ``sc0`` flies sc0's check (SC0,
    its tilted starts) exactly as sc0 flies it itself (the switch changes nothing), then again
    at each periodic check through the fraction of the run, not after."""
    from uav_agent import checkpoint
    from uav_agent.evaluation.protocol import ActorPolicy, evaluate
    from uav_agent.learner import make_task
    from uav_agent.loop import WorldStepper
    from uav_agent.session import check_starts, make_world, TrainingSession
    cfg = _sc1_config(total_steps=120, time_budget_s=0, eval_every_steps=30, eval_starts=3,
                      final_eval_starts=0, run_dir=str(tmp_path), run_name='sc1', log_every_s=0,
                      init_from='sc0', previous_check=0.5)
    cfg = dataclasses.replace(cfg, sac=dataclasses.replace(cfg.sac, learning_starts=30,
                                                           batch_size=32))
    logs = []
    world = make_world(cfg)
    TrainingSession(cfg, WorldStepper(world), log=logs.append).run()
    path = tmp_path / 'sc1' / 'previous_checks.csv'
    with open(path, 'a') as f:          # a row logged after the checkpoint (a kill -9 lost it)
        f.write('999,1.0,SC0,3,1.0,1.0,0.1,0.9\n')
    TrainingSession(cfg, WorldStepper(world), log=logs.append,
                    resume=str(tmp_path / 'sc1' / 'trainer.pt'))
    world.close()
    assert 'dropped 1 log rows after step 120 (not in the checkpoint resumed from)' in logs
    rows = list(csv.DictReader(open(path)))
    assert [int(r['env_steps']) for r in rows] == [0, 30, 60]
    assert {r['scenario'] for r in rows} == {'SC0'} and {r['episodes'] for r in rows} == {'3'}
    assert any('previous stage (SC0) check at 0 steps' in line for line in logs)
    # sc0 on the same 3 starts of its own check, its own observation and task, flown as this
    # stage flies its actor (SC1 has no set-point integrator)
    _, sc0, _, _ = checkpoint.load_actor('sc0')
    sc0 = dataclasses.replace(sc0, trainer=dataclasses.replace(sc0.trainer, eval_starts=3))
    own_world = make_world(sc0)
    policy = ActorPolicy('sc0')
    ref = evaluate(policy._forward, WorldStepper(own_world), make_task(sc0, policy.pwm_map),
                   policy.pwm_map, check_starts(sc0), cfg.policy)
    own_world.close()
    assert float(rows[0]['success_rate']) == pytest.approx(ref.success_rate)
    assert float(rows[0]['survival_rate']) == pytest.approx(ref.survival_rate)
    assert float(rows[0]['mean_distance']) == pytest.approx(ref.mean_distance, abs=1e-4)
    from uav_agent import curve
    frac, success, prev = curve.previous_checks(tmp_path / 'sc1')
    assert list(frac) == [0.0, 0.25, 0.5] and prev == 'SC0'
    assert curve.main(['--previous', str(tmp_path / 'sc1'), str(tmp_path / 'p.png')]) == 0
    assert (tmp_path / 'p.png').stat().st_size > 10_000
    with pytest.raises(SystemExit):          # a run without the checks: the error names it
        curve.main(['--previous', str(tmp_path), str(tmp_path / 'q.png')])


def _run_stage(spawn, tmp_path, stage, steps, learning_starts, final, timeout=240, **sac):
    """Run ``config/trainer_<stage>.yaml`` through the trainer executable, shortened to
    ``steps`` steps (``sac`` keys overridden too); returns its output (asserting exit 0).
    Run ``stage``, bags under tmp."""
    cfg = yaml.safe_load((ROOT / 'config' / f'trainer_{stage}.yaml').read_text())
    cfg['sac'].update(learning_starts=learning_starts, batch_size=32, **sac)
    cfg['trainer'].update(total_steps=steps, time_budget_s=0, eval_every_steps=0,
                          eval_starts=2, final_eval_starts=final,
                          run_dir=str(tmp_path / 'runs'), log_every_s=1.0)
    path = tmp_path / f'trainer_{stage}.yaml'
    path.write_text(yaml.safe_dump(cfg))
    trainer = spawn([str(ROOT / 'install/uav_agent/lib/uav_agent/trainer'), '--ros-args',
                     '-p', f'config:={path}', '-p', f'run_name:={stage}',
                     '-p', f'bag_dir:={tmp_path / "bags"}'], cwd=tmp_path)
    assert trainer.wait(timeout=timeout) == 0, trainer.output[-4000:]
    return trainer.output


def _params(node):
    """Inline parameters of a launch NodeSpec as text (later entries win)."""
    return {e[1]: e[2] for e in node.parameters if e[0] == 'param'}


@pytest.mark.ros
def test_trainer_sc1_stage_launches_its_graph_with_rangers_and_records_them(spawn, tmp_path):
    """``-p config:=config/trainer_sc1.yaml`` alone: the SC1 graph (rangers on), the start from
    the packaged sc0, the range topic in the bag, the final test on seeded draws."""
    out = _run_stage(spawn, tmp_path, 'sc1', steps=200, learning_starts=100, final=2)
    assert 'started from sc0 (SC0' in out and 'training SC1' in out
    graph = load_launch(tmp_path / 'runs' / 'sc1' / 'graph.yaml')
    sim, = [n for n in graph.nodes if n.package == 'uav_sim']
    assert {'rangers': 'true', 'cameras': 'false', 'scenario': 'SC1'}.items() <= \
        _params(sim).items()
    assert 'final test (last actor): survived' in out and 'sampled starts' in out
    from mcap.reader import make_reader
    counts = {}
    bag, = (tmp_path / 'bags' / 'sc1').glob('*.mcap')
    with open(bag, 'rb') as f:
        for _, channel, _ in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts.get('/uav/range', 0) >= 200 and counts.get('/uav/motors/command', 0) >= 200


def _batch(n=128, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, 54, generator=g)
    act = torch.rand(n, 4, generator=g) * 2 - 1
    rew = torch.randn(n, generator=g)
    nxt = obs + 0.05 * torch.randn(n, 54, generator=g)
    return obs, act, rew, nxt, torch.zeros(n)


def _flat(module):
    return torch.cat([p.detach().flatten() for p in module.parameters()])


def test_actor_delay_updates_trains_only_the_critics_first():
    from uav_agent.errors import AgentConfigError
    from uav_agent.sac import preset, SAC
    sac = SAC(preset('fast', actor_delay_updates=3, q_hidden=(32, 32)), 54, 4,
              torch.Generator().manual_seed(0))
    actor0, q0, alpha0 = _flat(sac.actor), _flat(sac.q), sac.alpha
    target0 = _flat(sac.q_target)
    for i in range(3):
        info = sac.update(_batch(seed=i))
        assert 'loss/actor' not in info
    assert torch.equal(_flat(sac.actor), actor0) and sac.alpha == alpha0
    assert not torch.equal(_flat(sac.q), q0) and not torch.equal(_flat(sac.q_target), target0)
    assert sac.updates == 3
    assert 'loss/actor' in sac.update(_batch(seed=9))
    assert not torch.equal(_flat(sac.actor), actor0) and sac.alpha != alpha0
    with pytest.raises(AgentConfigError, match='actor_delay_updates'):
        preset('fast', actor_delay_updates=-1)
    with pytest.raises(AgentConfigError, match='anchor_weight'):
        preset('fast', anchor_weight=-0.5)


def test_anchor_holds_the_actor_near_the_start_and_survives_a_resume(tmp_path):
    """The anchor is the started actor; with a strong weight the actor stays much closer to it
    than without; it is saved with the trainer state and comes back on resume."""
    from uav_agent import checkpoint
    from uav_agent.learner import Learner
    from uav_agent.session import Learner as SessionLearner
    drift = {}
    for w in (0.0, 1000.0):
        cfg = _sc1_config()
        cfg = dataclasses.replace(cfg, sac=dataclasses.replace(
            cfg.sac, anchor_weight=w, actor_delay_updates=0, lr=1e-3))
        lr = Learner(cfg)
        lr.start_from('sc0')
        start = [p.detach().clone() for p in lr.sac.actor.parameters()]
        if w:
            for a, b in zip(lr.sac.anchor.parameters(), start):
                assert torch.equal(a, b) and not a.requires_grad
        obs = _batch(256, seed=1)[0]
        for i in range(30):
            lr.sac.update(_batch(seed=i))
        with torch.no_grad():
            a0 = lr.sac.anchor(obs) if w else None
            drift[w] = (lr.sac.actor(obs) - (a0 if w else _start_actor(start, lr)(obs))
                        ).abs().mean().item()
        if w:
            path = checkpoint.save_trainer(tmp_path / 't.pt', lr)
            back, _ = checkpoint.load_trainer(path, SessionLearner)
            for a, b in zip(back.sac.anchor.parameters(), start):
                assert torch.equal(a, b)
    assert drift[1000.0] < 0.25 * drift[0.0], drift


def _level(obs, height=1.0):
    """Set ``obs``'s rotation to level and its altitude to ``height`` (env scale 0.2)."""
    from uav_agent.observation import SLICES
    obs[:, SLICES['UAV_Rotation_Matrix']] = torch.eye(3).flatten()
    obs[:, SLICES['UAV_Position_Env'].stop - 1] = 0.2 * height
    return obs


def _ranger_batch(proximity, seed):
    """A random batch, level at 1 m, whose eight horizontal rangers all read ``proximity``."""
    from uav_agent.observation import AROUND_RANGERS
    obs, act, rew, nxt, term = _batch(seed=seed)
    cols = list(AROUND_RANGERS)
    for o in (obs, nxt):
        _level(o)
        o[:, cols] = proximity
    return obs, act, rew, nxt, term


def test_ranger_floor_reads_obstacles_not_the_floor_and_removes_them():
    """Real rangers (PyBullet): tilted up to 46 deg at 0.8 m in the empty SC1 arena the
    horizontal rangers see the floor, yet the obstacle proximity stays ~0; level 0.75 m in
    front of SC2's pipe_3 it reads the pipe; and at poses near SC2's pipes and above its box,
    the SC2 observation with the obstacles removed reads the rangers as the same pose in the
    empty SC1 arena does."""
    from uav_agent.observation import AROUND_RANGERS, ObservationBuilder, SLICES
    from uav_agent.obstacles import FLOOR_MARGIN, ranger_floor
    from uav_agent.learner import make_pwm_map
    from uav_agent.session import make_world
    from uav_sim.world import StartState
    cfg = _sc1_config()
    pwm = make_pwm_map(cfg)
    worlds = {sc: make_world(dataclasses.replace(cfg, scenario=sc)) for sc in ('SC1', 'SC2')}

    def obs_at(scenario, position, rpy):
        world = worlds[scenario]
        world.reset(seed=0)
        s = world.reset(start=StartState(position=np.array(position), rpy=np.array(rpy),
                                         linear_velocity=np.zeros(3),
                                         angular_velocity=np.zeros(3)),
                        target=np.array([0.0, 0.0, 1.0]))
        b = ObservationBuilder(cfg.observation, pwm)
        b.reset(s)
        return torch.from_numpy(b.build(s))[None].float()

    floor = ranger_floor(cfg.airframe, cfg.observation.env_position_scale)
    try:
        for rpy in ([0.6, 0.0, 0.0], [0.0, -0.6, 0.4], [0.4, 0.4, 2.0], [0.0, 0.8, -1.0]):
            tilted = obs_at('SC1', [0.0, 0.0, 0.8], rpy)
            assert tilted[0, list(AROUND_RANGERS)].max() > 0.2      # the floor is in range
            near = floor.obstacle_proximity(tilted).item()
            assert near < 0.05, (rpy, near)                        # ... and read as floor
            assert torch.equal(floor.without_obstacles(tilted), tilted)
        level = obs_at('SC1', [0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
        assert level[0, list(AROUND_RANGERS)].max() == 0
        assert floor.obstacle_proximity(level).item() == 0
        ahead = obs_at('SC2', [0.7 - 0.75, 2.9, 1.2], [0.0, 0.0, 0.0])
        assert floor.obstacle_proximity(ahead).item() > 0.5
        rangers = SLICES['UAV_Ultrasonic_Sensors']
        poses = [([0.7 - 0.75, 2.9, 1.2], [0.0, 0.0, 0.0]),     # pipe_3 ahead
                 ([0.7 + 0.6, 2.9, 0.9], [0.3, -0.2, 0.7]),      # beside it, tilted
                 ([1.0, -1.3, 1.6], [0.0, 0.0, 0.2]),            # above box_1
                 ([0.0, 4.6, 1.5], [0.0, 0.2, 0.0])]             # below pipe_2
        for position, rpy in poses:
            with_pipes = obs_at('SC2', position, rpy)
            empty = obs_at('SC1', position, rpy)
            assert (with_pipes[0, rangers] - empty[0, rangers]).abs().max() > 0.2
            removed = floor.without_obstacles(with_pipes)[0, rangers]
            assert (removed - empty[0, rangers]).abs().max() <= FLOOR_MARGIN + 0.02, (
                position, removed, empty[0, rangers])
    finally:
        for world in worlds.values():
            world.close()


def test_anchor_release_frees_the_actor_only_near_obstacles():
    """sac.anchor_release: the anchor's factor is 1 with nothing in range, falls linearly with
    the largest horizontal proximity and is 0 from ``anchor_release`` on; trained on batches
    with an obstacle near, the actor drifts from its start as freely as with no anchor, and
    far from obstacles the anchor holds it; the config refuses it without rangers."""
    from uav_agent.config import agent_config_from_dict
    from uav_agent.errors import AgentConfigError
    from uav_agent.learner import Learner
    from uav_agent.observation import AROUND_RANGERS, SLICES
    cfg = _sc1_config()
    drift = {}
    for w, release, prox in ((0.0, 0.0, 0.8), (1000.0, 0.5, 0.8), (1000.0, 0.5, 0.0)):
        c = dataclasses.replace(cfg, sac=dataclasses.replace(
            cfg.sac, anchor_weight=w, anchor_release=release, actor_delay_updates=0, lr=1e-3))
        lr = Learner(c)
        lr.start_from('sc0')
        start = _start_actor([p.detach().clone() for p in lr.sac.actor.parameters()], lr)
        if w:
            obs = _level(torch.zeros(5, 54))
            obs[:, AROUND_RANGERS[3]] = torch.tensor([0.05, 0.15, 0.3, 0.55, 0.95])
            obs[:, SLICES['UAV_Ultrasonic_Sensors'].start] = 1.0   # the top one: not gating
            gate = lr.sac.anchor_gate(obs)
            assert torch.allclose(gate, torch.tensor([1.0, 0.8, 0.5, 0.0, 0.0])), gate
        for i in range(30):
            lr.sac.update(_ranger_batch(prox, seed=i))
        test = _ranger_batch(prox, seed=99)[0]
        with torch.no_grad():
            drift[(w, prox)] = (lr.sac.actor(test) - start(test)).abs().mean().item()
    free, near, far = drift[(0.0, 0.8)], drift[(1000.0, 0.8)], drift[(1000.0, 0.0)]
    assert near > 0.5 * free and far < 0.25 * free, drift
    data = yaml.safe_load(SC1_CONFIG.read_text())
    data['sac']['anchor_release'] = 0.5
    agent_config_from_dict(data)                       # SC1 has the rangers: accepted
    data['observation']['stage'] = 'SC0'
    with pytest.raises(AgentConfigError, match='sac.anchor_release needs the rangers'):
        agent_config_from_dict(data)
    data['sac']['anchor_release'] = 1.5
    with pytest.raises(AgentConfigError, match='anchor_release must be in'):
        agent_config_from_dict(data)
    from uav_agent.sac import preset
    with pytest.raises(AgentConfigError, match='anchor_free_space shapes the anchor: it needs'):
        preset('fast', anchor_free_space=True)


def _tilted(obs, deg):
    """Set ``obs``'s rotation to a roll of ``deg`` degrees (base_link -> world, row-major)."""
    from uav_agent.observation import SLICES
    r = np.radians(deg)
    rot = torch.tensor([[1.0, 0.0, 0.0], [0.0, np.cos(r), -np.sin(r)],
                        [0.0, np.sin(r), np.cos(r)]], dtype=obs.dtype)
    obs[:, SLICES['UAV_Rotation_Matrix']] = rot.flatten()
    return obs


def test_anchor_release_tilt_frees_the_actor_only_in_tilted_states():
    """sac.anchor_release_tilt: the anchor's factor is 1 up to half the angle, falls linearly
    to 0 at the angle (the tilt read from the observation's rotation matrix); trained on
    batches tilted 45 deg the actor drifts from its start as freely as with no anchor, level
    ones it holds; refused outside [0, 180] deg and without an anchor weight."""
    from uav_agent.errors import AgentConfigError
    from uav_agent.learner import Learner
    from uav_agent.sac import preset
    cfg = _sc1_config()
    drift = {}
    for w, tilt in ((0.0, 45.0), (1000.0, 45.0), (1000.0, 0.0)):
        c = dataclasses.replace(cfg, sac=dataclasses.replace(
            cfg.sac, anchor_weight=w, anchor_release_tilt=30.0 if w else 0.0,
            actor_delay_updates=0, lr=1e-3))
        lr = Learner(c)
        lr.start_from('sc0')
        start = _start_actor([p.detach().clone() for p in lr.sac.actor.parameters()], lr)
        if w:
            obs = torch.cat([_tilted(torch.zeros(1, 54), d) for d in (0, 10, 15, 22.5, 30, 60)])
            gate = lr.sac.tilt_gate(obs)
            assert torch.allclose(gate, torch.tensor([1.0, 1.0, 1.0, 0.5, 0.0, 0.0]),
                                  atol=1e-5), gate
        for i in range(30):
            batch = _ranger_batch(0.0, seed=i)
            for o in (batch[0], batch[3]):
                _tilted(o, tilt)
            lr.sac.update(batch)
        test = _tilted(_ranger_batch(0.0, seed=99)[0], tilt)
        with torch.no_grad():
            drift[(w, tilt)] = (lr.sac.actor(test) - start(test)).abs().mean().item()
    free, tilted, level = drift[(0.0, 45.0)], drift[(1000.0, 45.0)], drift[(1000.0, 0.0)]
    assert tilted > 0.5 * free and level < 0.25 * free, drift
    with pytest.raises(AgentConfigError, match=r'anchor_release_tilt must be in \[0, 180\]'):
        preset('fast', anchor_weight=1.0, anchor_release_tilt=200.0)
    with pytest.raises(AgentConfigError, match='anchor_release_tilt shapes the anchor: it needs'):
        preset('fast', anchor_release_tilt=30.0)


def test_anchor_free_space_holds_the_obstacle_free_state_and_frees_the_rest():
    """sac.anchor_free_space: trained on batches whose horizontal rangers see an obstacle, the
    actor stays near its start on the same states with the obstacle removed (the anchor
    compares there) and moves on the states as seen, through the weights of the rangers'
    inputs, several times more than the plain anchor lets it."""
    from uav_agent.learner import Learner
    from uav_agent.observation import AROUND_RANGERS
    from uav_agent.obstacles import ranger_floor
    cfg = _sc1_config()
    drift = {}
    for free_space in (False, True):
        c = dataclasses.replace(cfg, sac=dataclasses.replace(
            cfg.sac, anchor_weight=1000.0, anchor_free_space=free_space,
            actor_delay_updates=0, lr=1e-3))
        lr = Learner(c)
        lr.start_from('sc0')
        start = _start_actor([p.detach().clone() for p in lr.sac.actor.parameters()], lr)
        assert lr.sac.actor.trunk[0].weight[:, list(AROUND_RANGERS)].abs().max() == 0
        for i in range(60):
            lr.sac.update(_ranger_batch(0.8, seed=i))
        seen = _ranger_batch(0.8, seed=99)[0]
        removed = ranger_floor(c.airframe, 0.2).without_obstacles(seen)
        assert removed[:, list(AROUND_RANGERS)].abs().max() == 0   # level at 1 m: no floor
        with torch.no_grad():
            drift[free_space] = ((lr.sac.actor(seen) - start(seen)).abs().mean().item(),
                                 (lr.sac.actor(removed) - start(removed)).abs().mean().item())
    (plain_seen, _), (free_seen, free_removed) = drift[False], drift[True]
    assert free_seen > 4 * plain_seen and free_seen > 4 * free_removed, drift


def _front_obstacle_batch(seed):
    """A random batch, level at 1 m, whose front ranger reads 0.8 (an obstacle ~0.6 m ahead)
    and the other rangers nothing; position errors of 0.1-2.5 m (position_scale 1)."""
    from uav_agent.observation import AROUND_RANGERS, SLICES
    obs, act, rew, nxt, term = _batch(seed=seed)
    for o in (obs, nxt):
        _level(o)
        o[:, SLICES['UAV_Ultrasonic_Sensors']] = 0.0
        o[:, AROUND_RANGERS[0]] = 0.8
        size = 0.1 + 2.4 * o[:, 12:13].abs().clamp(max=1.0)     # from a body rate's draw
        o[:, 0:3] = o[:, 0:3] / o[:, 0:3].norm(dim=-1, keepdim=True) * size
    return obs, act, rew, nxt, term


def test_anchor_avoid_gain_teaches_the_actor_its_start_flown_with_the_avoidance():
    """sac.anchor_avoid_gain: the anchor's target is the start actor on the observation the
    reactive avoidance shows it (uav_agent.avoidance.ObservationShift). Trained on batches
    with an obstacle ahead, the actor moves from what its start does there to what its start
    does on the shifted observation; the plain anchor keeps it where it started. The config
    refuses it without an anchor, beside anchor_free_space, and without the rangers."""
    from uav_agent.avoidance import ObservationShift
    from uav_agent.config import agent_config_from_dict
    from uav_agent.errors import AgentConfigError
    from uav_agent.learner import Learner
    from uav_agent.sac import preset
    cfg = _sc1_config()
    teacher = ObservationShift(0.5, cfg.policy, cfg.observation, cfg.airframe)
    seen = _front_obstacle_batch(seed=99)[0]
    shown = teacher(seen)
    size, moved = seen[:, 0:3].norm(dim=-1), (shown[:, 0:3] - seen[:, 0:3]).norm(dim=-1)
    assert moved[size >= 1.5].min() > 0.2                  # the avoidance acts in full ...
    assert (moved[size <= 0.3] == 0).all() and (size <= 0.3).any()   # ... faded out near it
    mid = (size > 0.4) & (size < 1.4)
    assert mid.any() and (moved[mid] < moved[size >= 1.5].max()).all()
    gap = {}
    for gain in (0.0, 0.5):
        c = dataclasses.replace(cfg, sac=dataclasses.replace(
            cfg.sac, anchor_weight=1000.0, anchor_avoid_gain=gain, actor_delay_updates=0,
            lr=1e-3))
        lr = Learner(c)
        lr.start_from('sc0')
        start = _start_actor([p.detach().clone() for p in lr.sac.actor.parameters()], lr)
        for i in range(400):
            lr.sac.update(_front_obstacle_batch(seed=i))
        with torch.no_grad():
            now = lr.sac.actor(seen)
            gap[gain] = ((now - start(shown)).abs().mean().item(),
                         (now - start(seen)).abs().mean().item())
    with torch.no_grad():
        apart = (start(shown) - start(seen)).abs().mean().item()
    assert apart > 0.05, apart
    teacher_gap, moved = gap[0.5]
    assert teacher_gap < 0.6 * apart and moved > 0.5 * apart, (gap, apart)   # towards it
    assert gap[0.0][1] < 0.1 * apart, (gap, apart)                          # plain: held
    data = yaml.safe_load(SC1_CONFIG.read_text())
    data['sac']['anchor_avoid_gain'] = 0.5
    agent_config_from_dict(data)                       # SC1 has the rangers: accepted
    data['sac']['anchor_free_space'] = True
    with pytest.raises(AgentConfigError, match='does not combine'):
        agent_config_from_dict(data)
    data['sac']['anchor_free_space'] = False
    data['observation']['stage'] = 'SC0'
    with pytest.raises(AgentConfigError, match='sac.anchor_avoid_gain needs the rangers'):
        agent_config_from_dict(data)
    with pytest.raises(AgentConfigError, match='anchor_avoid_gain shapes the anchor: it needs'):
        preset('fast', anchor_avoid_gain=0.5)
    with pytest.raises(AgentConfigError, match='anchor_avoid_gain must be >= 0'):
        preset('fast', anchor_weight=1.0, anchor_avoid_gain=-0.5)
    data['observation']['stage'] = 'SC1'          # refused when the config is read, by name
    for section, key, value, message in (
            ('policy', 'avoid_fade', 0.2, 'anchor_avoid_gain: policy.avoid_fade must exceed'),
            ('policy', 'avoid_fade', 3.0, 'anchor_avoid_gain needs policy.avoid_fade'),
            ('observation', 'position_knee', 1.0, 'anchor_avoid_gain needs observation.posi')):
        bad = yaml.safe_load(yaml.safe_dump(data))
        bad.setdefault(section, {})[key] = value
        with pytest.raises(AgentConfigError, match=message):
            agent_config_from_dict(bad)
    with pytest.raises(AgentConfigError, match="variant 'thesis' has none"):
        preset('thesis', anchor_weight=1.0)


def _start_actor(params, learner):
    import copy
    actor = copy.deepcopy(learner.sac.actor)
    with torch.no_grad():
        for p, v in zip(actor.parameters(), params):
            p.copy_(v)
    return actor


@pytest.mark.ros
def test_trainer_sc2_stage_runs_the_encoder_in_lockstep_and_in_its_checks(spawn, tmp_path):
    """SC2 reads the image codes: its graph has both cameras and the encoder node, the trainer
    waits for the codes of every stamp, and its in-process checks run the same encoder in the
    loop (equal codes: checked on the bag below)."""
    out = _run_stage(spawn, tmp_path, 'sc2', steps=150, learning_starts=60, final=1)
    assert 'training SC2' in out and 'in-process checks run the encoder in the loop' in out
    assert 'started from sc1 (SC1' in out        # the curriculum's chain: sc0 -> sc1 -> SC2
    assert 'final test (last actor): survived' in out
    graph = load_launch(tmp_path / 'runs' / 'sc2' / 'graph.yaml')
    assert {n.executable for n in graph.nodes} == {'sim_node', 'encoder_node', 'recorder'}
    enc, = [n for n in graph.nodes if n.executable == 'encoder_node']
    assert {'mode': 'lockstep', 'online_training': 'false'}.items() <= _params(enc).items()
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    counts, nonzero, by_stamp = {}, 0, {}
    bag, = (tmp_path / 'bags' / 'sc2').glob('*.mcap')
    names = ['/uav/encoder/codes', '/uav/camera/front/image_raw', '/uav/camera/floor/image_raw']
    with open(bag, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(topics=names):
            stamp = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
            by_stamp.setdefault(stamp, {})[channel.topic] = msg
            if channel.topic == names[0]:
                nonzero += any(v != 0 for v in msg.front) or any(v != 0 for v in msg.floor)
    # the in-process encoder (evaluate, in-process training) gives the node's numbers
    from uav_agent.codes import InProcessEncoder
    from uav_common.state import StepState
    encoder, compared = InProcessEncoder(), 0
    for stamp, msgs in sorted(by_stamp.items())[:20]:
        if len(msgs) < 3:
            continue
        img = {t: np.frombuffer(bytes(m.data), np.uint8).reshape(m.height, m.width, 3)
               for t, m in msgs.items() if t != names[0]}
        state = encoder(StepState(image_front=img[names[1]], image_floor=img[names[2]]))
        codes = msgs[names[0]]
        np.testing.assert_allclose(state.code_front, codes.front, atol=1e-6)
        np.testing.assert_allclose(state.code_floor, codes.floor, atol=1e-6)
        assert state.code_loss == pytest.approx((codes.front_loss + codes.floor_loss) / 2,
                                                abs=1e-6)
        compared += 1
    assert compared >= 10
    with open(bag, 'rb') as f:
        for _, channel, _ in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts.get('/uav/encoder/codes', 0) >= 150 and nonzero >= 150
    assert counts.get('/uav/camera/front/image_raw', 0) >= 150


@pytest.mark.ros
@pytest.mark.parametrize('stage', ['sc2', 'sc3'])
def test_trainer_teacher_configs_run_their_stage_with_the_avoidance_teacher(
        spawn, tmp_path, stage):
    """``config/trainer_sc2_teacher.yaml`` and ``trainer_sc3_teacher.yaml`` (docs/curriculum.md,
    "SC2 and SC3"): through the stage's graph from its packaged actor, the anchor's teacher built
    (sac.anchor_avoid_gain 0.5, w = 100); with the critics' warm-up cut to 0 the actor updates
    run and move the actor off its start. (That the teacher's anchor pulls the actor towards
    the avoidance's actions: test_anchor_avoid_gain_teaches_the_actor_... above.)"""
    from uav_agent import checkpoint
    from uav_agent.avoidance import ObservationShift
    from uav_agent.learner import Learner
    name = f'{stage}_teacher'
    out = _run_stage(spawn, tmp_path, name, steps=150, learning_starts=60, final=1,
                     actor_delay_updates=0)
    assert f'started from {stage} ({stage.upper()}' in out
    assert f'training {stage.upper()}' in out
    run = tmp_path / 'runs' / name
    saved = json.loads((run / 'config.json').read_text())
    saved = saved.get('config', saved)
    assert saved['sac']['anchor_avoid_gain'] == 0.5 and saved['sac']['anchor_weight'] == 100.0
    learner, _ = checkpoint.load_trainer(run / 'trainer.pt', Learner)
    assert isinstance(learner.sac._teacher, ObservationShift)
    assert learner.sac.updates > learner.sac.config.actor_delay_updates
    start, _, _, _ = checkpoint.load_actor(stage)
    moved = max((a - b).abs().max().item() for a, b in
                zip(learner.sac.actor.parameters(), start.parameters()))
    assert moved > 1e-4, moved           # the online actor took anchored steps off its start
    assert all(torch.isfinite(p).all() for p in learner.sac.actor.parameters())


@pytest.mark.ros
def test_trainer_sc1_recovery_config_runs_from_sc1_with_the_tilt_release(spawn, tmp_path):
    """``config/trainer_sc1_recovery.yaml`` (docs/curriculum.md, SC1): through SC1's graph from the
    packaged sc1 and its critics, the anchor gated by the tilt (30 deg) and failed starts
    retried; with the critics' warm-up cut to 0 the actor updates run."""
    from uav_agent import checkpoint
    from uav_agent.learner import Learner
    out = _run_stage(spawn, tmp_path, 'sc1_recovery', steps=150, learning_starts=60, final=1,
                     actor_delay_updates=0)
    assert 'started from sc1 (SC1' in out and 'training SC1' in out
    run = tmp_path / 'runs' / 'sc1_recovery'
    saved = json.loads((run / 'config.json').read_text())
    saved = saved.get('config', saved)
    assert saved['sac']['anchor_release_tilt'] == 30.0 and saved['sac']['anchor_weight'] == 10.0
    assert saved['trainer']['retry_failed'] == 0.75
    learner, _ = checkpoint.load_trainer(run / 'trainer.pt', Learner)
    assert learner.sac.config.anchor_release_tilt == 30.0 and learner.sac.anchor is not None
    assert learner.sac.updates > 0


def test_dropped_groups_are_folded_into_the_first_layer_biases(tmp_path):
    """SC2 -> SC3 drops the image codes: at their mean over the source's replay, the new
    networks compute exactly what the old ones did with those inputs live."""
    from uav_agent import checkpoint
    from uav_agent.config import agent_config_from_dict
    from uav_agent.learner import Learner
    from uav_agent.observation import stage_mask

    def cfg(stage):
        return agent_config_from_dict({'seed': 3, 'observation': {'stage': stage},
                                       'sac': {'critic_layer_norm': True}})
    old = Learner(cfg('SC2'))
    g = torch.Generator().manual_seed(5)
    for _ in range(5):
        old.sac.update(_batch(64))
    rng = np.random.default_rng(0)
    for _ in range(300):
        o = rng.normal(size=54).astype(np.float32) * stage_mask('SC2') + 0.7
        old.buffer.add(o, rng.uniform(-1, 1, 4), 0.0, o, False, False)
    path = checkpoint.save_trainer(tmp_path / 'sc2.pt', old)
    new = Learner(cfg('SC3'))
    text = new.start_from(path)
    dropped = stage_mask('SC2') & ~stage_mask('SC3')
    assert f'{int(dropped.sum())} dropped ({int(dropped.sum())} folded into the biases)' in text
    mean = torch.from_numpy(old.buffer.obs_mean().astype(np.float32))
    obs = torch.randn(16, 54, generator=g) * torch.from_numpy(stage_mask('SC3')).float()
    obs_old = obs.clone()
    obs_old[:, torch.from_numpy(dropped)] = mean[torch.from_numpy(dropped)]
    act = torch.rand(16, 4, generator=g) * 2 - 1
    with torch.no_grad():
        assert torch.allclose(new.sac.actor(obs), old.sac.actor(obs_old), atol=1e-5)
        for name in ('q', 'q_target'):
            assert torch.allclose(getattr(new.sac, name)(torch.cat([obs, act], -1)),
                                  getattr(old.sac, name)(torch.cat([obs_old, act], -1)),
                                  atol=1e-4), name


def test_evaluate_runs_the_encoder_in_the_loop_for_a_stage_that_reads_codes(
        tmp_path, monkeypatch):
    """An SC2 actor (it reads the image codes) evaluated in-process: cameras on, the shipped
    encoder fills the codes every step (they are not zero), the report says so."""
    from uav_agent import checkpoint
    from uav_agent.config import agent_config_from_dict
    from uav_agent.evaluation.cli import main as evaluate
    from uav_agent.evaluation import protocol
    from uav_agent.learner import Learner
    data = yaml.safe_load((ROOT / 'config' / 'trainer_sc2.yaml').read_text())
    data['trainer']['init_from'] = 'sc0'
    cfg = agent_config_from_dict(data)
    learner = Learner(cfg)
    learner.start_from('sc0')
    path = checkpoint.save_actor(tmp_path / 'sc2.pt', learner.sac.policy, cfg,
                                 learner.pwm_map.params)
    seen = []
    real = protocol.ActorPolicy.act

    def spy(self, state):
        seen.append(None if state.code_front is None else np.array(state.code_front))
        return real(self, state)
    monkeypatch.setattr(protocol.ActorPolicy, 'act', spy)
    assert evaluate(['--policy', str(path), '--scenario', 'SC2', '--episodes', '2',
                     '--limit', '1', '--out', str(tmp_path / 'ev')]) == 0
    assert seen and all(c is not None and c.shape == (4,) for c in seen)
    assert any(np.any(c != 0) for c in seen)
    assert 'in-process World + encoder' in (tmp_path / 'ev' / 'report.md').read_text()


@contextlib.contextmanager
def _train_script(tmp_path, config, prefix, timeout, make_args=None, **trainer):
    """Run scripts/train.sh (what ``make train`` runs) on ``config`` with a small learner and
    the ``trainer`` overrides; yield (run name, its output), then remove its run and bag.
    ``make_args``: through ``make train RUN=.. ARGS="-p config:=.. <make_args>"`` instead."""
    import shutil
    import subprocess
    import uuid
    cfg = yaml.safe_load(config.read_text())
    cfg['sac'].update(learning_starts=100, batch_size=32)
    cfg['trainer'].update(time_budget_s=0, eval_starts=2, final_eval_starts=2,
                          log_every_s=1.0, **trainer)
    path = tmp_path / config.name
    path.write_text(yaml.safe_dump(cfg))
    run = f'{prefix}-{uuid.uuid4().hex[:8]}'
    try:
        argv = ['bash', str(ROOT / 'scripts' / 'train.sh'), '-p', f'config:={path}']
        if make_args is not None:
            argv = ['make', '-s', 'train', f'RUN={run}', f'ARGS=-p config:={path} {make_args}']
        res = subprocess.run(argv, env=dict(os.environ, RUN=run), cwd=ROOT,
                             capture_output=True, text=True, timeout=timeout)
        out = res.stdout + res.stderr
        assert res.returncode == 0, out[-4000:]
        assert f'[train] run {run} finished' in out
        yield run, out
    finally:
        shutil.rmtree(ROOT / 'runs' / run, ignore_errors=True)
        shutil.rmtree(ROOT / 'bags' / run, ignore_errors=True)


@pytest.mark.ros
def test_make_train_script_runs_a_stage_and_writes_its_report(tmp_path):
    """scripts/train.sh (what ``make train`` runs) with a stage config: it trains, then writes
    the report on the stage's protocol (100 seeded SC1 episodes) and the learning curve."""
    with _train_script(tmp_path, SC1_CONFIG, 'pytest-train', 400, total_steps=600,
                       eval_every_steps=300) as (run, out):
        assert f'runs/{run}/report/report.md (100 seeded SC1 episodes)' in out
        report = (ROOT / 'runs' / run / 'report' / 'report.md').read_text()
        assert '100 episodes' in report and 'SC1' in report
        assert (ROOT / 'runs' / run / 'learning_curve.png').stat().st_size > 10_000
        assert list((ROOT / 'bags' / run).glob('*.mcap'))


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(600)       # 300 steps, then 316 report episodes
def test_make_train_script_on_sc0_reports_the_corners_and_fresh_starts(tmp_path):
    """``make train RUN=.. ARGS="-p config:=.. -p seed:=3"`` with the main job's config
    (config/trainer_sc0.yaml, cut to 300 steps): the Makefile hands RUN and ARGS on (the
    trainer's seed 3, not the config's 1), the SC0 branch of the report, the 216 corner starts
    and 100 fresh continuous starts, each a report, and the lines the README's quick start
    shows."""
    with _train_script(tmp_path, ROOT / 'config' / 'trainer_sc0.yaml', 'pytest-sc0', 560,
                       make_args='-p seed:=3', total_steps=300, eval_every_steps=0,
                       final_continuous_starts=0) as (run, out):
        assert 'with preset fast (seed 3)' in out, out[-3000:]
        assert json.loads((ROOT / 'runs' / run / 'config.json').read_text())['seed'] == 3
        report = ROOT / 'runs' / run / 'report'
        assert f'runs/{run}/report/report.md (216 corners), runs/{run}/report/continuous/' \
            'report.md (100 fresh starts)' in out
        assert json.loads((report / 'metrics.json').read_text())['summary']['episodes'] == 216
        assert json.loads((report / 'continuous' / 'metrics.json').read_text())[
            'summary']['episodes'] == 100
        assert f'resume: make train RUN={run}' in out
        assert (ROOT / 'runs' / run / 'learning_curve.png').stat().st_size > 10_000
        assert list((ROOT / 'bags' / run).glob('*.mcap'))


@pytest.mark.ros
def test_trainer_sc3_stage_starts_from_sc2_folding_the_image_groups(spawn, tmp_path):
    """SC3 (walking people, no images in Table 5.1) from the packaged sc2: the 17 image and
    loss values it drops are folded into the biases; its graph runs no cameras or encoder."""
    out = _run_stage(spawn, tmp_path, 'sc3', steps=150, learning_starts=60, final=1)
    assert 'started from sc2 (SC2' in out and '17 dropped (17 folded into the biases)' in out
    assert 'training SC3' in out and 'final test (last actor): survived' in out
    graph = load_launch(tmp_path / 'runs' / 'sc3' / 'graph.yaml')
    assert {n.executable for n in graph.nodes} == {'sim_node', 'recorder'}
    sim, = [n for n in graph.nodes if n.package == 'uav_sim']
    assert {'rangers': 'true', 'cameras': 'false', 'scenario': 'SC3'}.items() <= \
        _params(sim).items()


@pytest.mark.ros
def test_make_train_script_still_reports_when_the_trainer_is_stopped(tmp_path):
    """SIGTERM to the trainer of ``make train`` (docker, CI, ``timeout``): it checkpoints and
    exits 0, and the script still writes the report of the last actor it saved."""
    import shutil
    import signal
    import subprocess
    import time
    import uuid
    from test_agent_trainer import _descendants
    cfg = yaml.safe_load(SC1_CONFIG.read_text())
    cfg['sac'].update(learning_starts=100, batch_size=32)
    cfg['trainer'].update(total_steps=100000, time_budget_s=0, eval_every_steps=0,
                          eval_starts=2, final_eval_starts=2, log_every_s=0.5)
    path = tmp_path / 'trainer_sc1.yaml'
    path.write_text(yaml.safe_dump(cfg))
    run = f'pytest-stop-{uuid.uuid4().hex[:8]}'
    log = open(tmp_path / 'train.log', 'w+')
    proc = subprocess.Popen(['bash', str(ROOT / 'scripts' / 'train.sh'), '-p',
                             f'config:={path}'], env=dict(os.environ, RUN=run), stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while (tmp_path / 'train.log').read_text().count('steps/s') < 4:
            assert time.monotonic() < deadline and proc.poll() is None, \
                (tmp_path / 'train.log').read_text()[-3000:]
            time.sleep(0.3)
        trainer = [p for p, cmd in _descendants(proc.pid).items()
                   if 'uav_agent/trainer' in cmd and 'python' in cmd]
        assert trainer, _descendants(proc.pid)
        os.kill(trainer[0], signal.SIGTERM)
        assert proc.wait(timeout=300) == 0, (tmp_path / 'train.log').read_text()[-3000:]
        out = (tmp_path / 'train.log').read_text()
        assert 'training finished (stopped by SIGTERM)' in out
        assert f'[train] run {run} finished' in out
        assert (ROOT / 'runs' / run / 'report' / 'report.md').is_file()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        log.close()
        shutil.rmtree(ROOT / 'runs' / run, ignore_errors=True)
        shutil.rmtree(ROOT / 'bags' / run, ignore_errors=True)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(900)       # six stages of 200 steps, each with its graph and report
def test_make_curriculum_chains_sc1_sc2_sc3_from_sc0_and_resumes_by_skipping_done_stages():
    """scripts/curriculum.sh (what ``make curriculum`` runs), every stage cut to 200 steps: SC1
    starts from the packaged sc0, SC2 from SC1's last actor, SC3 from SC2's, each through its
    own graph with its run, bag and report; then the curve over the stages. The same command
    again finds every stage done and skips it. With TEACHER=1 on those runs it stops before
    training (SC3 started from SC2, not from the teacher stage); with SC3 removed it trains the
    SC2 teacher stage from SC2, SC3 from it and the SC3 teacher stage from SC3."""
    import shutil
    import subprocess
    import uuid
    run = f'pytest-cur-{uuid.uuid4().hex[:8]}'
    argv = ['bash', str(ROOT / 'scripts' / 'curriculum.sh'), '-p', 'total_steps:=200', '-p',
            'time_budget_s:=0', '-p', 'eval_every_steps:=0', '-p', 'final_eval_starts:=2',
            '-p', 'eval_starts:=2']
    env = dict(os.environ, RUN=run, REPORT_EPISODES='2')
    runs = {s: ROOT / 'runs' / f'{run}-{s}' for s in ('sc1', 'sc2', 'sc3', 'sc2t', 'sc3t')}

    def check_stage(stage, start, previous):
        path = runs[stage]
        cfg = json.loads((path / 'config.json').read_text())
        scenario = stage[:3].upper()
        assert cfg['scenario'] == scenario and cfg['observation']['stage'] == scenario
        assert cfg['trainer']['init_from'] == start
        assert (cfg['sac']['anchor_avoid_gain'] > 0) == stage.endswith('t')
        final = json.loads((path / 'final_eval.json').read_text())
        assert final['last']['env_steps'] == 200 and final['last']['episodes'] == 2
        assert (path / 'report' / 'report.md').is_file()
        assert list((ROOT / 'bags' / path.name).glob('*.mcap'))
        if previous is None:       # the config flies no previous-stage check
            assert not (path / 'previous_checks.csv').exists()
            return
        prev = list(csv.DictReader(open(path / 'previous_checks.csv')))    # the switch
        assert [(r['env_steps'], r['scenario'], r['episodes']) for r in prev] == [
            ('0', previous, '2')]

    try:
        res = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=900)
        out = res.stdout + res.stderr
        assert res.returncode == 0, out[-5000:]
        starts = {'sc1': 'sc0', 'sc2': f'runs/{run}-sc1/actor.pt',
                  'sc3': f'runs/{run}-sc2/actor.pt'}
        for stage in ('sc1', 'sc2', 'sc3'):
            check_stage(stage, starts[stage], f'SC{int(stage[2]) - 1}')
            assert f'started from {starts[stage]} (' in out
        assert 'started from sc0 (SC0' in out and 'started from ' \
            f'runs/{run}-sc1/actor.pt (SC1' in out and f'runs/{run}-sc2/actor.pt (SC2' in out
        assert '17 dropped (17 folded into the biases)' in out      # SC3 drops the images
        assert f'[curriculum] {run} finished' in out
        assert out.count(', SPL ') >= 3
        assert (ROOT / 'runs' / f'{run}-curriculum.png').stat().st_size > 20_000
        assert (ROOT / 'runs' / f'{run}-no-collapse.png').stat().st_size > 10_000
        again = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300)
        out2 = again.stdout + again.stderr
        assert again.returncode == 0, out2[-3000:]
        for stage in ('SC1', 'SC2', 'SC3'):
            assert f'[curriculum] stage {stage} is done' in out2
        assert 'make train RUN=' not in out2 and 'training finished' not in out2

        teacher = dict(env, TEACHER='1')        # SC3 started from SC2: refused up front
        mixed = subprocess.run(argv, env=teacher, capture_output=True, text=True, timeout=120)
        out3 = mixed.stdout + mixed.stderr
        assert mixed.returncode == 2, out3[-3000:]
        assert f'runs/{run}-sc3 was started from runs/{run}-sc2/actor.pt, and this ' \
            f'chain starts stage SC3 from runs/{run}-sc2t/actor.pt' in out3
        assert 'make train RUN=' not in out3 and not runs['sc2t'].exists()
        bad = subprocess.run(argv, env=dict(env, TEACHER='yes'), capture_output=True,
                             text=True, timeout=60)
        assert bad.returncode == 2 and "TEACHER must be 0 or 1, got 'yes'" in bad.stderr

        shutil.rmtree(runs['sc3'])
        full = subprocess.run(argv, env=teacher, capture_output=True, text=True, timeout=900)
        out4 = full.stdout + full.stderr
        assert full.returncode == 0, out4[-5000:]
        for stage in ('SC1', 'SC2'):
            assert f'[curriculum] stage {stage} is done' in out4
        for stage, start, previous in (('sc2t', 'sc2', 'SC2'), ('sc3', 'sc2t', 'SC2'),
                                       ('sc3t', 'sc3', None)):
            check_stage(stage, f'runs/{run}-{start}/actor.pt', previous)
            assert f'[curriculum] stage {stage[:3].upper()}{" teacher" * (len(stage) > 3)}: ' \
                f'make train RUN={run}-{stage} from runs/{run}-{start}/actor.pt' in out4
        assert f'runs/{run}-sc2t/actor.pt (SC2' in out4 and \
            '17 dropped (17 folded into the biases)' in out4
        assert out4.count(', SPL ') >= 5
    finally:
        for path in runs.values():
            shutil.rmtree(path, ignore_errors=True)
            shutil.rmtree(ROOT / 'bags' / path.name, ignore_errors=True)
        (ROOT / 'runs' / f'{run}-curriculum.png').unlink(missing_ok=True)
        (ROOT / 'runs' / f'{run}-no-collapse.png').unlink(missing_ok=True)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_curriculum_stopped_by_ctrl_c_names_the_resume_and_the_same_command_resumes_it():
    """README, "Curriculum": Ctrl-C (SIGINT to the command's process group) during SC1 stops
    the curriculum with code 1 and the command that resumes it, with no final test written (so
    the stage is not taken for done); the same command then resumes SC1 from its checkpoint
    (the trainer's "resumed from ...: N steps", N > 0) instead of starting it afresh."""
    import re
    import shutil
    import signal
    import subprocess
    import time
    import uuid
    run = f'pytest-curstop-{uuid.uuid4().hex[:8]}'
    stage = ROOT / 'runs' / f'{run}-sc1'
    argv = ['bash', str(ROOT / 'scripts' / 'curriculum.sh'), '-p', 'total_steps:=100000', '-p',
            'time_budget_s:=0', '-p', 'eval_every_steps:=0', '-p', 'final_eval_starts:=2',
            '-p', 'eval_starts:=2', '-p', 'log_every_s:=1']
    env = dict(os.environ, RUN=run, REPORT_EPISODES='2')
    progress = re.compile(r'steps [1-9]\d* \| \d+ steps/s')

    def training():
        return bool(progress.search((stage.parent / f'{run}.log').read_text()))

    def start_and_interrupt(until):
        log = open(stage.parent / f'{run}.log', 'w')
        proc = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT,
                                start_new_session=True)
        try:
            deadline = time.monotonic() + 300
            while not until() and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.5)
            assert proc.poll() is None, (stage.parent / f'{run}.log').read_text()[-3000:]
            os.killpg(proc.pid, signal.SIGINT)          # what Ctrl-C in a terminal sends
            proc.wait(timeout=240)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
            log.close()
        return proc.returncode, (stage.parent / f'{run}.log').read_text()

    try:
        rc, out = start_and_interrupt(training)       # the trainer saves as it stops
        assert rc == 1, out[-3000:]
        assert (stage / 'trainer.pt').is_file() and not (stage / 'final_eval.json').exists()
        assert '[curriculum] stage SC1 stopped before its budget ended (trainer code ' in out
        assert f'the same command resumes it (make curriculum RUN={run})' in out
        assert 'stage SC2' not in out
        rc, out = start_and_interrupt(training)
        m = re.search(r'resumed from (\S+): (\d+) steps', out)
        assert m and m.group(1).endswith(f'{run}-sc1/trainer.pt') and int(m.group(2)) > 0, \
            out[-3000:]
        assert rc == 1 and 'stage SC1 stopped before its budget ended' in out, out[-3000:]
    finally:
        shutil.rmtree(stage, ignore_errors=True)
        shutil.rmtree(ROOT / 'bags' / stage.name, ignore_errors=True)
        (stage.parent / f'{run}.log').unlink(missing_ok=True)


@pytest.mark.ros
def test_make_curriculum_names_a_refused_stage_and_how_to_run_it_again():
    """``make curriculum TEACHER=1`` (the Makefile passes RUN, TEACHER and ARGS on): a stage
    whose trainer refuses its input (here a parameter out of range) stops the curriculum with
    code 2, the trainer's error and the command to run once fixed; nothing is trained and no
    later stage starts."""
    import subprocess
    import uuid
    run = f'pytest-curbad-{uuid.uuid4().hex[:8]}'
    res = subprocess.run(['make', '-s', 'curriculum', f'RUN={run}', 'TEACHER=1',
                          'ARGS=-p total_steps:=-5'], cwd=ROOT, capture_output=True,
                         text=True, timeout=180)
    out = res.stdout + res.stderr
    assert res.returncode == 2, out[-3000:]
    assert 'Parameter total_steps out of range' in out
    assert '[curriculum] stage SC1 was refused (trainer code 2, the error above): fix it, then ' \
        f'the same command runs it (make curriculum RUN={run} TEACHER=1)' in out
    assert 'stage SC2' not in out and not list((ROOT / 'runs').glob(f'{run}*'))


@pytest.mark.ros
def test_make_curriculum_without_run_names_its_stages_curriculum_sc1_and_on():
    """``make curriculum`` without ``RUN=`` (README: "``RUN=name``, default ``curriculum``"):
    the stages are ``curriculum-sc1``.., which the first stage's command line and the hint of a
    refused stage name; refused here by a parameter out of range, so nothing is written."""
    import subprocess
    if list((ROOT / 'runs').glob('curriculum-*')):
        pytest.skip('runs/curriculum-* exist here (a real curriculum): not touched')
    res = subprocess.run(['make', '-s', 'curriculum', 'ARGS=-p total_steps:=-5'], cwd=ROOT,
                         capture_output=True, text=True, timeout=180,
                         env={k: v for k, v in os.environ.items() if k not in ('RUN', 'TEACHER')})
    out = res.stdout + res.stderr
    assert res.returncode == 2, out[-3000:]
    assert '[curriculum] stage SC1: make train RUN=curriculum-sc1 from the packaged sc0' in out
    assert '(make curriculum RUN=curriculum)' in out
    assert not list((ROOT / 'runs').glob('curriculum-*'))
