"""The YAML launcher: start, prefix logs, supervise, shut down, refuse bad files."""
import os
import signal
import sys
import time

import pytest

from conftest import ROOT

# the head of a launch file whose first node is a sim in /uav (its params follow)
SIM_NODE = """
launch:
  - node:
      pkg: uav_sim
      exec: sim_node
      name: sim
      namespace: uav
"""
GOOD = """
launch:
  - arg: {name: ns, default: uav}
  - node:
      pkg: uav_common
      exec: demo_talker
      name: talker
      namespace: $(var ns)
      on_exit: shutdown
  - node:
      pkg: uav_common
      exec: demo_listener
      name: listener
      namespace: $(var ns)
      on_exit: shutdown
      sigterm_timeout: '5.0'
  - node:
      pkg: uav_common
      exec: demo_listener
      name: listener2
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


def _sigint_and_wait(proc, within):
    """SIGINT the launcher, then its exit code within ``within`` s. A graph still up then fails
    the test with every started node's Python stacks (run_node's SIGUSR1) in the output."""
    proc.signal(signal.SIGINT)
    t0 = time.monotonic()
    while proc.popen.poll() is None and time.monotonic() - t0 < within:
        time.sleep(0.05)
    if proc.popen.poll() is None:
        for line in proc.output.splitlines():
            if line.startswith('[launch] started '):
                try:
                    os.kill(int(line.split('(pid ')[1].split(')')[0]), signal.SIGUSR1)
                except ProcessLookupError:
                    pass
        time.sleep(1.0)
        pytest.fail(f'not stopped {within:g} s after SIGINT; output:\n{proc.output[-8000:]}')
    return proc.wait(timeout=1)


@pytest.mark.ros
def test_three_nodes_prefixed_then_sigint_stops_all_within_5s(spawn, tmp_path):
    _, proc = _launch(spawn, tmp_path, GOOD)
    out = proc.wait_for(lambda o: all(f'[{n}] [INFO]' in o for n in
                                      ('talker', 'listener', 'listener2'))
                        and '[listener2] [INFO]' in o and 'received' in o, timeout=40)
    pids = [_pid_of(out, n) for n in ('talker', 'listener', 'listener2')]
    assert '[listener] [INFO]' in out and '[uav.listener]' in out  # namespace applied
    assert _sigint_and_wait(proc, 5.0) == 0
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


@pytest.mark.ros
def test_a_killed_required_node_stops_the_graph_and_is_named(spawn, tmp_path):
    _, proc = _launch(spawn, tmp_path, GOOD)
    out = proc.wait_for(lambda o: o.count('[launch] started') == 3 and '[listener] [INFO]' in o,
                        timeout=40)
    os.kill(_pid_of(out, 'listener'), signal.SIGKILL)
    rc = proc.wait(timeout=15)
    assert rc == 1
    assert 'node listener (on_exit: shutdown) exited with code -9' in proc.output
    assert '[launch] all nodes exited' in proc.output


@pytest.mark.ros
def test_a_required_node_that_finishes_stops_the_graph_with_exit_0(spawn, tmp_path):
    """``on_exit: shutdown`` on a node that ends by itself with code 0 (the contract check of
    a sim, 1 s window): the launcher stops the rest (the sim, which never ends by itself) and
    exits 0."""
    _, proc = _launch(spawn, tmp_path, SIM_NODE + """\
      param: [{name: mode, value: lockstep}, {name: cameras, value: false}]
  - node:
      pkg: uav_common
      exec: contract_check
      name: contract_check
      namespace: uav
      on_exit: shutdown
      param: [{name: mode, value: lockstep}, {name: duration_s, value: 1.0}]
""")
    rc = proc.wait(timeout=60)
    out = proc.output
    assert rc == 0, out[-4000:]
    assert 'contract check: ' in out and ', 0 failed' in out, out[-4000:]
    assert '[launch] contract_check finished: shutting down the graph' in out
    assert out.rstrip().endswith('[launch] all nodes exited (finished)'), out[-2000:]
    assert 'ERROR: node' not in out and 'exited with code' not in out
    with pytest.raises(ProcessLookupError):
        os.kill(_pid_of(out, 'sim'), 0)


@pytest.mark.ros
def test_a_killed_sc2_encoder_stops_the_launcher_at_once_naming_it(spawn, tmp_path):
    """README: a dead sim (or encoder) stops the launcher at once. ``ros2 launch uav_agent
    graph_sc2.yaml`` (sim, encoder, recorder; the bag under a UAV_WS of the test's own):
    kill -9 of the encoder is named within 5 s, the sim and the recorder are stopped, exit 1."""
    proc = spawn([ROOT / 'scripts/bin/ros2', 'launch', 'uav_agent', 'graph_sc2.yaml'],
                 env={'UAV_WS': str(tmp_path)})
    out = proc.wait_for(lambda o: all(s in o for s in ('sim ready', 'encoder ready',
                                                       'recording to')), timeout=60)
    pids = {n: _pid_of(out, n) for n in ('sim', 'encoder', 'recorder')}
    os.kill(pids['encoder'], signal.SIGKILL)
    t0 = time.monotonic()
    proc.wait_line('[launch] ERROR: node encoder (on_exit: shutdown) exited with code -9',
                   timeout=5)
    assert time.monotonic() - t0 <= 5.0
    rc = proc.wait(timeout=30)
    out = proc.output
    assert rc == 1, out[-4000:]
    assert '[launch] all nodes exited (encoder exited with code -9)' in out
    assert 'node sim (on_exit: shutdown)' not in out      # stopped by the launcher, not dead
    for name in ('sim', 'recorder'):
        with pytest.raises(ProcessLookupError):
            os.kill(pids[name], 0)
    assert list((tmp_path / 'bags').glob('*/*.mcap'))     # the bag stayed out of the repo


@pytest.mark.parametrize('text,key', [
    (GOOD.replace('exec: demo_listener\n      name: listener2', 'exec: nope\n      name: '
                  'listener2'), 'node listener2: exec'),
    (GOOD.replace('pkg: uav_common\n      exec: demo_talker', 'pkg: no_such_pkg\n      exec: '
                  'demo_talker'), 'node talker: pkg'),
    (GOOD.replace('      name: listener2', '      nme: listener2'), 'launch[3].node.nme'),
    (GOOD.replace("sigterm_timeout: '5.0'", "sigterm_timeout: '-1'"),
     'launch[2].node.sigterm_timeout'),
    (GOOD.replace('on_exit: shutdown\n      sigterm', 'required: true\n      sigterm'),
     'launch[2].node.required: unknown key of node'),
    (GOOD.replace('      name: listener2', '      name: listener2\n      respawn: true'),
     'launch[3].node.respawn: a ros2 launch attribute'),
    (GOOD.replace('$(var ns)\n      on_exit: shutdown\n  - node', '$(var nss)\n      on_exit: '
                  'shutdown\n  - node'), '$(var nss): no arg or let'),
    (GOOD.replace('  - arg: {name: ns, default: uav}', '  - arg: {name: ns, default: [uav'),
     'line'),
    ('nodes: []\n', "expected one root key launch (a list of actions), got ['nodes']"),
    ('launch: []\n', 'launch: must be a non-empty list'),
    ("launch:\n  - set_parameter: {name: use_sim_time, value: true}\n"
     + GOOD.split('launch:\n')[1],
     'set_parameter.value: expected text'),
    ("launch:\n  - group: []\n", 'launch[0].group: a ros2 launch action the project'),
    ("launch:\n  - set_parameter: {name: x, value: 'null'}\n" + GOOD.split('launch:\n')[1],
     'is not a parameter value'),
    (GOOD + '      namespace: uav\n',
     "duplicate key 'namespace'"),
    (GOOD.replace('      name: listener2', '      name: listener2\n      env: [{name: P, value: '
                  '$(find-pkg-prefix no_such_pkg)}]'),
     'launch[3].node.env[0].value: $(find-pkg-prefix no_such_pkg): package not found'),
    (GOOD.replace('      name: listener2', '      name: listener2\n      param: [{from: '
                  '$(find-pkg-share no_such_pkg)/config/p.yaml}]'),
     'launch[3].node.param[0].from: $(find-pkg-share no_such_pkg): package not found'),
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
launch:
  - arg: {name: ns, default: /uav}
  - let: {name: here, value: $(dirname)}
  - set_parameter: {name: use_sim_time, value: 'true'}
  - node:
      pkg: uav_sim
      exec: sim_node
      name: sim
      namespace: $(var ns)
      param:
        - {from: $(var here)/p.yaml}
        - {name: rate, value: 2.5}
        - {name: gains, param: [{name: kp, value: [1, 2]}]}
        - {name: share, value: $(find-pkg-share uav_sim)}
      remap: [{from: odom, to: odom2}]
      args: --x 'a b'
      ros_args: --log-level debug
      exec_name: simproc
      env: [{name: K, value: $(env NOPE_X v)}]
""")
    spec = load_launch(path, arguments=[('ns', '/v2')]).nodes[0]
    cmd = node_command(spec, '/bin/sim_node')
    from ament_index_python.packages import get_package_share_directory
    assert cmd == ['/bin/sim_node', '--x', 'a b', '--ros-args', '-r', '__node:=sim',
                   '-r', '__ns:=/v2', '-p', 'use_sim_time:=true',
                   '--params-file', str(tmp_path / 'p.yaml'), '-p', 'rate:=2.5',
                   '-p', 'gains.kp:=[1, 2]',
                   '-p', f'share:={get_package_share_directory("uav_sim")}',
                   '-r', 'odom:=odom2', '--log-level', 'debug']
    assert spec.label == 'simproc' and spec.env == (('K', 'v'),)
    assert not spec.shutdown_on_exit and spec.sigterm_timeout == 5.0
    from uav_common.launch_config import LaunchConfigError
    with pytest.raises(LaunchConfigError, match=r'nss:= is not a declared arg'):
        load_launch(path, arguments=[('nss', '/v2')])


@pytest.mark.ros
def test_find_pkg_prefix_gives_a_real_node_the_packages_install_prefix(spawn, tmp_path):
    """``$(find-pkg-prefix uav_sim)`` is the package's install prefix (install/uav_sim of the
    workspace): the sim reads the SC1 parameter file under it (its scenario is SC0 without)
    and gets it in its environment, as the launcher started it."""
    _, proc = _launch(spawn, tmp_path, SIM_NODE + """\
      param:
        - from: $(find-pkg-prefix uav_sim)/share/uav_sim/config/sim_sc1.yaml
        - {name: cameras, value: false}
      env: [{name: UAV_SIM_PREFIX, value: $(find-pkg-prefix uav_sim)}]
""")
    out = proc.wait_line('sim ready', timeout=40)
    assert 'sim ready: mode=lockstep scenario=SC1' in out, out[-2000:]
    with open(f'/proc/{_pid_of(out, "sim")}/environ', 'rb') as f:
        env = dict(item.split(b'=', 1) for item in f.read().split(b'\0') if b'=' in item)
    assert env[b'UAV_SIM_PREFIX'].decode() == str(ROOT / 'install' / 'uav_sim')
    assert _sigint_and_wait(proc, 20) == 0


def _standard_form_errors(data, where='launch'):
    """Check a launch mapping against the launch / launch_ros frontend YAML form: one root
    ``launch`` list of one-key actions; the attributes each action's parse() reads (launch
    Jazzy: arg, let, set_parameter, node; a node's param / remap / env entries); the types
    ``launch_yaml`` checks (text where it reads text). Independent of the launcher's parser."""
    node_attrs = {'pkg', 'exec', 'name', 'namespace', 'exec_name', 'args', 'ros_args', 'param',
                  'remap', 'env', 'output', 'on_exit', 'respawn', 'respawn_delay',
                  'respawn_max_retries', 'sigterm_timeout', 'sigkill_timeout', 'cwd',
                  'launch-prefix', 'shell', 'emulate_tty', 'if', 'unless'}
    tags = {'arg': {'name', 'default', 'description', 'choices'}, 'let': {'name', 'value'},
            'set_parameter': {'name', 'value'}, 'node': node_attrs}
    errors = []
    if not isinstance(data, dict) or list(data) != ['launch'] or not isinstance(
            data['launch'], list):
        return ['root: expected exactly one key launch holding a list']
    for i, action in enumerate(data['launch']):
        if not isinstance(action, dict) or len(action) != 1:
            errors.append(f'{where}[{i}]: not a one-key mapping')
            continue
        (tag, body), = action.items()
        if tag not in tags:
            errors.append(f'{where}[{i}]: tag {tag} not checked here')
            continue
        errors += [f'{where}[{i}].{tag}.{k}: not an attribute' for k in set(body) - tags[tag]]
        for k in ('name', 'value', 'default', 'pkg', 'exec', 'namespace', 'args', 'on_exit',
                  'sigterm_timeout', 'sigkill_timeout'):
            if k in body and not isinstance(body[k], str) and not (
                    tag in ('arg', 'let') and k in ('default', 'value')) and not (
                    k.endswith('timeout') and isinstance(body[k], float)):
                errors.append(f'{where}[{i}].{tag}.{k}: launch_yaml reads text, got '
                              f'{type(body[k]).__name__}')
        for j, p in enumerate(body.get('param', []) if tag == 'node' else []):
            if not (set(p) == {'from'} or {'name'} <= set(p) <= {'name', 'value', 'type'}):
                errors.append(f'{where}[{i}].node.param[{j}]: {sorted(p)}')
        for j, r in enumerate(body.get('remap', []) if tag == 'node' else []):
            if set(r) != {'from', 'to'}:
                errors.append(f'{where}[{i}].node.remap[{j}]: {sorted(r)}')
        if tag == 'node' and 'exec' not in body:
            errors.append(f'{where}[{i}].node: no exec')
    return errors


def _launch_files():
    import glob
    found = sorted(set(glob.glob(str(ROOT / 'src/*/launch/*.yaml')) +
                       glob.glob(str(ROOT / 'src/*/config/graph_*.yaml'))))
    assert len(found) >= 5, found
    return found


def test_every_launch_file_is_in_the_standard_ros2_launch_form_and_loads():
    """The schema test of the repo's launch files: the form ros2 launch reads (checked
    independently above) and the launcher's own strict parser (which refuses anything else)."""
    import yaml
    from uav_common.launch_config import load_launch
    for path in _launch_files():
        data = yaml.safe_load(open(path))
        assert _standard_form_errors(data) == [], path
        spec = load_launch(path)
        assert spec.nodes and all(n.namespace == '/uav' for n in spec.nodes), path
        sims = [n for n in spec.nodes if n.executable == 'sim_node']
        assert all(n.shutdown_on_exit for n in sims), path     # the graph ends with its sim
    # the checker itself rejects the project's former form
    assert _standard_form_errors({'namespace': 'uav', 'nodes': []})


@pytest.mark.ros
def test_ros2_launch_stand_in_takes_a_package_and_a_file_with_arguments(tmp_path):
    """``ros2 launch uav_common demo.yaml namespace:=...``: the file found in the package's
    share directory, as ros2 launch finds it; a bad argument is named."""
    import subprocess
    res = subprocess.run([str(ROOT / 'scripts/bin/ros2'), 'launch', 'uav_common', 'demo.yaml',
                          'nope:=1'], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "nope:= is not a declared arg" in res.stderr
    assert 'share/uav_common/launch/demo.yaml' in res.stderr
    res = subprocess.run([str(ROOT / 'scripts/bin/ros2'), 'launch', 'uav_common', 'none.yaml'],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "no file 'none.yaml'" in res.stderr


@pytest.mark.ros
def test_demo_runs_in_another_namespace_given_as_a_launch_argument(spawn, tmp_path):
    path = tmp_path / 'g.yaml'
    path.write_text(GOOD)
    proc = spawn([sys.executable, '-m', 'uav_common.launcher', path, 'ns:=other'])
    out = proc.wait_for(lambda o: o.count('[launch] started') == 3 and 'received' in o,
                        timeout=40)
    assert '[other.listener]' in out and '__ns:=/other' in out
    assert _sigint_and_wait(proc, 20) == 0
    assert '[launch] all nodes exited' in proc.output


def test_shutdown_escalates_sigint_to_sigterm_then_sigkill_per_node(tmp_path):
    """As ros2 launch: SIGINT, then SIGTERM after the node's sigterm_timeout, then SIGKILL
    after its sigkill_timeout (real processes that ignore the first signals)."""
    import io
    import subprocess
    from uav_common.launch_config import LaunchSpec, NodeSpec
    from uav_common.launcher import _Proc, Launcher
    ignore_int = 'import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); ' \
                 'print("up", flush=True); time.sleep(60)'
    ignore_both = ignore_int.replace('time.sleep', 'signal.signal(signal.SIGTERM, '
                                     'signal.SIG_IGN); time.sleep')
    out = io.StringIO()
    specs = [NodeSpec(name=n, package='p', executable='e', namespace='/', sigterm_timeout=0.5,
                      sigkill_timeout=0.5) for n in ('soft', 'hard')]
    launcher = Launcher(LaunchSpec(source='t', nodes=tuple(specs)), out=out)
    for spec, code in zip(specs, (ignore_int, ignore_both)):
        popen = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE,
                                 stderr=subprocess.STDOUT, start_new_session=True)
        assert popen.stdout.readline().strip() == b'up'
        proc = _Proc(spec, popen)
        proc.reader = __import__('threading').Thread(target=launcher._pump, args=(proc,))
        proc.reader.start()
        launcher._procs.append(proc)
    t0 = time.monotonic()
    launcher.shutdown()
    took = time.monotonic() - t0
    text = out.getvalue()
    assert 'soft did not exit within 0.5 s of SIGINT: sending SIGTERM' in text
    assert 'hard did not exit within 0.5 s of SIGTERM: sending SIGKILL' in text
    assert 'soft did not exit within 0.5 s of SIGTERM' not in text
    codes = [p.popen.returncode for p in launcher._procs]
    assert codes == [-signal.SIGTERM, -signal.SIGKILL] and took < 5.0


# The launcher's supervision loop with one live node (a sleep); request_stop is called at the
# k-th line the main thread runs once the loop is up, as a SIGTERM handler may run there (a
# handler runs in the main thread between two bytecodes, wherever it is). A stop request that
# takes a lock the loop may hold (threading.Event.set inside Event.wait) never returns there.
_STOP_AT_EVERY_LINE = r"""
import faulthandler, io, signal, subprocess, sys, threading
from uav_common.launch_config import LaunchSpec, NodeSpec
from uav_common.launcher import _Proc, Launcher
for k in range(1, int(sys.argv[1]) + 1):
    faulthandler.dump_traceback_later(10, exit=True)   # a hang: the stacks, exit 1
    # short escalation: a node that ignores SIGINT (inherited SIG_IGN) costs 1 s, not 5
    spec = NodeSpec(name='n', package='p', executable='e', namespace='/', sigterm_timeout=0.5,
                    sigkill_timeout=0.5)
    launcher = Launcher(LaunchSpec(source='t', nodes=(spec,)), out=io.StringIO())
    lines = [0]

    def tracer(frame, event, arg):
        if event == 'line':
            lines[0] += 1
            if lines[0] == k:
                launcher.request_stop('SIGTERM')
        return tracer

    def start():
        popen = subprocess.Popen(['sleep', '60'], stdout=subprocess.PIPE,
                                 start_new_session=True,
                                 preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        proc = _Proc(spec, popen)
        proc.reader = threading.Thread(target=launcher._pump, args=(proc,), daemon=True)
        proc.reader.start()
        launcher._procs.append(proc)
        sys._getframe(1).f_trace = tracer     # run()'s own lines, then every call's
        sys.settrace(tracer)      # (the main thread only)
    launcher.start = start
    launcher.run()
    sys.settrace(None)
    assert launcher._procs[0].popen.returncode is not None
print('stopped at every line', flush=True)
"""


def test_a_stop_request_at_any_line_of_the_main_loop_stops_the_graph():
    """A SIGTERM (a trainer's kill -9 through PR_SET_PDEATHSIG) or SIGINT (stop_graph) handler
    may run at any line of the launcher's main thread; the graph stops wherever it lands."""
    import subprocess
    res = subprocess.run([sys.executable, '-c', _STOP_AT_EVERY_LINE, '60'],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and 'stopped at every line' in res.stdout, \
        res.stdout[-2000:] + res.stderr[-4000:]


@pytest.mark.ros
def test_ros2_run_stand_in_resolves_through_the_ament_index():
    import subprocess
    res = subprocess.run([str(ROOT / 'scripts/bin/ros2'), 'run', 'uav_common', 'nope'],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode != 0 and "no executable 'nope' in package 'uav_common'" in res.stderr


@pytest.mark.ros
def test_nodes_do_not_outlive_a_killed_launcher(spawn, tmp_path):
    _, proc = _launch(spawn, tmp_path, GOOD)
    out = proc.wait_for(lambda o: o.count('[launch] started') == 3 and '[listener] [INFO]' in o,
                        timeout=40)
    pids = [_pid_of(out, n) for n in ('talker', 'listener', 'listener2')]
    os.kill(proc.popen.pid, signal.SIGKILL)
    # an orphan would live on for good; a node that got its SIGTERM (PR_SET_PDEATHSIG) shuts
    # rclpy and DDS down, which took over 10 s once on the 2 cores beside a training run
    deadline = time.monotonic() + 30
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


@pytest.mark.ros
def test_run_node_counts_a_failed_take_after_shutdown_as_a_clean_stop():
    """SIGINT can shut the context down while rclpy's executor is taking a message (a native
    failure inside its ``_take_subscription``, seen once in CI on a real-time node): after the
    shutdown that exits 0; the same failed take while the context is up, and a callback's own
    error after the shutdown, still fail."""
    import subprocess
    code = '''if True:
        import time, rclpy
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import String
        from uav_common.node_main import run_node

        def make():
            node = rclpy.create_node('taker')
            node.sub = node.create_subscription(String, 'x', lambda m: None, 10)
            node.pub = node.create_publisher(String, 'x', 10)
            t0 = time.time()
            while node.sub.get_publisher_count() == 0 and time.time() - t0 < 10:
                time.sleep(0.05)
            return node

        def failed_take(node, shutdown=False):
            """rclpy's real take of a waiting message fails (no usable type support)."""
            executor = SingleThreadedExecutor(context=node.context)
            node.pub.publish(String(data='a'))
            time.sleep(0.3)
            if shutdown:
                rclpy.shutdown()              # what the SIGINT handler does, on its thread
            real = type(String)
            meta = type('Meta', (type,), {k: getattr(real, k) for k in (
                '_CREATE_ROS_MESSAGE', '_DESTROY_ROS_MESSAGE', '_TYPE_SUPPORT')}
                | {'_CONVERT_TO_PY': None})

            class Broken:
                handle, msg_type, raw = node.sub.handle, meta('T', (), {}), False
                _callback_type = node.sub._callback_type
            executor._take_subscription(Broken)

        def after_shutdown(node):
            failed_take(node, shutdown=True)

        def callback_error(node):
            rclpy.shutdown()
            raise RuntimeError('a callback failed')
        print(run_node(make, [], spin=after_shutdown))
        for spin in (failed_take, callback_error):
            try:
                run_node(make, [], spin=spin)
            except Exception as exc:
                print('raised', type(exc).__name__)
        '''
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ['0', 'raised', 'TypeError', 'raised', 'RuntimeError'], (
        out.stdout + out.stderr[-2000:])


@pytest.mark.ros
def test_run_node_cleans_up_only_once_the_signal_thread_has_shut_the_context_down():
    """rclpy handles SIGINT on a thread of its own that shuts the context down after Python's
    KeyboardInterrupt is raised; a node destroyed before that raced the thread and hung for good
    (a demo talker in CI). run_node destroys the node only once the context is down; a
    KeyboardInterrupt that no signal follows still ends in a clean exit."""
    import subprocess
    code = '''if True:
        import threading, rclpy
        from uav_common.node_main import run_node
        seen = []

        def make():
            node = rclpy.create_node('stopper')
            destroy = node.destroy_node

            def recorded():
                seen.append(rclpy.ok())
                destroy()
            node.destroy_node = recorded
            return node

        def signalled(node):
            # the signal's order: KeyboardInterrupt at once, the context down a little later
            threading.Timer(0.3, rclpy.shutdown).start()
            raise KeyboardInterrupt

        def no_signal(node):
            raise KeyboardInterrupt
        print(run_node(make, [], spin=signalled), run_node(make, [], spin=no_signal), *seen)
        '''
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    # destroyed after the shutdown the first time; without one, destroyed anyway
    assert out.stdout.split() == ['0', '0', 'False', 'True'], out.stdout + out.stderr[-2000:]


@pytest.mark.ros
def test_make_demo_runs_the_demo_launch_file_and_stops_cleanly():
    """The README's ``make demo``: the standard-form demo.yaml for 8 s, then SIGINT, exit 0."""
    import subprocess
    res = subprocess.run(['make', '-s', 'demo'], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert '[listener]' in res.stdout and 'received' in res.stdout
    assert '[launch] all nodes exited (SIGINT)' in res.stdout


def test_a_training_graph_is_found_by_package_and_takes_another_namespace():
    """The README's ``ros2 launch uav_agent graph_sc0.yaml namespace:=uav2``: found in the
    package's share as ros2 launch finds it, every node moved to /uav2."""
    from uav_common.launch_config import find_launch_file, load_launch
    path = find_launch_file('uav_agent', 'graph_sc0.yaml')
    assert path.name == 'graph_sc0.yaml' and 'share/uav_agent' in str(path)
    spec = load_launch(path, arguments=[('namespace', 'uav2')])
    assert {n.executable for n in spec.nodes} == {'sim_node', 'recorder'}
    assert all(n.namespace == '/uav2' for n in spec.nodes)
    assert [n.package for n in spec.nodes if n.executable == 'recorder'] == ['uav_bag']


@pytest.mark.ros
def test_sigusr1_prints_a_nodes_python_stacks_and_it_runs_on(spawn, tmp_path):
    _, proc = _launch(spawn, tmp_path, GOOD)
    out = proc.wait_for(lambda o: o.count('[launch] started') == 3 and 'received' in o,
                        timeout=40)
    listener = _pid_of(out, 'listener')
    os.kill(listener, signal.SIGUSR1)
    out = proc.wait_for(lambda o: 'most recent call first' in o and 'spin' in o, timeout=10)
    assert '[listener] ' in out.split('most recent call first')[0].splitlines()[-1]
    os.kill(listener, 0)    # still alive
    assert _sigint_and_wait(proc, 10) == 0
