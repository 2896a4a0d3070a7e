"""PyBullet quadrotor world and the simulator node of the uav_rl topic contract.

Core (no rclpy): :mod:`uav_sim.airframe`, :mod:`uav_sim.scene`, :mod:`uav_sim.sensors`,
:mod:`uav_sim.sampler`, :mod:`uav_sim.world`. Node: :mod:`uav_sim.node` (``sim_node``).
"""
