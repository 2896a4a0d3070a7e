"""Parameters that several agent nodes declare, declared once here (imports rclpy)."""
from dataclasses import dataclass

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor

#: the SC0 target of the thesis [m, world ENU]; a real-time target until a ``target`` arrives
DEFAULT_TARGET = (0.0, 0.0, 1.7)


@dataclass(frozen=True)
class RealtimeSettings:
    """The real-time parameters of the ``policy`` and ``pid`` nodes."""

    stale_after_s: float
    """A required topic older than this [s] stops the commands."""
    target: tuple
    """Target [m, world ENU] until a ``target`` message arrives, (3,)."""
    sync_wait_s: float
    """How long an odometry waits for same-time data of the other required topics [s]."""


def declare_realtime_parameters(node, p=None):
    """Declare ``stale_after_s``, ``sync_wait_s`` and ``target``; return RealtimeSettings.

    ``p``: the node's declaring function (default :func:`declarer`).
    """
    p = p or declarer(node)
    stale = p('stale_after_s', 0.25, 'real-time: a required topic older than this [s] stops '
              'the commands (the driver\'s command timeout then cuts the motors)',
              floating_point_range=[FloatingPointRange(from_value=0.01, to_value=10.0)])
    sync = p('sync_wait_s', 0.005, 'real-time: an odometry waits this long [s] for same-time '
             'data of the other required topics, then takes the newest',
             floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1.0)])
    target = list(p('target', list(DEFAULT_TARGET), 'real-time: target [m, world ENU] until a '
                    'target message arrives'))
    if len(target) != 3:
        raise ValueError(f'parameter target={target}: expected [x, y, z]')
    if not sync < stale:
        raise ValueError(f'parameter sync_wait_s={sync} must be below stale_after_s={stale}')
    return RealtimeSettings(float(stale), tuple(float(v) for v in target), float(sync))


def declarer(node):
    """Return the one way the agent's nodes declare a parameter.

    ``p(name, default, description, **descriptor) -> value``: read-only, with its description
    (and ranges) for ``ros2 param describe``.
    """
    def p(name, default, description, **kw):
        return node.declare_parameter(name, default, ParameterDescriptor(
            description=description, read_only=True, **kw)).value
    return p


def declare_lockstep_parameters(node, p, seed_default=0):
    """Declare ``episodes``, ``seed``, ``observation_timeout_s``; return them."""
    from rcl_interfaces.msg import IntegerRange
    episodes = p('episodes', 0, 'lock-step episodes before exiting (0 = until Ctrl-C)',
                 integer_range=[IntegerRange(from_value=0, to_value=1_000_000, step=1)])
    seed = p('seed', seed_default, 'lock-step: episode i resets the sim with seed + i',
             integer_range=[IntegerRange(from_value=0, to_value=2 ** 31 - 1, step=1)])
    timeout = p('observation_timeout_s', 5.0, 'lock-step observation timeout [s]',
                floating_point_range=[FloatingPointRange(from_value=0.01, to_value=600.0)])
    return episodes, seed, timeout


def declare_flight_parameters(node, p):
    """Declare the parameters every flying node has, then refuse undeclared ones; call last.

    ``mode`` (lockstep | realtime), the lock-step and the real-time parameters; returns
    (mode, episodes, seed, observation_timeout_s, RealtimeSettings).
    """
    from uav_common import qos
    from uav_common.node_main import reject_unknown_parameters
    mode = p('mode', qos.LOCKSTEP, 'lockstep | realtime')
    episodes, seed, timeout = declare_lockstep_parameters(node, p)
    realtime = declare_realtime_parameters(node, p)
    reject_unknown_parameters(node)
    if mode not in qos.MODES:
        raise ValueError(f'parameter mode={mode!r}: expected lockstep or realtime')
    return mode, episodes, seed, timeout, realtime
