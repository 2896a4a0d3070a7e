"""Figures of a training run: loss curves and originals next to reconstructions (PNG).

matplotlib with the Agg backend (headless). Pure Python, no rclpy.
"""
from pathlib import Path

import numpy as np

from uav_encoder.model import ConvAutoencoder
from uav_encoder.train import reconstruct


def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def plot_loss_curves(history: dict, path, title: str = 'autoencoder training') -> Path:
    """Plot train/validation MSE per epoch (log scale) and validation accuracies -> PNG."""
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    epochs = np.arange(len(history['train_loss']))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.4))
    ax1.semilogy(epochs, history['train_loss'], label='train (mean over epoch)')
    ax1.semilogy(epochs, history['val_loss'], label='validation')
    ax1.axhline(0.005, color='grey', ls=':', lw=1, label='thesis loss rate 0.005')
    ax1.set_xlabel('epoch')
    ax1.set_ylabel('MSE (gray in [0, 1])')
    ax1.legend(fontsize=8)
    ax2.plot(epochs, history['val_accuracy'], color='C1', label='100 (1 - MAE), ours')
    ax2.plot(epochs, 100.0 * (1.0 - np.asarray(history['val_loss'])), color='C2',
             label='100 (1 - MSE)')
    ax2.set_xlabel('epoch')
    ax2.set_ylabel('validation accuracy [%]')
    ax2.axhspan(98.4, 99.1, color='grey', alpha=0.2, label='thesis 98.4-99.1 % (no formula)')
    ax2.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_reconstructions(model: ConvAutoencoder, gray: np.ndarray, path, columns: int = 8,
                         labels=None, title: str = '') -> Path:
    """Grid: row pairs of originals (top) and reconstructions (below) of (M, S, S) uint8 -> PNG.

    Each reconstruction is titled with its accuracy 100 (1 - MAE) [%].
    """
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    recon = reconstruct(model, gray)
    target = gray.astype(np.float32) / 255.0
    n = len(gray)
    rows = int(np.ceil(n / columns))
    fig, axes = plt.subplots(2 * rows, columns, figsize=(1.4 * columns, 2.9 * rows),
                             squeeze=False)
    for ax in axes.flat:
        ax.axis('off')
    for i in range(n):
        r, c = 2 * (i // columns), i % columns
        axes[r, c].imshow(target[i], cmap='gray', vmin=0, vmax=1)
        axes[r, c].set_title(labels[i] if labels is not None else 'original', fontsize=7)
        axes[r + 1, c].imshow(recon[i], cmap='gray', vmin=0, vmax=1)
        acc = 100.0 * (1.0 - np.abs(recon[i] - target[i]).mean())
        axes[r + 1, c].set_title(f'recon {acc:.1f} %', fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_ablation(results: dict, path) -> Path:
    """Held-out accuracy and MSE per code size ({code_size: figures}) -> bar chart PNG."""
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sizes = sorted(results)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(7, 3))
    names = [f'{s}x{s}' for s in sizes]
    ax1.bar(names, [results[s]['accuracy'] for s in sizes], color='C0')
    lo = min(results[s]['accuracy'] for s in sizes)
    ax1.set_ylim(max(0.0, lo - 2.0), 100)
    ax1.set_ylabel('held-out accuracy [%]')
    ax2.bar(names, [results[s]['mse'] for s in sizes], color='C1')
    ax2.set_ylabel('held-out MSE')
    for ax in (ax1, ax2):
        ax.set_xlabel('code size')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
