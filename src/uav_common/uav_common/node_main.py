"""The Jazzy entry-point idiom, once, and the parameter check every node makes.

Init, spin, clean shutdown on Ctrl-C or SIGTERM (:func:`run_node`); unknown parameters refused
(:func:`reject_unknown_parameters`).
"""
import sys
import time


_ARGV = {'argv': None}
"""The arguments :func:`run_node` gave ``rclpy.init`` (the overrides come from them)."""


def described(description, default=None, between=None, read_only=True, **kw):
    """Return a ``ParameterDescriptor`` with ``description`` and the range ``between``.

    Read-only unless ``read_only`` is false. ``between`` (lo, hi): the inclusive range rcl
    checks at declaration, an integer range for an int ``default``, a floating-point one
    otherwise; ``kw``: more descriptor fields (e.g. ``type``). The one home of the parameter
    ranges of the sim, encoder, recorder, player and contract check.
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    desc = ParameterDescriptor(description=description, read_only=read_only, **kw)
    if between is not None:
        lo, hi = between
        if isinstance(default, int) and not isinstance(default, bool):
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                            to_value=float(hi), step=0.0)]
    return desc


def reject_unknown_parameters(node, argv=None) -> None:
    """Raise ValueError naming overrides the node never declared (rclpy ignores them silently).

    Call it after the node declared all of its parameters: a typo such as ``total_step:=``
    then stops the node instead of running with the default. ``node`` is an rclpy Node
    (duck-typed: this module does not import rclpy at load time); the overrides are read from
    ``argv`` (default: the arguments of :func:`run_node`, else ``sys.argv``) as rcl reads them
    (:mod:`uav_common.ros_args`), the declared names through the public ``list_parameters``.
    """
    from uav_common.ros_args import parameter_override_names
    argv = argv if argv is not None else (_ARGV['argv'] or sys.argv)
    overrides = parameter_override_names(argv, node.get_fully_qualified_name())
    declared = set(node.list_parameters([], 0).names) | {'use_sim_time'}
    unknown = sorted(overrides - declared)
    if unknown:
        raise ValueError(f'{node.get_name()}: unknown parameters {unknown}; declared: '
                         f'{sorted(declared)}')


#: exit code of a node stopped by bad input (a config, parameter, file or checkpoint)
EXIT_BAD_INPUT = 2


def _input_errors(extra=()):
    """Exception types that mean bad input, not a bug: reported in one line, exit 2."""
    from rclpy.exceptions import ParameterException
    import yaml
    return (ValueError, ParameterException, yaml.YAMLError, FileNotFoundError, *extra)


def _debug(argv):
    """Tell whether the user asked for tracebacks (UAV_DEBUG=1 or ``--log-level debug``)."""
    import os
    argv = list(argv or ())
    wants = any(a.lower() in ('debug', '--debug') or a.lower().endswith(':=debug')
                for a in argv)
    return os.environ.get('UAV_DEBUG', '') not in ('', '0') or wants


def report_bad_input(name, exc, argv=None):
    """Print the one-line error of a bad input (or the traceback when debugging)."""
    if _debug(argv if argv is not None else sys.argv):
        import traceback
        traceback.print_exception(exc)
    text = ' '.join(str(exc).split()) or type(exc).__name__
    print(f'{name}: error: {text} (UAV_DEBUG=1 for the traceback)', file=sys.stderr,
          flush=True)
    return EXIT_BAD_INPUT


def _is_rcl_error(exc):
    """Tell rcl's ``RCLError`` (a RuntimeError) by its name.

    Its class lives in rclpy's private pybind11 module, which this project does not import.
    """
    return type(exc).__name__ == 'RCLError'


def _is_shutdown_take(exc):
    """Tell a failure inside rclpy's executor taking a message from a callback's error.

    The innermost frame is a ``_take_*`` of ``rclpy/executors.py``, not a callback. rclpy's
    signal handler shuts the context down on its own thread; a take already under way can
    then fail in native code with a bare RuntimeError (pybind11's "Unable to convert call
    argument"), not an RCLError (seen once in CI on SIGINT to a real-time node).
    """
    import os
    tb, last = exc.__traceback__, None
    while tb is not None:
        last, tb = tb.tb_frame.f_code, tb.tb_next
    return (last is not None and last.co_name.startswith('_take_')
            and last.co_filename.endswith(os.path.join('rclpy', 'executors.py')))


def is_shutdown_error(exc, context_ok):
    """Tell whether ``exc``, raised while spinning, is the stop itself, not a failure.

    Only once the context is shut down (``context_ok`` false): an rcl error (e.g. a publish
    just after SIGINT: "publisher's context is invalid") or a failure inside rclpy's own take
    (:func:`_is_shutdown_take`). A callback's own error always counts as a failure.
    """
    return not context_ok and (_is_rcl_error(exc) or _is_shutdown_take(exc))


SIGNAL_SHUTDOWN_WAIT_S = 2.0
"""How long :func:`run_node` waits for rclpy's signal thread before it cleans up [s]."""


def await_signal_shutdown(context_ok, timeout=SIGNAL_SHUTDOWN_WAIT_S):
    """Wait until the context is shut down, at most ``timeout`` seconds; True if it is.

    rclpy (Jazzy) handles SIGINT/SIGTERM on a thread of its own: it first triggers every
    executor's signal guard condition, reading a list that the main thread frees when it
    destroys an executor, and only then shuts the contexts down. Meanwhile the Python handler
    raises KeyboardInterrupt in the main thread at once. A node that cleaned up straight away
    could free that list and its guard conditions under the signal thread, which may then
    hang for good (the likely cause of a demo talker that outlived SIGINT and SIGTERM in CI).
    Once the context is down, the signal thread is done with them. ``context_ok`` is
    ``rclpy.ok``; a KeyboardInterrupt that came from no signal costs ``timeout``; a second
    SIGINT meanwhile is the same stop.
    """
    end = time.monotonic() + timeout
    while context_ok():
        if time.monotonic() >= end:
            return False
        try:
            time.sleep(0.005)
        except KeyboardInterrupt:     # a second SIGINT: the same stop, keep waiting
            pass
    return True


def run_node(make_node, args=None, spin=None, input_errors=()):
    """Create a node with ``make_node()``, spin it until shutdown, clean up. Returns exit code.

    ``spin(node)`` replaces ``rclpy.spin(node)`` when given (for nodes that drive their own loop).
    rclpy's own signal handlers (SIGINT and SIGTERM in Jazzy) shut the context down, which wakes
    a blocked ``spin`` (a Python-level handler would not run until the wait returned).
    An rcl error, or a failure of rclpy's own take, raised after the context was shut down
    counts as a shutdown too (:func:`is_shutdown_error`). Bad input (a
    malformed parameter file, a wrong parameter type, a config or checkpoint that cannot be
    used: ValueError and its kind) is one line on stderr and exit code 2 (:data:`EXIT_BAD_INPUT`;
    ``UAV_DEBUG=1`` or ``--log-level debug`` adds the traceback; ``input_errors``: more such
    types, e.g. the bag package's ``BagError``). Other exceptions propagate
    after cleanup so the process exits non-zero with a traceback. ``kill -USR1 <pid>`` prints
    every thread's Python stack to stderr (a node that hangs, e.g. in shutdown, says where), as
    a crash in native code does (faulthandler). On a stop, the cleanup waits until rclpy's
    signal thread has shut the context down (:func:`await_signal_shutdown`).
    """
    import faulthandler
    import os
    import signal
    import rclpy
    from rclpy.executors import ExternalShutdownException

    argv = args if args is not None else sys.argv
    _ARGV['argv'] = list(argv)
    prog = os.path.basename(argv[0]) if argv else 'node'
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    # a crash in native code (SIGSEGV, SIGABRT, ...) prints every thread's Python stack first
    faulthandler.enable(all_threads=True)
    try:
        rclpy.init(args=argv)
    except RuntimeError as exc:   # rcl's RCLError: e.g. a malformed --params-file, a bad remap
        if not _is_rcl_error(exc):
            raise
        return report_bad_input(prog, exc, argv)
    node = None
    try:
        node = make_node()
        if spin is None:
            rclpy.spin(node)
        else:
            spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        await_signal_shutdown(rclpy.ok)
    except Exception as exc:
        # a node driving its own loop can publish just after SIGINT/SIGTERM shut the context
        # down ("publisher's context is invalid", an RCLError), or a take under way fails
        # natively: a clean stop, not a failure
        if is_shutdown_error(exc, rclpy.ok()):
            pass
        elif isinstance(exc, _input_errors(input_errors)):
            return report_bad_input(node.get_name() if node is not None else prog, exc, argv)
        else:
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
