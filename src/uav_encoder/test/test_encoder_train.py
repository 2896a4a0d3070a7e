"""Encoder training: offline (image sets, bags, CLI), the online rule, image set files."""
import threading

import numpy as np
import pytest
import torch

from uav_encoder import cli
from uav_encoder.checkpoint import load_checkpoint
from uav_encoder.dataset import ImageSet, ImageSetError, split_indices
from uav_encoder.encoder import PairEncoder
from uav_encoder.model import AutoencoderConfig
from uav_encoder.online import OnlineConfig, OnlineTrainer
from uav_encoder.synthetic import synthetic_pair, synthetic_set
from uav_encoder.train import evaluate, new_model, train_offline, TrainConfig

torch.set_num_threads(1)


def _split(images, seed=0):
    tr, va = split_indices(len(images), 0.25, np.random.default_rng(seed))
    return images.subset(tr).gray(), images.subset(va).gray()


def test_training_lowers_validation_loss_by_30_percent():
    train_gray, val_gray = _split(synthetic_set(100, 0))
    model, hist = train_offline(train_gray, val_gray, AutoencoderConfig(),
                                TrainConfig(epochs=5, seed=0))
    assert len(hist['val_loss']) == 6  # before training + 5 epochs
    # stated margin: 5 epochs on 150 images cut the held-out MSE to at most 70 % of the start
    assert hist['val_loss'][hist['best_epoch']] <= 0.7 * hist['val_loss'][0], hist['val_loss']
    figures = evaluate(model, val_gray)
    assert figures['mse'] == pytest.approx(min(hist['val_loss']), rel=1e-5)
    assert figures['dead_code_units'] == 0
    assert figures['accuracy'] == pytest.approx(100 * (1 - figures['mae']))


def test_training_is_deterministic_for_a_seed():
    train_gray, val_gray = _split(synthetic_set(20, 1))
    runs = [train_offline(train_gray, val_gray, AutoencoderConfig(),
                          TrainConfig(epochs=1, seed=7))[0] for _ in range(2)]
    for a, b in zip(runs[0].state_dict().values(), runs[1].state_dict().values()):
        assert torch.equal(a, b)


def test_split_keeps_pairs_and_is_seeded():
    tr, va = split_indices(10, 0.2, np.random.default_rng(0))
    assert len(va) == 2 and len(tr) == 8 and not set(tr) & set(va)
    tr2, va2 = split_indices(10, 0.2, np.random.default_rng(0))
    assert np.array_equal(va, va2)
    with pytest.raises(ValueError, match='val_fraction'):
        split_indices(10, 1.0, np.random.default_rng(0))


def test_image_set_round_trip_and_errors(tmp_path):
    images = synthetic_set(6, 2)
    path = images.save(tmp_path / 'set.npz')
    back = ImageSet.load(path)
    for key in ('front', 'floor', 'scenario', 'stamp_ns', 'episode'):
        assert np.array_equal(getattr(back, key), getattr(images, key))
    assert back.metadata['seed'] == 2 and back.gray().shape == (12, 64, 64)
    with pytest.raises(ImageSetError, match='missing.npz: file not found'):
        ImageSet.load(tmp_path / 'missing.npz')
    np.savez(tmp_path / 'other.npz', metadata=np.array('{"format": "x"}'))
    with pytest.raises(ImageSetError, match="other.npz: format 'x'"):
        ImageSet.load(tmp_path / 'other.npz')
    with pytest.raises(ImageSetError, match='floor'):
        ImageSet(**{**images.__dict__, 'floor': images.floor[:, :32]})


def test_online_rule_stops_at_threshold_or_max_epochs():
    model = new_model(AutoencoderConfig(), 0)
    enc = PairEncoder(model)
    before = [p.detach().clone() for p in model.parameters()]
    rng = np.random.default_rng(0)
    batch = np.stack([synthetic_pair(rng)[0] for _ in range(4)])
    gray = batch.mean(axis=3).astype(np.uint8)
    # unreachable threshold: exactly max_epochs Adam steps, then weights published
    with OnlineTrainer(model, enc.lock, OnlineConfig(loss_threshold=0.0, max_epochs=5)) as tr:
        tr.add(gray[:3])
        assert tr.stats.images_seen == 3 and not tr.busy  # not a full batch yet
        tr.add(gray[3])
        assert tr.wait_idle(30)
        assert tr.stats.batches_trained == 1 and tr.stats.epochs == 5
        assert tr.stats.converged == 0 and tr.stats.weight_updates == 1
    assert any(not torch.equal(a, b) for a, b in zip(before, model.parameters()))
    # threshold already met: no step at all
    with OnlineTrainer(model, enc.lock, OnlineConfig(loss_threshold=1.0)) as tr:
        tr.add(gray)
        assert tr.wait_idle(30)
        assert tr.stats.epochs == 0 and tr.stats.converged == 1


def test_online_training_does_not_block_inference():
    model = new_model(AutoencoderConfig(), 0)
    enc = PairEncoder(model)
    inside, release = threading.Event(), threading.Event()

    def hook(epoch, loss):
        inside.set()
        assert release.wait(30), 'test never released the trainer'

    front, floor = synthetic_pair(np.random.default_rng(3))
    trainer = OnlineTrainer(model, enc.lock, OnlineConfig(loss_threshold=0.0, max_epochs=2,
                                                          queue_batches=1), epoch_hook=hook)
    with trainer:
        trainer.add(np.zeros((4, 64, 64), np.uint8) + 128)
        assert inside.wait(30)
        # the worker is parked in the middle of a batch: inference still runs
        for _ in range(3):
            codes, _ = enc.encode(front, floor)
        assert np.isfinite(codes).all() and trainer.busy
        trainer.add(np.zeros((4, 64, 64), np.uint8))  # queued (1 slot)
        trainer.add(np.zeros((4, 64, 64), np.uint8))  # dropped: worker behind
        assert trainer.stats.batches_dropped == 1
        release.set()
        assert trainer.wait_idle(30)
    assert trainer.stats.batches_trained == 2


def test_online_config_errors_name_the_field():
    with pytest.raises(ValueError, match='max_epochs'):
        OnlineConfig(max_epochs=0)
    with pytest.raises(ValueError, match='lr'):
        OnlineConfig(lr=0.0)
    with pytest.raises(ValueError, match='worker_nice'):
        OnlineConfig(worker_nice=20)


def test_train_cli_writes_checkpoint_and_report(tmp_path, capsys):
    data = synthetic_set(24, 5).save(tmp_path / 'set.npz')
    ckpt = tmp_path / 'enc.pt'
    rc = cli.train_main(['--data', str(data), '--out', str(ckpt), '--epochs', '1',
                         '--report-dir', str(tmp_path / 'fig')])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert 'validation MSE' in out and 'mean absolute error' in out
    model, meta = load_checkpoint(ckpt, code_size=2)
    assert meta['training']['history']['epochs_run'] == 1
    for name in ('encoder_loss.png', 'encoder_reconstructions.png'):
        assert (tmp_path / 'fig' / name).stat().st_size > 1000
    rc = cli.report_main(['--checkpoint', str(ckpt), '--data', str(data), '--code-size', '2'])
    out = capsys.readouterr().out
    assert rc == 0 and 'held-out: 48 images' in out and 'accuracy' in out
    rc = cli.report_main(['--checkpoint', str(ckpt), '--data', str(data), '--code-size', '4'])
    assert rc == 2 and 'does not match the requested 4x4' in capsys.readouterr().err
    rc = cli.report_main(['--checkpoint', str(tmp_path / 'none.pt'), '--data', str(data)])
    assert rc == 2 and 'none.pt: file not found' in capsys.readouterr().err


def test_ablation_cli_reports_each_code_size(tmp_path, capsys):
    data = synthetic_set(16, 6).save(tmp_path / 'set.npz')
    rc = cli.ablation_main(['--data', str(data), '--sizes', '2,8', '--epochs', '1',
                            '--out-dir', str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and '2x2 (  4 values)' in out and '8x8 ( 64 values)' in out
    assert (tmp_path / 'encoder_ablation.png').is_file()


def test_train_cli_seed_makes_the_checkpoint_reproducible(tmp_path, capsys):
    """``train_encoder --data .. --epochs N --seed S`` (README: the shipped checkpoint's
    command): the same seed gives the same weights bit for bit, another seed others."""
    import torch
    data = synthetic_set(16, 3).save(tmp_path / 'set.npz')
    weights = {}
    for name, seed in (('a', '0'), ('b', '0'), ('c', '1')):
        assert cli.train_main(['--data', str(data), '--out', str(tmp_path / f'{name}.pt'),
                               '--epochs', '1', '--seed', seed]) == 0
        weights[name] = load_checkpoint(tmp_path / f'{name}.pt', code_size=2)[0].state_dict()
    capsys.readouterr()
    assert all(torch.equal(weights['a'][k], weights['b'][k]) for k in weights['a'])
    assert not all(torch.equal(weights['a'][k], weights['c'][k]) for k in weights['a'])
