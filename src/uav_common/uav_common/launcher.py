"""Process launcher: runs a launch file of the standard ``ros2 launch`` YAML form.

    launch FILE [name:=value ...]        (ros2 launch FILE ... through scripts/bin/ros2)
    launch PACKAGE FILE [name:=value ...]

The form and its subset: :mod:`uav_common.launch_config`. Each node runs as its own process
(own session, so the launcher decides who gets which signal). Every line a node prints is
prefixed with ``[name]``. SIGINT/SIGTERM to the launcher is forwarded as SIGINT to every node;
as with ros2 launch, a node still alive ``sigterm_timeout`` later gets SIGTERM, and SIGKILL
``sigkill_timeout`` after that. When a node marked ``on_exit: shutdown`` exits, the launcher
stops the rest: exit 0 if it exited 0, else 1 naming the node and its exit code. Another node
may exit and the graph goes on; the launcher ends when every node has exited.

Executables are resolved as ``ros2 run`` does: ``<prefix>/lib/<package>/<executable>`` with the
prefix from the ament index on ``AMENT_PREFIX_PATH``, so a launch file runs unchanged on a full
ROS 2 install. Pure Python (no rclpy).
"""
import argparse
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from uav_common.launch_config import find_launch_file, LaunchConfigError, load_launch
from uav_common.process import die_with_parent


class ExecutableNotFound(LaunchConfigError):
    """A package or executable that the ament index does not know."""


def find_executable(package, executable):
    """Return the path of ``executable`` of ``package`` as ``ros2 run`` would find it."""
    from ament_index_python.packages import get_package_prefix, PackageNotFoundError
    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError:
        raise ExecutableNotFound(
            f'package {package!r} not found in the ament index (AMENT_PREFIX_PATH); '
            'did you build and source env.sh?') from None
    path = Path(prefix) / 'lib' / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise ExecutableNotFound(f'no executable {executable!r} in package {package!r} '
                                 f'(looked for {path})')
    return str(path)


def node_command(spec, executable_path):
    """Argv of one node: the executable, its arguments, then the ROS arguments."""
    cmd = [executable_path, *spec.arguments, '--ros-args', '-r', f'__node:={spec.name}',
           '-r', f'__ns:={spec.namespace}']
    for entry in spec.parameters:             # in file order: later ones win
        if entry[0] == 'file':
            cmd += ['--params-file', entry[1]]
        else:
            cmd += ['-p', f'{entry[1]}:={entry[2]}']
    for src, dst in spec.remappings:
        cmd += ['-r', f'{src}:={dst}']
    return cmd + list(spec.ros_arguments)


class _Proc:
    def __init__(self, spec, popen):
        self.spec = spec
        self.popen = popen
        self.reader = None


class Launcher:
    """Run a :class:`~uav_common.launch_config.LaunchSpec` until it ends; see module doc."""

    def __init__(self, spec, out=None):
        self.spec = spec
        self._out = out or sys.stdout
        self._lock = threading.Lock()
        self._procs = []
        # a plain flag, not a threading.Event: the SIGINT/SIGTERM handlers set it, and a handler
        # runs in the main thread between two of its bytecodes, maybe while the main loop holds
        # the Event's (non-reentrant) lock inside Event.wait: Event.set() there never returned,
        # and a launcher whose trainer was kill -9ed (SIGTERM by PR_SET_PDEATHSIG) kept its
        # sim and recorder running for good
        self._stopping = False
        self._stop_reason = None

    def _print(self, line):
        with self._lock:
            self._out.write(line if line.endswith('\n') else line + '\n')
            self._out.flush()

    def _pump(self, proc):
        prefix = f'[{proc.spec.label or proc.spec.name}] '
        for raw in iter(proc.popen.stdout.readline, b''):
            self._print(prefix + raw.decode('utf-8', 'replace').rstrip('\n'))
        proc.popen.stdout.close()

    def request_stop(self, reason='signal'):
        """Ask the launcher to shut the graph down (thread- and signal-safe: it takes no lock)."""
        if self._stop_reason is None:
            self._stop_reason = reason
        self._stopping = True

    def start(self):
        """Resolve every executable first (fail before starting anything), then start all."""
        commands = []
        for i, node in enumerate(self.spec.nodes):
            try:
                exe = find_executable(node.package, node.executable)
            except ExecutableNotFound as exc:
                key = 'pkg' if 'not found in the ament index' in str(exc) else 'exec'
                raise ExecutableNotFound(f'{self.spec.source}: node {node.name}: {key}: '
                                         f'{exc}') from None
            commands.append((node, node_command(node, exe)))
        for spec, cmd in commands:
            env = dict(os.environ)
            env.update(dict(spec.env))
            env.setdefault('PYTHONUNBUFFERED', '1')
            env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
            popen = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=env, start_new_session=True,
                                     preexec_fn=die_with_parent)
            proc = _Proc(spec, popen)
            proc.reader = threading.Thread(target=self._pump, args=(proc,), daemon=True)
            proc.reader.start()
            self._procs.append(proc)
            self._print(f'[launch] started {spec.name} (pid {popen.pid}): {" ".join(cmd)}')

    def _signal_all(self, sig):
        for proc in self._procs:
            if proc.popen.poll() is None:
                try:
                    os.killpg(proc.popen.pid, sig)
                except ProcessLookupError:
                    pass

    def _escalate(self, sig, after_s, what):
        """Wait up to each live node's ``after_s(spec)`` [s], then send ``sig`` to it."""
        start = time.monotonic()
        pending = [p for p in self._procs if p.popen.poll() is None]
        while pending:
            now = time.monotonic() - start
            for proc in list(pending):
                if proc.popen.poll() is not None:
                    pending.remove(proc)
                elif now >= after_s(proc.spec):
                    self._print(f'[launch] {proc.spec.name} did not exit within '
                                f'{after_s(proc.spec):g} s of {what}: sending {sig.name}')
                    try:
                        os.killpg(proc.popen.pid, sig)
                    except ProcessLookupError:
                        pass
                    pending.remove(proc)
            time.sleep(0.02)

    def shutdown(self):
        """SIGINT every live node, then SIGTERM and SIGKILL those that stay; wait for all.

        The delays are each node's ``sigterm_timeout`` and ``sigkill_timeout`` (ros2 launch's).
        """
        self._signal_all(signal.SIGINT)
        self._escalate(signal.SIGTERM, lambda s: s.sigterm_timeout, 'SIGINT')
        self._escalate(signal.SIGKILL, lambda s: s.sigkill_timeout, 'SIGTERM')
        for proc in self._procs:
            proc.popen.wait()
            proc.reader.join(timeout=2.0)

    def run(self):
        """Start the graph and supervise it. Returns the launcher's exit code."""
        self.start()
        code = 0
        reported = set()
        while not self._stopping:
            for proc in self._procs:
                rc = proc.popen.poll()
                if rc is None or proc.spec.name in reported:
                    continue
                reported.add(proc.spec.name)
                if rc == 0 and proc.spec.shutdown_on_exit:
                    self._print(f'[launch] {proc.spec.name} finished: shutting down the graph')
                    self.request_stop('finished')
                elif proc.spec.shutdown_on_exit:
                    self._print(f'[launch] ERROR: node {proc.spec.name} (on_exit: shutdown) '
                                f'exited with code {rc}: shutting down the graph')
                    code = 1
                    self.request_stop(f'{proc.spec.name} exited with code {rc}')
                else:
                    self._print(f'[launch] {proc.spec.name} exited with code {rc} (the '
                                'graph goes on)')
            if len(reported) == len(self._procs):
                self.request_stop('every node exited')
            time.sleep(0.05)         # a handler sets the flag; it is seen within 50 ms
        self.shutdown()
        self._print(f'[launch] all nodes exited ({self._stop_reason})')
        return code


def main(argv=None):
    """``launch FILE``: run a launch YAML; exit 0 clean stop, 1 a node died, 2 bad input."""
    parser = argparse.ArgumentParser(prog='launch', description=__doc__.splitlines()[0])
    parser.add_argument('what', nargs='+', metavar='[PACKAGE] FILE [name:=value ...]',
                        help='a launch YAML (or a package and a file of its share/launch), '
                             'then launch arguments')
    args = parser.parse_args(argv)
    words = [w for w in args.what if ':=' not in w]
    given = [tuple(w.split(':=', 1)) for w in args.what if ':=' in w]
    parent = os.getppid()
    die_with_parent()
    if os.getppid() != parent:  # the parent died before prctl took effect
        return 1
    try:
        if len(words) == 2:
            path = find_launch_file(*words)
        elif len(words) == 1:
            path = words[0]
        else:
            raise LaunchConfigError(f'expected FILE or PACKAGE FILE, got {words}')
        spec = load_launch(path, arguments=given)
        launcher = Launcher(spec)
        signal.signal(signal.SIGINT, lambda *_: launcher.request_stop('SIGINT'))
        signal.signal(signal.SIGTERM, lambda *_: launcher.request_stop('SIGTERM'))
        code = launcher.run()
    except LaunchConfigError as exc:
        sys.stderr.write(f'launch: error: {exc}\n')
        return 2
    return code


if __name__ == '__main__':
    sys.exit(main())
