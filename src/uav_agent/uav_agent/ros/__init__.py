"""The agent's ROS floor: modules here import rclpy; the core modules of uav_agent never do."""
