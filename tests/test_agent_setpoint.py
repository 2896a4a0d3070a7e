"""The set-point integrator of the deterministic policy (``uav_agent.setpoint``): the rule on
synthetic states, its config, and the packaged ``sc0`` flown with it in PyBullet, through
``evaluate`` and the ``policy`` node."""
import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from uav_agent.errors import AgentConfigError
from uav_agent.setpoint import MAX_DT_S, PolicyConfig, SetpointIntegrator
from uav_common.state import StepState

TARGET = np.array([0.0, 0.0, 1.7])


def _state(position, stamp_ns, target=TARGET):
    return StepState(stamp_ns=int(stamp_ns), position=np.asarray(position, dtype=float),
                     target=np.asarray(target, dtype=float))


def _fly(integrator, steps, dt=0.05, offset=(0.1, -0.05, -0.2), start=(0.3, 0.2, 1.5)):
    """A stand-in closed loop: the 'policy' settles at (seen target + offset), first order."""
    pos = np.array(start, dtype=float)
    integrator.reset()
    for k in range(steps):
        seen = integrator.shift(_state(pos, k * dt * 1e9)).target
        pos += 0.2 * ((seen + np.asarray(offset)) - pos)
    return pos


def test_the_integrator_cancels_a_constant_offset_that_the_raw_policy_keeps():
    raw = _fly(SetpointIntegrator(PolicyConfig()), 400)
    assert np.allclose(raw, TARGET + (0.1, -0.05, -0.2), atol=1e-6)   # off: the offset stays
    held = _fly(SetpointIntegrator(PolicyConfig(integral_gain=0.5)), 400)
    assert np.linalg.norm(held - TARGET) < 1e-3


def test_the_integrator_is_bounded_runs_only_near_the_target_and_resets():
    cfg = PolicyConfig(integral_gain=2.0, integral_radius=0.5, integral_limit=0.1)
    integ = SetpointIntegrator(cfg)
    integ.reset()
    far = [1.0, 0.0, 1.7]                        # 1 m away: outside the radius
    for k in range(20):
        out = integ.shift(_state(far, k * 5e7))
    assert np.all(integ.offset == 0.0) and np.array_equal(out.target, TARGET)
    near = [0.0, 0.0, 1.4]                       # 0.3 m low, for 10 s
    for k in range(20, 220):
        out = integ.shift(_state(near, k * 5e7))
    assert integ.offset[2] == pytest.approx(0.1) and integ.offset[0] == 0.0   # the limit
    assert out.target[2] == pytest.approx(1.8) and out is not None
    # a new target: the shift says nothing about it
    out = integ.shift(_state(near, 221 * 5e7, target=[1.0, 1.0, 1.5]))
    assert np.all(integ.offset == 0.0) and np.array_equal(out.target, [1.0, 1.0, 1.5])
    integ.shift(_state([1.0, 1.0, 1.3], 222 * 5e7, target=[1.0, 1.0, 1.5]))
    assert integ.offset[2] > 0.0
    integ.reset()
    assert np.all(integ.offset == 0.0)


def test_the_integrator_integrates_over_sim_time_not_over_calls():
    """100 Hz real-time steps integrate as much per second as 20 Hz lock-step; a gap counts
    as MAX_DT_S; states without stamps use the nominal period."""
    cfg = PolicyConfig(integral_gain=0.1)
    low = [0.0, 0.0, 1.6]
    fast, slow = SetpointIntegrator(cfg), SetpointIntegrator(cfg)
    for k in range(101):
        fast.shift(_state(low, k * 1e7))
    for k in range(21):
        slow.shift(_state(low, k * 5e7))
    assert fast.offset[2] == pytest.approx(0.01) and slow.offset[2] == pytest.approx(0.01)
    gap = SetpointIntegrator(cfg)
    gap.shift(_state(low, 1e9))
    gap.shift(_state(low, 11e9))                  # 10 s without a step
    assert gap.offset[2] == pytest.approx(0.1 * 0.1 * MAX_DT_S)
    unstamped = SetpointIntegrator(cfg, dt=0.05)
    for _ in range(21):
        unstamped.shift(_state(low, 0))
    assert unstamped.offset[2] == pytest.approx(0.01)


def test_policy_config_refuses_bad_values_and_travels_in_the_agent_config(tmp_path):
    from uav_agent.config import agent_config_from_dict, from_json, load_agent_config, to_json
    with pytest.raises(AgentConfigError, match=r'policy.integral_gain: expected a finite'):
        agent_config_from_dict({'policy': {'integral_gain': -0.5}}, 'x.yaml')
    with pytest.raises(AgentConfigError, match=r'policy.integral_gian: unknown key'):
        agent_config_from_dict({'policy': {'integral_gian': 0.5}}, 'x.yaml')
    with pytest.raises(AgentConfigError, match=r'policy.integral_limit: expected a number'):
        agent_config_from_dict({'policy': {'integral_limit': 'big'}}, 'x.yaml')
    cfg = load_agent_config(ROOT / 'config' / 'trainer_sc0.yaml')
    assert cfg.policy.integral_gain == 0.5              # the main job flies it
    assert from_json(to_json(cfg)).policy == cfg.policy
    old = json.loads(to_json(cfg))
    del old['policy']                                   # a checkpoint written before it
    assert from_json(json.dumps(old)).policy.integral_gain == 0.0


def _fresh_starts(policy, n):
    from uav_agent.evaluation import metrics, protocol
    from uav_sim.world import World, WorldConfig
    world = World(WorldConfig(scenario='SC0', airframe=policy.config.airframe, rangers=False))
    specs = protocol.build_protocol(protocol.ProtocolConfig(corners=False, continuous=n))
    trajs = protocol.run_in_process(policy, specs, world, policy.config.task)
    world.close()
    return metrics.evaluate_episodes(trajs)[1]


def test_the_packaged_actor_with_the_integrator_hovers_on_the_target_in_pybullet():
    """The raw sc0 settles at its learnt fixed point ~5 cm off; the integrator removes it."""
    from uav_agent.evaluation import protocol
    raw = _fresh_starts(protocol.ActorPolicy('sc0', integral_gain=0.0), 8)
    held = _fresh_starts(protocol.ActorPolicy('sc0', integral_gain=0.5), 8)
    assert raw.rates['survival_rate'] == 1.0 and held.rates['survival_rate'] == 1.0
    assert raw.mean['ss_error'] > 0.03
    assert held.mean['ss_error'] < 0.01 and held.mean['mean_distance'] < raw.mean['mean_distance']


def test_the_trainer_check_flies_the_configs_integrator():
    """``protocol.evaluate`` (the trainer's checks and final test) takes the PolicyConfig."""
    from uav_agent.evaluation import protocol
    from uav_agent.loop import continuous_starts, WorldStepper
    from uav_sim.world import World, WorldConfig
    actor = protocol.ActorPolicy('sc0', integral_gain=0.0)
    world = World(WorldConfig(scenario='SC0', airframe=actor.config.airframe, rangers=False))
    starts = continuous_starts(4, 2024)
    stepper = WorldStepper(world)
    res = {g: protocol.evaluate(actor._forward, stepper, actor.task, actor.pwm_map, starts,
                                PolicyConfig(integral_gain=g)) for g in (0.0, 0.5)}
    world.close()
    assert res[0.0].survived == res[0.5].survived == 4
    assert res[0.5].ss_error < 0.01 < res[0.0].ss_error


def test_evaluate_cli_integral_gain_option(tmp_path):
    def run(*extra):
        return subprocess.run([sys.executable, '-m', 'uav_agent.evaluation.cli', '--policy',
                               'sc0', '--no-corners', '--continuous', '3',
                               '--out', str(tmp_path / 'r'), *extra],
                              capture_output=True, text=True, timeout=240)
    res = run('--integral-gain', '0.5')
    assert res.returncode == 0, res.stderr[-2000:]
    assert 'set-point integrator 0.5/s' in (tmp_path / 'r' / 'report.md').read_text()
    raw = run('--integral-gain', '0')
    assert raw.returncode == 0, raw.stderr[-2000:]
    assert 'integrator' not in (tmp_path / 'r' / 'report.md').read_text()
    bad = run('--integral-gain', '-2')
    assert bad.returncode == 2 and 'policy.integral_gain' in bad.stderr
    assert 'Traceback' not in bad.stderr


@pytest.mark.ros
def test_policy_node_integral_gain_parameter(spawn):
    sim = spawn([str(ROOT / 'install/uav_sim/lib/uav_sim/sim_node'), '--ros-args', '-r',
                 '__ns:=/uav', '-p', 'rangers:=false'])
    sim.wait_line('sim ready', timeout=60)
    policy = spawn([str(ROOT / 'install/uav_agent/lib/uav_agent/policy'), '--ros-args', '-r',
                    '__ns:=/uav', '-p', 'checkpoint:=sc0', '-p', 'episodes:=1',
                    '-p', 'integral_gain:=0.7'])
    assert policy.wait(timeout=120) == 0, policy.output[-3000:]
    assert 'set-point integrator 0.7/s' in policy.output
    bad = spawn([str(ROOT / 'install/uav_agent/lib/uav_agent/policy'), '--ros-args', '-r',
                 '__ns:=/uav', '-p', 'checkpoint:=sc0', '-p', 'integral_gain:=-3.0'])
    assert bad.wait(timeout=60) != 0
    assert 'integral_gain' in bad.output and 'Traceback' not in bad.output


@pytest.mark.ros
def test_policy_node_avoid_gain_parameter_flies_the_avoidance(spawn):
    """``policy -p avoid_gain:=G`` (config/policy.yaml): the node flies the checkpoint with the
    reactive avoidance (uav_agent.avoidance). sc1 among SC2's obstacles flies the same seeded
    episode otherwise than with ``avoid_gain:=0.0``; a negative gain other than -1 (the
    checkpoint's), or between -1 and 0, is refused by name."""
    import re
    sim = spawn([str(ROOT / 'install/uav_sim/lib/uav_sim/sim_node'), '--ros-args', '-r',
                 '__ns:=/uav', '-p', 'scenario:=SC2', '-p', 'rangers:=true'])
    sim.wait_line('sim ready', timeout=60)
    lines = {}
    for gain in ('0.0', '0.5'):
        policy = spawn([str(ROOT / 'install/uav_agent/lib/uav_agent/policy'), '--ros-args',
                        '-r', '__ns:=/uav', '-p', 'checkpoint:=sc1', '-p', 'episodes:=1',
                        '-p', 'seed:=7', '-p', f'avoid_gain:={gain}'])
        assert policy.wait(timeout=120) == 0, policy.output[-3000:]
        lines[gain] = re.search(r'episode 1: .*', policy.output).group(0)
        assert ('reactive avoidance 0.5 m' if gain == '0.5' else 'reactive avoidance off') \
            in policy.output
    assert lines['0.0'] != lines['0.5'], lines
    for value in ('-3.0', '-0.5'):
        bad = spawn([str(ROOT / 'install/uav_agent/lib/uav_agent/policy'), '--ros-args', '-r',
                     '__ns:=/uav', '-p', 'checkpoint:=sc1', '-p', f'avoid_gain:={value}'])
        assert bad.wait(timeout=60) != 0
        assert 'avoid_gain' in bad.output and 'Traceback' not in bad.output
