"""Markdown report of an evaluation: the metrics table, the thesis-style table, the figures.

Writes ``report.md``, ``metrics.json`` (summary + per-episode values) and ``episodes.csv`` in the
output folder, and the PNGs of :mod:`uav_agent.evaluation.plots`. No rclpy.
"""
import csv
import json
import math
from pathlib import Path

import numpy as np

from uav_agent.evaluation import plots
from uav_agent.evaluation.metrics import EPISODE_METRICS, RATE_METRICS


def _fmt(value, unit=''):
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return 'n/a'
    if unit == '1' and abs(value) < 1e4:
        return f'{value:.3f}'
    return f'{value:.3g}' if abs(value) < 1e-2 or abs(value) >= 1e4 else f'{value:.3f}'


def representative(per_episode):
    """Index of the episode whose mean distance is the median (the 'typical' flight)."""
    md = np.array([m['mean_distance'] for m in per_episode])
    return int(np.argsort(md)[len(md) // 2])


def make_figures(trajectories, per_episode, out_dir, prefix='eval_', scene=None, arena=None,
                 name=''):
    """All report figures in ``out_dir``; returns {figure key: path}."""
    out = Path(out_dir)
    rep = representative(per_episode)
    tr = trajectories[rep]
    what = f'{name} - {tr.scenario} - {tr.label}'.strip(' -')
    figs = {
        'returns': plots.plot_returns([m['episode_return'] for m in per_episode],
                                      out / f'{prefix}returns.png',
                                      title=f'{name} - return per evaluation episode'),
        'paths': plots.plot_paths(trajectories, out / f'{prefix}paths.png', scene=scene,
                                  arena=arena, highlight=rep,
                                  title=f'{what}: path (all episodes grey)'),
        'final_state': plots.plot_final_state(tr, out / f'{prefix}final_state.png',
                                              title=f'{what}: final state accuracy'),
        'angular_velocity': plots.plot_angular_velocity(tr, out / f'{prefix}angular_velocity.png',
                                                        title=f'{what}: angular velocity'),
        'distance': plots.plot_distance(trajectories, out / f'{prefix}distance.png',
                                        title=f'{name} - distance to target, all episodes'),
    }
    return figs, rep


def write_report(out_dir, summary, per_episode, trajectories, meta, figures=None,
                 representative_index=None, strata=None):
    """Write report.md, metrics.json and episodes.csv into ``out_dir``; returns report path.

    ``meta``: ordered dict of run facts (policy, scenario, airframe, protocol, command, ...).
    ``figures``: {key: png path} (linked relative to the report). ``strata``: a
    :func:`uav_agent.evaluation.strata.stratify` result (a section and a metrics.json key).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lines = [f'# Evaluation: {meta.get("policy", "?")} on {meta.get("scenario", "?")}', '']
    for key, value in meta.items():
        lines.append(f'- **{key}**: {value}')
    lines += ['', '## Rates', '', '| rate | value |', '|---|---|']
    for rate in RATE_METRICS:
        lines.append(f'| {rate} | {100 * summary.rates[rate]:.1f} % |')
    lines.append(f'| episodes | {summary.episodes} |')
    reasons = ', '.join(f'{k}: {v}' for k, v in sorted(summary.end_reasons.items()))
    lines += [f'| end reasons | {reasons} |', '']
    lines += ['## Thesis Tables 5.2 / 5.3 columns (mean over episodes)', '',
              '| Mean Reward | Sum Reward | Best Path [m] | Traveled Path [m] | % Efficiency | '
              'SPL |', '|---|---|---|---|---|---|',
              f'| {summary.mean["mean_reward"]:.3f} | {summary.mean["episode_return"]:.2f} | '
              f'{summary.mean["best_path"]:.2f} | {summary.mean["travelled_path"]:.2f} | '
              f'{100 * summary.mean["path_efficiency"]:.2f} % | {summary.mean["spl"]:.3f} |', '',
              'Best path = straight line from start to end point (the thesis\' definition, '
              'Table 5.2 note); SPL uses the start-target distance.', '']
    if strata is not None:
        from uav_agent.evaluation.strata import strata_markdown
        lines += strata_markdown(strata)
    lines += ['## All metrics', '', '| metric | unit | mean | std | min | max | meaning |',
              '|---|---|---|---|---|---|---|']
    for key, (desc, unit) in EPISODE_METRICS.items():
        lines.append(f'| {key} | {unit} | {_fmt(summary.mean[key], unit)} | '
                     f'{_fmt(summary.std[key], unit)} | {_fmt(summary.min[key], unit)} | '
                     f'{_fmt(summary.max[key], unit)} | {desc.replace("|", "&#124;")} |')
    if figures:
        lines += ['', '## Figures', '']
        if representative_index is not None:
            tr = trajectories[representative_index]
            lines += [f'Single-episode figures show {tr.label} (median mean distance).', '']
        for key, path in figures.items():
            rel = Path(path).name if Path(path).parent == out else str(path)
            lines += [f'![{key}]({rel})', '']
    worst = sorted(range(len(per_episode)), key=lambda i: -per_episode[i]['mean_distance'])[:5]
    lines += ['## Worst episodes (by mean distance)', '', '| episode | end | mean distance [m] | '
              'return | start [m] |', '|---|---|---|---|---|']
    for i in worst:
        tr = trajectories[i]
        lines.append(f'| {tr.label} | {tr.end_reason} | {per_episode[i]["mean_distance"]:.3f} | '
                     f'{per_episode[i]["episode_return"]:.1f} | '
                     f'{np.round(tr.position[0], 2).tolist()} |')
    report = out / 'report.md'
    report.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    data = {'meta': {k: str(v) for k, v in meta.items()}, 'summary': summary.as_dict(),
            'episodes': [dict(label=tr.label, end_reason=tr.end_reason, **m)
                         for tr, m in zip(trajectories, per_episode)]}
    if strata is not None:
        data['strata'] = strata
    (out / 'metrics.json').write_text(json.dumps(data, indent=1, allow_nan=True),
                                      encoding='utf-8')
    with open(out / 'episodes.csv', 'w', newline='', encoding='utf-8') as f:
        writer = csv.writer(f)
        writer.writerow(['label', 'end_reason', 'collision_with'] + list(EPISODE_METRICS))
        for tr, m in zip(trajectories, per_episode):
            writer.writerow([tr.label, tr.end_reason, tr.collision_with] +
                            [m[k] for k in EPISODE_METRICS])
    return str(report)
