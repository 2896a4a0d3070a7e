"""Thesis-style figures (PNG, matplotlib Agg): return per episode, paths, per-axis accuracy, rates.

Figure types follow thesis chapter 5: average reward per episode with the stage breakpoints
(Fig. 5.1, 5.10), the path in 3D and on the Cartesian XY plane with start, target and obstacles
(Fig. 5.2, 5.6, 5.11), final-state accuracy x, y, z vs time (Fig. 5.3, 5.7) and the angular
velocities roll, pitch, yaw vs time (Fig. 5.4, 5.8). Every function writes one PNG and returns
its path. No rclpy.
"""
import math
from pathlib import Path
from typing import Optional, Sequence, Tuple

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

DPI = 110
AXES = ('x', 'y', 'z')


def _save(fig, path):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches='tight')
    plt.close(fig)
    return str(path)


def plot_returns(returns: Sequence[float], path, breakpoints: Sequence[Tuple[int, str]] = (),
                 title='Return per episode', window: int = 20,
                 max_return: Optional[float] = 375.0):
    """Return per episode (dots), moving average, stage breakpoints as vertical lines.

    ``breakpoints``: (episode index, label) where a new stage starts (Table 5.1 switches);
    ``max_return``: the horizon's best return (1.5 x 250 = 375), drawn dashed.
    """
    r = np.asarray(returns, dtype=np.float64)
    if r.size == 0:
        raise ValueError('plot_returns needs at least one return')
    fig, ax = plt.subplots(figsize=(8, 4))
    ep = np.arange(r.size)
    ax.plot(ep, r, '.', ms=3, alpha=0.5, color='tab:blue', label='episode return')
    w = max(1, min(window, r.size))
    if w > 1:
        avg = np.convolve(r, np.ones(w) / w, mode='valid')
        ax.plot(ep[w - 1:], avg, color='tab:red', lw=1.6, label=f'mean of {w}')
    for index, label in breakpoints:
        ax.axvline(index, color='k', ls='--', lw=1)
        ax.annotate(label, (index, 1.0), xycoords=('data', 'axes fraction'), rotation=90,
                    va='top', ha='right', fontsize=8)
    if max_return is not None:
        ax.axhline(max_return, color='tab:green', ls=':', lw=1, label=f'max {max_return:g}')
    ax.set_xlabel('episode')
    ax.set_ylabel('return (eq. 4.3)')
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc='lower right', fontsize=8)
    return _save(fig, path)


def _footprints(scene):
    """(kind, params) of obstacle footprints on the XY plane (planes/floor skipped)."""
    out = []
    for body in scene.bodies:
        if body.shape == 'plane':
            continue
        x, y, z = body.position
        if body.shape == 'box':
            hx, hy, hz = body.size
            yaw = body.rpy[2]
            c, s = math.cos(yaw), math.sin(yaw)
            corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]])
            pts = corners @ np.array([[c, s], [-s, c]]) + [x, y]
            out.append(('poly', body.name, pts, (z - hz, z + hz)))
        elif body.shape == 'cylinder':
            radius, length = body.size
            out.append(('circle', body.name, (x, y, radius), (z - length / 2, z + length / 2)))
        else:
            radius = body.size[0]
            out.append(('circle', body.name, (x, y, radius), (z - radius, z + radius)))
    return out


def plot_paths(trajectories, path, scene=None, arena=None, title='Path chosen by the UAV',
               highlight: int = 0):
    """3D path and XY plane (two panels) of one or more episodes, start, target, obstacles.

    ``scene``: a uav_sim Scene (obstacles, people paths) or None; ``arena``: ArenaBounds or
    None (drawn as the flight-limit rectangle); ``highlight``: index of the episode drawn bold.
    """
    trajs = list(trajectories)
    if not trajs:
        raise ValueError('plot_paths needs at least one trajectory')
    fig = plt.figure(figsize=(12, 5.5))
    ax3 = fig.add_subplot(1, 2, 1, projection='3d')
    ax2 = fig.add_subplot(1, 2, 2)
    many = len(trajs) > 1
    for i, tr in enumerate(trajs):
        bold = i == highlight
        kw = dict(lw=1.8 if bold else 0.6, alpha=1.0 if bold else 0.35,
                  color='tab:blue' if bold else 'tab:gray', zorder=3 if bold else 2)
        p = tr.position
        ax3.plot(p[:, 0], p[:, 1], p[:, 2], **kw)
        ax2.plot(p[:, 0], p[:, 1], **kw)
        ms = 6 if bold or not many else 3
        ax3.scatter(*p[0], color='tab:green', s=ms * 4, marker='o')
        ax2.plot(p[0, 0], p[0, 1], 'o', color='tab:green', ms=ms)
        ax2.plot(p[-1, 0], p[-1, 1], 'x', color='tab:orange', ms=ms)
    targets = np.unique(np.round([tr.target[0] for tr in trajs], 6), axis=0)
    for t in targets:
        ax3.scatter(*t, color='tab:red', s=80, marker='*')
        ax2.plot(t[0], t[1], '*', color='tab:red', ms=14)
    ax2.plot([], [], 'o', color='tab:green', label='start')
    ax2.plot([], [], 'x', color='tab:orange', label='end')
    ax2.plot([], [], '*', color='tab:red', label='target')
    if scene is not None:
        for kind, name, geo, (z0, z1) in _footprints(scene):
            if kind == 'poly':
                ax2.fill(geo[:, 0], geo[:, 1], color='tab:brown', alpha=0.35)
                for z in (z0, z1):
                    ax3.plot(geo[:, 0], geo[:, 1], z, color='tab:brown', lw=0.7)
            else:
                x, y, r = geo
                ax2.add_patch(plt.Circle((x, y), r, color='tab:brown', alpha=0.35))
                ang = np.linspace(0, 2 * math.pi, 24)
                for z in (z0, z1):
                    ax3.plot(x + r * np.cos(ang), y + r * np.sin(ang), z, color='tab:brown',
                             lw=0.7)
        for person in scene.people:
            pts = np.asarray(person.path + (person.path[0],), dtype=float)
            ax2.plot(pts[:, 0], pts[:, 1], ':', color='tab:purple', lw=1)
        if scene.people:
            ax2.plot([], [], ':', color='tab:purple', label='people paths')
    if arena is not None:
        ax2.plot([arena.xmin, arena.xmax, arena.xmax, arena.xmin, arena.xmin],
                 [arena.ymin, arena.ymin, arena.ymax, arena.ymax, arena.ymin], 'k--', lw=0.8,
                 label='flight limit')
    ax3.set_xlabel('x [m]')
    ax3.set_ylabel('y [m]')
    ax3.set_zlabel('z [m]')
    ax2.set_xlabel('x [m]')
    ax2.set_ylabel('y [m]')
    ax2.set_aspect('equal', adjustable='datalim')
    ax2.grid(alpha=0.3)
    ax2.legend(loc='best', fontsize=8)
    ax2.set_title('Cartesian plane (XY)')
    ax3.set_title('3D')
    fig.suptitle(title)
    return _save(fig, path)


def plot_final_state(trajectory, path, title='Final state accuracy'):
    """x, y, z [m] vs time [s] with the target value (thesis Fig. 5.3), one panel per axis."""
    tr = trajectory
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(tr.t, tr.position[:, i], color='tab:blue', label=f'{AXES[i]} UAV')
        ax.plot(tr.t, tr.target[:, i], '--', color='tab:red', label=f'{AXES[i]} target')
        ax.set_ylabel(f'{AXES[i]} [m]')
        ax.grid(alpha=0.3)
        ax.legend(loc='best', fontsize=8)
    axes[-1].set_xlabel('time [s]')
    fig.suptitle(title)
    return _save(fig, path)


def plot_angular_velocity(trajectory, path, title='Angular velocity'):
    """Roll, pitch, yaw rates [rad/s, body] vs time [s] (thesis Fig. 5.4), one panel each."""
    tr = trajectory
    names = ('roll rate p', 'pitch rate q', 'yaw rate r')
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, ax in enumerate(axes):
        color = ('tab:blue', 'tab:orange', 'tab:green')[i]
        ax.plot(tr.t, tr.angular_velocity[:, i], color=color)
        ax.axhline(0.0, color='k', lw=0.6)
        ax.set_ylabel(f'{names[i]} [rad/s]')
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel('time [s]')
    fig.suptitle(title)
    return _save(fig, path)


def plot_distance(trajectories, path, radius=0.1, title='Distance to target'):
    """Distance to target [m] vs time [s] of every episode, median and settling radius."""
    trajs = list(trajectories)
    fig, ax = plt.subplots(figsize=(8, 4))
    for tr in trajs:
        ax.plot(tr.t, np.linalg.norm(tr.error, axis=1), color='tab:gray', lw=0.5, alpha=0.4)
    n = min(tr.t.size for tr in trajs)
    med = np.median([np.linalg.norm(tr.error[:n], axis=1) for tr in trajs], axis=0)
    ax.plot(trajs[0].t[:n], med, color='tab:blue', lw=1.8, label='median')
    ax.axhline(radius, color='tab:red', ls='--', lw=1, label=f'{radius:g} m')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('distance [m]')
    ax.set_yscale('log')
    ax.grid(alpha=0.3, which='both')
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _save(fig, path)
