"""Evaluation of a flight policy: thesis metrics, PID baseline, protocol, plots, report.

Pure core (numpy, matplotlib Agg, the uav_sim World); only :mod:`.pid_node` and the graph runner
of :mod:`.protocol` import rclpy, and only when used.
"""
