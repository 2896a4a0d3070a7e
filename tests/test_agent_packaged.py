"""The packaged SC0 actor (``uav_agent/data/policies/sc0.pt``): it resolves by name in every
place a checkpoint is taken, it is installed with the package, and it flies."""
import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT


def test_packaged_sc0_is_listed_small_and_has_a_model_card():
    from uav_agent import checkpoint
    assert 'sc0' in checkpoint.packaged_policies()
    path = checkpoint.resolve('sc0')
    assert path == checkpoint.POLICY_DIR / 'sc0.pt' and path.stat().st_size < 600_000
    card = (checkpoint.POLICY_DIR / 'sc0.md').read_text()
    for needed in ('seed', 'make train', 'corner', 'continuous', 'steady'):
        assert needed in card, needed
    actor, cfg, pwm, meta = checkpoint.load_actor('sc0')
    assert cfg.scenario == 'SC0' and cfg.sac.critic_layer_norm and meta['env_steps'] > 0
    _, weights, _ = checkpoint.load_start('sc0')     # the critics travel with it
    assert {'actor', 'q', 'q_target', 'log_alpha'} <= set(weights)


def test_packaged_sc0_flies_the_fresh_continuous_starts():
    """The model card's claim on the 100 fresh continuous starts (never used for selection)."""
    from uav_agent.evaluation import metrics, protocol
    from uav_sim.world import World, WorldConfig
    policy = protocol.ActorPolicy('sc0')
    world = World(WorldConfig(scenario='SC0', airframe=policy.config.airframe, rangers=False))
    specs = protocol.build_protocol(protocol.ProtocolConfig(corners=False, continuous=100))
    trajs = protocol.run_in_process(policy, specs, world, policy.config.task)
    world.close()
    _, summary = metrics.evaluate_episodes(trajs)
    assert summary.rates['survival_rate'] == 1.0
    assert summary.mean['mean_distance'] <= 0.22
    assert np.isfinite(summary.mean['ss_error'])


def test_evaluate_cli_takes_the_packaged_name(tmp_path):
    res = subprocess.run([sys.executable, '-m', 'uav_agent.evaluation.cli', '--policy', 'sc0',
                          '--no-corners', '--continuous', '4', '--out', str(tmp_path / 'r')],
                         capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stderr[-2000:]
    assert '4 episodes, survival 100.0 %' in res.stdout and 'steady error' in res.stdout
    assert 'evaluate: 4/4 episodes' in res.stderr and 'ETA 0 s' in res.stderr   # progress
    report = (tmp_path / 'r' / 'report.md').read_text()
    assert '4 continuous' in report and 'sc0' in report
    bad = subprocess.run([sys.executable, '-m', 'uav_agent.evaluation.cli', '--policy', 'sc9',
                          '--out', str(tmp_path / 'x')], capture_output=True, text=True,
                         timeout=240)
    assert bad.returncode == 2
    assert 'sc9: no such checkpoint file, and no packaged policy' in bad.stderr
    assert ('packaged: sc0, sc1, sc1apg, sc1apgc, sc1apgd, sc1apgh, sc2, sc2apg, sc2apgb, '
            'sc2apgf, sc2apgs, sc2t, sc3, sc3apg, sc3t') in bad.stderr
    assert 'Traceback' not in bad.stderr


@pytest.mark.ros
def test_policy_node_flies_the_packaged_actor_by_name(spawn):
    sim = spawn([str(ROOT / 'install/uav_sim/lib/uav_sim/sim_node'), '--ros-args', '-r',
                 '__ns:=/uav', '-p', 'rangers:=false'])
    sim.wait_line('sim ready', timeout=60)
    policy = spawn([str(ROOT / 'install/uav_agent/lib/uav_agent/policy'), '--ros-args', '-r',
                    '__ns:=/uav', '-p', 'checkpoint:=sc0', '-p', 'episodes:=2'])
    assert policy.wait(timeout=120) == 0, policy.output[-3000:]
    out = policy.output
    assert 'uav_agent/data/policies/sc0.pt' in out or 'policy sc0' in out
    ends = [line for line in out.splitlines() if ']: episode ' in line]
    assert len(ends) == 2 and all('TIME_LIMIT' in line for line in ends), out[-2000:]


@pytest.mark.ros
def test_trainer_starts_a_run_from_the_packaged_actor_through_the_graph(spawn, tmp_path):
    """``-p init_from:=sc0``: the next stage's start, here on SC0 itself; the first
    deterministic check flies like the packaged actor (nothing was lost in the transfer)."""
    import yaml
    cfg = tmp_path / 'trainer.yaml'
    main = yaml.safe_load((ROOT / 'config' / 'trainer_sc0.yaml').read_text())
    main['sac'].update(learning_starts=1000)
    main['trainer'].update(total_steps=250, time_budget_s=0, eval_every_steps=250,
                           eval_starts=4, final_eval_starts=0, final_continuous_starts=0,
                           run_dir=str(tmp_path / 'runs'), log_every_s=1.0)
    cfg.write_text(yaml.safe_dump(main))
    trainer = spawn([str(ROOT / 'install/uav_agent/lib/uav_agent/trainer'), '--ros-args',
                     '-p', f'config:={cfg}', '-p', 'run_name:=warm', '-p', 'record:=false',
                     '-p', 'init_from:=sc0'], cwd=tmp_path)
    assert trainer.wait(timeout=150) == 0, trainer.output[-4000:]
    out = trainer.output
    assert 'started from sc0 (SC0' in out and 'loaded actor, q, q_target' in out
    # no update yet (learning starts after the 250 steps): the check flies the packaged
    # actor itself, and every one of the 4 held-out starts survives
    assert 'eval at 250 steps on 4 tilted starts: survived 4/4' in out, out[-3000:]


def test_packaged_policy_is_installed_with_the_package(tmp_path):
    """A plain (non-symlink) install carries the policy and its card: build the wheel."""
    import shutil
    import zipfile
    src = tmp_path / 'uav_agent'
    shutil.copytree(ROOT / 'src' / 'uav_agent', src,
                    ignore=shutil.ignore_patterns('__pycache__', '*.egg-info', 'build'))
    res = subprocess.run([sys.executable, '-m', 'pip', 'wheel', '-q', '--no-deps',
                          '--no-build-isolation', str(src), '-w', str(tmp_path / 'whl')],
                         capture_output=True, text=True, timeout=240, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    wheel, = (tmp_path / 'whl').glob('uav_agent-*.whl')
    names = set(zipfile.ZipFile(wheel).namelist())
    policies = ('sc0', 'sc1', 'sc1apg', 'sc1apgc', 'sc1apgd', 'sc1apgh', 'sc2', 'sc2apg',
                'sc2apgb', 'sc2apgf', 'sc2apgs', 'sc2t', 'sc3', 'sc3apg', 'sc3t')
    assert {f'uav_agent/data/policies/{n}.{ext}' for n in policies
            for ext in ('pt', 'md')} <= names


def _flies_its_card_row(name, scenario, config_scenario=None):
    """Fly packaged ``name`` on its card's 100 seeded episodes; assert the card's row.

    ``config_scenario``: the scenario and stage of its config when not ``scenario`` (an actor
    tuned in another stage's world keeps its start's config). Returns (its config, the 100
    trajectories)."""
    import re
    from uav_agent import checkpoint
    from uav_agent.evaluation import metrics, protocol
    from uav_agent.task import TaskConfig
    from uav_sim.world import World, WorldConfig
    card = (checkpoint.POLICY_DIR / f'{name}.md').read_text()
    row = re.search(rf'^\| `{name}` \| (\d+) % \| (\d+) % \| (\d+) % \| ([\d.]+) \|', card,
                    re.M)
    assert row, card[:2000]
    _, cfg, _, meta = checkpoint.load_actor(name)
    kept = config_scenario or scenario
    assert cfg.scenario == kept and cfg.observation.stage == kept
    assert meta['env_steps'] > 0 and 'obs_mean' in meta
    world = World(WorldConfig(scenario=scenario, airframe=cfg.airframe, rangers=True))
    specs = protocol.build_protocol(protocol.ProtocolConfig(scenario=scenario, sampled=100))
    trajs = protocol.run_in_process(protocol.ActorPolicy(name), specs, world, TaskConfig())
    world.close()
    _, summary = metrics.evaluate_episodes(trajs)
    assert round(100 * summary.rates['success_rate']) == int(row.group(1))
    assert round(100 * summary.rates['collision_rate']) == int(row.group(3))
    assert summary.mean['spl'] == pytest.approx(float(row.group(4)), abs=5e-4)
    return cfg, trajs


def test_packaged_sc1_flies_the_sc1_protocol_as_its_model_card_says():
    """sc1 (the SC1 stage's last actor): the card's row on the 100 seeded SC1 episodes (seeds
    7..106, never used in training or selection), and its start from sc0; every failure ends
    within the first second (docs/curriculum.md, "Where they fail: the first second")."""
    from uav_agent.evaluation.strata import early_ends
    cfg, trajs = _flies_its_card_row('sc1', 'SC1')
    assert cfg.trainer.init_from == 'sc0'
    assert early_ends(trajs) == {'collision': 2, 'too_far': 0, 'outside_arena': 10}


def test_packaged_sc1apg_flies_the_sc1_protocol_as_its_model_card_says():
    """sc1apg (sc1 fine-tuned by analytic policy gradients through the rigid model,
    scripts/train_apg.py): the card's row on the 100 seeded SC1 episodes; sc1's config but the
    boosted PWM map; its 7 failures all end within the first second (sc1: 12)."""
    from uav_agent import checkpoint
    from uav_agent.evaluation.strata import early_ends
    cfg, trajs = _flies_its_card_row('sc1apg', 'SC1')
    _, sc1, _, _ = checkpoint.load_actor('sc1')
    assert cfg.pwm_map.boost_from == 0.9 and cfg.pwm_map.boost_pwm == 100.0
    assert cfg.observation == sc1.observation and cfg.task == sc1.task
    meta = checkpoint.load_actor('sc1apg')[3]
    assert meta['apg']['iteration'] == 150 and meta['apg']['args']['policy'] == 'sc1'
    assert early_ends(trajs) == {'collision': 1, 'too_far': 0, 'outside_arena': 6}


def test_packaged_sc1apgd_flies_the_sc1_protocol_as_its_model_card_says():
    """sc1apgd (sc1apg fine-tuned twice more with each step's detour charged): the card's row
    on the 100 seeded SC1 episodes (SPL 0.750 against sc1apg's 0.707); sc1apg's config and
    boosted map; its 7 failures all within the first second."""
    from uav_agent import checkpoint
    from uav_agent.evaluation.strata import early_ends
    cfg, trajs = _flies_its_card_row('sc1apgd', 'SC1')
    assert cfg == checkpoint.load_actor('sc1apg')[1]
    meta = checkpoint.load_actor('sc1apgd')[3]
    assert meta['apg']['iteration'] == 150 and meta['apg']['args']['detour_weight'] == 50.0
    assert early_ends(trajs) == {'collision': 1, 'too_far': 0, 'outside_arena': 5}


def test_packaged_sc1apgc_flies_the_sc1_protocol_as_its_model_card_says():
    """sc1apgc (sc1apgd reading the position error saturated at 1 m, tuned so with the detour
    charged 100 .. 1600): the card's row on the 100 seeded SC1 episodes (SPL 0.841, path
    efficiency 89.9 %); sc1apgd's config but the clip; its 6 failures all within the first
    second."""
    import dataclasses

    from uav_agent import checkpoint
    from uav_agent.evaluation import metrics
    from uav_agent.evaluation.strata import early_ends
    cfg, trajs = _flies_its_card_row('sc1apgc', 'SC1')
    start = checkpoint.load_actor('sc1apgd')[1]
    assert cfg.observation.position_clip == 1.0 != start.observation.position_clip
    assert cfg == dataclasses.replace(start, observation=cfg.observation)
    assert cfg.observation == dataclasses.replace(start.observation, position_clip=1.0)
    meta = checkpoint.load_actor('sc1apgc')[3]
    assert meta['apg']['iteration'] == 50 and meta['apg']['args']['detour_weight'] == 1600.0
    assert early_ends(trajs) == {'collision': 1, 'too_far': 0, 'outside_arena': 5}
    _, summary = metrics.evaluate_episodes(trajs)
    assert summary.mean['path_efficiency'] == pytest.approx(0.8994, abs=5e-4)


def test_packaged_sc1apgh_meets_the_sc1_targets_as_its_model_card_says():
    """sc1apgh (sc1apgc tuned with the detour charged 3,200 x, then over 50 steps): the card's
    row on the 100 seeded SC1 episodes, which meets the three SC1 targets (success >= 95 %,
    SPL >= 0.75, path efficiency >= 0.90); sc1apgc's config; its 5 failures all exits within
    the first second."""
    from uav_agent import checkpoint
    from uav_agent.evaluation import metrics
    from uav_agent.evaluation.strata import early_ends
    cfg, trajs = _flies_its_card_row('sc1apgh', 'SC1')
    assert cfg == checkpoint.load_actor('sc1apgc')[1]
    meta = checkpoint.load_actor('sc1apgh')[3]
    assert meta['apg']['iteration'] == 100
    assert meta['apg']['args']['detour_weight'] == 3200.0 and meta['apg']['args']['horizon'] == 50
    assert early_ends(trajs) == {'collision': 0, 'too_far': 0, 'outside_arena': 5}
    _, summary = metrics.evaluate_episodes(trajs)
    assert summary.rates['success_rate'] >= 0.95 and summary.mean['spl'] >= 0.75
    assert summary.mean['path_efficiency'] == pytest.approx(0.904, abs=5e-4)
    assert summary.mean['path_efficiency'] >= 0.90


def test_packaged_sc3apg_flies_the_sc3_protocol_as_its_model_card_says():
    """sc3apg (sc3t fine-tuned by analytic policy gradients with SC3's people walking in the
    model): the card's row on the 100 seeded SC3 episodes; sc3t's config; its collisions by
    the body first hit as the README gives them (14 people, 6 obstacles, 2 arena)."""
    from collections import Counter

    from uav_agent import checkpoint
    from uav_agent.evaluation.strata import episode_strata
    from uav_sim.scene import load_scene
    cfg, trajs = _flies_its_card_row('sc3apg', 'SC3')
    assert cfg == checkpoint.load_actor('sc3t')[1]
    meta = checkpoint.load_actor('sc3apg')[3]
    assert meta['apg']['iteration'] == 250 and meta['apg']['args']['policy'] == 'sc3t'
    assert meta['apg']['args']['refresh'] == 150
    scene = load_scene('SC3')
    kinds = Counter(episode_strata(t, scene)[2] for t in trajs)
    assert (kinds['person'], kinds['obstacle'], kinds['arena']) == (14, 6, 2), kinds


def test_packaged_sc2apg_flies_the_sc2_protocol_as_its_model_card_says():
    """sc2apg (sc3apg tuned by analytic policy gradients in SC2's world, the detour charged
    1,600 x): the card's row on the 100 seeded SC2 episodes; sc3apg's config (stage SC3: the
    rangers, no image codes); path efficiency 84.0 % (sc3apg 74.5 %); its collisions by the
    body first hit (9 obstacles, 1 arena fixture) and its ends within the first second."""
    from collections import Counter

    from uav_agent import checkpoint
    from uav_agent.evaluation import metrics
    from uav_agent.evaluation.strata import early_ends, episode_strata
    from uav_sim.scene import load_scene
    cfg, trajs = _flies_its_card_row('sc2apg', 'SC2', config_scenario='SC3')
    assert cfg == checkpoint.load_actor('sc3apg')[1]
    meta = checkpoint.load_actor('sc2apg')[3]
    assert meta['apg']['iteration'] == 150 and meta['apg']['args']['policy'] == 'sc3apg'
    assert meta['apg']['args']['scenario'] == 'SC2'
    assert meta['apg']['args']['detour_weight'] == 1600.0
    kinds = Counter(episode_strata(t, load_scene('SC2'))[2] for t in trajs)
    assert (kinds['obstacle'], kinds['arena'], kinds['person']) == (9, 1, 0), kinds
    assert early_ends(trajs) == {'collision': 2, 'too_far': 0, 'outside_arena': 10}
    _, summary = metrics.evaluate_episodes(trajs)
    assert summary.mean['path_efficiency'] == pytest.approx(0.8404, abs=5e-4)


def test_packaged_sc2apgb_flies_the_sc2_protocol_as_its_model_card_says():
    """sc2apgb (sc2apg with its PWM map boosted above a = 0.9 to PWM 100, tuned so in SC2's
    world): the card's row on the 100 seeded SC2 episodes; sc2apg's config but the boosted
    map; path efficiency 85.3 % (the SC2 target, >= 85 %); its 7 collisions all with
    obstacles and after the first second, its 8 exits all within it."""
    import dataclasses
    from collections import Counter

    from uav_agent import checkpoint
    from uav_agent.evaluation import metrics
    from uav_agent.evaluation.strata import early_ends, episode_strata
    from uav_sim.scene import load_scene
    cfg, trajs = _flies_its_card_row('sc2apgb', 'SC2', config_scenario='SC3')
    start = checkpoint.load_actor('sc2apg')[1]
    assert start.pwm_map.boost_from == 0.0
    assert cfg.pwm_map.boost_from == 0.9 and cfg.pwm_map.boost_pwm == 100.0
    assert cfg == dataclasses.replace(start, pwm_map=cfg.pwm_map)
    assert cfg.pwm_map == dataclasses.replace(start.pwm_map, boost_from=0.9)
    meta = checkpoint.load_actor('sc2apgb')[3]
    args = meta['apg']['args']
    assert meta['apg']['iteration'] == 200 and args['policy'] == 'sc2apg'
    assert (args['scenario'], args['boost'], args['seed']) == ('SC2', 0.9, 400000)
    kinds = Counter(episode_strata(t, load_scene('SC2'))[2] for t in trajs)
    assert (kinds['obstacle'], kinds['arena'], kinds['person']) == (7, 0, 0), kinds
    assert early_ends(trajs) == {'collision': 0, 'too_far': 0, 'outside_arena': 8}
    _, summary = metrics.evaluate_episodes(trajs)
    assert summary.mean['path_efficiency'] == pytest.approx(0.853, abs=5e-4)
    assert summary.mean['path_efficiency'] >= 0.85


def test_packaged_sc2apgs_flies_the_sc2_protocol_as_its_model_card_says():
    """sc2apgs (a model soup: the mean of the weights of sc2apgb and of the 160 run of its
    recipe, scripts/soup_actors.py): the card's row on the 100 seeded SC2 episodes; sc2apgb's
    config; 5 % collisions and path efficiency 85.5 % (SC2's targets: <= 5 %, >= 85 %); its 5
    collisions all with obstacles and after the first second, its 7 exits all within it."""
    from collections import Counter

    from uav_agent import checkpoint
    from uav_agent.evaluation import metrics
    from uav_agent.evaluation.strata import early_ends, episode_strata
    from uav_sim.scene import load_scene
    cfg, trajs = _flies_its_card_row('sc2apgs', 'SC2', config_scenario='SC3')
    assert cfg == checkpoint.load_actor('sc2apgb')[1]
    meta = checkpoint.load_actor('sc2apgs')[3]
    assert [(i['seed'], i['iteration'], i['successes']) for i in meta['soup']['ingredients']] \
        == [(300000, 150, 160), (400000, 200, 161)]
    assert meta['apg']['args']['policy'] == 'sc2apg'
    kinds = Counter(episode_strata(t, load_scene('SC2'))[2] for t in trajs)
    assert (kinds['obstacle'], kinds['arena'], kinds['person']) == (5, 0, 0), kinds
    assert early_ends(trajs) == {'collision': 0, 'too_far': 0, 'outside_arena': 7}
    _, summary = metrics.evaluate_episodes(trajs)
    assert summary.rates['collision_rate'] <= 0.05
    assert summary.mean['path_efficiency'] == pytest.approx(0.855, abs=5e-4)
    assert summary.mean['path_efficiency'] >= 0.85


def test_packaged_sc2apgf_flies_the_sc2_protocol_as_its_model_card_says():
    """sc2apgf (the seed-1300000 run of sc2apgb's recipe, chosen among six SC2 actors on
    1,000 draws never used before): the card's row on the 100 seeded SC2 episodes; sc2apgb's
    config; its 7 collisions all with obstacles, one within the first second, its 7 exits all
    within it; path efficiency 84.6 %."""
    from collections import Counter

    from uav_agent import checkpoint
    from uav_agent.evaluation import metrics
    from uav_agent.evaluation.strata import early_ends, episode_strata
    from uav_sim.scene import load_scene
    cfg, trajs = _flies_its_card_row('sc2apgf', 'SC2', config_scenario='SC3')
    assert cfg == checkpoint.load_actor('sc2apgb')[1]
    meta = checkpoint.load_actor('sc2apgf')[3]
    args = meta['apg']['args']
    assert meta['apg']['iteration'] == 200 and args['policy'] == 'sc2apg'
    assert (args['scenario'], args['boost'], args['seed']) == ('SC2', 0.9, 1300000)
    kinds = Counter(episode_strata(t, load_scene('SC2'))[2] for t in trajs)
    assert (kinds['obstacle'], kinds['arena'], kinds['person']) == (7, 0, 0), kinds
    assert early_ends(trajs) == {'collision': 1, 'too_far': 0, 'outside_arena': 7}
    _, summary = metrics.evaluate_episodes(trajs)
    assert summary.mean['path_efficiency'] == pytest.approx(0.8464, abs=5e-4)


@pytest.mark.parametrize('name, start', [('sc2', 'sc1'), ('sc2t', 'sc2')])
def test_packaged_sc2_reads_the_codes_and_flies_its_cards_first_episodes(name, start):
    """sc2 (the SC2 stage's last actor, from sc1) and sc2t (from sc2, taught by the reactive
    avoidance): each reads the image codes, and the first 10 of its card's 100 seeded SC2
    episodes, flown with the encoder in the loop, give the card's success count (the 100 take
    minutes with the cameras; ``package_policy.py`` flies them)."""
    import re
    from uav_agent import checkpoint
    from uav_agent.codes import InProcessEncoder
    from uav_agent.evaluation import metrics, protocol
    from uav_agent.observation import needs_images
    from uav_agent.task import TaskConfig
    from uav_sim.world import World, WorldConfig
    card = (checkpoint.POLICY_DIR / f'{name}.md').read_text()
    first = re.search(r'First 10 of these episodes \(seeds 7\.\.16\): (\d+)/10', card)
    assert first and re.search(rf'^\| `{name}` \| \d+ % \|', card, re.M), card[:2000]
    _, cfg, _, meta = checkpoint.load_actor(name)
    assert cfg.scenario == 'SC2' and cfg.trainer.init_from == start
    assert cfg.sac.anchor_avoid_gain == (0.5 if name == 'sc2t' else 0.0)
    assert needs_images(cfg.observation.stage) and 'obs_mean' in meta
    policy = protocol.ActorPolicy(name)
    world = World(WorldConfig(scenario='SC2', airframe=cfg.airframe, rangers=True,
                              cameras=True))
    specs = protocol.build_protocol(protocol.ProtocolConfig(scenario='SC2', sampled=10))
    trajs = protocol.run_in_process(policy, specs, world, TaskConfig(),
                                    encoder=InProcessEncoder())
    world.close()
    per, _ = metrics.evaluate_episodes(trajs)
    assert sum(m['success'] for m in per) == int(first.group(1))


def test_packaged_sc3_flies_the_sc3_protocol_as_its_model_card_says():
    """sc3 (the SC3 stage's last actor, from sc2 with the image groups folded): the card's row
    on the 100 seeded SC3 episodes (walking people; seeds 7..106)."""
    from uav_agent.observation import needs_images
    cfg, _ = _flies_its_card_row('sc3', 'SC3')
    assert cfg.trainer.init_from == 'sc2' and not needs_images(cfg.observation.stage)


def test_packaged_sc3t_flies_the_sc3_protocol_as_its_model_card_says():
    """sc3t (sc3 taught by the reactive avoidance, config/trainer_sc3_teacher.yaml): the card's
    row on the 100 seeded SC3 episodes, and its start from sc3; 24 of its 44 failures end within
    the first second, 9 of them with people (docs/curriculum.md, "Where they fail: the first
    second")."""
    from uav_agent.evaluation import metrics
    from uav_agent.evaluation.strata import early_ends, stratify
    from uav_sim.scene import load_scene
    cfg, trajs = _flies_its_card_row('sc3t', 'SC3')
    assert early_ends(trajs) == {'collision': 14, 'too_far': 0, 'outside_arena': 10}
    early = stratify(trajs, metrics.evaluate_episodes(trajs)[0], load_scene('SC3'))['early']
    assert early['collisions'] == {'obstacle': 3, 'person': 9, 'floor': 0, 'arena': 2}
    assert cfg.trainer.init_from == 'sc3' and cfg.sac.anchor_avoid_gain == 0.5
    from uav_agent import checkpoint
    card = (checkpoint.POLICY_DIR / 'sc3t.md').read_text()
    assert 'its teacher the start actor flown with the reactive avoidance 0.5 m' in card


def test_evaluate_level_starts_flies_each_draw_from_its_position_at_rest_and_level(tmp_path,
                                                                                   capsys):
    """``evaluate --level-starts`` (docs/curriculum.md, SC1): the seeded draws' start positions,
    yaws, targets and seeds, with roll and pitch 0; refused with --graph and --bag."""
    import csv
    from uav_agent.evaluation import protocol
    from uav_agent.evaluation.cli import main
    from uav_agent.loop import start_state
    from uav_common.convert import quat_to_rpy
    from uav_sim.world import World, WorldConfig
    specs = protocol.build_protocol(protocol.ProtocolConfig(scenario='SC1', sampled=4))
    world = World(WorldConfig(scenario='SC1', rangers=True))
    try:
        drawn = [world.reset(seed=s.seed) for s in specs]
        level = protocol.pinned(specs, world, level=True)
        assert any(np.abs(quat_to_rpy(d.orientation)).max() > 0.5 for d in drawn)
        for d, spec, lv in zip(drawn, specs, level):
            assert lv.seed == spec.seed and np.array_equal(lv.start[1][:2], np.zeros(2))
            assert lv.start[1][2] == pytest.approx(quat_to_rpy(d.orientation)[2])
            assert np.allclose(lv.start[0], d.position) and np.allclose(lv.target, d.target)
            first = world.reset(seed=lv.seed, start=start_state(lv.start),
                                target=lv.target)
            assert np.abs(quat_to_rpy(first.orientation)[:2]).max() < 1e-9
    finally:
        world.close()
    rows = {}
    for flag in ((), ('--level-starts',)):
        out = tmp_path / ('level' if flag else 'drawn')
        assert main(['--policy', 'sc1', '--scenario', 'SC1', '--episodes', '4', '--out',
                     str(out), *flag]) == 0
        with open(out / 'episodes.csv') as f:
            rows[bool(flag)] = list(csv.DictReader(f))
    assert 'level starts' in (tmp_path / 'level' / 'report.md').read_text()
    assert [r['shortest_path'] for r in rows[True]] == [r['shortest_path'] for r in rows[False]]
    assert [r['travelled_path'] for r in rows[True]] != [r['travelled_path'] for r in rows[False]]
    capsys.readouterr()
    for extra in (['--graph'], ['--bag', str(tmp_path / 'none.mcap')]):
        assert main(['--policy', 'sc1', '--scenario', 'SC1', '--out', str(tmp_path / 'x'),
                     '--level-starts', *extra]) == 2
        assert 'evaluate: --level-starts flies in-process only' in capsys.readouterr().err


def test_evaluate_position_clip_saturates_the_error_the_actor_reads(tmp_path):
    """``evaluate --position-clip C`` (docs/curriculum.md, SC1): the actor reads the position error
    saturated at C m (direction kept) instead of its checkpoint's 2.5 m, so it flies another
    path; refused for the PID and for C <= 0."""
    import csv
    from uav_agent.evaluation import protocol
    from uav_agent.evaluation.cli import main
    from uav_agent.observation import SLICES
    from uav_common.state import StepState
    far = StepState(position=np.array([-4.0, 0.0, 1.5]), target=np.array([4.0, 6.0, 1.5]),
                    orientation=np.array([0.0, 0, 0, 1]))
    for clip, norm in ((None, 2.5), (1.0, 1.0)):
        policy = protocol.ActorPolicy('sc1', position_clip=clip)
        policy.task.reset(far)
        obs = policy.task.builder.build(far)
        err = obs[SLICES['UAV_Position_X_Y_Z']]
        assert np.linalg.norm(err) == pytest.approx(norm, rel=1e-5)
        assert err[1] / err[0] == pytest.approx(6.0 / 8.0, rel=1e-5)    # direction kept
    rows = {}
    for flag in ((), ('--position-clip', '1.0')):
        out = tmp_path / ('clip' if flag else 'own')
        assert main(['--policy', 'sc1', '--scenario', 'SC1', '--episodes', '3', '--out',
                     str(out), *flag]) == 0
        with open(out / 'episodes.csv') as f:
            rows[bool(flag)] = [r['travelled_path'] for r in csv.DictReader(f)]
    assert rows[True] != rows[False]
    assert 'position error read saturated at 1 m' in (tmp_path / 'clip' / 'report.md').read_text()
    for policy, clip in (('pid', '1.0'), ('sc1', '0')):
        assert main(['--policy', policy, '--scenario', 'SC1', '--episodes', '1', '--out',
                     str(tmp_path / 'x'), '--position-clip', clip]) == 2


@pytest.mark.parametrize('policy, steps', [('sc1', (7, 12)), ('pid', (6, 12))])
def test_hold_at_start_flies_the_test_starts_with_the_target_on_them(policy, steps):
    """scripts/hold_at_start.py (docs/curriculum.md, SC1): the first 12 SC1 test starts with the
    target at the start; sc1 and the PID both lose grid-edge starts 9 and 10 there, as in
    docs/curriculum.md's list."""
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'hold_at_start.py'),
                          '--policy', policy, '--episodes', '12'],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    out = res.stdout
    assert f'{policy} on 12 SC1 test starts, target = start:' in out
    assert f'sampled 9: collision after {steps[0]} steps' in out
    assert f'sampled 10: outside_arena after {steps[1]} steps' in out
    assert '0.50 m from the flight limit' in out and 'sampled 0:' not in out


def test_hold_at_start_search_finds_a_recovery_the_pid_then_flies_out():
    """hold_at_start.py --search (docs/curriculum.md, SC1): of sc1's two failed starts among the
    first 11, the seeded search finds a command sequence after which sampled 10 survives its whole
    episode inside the flight limit; sampled 9's best still ends before it."""
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'hold_at_start.py'),
                          '--policy', 'sc1', '--episodes', '11', '--search', '30'],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    out = res.stdout
    assert 'search sampled 10: time_limit after 250 steps' in out, out
    assert 'search sampled 9: time_limit' not in out, out
    assert 'recoverable: 1 of 2 failed starts (open-loop search, 30 iterations, horizon 12, ' \
        'PWM <= 100, seed 0)' in out, out
    capped = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'hold_at_start.py'),
                             '--policy', 'sc1', '--episodes', '11', '--search', '3',
                             '--max-pwm', '60'], capture_output=True, text=True, timeout=300)
    assert capped.returncode == 0, capped.stderr[-3000:]
    largest = [float(m) for m in re.findall(r', largest ([0-9.]+)\)', capped.stdout)]
    assert len(largest) == 2 and max(largest) <= 60.0, capped.stdout
    assert 'PWM <= 60, seed 0)' in capped.stdout
    bad = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'hold_at_start.py'),
                          '--search', '-1'], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and '--search must be >= 0' in bad.stderr, bad.stderr


def test_hold_at_start_model_search_plans_in_the_rigid_model_and_flies_in_pybullet():
    """hold_at_start.py --search --model (docs/curriculum.md, SC1): both failed starts among the
    first 11 searched as one batch in the rigid model; sampled 10's plan, flown in PyBullet,
    survives its whole episode, sampled 9 finds none; the model's cost is printed beside each."""
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'hold_at_start.py'),
                          '--policy', 'sc1', '--episodes', '11', '--search', '30', '--model'],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    out = res.stdout
    assert re.search(r'search sampled 10: model cost 0\.\d\d; time_limit after 250 steps',
                     out), out
    assert re.search(r'search sampled 9: model cost 9\d0\.00; outside_arena', out), out
    assert 'recoverable: 1 of 2 failed starts (open-loop search in the rigid model, verified ' \
        'in PyBullet, 30 iterations, horizon 12, PWM <= 100, seed 0)' in out, out
    assert 'search: 96 samples per iteration' in out
    bad = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'hold_at_start.py'),
                          '--search', '3', '--samples', '5'], capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode == 2 and '--samples >= 12 (got 3, 12, 100.0, 5)' in bad.stderr


def test_train_apg_fine_tunes_through_the_model_and_checks_in_pybullet(tmp_path):
    """scripts/train_apg.py (docs/curriculum.md, SC1): two iterations on a small pool; it prints
    the start's check and each check, writes each checked actor (critics kept from the start's
    file), the best as actor.pt, curve.csv/png and summary.json; the weights moved."""
    import json

    import torch

    from uav_agent import checkpoint
    out = tmp_path / 'apg'
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'train_apg.py'), '--policy',
                          'sc1', '--out', str(out), '--iterations', '2', '--batch', '8',
                          '--horizon', '5', '--draws', '20', '--anchor-draws', '2', '--val',
                          '2', '--check-every', '1', '--log-every', '1'],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    text = res.stdout
    assert re.search(r'start pool: 20 draws \(seeds 300000\.\.\) and 0 later states of the '
                     r'anchor flights, \d+ within 1 m', text), text
    assert re.search(r'check 0 \(the start, sc1\): \d/2 successes', text), text
    assert re.search(r'it 2/2 [0-9.]+ it/s  loss [-0-9.]+  model failures \d/8', text), text
    assert 'check 2:' in text and 'best: iteration' in text
    for name in ('actor_1.pt', 'actor_2.pt', 'actor.pt', 'curve.csv', 'curve.png'):
        assert (out / name).is_file(), name
    summary = json.loads((out / 'summary.json').read_text())
    assert [c['iteration'] for c in summary['checks']] == [0, 1, 2]
    tuned, _, _, meta = checkpoint.load_actor(out / 'actor_2.pt')
    start, _, _, _ = checkpoint.load_actor('sc1')
    assert meta['apg']['iteration'] == 2
    assert not torch.equal(tuned.mu.weight, start.mu.weight)
    assert {'q', 'q_target'} <= set(checkpoint.load_start(out / 'actor_2.pt')[1])
    # --focus risk mines the starts at risk; --boost flies and stores the boosted map,
    # --position-clip the clip of the position error; --critic adds the start's critics'
    # value at the horizon
    boosted = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'train_apg.py'),
                              '--policy', 'sc1', '--out', str(tmp_path / 'b'), '--iterations',
                              '1', '--batch', '8', '--horizon', '5', '--draws', '20',
                              '--anchor-draws', '2', '--val', '2', '--focus', 'risk',
                              '--mine-every', '1', '--boost', '0.9', '--critic',
                              '--position-clip', '1.5'],
                             capture_output=True, text=True, timeout=300)
    assert boosted.returncode == 0, boosted.stderr[-3000:]
    assert re.search(r'critic value on the anchor states: mean -?[0-9.]+, 10-90 % ',
                     boosted.stdout), boosted.stdout
    assert re.search(r'it 1: \d+ of 20 starts at risk in the model', boosted.stdout)
    from uav_agent.evaluation import protocol
    assert protocol.ActorPolicy(tmp_path / 'b' / 'actor.pt').pwm_map.pwm_range == (0.0, 100.0)
    assert protocol.ActorPolicy('sc1').pwm_map.pwm_range == (0.0, 60.0)
    assert checkpoint.load_actor(tmp_path / 'b' / 'actor.pt')[1].observation.position_clip \
        == 1.5 != checkpoint.load_actor('sc1')[1].observation.position_clip
    clip0 = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'train_apg.py'), '--policy',
                            'sc1', '--out', str(tmp_path / 'z'), '--position-clip', '0'],
                           capture_output=True, text=True, timeout=120)
    assert clip0.returncode == 2 and '--position-clip must be > 0 [m], got 0.0' in clip0.stderr
    # SC3 with its people walking in the model, from later states of the anchor flights too,
    # each step's detour charged and its progress credited, the open-loop rescues of its failed
    # starts as a teacher
    walking = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'train_apg.py'),
                              '--policy', 'sc3t', '--scenario', 'SC3', '--out',
                              str(tmp_path / 'p'), '--iterations', '2', '--batch', '8',
                              '--horizon', '30', '--draws', '10', '--anchor-draws', '2',
                              '--val', '2', '--focus', 'risk', '--mine-every', '1',
                              '--flight-starts', '50', '--refresh', '2', '--check-every', '2',
                              '--detour-weight', '2', '--progress-weight', '3',
                              '--rescue', '1', '--rescue-max', '2',
                              '--rescue-restarts', '8', '--rescue-iterations', '8',
                              '--rescue-steps', '3'],
                             capture_output=True, text=True, timeout=300)
    assert walking.returncode == 0, walking.stderr[-3000:]
    for it in (1, 2):
        found = re.search(rf'it {it}: rescues found in the model for (\d) of the (\d) failed '
                          r'starts searched \((\d+) of \d+ fail\)', walking.stdout)
        assert found and 1 <= int(found.group(1)) <= int(found.group(2)) <= 2, walking.stdout
    bad = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'train_apg.py'), '--policy',
                          'sc1', '--out', str(tmp_path / 'r'), '--rescue', '1',
                          '--rescue-steps', '31'],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and '--rescue-steps <= --horizon' in bad.stderr
    later = re.search(r'start pool: 10 draws \(seeds 300000\.\.\) and (\d+) later states',
                      walking.stdout)
    assert later and 2 <= int(later.group(1)) <= 8, walking.stdout    # steps 50..200 of 2
    assert re.search(rf'it 1: \d+ of {10 + int(later.group(1))} starts at risk', walking.stdout)
    # --refresh: the later states of 2 fresh flights of the current actor replace them
    fresh = re.search(r'it 2: refresh 1: (\d+) later states of 2 flights of the current actor '
                      r'\(seeds 300012\.\.\)', walking.stdout)
    assert fresh and re.search(rf'it 2: \d+ of {10 + int(fresh.group(1))} starts at risk',
                               walking.stdout), walking.stdout
    # package_policy.py --apg writes the card of such a run (scored in the run's scenario)

    def card_of(run, name):
        done = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'package_policy.py'),
                               str(run), '--apg', '--name', name, '--command', 'train_apg ...',
                               '--out-dir', str(tmp_path / 'card'), '--episodes', '2'],
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr[-3000:]
        return (tmp_path / 'card' / f'{name}.md').read_text()
    text = card_of(tmp_path / 'p', 'walked')
    assert text.startswith('# Packaged policy `walked`: SC3, `sc3t` fine-tuned'), text[:300]
    assert 'later states of the anchor flights every 50 steps, replaced every 1 iterations ' \
           'by those of 2 fresh flights of the current actor' in text
    assert "the scene's people walk their paths in the model" in text
    assert "2 x each step's detour (its length less the distance it gains on the target) " \
           'charged' in text
    assert '3 x the distance each step gains on the target (unclipped) credited' in text
    assert re.search(r'^\| `walked` \| \d+ % \|', text, re.M) and 'Scores on 2 seeded SC3' in text
    # and of a run with --boost and --position-clip: its start is scored as the run flew it
    text = card_of(tmp_path / 'b', 'clipped')
    assert 'its PWM map boosted above a = 0.9 to PWM 100 (`pwm_map.boost_from`) and the ' \
           'position error it reads saturated at 1.5 m (`observation.position_clip`)' in text
    assert re.search(r'^\| its start `sc1` \(boosted map\) \(read at 1\.5 m\) \|', text, re.M)
    no_states = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'train_apg.py'),
                                '--out', str(out), '--refresh', '5'], capture_output=True,
                               text=True, timeout=120)
    assert no_states.returncode == 2 and 'give --flight-starts' in no_states.stderr
    codes = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'train_apg.py'), '--policy',
                            'sc2t', '--scenario', 'SC2', '--out', str(tmp_path / 'c')],
                           capture_output=True, text=True, timeout=120)
    assert codes.returncode == 1 and 'sc2t: uav_agent.apg: stage SC2 reads camera codes' in \
        codes.stderr, codes.stderr[-2000:]
    bad = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'train_apg.py'), '--out',
                          str(out), '--lr', '0'], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and '--lr > 0' in bad.stderr, bad.stderr
    detour = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'train_apg.py'), '--out',
                             str(out), '--detour-weight', '-1'], capture_output=True, text=True,
                            timeout=120)
    assert detour.returncode == 2 and '--detour-weight >= 0' in detour.stderr, detour.stderr
    progress = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'train_apg.py'),
                               '--out', str(out), '--progress-weight', '-1'],
                              capture_output=True, text=True, timeout=120)
    assert progress.returncode == 2 and '--progress-weight >= 0' in progress.stderr, \
        progress.stderr
    on_test = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'train_apg.py'), '--out',
                              str(out), '--val-seed', '50'], capture_output=True, text=True,
                             timeout=120)
    assert on_test.returncode == 2 and "overlap those of the test's episodes [7, 107)" in \
        on_test.stderr, on_test.stderr


def test_savable_starts_counts_the_early_ends_an_open_loop_cannot_avoid(tmp_path):
    """scripts/savable_starts.py (docs/curriculum.md, SC3): sc3apg on test seeds 11..13, 8 steps:
    PyBullet flies seed 11 out of the arena at step 8, the model ends it under the actor too, and
    two iterations of the open loop do not avoid it; one CSV row per episode; bad counts
    refused."""
    import csv
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'savable_starts.py'),
                          '--policy', 'sc3apg', '--scenario', 'SC3', '--out', str(tmp_path),
                          '--episodes', '3', '--seed', '11', '--horizon', '8', '--iterations',
                          '2'], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert re.search(r'^11 +outside_arena +8 +True +False$', res.stdout, re.M), res.stdout
    assert 'sc3apg SC3: PyBullet ends 1 of 3 within 8 steps; the model ends 1 of them under ' \
           'the actor, 1 the open loop did not avoid (outside_arena 1) in 1 search' in res.stdout
    with open(tmp_path / 'starts.csv') as f:
        rows = list(csv.DictReader(f))
    assert [r['seed'] for r in rows] == ['11', '12', '13']
    assert [r['early'] for r in rows] == ['True', 'False', 'False']
    bad = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'savable_starts.py'),
                          '--policy', 'sc3apg', '--out', str(tmp_path), '--horizon', '0'],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and '--horizon, --iterations must be >= 1' in bad.stderr


def test_savable_starts_tells_an_avoidable_sc1_exit_from_a_lost_one(tmp_path):
    """scripts/savable_starts.py (docs/curriculum.md, SC1): sc1apgd's test seed 48 leaves the arena
    at step 8 and the open loop finds commands that keep it in; seed 16 hits a corner fixture at
    step 8 and no commands it finds avoid it, from the actor's commands or from a random constant
    command (``--restarts 1``; 12 steps, 20 iterations each; the README's 30 steps, 200
    iterations and 3 restarts neither)."""
    rows = {}
    for seed in ('48', '16'):
        res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'savable_starts.py'),
                              '--policy', 'sc1apgd', '--scenario', 'SC1',
                              '--out', str(tmp_path / seed), '--episodes', '1', '--seed', seed,
                              '--horizon', '12', '--iterations', '20', '--restarts', '1'],
                             capture_output=True, text=True, timeout=300)
        assert res.returncode == 0, res.stderr[-3000:]
        rows[seed] = res.stdout
    assert re.search(r'^48 +outside_arena +8 +True +True$', rows['48'], re.M), rows['48']
    assert '0 the open loop did not avoid (none) in 2 searches' in rows['48']
    assert re.search(r'^16 +collision +8 +True +False$', rows['16'], re.M), rows['16']
    assert 'from random constant commands 1, it 20/20: 1 of 1 model ends' in rows['16']
    assert '1 the open loop did not avoid (collision 1) in 2 searches' in rows['16']
    bad = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'savable_starts.py'),
                          '--policy', 'sc1apgd', '--out', str(tmp_path), '--restarts', '-1'],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and '--restarts -1 must be >= 0' in bad.stderr
