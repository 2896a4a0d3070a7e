"""Per-episode and aggregated flight metrics (thesis Tables 5.2/5.3 columns, SPL), pure numpy.

An episode is an :class:`EpisodeTrajectory`: ``T = N + 1`` observations (step 0 is the state right
after reset) and the ``N`` commands answering observations ``0..N-1``; ``reward[i]`` is the reward
of the transition from observation ``i`` to ``i + 1``, so it is scored on observation ``i + 1``.
Tracking metrics (distance, RMSE, steady-state error) use observations ``1..N``: the ones the
reward scores, which keeps ``mean_distance`` and eq. 4.3 consistent.
"""
from dataclasses import dataclass, field, fields
import math
from typing import Dict, List, Optional, Sequence

import numpy as np

#: End reasons, the names of uav_msgs/EpisodeReport END_* lower-cased.
END_NONE = 'none'
END_COLLISION = 'collision'
END_TOO_FAR = 'too_far'
END_OUTSIDE_ARENA = 'outside_arena'
END_TIME_LIMIT = 'time_limit'
END_OBSERVATION_TIMEOUT = 'observation_timeout'
END_REASONS = (END_NONE, END_COLLISION, END_TOO_FAR, END_OUTSIDE_ARENA, END_TIME_LIMIT,
               END_OBSERVATION_TIMEOUT)
#: End reasons that are terminal states (the vehicle did not survive).
TERMINAL_REASONS = (END_COLLISION, END_TOO_FAR, END_OUTSIDE_ARENA)

#: thesis eq. 4.3 constants
R_ALIVE = 1.5
W_DISTANCE = 1.0
W_ROLL_RATE = 0.05
W_PITCH_RATE = 0.05
W_YAW_RATE = 0.1


class TrajectoryError(ValueError):
    """An episode record is malformed (shape, length, non-finite value, unknown end reason)."""


@dataclass(frozen=True)
class MetricsConfig:
    """How episodes are scored."""

    steady_state_window_s: float = 2.5
    """Length of the steady-state window at the end of the episode [s]."""
    settling_radius_m: float = 0.1
    """Distance to target below which the vehicle counts as settled [m]."""
    success_radius_m: float = 0.3
    """Final distance to target below which a surviving episode is a success [m]. The thesis
    has no success criterion (it reports survival); SPL needs one, so it is a parameter."""

    def __post_init__(self):
        """Check ranges."""
        for f in fields(self):
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'MetricsConfig.{f.name} must be a finite value > 0, '
                                 f'got {value!r}')


@dataclass
class EpisodeTrajectory:
    """One flown episode as arrays (``T = N + 1`` observations, ``N`` commands)."""

    t: np.ndarray
    """Sim time of each observation [s], (T,) float64, strictly increasing."""
    position: np.ndarray
    """Vehicle position [m, world ENU], (T, 3) float64."""
    velocity: np.ndarray
    """Linear velocity [m/s, world ENU], (T, 3) float64."""
    rpy: np.ndarray
    """Roll, pitch, yaw [rad] (ZYX Euler, base_link -> world), (T, 3) float64."""
    angular_velocity: np.ndarray
    """Body rates roll, pitch, yaw [rad/s, base_link FLU], (T, 3) float64."""
    pwm: np.ndarray
    """Command answering observation i [%, 0..100], (N, 4) float64, motor order 1..4."""
    target: np.ndarray
    """Target [m, world ENU], (3,) or (T, 3) float64 (broadcast to (T, 3))."""
    reward: np.ndarray
    """Reward of transition i -> i + 1 (thesis eq. 4.3), (N,) float64."""
    end_reason: str = END_TIME_LIMIT
    """One of :data:`END_REASONS`."""
    scenario: str = 'SC0'
    """Scenario name."""
    episode: int = 0
    """Index of the episode in its protocol."""
    label: str = ''
    """Free text naming the start (e.g. ``corner 17``)."""
    collision: Optional[np.ndarray] = None
    """Collision flag per observation, (T,) bool, or None (then taken from ``end_reason``)."""
    collision_with: str = ''
    """Body of the episode's first collision (``VehicleStatus.collision_with``), '' = none."""

    def __post_init__(self):
        """Coerce to float arrays and check shapes, lengths and finiteness."""
        self.t = np.asarray(self.t, dtype=np.float64)
        if self.t.ndim != 1 or self.t.size < 2:
            raise TrajectoryError(f't must be (T,) with T >= 2, got shape {self.t.shape}')
        n_obs = self.t.size
        if np.any(np.diff(self.t) <= 0):
            raise TrajectoryError('t must be strictly increasing')
        for name, width in (('position', 3), ('velocity', 3), ('rpy', 3),
                            ('angular_velocity', 3)):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (n_obs, width):
                raise TrajectoryError(f'{name} must have shape ({n_obs}, {width}), '
                                      f'got {arr.shape}')
            setattr(self, name, arr)
        self.pwm = np.asarray(self.pwm, dtype=np.float64)
        if self.pwm.shape != (n_obs - 1, 4):
            raise TrajectoryError(f'pwm must have shape ({n_obs - 1}, 4) (one command per '
                                  f'observation but the last), got {self.pwm.shape}')
        self.reward = np.asarray(self.reward, dtype=np.float64)
        if self.reward.shape != (n_obs - 1,):
            raise TrajectoryError(f'reward must have shape ({n_obs - 1},), '
                                  f'got {self.reward.shape}')
        target = np.asarray(self.target, dtype=np.float64)
        if target.shape == (3,):
            target = np.broadcast_to(target, (n_obs, 3)).copy()
        if target.shape != (n_obs, 3):
            raise TrajectoryError(f'target must have shape (3,) or ({n_obs}, 3), '
                                  f'got {target.shape}')
        self.target = target
        for name in ('t', 'position', 'velocity', 'rpy', 'angular_velocity', 'pwm', 'target',
                     'reward'):
            if not np.all(np.isfinite(getattr(self, name))):
                raise TrajectoryError(f'{name} holds NaN or inf')
        if self.end_reason not in END_REASONS:
            raise TrajectoryError(f'end_reason {self.end_reason!r} is not one of {END_REASONS}')
        if self.collision is not None:
            self.collision = np.asarray(self.collision, dtype=bool)
            if self.collision.shape != (n_obs,):
                raise TrajectoryError(f'collision must have shape ({n_obs},), '
                                      f'got {self.collision.shape}')

    @property
    def steps(self) -> int:
        """Number of control steps N."""
        return self.t.size - 1

    @property
    def error(self) -> np.ndarray:
        """Target minus position [m, world], (T, 3)."""
        return self.target - self.position


def thesis_reward(position, target, body_rates):
    """Thesis eq. 4.3 for each row: 1.5 - |e| - 0.05 |p| - 0.05 |q| - 0.1 |r|.

    ``position``, ``target`` [m, world] and ``body_rates`` [rad/s, body] are (..., 3); returns
    (...,) float64. Used when a record carries no rewards (a bag of a PID flight); it is the
    same formula as the agent's reward module.
    """
    pos = np.asarray(position, dtype=np.float64)
    err = np.linalg.norm(np.asarray(target, dtype=np.float64) - pos, axis=-1)
    w = np.abs(np.asarray(body_rates, dtype=np.float64))
    return (R_ALIVE - W_DISTANCE * err - W_ROLL_RATE * w[..., 0] - W_PITCH_RATE * w[..., 1]
            - W_YAW_RATE * w[..., 2])


def path_length(position) -> float:
    """Length of a polyline [m]: sum of ||p[i+1] - p[i]||; ``position`` is (T, 3)."""
    pos = np.asarray(position, dtype=np.float64)
    return float(np.sum(np.linalg.norm(np.diff(pos, axis=0), axis=1)))


def settling_time(t, distance, radius) -> float:
    """First time [s since t[0]] after which ``distance`` stays <= ``radius``; nan if never.

    ``t`` (T,) [s], ``distance`` (T,) [m]. A trajectory inside the radius from the start
    settles at 0.
    """
    d = np.asarray(distance, dtype=np.float64)
    outside = np.flatnonzero(d > radius)
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    if last == d.size - 1:
        return float('nan')
    return float(t[last + 1] - t[0])


def overshoot(position, start, target):
    """Overshoot past the target along the start -> target line, and per axis.

    Returns ``(along_m, along_pct, per_axis_m)``: ``along_m`` = max(0, max_t s(t) - L) with
    s(t) the progress of the position projected on the unit start -> target vector and L the
    start-target distance [m]; ``along_pct`` = 100 along_m / L (nan if L = 0); ``per_axis_m``
    (3,) = per axis max(0, max_t of (p - target) in the direction of travel), 0 for an axis
    that starts on target.
    """
    pos = np.asarray(position, dtype=np.float64)
    start = np.asarray(start, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    line = target - start
    length = float(np.linalg.norm(line))
    if length > 1e-9:
        progress = (pos - start) @ (line / length)
        along = max(0.0, float(progress.max()) - length)
        pct = 100.0 * along / length
    else:
        along, pct = 0.0, float('nan')
    direction = np.sign(line)
    past = (pos - target) * direction
    per_axis = np.where(direction != 0, np.maximum(0.0, past.max(axis=0)), 0.0)
    return along, pct, per_axis


#: Per-episode scalar metrics: key -> (description, unit). The report lists all of these.
EPISODE_METRICS = {
    'survived': ('episode not ended by a terminal state (collision, too far, outside)', '1'),
    'success': ('survived and final distance below the success radius', '1'),
    'collision': ('episode saw a collision', '1'),
    'steps': ('control steps flown', '1'),
    'episode_return': ('sum of rewards, thesis eq. 4.3', '1'),
    'mean_reward': ('mean reward per step', '1'),
    'mean_distance': ('mean distance to target', 'm'),
    'final_error': ('distance to target at the last step', 'm'),
    'rmse_x': ('RMSE of the x error', 'm'),
    'rmse_y': ('RMSE of the y error', 'm'),
    'rmse_z': ('RMSE of the z error', 'm'),
    'ss_error_x': ('steady-state |mean x error| over the last 2.5 s', 'm'),
    'ss_error_y': ('steady-state |mean y error| over the last 2.5 s', 'm'),
    'ss_error_z': ('steady-state |mean z error| over the last 2.5 s', 'm'),
    'ss_error': ('mean distance to target over the last 2.5 s', 'm'),
    'settled': ('distance stayed within the settling radius (0.1 m) until the end', '1'),
    'settling_time': ('time to enter the 0.1 m radius for good (settled episodes)', 's'),
    'overshoot': ('overshoot past the target along the start-target line', 'm'),
    'overshoot_pct': ('overshoot relative to the start-target distance', '%'),
    'overshoot_x': ('overshoot past the target in x', 'm'),
    'overshoot_y': ('overshoot past the target in y', 'm'),
    'overshoot_z': ('overshoot past the target in z', 'm'),
    'rate_rms_roll': ('RMS roll rate', 'rad/s'),
    'rate_rms_pitch': ('RMS pitch rate', 'rad/s'),
    'rate_rms_yaw': ('RMS yaw rate', 'rad/s'),
    'smoothness': ('control smoothness: mean |delta PWM| between steps, per motor', '%'),
    'travelled_path': ('path length flown', 'm'),
    'best_path': ('straight line from start to end point (thesis Table 5.2)', 'm'),
    'path_efficiency': ('best path / travelled path (thesis Table 5.2)', '1'),
    'shortest_path': ('straight line from start to target (SPL L_i)', 'm'),
    'spl': ('S_i L_i / max(P_i, L_i), success weighted by path length', '1'),
}

#: Aggregated rates (fractions of episodes) and their source per-episode flag.
RATE_METRICS = {
    'survival_rate': 'survived',
    'success_rate': 'success',
    'collision_rate': 'collision',
    'settled_rate': 'settled',
}


def episode_metrics(traj: EpisodeTrajectory,
                    config: MetricsConfig = MetricsConfig()) -> Dict[str, float]:
    """All of :data:`EPISODE_METRICS` for one episode, as floats (flags as 0.0 / 1.0).

    nan marks an undefined value (settling_time of an episode that never settles,
    overshoot_pct with start on target); aggregation skips nan.
    """
    err = traj.error[1:]
    dist = np.linalg.norm(err, axis=1)
    t = traj.t[1:]
    n = traj.steps
    survived = traj.end_reason not in TERMINAL_REASONS
    final_error = float(np.linalg.norm(traj.error[-1]))
    collided = traj.end_reason == END_COLLISION or (
        traj.collision is not None and bool(traj.collision.any()))
    window = t >= t[-1] - config.steady_state_window_s + 1e-9
    ss_axis = np.abs(err[window].mean(axis=0))
    rmse = np.sqrt(np.mean(err ** 2, axis=0))
    settle = settling_time(traj.t, np.linalg.norm(traj.error, axis=1), config.settling_radius_m)
    ov_along, ov_pct, ov_axis = overshoot(traj.position, traj.position[0], traj.target[0])
    rates = np.sqrt(np.mean(traj.angular_velocity[1:] ** 2, axis=0))
    smooth = float(np.mean(np.abs(np.diff(traj.pwm, axis=0)))) if n > 1 else 0.0
    travelled = path_length(traj.position)
    best = float(np.linalg.norm(traj.position[-1] - traj.position[0]))
    efficiency = best / travelled if travelled > 1e-9 else 1.0
    shortest = float(np.linalg.norm(traj.target[0] - traj.position[0]))
    success = survived and final_error <= config.success_radius_m
    denom = max(travelled, shortest)
    spl = (shortest / denom if denom > 1e-9 else 1.0) if success else 0.0
    ret = float(np.sum(traj.reward))
    out = {
        'survived': float(survived),
        'success': float(success),
        'collision': float(collided),
        'steps': float(n),
        'episode_return': ret,
        'mean_reward': ret / n,
        'mean_distance': float(dist.mean()),
        'final_error': final_error,
        'rmse_x': float(rmse[0]), 'rmse_y': float(rmse[1]), 'rmse_z': float(rmse[2]),
        'ss_error_x': float(ss_axis[0]), 'ss_error_y': float(ss_axis[1]),
        'ss_error_z': float(ss_axis[2]),
        'ss_error': float(dist[window].mean()),
        'settled': float(not math.isnan(settle)),
        'settling_time': settle,
        'overshoot': ov_along, 'overshoot_pct': ov_pct,
        'overshoot_x': float(ov_axis[0]), 'overshoot_y': float(ov_axis[1]),
        'overshoot_z': float(ov_axis[2]),
        'rate_rms_roll': float(rates[0]), 'rate_rms_pitch': float(rates[1]),
        'rate_rms_yaw': float(rates[2]),
        'smoothness': smooth,
        'travelled_path': travelled,
        'best_path': best,
        'path_efficiency': efficiency,
        'shortest_path': shortest,
        'spl': spl,
    }
    missing = set(EPISODE_METRICS) - set(out)
    assert not missing, missing
    return out


@dataclass
class Summary:
    """Aggregate over episodes: rates and per-metric statistics."""

    episodes: int
    """Number of episodes."""
    rates: Dict[str, float] = field(default_factory=dict)
    """Fractions of episodes in [0, 1], keys of :data:`RATE_METRICS`."""
    mean: Dict[str, float] = field(default_factory=dict)
    """Mean over episodes (nan values skipped; nan if all are nan), keys of EPISODE_METRICS."""
    std: Dict[str, float] = field(default_factory=dict)
    """Population standard deviation over episodes (nan skipped)."""
    min: Dict[str, float] = field(default_factory=dict)
    """Minimum over episodes (nan skipped)."""
    max: Dict[str, float] = field(default_factory=dict)
    """Maximum over episodes (nan skipped)."""
    end_reasons: Dict[str, int] = field(default_factory=dict)
    """Episode count per end reason."""

    def as_dict(self):
        """Plain dict (JSON-ready)."""
        return {'episodes': self.episodes, 'rates': self.rates, 'mean': self.mean,
                'std': self.std, 'min': self.min, 'max': self.max,
                'end_reasons': self.end_reasons}


def aggregate(per_episode: Sequence[Dict[str, float]],
              end_reasons: Optional[Sequence[str]] = None) -> Summary:
    """Aggregate per-episode metric dicts; SPL of the set is the mean of the episode terms."""
    if len(per_episode) == 0:
        raise ValueError('aggregate needs at least one episode')
    summary = Summary(episodes=len(per_episode))
    for key in EPISODE_METRICS:
        values = np.array([m[key] for m in per_episode], dtype=np.float64)
        finite = values[~np.isnan(values)]
        if finite.size:
            summary.mean[key] = float(finite.mean())
            summary.std[key] = float(finite.std())
            summary.min[key] = float(finite.min())
            summary.max[key] = float(finite.max())
        else:
            for stat in (summary.mean, summary.std, summary.min, summary.max):
                stat[key] = float('nan')
    for rate, flag in RATE_METRICS.items():
        summary.rates[rate] = float(np.mean([m[flag] for m in per_episode]))
    if end_reasons is not None:
        counts: Dict[str, int] = {}
        for reason in end_reasons:
            counts[reason] = counts.get(reason, 0) + 1
        summary.end_reasons = counts
    return summary


def evaluate_episodes(trajectories: Sequence[EpisodeTrajectory],
                      config: MetricsConfig = MetricsConfig()):
    """Score a list of episodes: returns ``(per_episode list of dicts, Summary)``."""
    per: List[Dict[str, float]] = [episode_metrics(tr, config) for tr in trajectories]
    return per, aggregate(per, [tr.end_reason for tr in trajectories])
