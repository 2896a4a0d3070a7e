#!/usr/bin/env python3
"""Fly a stage's test starts with the target at the start point: can the policy just level out?

For each of the stage's seeded test episodes (the draws of ``evaluate --scenario SCn --episodes
N``, seeds 7..), the world's start (position, attitude) is kept and the target is moved onto
the start position, so the only task left is to right the vehicle and hold. A start that still
ends in a collision or outside the flight limit is one where this controller's recovery alone
(righting the vehicle, no progress towards a target further in) leaves the arena or hits
something. Not a bound for every controller: one that recovers with less drift does better.
Prints the end reasons, then one line per failed start (its margin to the flight limit, the
steps it lasted, the largest horizontal drift).

``--search N``: for each failed start, is a recovery there at all? A seeded cross-entropy
search (N iterations of ``--samples`` samples, 96 by default, 12 elites) over the first
``--horizon`` PWM commands, the PID baseline flying on after them (it runs from step 0, so its
integrators have seen the open-loop steps; ``--max-pwm`` caps the searched commands only),
scored on the first 80 steps
(a terminal state costs 1000 - 10 x the steps flown, a survivor its final distance from the
start). The best sequence
is then flown for the task's whole episode (250 steps): a start counts as recoverable only if
that episode survives. Prints one line per searched start and ``recoverable: X of Y``. An
existence check in the real simulator (an open-loop plan that knows the start), not a
controller: it says whether the flight limit leaves room for a recovery, not how to learn one.

``--model``: the same cost and sampling, every failed start's samples as one batch (so its plans
differ from the PyBullet search's for the same seed), in the rigid model of the airframe
(uav_sim.rigid_model: the world's free flight to rounding, its static bodies as shape tests;
12-63x cheaper per vehicle step than a PyBullet world, src/uav_sim/README.md), each start's
best sequence then verified in PyBullet as above.

Usage: ``source env.sh && python scripts/hold_at_start.py --policy sc1|pid|<actor.pt>
[--scenario SC1] [--episodes 100] [--search 30 [--model] [--samples 96] [--horizon 12]
[--seed 0] [--max-pwm 100]]``.
"""
import argparse
import dataclasses
import time

import numpy as np


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--policy', default='pid', help="'pid', a packaged name or an actor")
    parser.add_argument('--scenario', default='SC1', choices=('SC1', 'SC2', 'SC3'))
    parser.add_argument('--episodes', type=int, default=100)
    parser.add_argument('--search', type=int, default=0, metavar='N',
                        help='cross-entropy iterations per failed start (0 = no search)')
    parser.add_argument('--horizon', type=int, default=12,
                        help='open-loop commands searched before the PID flies on')
    parser.add_argument('--seed', type=int, default=0, help='seed of the search')
    parser.add_argument('--model', action='store_true',
                        help='search in the rigid model (uav_sim.rigid_model, all failed starts '
                             'as one batch), verify each plan in PyBullet')
    parser.add_argument('--samples', type=int, default=96,
                        help='samples per cross-entropy iteration (the elites stay 12)')
    parser.add_argument('--max-pwm', type=float, default=100.0,
                        help='highest PWM the searched commands may use [%%] (an actor\'s '
                             'pwm_map reaches its hover_max_pwm, 60 in the stage configs)')
    args = parser.parse_args(argv)
    if args.search < 0 or args.horizon < 1 or not 0.0 < args.max_pwm <= 100.0 \
            or args.samples < 12:
        parser.error(f'--search must be >= 0, --horizon >= 1, --max-pwm in (0, 100] and '
                     f'--samples >= 12 (got {args.search}, {args.horizon}, {args.max_pwm}, '
                     f'{args.samples})')
    from uav_sim.airframe import load_airframe
    from uav_sim.scene import load_scene
    from uav_sim.world import World, WorldConfig
    from uav_agent.evaluation import protocol
    from uav_agent.evaluation.recovery import OpenLoopThen, search_recovery
    from uav_agent.task import TaskConfig
    world = World(WorldConfig(scenario=args.scenario, rangers=True))
    specs = protocol.build_protocol(protocol.ProtocolConfig(scenario=args.scenario,
                                                            sampled=args.episodes))
    hold = protocol.pinned(specs, world, target_on_start=True)
    if args.policy == 'pid':
        policy = protocol.PidPolicy(load_airframe('thesis'), world.dt)
        task = TaskConfig()
    else:
        policy = protocol.ActorPolicy(args.policy)
        task = policy.config.task
    task = dataclasses.replace(task, terminate_outside_arena=True)
    trajs = protocol.run_in_process(policy, hold, world, task)
    ends = {}
    for t in trajs:
        ends[t.end_reason] = ends.get(t.end_reason, 0) + 1
    print(f'{args.policy} on {len(trajs)} {args.scenario} test starts, target = start: {ends}')
    fl = load_scene(args.scenario).flight_limit
    lo, hi = np.array([fl.xmin, fl.ymin]), np.array([fl.xmax, fl.ymax])
    for t in trajs:
        if t.end_reason == 'time_limit':
            continue
        p0 = t.position[0]
        margin = min((p0[:2] - lo).min(), (hi - p0[:2]).min())
        drift = np.linalg.norm(t.position[:, :2] - p0[:2], axis=1).max()
        print(f'  {t.label}: {t.end_reason} after {t.steps} steps; start z {p0[2]:.2f} m, '
              f'{margin:.2f} m from the flight limit; largest drift {drift:.2f} m')
    failed = [spec for spec, t in zip(hold, trajs) if t.end_reason != 'time_limit']
    began = time.monotonic()
    if args.search and failed:
        pid = protocol.PidPolicy(load_airframe('thesis'), world.dt)
        rng = np.random.default_rng(args.seed)
        saved = 0
        if args.model:
            plans, costs = _model_plans(world, task, failed, rng, args)
        for i, spec in enumerate(failed):
            if args.model:
                seq = plans[i]
                traj = protocol.run_in_process(OpenLoopThen(seq, pid), [spec], world, task)[0]
            else:
                seq, traj = search_recovery(world, task, pid, spec, rng, args.search,
                                            args.horizon, samples=args.samples,
                                            max_pwm=args.max_pwm)
            saved += traj.end_reason == 'time_limit'
            drift = np.linalg.norm(traj.position[:, :2] - spec.target[:2], axis=1).max()
            model = f'model cost {costs[i]:.2f}; ' if args.model else ''
            print(f'  search {spec.label}: {model}{traj.end_reason} after {traj.steps} steps '
                  f'(first commands {np.round(seq[:2]).astype(int).tolist()}, largest '
                  f'{seq.max():.1f}); largest drift {drift:.2f} m')
        where = ' in the rigid model, verified in PyBullet' if args.model else ''
        print(f'recoverable: {saved} of {len(failed)} failed starts (open-loop search{where}, '
              f'{args.search} iterations, horizon {args.horizon}, PWM <= {args.max_pwm:g}, '
              f'seed {args.seed})')
        print(f'search: {args.samples} samples per iteration, {time.monotonic() - began:.0f} s')
    world.close()
    return 0


def _model_plans(world, task, specs, rng, args):
    """The open-loop search of every spec at once in the rigid model: (S, horizon, 4) PWM."""
    from uav_agent.evaluation.pid import BatchPidController
    from uav_agent.evaluation.recovery import search_recovery_model
    from uav_agent.loop import start_state
    from uav_sim.rigid_model import BatchState, RigidModel, StaticObstacles
    from uav_sim.scene import load_scene
    states = [world.reset(seed=s.seed, start=start_state(s.start), target=s.target)
              for s in specs]
    starts = BatchState.stack(states)
    targets = np.array([s.target for s in states])
    model = RigidModel(world.airframe, world.config.physics_hz, world.config.control_hz)
    pid = BatchPidController(world.airframe, world.dt, 1)
    obstacles = StaticObstacles(load_scene(args.scenario),
                                float(np.linalg.norm(world.airframe.hull_half_extents)))
    plans, costs = search_recovery_model(
        model, pid, starts, targets, world.arena, rng, args.search, args.horizon,
        max_pwm=args.max_pwm, samples=args.samples, max_distance=task.max_distance,
        obstacles=obstacles)
    return plans, costs


if __name__ == '__main__':
    raise SystemExit(main())
