"""Integral set-point correction of a deterministic policy (pure Python, numpy).

Why: a trained SAC actor flown deterministically (a = tanh(mu)) settles at an exact fixed point
0.05-0.30 m off its target, and that point moves as the actor changes from one checkpoint to
the next (README, "Learning result"). Integral action removes any constant offset whatever
the controller, so the deployed policy keeps a slow integrator of the position error and
shows the actor a shifted target::

    I      <- clip(I + gain * dt * (target - position), -limit, +limit)   while |error| < radius
    target' = target + I                                                  (what the actor sees)

If the actor settles where its own error reads ``e0`` (position = target' - e0), the
integrator grows until ``I = e0``: the vehicle then sits on the real target. It integrates only
within ``radius`` of the target (no wind-up on the way there), is bounded by ``limit`` per axis
and restarts with every episode and whenever the target changes. Training never uses it: the
critic and the reward always see the true target; it is part of how the deterministic policy is
flown (the trainer's checks and final test, ``evaluate``, the ``policy`` node).
"""
from dataclasses import dataclass, replace

import numpy as np

from uav_agent.errors import AgentConfigError

NOMINAL_DT_S = 0.05
"""Step used when states carry no stamps [s] (the sim's default control period, 20 Hz)."""
MAX_DT_S = 0.2
"""A step longer than this (a gap in real time) integrates as this long [s]."""
FADE_END_M = 0.3
"""Distance to the target [m] at which the reactive avoidance's shift has faded to 0
(uav_agent.avoidance)."""


@dataclass(frozen=True)
class PolicyConfig:
    """How the deterministic policy is flown (stored in actor checkpoints; off by default)."""

    integral_gain: float = 0.0
    """Gain of the set-point integrator [1/s]; 0 = off (the raw actor)."""
    integral_radius: float = 0.5
    """The integrator runs only while the vehicle is within this distance of the target [m]."""
    integral_limit: float = 0.4
    """Bound of the set-point shift per axis [m]."""
    avoid_gain: float = 0.0
    """Reactive obstacle avoidance (uav_agent.avoidance), 0 = off: the gain [m] of the shift
    of the target the actor sees, away from what the rangers see beyond the floor (times the
    sum of the horizontal rangers' obstacle proximities, and up from the bottom ranger's).
    Engineered, not learnt: the flown policy's gradients never see it (``sac.anchor_avoid_gain``
    is the one training use: a teacher the actor is anchored to); where a trainer config sets
    it, its checks, selection and final test fly with it."""
    avoid_turn: float = 1.0
    """Share of the avoidance shift taken sideways, round the obstacle (towards the target's
    side, kept while the obstacle stays in view)."""
    avoid_fade: float = 1.5
    """Within this distance of the target [m] the avoidance fades out (to 0 at
    :data:`FADE_END_M`), so a target beside an obstacle is still reached; > FADE_END_M when
    the avoidance is on."""
    avoid_keep_side: bool = True
    """True: the side is chosen when an obstacle comes into view and kept while one is in
    view. False: chosen afresh at each step, the rule of the anchor's teacher
    (:class:`uav_agent.avoidance.ObservationShift`, which has no memory): the layer flown as
    the teacher sees it (``evaluate --avoid-side afresh``)."""

    def __post_init__(self):
        """Refuse negative or non-finite settings, naming the field."""
        for name in ('integral_gain', 'integral_radius', 'integral_limit', 'avoid_gain',
                     'avoid_turn', 'avoid_fade'):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise AgentConfigError(f'policy.{name}: expected a finite number >= 0, got '
                                       f'{value!r}')
        if self.avoid_gain > 0:
            self.check_fade('policy.avoid_gain')

    def check_fade(self, user):
        """Refuse an ``avoid_fade`` that leaves no fade for ``user`` (an option's name)."""
        if not self.avoid_fade > FADE_END_M:
            raise AgentConfigError(f'{user}: policy.avoid_fade must exceed {FADE_END_M} m '
                                   f'(where the avoidance has faded out), got '
                                   f'{self.avoid_fade!r}')


class SetpointIntegrator:
    """The integrator of :class:`PolicyConfig` over a stream of ``StepState`` (one episode).

    ``dt`` [s]: the nominal control period, used when the states carry no stamps (two
    successive stamps of 0); otherwise each step integrates over the stamp difference (real
    time may run at another rate than lock-step), at most :data:`MAX_DT_S`.
    """

    def __init__(self, config: PolicyConfig, dt: float = NOMINAL_DT_S):
        """Integrator of ``config`` at nominal period ``dt`` [s]."""
        self.config = config
        self.dt = float(dt)
        self.offset = np.zeros(3)
        """The current shift of the target [m, world ENU], (3,) float64."""
        self._target = None
        self._stamp_ns = None

    @property
    def enabled(self):
        """True when the gain is not zero."""
        return self.config.integral_gain > 0.0

    def reset(self):
        """Start of an episode: no shift."""
        self.offset[:] = 0.0
        self._target = None
        self._stamp_ns = None

    def shift(self, state):
        """Update with ``state`` and return it with the shifted target (``state`` if off)."""
        if not self.enabled:
            return state
        cfg = self.config
        target = np.asarray(state.target, dtype=np.float64)
        if self._target is None or not np.array_equal(target, self._target):
            self.offset[:] = 0.0            # a new target: the old shift says nothing
            self._target = target.copy()
            dt = 0.0
        elif state.stamp_ns or self._stamp_ns:      # stamped (sim time may start at 0)
            dt = min(max((state.stamp_ns - self._stamp_ns) * 1e-9, 0.0), MAX_DT_S)
        else:
            dt = self.dt
        self._stamp_ns = state.stamp_ns
        err = target - np.asarray(state.position, dtype=np.float64)
        if dt > 0.0 and float(np.sqrt(err @ err)) < cfg.integral_radius:
            self.offset += cfg.integral_gain * dt * err
            np.clip(self.offset, -cfg.integral_limit, cfg.integral_limit, out=self.offset)
        return replace(state, target=target + self.offset)
