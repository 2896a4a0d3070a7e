"""Outcomes split by start distance, by a blocked or clear straight line, and collisions by kind.

Also the terminal ends (collision, too far, outside the flight limit) within the first
:data:`EARLY_S` of an episode, by reason: what the start's recovery loses (a tilted start near
the limit or beside a body), apart from what the flight to the target loses.

Pure Python (numpy + uav_sim.scene geometry, no rclpy, no PyBullet). A start is *blocked* when
the straight line from the start to the target passes within :data:`CLEARANCE_M` of a static
body (the scene's obstacles and the arena's rods and bases; not the floor, not the walking
people, which move): the line an obstacle-blind controller flies.
"""
import math

import numpy as np

from uav_agent.evaluation.metrics import TERMINAL_REASONS
from uav_sim.scene import BODY_KINDS, body_kind, segment_clearance

CLEARANCE_M = 0.35
"""Distance [m] below which a straight line counts as blocked: the half-diagonal of the
airframes' 0.452 x 0.452 m hull (0.32 m), rounded up."""
DISTANCE_BINS_M = (0.0, 3.0, 6.0, 9.0, math.inf)
"""Edges of the start-distance strata [m]."""
EARLY_S = 1.0
"""Terminal ends up to this sim time after the episode's start [s] count as the start's (the
recovery from SC1-SC3's tilted starts takes 0.35-0.75 s where it fails)."""


def _bin_label(low, high):
    return f'{low:g}-{high:g} m' if math.isfinite(high) else f'>= {low:g} m'


def episode_strata(trajectory, scene):
    """(start distance [m], blocked (bool), collision kind ('' none)) of one episode."""
    start, target = trajectory.position[0], trajectory.target[0]
    blocked = segment_clearance(scene, start, target) < CLEARANCE_M
    kind = body_kind(scene, trajectory.collision_with)
    if not kind and trajectory.end_reason == 'collision':
        kind = 'obstacle'      # a collision whose body was not reported (e.g. an old bag)
    return float(np.linalg.norm(target - start)), bool(blocked), kind


def is_early(trajectory, window_s=EARLY_S):
    """Return True when the episode ended terminally within ``window_s`` of its start."""
    return trajectory.end_reason in TERMINAL_REASONS and \
        trajectory.t[-1] - trajectory.t[0] <= window_s


def early_ends(trajectories, window_s=EARLY_S):
    """Return {terminal end reason: n} of :func:`is_early` episodes (0 where none)."""
    out = {reason: 0 for reason in TERMINAL_REASONS}
    for t in trajectories:
        if is_early(t, window_s):
            out[t.end_reason] += 1
    return out


def stratify(trajectories, per_episode, scene):
    """Return ``{'rows': [...], 'collisions': {kind: n}, 'early': {...}}``.

    Each row: ``stratum``, ``episodes``, ``success``, ``collision`` (counts) and ``spl``
    (mean); strata: all, each start-distance bin, blocked, clear. ``per_episode``: the
    metrics rows of :func:`uav_agent.evaluation.metrics.evaluate_episodes`. ``early``:
    ``window_s`` (:data:`EARLY_S`), ``ends`` ({terminal reason: n} within it,
    :func:`early_ends`) and ``collisions`` ({body kind: n} of those collisions).
    """
    info = [episode_strata(t, scene) for t in trajectories]
    groups = [('all', [True] * len(info))]
    for low, high in zip(DISTANCE_BINS_M[:-1], DISTANCE_BINS_M[1:]):
        groups.append((f'start {_bin_label(low, high)}', [low <= d < high for d, _, _ in info]))
    groups.append(('straight line blocked', [b for _, b, _ in info]))
    groups.append(('straight line clear', [not b for _, b, _ in info]))
    rows = []
    for name, member in groups:
        idx = [i for i, m in enumerate(member) if m]
        rows.append({'stratum': name, 'episodes': len(idx),
                     'success': int(sum(per_episode[i]['success'] for i in idx)),
                     'collision': int(sum(per_episode[i]['collision'] for i in idx)),
                     'spl': float(np.mean([per_episode[i]['spl'] for i in idx])) if idx
                     else float('nan')})
    kinds = {k: sum(1 for _, _, kind in info if kind == k) for k in BODY_KINDS}
    early = [is_early(t) for t in trajectories]
    early_kinds = {k: sum(1 for (_, _, kind), e in zip(info, early) if e and kind == k)
                   for k in BODY_KINDS}
    return {'rows': rows, 'collisions': kinds, 'clearance_m': CLEARANCE_M,
            'early': {'window_s': EARLY_S, 'ends': early_ends(trajectories),
                      'collisions': early_kinds}}


def strata_markdown(strata):
    """Markdown lines of a :func:`stratify` result (a report section)."""
    lines = ['## Strata: start distance, straight line, collision kind', '',
             '| stratum | episodes | success | collisions | SPL |', '|---|---|---|---|---|']
    for r in strata['rows']:
        n = r['episodes']
        if n == 0:
            lines.append(f'| {r["stratum"]} | 0 | | | |')
            continue
        lines.append(f'| {r["stratum"]} | {n} | {r["success"]} ({100 * r["success"] / n:.0f} %)'
                     f' | {r["collision"]} ({100 * r["collision"] / n:.0f} %) | '
                     f'{r["spl"]:.3f} |')
    kinds = ', '.join(f'{k}: {v}' for k, v in strata['collisions'].items())
    lines += ['', f'Collisions by the body first hit: {kinds}. A straight line is blocked when '
              f'it passes within {strata["clearance_m"]:g} m of a static body (obstacles, '
              'the arena\'s rods and bases; not the floor or the people).', '']
    early = strata.get('early')
    if early is not None:
        ends = ', '.join(f'{k}: {v}' for k, v in early['ends'].items())
        hit = ', '.join(f'{k}: {v}' for k, v in early['collisions'].items() if v)
        lines += [f'Terminal ends within {early["window_s"]:g} s of the start (the start\'s '
                  f'recovery): {ends}' + (f' (collisions with {hit})' if hit else '') + '.',
                  '']
    return lines
