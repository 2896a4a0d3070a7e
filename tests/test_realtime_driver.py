"""Real-time mode against a driver written only from the topic contract (tests/standin_driver.py:
its own dynamics, a 20 Hz wall-clock loop that never waits, best-effort sensors, system-time
stamps, no /clock, no sim/reset, no status, no target). Both ``pid`` and ``policy`` (the
packaged ``sc0`` actor) bring it from (1, -1, 1.2) to within 0.15 m of (0, 0, 1.7) within 20 s,
answering every odometry message, with p95 latency (driver publish -> command received) under
10 ms."""
import json
import sys

import numpy as np
import pytest

from conftest import ROOT

DRIVER = ROOT / 'tests' / 'standin_driver.py'
AGENT = {'pid': [str(ROOT / 'install/uav_agent/lib/uav_agent/pid')],
         'policy': [str(ROOT / 'install/uav_agent/lib/uav_agent/policy')]}


def _fly(spawn, tmp_path, executable, extra=(), driver_args=()):
    out = tmp_path / 'driver.json'
    driver = spawn([sys.executable, str(DRIVER), '--out', str(out), '--duration', '20',
                    *driver_args, '--ros-args', '-r', '__ns:=/uav'])
    agent = spawn(AGENT[executable] + ['--ros-args', '-r', '__ns:=/uav', '-p', 'mode:=realtime',
                                       '-p', 'use_sim_time:=false', *extra])
    assert driver.wait(timeout=120) == 0, driver.output[-2000:] + agent.output[-3000:]
    agent.signal()
    assert agent.wait(timeout=30) == 0, agent.output[-3000:]
    return json.loads(out.read_text()), agent.output


def _check_flight(result, output):
    traj = np.array(result['trajectory'])
    assert traj[-1, 0] >= 19.9, 'the driver stopped before 20 s of flight'
    np.testing.assert_allclose(traj[0, 1:], [1.0, -1.0, 1.2], atol=0.02)
    final = np.linalg.norm(np.array(result['final_position']) - [0.0, 0.0, 1.7])
    assert final <= 0.15, f'{final:.3f} m from the target after 20 s'
    # commanding at the driver's rate: every odometry of the flight answered
    assert result['answered'] >= result['published_after_first'] - 2, result
    assert result['latency_p95_ms'] <= 10.0, result
    assert 'real-time:' in output and 'p95' in output      # the node reports its latency
    assert 'sim/reset' not in output and 'incompatible QoS' not in output
    return final


@pytest.mark.ros
def test_pid_flies_a_contract_only_driver_in_real_time(spawn, tmp_path):
    # its config is a ROS parameter file: gains and airframe constants from config/pid.yaml
    result, out = _fly(spawn, tmp_path, 'pid', extra=[
        '--params-file', str(ROOT / 'config' / 'pid.yaml'), '-p', 'mode:=realtime'])
    _check_flight(result, out)


@pytest.mark.ros
def test_policy_flies_a_contract_only_driver_in_real_time(spawn, tmp_path):
    result, out = _fly(spawn, tmp_path, 'policy', extra=[
        '--params-file', str(ROOT / 'config' / 'policy.yaml'), '-p', 'mode:=realtime',
        '-p', 'use_sim_time:=false', '-p', 'checkpoint:=sc0'])
    _check_flight(result, out)
    assert 'answering each odom when' in out


def _unanswered(spawn, tmp_path, driver_args, executable, extra, topic):
    """Fly a driver that lacks ``topic``: no command at all, a warning naming it."""
    out = tmp_path / 'driver.json'
    driver = spawn([sys.executable, str(DRIVER), '--out', str(out), *driver_args,
                    '--wait-for-command', '8', '--ros-args', '-r', '__ns:=/uav'])
    agent = spawn(AGENT[executable] + ['--ros-args', '-r', '__ns:=/uav', '-p', 'mode:=realtime',
                                       '-p', 'use_sim_time:=false', *extra])
    agent.wait_line(f"waiting for ['{topic}']", timeout=30)
    assert driver.wait(timeout=60) == 0, driver.output[-2000:]
    agent.signal()
    assert agent.wait(timeout=30) == 0
    result = json.loads(out.read_text())
    assert result['answered'] == 0 and result['trajectory'] == []
    return agent.output


@pytest.mark.ros
def test_a_silent_driver_gets_no_commands_and_a_named_warning(spawn, tmp_path):
    """The watchdog: imu missing -> no command at all, one warning naming the topic; the
    driver's command timeout is what cuts the motors."""
    out = _unanswered(spawn, tmp_path, ['--omit', 'imu'], 'pid', [], 'imu')
    assert out.count("waiting for ['imu']") == 1      # logged once


@pytest.mark.ros
def test_the_policys_avoidance_waits_for_the_rangers_whatever_the_actors_stage(spawn, tmp_path):
    """``policy -p avoid_gain:=0.5`` in real time: the avoidance reads the rangers even where
    the actor's stage does not (sc0, which flies this driver without them, above), so a driver
    that publishes no ``range`` gets no command and a warning naming the topic (logged again
    when what is missing changes: a late imu under load adds it for a tick)."""
    out = _unanswered(spawn, tmp_path, [], 'policy',
                      ['-p', 'checkpoint:=sc0', '-p', 'avoid_gain:=0.5'], 'range')
    assert 'reactive avoidance 0.5 m' in out
