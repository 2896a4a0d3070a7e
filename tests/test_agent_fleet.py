"""Several vehicles, one learner: the trainer with ``vehicles:=2`` through the real graph.

Two sim processes (namespaces uav0, uav1) step concurrently in lock-step; one replay buffer and
one learner take both vehicles' transitions; each vehicle has its own recorder and bag, its own
sim time and /tf (remapped under its namespace), and its own ``agent/episode`` reports.
"""
import csv
import json
import os
from pathlib import Path
import signal

import numpy as np
import pytest
import yaml

from test_agent_trainer import _descendants, _trainer_config, TRAINER

ROOT = Path(__file__).resolve().parents[1]


def _counts(bag_dir):
    from mcap.reader import make_reader
    counts = {}
    for path in sorted(Path(bag_dir).glob('*.mcap')):
        with open(path, 'rb') as f:
            for _, channel, _ in make_reader(f).iter_messages():
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def _missing(bag_dir, topic):
    """Describe which of ``topic``'s messages a bag lacks, by the writer's sequence numbers.

    The recorder stores each message's publication sequence number (1, 2, ... per writer): a
    short bag then says whether it lost the first messages (a reader matched late), the last
    (a recorder stopped early) or some in between.
    """
    from mcap.reader import make_reader
    seqs = []
    for path in sorted(Path(bag_dir).glob('*.mcap')):
        with open(path, 'rb') as f:
            seqs += [m.sequence for _, _, m in make_reader(f).iter_messages(topics=[topic])]
    if not seqs:
        return f'{topic}: no messages'
    gaps = sorted(set(range(1, max(seqs) + 1)) - set(seqs))
    return f'{topic}: {len(seqs)} messages, sequence {min(seqs)}..{max(seqs)}, missing {gaps}'


def _fleet_run(spawn, tmp_path, name, params, **trainer):
    """Run the trainer with ``vehicles:=2`` and a bag per vehicle; return its output."""
    cfg = _trainer_config(tmp_path, final_continuous_starts=0, **trainer)
    argv = [TRAINER, '--ros-args', '-p', f'config:={cfg}', '-p', f'run_name:={name}',
            '-p', 'vehicles:=2', '-p', f'bag_dir:={tmp_path / "bags"}']
    for param in params:
        argv += ['-p', param]
    proc = spawn(argv, cwd=tmp_path)
    rc = proc.wait(timeout=300)
    assert rc == 0, proc.output[-4000:]
    return proc.output


@pytest.mark.ros
def test_two_vehicles_train_into_one_buffer_with_a_bag_each(spawn, tmp_path):
    from uav_agent.checkpoint import load_trainer
    from uav_agent.learner import Learner
    steps = 3000
    out = _fleet_run(spawn, tmp_path, 'fleet', ['updates_per_step:=0.5'], total_steps=steps,
                     final_eval_starts=0)
    assert '2 vehicles (uav0, uav1) into one learner, 0.5 updates per transition' in out
    assert f'training finished (step budget): {steps} steps' in out
    run = tmp_path / 'runs' / 'fleet'
    saved, extra = load_trainer(run / 'trainer.pt', Learner)
    per_vehicle = extra['vehicle_steps']
    # both vehicles' transitions are in the one buffer: the split is even (lock-step, one step
    # of each per iteration) and adds up to what the buffer holds
    assert len(per_vehicle) == 2 and sum(per_vehicle) == saved.env_steps == len(saved.buffer)
    assert abs(per_vehicle[0] - per_vehicle[1]) <= 1, per_vehicle
    assert f'vehicles:           2, steps {per_vehicle[0]} + {per_vehicle[1]}' in out
    # the update-to-data ratio is per transition, whatever the number of vehicles
    learned = saved.env_steps - saved.config.sac.learning_starts
    assert abs(saved.sac.updates - 0.5 * learned) <= 2, (saved.sac.updates, learned)
    assert saved.config.sac.updates_per_step == 0.5
    # each vehicle's own world: different seeds, so different starts
    rows = list(csv.DictReader(open(run / 'episodes.csv')))
    by_vehicle = {k: [r for r in rows if r['vehicle'] == str(k)] for k in (0, 1)}
    assert by_vehicle[0] and by_vehicle[1], rows[:3]
    assert sum(int(r['steps']) for r in by_vehicle[0]) <= per_vehicle[0]
    # the written graph: every node once per vehicle, the global topics under its namespace
    graph = yaml.safe_load((run / 'graph.yaml').read_text())
    nodes = [a['node'] for a in graph['launch'] if 'node' in a]
    assert sorted((n['exec'], n['namespace']) for n in nodes) == [
        ('recorder', 'uav0'), ('recorder', 'uav1'), ('sim_node', 'uav0'), ('sim_node', 'uav1')]
    sims = {n['namespace']: n for n in nodes if n['exec'] == 'sim_node'}
    seeds = {ns: [p['value'] for p in n['param'] if p.get('name') == 'seed'][-1]
             for ns, n in sims.items()}
    assert seeds == {'uav0': 2, 'uav1': 1002}
    assert {'from': '/clock', 'to': '/uav1/clock'} in sims['uav1']['remap']
    # one bag per vehicle, each with that vehicle's messages only: every command it was sent,
    # every episode report, its own clock and /tf
    for k, ns in enumerate(('uav0', 'uav1')):
        counts = _counts(tmp_path / 'bags' / 'fleet' / ns)
        assert counts.get(f'/{ns}/motors/command', 0) >= per_vehicle[k], counts
        assert counts.get(f'/{ns}/odom', 0) >= per_vehicle[k]
        assert counts.get(f'/{ns}/agent/episode', 0) == len(by_vehicle[k])
        assert counts.get(f'/{ns}/clock', 0) > 0 and counts.get(f'/{ns}/tf', 0) > 0
        other = 'uav1' if ns == 'uav0' else 'uav0'
        assert not [t for t in counts if t.startswith(f'/{other}/') or t in ('/clock', '/tf')]
    assert '[launch] all nodes exited' in out


@pytest.mark.ros
def test_a_fleets_checks_through_the_graph_fly_vehicle_0_only(spawn, tmp_path):
    """``vehicles:=2 eval_in_process:=false`` (README, Known limits): the final test's episodes
    are flown through uav0's sim; uav1's bag holds its training commands and nothing else."""
    from uav_agent.checkpoint import load_trainer
    from uav_agent.learner import Learner
    _fleet_run(spawn, tmp_path, 'fleval', ['eval_in_process:=false'], total_steps=400,
               final_eval_starts=3)
    saved, extra = load_trainer(tmp_path / 'runs' / 'fleval' / 'trainer.pt', Learner)
    steps = extra['vehicle_steps']
    final = json.loads((tmp_path / 'runs' / 'fleval' / 'final_eval.json').read_text())
    assert final['last']['episodes'] == 3, final
    flown = [_counts(tmp_path / 'bags' / 'fleval' / ns).get(f'/{ns}/motors/command', 0)
             for ns in ('uav0', 'uav1')]
    # every training step is one command; the final test's episodes add uav0's only (each at
    # least one command)
    bags = tmp_path / 'bags' / 'fleval'
    why = [_missing(bags / ns, f'/{ns}/motors/command') for ns in ('uav0', 'uav1')]
    assert flown[1] == steps[1], (flown, steps, why)
    assert flown[0] >= steps[0] + 3, (flown, steps, why)


@pytest.mark.ros
def test_a_dead_sim_of_a_fleet_stops_the_run_with_a_checkpoint_of_both_vehicles(spawn, tmp_path):
    """kill -9 of uav1's sim: its graph ends (on_exit: shutdown), the trainer names it, saves
    the checkpoint with both vehicles' steps and exits 1 instead of waiting on the dead one."""
    from uav_agent.checkpoint import load_trainer
    from uav_agent.learner import Learner
    cfg = _trainer_config(tmp_path, total_steps=100000, final_eval_starts=0)
    trainer = spawn([TRAINER, '--ros-args', '-p', f'config:={cfg}', '-p', 'run_name:=dead',
                     '-p', 'vehicles:=2', '-p', 'record:=false'], cwd=tmp_path)
    trainer.wait_for(lambda out: out.count('steps/s') >= 3, timeout=90)
    sims = [p for p, cmd in _descendants(trainer.popen.pid).items()
            if '/sim_node ' in cmd and '__ns:=/uav1' in cmd]
    assert len(sims) == 1, _descendants(trainer.popen.pid)
    os.kill(sims[0], signal.SIGKILL)
    rc = trainer.wait(timeout=60)
    out = trainer.output
    assert rc == 1 and 'training finished (the graph exited' in out, out[-3000:]
    assert 'node sim (on_exit: shutdown) exited' in out
    saved, extra = load_trainer(tmp_path / 'runs' / 'dead' / 'trainer.pt', Learner)
    assert min(extra['vehicle_steps']) > 0 and sum(extra['vehicle_steps']) == saved.env_steps


@pytest.mark.ros
def test_a_fleet_run_resumes_every_vehicle_from_its_checkpoint(spawn, tmp_path):
    """The same command with a larger budget continues the run: the checkpoint's per-vehicle
    step counts go on from where they were, in one buffer."""
    from uav_agent.checkpoint import load_trainer
    from uav_agent.learner import Learner
    argv = [TRAINER, '--ros-args', '-p', 'run_name:=again', '-p', 'vehicles:=2',
            '-p', 'record:=false']
    first = spawn(argv + ['-p', f'config:={_trainer_config(tmp_path, total_steps=400)}'],
                  cwd=tmp_path)
    assert first.wait(timeout=150) == 0, first.output[-3000:]
    second = spawn(argv + ['-p', f'config:={_trainer_config(tmp_path, total_steps=1000)}'],
                   cwd=tmp_path)
    assert second.wait(timeout=150) == 0, second.output[-3000:]
    assert 'resumed from' in second.output and '400 steps' in second.output
    saved, extra = load_trainer(tmp_path / 'runs' / 'again' / 'trainer.pt', Learner)
    assert extra['vehicle_steps'] == [500, 500] and len(saved.buffer) == saved.env_steps == 1000


@pytest.mark.ros
def test_a_fleet_refuses_the_spin_thread_by_name(spawn, tmp_path):
    trainer = spawn([TRAINER, '--ros-args', '-p', 'vehicles:=2', '-p', 'background_spin:=true'],
                    cwd=tmp_path)
    rc = trainer.wait(timeout=60)
    assert rc != 0 and 'background_spin:=true with vehicles:=2' in trainer.output, \
        trainer.output[-2000:]
    assert not (tmp_path / 'runs').exists()      # refused before anything was launched


def test_fleet_runner_with_one_vehicle_is_the_episode_runner_bit_for_bit():
    """N = 1 is today's trainer: the fleet loop over one vehicle records the same transitions
    and learns the same weights as the one-vehicle runner (in-process worlds, same seed)."""
    import torch

    from uav_agent.config import agent_config_from_dict
    from uav_agent.learner import Learner, make_task
    from uav_agent.loop import EpisodeRunner, FleetRunner, WorldStepper
    from uav_agent.session import make_world

    def run(fleet):
        cfg = agent_config_from_dict({'seed': 5, 'sac': {'learning_starts': 50,
                                                         'batch_size': 32}})
        learner = Learner(cfg)
        world = make_world(cfg)
        runner = EpisodeRunner(learner, WorldStepper(world), make_task(cfg, learner.pwm_map),
                               seed=cfg.seed)
        loop = FleetRunner([runner]) if fleet else runner
        for _ in range(400):
            loop.step()
        world.close()
        n = len(learner.buffer)
        return learner.buffer.obs[:n].copy(), learner.sac.actor.trunk[0].weight.detach().clone()
    obs_a, w_a = run(False)
    obs_b, w_b = run(True)
    assert np.array_equal(obs_a, obs_b) and torch.equal(w_a, w_b)


def test_a_vehicle_that_does_not_answer_is_cut_and_the_others_go_on():
    """Vehicle 1's state does not come (and then its reset once): its episode is cut and
    started again, vehicle 0 records every step, and every command sent gets its transition."""
    from uav_agent.config import agent_config_from_dict
    from uav_agent.errors import ObservationTimeout
    from uav_agent.learner import Learner, make_task
    from uav_agent.loop import EpisodeRunner, FleetRunner, WorldStepper
    from uav_agent.session import make_world
    from uav_agent.task import EndReason
    cfg = agent_config_from_dict({'seed': 3, 'sac': {'learning_starts': 10 ** 6}})
    learner = Learner(cfg)

    class Flaky(WorldStepper):
        receives = resets = 0

        def receive(self):
            Flaky.receives += 1
            if Flaky.receives == 5:
                raise ObservationTimeout('missing topic(s): odom', ('odom',))
            return super().receive()

        def reset(self, **kw):
            Flaky.resets += 1
            if Flaky.resets == 2:           # the reset right after the cut fails once
                raise ObservationTimeout('no answer from sim/reset', ('sim/reset',))
            return super().reset(**kw)
    worlds = [make_world(cfg), make_world(cfg)]
    ends = []
    runners = [EpisodeRunner(learner, st, make_task(cfg, learner.pwm_map), ends.append,
                             seed=k, vehicle=k)
               for k, st in enumerate((WorldStepper(worlds[0]), Flaky(worlds[1])))]
    fleet = FleetRunner(runners)
    raised = 0
    for _ in range(10):
        try:
            fleet.step()
        except ObservationTimeout:
            raised += 1
    for w in worlds:
        w.close()
    assert raised == 2 and fleet.steps == [10, 4 + 4]      # 4 before the cut, 4 after
    assert learner.env_steps == 18 == len(learner.buffer)
    assert [(e.vehicle, e.end_reason) for e in ends] == [(1, EndReason.OBSERVATION_TIMEOUT)]


def test_fleet_names_and_namespaces():
    from uav_common import topics
    assert topics.fleet_namespaces(1) == ['uav']
    assert topics.fleet_namespaces(3) == ['uav0', 'uav1', 'uav2']
    assert topics.fleet_name('uav1', topics.CLOCK) == '/uav1/clock'
    assert topics.fleet_name('uav1', topics.MOTOR_COMMAND) == '/uav1/motors/command'
    assert dict(topics.fleet_remaps('uav0'))['/tf'] == '/uav0/tf'
    with pytest.raises(ValueError, match='vehicles:=0'):
        topics.fleet_namespaces(0)
