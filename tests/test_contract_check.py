"""The driver contract kit (``ros2 run uav_common contract_check``) passes on the sim node in both
modes and on the contract-only stand-in driver, and fails naming the fault on broken drivers:
a missing topic, stamps on another time base, a command subscription no agent can match, a wrong
frame id, too low an odometry rate, a NaN command flown, no motor cut within the command timeout,
and a best-effort driver checked for lock-step. A vehicle on the ground skips the timeout check."""
import sys

import pytest

from conftest import ROOT

CHECK = [str(ROOT / 'install/uav_common/lib/uav_common/contract_check'), '--ros-args', '-r',
         '__ns:=/uav', '-p', 'duration_s:=2.0']
SIM = [str(ROOT / 'install/uav_sim/lib/uav_sim/sim_node'), '--ros-args', '-r', '__ns:=/uav']
DRIVER = [sys.executable, str(ROOT / 'tests' / 'standin_driver.py'), '--duration', '60']


def _check(spawn, *params):
    proc = spawn(CHECK + [a for p in params for a in ('-p', p)])
    code = proc.wait(timeout=90)
    return code, proc.output


def _rows(output):
    return {line.split()[0]: line.split()[1] for line in output.splitlines()
            if line.startswith('  ') and len(line.split()) > 1}


@pytest.mark.ros
@pytest.mark.parametrize('mode', ['realtime', 'lockstep'])
def test_the_sim_node_keeps_the_contract(spawn, mode):
    sim = spawn(SIM + ['-p', f'mode:={mode}'])
    sim.wait_line('sim ready', timeout=60)
    code, out = _check(spawn, f'mode:={mode}')
    assert code == 0, out
    rows = _rows(out)
    assert set(rows) == {'topics', 'qos', 'rates', 'stamps', 'frames', 'values', 'nan_command',
                         'command_timeout'}, out
    assert rows['command_timeout'] == ('PASS' if mode == 'realtime' else 'SKIP'), out
    assert rows['nan_command'] == 'PASS'
    if mode == 'lockstep':
        assert 'one stamp per step' in out and 'refused (no step)' in out


@pytest.mark.ros
def test_the_standin_driver_keeps_the_contract(spawn, tmp_path):
    spawn(DRIVER + ['--out', str(tmp_path / 'd.json'), '--ros-args', '-r', '__ns:=/uav'])
    code, out = _check(spawn)
    assert code == 0, out
    assert 'motors cut' in out


@pytest.mark.ros
@pytest.mark.parametrize('fault, row, text', [
    (['--omit', 'imu'], 'topics', 'imu: no publisher'),
    (['--imu-stamp-offset', '1.0'], 'stamps', "imu stamps +1.0"),
    (['--command-durability', 'transient_local'], 'qos', 'TRANSIENT_LOCAL: incompatible'),
    (['--frame-id', 'map'], 'frames', "odom: frame_id ['map'] (contract: 'world')"),
    (['--rate', '3'], 'rates', 'Hz < 5 Hz'),
    (['--nan-command', 'apply'], 'nan_command', 'state became non-finite'),
    (['--command-timeout', '5'], 'command_timeout', 'specific force z still'),
])
def test_broken_drivers_fail_naming_the_fault(spawn, tmp_path, fault, row, text):
    spawn(DRIVER + ['--out', str(tmp_path / 'd.json'), *fault, '--ros-args', '-r',
                    '__ns:=/uav'])
    code, out = _check(spawn)
    assert code == 1, out
    assert _rows(out)[row] == 'FAIL' and text in out, out
    failed = out.split('failed (')[1].split(')')[0].split(', ')
    assert row in failed, out


@pytest.mark.ros
def test_a_vehicle_on_the_ground_skips_the_command_timeout_check(spawn, tmp_path):
    """Hover PWM on the floor cannot lift it: a motor cut is not in its IMU, so SKIP, exit 0."""
    spawn(DRIVER + ['--out', str(tmp_path / 'd.json'), '--start', '1', '-1', '0',
                    '--ros-args', '-r', '__ns:=/uav'])
    code, out = _check(spawn)
    assert code == 0, out
    rows = _rows(out)
    assert rows['command_timeout'] == 'SKIP' and 'the vehicle is on the ground' in out, out
    assert all(rows[r] == 'PASS' for r in rows if r != 'command_timeout'), out


@pytest.mark.ros
def test_a_best_effort_driver_fails_the_lockstep_check(spawn, tmp_path):
    spawn(DRIVER + ['--out', str(tmp_path / 'd.json'), '--ros-args', '-r', '__ns:=/uav'])
    code, out = _check(spawn, 'mode:=lockstep', 'discovery_s:=2.0')
    assert code == 1, out
    assert 'odom from /uav/standin_driver is BEST_EFFORT' in out
    assert 'no sim/reset service' in out


@pytest.mark.ros
@pytest.mark.parametrize('driver_rate, min_rate, result', [
    ('20', '50.0', 'FAIL'), ('3', '2.0', 'PASS')])
def test_min_rate_hz_is_the_odometry_rate_the_rates_check_asks_for(spawn, tmp_path, driver_rate,
                                                                   min_rate, result):
    """``min_rate_hz`` is the odometry rate below which the rates check fails.

    The stand-in's 20 Hz fails a 50 Hz minimum, naming it; its 3 Hz, which the default 5 Hz
    fails, passes a 2 Hz minimum.
    """
    spawn(DRIVER + ['--out', str(tmp_path / 'd.json'), '--rate', driver_rate, '--ros-args',
                    '-r', '__ns:=/uav'])
    code, out = _check(spawn, f'min_rate_hz:={min_rate}')
    assert _rows(out)['rates'] == result, out
    if result == 'FAIL':
        assert code == 1 and f'Hz < {float(min_rate):g} Hz' in out, out
    else:
        assert 'Hz <' not in out, out


@pytest.mark.ros
@pytest.mark.parametrize('timeout, result, text', [('1.0', 'FAIL', 'specific force z still'),
                                                   ('3.0', 'PASS', 'motors cut')])
def test_command_timeout_s_is_the_motor_cut_the_check_waits_for(spawn, tmp_path, timeout,
                                                                result, text):
    """``command_timeout_s`` is how soon the driver must cut the motors without commands.

    A driver that cuts its motors 2 s after the last command fails the default 1 s and passes
    3 s.
    """
    spawn(DRIVER + ['--out', str(tmp_path / 'd.json'), '--command-timeout', '2', '--ros-args',
                    '-r', '__ns:=/uav'])
    params = [] if timeout == '1.0' else [f'command_timeout_s:={timeout}']   # 1 s: the default
    code, out = _check(spawn, *params)
    assert _rows(out)['command_timeout'] == result and text in out, out
    assert code == (1 if result == 'FAIL' else 0), out


@pytest.mark.ros
@pytest.mark.parametrize('hover', [12.5, 0.0])
def test_hover_pwm_is_what_the_check_commands_while_it_observes(spawn, ros_node, tmp_path,
                                                                hover):
    """``hover_pwm`` is the PWM of every command the check sends but its NaN one.

    That PWM on all four motors; 0 sends none and skips the command timeout check.
    """
    import math
    from conftest import spin_until
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from uav_msgs.msg import MotorCommand
    node = ros_node('hover_listener')
    got = []
    node.create_subscription(MotorCommand, '/uav/motors/command',
                             lambda m: got.append(list(m.pwm)),
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    spawn(DRIVER + ['--out', str(tmp_path / 'd.json'), '--ros-args', '-r', '__ns:=/uav'])
    proc = spawn(CHECK + ['-p', f'hover_pwm:={hover}'])
    assert spin_until(node, lambda: proc.popen.poll() is not None, 90), proc.output[-3000:]
    code, out = proc.wait(timeout=10), proc.output
    finite = [pwm for pwm in got if all(math.isfinite(v) for v in pwm)]
    assert len(got) - len(finite) == 1, got[-5:]           # the nan_command check's one
    rows = _rows(out)
    if hover:
        assert code == 0 and rows['command_timeout'] == 'PASS', out
        assert len(finite) > 10 and all(pwm == [hover] * 4 for pwm in finite), finite[:5]
    else:
        assert finite == [], finite[:5]
        assert rows['command_timeout'] == 'SKIP' and 'hover_pwm 0: no commands sent' in out, out
