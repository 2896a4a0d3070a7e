"""Workspace hygiene a real ROS 2 install relies on: every package.xml declares what its code
imports, names a real maintainer, and no source uses private rclpy API; the ROS-argument
reader that replaced it reads overrides as rcl does."""
import ast
import re
import sys
import xml.etree.ElementTree as ET

import pytest

from conftest import ROOT

PACKAGES = ('uav_common', 'uav_bag', 'uav_sim', 'uav_encoder', 'uav_agent', 'uav_msgs')
#: import name -> the rosdep key a package.xml declares for it
ROSDEP = {'numpy': 'python3-numpy', 'yaml': 'python3-yaml', 'torch': 'python3-torch',
          'cv2': 'python3-opencv', 'pybullet': 'pybullet', 'mcap': 'python3-mcap',
          'mcap_ros2': 'python3-mcap-ros2', 'zstandard': 'python3-zstandard',
          'lz4': 'python3-lz4', 'matplotlib': 'python3-matplotlib',
          'gymnasium': 'python3-gymnasium', 'tensorboard': 'python3-tensorboard',
          'scipy': 'python3-scipy', 'PIL': 'python3-pil', 'psutil': 'python3-psutil'}
#: imports that need no key: the standard library and the project's own test helpers
STDLIB = set(sys.stdlib_module_names)


def _declared(pkg):
    root = ET.parse(ROOT / 'src' / pkg / 'package.xml').getroot()
    tags = ('depend', 'exec_depend', 'build_depend', 'build_export_depend')
    return root, {e.text.strip() for t in tags for e in root.iter(t)}


def _imports(pkg):
    found = {}
    for path in sorted((ROOT / 'src' / pkg / pkg).rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                found.setdefault(name.split('.')[0], path.relative_to(ROOT))
    return found


@pytest.mark.parametrize('pkg', [p for p in PACKAGES if p != 'uav_msgs'])
def test_package_xml_declares_every_import(pkg):
    _, declared = _declared(pkg)
    missing = []
    for name, where in _imports(pkg).items():
        if name in STDLIB or name == pkg:
            continue
        key = ROSDEP.get(name, name)          # ROS packages: the import name is the key
        if key not in declared:
            missing.append(f'{name} ({where}) -> <exec_depend>{key}</exec_depend>')
    assert not missing, f'{pkg}/package.xml misses: {missing}'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_xml_has_a_real_maintainer_and_format_3(pkg):
    root, _ = _declared(pkg)
    assert root.get('format') == '3'
    m = root.find('maintainer')
    assert m is not None and m.text.strip() and '@' in m.get('email', '')
    assert not m.get('email').endswith('@example.com') and 'uav_rl maintainers' != m.text
    # the identity the project's commits carry
    assert m.get('email') == 'maintainers@users.noreply.uavrl.example'


def test_no_source_uses_private_rclpy_api():
    """``node._parameter_overrides``, ``node._parameters``, ``rclpy._rclpy_pybind11``,
    ``mcap_ros2._dynamic`` and other underscore names are not API: they change without
    notice."""
    pattern = re.compile(r'rclpy\._\w+|\bnode\._(parameter\w*|get_\w+)\b|'
                         r'\bself\._parameter_overrides\b|_rclpy_pybind11|mcap_ros2\._\w+')
    hits = []
    for pkg in PACKAGES:
        for path in (ROOT / 'src' / pkg).rglob('*.py'):
            if 'build' in path.parts:
                continue
            for i, line in enumerate(path.read_text().splitlines(), 1):
                if pattern.search(line):
                    hits.append(f'{path.relative_to(ROOT)}:{i}: {line.strip()}')
    assert not hits, hits


def test_override_names_are_read_as_rcl_reads_them(tmp_path):
    from uav_common.ros_args import parameter_override_names
    f = tmp_path / 'p.yaml'
    f.write_text("""
/**:
  ros__parameters: {use_sim_time: true, gains: {kp: 1.0, kd: 0.1}}
/uav/sim:
  ros__parameters: {rangers: false}
/**/sim:
  ros__parameters: {cameras: false}
/uav/*:
  ros__parameters: {seed: 3}
/other/sim:
  ros__parameters: {not_mine: 1}
encoder:
  ros__parameters: {not_mine_either: 1}
""")
    argv = ['sim_node', '--x', '-p', 'ignored_outside:=1', '--ros-args', '-r', '__ns:=/uav',
            '-p', 'mode:=lockstep', '--param', 'rate:=2', '--params-file', str(f),
            '--log-level', 'info', '--', '-p', 'after_end:=1']
    assert parameter_override_names(argv, '/uav/sim') == {
        'mode', 'rate', 'use_sim_time', 'gains.kp', 'gains.kd', 'rangers', 'cameras', 'seed'}
    assert parameter_override_names(['x', '--ros-args', '--params-file', str(f)],
                                    '/encoder') == {'use_sim_time', 'gains.kp', 'gains.kd',
                                                    'not_mine_either'}


def test_colcon_test_runs_the_unit_tests_beside_each_package(tmp_path):
    """``colcon test`` (as on a ROS 2 install) finds and passes each package's ``test/``."""
    import subprocess
    for pkg in ('uav_common', 'uav_bag', 'uav_sim', 'uav_encoder', 'uav_agent'):
        assert list((ROOT / 'src' / pkg / 'test').glob('test_*.py')), pkg
    res = subprocess.run(['colcon', 'test', '--packages-select', 'uav_common', 'uav_sim',
                          '--test-result-base', str(tmp_path)], cwd=ROOT, capture_output=True,
                         text=True, timeout=280)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    summary = subprocess.run(['colcon', 'test-result', '--test-result-base', str(tmp_path),
                              '--all'], cwd=ROOT, capture_output=True, text=True, timeout=60)
    found = dict(re.findall(r'(uav_\w+)/pytest.xml: (\d+) tests, 0 errors, 0 failures',
                            summary.stdout))
    assert set(found) == {'uav_common', 'uav_sim'}, summary.stdout
    assert all(int(n) >= 5 for n in found.values()), summary.stdout


def test_setup_run_again_only_checks_its_hashes():
    """README quick start: ``scripts/setup.sh`` is idempotent; run again on a set-up tree it
    installs and builds nothing (its two stamps match) and leaves the install space as it
    was. (The first call here builds only if the tree changed since the last setup.)"""
    import subprocess
    setup = ['bash', str(ROOT / 'scripts' / 'setup.sh')]
    first = subprocess.run(setup, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stdout[-2000:] + first.stderr[-2000:]
    stamp = (ROOT / 'install' / 'setup.bash').stat().st_mtime_ns
    again = subprocess.run(setup, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stdout[-2000:] + again.stderr[-2000:]
    assert '[setup] requirements up to date' in again.stdout
    assert '[setup] workspace build up to date' in again.stdout
    assert 'Starting >>>' not in again.stdout + again.stderr       # no colcon build
    assert (ROOT / 'install' / 'setup.bash').stat().st_mtime_ns == stamp
