"""Agent through the ROS graph: same transitions as in-process, timeouts, the policy node."""
from pathlib import Path
import signal

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SIM = str(ROOT / 'install/uav_sim/lib/uav_sim/sim_node')


def _actions(n, seed):
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (n, 4)).astype(np.float32)


def _rollout(stepper, task, pwm_map, seed, actions):
    """Transitions (obs, reward, next_obs, terminated, truncated) of fixed actions."""
    out = []
    state = stepper.reset(seed=seed)
    obs = task.reset(state)
    pwm = np.zeros(4, np.float32)
    for a in actions:
        stepper.send(pwm_map.to_pwm(a, out=pwm))
        nxt, r, term, trunc, _ = task.step(stepper.receive())
        out.append((obs, r, nxt, term, trunc))
        obs = nxt
        if term or trunc:
            obs = task.reset(stepper.reset())
    return out


@pytest.mark.ros
@pytest.mark.parametrize('background', [False, True], ids=['spin_once', 'spin_thread'])
def test_graph_and_in_process_give_identical_transitions(spawn, ros_node, background):
    from rclpy.executors import SingleThreadedExecutor
    from uav_agent.config import AgentConfig
    from uav_agent.ros.graph import GraphStepper
    from uav_agent.learner import make_pwm_map, make_task
    from uav_agent.loop import WorldStepper
    from uav_agent.session import make_world
    from uav_agent.ros.contract import required_topics
    cfg = AgentConfig(seed=7)
    actions = _actions(400, 11)   # several episodes: random actions crash within ~30 steps
    pwm_map = make_pwm_map(cfg)
    world = make_world(cfg, rangers=False)
    local = _rollout(WorldStepper(world), make_task(cfg, pwm_map), pwm_map, 7, actions)
    world.close()
    sim = spawn([SIM, '--ros-args', '-p', 'rangers:=false'])   # root namespace, as ros_node
    sim.wait_line('sim ready', timeout=30)
    node = ros_node('agent_equivalence')
    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    stepper = GraphStepper(node, ex, required_topics('SC0'), timeout_s=10.0,
                           background=background)
    assert stepper.wait_for_sim(30.0), sim.output
    remote = _rollout(stepper, make_task(cfg, pwm_map), pwm_map, 7, actions)
    stepper.close()
    ex.remove_node(node)
    assert len(remote) == len(local) == 400
    ends = sum(1 for t in local if t[3] or t[4])
    assert ends >= 3, 'the comparison should span several episodes'
    for i, (a, b) in enumerate(zip(local, remote)):
        np.testing.assert_array_equal(a[0], b[0], err_msg=f'obs of transition {i}')
        np.testing.assert_array_equal(a[2], b[2], err_msg=f'next obs of transition {i}')
        assert a[1] == b[1] and a[3:] == b[3:], f'transition {i}: {a[1:]} vs {b[1:]}'


@pytest.mark.ros
def test_missing_observation_names_topic_then_episode_resets(spawn, ros_node):
    from rclpy.executors import SingleThreadedExecutor
    from uav_agent.errors import ObservationTimeout
    from uav_agent.ros.graph import GraphStepper
    from uav_common import topics
    from uav_common.lockstep import required_topics
    sim = spawn([SIM, '--ros-args', '-p', 'rangers:=false', '-p', 'seed:=3'])
    sim.wait_line('sim ready', timeout=30)
    node = ros_node('agent_timeout')
    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    # nobody publishes encoder codes: the first observation can never complete
    waiting = GraphStepper(node, ex, required_topics(codes=True, pose=False), timeout_s=1.0,
                           reset_timeout_s=2.0)
    assert waiting.wait_for_sim(30.0)
    with pytest.raises(ObservationTimeout, match='encoder/codes') as info:
        waiting.reset(seed=1)
    assert info.value.missing == (topics.ENCODER_CODES,)
    # a stalled sim: the step times out naming what is missing, then a reset goes on
    stepper = GraphStepper(node, ex, required_topics(pose=False), timeout_s=1.0)
    s0 = stepper.reset(seed=1)
    stepper.send(np.full(4, 9.0, np.float32))
    s1 = stepper.receive()
    assert s1.step == 1 and s1.stamp_ns > s0.stamp_ns
    sim.signal(signal.SIGSTOP)
    try:
        stepper.send(np.full(4, 9.0, np.float32))
        with pytest.raises(ObservationTimeout, match='missing topic') as info:
            stepper.receive()
        assert set(info.value.missing) == set(required_topics(pose=False))
    finally:
        sim.signal(signal.SIGCONT)
    s = stepper.reset(seed=2)
    assert s.step == 0 and s.episode_id > s1.episode_id and s.stamp_ns > s1.stamp_ns
    stepper.send(np.full(4, 9.0, np.float32))
    assert stepper.receive().step == 1
    ex.remove_node(node)


@pytest.mark.ros
def test_the_recorder_wait_ends_when_the_command_writer_matched_the_recorder(ros_node):
    """The graph listing the recorder's readers is not enough: the agent's own command writer
    must have matched them in DDS, or what it publishes first is lost to the bag. A recorder
    reader the writer cannot match (it asks for a durability the writer does not offer) keeps
    the wait open to its timeout; a matching reader ends it."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy
    from uav_agent.ros.graph import GraphStepper
    from uav_common import qos, topics
    from uav_common.lockstep import required_topics
    node = ros_node('agent_recorder_wait')
    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    stepper = GraphStepper(node, ex, required_topics(pose=False), timeout_s=1.0)
    recorder = ros_node('recorder')       # a participant of its own, as the recorder process
    for name in (*required_topics(pose=False), topics.POSE):
        recorder.create_subscription(topics.message_class(name), name, lambda m: None,
                                     qos.sensor_qos(qos.LOCKSTEP))
    recorder.create_subscription(topics.message_class(topics.CLOCK), topics.CLOCK,
                                 lambda m: None, qos.clock_qos())
    command = topics.message_class(topics.MOTOR_COMMAND)
    unmatched = qos.command_qos()
    unmatched.durability = DurabilityPolicy.TRANSIENT_LOCAL
    sub = recorder.create_subscription(command, topics.MOTOR_COMMAND, lambda m: None, unmatched)
    assert stepper.wait_for_recorder(3.0) is False      # listed in the graph, never matched
    assert node.count_subscribers(topics.MOTOR_COMMAND) == 1
    recorder.destroy_subscription(sub)
    recorder.create_subscription(command, topics.MOTOR_COMMAND, lambda m: None,
                                 qos.command_qos())
    assert stepper.wait_for_recorder(10.0) is True
    assert stepper._pub.get_subscription_count() == 1
    ex.remove_node(node)


def test_session_goes_on_after_an_observation_timeout(tmp_path):
    """In-process stand-in for a lost observation: the episode is cut and training goes on."""
    from uav_agent.config import agent_config_from_dict
    from uav_agent.errors import ObservationTimeout
    from uav_agent.loop import WorldStepper
    from uav_agent.session import make_world, TrainingSession
    from uav_agent.task import EndReason
    cfg = agent_config_from_dict({'seed': 0, 'sac': {'learning_starts': 50, 'batch_size': 16},
                                  'trainer': {'total_steps': 120, 'final_eval_starts': 0,
                                              'eval_every_steps': 0,
                                              'run_dir': str(tmp_path)}})

    class Flaky(WorldStepper):
        calls = 0

        def receive(self):
            Flaky.calls += 1
            if Flaky.calls == 10:
                raise ObservationTimeout('missing topic(s): status', ('status',))
            return super().receive()
    logs, ends = [], []
    sess = TrainingSession(cfg, Flaky(make_world(cfg, rangers=False)), log=logs.append,
                           on_episode=lambda s: ends.append(s.end_reason), run_name='flaky')
    summary = sess.run()
    assert summary.env_steps == 120 and summary.stop_reason == 'step budget'
    assert ends[0] == EndReason.OBSERVATION_TIMEOUT and sess.timeouts == 1
    assert any('missing topic(s): status' in line for line in logs)


@pytest.mark.ros
def test_policy_node_flies_an_actor_checkpoint_lockstep(spawn, tmp_path):
    from uav_agent import checkpoint
    from uav_agent.config import AgentConfig
    from uav_agent.learner import Learner
    cfg = AgentConfig(seed=4)
    learner = Learner(cfg)
    actor = checkpoint.save_actor(tmp_path / 'actor.pt', learner.sac.actor, cfg,
                                  learner.pwm_map.params, meta={'env_steps': 0})
    sim = spawn([SIM, '--ros-args', '-r', '__ns:=/uav', '-p', 'rangers:=false'])
    sim.wait_line('sim ready', timeout=30)
    policy = spawn([str(ROOT / 'install/uav_agent/lib/uav_agent/policy'), '--ros-args', '-p',
                    f'checkpoint:={actor}', '-p', 'episodes:=2'])
    assert policy.wait(timeout=60) == 0, policy.output[-3000:]
    out = policy.output
    assert out.count(']: episode ') == 2 and 'mean distance' in out
    # a corrupt checkpoint is refused with the file named
    bad = tmp_path / 'bad.pt'
    bad.write_bytes(b'not a checkpoint')
    refused = spawn([str(ROOT / 'install/uav_agent/lib/uav_agent/policy'), '--ros-args', '-p',
                     f'checkpoint:={bad}'])
    assert refused.wait(timeout=30) != 0
    assert f'{bad}: corrupt' in refused.output
