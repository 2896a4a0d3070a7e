"""The differentiable rigid model and the observation it feeds an actor (uav_agent.apg)."""
import numpy as np
import pytest
import torch

from uav_agent.action import PwmMap, PwmMapConfig
from uav_agent.apg import (ApgConfig, clearance, rescue, rollout_loss, Starts,
                           TorchObservation, TorchObstacles, TorchPeople, TorchRigidModel)
from uav_agent.errors import AgentConfigError
from uav_agent.observation import ObservationBuilder, ObservationConfig, SLICES
from uav_agent.sac import Actor
from uav_agent.task import TaskConfig
from uav_sim.rigid_model import BatchState, RigidModel, StaticObstacles
from uav_sim.scene import load_scene
from uav_sim.world import StartState, World, WorldConfig


def _tensors(state):
    return [torch.tensor(getattr(state, f)) for f in
            ('position', 'quaternion', 'velocity', 'rates')]


def _flying_out():
    """SC1's airframe, limit, hover map and layout; a bias-only actor at zero (hover PWM); one
    vehicle 0.1 m inside the +x face flying out at 1 m/s."""
    with World(WorldConfig(scenario='SC1')) as world:
        airframe, bounds = world.airframe, world.arena
    pwm_map = PwmMap(PwmMapConfig('hover', hover_max_pwm=60.0), airframe.hover_pwm())
    config = ObservationConfig(stage='SC1', position_clip=2.5)
    actor = Actor(54, 4, (8,), 'tanh', generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        for param in actor.parameters():
            param.zero_()
    starts = Starts(torch.tensor([[bounds.xmax - 0.1, 2.0, 1.5]]), torch.tensor([[0., 0, 0, 1]]),
                    torch.tensor([[1.0, 0.0, 0.0]]), torch.zeros(1, 3),
                    torch.tensor([[2.0, 2.0, 1.5]]), torch.zeros(1, 4),
                    torch.full((1, 10), float('inf')))
    return airframe, bounds, pwm_map, config, actor, starts


def test_the_torch_model_is_the_numpy_model():
    """float64, 20 periods of random commands from tilted, spinning starts: equal to 1e-10."""
    with World(WorldConfig(scenario='SC1')) as world:
        rng = np.random.default_rng(3)
        state = BatchState.of(world.reset(seed=1), 8)
        state.quaternion[:] = rng.normal(size=(8, 4))
        state.quaternion /= np.linalg.norm(state.quaternion, axis=1, keepdims=True)
        state.velocity[:] = rng.normal(size=(8, 3))
        state.rates[:] = rng.normal(size=(8, 3)) * 3
        state.rates[0] = 0.0                         # the zero-angle turn is smooth too
        ref = RigidModel(world.airframe)
        model = TorchRigidModel(world.airframe, dtype=torch.float64)
        p, q, v, w = _tensors(state)
        for _ in range(20):
            pwm = rng.uniform(0, 100, size=(8, 4))
            ref.step(state, pwm)
            p, q, v, w = model.step(p, q, v, w, torch.as_tensor(pwm))
        for mine, theirs in zip((p, q, v, w), _tensors(state)):
            assert torch.allclose(mine, theirs, atol=1e-10, rtol=0)


@pytest.mark.parametrize('config', [
    ObservationConfig(stage='SC1', position_clip=2.5),
    ObservationConfig(stage='SC3', velocity_frame='body', position_knee=0.3,
                      ranger_encoding='range'),
    ObservationConfig(stage='SC0', position_scale=2.0)])
def test_the_observation_is_the_builders_on_world_states(config):
    """Stage layouts (clipped or logarithmic error, rangers either encoding, limit flag,
    travelled path, absolute position, world or body velocity) on PyBullet states after random
    commands, the rangers read by the world: equal to float32 rounding."""
    with World(WorldConfig(scenario='SC1', rangers=True)) as world:
        pwm_map = PwmMap(PwmMapConfig('hover', hover_max_pwm=60.0), world.airframe.hover_pwm())
        builder = ObservationBuilder(config, pwm_map)
        observe = TorchObservation(config)
        rng = np.random.default_rng(0)
        state = world.reset(seed=4, start=StartState(np.array([5.9, 6.9, 0.6]),
                                                     np.array([0.3, -0.2, 0.5]), np.zeros(3),
                                                     np.zeros(3)))
        builder.reset(state)
        path = 0.0
        last = state.position.copy()
        for _ in range(6):
            path += float(np.linalg.norm(state.position - last))
            last = state.position.copy()
            want = builder.build(state)
            b = BatchState.of(state)
            got = observe(*(torch.as_tensor(x, dtype=torch.float32) for x in
                            (b.position, b.quaternion, b.velocity, b.rates)),
                          torch.as_tensor(state.target[None], dtype=torch.float32),
                          torch.as_tensor(pwm_map.to_action(state.last_command)[None]),
                          torch.as_tensor(state.ranges[None]),
                          torch.tensor([float(state.inside_arena)]),
                          torch.tensor([path], dtype=torch.float32))
            assert np.isfinite(state.ranges).any()      # a rod or a base is within 3 m
            np.testing.assert_allclose(got[0].numpy(), want, atol=2e-6)
            state = world.step(rng.uniform(5, 20, size=4).astype(np.float32))


def test_the_float32_model_stays_near_the_numpy_model():
    """The training dtype: after 1 s of random commands from tilted starts within 1e-3 m."""
    with World(WorldConfig(scenario='SC1')) as world:
        rng = np.random.default_rng(5)
        state = BatchState.of(world.reset(seed=2), 16)
        state.quaternion[:] = rng.normal(size=(16, 4))
        state.quaternion /= np.linalg.norm(state.quaternion, axis=1, keepdims=True)
        ref = RigidModel(world.airframe)
        model = TorchRigidModel(world.airframe)
        p, q, v, w = (t.float() for t in _tensors(state))
        for _ in range(20):
            pwm = rng.uniform(0, 60, size=(16, 4))
            ref.step(state, pwm)
            p, q, v, w = model.step(p, q, v, w, torch.as_tensor(pwm, dtype=torch.float32))
        assert np.abs(p.double().numpy() - state.position).max() < 1e-3


def test_a_rollout_earns_nothing_after_the_step_that_ends_it():
    """The vehicle that flies out of the limit within 8 steps: its loss x horizon is the same
    flown 8 or 16 steps (no lookahead), and the rangers callable is used."""
    airframe, bounds, pwm_map, config, actor, starts = _flying_out()
    calls = []

    def rangers(p, rot):
        calls.append(len(p))
        return np.full((len(p), 10), np.inf, dtype=np.float32)
    task = TaskConfig(distance_clip=2.5, terminal_penalty=100.0)
    totals = []
    for horizon in (8, 16):
        loss, ended, _ = rollout_loss(actor, TorchRigidModel(airframe), TorchObservation(config),
                                      pwm_map, task, bounds, starts,
                                      ApgConfig(horizon=horizon, lookahead_s=0.0),
                                      rangers=rangers)
        assert ended.tolist() == [True]
        totals.append(loss.item() * horizon)
    assert totals[0] == pytest.approx(totals[1], rel=1e-6)
    assert calls == [1] * 24
    with pytest.raises(AgentConfigError, match="mode 'original'"):
        rollout_loss(actor, TorchRigidModel(airframe), TorchObservation(config),
                     PwmMap(PwmMapConfig('original')), task, bounds, starts, ApgConfig())


def test_stages_with_camera_codes_are_refused():
    with pytest.raises(AgentConfigError, match='camera codes'):
        TorchObservation(ObservationConfig(stage='SC2'))


def test_the_obstacles_clearance_agrees_with_the_shape_test():
    """Signed clearance < 0 exactly where StaticObstacles.hits says inside (random points)."""
    scene = load_scene('SC1')
    rng = np.random.default_rng(1)
    points = np.concatenate([rng.uniform([-4, -3, 0], [7, 8, 3.5], size=(4000, 3)),
                             rng.normal([-2.5, 6.3, 0.2], 0.4, size=(1000, 3)),
                             rng.normal([6.35, 7.375, 1.0], 0.3, size=(1000, 3))])
    c = TorchObstacles(scene, 0.3)(torch.as_tensor(points, dtype=torch.float32)).numpy()
    hits = StaticObstacles(scene, 0.3).hits(points)
    near = np.abs(c) < 1e-4                             # on a surface: either answer
    assert hits.sum() > 100
    # the shape test grows boxes by the clearance per axis (corners squared off): a point
    # inside the rounded grown box is inside the squared one too, and a point inside the
    # squared one is at most sqrt(3) x the clearance from the body
    assert not ((c < 0) & ~hits & ~near).any()
    assert ((c >= 0) & hits).any()
    assert c[hits].max() <= 0.3 * (np.sqrt(3.0) - 1.0) + 1e-4


def test_the_loss_gradient_pushes_a_vehicle_away_from_the_flight_limit():
    """One vehicle 0.1 m inside the +x face flying out at 1 m/s under a bias-only actor: the
    loss's gradient on the output biases is non-zero, and one step against it lowers the
    loss."""
    airframe, bounds, pwm_map, config, actor, starts = _flying_out()
    model = TorchRigidModel(airframe)
    cfg = ApgConfig(horizon=8)
    task = TaskConfig(distance_clip=2.5, terminal_penalty=100.0)
    loss, ended, closest = rollout_loss(actor, model, TorchObservation(config), pwm_map, task,
                                        bounds, starts, cfg)
    assert ended.tolist() == [True]                   # flies out within 0.4 s at hover thrust
    assert -0.1 < closest.item() < 0.0                # its clearance at the crossing step
    loss.backward()
    grad = actor.mu.bias.grad.clone()
    assert grad.abs().sum() > 0
    with torch.no_grad():
        actor.mu.bias -= 0.5 * grad / grad.norm()
    loss2, _, _ = rollout_loss(actor, model, TorchObservation(config), pwm_map, task, bounds,
                               starts, cfg)
    assert loss2 < loss


def test_clearance_counts_the_hull_below_the_floor():
    p = torch.tensor([[1.0, 1.0, 0.03], [1.0, 1.0, 1.0]])
    q = torch.tensor([[0., 0, 0, 1]] * 2)
    with World(WorldConfig(scenario='SC1')) as world:
        c = clearance(p, q, world.arena, world.airframe.hull_half_extents)
    assert c[0] < 0 < c[1]


@pytest.mark.parametrize('config', [PwmMapConfig('hover', hover_max_pwm=60.0),
                                    PwmMapConfig('hover', hover_max_pwm=60.0, boost_from=0.9),
                                    PwmMapConfig('smooth', hover_max_pwm=60.0),
                                    PwmMapConfig('affine')])
def test_the_torch_pwm_map_is_the_numpy_map(config):
    pwm_map = PwmMap(config, 9.0)
    a = np.linspace(-1.0, 1.0, 400, dtype=np.float32).reshape(-1, 4)
    want = np.array([pwm_map.to_pwm(x) for x in a])
    got = pwm_map.to_pwm_torch(torch.as_tensor(a)).numpy()
    np.testing.assert_allclose(got, want, atol=1e-4)


def test_replace_actor_keeps_everything_but_the_weights(tmp_path):
    """The fine-tuned actor's file: its weights and meta, the source's config, PWM map and
    critics (so a later stage starts from it as from the source)."""
    from uav_agent.checkpoint import load_actor, load_start, replace_actor
    actor, config, pwm, _ = load_actor('sc1')
    with torch.no_grad():
        actor.mu.bias += 0.25
    path = replace_actor('sc1', tmp_path / 'tuned.pt', actor, meta={'apg': {'iteration': 3}})
    tuned, config2, pwm2, meta = load_actor(path)
    assert torch.equal(tuned.mu.bias, actor.mu.bias) and meta == {'apg': {'iteration': 3}}
    assert config2 == config and pwm2 == pwm
    _, weights, _ = load_start(path)
    _, source, _ = load_start('sc1')
    for key in ('q', 'q_target'):
        assert all(torch.equal(weights[key][k], source[key][k]) for k in source[key])
    # another config may be stored (a boosted map, another clip of the position error), not
    # another observation layout
    import dataclasses
    boosted = dataclasses.replace(config, pwm_map=dataclasses.replace(
        config.pwm_map, boost_from=0.9, boost_pwm=100.0))
    replace_actor('sc1', tmp_path / 'boosted.pt', actor, config=boosted)
    assert load_actor(tmp_path / 'boosted.pt')[1].pwm_map.boost_from == 0.9
    clipped = dataclasses.replace(config, observation=dataclasses.replace(
        config.observation, position_clip=1.5))
    replace_actor('sc1', tmp_path / 'clipped.pt', actor, config=clipped)
    assert load_actor(tmp_path / 'clipped.pt')[1].observation.position_clip == 1.5
    from uav_agent.errors import CheckpointError
    other = dataclasses.replace(config, observation=dataclasses.replace(
        config.observation, position_scale=2.0))
    with pytest.raises(CheckpointError, match='observation layout'):
        replace_actor('sc1', tmp_path / 'other.pt', actor, config=other)


def test_average_actors_is_the_mean_of_the_weights_of_actors_that_fly_alike(tmp_path):
    """A model soup: each weight the mean of the ingredients'; all else the first's. An actor
    with another PWM map or observation is refused, naming its file and what differs."""
    import dataclasses

    from uav_agent.checkpoint import average_actors, load_actor, replace_actor
    from uav_agent.errors import CheckpointError
    actor, config, pwm, _ = load_actor('sc1')
    paths = []
    for i, shift in enumerate((0.25, -0.5, 1.0)):
        tuned = load_actor('sc1')[0]
        with torch.no_grad():
            for p in tuned.parameters():
                p += shift * (i + 1)
        paths.append(replace_actor('sc1', tmp_path / f'tuned{i}.pt', tuned,
                                   meta={'apg': {'iteration': i}}))
    soup, config2, pwm2, meta = average_actors(paths)
    shift = (0.25 * 1 - 0.5 * 2 + 1.0 * 3) / 3
    for (name, got), want in zip(soup.state_dict().items(), actor.state_dict().values()):
        torch.testing.assert_close(got, want + shift, msg=name)
    assert config2 == config and pwm2 == pwm and meta == {'apg': {'iteration': 0}}
    assert not soup.training
    with pytest.raises(CheckpointError, match='at least two'):
        average_actors(paths[:1])
    boosted = dataclasses.replace(config, pwm_map=dataclasses.replace(
        config.pwm_map, boost_from=0.9, boost_pwm=100.0))
    other = replace_actor('sc1', tmp_path / 'boosted.pt', actor, config=boosted)
    with pytest.raises(CheckpointError, match=rf'{other}: cannot be averaged with '
                                              rf'{paths[0]}: they differ in pwm_map$'):
        average_actors([paths[0], other])
    clipped = dataclasses.replace(config, observation=dataclasses.replace(
        config.observation, position_clip=1.5))
    other = replace_actor('sc1', tmp_path / 'clipped.pt', actor, config=clipped)
    with pytest.raises(CheckpointError, match='differ in observation, observation layout$'):
        average_actors([paths[1], other])


def test_the_model_ends_the_packaged_actors_early_failures_as_pybullet_does():
    """sc1 from 100 training-distribution draws (seeds 300000..), 30 steps: the rollouts that
    reach a negative clearance in the model are the episodes PyBullet ends, but for at most 3."""
    import dataclasses

    from uav_agent.evaluation import protocol
    from uav_sim.rigid_model import StaticRangers
    policy = protocol.ActorPolicy('sc1')
    task = dataclasses.replace(policy.config.task, max_steps=30)
    with World(WorldConfig(scenario='SC1', rangers=True)) as world:
        specs = protocol.build_protocol(protocol.ProtocolConfig(scenario='SC1', sampled=100,
                                                                seed=300000))
        states = [world.reset(seed=s.seed) for s in specs]
        ended_pb = np.array([t.end_reason != 'time_limit' for t in
                             protocol.run_in_process(policy, specs, world, task)])
        af, cfg, scene, bounds = world.airframe, world.config, world.scene, world.arena
    starts = Starts.of(states, policy.pwm_map)
    rays = StaticRangers(scene, af.hull_half_extents, cfg.ray_count, cfg.ranger_fov,
                         cfg.ranger_max_range)
    with torch.no_grad():
        _, ended, _ = rollout_loss(
            policy.actor, TorchRigidModel(af), TorchObservation(policy.config.observation),
            policy.pwm_map, task, bounds, starts, ApgConfig(horizon=30), rangers=rays.read,
            obstacles=TorchObstacles(scene, float(np.linalg.norm(af.hull_half_extents))))
    assert ended_pb.sum() >= 5
    assert (ended.numpy() != ended_pb).sum() <= 3, (ended.numpy().sum(), ended_pb.sum())


def test_a_person_walks_into_a_hovering_vehicle_in_the_model_as_in_pybullet():
    """SC3: the vehicle level at rest where person 0 stands 1 s after the reset, hovering. In
    PyBullet the person hits it; the model with the people ends the rollout no later (the hull
    box against the capsule where it stands before and after each step), the model without
    them does not end it, and the rangers callable is given where the people stand."""
    from uav_sim.rigid_model import StaticRangers
    with World(WorldConfig(scenario='SC3', rangers=True)) as world:
        world.reset(seed=11)
        hull = world.airframe.hull_half_extents
        people = TorchPeople(world.scene, world.config.control_hz, hull_half_extents=hull)
        xy = people.positions(np.array([world.people_phases]), [20])[0, 0]
        state = world.reset(seed=11, start=StartState(position=np.array([xy[0], xy[1], 1.0])))
        phases = world.people_phases
        hover = world.airframe.hover_pwm()
        hit = None
        for k in range(1, 41):
            st = world.step(np.full(4, hover))
            if st.collision:
                hit = (k, st.collision_with)
                break
        af, cfg, scene, bounds = world.airframe, world.config, world.scene, world.arena
    assert hit is not None and hit[1] == scene.people[0].name, hit
    pwm_map = PwmMap(PwmMapConfig('hover', hover_max_pwm=60.0), af.hover_pwm())
    actor = Actor(54, 4, (8,), 'tanh', generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        for param in actor.parameters():
            param.zero_()                                       # a = 0: hover PWM
    starts = Starts.of([state], pwm_map, phases=[phases])
    rays = StaticRangers(scene, af.hull_half_extents, cfg.ray_count, cfg.ranger_fov,
                         cfg.ranger_max_range)
    seen = []

    def rangers(p, rot, people=None):
        seen.append(people is not None)
        return rays.read(p, rot, people=people)
    observe = TorchObservation(ObservationConfig(stage='SC3'))
    task = TaskConfig(terminal_penalty=100.0)
    cfg_apg = ApgConfig(horizon=hit[0], lookahead_s=0.0)
    with torch.no_grad():
        _, ended, closest = rollout_loss(actor, TorchRigidModel(af), observe, pwm_map, task,
                                         bounds, starts, cfg_apg, rangers=rangers,
                                         people=people)
        _, blind, _ = rollout_loss(actor, TorchRigidModel(af), observe, pwm_map, task, bounds,
                                   starts, cfg_apg)
    assert ended.tolist() == [True] and closest.item() < 0
    assert blind.tolist() == [False]
    assert seen == [True] * hit[0]
    # level, 1 m to the side of every person: the capsule's radius and the hull's half width
    d = people(torch.tensor([[xy[0], xy[1] + 1.0, 1.0]]), np.array([[xy] * len(scene.people)]),
               torch.eye(3)[None])
    assert d.item() == pytest.approx(1.0 - scene.people[0].radius - hull[1], abs=1e-5)


def test_the_hull_box_clearance_is_exact_against_a_face_and_follows_the_attitude():
    """SC2's first level box and upright pipe: the vehicle 0.3 m above the box's top has the
    hull's half height of it taken off when level and its half width when rolled 90 deg; 0.5 m
    beside the pipe, the half width; without rotations the hull form refuses."""
    import dataclasses
    scene = load_scene('SC2')
    box = next(b for b in scene.bodies if b.shape == 'box' and not any(b.rpy))
    pipe = next(b for b in scene.bodies if b.shape == 'cylinder' and not any(b.rpy))
    with World(WorldConfig(scenario='SC1')) as world:
        half = world.airframe.hull_half_extents
    obstacles = TorchObstacles(dataclasses.replace(scene, bodies=(box, pipe)),
                               hull_half_extents=half)
    top = box.position[2] + box.size[2]
    above = torch.tensor([[box.position[0], box.position[1], top + 0.3]] * 2)
    rolled = torch.tensor([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])      # 90 deg about x
    got = obstacles(above, torch.stack([torch.eye(3), rolled]))
    assert got[0].item() == pytest.approx(0.3 - half[2], abs=1e-5)
    assert got[1].item() == pytest.approx(0.3 - half[1], abs=1e-5)
    side = torch.tensor([[pipe.position[0] + pipe.size[0] + 0.5, pipe.position[1],
                          pipe.position[2]]])
    assert obstacles(side, torch.eye(3)[None]).item() == pytest.approx(0.5 - half[0], abs=1e-5)
    with pytest.raises(ValueError, match='needs the rotations'):
        obstacles(above)


def test_the_critic_value_is_added_at_the_horizon_for_rollouts_still_alive():
    """A constant value of 50: the loss of a hovering vehicle drops by gamma^H x 50 / H (x the
    reward weight), that of the vehicle that flew out does not move; the packaged sc1's
    critics give a finite value with a gradient on the observation."""
    from uav_agent import checkpoint
    from uav_agent.apg import critic_value
    airframe, bounds, pwm_map, config, actor, out = _flying_out()
    hover = Starts(torch.tensor([[1.0, 2.0, 1.5]]), torch.tensor([[0., 0, 0, 1]]),
                   torch.zeros(1, 3), torch.zeros(1, 3), torch.tensor([[1.0, 2.0, 1.5]]),
                   torch.zeros(1, 4), torch.full((1, 10), float('inf')))
    task = TaskConfig(distance_clip=2.5, terminal_penalty=100.0)
    cfg = ApgConfig(horizon=8, lookahead_s=0.0, reward_weight=0.5)
    model, observe = TorchRigidModel(airframe), TorchObservation(config)

    def const(obs, actions):
        return obs.new_full((obs.shape[0],), 50.0)
    for starts, drop in ((hover, cfg.gamma ** 8 * 50.0 * 0.5 / 8), (out, 0.0)):
        plain, _, _ = rollout_loss(actor, model, observe, pwm_map, task, bounds, starts, cfg)
        valued, _, _ = rollout_loss(actor, model, observe, pwm_map, task, bounds, starts, cfg,
                                    value=const)
        assert plain.item() - valued.item() == pytest.approx(drop, abs=1e-5)
    value = critic_value(*checkpoint.load_start('sc1')[:2])
    obs = torch.zeros(2, 54, requires_grad=True)
    q = value(obs, torch.zeros(2, 4))
    q.sum().backward()
    assert q.shape == (2,) and torch.isfinite(q).all() and obs.grad.abs().sum() > 0
    with pytest.raises(AgentConfigError, match='no critics'):
        critic_value(checkpoint.load_start('sc1')[0], {'actor': {}})


def test_the_detour_term_charges_a_step_its_length_less_the_distance_it_gains():
    """A hovering actor coasting at 1 m/s along +x: the loss grows by W x sum gamma^k (length -
    distance gained) / H, computed here from the model's own positions; nothing for a target
    straight ahead, twice the path for one straight behind; a negative weight is refused."""
    airframe, bounds, pwm_map, config, actor, _ = _flying_out()
    task = TaskConfig(distance_clip=2.5, terminal_penalty=100.0)
    plain_cfg = ApgConfig(horizon=8, lookahead_s=0.0)
    cfg = ApgConfig(horizon=8, lookahead_s=0.0, detour_weight=3.0)
    model, observe = TorchRigidModel(airframe), TorchObservation(config)
    start = torch.tensor([[0.0, 0.0, 1.5]])
    p, q, v, w = start, torch.tensor([[0., 0, 0, 1]]), torch.tensor([[1.0, 0, 0]]), \
        torch.zeros(1, 3)
    path = [p]
    for _ in range(cfg.horizon):
        p, q, v, w = model.step(p, q, v, w, pwm_map.to_pwm_torch(torch.zeros(1, 4)))
        path.append(p)
    path = torch.cat(path)
    got = {}
    for name, target in (('ahead', [6.0, 0.0, 1.5]), ('behind', [-6.0, 0.0, 1.5]),
                         ('aside', [0.5, 3.0, 2.0])):
        target = torch.tensor([target])
        starts = Starts(start, torch.tensor([[0., 0, 0, 1]]), torch.tensor([[1.0, 0.0, 0.0]]),
                        torch.zeros(1, 3), target, torch.zeros(1, 4),
                        torch.full((1, 10), float('inf')))
        plain, ended, _ = rollout_loss(actor, model, observe, pwm_map, task, bounds, starts,
                                       plain_cfg)
        charged, _, _ = rollout_loss(actor, model, observe, pwm_map, task, bounds, starts, cfg)
        assert not ended.any()
        length = (path[1:] - path[:-1]).norm(dim=1)
        dist = (target - path).norm(dim=1)
        discount = cfg.gamma ** torch.arange(cfg.horizon, dtype=torch.float32)
        want = 3.0 * (discount * (length - (dist[:-1] - dist[1:]))).sum() / cfg.horizon
        got[name] = charged.item() - plain.item()
        assert got[name] == pytest.approx(want.item(), abs=1e-5), name
        travelled = 3.0 * (discount * length).sum().item() / cfg.horizon
    assert travelled > 0.1
    assert abs(got['ahead']) < 0.01 * travelled
    assert got['behind'] == pytest.approx(2 * travelled, rel=0.01)
    assert 0.05 * travelled < got['aside'] < 2 * travelled
    with pytest.raises(AgentConfigError, match='bad ApgConfig'):
        ApgConfig(detour_weight=-1.0)


def test_the_progress_credit_pays_the_distance_gained_unclipped_and_stops_at_an_end():
    """A hovering actor coasting at 1 m/s along +x, 6 m from its target (beyond the 2.5 m
    clip, where the stage reward is flat): the loss falls by P x sum gamma^k x distance gained
    / H for a target ahead and grows by as much for one behind; the credit adds to the detour
    charge; a rollout that flies out of the limit gets no credit after its end; a negative
    weight is refused."""
    airframe, bounds, pwm_map, config, actor, _ = _flying_out()
    task = TaskConfig(distance_clip=2.5, terminal_penalty=100.0)
    model, observe = TorchRigidModel(airframe), TorchObservation(config)
    horizon = 8
    plain_cfg = ApgConfig(horizon=horizon, lookahead_s=0.0)
    cfg = ApgConfig(horizon=horizon, lookahead_s=0.0, progress_weight=5.0)
    both_cfg = ApgConfig(horizon=horizon, lookahead_s=0.0, progress_weight=5.0,
                         detour_weight=3.0)
    detour_cfg = ApgConfig(horizon=horizon, lookahead_s=0.0, detour_weight=3.0)
    q0 = torch.tensor([[0., 0, 0, 1]])

    def starts(x, target):
        return Starts(torch.tensor([[x, 2.0, 1.5]]), q0, torch.tensor([[1.0, 0.0, 0.0]]),
                      torch.zeros(1, 3), torch.tensor([target]), torch.zeros(1, 4),
                      torch.full((1, 10), float('inf')))

    def path_of(x, steps):
        p, q, v, w = torch.tensor([[x, 2.0, 1.5]]), q0, torch.tensor([[1.0, 0, 0]]), \
            torch.zeros(1, 3)
        out = [p]
        for _ in range(steps):
            p, q, v, w = model.step(p, q, v, w, pwm_map.to_pwm_torch(torch.zeros(1, 4)))
            out.append(p)
        return torch.cat(out)
    path = path_of(0.0, horizon)
    discount = cfg.gamma ** torch.arange(horizon, dtype=torch.float32)
    got = {}
    for name, target in (('ahead', [6.0, 2.0, 1.5]), ('behind', [-6.0, 2.0, 1.5])):
        dist = (torch.tensor([target]) - path).norm(dim=1)
        want = -5.0 * (discount * (dist[:-1] - dist[1:])).sum() / horizon
        plain = rollout_loss(actor, model, observe, pwm_map, task, bounds,
                             starts(0.0, target), plain_cfg)[0].item()
        credited, ended, _ = rollout_loss(actor, model, observe, pwm_map, task, bounds,
                                          starts(0.0, target), cfg)
        assert not ended.any()
        got[name] = credited.item() - plain
        assert got[name] == pytest.approx(want.item(), abs=1e-5), name
        both = rollout_loss(actor, model, observe, pwm_map, task, bounds, starts(0.0, target),
                            both_cfg)[0].item()
        detour = rollout_loss(actor, model, observe, pwm_map, task, bounds,
                              starts(0.0, target), detour_cfg)[0].item()
        assert both - plain == pytest.approx(got[name] + detour - plain, abs=1e-5), name
    assert got['ahead'] < -0.01 and got['behind'] == pytest.approx(-got['ahead'], rel=0.01)
    # 0.1 m inside the +x face of the limit at 1 m/s: it ends within the horizon, and only the
    # steps before its end are credited
    edge = bounds.xmax - 0.1
    target = [bounds.xmax + 6.0, 2.0, 1.5]
    plain, ended, _ = rollout_loss(actor, model, observe, pwm_map, task, bounds,
                                   starts(edge, target), plain_cfg)
    credited = rollout_loss(actor, model, observe, pwm_map, task, bounds, starts(edge, target),
                            cfg)[0]
    assert ended.all()
    out = path_of(edge, horizon)
    k_end = int(torch.nonzero(out[1:, 0] > bounds.xmax)[0])     # the step that leaves
    dist = (torch.tensor([target]) - out).norm(dim=1)
    gains = discount * (dist[:-1] - dist[1:])
    want = -5.0 * gains[:k_end + 1].sum() / horizon
    assert k_end < horizon - 1
    assert (credited - plain).item() == pytest.approx(want.item(), abs=1e-5)
    assert abs(want.item()) < 0.9 * abs(5.0 * gains.sum().item() / horizon)
    with pytest.raises(AgentConfigError, match='bad ApgConfig'):
        ApgConfig(progress_weight=-1.0)


def test_rescue_finds_a_sequence_that_survives_where_the_actor_flies_out():
    """Two vehicles flying out at the +x face under the hover actor: one 0.6 m inside at
    1 m/s (the actor leaves within the horizon; a rescue exists), one 0.02 m inside at 3 m/s
    (none). The rescue's sequence, flown again open loop, survives; its first observation is
    the start's; the lost start is not returned."""
    airframe, bounds, pwm_map, config, actor, starts = _flying_out()
    two = starts.take(torch.tensor([0, 0]))
    two.position[0, 0] = bounds.xmax - 0.6
    two.position[1, 0] = bounds.xmax - 0.02
    two.velocity[1, 0] = 3.0
    model, observe = TorchRigidModel(airframe), TorchObservation(config)
    task = TaskConfig(distance_clip=2.5, terminal_penalty=100.0)
    cfg = ApgConfig(horizon=14, lookahead_s=0.0)
    _, ended, _ = rollout_loss(actor, model, observe, pwm_map, task, bounds, two, cfg)
    assert ended.tolist() == [True, True]
    calls = []

    def rangers(p, rot):                    # something 2 m away from every ranger
        calls.append(len(p))
        return np.full((len(p), 10), 2.0, dtype=np.float32)
    saved, obs, actions = rescue(model, observe, pwm_map, task, bounds, two, cfg, restarts=4,
                                 iterations=20, lr=0.2, steps=14,
                                 generator=torch.Generator().manual_seed(0), actor=actor,
                                 rangers=rangers)
    assert saved.tolist() == [0]
    assert obs.shape == (14, 54) and actions.shape == (14, 4)
    # cast for the actor's rollout (2 starts) and the observations returned (2 x 4), each step
    assert calls == [2] * 14 + [8] * 14
    rng = SLICES['UAV_Ultrasonic_Sensors']
    assert not torch.equal(obs[0, rng], obs[1, rng]) and torch.equal(obs[1, rng], obs[2, rng])
    assert actions.abs().max() <= 1.0
    first = observe(two.position[:1], two.quaternion[:1], two.velocity[:1], two.rates[:1],
                    two.target[:1], two.last_action[:1], two.ranges[:1],
                    torch.ones(1), torch.zeros(1))
    assert torch.allclose(obs[:1], first)
    replay = iter(actions)
    _, ended, closest = rollout_loss(lambda o: next(replay)[None], model, observe, pwm_map,
                                     task, bounds, two.take(torch.tensor([0])), cfg)
    assert ended.tolist() == [False] and closest.item() > 0
    with pytest.raises(AgentConfigError, match='steps <= horizon'):
        rescue(model, observe, pwm_map, task, bounds, two, cfg, steps=15)
