"""The recovery from steep starts: demonstrations beside the replay (``sac.demos``: the
file, the batch share, the searched recoveries of ``scripts/recovery_demos.py``, the stage
configs that train on them) and the boosted PWM map a stage may switch to."""
import dataclasses
import json
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
import torch
import yaml

ROOT = Path(__file__).resolve().parents[1]
DEMO_CONFIG = ROOT / 'config' / 'trainer_sc1_demos.yaml'
BOOST_CONFIG = ROOT / 'config' / 'trainer_sc1_boost.yaml'


def _config(**sac):
    from uav_agent.config import agent_config_from_dict
    data = yaml.safe_load(DEMO_CONFIG.read_text())
    data['sac'].update(sac)
    return agent_config_from_dict(data, source=str(DEMO_CONFIG))


def _write(path, config, n=40, reward=7.0, **meta_over):
    """A demonstrations file of ``n`` transitions made for ``config`` (reward = ``reward``)."""
    from uav_agent import demos
    from uav_agent.learner import make_pwm_map
    rng = np.random.default_rng(1)
    part = {'obs': rng.normal(size=(n, 54)), 'action': rng.uniform(-1, 1, (n, 4)),
            'reward': np.full(n, reward), 'next_obs': rng.normal(size=(n, 54)),
            'terminated': np.zeros(n), 'truncated': np.eye(1, n, n - 1)[0]}
    meta = demos.describe(config, source='test', scenario='SC1', seeds=[1],
                          pwm_params=make_pwm_map(config).params)
    meta.update(meta_over)
    demos.save(path, [part], meta)
    return path


def test_a_quarter_of_each_batch_comes_from_the_demonstrations(tmp_path):
    """sac.demos / demo_ratio: each update's batch is the replay's rows and then
    round(ratio x batch) rows of the file (told apart here by their reward), the file read
    whole when the learner is built."""
    from uav_agent.learner import Learner
    path = _write(tmp_path / 'd.npz', _config(demos=''), reward=777.0)
    learner = Learner(_config(demos=str(path), demo_ratio=0.25, batch_size=32,
                              learning_starts=0))
    assert len(learner.demos) == 40
    assert learner.demos_text.startswith(f'demonstrations: 40 transitions of 1 episodes from '
                                         f'{path} (8 of each batch of 32)')
    seen = []
    learner.sac.update = lambda batch: seen.append(batch)
    for i in range(60):
        o = np.full(54, i, dtype=np.float32)
        learner.record(o, np.zeros(4, np.float32), 0.0, o, False, False)
    learner.learn()
    assert seen
    for obs, act, rew, next_obs, term in seen:
        assert obs.shape == (32, 54) and act.shape == (32, 4) and term.shape == (32,)
        assert (rew[:24] == 0).all() and (rew[24:] == 777.0).all()
        assert np.isin(obs[24:, 0].numpy(), learner.demos.obs[:, 0]).all()


def test_a_resumed_run_draws_the_demonstrations_on_and_refuses_another_file(tmp_path):
    """The trainer checkpoint keeps the demonstrations' sampler and the file's sha256: a
    resumed learner draws the rows an uninterrupted one would, and a changed file is refused
    naming it."""
    from uav_agent import checkpoint
    from uav_agent.errors import CheckpointError
    from uav_agent.learner import Learner
    path = _write(tmp_path / 'd.npz', _config(demos=''), n=500)
    learner = Learner(_config(demos=str(path), batch_size=32))
    learner.demos.sample(7)                            # move the sampler on
    saved = checkpoint.save_trainer(tmp_path / 'trainer.pt', learner)
    resumed, _ = checkpoint.load_trainer(saved, Learner)
    for a, b in zip(learner.demos.sample(16), resumed.demos.sample(16)):
        assert torch.equal(a, b)
    _write(path, _config(demos=''), n=500, reward=1.0)  # the same name, other transitions
    with pytest.raises(CheckpointError, match=r'trainer.pt: sac.demos .*d.npz is not the file '
                                              r'this run began with'):
        checkpoint.load_trainer(saved, Learner)


def test_a_bad_demonstrations_file_or_share_is_refused_naming_the_problem(tmp_path):
    """A missing, corrupt, incomplete or non-finite file, one made for another task, stage or
    PWM map, and a share that leaves no row on either side: each refused when the learner is
    built, with the file and the problem in the message."""
    from uav_agent import demos
    from uav_agent.errors import AgentConfigError
    from uav_agent.learner import Learner
    from uav_agent.sac import preset
    cfg = _config(demos='')

    def refused(path, match):
        with pytest.raises(demos.DemoError, match=match):
            Learner(dataclasses.replace(cfg, sac=dataclasses.replace(cfg.sac,
                                                                     demos=str(path))))
    refused(tmp_path / 'none.npz', r'none.npz: no such file')
    refused('no_such_name', r'no_such_name: no such file, and no packaged demonstrations')
    (tmp_path / 'junk.npz').write_bytes(b'not a zip')
    refused(tmp_path / 'junk.npz', r'junk.npz: cannot read it')
    np.savez(tmp_path / 'part.npz', obs=np.zeros((2, 54)))
    refused(tmp_path / 'part.npz', r"not a demonstrations file: missing \['action'")
    good = _write(tmp_path / 'good.npz', cfg)
    with np.load(good) as data:
        arrays = dict(data)
    arrays['reward'][3] = np.nan
    np.savez(tmp_path / 'nan.npz', **arrays)
    refused(tmp_path / 'nan.npz', r'reward holds NaN or infinite values')
    arrays['reward'][3], arrays['terminated'][2] = 0.0, 0.5
    np.savez(tmp_path / 'flag.npz', **arrays)
    refused(tmp_path / 'flag.npz', r'terminated holds values other than 0 and 1')
    other_task = dataclasses.replace(cfg, task=dataclasses.replace(cfg.task,
                                                                   terminal_penalty=0.0))
    refused(_write(tmp_path / 'task.npz', other_task), r'made for another run: task')
    other_stage = dataclasses.replace(cfg, observation=dataclasses.replace(cfg.observation,
                                                                           stage='SC2'))
    refused(_write(tmp_path / 'stage.npz', other_stage), r"stage 'SC2' != the run's 'SC1'")
    refused(_write(tmp_path / 'pwm.npz', cfg, pwm_params=[0.0, 9.0, 100.0]),
            r'PWM map points \[0.0, 9.0, 100.0\] != ')
    with pytest.raises(AgentConfigError, match=r'demo_ratio must be in \(0, 1\), got 1.0'):
        preset('fast', demos=str(good), demo_ratio=1.0)
    with pytest.raises(AgentConfigError, match='draws no demonstration or no replay row'):
        preset('fast', demos=str(good), demo_ratio=0.01, batch_size=32)


def test_merge_joins_files_of_one_run_and_refuses_another(tmp_path):
    """recovery_demos.py --merge: files made for one run become one (transitions,
    demonstrations and seeds summed); a file made for another task is refused."""
    from uav_agent import demos
    cfg = _config(demos='')
    a = _write(tmp_path / 'a.npz', cfg, n=10, seeds=[1, 2], demonstrations=2)
    b = _write(tmp_path / 'b.npz', cfg, n=5, seeds=[9])
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'recovery_demos.py'),
                          '--merge', str(a), str(b), '--out', str(tmp_path / 'ab.npz')],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr[-2000:]
    assert f'wrote {tmp_path / "ab.npz"}: 15 transitions of 2 files' in res.stdout
    text = (tmp_path / 'ab.md').read_text()
    assert '| demonstrations | 3 episodes, 15 transitions |' in text
    assert 'world seeds 1..9' in text and 'stage SC1' in text
    arrays, meta = demos.read(tmp_path / 'ab.npz')
    assert len(arrays['reward']) == 15 and meta['demonstrations'] == 3
    assert meta['seeds'] == [1, 2, 9] and meta['transitions'] == 15
    other = dataclasses.replace(cfg, task=dataclasses.replace(cfg.task, max_steps=100))
    c = _write(tmp_path / 'c.npz', other)
    with pytest.raises(demos.DemoError, match=r"c.npz was made for another run than .*a.npz: "
                                              r"\['task'\] differ"):
        demos.merge([a, c], tmp_path / 'ac.npz')


@pytest.mark.timeout(400)
def test_recovery_demos_records_a_searched_recovery_as_the_trainer_would(tmp_path):
    """scripts/recovery_demos.py: sc1 leaves the arena from the steep start of draw 500014; the
    search finds a recovery within sc1's PWM range and the file holds it as trainer
    transitions: the stage config accepts it, its actions are the commands flown (replayed
    open-loop through the real simulator they give the same observations and rewards), and
    the episode survives its window."""
    from uav_agent import demos
    from uav_agent.evaluation import protocol
    from uav_agent.learner import Learner
    from uav_agent.session import make_world
    from uav_agent.task import Task
    out = tmp_path / 'rec.npz'
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'recovery_demos.py'),
                          '--policy', 'sc1', '--seed', '500014', '--draws', '1',
                          '--search', '30', '--demo-steps', '40', '--out', str(out)],
                         capture_output=True, text=True, timeout=360, cwd=ROOT)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert 'sc1 on 1 SC1 draws (seeds 500014..500014): 1 collisions or arena exits' in res.stdout
    assert 'actor outside_arena after 9 steps; search recovered; 1 demos' in res.stdout
    assert f'wrote {out}: 1 demonstrations, 40 transitions' in res.stdout
    assert 'world seeds 500014..500014' in (tmp_path / 'rec.md').read_text()
    arrays, meta = demos.read(out)
    assert meta['seeds'] == [500014] and meta['source'] == 'sc1'
    assert meta['command'].startswith('scripts/recovery_demos.py --policy sc1')
    cfg = _config(demos=str(out))
    learner = Learner(cfg)
    assert len(learner.demos) == 40
    assert arrays['terminated'].sum() == 0 and arrays['truncated'][-1] == 1.0
    actor = protocol.ActorPolicy('sc1')
    world = make_world(cfg)
    task = Task(cfg.task, actor.task.builder)
    state = world.reset(seed=500014)
    obs = task.reset(state)
    np.testing.assert_allclose(obs, arrays['obs'][0], atol=1e-6)
    for i, action in enumerate(arrays['action']):
        pwm = learner.pwm_map.to_pwm(action)
        assert 0.0 <= pwm.min() and pwm.max() <= 60.0 + 1e-4
        next_obs, reward, terminated, _, _ = task.step(world.step(pwm))
        np.testing.assert_allclose(next_obs, arrays['next_obs'][i], atol=1e-4)
        assert reward == pytest.approx(float(arrays['reward'][i]), abs=1e-4)
        assert not terminated
    world.close()


@pytest.mark.ros
def test_trainer_sc1_demos_config_trains_on_the_packaged_demonstrations(spawn, tmp_path):
    """``config/trainer_sc1_demos.yaml`` (docs/curriculum.md, SC1): through SC1's graph from sc1,
    the packaged sc1_recoveries read (the log line), updates run with them, and a resumed
    learner reads them again. The node's parameters come from a ROS parameter file
    (``--params-file``, README "Known limits": the trainer's node parameters take one)."""
    from uav_agent import checkpoint, demos
    from uav_agent.learner import Learner
    cfg = yaml.safe_load(DEMO_CONFIG.read_text())
    cfg['sac'].update(learning_starts=60, batch_size=32, actor_delay_updates=0)
    cfg['trainer'].update(total_steps=10 ** 6, time_budget_s=0, eval_every_steps=0,
                          eval_starts=2, final_eval_starts=1,
                          run_dir=str(tmp_path / 'runs'), log_every_s=1.0)
    path = tmp_path / 'trainer_sc1_demos.yaml'
    path.write_text(yaml.safe_dump(cfg))
    params = tmp_path / 'trainer_params.yaml'
    params.write_text(yaml.safe_dump({'/**/trainer': {'ros__parameters': {
        'config': str(path), 'run_name': 'd', 'bag_dir': str(tmp_path / 'bags'),
        'total_steps': 150}}}))
    trainer = spawn([str(ROOT / 'install/uav_agent/lib/uav_agent/trainer'), '--ros-args',
                     '--params-file', str(params)], cwd=tmp_path)
    assert trainer.wait(timeout=240) == 0, trainer.output[-4000:]
    assert (tmp_path / 'bags' / 'd').is_dir()
    n = len(demos.read('sc1_recoveries')[0]['reward'])
    assert (f'demonstrations: {n} transitions of ' in trainer.output
            and 'from sc1_recoveries (8 of each batch of 32)' in trainer.output)
    assert 'started from sc1 (SC1' in trainer.output
    run = tmp_path / 'runs' / 'd'
    saved = json.loads((run / 'config.json').read_text())
    assert saved.get('config', saved)['sac']['demos'] == 'sc1_recoveries'
    learner, _ = checkpoint.load_trainer(run / 'trainer.pt', Learner)
    assert len(learner.demos) == n and learner.sac.updates > 0
    assert learner.env_steps == 150          # the parameter file's total_steps won
    assert all(torch.isfinite(p).all() for p in learner.sac.actor.parameters())


@pytest.mark.ros
def test_a_bare_trainer_key_of_a_parameter_file_does_not_reach_the_trainer(spawn, tmp_path):
    """A parameter file keyed with a bare ``trainer:`` is not applied to the trainer.

    README "Known limits": the node is /uav/trainer, so a parameter file keyed ``trainer:``
    (rcl reads it as /trainer) does not match it and its parameters are not applied, a typo
    among them not refused either; ``/**/trainer:`` does. Attached to no sim, each trainer
    makes its run directory and stops waiting for sim/reset: no graph is launched.
    """
    exe = str(ROOT / 'install/uav_agent/lib/uav_agent/trainer')
    runs = tmp_path / 'runs'
    outputs = {}
    for key, run_name in (('trainer', 'bare'), ('/**/trainer', 'keyed')):
        params = tmp_path / f'{run_name}.yaml'
        body = {'run_name': run_name}
        if key == 'trainer':
            body['total_step'] = 3                  # a typo: refused where the key matches
        params.write_text(yaml.safe_dump({key: {'ros__parameters': body}}))
        trainer = spawn([exe, '--ros-args', '--params-file', str(params), '-p', 'attach:=true',
                         '-p', f'run_dir:={runs}', '-p', 'startup_timeout_s:=1.0'],
                        cwd=tmp_path)
        assert trainer.wait(timeout=120) == 1, trainer.output[-3000:]
        outputs[key] = trainer.output
        assert '[uav.trainer]: no sim/reset service within 1 s' in trainer.output, \
            trainer.output[-3000:]
        assert 'launched the graph' not in trainer.output
    assert 'unknown parameters' not in outputs['trainer']
    made = sorted(p.name for p in runs.iterdir())
    assert 'bare' not in made and 'keyed' in made, made
    assert len(made) == 2, made       # the bare-keyed run got a generated name instead


def test_recovery_demos_for_another_config_records_in_its_boosted_map(tmp_path):
    """recovery_demos.py --config (README, "Demonstrations"): the demonstrations are made for
    the named trainer config, here the boosted map: the search may command up to PWM 100, the
    file names that map, and the actions are in its units (commands above 60 recorded)."""
    from uav_agent import demos
    from uav_agent.config import load_agent_config
    from uav_agent.learner import make_pwm_map
    out = tmp_path / 'boost.npz'
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'recovery_demos.py'),
                          '--policy', 'sc1', '--config', str(BOOST_CONFIG), '--seed', '500014',
                          '--draws', '1', '--search', '30', '--demo-steps', '40',
                          '--out', str(out)], capture_output=True, text=True, timeout=200)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert '0, 9.008, 54.9, 100 (boosted above 0.9)' in res.stdout
    assert f'wrote {out}: 1 demonstrations, 40 transitions' in res.stdout
    arrays, meta = demos.read(out)
    assert meta['pwm_map']['boost_from'] == 0.9
    pwm_map = make_pwm_map(load_agent_config(BOOST_CONFIG))
    pwm = np.stack([pwm_map.to_pwm(a) for a in arrays['action']])
    assert pwm.max() > 60.0 and pwm.max() <= 100.0


@pytest.mark.ros
def test_trainer_refuses_a_demonstrations_file_of_another_run(spawn, tmp_path):
    """A demonstrations file made for another task stops the trainer before it launches its
    graph: exit code 2 and the reason."""
    cfg = yaml.safe_load(DEMO_CONFIG.read_text())
    other = _config(demos='')
    other = dataclasses.replace(other, task=dataclasses.replace(other.task, max_steps=100))
    cfg['sac']['demos'] = str(_write(tmp_path / 'other.npz', other))
    cfg['trainer'].update(run_dir=str(tmp_path / 'runs'))
    path = tmp_path / 'cfg.yaml'
    path.write_text(yaml.safe_dump(cfg))
    trainer = spawn([str(ROOT / 'install/uav_agent/lib/uav_agent/trainer'), '--ros-args',
                     '-p', f'config:={path}', '-p', 'run_name:=bad',
                     '-p', f'bag_dir:={tmp_path / "bags"}'], cwd=tmp_path)
    assert trainer.wait(timeout=120) == 2, trainer.output[-3000:]
    assert 'other.npz was made for another run: task' in trainer.output
    assert "'max_steps': 100" in trainer.output
    assert 'launched the graph' not in trainer.output


def test_a_stage_starts_from_sc1_with_the_boosted_map_acting_as_before_below_the_knee():
    """trainer_sc1_boost.yaml: start_from accepts sc1 under the boosted PWM map (the only
    PWM-map change it accepts); the started actor's actions equal sc1's on real SC1 states,
    and so do the commands wherever an action stays below the knee."""
    from uav_agent.checkpoint import load_actor
    from uav_agent.config import agent_config_from_dict
    from uav_agent.errors import CheckpointError
    from uav_agent.learner import Learner, make_pwm_map
    from uav_agent.observation import ObservationBuilder
    from uav_agent.session import make_world
    data = yaml.safe_load(BOOST_CONFIG.read_text())
    cfg = agent_config_from_dict(data, source=str(BOOST_CONFIG))
    assert (cfg.pwm_map.boost_from, cfg.pwm_map.boost_pwm) == (0.9, 100.0)
    learner = Learner(cfg)
    assert 'started from sc1 (SC1' in learner.start_from('sc1')
    sc1, sc1_cfg, params, _ = load_actor('sc1')
    plain = make_pwm_map(sc1_cfg)
    world = make_world(cfg)
    builder = ObservationBuilder(cfg.observation, learner.pwm_map)
    obs = []
    for seed in range(8):
        state = world.reset(seed=seed)
        builder.reset(state)
        obs.append(builder.build(state))
    world.close()
    obs = torch.from_numpy(np.stack(obs))
    with torch.no_grad():
        a_new, a_old = learner.sac.actor(obs).numpy(), sc1(obs).numpy()
    assert np.abs(a_new - a_old).max() <= 1e-6
    for a in a_new:
        below = a <= 0.9
        np.testing.assert_array_equal(learner.pwm_map.to_pwm(a)[below], plain.to_pwm(a)[below])
    data['pwm_map']['hover_max_pwm'] = 80
    with pytest.raises(CheckpointError, match='cannot start from it: pwm_map'):
        Learner(agent_config_from_dict(data)).start_from('sc1')


def _train_in_process(name, over, base=None, timeout=280):
    """Run ``scripts/train_in_process.py NAME JSON [--base BASE]`` in the repo; its result."""
    argv = [sys.executable, str(ROOT / 'scripts' / 'train_in_process.py'), name,
            json.dumps(over)] + (['--base', str(base)] if base is not None else [])
    res = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return res


@pytest.mark.timeout(300)
def test_train_in_process_runs_the_demonstrations_config(tmp_path):
    """``scripts/train_in_process.py NAME JSON --base config/trainer_sc1_demos.yaml`` (README:
    the in-process experiments): the stage config with its JSON overrides, started from sc1,
    the packaged demonstrations read, the final test on seeded draws, files under
    runs/exp/NAME."""
    import shutil
    import uuid
    name = f'pytest-tip-{uuid.uuid4().hex[:8]}'
    over = {'sac': {'learning_starts': 60, 'batch_size': 32, 'actor_delay_updates': 0},
            'trainer': {'total_steps': 150, 'final_eval_starts': 1, 'eval_every_steps': 0}}
    run = ROOT / 'runs' / 'exp' / name
    try:
        res = _train_in_process(name, over, DEMO_CONFIG)
        assert 'started from sc1 (SC1' in res.stdout
        assert 'from sc1_recoveries (8 of each batch of 32)' in res.stdout
        assert 'training finished (step budget): 150 steps' in res.stdout
        assert 'final test (last actor): survived' in res.stdout
        assert (run / 'actor.pt').is_file() and (run / 'trainer.pt').is_file()
    finally:
        shutil.rmtree(run, ignore_errors=True)


@pytest.mark.timeout(300)
def test_package_policy_writes_a_stage_card_whose_rows_evaluate_reproduces(tmp_path):
    """``python scripts/package_policy.py RUN --name NAME --command "..."`` (README: the model
    cards' rows come from it) on a short SC1 run (``--episodes 3 --out-dir``: the first 3 test
    draws, the files outside the package): the actor re-saved with its run and command, a card
    with the actor's, its start's and the PID's rows, and the actor's row what ``evaluate
    --policy <file>`` gives on the same draws."""
    import re
    import shutil
    import uuid
    name = f'pytest-pp-{uuid.uuid4().hex[:8]}'
    over = {'sac': {'learning_starts': 60, 'batch_size': 32, 'actor_delay_updates': 0},
            'trainer': {'total_steps': 120, 'final_eval_starts': 0, 'eval_every_steps': 0}}
    run = ROOT / 'runs' / 'exp' / name
    try:
        _train_in_process(name, over, ROOT / 'config' / 'trainer_sc1.yaml', timeout=200)
        out = tmp_path / 'pkg'
        res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'package_policy.py'),
                              str(run), '--name', 'pytest_sc1', '--command', 'make x',
                              '--episodes', '3', '--out-dir', str(out)],
                             capture_output=True, text=True, timeout=240, cwd=ROOT)
        assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    finally:
        shutil.rmtree(run, ignore_errors=True)
    from uav_agent import checkpoint
    assert not (checkpoint.POLICY_DIR / 'pytest_sc1.pt').exists()
    card = (out / 'pytest_sc1.md').read_text()
    _, _, _, meta = checkpoint.load_actor(out / 'pytest_sc1.pt')
    assert meta['packaged_as'] == 'pytest_sc1' and meta['command'] == 'make x'
    assert 'Scores on 3 seeded SC1 episodes (world draws seeded 7..9' in card
    rows = re.findall(r'\n\| (`pytest_sc1`|the stage\'s start \(`sc0`[^|]*|PID baseline) \| '
                      r'(\d+) % \| (\d+) % \| (\d+) % \| ([\d.]+) \|', card)
    assert [r[0].split(' (')[0] for r in rows] == ['`pytest_sc1`', "the stage's start",
                                                   'PID baseline'], card
    from uav_agent.evaluation.cli import main
    assert main(['--policy', str(out / 'pytest_sc1.pt'), '--scenario', 'SC1', '--episodes',
                 '3', '--out', str(tmp_path / 'ev')]) == 0
    summary = json.loads((tmp_path / 'ev' / 'metrics.json').read_text())['summary']
    actor = rows[0]
    assert int(actor[1]) == round(100 * summary['rates']['success_rate'])
    assert float(actor[4]) == pytest.approx(summary['mean']['spl'], abs=5e-4)


@pytest.mark.timeout(300)
def test_train_in_process_without_base_trains_the_main_jobs_sc0_config():
    """``scripts/train_in_process.py NAME JSON`` without ``--base`` (docs/learner_sweep.md):
    the main job's config/trainer_sc0.yaml with the overrides, under runs/exp/NAME."""
    import shutil
    import uuid
    name = f'pytest-tip0-{uuid.uuid4().hex[:8]}'
    over = {'sac': {'learning_starts': 60, 'batch_size': 32},
            'trainer': {'total_steps': 120, 'final_eval_starts': 1,
                        'final_continuous_starts': 0, 'eval_every_steps': 0}}
    run = ROOT / 'runs' / 'exp' / name
    try:
        res = _train_in_process(name, over)
        assert 'training finished (step budget): 120 steps' in res.stdout
        cfg = json.loads((run / 'config.json').read_text())
        assert cfg['scenario'] == 'SC0' and cfg['sac']['augment_mirror'] is True   # sc0's
        assert cfg['sac']['batch_size'] == 32 and cfg['trainer']['run_name'] == name
    finally:
        shutil.rmtree(run, ignore_errors=True)
