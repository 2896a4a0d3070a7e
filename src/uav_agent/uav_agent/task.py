"""Reward (thesis eq. 4.3), end of episode (thesis 4.6.5) and episode statistics. Pure numpy.

Reward::

    r = r_alive - k_distance ||target - position|| - k_roll |p| - k_pitch |q| - k_yaw |r|
        [- k_cross_track v_cross]

with the Euclidean distance (eq. 4.4 has sign typos inside the root) and the body rates
p, q, r [rad/s, base_link] standing in for the Euler-angle rates of the text.

Two departures for the long flights of SC1-SC3, both options and off by default (the thesis
form): ``distance_clip`` d_c uses min(d, d_c) in the distance term, so the worst step is
r_alive - k_distance d_c instead of about -17 at 19.5 m; ``terminal_penalty`` P is subtracted
on a terminated step. Under eq. 4.3 with gamma 0.99 a crash from ~8 m away is worth about as
much as flying there at 2 m/s (-107 against -108), so the thesis reward teaches crashing from
far starts; with d_c = 2.5 and P = 100 (>= |worst step| / (1 - gamma)) ending an episode is
never better than flying on. A d_c above the SC0 start distances (<= 2.2 m) leaves SC0's reward
unchanged, so a policy moved on from SC0 keeps its values near the target. A third, also off by
default: ``k_cross_track`` k subtracts k x v_cross, the speed across the straight line to the
target (beyond d_c the distance term is flat, so nothing else in the reward asks for a straight
path). The term has no lower bound, so with it P >= |worst step| / (1 - gamma) no longer holds
for every flight: a step across the line at 3 m/s with k = 1 costs 3 more.

End of episode, checked in this order: collision, distance > ``max_distance``, outside the arena
(these are *terminated*: no bootstrap), then ``max_steps`` reached (*truncated*: a time limit,
bootstrapped through). The reason codes are those of ``uav_msgs/EpisodeReport``.
"""
from dataclasses import dataclass
import enum
import math

import numpy as np

from uav_common.convert import quat_to_matrix

from uav_agent.errors import AgentConfigError
from uav_agent.observation import ObservationBuilder


class EndReason(enum.IntEnum):
    """Why an episode ended (values = ``uav_msgs/EpisodeReport`` END_*)."""

    NONE = 0
    COLLISION = 1
    TOO_FAR = 2
    OUTSIDE_ARENA = 3
    TIME_LIMIT = 4
    OBSERVATION_TIMEOUT = 5


TERMINAL_REASONS = frozenset({EndReason.COLLISION, EndReason.TOO_FAR, EndReason.OUTSIDE_ARENA})


@dataclass(frozen=True)
class TaskConfig:
    """Reward weights and end-of-episode limits."""

    r_alive: float = 1.5
    """Constant reward per step [1] (thesis 1.5)."""
    k_distance: float = 1.0
    """Weight of the distance to target [1/m]."""
    k_roll: float = 0.05
    """Weight of |roll rate| [s/rad]."""
    k_pitch: float = 0.05
    """Weight of |pitch rate| [s/rad]."""
    k_yaw: float = 0.1
    """Weight of |yaw rate| [s/rad] (higher: yaw caused the ringing, thesis 4.6.4)."""
    max_steps: int = 250
    """Time limit [steps] (12.5 s at 20 Hz): truncation."""
    max_distance: float = 19.5
    """Distance to target beyond which the episode terminates [m] (thesis 19.5, original 6.5)."""
    terminate_on_collision: bool = True
    """A collision terminates the episode."""
    terminate_outside_arena: bool = True
    """Leaving the arena's flight limit terminates the episode."""
    distance_clip: float = 0.0
    """0 = off (thesis). d_c > 0 [m]: the distance term uses min(d, d_c)."""
    terminal_penalty: float = 0.0
    """Subtracted from the reward of a terminated step (collision, too far, outside the
    arena) [1]; 0 = thesis."""
    k_cross_track: float = 0.0
    """0 = off (thesis). k > 0 [s/m]: minus k x the speed across the straight line to the
    target (the world velocity's component perpendicular to target - position): a signal
    for straight flight where ``distance_clip`` makes the distance term flat."""

    def __post_init__(self):
        """Validate limits."""
        if self.max_steps < 1:
            raise AgentConfigError(f'task.max_steps must be >= 1, got {self.max_steps}')
        if not self.max_distance > 0:
            raise AgentConfigError(f'task.max_distance must be > 0, got {self.max_distance}')
        for key in ('distance_clip', 'terminal_penalty', 'k_cross_track'):
            if not getattr(self, key) >= 0:
                raise AgentConfigError(f'task.{key} must be >= 0, got {getattr(self, key)}')


def reward(config: TaskConfig, state):
    """Return the reward of eq. 4.3 (and the options above) for a StepState (float)."""
    d = float(np.linalg.norm(state.target - state.position))
    if config.distance_clip > 0:
        d = min(d, config.distance_clip)
    p, q, r = state.angular_velocity
    out = (config.r_alive - config.k_distance * d - config.k_roll * abs(p)
           - config.k_pitch * abs(q) - config.k_yaw * abs(r))
    if config.k_cross_track > 0:
        out -= config.k_cross_track * cross_track_speed(state)
    return out


def cross_track_speed(state):
    """Return the speed across the straight line to the target [m/s] (0 at the target)."""
    err = np.asarray(state.target, dtype=np.float64) - state.position
    n = float(np.linalg.norm(err))
    if n < 1e-9:
        return 0.0
    vel = quat_to_matrix(state.orientation) @ np.asarray(state.linear_velocity,
                                                         dtype=np.float64)   # body -> world
    along = float(vel @ err) / n
    return math.sqrt(max(0.0, float(vel @ vel) - along * along))


def end_reason(config: TaskConfig, state):
    """:class:`EndReason` of ``state`` (NONE while the episode goes on)."""
    if config.terminate_on_collision and state.collision:
        return EndReason.COLLISION
    if float(np.linalg.norm(state.target - state.position)) > config.max_distance:
        return EndReason.TOO_FAR
    if config.terminate_outside_arena and not state.inside_arena:
        return EndReason.OUTSIDE_ARENA
    if state.step >= config.max_steps:
        return EndReason.TIME_LIMIT
    return EndReason.NONE


@dataclass
class EpisodeStats:
    """Summary of one episode (fields of ``uav_msgs/EpisodeReport``)."""

    episode_id: int = 0
    steps: int = 0
    episode_return: float = 0.0
    end_reason: EndReason = EndReason.NONE
    terminated: bool = False
    truncated: bool = False
    travelled_path: float = 0.0
    shortest_path: float = 0.0
    final_error: float = 0.0
    mean_distance: float = 0.0
    scenario: str = 'SC0'
    stamp_ns: int = 0
    vehicle: int = 0
    """Index of the fleet vehicle that flew it (0 without a fleet; not in the message: a fleet
    publishes each vehicle's reports under its own namespace)."""


class Task:
    """Observation, reward and end of episode in one place, shared by both paths.

    ``reset(state) -> obs``; ``step(state) -> (obs, reward, terminated, truncated, reason)``.
    The returned observation array is owned by the caller (a fresh copy).
    """

    def __init__(self, config: TaskConfig, builder: ObservationBuilder):
        """Use ``builder`` for observations."""
        self.config = config
        self.builder = builder
        self.stats = EpisodeStats()
        self._distance_sum = 0.0

    def reset(self, state):
        """Start an episode at ``state`` (step 0); returns the first observation (54,)."""
        self.builder.reset(state)
        d = float(np.linalg.norm(state.target - state.position))
        self.stats = EpisodeStats(episode_id=state.episode_id, shortest_path=d, final_error=d,
                                  mean_distance=d, scenario=state.scenario,
                                  stamp_ns=state.stamp_ns)
        self._distance_sum = 0.0
        return self.builder.build(state)

    def step(self, state):
        """Consume the state after an action: (obs, reward, terminated, truncated, reason)."""
        obs = self.builder.build(state)
        r = reward(self.config, state)
        reason = end_reason(self.config, state)
        terminated = reason in TERMINAL_REASONS
        truncated = reason == EndReason.TIME_LIMIT
        if terminated:
            r -= self.config.terminal_penalty
        d = float(np.linalg.norm(state.target - state.position))
        s = self.stats
        s.steps += 1
        s.episode_return += r
        self._distance_sum += d
        s.final_error = d
        s.mean_distance = self._distance_sum / s.steps
        s.travelled_path = self.builder.travelled_path
        s.stamp_ns = state.stamp_ns
        if reason != EndReason.NONE:
            s.end_reason, s.terminated, s.truncated = reason, terminated, truncated
        return obs, r, terminated, truncated, reason

    def cut(self, reason=EndReason.OBSERVATION_TIMEOUT):
        """End the episode from outside (e.g. an observation timeout): truncated."""
        self.stats.end_reason = reason
        self.stats.truncated = True
        return self.stats
