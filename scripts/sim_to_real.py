#!/usr/bin/env python3
"""Sim-to-real gap: an actor trained in lock-step, flown in real time with hardware effects.

For each condition the sim node runs in ``mode:=realtime`` (its own process; optionally IMU
noise, motor lag, an actuation delay) and ``ros2 run uav_agent policy -p mode:=realtime`` flies
it (its own process, ``use_sim_time:=false``, nothing waits for anyone). This script resets the
sim to each of the first ``--starts`` fresh continuous SC0 starts (the trainer's final-test set)
and watches 250 steps (12.5 s) of each through ``odom`` and ``status``. The reference is the same
starts in lock-step, in-process. Per condition: survival (no collision, never beyond 19.5 m) and
the hover error (mean distance to the target over the last 2.5 s), mean over the starts.

Usage: ``source env.sh && python scripts/sim_to_real.py [--policy sc0] [--starts 10]
[--out docs/figures/sim_to_real] [--integral-gain G]`` (writes ``<out>.json`` and
``<out>.png``). About ``starts x 13 s`` per real-time condition.
"""
import argparse
import json
import os
from pathlib import Path
import sys
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONDITIONS = [
    ('real time, ideal sim', {}),
    ('+ IMU noise 0.05, motor lag', {'imu_noise_std': 0.05, 'motor_lag': True}),
    ('+ delay 12.5 ms', {'imu_noise_std': 0.05, 'motor_lag': True, 'command_delay_s': 0.0125}),
    ('+ delay 20.8 ms', {'imu_noise_std': 0.05, 'motor_lag': True, 'command_delay_s': 0.0208}),
    ('+ delay 29.2 ms', {'imu_noise_std': 0.05, 'motor_lag': True, 'command_delay_s': 0.0292}),
]
STEPS = 250
LAST = 50


def _lockstep_reference(policy_name, starts, integral_gain=None):
    from uav_agent.evaluation import protocol as P
    from uav_sim.world import World, WorldConfig
    policy = P.ActorPolicy(policy_name, integral_gain=integral_gain)
    specs = [P.EpisodeSpec(label=f'continuous {i}', seed=1000 + i, start=s)
             for i, s in enumerate(starts)]
    with World(WorldConfig(scenario='SC0', rangers=False)) as world:
        trajs = P.run_in_process(policy, specs, world, policy.config.task)
    out = []
    for t in trajs:
        d = np.linalg.norm(t.position - t.target, axis=1)
        out.append({'survived': t.end_reason == 'time_limit',
                    'hover_error': float(d[-LAST:].mean())})
    return out


class Watcher:
    """Resets the real-time sim to a start and records distance and collisions per step."""

    def __init__(self, node):
        from nav_msgs.msg import Odometry
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from uav_msgs.msg import VehicleStatus
        from uav_msgs.srv import ResetEpisode
        best = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.client = node.create_client(ResetEpisode, 'sim/reset')
        self.srv = ResetEpisode
        self.latest_episode = None      # episode id of the newest status
        self.episode = None             # the episode being watched
        self.distances = []
        self.collided = False
        self.target = np.array([0.0, 0.0, 1.7])
        node.create_subscription(Odometry, 'odom', self._odom, best)
        node.create_subscription(VehicleStatus, 'status', self._status, best)

    def _status(self, msg):
        self.latest_episode = msg.episode_id
        if msg.episode_id == self.episode and msg.collision:
            self.collided = True

    def _odom(self, msg):
        p = msg.pose.pose.position
        if self.episode is not None and self.latest_episode == self.episode:
            self.distances.append(float(np.linalg.norm(np.array([p.x, p.y, p.z])
                                                       - self.target)))

    def fly(self, executor, start):
        """Reset to ``start``, watch STEPS steps; returns survived and hover error."""
        from uav_agent.loop import start_state
        from uav_common.convert import fill_reset_request
        t0 = time.monotonic()
        while self.latest_episode is None and time.monotonic() - t0 < 10.0:
            executor.spin_once(timeout_sec=0.05)     # the sim's episode before the reset
        before = self.latest_episode
        self.episode = None
        req = self.srv.Request()
        fill_reset_request(req, seed=0, start=start_state(start))
        future = self.client.call_async(req)
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        t0 = time.monotonic()
        while self.latest_episode == before and time.monotonic() - t0 < 5.0:
            executor.spin_once(timeout_sec=0.05)
        self.episode = self.latest_episode
        self.distances = []
        self.collided = False
        while len(self.distances) < STEPS and time.monotonic() - t0 < STEPS / 20.0 * 3:
            executor.spin_once(timeout_sec=0.05)
        d = np.array(self.distances[:STEPS]) if self.distances else np.array([np.inf])
        survived = (not self.collided and bool(np.all(d < 19.5))
                    and len(self.distances) >= STEPS)
        return {'survived': survived, 'hover_error': float(d[-LAST:].mean())}


def _realtime_condition(params, policy_name, starts, domain, integral_gain=None):
    import subprocess

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    sim_args = [str(ROOT / 'install/uav_sim/lib/uav_sim/sim_node'), '--ros-args', '-r',
                '__ns:=/uav', '-p', 'mode:=realtime', '-p', 'rangers:=false']
    for k, v in params.items():
        sim_args += ['-p', f'{k}:={str(v).lower() if isinstance(v, bool) else v}']
    log = open(os.devnull, 'w')
    sim = subprocess.Popen(sim_args, env=env, stdout=log, stderr=subprocess.STDOUT)
    pol = subprocess.Popen([str(ROOT / 'install/uav_agent/lib/uav_agent/policy'), '--ros-args',
                            '-r', '__ns:=/uav', '-p', 'mode:=realtime', '-p',
                            'use_sim_time:=false', '-p', f'checkpoint:={policy_name}', '-p',
                            f'integral_gain:={-1.0 if integral_gain is None else integral_gain}'],
                           env=env, stdout=log, stderr=subprocess.STDOUT)
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    ctx = Context()
    rclpy.init(context=ctx, args=['--ros-args', '-r', '__ns:=/uav'])
    node = rclpy.create_node('sim_to_real', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    w = Watcher(node)
    try:
        if not w.client.wait_for_service(timeout_sec=60.0):
            raise RuntimeError('no sim/reset within 60 s')
        time.sleep(8.0)          # the policy node loads torch and its checkpoint
        out = []
        for i, start in enumerate(starts):
            out.append(w.fly(ex, start))
            print(f'  start {i}: survived {out[-1]["survived"]}, hover error '
                  f'{out[-1]["hover_error"]:.3f} m', flush=True)
        return out
    finally:
        ex.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        for proc in (pol, sim):
            proc.terminate()
            proc.wait(timeout=20)


def _summary(rows):
    return {'survival': sum(r['survived'] for r in rows) / len(rows),
            'hover_error': float(np.mean([r['hover_error'] for r in rows if r['survived']]
                                         or [np.nan]))}


def plot(results, policy, starts, path):
    """Bar chart of the hover error per condition, survival written beside each bar."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 3.6))
    names = list(results)
    errors = [results[n]['hover_error'] for n in names]
    ax.barh(names, errors, color='tab:blue')
    for i, n in enumerate(names):
        ax.text(errors[i], i, f' {results[n]["survival"] * 100:.0f} % survived', va='center',
                fontsize=8)
    ax.set_xlim(0, max(errors) * 1.4)
    ax.invert_yaxis()
    ax.set_xlabel('hover error, last 2.5 s [m]')
    ax.set_title(f'{policy}: lock-step training, real-time flight ({starts} fresh SC0 starts)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main():
    """Run every condition; print the table; write JSON and PNG."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--policy', default='sc0')
    ap.add_argument('--starts', type=int, default=10)
    ap.add_argument('--out', default=str(ROOT / 'docs/figures/sim_to_real'))
    ap.add_argument('--conditions', type=int, default=len(CONDITIONS),
                    help='run only the first N real-time conditions')
    ap.add_argument('--plot-only', action='store_true', help='redraw <out>.png from <out>.json')
    ap.add_argument('--integral-gain', type=float, default=None,
                    help="set-point integrator [1/s] (default: the checkpoint's; 0 = raw actor)")
    args = ap.parse_args()
    if args.plot_only:
        data = json.loads(Path(args.out + '.json').read_text())
        plot(data['results'], data['policy'], data['starts'], args.out + '.png')
        return 0
    from uav_common.dds_profile import require_profile
    require_profile('sim_to_real')
    from uav_agent.loop import continuous_starts
    starts = continuous_starts(args.starts)
    results = {'lock-step, in-process (trained so)': _summary(_lockstep_reference(
        args.policy, starts, args.integral_gain))}
    print(f'lock-step reference: {results["lock-step, in-process (trained so)"]}', flush=True)
    for k, (name, params) in enumerate(CONDITIONS[:args.conditions]):
        print(f'{name}: {params}', flush=True)
        results[name] = _summary(_realtime_condition(params, args.policy, starts, 60 + k,
                                                     args.integral_gain))
        print(f'  -> {results[name]}', flush=True)
    print('\n| condition | survival | hover error (last 2.5 s) |\n|---|---|---|')
    for name, r in results.items():
        print(f'| {name} | {r["survival"] * 100:.0f} % | {r["hover_error"]:.3f} m |')
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out + '.json').write_text(json.dumps({'policy': args.policy,
                                                    'starts': args.starts,
                                                    'integral_gain': args.integral_gain,
                                                    'results': results}, indent=2))
    plot(results, args.policy, args.starts, args.out + '.png')
    return 0


if __name__ == '__main__':
    sys.exit(main())
