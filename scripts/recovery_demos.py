#!/usr/bin/env python3
"""Demonstrations of recoveries for a stage: the starts its actor fails, flown by a search.

Flies the actor (``--policy``, the stage's start) on ``--draws`` seeded world draws of the
scenario (seeds ``--seed`` ..., by default 500000 on: neither the test seeds 7.. nor the check
seeds 1000.. of evaluate and the trainer), then, for each draw it ends by a collision or by
leaving the arena, searches the first ``--horizon`` PWM commands (uav_agent.evaluation.
recovery: cross-entropy, the PID flying on after them, all commands within the actor's PWM
range) and flies the best sequence with the PID on for the whole episode. A draw whose episode
then survives gives a demonstration: its first ``--demo-steps`` transitions, observed,
rewarded and ended as the trainer does (the config of ``--config``, by default the actor's)
and with each command in that config's action units. Written to ``--out`` (an .npz read
by ``sac.demos``, uav_agent.demos).

Usage: ``source env.sh && python scripts/recovery_demos.py --policy sc1 --draws 400
--out sc1_recoveries.npz [--seed 500000] [--search 30] [--horizon 12] [--demo-steps 60]``.
Prints one line per failed draw (found or not, elapsed, ETA) and a summary. One search RNG
(``--search-seed``) serves the failed draws in order, so a file is reproduced by its own
command (kept in the file); runs on disjoint seed ranges (one per core) are joined with
``--merge A.npz B.npz ... --out OUT.npz`` (the commands of all of them are kept).
"""
import argparse
import dataclasses
import sys
import time

import numpy as np


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--policy', default='sc1', help='the actor whose failed draws are '
                        'searched: a packaged name or an actor .pt')
    parser.add_argument('--config', default='',
                        help='trainer config the demonstrations are made for (observation, '
                             'PWM map, task, airframe); default: the policy\'s own')
    parser.add_argument('--scenario', default='SC1', choices=('SC1', 'SC2', 'SC3'))
    parser.add_argument('--draws', type=int, default=400, help='seeded world draws flown')
    parser.add_argument('--seed', type=int, default=500000, help='seed of the first draw')
    parser.add_argument('--search', type=int, default=30, metavar='N',
                        help='cross-entropy iterations per failed draw')
    parser.add_argument('--horizon', type=int, default=12, help='open-loop commands searched')
    parser.add_argument('--demo-steps', type=int, default=60,
                        help='transitions kept from the start of each demonstration')
    parser.add_argument('--search-seed', type=int, default=0, help='seed of the search')
    parser.add_argument('--out', required=True, help='demonstrations file (.npz)')
    parser.add_argument('--merge', nargs='+', metavar='NPZ',
                        help='only merge these demonstrations files into --out')
    args = parser.parse_args(argv)
    if args.merge:
        from uav_agent import demos
        meta = demos.merge(args.merge, args.out)
        card = demos.card(args.out, meta)
        print(f'wrote {args.out}: {meta["transitions"]} transitions of {len(args.merge)} files '
              f'(card {card})')
        return 0
    if args.draws < 1 or args.search < 1 or args.horizon < 1 or args.demo_steps < 1:
        parser.error('--draws, --search, --horizon and --demo-steps must be >= 1')
    from uav_sim.airframe import load_airframe
    from uav_agent import demos
    from uav_agent.evaluation import protocol
    from uav_agent.evaluation.recovery import OpenLoopThen, record_demo, search_recovery
    from uav_agent.config import load_agent_config
    from uav_agent.learner import make_pwm_map
    from uav_agent.observation import ObservationBuilder
    from uav_agent.session import make_encoder, make_world
    from uav_agent.task import Task

    actor = protocol.ActorPolicy(args.policy)
    config = load_agent_config(args.config) if args.config else actor.config
    task_config = config.task
    pwm_map = make_pwm_map(config)
    high = pwm_map.pwm_range[1]             # the map's top (its boost, if any)
    world = make_world(dataclasses.replace(config, scenario=args.scenario))
    encoder = make_encoder(config)          # the image codes, where the stage reads them
    print(f'demonstrations for {args.config or args.policy}: stage '
          f'{config.observation.stage}, PWM map {pwm_map.describe()}', flush=True)
    specs = [protocol.EpisodeSpec(label=f'seed {s}', seed=s, start=None)
             for s in range(args.seed, args.seed + args.draws)]
    t0 = time.monotonic()
    trajs = protocol.run_in_process(actor, specs, world, task_config, encoder=encoder)
    failed = [(spec, t) for spec, t in zip(specs, trajs)
              if t.end_reason in ('collision', 'outside_arena')]
    print(f'{args.policy} on {len(specs)} {args.scenario} draws (seeds {args.seed}..'
          f'{args.seed + args.draws - 1}): {len(failed)} collisions or arena exits '
          f'({time.monotonic() - t0:.0f} s)', flush=True)
    pid = protocol.PidPolicy(load_airframe(config.airframe), world.dt)
    rng = np.random.default_rng(args.search_seed)
    parts, found = [], []
    t0 = time.monotonic()
    for i, (spec, t) in enumerate(failed):
        seq, traj = search_recovery(world, task_config, pid, spec, rng, args.search,
                                    args.horizon, max_pwm=high, fly_on_max_pwm=high)
        ok = traj.end_reason == 'time_limit'
        if ok:
            task = Task(task_config, ObservationBuilder(config.observation, pwm_map))
            parts.append(record_demo(world, task, pwm_map, OpenLoopThen(seq, pid, high), spec,
                                     args.demo_steps, encoder=encoder))
            found.append(spec.seed)
        done = time.monotonic() - t0
        eta = done / (i + 1) * (len(failed) - i - 1)
        print(f'  [{i + 1}/{len(failed)}] {spec.label}: actor {t.end_reason} after {t.steps} '
              f'steps; search {"recovered" if ok else traj.end_reason}; {len(found)} demos, '
              f'{done:.0f} s, ETA {eta:.0f} s', flush=True)
    world.close()
    if not parts:
        print('no recovery found: nothing written')
        return 1
    meta = demos.describe(config, source=args.policy, scenario=args.scenario, seeds=found,
                          pwm_params=pwm_map.params, command=' '.join(
                              ['scripts/recovery_demos.py']
                              + (sys.argv[1:] if argv is None else list(argv))))
    meta = demos.save(args.out, parts, meta)
    card = demos.card(args.out, meta)
    print(f'wrote {args.out}: {len(parts)} demonstrations, {meta["transitions"]} transitions '
          f'({len(parts)} of {len(failed)} failed draws recovered; card {card})')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
