#!/usr/bin/env python3
"""Score training runs for the learner sweep (docs/learner_sweep.md): one Markdown row per run.

    python scripts/sweep_table.py runs/exp/r1-ln runs/exp/r2-ln-s2 ... [--json out.json]

For each run directory: its **last** actor (``actor.pt``) on the 216 corner starts and on the
100 fresh continuous starts (the evaluation protocol, in-process: survived, mean distance,
steady-state error = mean distance over the last 2.5 s), and the worst periodic check of the
second half of training (``evals.csv``: the highest mean distance among the checks at or after
half the run's steps). Prints a table; ``--json`` also writes the numbers. ``--from-final``
takes the last actor's scores from the run's own final test (``final_eval.json``: the same
starts, steady-state error over the last 50 steps) instead of flying them again.
"""
import argparse
import json
from pathlib import Path


def _from_final(run_dir):
    final = json.loads((Path(run_dir) / 'final_eval.json').read_text())['last']
    cfg = json.loads((Path(run_dir) / 'config.json').read_text())

    def entry(e):
        return {'episodes': e['episodes'], 'survived': e['survived'],
                'success_rate': float('nan'), 'mean_distance': e['mean_distance'],
                'ss_error': e['ss_error']}
    return {'run': Path(run_dir).name, 'seed': cfg['seed'], 'steps': None,
            'corners': entry(final), 'continuous': entry(final['continuous'])}


def score_run(run_dir, continuous=100, from_final=False, integral_gain=None):
    """Dict of the row's numbers for one run directory.

    ``integral_gain``: the set-point integrator's gain (None = the checkpoint's, 0 = raw).
    """
    from uav_agent.evaluation import metrics, protocol
    from uav_sim.world import World, WorldConfig
    run_dir = Path(run_dir)
    if from_final:
        return _evals(run_dir, _from_final(run_dir))
    policy = protocol.ActorPolicy(run_dir / 'actor.pt', integral_gain=integral_gain)
    cfg = policy.config
    out = {'run': run_dir.name, 'seed': cfg.seed, 'steps': None}
    world = World(WorldConfig(scenario='SC0', airframe=cfg.airframe, rangers=False))
    try:
        for name, pc in (('corners', protocol.ProtocolConfig()),
                         ('continuous', protocol.ProtocolConfig(corners=False,
                                                                continuous=continuous))):
            trajs = protocol.run_in_process(policy, protocol.build_protocol(pc), world,
                                            cfg.task)
            _, summary = metrics.evaluate_episodes(trajs)
            out[name] = {'episodes': summary.episodes,
                         'survived': round(summary.rates['survival_rate'] * summary.episodes),
                         'success_rate': summary.rates['success_rate'],
                         'mean_distance': summary.mean['mean_distance'],
                         'ss_error': summary.mean['ss_error']}
    finally:
        world.close()
    return _evals(run_dir, out)


def _evals(run_dir, out):
    from uav_agent.curve import read_evals
    for key, online in (('', False), ('_online', True)):
        rows = read_evals(run_dir, online=online)
        if not rows:
            continue
        last = max(int(r['env_steps']) for r in rows)
        out['steps'] = out['steps'] or last
        half = [r for r in rows if int(r['env_steps']) >= last / 2]
        out[f'worst_check_last_half{key}'] = max(float(r['mean_distance']) for r in half)
        out[f'checks_last_half{key}'] = len(half)
    return out


def row(r):
    """Markdown row of one scored run."""
    c, k = r['corners'], r['continuous']
    worst = r.get('worst_check_last_half')
    worst = f"{worst:.3f} ({r['checks_last_half']})" if worst is not None else '-'
    online = r.get('worst_check_last_half_online')
    if online is not None:
        worst += f'; online actor {online:.3f}'
    return (f"| {r['run']} | {r['seed']} | {r['steps'] or '-'} | "
            f"{c['survived']}/{c['episodes']} | {c['mean_distance']:.3f} | "
            f"{c['ss_error']:.3f} | {worst} | {k['survived']}/{k['episodes']} | "
            f"{k['mean_distance']:.3f} | {k['ss_error']:.3f} |")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('runs', nargs='+')
    parser.add_argument('--json', default=None)
    parser.add_argument('--from-final', action='store_true',
                        help="take the last actor's scores from final_eval.json")
    parser.add_argument('--integral-gain', type=float, default=None,
                        help="set-point integrator gain [1/s] (default: the checkpoint's; "
                             '0 = the raw actor)')
    args = parser.parse_args()
    if args.from_final and args.integral_gain is not None:
        parser.error('--integral-gain flies the actors: not with --from-final (the final test '
                     'flew them with their own gain)')
    print('| run | seed | steps | corners survived | mean dist [m] | steady err [m] | '
          'worst check, last half [m] (checks) | continuous survived | mean dist [m] | '
          'steady err [m] |')
    print('|---|---|---|---|---|---|---|---|---|---|')
    scored = []
    for run in args.runs:
        r = score_run(run, from_final=args.from_final, integral_gain=args.integral_gain)
        scored.append(r)
        print(row(r), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(scored, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
