"""Learner stability options (layer-normalised critics, CAPS), the continuous test starts,
the steady-state error of the evaluation loop, and packaged policy names."""
import json

import numpy as np
import pytest
import torch

from uav_agent import checkpoint
from uav_agent.errors import AgentConfigError, CheckpointError
from uav_agent.evaluation.protocol import evaluate
from uav_agent.loop import continuous_starts, CORNER_ANGLES, corner_starts
from uav_agent.sac import EnsembleLayerNorm, preset, SAC


def _batch(n=256, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, 54, generator=g)
    obs[:, 30:] = 0.0                  # disabled groups read exactly zero
    act = torch.rand(n, 4, generator=g) * 2 - 1
    rew = torch.randn(n, generator=g)
    nxt = obs + 0.05 * torch.randn(n, 54, generator=g)
    nxt[:, 30:] = 0.0
    return obs, act, rew, nxt, torch.zeros(n)


def test_layer_norm_critics_normalise_hidden_features_and_learn():
    c = preset('fast', critic_layer_norm=True, q_hidden=(32, 32))
    sac = SAC(c, 54, 4, torch.Generator().manual_seed(0))
    norms = [m for m in sac.q.modules() if isinstance(m, EnsembleLayerNorm)]
    assert len(norms) == 2 and len([m for m in sac.q_target.modules()
                                    if isinstance(m, EnsembleLayerNorm)]) == 2
    # the first hidden pre-activation of each member has zero mean and unit variance per row,
    # however large the input: Q cannot grow without bound with the input scale
    x = 1000.0 * torch.randn(8, 58)
    h = sac.q.net[1](sac.q.net[0](x.unsqueeze(0).expand(2, -1, -1)))
    assert torch.allclose(h.mean(-1), torch.zeros(2, 8), atol=1e-4)
    assert torch.allclose(h.std(-1, unbiased=False), torch.ones(2, 8), atol=1e-3)
    batch = _batch()
    first = None
    for _ in range(60):
        loss = float(sac.update(batch)['loss/q'])
        first = first if first is not None else loss
    assert loss < 0.5 * first
    assert not any(isinstance(m, EnsembleLayerNorm)
                   for m in SAC(preset('fast'), 54, 4, torch.Generator()).q.modules())


def _sensitivity(sac, obs, sigma=0.05):
    g = torch.Generator().manual_seed(9)
    noise = torch.randn(obs.shape, generator=g) * sigma
    noise[:, 30:] = 0.0
    with torch.no_grad():
        return float((sac.actor(obs + noise) - sac.actor(obs)).norm(dim=-1).mean())


@pytest.mark.parametrize('term', ['caps_spatial', 'caps_temporal'])
def test_caps_smoothness_lowers_the_policy_gain(term):
    batch = _batch()
    out = {}
    for weight in (0.0, 20.0):
        c = preset('fast', q_hidden=(32, 32), **{term: weight})
        sac = SAC(c, 54, 4, torch.Generator().manual_seed(1))
        for _ in range(150):
            info = sac.update(batch)
        assert ('loss/caps' in info) == (weight > 0)
        if term == 'caps_spatial':
            out[weight] = _sensitivity(sac, batch[0])
        else:
            with torch.no_grad():
                out[weight] = float((sac.actor(batch[3]) - sac.actor(batch[0]))
                                    .norm(dim=-1).mean())
    assert out[20.0] < 0.5 * out[0.0]


def test_caps_and_sigma_values_are_checked():
    with pytest.raises(AgentConfigError, match='caps_spatial'):
        preset('fast', caps_spatial=-1.0)
    with pytest.raises(AgentConfigError, match='caps_sigma'):
        preset('fast', caps_sigma=0.0)


def test_continuous_starts_are_seeded_uniform_in_the_corner_box():
    a = continuous_starts(100)
    b = continuous_starts(100)
    c = continuous_starts(100, seed=1)
    assert len(a) == 100
    for (p1, r1), (p2, r2) in zip(a, b):
        np.testing.assert_array_equal(p1, p2)
        np.testing.assert_array_equal(r1, r2)
    assert not np.array_equal(a[0][0], c[0][0])
    pos = np.array([p for p, _ in a])
    rpy = np.array([r for _, r in a])
    assert pos[:, :2].min() >= -1.5 and pos[:, :2].max() <= 1.5
    assert pos[:, 2].min() >= 1.2 and pos[:, 2].max() <= 2.2
    assert rpy.min() >= CORNER_ANGLES[0] and rpy.max() <= CORNER_ANGLES[-1]
    # continuous, not the corner grid
    corners = {tuple(p) for p, _ in corner_starts()}
    assert not any(tuple(p) in corners for p in pos)
    assert np.unique(np.round(rpy, 3)).size > 250


def test_evaluate_reports_the_steady_state_error_of_the_last_2_5_s():
    from uav_agent.config import AgentConfig
    from uav_agent.learner import make_pwm_map, make_task
    from uav_agent.evaluation.pid import PidConfig, PidController
    from uav_agent.evaluation import metrics, protocol
    from uav_agent.loop import WorldStepper
    from uav_agent.session import make_world
    from uav_sim.airframe import load_airframe
    cfg = AgentConfig()
    pwm_map = make_pwm_map(cfg)
    task = make_task(cfg, pwm_map)
    world = make_world(cfg, rangers=False)
    starts = continuous_starts(3)
    pid = protocol.PidPolicy(load_airframe('thesis'), 0.05, PidConfig())
    state_box = {}

    class Stepper(WorldStepper):
        def reset(self, **kw):
            s = super().reset(**kw)
            state_box['s'] = s
            pid.reset(s)
            return s

        def receive(self):
            s = super().receive()
            state_box['s'] = s
            return s

    res = evaluate(lambda obs: pwm_map.to_action(pid.act(state_box['s'])), Stepper(world),
                   task, pwm_map, starts)
    # the same episodes through the evaluation protocol's recorder and metrics
    specs = [protocol.EpisodeSpec(label=str(i), seed=None, start=s) for i, s in enumerate(starts)]
    trajs = protocol.run_in_process(pid, specs, world, cfg.task)
    ss = [metrics.episode_metrics(t)['ss_error'] for t in trajs]
    world.close()
    assert res.survived == 3 and 0 < res.ss_error < 0.2
    assert res.ss_error == pytest.approx(float(np.mean(ss)), rel=0.05, abs=2e-3)
    del PidController


def test_packaged_names_resolve_and_unknown_names_are_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(checkpoint, 'POLICY_DIR', tmp_path)
    (tmp_path / 'hover.pt').write_bytes(b'')
    assert checkpoint.packaged_policies() == ['hover']
    assert checkpoint.resolve('hover') == tmp_path / 'hover.pt'
    assert str(checkpoint.resolve('runs/x/actor.pt')) == 'runs/x/actor.pt'
    with pytest.raises(CheckpointError, match=r'no packaged policy.*packaged: hover'):
        checkpoint.resolve('sc9')
    with pytest.raises(CheckpointError, match='corrupt'):
        checkpoint.load_actor('hover')


def test_learning_curve_cli_draws_one_column_per_seed(tmp_path):
    import matplotlib.image as mpimg
    from uav_agent import curve
    runs = []
    for seed in (1, 2, 3):
        run = tmp_path / f'sc0-s{seed}'
        run.mkdir()
        with open(run / 'episodes.csv', 'w') as f:
            f.write('env_steps,wall_s,episode,return,steps,end_reason,mean_distance,'
                    'final_error\n')
            for i in range(1, 60):
                f.write(f'{i * 250},{i},{i},{100 + 3 * i + seed},250,TIME_LIMIT,0.5,0.1\n')
        with open(run / 'evals.csv', 'w') as f:
            f.write('env_steps,wall_s,episodes,survival_rate,mean_distance,'
                    'worst_mean_distance,mean_return,starts\n')
            for i in range(1, 6):
                f.write(f'{i * 3000},{i},24,1.0,{0.6 / i},{0.8 / i},250,tilted\n')
        runs.append(str(run))
    one, three = tmp_path / 'one.png', tmp_path / 'three.png'
    assert curve.main([runs[0], str(one)]) == 0
    assert curve.main(runs + [str(three)]) == 0
    w1, w3 = mpimg.imread(one).shape[1], mpimg.imread(three).shape[1]
    assert w3 > w1                       # three columns are wider than the single-run figure
    with pytest.raises(SystemExit):
        curve.main([str(three)])


def _stage_config(stage, **sac):
    from uav_agent.config import agent_config_from_dict
    return agent_config_from_dict({'seed': 5, 'observation': {'stage': stage},
                                   'sac': dict({'critic_layer_norm': True}, **sac)})


@pytest.mark.parametrize('source', ['actor', 'trainer'])
def test_start_from_is_function_preserving_for_the_groups_a_stage_adds(tmp_path, source):
    from uav_agent.learner import Learner
    from uav_agent.observation import stage_mask
    old = Learner(_stage_config('SC0', augment_mirror=True))
    batch = _batch(64)
    for _ in range(5):
        old.sac.update(batch)             # weights away from their initial values
    if source == 'actor':
        path = checkpoint.save_actor(tmp_path / 'a.pt', old.sac.actor, old.config,
                                     old.pwm_map.params, meta={'env_steps': 7}, sac=old.sac)
    else:
        path = checkpoint.save_trainer(tmp_path / 't.pt', old)
    new = Learner(_stage_config('SC1'))
    text = new.start_from(path)
    added = int((stage_mask('SC1') & ~stage_mask('SC0')).sum())
    assert f'{added} new input values zero-weighted' in text and 'q_target' in text
    g = torch.Generator().manual_seed(3)
    obs = torch.randn(32, 54, generator=g)
    obs_sc1 = obs * torch.from_numpy(stage_mask('SC1')).float()   # rangers etc. live
    obs_sc0 = obs * torch.from_numpy(stage_mask('SC0')).float()
    act = torch.rand(32, 4, generator=g) * 2 - 1
    with torch.no_grad():
        assert torch.allclose(new.sac.actor(obs_sc1), old.sac.actor(obs_sc0), atol=1e-6)
        for name in ('q', 'q_target'):
            q_new = getattr(new.sac, name)(torch.cat([obs_sc1, act], -1))
            q_old = getattr(old.sac, name)(torch.cat([obs_sc0, act], -1))
            assert torch.allclose(q_new, q_old, atol=1e-5), name
        # and the new groups do get gradients: training can learn to use them
    new.sac.update(_batch(64, seed=4))
    assert new.env_steps == 0 and len(new.buffer) == 0


def test_start_from_refuses_mismatched_networks_by_name(tmp_path):
    from uav_agent.learner import Learner
    old = Learner(_stage_config('SC0'))
    path = checkpoint.save_actor(tmp_path / 'a.pt', old.sac.actor, old.config,
                                 old.pwm_map.params)
    with pytest.raises(CheckpointError, match=r'sac.q_hidden \(128, 128\) != \(64, 64\)'):
        Learner(_stage_config('SC1', q_hidden=[64, 64])).start_from(path)
    with pytest.raises(CheckpointError, match='critic_layer_norm'):
        Learner(_stage_config('SC1', critic_layer_norm=False)).start_from(path)
    with pytest.raises(CheckpointError, match='no packaged policy'):
        Learner(_stage_config('SC1')).start_from('nope')
    # an actor-only file: the actor is kept, the critics start fresh
    assert 'loaded actor;' in Learner(_stage_config('SC1')).start_from(path)


def test_trainer_config_init_from_starts_the_session_and_resume_ignores_it(tmp_path):
    import dataclasses
    from uav_agent.config import agent_config_from_dict
    from uav_agent.learner import Learner
    from uav_agent.loop import WorldStepper
    from uav_agent.session import make_world, TrainingSession
    old = Learner(_stage_config('SC0'))
    path = checkpoint.save_actor(tmp_path / 'a.pt', old.sac.actor, old.config,
                                 old.pwm_map.params, sac=old.sac)
    cfg = agent_config_from_dict({
        'seed': 5, 'sac': {'critic_layer_norm': True, 'learning_starts': 20, 'batch_size': 16},
        'trainer': {'init_from': str(path), 'total_steps': 40, 'eval_every_steps': 0,
                    'final_eval_starts': 0, 'run_dir': str(tmp_path), 'run_name': 'init'}})
    logs = []
    world = make_world(cfg, rangers=False)
    session = TrainingSession(cfg, WorldStepper(world), log=logs.append)
    assert any(line.startswith(f'started from {path}') for line in logs)
    for a, b in zip(session.learner.sac.actor.parameters(), old.sac.actor.parameters()):
        assert torch.equal(a, b)
    session.run()
    logs.clear()
    resumed = TrainingSession(dataclasses.replace(cfg), WorldStepper(world), log=logs.append,
                              resume=str(tmp_path / 'init' / 'trainer.pt'))
    assert not any('started from' in line for line in logs) and resumed.learner.env_steps == 40
    world.close()


def test_position_knee_keeps_the_gain_at_the_target_and_compresses_far_errors():
    from uav_agent.action import PwmMap, PwmMapConfig
    from uav_agent.observation import layout_id, ObservationBuilder, ObservationConfig
    from uav_common.state import StepState
    pwm_map = PwmMap(PwmMapConfig(mode='affine'))

    def obs(cfg, err):
        state = StepState()
        state.target = np.array([0.0, 0.0, 1.7])
        state.position = state.target + np.asarray(err, float)
        state.orientation = np.array([0.0, 0.0, 0.0, 1.0])
        b = ObservationBuilder(cfg, pwm_map)
        b.reset(state)
        return b.build(state)[0:3]

    knee = ObservationConfig(position_knee=0.1, position_scale=5.0)
    near = obs(knee, [0.002, -0.002, 0.001])
    np.testing.assert_allclose(near, 5.0 * np.array([0.002, -0.002, 0.001]), rtol=0.02)
    far = obs(knee, [12.0, -1.5, 0.0])
    np.testing.assert_allclose(far, [0.5 * np.log1p(120.0), -0.5 * np.log1p(15.0), 0.0],
                               rtol=1e-5)
    assert 2.0 < far[0] < 2.5                        # a 12 m start stays O(1)
    np.testing.assert_allclose(obs(ObservationConfig(), [12.0, -1.5, 0.0]), [12.0, -1.5, 0.0])
    # checkpoints of the linear layout keep their id; the knee gets its own
    assert layout_id(ObservationConfig()) == 'table4.1-v1-714231ed1863'
    assert layout_id(knee) != layout_id(ObservationConfig(position_scale=5.0))
    with pytest.raises(AgentConfigError, match='position_knee'):
        ObservationConfig(position_knee=-1.0)


def test_eval_online_checks_both_actors_on_the_same_starts(tmp_path):
    from uav_agent.config import agent_config_from_dict
    from uav_agent.curve import read_evals
    from uav_agent.loop import WorldStepper
    from uav_agent.session import make_world, TrainingSession
    cfg = agent_config_from_dict({
        'seed': 2, 'sac': {'actor_ema': 0.5, 'learning_starts': 20, 'batch_size': 16},
        'trainer': {'total_steps': 60, 'eval_every_steps': 30, 'eval_starts': 2,
                    'eval_online': True, 'final_eval_starts': 0, 'run_dir': str(tmp_path),
                    'run_name': 'pair', 'eval_set': 'tilted'}})
    world = make_world(cfg, rangers=False)
    TrainingSession(cfg, WorldStepper(world)).run()
    world.close()
    averaged, online = read_evals(tmp_path / 'pair'), read_evals(tmp_path / 'pair', online=True)
    assert [r['env_steps'] for r in averaged] == [r['env_steps'] for r in online] == ['30', '60']
    assert {r['starts'] for r in averaged} == {'tilted'}
    assert {r['starts'] for r in online} == {'tilted-online'}
    # 40 updates with tau 0.5: the two actors differ, and so (almost surely) do their flights
    assert [r['mean_distance'] for r in averaged] != [r['mean_distance'] for r in online]


def test_alpha_min_is_a_floor_of_the_automatic_temperature():
    batch = _batch()
    out = {}
    for floor in (0.0, 0.18):
        sac = SAC(preset('fast', q_hidden=(32, 32), alpha=0.2, alpha_min=floor), 54, 4,
                  torch.Generator().manual_seed(0))
        for _ in range(200):
            sac.update(batch)
        out[floor] = sac.alpha
    assert out[0.0] < 0.18 and out[0.18] == pytest.approx(0.18, rel=1e-5)
    with pytest.raises(AgentConfigError, match='alpha_min'):
        preset('fast', alpha_min=-0.1)


def test_sweep_table_from_final_reads_the_runs_own_final_test(tmp_path):
    """``scripts/sweep_table.py --from-final`` (the table of docs/learner_sweep.md): last-actor
    scores from final_eval.json, the worst check of the second half from evals.csv."""
    import json
    import subprocess
    import sys
    from conftest import ROOT
    run = tmp_path / 'ln-s9'
    run.mkdir()
    (run / 'config.json').write_text(json.dumps({'seed': 9}))
    last = {'episodes': 216, 'survived': 215, 'mean_distance': 0.321, 'ss_error': 0.112,
            'continuous': {'episodes': 100, 'survived': 100, 'mean_distance': 0.19,
                           'ss_error': 0.098}}
    (run / 'final_eval.json').write_text(json.dumps({'last': last}))
    with open(run / 'evals.csv', 'w') as f:
        f.write('env_steps,wall_s,episodes,survival_rate,mean_distance,worst_mean_distance,'
                'mean_return,starts\n')
        for step, dist in ((50, 0.9), (100, 0.3), (150, 0.45), (200, 0.2)):
            f.write(f'{step},1,24,1.0,{dist},{dist},300,tilted\n')
            f.write(f'{step},1,24,1.0,0.8,0.8,300,tilted-online\n')
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'sweep_table.py'),
                          '--from-final', str(run)], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    row = [line for line in res.stdout.splitlines() if line.startswith('| ln-s9')][0]
    assert row == ('| ln-s9 | 9 | 200 | 215/216 | 0.321 | 0.112 | 0.450 (3); online actor '
                   '0.800 | 100/100 | 0.190 | 0.098 |')


def test_hover_fixed_point_script_deterministic_is_a_fixed_point_stochastic_is_not():
    """``python scripts/hover_fixed_point.py <actor>`` (README, "Why the deterministic policy
    needs care"): from the target at rest the deterministic actor settles on an exact fixed
    point (std 0 over steps 100-250), the sampled one keeps moving."""
    import re
    import subprocess
    import sys
    from conftest import ROOT
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'hover_fixed_point.py'), 'sc0',
                          '--episodes', '1'], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    vec = r'\[\s*([-\d.e]+)\s+([-\d.e]+)\s+([-\d.e]+)\]'
    rows = {m.group(1): [float(v) for v in m.groups()[1:]] for m in re.finditer(
        rf'(deterministic|stochastic) +mean error {vec} m, std {vec} m', res.stdout)}
    assert set(rows) == {'deterministic', 'stochastic'}, res.stdout
    assert max(rows['deterministic'][3:]) < 1e-3, rows
    assert max(rows['stochastic'][3:]) > 1e-3, rows
    assert max(abs(v) for v in rows['deterministic'][:3]) < 0.2, rows   # near the target


def test_plot_learner_diagnostics_reads_tensorboard_and_checks(tmp_path):
    """``python scripts/plot_learner_diagnostics.py OUT.png RUN..`` (docs/learner_sweep.md): one
    PNG, and per run the last half's largest Q and critic loss and worst check, as logged."""
    import subprocess
    import sys
    from torch.utils.tensorboard import SummaryWriter
    from conftest import ROOT
    run = tmp_path / 'diag-s1'
    writer = SummaryWriter(str(run / 'tb'))
    for step in range(0, 10001, 1000):
        writer.add_scalar('q/mean', 50.0 + step / 1000, step)     # last half max 60.0
        writer.add_scalar('loss/q', 3.0 if step == 6000 else 1.0, step)
        writer.add_scalar('train/alpha', 0.1, step)
    writer.close()
    with open(run / 'evals.csv', 'w') as f:
        f.write('env_steps,wall_s,episodes,survival_rate,mean_distance,worst_mean_distance,'
                'mean_return,starts\n')
        for step, dist in ((2000, 0.9), (6000, 0.35), (10000, 0.25)):
            f.write(f'{step},1,24,1.0,{dist},{dist},300,tilted\n')
    out = tmp_path / 'diag.png'
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'plot_learner_diagnostics.py'),
                          str(out), str(run)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert ('diag-s1: Q last half max 60.0 (mean 57.5), critic loss last half max 3.00, worst '
            'check last half 0.350 m') in res.stdout, res.stdout
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and out.stat().st_size > 20_000


@pytest.mark.timeout(400)
def test_sweep_table_integral_gain_0_flies_the_raw_actor_as_its_card_says(tmp_path):
    """``python scripts/sweep_table.py --integral-gain 0 RUN`` (docs/learner_sweep.md: the raw
    rows): the run's last actor (here the packaged ``sc0``) flown without its set-point integrator
    on the 216 corners and the 100 fresh starts gives the raw rows of the sc0 model card; with
    ``--from-final`` the option is refused (that test flew the actor with its own gain)."""
    import re
    import shutil
    import subprocess
    import sys
    from conftest import ROOT
    from uav_agent import checkpoint
    run = tmp_path / 'sc0-run'
    run.mkdir()
    shutil.copy(checkpoint.POLICY_DIR / 'sc0.pt', run / 'actor.pt')
    script = str(ROOT / 'scripts' / 'sweep_table.py')
    res = subprocess.run([sys.executable, script, '--integral-gain', '0', '--json',
                          str(tmp_path / 'raw.json'), str(run)], capture_output=True, text=True,
                         timeout=380)
    assert res.returncode == 0, res.stderr[-2000:]
    got = json.loads((tmp_path / 'raw.json').read_text())[0]
    card = (checkpoint.POLICY_DIR / 'sc0.md').read_text()
    for key, label in (('corners', r'216 corner starts, raw actor \(integrator off\)'),
                       ('continuous', '100 fresh continuous starts, raw actor')):
        m = re.search(rf'\| {label} \| (\d+)/(\d+) \| ([\d.]+) m \| ([\d.]+) m \|', card)
        assert m, label
        assert (got[key]['survived'], got[key]['episodes']) == (int(m[1]), int(m[2]))
        assert round(got[key]['mean_distance'], 3) == float(m[3]), (key, got[key])
        assert round(got[key]['ss_error'], 3) == float(m[4]), (key, got[key])
    bad = subprocess.run([sys.executable, script, '--from-final', '--integral-gain', '0',
                          str(run)], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and 'not with --from-final' in bad.stderr
