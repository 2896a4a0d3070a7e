#!/usr/bin/env python3
"""Fly the contract-only stand-in driver (tests/standin_driver.py) with ``pid`` or ``policy``.

The README's real-time figures: the driver (own dynamics, 20 Hz wall clock, best-effort, no
clock/reset/status/target) starts at (1, -1, 1.2); the agent runs ``-p mode:=realtime -p
use_sim_time:=false`` (``policy`` with ``-p checkpoint:=<--checkpoint>``). After 20 s of flight it
prints the final distance to (0, 0, 1.7), the odometry answered, and the round-trip latency the
driver measured (its publish -> the command received), p50 / p95.

Usage: ``source env.sh && python scripts/standin_flight.py --agent pid`` (or ``--agent policy
--checkpoint sc0``). Run it on an otherwise idle machine: latencies are wall-clock.
"""
import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main():
    """Start driver and agent, wait for the flight, print the figures; exit 0."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--agent', choices=('pid', 'policy'), default='pid')
    ap.add_argument('--checkpoint', default='sc0')
    ap.add_argument('--domain', type=int, default=71, help='ROS_DOMAIN_ID of this flight')
    args = ap.parse_args()
    from uav_common.dds_profile import require_profile
    require_profile('standin_flight')
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain))
    out = Path(tempfile.mkdtemp(prefix='standin_')) / 'driver.json'
    driver = subprocess.Popen([sys.executable, str(ROOT / 'tests' / 'standin_driver.py'),
                               '--out', str(out), '--duration', '20', '--ros-args', '-r',
                               '__ns:=/uav'], env=env)
    agent_argv = [str(ROOT / f'install/uav_agent/lib/uav_agent/{args.agent}'), '--ros-args',
                  '-r', '__ns:=/uav', '-p', 'mode:=realtime', '-p', 'use_sim_time:=false']
    if args.agent == 'policy':
        agent_argv += ['-p', f'checkpoint:={args.checkpoint}']
    agent = subprocess.Popen(agent_argv, env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    try:
        driver.wait(timeout=180)
    finally:
        agent.send_signal(2)
        log = agent.communicate(timeout=30)[0]
    result = json.loads(out.read_text())
    final = float(np.linalg.norm(np.array(result['final_position']) - [0.0, 0.0, 1.7]))
    lines = [line for line in log.splitlines() if 'real-time:' in line and 'p95' in line]
    print(f'{args.agent}: final distance {final:.3f} m after 20 s; answered '
          f'{result["answered"]} of {result["published_after_first"]} odometry messages; '
          f'round trip p50 {result["latency_p50_ms"]:.2f} ms, p95 '
          f'{result["latency_p95_ms"]:.2f} ms')
    if lines:
        print('  node: ' + lines[-1].split('real-time: ', 1)[1])
    return 0


if __name__ == '__main__':
    sys.exit(main())
