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


@pytest.mark.ros
def test_trainer_resumes_after_kill_9(spawn, tmp_path):
    cfg = _trainer_config(tmp_path, total_steps=100000, final_eval_starts=0)
    argv = [TRAINER, '--ros-args', '-p', f'config:={cfg}', '-p', 'run_name:=crash',
            '-p', 'record:=false']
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
    # the launcher of the killed trainer takes its graph down (parent-death signal)
    second = spawn(argv + ['-p', 'total_steps:=' + str(saved.env_steps + 200)],
                   cwd=tmp_path)
    rc = second.wait(timeout=150)
    out = second.output
    assert rc == 0, out[-4000:]
    assert f'resumed from {ckpt}' in out
    m = re.search(r'resumed from \S+: (\d+) steps', out)
    assert m and int(m.group(1)) >= saved.env_steps
    assert f'training finished (step budget): {saved.env_steps + 200} steps' in out
