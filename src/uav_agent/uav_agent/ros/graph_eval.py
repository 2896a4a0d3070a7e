"""The evaluation protocol through the ROS graph (imports rclpy; not part of the core).

Same episodes, same :class:`~uav_agent.evaluation.protocol.TrajectoryRecorder`, same metrics as
:func:`~uav_agent.evaluation.protocol.run_in_process`, but the world is a ``sim_node`` in its
own process, driven in lock-step through ``sim/reset`` and the contract topics by the agent's
:class:`~uav_agent.ros.graph.GraphStepper`. So a policy is scored exactly as it flies in the graph.
A policy whose stage reads the image codes is flown against ``config/graph_sc2.yaml``'s sim
(rangers, both cameras) and encoder node in lock-step, and waits for the codes of each step.
"""
from pathlib import Path
import tempfile

from uav_agent.errors import ObservationTimeout
from uav_agent.evaluation.protocol import fly_episode, TrajectoryRecorder
from uav_agent.task import TaskConfig


def run_through_graph(policy, specs, task_config: TaskConfig = TaskConfig(), scenario='SC0',
                      airframe='thesis', namespace='uav', launch=True, graph_file=None,
                      timeout_s=10.0, progress=None, run_dir=None):
    """Fly ``specs`` with ``policy`` against a sim node; returns the trajectories.

    ``launch``: bring up the graph of ``graph_file`` (default ``config/graph_sc0.yaml``, or
    ``config/graph_sc2.yaml`` with its encoder node for a stage that reads image codes; the
    recorder dropped) through the uav_common launcher and stop it at the end; otherwise attach
    to a sim (and, for image stages, an encoder) already serving ``/<namespace>``.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from uav_agent.ros.graph import GraphStepper, launch_graph, stop_graph
    from uav_agent.config import config_file
    from uav_agent.observation import needs_images
    from uav_agent.ros.contract import required_topics

    # the stage the policy flies (an --stage override included), as evaluate reads it
    stage = getattr(policy, 'task', None) and policy.task.builder.config.stage or 'SC0'
    proc = None
    if launch:
        run_dir = Path(run_dir or tempfile.mkdtemp(prefix='uav_eval_'))
        run_dir.mkdir(parents=True, exist_ok=True)
        default = 'graph_sc2.yaml' if needs_images(stage) else 'graph_sc0.yaml'
        proc, _, _ = launch_graph(graph_file or config_file(default), run_dir,
                                  'evaluate', record=False, seed=0, scenario=scenario,
                                  airframe=airframe, bag_dir=run_dir,
                                  extra_sim_params={'rangers': scenario != 'SC0'})
    ctx = Context()
    rclpy.init(context=ctx, args=['--ros-args', '-r', f'__ns:=/{namespace.strip("/")}'])
    node = rclpy.create_node('evaluate', context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    out = []
    try:
        stepper = GraphStepper(node, executor, required_topics(stage),
                               timeout_s=timeout_s, reset_timeout_s=max(30.0, timeout_s))
        if proc is not None:
            stepper.give_up = lambda: proc.poll() is not None   # a dead graph ends the waits
        if not stepper.wait_for_sim(60.0):
            raise ObservationTimeout('no sim/reset service within 60 s', ('sim/reset',))
        if not stepper.wait_for_inputs(60.0):
            missing = stepper.inputs_missing()
            raise ObservationTimeout(f'not up within 60 s: {", ".join(missing)}', missing)
        if needs_images(stage):
            _prime(stepper)
        recorder = TrajectoryRecorder(task_config)
        for i, spec in enumerate(specs):
            out.append(fly_episode(stepper, policy, recorder, spec, scenario, i))
            if progress is not None:
                progress(i, out[-1])
        stepper.close()
    finally:
        executor.remove_node(node)
        if proc is not None:
            stop_graph(proc)
        executor.shutdown(timeout_sec=0.0)   # before the node goes: no executor outlives it
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return out


def _prime(stepper, attempts=5, timeout_s=3.0):
    """Reset until a first observation comes complete, codes included (then the episodes).

    The discovery graph can show the encoder's image readers before the sim's image writers
    matched them; images published meanwhile are lost (volatile), and so are the codes of that
    step. A throwaway reset whose observation completes proves the chain sim -> encoder ->
    here; every episode then resets with its own seed and start, so none of them changes.
    """
    keep = stepper.reset_timeout_s
    stepper.reset_timeout_s = timeout_s
    try:
        for k in range(attempts):
            try:
                stepper.reset(seed=0)
                return
            except ObservationTimeout:
                if k == attempts - 1:
                    raise
    finally:
        stepper.reset_timeout_s = keep
