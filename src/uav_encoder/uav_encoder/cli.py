"""Command-line tools of the encoder: data generation, training, report, ablation.

``generate_images``, ``train_encoder``, ``encoder_report``, ``encoder_ablation``. No rclpy; each
prints its figures on stdout and exits non-zero with a one-line message on bad input.
"""
import argparse
import json
from pathlib import Path
import sys

import numpy as np

ACCURACY_DEFINITION = ('accuracy = 100 * (1 - mean absolute error) over all pixels of the '
                       'held-out grayscale images scaled to [0, 1]; "1 - MSE" = 100 * (1 - mean '
                       'squared error), the reading under which the thesis loss rate 0.005 is '
                       '99.5 %')


def _threads(n):
    import torch
    torch.set_num_threads(max(1, int(n)))


def _fail(msg):
    sys.stderr.write(f'error: {msg}\n')
    return 2


def _load_sets(data, bags, namespace, synthetic, seed):
    from uav_encoder.dataset import ImageSet
    sets = [ImageSet.load(p) for p in data or []]
    if bags:
        from uav_encoder.bagio import load_bag_images
        sets.append(load_bag_images(bags, namespace=namespace))
    if synthetic:
        from uav_encoder.synthetic import synthetic_set
        sets.append(synthetic_set(synthetic, seed))
    if not sets:
        raise ValueError('no images: give --data, --bag or --synthetic')
    return sets[0] if len(sets) == 1 else ImageSet.concatenate(sets)


def _add_source_args(p):
    p.add_argument('--data', action='append', help='image set .npz (generate_images); repeatable')
    p.add_argument('--bag', action='append',
                   help='MCAP bag file or directory with camera topics; repeatable')
    p.add_argument('--namespace', default=None,
                   help='vehicle namespace of the bag topics (default: any single one)')
    p.add_argument('--synthetic', type=int, default=0,
                   help='add N synthetic pairs (no simulator; for quick tries)')


def generate_main(argv=None):
    """``generate_images``: fly the sim core through SC0-SC3 and write a labelled image set."""
    from uav_encoder.generate import GenerateConfig, generate_images
    p = argparse.ArgumentParser(prog='generate_images', description=generate_main.__doc__)
    p.add_argument('--out', required=True, help='output .npz')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--scenarios', default='SC0,SC1,SC2,SC3')
    p.add_argument('--episodes-per-scenario', type=int, default=25)
    p.add_argument('--frames-per-episode', type=int, default=10)
    p.add_argument('--steps-between-frames', type=int, default=4)
    p.add_argument('--threads', type=int, default=1)
    a = p.parse_args(argv)
    _threads(a.threads)
    try:
        cfg = GenerateConfig(scenarios=tuple(s.strip() for s in a.scenarios.split(',')),
                             episodes_per_scenario=a.episodes_per_scenario,
                             frames_per_episode=a.frames_per_episode,
                             steps_between_frames=a.steps_between_frames)
        images = generate_images(cfg, seed=a.seed,
                                 progress=lambda sc, n: print(f'{sc}: {n} pairs', flush=True))
    except ValueError as exc:
        return _fail(str(exc))
    path = images.save(a.out)
    counts = {s: int((images.scenario == s).sum()) for s in cfg.scenarios}
    print(f'wrote {len(images)} image pairs {counts} to {path}')
    return 0


def train_main(argv=None):
    """``train_encoder``: offline training from image sets or bags; checkpoint and report."""
    from uav_encoder.checkpoint import save_checkpoint
    from uav_encoder.dataset import split_indices
    from uav_encoder.model import AutoencoderConfig
    from uav_encoder.train import evaluate, train_offline, TrainConfig
    p = argparse.ArgumentParser(prog='train_encoder', description=train_main.__doc__)
    _add_source_args(p)
    p.add_argument('--out', required=True, help='checkpoint file to write (.pt)')
    p.add_argument('--code-size', type=int, default=2, help='code grid side (2, 4, 8)')
    p.add_argument('--epochs', type=int, default=20)
    p.add_argument('--batch-size', type=int, default=4)
    p.add_argument('--lr', type=float, default=1e-3)
    p.add_argument('--val-fraction', type=float, default=0.2)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--max-seconds', type=float, default=0.0, help='wall-time cap (0 = none)')
    p.add_argument('--report-dir', default=None, help='write loss and reconstruction PNGs here')
    p.add_argument('--report-prefix', default='encoder_')
    p.add_argument('--threads', type=int, default=1)
    a = p.parse_args(argv)
    _threads(a.threads)
    try:
        images = _load_sets(a.data, a.bag, a.namespace, a.synthetic, a.seed)
        model_cfg = AutoencoderConfig(image_size=images.image_size, code_size=a.code_size)
        cfg = TrainConfig(epochs=a.epochs, batch_size=a.batch_size, lr=a.lr,
                          val_fraction=a.val_fraction, seed=a.seed, max_seconds=a.max_seconds)
        train_idx, val_idx = split_indices(len(images), cfg.val_fraction,
                                           np.random.default_rng(cfg.seed))
    except ValueError as exc:
        return _fail(str(exc))
    train_set, val_set = images.subset(train_idx), images.subset(val_idx)
    print(f'{len(images)} pairs: {len(train_set)} train, {len(val_set)} validation '
          f'(x2 images: front and floor); code {a.code_size}x{a.code_size}', flush=True)

    def _progress(epoch, row):
        print(f'epoch {epoch:3d}  train {row["train_loss"]:.5f}  val {row["mse"]:.5f}  '
              f'val accuracy {row["accuracy"]:.2f} %', flush=True)

    val_gray = val_set.gray()
    model, history = train_offline(train_set.gray(), val_gray, model_cfg, cfg, _progress)
    figures = evaluate(model, val_gray)
    extra = {'history': history, 'validation': figures,
             'data': [str(d) for d in a.data or []] + [str(b) for b in a.bag or []],
             'accuracy_definition': ACCURACY_DEFINITION}
    save_checkpoint(a.out, model, extra)
    print(f'best epoch {history["best_epoch"]} of {history["epochs_run"]} '
          f'({history["seconds"]:.0f} s); validation MSE {figures["mse"]:.5f}, '
          f'accuracy {figures["accuracy"]:.2f} % (1 - MSE: {figures["accuracy_mse"]:.2f} %) on '
          f'{figures["images"]} images, dead code units {figures["dead_code_units"]}')
    print(f'({ACCURACY_DEFINITION})')
    print(f'wrote checkpoint {a.out}')
    if a.report_dir:
        from uav_encoder.report import plot_loss_curves, plot_reconstructions
        out = Path(a.report_dir)
        lc = plot_loss_curves(history, out / f'{a.report_prefix}loss.png',
                              title=f'{a.code_size}x{a.code_size} code, batch {cfg.batch_size},'
                                    f' lr {cfg.lr:g}')
        sel = _grid_selection(val_set)
        grid = plot_reconstructions(model, sel[0], out / f'{a.report_prefix}reconstructions.png',
                                    labels=sel[1], title='validation images (top) and '
                                    'reconstructions (below)')
        print(f'wrote {lc} and {grid}')
    return 0


def _grid_selection(images, per_scenario=2):
    """Pick up to 16 images for a grid: per scenario, front and floor of spread samples."""
    gray_f = images.gray()
    n = len(images)
    picks, labels = [], []
    for sc in sorted(set(images.scenario.tolist())):
        idx = np.flatnonzero(images.scenario == sc)
        for i in idx[np.linspace(0, len(idx) - 1, per_scenario).round().astype(int)]:
            picks += [i, n + i]
            labels += [f'{sc or "bag"} front', f'{sc or "bag"} floor']
    if not picks:
        picks = list(range(min(8, 2 * n)))
        labels = None
    picks, labels = picks[:16], (labels[:16] if labels else None)
    return gray_f[picks], labels


def report_main(argv=None):
    """``encoder_report``: held-out accuracy of a checkpoint (default: the shipped one)."""
    from uav_encoder.checkpoint import CheckpointError, DEFAULT_CHECKPOINT, load_checkpoint
    from uav_encoder.train import evaluate
    p = argparse.ArgumentParser(prog='encoder_report', description=report_main.__doc__)
    _add_source_args(p)
    p.add_argument('--checkpoint', default=str(DEFAULT_CHECKPOINT))
    p.add_argument('--code-size', type=int, default=None, help='refuse other code sizes')
    p.add_argument('--seed', type=int, default=0, help='seed of --synthetic')
    p.add_argument('--out-dir', default=None, help='write a reconstruction grid PNG (and the '
                   "checkpoint's loss curves, encoder_loss.png) here")
    p.add_argument('--prefix', default='encoder_heldout_')
    p.add_argument('--threads', type=int, default=1)
    a = p.parse_args(argv)
    _threads(a.threads)
    try:
        model, meta = load_checkpoint(a.checkpoint, code_size=a.code_size)
        images = _load_sets(a.data, a.bag, a.namespace, a.synthetic, a.seed)
    except (CheckpointError, ValueError) as exc:
        return _fail(str(exc))
    gray = images.gray()
    figures = evaluate(model, gray)
    per = {}
    for sc in sorted(set(images.scenario.tolist())):
        mask = np.concatenate([images.scenario == sc] * 2)
        per[sc or 'bag'] = evaluate(model, gray[mask])
    print(f'checkpoint {a.checkpoint} (code {meta["code_size"]}x{meta["code_size"]})')
    for sc, f in [('held-out', figures)] + [(f'  {k}', v) for k, v in per.items()]:
        print(f'{sc}: {f["images"]} images, MSE {f["mse"]:.5f}, accuracy {f["accuracy"]:.2f} %'
              f' (1 - MSE: {f["accuracy_mse"]:.2f} %), dead code units {f["dead_code_units"]}')
    print(f'({ACCURACY_DEFINITION})')
    if a.out_dir:
        from uav_encoder.report import plot_reconstructions
        sel = _grid_selection(images)
        path = plot_reconstructions(model, sel[0], Path(a.out_dir) / f'{a.prefix}grid.png',
                                    labels=sel[1], title='held-out images (top) and '
                                    'reconstructions (below)')
        print(f'wrote {path}')
        history = meta.get('training', {}).get('history')
        if history:
            from uav_encoder.report import plot_loss_curves
            code = meta['code_size']
            lc = plot_loss_curves(history, Path(a.out_dir) / 'encoder_loss.png',
                                  title=f'training of {Path(a.checkpoint).name} ({code}x{code} '
                                        f'code)')
            print(f'wrote {lc} (training history stored in the checkpoint)')
    return 0


def ablation_main(argv=None):
    """``encoder_ablation``: train 2x2, 4x4, 8x8 codes on one split; held-out accuracy each."""
    from uav_encoder.dataset import split_indices
    from uav_encoder.model import AutoencoderConfig
    from uav_encoder.train import evaluate, train_offline, TrainConfig
    p = argparse.ArgumentParser(prog='encoder_ablation', description=ablation_main.__doc__)
    _add_source_args(p)
    p.add_argument('--test', action='append', help='held-out image set .npz (default: the '
                   'validation split)')
    p.add_argument('--sizes', default='2,4,8')
    p.add_argument('--epochs', type=int, default=10)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--max-seconds', type=float, default=0.0, help='per code size')
    p.add_argument('--out-dir', default=None, help='write encoder_ablation.png/.json here')
    p.add_argument('--threads', type=int, default=1)
    a = p.parse_args(argv)
    _threads(a.threads)
    try:
        sizes = [int(s) for s in a.sizes.split(',')]
        images = _load_sets(a.data, a.bag, a.namespace, a.synthetic, a.seed)
        cfg = TrainConfig(epochs=a.epochs, seed=a.seed, max_seconds=a.max_seconds)
        train_idx, val_idx = split_indices(len(images), cfg.val_fraction,
                                           np.random.default_rng(cfg.seed))
        test = _load_sets(a.test, None, None, 0, 0) if a.test else images.subset(val_idx)
        configs = {s: AutoencoderConfig(image_size=images.image_size, code_size=s)
                   for s in sizes}
    except ValueError as exc:
        return _fail(str(exc))
    train_gray, val_gray = images.subset(train_idx).gray(), images.subset(val_idx).gray()
    test_gray = test.gray()
    results = {}
    for s in sizes:
        model, history = train_offline(train_gray, val_gray, configs[s], cfg)
        results[s] = dict(evaluate(model, test_gray), epochs=history['epochs_run'],
                          seconds=round(history['seconds'], 1),
                          code_values=configs[s].code_length)
        r = results[s]
        print(f'{s}x{s} ({r["code_values"]:3d} values): held-out accuracy {r["accuracy"]:.2f} %, '
              f'1 - MSE {r["accuracy_mse"]:.2f} %, MSE {r["mse"]:.5f} ({r["epochs"]} epochs, '
              f'{r["seconds"]} s)', flush=True)
    print(f'({ACCURACY_DEFINITION}; {len(test_gray)} held-out images)')
    if a.out_dir:
        from uav_encoder.report import plot_ablation
        out = Path(a.out_dir)
        plot_ablation(results, out / 'encoder_ablation.png')
        (out / 'encoder_ablation.json').write_text(json.dumps(
            {'results': {str(k): v for k, v in results.items()}, 'epochs': a.epochs,
             'seed': a.seed, 'data': a.data, 'test': a.test,
             'definition': ACCURACY_DEFINITION}, indent=1))
        print(f'wrote {out / "encoder_ablation.png"}')
    return 0


def _entry(fn):
    def main():
        sys.exit(fn(sys.argv[1:]))
    main.__doc__ = fn.__doc__
    return main


generate_entry = _entry(generate_main)
train_entry = _entry(train_main)
report_entry = _entry(report_main)
ablation_entry = _entry(ablation_main)
