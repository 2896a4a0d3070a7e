"""``evaluate``: score a policy (PID baseline or SAC actor checkpoint) on the fixed protocol.

    evaluate --policy pid|sc0|<actor.pt> --scenario SC0 --out DIR [--bag FILE]
             [--episodes N] [--continuous N] [--no-corners] [--limit N] [--seed S]
             [--airframe thesis] [--pid-config YAML] [--arena-limit auto|on|off]
             [--integral-gain G] [--avoid-gain A] [--avoid-side kept|afresh]
             [--zero rangers,codes] [--position-clip C] [--level-starts]

In-process by default (uav_sim World + policy, same recorder as the other paths); ``--bag``
scores the episodes of a recorded bag instead (no simulation); ``--graph`` flies the same
episodes against a ``sim_node`` process in lock-step (launched, or ``--attach`` to a running
one; for an actor that reads the image codes, with both cameras and the ``encoder_node``).
Writes report.md, metrics.json, episodes.csv and eval_*.png into DIR.
"""
import argparse
import dataclasses
import sys
import time

from uav_agent.errors import CheckpointError
from uav_agent.observation import needs_images
from uav_agent.task import TaskConfig


def _parser():
    p = argparse.ArgumentParser(prog='evaluate', description=__doc__.split('\n\n')[0])
    p.add_argument('--policy', default='pid', help="'pid', a packaged policy name (sc0) or "
                   'the path of an actor checkpoint')
    p.add_argument('--scenario', default='SC0', choices=('SC0', 'SC1', 'SC2', 'SC3'))
    p.add_argument('--out', required=True, help='output folder of the report')
    p.add_argument('--bag', default=None, help='score the episodes of this bag (.mcap or dir)')
    p.add_argument('--namespace', default='uav', help='vehicle namespace in the bag')
    p.add_argument('--episodes', type=int, default=None,
                   help='sampled episodes (default: SC0 0 besides the 216 corners, else 20)')
    p.add_argument('--no-corners', action='store_true', help='SC0: leave out the 216 corners')
    p.add_argument('--continuous', type=int, default=0,
                   help='SC0: N fresh continuous starts (uniform in the corners\' box)')
    p.add_argument('--continuous-seed', type=int, default=None,
                   help='seed of the continuous starts (default: the trainer\'s final test)')
    p.add_argument('--limit', type=int, default=0, help='keep N episodes spread over the set')
    p.add_argument('--seed', type=int, default=7, help='seed of sampled episode 0')
    p.add_argument('--airframe', default='thesis', help='airframe profile (thesis, ardrone2)')
    p.add_argument('--pid-config', default=None, help='YAML of PidConfig fields')
    p.add_argument('--arena-limit', default='auto', choices=('auto', 'on', 'off'),
                   help='terminate on leaving the flight limit; auto = off in SC0 (the '
                        'original and Table 5.1 have no global limit there), on elsewhere')
    p.add_argument('--stage', default=None, help='observation stage override (actor only)')
    p.add_argument('--avoid-gain', type=float, default=None,
                   help="reactive obstacle avoidance of the SAC actor [m] (uav_agent.avoidance; "
                        "default: the checkpoint's policy.avoid_gain; 0 = off)")
    p.add_argument('--avoid-side', default=None, choices=('kept', 'afresh'),
                   help="the avoidance's side: kept while an obstacle is in view, or chosen "
                        "afresh at each step as the anchor's teacher does (default: the "
                        "checkpoint's policy.avoid_keep_side)")
    p.add_argument('--integral-gain', type=float, default=None,
                   help="actor only: gain of the set-point integrator [1/s] (default: the "
                        "checkpoint's policy.integral_gain; 0 = the raw actor)")
    p.add_argument('--zero', default='', help="actor only: comma-separated observation groups "
                   "the actor reads as 0, an ablation ('rangers', 'codes' or Table 4.1 names)")
    p.add_argument('--position-clip', type=float, default=None, metavar='C',
                   help="actor only: the position error it reads saturated at C m, direction "
                        "kept (default: the checkpoint's observation.position_clip)")
    p.add_argument('--level-starts', action='store_true',
                   help='each seeded draw flown from its start position and yaw with roll '
                        'and pitch 0 (same target and seed; in-process only): the flight '
                        'without the recovery from a tilted start')
    p.add_argument('--graph', action='store_true', help='run through the ROS graph')
    p.add_argument('--attach', action='store_true',
                   help='with --graph: use a running sim node instead of launching one')
    p.add_argument('--prefix', default='eval_', help='file name prefix of the figures')
    return p


def _task_config(args, base=None):
    base = base or TaskConfig()
    arena = {'on': True, 'off': False, 'auto': args.scenario != 'SC0'}[args.arena_limit]
    return dataclasses.replace(base, terminate_outside_arena=arena)


def _progress(total, every_s=5.0):
    """Return a progress callback: 'done/total episodes, elapsed, ETA' on stderr."""
    t0 = time.monotonic()
    last = [t0]

    def report(i, _trajectory):
        now = time.monotonic()
        done = i + 1
        if now - last[0] >= every_s or done == total:
            last[0] = now
            eta = (now - t0) / done * (total - done)
            sys.stderr.write(f'evaluate: {done}/{total} episodes, {now - t0:.0f} s, '
                             f'ETA {eta:.0f} s\n')
            sys.stderr.flush()
    return report


def main(argv=None):
    """Entry point; returns the exit code (0 ok, 2 bad input)."""
    args = _parser().parse_args(argv)
    from uav_agent.evaluation import metrics, protocol, report
    out = args.out
    started = time.monotonic()
    scene = arena = None
    try:
        from uav_sim.scene import load_scene
        scene = load_scene(args.scenario)
        arena = scene.flight_limit
    except Exception:  # noqa: BLE001 - figures work without obstacles
        scene = None
    if args.level_starts and (args.bag is not None or args.graph):
        sys.stderr.write('evaluate: --level-starts flies in-process only (not with --bag or '
                         '--graph)\n')
        return 2
    if args.bag is not None:
        task = _task_config(args)
        try:
            trajs = protocol.trajectories_from_bag(args.bag, args.namespace, task)
        except (ValueError, OSError) as exc:
            sys.stderr.write(f'evaluate: {exc}\n')
            return 2
        policy_name, source = 'from bag', f'bag {args.bag}'
    else:
        from uav_sim.airframe import load_airframe
        from uav_sim.world import World, WorldConfig
        sampled = args.episodes if args.episodes is not None else (
            0 if args.scenario == 'SC0' and (not args.no_corners or args.continuous) else 20)
        try:
            extra = {} if args.continuous_seed is None else {
                'continuous_seed': args.continuous_seed}
            pconf = protocol.ProtocolConfig(scenario=args.scenario,
                                            corners=not args.no_corners, sampled=sampled,
                                            continuous=args.continuous, seed=args.seed,
                                            limit=args.limit, **extra)
        except protocol.ProtocolError as exc:
            sys.stderr.write(f'evaluate: {exc}\n')
            return 2
        specs = protocol.build_protocol(pconf)
        world = World(WorldConfig(scenario=args.scenario, airframe=args.airframe,
                                  rangers=args.scenario != 'SC0'))
        if args.level_starts:
            specs = protocol.pinned(specs, world, level=True)
        dt = world.dt
        if args.graph:  # the graph's sim node is the world; this one only gave dt
            world.close()
        try:
            if args.policy == 'pid':
                if args.position_clip is not None:
                    raise ValueError('--position-clip: the PID reads no observation (it '
                                     'saturates its own error: --pid-config)')
                if args.avoid_gain or args.avoid_side:
                    raise ValueError('--avoid-gain, --avoid-side: the reactive avoidance flies '
                                     'SAC actors (it shifts the target their observation '
                                     'reads), not the PID')
                from uav_agent.evaluation.pid import load_pid_config, PidConfig
                pid_cfg = load_pid_config(args.pid_config) if args.pid_config else PidConfig()
                policy = protocol.PidPolicy(load_airframe(args.airframe), dt, pid_cfg)
                task = _task_config(args)
                policy_name = 'PID baseline (cascaded, saturated)'
            else:
                zero = [g for g in args.zero.split(',') if g]
                policy = protocol.ActorPolicy(args.policy, stage=args.stage,
                                              integral_gain=args.integral_gain, zero=zero,
                                              avoid_gain=args.avoid_gain,
                                              airframe=args.airframe,
                                              avoid_keep_side=None if args.avoid_side is None
                                              else args.avoid_side == 'kept',
                                              position_clip=args.position_clip)
                task = _task_config(args, policy.config.task)
                gain = policy.integrator.config.integral_gain
                avoid = policy.avoider.config.avoid_gain
                if args.avoid_side and avoid <= 0:
                    raise ValueError('--avoid-side: the avoidance is off (its gain is 0: '
                                     'set --avoid-gain)')
                policy_name = f'SAC actor {args.policy}' + (
                    f' + set-point integrator {gain:g}/s' if gain > 0 else '') + (
                    f' + reactive avoidance {avoid:g} m' + (
                        '' if policy.avoider.config.avoid_keep_side else ', side afresh')
                    if avoid > 0 else '') + (
                    f', {"+".join(zero)} zeroed' if zero else '') + (
                    f', position error read saturated at {args.position_clip:g} m'
                    if args.position_clip is not None else '')
        except (ValueError, CheckpointError) as exc:
            sys.stderr.write(f'evaluate: {exc}\n')
            world.close()
            return 2
        encoder = None
        stage = getattr(policy, 'task', None) and policy.task.builder.config.stage
        if stage and needs_images(stage) and not args.graph:
            # the encoder in the loop: the same shipped checkpoint as encoder_node
            from uav_agent.codes import InProcessEncoder
            world.close()
            world = World(WorldConfig(scenario=args.scenario, airframe=args.airframe,
                                      rangers=True, cameras=True))
            encoder = InProcessEncoder()
        if args.graph:
            from uav_agent.errors import ObservationTimeout
            from uav_agent.ros.graph_eval import run_through_graph
            try:
                trajs = run_through_graph(policy, specs, task, scenario=args.scenario,
                                          airframe=args.airframe, namespace=args.namespace,
                                          launch=not args.attach,
                                          progress=_progress(len(specs)))
            except ObservationTimeout as exc:
                sys.stderr.write(f'evaluate: {exc}\n')
                return 1
            where = ('ROS graph (sim_node + encoder_node in lock-step)'
                     if stage and needs_images(stage) else 'ROS graph (sim_node in lock-step)')
        else:
            trajs = protocol.run_in_process(policy, specs, world, task, encoder=encoder,
                                            progress=_progress(len(specs)))
            world.close()
            where = 'in-process World' + (' + encoder' if encoder is not None else '')
        corners = '216 corners + ' if args.scenario == 'SC0' and not args.no_corners else ''
        cont = f'{args.continuous} continuous + ' if args.continuous else ''
        source = (f'{where}, {len(specs)} episodes ({corners}{cont}{sampled} sampled, '
                  f'seed {args.seed}, limit {args.limit or "none"})'
                  + (', level starts' if args.level_starts else ''))
    per, summary = metrics.evaluate_episodes(trajs)
    figures, rep = report.make_figures(trajs, per, out, prefix=args.prefix, scene=scene,
                                       arena=arena, name=policy_name)
    elapsed = time.monotonic() - started
    meta = {'policy': policy_name, 'scenario': args.scenario, 'airframe': args.airframe,
            'source': source,
            'termination': (f'collision, distance > {task.max_distance} m, '
                            + ('leaving the flight limit, ' if task.terminate_outside_arena
                               else '') + f'time limit {task.max_steps} steps'),
            'command': 'evaluate ' + ' '.join(argv if argv is not None else sys.argv[1:]),
            'wall time': f'{elapsed:.1f} s'}
    strata = None
    if scene is not None:
        from uav_agent.evaluation.strata import stratify
        strata = stratify(trajs, per, scene)
    path = report.write_report(out, summary, per, trajs, meta, figures, rep, strata=strata)
    sys.stdout.write(f'evaluate: {summary.episodes} episodes, survival '
                     f'{100 * summary.rates["survival_rate"]:.1f} %, mean distance '
                     f'{summary.mean["mean_distance"]:.3f} m, steady error '
                     f'{summary.mean["ss_error"]:.3f} m, return '
                     f'{summary.mean["episode_return"]:.1f}; report {path}\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
