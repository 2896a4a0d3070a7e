"""Shared pieces of the uav_rl graph. Importing this package does not import rclpy."""
