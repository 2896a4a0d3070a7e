"""One filled instance of every uav_msgs type, for round-trip tests."""
import numpy as np


def samples():
    """Return {type_name: message}, fields non-default and exact in float32."""
    from geometry_msgs.msg import Point, Pose
    from sensor_msgs.msg import Range
    from uav_msgs.msg import EpisodeReport, ImageCodes, MotorCommand, RangeArray, VehicleStatus

    out = {}
    m = MotorCommand()
    m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = 12, 50_000_000, 'base_link'
    m.pwm = np.array([9.5, 10.25, 0.0, 100.0], dtype=np.float32)
    out['MotorCommand'] = m

    r = RangeArray()
    r.header.stamp.sec, r.header.frame_id = 3, 'base_link'
    for i in range(RangeArray.SENSOR_COUNT):
        rng = Range()
        rng.header.frame_id = f'range_{i}'
        rng.radiation_type = Range.ULTRASOUND
        rng.field_of_view, rng.min_range, rng.max_range = 0.5, 0.03125, 3.0
        rng.range = float('inf') if i == 0 else 0.25 * i
        r.ranges[i] = rng
    out['RangeArray'] = r

    c = ImageCodes()
    c.header.stamp.sec = 4
    c.code_height, c.code_width = 2, 2
    c.front = [0.0, 1.5, 2.25, 3.0]
    c.floor = [4.0, 0.5, 0.25, 0.125]
    c.front_loss, c.floor_loss = 0.00390625, 0.005859375
    out['ImageCodes'] = c

    s = VehicleStatus()
    s.header.stamp.sec = 5
    s.episode_id, s.step, s.collision, s.collision_with = 7, 123, True, 'pipe_2'
    s.inside_arena, s.distance_to_target, s.clipped_commands, s.scenario = False, 1.25, 3, 'SC2'
    out['VehicleStatus'] = s

    e = EpisodeReport()
    e.episode_id, e.steps, e.episode_return = 9, 250, 301.5
    e.end_reason, e.terminated, e.truncated = EpisodeReport.END_TIME_LIMIT, False, True
    e.travelled_path, e.shortest_path, e.final_error, e.mean_distance = 3.0, 2.1875, 0.125, 0.3125
    e.scenario = 'SC0'
    out['EpisodeReport'] = e
    del Point, Pose
    return out


def reset_request():
    """A filled ResetEpisode request."""
    from uav_msgs.srv import ResetEpisode
    req = ResetEpisode.Request()
    req.use_seed, req.seed, req.scenario = True, 0, 'SC1'
    req.use_start_state = True
    req.start_pose.position.x, req.start_pose.position.z = 1.5, 2.2
    req.start_pose.orientation.w = 1.0
    req.start_twist.angular.z = 0.25
    req.use_target = True
    req.target.x, req.target.y, req.target.z = 0.5, -1.0, 1.7
    return req
