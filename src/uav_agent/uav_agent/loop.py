"""Training episodes, the start sets of the checks, the in-process stepper.

The deterministic evaluation flies :func:`uav_agent.evaluation.protocol.fly_episode` (the one
episode loop of checks, evaluation and deployment); :class:`EpisodeRunner` drives training,
:class:`FleetRunner` several vehicles (one EpisodeRunner each) into one learner.

A *stepper* is the seam between the loop and a world: ``reset(seed, start, target) -> StepState``,
``send(pwm)`` (start the step), ``receive() -> StepState`` (the state after it). The in-process
:class:`WorldStepper` steps a :class:`uav_sim.world.World` in ``send``; the trainer node's stepper
publishes the command in ``send`` and waits for the observation in ``receive``, so gradient
updates run while the sim steps. No rclpy here.
"""
import itertools
from dataclasses import dataclass

import numpy as np

from uav_agent.errors import ObservationTimeout
from uav_agent.evaluation.metrics import MetricsConfig
from uav_agent.task import EndReason

#: corner starts of the robustness test (the reference code): x, y in {-1.5, 1.5}, z in {1.2, 2.2},
#: roll, pitch, yaw in {-0.785, 0, 0.785}
CORNER_XY = (-1.5, 1.5)
CORNER_Z = (1.2, 2.2)
CORNER_ANGLES = (-0.785, 0.0, 0.785)


def corner_starts():
    """Return the 216 corner start states as (position (3,), rpy (3,)) tuples, fixed order."""
    out = []
    grid = itertools.product(CORNER_XY, CORNER_XY, CORNER_Z, CORNER_ANGLES, CORNER_ANGLES,
                             CORNER_ANGLES)
    for x, y, z, r, p, yw in grid:
        out.append((np.array([x, y, z]), np.array([r, p, yw])))
    return out


#: fresh continuous starts (held out, never used for selection): x, y in [-1.5, 1.5],
#: z in [1.2, 2.2], roll, pitch, yaw in [-0.785, 0.785], uniform
CONTINUOUS_SEED = 2024
STEADY_WINDOW_STEPS = 50
"""Steps of the steady-state window at the end of an episode (2.5 s at 20 Hz)."""


def continuous_starts(n=100, seed=CONTINUOUS_SEED):
    """Return ``n`` seeded starts drawn uniformly from the corners' box (position and angles).

    The same ``seed`` gives the same starts on every machine (numpy PCG64).
    """
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        pos = np.array([rng.uniform(*CORNER_XY), rng.uniform(*CORNER_XY), rng.uniform(*CORNER_Z)])
        rpy = rng.uniform(CORNER_ANGLES[0], CORNER_ANGLES[-1], 3)
        out.append((pos, rpy))
    return out


def tilted_start(rng):
    """Draw a training start with the corner test's hardest attitudes, not one of its starts.

    Position uniform in the corners' box (continuous: never a grid point of the corner test or
    of the ``tilted`` selection set), roll, pitch and yaw each +-0.785 rad with random signs.
    Returns (position (3,), rpy (3,)); draws 6 numbers from ``rng`` (a numpy Generator).
    """
    pos = np.array([rng.uniform(*CORNER_XY), rng.uniform(*CORNER_XY), rng.uniform(*CORNER_Z)])
    rpy = np.where(rng.random(3) < 0.5, CORNER_ANGLES[0], CORNER_ANGLES[-1])
    return pos, rpy


SUCCESS_RADIUS_M = MetricsConfig.success_radius_m
"""A surviving episode that ends this close to the target is a success [m] (the evaluation
metrics' success radius, defined there)."""


@dataclass(frozen=True)
class SeededStart:
    """A start drawn by the world itself: reset with this seed (start and, SC1-SC3, target)."""

    seed: int


def seeded_starts(n, seed):
    """``n`` seeded world resets ``seed``, ``seed + 1``, ... (the protocol's sampled episodes)."""
    return [SeededStart(int(seed) + i) for i in range(n)]


def spread(items, n):
    """``n`` items evenly spread over ``items`` (all when n >= len)."""
    if n >= len(items):
        return list(items)
    idx = np.linspace(0, len(items) - 1, n).round().astype(int)
    return [items[i] for i in idx]


def start_state(start):
    """Return the :class:`uav_sim.world.StartState` (at rest) of a (position, rpy) start.

    A StartState and None pass through.
    """
    from uav_sim.world import StartState
    if start is None or isinstance(start, StartState):
        return start
    return StartState(position=np.asarray(start[0], float), rpy=np.asarray(start[1], float),
                      linear_velocity=np.zeros(3), angular_velocity=np.zeros(3))


class WorldStepper:
    """Stepper over an in-process :class:`uav_sim.world.World`.

    ``encoder``: a callable filling a state's image codes (:class:`uav_agent.codes.
    InProcessEncoder`) for stages that read them; None = codes stay unset.
    """

    def __init__(self, world, encoder=None):
        """Wrap ``world``."""
        self.world = world
        self.encoder = encoder or (lambda state: state)
        self._next = None

    def reset(self, seed=None, start=None, target=None):
        """Reset the world; ``start`` = (position, rpy) or a StartState, or None to sample."""
        return self.encoder(self.world.reset(seed=seed, start=start_state(start),
                                             target=target))

    def send(self, pwm):
        """Step the world now (in-process there is nothing to overlap)."""
        self._next = self.encoder(self.world.step(pwm))

    def receive(self):
        """State after the last :meth:`send`."""
        return self._next


@dataclass
class EvalResult:
    """Deterministic evaluation over a set of starts."""

    episodes: int
    survived: int
    survival_rate: float
    mean_distance: float
    """Mean over episodes of the per-episode mean distance to target [m]."""
    worst_mean_distance: float
    mean_return: float
    end_reasons: dict
    ss_error: float = float('nan')
    """Mean over episodes of the mean distance over the last ``STEADY_WINDOW_STEPS`` steps
    flown (the steady-state error of the evaluation metrics) [m]."""
    success: int = 0
    """Episodes that survived and ended within ``SUCCESS_RADIUS_M`` of the target."""
    spl: float = 0.0
    """Success weighted by path length: mean of S_i L_i / max(P_i, L_i) (L: start-target
    distance, P: path flown)."""
    path_efficiency: float = 0.0
    """Mean over episodes of L_i / max(P_i, L_i)."""

    @property
    def success_rate(self):
        """Fraction of successful episodes."""
        return self.success / max(1, self.episodes)


class EpisodeRunner:
    """Drives training episodes: one call to :meth:`step` = one environment step.

    ``on_episode(stats)`` is called at every episode end (including cut episodes).
    """

    def __init__(self, learner, stepper, task, on_episode=None, seed=None, retry_failed=0.0,
                 vehicle=0, tilted_starts=0.0):
        """``seed`` is passed to the first reset only (the world's stream continues after).

        ``vehicle``: index of the vehicle this runner drives in a fleet (:class:`FleetRunner`;
        counted in :attr:`steps`, passed to nothing else).

        ``retry_failed``: probability that an episode ended by a terminal state (collision,
        too far, outside the arena) is followed by one from the same start and target, drawn
        from the learner's RNG (so a seeded run stays reproducible). The starts the policy
        fails on are rare in the start grid (a 45 deg double tilt low over the floor is 0.3 %
        of the draws); retrying them is a minimal form of prioritised start replay.

        ``tilted_starts``: probability that an episode (not a retry) starts from
        :func:`tilted_start` drawn from the learner's RNG instead of the world's sampler: the
        triple 45 deg tilts of the corner test are 0.6 % of the grid's attitudes, so a 150 k
        step run sees a given one about once.
        """
        self.learner = learner
        self.stepper = stepper
        self.task = task
        self.on_episode = on_episode
        self.retry_failed = float(retry_failed)
        self.tilted_starts = float(tilted_starts)
        self.vehicle = int(vehicle)
        self.steps = 0
        """Transitions this runner recorded (its vehicle's share of the learner's)."""
        self._seed = seed
        self._obs = None
        self._pwm = np.zeros(4, dtype=np.float32)
        self.last_stats = None
        self.retries = 0
        """Episodes started again from a failed start."""
        self._start = None
        self._retry = None

    def _reset(self):
        retry, self._retry = self._retry, None
        if retry is not None:
            self.retries += 1
            state = self.stepper.reset(start=retry[0], target=retry[1])
        elif self.tilted_starts > 0 and self.learner.np_rng.random() < self.tilted_starts:
            state = self.stepper.reset(seed=self._seed, start=tilted_start(self.learner.np_rng))
        else:
            state = self.stepper.reset(seed=self._seed)
        self._seed = None
        if self.retry_failed > 0:
            from uav_common.convert import quat_to_rpy
            self._start = ((np.array(state.position, float), quat_to_rpy(state.orientation)),
                           np.array(state.target, float))
        self._obs = self.task.reset(state)

    def step(self):
        """Act, send, learn (overlapping the step), receive, record. Returns updates done."""
        self.begin()
        n = self.learner.learn()
        self.end()
        return n

    def begin(self):
        """Reset when no episode is in flight; act on the observation and send the command."""
        if self._obs is None:
            self._reset()
        action = self._action = self.learner.act(self._obs)
        self.learner.pwm_map.to_pwm(action, out=self._pwm)
        self.stepper.send(self._pwm)

    def end(self):
        """Receive the state after the command of :meth:`begin`; record the transition.

        Raises :class:`ObservationTimeout` (the episode is cut and ends) when it does not come.
        """
        try:
            state = self.stepper.receive()
        except ObservationTimeout:
            stats = self.task.cut(EndReason.OBSERVATION_TIMEOUT)
            self._finish(stats)
            raise
        next_obs, r, terminated, truncated, _ = self.task.step(state)
        self.learner.record(self._obs, self._action, r, next_obs, terminated, truncated)
        self.steps += 1
        if terminated or truncated:
            self._finish(self.task.stats)
        else:
            self._obs = next_obs

    def interrupt(self, stepper=None):
        """Abandon the episode in flight (its stepper, or ``stepper``, served something else)."""
        if stepper is None or stepper is self.stepper:
            self._obs = None

    def _finish(self, stats):
        stats.vehicle = self.vehicle
        self.learner.episodes += 1
        self.last_stats = stats
        self._obs = None
        if self.retry_failed > 0 and stats.terminated and self._start is not None and \
                self.learner.np_rng.random() < self.retry_failed:
            self._retry = self._start
        if self.on_episode is not None:
            self.on_episode(stats)


VEHICLE_SEED_STRIDE = 1000
"""Vehicle k of a fleet run with seed s draws its worlds from seed s + 1000 k (vehicle 0 is the
one-vehicle run's stream)."""


def vehicle_seed(seed, vehicle):
    """Seed of vehicle ``vehicle``'s world in a run seeded ``seed`` (None stays None)."""
    return None if seed is None else int(seed) + VEHICLE_SEED_STRIDE * int(vehicle)


class FleetRunner:
    """Drives N vehicles into one learner: one call to :meth:`step` = one step of each.

    Every vehicle's command goes out first (their sims step concurrently, each in its own
    process), then the learner runs the updates that are due (``sac.updates_per_step`` per
    transition recorded, so the update-to-data ratio does not depend on N), then each vehicle's
    state is received and its transition recorded, vehicle 0 first. A vehicle whose state does
    not come has its episode cut and starts a new one at its next step; the others go on (the
    first :class:`ObservationTimeout` is raised after all were received).
    """

    def __init__(self, runners):
        """``runners``: one :class:`EpisodeRunner` per vehicle, sharing one learner."""
        if not runners or any(r.learner is not runners[0].learner for r in runners):
            raise ValueError('FleetRunner: one or more EpisodeRunners sharing one learner')
        self.runners = list(runners)
        self.learner = runners[0].learner

    @property
    def retries(self):
        """Episodes started again from a failed start, all vehicles."""
        return sum(r.retries for r in self.runners)

    @property
    def steps(self):
        """Transitions recorded per vehicle (list)."""
        return [r.steps for r in self.runners]

    def step(self):
        """One step of every vehicle; returns the updates done.

        A vehicle whose reset fails (its sim does not answer) sends nothing this step and tries
        again at the next; the others' states are still received, so no command is left
        without its transition.
        """
        timeout, sent = None, []
        for r in self.runners:
            try:
                r.begin()
                sent.append(r)
            except ObservationTimeout as exc:
                timeout = timeout or exc
        n = self.learner.learn()
        for r in sent:
            try:
                r.end()
            except ObservationTimeout as exc:
                timeout = timeout or exc
        if timeout is not None:
            raise timeout
        return n

    def interrupt(self, stepper=None):
        """Abandon the episode in flight of the vehicle driven by ``stepper`` (None: all)."""
        for r in self.runners:
            r.interrupt(stepper)
