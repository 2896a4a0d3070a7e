"""Trainer node as a process: smoke run and resume after kill -9.

The smoke run launches the graph (sim + recorder), writes bag, checkpoints and TensorBoard files
and exits 0 with its summary.
"""
import csv
from pathlib import Path
import re
import signal
import time

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
TRAINER = str(ROOT / 'install/uav_agent/lib/uav_agent/trainer')


def _trainer_config(tmp_path, **trainer):
    cfg = {'preset': 'fast', 'seed': 2, 'scenario': 'SC0',
           'sac': {'learning_starts': 100, 'batch_size': 64, 'q_hidden': [32, 32]},
           'trainer': dict({'total_steps': 300, 'time_budget_s': 0, 'log_every_s': 0.1,
                            'eval_every_steps': 0, 'final_eval_starts': 2,
                            'final_continuous_starts': 2,
                            'checkpoint_every_s': 1.0, 'run_dir': str(tmp_path / 'runs')},
                           **trainer)}
    path = tmp_path / 'trainer.yaml'
    path.write_text(yaml.safe_dump(cfg))
    return path


@pytest.mark.ros
def test_trainer_smoke_run_launches_graph_records_and_exits_clean(spawn, tmp_path):
    from uav_agent.checkpoint import load_actor
    cfg = _trainer_config(tmp_path)
    # integers for float parameters are taken, as ROS users type them (scripts/train.sh)
    trainer = spawn([TRAINER, '--ros-args', '-p', f'config:={cfg}', '-p', 'run_name:=smoke',
                     '-p', f'bag_dir:={tmp_path / "bags"}', '-p', 'time_budget_s:=600'],
                    cwd=tmp_path)
    rc = trainer.wait(timeout=150)
    out = trainer.output
    assert rc == 0, out[-4000:]
    run = tmp_path / 'runs' / 'smoke'
    assert 'training finished (step budget): 300 steps' in out
    assert f'trainer checkpoint: {run / "trainer.pt"}' in out
    assert f'bag:                {tmp_path / "bags" / "smoke"}' in out
    assert 'steps/s' in out and 'ETA' in out
    assert (run / 'trainer.pt').is_file() and (run / 'actor.pt').is_file()
    assert list((run / 'tb').glob('events.out.tfevents.*'))
    rows = list(csv.DictReader(open(run / 'episodes.csv')))
    assert rows and int(rows[-1]['env_steps']) <= 300
    actor, config, _, meta = load_actor(run / 'actor.pt')
    assert meta['env_steps'] == 300 and config.seed == 2
    bags = list((tmp_path / 'bags' / 'smoke').glob('*.mcap'))
    assert bags and bags[0].stat().st_size > 10_000
    from mcap.reader import make_reader
    counts = {}
    with open(bags[0], 'rb') as f:
        for _, channel, _ in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    # every command and every episode report of the run landed in the bag
    assert counts.get('/uav/motors/command', 0) >= 300
    assert counts.get('/uav/agent/episode', 0) == len(rows)
    assert counts.get('/uav/odom', 0) >= 300
    # every node of the graph was stopped
    assert '[launch] all nodes exited' in out


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT])
@pytest.mark.ros
def test_trainer_stops_on_sigterm_and_sigint_with_checkpoint_summary_and_closed_bag(
        spawn, tmp_path, sig):
    """docker, systemd, CI and ``timeout`` send SIGTERM, a user Ctrl-C: both checkpoint,
    print the summary, stop the graph (the bag is closed) and exit 0."""
    from uav_agent.checkpoint import load_actor, load_trainer
    from uav_agent.learner import Learner
    from uav_bag import bag_info
    cfg = _trainer_config(tmp_path, total_steps=100000, final_eval_starts=0,
                          checkpoint_every_s=600.0)
    trainer = spawn([TRAINER, '--ros-args', '-p', f'config:={cfg}', '-p', 'run_name:=stop',
                     '-p', f'bag_dir:={tmp_path / "bags"}'], cwd=tmp_path)
    trainer.wait_for(lambda out: out.count('steps/s') >= 3, timeout=90)
    trainer.signal(sig)
    assert trainer.wait(timeout=60) == 0, trainer.output[-3000:]
    out = trainer.output
    run = tmp_path / 'runs' / 'stop'
    assert f'training finished (stopped by {sig.name})' in out, out[-3000:]
    assert f'trainer checkpoint: {run / "trainer.pt"}' in out
    saved, _ = load_trainer(run / 'trainer.pt', Learner)
    _, _, _, meta = load_actor(run / 'actor.pt')
    assert saved.env_steps > 0 and meta['env_steps'] == saved.env_steps
    info = bag_info(tmp_path / 'bags' / 'stop')
    # every command of the run is in the closed bag
    assert info.complete and info.topics['/uav/motors/command'].message_count >= \
        saved.env_steps
    assert '[launch] all nodes exited' in out


@pytest.mark.ros
def test_trainer_resumes_after_kill_9_with_recording_and_continuous_logs(spawn, tmp_path):
    """kill -9, then the same command: training, bag and logs continue from the checkpoint.

    The bag gets a second file beside the first; episodes.csv and TensorBoard drop what was
    logged after the checkpoint (the stretch the kill lost), so their steps never go back.
    """
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from uav_bag import bag_info
    cfg = _trainer_config(tmp_path, total_steps=100000, final_eval_starts=0,
                          checkpoint_every_s=2.0)
    argv = [TRAINER, '--ros-args', '-p', f'config:={cfg}', '-p', 'run_name:=crash',
            '-p', f'bag_dir:={tmp_path / "bags"}']
    first = spawn(argv, cwd=tmp_path)
    first.wait_for(lambda out: out.count('steps/s') >= 3, timeout=90)
    ckpt = tmp_path / 'runs' / 'crash' / 'trainer.pt'
    deadline = time.monotonic() + 30
    while not ckpt.is_file() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert ckpt.is_file(), first.output[-3000:]
    time.sleep(1.5)
    first.signal(signal.SIGKILL)
    first.wait(timeout=10)
    from uav_agent.checkpoint import load_trainer
    from uav_agent.learner import Learner
    saved, _ = load_trainer(ckpt, Learner)
    assert saved.env_steps > 0
    time.sleep(2.0)   # the launcher of the killed trainer takes its graph down (parent death)
    before = bag_info(tmp_path / 'bags' / 'crash').message_count
    second = spawn(argv + ['-p', 'total_steps:=' + str(saved.env_steps + 200)],
                   cwd=tmp_path)
    rc = second.wait(timeout=150)
    out = second.output
    assert rc == 0, out[-4000:]
    assert f'resumed from {ckpt}' in out
    m = re.search(r'resumed from \S+: (\d+) steps', out)
    assert m and int(m.group(1)) >= saved.env_steps
    assert f'training finished (step budget): {saved.env_steps + 200} steps' in out
    assert 'appending to' in out
    bag = tmp_path / 'bags' / 'crash'
    assert sorted(p.name for p in bag.glob('*.mcap')) == ['crash.mcap', 'crash_1.mcap']
    info = bag_info(bag)
    assert info.message_count > before and info.topics['/uav/motors/command'].message_count \
        >= saved.env_steps + 200
    run = tmp_path / 'runs' / 'crash'
    steps = [int(r['env_steps']) for r in csv.DictReader(open(run / 'episodes.csv'))]
    assert steps == sorted(steps) and steps[-1] <= saved.env_steps + 200
    acc = EventAccumulator(str(run / 'tb'))
    acc.Reload()
    tb_steps = [e.step for e in acc.Scalars('episode/return')]
    assert tb_steps == sorted(tb_steps) and len(tb_steps) == len(steps)


def _descendants(pid):
    """{pid: cmdline} of every process below ``pid`` (its graph: launcher, sim, recorder)."""
    import os
    parent = {}
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            try:
                stat = open(f'/proc/{entry}/stat').read()
                parent[int(entry)] = int(stat.rsplit(')', 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    out, todo = {}, [pid]
    while todo:
        p = todo.pop()
        for child, ppid in parent.items():
            if ppid == p and child not in out:
                try:
                    out[child] = open(f'/proc/{child}/cmdline').read().replace('\0', ' ')
                except OSError:
                    continue
                todo.append(child)
    return out


def _graph_node(trainer, executable):
    pids = [p for p, cmd in _descendants(trainer.popen.pid).items()
            if f'/{executable} ' in cmd and '__node:=' in cmd]
    assert len(pids) == 1, _descendants(trainer.popen.pid)
    return pids[0]


@pytest.mark.ros
def test_trainer_survives_a_dead_recorder_and_names_the_bag_gap(spawn, tmp_path):
    import os
    cfg = _trainer_config(tmp_path, total_steps=4000, final_eval_starts=0)
    trainer = spawn([TRAINER, '--ros-args', '-p', f'config:={cfg}', '-p', 'run_name:=gap',
                     '-p', f'bag_dir:={tmp_path / "bags"}'], cwd=tmp_path)
    trainer.wait_for(lambda out: out.count('steps/s') >= 3, timeout=90)
    # the DDS lease (5 s) must expire before the run ends: 4,000 steps are ~20 s idle
    os.kill(_graph_node(trainer, 'recorder'), signal.SIGKILL)
    assert trainer.wait(timeout=150) == 0, trainer.output[-3000:]
    out = trainer.output
    assert 'training finished (step budget): 4000 steps' in out
    m = re.search(r'the recorder is gone at step (\d+)', out)
    assert m and 0 < int(m.group(1)) < 4000, out[-3000:]
    assert f'bag gap: the recorder died at step {m.group(1)}' in out
    assert f'steps {m.group(1)}-4000 are missing' in out
    # the file scripts/train.sh prints at the end of make train's report
    gap = (tmp_path / 'runs' / 'gap' / 'bag_gap.txt').read_text()
    assert f'steps {m.group(1)}-4000 are missing' in gap


@pytest.mark.ros
def test_trainer_reports_a_dead_sim_within_5_s_naming_it(spawn, tmp_path):
    import os
    cfg = _trainer_config(tmp_path, total_steps=100000, final_eval_starts=0)
    trainer = spawn([TRAINER, '--ros-args', '-p', f'config:={cfg}', '-p', 'run_name:=nosim',
                     '-p', 'record:=false'], cwd=tmp_path)
    trainer.wait_for(lambda out: out.count('steps/s') >= 3, timeout=90)
    os.kill(_graph_node(trainer, 'sim_node'), signal.SIGKILL)
    t0 = time.monotonic()
    trainer.wait_for(lambda out: 'node sim (on_exit: shutdown) exited' in out, timeout=5)
    assert time.monotonic() - t0 <= 5.0
    rc = trainer.wait(timeout=60)
    out = trainer.output
    assert rc == 1 and 'training finished (the graph exited' in out, out[-3000:]
    assert 'observation timeout' not in out             # not mistaken for a slow step
    assert (tmp_path / 'runs' / 'nosim' / 'trainer.pt').is_file()   # checkpointed on the way


@pytest.mark.ros
def test_trainer_finds_its_configuration_in_share_without_the_workspace(tmp_path):
    """A real install: UAV_WS unset, run from elsewhere; the trainer's config, its graph and
    the graph's parameter files (recorder.yaml of uav_bag) come from share/<pkg>/config."""
    import os
    import subprocess
    env = {k: v for k, v in os.environ.items() if k != 'UAV_WS'}
    proc = subprocess.run([TRAINER, '--ros-args', '-p', 'time_budget_s:=20', '-p',
                           'final_eval_starts:=0', '-p', 'eval_every_steps:=0'],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    share = 'install/uav_agent/share/uav_agent/config'
    assert f'{share}/trainer_sc0.yaml' in out and f'{share}/graph_sc0.yaml' in out, out[-3000:]
    assert 'training finished (time budget)' in out
    # the recorder found recorder.yaml through uav_bag's share (else the launch fails)
    assert any((tmp_path / 'bags').glob('*/*.mcap'))


@pytest.mark.ros
def test_a_graph_that_dies_at_startup_is_named_not_waited_for(spawn, tmp_path):
    """The trainer's startup waits end when its graph exits: a sim refused for a bad scenario
    makes the launcher stop, and the trainer says so (exit 1) instead of waiting out
    ``startup_timeout_s`` for ``sim/reset``."""
    graph = tmp_path / 'bad_graph.yaml'
    graph.write_text(yaml.safe_dump({'launch': [{'node': {
        'pkg': 'uav_sim', 'exec': 'sim_node', 'name': 'sim', 'namespace': 'uav',
        'on_exit': 'shutdown', 'param': [{'name': 'mode', 'value': 'lockstep'},
                                         {'name': 'physics_hz', 'value': 250}]}}]}))
    t0 = time.monotonic()
    proc = spawn([TRAINER, '--ros-args', '-p', f'graph:={graph}', '-p', 'record:=false',
                  '-p', f'run_dir:={tmp_path}/runs', '-p', 'startup_timeout_s:=120.0'],
                 cwd=tmp_path)
    assert proc.wait(90) == 1, proc.output[-3000:]
    assert time.monotonic() - t0 < 60        # not the 120 s startup timeout
    assert 'before sim/reset was served: see the [launch] lines above' in proc.output, \
        proc.output[-3000:]


@pytest.mark.ros
def test_attach_drives_nodes_started_by_hand_with_the_readme_commands(spawn, tmp_path):
    """The README's ``ros2 run uav_agent trainer --ros-args -p attach:=true`` on one host:
    the trainer starts no graph of its own, drives the sim node started by hand in the default
    namespace, and ends on its step budget with that sim still serving."""
    ros2 = str(ROOT / 'scripts/bin/ros2')
    sim = spawn([ros2, 'run', 'uav_sim', 'sim_node', '--ros-args', '-r', '__ns:=/uav',
                 '-p', 'rangers:=false'])
    sim.wait_line('sim ready', timeout=60)
    cfg = _trainer_config(tmp_path, final_eval_starts=0, final_continuous_starts=0)
    trainer = spawn([ros2, 'run', 'uav_agent', 'trainer', '--ros-args', '-p', 'attach:=true',
                     '-p', f'config:={cfg}', '-p', 'run_name:=attached'], cwd=tmp_path)
    assert trainer.wait(timeout=150) == 0, trainer.output[-4000:]
    out = trainer.output
    assert 'training finished (step budget): 300 steps' in out, out[-3000:]
    assert 'launched the graph' not in out and '[launch]' not in out
    rows = list(csv.DictReader(open(tmp_path / 'runs' / 'attached' / 'episodes.csv')))
    assert rows and int(rows[-1]['env_steps']) <= 300
    assert sim.popen.poll() is None          # the hand-started sim is still serving
