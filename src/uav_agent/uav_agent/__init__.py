"""Soft Actor-Critic agent of the uav_rl graph.

Observation, reward, SAC, trainer and policy nodes, evaluation.
"""
