"""What the agent's nodes share about the contract: topics per stage, config files, namespace.

A plain module: nodes import it, it imports no node (no executable is a library of another).
"""
import sys

from uav_agent.observation import needs_images
from uav_common import topics


def required_topics(stage):
    """Return the step topics the agent waits for at every lock-step stamp of a stage.

    ``pose`` repeats ``odom`` and is skipped; encoder codes when the stage needs images.
    """
    from uav_common.lockstep import required_topics as contract_topics
    return contract_topics(images=False, codes=needs_images(stage), pose=False)


def message_types():
    """Topic name -> message class of the step topics the agent can subscribe to."""
    return {t: topics.message_class(t) for t in (topics.ODOM, topics.IMU, topics.RANGE,
                                                 topics.STATUS, topics.TARGET,
                                                 topics.ENCODER_CODES)}


def default_namespace_args(args):
    """``args`` (default sys.argv) plus ``-r __ns:=/uav`` unless a namespace was given.

    ``ros2 run uav_agent trainer`` (and ``policy``, ``pid``) then talk to the sim under the
    contract's default vehicle namespace (topics.DEFAULT_NAMESPACE) without extra arguments.
    """
    args = list(sys.argv if args is None else args)
    if not any(a.startswith('__ns:=') for a in args):
        args += ['--ros-args', '-r', f'__ns:=/{topics.DEFAULT_NAMESPACE}']
    return args


def run_agent_node(node_class, spin, args=None):
    """Run an agent node's entry point: default namespace, ``spin(node) -> exit code``.

    Bad input exits 2 with one line (:func:`uav_common.node_main.run_node`).
    """
    from uav_common.node_main import run_node
    result = {}
    code = run_node(node_class, args=default_namespace_args(args),
                    spin=lambda node: result.__setitem__('code', spin(node)))
    return result.get('code', code)
