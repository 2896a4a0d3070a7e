"""Learning-curve figures: one run (return vs steps and wall time), or several seeds side by side.

``python -m uav_agent.curve runs/<run> docs/figures/sc0_learning_curve.png`` reads the run's
``episodes.csv`` (and ``evals.csv`` when present) and writes a PNG: return vs steps and vs wall
time, and, with evaluations, their mean distance to target below (the target of 0.36 m
marked). With several run folders (``python -m uav_agent.curve RUN1 RUN2 RUN3 OUT.png``) it
draws one column per run (seed): return above, periodic checks below with the 0.40 m bound of
the last half of training. With ``--stages RUN_SC1 RUN_SC2 RUN_SC3 OUT.png`` (the runs of a
curriculum, ``make curriculum``) it draws the stages one after the other on one axis of
environment steps, each switch marked: return above, each stage's checks (success rate, SPL)
below (thesis Fig. 5.10 style). With ``--previous RUN ... OUT.png`` it draws each stage's
checks on the previous stage (``previous_checks.csv``, ``trainer.previous_check``) against the
fraction of the stage, with the no-collapse bound: 10 points below the value at the switch.
No rclpy.
"""
import argparse
import csv
from pathlib import Path

import numpy as np


def _read(path):
    with open(path, newline='') as f:
        return list(csv.DictReader(f))


def _save(fig, out_png, dpi):
    import matplotlib.pyplot as plt
    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=dpi)
    plt.close(fig)
    return str(out_png)


def read_evals(run_dir, online=False):
    """Return the rows of a run's ``evals.csv`` of one actor.

    The periodic checks of the deployed (averaged, when ``actor_ema`` is on) actor, or with
    ``online`` those of the online actor.
    """
    path = Path(run_dir) / 'evals.csv'
    if not path.is_file():
        return []
    return [r for r in _read(path) if r['starts'].endswith('-online') == online]


def plot_learning_curve(run_dir, out_png, title=None, window=20):
    """Write the two-panel PNG; returns the output path."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    run_dir = Path(run_dir)
    rows = _read(run_dir / 'episodes.csv')
    if not rows:
        raise ValueError(f'{run_dir / "episodes.csv"} has no episodes')
    steps = np.array([float(r['env_steps']) for r in rows]) / 1000.0
    wall = np.array([float(r['wall_s']) for r in rows]) / 60.0
    ret = np.array([float(r['return']) for r in rows])
    k = min(window, len(ret))
    smooth = np.convolve(ret, np.ones(k) / k, mode='valid')
    evals = read_evals(run_dir)
    which = evals[0].get('starts', 'corner') if evals else ''
    best_step = None
    if (run_dir / 'final_eval.json').is_file():
        import json
        sel = json.loads((run_dir / 'final_eval.json').read_text()).get('best', {})
        best_step = str(sel.get('selection', {}).get('env_steps'))
    scenario = _scenario(run_dir)
    stage_run = scenario != 'SC0' and evals and 'success_rate' in evals[0]
    rows_n = 2 if evals else 1
    fig, axes = plt.subplots(rows_n, 2, figsize=(11, 4 * rows_n), sharex='col', squeeze=False)
    panels = ((steps, 'environment steps [thousands]'), (wall, 'wall time [min]'))
    for col, (x, label) in enumerate(panels):
        ax = axes[0][col]
        ax.plot(x, ret, '.', ms=2, alpha=0.3, color='tab:blue', label='episode return')
        ax.plot(x[k - 1:], smooth, color='tab:blue', label=f'mean of {k} episodes')
        if evals:
            ex = np.array([float(e['env_steps']) / 1000.0 if col == 0 else
                           float(e['wall_s']) / 60.0 for e in evals])
            ax.plot(ex, [float(e['mean_return']) for e in evals], 'o-', color='tab:red',
                    label=f'deterministic eval ({which} starts)')
            dx = axes[1][col]
            best = [i for i, e in enumerate(evals) if e['env_steps'] == best_step]
            if stage_run:   # SC1-SC3: the protocol's success rate and SPL
                dx.plot(ex, [float(e['success_rate']) for e in evals], 'o-', color='tab:red',
                        label='eval: success rate')
                dx.plot(ex, [float(e['spl']) for e in evals], 's-', color='tab:purple',
                        label='eval: SPL')
                if best:
                    dx.plot(ex[best], [float(evals[i]['success_rate']) for i in best], '*',
                            ms=14, color='gold', mec='k', label='kept as actor_best.pt')
                dx.set_ylim(0.0, 1.05)
            else:
                dx.plot(ex, [float(e['mean_distance']) for e in evals], 'o-', color='tab:red',
                        label='eval: mean distance to target')
                dx.axhline(0.36, color='gray', lw=0.8, ls='--',
                           label='0.36 m (original policy)')
                if best:
                    dx.plot(ex[best], [float(evals[i]['mean_distance']) for i in best], '*',
                            ms=14, color='gold', mec='k', label='kept as actor_best.pt')
                dx.set_yscale('log')
            dx.set_xlabel(label)
            dx.grid(alpha=0.3, which='both')
        else:
            ax.set_xlabel(label)
        if scenario == 'SC0':
            ax.axhline(375.0, color='gray', lw=0.8, ls='--', label='maximum 375')
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel('episode return (training reward)')
    axes[0][0].legend(loc='lower right', fontsize=8)
    if evals:
        axes[1][0].set_ylabel('success rate, SPL' if stage_run else
                              'mean distance over the episode [m]')
        axes[1][0].legend(loc='lower right' if stage_run else 'upper right', fontsize=8)
    fig.suptitle(title or f'{scenario} learning curve: {run_dir.name}')
    return _save(fig, out_png, dpi=110)


def _scenario(run_dir):
    """Scenario of a run (its config.json), SC0 when unknown."""
    import json
    try:
        return json.loads((Path(run_dir) / 'config.json').read_text()).get('scenario', 'SC0')
    except (OSError, ValueError):
        return 'SC0'


def plot_seeds(run_dirs, out_png, title=None, window=20):
    """One column per run: smoothed return vs steps, periodic-check distance vs steps."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, len(run_dirs), figsize=(4.2 * len(run_dirs), 7), sharey='row',
                             squeeze=False)
    for col, run_dir in enumerate(map(Path, run_dirs)):
        rows = _read(run_dir / 'episodes.csv')
        if not rows:
            raise ValueError(f'{run_dir / "episodes.csv"} has no episodes')
        steps = np.array([float(r['env_steps']) for r in rows]) / 1000.0
        ret = np.array([float(r['return']) for r in rows])
        k = min(window, len(ret))
        ax = axes[0][col]
        ax.plot(steps, ret, '.', ms=1.5, alpha=0.25, color='tab:blue')
        ax.plot(steps[k - 1:], np.convolve(ret, np.ones(k) / k, mode='valid'),
                color='tab:blue', label=f'episode return, mean of {k}')
        ax.axhline(375.0, color='gray', lw=0.8, ls='--')
        ax.set_title(run_dir.name, fontsize=9)
        ax.grid(alpha=0.3)
        dx = axes[1][col]
        evals = read_evals(run_dir)
        if evals:
            ex = np.array([float(e['env_steps']) for e in evals]) / 1000.0
            dx.plot(ex, [float(e['mean_distance']) for e in evals], 'o-', ms=3,
                    color='tab:red', label=f'check: mean distance ({evals[0]["starts"]})')
            dx.axvspan(ex.max() / 2, ex.max(), color='tab:green', alpha=0.08,
                       label='last half')
        dx.axhline(0.40, color='tab:green', lw=0.8, ls='--', label='0.40 m')
        dx.set_yscale('log')
        dx.set_xlabel('environment steps [thousands]')
        dx.grid(alpha=0.3, which='both')
    axes[0][0].set_ylabel('episode return (eq. 4.3)')
    axes[0][0].legend(loc='lower right', fontsize=8)
    axes[1][0].set_ylabel('mean distance over the episode [m]')
    axes[1][0].legend(loc='upper right', fontsize=8)
    fig.suptitle(title or 'SC0 learning curves, one per seed')
    return _save(fig, out_png, dpi=100)


def _stage_steps(run_dir, rows):
    """Environment steps a run trained (its final test's count, else its last episode's)."""
    import json
    try:
        return float(json.loads((Path(run_dir) / 'final_eval.json').read_text())['last']
                     ['env_steps'])
    except (OSError, ValueError, KeyError):
        return float(rows[-1]['env_steps']) if rows else 0.0


def plot_stages(run_dirs, out_png, title=None, window=20):
    """Draw the stages of a curriculum end to end: return and checks vs cumulative steps."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, (ax, dx) = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    offset = 0.0
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    for i, run_dir in enumerate(map(Path, run_dirs)):
        rows = _read(run_dir / 'episodes.csv')
        scenario = _scenario(run_dir)
        c = colors[i % len(colors)]
        steps = offset + np.array([float(r['env_steps']) for r in rows]) / 1000.0
        if rows:    # a stage shorter than an episode has none
            ret = np.array([float(r['return']) for r in rows])
            k = min(window, len(ret))
            ax.plot(steps, ret, '.', ms=1.5, alpha=0.25, color=c)
            ax.plot(steps[k - 1:], np.convolve(ret, np.ones(k) / k, mode='valid'), color=c,
                    label=f'{scenario} ({run_dir.name}): episode return, mean of {k}')
        evals = read_evals(run_dir)
        if evals:
            ex = offset + np.array([float(e['env_steps']) for e in evals]) / 1000.0
            dx.plot(ex, [float(e['success_rate']) for e in evals], 'o-', ms=3, color=c,
                    label=f'{scenario} check: success rate')
            dx.plot(ex, [float(e['spl']) for e in evals], 's--', ms=3, color=c, alpha=0.6,
                    label=f'{scenario} check: SPL')
        for a in (ax, dx):
            a.axvline(offset, color='k', lw=0.8, ls=':')
        ax.annotate(f'switch to {scenario}', (offset, 1.0), xycoords=('data', 'axes fraction'),
                    xytext=(3, -12), textcoords='offset points', fontsize=8)
        offset += _stage_steps(run_dir, rows) / 1000.0
    ax.set_ylabel('episode return (training reward)')
    ax.legend(loc='lower right', fontsize=7)
    ax.grid(alpha=0.3)
    dx.set_ylim(0.0, 1.05)
    dx.set_ylabel('periodic check (24 seeded draws)')
    dx.set_xlabel('environment steps since the start of the curriculum [thousands]')
    dx.legend(loc='lower right', fontsize=7)
    dx.grid(alpha=0.3)
    fig.suptitle(title or 'curriculum: ' + ' -> '.join(_scenario(r) for r in run_dirs))
    return _save(fig, out_png, dpi=100)


NO_COLLAPSE_POINTS = 10.0
"""How far (percentage points) the previous stage's success may fall below its value at the
switch through the first 25 % of a stage (the curriculum's no-collapse criterion)."""


def previous_checks(run_dir):
    """Return (fraction of the stage (n,), success [%] (n,), previous scenario) or None."""
    import json
    path = Path(run_dir) / 'previous_checks.csv'
    if not path.is_file():
        return None
    rows = _read(path)
    if not rows:
        return None
    total = json.loads((Path(run_dir) / 'config.json').read_text())['trainer']['total_steps']
    frac = np.array([float(r['env_steps']) for r in rows]) / max(1.0, float(total))
    return frac, 100.0 * np.array([float(r['success_rate']) for r in rows]), rows[0]['scenario']


def plot_previous(run_dirs, out_png, title=None):
    """Draw each stage's checks on the previous stage, with the no-collapse bound."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 4.5))
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    drawn = 0
    for i, run_dir in enumerate(map(Path, run_dirs)):
        got = previous_checks(run_dir)
        if got is None:
            continue
        frac, success, prev = got
        c = colors[i % len(colors)]
        ax.plot(100 * frac, success, 'o-', color=c,
                label=f'{_scenario(run_dir)} ({run_dir.name}) on the {prev} check')
        ax.axhline(success[0] - NO_COLLAPSE_POINTS, color=c, ls='--', lw=0.8)
        drawn += 1
    if not drawn:
        raise ValueError(f'no previous_checks.csv in {", ".join(map(str, run_dirs))} '
                         '(train with trainer.previous_check > 0 and init_from)')
    ax.axvline(25, color='k', ls=':', lw=0.8)
    ax.set_xlabel('fraction of the stage [% of its step budget]')
    ax.set_ylabel('success on the previous stage\'s check [%]')
    ax.set_ylim(0, 105)
    ax.grid(alpha=0.3)
    ax.legend(loc='lower left', fontsize=7)
    fig.suptitle(title or f'no collapse: previous stage kept (dashed: switch value - '
                 f'{NO_COLLAPSE_POINTS:g} points)', fontsize=10)
    return _save(fig, out_png, dpi=100)


def main(argv=None):
    """CLI: ``python -m uav_agent.curve [--stages|--previous] RUN_DIR [RUN_DIR ...] OUT_PNG``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('paths', nargs='+', help='run folder(s), then the output PNG')
    parser.add_argument('--title', default=None)
    parser.add_argument('--stages', action='store_true',
                        help='the runs are the stages of a curriculum, in order')
    parser.add_argument('--previous', action='store_true',
                        help="each run's checks on the previous stage (previous_checks.csv)")
    args = parser.parse_args(argv)
    if len(args.paths) < 2:
        parser.error('give at least one run folder and the output PNG')
    *runs, out = args.paths
    if args.previous:
        try:
            plot_previous(runs, out, args.title)
        except ValueError as exc:
            parser.error(str(exc))
    elif args.stages:
        plot_stages(runs, out, args.title)
    elif len(runs) == 1:
        plot_learning_curve(runs[0], out, args.title)
    else:
        plot_seeds(runs, out, args.title)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
