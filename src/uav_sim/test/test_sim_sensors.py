"""Sensors of the sim core: rangers against a wall, cameras, collisions, SC3 people."""
import numpy as np
import pybullet as pb
import yaml

from uav_sim.world import StartState, World, WorldConfig

WALL_X = 1.5          # wall face [m, world]
HEIGHT = 1.5


def _scene(tmp_path, wall):
    bodies = [{'name': 'floor', 'shape': 'plane', 'half_extents': [10, 10, 0.05],
               'position': [0, 0, -0.05]}]
    if wall:
        bodies.append({'name': 'wall', 'shape': 'box', 'half_extents': [0.05, 2.0, 2.0],
                       'position': [WALL_X + 0.05, 0.0, 2.0], 'color': [0.9, 0.1, 0.1]})
    data = {'name': 'wall' if wall else 'open',
            'flight_limit': dict(xmin=-5, xmax=5, ymin=-5, ymax=5, zmin=0, zmax=4),
            'start_grid': {'x': [0, 0, 1], 'y': [0, 0, 1], 'z': [HEIGHT, HEIGHT, 1],
                           'angles': [0, 0, 1]},
            'fixed_start': {'position': [0, 0, HEIGHT]}, 'target': {'position': [0, 0, HEIGHT]},
            'bodies': bodies}
    path = tmp_path / f'{data["name"]}.yaml'
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_ranger_reads_wall_within_2cm_and_inf_with_nothing(tmp_path):
    w = World(WorldConfig(scenario=_scene(tmp_path, wall=True), ray_count=16), seed=0)
    state = w.reset(start=StartState(position=[0.0, 0.0, HEIGHT]))
    origins = w.rangers.origins
    assert abs(state.ranges[2] - (WALL_X - origins[2, 0])) < 0.02      # 0 deg ranger = front
    assert state.ranges.dtype == np.float32
    assert np.isinf(state.ranges[0])                                    # top: nothing
    assert abs(state.ranges[1] - (HEIGHT + origins[1, 2])) < 0.02        # bottom: the floor
    assert np.all(np.isinf(state.ranges[[4, 5, 6, 7, 8]]))              # left, behind, right
    # yawed +90 deg the wall is on the right: the 270 deg ranger (index 8) reads it
    state = w.reset(start=StartState(position=[0.0, 0.0, HEIGHT], rpy=[0.0, 0.0, np.pi / 2]))
    assert abs(state.ranges[8] - (WALL_X - origins[2, 0])) < 0.02
    assert np.isinf(state.ranges[2])
    w.close()
    w = World(WorldConfig(scenario=_scene(tmp_path, wall=False)), seed=0)
    state = w.reset(start=StartState(position=[0.0, 0.0, HEIGHT]))
    assert np.all(np.isinf(np.delete(state.ranges, 1)))
    w.close()


def test_rangers_off_read_inf_and_cameras_off_give_none():
    w = World(WorldConfig(rangers=False, cameras=False), seed=0)
    state = w.reset(start=StartState(position=[0.0, 0.0, 1.7]))
    assert np.all(np.isinf(state.ranges)) and state.image_front is None
    w.close()


def test_front_camera_changes_with_an_obstacle_in_front(tmp_path):
    images = {}
    for wall in (False, True):
        w = World(WorldConfig(scenario=_scene(tmp_path, wall), cameras=True), seed=0)
        state = w.reset(start=StartState(position=[0.0, 0.0, HEIGHT]))
        assert state.image_front.shape == (64, 64, 3) and state.image_front.dtype == np.uint8
        assert state.image_floor.shape == (64, 64, 3)
        images[wall] = (state.image_front.astype(int), state.image_floor.astype(int))
        w.close()
    front_diff = np.abs(images[True][0] - images[False][0]).mean()
    assert front_diff > 20.0, front_diff
    # the wall is red: the centre of the front image turns red
    centre = images[True][0][24:40, 24:40].mean(axis=(0, 1))
    assert centre[0] > 150 and centre[1] < 80
    # the floor camera looks down, the wall 1.5 m ahead is mostly outside its view
    assert np.abs(images[True][1] - images[False][1]).mean() < front_diff


def test_camera_held_between_renders():
    w = World(WorldConfig(cameras=True, control_hz=20, camera_hz=10), seed=0)
    s0 = w.reset(start=StartState(position=[0.0, 0.0, 1.7]))
    s1 = w.step(np.full(4, 9.0))
    s2 = w.step(np.full(4, 9.0))
    assert s1.image_front is s0.image_front        # held (camera at half the control rate)
    assert s2.image_front is not s0.image_front    # rendered again
    w.close()


def test_flying_into_a_pipe_reports_it():
    w = World(WorldConfig(scenario='SC2', rangers=False), seed=0)
    pipe = next(b for b in w.scene.bodies if b.name == 'pipe_4')
    px, py, _ = pipe.position
    h = w.airframe.hover_pwm()
    state = w.reset(start=StartState(position=[px + 0.7, py, 1.5],
                                     linear_velocity=[-2.0, 0.0, 0.0]))
    assert not state.collision
    for _ in range(20):
        state = w.step(np.full(4, h))
        if state.collision:
            break
    assert state.collision and state.collision_with == 'pipe_4'
    w.close()


def test_falling_to_the_floor_reports_floor():
    w = World(WorldConfig(rangers=False), seed=0)
    w.reset(start=StartState(position=[0.0, 0.0, 0.3]))
    for _ in range(20):
        state = w.step(np.zeros(4))
        if state.collision:
            break
    assert state.collision_with == 'floor'
    w.close()


def _person(w, name):
    uid = next(i for i, n in w.body_names.items() if n == name)
    return uid, np.array(pb.getBasePositionAndOrientation(uid, physicsClientId=w.client_id)[0])


def test_sc3_people_move_and_rangers_see_them():
    w = World(WorldConfig(scenario='SC3'), seed=0)
    far = StartState(position=[-3.0, 6.8, 2.5])
    w.reset(seed=5, start=far)
    uid, p0 = _person(w, 'person_3')
    for _ in range(10):
        w.step(np.full(4, w.airframe.hover_pwm()))
    _, p1 = _person(w, 'person_3')
    spec = next(p for p in w.scene.people if p.name == 'person_3')
    moved = np.linalg.norm(p1[:2] - p0[:2])
    assert 0.3 * spec.speed * 0.5 < moved <= spec.speed * 0.5 + 1e-9   # 10 steps = 0.5 s
    # same seed, same draws: the person is at p0 again; put the vehicle 1 m in +x of them
    state = w.reset(seed=5, start=StartState(position=[p0[0] + 1.0, p0[1], 1.2]))
    _, again = _person(w, 'person_3')
    np.testing.assert_array_equal(again, p0)
    behind = 6                                        # 180 deg ranger looks at -x
    assert w.rangers.hit_ids[behind] == uid
    expected = 1.0 - spec.radius - abs(w.rangers.origins[behind, 0])
    assert abs(state.ranges[behind] - expected) < 0.03
    w.close()


def test_people_deterministic_from_seed():
    a = World(WorldConfig(scenario='SC3', rangers=False), seed=0)
    b = World(WorldConfig(scenario='SC3', rangers=False), seed=1)
    a.reset(seed=7)
    b.reset(seed=7)
    for name in ('person_1', 'person_6'):
        np.testing.assert_array_equal(_person(a, name)[1], _person(b, name)[1])
    b.reset(seed=8)
    assert not np.array_equal(_person(a, 'person_1')[1], _person(b, 'person_1')[1])
    a.close()
    b.close()


def test_sc3_start_never_overlaps_a_person_and_depends_on_its_seed_alone():
    """The people take their step-0 poses before the start is drawn: of the SC3 test seeds,
    7 and 103 drew starts inside a person where the people still stood at the previous
    episode's end, and 32, 43, 49, 63 drew other starts after another episode than in a
    fresh world. Now no start touches a person, and each start is its seed's alone."""
    seeds = (7, 32, 43, 49, 63, 103)
    w = World(WorldConfig(scenario='SC3', rangers=False), seed=0)
    people = [uid for uid, name in w.body_names.items() if name.startswith('person_')]
    after = {}
    for seed in seeds:
        state = w.reset(seed=seed)
        after[seed] = state.position.copy()
        for uid in people:
            assert not pb.getClosestPoints(w.vehicle_id, uid, 0.05,
                                           physicsClientId=w.client_id), (seed, uid)
        for _ in range(50):
            w.step(np.full(4, 50.0))
    w.close()
    for seed in seeds:
        fresh = World(WorldConfig(scenario='SC3', rangers=False), seed=0)
        np.testing.assert_array_equal(fresh.reset(seed=seed).position, after[seed])
        fresh.close()
