"""Synthetic camera-like image pairs (no simulator): for tests and benchmarks. Pure numpy/cv2.

A front image is a wall/floor split at a random horizon with a few filled rectangles and
ellipses ("obstacles", "people"); a floor image is a textured ground with a few blobs. Not a
substitute for the simulator's images when training the shipped checkpoint.
"""
import cv2
import numpy as np

from uav_encoder.dataset import ImageSet


def _colour(rng):
    return tuple(int(c) for c in rng.integers(0, 256, 3))


def synthetic_pair(rng: np.random.Generator, size: int = 64) -> tuple:
    """One (front, floor) pair of rgb8 (size, size, 3) uint8 images drawn from ``rng``."""
    front = np.empty((size, size, 3), dtype=np.uint8)
    horizon = int(rng.integers(size // 4, 3 * size // 4))
    front[:horizon] = _colour(rng)
    front[horizon:] = _colour(rng)
    for _ in range(int(rng.integers(1, 4))):
        x0, x1 = np.sort(rng.integers(0, size, 2))
        y0 = int(rng.integers(0, horizon))
        cv2.rectangle(front, (int(x0), y0), (int(x1) + 2, size - 1), _colour(rng), -1)
    floor = np.empty((size, size, 3), dtype=np.uint8)
    floor[:] = _colour(rng)
    step = int(rng.integers(8, 33))
    floor[::step] //= 2
    floor[:, ::step] //= 2
    for _ in range(int(rng.integers(0, 3))):
        centre = tuple(int(v) for v in rng.integers(0, size, 2))
        axes = tuple(int(v) for v in rng.integers(3, size // 4, 2))
        cv2.ellipse(front, centre, axes, 0, 0, 360, _colour(rng), -1)
        cv2.ellipse(floor, centre, axes, 0, 0, 360, _colour(rng), -1)
    return front, floor


def synthetic_set(n: int, seed: int, size: int = 64) -> ImageSet:
    """Make an :class:`ImageSet` of ``n`` synthetic pairs (scenario 'synthetic', unknown poses)."""
    rng = np.random.default_rng(seed)
    pairs = [synthetic_pair(rng, size) for _ in range(n)]
    return ImageSet(front=np.stack([p[0] for p in pairs]), floor=np.stack([p[1] for p in pairs]),
                    scenario=np.array(['synthetic'] * n), position=np.full((n, 3), np.nan),
                    orientation=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
                    stamp_ns=np.arange(n, dtype=np.int64) * 50_000_000,
                    episode=np.zeros(n, dtype=np.int64),
                    metadata={'source': 'synthetic', 'seed': seed, 'n': n})
