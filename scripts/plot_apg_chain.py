#!/usr/bin/env python3
"""Plot the checks of a chain of ``scripts/train_apg.py`` runs on one iteration axis.

Each run started from the previous one's best actor (``--policy RUN/actor.pt``); its
``curve.csv`` (iteration, successes, spl) is drawn after the previous run's selected
iteration (``summary.json``'s ``best_iteration``), so the axis counts the iterations that led
to each check, and a vertical line marks each run's start. With ``--alternatives`` the runs
are not a chain but alternatives from one start (e.g. the same recipe with other ``--seed``
values): each is drawn from iteration 0 in its own colour, its success % only, its best
marked.

Usage: ``python scripts/plot_apg_chain.py runs/apg/A runs/apg/B ... --out chain.png``.
"""
import argparse
import csv
import json
import sys
from pathlib import Path


def read_run(path):
    """(rows of curve.csv as dicts of numbers, val draws, best iteration) of one run."""
    path = Path(path)
    try:
        with open(path / 'curve.csv', newline='') as f:
            rows = [{'iteration': int(r['iteration']), 'successes': int(r['successes']),
                     'spl': float(r['spl'])} for r in csv.DictReader(f)]
        summary = json.loads((path / 'summary.json').read_text())
        val, best = int(summary['val']), int(summary['best_iteration'])
    except (OSError, KeyError, TypeError, ValueError) as exc:
        raise SystemExit(f'{path}: not a finished train_apg.py run ({type(exc).__name__}: '
                         f'{exc})') from None
    if not rows:
        raise SystemExit(f'{path}: curve.csv holds no check')
    return rows, val, best


def chain(runs):
    """[(run, [(cumulative iteration, success %, SPL x 100)])] for runs in order."""
    out, offset = [], 0
    for run in runs:
        rows, val, best = read_run(run)
        out.append((run, [(offset + r['iteration'], 100.0 * r['successes'] / val,
                           100.0 * r['spl']) for r in rows]))
        offset += best
    return out


def alternatives(runs):
    """[(run, [(iteration, success %)], best iteration)] for runs from one start."""
    out = []
    for run in runs:
        rows, val, best = read_run(run)
        out.append((run, [(r['iteration'], 100.0 * r['successes'] / val) for r in rows], best))
    return out


def _plot_chain(ax, runs):
    for i, (run, points) in enumerate(chain(runs)):
        its, succ, spl = zip(*points)
        ax.axvline(its[0], color='0.8', lw=0.8)
        ax.plot(its, succ, 'o-', color='C0', label='success %' if i == 0 else None)
        ax.plot(its, spl, 's--', color='C1', label='SPL x 100' if i == 0 else None)
        ax.annotate(Path(run).name, (its[0], max(succ) + 0.5), fontsize=7, color='0.4')
    ax.set_xlabel('APG iterations along the chain (each run from the previous best)')
    ax.legend(loc='lower right')


def _plot_alternatives(ax, runs):
    for i, (run, points, best) in enumerate(alternatives(runs)):
        its, succ = zip(*points)
        ax.plot(its, succ, 'o-', color=f'C{i % 10}', label=Path(run).name)
        ax.plot([best], [dict(points)[best]], '*', color=f'C{i % 10}', ms=12)
    ax.set_xlabel("APG iterations from the common start (star: each run's selected check)")
    ax.set_ylabel('check success %')
    ax.legend(loc='upper left', fontsize=8)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('runs', nargs='+', help='train_apg.py output directories, in order')
    parser.add_argument('--out', required=True, help='PNG to write')
    parser.add_argument('--title', default='')
    parser.add_argument('--alternatives', action='store_true',
                        help='the runs start from one actor (e.g. other seeds), not a chain')
    args = parser.parse_args(argv)
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 3.8))
    (_plot_alternatives if args.alternatives else _plot_chain)(ax, args.runs)
    ax.set_title(args.title or f'{len(args.runs)} train_apg.py runs', fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f'wrote {args.out}: {len(args.runs)} runs')
    return 0


if __name__ == '__main__':
    sys.exit(main())
