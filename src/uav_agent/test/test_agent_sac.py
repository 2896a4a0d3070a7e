"""Agent core: SAC updates, replay buffer, seeded determinism, checkpoints, Gymnasium env."""
import csv

import numpy as np
import pytest
import torch

from uav_agent.config import agent_config_from_dict
from uav_agent.replay import ReplayBuffer
from uav_agent.sac import preset, SAC


def _filled_buffer(n=512, seed=0):
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(1000, 54, 4, np.random.default_rng(seed))
    for i in range(n):
        buf.add(rng.normal(size=54), rng.uniform(-1, 1, 4), rng.normal(), rng.normal(size=54),
                i % 50 == 0, i % 50 == 25)
    return buf


@pytest.mark.parametrize('variant', ['modern', 'thesis'])
def test_sac_update_shapes_and_effect(variant):
    base = 'fast' if variant == 'modern' else 'thesis'
    c = preset(base, batch_size=64, buffer_size=1000, q_hidden=(32, 32))
    sac = SAC(c, 54, 4, torch.Generator().manual_seed(0))
    buf = _filled_buffer()
    obs, act, rew, nxt, term = buf.sample(64)
    assert obs.shape == (64, 54) and act.shape == (64, 4) and rew.shape == (64,)
    assert nxt.shape == (64, 54) and term.shape == (64,) and obs.dtype == torch.float32
    assert sac.q(torch.cat([obs, act], -1)).shape == (2, 64)
    before = {k: v.clone() for k, v in sac.actor.state_dict().items()}
    q_before = [p.clone() for p in sac.q.parameters()]
    target = sac.q_target if variant == 'modern' else sac.v_target
    t_before = [p.clone() for p in target.parameters()]
    info = sac.update((obs, act, rew, nxt, term))
    assert all(torch.isfinite(v) for v in info.values())
    assert any(not torch.equal(before[k], v) for k, v in sac.actor.state_dict().items())
    assert any(not torch.equal(a, b) for a, b in zip(q_before, sac.q.parameters()))
    # Polyak: targets moved, but only by tau of the way
    moved = [(p - t0).abs().max() for p, t0 in zip(target.parameters(), t_before)]
    assert max(moved) > 0
    a, logp = sac.actor.sample(obs)
    assert a.shape == (64, 4) and logp.shape == (64,) and a.abs().max() <= 1.0
    if variant == 'thesis':
        assert sac.v is not None and sac.alpha == pytest.approx(1.0)
        sac.update((obs, act, rew, nxt, term))
        assert sac.alpha == pytest.approx(1.0)   # fixed temperature
    else:
        assert sac.v is None and sac.alpha != pytest.approx(0.2)  # auto temperature moved


def test_replay_keeps_terminated_and_truncated_apart():
    buf = ReplayBuffer(10, 54, 4, np.random.default_rng(0))
    buf.add(np.zeros(54), np.zeros(4), 1.0, np.ones(54), terminated=False, truncated=True)
    buf.add(np.zeros(54), np.zeros(4), 2.0, np.ones(54), terminated=True, truncated=False)
    assert buf.truncated[:2].tolist() == [1.0, 0.0] and buf.terminated[:2].tolist() == [0.0, 1.0]
    # the bootstrap mask fed to SAC is `terminated` only: truncated rows bootstrap
    _, _, rew, _, term = buf.sample(64)
    assert set(zip(rew.tolist(), term.tolist())) == {(1.0, 0.0), (2.0, 1.0)}
    for i in range(20):
        buf.add(np.zeros(54), np.zeros(4), 0.0, np.zeros(54), False, False)
    assert len(buf) == 10 and buf.pos == 2


def test_truncated_transition_bootstraps_in_target():
    """One update from the same start on two batches of the same input: [truncated,
    terminated] pulls Q up towards the bootstrap value (~99 for row 0), [terminated,
    terminated] pulls it down towards the reward 0. Treating truncation as terminal (no
    bootstrap) would make the two updates equal."""
    c = preset('fast', batch_size=2, buffer_size=10, q_hidden=(8, 8), auto_alpha=False)
    obs = torch.zeros(2, 54)
    sa = torch.cat([obs, torch.zeros(2, 4)], -1)
    after = {}
    for name, term in (('truncated', [0.0, 1.0]), ('terminated', [1.0, 1.0])):
        sac = SAC(c, 54, 4, torch.Generator().manual_seed(0))
        with torch.no_grad():
            sac.q_target.net[-1].bias.fill_(100.0)   # a large next-state value
        before = sac.q(sa).detach()
        assert torch.allclose(before[:, 0], before[:, 1])      # identical inputs
        sac.update((obs, torch.zeros(2, 4), torch.zeros(2), obs, torch.tensor(term)))
        after[name] = sac.q(sa).detach()
    assert (after['truncated'].mean() > before.mean()).item()
    assert (after['terminated'].mean() < before.mean()).item()


def _small_config(seed=3, **trainer):
    return agent_config_from_dict({
        'seed': seed,
        'sac': {'batch_size': 32, 'buffer_size': 2000, 'learning_starts': 100,
                'q_hidden': [32, 32], 'policy_hidden': [16, 16]},
        'trainer': dict({'total_steps': 300, 'eval_every_steps': 0, 'final_eval_starts': 0,
                         'log_every_s': 1000, 'checkpoint_every_s': 1000}, **trainer)})


def _run_actions(config, steps):
    from uav_agent.learner import Learner, make_task
    from uav_agent.loop import EpisodeRunner, WorldStepper
    from uav_agent.session import make_world
    learner = Learner(config)
    world = make_world(config, rangers=False)
    task = make_task(config, learner.pwm_map)
    runner = EpisodeRunner(learner, WorldStepper(world), task, seed=config.seed)
    actions = []
    orig = learner.act

    def spy(obs):
        a = orig(obs)
        actions.append(a.copy())
        return a
    learner.act = spy
    for _ in range(steps):
        runner.step()
    world.close()
    return np.array(actions), learner


def test_seeded_run_repeats_actions_exactly():
    torch.set_num_threads(1)
    a1, l1 = _run_actions(_small_config(seed=3), 300)
    a2, _ = _run_actions(_small_config(seed=3), 300)
    a3, _ = _run_actions(_small_config(seed=4), 300)
    assert l1.sac.updates > 100          # learning happened inside the compared window
    np.testing.assert_array_equal(a1, a2)
    assert not np.array_equal(a1, a3)


def test_checkpoint_round_trip_resumes_identically(tmp_path):
    from uav_agent import checkpoint
    from uav_agent.learner import Learner
    torch.set_num_threads(1)
    _, learner = _run_actions(_small_config(seed=5), 250)
    path = checkpoint.save_trainer(tmp_path / 'trainer.pt', learner, extra={'run_name': 'x'})
    restored, extra = checkpoint.load_trainer(path, Learner)
    assert extra == {'run_name': 'x'}
    assert restored.env_steps == learner.env_steps and restored.episodes == learner.episodes
    assert len(restored.buffer) == len(learner.buffer) == 250
    assert restored.sac.updates == learner.sac.updates
    np.testing.assert_array_equal(restored.buffer.obs[:250], learner.buffer.obs[:250])
    assert restored.sac.alpha == learner.sac.alpha
    # same RNG and weights: next actions and the next update are identical
    obs = np.linspace(-1, 1, 54).astype(np.float32)
    np.testing.assert_array_equal(restored.act(obs), learner.act(obs))
    learner._update_credit = restored._update_credit = 1.0
    learner.learn()
    restored.learn()
    for a, b in zip(learner.sac.q.parameters(), restored.sac.q.parameters()):
        assert torch.equal(a, b)
    # actor-only checkpoint: deterministic outputs equal
    apath = checkpoint.save_actor(tmp_path / 'actor.pt', learner.sac.actor, learner.config,
                                  learner.pwm_map.params)
    actor, cfg, pwm, _ = checkpoint.load_actor(apath)
    t = torch.from_numpy(obs)[None]
    assert torch.equal(actor(t), learner.sac.actor(t)) and cfg == learner.config
    assert pwm == learner.pwm_map.params


def test_checkpoint_refuses_incompatible_and_corrupt(tmp_path):
    from dataclasses import replace
    from uav_agent import checkpoint
    from uav_agent.errors import CheckpointError
    from uav_agent.learner import Learner
    from uav_agent.observation import ObservationConfig
    cfg = _small_config()
    learner = Learner(cfg)
    apath = checkpoint.save_actor(tmp_path / 'a.pt', learner.sac.actor, cfg, (0, 9, 27))
    with pytest.raises(CheckpointError, match='format'):
        checkpoint.load_trainer(apath, Learner)
    with pytest.raises(CheckpointError, match='layout'):
        other = replace(cfg, observation=ObservationConfig(velocity_frame='body'))
        from uav_agent.observation import layout_id
        checkpoint.load_actor(apath, expected_layout=layout_id(other.observation))
    data = torch.load(apath, weights_only=True)
    data['layout_id'] = 'table4.1-v0-deadbeef'
    torch.save(data, tmp_path / 'layout.pt')
    with pytest.raises(CheckpointError, match='observation layout'):
        checkpoint.load_actor(tmp_path / 'layout.pt')
    data['layout_id'], data['version'] = checkpoint.layout_id(cfg.observation), 99
    torch.save(data, tmp_path / 'version.pt')
    with pytest.raises(CheckpointError, match='version 99'):
        checkpoint.load_actor(tmp_path / 'version.pt')
    raw = (tmp_path / 'a.pt').read_bytes()
    (tmp_path / 'trunc.pt').write_bytes(raw[:len(raw) // 2])
    with pytest.raises(CheckpointError, match='corrupt'):
        checkpoint.load_actor(tmp_path / 'trunc.pt')
    # an arbitrary pickled object is refused, its code never runs
    torch.save({'format': checkpoint.ACTOR_FORMAT, 'evil': _Evil()}, tmp_path / 'evil.pt')
    with pytest.raises(CheckpointError, match='corrupt'):
        checkpoint.load_actor(tmp_path / 'evil.pt')
    assert not _Evil.ran
    with pytest.raises(CheckpointError, match='no such'):
        checkpoint.load_actor(tmp_path / 'missing.pt')


class _Evil:
    ran = False

    def __reduce__(self):
        return (_mark_ran, ())


def _mark_ran():
    _Evil.ran = True
    return None


def test_gymnasium_env_passes_check_env():
    from gymnasium.utils.env_checker import check_env
    from uav_agent.env import UavEnv
    env = UavEnv(_small_config())
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0, options={'start': ([1.5, -1.5, 2.2], [0.0, 0.0, 0.785])})
    np.testing.assert_allclose(obs[0:3], [1.5, -1.5, 0.5], atol=1e-6)
    obs, r, term, trunc, info = env.step(np.zeros(4, np.float32))
    np.testing.assert_allclose(info['pwm'], env.pwm_map.mid)
    env.close()


def test_session_keeps_best_actor_selected_on_held_out_starts(tmp_path):
    """Periodic checks on sampled (not corner) starts pick actor_best.pt; the final test runs
    the 216-corner protocol on it and on the last actor, and resume keeps the selection."""
    import json
    from uav_agent import checkpoint
    from uav_agent.loop import corner_starts
    from uav_agent.session import TrainingSession, make_world
    from uav_agent.loop import WorldStepper
    torch.set_num_threads(1)
    cfg = _small_config(seed=6, total_steps=400, eval_every_steps=100, eval_starts=3,
                        final_eval_starts=2, final_continuous_starts=3,
                        run_dir=str(tmp_path), run_name='best')
    world = make_world(cfg, rangers=False)
    session = TrainingSession(cfg, WorldStepper(world))
    corners = {tuple(np.r_[p, r]) for p, r in corner_starts()}
    held_out = [tuple(np.r_[p, r]) for p, r in session._eval_starts]
    assert len(held_out) == 3 and not corners & set(held_out)
    summary = session.run()
    run = tmp_path / 'best'
    evals = list(csv.DictReader(open(run / 'evals.csv')))
    assert [int(e['env_steps']) for e in evals] == [100, 200, 300, 400]
    assert {e['starts'] for e in evals} == {'sampled'}
    # the best row by (survived, -mean distance) is the one whose actor was kept
    best_row = max(evals, key=lambda e: (round(float(e['survival_rate']) * 3),
                                         -float(e['mean_distance'])))
    _, _, _, meta = checkpoint.load_actor(run / 'actor_best.pt')
    assert meta['env_steps'] == int(best_row['env_steps']) == session.best['env_steps']
    assert summary.best_actor_checkpoint == str(run / 'actor_best.pt')
    final = json.loads((run / 'final_eval.json').read_text())
    assert final['best']['episodes'] == final['last']['episodes'] == 2
    # the last actor is reported first; both are also tested on the fresh continuous starts
    assert summary.final_eval['mean_distance'] == final['last']['mean_distance']
    assert final['last']['continuous']['episodes'] == final['best']['continuous']['episodes'] \
        == 3
    assert 0 <= final['last']['ss_error'] and 0 <= final['last']['continuous']['ss_error']
    if session.best['env_steps'] != 400:     # a different actor: its own score
        assert summary.final_eval_best['mean_distance'] == final['best']['mean_distance']
    else:
        assert summary.final_eval_best is None
    resumed = TrainingSession(cfg, WorldStepper(world), resume=str(run / 'trainer.pt'))
    assert resumed.best == session.best
    world.close()


def test_target_entropy_anneals_linearly_after_learning_starts():
    from uav_agent.errors import AgentConfigError
    from uav_agent.sac import target_entropy_at
    c = preset('fast', learning_starts=1000, target_entropy=-4.0, target_entropy_end=-12.0,
               entropy_anneal_steps=10_000)
    assert [target_entropy_at(c, n) for n in (0, 1000, 6000, 11_000, 50_000)] == \
        [-4.0, -4.0, -8.0, -12.0, -12.0]
    assert target_entropy_at(preset('fast'), 10 ** 6) == preset('fast').target_entropy
    with pytest.raises(AgentConfigError, match='entropy_anneal_steps'):
        preset('fast', entropy_anneal_steps=-1)


def test_learning_rate_decays_linearly_and_reaches_every_optimiser():
    from uav_agent.errors import AgentConfigError
    from uav_agent.sac import lr_at
    c = preset('fast', learning_starts=0, lr=1e-3, lr_end=1e-4, lr_decay_steps=900)
    assert [round(lr_at(c, n), 9) for n in (0, 450, 900, 5000)] == [1e-3, 5.5e-4, 1e-4, 1e-4]
    assert lr_at(preset('fast'), 10 ** 6) == preset('fast').lr
    sac = SAC(c, 54, 4, torch.Generator().manual_seed(0))
    sac.set_lr(2e-4)
    groups = [g for o in (sac.actor_opt, sac.q_opt, sac.alpha_opt) for g in o.param_groups]
    assert {g['lr'] for g in groups} == {2e-4}
    with pytest.raises(AgentConfigError, match='lr_end'):
        preset('fast', lr_end=0.0)


def _spied_runner(seed, **runner_options):
    """An in-process EpisodeRunner whose episodes' first (position, rpy) are collected.

    Returns (learner, world, runner, episodes): each entry of ``episodes`` is [position, rpy,
    None] (the third slot free for the test).
    """
    from uav_common.convert import quat_to_rpy
    from uav_agent.learner import Learner, make_task
    from uav_agent.loop import EpisodeRunner, WorldStepper
    from uav_agent.session import make_world
    cfg = _small_config(seed=seed)
    learner = Learner(cfg)
    world = make_world(cfg, rangers=False)
    task = make_task(cfg, learner.pwm_map)
    runner = EpisodeRunner(learner, WorldStepper(world), task, seed=cfg.seed, **runner_options)
    episodes = []
    orig = task.reset

    def spy(state):
        episodes.append([state.position.copy(), quat_to_rpy(state.orientation), None])
        return orig(state)
    task.reset = spy
    return learner, world, runner, episodes


def test_failed_starts_are_retried_with_the_configured_probability():
    learner, world, runner, episodes = _spied_runner(8, retry_failed=0.5)
    runner.on_episode = lambda stats: episodes[-1].__setitem__(2, stats.terminated)
    while learner.episodes < 40:     # random actions: nearly every episode crashes
        runner.step()
    world.close()
    pairs = list(zip(episodes[:-1], episodes[1:]))
    same = [np.allclose(a[0], b[0]) and np.allclose(a[1], b[1], atol=1e-6) for a, b in pairs]
    after_fail = [s for (a, _), s in zip(pairs, same) if a[2]]
    assert runner.retries == sum(after_fail) and 8 <= runner.retries <= 32   # ~half of ~39
    assert not any(s for (a, _), s in zip(pairs, same) if not a[2])      # only failures


def test_tilted_training_starts_come_with_their_probability_and_triple_tilts():
    from uav_agent.errors import AgentConfigError
    from uav_agent.loop import CORNER_XY, CORNER_Z
    learner, world, runner, starts = _spied_runner(9, tilted_starts=0.5)
    while learner.episodes < 40:
        runner.step()
    world.close()
    tilted = [(p, r) for p, r, _ in starts if np.allclose(np.abs(r), 0.785, atol=1e-5)]
    assert 10 <= len(tilted) <= 30                  # ~half of ~41 (grid draws: 0.6 %)
    assert len({tuple(np.sign(r)) for _, r in tilted}) >= 4      # random signs
    for pos, _ in tilted:
        assert CORNER_XY[0] <= pos[0] <= CORNER_XY[1] and CORNER_XY[0] <= pos[1] <= CORNER_XY[1]
        assert CORNER_Z[0] <= pos[2] <= CORNER_Z[1]
    assert len({round(float(p[0]), 6) for p, _ in tilted}) == len(tilted)   # continuous
    with pytest.raises(AgentConfigError, match='tilted_starts'):
        agent_config_from_dict({'trainer': {'tilted_starts': 1.5}})
    with pytest.raises(AgentConfigError, match='eval_starts must be >= 1'):
        agent_config_from_dict({'trainer': {'eval_starts': 0}})
    with pytest.raises(AgentConfigError, match='tilted_starts: SC0 only'):
        agent_config_from_dict({'scenario': 'SC1', 'trainer': {'tilted_starts': 0.2}})


def test_tilted_selection_starts_have_corner_attitudes_off_the_corner_positions():
    from uav_agent.errors import AgentConfigError
    from uav_agent.loop import CORNER_ANGLES, CORNER_XY, CORNER_Z
    from uav_agent.session import check_starts
    cfg = agent_config_from_dict({'trainer': {'eval_set': 'tilted', 'eval_starts': 200}})
    starts = check_starts(cfg)
    assert len(starts) == 200
    for pos, rpy in starts:
        assert set(rpy) <= set(CORNER_ANGLES)
        assert not (pos[0] in CORNER_XY and pos[1] in CORNER_XY and pos[2] in CORNER_Z)
    assert len({tuple(p) for p, _ in starts}) > 100            # spread over the grid
    with pytest.raises(AgentConfigError, match='eval_set'):
        agent_config_from_dict({'trainer': {'eval_set': 'hard'}})


def _grad_norm(params):
    return float(torch.linalg.vector_norm(torch.stack([
        torch.linalg.vector_norm(p.grad) for p in params if p.grad is not None])))


def test_grad_clip_bounds_every_networks_gradient_norm_and_adam_is_fused():
    """``sac.grad_clip``: after an update each network's last gradient has a global norm of
    at most the clip (unclipped, the same batch gives larger norms); every optimiser is
    the fused Adam (README, "The method")."""
    buf = _filled_buffer()
    batch = buf.sample(64)
    norms = {}
    for clip in (0.0, 0.05):
        c = preset('fast', batch_size=64, buffer_size=1000, q_hidden=(32, 32), grad_clip=clip)
        sac = SAC(c, 54, 4, torch.Generator().manual_seed(0))
        sac.update(tuple(t.clone() for t in batch))
        norms[clip] = (_grad_norm(sac.actor.parameters()), _grad_norm(sac.q.parameters()))
        for opt in (sac.actor_opt, sac.q_opt, sac.alpha_opt):
            assert opt.defaults['fused'] is True
    assert min(norms[0.0]) > 0.05, norms           # the clip has something to cut ...
    assert max(norms[0.05]) <= 0.05 * (1 + 1e-5), norms   # ... and cuts it
