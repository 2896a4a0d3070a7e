"""Agent-side message helper: the episode report (uav_msgs; no rclpy)."""


def fill_episode_report(msg, stats):
    """Fill a ``uav_msgs/EpisodeReport`` from :class:`uav_agent.task.EpisodeStats`."""
    s = stats.stamp_ns
    msg.header.stamp.sec, msg.header.stamp.nanosec = s // 1_000_000_000, s % 1_000_000_000
    msg.header.frame_id = 'world'
    msg.episode_id = int(stats.episode_id)
    msg.steps = int(stats.steps)
    msg.episode_return = float(stats.episode_return)
    msg.end_reason = int(stats.end_reason)
    msg.terminated = bool(stats.terminated)
    msg.truncated = bool(stats.truncated)
    msg.travelled_path = float(stats.travelled_path)
    msg.shortest_path = float(stats.shortest_path)
    msg.final_error = float(stats.final_error)
    msg.mean_distance = float(stats.mean_distance)
    msg.scenario = stats.scenario
    return msg
