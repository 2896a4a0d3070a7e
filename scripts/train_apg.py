#!/usr/bin/env python3
"""Fine-tune a stage actor's first second by analytic policy gradients through the rigid model.

From ``--draws`` training-distribution starts of the scenario (world draws seeded from
``--seed``, disjoint from the test's 7..106 and the checks' 1000..), each iteration flies a batch
of ``--batch`` of them ``--horizon`` steps through ``uav_agent.apg.TorchRigidModel`` with the
actor in the loop (rangers cast analytically against the scene, ``uav_sim.rigid_model.
StaticRangers``) and takes one Adam step on minus the discounted stage reward with a barrier in
place of the terminal penalty (``--reward-weight`` x the reward: 0 = survival alone;
``--detour-weight`` x each step's length less the distance it gains on the target; minus
``--progress-weight`` x the distance it gains, unclipped, so that a stall costs), plus
``--anchor`` x the squared distance to the start actor's actions on states of its own
PyBullet flights that survived (of ``--anchor-draws``). A share ``--edge-fraction`` of each
batch comes from a focus set: the starts within 1 m of the flight limit (``--focus edge``)
or, ``--focus risk``, those whose model rollout under the current actor comes within
``--risk-clearance`` of an end (recomputed every ``--mine-every`` iterations).
``--flight-starts K`` adds every K-th later state of the anchor flights to the starts (where
the flight to the target, not the recovery, fails: SC2's and SC3's obstacles); ``--refresh N``
replaces them, every ``--mine-every`` iterations, with those of N fresh flights of the
current actor (its own states: DAgger's reason). ``--critic`` adds the start's soft-Q
critics' value of the state each rollout reaches at the horizon (SHAC's form, the critics
frozen). ``--boost K`` and ``--position-clip C`` change the start's PWM map (boosted above
a = K) or the saturation of the position error it reads (at C m): the start so changed is
what the anchor, every check and the result fly. ``--rescue W`` adds a teacher where the
gradient stalls: every ``--mine-every`` iterations, for up to ``--rescue-max`` of the pool's
starts that the current actor fails in the model, ``uav_agent.apg.rescue`` searches
open-loop action sequences from the actor's own that survive there, and W x the squared
distance of the actor's actions to the found ones on their first ``--rescue-steps`` states
joins the loss (guided policy search's form, the teacher the model's). Every
``--check-every`` iterations the actor flies ``--val`` further draws (seeds ``--val-seed``..)
in PyBullet, whole episodes, and is saved as ``OUT/actor_<iteration>.pt``; the best by
successes (then SPL) is copied to ``OUT/actor.pt``, its critics those of the start's file.
A progress line per ``--log-every`` iterations (iterations/s, loss, the batch's model-side
failures, the anchor term, ETA); ``OUT/curve.csv`` and ``OUT/curve.png`` the checks.

Usage: ``source env.sh && python scripts/train_apg.py --policy sc1 --out runs/apg/NAME
[--iterations 600] [--batch 128] [--horizon 30] [--lr 1e-4] [--anchor 10] [--focus risk]``.
"""
import argparse
import copy
import csv
import dataclasses
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--policy', default='sc1', help='packaged name or actor checkpoint')
    parser.add_argument('--scenario', default='SC1', choices=('SC1', 'SC2', 'SC3'),
                        help='SC2: an actor that reads no camera codes (the model has no '
                             'images), e.g. SC1\'s; SC3: its people walk in the model too')
    parser.add_argument('--out', required=True, help='output directory')
    parser.add_argument('--iterations', type=int, default=600)
    parser.add_argument('--batch', type=int, default=128)
    parser.add_argument('--horizon', type=int, default=30)
    parser.add_argument('--lr', type=float, default=1e-4)
    parser.add_argument('--anchor', type=float, default=10.0)
    parser.add_argument('--margin', type=float, default=0.2, help='barrier margin [m]')
    parser.add_argument('--reward-weight', type=float, default=1.0,
                        help='weight of the stage reward in the loss (0: the barrier alone)')
    parser.add_argument('--detour-weight', type=float, default=0.0,
                        help='per metre of detour each step: its length less the distance it '
                             'gains on the target (what path efficiency and SPL count; 0: off)')
    parser.add_argument('--progress-weight', type=float, default=0.0,
                        help='per metre gained on the target each step, credited while the '
                             'rollout lives (the distance unclipped: beyond the stage '
                             "reward's clip a stall in front of a body then costs; 0: off)")
    parser.add_argument('--draws', type=int, default=2000)
    parser.add_argument('--seed', type=int, default=300000)
    parser.add_argument('--anchor-draws', type=int, default=200)
    parser.add_argument('--val', type=int, default=200)
    parser.add_argument('--val-seed', type=int, default=900000)
    parser.add_argument('--check-every', type=int, default=100)
    parser.add_argument('--log-every', type=int, default=10)
    parser.add_argument('--edge-fraction', type=float, default=0.5,
                        help='share of each batch drawn from the focus set (the rest from all '
                             'starts)')
    parser.add_argument('--focus', choices=('edge', 'risk'), default='edge',
                        help='edge: the starts within 1 m of the flight limit; risk: those '
                             'whose model rollout under the current actor comes within '
                             '--risk-clearance of an end, recomputed every --mine-every '
                             'iterations')
    parser.add_argument('--risk-clearance', type=float, default=0.3)
    parser.add_argument('--mine-every', type=int, default=50)
    parser.add_argument('--flight-starts', type=int, default=0, metavar='K',
                        help='also start from every K-th state of the start actor\'s anchor '
                             'flights (all of them, survived or not; 0 = only the draws\' '
                             'first states)')
    parser.add_argument('--refresh', type=int, default=0, metavar='N',
                        help='with --flight-starts: every --mine-every iterations fly N '
                             'fresh training draws with the current actor and take their '
                             'later states instead of the previous ones (on-policy starts; '
                             'seeds after the anchor flights)')
    parser.add_argument('--critic', action='store_true',
                        help='add the start\'s soft-Q critics\' value of the state the horizon '
                             'reaches (SHAC\'s form; frozen)')
    parser.add_argument('--boost', type=float, default=0.0, metavar='K',
                        help='fly and store the actor with its PWM map boosted above a = K to '
                             'PWM 100 (pwm_map.boost_from; 0 = the start\'s map)')
    parser.add_argument('--position-clip', type=float, default=None, metavar='C',
                        help='fly, tune and store the actor reading the position error '
                             'saturated at C m (observation.position_clip; default: the '
                             "start's)")
    parser.add_argument('--rescue', type=float, default=0.0, metavar='W',
                        help='every --mine-every iterations, search open-loop rescues in the '
                             'model for the starts the current actor fails there '
                             '(uav_agent.apg.rescue, from its own actions) and add W x the '
                             'squared distance of its actions to theirs on their first '
                             '--rescue-steps states (0 = off)')
    parser.add_argument('--rescue-max', type=int, default=128,
                        help='at most this many failed starts searched per mining (a draw)')
    parser.add_argument('--rescue-restarts', type=int, default=16)
    parser.add_argument('--rescue-iterations', type=int, default=100)
    parser.add_argument('--rescue-steps', type=int, default=10)
    args = parser.parse_args(argv)
    if args.rescue < 0 or min(args.rescue_max, args.rescue_restarts, args.rescue_iterations,
                              args.rescue_steps) < 1 \
            or (args.rescue and args.rescue_steps > args.horizon):
        parser.error('--rescue must be >= 0, the --rescue-* counts >= 1 and --rescue-steps '
                     '<= --horizon')
    if args.position_clip is not None and not args.position_clip > 0:
        parser.error(f'--position-clip must be > 0 [m], got {args.position_clip}')
    if min(args.iterations, args.batch, args.horizon, args.draws, args.val, args.check_every,
           args.log_every, args.mine_every) < 1 or args.lr <= 0 or args.anchor < 0 \
            or not 0 <= args.edge_fraction <= 1 or args.reward_weight < 0 \
            or args.detour_weight < 0 or args.progress_weight < 0 \
            or not 0 <= args.boost < 1 or args.flight_starts < 0 or args.refresh < 0:
        parser.error('counts must be >= 1, --lr > 0, --anchor >= 0, --reward-weight >= 0, '
                     '--detour-weight >= 0, --progress-weight >= 0, --edge-fraction in [0, 1], '
                     '--boost in [0, 1), --flight-starts >= 0, --refresh >= 0')
    if args.refresh and not args.flight_starts:
        parser.error('--refresh takes the later states of its flights: give --flight-starts')
    refreshes = (args.iterations - 1) // args.mine_every if args.refresh else 0
    refresh_seed = args.seed + args.draws + args.anchor_draws
    ranges = {'the start pool, anchor and refresh flights (--seed)':
              (args.seed, refresh_seed + refreshes * args.refresh),
              'the checks (--val-seed)': (args.val_seed, args.val_seed + args.val),
              "the test's episodes": (7, 107), "the trainer's checks": (1000, 1024)}
    named = list(ranges.items())
    for i, (a_name, (a0, a1)) in enumerate(named):
        for b_name, (b0, b1) in named[i + 1:]:
            if a0 < b1 and b0 < a1:
                parser.error(f'the seeds of {a_name} [{a0}, {a1}) overlap those of {b_name} '
                             f'[{b0}, {b1})')

    import torch

    from uav_agent.apg import (anchor_loss, ApgConfig, critic_value, model_of_world,
                               rescue, rollout_loss, Starts, TorchObservation)
    from uav_agent.checkpoint import load_actor, load_start, replace_actor
    from uav_agent.errors import AgentConfigError
    from uav_agent.evaluation import protocol
    from uav_agent.evaluation.metrics import evaluate_episodes
    from uav_agent.loop import start_state
    from uav_sim.world import World, WorldConfig

    torch.manual_seed(0)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start_policy = protocol.ActorPolicy(args.policy)
    source = start_policy.path
    _, config, pwm_params, meta = load_actor(source)
    if config.policy.integral_gain > 0 or config.policy.avoid_gain > 0:
        sys.exit(f'{args.policy}: flies with the set-point integrator or the reactive '
                 'avoidance (policy.integral_gain / avoid_gain > 0), which the model rollout '
                 'does not; tune a raw actor')
    if args.boost or args.position_clip is not None:
        # the start with the boosted map or the clip: what every check, the anchor and the
        # result fly
        if args.boost:
            config = dataclasses.replace(config, pwm_map=dataclasses.replace(
                config.pwm_map, boost_from=args.boost, boost_pwm=100.0))
        if args.position_clip is not None:
            config = dataclasses.replace(config, observation=dataclasses.replace(
                config.observation, position_clip=args.position_clip))
        source = replace_actor(source, out / 'start.pt', start_policy.actor, meta=meta,
                               config=config)
        start_policy = protocol.ActorPolicy(source)
    pwm_map = start_policy.pwm_map
    task = dataclasses.replace(config.task, terminate_outside_arena=True)
    world = World(WorldConfig(scenario=args.scenario, airframe=config.airframe, rangers=True))
    bounds = world.arena
    model, rangers, scene = model_of_world(world)
    try:
        observe = TorchObservation(config.observation)
    except AgentConfigError as exc:
        sys.exit(f'{args.policy}: {exc}')
    apg = ApgConfig(horizon=args.horizon, barrier_margin=args.margin,
                    anchor_weight=args.anchor, gamma=config.sac.gamma,
                    reward_weight=args.reward_weight, detour_weight=args.detour_weight,
                    progress_weight=args.progress_weight)

    def flown(policy, first_seed, count):
        specs = protocol.build_protocol(protocol.ProtocolConfig(
            scenario=args.scenario, sampled=count, seed=first_seed))
        return protocol.run_in_process(policy, specs, world, task)

    began = time.monotonic()
    # the start pool: each draw's first state, as the trainer's episodes begin
    specs = protocol.build_protocol(protocol.ProtocolConfig(scenario=args.scenario,
                                                            sampled=args.draws, seed=args.seed))
    states, phases = [], []
    for s in specs:
        states.append(world.reset(seed=s.seed, start=start_state(s.start), target=s.target))
        phases.append(world.people_phases)
    # anchor states: the start actor's own flights that survived their episode
    recorder = _Recording(start_policy, every=args.flight_starts,
                          phases=lambda: world.people_phases)
    trajs = flown(recorder, args.seed + args.draws, args.anchor_draws)
    keep = [ep for ep, t in zip(recorder.rows, trajs) if t.end_reason == 'time_limit']
    firsts = Starts.of(states, pwm_map, phases=phases)

    def later_states(rec):
        """The later states a recording kept (None: none)."""
        if not rec.states:
            return None
        return Starts.of(rec.states, pwm_map, path=rec.paths, phases=rec.phases)

    def joined(*parts):
        parts = [x for x in parts if x is not None]
        return Starts(*(torch.cat([getattr(x, f) for x in parts])
                        for f in Starts.__dataclass_fields__))

    # later states of the same flights: where the flight to the target fails
    pool = joined(firsts, later_states(recorder))
    n_pool = len(pool.position)
    lo = np.array([bounds.xmin, bounds.ymin])
    hi = np.array([bounds.xmax, bounds.ymax])

    def near_edge(starts):
        xy_ = starts.position.numpy()[:, :2]
        return np.flatnonzero(np.minimum(xy_ - lo, hi - xy_).min(axis=1) <= 1.0)   # x, y faces
    edge = near_edge(pool)
    print(f'start pool: {args.draws} draws (seeds {args.seed}..) and {n_pool - args.draws} '
          f'later states of the anchor flights, {len(edge)} within 1 m of the flight limit; '
          f'{time.monotonic() - began:.0f} s', flush=True)
    if not keep:
        sys.exit(f'{args.policy}: none of its {args.anchor_draws} anchor flights survived: '
                 'nothing to anchor to (raise --anchor-draws)')
    anchor_obs = torch.tensor(np.concatenate(keep), dtype=torch.float32)
    start_actor = start_policy.actor
    with torch.no_grad():
        anchor_act = start_actor(anchor_obs)
    print(f'anchor: {len(anchor_obs)} states of {len(keep)} surviving flights of '
          f'{args.anchor_draws}; {time.monotonic() - began:.0f} s', flush=True)
    value = None
    if args.critic:
        try:
            value = critic_value(config, load_start(source)[1])
        except AgentConfigError as exc:
            sys.exit(f'{args.policy}: {exc}')
        with torch.no_grad():
            q = value(anchor_obs, anchor_act)
        print(f'critic value on the anchor states: mean {q.mean().item():.1f}, 10-90 % '
              f'{q.quantile(0.1).item():.1f}..{q.quantile(0.9).item():.1f}', flush=True)

    def check(actor):
        policy = protocol.ActorPolicy(source)
        policy.actor = actor
        per, _ = evaluate_episodes(flown(policy, args.val_seed, args.val))
        success = sum(p['success'] for p in per)
        spl = float(np.mean([p['spl'] for p in per]))
        return int(success), spl

    actor = copy.deepcopy(start_actor)
    actor.train()
    for p in start_actor.parameters():
        p.requires_grad_(False)
    succ0, spl0 = check(start_actor)
    print(f'check 0 (the start, {args.policy}): {succ0}/{args.val} successes, SPL {spl0:.3f}; '
          f'{time.monotonic() - began:.0f} s', flush=True)
    rows = [dict(iteration=0, successes=succ0, spl=spl0)]
    best = (succ0, spl0, 0)
    opt = torch.optim.Adam(actor.parameters(), lr=args.lr)
    gen = torch.Generator().manual_seed(1)
    edge_t = torch.as_tensor(edge)

    def closest_of(policy_actor):
        """Return each pool start's smallest model clearance (N,) [m] under the actor."""
        near = []
        with torch.no_grad():
            for lo_ in range(0, n_pool, 500):
                idx_ = torch.arange(lo_, min(lo_ + 500, n_pool))
                _, _, closest = rollout_loss(policy_actor, model, observe, pwm_map, task,
                                             bounds, pool.take(idx_), apg, rangers=rangers,
                                             **scene)
                near.append(closest)
        return torch.cat(near)

    rescued = None

    t_train = time.monotonic()
    focus = edge_t
    for it in range(1, args.iterations + 1):
        if args.refresh and it > 1 and (it - 1) % args.mine_every == 0:
            r = (it - 1) // args.mine_every - 1
            fresh = protocol.ActorPolicy(source)
            fresh.actor = copy.deepcopy(actor).eval()
            rec = _Recording(fresh, every=args.flight_starts,
                             phases=lambda: world.people_phases)
            flown(rec, refresh_seed + r * args.refresh, args.refresh)
            pool = joined(firsts, later_states(rec))
            n_pool = len(pool.position)
            focus = edge_t = torch.as_tensor(near_edge(pool))
            print(f'it {it}: refresh {r + 1}: {len(rec.states)} later states of {args.refresh} '
                  f'flights of the current actor (seeds {refresh_seed + r * args.refresh}..)',
                  flush=True)
        if (args.focus == 'risk' or args.rescue) and (it - 1) % args.mine_every == 0:
            actor.eval()
            closest = closest_of(actor)
            if args.focus == 'risk':
                focus = torch.nonzero(closest < args.risk_clearance).flatten()
                print(f'it {it}: {len(focus)} of {n_pool} starts at risk in the model',
                      flush=True)
            if args.rescue:
                t_r = time.monotonic()
                failed = torch.nonzero(closest < 0).flatten()
                failed = failed[torch.randperm(len(failed), generator=gen)[:args.rescue_max]]
                saved, r_obs, r_act = (rescue(
                    model, observe, pwm_map, task, bounds, pool.take(failed), apg,
                    restarts=args.rescue_restarts, iterations=args.rescue_iterations,
                    steps=args.rescue_steps, generator=gen, actor=actor, noise=1.0,
                    rangers=rangers, **scene)
                    if len(failed) else (failed, None, None))
                rescued = (r_obs, r_act) if len(saved) else None
                print(f'it {it}: rescues found in the model for {len(saved)} of the '
                      f'{len(failed)} failed starts searched ({int((closest < 0).sum())} of '
                      f'{n_pool} fail); {time.monotonic() - t_r:.0f} s', flush=True)
            actor.train()
        n_focus = int(round(args.batch * args.edge_fraction)) if len(focus) else 0
        idx = torch.cat([focus[torch.randint(len(focus), (n_focus,), generator=gen)],
                         torch.randint(n_pool, (args.batch - n_focus,), generator=gen)])
        loss, ended, _ = rollout_loss(actor, model, observe, pwm_map, task, bounds,
                                      pool.take(idx), apg, rangers=rangers, **scene,
                                      value=value)
        j = torch.randint(len(anchor_obs), (256,), generator=gen)
        anc = anchor_loss(actor, anchor_obs[j], anchor_act[j])
        total = loss + apg.anchor_weight * anc
        if rescued is not None:
            k = torch.randint(len(rescued[0]), (256,), generator=gen)
            total = total + args.rescue * anchor_loss(actor, rescued[0][k], rescued[1][k])
        opt.zero_grad()
        total.backward()
        torch.nn.utils.clip_grad_norm_(actor.parameters(), 1.0)
        opt.step()
        if it % args.log_every == 0:
            rate = it / (time.monotonic() - t_train)
            print(f'it {it}/{args.iterations} {rate:.2f} it/s  loss {loss.item():.3f}  model '
                  f'failures {int(ended.sum())}/{args.batch}  anchor {anc.item():.4f}  ETA '
                  f'{(args.iterations - it) / rate / 60:.1f} min', flush=True)
        if it % args.check_every == 0 or it == args.iterations:
            actor.eval()
            succ, spl = check(actor)
            actor.train()
            path = out / f'actor_{it}.pt'
            replace_actor(source, path, actor, meta={
                **meta, 'apg': {'iteration': it, 'args': vars(args)}})
            rows.append(dict(iteration=it, successes=succ, spl=spl))
            if (succ, spl) > best[:2]:
                best = (succ, spl, it)
            print(f'check {it}: {succ}/{args.val} successes, SPL {spl:.3f} (best: it '
                  f'{best[2]}, {best[0]}); {time.monotonic() - began:.0f} s', flush=True)
    with open(out / 'curve.csv', 'w', newline='') as f:
        writer = csv.DictWriter(f, fieldnames=['iteration', 'successes', 'spl'])
        writer.writeheader()
        writer.writerows(rows)
    _plot(rows, args, out / 'curve.png')
    if best[2]:
        shutil.copyfile(out / f'actor_{best[2]}.pt', out / 'actor.pt')
    else:                                 # the start stayed best: it is the result
        replace_actor(source, out / 'actor.pt', start_actor,
                      meta={**meta, 'apg': {'iteration': 0, 'args': vars(args)}})
    (out / 'summary.json').write_text(json.dumps(
        {'start': args.policy, 'best_iteration': best[2], 'best_successes': best[0],
         'best_spl': best[1], 'val': args.val, 'checks': rows}, indent=1))
    print(f'best: iteration {best[2]} ({best[0]}/{args.val} successes, SPL {best[1]:.3f}; the '
          f'start {succ0}) -> {out / "actor.pt"}', flush=True)
    world.close()
    return 0


class _Recording:
    """A protocol Policy around an ActorPolicy that keeps each episode's observations.

    ``every`` > 0: also every ``every``-th later state (``states``, copies), the path flown
    before it (``paths`` [m]) and its episode's people phases (``phases``, from the callable
    ``phases`` at each reset).
    """

    def __init__(self, inner, every=0, phases=tuple):
        self.inner = inner
        self.name = inner.name
        self.rows = []
        self.states, self.paths, self.phases = [], [], []
        self._every, self._phases, self._episode_phases = every, phases, ()
        self._path, self._prev = 0.0, None
        self._fn = inner.act_fn
        inner.act_fn = self._act

    def _act(self, obs):
        self.rows[-1].append(np.array(obs, dtype=np.float32))
        return self._fn(obs)

    def reset(self, state):
        self.inner.reset(state)
        self.rows.append([])
        self._path, self._prev = 0.0, np.array(state.position, dtype=float)
        self._episode_phases = tuple(self._phases())

    def warm_up(self):
        self.inner.warm_up()

    def act(self, state):
        if self._every:
            position = np.array(state.position, dtype=float)
            self._path += float(np.linalg.norm(position - self._prev))
            self._prev = position
            if state.step > 0 and state.step % self._every == 0:
                self.states.append(copy.deepcopy(state))
                self.paths.append(self._path)
                self.phases.append(self._episode_phases)
        return self.inner.act(state)


def _plot(rows, args, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.5))
    its = [r['iteration'] for r in rows]
    ax.plot(its, [100.0 * r['successes'] / args.val for r in rows], 'o-', label='success %')
    ax.plot(its, [100.0 * r['spl'] for r in rows], 's--', label='SPL x 100')
    ax.set_xlabel('APG iteration')
    ax.set_title(f'{args.policy} + APG on {args.val} {args.scenario} draws (seeds '
                 f'{args.val_seed}..)', fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == '__main__':
    raise SystemExit(main())
