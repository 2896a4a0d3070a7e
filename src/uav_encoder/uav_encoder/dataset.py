"""Labelled camera image sets on disk (one ``.npz``) and their train/validation split.

An image set holds N samples; sample i is the front and floor image of one vehicle pose::

    front        (N, S, S, 3) uint8   rgb8 front camera image
    floor        (N, S, S, 3) uint8   rgb8 floor camera image
    scenario     (N,) str             'SC0'..'SC3' ('' if unknown, e.g. from a bag)
    position     (N, 3) float64       vehicle position [m, world ENU] (NaN if unknown)
    orientation  (N, 4) float64       attitude quaternion (x, y, z, w), base_link -> world
    stamp_ns     (N,) int64           sim time of the images [ns]
    episode      (N,) int64           episode id of the sim (0 if unknown)
    metadata     JSON text            format, version, how the set was made (seed, config)

Training treats the 2N images (front and floor) as one pool for one shared autoencoder; the split
is by sample so that both images of one pose land on the same side. Pure numpy, no rclpy.
"""
from dataclasses import dataclass, field
import json
from pathlib import Path

import numpy as np

from uav_encoder.model import to_gray8

FORMAT = 'uav_encoder/image_set'
FORMAT_VERSION = 1
_ARRAYS = ('front', 'floor', 'scenario', 'position', 'orientation', 'stamp_ns', 'episode')


class ImageSetError(ValueError):
    """An image set file that cannot be used; the message names the file and the key."""


@dataclass
class ImageSet:
    """A labelled set of front/floor image pairs (see the module docstring for the arrays)."""

    front: np.ndarray
    """rgb8 front images, (N, S, S, 3) uint8."""
    floor: np.ndarray
    """rgb8 floor images, (N, S, S, 3) uint8."""
    scenario: np.ndarray
    """Scenario name per sample, (N,) str."""
    position: np.ndarray
    """Vehicle position [m, world ENU], (N, 3) float64."""
    orientation: np.ndarray
    """Quaternion (x, y, z, w) base_link -> world, (N, 4) float64."""
    stamp_ns: np.ndarray
    """Image stamp [ns sim time], (N,) int64."""
    episode: np.ndarray
    """Episode id, (N,) int64."""
    metadata: dict = field(default_factory=dict)
    """How the set was made (generator config, seed, source files)."""

    def __post_init__(self):
        """Check shapes agree."""
        n = len(self.front)
        if self.front.shape != self.floor.shape or self.front.dtype != np.uint8 \
                or self.front.ndim != 4 or self.front.shape[-1] != 3:
            raise ImageSetError(f'front {self.front.shape} {self.front.dtype} and floor '
                                f'{self.floor.shape} {self.floor.dtype} must both be '
                                f'(N, S, S, 3) uint8')
        for key in _ARRAYS[2:]:
            if len(getattr(self, key)) != n:
                raise ImageSetError(f'{key} has {len(getattr(self, key))} rows, expected {n}')

    def __len__(self):
        """Return the number of samples (pairs)."""
        return len(self.front)

    @property
    def image_size(self) -> int:
        """Side of the images [px]."""
        return int(self.front.shape[1])

    def subset(self, index) -> 'ImageSet':
        """Return the samples at ``index`` (array of ints or a boolean mask)."""
        return ImageSet(**{k: getattr(self, k)[index] for k in _ARRAYS},
                        metadata=dict(self.metadata))

    def gray(self) -> np.ndarray:
        """All images as grayscale, (2N, S, S) uint8: the N front images, then the N floor."""
        return np.concatenate([to_gray8(self.front), to_gray8(self.floor)])

    def save(self, path) -> Path:
        """Write to ``path`` (.npz, compressed)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = dict(self.metadata, format=FORMAT, format_version=FORMAT_VERSION)
        tmp = path.with_name(path.name + '.tmp.npz')
        np.savez_compressed(tmp, metadata=np.array(json.dumps(meta, sort_keys=True)),
                            **{k: getattr(self, k) for k in _ARRAYS})
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path) -> 'ImageSet':
        """Read a set written by :meth:`save`; errors name the file and key."""
        path = Path(path)
        if not path.is_file():
            raise ImageSetError(f'image set {path}: file not found')
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data['metadata']))
                if meta.get('format') != FORMAT:
                    raise ImageSetError(f'image set {path}: format {meta.get("format")!r}, '
                                        f'expected {FORMAT!r}')
                arrays = {k: data[k] for k in _ARRAYS}
        except KeyError as exc:
            raise ImageSetError(f'image set {path}: missing array {exc}') from exc
        except (OSError, ValueError, EOFError) as exc:
            if isinstance(exc, ImageSetError):
                raise
            raise ImageSetError(f'image set {path}: unreadable ({exc})') from exc
        try:
            return cls(**arrays, metadata=meta)
        except ImageSetError as exc:
            raise ImageSetError(f'image set {path}: {exc}') from exc

    @classmethod
    def concatenate(cls, sets) -> 'ImageSet':
        """One set from several (metadata: list of the parts')."""
        sets = list(sets)
        if not sets:
            raise ImageSetError('no image sets to concatenate')
        return cls(**{k: np.concatenate([getattr(s, k) for s in sets]) for k in _ARRAYS},
                   metadata={'parts': [s.metadata for s in sets]})


def split_indices(n: int, val_fraction: float, rng: np.random.Generator) -> tuple:
    """Seeded random split of n samples -> (train_idx, val_idx), int64, val at least 1."""
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f'val_fraction must be in (0, 1), got {val_fraction!r}')
    if n < 2:
        raise ValueError(f'need at least 2 samples to split, got {n}')
    perm = rng.permutation(n)
    n_val = min(n - 1, max(1, int(round(n * val_fraction))))
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])
