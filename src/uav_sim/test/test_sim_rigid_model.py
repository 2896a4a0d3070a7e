"""The rigid model (uav_sim.rigid_model) against the PyBullet world it models."""
import numpy as np
import pytest

from uav_common.convert import quat_to_matrix
from uav_sim.rigid_model import (BatchState, RigidModel, rotation_matrices, StaticObstacles,
                                 StaticRangers)
from uav_sim.sensors import RangerArray
from uav_sim.scene import load_scene
from uav_sim.world import StartState, World, WorldConfig


@pytest.fixture(scope='module')
def world():
    with World(WorldConfig(scenario='SC0')) as w:
        yield w


def test_free_flight_matches_the_world_to_rounding(world):
    """Random commands from tilted, spinning, moving starts high above the floor: position,
    attitude and body rates agree with PyBullet after 1 s (20 control periods)."""
    model = RigidModel(world.airframe)
    rng = np.random.default_rng(3)
    for _ in range(4):
        state = world.reset(start=StartState(
            position=np.array([0.0, 0.0, 20.0]), rpy=rng.uniform(-0.8, 0.8, 3),
            linear_velocity=rng.uniform(-1, 1, 3), angular_velocity=rng.uniform(-1, 1, 3)))
        batch = BatchState.of(state)
        for _ in range(20):
            pwm = rng.uniform(0.0, 60.0, 4)
            state = world.step(pwm)
            model.step(batch, pwm[None])
        assert not state.collision
        np.testing.assert_allclose(batch.position[0], state.position, atol=1e-9)
        assert abs(abs(batch.quaternion[0] @ state.orientation) - 1.0) < 1e-12
        np.testing.assert_allclose(batch.rates[0], state.angular_velocity, atol=1e-9)
        np.testing.assert_allclose(batch.velocity[0],
                                   quat_to_matrix(state.orientation) @ state.linear_velocity,
                                   atol=1e-9)


def test_a_batch_steps_each_vehicle_as_it_would_step_alone(world):
    model = RigidModel(world.airframe)
    rng = np.random.default_rng(4)
    state = world.reset(start=StartState(position=np.array([1.0, 2.0, 5.0]),
                                         rpy=np.array([0.3, -0.2, 0.1])))
    pwm = rng.uniform(0.0, 100.0, (5, 4))
    batch = model.step(BatchState.of(state, 5), pwm)
    for i in range(5):
        alone = model.step(BatchState.of(state), pwm[i:i + 1])
        np.testing.assert_array_equal(alone.position[0], batch.position[i])
    # hover PWM holds a level vehicle still; an out-of-range command is clipped as the world does
    hover = world.airframe.hover_pwm()
    still = model.step(BatchState.of(world.reset(start=StartState(
        position=np.array([0.0, 0.0, 5.0]))), 2), np.array([[hover] * 4, [hover] * 4]))
    np.testing.assert_allclose(still.position, [[0.0, 0.0, 5.0]] * 2, atol=1e-9)
    high = model.step(BatchState.of(state), np.array([[150.0] * 4]))
    capped = model.step(BatchState.of(state), np.array([[100.0] * 4]))
    np.testing.assert_array_equal(high.position, capped.position)


def test_static_obstacles_are_the_scenes_bodies_grown_by_the_clearance():
    """SC1's base B1 (box, top at z 0.3) and corner rod 1 (cylinder r 0.05 at (-3.5, -2.625)),
    the floor from the plane; points outside the grown shapes do not hit."""
    obstacles = StaticObstacles(load_scene('SC1'), clearance=0.2)
    assert obstacles.floor == pytest.approx(0.0)
    points = np.array([[-2.5, 6.3, 0.45],       # 0.15 m above B1's top: within 0.2
                       [-2.5, 6.3, 0.55],       # 0.25 m above: clear
                       [-3.5 + 0.24, -2.625, 2.0],   # 0.24 m from the rod axis: within 0.25
                       [-3.5 + 0.30, -2.625, 2.0],   # 0.30 m: clear
                       [-3.5, -2.625, 3.8],     # above the 3.5 m rod's top by 0.3: clear
                       [1.0, 1.0, 1.5]])
    assert obstacles.hits(points).tolist() == [True, False, True, False, False, False]


@pytest.mark.parametrize('scenario', ['SC1', 'SC2'])
def test_static_rangers_read_what_the_world_reads(scenario):
    """400 random poses over the arena (inside a base and a rod included): the
    analytic rays give PyBullet's readings; the few that differ are grazing rays (PyBullet hits
    a thin rod ~1 mm outside its radius), under 1 % of them and never a reading off by
    more than 5 mm where both see the same surface."""
    import pybullet as pb
    with World(WorldConfig(scenario=scenario, rangers=True)) as world:
        af, cfg = world.airframe, world.config
        rays = RangerArray(pb, world.client_id, af.hull_half_extents, cfg.ray_count,
                           cfg.ranger_fov, cfg.ranger_max_range)
        rng = np.random.default_rng(0)
        position = rng.uniform([-3.5, -2.6, 0.05], [6.3, 7.3, 3.4], size=(400, 3))
        position[0] = [-2.5, 6.3, 0.1]          # inside base B1 (rays from inside see nothing)
        position[1] = [-3.5, -2.625, 1.0]       # inside corner rod 1
        quat = rng.normal(size=(400, 4))
        rot = rotation_matrices(quat / np.linalg.norm(quat, axis=1, keepdims=True))
        mine = StaticRangers(world.scene, af.hull_half_extents, cfg.ray_count, cfg.ranger_fov,
                             cfg.ranger_max_range).read(position, rot)
        theirs = np.array([rays.read(position[i], rot[i]) for i in range(400)])
    assert mine.shape == (400, 10) and np.isfinite(theirs).mean() > 0.2
    both = np.isfinite(mine) & np.isfinite(theirs)
    close = np.abs(np.where(both, mine, 0.0) - np.where(both, theirs, 0.0)) <= 5e-3
    agree = (np.isfinite(mine) == np.isfinite(theirs)) & close
    assert agree.mean() > 0.99, agree.mean()
    np.testing.assert_array_equal(np.isfinite(mine[:2]), np.isfinite(theirs[:2]))


def test_static_rangers_see_the_people_where_the_world_has_them():
    """SC3 after a seeded reset and 30 steps: 300 random poses within 2.5 m of a walking
    person, people given where ``people_phases`` and ``PersonPath.xy`` put them: the analytic
    capsules give PyBullet's readings (the same agreement as the static bodies); without the
    people, the readings that hit one are lost."""
    import pybullet as pb
    from uav_sim.scene import PersonPath
    with World(WorldConfig(scenario='SC3', rangers=True)) as world:
        af, cfg = world.airframe, world.config
        world.reset(seed=5)
        for _ in range(30):
            world.step(np.full(4, 40.0))
        t = 30 / cfg.control_hz
        paths = [PersonPath(spec) for spec in world.scene.people]
        xy = np.array([path.xy(phase + spec.speed * t) for path, spec, phase in
                       zip(paths, world.scene.people, world.people_phases)])
        placed = np.array([pose[1:3] for pose in world.people_poses()])
        np.testing.assert_allclose(xy, placed, atol=1e-9)
        rays = RangerArray(pb, world.client_id, af.hull_half_extents, cfg.ray_count,
                           cfg.ranger_fov, cfg.ranger_max_range)
        rng = np.random.default_rng(1)
        who = rng.integers(len(xy), size=300)
        angle = rng.uniform(0, 2 * np.pi, 300)
        dist = rng.uniform(0.45, 2.5, 300)
        position = np.column_stack([xy[who, 0] + dist * np.cos(angle),
                                    xy[who, 1] + dist * np.sin(angle),
                                    rng.uniform(0.3, 2.2, 300)])
        quat = rng.normal(size=(300, 4))
        rot = rotation_matrices(quat / np.linalg.norm(quat, axis=1, keepdims=True))
        theirs = np.array([rays.read(position[i], rot[i]) for i in range(300)])
        static = StaticRangers(world.scene, af.hull_half_extents, cfg.ray_count,
                               cfg.ranger_fov, cfg.ranger_max_range)
        mine = static.read(position, rot, people=np.broadcast_to(xy, (300,) + xy.shape))
        blind = static.read(position, rot)
    both = np.isfinite(mine) & np.isfinite(theirs)
    close = np.abs(np.where(both, mine, 0.0) - np.where(both, theirs, 0.0)) <= 5e-3
    agree = (np.isfinite(mine) == np.isfinite(theirs)) & close
    assert agree.mean() > 0.99, agree.mean()
    lost = np.isfinite(theirs) & ~np.isfinite(blind)
    assert lost.sum() > 100, lost.sum()
    with pytest.raises(ValueError, match='people: shape'):
        static.read(position, rot, people=xy)
