"""Evaluation of a flight policy: thesis metrics, PID baseline, protocol, plots, report.

Pure core (numpy, matplotlib Agg, the uav_sim World); no module here imports rclpy. The graph
runner is :mod:`uav_agent.ros.graph_eval`, which ``evaluate --graph`` loads only when asked.
"""
