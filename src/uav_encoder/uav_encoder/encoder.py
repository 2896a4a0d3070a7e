"""Hot-path inference: one front/floor image pair -> two codes and two reconstruction losses.

:class:`PairEncoder` preallocates every buffer (grayscale bytes, the input tensor, the outputs)
and runs the model (channels-last by default) under ``torch.inference_mode()``; the returned
arrays are its own buffers, overwritten by the next call (copy them if you keep them). Pure
torch/numpy/cv2, no rclpy.
"""
import threading

import cv2
import numpy as np
import torch

from uav_encoder.model import ConvAutoencoder


class PairEncoder:
    """Encode a (front, floor) image pair with one shared autoencoder."""

    def __init__(self, model: ConvAutoencoder, lock: threading.Lock = None,
                 channels_last: bool = True):
        """Wrap ``model`` (put in eval mode).

        ``lock`` guards the weights against a concurrent update (the online trainer copies new
        weights in under the same lock); a fresh one is made when None.

        ``channels_last``: convert ``model`` **in place** to the channels-last memory format
        and feed it channels-last input: the decoder's transposed convolutions, most of the
        cost, run in 0.82 of the time on CPU (``scripts/bench_encoder.py``), codes equal to the
        default layout's to float32 rounding (relative 2e-6). In place because the online
        trainer copies its weights into this same model (and trains a copy of it, so
        channels-last too).
        """
        fmt = torch.channels_last if channels_last else torch.contiguous_format
        self.model = model.eval().to(memory_format=fmt)
        self.config = model.config
        self.lock = lock if lock is not None else threading.Lock()
        s = self.config.image_size
        self._gray = np.empty((2, s, s), dtype=np.uint8)
        self._gray_t = torch.from_numpy(self._gray)
        self._input = torch.empty((2, 1, s, s), dtype=torch.float32).contiguous(
            memory_format=fmt)
        self._codes = np.empty((2, self.config.code_length), dtype=np.float32)
        self._losses = np.empty(2, dtype=np.float32)
        self._codes_t = torch.from_numpy(self._codes)
        self._losses_t = torch.from_numpy(self._losses)

    @property
    def gray(self) -> np.ndarray:
        """Grayscale bytes of the last pair, (2, S, S) uint8 (0 front, 1 floor); a buffer."""
        return self._gray

    def _load(self, index: int, image: np.ndarray):
        s = self.config.image_size
        if image.dtype != np.uint8:
            raise ValueError(f'image {index}: expected uint8, got {image.dtype}')
        if image.shape == (s, s, 3):
            cv2.cvtColor(image, cv2.COLOR_RGB2GRAY, dst=self._gray[index])
        elif image.shape == (s, s):
            self._gray[index] = image
        else:
            raise ValueError(f'image {index}: expected shape ({s}, {s}, 3) rgb8 or ({s}, {s}) '
                             f'mono8, got {image.shape}')

    def encode(self, front: np.ndarray, floor: np.ndarray) -> tuple:
        """Codes and losses of one pair.

        front, floor: rgb8 (S, S, 3) or mono8 (S, S) uint8.
        Returns (codes (2, L) float32 [row 0 front, row 1 floor; L = code values per image,
        row-major code grid], losses (2,) float32 = per-image reconstruction MSE on [0, 1]
        grayscale). Both are internal buffers.
        """
        self._load(0, front)
        self._load(1, floor)
        with torch.inference_mode():
            self._input[:, 0].copy_(self._gray_t).mul_(1.0 / 255.0)
            with self.lock:
                code = self.model.encoder(self._input)
                recon = self.model.decoder(code)
            self._codes_t.copy_(code.reshape(2, -1))
            torch.mean((recon - self._input).square_().reshape(2, -1), dim=1,
                       out=self._losses_t)
        return self._codes, self._losses
