"""Checkpoint files of the autoencoder: a state_dict plus JSON metadata, never arbitrary pickles.

File layout (``torch.save`` of a plain dict, read back with ``torch.load(weights_only=True)``,
which refuses to unpickle anything but tensors and plain containers)::

    {'format': 'uav_encoder/autoencoder',
     'format_version': 1,
     'metadata': '<JSON text>',       # model config, image_size, code_size, training summary
     'state_dict': {name: tensor}}

Errors are :class:`CheckpointError` (a missing file also is a ``FileNotFoundError``); every
message names the file. Pure torch, no rclpy.
"""
import json
import os
from pathlib import Path
from typing import Optional

import torch

from uav_encoder.model import AutoencoderConfig, ConvAutoencoder, ModelConfigError

FORMAT = 'uav_encoder/autoencoder'
FORMAT_VERSION = 1
#: the checkpoint shipped with the package (trained by ``train_encoder``, see the README)
DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / 'data' / 'encoder_2x2.pt'


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message names the file and the problem."""


class CheckpointNotFoundError(CheckpointError, FileNotFoundError):
    """The checkpoint file does not exist."""


class CodeSizeMismatchError(CheckpointError):
    """The checkpoint's code size differs from the one asked for."""


def save_checkpoint(path, model: ConvAutoencoder, extra: Optional[dict] = None) -> Path:
    """Write ``model`` to ``path`` (atomically: temp file then rename). Returns the path.

    ``extra`` (JSON-serialisable) is stored under ``metadata['training']``.
    """
    path = Path(path)
    cfg = model.config
    metadata = {
        'format_version': FORMAT_VERSION,
        'image_size': cfg.image_size,
        'code_size': cfg.code_size,
        'model': cfg.to_dict(),
        'training': extra or {},
        'torch_version': torch.__version__,
    }
    blob = {
        'format': FORMAT,
        'format_version': FORMAT_VERSION,
        'metadata': json.dumps(metadata, sort_keys=True),
        'state_dict': {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + '.tmp')
    torch.save(blob, tmp)
    os.replace(tmp, path)
    return path


def read_checkpoint(path) -> tuple:
    """Read and validate a checkpoint file -> (state_dict, metadata dict). No model built."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointNotFoundError(f'encoder checkpoint {path}: file not found')
    try:
        blob = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as exc:  # truncated zip, foreign pickle refused by weights_only, ...
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(
            f'encoder checkpoint {path}: not a readable uav_encoder checkpoint (truncated, '
            f'corrupt or foreign file; only tensors and plain containers are unpickled): '
            f'{type(exc).__name__}: {first[:200]}') from exc
    if not isinstance(blob, dict) or blob.get('format') != FORMAT:
        found = blob.get('format') if isinstance(blob, dict) else type(blob).__name__
        raise CheckpointError(f'encoder checkpoint {path}: foreign file (format {found!r}, '
                              f'expected {FORMAT!r})')
    version = blob.get('format_version')
    if version != FORMAT_VERSION:
        raise CheckpointError(f'encoder checkpoint {path}: format_version {version!r} is not '
                              f'supported (expected {FORMAT_VERSION})')
    try:
        metadata = json.loads(blob['metadata'])
        state = blob['state_dict']
        if not isinstance(metadata, dict) or not isinstance(state, dict):
            raise TypeError('metadata or state_dict has the wrong type')
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f'encoder checkpoint {path}: malformed content ({exc})') from exc
    return state, metadata


def load_checkpoint(path, code_size: Optional[int] = None) -> tuple:
    """Build the model stored in ``path`` -> (ConvAutoencoder in eval mode, metadata dict).

    ``code_size`` (if not None) must equal the checkpoint's, else :class:`CodeSizeMismatchError`.
    """
    path = Path(path)
    state, metadata = read_checkpoint(path)
    try:
        config = AutoencoderConfig.from_dict(metadata['model'])
    except (KeyError, TypeError, ModelConfigError) as exc:
        raise CheckpointError(f'encoder checkpoint {path}: bad model config in metadata '
                              f'({exc})') from exc
    if code_size is not None and int(code_size) != config.code_size:
        raise CodeSizeMismatchError(
            f'encoder checkpoint {path}: code size {config.code_size}x{config.code_size} does '
            f'not match the requested {int(code_size)}x{int(code_size)}')
    model = ConvAutoencoder(config)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0]
        raise CheckpointError(f'encoder checkpoint {path}: weights do not fit the model '
                              f'config ({first[:200]})') from exc
    model.eval()
    return model, metadata
