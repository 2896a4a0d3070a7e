#!/usr/bin/env python3
"""Where an actor hovers when started at the target: deterministic vs stochastic policy.

``python scripts/hover_fixed_point.py runs/<run>/actor_best.pt [--episodes 4]`` flies SC0
(thesis airframe) from the target at rest, 250 steps per episode, and prints the mean and std
of position - target over steps 100-250, once with the deterministic action tanh(mu) (what
evaluation flies) and once sampling the actor's Gaussian (what training flew), plus the
actor's std at the last state. The README's noise-bias note comes from this script.
"""
import argparse

import numpy as np
import torch


def main():
    from uav_agent.evaluation.protocol import ActorPolicy
    from uav_sim.world import StartState, World, WorldConfig
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('actor')
    parser.add_argument('--episodes', type=int, default=4)
    args = parser.parse_args()
    torch.set_num_threads(1)
    pol = ActorPolicy(args.actor)
    world = World(WorldConfig(scenario='SC0', airframe='thesis', rangers=False), seed=0)
    gen = torch.Generator().manual_seed(0)
    start = StartState(position=np.array([0.0, 0.0, 1.7]), rpy=np.zeros(3))
    for stochastic in (False, True):
        errors, std = [], None
        for _ in range(args.episodes):
            state = world.reset(start=start)
            obs = torch.from_numpy(pol.task.reset(state))[None]
            for k in range(250):
                with torch.inference_mode():
                    if stochastic:
                        a, _ = pol.actor.sample(obs, gen)
                    else:
                        a = pol.actor(obs)
                    std = pol.actor.log_std(pol.actor.trunk(obs)).exp()[0].numpy()
                state = world.step(pol.pwm_map.to_pwm(a[0].numpy()))
                obs = torch.from_numpy(pol.task.builder.build(state))[None]
                if k >= 100:
                    errors.append(state.position - state.target)
        e = np.array(errors)
        print(f'{"stochastic" if stochastic else "deterministic":13s} mean error '
              f'{np.round(e.mean(0), 3)} m, std {np.round(e.std(0), 3)} m, actor std '
              f'{np.round(std, 3)}')
    world.close()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
