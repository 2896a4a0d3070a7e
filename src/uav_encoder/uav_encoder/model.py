"""The convolutional autoencoder of the thesis (Table 4.3) and its preprocessing. Pure torch/numpy.

Input: a 64x64 camera image, RGB converted to grayscale in [0, 1]. Encoder: stride-2
convolutions with ReLU, 64 -> 32 -> 16 -> 8 -> 4 -> 2 (one halving per layer, down to
``code_size``); the last layer has ``code_channels`` (default 1) channels, so the code of one
image is ``code_channels * code_size**2`` non-negative values (4 for the thesis' 2x2).
Decoder: the mirror image (stride-2 transposed convolutions with ReLU) back to 64x64.
Loss: mean squared error on [0, 1] grayscale pixels.

Departures from the thesis (which lists only the spatial sizes of Table 4.3):
- channel widths are ours (``channels``), the thesis does not give them;
- the decoder's last layer is a sigmoid instead of a ReLU so reconstructions stay in [0, 1];
- kernels 4x4, stride 2, padding 1: each layer halves (doubles) the size exactly;
- the code layer's bias starts at +0.5 instead of PyTorch's default: with only 4 ReLU code units,
  the default init let all of them die (code always 0) in 2 of 6 seeded runs on our test images,
  and with this init in none.
"""
from dataclasses import asdict, dataclass
import math

import cv2
import numpy as np
import torch
from torch import nn

#: initial bias of the code layer (keeps its ReLUs active at the start of training)
CODE_BIAS_INIT = 0.5


class ModelConfigError(ValueError):
    """An autoencoder configuration that cannot be built; the message names field and value."""


@dataclass(frozen=True)
class AutoencoderConfig:
    """Shape of the autoencoder."""

    image_size: int = 64
    """Side of the square grayscale input [px]; thesis 64."""
    code_size: int = 2
    """Side of the square code grid [cells]; thesis 2 (2x2); 4 and 8 for comparison."""
    code_channels: int = 1
    """Channels of the code layer; 1 so that a code is code_size**2 values (ImageCodes)."""
    channels: tuple = (16, 32, 32, 32)
    """Widths of the hidden encoder layers, outermost first; the first ``layers - 1`` are used
    (``layers = log2(image_size / code_size)``), the decoder mirrors them."""

    def __post_init__(self):
        """Check that the sizes chain by halving."""
        if self.image_size < 2 or self.image_size & (self.image_size - 1):
            raise ModelConfigError(f'image_size must be a power of two >= 2, got '
                                   f'{self.image_size!r}')
        if (self.code_size < 1 or self.code_size >= self.image_size
                or self.image_size % self.code_size
                or (self.image_size // self.code_size) & (self.image_size // self.code_size - 1)):
            raise ModelConfigError(
                f'code_size must be image_size / 2**k (k >= 1), e.g. 2, 4, 8 for image_size '
                f'{self.image_size}; got {self.code_size!r}')
        if self.code_channels < 1:
            raise ModelConfigError(f'code_channels must be >= 1, got {self.code_channels!r}')
        if len(self.channels) < self.layers - 1 or any(int(c) < 1 for c in self.channels):
            raise ModelConfigError(
                f'channels needs {self.layers - 1} positive widths for image_size '
                f'{self.image_size} -> code_size {self.code_size}; got {self.channels!r}')
        object.__setattr__(self, 'channels', tuple(int(c) for c in self.channels))

    @property
    def layers(self) -> int:
        """Number of stride-2 layers in the encoder (5 for 64 -> 2)."""
        return int(round(math.log2(self.image_size // self.code_size)))

    @property
    def code_length(self) -> int:
        """Values per image code: code_channels * code_size**2 (4 for 2x2)."""
        return self.code_channels * self.code_size * self.code_size

    def to_dict(self) -> dict:
        """JSON-serialisable form (the checkpoint's metadata)."""
        out = asdict(self)
        out['channels'] = list(self.channels)
        return out

    @classmethod
    def from_dict(cls, data: dict) -> 'AutoencoderConfig':
        """Inverse of :meth:`to_dict`; unknown keys raise :class:`ModelConfigError`."""
        known = {'image_size', 'code_size', 'code_channels', 'channels'}
        extra = set(data) - known
        if extra:
            raise ModelConfigError(f'unknown autoencoder config keys {sorted(extra)}')
        kwargs = dict(data)
        if 'channels' in kwargs:
            kwargs['channels'] = tuple(kwargs['channels'])
        return cls(**kwargs)


class ConvAutoencoder(nn.Module):
    """Encoder (stride-2 conv + ReLU) to a ``code_size`` grid, mirrored decoder (Table 4.3)."""

    def __init__(self, config: AutoencoderConfig = AutoencoderConfig()):
        super().__init__()
        self.config = config
        n = config.layers
        widths = [1] + list(config.channels[:n - 1]) + [config.code_channels]
        enc = []
        for i in range(n):
            enc += [nn.Conv2d(widths[i], widths[i + 1], 4, stride=2, padding=1), nn.ReLU()]
        self.encoder = nn.Sequential(*enc)
        with torch.no_grad():  # keep the few code ReLUs alive at the start (see module doc)
            enc[-2].bias.fill_(CODE_BIAS_INIT)
        dec = []
        for i in range(n, 0, -1):
            dec.append(nn.ConvTranspose2d(widths[i], widths[i - 1], 4, stride=2, padding=1))
            dec.append(nn.ReLU() if i > 1 else nn.Sigmoid())
        self.decoder = nn.Sequential(*dec)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Codes of grayscale images x (B, 1, S, S) in [0, 1] -> (B, C, c, c) float32, >= 0."""
        return self.encoder(x)

    def decode(self, code: torch.Tensor) -> torch.Tensor:
        """Reconstruction (B, 1, S, S) in [0, 1] of codes (B, C, c, c)."""
        return self.decoder(code)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Reconstruction of x (B, 1, S, S) -> (B, 1, S, S)."""
        return self.decoder(self.encoder(x))


def to_gray8(images: np.ndarray) -> np.ndarray:
    """Grayscale of rgb8 images: (..., H, W, 3) uint8 -> (..., H, W) uint8 (BT.601, as OpenCV).

    (..., H, W) uint8 input is taken as grayscale already and returned as is. The encoder node
    uses the same conversion (cv2.COLOR_RGB2GRAY), so training and inference see equal pixels.
    """
    images = np.asarray(images)
    if images.dtype != np.uint8:
        raise ValueError(f'expected uint8 images, got dtype {images.dtype}')
    if images.ndim >= 3 and images.shape[-1] == 3:
        h, w = images.shape[-3:-1]
        flat = np.ascontiguousarray(images).reshape(-1, w, 3)
        return cv2.cvtColor(flat, cv2.COLOR_RGB2GRAY).reshape(images.shape[:-3] + (h, w))
    if images.ndim < 2:
        raise ValueError(f'expected images of shape (..., H, W[, 3]), got {images.shape}')
    return images


def rgb_to_gray(images: np.ndarray) -> np.ndarray:
    """Grayscale in [0, 1]: (..., H, W, 3) or (..., H, W) uint8 -> (..., H, W) float32."""
    return to_gray8(images).astype(np.float32) * np.float32(1.0 / 255.0)


def per_image_mse(recon: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """MSE per image of (B, 1, S, S) tensors -> (B,)."""
    return ((recon - target) ** 2).flatten(1).mean(1)


def accuracy(recon: np.ndarray, target: np.ndarray) -> float:
    """Reconstruction accuracy [%]: 100 * (1 - mean absolute error) over [0, 1] gray pixels.

    Our definition (the thesis does not give its formula): a pixel-wise mean absolute error on
    images scaled to [0, 1], averaged over all pixels of all images, subtracted from 1.
    """
    recon = np.asarray(recon, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if recon.shape != target.shape:
        raise ValueError(f'shape mismatch: recon {recon.shape} vs target {target.shape}')
    return float(100.0 * (1.0 - np.abs(recon - target).mean()))
