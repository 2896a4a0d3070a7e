"""Evaluation metrics on synthetic trajectories with answers known by hand."""
import math
import sys

import numpy as np
import pytest

from uav_agent.evaluation import metrics as M


def make_traj(position, target=(0.0, 0.0, 1.7), dt=0.05, rates=None, pwm=None, reward=None,
              end_reason=M.END_TIME_LIMIT):
    """Build an EpisodeTrajectory around a (T, 3) position path."""
    pos = np.asarray(position, dtype=float)
    n_obs = pos.shape[0]
    t = np.arange(n_obs) * dt
    vel = np.gradient(pos, dt, axis=0)
    rates = np.zeros((n_obs, 3)) if rates is None else rates
    pwm = np.full((n_obs - 1, 4), 9.0) if pwm is None else pwm
    if reward is None:
        reward = M.thesis_reward(pos[1:], np.asarray(target), rates[1:])
    return M.EpisodeTrajectory(t=t, position=pos, velocity=vel, rpy=np.zeros((n_obs, 3)),
                               angular_velocity=rates, pwm=pwm, target=target, reward=reward,
                               end_reason=end_reason)


def test_core_does_not_import_rclpy():
    # in a fresh interpreter: other tests of the session import rclpy themselves
    import subprocess
    code = ('import sys, uav_agent.evaluation.metrics, uav_agent.evaluation.plots, '
            'uav_agent.evaluation.report; assert "rclpy" not in sys.modules, "rclpy imported"')
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]


def test_straight_path_has_efficiency_one_and_spl_one():
    start, target = np.array([1.5, -1.5, 1.2]), np.array([0.0, 0.0, 1.7])
    s = np.linspace(0, 1, 251)[:, None]
    traj = make_traj(start + s * (target - start), target=target)
    m = M.episode_metrics(traj)
    length = float(np.linalg.norm(target - start))
    assert m['travelled_path'] == pytest.approx(length)
    assert m['best_path'] == pytest.approx(length)
    assert m['shortest_path'] == pytest.approx(length)
    assert m['path_efficiency'] == pytest.approx(1.0)
    assert m['spl'] == pytest.approx(1.0)
    assert m['overshoot'] == pytest.approx(0.0, abs=1e-12)
    assert m['survived'] == 1.0 and m['success'] == 1.0 and m['collision'] == 0.0


def test_detour_halves_efficiency():
    # out 1 m along x and back 1 m along x then up: travelled 2 + 1, start-end 1 (z)
    p = np.concatenate([np.linspace([0, 0, 1], [1, 0, 1], 101),
                        np.linspace([1, 0, 1], [0, 0, 1], 101)[1:],
                        np.linspace([0, 0, 1], [0, 0, 2], 101)[1:]])
    m = M.episode_metrics(make_traj(p, target=(0.0, 0.0, 2.0)))
    assert m['travelled_path'] == pytest.approx(3.0)
    assert m['best_path'] == pytest.approx(1.0)
    assert m['path_efficiency'] == pytest.approx(1.0 / 3.0)
    # success (ends on target): SPL = L / max(P, L) = 1 / 3
    assert m['spl'] == pytest.approx(1.0 / 3.0)


def test_known_overshoot_is_measured():
    # 1-D step in z from 1.0 to 2.0 that peaks at 2.25 m (25 %) and comes back
    z = np.concatenate([np.linspace(1.0, 2.25, 41), np.linspace(2.25, 2.0, 41)[1:],
                        np.full(100, 2.0)])
    p = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    m = M.episode_metrics(make_traj(p, target=(0.0, 0.0, 2.0)))
    assert m['overshoot'] == pytest.approx(0.25)
    assert m['overshoot_pct'] == pytest.approx(25.0)
    assert m['overshoot_z'] == pytest.approx(0.25)
    assert m['overshoot_x'] == 0.0 and m['overshoot_y'] == 0.0


def test_overshoot_is_zero_when_approaching_from_below():
    z = 2.0 - np.exp(-np.arange(200) * 0.05)
    p = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    assert M.episode_metrics(make_traj(p, target=(0.0, 0.0, 2.0)))['overshoot'] == 0.0


def test_known_settling_time():
    # distance 1.0 * exp(-t / tau): enters 0.1 m for good at t = tau ln 10
    tau, dt = 0.5, 0.05
    t = np.arange(251) * dt
    z = 2.0 - np.exp(-t / tau)
    p = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    m = M.episode_metrics(make_traj(p, target=(0.0, 0.0, 2.0), dt=dt))
    exact = tau * math.log(10.0)
    # first sample at or after the exact crossing
    assert m['settling_time'] == pytest.approx(math.ceil(exact / dt - 1e-9) * dt)
    assert m['settled'] == 1.0


def test_settling_time_ignores_a_temporary_entry():
    d = np.array([1.0, 0.05, 0.05, 0.5, 0.2, 0.05, 0.05, 0.05])
    assert M.settling_time(np.arange(8) * 0.1, d, 0.1) == pytest.approx(0.5)
    assert math.isnan(M.settling_time(np.arange(3) * 0.1, np.array([1.0, 0.05, 0.2]), 0.1))
    assert M.settling_time(np.arange(3) * 0.1, np.array([0.01, 0.05, 0.02]), 0.1) == 0.0


def test_steady_state_error_rmse_and_mean_distance():
    # constant offset of (0.1, -0.2, 0.3) m for the whole episode
    target = np.array([0.0, 0.0, 1.7])
    offset = np.array([0.1, -0.2, 0.3])
    p = np.broadcast_to(target - offset, (251, 3))
    m = M.episode_metrics(make_traj(p, target=target))
    assert m['ss_error_x'] == pytest.approx(0.1)
    assert m['ss_error_y'] == pytest.approx(0.2)
    assert m['ss_error_z'] == pytest.approx(0.3)
    assert m['rmse_z'] == pytest.approx(0.3)
    assert m['mean_distance'] == pytest.approx(float(np.linalg.norm(offset)))
    assert m['ss_error'] == pytest.approx(float(np.linalg.norm(offset)))
    assert m['settled'] == 0.0 and math.isnan(m['settling_time'])


def test_steady_state_window_is_last_2_5_s():
    # z error 1.0 m until t = 10 s, 0.2 m in the last 2.5 s (t > 10.0 of 12.5 s)
    t = np.arange(251) * 0.05
    z = np.where(t > 10.0 + 1e-9, 1.5, 0.7)
    p = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    m = M.episode_metrics(make_traj(p, target=(0.0, 0.0, 1.7)))
    assert m['ss_error_z'] == pytest.approx(0.2)


def test_reward_return_mean_reward_rates_and_smoothness():
    n_obs = 11
    rates = np.tile([0.2, -0.4, 1.0], (n_obs, 1))
    target = np.array([0.0, 0.0, 1.7])
    p = np.broadcast_to(target + [0.0, 0.0, 0.5], (n_obs, 3))
    pwm = np.tile([10.0, 12.0, 10.0, 12.0], (n_obs - 1, 1))
    pwm[::2] += 2.0  # alternate by 2 % every step
    traj = make_traj(p, target=target, rates=rates, pwm=pwm)
    m = M.episode_metrics(traj)
    r = 1.5 - 0.5 - 0.05 * 0.2 - 0.05 * 0.4 - 0.1 * 1.0
    assert m['mean_reward'] == pytest.approx(r)
    assert m['episode_return'] == pytest.approx(10 * r)
    assert m['rate_rms_roll'] == pytest.approx(0.2)
    assert m['rate_rms_pitch'] == pytest.approx(0.4)
    assert m['rate_rms_yaw'] == pytest.approx(1.0)
    assert m['smoothness'] == pytest.approx(2.0)


def test_spl_hand_computed_over_three_episodes():
    # ep 1 straight and successful: 1; ep 2 successful with a detour P = 3, L = 1: 1/3;
    # ep 3 crashed: 0. SPL = (1 + 1/3 + 0) / 3 = 4/9.
    straight = np.linspace([0, 0, 1], [0, 0, 2], 101)
    detour = np.concatenate([np.linspace([0, 0, 1], [1, 0, 1], 101),
                             np.linspace([1, 0, 1], [0, 0, 1], 101)[1:],
                             np.linspace([0, 0, 1], [0, 0, 2], 101)[1:]])
    crash = np.linspace([0, 0, 1], [0, 0, 0], 21)
    trajs = [make_traj(straight, target=(0, 0, 2.0)), make_traj(detour, target=(0, 0, 2.0)),
             make_traj(crash, target=(0, 0, 2.0), end_reason=M.END_COLLISION)]
    per, summary = M.evaluate_episodes(trajs)
    assert [p['spl'] for p in per] == pytest.approx([1.0, 1.0 / 3.0, 0.0])
    assert summary.mean['spl'] == pytest.approx(4.0 / 9.0)
    assert summary.rates['survival_rate'] == pytest.approx(2.0 / 3.0)
    assert summary.rates['collision_rate'] == pytest.approx(1.0 / 3.0)
    assert summary.rates['success_rate'] == pytest.approx(2.0 / 3.0)
    assert summary.end_reasons == {M.END_TIME_LIMIT: 2, M.END_COLLISION: 1}


def test_unsuccessful_survivor_scores_zero_spl():
    p = np.broadcast_to([0.0, 0.0, 1.0], (51, 3))
    m = M.episode_metrics(make_traj(p, target=(0.0, 0.0, 2.0)))
    assert m['survived'] == 1.0 and m['success'] == 0.0 and m['spl'] == 0.0
    # a vehicle that never moves has efficiency 1 by definition (0 / 0)
    assert m['path_efficiency'] == 1.0


def test_aggregate_skips_nan_and_lists_all_metrics():
    per = [{k: 1.0 for k in M.EPISODE_METRICS}, {k: 3.0 for k in M.EPISODE_METRICS}]
    per[1]['settling_time'] = float('nan')
    s = M.aggregate(per)
    assert set(s.mean) == set(M.EPISODE_METRICS)
    assert s.mean['settling_time'] == 1.0
    assert s.mean['rmse_x'] == 2.0 and s.std['rmse_x'] == 1.0
    with pytest.raises(ValueError, match='at least one'):
        M.aggregate([])


@pytest.mark.parametrize('change, match', [
    (dict(pwm=np.zeros((5, 4))), 'pwm must have shape'),
    (dict(reward=np.zeros(3)), 'reward must have shape'),
    (dict(position=np.zeros((11, 2))), 'position must have shape'),
    (dict(end_reason='crashed'), "end_reason 'crashed'"),
    (dict(t=np.zeros(11)), 'strictly increasing'),
    (dict(target=np.array([0.0, np.nan, 1.0])), 'target holds NaN'),
])
def test_bad_records_are_rejected_with_a_named_problem(change, match):
    n_obs = 11
    kwargs = dict(t=np.arange(n_obs) * 0.05, position=np.zeros((n_obs, 3)),
                  velocity=np.zeros((n_obs, 3)), rpy=np.zeros((n_obs, 3)),
                  angular_velocity=np.zeros((n_obs, 3)), pwm=np.zeros((n_obs - 1, 4)),
                  target=np.zeros(3), reward=np.zeros(n_obs - 1))
    kwargs.update(change)
    with pytest.raises(M.TrajectoryError, match=match):
        M.EpisodeTrajectory(**kwargs)


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match='settling_radius_m'):
        M.MetricsConfig(settling_radius_m=0.0)
