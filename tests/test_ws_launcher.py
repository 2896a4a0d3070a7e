"""The YAML launcher: start, prefix logs, supervise, shut down, refuse bad files."""
import signal
import sys
import time

import pytest

from conftest import ROOT

GOOD = """
namespace: uav
shutdown_timeout: 5.0
nodes:
  - name: talker
    package: uav_common
    executable: demo_talker
  - name: listener
    package: uav_common
    executable: demo_listener
  - name: listener2
    package: uav_common
    executable: demo_listener
    namespace: uav
"""


def _launch(spawn, tmp_path, text, name='graph.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return path, spawn([sys.executable, '-m', 'uav_common.launcher', path])


def _pid_of(launch_output, node):
    for line in launch_output.splitlines():
        if line.startswith(f'[launch] started {node} (pid '):
            return int(line.split('(pid ')[1].split(')')[0])
    raise AssertionError(f'no start line for {node}')


@pytest.mark.ros
def test_three_nodes_prefixed_then_sigint_stops_all_within_5s(spawn, tmp_path):
    _, proc = _launch(spawn, tmp_path, GOOD)
    out = proc.wait_for(lambda o: all(f'[{n}] [INFO]' in o for n in
                                      ('talker', 'listener', 'listener2'))
                        and '[listener2] [INFO]' in o and 'received' in o, timeout=40)
    pids = [_pid_of(out, n) for n in ('talker', 'listener', 'listener2')]
    assert '[listener] [INFO]' in out and '[uav.listener]' in out  # namespace applied
    t0 = time.monotonic()
    proc.signal(signal.SIGINT)
    rc = proc.wait(timeout=10)
    assert time.monotonic() - t0 < 5.0
    assert rc == 0
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            import os
            os.kill(pid, 0)


@pytest.mark.ros
def test_a_killed_required_node_stops_the_graph_and_is_named(spawn, tmp_path):
    _, proc = _launch(spawn, tmp_path, GOOD)
    out = proc.wait_for(lambda o: o.count('[launch] started') == 3 and '[listener] [INFO]' in o,
                        timeout=40)
    import os
    os.kill(_pid_of(out, 'listener'), signal.SIGKILL)
    rc = proc.wait(timeout=15)
    assert rc == 1
    assert 'required node listener exited with code -9' in proc.output
    assert '[launch] all nodes exited' in proc.output


@pytest.mark.parametrize('text,key', [
    (GOOD.replace('executable: demo_listener\n    namespace', 'executable: nope\n    namespace'),
     'nodes[2].executable'),
    (GOOD.replace('package: uav_common\n    executable: demo_talker',
                  'package: no_such_pkg\n    executable: demo_talker'), 'nodes[0].package'),
    (GOOD.replace('  - name: listener2', '  - nme: listener2'), 'nodes[2].nme'),
    (GOOD.replace('shutdown_timeout: 5.0', 'shutdown_timeout: -1'), 'shutdown_timeout'),
    (GOOD.replace('namespace: uav\nshutdown', 'namespace: [uav\nshutdown'), 'line'),
    ('nodes: []\n', 'nodes'),
    (GOOD.replace('shutdown_timeout: 5.0', 'shutdown_timeout: 5.0\nshutdown_timeout: 1.0'),
     "duplicate key 'shutdown_timeout'"),
])
def test_bad_launch_files_give_one_line_naming_file_and_key(tmp_path, text, key):
    import subprocess
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    res = subprocess.run([sys.executable, '-m', 'uav_common.launcher', str(path)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert str(path) in lines[0] and key in lines[0], lines[0]
    assert '[launch] started' not in res.stdout


def test_missing_file_is_named(tmp_path):
    from uav_common.launch_config import LaunchConfigError, load_launch
    with pytest.raises(LaunchConfigError, match='nothere.yaml: cannot read'):
        load_launch(tmp_path / 'nothere.yaml')


def test_parameters_and_remaps_become_ros_arguments(tmp_path):
    from uav_common.launch_config import load_launch
    from uav_common.launcher import node_command
    (tmp_path / 'p.yaml').write_text('/**:\n  ros__parameters:\n    a: 1\n')
    path = tmp_path / 'g.yaml'
    path.write_text("""
namespace: /uav
parameters: {use_sim_time: true}
nodes:
  - {name: sim, package: uav_sim, executable: sim_node, parameters: [p.yaml, {rate: 2.5}],
     remappings: {odom: odom2}, arguments: [--x]}
""")
    spec = load_launch(path).nodes[0]
    cmd = node_command(spec, '/bin/sim_node')
    assert cmd == ['/bin/sim_node', '--x', '--ros-args', '-r', '__node:=sim', '-r', '__ns:=/uav',
                   '--params-file', str(tmp_path / 'p.yaml'), '-p', 'use_sim_time:=true',
                   '-p', 'rate:=2.5', '-r', 'odom:=odom2']


def test_ros2_run_stand_in_resolves_through_the_ament_index():
    import subprocess
    res = subprocess.run([str(ROOT / 'scripts/bin/ros2'), 'run', 'uav_common', 'nope'],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode != 0 and "no executable 'nope' in package 'uav_common'" in res.stderr


@pytest.mark.ros
def test_nodes_do_not_outlive_a_killed_launcher(spawn, tmp_path):
    import os
    _, proc = _launch(spawn, tmp_path, GOOD)
    out = proc.wait_for(lambda o: o.count('[launch] started') == 3 and '[listener] [INFO]' in o,
                        timeout=40)
    pids = [_pid_of(out, n) for n in ('talker', 'listener', 'listener2')]
    os.kill(proc.popen.pid, signal.SIGKILL)
    deadline = time.monotonic() + 10
    alive = pids
    while alive and time.monotonic() < deadline:
        alive = []
        for pid in pids:
            try:
                os.kill(pid, 0)
                with open(f'/proc/{pid}/stat') as f:
                    if f.read().split()[2] != 'Z':
                        alive.append(pid)
            except (ProcessLookupError, FileNotFoundError):
                pass
        time.sleep(0.1)
    assert not alive, f'nodes {alive} outlived their launcher'


@pytest.mark.ros
def test_run_node_counts_a_publish_after_shutdown_as_a_clean_stop():
    """A node driving its own loop that publishes just after SIGINT shut the context down
    (the race that made the player exit 1) exits 0; other errors still fail."""
    import subprocess
    code = '''if True:
        import sys, rclpy
        from std_msgs.msg import String
        from uav_common.node_main import run_node

        def make():
            node = rclpy.create_node('late_publisher')
            node.pub = node.create_publisher(String, 'late', 1)
            return node

        def late(node):
            rclpy.shutdown()                  # what the SIGINT handler does
            node.pub.publish(String())        # raises RCLError: context is invalid

        def broken(node):
            raise RuntimeError('a real failure')
        print(run_node(make, [], spin=late))
        try:
            run_node(make, [], spin=broken)
        except RuntimeError:
            print('raised')
        '''
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ['0', 'raised'], out.stdout + out.stderr[-2000:]
