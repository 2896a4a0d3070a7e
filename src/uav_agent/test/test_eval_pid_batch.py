"""BatchPidController: the cascaded PID for N vehicles, step for step the scalar controller."""
import numpy as np
import pytest

from uav_agent.evaluation.pid import BatchPidController, PidConfig, PidController
from uav_sim.airframe import load_airframe
from uav_sim.rigid_model import BatchState
from uav_sim.world import StartState, World, WorldConfig


def test_batch_pid_flies_as_the_scalar_pid_along_pybullet_flights():
    """Tilted starts in SC1 with far targets (saturated loops, the recovery cut, the mixer's
    boost): every command of a 60-step flight agrees with the scalar controller's (float32)."""
    with World(WorldConfig(scenario='SC1')) as world:
        rng = np.random.default_rng(5)
        config = PidConfig(kd_vel_xy=0.2)
        worst = 0.0
        for _ in range(4):
            state = world.reset(start=StartState(
                position=np.array([1.0, 2.0, 2.0]), rpy=rng.uniform(-0.8, 0.8, 3),
                angular_velocity=rng.uniform(-1, 1, 3)),
                target=np.array([1.0, 2.0, 2.0]) + rng.uniform(-4, 4, 3) * [1, 1, 0.2])
            scalar = PidController(world.airframe, world.dt, config)
            batch = BatchPidController(world.airframe, world.dt, 1, config)
            for _ in range(60):
                b = BatchState.of(state)
                pwm = scalar.act(state).astype(np.float64)
                got = batch.act(b.position, b.quaternion, b.velocity, b.rates, state.target)
                worst = max(worst, float(np.abs(got[0] - pwm).max()))
                state = world.step(pwm)
        assert worst < 1e-5          # float32 rounding of PWM <= 100: 6e-6


def test_batch_rows_are_independent_and_reset_clears_their_integrators():
    airframe = load_airframe('thesis')
    rng = np.random.default_rng(6)
    n = 6
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    pos, vel, rates = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    target = rng.normal(size=(n, 3))
    together = BatchPidController(airframe, 0.05, n)
    alone = [BatchPidController(airframe, 0.05, 1) for _ in range(n)]
    for _ in range(3):
        out = together.act(pos, quat, vel, rates, target)
        for i in range(n):
            np.testing.assert_allclose(
                out[i], alone[i].act(pos[i:i + 1], quat[i:i + 1], vel[i:i + 1],
                                     rates[i:i + 1], target[i:i + 1])[0], atol=1e-12)
        vel = vel + 0.1
    assert together.integral.any()
    together.reset()
    assert not together.integral.any() and together.n == n
    with pytest.raises(ValueError, match='holds 6 vehicles, got 2 states'):
        together.act(pos[:2], quat[:2], vel[:2], rates[:2], target[:2])
