"""Mirror symmetries (uav_agent.symmetry) hold in the real PyBullet World, and augmentation
maps replay batches as documented."""
import math

import numpy as np
import pytest
import torch

from uav_agent.symmetry import AXES, ELEMENTS, MirrorAugmenter, MOTOR_PERMS, observation_map


def _rpy_of(r):
    """Roll, pitch, yaw of R = Rz Ry Rx."""
    return np.array([math.atan2(r[2, 1], r[2, 2]), -math.asin(max(-1.0, min(1.0, r[2, 0]))),
                     math.atan2(r[1, 0], r[0, 0])])


def _fly(world, builder, start, pwms):
    from uav_agent.task import reward, TaskConfig
    state = world.reset(start=start)
    builder.reset(state)
    obs, rew = [builder.build(state)], []
    for pwm in pwms:
        state = world.step(pwm)
        obs.append(builder.build(state))
        rew.append(reward(TaskConfig(), state))
    return np.array(obs), np.array(rew)


@pytest.mark.parametrize('element', ELEMENTS[1:])
@pytest.mark.parametrize('frame', ['world', 'body'])
def test_mirrored_start_and_commands_fly_the_mirrored_trajectory(element, frame):
    from uav_agent.action import PwmMap, PwmMapConfig
    from uav_agent.observation import ObservationBuilder, ObservationConfig, rotation_matrix
    from uav_common.convert import rpy_to_quat
    from uav_sim.world import StartState, World, WorldConfig
    world = World(WorldConfig(scenario='SC0', airframe='thesis', rangers=False), seed=0)
    builder = ObservationBuilder(ObservationConfig(velocity_frame=frame),
                                 PwmMap(PwmMapConfig('hover', 60.0), 9.008))
    target = np.array([0.0, 0.0, 1.7])
    rng = np.random.default_rng(3)
    pos, rpy = np.array([-1.0, 0.5, 1.4]), np.array([0.5, -0.3, 0.7])
    lin, ang = np.array([0.3, -0.2, 0.1]), np.array([0.4, -0.6, 0.2])
    pwms = rng.uniform(5.0, 16.0, (40, 4)).astype(np.float32)
    m = np.diag(np.array(AXES[element], float))
    det = float(np.linalg.det(m))
    r = rotation_matrix(rpy_to_quat(rpy))
    start = StartState(position=pos, rpy=rpy, linear_velocity=lin, angular_velocity=ang)
    mirrored = StartState(position=target + m @ (pos - target), rpy=_rpy_of(m @ r @ m),
                          linear_velocity=m @ lin, angular_velocity=det * (m @ ang))
    obs, rew = _fly(world, builder, start, pwms)
    obs_m, rew_m = _fly(world, builder, mirrored, pwms[:, list(MOTOR_PERMS[element])])
    world.close()
    index, sign = observation_map(element)
    assert np.abs(obs[:, 15:18]).max() > 0.2          # the vehicle moved: a real check
    np.testing.assert_allclose(obs_m, obs[:, index] * sign, atol=2e-4)
    np.testing.assert_allclose(rew_m, rew, atol=2e-4)


def test_augmenter_maps_rows_and_keeps_rewards():
    gen = torch.Generator().manual_seed(0)
    aug = MirrorAugmenter(gen)
    obs = torch.randn(512, 54)
    act = torch.rand(512, 4) * 2 - 1
    rew, term = torch.randn(512), (torch.rand(512) < 0.1).float()
    o, a, r, o2, t = aug((obs, act, rew, obs + 1.0, term))
    assert torch.equal(r, rew) and torch.equal(t, term)
    seen = set()
    for i in range(512):
        for e in ELEMENTS:
            index, sign = observation_map(e)
            if torch.allclose(o[i], obs[i, index] * torch.from_numpy(sign)) and \
                    torch.equal(a[i], act[i, list(MOTOR_PERMS[e])]) and \
                    torch.allclose(o2[i], (obs[i] + 1.0)[index] * torch.from_numpy(sign)):
                seen.add(e)
                break
        else:
            raise AssertionError(f'row {i} is no mirror image of its source')
    assert seen == set(ELEMENTS)                       # every element drawn


def test_augmentation_refuses_stages_it_does_not_cover():
    from uav_agent.config import agent_config_from_dict
    from uav_agent.errors import AgentConfigError
    from uav_agent.learner import Learner
    with pytest.raises(AgentConfigError, match='SC1 enables'):
        Learner(agent_config_from_dict({'sac': {'augment_mirror': True},
                                        'observation': {'stage': 'SC1'}}))
