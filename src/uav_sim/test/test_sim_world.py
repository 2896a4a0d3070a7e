"""Episodes of the sim core: determinism, bad commands, samplers, config checks, pure import."""
import subprocess
import sys

import numpy as np
import pytest

from uav_sim.scene import load_scene, SceneError
from uav_sim.world import InvalidCommand, StartState, World, WorldConfig

START = StartState(position=np.array([0.0, 0.0, 1.7]))


def _run(world, seed, steps=60):
    rng = np.random.default_rng(123)
    states = [world.reset(seed=seed)]
    for _ in range(steps):
        states.append(world.step(rng.uniform(0, 30, 4)))
    return states


def _same(a, b):
    for sa, sb in zip(a, b):
        for key in ('position', 'orientation', 'linear_velocity', 'angular_velocity',
                    'linear_acceleration', 'ranges', 'target'):
            assert np.array_equal(getattr(sa, key), getattr(sb, key)), (sa.step, key)
        assert sa.collision_with == sb.collision_with


def test_same_seed_same_commands_bit_identical():
    cfg = WorldConfig(scenario='SC3', imu_noise_std=0.01)
    a, b = World(cfg, seed=1), World(cfg, seed=2)
    first = _run(a, seed=11)
    _same(first, _run(b, seed=11))            # two worlds in one process, interleaved clients
    _same(first, _run(a, seed=11))            # the same world after more episodes
    other = _run(b, seed=12)
    assert not np.array_equal(first[0].position, other[0].position)
    a.close()
    b.close()


def test_worlds_in_one_process_do_not_interfere():
    cfg = WorldConfig(scenario='SC2')
    alone = World(cfg, seed=0)
    ref = _run(alone, seed=5, steps=30)
    alone.close()
    a, b = World(cfg, seed=0), World(WorldConfig(scenario='SC3', cameras=True), seed=9)
    states = [a.reset(seed=5)]
    b.reset()
    rng = np.random.default_rng(123)
    for _ in range(30):
        states.append(a.step(rng.uniform(0, 30, 4)))
        b.step(np.full(4, 50.0))                  # another client stepped in between
    _same(ref, states)
    assert a.client_id != b.client_id
    a.close()
    b.close()


def test_imu_noise_does_not_change_the_episode_draws():
    quiet, noisy = World(WorldConfig(), seed=4), World(WorldConfig(imu_noise_std=0.1), seed=4)
    for _ in range(3):
        sq, sn = quiet.reset(), noisy.reset()
        np.testing.assert_array_equal(sq.position, sn.position)
    assert not np.array_equal(quiet.step(np.zeros(4)).linear_acceleration,
                              noisy.step(np.zeros(4)).linear_acceleration)
    quiet.close()
    noisy.close()


def test_nan_and_inf_rejected_naming_the_motor_without_advancing():
    w = World(WorldConfig(rangers=False), seed=0)
    s0 = w.reset(start=START)
    with pytest.raises(InvalidCommand, match='motor 2'):
        w.step(np.array([9.0, np.nan, 9.0, 9.0]))
    with pytest.raises(InvalidCommand, match='motor 4'):
        w.step([9.0, 9.0, 9.0, np.inf])
    with pytest.raises(InvalidCommand, match='shape'):
        w.step([9.0, 9.0, 9.0])
    assert w.time_ns == s0.stamp_ns
    s1 = w.step(np.full(4, 9.0))
    assert s1.step == 1 and s1.stamp_ns == s0.stamp_ns + w.dt_ns
    ref = World(WorldConfig(rangers=False), seed=0)
    ref.reset(start=START)
    np.testing.assert_array_equal(ref.step(np.full(4, 9.0)).position, s1.position)
    assert isinstance(InvalidCommand('x'), ValueError)
    w.close()
    ref.close()


def test_out_of_range_clipped_and_counted():
    w = World(WorldConfig(rangers=False), seed=0)
    w.reset(start=START)
    state = w.step(np.array([150.0, -5.0, 50.0, 100.0]))
    np.testing.assert_array_equal(state.last_command, np.array([100, 0, 50, 100], np.float32))
    assert state.clipped_commands == 2
    state = w.step(np.array([101.0, 0.0, 0.0, 0.0]))
    assert state.clipped_commands == 3
    w.close()


def test_discretized_uniform_sc0_uses_the_constants_grid():
    w = World(WorldConfig(scenario='SC0', rangers=False), seed=3)
    xy = set(np.round(np.linspace(-1.5, 1.5, 7), 9))
    z = set(np.round(np.linspace(1.2, 2.2, 11), 9))
    angles = np.linspace(-0.785, 0.785, 11)
    for _ in range(30):
        s = w.reset()
        assert round(s.position[0], 9) in xy and round(s.position[1], 9) in xy
        assert round(s.position[2], 9) in z
        np.testing.assert_array_equal(s.target, [0.0, 0.0, 1.7])
        import pybullet as pb
        rpy = pb.getEulerFromQuaternion(s.orientation)
        assert np.min(np.abs(angles[:, None] - np.array(rpy)[None]), axis=0).max() < 1e-6
        assert np.all(s.linear_velocity == 0) and s.step == 0
    w.close()


def test_uniform_and_fixed_samplers_and_base_targets():
    w = World(WorldConfig(scenario='SC2', rangers=False, sampler='uniform'), seed=3)
    grid = w.scene.start_grid
    bases = {b.name: b.position for b in w.scene.bodies if b.name.startswith('B')}
    for _ in range(20):
        s = w.reset()
        for axis, g in enumerate(grid[:3]):
            assert g.low <= s.position[axis] <= g.high
        assert any(np.allclose(s.target[:2], p[:2]) for p in bases.values())
        assert s.target[2] == pytest.approx(0.3 + 1.0)
        assert not w._overlaps(0.0)                       # starts never overlap an obstacle
    w.close()
    w = World(WorldConfig(scenario='SC1', rangers=False, sampler='fixed'), seed=3)
    s = w.reset()
    np.testing.assert_array_equal(s.position, w.scene.fixed_start[0])
    w.close()


def test_stamps_monotonic_across_episodes_and_scenario_switch():
    w = World(WorldConfig(rangers=False), seed=0)
    stamps = []
    for scenario in ('SC0', 'SC1', 'SC1', 'SC3'):
        s = w.reset(scenario=scenario, start=START)
        assert s.scenario == scenario and w.scenario == scenario
        stamps.append(s.stamp_ns)
        stamps.append(w.step(np.full(4, 9.0)).stamp_ns)
    assert all(b - a == w.dt_ns for a, b in zip(stamps, stamps[1:]))
    assert s.episode_id == 4
    w.close()


def test_flags_inside_arena_and_distance():
    w = World(WorldConfig(rangers=False), seed=0)
    s = w.reset(start=StartState(position=[1.0, 0.0, 1.7]))
    assert s.inside_arena and s.distance_to_target == pytest.approx(1.0)
    s = w.reset(start=StartState(position=[w.arena.xmax + 0.1, 0.0, 1.7]))
    assert not s.inside_arena
    w.close()


def test_config_errors_name_the_numbers():
    with pytest.raises(ValueError, match='physics_hz=250.*control_hz=20'):
        WorldConfig(physics_hz=250)
    with pytest.raises(ValueError, match='control_hz=20.*camera_hz=15'):
        WorldConfig(camera_hz=15)
    with pytest.raises(ValueError, match='sampler'):
        WorldConfig(sampler='gaussian')
    with pytest.raises(SceneError, match='unknown scenario'):
        load_scene('SC9')
    w = World(WorldConfig(rangers=False), seed=0)
    with pytest.raises(ValueError, match='start.position'):
        w.reset(start=StartState(position=[0.0, np.nan, 1.0]))
    with pytest.raises(RuntimeError):
        World(WorldConfig(rangers=False)).step(np.zeros(4))
    w.close()


def test_bad_scene_file_names_key(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('name: bad\nextends: SC0\nbodies:\n  - {name: b, shape: cone, position: '
                    '[0, 0, 0]}\n')
    with pytest.raises(SceneError, match=r'bodies\[\d+\]\.shape'):
        load_scene(str(path))


def test_core_import_does_not_import_rclpy():
    code = ('import sys, uav_sim.world, uav_sim.airframe, uav_sim.scene, uav_common.convert, '
            'uav_common.lockstep; assert "rclpy" not in sys.modules, "rclpy imported"')
    subprocess.run([sys.executable, '-c', code], check=True, timeout=60)


def test_command_delay_holds_the_previous_command_for_part_of_the_step():
    """command_delay_s = 0.025 s at 240 Hz: 6 of the 12 substeps still apply the previous
    command (here the reset's zero), so full thrust gains about half the vertical speed."""
    up = np.full(4, 100.0)
    speeds = {}
    for delay in (0.0, 0.025):
        with World(WorldConfig(rangers=False, command_delay_s=delay), seed=0) as w:
            w.reset(start=START)
            s1 = w.step(up)
            s2 = w.step(up)
            speeds[delay] = (s1.linear_velocity[2], s2.linear_velocity[2])
    g = 9.81
    a_full = (speeds[0.0][1] - speeds[0.0][0]) / 0.05          # full-thrust acceleration
    a_zero = 4 * 0.13894 / 0.10 - g                              # T(0) per rotor, mass 0.1
    expected = 0.025 * a_zero + 0.025 * a_full                   # half a step of each
    assert speeds[0.025][0] == pytest.approx(expected, rel=0.02)
    assert speeds[0.0][0] == pytest.approx(0.05 * a_full, rel=0.02)
    # from the second step on both hold full thrust: the same acceleration
    assert speeds[0.025][1] - speeds[0.025][0] == pytest.approx(speeds[0.0][1] - speeds[0.0][0],
                                                                rel=1e-6)
    with pytest.raises(ValueError, match='command_delay_s'):
        WorldConfig(command_delay_s=0.05)
