"""Shared fixtures: loopback DDS profile, a private ROS domain per session, process helpers."""
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import threading
import time

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / 'config' / 'fastdds_loopback.xml'

# Before any node starts: DDS stays on loopback, whatever the caller's shell had.
os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(PROFILE)
os.environ['FASTDDS_DEFAULT_PROFILES_FILE'] = str(PROFILE)
os.environ['RMW_IMPLEMENTATION'] = 'rmw_fastrtps_cpp'
# A domain of our own, whatever the shell had (env.sh exports 42, the domain of every graph a
# user starts by hand): a graph running elsewhere on this machine, or a second test run, must
# not publish into these tests. UAV_TEST_DOMAIN_ID picks one on purpose.
TEST_DOMAIN = os.environ.get('UAV_TEST_DOMAIN_ID') or str(
    random.Random(f'{os.getpid()}-{time.time_ns()}').choice(
        [d for d in range(1, 100) if d not in (42, 71)]))   # 42: env.sh, 71: standin_flight
os.environ['ROS_DOMAIN_ID'] = TEST_DOMAIN
# Every process a test starts inherits this mark: what still runs after a test's teardown is
# found by it (see _no_process_left_behind).
SESSION_MARK = f'UAV_TEST_SESSION={os.getpid()}-{time.time_ns()}'
os.environ['UAV_TEST_SESSION'] = SESSION_MARK.split('=', 1)[1]
os.environ.setdefault('UAV_WS', str(ROOT))
os.environ['PYTHONUNBUFFERED'] = '1'
os.environ['RCUTILS_COLORIZED_OUTPUT'] = '0'

sys.path.insert(0, str(ROOT / 'tests'))


class Proc:
    """A child process whose combined output is collected line by line in the background."""

    def __init__(self, argv, env=None, cwd=None):
        full_env = dict(os.environ)
        full_env.update(env or {})
        self.argv = [str(a) for a in argv]
        self.popen = subprocess.Popen(self.argv, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                      env=full_env, cwd=cwd, start_new_session=True)
        self.lines = []
        self._cv = threading.Condition()
        self._reader = threading.Thread(target=self._pump, daemon=True)
        self._reader.start()

    def _pump(self):
        for raw in iter(self.popen.stdout.readline, b''):
            with self._cv:
                self.lines.append(raw.decode('utf-8', 'replace').rstrip('\n'))
                self._cv.notify_all()
        with self._cv:
            self._cv.notify_all()

    @property
    def output(self):
        """All output so far, one string."""
        with self._cv:
            return '\n'.join(self.lines)

    def wait_for(self, predicate, timeout):
        """Wait until ``predicate(output)`` is true; fail the test with the output if not."""
        deadline = time.monotonic() + timeout
        with self._cv:
            while True:
                text = '\n'.join(self.lines)
                if predicate(text):
                    return text
                left = deadline - time.monotonic()
                if left <= 0 or (self.popen.poll() is not None and not self._reader.is_alive()):
                    break
                self._cv.wait(min(left, 0.2))
        pytest.fail(f'timed out after {timeout} s waiting on {self.argv[:3]}; '
                    f'rc={self.popen.poll()} output:\n{self.output[-4000:]}')

    def wait_line(self, text, timeout=30.0):
        """Wait for ``text`` in the output."""
        return self.wait_for(lambda out: text in out, timeout)

    def signal(self, sig=signal.SIGINT):
        """Send a signal to the process group."""
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, sig)

    def wait(self, timeout):
        """Wait for exit; returns the exit code, fails the test on timeout."""
        try:
            rc = self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            pytest.fail(f'{self.argv[:3]} did not exit within {timeout} s; output:\n'
                        f'{self.output[-4000:]}')
        self._reader.join(timeout=5)
        return rc

    def kill(self):
        """SIGKILL the process group and reap it.

        The group is killed even when its leader has exited: a script that started nodes and
        died would otherwise leave them running into the next tests.
        """
        try:
            os.killpg(self.popen.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        self.popen.wait()


def _marked_processes():
    """{pid: cmdline} of the live processes (not zombies) that carry this session's mark."""
    found = {}
    mark = SESSION_MARK.encode()
    for entry in os.listdir('/proc'):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f'/proc/{entry}/environ', 'rb') as f:
                if mark not in f.read().split(b'\0'):
                    continue
            with open(f'/proc/{entry}/stat') as f:
                if f.read().rsplit(')', 1)[1].split()[0] == 'Z':
                    continue
            with open(f'/proc/{entry}/cmdline', 'rb') as f:
                found[int(entry)] = f.read().replace(b'\0', b' ').decode('utf-8', 'replace')
        except (OSError, IndexError):
            continue
    return found


_LEFT_KEY = pytest.StashKey[list]()


def pytest_configure(config):
    """Start the run's list of processes left behind by tests."""
    config.stash[_LEFT_KEY] = []


def pytest_report_header(config):
    """Name the run's DDS domain in the report header."""
    return f'ROS_DOMAIN_ID={TEST_DOMAIN} (private to this run)'


@pytest.fixture(autouse=True)
def _no_process_left_behind(request):
    """Processes a test started and that outlive its teardown are killed and reported.

    A node orphaned by one test would otherwise publish into every later test of the run
    (a stray graph in ``/uav``). Processes of wider-scoped fixtures (alive before the test)
    are left alone. Grace: 10 s for shutdowns that follow a parent's death.
    """
    before = set(_marked_processes())
    yield
    deadline = time.monotonic() + 10
    left = {}
    while True:
        left = {p: c for p, c in _marked_processes().items() if p not in before}
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    _kill_and_list(request.config, left, f'{request.node.nodeid} left')


def _kill_and_list(config, left, who):
    """SIGKILL the processes ``left`` ({pid: cmdline}) and list them for the run's summary."""
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    if left:
        config.stash[_LEFT_KEY].append('\n'.join(
            [f'{who} {len(left)} process(es) running (killed):']
            + [f'  {pid}: {cmd[:200]}' for pid, cmd in sorted(left.items())]))


def pytest_sessionfinish(session, exitstatus):
    """Sweep once more at the end: what a wider-scoped fixture's teardown left behind."""
    _kill_and_list(session.config, _marked_processes(), 'the end of the run found')


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """List the processes tests left running, if any."""
    left = config.stash.get(_LEFT_KEY, [])
    if left:
        terminalreporter.section('processes left running by tests (killed)')
        for block in left:
            terminalreporter.line(block)


@pytest.fixture
def spawn():
    """Start processes with ``spawn(argv, env=None)``; all are killed at teardown."""
    procs = []

    def _spawn(argv, env=None, cwd=None):
        proc = Proc(argv, env=env, cwd=cwd)
        procs.append(proc)
        return proc

    yield _spawn
    for proc in procs:
        proc.signal(signal.SIGINT)
    deadline = time.monotonic() + 5
    for proc in procs:
        try:
            proc.popen.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
        proc.kill()


@pytest.fixture
def ros_node():
    """An rclpy context and node in the test process: ``ros_node(name)``; shut down at teardown."""
    import rclpy
    from rclpy.context import Context
    created = []

    def _make(name):
        ctx = Context()
        rclpy.init(context=ctx)
        node = rclpy.create_node(name, context=ctx)
        created.append((ctx, node))
        return node

    yield _make
    for ctx, node in created:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


#: repo scripts that start ROS nodes themselves (run through python or bash)
_NODE_SCRIPTS = ('train.sh', 'curriculum.sh', 'standin_flight.py', 'sim_to_real.py', 'soak.py',
                 'bench_sim.py', 'bench_bag.py', 'bench_agent.py', 'bench_encoder.py',
                 'standin_driver.py')


def _shell_commands(text):
    """Split a shell string into its commands' words (at ``;``, ``&&``, ``||``, ``|``)."""
    import shlex
    try:
        lexer = shlex.shlex(text, posix=True, punctuation_chars=True)
        tokens = list(lexer)
    except ValueError:          # not shell words: plain split
        tokens = text.split()
    commands, current = [], []
    for token in tokens:
        if token in (';', '&&', '||', '|', '&'):
            commands.append(current)
            current = []
        else:
            current.append(token)
    return [c for c in commands + [current] if c]


def _starts_ros(argv):
    """Tell whether ``argv`` (a Popen argument) starts a ROS process.

    A command ``ros2`` or ``make`` (every target but ``lint`` builds and runs nodes), or any
    word that is an executable of the workspace's install/ or a script of
    :data:`_NODE_SCRIPTS`; a shell string (``shell=True``, ``bash -c``) command by command.
    """
    if isinstance(argv, (bytes, os.PathLike)):
        argv = [os.fsdecode(argv)]
    if isinstance(argv, str):
        commands = _shell_commands(argv)
    else:
        words = [os.fsdecode(a) for a in argv]
        commands = [words] if words else []
        if len(words) > 2 and Path(words[0]).name in ('bash', 'sh') and '-c' in words:
            commands += _shell_commands(words[words.index('-c') + 1])
    install = str(ROOT / 'install') + os.sep
    for words in commands:
        first = Path(words[0]).name
        if first == 'ros2' or (first == 'make' and 'lint' not in words[1:]):
            return True
        for word in words:
            path = word if os.path.isabs(word) else str(ROOT / word)
            in_install = path.startswith(install) and '/lib/' in word
            if in_install or Path(word).name in _NODE_SCRIPTS:
                return True
    return False


@pytest.fixture(autouse=True)
def _no_ros_process_unless_marked(request, monkeypatch):
    """Fail a test not marked ``ros`` that starts a ROS process or calls ``rclpy.init``.

    README: ``make test-fast`` runs the tests that start none (``-m "not ros"``).
    """
    if request.node.get_closest_marker('ros') is not None:
        yield
        return
    real_init = subprocess.Popen.__init__

    def _guarded(self, args, *rest, **kwargs):
        if _starts_ros(args):
            raise AssertionError(f'{request.node.nodeid} starts a ROS process ({args!r}) '
                                 'but is not marked @pytest.mark.ros')
        real_init(self, args, *rest, **kwargs)

    monkeypatch.setattr(subprocess.Popen, '__init__', _guarded)
    import rclpy     # a dependency of the workspace: always there

    def _no_init(*args, **kwargs):
        raise AssertionError(f'{request.node.nodeid} calls rclpy.init but is not marked '
                             '@pytest.mark.ros')
    monkeypatch.setattr(rclpy, 'init', _no_init)
    yield


def spin_until(node, predicate, timeout):
    """Spin ``node`` until ``predicate()`` is true or ``timeout`` [s] passes; return the result."""
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            executor.spin_once(timeout_sec=0.05)
        return bool(predicate())
    finally:
        executor.remove_node(node)
