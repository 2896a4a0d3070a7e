"""Lock-step episodes of the ``policy`` and ``pid`` nodes: one loop for both (imports rclpy).

Resets through ``sim/reset`` (episode i with seed ``seed + i``), flies each episode with
:func:`uav_agent.evaluation.protocol.fly_episode` (the evaluation's loop), publishes
``agent/episode`` and logs one line per episode; ``episodes`` 0 = until Ctrl-C.
"""
from rclpy.executors import SingleThreadedExecutor

from uav_agent.evaluation.protocol import (EpisodeSpec, episode_stats, fly_episode,
                                           TrajectoryRecorder)
from uav_agent.ros.graph import GraphStepper
from uav_agent.ros.rosconv import fill_episode_report
from uav_common import qos, topics


def fly_lockstep(node, policy, required, task_config, episodes, seed, timeout_s):
    """Fly ``policy`` (reset/act) against the sim in lock-step; returns the exit code."""
    from uav_msgs.msg import EpisodeReport
    report_pub = node.create_publisher(EpisodeReport, topics.AGENT_EPISODE, qos.report_qos())
    report = EpisodeReport()
    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    stepper = GraphStepper(node, ex, required, timeout_s=timeout_s)
    try:
        if not stepper.wait_for_sim(60.0):
            node.get_logger().error(f'no {topics.SRV_RESET} service within 60 s')
            return 1
        if not stepper.wait_for_inputs(60.0):   # the codes' encoder too, for image stages
            node.get_logger().error('not up within 60 s: '
                                    f'{", ".join(stepper.inputs_missing())}')
            return 1
        if stepper.wait_for_recorder_if_present() is False:   # a recorded run: nothing lost
            node.get_logger().warn('the recorder did not subscribe to every step topic within '
                                   '30 s: the bag may miss the first messages')
        recorder = TrajectoryRecorder(task_config)
        i = 0
        while node.context.ok() and (episodes == 0 or i < episodes):
            spec = EpisodeSpec(label=f'episode {i + 1}', seed=seed + i, start=None)
            traj = fly_episode(stepper, policy, recorder, spec, None, i)
            if not node.context.ok():
                break
            stats = episode_stats(traj, task_config, i + 1,
                                  stamp_ns=stepper.collector.last_stamp_ns or 0)
            report_pub.publish(fill_episode_report(report, stats))
            node.get_logger().info(
                f'episode {i + 1}: {stats.steps} steps, return {stats.episode_return:.1f}, '
                f'{stats.end_reason.name}, mean distance {stats.mean_distance:.3f} m')
            i += 1
        if node.context.ok():
            stepper.drain([stepper._pub, report_pub])    # every command lands in the bag
    finally:
        stepper.close()
        ex.remove_node(node)
        ex.shutdown(timeout_sec=0.0)   # before the node goes: no executor outlives it
    return 0
