"""Offline training of the autoencoder on a grayscale image pool, and held-out evaluation.

Adam, learning rate 1e-3, batch 4, MSE loss (Table 4.3). Each epoch shuffles the training
images with an injected ``torch.Generator``; after each epoch the validation MSE and accuracy
(:func:`uav_encoder.model.accuracy`: 100 * (1 - mean absolute error) on [0, 1] pixels) are
measured, and the weights of the best validation epoch are kept (our addition: the thesis gives
no stopping rule for offline training). Pure torch, no rclpy.
"""
from dataclasses import asdict, dataclass
import copy
import time
from typing import Callable, Optional

import numpy as np
import torch

from uav_encoder.model import accuracy, AutoencoderConfig, ConvAutoencoder, per_image_mse


@dataclass(frozen=True)
class TrainConfig:
    """Offline training settings."""

    epochs: int = 20
    """Passes over the training images."""
    batch_size: int = 4
    """Images per Adam step; thesis 4."""
    lr: float = 1e-3
    """Adam learning rate; thesis 1e-3."""
    val_fraction: float = 0.2
    """Share of samples held out for validation (split by pose: both cameras together)."""
    seed: int = 0
    """Seed of the split, the initial weights and the shuffling."""
    max_seconds: float = 0.0
    """Stop after the epoch that passes this wall time [s]; 0 = no limit."""

    def __post_init__(self):
        """Check ranges; messages name the field."""
        if self.epochs < 1:
            raise ValueError(f'TrainConfig.epochs must be >= 1, got {self.epochs!r}')
        if self.batch_size < 1:
            raise ValueError(f'TrainConfig.batch_size must be >= 1, got {self.batch_size!r}')
        if not self.lr > 0:
            raise ValueError(f'TrainConfig.lr must be > 0, got {self.lr!r}')
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f'TrainConfig.val_fraction must be in (0, 1), got '
                             f'{self.val_fraction!r}')


def to_tensor(gray: np.ndarray) -> torch.Tensor:
    """(M, S, S) uint8 grayscale -> (M, 1, S, S) float32 in [0, 1]."""
    gray = np.asarray(gray)
    if gray.dtype != np.uint8 or gray.ndim != 3:
        raise ValueError(f'expected (M, S, S) uint8 grayscale images, got {gray.shape} '
                         f'{gray.dtype}')
    return torch.from_numpy(np.ascontiguousarray(gray)).to(torch.float32).div_(255.0).unsqueeze(1)


def new_model(config: AutoencoderConfig, seed: Optional[int]) -> ConvAutoencoder:
    """Build a fresh model; with a seed, deterministic without touching the global RNG."""
    if seed is None:
        return ConvAutoencoder(config)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return ConvAutoencoder(config)


def reconstruct(model: ConvAutoencoder, gray: np.ndarray, batch: int = 256) -> np.ndarray:
    """Reconstructions of (M, S, S) uint8 images -> (M, S, S) float32 in [0, 1]."""
    model.eval()
    out = []
    with torch.inference_mode():
        for i in range(0, len(gray), batch):
            out.append(model(to_tensor(gray[i:i + batch]))[:, 0].numpy())
    return np.concatenate(out) if out else np.empty((0,) + gray.shape[1:], np.float32)


def evaluate(model: ConvAutoencoder, gray: np.ndarray) -> dict:
    """Held-out figures of ``model`` on (M, S, S) uint8 images.

    Returns {'mse': mean per-pixel squared error, 'mae': mean absolute error,
    'accuracy': 100 * (1 - mae) [%], 'accuracy_mse': 100 * (1 - mse) [%] (a second reading,
    under which the thesis' loss rate 0.005 is 99.5 %), 'images': M, 'dead_code_units': code
    values that are 0 for every one of the images}, pixels in [0, 1].
    """
    if len(gray) == 0:
        raise ValueError('evaluate: no images')
    recon = reconstruct(model, gray)
    target = gray.astype(np.float32) / 255.0
    with torch.inference_mode():
        alive = torch.zeros(model.config.code_length, dtype=torch.bool)
        for i in range(0, len(gray), 256):
            alive |= (model.encode(to_tensor(gray[i:i + 256])).flatten(1) > 0).any(0)
    return {'mse': float(np.mean((recon - target) ** 2)),
            'mae': float(np.mean(np.abs(recon - target))),
            'accuracy': accuracy(recon, target),
            'accuracy_mse': float(100.0 * (1.0 - np.mean((recon - target) ** 2))),
            'images': int(len(gray)),
            'dead_code_units': int((~alive).sum())}


def train_offline(train_gray: np.ndarray, val_gray: np.ndarray,
                  model_config: AutoencoderConfig = AutoencoderConfig(),
                  config: TrainConfig = TrainConfig(),
                  progress: Optional[Callable[[int, dict], None]] = None) -> tuple:
    """Train a new model -> (model with the best validation weights, history dict).

    train_gray, val_gray: (M, S, S) uint8. history: lists 'train_loss', 'val_loss',
    'val_accuracy' per epoch (index 0 = before training), 'best_epoch', 'seconds', 'config'.
    ``progress(epoch, row)`` is called after each epoch.
    """
    if len(train_gray) < 1:
        raise ValueError('train_offline: no training images')
    model = new_model(model_config, config.seed)
    gen = torch.Generator().manual_seed(config.seed)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    x_train = to_tensor(train_gray)
    history = {'train_loss': [], 'val_loss': [], 'val_accuracy': [], 'best_epoch': 0,
               'config': asdict(config), 'model': model_config.to_dict(),
               'train_images': int(len(train_gray)), 'val_images': int(len(val_gray))}

    def _record(train_loss):
        figures = evaluate(model, val_gray)
        history['train_loss'].append(train_loss)
        history['val_loss'].append(figures['mse'])
        history['val_accuracy'].append(figures['accuracy'])
        return figures

    start = time.monotonic()
    first = evaluate(model, train_gray[:512])['mse']
    _record(first)
    best = (history['val_loss'][0], copy.deepcopy(model.state_dict()))
    for epoch in range(1, config.epochs + 1):
        model.train()
        perm = torch.randperm(len(x_train), generator=gen)
        total, count = 0.0, 0
        for i in range(0, len(perm), config.batch_size):
            x = x_train[perm[i:i + config.batch_size]]
            opt.zero_grad(set_to_none=True)
            loss = per_image_mse(model(x), x).mean()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(x)
            count += len(x)
        figures = _record(total / count)
        if figures['mse'] < best[0]:
            best = (figures['mse'], copy.deepcopy(model.state_dict()))
            history['best_epoch'] = epoch
        if progress is not None:
            progress(epoch, {'train_loss': history['train_loss'][-1], **figures})
        if config.max_seconds > 0 and time.monotonic() - start > config.max_seconds:
            break
    model.load_state_dict(best[1])
    model.eval()
    history['seconds'] = time.monotonic() - start
    history['epochs_run'] = len(history['train_loss']) - 1
    return model, history
