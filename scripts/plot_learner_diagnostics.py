#!/usr/bin/env python3
"""Learner diagnostics of training runs from their TensorBoard logs: one PNG, one line per run.

    python scripts/plot_learner_diagnostics.py OUT.png runs/exp/base-s1 runs/exp/ln-s1 ...

Panels (against environment steps): the critics' mean Q of the policy's actions (``q/mean``),
the critic loss (``loss/q``), the periodic check's mean distance (``evals.csv``) and the
temperature (``train/alpha``). Prints, per run, the largest Q and the largest critic loss of the
second half of training: the numbers behind the diagnosis of the swings (docs/learner_sweep.md).
"""
import argparse
from pathlib import Path

import numpy as np


def scalars(run_dir, tag):
    """(steps, values) of one TensorBoard scalar of a run (empty arrays when absent)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    acc = EventAccumulator(str(Path(run_dir) / 'tb'), size_guidance={'scalars': 0})
    acc.Reload()
    if tag not in acc.Tags().get('scalars', []):
        return np.array([]), np.array([])
    events = acc.Scalars(tag)
    return np.array([e.step for e in events]), np.array([e.value for e in events])


def main():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from uav_agent.curve import read_evals
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('out_png')
    parser.add_argument('runs', nargs='+')
    args = parser.parse_args()
    fig, axes = plt.subplots(2, 2, figsize=(12, 7.5), sharex=True)
    panels = (('q/mean', 'mean Q of the policy actions', axes[0][0]),
              ('loss/q', 'critic loss (twin sum)', axes[0][1]),
              ('train/alpha', 'temperature alpha', axes[1][1]))
    for run in args.runs:
        name = Path(run).name
        for tag, _, ax in panels:
            x, y = scalars(run, tag)
            if x.size:
                ax.plot(x / 1000, y, lw=1, label=name)
        evals = read_evals(run)
        axes[1][0].plot([int(e['env_steps']) / 1000 for e in evals],
                        [float(e['mean_distance']) for e in evals], 'o-', ms=2.5, lw=1,
                        label=name)
        xq, q = scalars(run, 'q/mean')
        xl, loss = scalars(run, 'loss/q')
        if xq.size:
            half = xq >= xq.max() / 2
            last = int(evals[-1]['env_steps'])
            worst = max(float(e['mean_distance']) for e in evals
                        if int(e['env_steps']) >= last / 2)
            print(f'{name}: Q last half max {q[half].max():.1f} (mean {q[half].mean():.1f}), '
                  f'critic loss last half max {loss[xl >= xl.max() / 2].max():.2f}, '
                  f'worst check last half {worst:.3f} m')
    for tag, title, ax in panels:
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0][1].set_yscale('log')
    axes[1][1].set_yscale('log')
    axes[1][0].set_yscale('log')
    axes[1][0].set_title('periodic check: mean distance [m] (24 tilted starts)', fontsize=10)
    axes[1][0].axhline(0.40, color='gray', ls='--', lw=0.8)
    axes[1][0].grid(alpha=0.3, which='both')
    for ax in axes[1]:
        ax.set_xlabel('environment steps [thousands]')
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out_png, dpi=100)
    print(f'wrote {args.out_png}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
