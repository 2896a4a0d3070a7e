"""uav_encoder core: model shapes and dtypes, preprocessing, pair encoder, config errors."""
import subprocess
import sys

import numpy as np
import pytest
import torch

from uav_encoder.encoder import PairEncoder
from uav_encoder.model import (accuracy, AutoencoderConfig, ConvAutoencoder, ModelConfigError,
                               rgb_to_gray, to_gray8)
from uav_encoder.synthetic import synthetic_pair, synthetic_set


def test_core_does_not_import_rclpy():
    code = ('import sys\n'
            'import uav_encoder.model, uav_encoder.encoder, uav_encoder.checkpoint\n'
            'import uav_encoder.train, uav_encoder.online, uav_encoder.dataset\n'
            'import uav_encoder.generate, uav_encoder.bagio, uav_encoder.report\n'
            'import uav_encoder.cli, uav_encoder.config, uav_encoder.synthetic\n'
            'assert "rclpy" not in sys.modules, "core imported rclpy"\n')
    subprocess.run([sys.executable, '-c', code], check=True)


@pytest.mark.parametrize('code_size,layers', [(2, 5), (4, 4), (8, 3)])
def test_encoder_halves_down_to_code_size_and_decoder_mirrors(code_size, layers):
    model = ConvAutoencoder(AutoencoderConfig(code_size=code_size))
    x = torch.rand(3, 1, 64, 64)
    sizes = []
    h = x
    for mod in model.encoder:
        h = mod(h)
        if isinstance(mod, torch.nn.Conv2d):
            sizes.append(h.shape[-1])
    assert sizes == [64 >> (i + 1) for i in range(layers)]  # 32, 16, 8, 4, 2 for 2x2
    code = model.encode(x)
    assert code.shape == (3, 1, code_size, code_size) and code.dtype == torch.float32
    assert (code >= 0).all()  # ReLU code
    recon = model.decode(code)
    assert recon.shape == (3, 1, 64, 64) and recon.dtype == torch.float32
    assert ((recon >= 0) & (recon <= 1)).all()


@pytest.mark.parametrize('kwargs,word', [({'code_size': 3}, 'code_size'),
                                         ({'code_size': 64}, 'code_size'),
                                         ({'image_size': 48}, 'image_size'),
                                         ({'channels': (8,)}, 'channels'),
                                         ({'code_channels': 0}, 'code_channels')])
def test_bad_model_config_names_the_field(kwargs, word):
    with pytest.raises(ModelConfigError, match=word):
        AutoencoderConfig(**kwargs)


def test_config_dict_round_trip_and_unknown_key():
    cfg = AutoencoderConfig(code_size=4, channels=(8, 8, 8))
    assert AutoencoderConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ModelConfigError, match='colour'):
        AutoencoderConfig.from_dict({**cfg.to_dict(), 'colour': True})


def test_grayscale_is_bt601_in_unit_range():
    rgb = np.zeros((2, 64, 64, 3), np.uint8)
    rgb[0, ..., 0] = 255  # pure red
    rgb[1] = 255          # white
    gray = rgb_to_gray(rgb)
    assert gray.shape == (2, 64, 64) and gray.dtype == np.float32
    assert abs(gray[0, 0, 0] - 76 / 255) < 1e-6  # round(0.299 * 255) = 76
    assert gray[1].min() == 1.0
    assert to_gray8(rgb[1, ..., 0]).dtype == np.uint8  # grayscale passes through
    with pytest.raises(ValueError, match='uint8'):
        to_gray8(rgb.astype(np.float32))


def test_accuracy_definition():
    a = np.zeros((4, 4), np.float32)
    b = np.full((4, 4), 0.1, np.float32)
    assert accuracy(a, a) == 100.0
    assert accuracy(b, a) == pytest.approx(90.0)  # 100 * (1 - MAE)
    with pytest.raises(ValueError, match='shape'):
        accuracy(a, b[:2])


def test_pair_encoder_matches_model_and_reuses_buffers():
    torch.manual_seed(0)
    model = ConvAutoencoder()
    enc = PairEncoder(model)
    front, floor = synthetic_pair(np.random.default_rng(1))
    codes, losses = enc.encode(front, floor)
    assert codes.shape == (2, 4) and codes.dtype == np.float32
    assert losses.shape == (2,) and losses.dtype == np.float32
    x = torch.from_numpy(to_gray8(np.stack([front, floor]))).float().div(255).unsqueeze(1)
    with torch.no_grad():
        ref_codes = model.encode(x).reshape(2, -1).numpy()
        ref_loss = ((model(x) - x) ** 2).flatten(1).mean(1).numpy()
    np.testing.assert_allclose(codes, ref_codes, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(losses, ref_loss, rtol=1e-5, atol=1e-7)
    codes2, _ = enc.encode(floor, front)
    assert codes2 is codes  # preallocated output buffer, overwritten
    np.testing.assert_allclose(codes2[0], ref_codes[1], rtol=1e-5, atol=1e-6)
    mono = to_gray8(front)
    np.testing.assert_allclose(enc.encode(mono, mono)[0][0], ref_codes[0], rtol=1e-5, atol=1e-6)


def test_pair_encoder_channels_last_matches_the_default_layout_and_converts_in_place():
    """The default (channels-last) PairEncoder gives the default layout's codes and losses to
    float32 rounding (relative 2e-6) on the shipped checkpoint, and converts the model it wraps
    (the online trainer's) in place."""
    import copy
    from uav_encoder.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint
    model = load_checkpoint(DEFAULT_CHECKPOINT)[0]
    plain = PairEncoder(copy.deepcopy(model), channels_last=False)
    fast = PairEncoder(model)
    assert model.decoder[0].weight.is_contiguous(memory_format=torch.channels_last)
    assert plain.model.decoder[0].weight.is_contiguous()
    assert not plain.model.decoder[0].weight.is_contiguous(memory_format=torch.channels_last)
    rng = np.random.default_rng(3)
    for _ in range(20):
        front, floor = synthetic_pair(rng)
        codes, losses = (x.copy() for x in plain.encode(front, floor))
        codes2, losses2 = fast.encode(front, floor)
        np.testing.assert_allclose(codes2, codes, rtol=2e-6, atol=1e-6)
        np.testing.assert_allclose(losses2, losses, rtol=2e-6, atol=1e-7)


def test_pair_encoder_rejects_bad_images():
    enc = PairEncoder(ConvAutoencoder())
    good = np.zeros((64, 64, 3), np.uint8)
    with pytest.raises(ValueError, match=r'image 1: expected shape \(64, 64, 3\)'):
        enc.encode(good, np.zeros((32, 32, 3), np.uint8))
    with pytest.raises(ValueError, match='image 0: expected uint8'):
        enc.encode(good.astype(np.float32), good)


def test_synthetic_set_is_seeded():
    a, b, c = synthetic_set(5, 3), synthetic_set(5, 3), synthetic_set(5, 4)
    assert np.array_equal(a.front, b.front) and np.array_equal(a.floor, b.floor)
    assert not np.array_equal(a.front, c.front)
    assert a.front.shape == (5, 64, 64, 3) and a.front.dtype == np.uint8


def _conv_shapes(model):
    return [(m.__class__.__name__, m.in_channels, m.out_channels, m.kernel_size, m.stride)
            for m in list(model.encoder) + list(model.decoder)
            if isinstance(m, (torch.nn.Conv2d, torch.nn.ConvTranspose2d))]


def test_default_and_shipped_autoencoder_are_the_documented_design():
    """README, "Departures": stride-2 4x4 kernels, 16/32/32/32 channels down to one 2x2 code
    channel and the mirror back, a sigmoid output, the code layer's bias started at +0.5 (all
    four code units alive on fresh images); the shipped checkpoint has the same layers."""
    from uav_encoder.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint
    torch.manual_seed(0)
    fresh = ConvAutoencoder(AutoencoderConfig())
    widths = [1, 16, 32, 32, 32, 1]
    enc = [('Conv2d', widths[i], widths[i + 1], (4, 4), (2, 2)) for i in range(5)]
    dec = [('ConvTranspose2d', widths[i], widths[i - 1], (4, 4), (2, 2)) for i in range(5, 0, -1)]
    assert _conv_shapes(fresh) == enc + dec
    assert isinstance(fresh.decoder[-1], torch.nn.Sigmoid)
    code_layer = [m for m in fresh.encoder if isinstance(m, torch.nn.Conv2d)][-1]
    assert torch.equal(code_layer.bias.detach(), torch.full((1,), 0.5))
    with torch.no_grad():
        codes = fresh.encode(torch.rand(32, 1, 64, 64)).reshape(32, 4)
    assert (codes > 0).any(dim=0).all()        # no dead code unit at the start
    shipped = load_checkpoint(DEFAULT_CHECKPOINT)[0]
    assert _conv_shapes(shipped) == enc + dec
