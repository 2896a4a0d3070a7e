"""Client side of the real-time contract: the newest complete observation. No rclpy.

In real time (a hardware driver, or the sim node in ``mode:=realtime``) nothing waits for the
agent and topics may come at different rates (a flight controller's IMU at 200 Hz, odometry at
50 Hz, rangers at 10 Hz), so steps are not grouped by stamp as in lock-step
(:mod:`uav_common.lockstep`). Instead :class:`LatestObservation` keeps the newest message of
every topic and defines:

- **trigger**: ``odom``. Every new odometry message (stamp newer than the last one answered) is
  one control step; the command answers it and carries its stamp.
- **complete**: every *required* topic has a message stamped no earlier than the odometry
  (same-time data: a sim publishes imu right after odom with the same stamp, a fast IMU soon
  after), or ``sync_wait_s`` (5 ms) passed since the odometry came, whichever is first (a slower
  topic, e.g. rangers at 10 Hz, then costs that wait); and every required topic delivered
  within the last ``stale_after_s`` seconds (receive time, the caller's monotonic clock, so no
  clock synchronisation is needed). The state takes the newest message of each topic. An
  odometry that stays incomplete is counted (``incomplete``) and left unanswered; a newer one
  supersedes it.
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
    # in each subscription callback of topic `name`, and from a timer with poll(now):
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

    def __init__(self, required, stale_after_s, default_target, sync_wait_s=0.005):
        """Keep the newest message of each topic of ``required`` (:func:`realtime_topics`).

        ``stale_after_s`` [s] > 0; ``default_target``: (3,) [m, world ENU] until a ``target``
        message arrives; ``sync_wait_s`` [s] >= 0: how long an odometry waits for same-time
        data of the other required topics.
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
        if not 0 <= sync_wait_s < stale_after_s:
            raise ValueError(f'sync_wait_s={sync_wait_s}: must be in [0, stale_after_s)')
        self.sync_wait_s = float(sync_wait_s)
        self._pending = None          # (stamp, receive time) of an odometry not yet answered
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
        self.last_trigger_at = None
        """Receive time of the last answered odometry [s, the caller's clock]."""
        self.answered = 0
        """Triggers turned into a state."""
        self.incomplete = 0
        """Triggers left unanswered because a required topic was missing or stale."""
        self.old = 0
        """Trigger messages not newer than the last answered one (reordered or repeated)."""
        self.waited = 0
        """Triggers answered after ``sync_wait_s`` without same-time data of every topic."""

    def stale(self, now):
        """Return the required topics missing or received over ``stale_after_s`` before ``now``."""
        return tuple(t for t in self.required
                     if t not in self._at or now - self._at[t] > self.stale_after_s)

    def add(self, topic, msg, now, last_command=None):
        """Hand in a message received at ``now`` [s]; returns a StepState or None (module doc).

        ``last_command``: the PWM (4,) the caller applied last (put into the state).
        """
        if topic not in _KWARG:
            return None
        self._msg[topic] = msg
        self._at[topic] = now
        if topic == TRIGGER:
            stamp = stamp_to_ns(msg.header.stamp)
            if self.last_stamp_ns is not None and stamp <= self.last_stamp_ns:
                self.old += 1
                return None
            if self._pending is not None:      # superseded before its data came
                self.incomplete += 1
            self._pending = (stamp, now)
        if self._pending is None:
            return None
        # sync_wait_s 0: no wait, the odometry is answered (or given up) at once
        return self._answer(now, last_command, force=self.sync_wait_s == 0)

    @property
    def waiting(self):
        """True while an odometry waits for its same-time data."""
        return self._pending is not None

    def poll(self, now, last_command=None):
        """Answer a waiting odometry ``sync_wait_s`` after it came (the newest of each topic).

        Call it from a timer faster than ``sync_wait_s``; returns a StepState or None.
        """
        if self._pending is None or now - self._pending[1] < self.sync_wait_s:
            return None
        return self._answer(now, last_command, force=True)

    def _answer(self, now, last_command, force):
        stamp = self._pending[0]
        if self.stale(now):
            if force:
                self.incomplete += 1
                self._pending = None
            return None
        behind = any(stamp_to_ns(self._msg[t].header.stamp) < stamp
                     for t in self.required if t != TRIGGER)
        if behind and not force:
            return None                         # same-time data still on its way
        fresh = {t: m for t, m in self._msg.items()
                 if t == topics.TARGET or now - self._at[t] <= self.stale_after_s}
        kwargs = {_KWARG[t]: m for t, m in fresh.items()}
        kwargs.setdefault('range_array', None)
        kwargs.setdefault('status', None)
        kwargs.setdefault('target', None)
        state = state_from_messages(**kwargs, last_command=last_command, same_stamp=False,
                                    default_target=self.default_target)
        self.last_stamp_ns = stamp
        self.last_trigger_at = self._pending[1]
        self._pending = None
        self.answered += 1
        if behind:
            self.waited += 1
        return state

    def reset(self):
        """Forget every message (e.g. after the vehicle was moved by hand)."""
        self._msg.clear()
        self._at.clear()
        self.last_stamp_ns = None
        self._pending = None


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
