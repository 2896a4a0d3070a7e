#!/usr/bin/env python3
"""Package a run's last actor as a named policy of uav_agent, with its model card.

    python scripts/package_policy.py runs/sc0-main-s1 --name sc0 \\
        --command "make train RUN=sc0-main-s1"

``--apg``: ``<run>`` is an output directory of ``scripts/train_apg.py`` (or of
``scripts/soup_actors.py``, which averages several); its best actor (critics inside, from the
file it started from) is packaged, and the card compares it with the actor it started from and
the PID on the same episodes.

Copies ``<run>/actor.pt`` (the last actor) to ``src/uav_agent/uav_agent/data/policies/<name>.pt``
(``--out-dir DIR``: to DIR instead)
(re-saved with the run, command and date in its metadata), scores it on the evaluation protocol
(SC0: 216 corner starts, 100 fresh continuous starts; SC1-SC3: 100 seeded world draws, seeds
7..106, never used in training or selection; in-process, the PID baseline on the same
episodes beside it) and writes the model card ``<name>.md`` beside it: config, seed, command,
scores, date (``--episodes N``: a stage card on the first N of those draws, for a quick
look; the packaged cards use 100). Packaged names resolve wherever a
checkpoint is taken (``evaluate --policy sc0``, ``policy -p checkpoint:=sc0``).
"""
import argparse
import datetime
import json
from pathlib import Path
import sys

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'scripts'))


def main():
    from sweep_table import score_run
    from uav_agent import checkpoint
    from uav_agent.config import to_dict
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('run_dir')
    parser.add_argument('--name', default='sc0')
    parser.add_argument('--command', required=True, help='the command that trained the run')
    parser.add_argument('--out-dir', default=None,
                        help='where the .pt and the card go (default: the packaged policies)')
    parser.add_argument('--episodes', type=int, default=100,
                        help='stage runs (SC1-SC3): seeded draws scored (default 100)')
    parser.add_argument('--apg', action='store_true',
                        help='run_dir is an output of scripts/train_apg.py (its best actor, '
                             'critics inside), not a trainer run')
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error('--episodes must be >= 1')
    run = Path(args.run_dir)
    actor, cfg, pwm, meta = checkpoint.load_actor(run / 'actor.pt')
    if args.apg:
        return _apg_card(args, run, cfg, meta)
    if cfg.scenario == 'SC0' and args.episodes != 100:     # before anything is written
        sys.exit('--episodes: SC0 cards score the 216 corners and 100 fresh starts')
    date = datetime.date.today().isoformat()
    meta = dict(meta, packaged_as=args.name, command=args.command, date=date)
    out_dir = Path(args.out_dir) if args.out_dir else checkpoint.POLICY_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / f'{args.name}.pt'
    # the critics of the same moment (the run's final trainer checkpoint): a next stage
    # starts from actor and critics (trainer.init_from)
    from uav_agent.learner import Learner
    learner, _ = checkpoint.load_trainer(run / 'trainer.pt', Learner)
    if learner.env_steps != meta.get('env_steps'):
        sys.exit(f'{run}: trainer.pt ({learner.env_steps} steps) and actor.pt '
                 f'({meta.get("env_steps")} steps) are not of the same moment')
    if learner.buffer.size:
        meta['obs_mean'] = [round(float(v), 6) for v in learner.buffer.obs_mean()]
    checkpoint.save_actor(out, actor, cfg, pwm, meta=meta, sac=learner.sac)
    if cfg.scenario != 'SC0':
        return _stage_card(args, run, out, cfg, meta, date)
    scores = score_run(run)
    gain = cfg.policy.integral_gain
    raw = score_run(run, integral_gain=0.0) if gain > 0 else None
    final = json.loads((run / 'final_eval.json').read_text()) \
        if (run / 'final_eval.json').is_file() else {}
    c, k = scores['corners'], scores['continuous']
    sac, last = cfg.sac, final.get('last', {})
    rows = [
        ('command', f'`{args.command}`'), ('date', date), ('seed', cfg.seed),
        ('environment steps', meta.get('env_steps')),
        ('scenario, stage, airframe',
         f'{cfg.scenario}, {cfg.observation.stage}, {cfg.airframe}'),
        ('PWM map', f'{cfg.pwm_map.mode} (stored in the file: the policy flies as trained)'),
        ('SAC', f'preset {cfg.preset}; layer-normalised critics {sac.critic_layer_norm}; '
                f'averaged actor (actor_ema) {sac.actor_ema}; mirror augmentation '
                f'{sac.augment_mirror}; target entropy {sac.target_entropy}; lr {sac.lr} -> '
                f'{sac.lr_end}'),
        ('training starts', 'the start grid' + (
            f'; {100 * cfg.trainer.tilted_starts:g} % with roll, pitch and yaw each at +-45 deg '
            '(`trainer.tilted_starts`)' if cfg.trainer.tilted_starts else '')),
        ('actor', f'{list(sac.policy_hidden)} {sac.policy_activation}, tanh-squashed '
                  'Gaussian; deterministic action tanh(mu)'),
        ('flown with', f'set-point integrator, gain {gain:g}/s within '
                       f'{cfg.policy.integral_radius:g} m, bound {cfg.policy.integral_limit:g} m '
                       '(`uav_agent/setpoint.py`; stored in the file; `integral_gain:=0` flies '
                       'the raw actor)' if gain > 0 else 'the raw actor (no set-point '
                       'integrator)'),
        ('critics', 'stored too (q, q_target, temperature): a next stage starts from them '
                    '(`trainer.init_from`)'),
        ('file', f'`{out.name}`, {out.stat().st_size // 1024} KB')]
    lines = [f'# Packaged policy `{args.name}`: SC0 hover-and-reach actor', '',
             'The **last** actor of a run of the main job (no snapshot selection). Fly it '
             'right after setup:', '',
             f'    ros2 run uav_agent policy --ros-args -r __ns:=/uav -p checkpoint:={args.name}',
             f'    ros2 run uav_agent evaluate --policy {args.name} --scenario SC0 --out report',
             '', '| field | value |', '|---|---|']
    lines += [f'| {k} | {v} |' for k, v in rows]
    lines += ['', f'Scores (evaluation protocol, in-process, deterministic; '
                  f'`python scripts/sweep_table.py {run}`):', '',
              '| start set | survived | mean distance | steady-state error (last 2.5 s) | '
              'success (final error <= 0.3 m) |', '|---|---|---|---|---|']
    sets = [('216 corner starts', c), ('100 fresh continuous starts', k)]
    if raw is not None:
        sets += [('216 corner starts, raw actor (integrator off)', raw['corners']),
                 ('100 fresh continuous starts, raw actor', raw['continuous'])]
    for label, r in sets:
        lines.append(f"| {label} | {r['survived']}/{r['episodes']} | "
                     f"{r['mean_distance']:.3f} m | {r['ss_error']:.3f} m | "
                     f"{100 * r['success_rate']:.1f} % |")
    worst = scores.get('worst_check_last_half', float('nan'))
    lines += ['', f'Worst periodic check (24 held-out tilted starts) in the last half of '
                  f'training: {worst:.3f} m. The trainer\'s own final test of this actor '
                  f"(`final_eval.json`): corners {last.get('survived')}/"
                  f"{last.get('episodes')}, {last.get('mean_distance', float('nan')):.3f} m.",
              '', 'Continuous starts: x, y uniform in [-1.5, 1.5] m, z in [1.2, 2.2] m, roll, '
                  'pitch, yaw uniform in [-0.785, 0.785] rad, seed 2024 '
                  '(`uav_agent.loop.continuous_starts`); never used for selection.',
              '', 'Full config (JSON):', '', '```json',
              json.dumps(to_dict(cfg), indent=1, sort_keys=True), '```', '']
    card = '\n'.join(lines)
    (out.parent / f'{args.name}.md').write_text(card)
    print(f'packaged {out} ({out.stat().st_size} bytes) and {args.name}.md')
    return 0


def stage_scores(policy_path, scenario, episodes=100, with_pid=True):
    """Protocol figures of an actor and of the PID baseline on ``episodes`` seeded draws."""
    from uav_agent.evaluation import metrics, protocol
    from uav_sim.airframe import load_airframe
    from uav_sim.world import World, WorldConfig
    from uav_agent.task import TaskConfig
    from uav_agent.observation import needs_images
    pc = protocol.ProtocolConfig(scenario=scenario, sampled=episodes)
    actor = protocol.ActorPolicy(policy_path)
    images = needs_images(actor.config.observation.stage)
    encoder = None
    if images:   # the encoder in the loop, as the node runs it
        from uav_agent.codes import InProcessEncoder
        encoder = InProcessEncoder()
    out = {}
    runs = [('actor', actor, images, encoder)]
    if with_pid:   # the PID reads no images: no cameras to render for it
        runs.append(('pid', protocol.PidPolicy(load_airframe(actor.config.airframe), 0.05),
                     False, None))
    for name, policy, cameras, enc in runs:
        world = World(WorldConfig(scenario=scenario, airframe=actor.config.airframe,
                                  rangers=True, cameras=cameras))
        try:
            trajs = protocol.run_in_process(policy, protocol.build_protocol(pc), world,
                                            TaskConfig(), encoder=enc)
        finally:
            world.close()
        per, summary = metrics.evaluate_episodes(trajs)
        out[name] = dict(summary.rates, episodes=summary.episodes, spl=summary.mean['spl'],
                         first10_success=int(sum(m['success'] for m in per[:10])),
                         path_efficiency=summary.mean['path_efficiency'],
                         mean_distance=summary.mean['mean_distance'],
                         ends=dict(summary.end_reasons))
    return out


def _start_scores(cfg, episodes=100):
    """Protocol figures of the actor the stage started from, as the stage's run saw it."""
    import tempfile
    from uav_agent import checkpoint
    from uav_agent.learner import Learner
    learner = Learner(cfg)
    learner.start_from(cfg.trainer.init_from)
    with tempfile.TemporaryDirectory() as tmp:
        path = checkpoint.save_actor(Path(tmp) / 'start.pt', learner.sac.policy, cfg,
                                     learner.pwm_map.params)
        return stage_scores(path, cfg.scenario, episodes, with_pid=False)['actor']


def _stage_card(args, run, out, cfg, meta, date):
    from uav_agent.config import to_dict
    scores = stage_scores(out, cfg.scenario, args.episodes)
    start = _start_scores(cfg, args.episodes)
    final = json.loads((run / 'final_eval.json').read_text()) \
        if (run / 'final_eval.json').is_file() else {}
    sac, last = cfg.sac, final.get('last', {})
    rows = [
        ('command', f'`{args.command}`'), ('date', date), ('seed', cfg.seed),
        ('started from', f'`{cfg.trainer.init_from}` (trainer.init_from; function-preserving '
                         'switch)'),
        ('environment steps', meta.get('env_steps')),
        ('scenario, stage, airframe',
         f'{cfg.scenario}, {cfg.observation.stage}, {cfg.airframe}'),
        ('observation', f'position error clipped at {cfg.observation.position_clip} m; '
                        f'rangers as {cfg.observation.ranger_encoding}'),
        ('reward', f'eq. 4.3 with the distance term clipped at {cfg.task.distance_clip} m, '
                   f'terminal penalty {cfg.task.terminal_penalty}' + (
                       f', minus {cfg.task.k_cross_track} x the speed across the line to the '
                       f'target (task.k_cross_track)' if cfg.task.k_cross_track > 0 else '')),
        ('SAC', f'preset {cfg.preset}; layer-normalised critics {sac.critic_layer_norm}; '
                f'averaged actor {sac.actor_ema}; lr {sac.lr}; critic warm-up '
                f'{sac.actor_delay_updates} updates; anchor to the start actor '
                f'{sac.anchor_weight}' + (f', its teacher the start actor flown with the '
                                          f'reactive avoidance {sac.anchor_avoid_gain} m '
                                          f'(sac.anchor_avoid_gain)'
                                          if sac.anchor_avoid_gain > 0 else '')),
        ('critics', 'stored too: the next stage starts from them (`trainer.init_from`)'),
        ('file', f'`{out.name}`, {out.stat().st_size // 1024} KB')]
    lines = [f'# Packaged policy `{args.name}`: curriculum stage {cfg.scenario}', '',
             'The **last** actor of the stage run (no snapshot selection). Fly it:', '',
             f'    ros2 run uav_agent evaluate --policy '
             f'{args.name if args.out_dir is None else out} --scenario {cfg.scenario} '
             f'--episodes {args.episodes} --out report', '', '| field | value |', '|---|---|']
    lines += [f'| {k} | {v} |' for k, v in rows]
    lines += ['', f'Scores on {args.episodes} seeded {cfg.scenario} episodes (world draws '
                  f'seeded 7..{6 + args.episodes}, '
                  'never used in training or selection; in-process, deterministic; success = '
                  'survived and final error <= 0.3 m):', '',
              '| policy | success | survival | collisions | SPL | path efficiency | mean '
              'distance | ends |', '|---|---|---|---|---|---|---|---|']
    table = [(f'`{args.name}`', scores['actor']),
             (f'the stage\'s start (`{cfg.trainer.init_from}` through the switch, untrained)',
              start), ('PID baseline', scores['pid'])]
    lines += [_score_row(label, r) for label, r in table]
    if args.episodes >= 10:
        lines += ['', f"First 10 of these episodes (seeds 7..16): "
                      f"{scores['actor']['first10_success']}/10 successes (a quick check: "
                      '`tests/test_agent_packaged.py`).']
    if last:
        same = 'the same episodes' if args.episodes == last.get('episodes') else (
            f"its first {last.get('episodes')} of the seeded draws, not these {args.episodes}")
        lines += ['', f"The trainer's own final test of this actor (`final_eval.json`, {same}"
                      f"): success {last.get('success')}/{last.get('episodes')}, SPL "
                      f"{last.get('spl', float('nan')):.3f}."]
    lines += ['', 'Full config (JSON):', '', '```json',
              json.dumps(to_dict(cfg), indent=1, sort_keys=True), '```', '']
    (out.parent / f'{args.name}.md').write_text('\n'.join(lines))
    print(f'packaged {out} ({out.stat().st_size} bytes) and {args.name}.md')
    return 0


def _score_row(label, r):
    """One row of a stage card's score table."""
    return (f"| {label} | {100 * r['success_rate']:.0f} % | {100 * r['survival_rate']:.0f} % | "
            f"{100 * r['collision_rate']:.0f} % | {r['spl']:.3f} | "
            f"{100 * r['path_efficiency']:.1f} % | {r['mean_distance']:.3f} m | {r['ends']} |")


def _apg_card(args, run, cfg, meta):
    """Package a train_apg.py output: its best actor, scored beside its start and the PID."""
    from uav_agent import checkpoint
    from uav_agent.config import to_dict
    if cfg.scenario == 'SC0':
        sys.exit('--apg: a stage actor is expected (train_apg.py flies SC1-SC3)')
    apg = meta.get('apg') or {}
    if 'args' not in apg:
        sys.exit(f'{run}/actor.pt: not written by train_apg.py (no apg metadata)')
    date = datetime.date.today().isoformat()
    out_dir = Path(args.out_dir) if args.out_dir else checkpoint.POLICY_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / f'{args.name}.pt'
    actor, _, _, _ = checkpoint.load_actor(run / 'actor.pt')
    checkpoint.replace_actor(run / 'actor.pt', out, actor, meta=dict(
        meta, packaged_as=args.name, command=args.command, date=date))
    a = apg['args']
    summary = json.loads((run / 'summary.json').read_text())
    scenario = a.get('scenario', cfg.scenario)      # the world the run flew in
    scores = stage_scores(out, scenario, args.episodes)
    boost = a.get('boost', 0.0)
    clip = a.get('position_clip')
    # the start as the run flew it (with --boost or --position-clip: its copy, run/start.pt)
    start = stage_scores(run / 'start.pt' if boost or clip is not None else a['policy'],
                         scenario, args.episodes, with_pid=False)['actor']
    focus = ('the starts within 1 m of the flight limit' if a.get('focus', 'edge') == 'edge'
             else f'the starts whose model rollout came within {a["risk_clearance"]} m of an '
                  f'end under the current actor (every {a["mine_every"]} iterations)')
    changed = ([f'its PWM map boosted above a = {boost:g} to PWM 100 (`pwm_map.boost_from`)']
               if boost else [])
    if clip is not None:
        changed.append(f'the position error it reads saturated at {clip:g} m '
                       '(`observation.position_clip`)')
    kept = ('its config, critics and temperature are kept; ' + ' and '.join(changed)
            if changed else
            'its config, PWM map, critics and temperature are kept; only the actor\'s weights '
            'changed')
    later = ''
    if a.get('flight_starts'):
        later = (f'; with the later states of the anchor flights every {a["flight_starts"]} '
                 'steps' + (f', replaced every {a["mine_every"]} iterations by those of '
                            f'{a["refresh"]} fresh flights of the current actor'
                            if a.get('refresh') else ''))
    extras = ''.join(text for on, text in (
        (scenario == 'SC3', '; the scene\'s people walk their paths in the model (seen by '
                            'the rangers, charged as bodies)'),
        (a.get('critic'), '; plus the start\'s soft-Q critics\' value at the horizon'),
        (a.get('detour_weight'), f'; {a.get("detour_weight", 0):g} x each step\'s '
                                 'detour (its length less the distance it gains on the '
                                 'target) charged'),
        (a.get('progress_weight'), f'; {a.get("progress_weight", 0):g} x the distance each '
                                   'step gains on the target (unclipped) credited')) if on)
    soup = meta.get('soup')
    seeds = 'its `--seed`' if soup else a['seed']
    rows = [
        ('command', f'`{args.command}`'), ('date', date),
        ('started from', f'`{a["policy"]}` ({kept})'),
        ('method', 'analytic policy gradients through the rigid model of the airframe '
                   '(`uav_agent.apg`, `scripts/train_apg.py`): the deterministic actor flown '
                   f'{a["horizon"]} steps from batches of {a["batch"]} training-distribution '
                   f'starts (pool of {a["draws"]}, seeds {seeds}..{later}; '
                   f'{100 * a["edge_fraction"]:g} % of each batch from {focus}), loss minus '
                   f'{a.get("reward_weight", 1.0):g} x the stage reward with a barrier '
                   f'({a["margin"]} m) for the terminal penalty{extras}, anchored (w = '
                   f'{a["anchor"]}) to the start on its own flights that survived; Adam lr '
                   f'{a["lr"]}'),
        ('selection', f'iteration {apg["iteration"]} of {a["iterations"]}: the most '
                      f'successes on {a["val"]} other draws (seeds {a["val_seed"]}..) flown '
                      f'in PyBullet every {a["check_every"]} iterations '
                      f'({summary["best_successes"]}/{a["val"]}; the start '
                      f'{summary["checks"][0]["successes"]})'),
        ('critics', 'the start\'s (not trained here): the next stage can start from them'),
        ('file', f'`{out.name}`, {out.stat().st_size // 1024} KB')]
    if soup:           # scripts/soup_actors.py: the mean of several runs' best actors
        parts = [f'`{i["run"]}` (seed {i["seed"]}, iteration {i["iteration"]}, '
                 f'{i["successes"]}/{i["val"]})' for i in soup['ingredients']]
        differ = ', '.join(f'`--{k.replace("_", "-")}`' for k in soup.get('differ', []))
        rows[3] = (rows[3][0], 'a model soup (`scripts/soup_actors.py`): the mean of the '
                   f'weights of the best actors of {len(parts)} runs from one start, of one '
                   f'recipe but for {differ or "nothing"}: {", ".join(parts)}; each run: '
                   + rows[3][1])
        rows[4] = ('selection', f'the soup flown on the runs\' {soup["val"]} check draws '
                                f'(seeds {soup["val_seed"]}..) in PyBullet: '
                                f'{summary["best_successes"]}/{soup["val"]} (the start '
                                f'{summary["checks"][0]["successes"]})')
    tuned = (f'the mean of {len(soup["ingredients"])} tunings of `{a["policy"]}`' if soup
             else f'`{a["policy"]}` fine-tuned')
    lines = [f'# Packaged policy `{args.name}`: {scenario}, {tuned} through the rigid model',
             '', 'Fly it:', '',
             f'    ros2 run uav_agent evaluate --policy {args.name} --scenario {scenario} '
             f'--episodes {args.episodes} --out report', '', '| field | value |', '|---|---|']
    lines += [f'| {k} | {v} |' for k, v in rows]
    lines += ['', f'Scores on {args.episodes} seeded {scenario} episodes (world draws '
                  f'seeded 7..{6 + args.episodes}, never used in training or selection; '
                  'in-process, deterministic; success = survived and final error <= 0.3 m):',
              '', '| policy | success | survival | collisions | SPL | path efficiency | mean '
              'distance | ends |', '|---|---|---|---|---|---|---|---|']
    lines += [_score_row(label, r) for label, r in (
        (f'`{args.name}`', scores['actor']),
        (f'its start `{a["policy"]}`' + (' (boosted map)' if boost else '')
         + (f' (read at {clip:g} m)' if clip is not None else ''), start),
        ('PID baseline', scores['pid']))]
    if args.episodes >= 10:
        lines += ['', f"First 10 of these episodes (seeds 7..16): "
                      f"{scores['actor']['first10_success']}/10 successes."]
    lines += ['', 'Full config (JSON):', '', '```json',
              json.dumps(to_dict(cfg), indent=1, sort_keys=True), '```', '']
    (out.parent / f'{args.name}.md').write_text('\n'.join(lines))
    print(f'packaged {out} ({out.stat().st_size} bytes) and {args.name}.md')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
