"""``ros2 run uav_agent trainer``: SAC that learns through the ROS graph, lock-step.

Brings up the graph it needs through the uav_common launcher (``graph`` file: sim + recorder,
+ encoder when the stage needs images) unless ``attach:=true``; then drives episodes through
``sim/reset`` and the contract topics, acts, learns while the sim steps, publishes
``agent/episode``, logs progress, writes TensorBoard scalars and checkpoints, evaluates, and exits
0 with a summary naming the checkpoint, bag and log paths. ``resume:=auto`` (default) continues
``<run_dir>/<run_name>/trainer.pt`` when it exists (e.g. after a kill -9). ``vehicles:=N``
(N > 1) launches every node of the graph once per vehicle (namespaces ``uav0``..) and trains
from all of them into one learner (:class:`uav_agent.loop.FleetRunner`).
"""
from dataclasses import replace
import os
from pathlib import Path
import signal
import time

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from uav_agent.config import (AgentConfig, agent_config_from_dict, config_file,
                              load_agent_config)
from uav_agent.observation import needs_images
from uav_agent.ros.contract import required_topics, run_agent_node
from uav_common import qos, topics
from uav_common.node_main import reject_unknown_parameters


class TrainerNode(Node):
    """Parameters -> AgentConfig; owns the graph process and the training session."""

    def __init__(self):
        """Declare every parameter (read-only: a run's settings do not change while it runs)."""
        super().__init__('trainer')

        def p(name, default, description, **kw):
            if not isinstance(default, float):
                return self.declare_parameter(name, default, ParameterDescriptor(
                    description=description, read_only=True, **kw)).value
            # a float parameter also takes an integer (ROS users type -p time_budget_s:=300)
            bounds = kw.pop('floating_point_range', None)
            value = self.declare_parameter(name, default, ParameterDescriptor(
                description=description, read_only=True, dynamic_typing=True, **kw)).value
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f'parameter {name}:={value!r}: expected a number')
            value = float(value)
            if bounds and not bounds[0].from_value <= value <= bounds[0].to_value:
                raise ValueError(f'parameter {name}:={value:g}: outside '
                                 f'[{bounds[0].from_value:g}, {bounds[0].to_value:g}]')
            return value
        self.params = {
            'config': p('config', '', 'trainer YAML (config/trainer_sc0.yaml layout); '
                        "'' = the installed trainer_sc0.yaml"),
            'preset': p('preset', '', "SAC preset overriding the file's: fast | thesis | ''"),
            'seed': p('seed', -1, 'seed overriding the file (-1 = keep)',
                      integer_range=[IntegerRange(from_value=-1, to_value=2 ** 31 - 1, step=1)]),
            'total_steps': p('total_steps', -1, 'step budget overriding the file (-1 = keep, '
                             '0 = none)', integer_range=[IntegerRange(
                                 from_value=-1, to_value=2 ** 31 - 1, step=1)]),
            'time_budget_s': p('time_budget_s', -1.0, 'wall-time budget [s] overriding the '
                               'file (-1 = keep, 0 = none)', floating_point_range=[
                                   FloatingPointRange(from_value=-1.0, to_value=1e7)]),
            'run_dir': p('run_dir', '', "run root directory ('' = file's, default runs/)"),
            'run_name': p('run_name', '', "run name ('' = generated)"),
            'init_from': p('init_from', '', "start the networks from a packaged policy (sc0) "
                           "or a checkpoint ('' = the file's trainer.init_from)"),
            'resume': p('resume', 'auto', "'auto' = continue <run>/trainer.pt if present, "
                        "'' = never, or a checkpoint path"),
            'attach': p('attach', False, 'use running sim/recorder nodes instead of launching'),
            'graph': p('graph', '', "launch YAML of the graph ('' = config/graph_<scenario>.yaml "
                       'of the config, e.g. graph_sc1.yaml)'),
            'record': p('record', True, 'record every topic to an MCAP bag (recorder node)'),
            'bag_dir': p('bag_dir', '', "bag root ('' = $UAV_WS/bags)"),
            'eval_every_steps': p('eval_every_steps', -1, 'evaluation period [steps] '
                                  '(-1 = keep)', integer_range=[IntegerRange(
                                      from_value=-1, to_value=2 ** 31 - 1, step=1)]),
            'eval_starts': p('eval_starts', -1, 'starts of each periodic check and previous-'
                             'stage check (-1 = keep)', integer_range=[IntegerRange(
                                 from_value=-1, to_value=10000, step=1)]),
            'final_eval_starts': p('final_eval_starts', -1, 'corner starts at the end '
                                   '(-1 = keep, 0 = none)', integer_range=[IntegerRange(
                                       from_value=-1, to_value=216, step=1)]),
            'eval_in_process': p('eval_in_process', True, 'evaluate on an in-process World '
                                 '(same core, faster; with the encoder in the loop for stages '
                                 'that read image codes) instead of through the graph'),
            'log_every_s': p('log_every_s', -1.0, 'progress period [s] (-1 = keep)',
                             floating_point_range=[FloatingPointRange(from_value=-1.0,
                                                                      to_value=3600.0)]),
            'observation_timeout_s': p('observation_timeout_s', -1.0, 'lock-step observation '
                                       'timeout [s] (-1 = keep)', floating_point_range=[
                                           FloatingPointRange(from_value=-1.0, to_value=600.0)]),
            # default off: with raw subscriptions, taking the step between updates keeps the
            # graph at the in-process rate (bench_agent: ratio 1.00 vs 0.74 with the thread)
            'background_spin': p('background_spin', False, 'take messages in a spin thread '
                                 'while the gradient update runs (else between updates)'),
            'vehicles': p('vehicles', 1, 'vehicles trained at once into one learner: N sims '
                          '(namespaces uav0..uavN-1, each its own process and bag) stepped '
                          'concurrently; 1 = the one-vehicle graph under the node namespace',
                          integer_range=[IntegerRange(from_value=1, to_value=64, step=1)]),
            'updates_per_step': p('updates_per_step', -1.0, 'gradient updates per transition '
                                  '(update-to-data ratio) overriding sac.updates_per_step '
                                  '(-1 = keep)', floating_point_range=[
                                      FloatingPointRange(from_value=-1.0, to_value=64.0)]),
            'startup_timeout_s': p('startup_timeout_s', 60.0, 'wait for sim/reset at start [s]',
                                   floating_point_range=[FloatingPointRange(from_value=1.0,
                                                                            to_value=600.0)]),
        }
        reject_unknown_parameters(self)
        if self.params['vehicles'] > 1 and self.params['background_spin']:
            raise ValueError(f'parameter background_spin:=true with vehicles:='
                             f'{self.params["vehicles"]}: the spin thread serves one vehicle '
                             '(a fleet takes every vehicle\'s messages between updates)')
        from uav_msgs.msg import EpisodeReport
        self.config = self._config()
        n = self.params['vehicles']
        self.namespaces = topics.fleet_namespaces(n) if n > 1 else [None]
        """The vehicles' namespaces; [None] = one vehicle under this node's namespace."""
        self.report_pubs = [self.create_publisher(
            EpisodeReport, topics.AGENT_EPISODE if ns is None else
            topics.fleet_name(ns, topics.AGENT_EPISODE), qos.report_qos())
            for ns in self.namespaces]
        self._report = EpisodeReport()

    def _config(self) -> AgentConfig:
        pr = self.params
        path = pr['config'] or config_file('trainer_sc0.yaml')
        self.config_path = path
        cfg = load_agent_config(path)
        if pr['preset']:
            from uav_agent.config import to_dict
            data = to_dict(cfg)
            data.pop('sac')
            data['preset'] = pr['preset']
            cfg = agent_config_from_dict(data)
        if pr['seed'] >= 0:
            cfg = replace(cfg, seed=pr['seed'])
        t = cfg.trainer
        over = {}
        for key in ('total_steps', 'eval_every_steps', 'eval_starts', 'final_eval_starts'):
            if pr[key] >= 0:
                over[key] = pr[key]
        for key in ('time_budget_s', 'log_every_s', 'observation_timeout_s'):
            if pr[key] >= 0:
                over[key] = pr[key]
        for key in ('run_dir', 'run_name', 'init_from'):
            if pr[key]:
                over[key] = pr[key]
        cfg = replace(cfg, trainer=replace(t, **over))
        if pr['updates_per_step'] >= 0:
            cfg = replace(cfg, sac=replace(cfg.sac, updates_per_step=pr['updates_per_step']))
        if cfg.trainer.init_from:   # a missing start is refused before any node is launched
            from uav_agent.checkpoint import CheckpointError, resolve
            if not resolve(cfg.trainer.init_from).is_file():
                raise CheckpointError(f'trainer.init_from: {cfg.trainer.init_from}: no such '
                                      'checkpoint file')
        if cfg.sac.demos:           # so is a demonstrations file that does not fit the run
            import numpy as np
            from uav_agent import demos
            from uav_agent.learner import make_pwm_map
            demos.load(cfg.sac.demos, cfg, make_pwm_map(cfg).params, np.random.default_rng(0))
        return cfg

    def publish_report(self, stats):
        """Publish ``agent/episode`` of the vehicle that flew a finished episode."""
        from uav_agent.ros.rosconv import fill_episode_report
        self.report_pubs[stats.vehicle].publish(fill_episode_report(self._report, stats))


def _train(node: TrainerNode):
    from uav_agent import session as sess
    from uav_agent.ros.graph import GraphStepper, launch_graph, stop_graph
    from uav_agent.loop import WorldStepper
    cfg = node.config
    log = node.get_logger().info
    tc = cfg.trainer
    run_name = tc.run_name or (f'{cfg.scenario}-{cfg.preset}-s{cfg.seed}-'
                               f'{time.strftime("%Y%m%d-%H%M%S")}')
    run_dir = Path(tc.run_dir) / run_name
    run_dir.mkdir(parents=True, exist_ok=True)
    resume = node.params['resume']
    if resume == 'auto':
        resume = str(run_dir / 'trainer.pt') if (run_dir / 'trainer.pt').is_file() else None
    elif resume == '':
        resume = None
    graph_proc, bag, steppers = None, None, []
    # SIGINT (Ctrl-C) and SIGTERM (docker, systemd, timeout, CI) end the run the same way: the
    # loop stops between two steps, checkpoints and the summary are written, the graph is
    # stopped; the context stays valid meanwhile (rclpy's own handlers would shut it down)
    stop = {'flag': ''}
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda num, _: stop.__setitem__('flag', signal.Signals(num).name))
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        if not node.params['attach']:
            graph = node.params['graph'] or config_file(f'graph_{cfg.scenario.lower()}.yaml')
            bag_dir = node.params['bag_dir'] or os.path.join(
                os.environ.get('UAV_WS', os.getcwd()), 'bags')
            graph_proc, bag, graph_file = launch_graph(
                graph, run_dir, run_name, node.params['record'], cfg.seed, cfg.scenario,
                cfg.airframe, bag_dir, append_bag=resume is not None,
                vehicles=[ns for ns in node.namespaces if ns is not None])
            log(f'launched the graph {graph_file} (from {graph}; launcher pid {graph_proc.pid})')
        steppers = [GraphStepper(node, executor, required_topics(cfg.observation.stage),
                                 timeout_s=tc.observation_timeout_s,
                                 background=node.params['background_spin'],
                                 namespace=ns) for ns in node.namespaces]
        graph_dead = (lambda: graph_proc is not None and graph_proc.poll() is not None)
        for st in steppers:
            st.give_up = graph_dead           # every wait ends when the graph dies
        startup = node.params['startup_timeout_s']

        def not_up(before, otherwise):
            # a startup wait timed out: name a dead graph, else what is missing
            node.get_logger().error(
                f'the graph exited (launcher code {graph_proc.returncode}) before {before}: '
                'see the [launch] lines above' if graph_dead() else otherwise())
            return 1
        if not all(st.wait_for_sim(startup) for st in steppers):
            return not_up(f'{topics.SRV_RESET} was served', lambda: (
                f'no {topics.SRV_RESET} service within {startup:g} s: is the sim up?'))
        if not all(st.wait_for_inputs(startup) for st in steppers):
            return not_up('every step topic was up', lambda: (
                f'not up within {startup:g} s: '
                f'{", ".join(sorted({m for st in steppers for m in st.inputs_missing()}))}'))
        if bag is not None and not all(
                st.wait_for_recorder(startup, pub)
                for st, pub in zip(steppers, node.report_pubs)):
            node.get_logger().warn('the recorder did not subscribe to every step topic within '
                                   f'{startup:g} s: the bag may miss '
                                   'the first messages')
        eval_stepper = None
        if node.params['eval_in_process']:
            # a stage that reads the image codes gets the encoder in the loop in-process too
            # (the node's checkpoint and numbers: uav_agent.codes)
            eval_stepper = WorldStepper(sess.make_world(cfg), encoder=sess.make_encoder(cfg))
            if needs_images(cfg.observation.stage):
                log(f'stage {cfg.observation.stage} reads the image codes: the in-process '
                    'checks run the encoder in the loop')
        if len(steppers) > 1:
            log(f'{len(steppers)} vehicles ({", ".join(node.namespaces)}) into one learner, '
                f'{cfg.sac.updates_per_step:g} updates per transition')
        session = sess.TrainingSession(cfg, steppers, eval_stepper=eval_stepper, log=log,
                                       on_episode=node.publish_report, resume=resume,
                                       run_name=run_name)
        log(f'training {cfg.scenario} with preset {cfg.preset} (seed {cfg.seed}), PWM map '
            f'{session.learner.pwm_map.describe()}; config {node.config_path}; run '
            f'{session.dir}')

        recorder = {'gone_at': None, 'checked': time.monotonic()}

        def watch_recorder():
            # a dead recorder (crash, full disk) must not end training: warn once, go on, and
            # name the stretch the bag misses in the summary
            now = time.monotonic()
            if bag is None or recorder['gone_at'] is not None or now - recorder['checked'] < 2:
                return
            recorder['checked'] = now
            if not all(st.recorder_alive() for st in steppers):
                lr = session.learner
                recorder['gone_at'] = (lr.env_steps, lr.episodes)
                node.get_logger().warn(
                    f'the recorder is gone at step {lr.env_steps} (episode {lr.episodes}): '
                    f'training goes on; the bag {bag} misses everything from here')

        def should_stop():
            if graph_proc is not None and graph_proc.poll() is not None:
                return f'the graph exited (launcher code {graph_proc.returncode})'
            if stop['flag']:
                return f'stopped by {stop["flag"]}'
            watch_recorder()
            return not node.context.ok()
        summary = session.run(should_stop=should_stop)
        if bag is not None and recorder['gone_at'] is None:
            steppers[0].drain([st._pub for st in steppers] + node.report_pubs)   # all in the bag
        for line in sess.summary_text(summary, bag=bag):
            log(line)
        if recorder['gone_at'] is not None:
            step, episode = recorder['gone_at']
            gap = (f'the recorder died at step {step} (episode {episode}); the bag holds steps '
                   f'0-{step} only, steps {step}-{summary.env_steps} are missing')
            (session.dir / 'bag_gap.txt').write_text(gap + '\n')   # for make train's report
            node.get_logger().warn(f'  bag gap: {gap}')
        if summary.stop_reason.startswith('the graph exited'):
            node.get_logger().error(f'{summary.stop_reason}: see the [launch] lines above')
            return 1
        return 0
    finally:
        for st in steppers:
            st.close()
        executor.remove_node(node)
        if graph_proc is not None:
            stop_graph(graph_proc)
        executor.shutdown(timeout_sec=0.0)   # before the node goes: no executor outlives it


def main(args=None):
    """Entry point of ``ros2 run uav_agent trainer``."""
    return run_agent_node(TrainerNode, _train, args)
