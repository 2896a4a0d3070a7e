#!/usr/bin/env python3
"""Average the best actors of several train_apg.py runs from one start (a model soup).

    python scripts/soup_actors.py runs/apg/s2boost runs/apg/s2boost_s4 \\
        --out runs/apg/s2boost_soup

Each run is an output directory of ``scripts/train_apg.py`` (its ``actor.pt``, the run's best,
and ``summary.json``) or an actor checkpoint that train_apg.py wrote (a path, or a packaged
name such as ``sc3apg``: it is flown on the check draws first, for its own count; at least one
ingredient must be a directory, whose summary holds the start's check). All must have started
from the same actor with the same recipe options that change what is flown (``--scenario``,
``--boost``, ``--position-clip``), and their actors must fly alike but for the weights
(``uav_agent.checkpoint.average_actors`` refuses others, naming the file). The mean of their
weights is written to ``<out>/actor.pt`` (the first ingredient's config, critics and metadata,
plus a ``soup`` entry naming every ingredient and its check) and flown in PyBullet on the check
draws the runs were selected on (they must share them: ``--val``, ``--val-seed``). ``<out>``
then reads as a train_apg.py output (``summary.json``, ``start.pt`` where the runs flew a
changed start), so
``scripts/package_policy.py <out> --apg`` packages it.
"""
import argparse
import dataclasses
import json
from pathlib import Path
import shutil
import sys
import time


def _run(path):
    """``(checkpoint, summary)`` of an ingredient: a run directory's, or (None) a checkpoint's."""
    run = Path(path)
    if not run.is_dir():               # a checkpoint file or a packaged name: checked later
        from uav_agent.checkpoint import resolve
        from uav_agent.errors import CheckpointError
        try:
            return resolve(path), None
        except CheckpointError as exc:
            sys.exit(f'soup_actors: {exc}')
    for name in ('actor.pt', 'summary.json'):
        if not (run / name).is_file():
            sys.exit(f'{run}: no {name} (not an output directory of train_apg.py)')
    try:
        summary = json.loads((run / 'summary.json').read_text())
        summary['best_successes'], summary['checks'][0]['successes']
    except (ValueError, KeyError, IndexError, TypeError) as exc:
        sys.exit(f'{run}/summary.json: not a train_apg.py summary ({exc!r})')
    return run / 'actor.pt', summary


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('runs', nargs='+', help='train_apg.py output directories or actor '
                        'checkpoints it wrote (two or more)')
    parser.add_argument('--out', required=True, help='output directory of the soup')
    args = parser.parse_args(argv)
    if len(args.runs) < 2:
        parser.error('a soup takes two or more runs')

    from uav_agent.checkpoint import average_actors, load_actor, replace_actor
    from uav_agent.errors import CheckpointError
    from uav_agent.evaluation import protocol
    from uav_agent.evaluation.metrics import evaluate_episodes
    from uav_sim.world import World, WorldConfig

    runs = [_run(r) for r in args.runs]          # (checkpoint, summary or None)
    labels = [str(Path(r)) if summary is not None else r
              for r, (_, summary) in zip(args.runs, runs)]
    if all(summary is None for _, summary in runs):
        sys.exit('soup_actors: no run directory among the ingredients: one train_apg.py '
                 "output directory is needed, whose summary.json holds the start's check")
    metas = []
    for label, (path, summary) in zip(labels, runs):
        try:
            metas.append(load_actor(path)[3])
        except CheckpointError as exc:
            sys.exit(f'soup_actors: {exc}')
        if 'args' not in metas[-1].get('apg', {}):
            sys.exit(f'{label if summary is None else path}: not written by train_apg.py '
                     '(no apg metadata)')
    first = metas[0]['apg']['args']
    same = ('policy', 'scenario', 'boost', 'position_clip', 'val', 'val_seed')
    for label, meta in zip(labels[1:], metas[1:]):
        a = meta['apg']['args']
        differ = ['--' + k.replace('_', '-') for k in same if a.get(k) != first.get(k)]
        if differ:
            sys.exit(f'{label}: started otherwise than {labels[0]} ({", ".join(differ)} '
                     'differ): a soup averages actors tuned from one start, checked alike')
    try:
        soup, config, _, _ = average_actors([path for path, _ in runs])
    except CheckpointError as exc:
        sys.exit(f'soup_actors: {exc}')
    val, val_seed = first['val'], first['val_seed']
    task = dataclasses.replace(config.task, terminate_outside_arena=True)
    world = World(WorldConfig(scenario=first['scenario'], airframe=config.airframe,
                              rangers=True))
    specs = protocol.build_protocol(protocol.ProtocolConfig(
        scenario=first['scenario'], sampled=val, seed=val_seed))

    def check(path):
        """Successes and mean SPL of the actor at ``path`` on the runs' check draws."""
        per, _ = evaluate_episodes(protocol.run_in_process(
            protocol.ActorPolicy(path), specs, world, task))
        return int(sum(p['success'] for p in per)), float(sum(p['spl'] for p in per) / len(per))

    began = time.monotonic()
    try:
        ingredients = []
        for label, (path, summary), meta in zip(labels, runs, metas):
            if summary is None:            # a checkpoint: its own check, flown here
                successes = check(path)[0]
                print(f'check of {label}: {successes}/{val} successes', flush=True)
            else:
                successes = summary['best_successes']
            ingredients.append(dict(run=label, iteration=meta['apg']['iteration'],
                                    seed=meta['apg']['args']['seed'], successes=successes,
                                    val=val if summary is None else summary.get('val')))
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        dirs = [path.parent for path, summary in runs if summary is not None]
        started = [d / 'start.pt' for d in dirs if (d / 'start.pt').is_file()]
        if started:                        # the start as the runs flew it (e.g. boosted)
            shutil.copyfile(started[0], out / 'start.pt')
        # the train_apg.py options the runs differ in (the card names them)
        differ = sorted({k for m in metas[1:] for k, v in m['apg']['args'].items()
                         if k != 'out' and v != first.get(k)})
        meta = dict(metas[0], soup=dict(ingredients=ingredients, val=val, val_seed=val_seed,
                                        differ=differ))
        replace_actor(runs[0][0], out / 'actor.pt', soup, meta=meta)
        print(f'soup of {len(runs)} actors: ' + ', '.join(
            f'{i["run"]} (iteration {i["iteration"]}, {i["successes"]}/{i["val"]})'
            for i in ingredients), flush=True)
        successes, spl = check(out / 'actor.pt')
    finally:
        world.close()
    start_check = next(summary for _, summary in runs if summary is not None)['checks'][0]
    (out / 'summary.json').write_text(json.dumps(
        {'start': first['policy'], 'soup': ingredients, 'best_iteration': None,
         'best_successes': successes, 'best_spl': spl, 'val': val, 'val_seed': val_seed,
         'checks': [start_check, dict(iteration=None, successes=successes, spl=spl)]},
        indent=1))
    print(f'check of the soup: {successes}/{val} successes, SPL {spl:.3f} (draws seeded '
          f'{val_seed}..; the best ingredient {max(i["successes"] for i in ingredients)}); '
          f'{time.monotonic() - began:.0f} s -> {out / "actor.pt"}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
