"""Offered QoS profiles in the YAML form rosbag2 (metadata version 9, Jazzy) stores them.

rosbag2 writes, per channel, ``offered_qos_profiles``: a YAML sequence with one map per
publisher (policies as lower-case rmw strings, durations as ``{sec, nsec}``), as its
``serialize_rclcpp_qos_vector`` does. Pure Python; the node converts rclpy profiles to
:class:`QosSpec`.
"""
from dataclasses import dataclass
from typing import List, Sequence

#: rmw's "infinite" duration, RMW_DURATION_INFINITE [ns]
DURATION_INFINITE_NS = 9223372036854775807

HISTORIES = ('system_default', 'keep_last', 'keep_all', 'unknown')
RELIABILITIES = ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available')
DURABILITIES = ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available')
LIVELINESSES = ('system_default', 'automatic', 'manual_by_topic', 'unknown', 'best_available')


@dataclass(frozen=True)
class QosSpec:
    """One endpoint's QoS profile, in rosbag2's vocabulary."""

    #: history policy, one of :data:`HISTORIES`
    history: str = 'keep_last'
    #: history depth [messages]
    depth: int = 10
    #: one of :data:`RELIABILITIES`
    reliability: str = 'reliable'
    #: one of :data:`DURABILITIES`
    durability: str = 'volatile'
    #: deadline [ns]; 0 = unspecified
    deadline_ns: int = 0
    #: lifespan [ns]; 0 = unspecified
    lifespan_ns: int = 0
    #: one of :data:`LIVELINESSES`
    liveliness: str = 'automatic'
    #: liveliness lease duration [ns]; 0 = unspecified
    liveliness_lease_duration_ns: int = 0
    #: ROS namespace conventions bypassed
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self):
        """Check every policy name; a wrong one raises ValueError naming it."""
        for name, value, allowed in (('history', self.history, HISTORIES),
                                     ('reliability', self.reliability, RELIABILITIES),
                                     ('durability', self.durability, DURABILITIES),
                                     ('liveliness', self.liveliness, LIVELINESSES)):
            if value not in allowed:
                raise ValueError(f'QoS {name} {value!r} is not one of {allowed}')


def _time(indent: str, key: str, ns: int) -> str:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return f'{indent}{key}:\n{indent}  sec: {sec}\n{indent}  nsec: {nsec}\n'


def dump_qos(profiles: Sequence[QosSpec]) -> str:
    """Return the YAML text of ``profiles`` as rosbag2 writes it ('' for none)."""
    if not profiles:
        return ''
    out = []
    for p in profiles:
        out.append(
            f'- history: {p.history}\n'
            f'  depth: {int(p.depth)}\n'
            f'  reliability: {p.reliability}\n'
            f'  durability: {p.durability}\n'
            + _time('  ', 'deadline', p.deadline_ns)
            + _time('  ', 'lifespan', p.lifespan_ns)
            + f'  liveliness: {p.liveliness}\n'
            + _time('  ', 'liveliness_lease_duration', p.liveliness_lease_duration_ns)
            + f'  avoid_ros_namespace_conventions: '
              f'{"true" if p.avoid_ros_namespace_conventions else "false"}\n')
    return ''.join(out).rstrip('\n')


def _policy(value, allowed, key):
    if isinstance(value, int):  # metadata version <= 8 stored rmw enum values
        return allowed[value] if 0 <= value < len(allowed) else 'unknown'
    value = str(value).lower()
    if value not in allowed:
        raise ValueError(f'QoS {key} {value!r} is not one of {allowed}')
    return value


def _ns(node) -> int:
    return int(node['sec']) * 1_000_000_000 + int(node['nsec'])


def parse_qos(text: str) -> List[QosSpec]:
    """Parse rosbag2's ``offered_qos_profiles`` YAML (v9 strings or v8 integers)."""
    if not text or not text.strip():
        return []
    import yaml
    try:
        items = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f'offered_qos_profiles is not YAML: {exc}') from None
    if not isinstance(items, list):
        raise ValueError('offered_qos_profiles is not a YAML sequence')
    out = []
    for item in items:
        try:
            out.append(QosSpec(
                history=_policy(item['history'], HISTORIES, 'history'),
                depth=int(item['depth']),
                reliability=_policy(item['reliability'], RELIABILITIES, 'reliability'),
                durability=_policy(item['durability'], DURABILITIES, 'durability'),
                deadline_ns=_ns(item['deadline']),
                lifespan_ns=_ns(item['lifespan']),
                liveliness=_policy(item['liveliness'], LIVELINESSES, 'liveliness'),
                liveliness_lease_duration_ns=_ns(item['liveliness_lease_duration']),
                avoid_ros_namespace_conventions=bool(item['avoid_ros_namespace_conventions'])))
        except (KeyError, TypeError) as exc:
            raise ValueError(f'offered_qos_profiles entry lacks {exc}') from None
    return out
