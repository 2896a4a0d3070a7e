"""The Gymnasium ids: ``gym.make('UavRl-SC<n>-v0')`` builds each stage's env from its trainer
config, Gymnasium's own checker finds nothing, and an SC2 observation carries image codes."""
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import uav_agent.env as uav_env


@pytest.mark.parametrize('env_id', sorted(uav_env.ENV_IDS))
def test_registered_ids_make_the_stage_env_and_pass_check_env(env_id):
    env = gym.make(env_id)
    try:
        scenario = uav_env.ENV_IDS[env_id]
        assert env.unwrapped.config.scenario == scenario
        assert env.unwrapped.config.observation.stage == scenario
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter('always')
            check_env(env.unwrapped, skip_render_check=True)
        assert not [w for w in caught if 'gymnasium' in str(w.filename)], \
            [str(w.message) for w in caught]
        obs, _ = env.reset(seed=3)
        assert obs.shape == (54,) and obs.dtype == np.float32
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert np.isfinite(reward) and 'end_reason' in info
        if scenario == 'SC2':       # the encoder in the loop: the current codes are not zero
            from uav_agent.observation import SLICES
            assert np.any(obs[SLICES['UAV_Currently_Front_Image']] != 0.0)
    finally:
        env.close()
