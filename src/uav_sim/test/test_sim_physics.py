"""Sim core physics: hover, free fall (eq. 4.1), yaw/roll/pitch signs (REP 103), airframes."""
import numpy as np
import pytest

from uav_sim.airframe import AirframeError, GRAVITY, load_airframe, parse_airframe
from uav_sim.world import StartState, World, WorldConfig

START = StartState(position=np.array([0.0, 0.0, 1.7]))


@pytest.fixture
def world():
    w = World(WorldConfig(scenario='SC0', rangers=False), seed=0)
    yield w
    w.close()


def test_hover_pwm_of_each_airframe():
    thesis = load_airframe('thesis')
    ardrone = load_airframe('ardrone2')
    assert thesis.mass == 0.10
    assert thesis.hover_pwm() == pytest.approx(9.008, abs=1e-3)
    assert ardrone.hover_pwm() == pytest.approx(54.79, abs=0.05)
    for frame in (thesis, ardrone):
        assert 4 * frame.thrust(frame.hover_pwm()) == pytest.approx(frame.mass * GRAVITY)


def test_thrust_curve_is_eq_4_1():
    frame = load_airframe('thesis')
    assert frame.thrust(0.0) == pytest.approx(0.13894)
    assert frame.thrust(100.0) == pytest.approx(1.5618 + 1.0395 + 0.13894)
    np.testing.assert_allclose(frame.thrust(np.array([0.0, 50.0])),
                               [0.13894, 1.5618e-4 * 2500 + 1.0395e-2 * 50 + 0.13894])


@pytest.mark.parametrize('name', ['thesis', 'ardrone2'])
def test_hover_gives_zero_vertical_acceleration(name):
    w = World(WorldConfig(airframe=name, rangers=False), seed=0)
    w.reset(start=START)
    hover = np.full(4, w.airframe.hover_pwm())
    for _ in range(20):
        state = w.step(hover)
    assert abs(state.linear_acceleration[2] - GRAVITY) < 1e-6   # specific force = g, a = 0
    assert abs(state.linear_velocity[2]) < 1e-6
    assert abs(state.position[2] - 1.7) < 1e-6
    np.testing.assert_allclose(state.angular_velocity, 0.0, atol=1e-9)
    w.close()


def test_motors_at_zero_fall_as_eq_4_1_predicts(world):
    world.reset(start=START)
    frame = world.airframe
    expected = 4 * frame.thrust(0.0) / frame.mass - GRAVITY       # -4.252 m/s^2
    state = world.step(np.zeros(4))
    assert state.linear_velocity[2] == pytest.approx(expected * world.dt, rel=1e-9)
    state = world.step(np.zeros(4))
    assert state.linear_velocity[2] == pytest.approx(expected * 2 * world.dt, rel=1e-9)
    # the IMU reads the specific force: thrust / m along body +z
    assert state.linear_acceleration[2] == pytest.approx(4 * frame.thrust(0.0) / frame.mass,
                                                         rel=1e-6)


def test_raising_motors_1_and_3_yaws_clockwise(world):
    world.reset(start=START)
    h = world.airframe.hover_pwm()
    state = world.step(np.array([h + 2, h, h + 2, h]))
    frame = world.airframe
    # reaction torques -0.001 pwm for motors 1 and 3 (MotorCommand.msg): net -0.004 N m
    expected = -2 * 2 * frame.yaw_torque_coeff / frame.inertia[2] * world.dt
    assert state.angular_velocity[2] == pytest.approx(expected, rel=1e-6)
    assert abs(state.angular_velocity[0]) < 1e-9 and abs(state.angular_velocity[1]) < 1e-9


def _tilt(world, pwm, steps=6):
    world.reset(start=START)
    for _ in range(steps):
        state = world.step(pwm)
    # roll, pitch from the quaternion (x, y, z, w)
    x, y, z, w = state.orientation
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    return state, roll, pitch


def test_left_side_up_rolls_positive_and_drifts_right(world):
    h = world.airframe.hover_pwm()
    state, roll, pitch = _tilt(world, np.array([h + 1, h, h, h + 1]))   # motors 1, 4 = left
    assert state.angular_velocity[0] > 0.1 and roll > 0.01   # REP 103: +roll lifts +y side
    assert abs(pitch) < 1e-6
    assert state.position[1] < 0.0                           # thrust tilts toward -y


def test_front_up_pitches_negative_and_rear_up_positive(world):
    h = world.airframe.hover_pwm()
    state, roll, pitch = _tilt(world, np.array([h + 1, h + 1, h, h]))   # 1, 2 = front
    assert state.angular_velocity[1] < -0.1 and pitch < -0.01  # nose up = negative pitch
    assert abs(roll) < 1e-6 and state.position[0] < 0.0
    state, roll, pitch = _tilt(world, np.array([h, h, h + 1, h + 1]))   # 3, 4 = rear
    assert state.angular_velocity[1] > 0.1 and pitch > 0.01
    assert state.position[0] > 0.0


def test_motor_lag_delays_thrust():
    w = World(WorldConfig(rangers=False, motor_lag=True), seed=0)
    w.reset(start=START)
    state = w.step(np.full(4, 100.0))
    frame = w.airframe
    full = 4 * frame.thrust(100.0) / frame.mass
    assert 4 * frame.thrust(0.0) / frame.mass < state.linear_acceleration[2] < full
    np.testing.assert_array_equal(state.last_command, np.full(4, 100.0, dtype=np.float32))
    w.close()


def test_bad_airframe_names_the_key(tmp_path):
    data = dict(mass=0.1, inertia=[1e-3, 1e-3], arm_length=0.1, thrust_coeffs=[0, 1, 0],
                yaw_torque_coeff=0.001, yaw_signs=[-1, 1, -1, 1], motor_time_constant=0,
                hull_half_extents=[0.1, 0.1, 0.02])
    with pytest.raises(AirframeError, match='inertia'):
        parse_airframe(data, 'x.yaml')
    data['inertia'] = [1e-3, 1e-3, 1e-3]
    data['masss'] = 1
    with pytest.raises(AirframeError, match='masss'):
        parse_airframe(data, 'x.yaml')
    with pytest.raises(AirframeError, match='unknown airframe'):
        load_airframe('no_such_frame')
