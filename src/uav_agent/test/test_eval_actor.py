"""`evaluate` on a real SAC actor checkpoint: the report's figures equal the trainer's own eval."""
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from uav_agent.config import agent_config_from_dict


def _actor_checkpoint(tmp_path, seed=5):
    from uav_agent import checkpoint
    from uav_agent.learner import Learner
    cfg = agent_config_from_dict({
        'seed': seed, 'sac': {'batch_size': 32, 'buffer_size': 2000, 'learning_starts': 100,
                              'q_hidden': [32, 32], 'policy_hidden': [16, 16]},
        'trainer': {'total_steps': 300, 'eval_every_steps': 0, 'final_eval_starts': 0}})
    learner = Learner(cfg)
    path = checkpoint.save_actor(tmp_path / 'actor.pt', learner.sac.actor, cfg,
                                 learner.pwm_map.params)
    return path, learner


def test_protocol_actor_scores_equal_the_trainer_evaluation(tmp_path):
    from uav_agent.evaluation import metrics, protocol
    from uav_agent.evaluation.protocol import evaluate
    from uav_agent.loop import corner_starts, WorldStepper
    from uav_agent.learner import make_task
    from uav_agent.session import make_world
    path, learner = _actor_checkpoint(tmp_path)
    starts = corner_starts()[::54]          # 4 of the 216 corners
    world = make_world(learner.config)
    task = make_task(learner.config, learner.pwm_map)
    actor = learner.sac.actor

    def act(obs):
        with torch.inference_mode():
            return actor(torch.from_numpy(obs)[None])[0].numpy()
    ref = evaluate(act, WorldStepper(world), task, learner.pwm_map, starts)
    policy = protocol.ActorPolicy(path)
    specs = [protocol.EpisodeSpec(label=f'c{i}', seed=None, start=s)
             for i, s in enumerate(starts)]
    trajs = protocol.run_in_process(policy, specs, world, learner.config.task)
    world.close()
    per, summary = metrics.evaluate_episodes(trajs)
    assert summary.episodes == ref.episodes == 4
    assert summary.mean['mean_distance'] == pytest.approx(ref.mean_distance, rel=1e-9)
    assert summary.mean['episode_return'] == pytest.approx(ref.mean_return, rel=1e-9)
    assert np.isclose(summary.rates['survival_rate'], ref.survival_rate)


def test_evaluate_cli_on_an_actor_checkpoint_and_a_corrupt_one(tmp_path):
    path, _ = _actor_checkpoint(tmp_path)
    res = subprocess.run([sys.executable, '-m', 'uav_agent.evaluation.cli', '--policy',
                          str(path), '--scenario', 'SC0', '--limit', '2', '--out',
                          str(tmp_path / 'rep')], capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stderr[-3000:]
    assert 'SAC actor' in (tmp_path / 'rep' / 'report.md').read_text()
    bad = tmp_path / 'bad.pt'
    bad.write_bytes(path.read_bytes()[:100] if hasattr(path, 'read_bytes')
                    else open(path, 'rb').read()[:100])
    res = subprocess.run([sys.executable, '-m', 'uav_agent.evaluation.cli', '--policy',
                          str(bad), '--out', str(tmp_path / 'rep2')], capture_output=True,
                         text=True, timeout=240)
    assert res.returncode == 2 and 'bad.pt' in res.stderr, res.stderr


def test_zeroed_groups_reach_the_actor_as_zero_and_unknown_ones_are_refused(tmp_path):
    from uav_agent.errors import AgentConfigError
    from uav_agent.evaluation import protocol
    from uav_agent.observation import SLICES, zero_mask
    path, _ = _actor_checkpoint(tmp_path)
    mask = zero_mask(['rangers', 'UAV_Global_Limit'])
    assert mask.sum() == 11 and mask[SLICES['UAV_Ultrasonic_Sensors']].all()
    assert zero_mask(['codes']).sum() == 17          # 4 x 4 codes + the loss rate
    seen = []
    plain, ablated = protocol.ActorPolicy(path), protocol.ActorPolicy(path, zero=['rangers'])
    for policy in (plain, ablated):
        actor = policy.actor
        policy.actor = lambda x, actor=actor: (seen.append(x.clone()), actor(x))[1]
    obs = np.arange(54, dtype=np.float32) / 54 + 0.1
    a_plain, a_ablated = plain._forward(obs), ablated._forward(obs)
    assert torch.equal(seen[0][0], torch.from_numpy(obs))
    rangers = torch.from_numpy(zero_mask(['rangers']))
    assert (seen[1][0, rangers] == 0).all() and (seen[0][0, rangers] != 0).all()
    assert torch.equal(seen[1][0, ~rangers], seen[0][0, ~rangers])
    assert not np.allclose(a_plain, a_ablated)
    with pytest.raises(AgentConfigError, match="unknown observation group 'sonar'.*rangers"):
        protocol.ActorPolicy(path, zero=['sonar'])
    res = subprocess.run([sys.executable, '-m', 'uav_agent.evaluation.cli', '--policy',
                          str(path), '--zero', 'sonar', '--out', str(tmp_path / 'rep')],
                         capture_output=True, text=True, timeout=240)
    assert res.returncode == 2 and "unknown observation group 'sonar'" in res.stderr, res.stderr


def test_evaluate_seed_picks_the_sampled_episodes_and_zero_takes_several_groups(tmp_path):
    """``evaluate --seed S``: sampled episode i is world draw S + i (docs/curriculum.md's 200 other
    episodes are ``--seed 300 --episodes 200``); ``--zero rangers,codes`` on the command line
    reaches a camera stage's actor (the report names both groups); ``sc0`` flies SC1."""
    import csv
    from uav_agent.evaluation.cli import main

    def episodes(name, *extra):
        out = tmp_path / name
        assert main(['--policy', 'pid', '--scenario', 'SC1', '--out', str(out), *extra]) == 0
        return [(r['end_reason'], r['steps'], r['episode_return'], r['shortest_path'])
                for r in csv.DictReader(open(out / 'episodes.csv'))]

    from_300 = episodes('s300', '--seed', '300', '--episodes', '2')
    assert episodes('s301', '--seed', '301', '--episodes', '1') == from_300[1:]
    assert episodes('s7', '--episodes', '2') != from_300                # default seed 7
    assert main(['--policy', 'sc2', '--scenario', 'SC2', '--episodes', '1', '--zero',
                 'rangers,codes', '--out', str(tmp_path / 'zero')]) == 0
    assert 'SAC actor sc2, rangers+codes zeroed' in (tmp_path / 'zero' / 'report.md').read_text()
    assert main(['--policy', 'sc2', '--scenario', 'SC2', '--episodes', '1', '--out',
                 str(tmp_path / 'all')]) == 0
    paths = [json.loads((tmp_path / d / 'metrics.json').read_text())['episodes'][0][
        'travelled_path'] for d in ('zero', 'all')]
    assert paths[0] != paths[1]                 # the actor flew other inputs
    assert main(['--policy', 'sc2', '--scenario', 'SC2', '--episodes', '1', '--avoid-side',
                 'afresh', '--out', str(tmp_path / 'side')]) == 2     # no avoidance to rule
    # an earlier stage's actor on a later scenario (docs/curriculum.md's sc0 on SC1: its
    # observation)
    assert main(['--policy', 'sc0', '--scenario', 'SC1', '--episodes', '1', '--out',
                 str(tmp_path / 'sc0')]) == 0
    assert 'SAC actor sc0' in (tmp_path / 'sc0' / 'report.md').read_text()
