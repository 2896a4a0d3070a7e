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
