"""The checks of the driver contract kit (``ros2 run uav_common contract_check``), pure Python.

The node (:mod:`uav_common.contract_check`) records what a live driver publishes and how it
answers commands; the functions here judge those records against the topic contract (README,
"Topic contract" and "Driving hardware") and return one :class:`Check` per row of the table.
No rclpy: the records are plain numbers and strings.
"""
from dataclasses import dataclass, field
import math
from typing import Dict, List, Optional

from uav_common import topics

#: topics a driver must publish, and those it may
REQUIRED = (topics.ODOM, topics.IMU)
OPTIONAL = (topics.POSE, topics.RANGE, topics.STATUS, topics.TARGET)
#: frames of REP 103 the contract fixes
FRAMES = {topics.ODOM: (topics.FRAME_WORLD, topics.FRAME_BASE), topics.IMU: topics.FRAME_BASE,
          topics.POSE: topics.FRAME_WORLD}
RANGE_MAX_M = 3.0


@dataclass
class Check:
    """One row of the table: ``ok`` True (PASS), False (FAIL) or None (SKIP)."""

    name: str
    ok: Optional[bool]
    detail: str

    @property
    def result(self):
        """PASS, FAIL or SKIP."""
        return {True: 'PASS', False: 'FAIL', None: 'SKIP'}[self.ok]


@dataclass
class TopicRecord:
    """What arrived on one topic: stamps [ns], receive times [s], frames, bad values."""

    stamps: List[int] = field(default_factory=list)
    received: List[float] = field(default_factory=list)
    frames: set = field(default_factory=set)
    child_frames: set = field(default_factory=set)
    problems: List[str] = field(default_factory=list)
    """Out-of-bounds or non-finite values, one text each (the first few kept)."""

    def add_problem(self, text):
        """Keep up to five problems."""
        if len(self.problems) < 5:
            self.problems.append(text)


@dataclass
class Endpoint:
    """A publisher or subscription seen in the graph: node, type and QoS as names."""

    node: str
    type_name: str
    reliability: str
    durability: str


def check_topics(endpoints: Dict[str, List[Endpoint]], command_subs: List[Endpoint]):
    """Check that the driver publishes the required topics and subscribes the command.

    Optional topics, where published, must have the contract's type too.
    """
    bad, seen = [], []
    for name in REQUIRED + OPTIONAL:
        pubs = endpoints.get(name, [])
        if not pubs:
            if name in REQUIRED:
                bad.append(f'{name}: no publisher')
            continue
        want = topics.MESSAGE_TYPES[name]
        wrong = sorted({p.type_name for p in pubs if p.type_name != want})
        if wrong:
            bad.append(f'{name}: type {wrong} (contract: {want})')
        else:
            seen.append(name)
    if not command_subs:
        bad.append(f'{topics.MOTOR_COMMAND}: nobody subscribes')
    elif any(s.type_name != topics.MESSAGE_TYPES[topics.MOTOR_COMMAND] for s in command_subs):
        bad.append(f'{topics.MOTOR_COMMAND}: subscribed with type '
                   f'{sorted({s.type_name for s in command_subs})}')
    if bad:
        return Check('topics', False, '; '.join(bad))
    return Check('topics', True, f'published: {", ".join(seen)}; {topics.MOTOR_COMMAND} '
                                 f'subscribed')


def check_qos(endpoints: Dict[str, List[Endpoint]], command_subs: List[Endpoint], mode: str):
    """Check that the agent's QoS matches the driver's.

    Lock-step subscribes RELIABLE (a best-effort publisher never reaches it), real time
    BEST_EFFORT (matches every publisher); the agent's command publisher is RELIABLE and
    VOLATILE, so a TRANSIENT_LOCAL command subscription never matches it.
    """
    bad = []
    for name in REQUIRED + OPTIONAL:
        for p in endpoints.get(name, []):
            if mode == 'lockstep' and p.reliability != 'RELIABLE':
                bad.append(f'{name} from {p.node} is {p.reliability}: lock-step agents '
                           f'subscribe RELIABLE')
    for s in command_subs:
        if s.durability == 'TRANSIENT_LOCAL':
            bad.append(f'{topics.MOTOR_COMMAND} subscription of {s.node} is TRANSIENT_LOCAL: '
                       f'incompatible with the agent\'s VOLATILE publisher')
    if bad:
        return Check('qos', False, '; '.join(bad))
    kinds = sorted({p.reliability for ps in endpoints.values() for p in ps})
    return Check('qos', True, f'{mode}: sensors {"/".join(kinds) or "-"} match the agent')


def rate_hz(record: TopicRecord):
    """Mean message rate [Hz] from the receive times (0 with fewer than two)."""
    r = record.received
    if len(r) < 2 or r[-1] <= r[0]:
        return 0.0
    return (len(r) - 1) / (r[-1] - r[0])


def check_rates(records: Dict[str, TopicRecord], min_rate_hz: float):
    """Odometry at least ``min_rate_hz``; every rate reported."""
    rates = {name: rate_hz(rec) for name, rec in records.items() if rec.received}
    text = ', '.join(f'{n} {r:.1f} Hz' for n, r in rates.items())
    odom = rates.get(topics.ODOM, 0.0)
    if odom < min_rate_hz:
        return Check('rates', False, f'odom at {odom:.1f} Hz < {min_rate_hz:g} Hz ({text})')
    return Check('rates', True, text)


def check_stamps(records: Dict[str, TopicRecord], mode: str):
    """Check the stamps: increasing per topic, one time base, one stamp per lock-step step.

    One time base: each message is stamped within two odometry periods of the odometry
    received closest to it. Lock-step: every step topic carries odom's stamps.
    """
    bad = []
    odom = sorted(records.get(topics.ODOM, TopicRecord()).stamps)
    for name, rec in records.items():
        s = rec.stamps
        back = sum(1 for a, b in zip(s, s[1:]) if b <= a)
        if back:
            bad.append(f'{name}: {back} stamps not after the previous one')
    odom_rec = records.get(topics.ODOM, TopicRecord())
    if len(odom) >= 2:
        period = (odom[-1] - odom[0]) / (len(odom) - 1)
        tol = max(2 * period, 0.01e9)
        odom_set = set(odom)
        for name, rec in records.items():
            if name == topics.ODOM or not rec.stamps or name not in REQUIRED + OPTIONAL:
                continue
            # each message against the odometry received closest to it: a driver on one
            # time base stamps both within a period or two of each other
            offsets = sorted(s - odom_rec.stamps[_nearest_index(odom_rec.received, t)]
                             for s, t in zip(rec.stamps, rec.received))
            typical = offsets[len(offsets) // 2]
            if abs(typical) > tol:
                bad.append(f'{name} stamps {typical / 1e9:+.3f} s off odom\'s (one time base: '
                           f'within {tol / 1e9:.3f} s)')
            elif mode == 'lockstep' and name != topics.TARGET:
                unmatched = sum(1 for s in rec.stamps if s not in odom_set)
                if unmatched:
                    bad.append(f'{name}: {unmatched} stamps that no odom carries (lock-step: '
                               f'one stamp per step)')
    if bad:
        return Check('stamps', False, '; '.join(bad))
    if not odom:
        return Check('stamps', None, 'no odometry')
    return Check('stamps', True, 'increasing, one time base' + (
        ', one stamp per step' if mode == 'lockstep' else ''))


def _nearest_index(sorted_values, v):
    import bisect
    i = bisect.bisect_left(sorted_values, v)
    cands = [j for j in (i - 1, i) if 0 <= j < len(sorted_values)]
    return min(cands, key=lambda j: abs(sorted_values[j] - v))


def check_frames(records: Dict[str, TopicRecord]):
    """REP 103 frames: odom world -> base_link, imu base_link, pose world."""
    bad = []
    for name, want in FRAMES.items():
        rec = records.get(name)
        if rec is None or not rec.received:
            continue
        frame, child = (want if isinstance(want, tuple) else (want, None))
        if rec.frames != {frame}:
            bad.append(f'{name}: frame_id {sorted(rec.frames)} (contract: {frame!r})')
        if child is not None and rec.child_frames != {child}:
            bad.append(f'{name}: child_frame_id {sorted(rec.child_frames)} (contract: '
                       f'{child!r})')
    if bad:
        return Check('frames', False, '; '.join(bad))
    return Check('frames', True, 'odom world -> base_link, imu base_link (REP 103)')


def check_values(records: Dict[str, TopicRecord]):
    """Finite values, unit quaternions, ranges in [0, 3] m or +inf."""
    bad = [f'{n}: {p}' for n, rec in records.items() for p in rec.problems]
    if bad:
        return Check('values', False, '; '.join(bad[:6]))
    return Check('values', True, 'finite, unit quaternions, ranges in bounds')


def value_problems(name, msg):
    """Problems of one message's values (empty list when fine); duck-typed messages."""
    out = []
    if name in (topics.ODOM, topics.POSE, topics.IMU):
        q = (msg.pose.pose.orientation if name == topics.ODOM else
             msg.pose.orientation if name == topics.POSE else msg.orientation)
        n = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
        if not abs(n - 1.0) < 1e-3:
            out.append(f'quaternion norm {n:.4f}')
    if name == topics.ODOM:
        p, v = msg.pose.pose.position, msg.twist.twist.linear
        vals = (p.x, p.y, p.z, v.x, v.y, v.z)
    elif name == topics.IMU:
        a, w = msg.linear_acceleration, msg.angular_velocity
        vals = (a.x, a.y, a.z, w.x, w.y, w.z)
    elif name == topics.RANGE:
        vals = ()
        ranges = [r.range for r in msg.ranges]
        if len(ranges) != 10:
            out.append(f'{len(ranges)} ranges (contract: 10)')
        for i, r in enumerate(ranges):
            if not (r == math.inf or 0.0 <= r <= RANGE_MAX_M):
                out.append(f'range {i} = {r} (contract: [0, {RANGE_MAX_M}] m or +inf)')
                break
    else:
        vals = ()
    if not all(math.isfinite(v) for v in vals):
        out.append(f'non-finite value in {vals}')
    return out
