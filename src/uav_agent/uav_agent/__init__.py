"""Soft Actor-Critic agent of the uav_rl graph: observation, reward, curriculum, SAC, trainer and policy nodes, evaluation."""
