"""Lint as `colcon test` would on a ROS box: flake8 at 99 columns, pep257 docstrings."""
import re
import subprocess
import sys

import pytest

from conftest import ROOT

PATHS = ['src', 'tests', 'scripts']
# ament_pep257's default ignores (the pep257 convention of ament_lint)
PEP257_IGNORE = 'D100,D101,D102,D103,D104,D105,D106,D107,D203,D212,D404'


def test_flake8_at_99_columns():
    res = subprocess.run([sys.executable, '-m', 'flake8', '--max-line-length', '99',
                          '--exclude', 'build,install,log,__pycache__', *PATHS],
                         cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]


def test_pep257_docstrings_of_the_packages():
    res = subprocess.run([sys.executable, '-m', 'pydocstyle', f'--add-ignore={PEP257_IGNORE}',
                          r'--match=(?!setup|test_).*\.py', 'src'],
                         cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]


def test_an_unmarked_test_cannot_start_a_ros_process():
    """``make test-fast`` (``-m "not ros"``) runs the tests that start no ROS process: in a test
    not marked ``ros`` (this one), starting a workspace executable, ``ros2`` or ``make``, or
    calling ``rclpy.init``, fails (tests/conftest.py); other processes still start."""
    sim = ROOT / 'install/uav_sim/lib/uav_sim/sim_node'
    for argv in ([str(sim)], sim, ['ros2', 'run', 'uav_sim', 'sim_node'], 'make train',
                 ['bash', '-c', 'cd /tmp && ros2 run uav_sim sim_node'],
                 [sys.executable, str(ROOT / 'scripts' / 'sim_to_real.py')],
                 ['install/uav_sim/lib/uav_sim/sim_node']):
        with pytest.raises(AssertionError, match='not marked @pytest.mark.ros'):
            subprocess.Popen(argv)
    import rclpy
    with pytest.raises(AssertionError, match='calls rclpy.init'):
        rclpy.init()
    assert subprocess.run([sys.executable, '-c', 'print(1)'], capture_output=True,
                          text=True, timeout=60).stdout == '1\n'
    assert subprocess.run(['make', '-s', '-n', 'lint'], capture_output=True, cwd=ROOT,
                          timeout=60).returncode == 0          # make lint starts no node


@pytest.mark.ros
@pytest.mark.timeout(480)
def test_make_test_fast_runs_the_unmarked_tests_and_deselects_the_ros_ones():
    """``make test-fast`` itself (the README's command; its setup step only checks here): on a
    file with both kinds it runs the unmarked tests and deselects the ``ros`` ones."""
    res = subprocess.run(['make', '-s', 'test-fast',
                          'PYTEST_ARGS=tests/test_encoder_node.py tests/test_bag_core.py -q '
                          '-p no:cacheprovider'],
                         cwd=ROOT, capture_output=True, text=True, timeout=280)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out[-3000:]
    ros_tests = subprocess.run(
        [sys.executable, '-m', 'pytest', '--collect-only', '-q', '-m', 'ros',
         '-p', 'no:cacheprovider', 'tests/test_encoder_node.py', 'tests/test_bag_core.py'],
        cwd=ROOT, capture_output=True, text=True, timeout=120).stdout
    deselected = len([line for line in ros_tests.splitlines() if '::' in line])
    assert deselected >= 6, ros_tests[-2000:]          # the encoder node's tests at least
    passed = re.search(r'(\d+) passed', out)
    dropped = re.search(r'(\d+) deselected', out)
    assert passed and dropped, out[-3000:]
    assert int(passed.group(1)) > 0 and int(dropped.group(1)) == deselected, out[-3000:]
