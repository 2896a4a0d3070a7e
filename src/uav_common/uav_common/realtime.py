"""Client side of the real-time contract: the newest complete observation. No rclpy.

In real time (a hardware driver, or the sim node in ``mode:=realtime``) nothing waits for the
agent and topics may come at different rates (a flight controller's IMU at 200 Hz, odometry at
50 Hz, rangers at 10 Hz), so steps are not grouped by stamp as in lock-step
(:mod:`uav_common.lockstep`). Instead :class:`LatestObservation` keeps the newest message of
every topic and defines:

- **trigger**: ``odom``. Every new odometry message (stamp newer than the last one answered) is
  one control step; the command answers it and carries its stamp.
- **complete**: at the trigger, every *required* topic has delivered a message within the last
  ``stale_after_s`` seconds (receive time, the caller's monotonic clock, so no clock
  synchronisation is needed). The state is built from the newest message of each topic,
  whatever its stamp. An incomplete trigger is counted and left unanswered.
- **optional** topics are used when present: ``status`` (sim only: episode, collision, arena;
  fresh within ``stale_after_s``, otherwise episode 1, no collision, inside the arena) and
  ``target`` (from a mission source; the newest one holds until replaced; before any, the
  ``default_target``). ``range`` is optional unless the policy observes rangers (missing =
  nothing in range), ``encoder/codes`` required when it observes images.
- **stale**: :meth:`LatestObservation.stale` names the required topics missing or older than
  ``stale_after_s``; the caller then publishes nothing and the driver's command timeout cuts
  the motors.

Example::

    latest = LatestObservation(realtime_topics(rangers=False, codes=False), 0.25, (0, 0, 1.7))
    # in each subscription callback of topic `name`:
    state = latest.add(name, msg, time.monotonic(), last_command=pwm)
    if state is not None:
        publish(act(state), stamp=state.stamp_ns)
"""
from uav_common import topics
from uav_common.convert import stamp_to_ns, state_from_messages

#: topics a real-time observation can use, and the keyword of state_from_messages for each
_KWARG = {topics.ODOM: 'odom', topics.IMU: 'imu', topics.RANGE: 'range_array',
          topics.STATUS: 'status', topics.TARGET: 'target', topics.ENCODER_CODES: 'codes'}
#: topics a driver must always publish
ALWAYS_REQUIRED = (topics.ODOM, topics.IMU)
#: topics used when present
OPTIONAL = (topics.STATUS, topics.TARGET)
TRIGGER = topics.ODOM


def realtime_topics(rangers=False, codes=False):
    """Return the required topics of a real-time observation: odom, imu (+ range, + codes)."""
    out = list(ALWAYS_REQUIRED)
    if rangers:
        out.append(topics.RANGE)
    if codes:
        out.append(topics.ENCODER_CODES)
    return tuple(out)


class LatestObservation:
    """Newest message per topic; a StepState per new trigger when complete (module doc)."""

    def __init__(self, required, stale_after_s, default_target):
        """Keep the newest message of each topic of ``required`` (:func:`realtime_topics`).

        ``stale_after_s`` [s] > 0; ``default_target``: (3,) [m, world ENU] until a ``target``
        message arrives.
        """
        required = tuple(required)
        bad = [t for t in required if t not in _KWARG]
        if bad:
            raise ValueError(f'LatestObservation: unknown topics {bad}')
        missing = [t for t in ALWAYS_REQUIRED if t not in required]
        if missing:
            raise ValueError(f'LatestObservation: required must include {missing}')
        if not stale_after_s > 0:
            raise ValueError(f'stale_after_s={stale_after_s}: must be > 0')
        self.required = required
        self.topics = tuple(dict.fromkeys(required + OPTIONAL + (topics.RANGE,)))
        """Every topic to subscribe to (required first)."""
        self.stale_after_s = float(stale_after_s)
        self.default_target = tuple(float(v) for v in default_target)
        if len(self.default_target) != 3:
            raise ValueError(f'default_target {default_target}: expected (x, y, z)')
        self._msg = {}                # topic -> newest message
        self._at = {}                 # topic -> receive time of it [s]
        self.last_stamp_ns = None
        """Stamp of the last answered trigger [ns]."""
        self.answered = 0
        """Triggers turned into a state."""
        self.incomplete = 0
        """Triggers left unanswered because a required topic was missing or stale."""
        self.old = 0
        """Trigger messages not newer than the last answered one (reordered or repeated)."""

    def stale(self, now):
        """Return the required topics missing or received over ``stale_after_s`` before ``now``."""
        return tuple(t for t in self.required
                     if t not in self._at or now - self._at[t] > self.stale_after_s)

    def age(self, now):
        """Seconds since the newest required message arrived (inf before any)."""
        times = [self._at[t] for t in self.required if t in self._at]
        return now - max(times) if times else float('inf')

    def add(self, topic, msg, now, last_command=None):
        """Hand in a message received at ``now`` [s]; returns a StepState or None (module doc).

        ``last_command``: the PWM (4,) the caller applied last (put into the state).
        """
        if topic not in _KWARG:
            return None
        self._msg[topic] = msg
        self._at[topic] = now
        if topic != TRIGGER:
            return None
        stamp = stamp_to_ns(msg.header.stamp)
        if self.last_stamp_ns is not None and stamp <= self.last_stamp_ns:
            self.old += 1
            return None
        if self.stale(now):
            self.incomplete += 1
            return None
        fresh = {t: m for t, m in self._msg.items()
                 if t == topics.TARGET or now - self._at[t] <= self.stale_after_s}
        kwargs = {_KWARG[t]: m for t, m in fresh.items()}
        kwargs.setdefault('range_array', None)
        kwargs.setdefault('status', None)
        kwargs.setdefault('target', None)
        state = state_from_messages(**kwargs, last_command=last_command, same_stamp=False,
                                    default_target=self.default_target)
        self.last_stamp_ns = stamp
        self.answered += 1
        return state

    def reset(self):
        """Forget every message (e.g. after the vehicle was moved by hand)."""
        self._msg.clear()
        self._at.clear()
        self.last_stamp_ns = None


class LatencyStats:
    """Latencies [s] of the commands sent, as p50 / p95 / max over a bounded window."""

    def __init__(self, window=2000):
        """Keep the last ``window`` samples."""
        import collections
        self._samples = collections.deque(maxlen=int(window))
        self.count = 0
        """Samples added in total."""

    def add(self, seconds):
        """Record one latency [s]."""
        self._samples.append(float(seconds))
        self.count += 1

    def summary(self):
        """(p50, p95, max) [s] of the window, or None when empty."""
        if not self._samples:
            return None
        import numpy as np
        data = np.fromiter(self._samples, dtype=np.float64)
        return float(np.percentile(data, 50)), float(np.percentile(data, 95)), float(data.max())

    def describe(self, label):
        """'label p50 x ms, p95 y ms, max z ms (n commands)' or 'label: no commands'."""
        s = self.summary()
        if s is None:
            return f'{label}: no commands'
        return (f'{label} p50 {s[0] * 1e3:.2f} ms, p95 {s[1] * 1e3:.2f} ms, max '
                f'{s[2] * 1e3:.2f} ms ({self.count} commands)')
