"""Real-time mode against a driver written only from the topic contract (tests/standin_driver.py:
its own dynamics, a 20 Hz wall-clock loop that never waits, best-effort sensors, system-time
stamps, no /clock, no sim/reset, no status, no target). Both ``pid`` and ``policy`` (the
packaged ``sc0`` actor) bring it from (1, -1, 1.2) to within 0.15 m of (0, 0, 1.7) within 20 s,
answering every odometry message, with p95 latency (driver publish -> command received) under
10 ms; ``pid`` steers to its ``target`` parameter. The watchdog mid-flight: a driver that drops
its imu for a second gets no commands meanwhile and then a new episode. ``pid`` with
``use_sim_time:=true`` flies the sim node in ``mode:=realtime`` on the sim's ``/clock``."""
import json
import re
import sys

import numpy as np
import pytest

from conftest import ROOT

DRIVER = ROOT / 'tests' / 'standin_driver.py'
AGENT = {'pid': [str(ROOT / 'install/uav_agent/lib/uav_agent/pid')],
         'policy': [str(ROOT / 'install/uav_agent/lib/uav_agent/policy')]}
SIM = [str(ROOT / 'install/uav_sim/lib/uav_sim/sim_node'), '--ros-args', '-r', '__ns:=/uav']


def _fly(spawn, tmp_path, executable, extra=(), driver_args=()):
    out = tmp_path / 'driver.json'
    driver = spawn([sys.executable, str(DRIVER), '--out', str(out), '--duration', '20',
                    *driver_args, '--ros-args', '-r', '__ns:=/uav'])
    agent = spawn(AGENT[executable] + ['--ros-args', '-r', '__ns:=/uav', '-p', 'mode:=realtime',
                                       '-p', 'use_sim_time:=false', *extra])
    assert driver.wait(timeout=120) == 0, driver.output[-2000:] + agent.output[-3000:]
    before = len(agent.output)
    agent.signal()
    assert agent.wait(timeout=30) == 0, agent.output[-3000:]
    # README, "Real time": the latency is logged every 10 s (the flight lasts 20 s) and at exit
    assert 'real-time:' in agent.output[:before], agent.output[-3000:]
    assert 'real-time:' in agent.output[before:], agent.output[-3000:]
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


@pytest.mark.ros
def test_pid_steers_to_its_target_parameter(spawn, tmp_path):
    """No ``target`` topic (the stand-in publishes none): the ``target`` parameter is flown to."""
    target = np.array([0.5, -0.5, 1.4])
    result, out = _fly(spawn, tmp_path, 'pid', extra=['-p', 'target:=[0.5, -0.5, 1.4]'],
                       driver_args=['--duration', '8'])
    assert 'default target [0.5, -0.5, 1.4]' in out, out
    final = np.array(result['final_position'])
    assert np.linalg.norm(final - target) <= 0.1, final
    # not the default target (0, 0, 1.7), 0.82 m from this one
    assert np.linalg.norm(final - [0.0, 0.0, 1.7]) >= 0.6, final


@pytest.mark.ros
@pytest.mark.parametrize('drop_for', [1.0, 0.4])
def test_the_policy_starts_a_new_episode_when_a_dropped_imu_comes_back(spawn, tmp_path,
                                                                       drop_for):
    """The watchdog mid-flight: the driver stops publishing ``imu`` for 1 s (or 0.4 s: over
    ``stale_after_s`` 0.25 s, under the driver's 0.5 s command timeout), 4 s after the first
    command. Once the imu is stale the policy sends nothing (a warning naming it), so after
    1 s the driver's command timeout has cut the motors; when the imu is back the policy
    starts a new episode at the vehicle's position then (after 0.4 s too, the motors never
    cut: it has not fallen), and flies it to the target."""
    drop_at = 4.0
    result, out = _fly(spawn, tmp_path, 'policy', extra=['-p', 'checkpoint:=sc0'], driver_args=[
        '--duration', '10', '--drop', 'imu', '--drop-at', str(drop_at),
        '--drop-for', str(drop_for)])
    times = np.array(result['command_times'])
    # commands go on with the last imu until it is stale (stale_after_s 0.25 s), then none
    silent = times[(times > drop_at + 0.45) & (times < drop_at + drop_for)]
    assert silent.size == 0, f'commands while the imu was stale: {silent}'
    # and a gap in the commands of at least the time the imu was stale (20 Hz: 0.05 s apart)
    around = times[(times > drop_at - 0.2) & (times < drop_at + drop_for + 0.3)]
    assert np.diff(around).max() >= drop_for - 0.3, np.diff(around).max()
    assert np.sum(times >= drop_at + drop_for) >= 50, 'not commanding again'
    # (a load stall of the machine may add a stale spell and an episode before the drop)
    assert "stale observations: ['imu']" in out, out
    starts = re.findall(r'episode 1: first command at position \[([^]]*)\]', out)
    assert len(starts) >= 2, out
    assert out.rindex("stale observations: ['imu']") < out.rindex('episode 1: first command')
    resumed = np.array([float(v) for v in starts[-1].split(',')])
    traj = np.array(result['trajectory'])
    back_at = drop_at + drop_for
    back = traj[(traj[:, 0] >= back_at - 0.1) & (traj[:, 0] <= back_at + 0.5)]
    # the new episode starts where the vehicle was when the imu came back: fallen (motors cut)
    assert np.min(np.linalg.norm(back[:, 1:] - resumed, axis=1)) < 0.01, (resumed, back)
    if drop_for > 0.5:
        assert resumed[2] < 1.5, resumed      # fell: the driver cut the motors
    else:
        assert resumed[2] > 1.5, resumed      # still flying on the last command
    final = np.linalg.norm(np.array(result['final_position']) - [0.0, 0.0, 1.7])
    assert final <= 0.15, f'{final:.3f} m from the target 5 s after the imu came back'


@pytest.mark.ros
def test_pid_flies_the_realtime_sim_on_sim_time(spawn, ros_node):
    """``use_sim_time:=true`` against the sim node in ``mode:=realtime``: the node's clock is the
    sim's ``/clock`` (stamp -> publish in milliseconds, where system time would be decades off
    the sim's stamps); it answers the sim's odometry and flies a reset start to the target."""
    from types import SimpleNamespace

    from nav_msgs.msg import Odometry
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from uav_msgs.msg import MotorCommand, VehicleStatus
    from uav_msgs.srv import ResetEpisode

    from conftest import spin_until
    from uav_common import topics
    from uav_common.convert import fill_reset_request, stamp_to_ns
    sim = spawn(SIM + ['-p', 'mode:=realtime', '-p', 'rangers:=false'])
    agent = spawn(AGENT['pid'] + ['--ros-args', '-r', '__ns:=/uav', '-p', 'mode:=realtime',
                                  '-p', 'use_sim_time:=true'])
    sim.wait_line('sim ready', timeout=60)
    agent.wait_line('real-time: answering each odom', timeout=60)
    node = ros_node('sim_time_watch')
    best_effort = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20,
                             reliability=ReliabilityPolicy.BEST_EFFORT)
    odom, commanded, collisions = {}, set(), {}

    def on_odom(m):
        p = m.pose.pose.position
        odom[stamp_to_ns(m.header.stamp)] = (p.x, p.y, p.z)
    subs = [node.create_subscription(Odometry, '/uav/odom', on_odom, best_effort),
            node.create_subscription(MotorCommand, '/uav/motors/command',
                                     lambda m: commanded.add(stamp_to_ns(m.header.stamp)),
                                     best_effort),
            node.create_subscription(VehicleStatus, '/uav/status',
                                     lambda m: collisions.__setitem__(
                                         stamp_to_ns(m.header.stamp), m.collision),
                                     best_effort)]
    client = node.create_client(ResetEpisode, topics.resolve('uav', topics.SRV_RESET))
    assert spin_until(node, lambda: client.service_is_ready() and len(commanded) > 5
                      and all(s.get_publisher_count() > 0 for s in subs), 30), (
        f'no commands from the pid\n{agent.output[-2000:]}')
    target = np.array([-0.5, 0.5, 1.5])
    start = SimpleNamespace(position=[1.0, -1.0, 1.2], rpy=[0.0, 0.0, 0.0],
                            linear_velocity=[0.0, 0.0, 0.0], angular_velocity=[0.0, 0.0, 0.0])
    future = client.call_async(fill_reset_request(ResetEpisode.Request(), start=start,
                                                  target=target))
    assert spin_until(node, future.done, 10) and future.result().success
    t0 = stamp_to_ns(future.result().stamp)
    spin_until(node, lambda: False, 6.0)
    steps = sorted(s for s in odom if s >= t0)
    assert len(steps) >= 80, f'{len(steps)} sim steps in 6 s\n{sim.output[-2000:]}'
    answered = sum(s in commanded for s in steps)
    assert answered >= len(steps) - 3, f'answered {answered} of {len(steps)} odometry messages'
    np.testing.assert_allclose(odom[steps[0]], [1.0, -1.0, 1.2], atol=0.02)
    final = np.linalg.norm(np.array(odom[steps[-1]]) - target)
    assert final <= 0.15, f'{final:.3f} m from the target after {len(steps)} steps'
    assert not any(c for s, c in collisions.items() if s >= t0), 'collided'
    assert 'PWM cut' not in sim.output, sim.output[-2000:]     # the agent never stalled
    agent.signal()
    assert agent.wait(timeout=30) == 0, agent.output[-3000:]
    # the sim's status.episode_id: the reset started the node's next episode
    assert f'episode {future.result().episode_id}: first command' in agent.output
    m = re.findall(r'stamp->publish p50 ([\d.]+) ms, p95 ([\d.]+) ms', agent.output)
    assert m and float(m[-1][1]) < 100.0, agent.output[-2000:]
