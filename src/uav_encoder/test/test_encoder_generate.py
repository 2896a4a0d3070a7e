"""Image-set generation from the sim core (real PyBullet world with cameras)."""
import numpy as np

from uav_encoder import cli
from uav_encoder.dataset import ImageSet
from uav_encoder.generate import GenerateConfig, generate_images

SMALL = GenerateConfig(episodes_per_scenario=1, frames_per_episode=2, steps_between_frames=2)


def test_generated_set_is_labelled_and_seeded():
    a = generate_images(SMALL, seed=11)
    b = generate_images(SMALL, seed=11)
    c = generate_images(SMALL, seed=12)
    assert a.front.shape[1:] == (64, 64, 3) and a.front.dtype == np.uint8
    assert set(a.scenario.tolist()) <= {'SC0', 'SC1', 'SC2', 'SC3'}
    assert np.array_equal(a.front, b.front) and np.array_equal(a.floor, b.floor)
    assert np.array_equal(a.position, b.position)
    assert not np.array_equal(a.position, c.position)
    assert np.all(np.isfinite(a.position)) and np.allclose(np.linalg.norm(a.orientation,
                                                                          axis=1), 1.0)
    assert np.all(np.diff(a.stamp_ns) > 0)  # sim time never repeats
    # images change with the pose: no two samples of different episodes look alike
    assert len({img.tobytes() for img in a.front}) == len(a)
    assert a.metadata['seed'] == 11 and a.metadata['generate_config']['frames_per_episode'] == 2


def test_generate_cli_writes_a_loadable_set(tmp_path, capsys):
    out = tmp_path / 'set.npz'
    rc = cli.generate_main(['--out', str(out), '--seed', '0', '--scenarios', 'SC0,SC3',
                            '--episodes-per-scenario', '1', '--frames-per-episode', '2',
                            '--steps-between-frames', '1'])
    assert rc == 0
    images = ImageSet.load(out)
    assert set(images.scenario.tolist()) <= {'SC0', 'SC3'} and len(images) >= 1
    assert f'to {out}' in capsys.readouterr().out
    rc = cli.generate_main(['--out', str(out), '--steps-between-frames', '0'])
    assert rc == 2 and 'steps_between_frames must be >= 1' in capsys.readouterr().err
