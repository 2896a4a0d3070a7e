"""Encoder checkpoints: round trip, shipped default, and the errors of bad files."""
import pickle

import numpy as np
import pytest
import torch

from uav_encoder.checkpoint import (CheckpointError, CheckpointNotFoundError,
                                    CodeSizeMismatchError, DEFAULT_CHECKPOINT, load_checkpoint,
                                    read_checkpoint, save_checkpoint)
from uav_encoder.encoder import PairEncoder
from uav_encoder.model import AutoencoderConfig, ConvAutoencoder
from uav_encoder.synthetic import synthetic_pair
from uav_encoder.train import new_model


def _model(code_size=2, seed=0):
    return new_model(AutoencoderConfig(code_size=code_size), seed)


def test_round_trip_gives_identical_codes(tmp_path):
    model = _model(seed=3)
    path = save_checkpoint(tmp_path / 'enc.pt', model, {'note': 'test'})
    loaded, meta = load_checkpoint(path)
    assert meta['code_size'] == 2 and meta['image_size'] == 64 and meta['format_version'] == 1
    assert meta['training'] == {'note': 'test'}
    assert not loaded.training
    front, floor = synthetic_pair(np.random.default_rng(0))
    a_codes, a_loss = (x.copy() for x in PairEncoder(model).encode(front, floor))
    b_codes, b_loss = PairEncoder(loaded).encode(front, floor)
    assert np.array_equal(a_codes, b_codes) and np.array_equal(a_loss, b_loss)


def test_missing_file_is_named(tmp_path):
    path = tmp_path / 'nope.pt'
    with pytest.raises(CheckpointNotFoundError, match='nope.pt: file not found'):
        load_checkpoint(path)
    with pytest.raises(FileNotFoundError):
        load_checkpoint(path)


def test_truncated_file_is_refused(tmp_path):
    path = save_checkpoint(tmp_path / 'enc.pt', _model())
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])
    with pytest.raises(CheckpointError, match=r'enc\.pt: not a readable uav_encoder checkpoint'):
        load_checkpoint(path)


class _Evil:
    def __reduce__(self):
        return (print, ('unpickled arbitrary code',))


@pytest.mark.filterwarnings('ignore:Detected pickle protocol')
def test_foreign_pickle_is_not_unpickled(tmp_path, capsys):
    path = tmp_path / 'evil.pt'
    torch.save({'format': 'uav_encoder/autoencoder', 'payload': _Evil()}, path)
    with pytest.raises(CheckpointError, match='evil.pt'):
        load_checkpoint(path)
    assert 'unpickled arbitrary code' not in capsys.readouterr().out
    raw = tmp_path / 'raw.pkl'
    raw.write_bytes(pickle.dumps(_Evil()))
    with pytest.raises(CheckpointError, match='raw.pkl'):
        load_checkpoint(raw)
    assert 'unpickled arbitrary code' not in capsys.readouterr().out


def test_foreign_torch_file_is_refused(tmp_path):
    path = tmp_path / 'actor.pt'
    torch.save({'actor': torch.nn.Linear(2, 2).state_dict()}, path)
    with pytest.raises(CheckpointError, match=r"actor\.pt: foreign file \(format None"):
        load_checkpoint(path)
    text = tmp_path / 'notes.pt'
    text.write_text('hello')
    with pytest.raises(CheckpointError, match='notes.pt'):
        load_checkpoint(text)


def test_code_size_mismatch_is_refused(tmp_path):
    path = save_checkpoint(tmp_path / 'enc4.pt', _model(code_size=4))
    with pytest.raises(CodeSizeMismatchError, match=r'code size 4x4 does not match the '
                                                    r'requested 2x2'):
        load_checkpoint(path, code_size=2)
    model, meta = load_checkpoint(path, code_size=4)
    assert model.config.code_size == 4 and meta['code_size'] == 4


def test_weights_that_do_not_fit_the_config_are_refused(tmp_path):
    path = save_checkpoint(tmp_path / 'enc.pt', _model())
    blob = torch.load(path, weights_only=True)
    blob['state_dict'] = ConvAutoencoder(AutoencoderConfig(code_size=4)).state_dict()
    torch.save(blob, path)
    with pytest.raises(CheckpointError, match='weights do not fit'):
        load_checkpoint(path)


def test_shipped_default_checkpoint_loads_small_and_2x2():
    assert DEFAULT_CHECKPOINT.is_file(), f'{DEFAULT_CHECKPOINT} is not shipped'
    assert DEFAULT_CHECKPOINT.stat().st_size < 500_000
    _, meta = read_checkpoint(DEFAULT_CHECKPOINT)
    model, _ = load_checkpoint(DEFAULT_CHECKPOINT, code_size=2)
    assert meta['code_size'] == 2 and model.config.image_size == 64


def test_the_shipped_encoders_model_card_gives_its_held_out_figures(tmp_path, capsys):
    """The card beside the shipped checkpoint: its training metadata, and the held-out row
    that ``generate_images --seed 1 --episodes-per-scenario 25`` + ``encoder_report`` give."""
    import json
    import re
    from uav_encoder import cli
    from uav_encoder.checkpoint import DEFAULT_CHECKPOINT
    card = DEFAULT_CHECKPOINT.with_suffix('.md').read_text()
    meta = json.loads(torch.load(DEFAULT_CHECKPOINT, weights_only=True)['metadata'])
    history = meta['training']['history']
    assert f"{history['config']['epochs']} epochs" in card and \
        f"{history['train_images']:,} training and {history['val_images']} validation" in card
    assert f"accuracy {meta['training']['validation']['accuracy']:.2f} %" in card
    data = tmp_path / 'test.npz'
    assert cli.generate_main(['--out', str(data), '--seed', '1',
                              '--episodes-per-scenario', '25']) == 0
    capsys.readouterr()
    assert cli.report_main(['--data', str(data), '--out-dir', str(tmp_path / 'rep')]) == 0
    out = capsys.readouterr().out
    measured = re.search(r'held-out: (\d+) images, MSE ([\d.]+), accuracy ([\d.]+) %', out)
    row = re.search(r'^\| all \| (\d+) \| ([\d.]+) % \| [\d.]+ % \| ([\d.]+) \|', card, re.M)
    assert measured and row, out
    assert int(measured.group(1)) == 2 * int(row.group(1))
    assert measured.group(3) == row.group(2) and measured.group(2) == row.group(3)
