#!/usr/bin/env python3
"""Which early ends of a seeded evaluation could any command sequence have avoided?

Flies ``--policy`` on ``--episodes`` seeded draws of ``--scenario`` (the test's seeds 7.. by
default) in PyBullet and, from the same first states, ``--horizon`` steps through the rigid
model (``uav_agent.apg``: the scene's bodies, floor, flight limit and, SC3, its walking people
as in ``scripts/train_apg.py``). Then it optimises an open-loop command sequence per start
(``--iterations`` Adam steps on the barrier alone, from the actor's own commands, and with
``--restarts K`` as often again from each of K random constant command sequences, drawn
uniformly over the command range, seeded) and counts the starts whose model rollout still
ends within the horizon in every iteration of every search: an end the optimiser could not
avoid (a local search: "not found", not a proof that none exists).
Prints one row per episode that PyBullet ends within the horizon (seed, end, step, ends in the
model under the actor, avoided by the open loop) and the counts; writes ``OUT/starts.csv``.

Usage: ``source env.sh && python scripts/savable_starts.py --policy sc3apg --scenario SC3
--out runs/savable/sc3apg`` (100 episodes, 30 steps, 200 iterations: 20 min here, beside a
training run).
"""
import argparse
import csv
import dataclasses
import sys
import time
from pathlib import Path


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--policy', required=True, help='packaged name or actor checkpoint')
    parser.add_argument('--scenario', choices=('SC1', 'SC2', 'SC3'), default='SC3')
    parser.add_argument('--out', required=True, help='output directory')
    parser.add_argument('--episodes', type=int, default=100)
    parser.add_argument('--seed', type=int, default=7, help='seed of episode 0 (test: 7)')
    parser.add_argument('--horizon', type=int, default=30, help='control steps (20 Hz)')
    parser.add_argument('--iterations', type=int, default=200)
    parser.add_argument('--lr', type=float, default=0.05)
    parser.add_argument('--restarts', type=int, default=0,
                        help='searches from random constant commands besides the actor\'s')
    args = parser.parse_args(argv)
    if min(args.episodes, args.horizon, args.iterations) < 1 or args.lr <= 0:
        parser.error('--episodes, --horizon, --iterations must be >= 1 and --lr > 0')
    if args.restarts < 0:
        parser.error(f'--restarts {args.restarts} must be >= 0')

    import torch

    from uav_agent.apg import (ApgConfig, model_of_world, open_loop_parameters, OpenLoop,
                               Recorded, rollout_loss, Starts, TorchObservation)
    from uav_agent.checkpoint import load_actor
    from uav_agent.errors import AgentConfigError
    from uav_agent.evaluation import protocol
    from uav_agent.loop import start_state
    from uav_sim.world import World, WorldConfig

    torch.manual_seed(0)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    policy = protocol.ActorPolicy(args.policy)
    _, config, _, _ = load_actor(policy.path)
    pwm_map = policy.pwm_map
    task = dataclasses.replace(config.task, terminate_outside_arena=True)
    world = World(WorldConfig(scenario=args.scenario, airframe=config.airframe, rangers=True))
    model, rangers, scene = model_of_world(world)
    try:
        observe = TorchObservation(config.observation)
    except AgentConfigError as exc:
        sys.exit(f'{args.policy}: {exc}')
    began = time.monotonic()
    specs = protocol.build_protocol(protocol.ProtocolConfig(
        scenario=args.scenario, sampled=args.episodes, seed=args.seed))
    states, phases = [], []
    for s in specs:
        states.append(world.reset(seed=s.seed, start=start_state(s.start), target=s.target))
        phases.append(world.people_phases)
    starts = Starts.of(states, pwm_map, phases=phases)
    trajs = protocol.run_in_process(policy, specs, world, task)
    print(f'PyBullet: {args.episodes} {args.scenario} episodes (seeds {args.seed}..) of '
          f'{args.policy}; {time.monotonic() - began:.0f} s', flush=True)
    apg = ApgConfig(horizon=args.horizon, reward_weight=0.0, lookahead_s=0.0)

    recorded = Recorded(policy.actor)
    with torch.no_grad():
        _, by_actor, _ = rollout_loss(recorded, model, observe, pwm_map, task, world.arena,
                                      starts, apg, rangers=rangers, **scene)
    draw = torch.Generator().manual_seed(args.seed)
    guesses = [('the actor\'s commands', recorded.sequences())]
    for j in range(args.restarts):
        constant = torch.rand(len(specs), recorded.actions[0].shape[-1], generator=draw) * 2 - 1
        guesses.append((f'random constant commands {j + 1}', open_loop_parameters(
            constant[:, None].repeat(1, args.horizon, 1))))
    avoided = torch.zeros_like(by_actor)
    for name, u in guesses:
        plan = OpenLoop(u)
        opt = torch.optim.Adam(plan.parameters(), lr=args.lr)
        for it in range(args.iterations):
            plan.k = 0
            # the open loop reads nothing: the rangers are not cast
            loss, ended, _ = rollout_loss(plan, model, observe, pwm_map, task, world.arena,
                                          starts, apg, **scene)
            avoided |= ~ended
            opt.zero_grad()
            (loss * len(specs)).backward()       # a sum: each start's sequence on its own
            opt.step()
            if (it + 1) % max(1, args.iterations // 4) == 0:
                print(f'from {name}, it {it + 1}/{args.iterations}: {int((~avoided).sum())} '
                      f'of {int(by_actor.sum())} model ends not avoided; '
                      f'{time.monotonic() - began:.0f} s', flush=True)
    rows = []
    for i, (spec, traj) in enumerate(zip(specs, trajs)):
        steps = len(traj.position) - 1
        rows.append(dict(seed=spec.seed, end=traj.end_reason, steps=steps,
                         early=traj.end_reason != 'time_limit' and steps <= args.horizon,
                         model_end=bool(by_actor[i]), avoided=bool(avoided[i])))
    with open(out / 'starts.csv', 'w', newline='') as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    early = [r for r in rows if r['early']]
    print('seed  end            step  model end  avoided')
    for r in early:
        print(f'{r["seed"]:<5} {r["end"]:<14} {r["steps"]:<5} {str(r["model_end"]):<10} '
              f'{r["avoided"]}')
    stuck = [r for r in early if r['model_end'] and not r['avoided']]
    kinds = {}
    for r in stuck:
        kinds[r['end']] = kinds.get(r['end'], 0) + 1
    print(f'{args.policy} {args.scenario}: PyBullet ends {len(early)} of {args.episodes} '
          f'within {args.horizon} steps; the model ends {sum(r["model_end"] for r in early)} of '
          f'them under the actor, {len(stuck)} the open loop did not avoid '
          f'({", ".join(f"{k} {v}" for k, v in sorted(kinds.items())) or "none"}) in '
          f'{1 + args.restarts} search{"es" if args.restarts else ""} -> '
          f'{out / "starts.csv"}', flush=True)
    world.close()
    return 0


if __name__ == '__main__':
    sys.exit(main())
