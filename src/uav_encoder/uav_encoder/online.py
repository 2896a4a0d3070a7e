"""Online training rule of the thesis, in a worker thread that never blocks inference.

Section 4.6.8 / Table 4.3: each new batch of images is trained until its loss is <= 0.005
(loss rate) or for at most 30 epochs (one epoch = one Adam step on that batch), learning rate
1e-3, batch 4. The worker trains a private copy of the model; after each batch it copies the new
weights into the inference model under the :class:`~uav_encoder.encoder.PairEncoder`'s lock (a
copy of a few ten thousand floats), so inference only ever waits for that copy, never for
training. When the worker is behind, whole batches are dropped (and counted) instead of queueing
without bound. Pure torch, no rclpy.
"""
from dataclasses import dataclass
import copy
import os
import queue
import threading
from typing import Callable, Optional

import numpy as np
import torch

from uav_encoder.model import ConvAutoencoder, per_image_mse


@dataclass(frozen=True)
class OnlineConfig:
    """Online training rule."""

    batch_size: int = 4
    """Images per batch [1]; thesis 4 (front and floor of two steps)."""
    loss_threshold: float = 0.005
    """Stop training a batch once its MSE is <= this [1, gray in [0, 1]]; thesis 'loss rate'."""
    max_epochs: int = 30
    """At most this many Adam steps per batch; thesis 'max episodes' 30."""
    lr: float = 1e-3
    """Adam learning rate; thesis 1e-3."""
    queue_batches: int = 2
    """Batches waiting for the worker at most; later ones are dropped and counted."""
    worker_nice: int = 10
    """Niceness the training thread adds to itself (Linux, per thread), so that inference wins
    the CPU when both want it; 0 = leave it."""

    def __post_init__(self):
        """Check ranges; messages name the field."""
        if not 0 <= self.worker_nice <= 19:
            raise ValueError(f'OnlineConfig.worker_nice must be in [0, 19], got '
                             f'{self.worker_nice!r}')
        for name in ('batch_size', 'max_epochs', 'queue_batches'):
            if int(getattr(self, name)) < 1:
                raise ValueError(f'OnlineConfig.{name} must be >= 1, got {getattr(self, name)!r}')
        if not self.lr > 0:
            raise ValueError(f'OnlineConfig.lr must be > 0, got {self.lr!r}')
        if not self.loss_threshold >= 0:
            raise ValueError(f'OnlineConfig.loss_threshold must be >= 0, got '
                             f'{self.loss_threshold!r}')


@dataclass
class OnlineStats:
    """Counters of the online trainer (read them from any thread; approximate while running)."""

    images_seen: int = 0
    """Images handed to :meth:`OnlineTrainer.add`."""
    batches_trained: int = 0
    """Batches the worker finished."""
    batches_dropped: int = 0
    """Batches dropped because the worker was behind."""
    epochs: int = 0
    """Adam steps taken in total."""
    converged: int = 0
    """Batches that reached the loss threshold before max_epochs."""
    last_loss: float = float('nan')
    """Batch MSE after the last batch's training."""
    weight_updates: int = 0
    """Times new weights were copied into the inference model."""
    batches_abandoned: int = 0
    """Batches still queued when the trainer was stopped (never trained)."""


class OnlineTrainer:
    """Accumulate images into batches; train each in a background thread (thesis rule)."""

    def __init__(self, model: ConvAutoencoder, lock: threading.Lock,
                 config: OnlineConfig = OnlineConfig(),
                 epoch_hook: Optional[Callable[[int, float], None]] = None):
        """Train a copy of ``model``; publish weights into ``model`` under ``lock``.

        Batches are used in arrival order (nothing random to seed). ``epoch_hook(epoch, loss)``
        is called in the worker after each Adam step (a test seam).
        """
        self.config = config
        self.stats = OnlineStats()
        self._target = model
        self._lock = lock
        self._model = copy.deepcopy(model).train()
        self._opt = torch.optim.Adam(self._model.parameters(), lr=config.lr)
        s = model.config.image_size
        self._batch = np.empty((config.batch_size, s, s), dtype=np.uint8)
        self._fill = 0
        self._queue = queue.Queue(maxsize=config.queue_batches)
        self._hook = epoch_hook
        self._stop = threading.Event()
        self._thread = None
        self._error = None

    def start(self) -> 'OnlineTrainer':
        """Start the worker thread (idempotent)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name='encoder-online-train',
                                            daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the worker after its current batch (queued ones are abandoned and counted).

        Raises if the worker died with an error.
        """
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            if self._thread.is_alive():
                raise TimeoutError(f'online encoder training did not stop within {timeout} s')
            self._thread = None
        while True:
            try:
                self._queue.get_nowait()
            except queue.Empty:
                break
            self._queue.task_done()
            self.stats.batches_abandoned += 1
        if self._error is not None:
            raise RuntimeError('online encoder training failed') from self._error

    def __enter__(self):
        """Start on entry."""
        return self.start()

    def __exit__(self, *exc):
        """Stop on exit."""
        self.stop()

    @property
    def busy(self) -> bool:
        """A batch is queued or in training."""
        return self._queue.unfinished_tasks > 0

    def add(self, gray: np.ndarray) -> None:
        """Hand over grayscale images (k, S, S) or (S, S) uint8; copied, never blocks."""
        gray = np.asarray(gray)
        if gray.ndim == 2:
            gray = gray[None]
        if self._error is not None:
            raise RuntimeError('online encoder training failed') from self._error
        for image in gray:
            self._batch[self._fill] = image
            self._fill += 1
            self.stats.images_seen += 1
            if self._fill == self.config.batch_size:
                self._fill = 0
                try:
                    self._queue.put_nowait(self._batch.copy())
                except queue.Full:
                    self.stats.batches_dropped += 1

    def wait_idle(self, timeout: float) -> bool:
        """Wait until no batch is pending [s]; returns False on timeout (for tests, benches)."""
        done = threading.Event()

        def _join():
            self._queue.join()
            done.set()

        threading.Thread(target=_join, daemon=True).start()
        return done.wait(timeout)

    def _run(self):
        if self.config.worker_nice > 0 and hasattr(os, 'setpriority'):
            try:  # on Linux a thread id names just this thread
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(),
                               os.getpriority(os.PRIO_PROCESS, 0) + self.config.worker_nice)
            except OSError:
                pass  # not permitted: train at normal priority
        try:
            while not self._stop.is_set():
                try:
                    batch = self._queue.get(timeout=0.1)
                except queue.Empty:
                    continue
                try:
                    self._train_batch(batch)
                finally:
                    self._queue.task_done()
        except Exception as exc:  # surfaced by add()/stop(); the node logs it
            self._error = exc
            while True:  # release waiters
                try:
                    self._queue.get_nowait()
                    self._queue.task_done()
                except queue.Empty:
                    break

    def _train_batch(self, batch: np.ndarray):
        cfg = self.config
        x = torch.from_numpy(batch).to(torch.float32).mul_(1.0 / 255.0).unsqueeze(1)
        loss_value = float('nan')
        for epoch in range(cfg.max_epochs):
            self._opt.zero_grad(set_to_none=True)
            loss = per_image_mse(self._model(x), x).mean()
            loss_value = float(loss.detach())
            if loss_value <= cfg.loss_threshold:
                self.stats.converged += 1
                break
            loss.backward()
            self._opt.step()
            self.stats.epochs += 1
            if self._hook is not None:
                self._hook(epoch, loss_value)
        self.stats.last_loss = loss_value
        with torch.no_grad(), self._lock:
            for dst, src in zip(self._target.parameters(), self._model.parameters()):
                dst.copy_(src)
        self.stats.weight_updates += 1
        self.stats.batches_trained += 1
