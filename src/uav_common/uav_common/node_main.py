"""The Jazzy entry-point idiom, once, and the parameter check every node makes.

Init, spin, clean shutdown on Ctrl-C or SIGTERM (:func:`run_node`); unknown parameters refused
(:func:`reject_unknown_parameters`).
"""
import sys


def reject_unknown_parameters(node) -> None:
    """Raise ValueError naming overrides the node never declared (rclpy ignores them silently).

    Call it after the node declared all of its parameters: a typo such as ``total_step:=``
    then stops the node instead of running with the default. ``node`` is an rclpy Node
    (duck-typed: this module does not import rclpy at load time).
    """
    overrides = getattr(node, '_parameter_overrides', {}) or {}
    declared = set(node._parameters) | {'use_sim_time'}
    unknown = sorted(set(overrides) - declared)
    if unknown:
        raise ValueError(f'{node.get_name()}: unknown parameters {unknown}; declared: '
                         f'{sorted(declared)}')


def run_node(make_node, args=None, spin=None):
    """Create a node with ``make_node()``, spin it until shutdown, clean up. Returns exit code.

    ``spin(node)`` replaces ``rclpy.spin(node)`` when given (for nodes that drive their own loop).
    rclpy's own signal handlers (SIGINT and SIGTERM in Jazzy) shut the context down, which wakes
    a blocked ``spin`` (a Python-level handler would not run until the wait returned).
    An rcl error raised after the context was shut down counts as a shutdown too. Exceptions
    other than the shutdown ones propagate after cleanup so the process exits non-zero with a
    traceback.
    """
    import rclpy
    from rclpy._rclpy_pybind11 import RCLError
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=args if args is not None else sys.argv)
    node = None
    try:
        node = make_node()
        if spin is None:
            rclpy.spin(node)
        else:
            spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # a node driving its own loop can publish just after SIGINT/SIGTERM shut the context
        # down ("publisher's context is invalid"): that is a clean stop, not a failure
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
