"""Initial-state samplers (thesis 4.6.6; the reference code's "Discretized Uniform"). Pure numpy.

- ``discretized_uniform``: each of x, y, z, roll, pitch, yaw drawn independently and uniformly
  from ``linspace(low, high, n)`` of the scene's start grid (SC0: x, y in {-1.5, ..., 1.5},
  z in {1.2, ..., 2.2}, angles in linspace(-0.785, 0.785, 11)).
- ``uniform``: continuous uniform over the same bounds.
- ``fixed``: the scene's ``fixed_start``.
Velocities start at zero in every sampler (as in [75]).
"""
import numpy as np

SAMPLERS = ('discretized_uniform', 'uniform', 'fixed')


def sample_pose(scene, sampler, rng):
    """Draw (position (3,) [m, world], rpy (3,) [rad]) from ``scene.start_grid``.

    ``rng`` is a ``np.random.Generator``; draw order x, y, z, roll, pitch, yaw.
    """
    gx, gy, gz, ga = scene.start_grid
    if sampler == 'discretized_uniform':
        vals = [rng.choice(g.values()) for g in (gx, gy, gz, ga, ga, ga)]
    elif sampler == 'uniform':
        vals = [rng.uniform(g.low, g.high) for g in (gx, gy, gz, ga, ga, ga)]
    elif sampler == 'fixed':
        pos, rpy = scene.fixed_start
        return np.array(pos, dtype=np.float64), np.array(rpy, dtype=np.float64)
    else:
        raise ValueError(f'unknown sampler {sampler!r}; expected one of {SAMPLERS}')
    vals = np.array(vals, dtype=np.float64)
    return vals[:3].copy(), vals[3:].copy()


def sample_target(scene, base_tops, sampler, rng):
    """Target [m, world] (3,): the scene's fixed target, or above a base drawn from ``rng``.

    ``base_tops`` maps a base name to its (x, y, top z). With the ``fixed`` sampler the first
    listed base is used (no draw).
    """
    if scene.target_position is not None:
        return np.array(scene.target_position, dtype=np.float64)
    if sampler == 'fixed':
        name = scene.target_bases[0]
    else:
        name = scene.target_bases[int(rng.integers(len(scene.target_bases)))]
    x, y, top = base_tops[name]
    return np.array([x, y, top + scene.target_height], dtype=np.float64)
