"""The open-loop recovery search in the rigid model (uav_agent.evaluation.recovery)."""
import dataclasses

import numpy as np

from uav_agent.evaluation import protocol
from uav_agent.evaluation.pid import BatchPidController
from uav_agent.evaluation.recovery import model_ends, OpenLoopThen, search_recovery_model
from uav_agent.task import TaskConfig
from uav_sim.rigid_model import BatchState, RigidModel, StaticObstacles
from uav_sim.scene import load_scene
from uav_sim.world import World, WorldConfig


def test_model_ends_names_what_the_task_would_end_on():
    with World(WorldConfig(scenario='SC1')) as world:
        model = RigidModel(world.airframe)
        obstacles = StaticObstacles(load_scene('SC1'), 0.2)
        state = BatchState.of(world.reset(), 6)
        state.position[:] = [[1.0, 1.0, 1.5], [7.0, 1.0, 1.5], [1.0, 1.0, 0.01],
                             [-2.5, 6.3, 0.4], [1.0, 1.0, 1.5], [np.nan, 1.0, 1.5]]
        target = np.array([[1.0, 1.0, 1.5]] * 6)
        target[4] = [1.0, 30.0, 1.5]            # 28.5 m away: beyond max_distance
        ends = model_ends(model, state, target, world.arena, 19.5, obstacles)
        assert ends.tolist() == [False, True, True, True, True, True]
        # without obstacles the base B1 is not seen, the floor at z = 0 still is
        assert model_ends(model, state, target, world.arena, 19.5)[2:4].tolist() == [True, False]


def test_a_plan_found_in_the_model_flies_the_same_in_pybullet():
    """Two starts searched as one batch, one tilted in the open, one inverted 0.1 m from the
    flight limit: each plan's model cost is what PyBullet makes of it (the PID flying on, 80
    steps scored): the first survives at the distance the model says, the second ends at the
    step the model says."""
    with World(WorldConfig(scenario='SC1')) as world:
        task = dataclasses.replace(TaskConfig(), max_steps=80)
        specs = [protocol.EpisodeSpec(label=f's{i}', seed=i, start=(p, rpy), target=p)
                 for i, (p, rpy) in enumerate((([1.0, 2.0, 1.8], [0.6, -0.5, 0.0]),
                                               ([6.25, 2.0, 1.8], [2.8, 0.0, 0.0])))]
        from uav_agent.loop import start_state
        states = [world.reset(seed=s.seed, start=start_state(s.start), target=s.target)
                  for s in specs]
        starts = BatchState.stack(states)
        model = RigidModel(world.airframe)
        pid = BatchPidController(world.airframe, world.dt, 1)
        plans, costs = search_recovery_model(
            model, pid, starts, np.array([s.target for s in specs]), world.arena,
            np.random.default_rng(0), iterations=3, horizon=6, samples=24,
            obstacles=StaticObstacles(load_scene('SC1'), 0.3))
        assert plans.shape == (2, 6, 4) and plans.min() >= 0.0 and plans.max() <= 100.0
        assert costs[0] < 0.5 and costs[1] > 500
        fly_on = protocol.PidPolicy(world.airframe, world.dt)
        for spec, plan, cost in zip(specs, plans, costs):
            traj = protocol.run_in_process(OpenLoopThen(plan, fly_on), [spec], world, task)[0]
            if cost < 500:
                assert traj.end_reason == 'time_limit'
                assert abs(np.linalg.norm(traj.position[-1] - np.asarray(spec.target))
                           - cost) < 1e-5
            else:
                assert traj.end_reason != 'time_limit' and cost == 1000 - 10 * traj.steps
