#!/usr/bin/env python3
"""Soak benchmark: sim + recorder + a lock-step client for N minutes; leaks, drift, losses.

Brings up ``config/graph_sc0.yaml`` (sim_node lock-step + recorder) through the project's
launcher and drives it from this process with the trainer's :class:`GraphStepper` (hover
commands, an episode reset every 250 steps). Prints one line per window: steps/s, resident
memory (RSS) of the sim, the recorder and this client, and the bag's size; then per process the
RSS growth from the first to the last window (after a warm-up window), the step-rate drift, and
per topic the messages published against those recorded in the bag (``missing`` must be 0).

Usage: ``source env.sh && python scripts/soak.py [--minutes 10] [--window-s 30]
[--json out.json]``. Exit code 1 when a message is missing from the bag.
"""
import argparse
import json
import os
from pathlib import Path
import sys
import tempfile
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _rss_mb(pid):
    try:
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float('nan')


def _children(pid):
    """{name: pid} of the graph's nodes below the launcher ``pid`` (by ``__node:=``)."""
    out = {}
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            stat = open(f'/proc/{entry}/stat').read()
            if int(stat.rsplit(')', 1)[1].split()[1]) != pid:
                continue
            cmd = open(f'/proc/{entry}/cmdline').read().split('\0')
        except (OSError, IndexError, ValueError):
            continue
        for arg in cmd:
            if arg.startswith('__node:='):
                out[arg.split(':=', 1)[1]] = int(entry)
    return out


def _dir_mb(path):
    return sum(p.stat().st_size for p in Path(path).glob('*') if p.is_file()) / 1e6


def main(argv=None):
    """Run the soak; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--window-s', type=float, default=30.0)
    parser.add_argument('--json', default='', help='also write the figures here')
    parser.add_argument('--workdir', default='', help="run and bag folder ('' = temporary)")
    args = parser.parse_args(argv)
    from uav_common.dds_profile import require_profile
    require_profile('soak')
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from uav_agent.ros.graph import GraphStepper, launch_graph, stop_graph
    from uav_agent.ros.contract import required_topics
    from uav_common import topics
    from uav_bag import bag_info
    from uav_sim.airframe import load_airframe

    work = Path(args.workdir or tempfile.mkdtemp(prefix='soak_'))
    work.mkdir(parents=True, exist_ok=True)
    proc, bag, _ = launch_graph(ROOT / 'config' / 'graph_sc0.yaml', work, 'soak', True, 1,
                                'SC0', 'thesis', work / 'bags')
    rclpy.init()
    node = rclpy.create_node('soak_client', namespace='/' + topics.DEFAULT_NAMESPACE)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    stepper = GraphStepper(node, ex, required_topics('SC0'), timeout_s=10.0)
    windows, received, sent = [], {}, 0
    try:
        if not stepper.wait_for_sim(60.0) or not stepper.wait_for_recorder(60.0):
            print('soak: the sim or the recorder did not come up within 60 s', file=sys.stderr)
            return 1
        pids = dict(_children(proc.pid), client=os.getpid())
        hover = np.full(4, load_airframe('thesis').hover_pwm(), np.float32)
        end = time.monotonic() + args.minutes * 60.0
        t_win, steps_win, steps = time.monotonic(), 0, 0
        print(f'# soak {args.minutes:g} min, window {args.window_s:g} s, processes {pids}')
        print('window | t [s] | steps/s | RSS sim [MB] | RSS recorder [MB] | RSS client [MB] '
              '| bag [MB]')
        while time.monotonic() < end:
            stepper.reset(seed=steps)
            for name in stepper.collector.required:
                received[name] = received.get(name, 0) + 1
            for _ in range(250):
                stepper.send(hover)
                sent += 1
                stepper.receive()
                for name in stepper.collector.required:
                    received[name] = received.get(name, 0) + 1
                steps += 1
                steps_win += 1
            now = time.monotonic()
            if now - t_win >= args.window_s:
                w = {'t_s': round(args.minutes * 60.0 - (end - now), 1),
                     'steps_per_s': steps_win / (now - t_win),
                     'rss_mb': {k: _rss_mb(p) for k, p in pids.items()},
                     'bag_mb': _dir_mb(bag)}
                windows.append(w)
                print(f'{len(windows):6d} | {w["t_s"]:5.0f} | {w["steps_per_s"]:7.1f} | '
                      f'{w["rss_mb"].get("sim", float("nan")):12.1f} | '
                      f'{w["rss_mb"].get("recorder", float("nan")):17.1f} | '
                      f'{w["rss_mb"]["client"]:15.1f} | {w["bag_mb"]:8.1f}', flush=True)
                t_win, steps_win = now, 0
        stepper.drain([stepper._pub])
    finally:
        stepper.close()
        node.destroy_node()
        rclpy.try_shutdown()
        stop_graph(proc)
    info = bag_info(bag)
    published = {topics.resolve(topics.DEFAULT_NAMESPACE, n): c for n, c in received.items()}
    published[topics.resolve(topics.DEFAULT_NAMESPACE, topics.MOTOR_COMMAND)] = sent
    rows = []
    for name, count in sorted(published.items()):
        rec = info.topics[name].message_count if name in info.topics else 0
        rows.append({'topic': name, 'published': count, 'recorded': rec,
                     'missing': max(0, count - rec)})
    result = {'minutes': args.minutes, 'windows': windows, 'topics': rows}
    if len(windows) >= 3:
        first, last = windows[1], windows[-1]          # window 0 is the warm-up
        result['rss_growth_pct'] = {k: 100.0 * (last['rss_mb'][k] / first['rss_mb'][k] - 1.0)
                                    for k in first['rss_mb']}
        result['rate_drift_pct'] = 100.0 * (last['steps_per_s'] / first['steps_per_s'] - 1.0)
        print('RSS growth, window 2 -> last: ' + ', '.join(
            f'{k} {v:+.2f} %' for k, v in result['rss_growth_pct'].items()))
        print(f'step rate drift, window 2 -> last: {result["rate_drift_pct"]:+.1f} %')
    print('topic | published | recorded | missing')
    for r in rows:
        print(f'{r["topic"]} | {r["published"]} | {r["recorded"]} | {r["missing"]}')
    missing = sum(r['missing'] for r in rows)
    print(f'messages missing from the bag: {missing}')
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    return 1 if missing else 0


if __name__ == '__main__':
    raise SystemExit(main())
