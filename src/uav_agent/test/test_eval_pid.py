"""PID baseline: survives corner starts of the thesis airframe in the real PyBullet World."""
import subprocess
import sys

import numpy as np
import pytest

from uav_agent.evaluation import metrics as M
from uav_agent.evaluation import protocol as P
from uav_agent.evaluation.pid import load_pid_config, PidConfig, PidConfigError, PidController
from uav_agent.task import TaskConfig
from uav_common.state import StepState
from uav_sim.airframe import load_airframe


def test_pid_core_does_not_import_rclpy():
    code = ('import sys; import uav_agent.evaluation.pid, uav_agent.evaluation.protocol, '
            'uav_agent.evaluation.plots, uav_agent.evaluation.report, '
            'uav_agent.evaluation.metrics, uav_agent.evaluation.cli; '
            'assert "rclpy" not in sys.modules, "rclpy imported"')
    subprocess.run([sys.executable, '-c', code], check=True, timeout=60)


@pytest.fixture(scope='module')
def world():
    from uav_sim.world import World, WorldConfig
    w = World(WorldConfig(scenario='SC0', airframe='thesis', rangers=False))
    yield w
    w.close()


def test_hover_at_target_is_hover_pwm():
    af = load_airframe('thesis')
    pid = PidController(af, 0.05)
    state = StepState(position=np.array([0.0, 0.0, 1.7]), target=np.array([0.0, 0.0, 1.7]))
    pwm = pid.act(state)
    assert pwm.dtype == np.float32 and pwm.shape == (4,)
    assert pwm == pytest.approx(np.full(4, af.hover_pwm()), abs=1e-3)
    assert float(af.thrust(pwm).sum()) == pytest.approx(af.mass * 9.81, rel=1e-4)


def test_thrust_inversion_round_trips():
    af = load_airframe('thesis')
    pid = PidController(af, 0.05)
    pwm = np.array([0.0, 9.0, 50.0, 100.0])
    assert pid.thrust_to_pwm(af.thrust(pwm)) == pytest.approx(pwm, abs=1e-9)


def test_position_error_tilts_towards_the_target():
    af = load_airframe('thesis')
    pid = PidController(af, 0.05)
    # target 1 m ahead (+x): pitch down = more thrust on the rear rotors 3, 4
    pwm = pid.act(StepState(position=np.array([0.0, 0.0, 1.7]),
                            target=np.array([1.0, 0.0, 1.7])))
    assert pwm[2] + pwm[3] > pwm[0] + pwm[1] + 1.0


def test_corner_starts_survive_on_the_thesis_airframe(world):
    """12 of the 216 corner starts, spread over the set, SC0, 250 steps, deterministic."""
    specs = P.build_protocol(P.ProtocolConfig(limit=12))
    assert len(specs) == 12
    policy = P.PidPolicy(load_airframe('thesis'), world.dt)
    trajs = P.run_in_process(policy, specs, world, TaskConfig(terminate_outside_arena=False))
    per, summary = M.evaluate_episodes(trajs)
    assert summary.rates['survival_rate'] == 1.0, summary.end_reasons
    assert all(tr.steps == 250 for tr in trajs)
    # the reference SAC policy averages 0.36 m over the corners (the reference code)
    assert summary.mean['mean_distance'] < 0.6
    assert summary.max['final_error'] < 0.2


def test_same_start_twice_gives_identical_commands(world):
    specs = P.build_protocol(P.ProtocolConfig(limit=1))
    policy = P.PidPolicy(load_airframe('thesis'), world.dt)
    a = P.run_in_process(policy, specs, world)[0]
    b = P.run_in_process(policy, specs, world)[0]
    np.testing.assert_array_equal(a.pwm, b.pwm)
    np.testing.assert_array_equal(a.position, b.position)


def test_bad_pid_config_is_rejected(tmp_path):
    with pytest.raises(PidConfigError, match='tilt_max'):
        PidConfig(tilt_max=2.0)
    with pytest.raises(PidConfigError, match='vel_max_xy'):
        PidConfig(vel_max_xy=0.0)
    bad = tmp_path / 'pid.yaml'
    bad.write_text("/**:\n  ros__parameters:\n    gains:\n      kp_pos: 1.0\n")
    with pytest.raises(PidConfigError, match="unknown PID keys \\['kp_pos'\\]"):
        load_pid_config(bad)


def test_packaged_pid_yaml_loads():
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / 'config' / 'pid.yaml'
    assert load_pid_config(path) == PidConfig()


def test_pid_yaml_vehicle_constants_are_the_thesis_airframe():
    """config/pid.yaml writes the airframe constants out for driver authors; they must stay
    those of the airframe the gains were tuned on."""
    from pathlib import Path
    import yaml
    from uav_sim.airframe import load_airframe
    params = yaml.safe_load((Path(__file__).resolve().parents[1] / 'config' / 'pid.yaml')
                            .read_text())['/**']['ros__parameters']
    frame = load_airframe(params['airframe'])
    for key, value in params['vehicle'].items():
        assert np.allclose(value, getattr(frame, key)), key
