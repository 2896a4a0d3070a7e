"""Parameters that several agent nodes declare, declared once here (imports rclpy)."""
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor

#: the SC0 target of the thesis [m, world ENU]; a real-time target until a ``target`` arrives
DEFAULT_TARGET = (0.0, 0.0, 1.7)


def declare_realtime_parameters(node, p=None):
    """Declare ``stale_after_s`` and ``target`` on ``node``; return (stale_after_s, target).

    ``p(name, default, description, **descriptor)``: the node's own declaring function
    (default: read-only parameters with a description).
    """
    if p is None:
        def p(name, default, description, **kw):
            return node.declare_parameter(name, default, ParameterDescriptor(
                description=description, read_only=True, **kw)).value
    stale = p('stale_after_s', 0.25, 'real-time: a required topic older than this [s] stops '
              'the commands (the driver\'s command timeout then cuts the motors)',
              floating_point_range=[FloatingPointRange(from_value=0.01, to_value=10.0)])
    target = list(p('target', list(DEFAULT_TARGET), 'real-time: target [m, world ENU] until a '
                    'target message arrives'))
    if len(target) != 3:
        raise ValueError(f'parameter target={target}: expected [x, y, z]')
    return float(stale), tuple(float(v) for v in target)
