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


def _last_report(output):
    """Return (commands, commands after the sync wait) of the agent's last report."""
    found = re.findall(r'real-time: (\d+) commands \((\d+) after the sync wait\)', output)
    assert found, output[-3000:]
    return tuple(int(v) for v in found[-1])


@pytest.mark.ros
@pytest.mark.parametrize('sync_wait', ['0.02', '0.0'])
def test_sync_wait_s_is_how_long_an_odom_waits_for_an_imu_stamped_behind_it(spawn, tmp_path,
                                                                            sync_wait):
    """``-p sync_wait_s:=...`` on the pid is how long an odometry waits for same-time data.

    A driver whose imu is stamped 10 ms before its odometry never brings same-time data, so
    every command is sent after the sync wait: 20 ms after the odometry came (never sooner),
    or with 0 at once, as the odometry comes.
    """
    result, out = _fly(spawn, tmp_path, 'pid', extra=['-p', f'sync_wait_s:={sync_wait}'],
                       driver_args=['--duration', '3', '--imu-stamp-offset', '-0.01',
                                    '--wait-for-command', '30'])
    assert f'waiting up to {float(sync_wait) * 1e3:.1f} ms for same-time data' in out, out
    assert result['published_after_first'] >= 20, result
    assert result['answered'] >= 0.8 * result['published_after_first'], result
    commands, waited = _last_report(out)
    # all after the wait but for one whose wait outlasted the next imu (a loaded machine)
    assert commands >= result['answered'] and waited >= 0.9 * commands, out[-2000:]
    if sync_wait != '0.0':
        # the driver publishes odom, then imu, then takes the time: the wait is after that
        assert min(result['latency_ms']) >= 15.0, result['latency_ms'][:10]


@pytest.mark.ros
@pytest.mark.parametrize('stale_after, stale', [('0.25', True), ('5.0', False)])
def test_stale_after_s_is_how_old_a_topic_may_be_before_the_commands_stop(spawn, tmp_path,
                                                                          stale_after, stale):
    """``-p stale_after_s:=...`` on the pid is how old a required topic may be.

    Against a 2 Hz driver, 0.5 s between its messages is stale for 0.25 s (a warning naming
    both topics, a new episode at each message) and fresh for 5 s (no warning, one episode);
    each odometry is answered either way.
    """
    result, out = _fly(spawn, tmp_path, 'pid', extra=['-p', f'stale_after_s:={stale_after}'],
                       driver_args=['--duration', '4', '--rate', '2'])
    assert f"['odom', 'imu'] are fresh (< {float(stale_after):.2f} s)" in out, out
    assert result['answered'] >= result['published_after_first'] - 1, result
    episodes = out.count('episode 1: first command at position')
    if stale:
        assert "stale observations: ['odom', 'imu']" in out, out[-3000:]
        assert episodes >= 3, out[-3000:]
    else:
        assert 'stale observations' not in out and episodes == 1, out[-3000:]


@pytest.mark.ros
@pytest.mark.parametrize('param, text', [
    ('sync_wait_s:=-0.1', 'Parameter sync_wait_s out of range'),
    ('sync_wait_s:=.nan', 'Parameter sync_wait_s out of range'),
    ('stale_after_s:=0.0', 'Parameter stale_after_s out of range'),
    ('stale_after_s:=.nan', 'Parameter stale_after_s out of range'),
    ('sync_wait_s:=0.5', 'parameter sync_wait_s=0.5 must be below stale_after_s=0.25'),
])
def test_a_bad_sync_wait_or_stale_after_is_refused_naming_it(spawn, tmp_path, param, text):
    """A bad ``sync_wait_s`` or ``stale_after_s`` stops the pid with one line naming it.

    Negative, NaN or too long: exit 2, before any subscription.
    """
    agent = spawn(AGENT['pid'] + ['--ros-args', '-r', '__ns:=/uav', '-p', 'mode:=realtime',
                                  '-p', param], cwd=tmp_path)
    assert agent.wait(timeout=60) == 2, agent.output[-2000:]
    errors = [line for line in agent.output.splitlines() if ': error: ' in line]
    assert len(errors) == 1 and text in errors[0], agent.output[-2000:]
    assert 'Traceback' not in agent.output and 'answering each odom' not in agent.output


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
