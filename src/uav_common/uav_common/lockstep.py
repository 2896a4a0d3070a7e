"""Client side of the lock-step protocol: collect one step's messages by stamp. No rclpy.

The sim publishes every step topic of stamp t with the same ``header.stamp``, then waits for a
``motors/command`` stamped t. A client hands each received message to
:meth:`StepCollector.add` (from its subscription callbacks); once every required topic of one
stamp has arrived, ``add`` returns the complete :class:`~uav_common.state.StepState`. If the step
stays incomplete, :meth:`StepCollector.check` raises :class:`StepTimeout` naming the missing
topics. Times passed in are the caller's (e.g. ``time.monotonic()``), so this module has no clock
and no ROS dependency.

Example::

    collector = StepCollector(required_topics(images=False))
    # in each subscription callback of topic `name`:
    state = collector.add(name, msg, time.monotonic())
    if state is not None:
        act(state)                                   # publish the command stamped state.stamp_ns
    # in a timer:
    collector.check(time.monotonic(), timeout=5.0)  # raises StepTimeout naming missing topics

Faster: :class:`RawStepCollector` takes the messages' serialized CDR bytes instead (subscribe with
``create_subscription(..., raw=True)``) and parses only the fields a StepState needs
(:func:`uav_common.cdr.state_from_wire`), which skips building Python message objects (about
half of a minimal client's CPU per step; see the uav_sim README, "Lock-step throughput").
"""
from uav_common import topics
from uav_common.cdr import stamp_of, state_from_wire
from uav_common.convert import stamp_to_ns, state_from_messages

#: topic -> keyword of :func:`uav_common.convert.state_from_messages`
_KWARG = {
    topics.ODOM: 'odom', topics.IMU: 'imu', topics.RANGE: 'range_array',
    topics.STATUS: 'status', topics.TARGET: 'target',
    topics.CAMERA_FRONT_IMAGE: 'image_front', topics.CAMERA_FLOOR_IMAGE: 'image_floor',
    topics.ENCODER_CODES: 'codes',
}
#: topics a StepState cannot be built without
_ESSENTIAL = (topics.ODOM, topics.IMU, topics.RANGE, topics.STATUS, topics.TARGET)


class StepTimeout(RuntimeError):
    """A step stayed incomplete too long; ``stamp_ns`` and ``missing`` (topic names) say which."""

    def __init__(self, stamp_ns, missing, waited):
        """Record the incomplete stamp [ns], the missing topic names and the wait [s]."""
        self.stamp_ns = stamp_ns
        self.missing = tuple(missing)
        self.waited = waited
        if stamp_ns is None:
            text = f'no step message at all for {waited:.2f} s (missing {list(missing)})'
        else:
            text = (f'step stamped {stamp_ns} ns incomplete after {waited:.2f} s: missing '
                    f'{list(missing)}')
        super().__init__(text)


def required_topics(images=False, codes=False, pose=True):
    """Return the step topics a client waits for: STEP_TOPICS (+ camera images, + codes).

    ``pose=False`` drops ``pose`` (it repeats ``odom``).
    """
    out = [t for t in topics.STEP_TOPICS if pose or t != topics.POSE]
    if images:
        out += [topics.CAMERA_FRONT_IMAGE, topics.CAMERA_FLOOR_IMAGE]
    if codes:
        out.append(topics.ENCODER_CODES)
    return tuple(out)


class StepCollector:
    """Group messages by ``header.stamp``; return a StepState when a stamp is complete."""

    def __init__(self, required, max_pending=16):
        """Collect the ``required`` topic names (relative, from uav_common.topics) of one step.

        At most ``max_pending`` incomplete stamps are kept (the oldest is dropped and counted).
        """
        required = tuple(required)
        unknown = [t for t in required if t not in _KWARG and t != topics.POSE
                   and t not in topics.CAMERA_TOPICS]
        if unknown:
            raise ValueError(f'StepCollector: unknown topics {unknown}')
        missing = [t for t in _ESSENTIAL if t not in required]
        if missing:
            raise ValueError(f'StepCollector: required must include {missing}')
        self.required = required
        self.max_pending = int(max_pending)
        self._pending = {}           # stamp -> {topic: msg}
        self._first_seen = {}        # stamp -> time of its first message
        self._created = None
        self.completed = 0
        """Steps returned so far."""
        self.dropped = 0
        """Incomplete stamps discarded (superseded by a newer complete one, or overflow)."""
        self.duplicates = 0
        """Messages that arrived twice for the same topic and stamp (the later one kept)."""
        self.last_stamp_ns = None
        """Stamp of the last completed step [ns]."""

    def add(self, topic, msg, now=0.0, last_command=None):
        """Hand in a message of ``topic``; returns the StepState if its stamp is now complete.

        ``now``: the caller's time [s] (for :meth:`check`); ``last_command``: PWM (4,) put into
        the state (the agent's own last command). Messages of topics not required, or with a
        stamp at or before the last completed one, are ignored (returns None).
        """
        if self._created is None:
            self._created = now
        if topic not in self.required:
            return None
        stamp = self._stamp(msg)
        if self.last_stamp_ns is not None and stamp <= self.last_stamp_ns:
            return None
        group = self._pending.get(stamp)
        if group is None:
            if len(self._pending) >= self.max_pending:
                oldest = min(self._pending)
                del self._pending[oldest]
                del self._first_seen[oldest]
                self.dropped += 1
            group = self._pending[stamp] = {}
            self._first_seen[stamp] = now
        if topic in group:
            self.duplicates += 1
        group[topic] = msg
        if len(group) < len(self.required):
            return None
        del self._pending[stamp]
        del self._first_seen[stamp]
        for old in [s for s in self._pending if s < stamp]:
            del self._pending[old]
            del self._first_seen[old]
            self.dropped += 1
        kwargs = {_KWARG[t]: m for t, m in group.items() if t in _KWARG}
        state = self._build(last_command=last_command, **kwargs)
        self.completed += 1
        self.last_stamp_ns = stamp
        self._created = now
        return state

    @staticmethod
    def _stamp(msg):
        return stamp_to_ns(msg.header.stamp)

    @staticmethod
    def _build(**kwargs):
        return state_from_messages(**kwargs)

    def missing(self, stamp_ns=None):
        """Return the required topics not yet received for ``stamp_ns`` (default: oldest)."""
        if stamp_ns is None:
            if not self._pending:
                return self.required
            stamp_ns = min(self._pending)
        have = self._pending.get(stamp_ns, {})
        return tuple(t for t in self.required if t not in have)

    def pending(self):
        """Stamps [ns] with some but not all messages, oldest first."""
        return sorted(self._pending)

    def check(self, now, timeout):
        """Raise :class:`StepTimeout` if a step waits longer than ``timeout`` [s].

        The wait is that of the oldest pending step or, with nothing pending, the time since the
        last completed step (or the first ``add``).
        """
        if self._pending:
            stamp = min(self._pending)
            waited = now - self._first_seen[stamp]
            if waited > timeout:
                raise StepTimeout(stamp, self.missing(stamp), waited)
        elif self._created is not None and now - self._created > timeout:
            raise StepTimeout(None, self.required, now - self._created)

    def reset(self, now=None):
        """Forget pending messages and the last stamp (e.g. after a reset request)."""
        self._pending.clear()
        self._first_seen.clear()
        self.last_stamp_ns = None
        self._created = now


class RawStepCollector(StepCollector):
    """:class:`StepCollector` for raw subscriptions: ``add(topic, data)`` takes CDR bytes.

    Same API, counters and results (StepState equal to the message path's); the stamp is read
    from the bytes (:func:`uav_common.cdr.stamp_of`) and the state built by
    :func:`uav_common.cdr.state_from_wire`, which raises :class:`uav_common.cdr.CdrError` (a
    ValueError) on malformed bytes. Use with ``node.create_subscription(msg_type, topic,
    callback, qos, raw=True)``, whose callback receives ``bytes``; answer with
    :func:`uav_common.cdr.command_bytes` (or a MotorCommand) to skip the conversion both ways.
    """

    _stamp = staticmethod(stamp_of)
    _build = staticmethod(state_from_wire)
