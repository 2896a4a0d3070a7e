#!/usr/bin/env python3
"""Benchmark of the encoder hot path and of online training beside it (CPU, 1 torch thread).

1. Inference of one front/floor pair with :class:`PairEncoder` (preallocated, inference_mode,
   channels-last) against a naive baseline measured in the same run (new tensors per call,
   no_grad, default layout) and against PairEncoder in the default layout: per-pair latency
   (mean, p50, p99) and pairs/s, the share of the 50 ms control period it takes, and the time
   ratio channels-last / default layout.
2. Codes at the control rate (20 Hz, paced) while the online trainer (thesis rule) trains in its
   worker thread, against the same loop without it: code rate, latency p99, missed periods, and
   how many batches the trainer finished / dropped.
3. ``--node-pairs N``: the ``encoder_node`` process itself in lock-step (the graph's mode),
   fed N image pairs by this script, one pair after the codes of the last: the node's CPU per
   pair (from /proc: deserialising both images, pairing, the network, publishing the codes,
   its executor) and the round trip publish -> codes (p50, p99).

Usage: ``source env.sh && python scripts/bench_encoder.py [--checkpoint PATH] [--seconds S]
[--node-pairs N]``
"""
import argparse
import copy
import os
from pathlib import Path
import platform
import random
import signal
import subprocess
import time

import numpy as np
import torch

from uav_encoder.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint
from uav_encoder.encoder import PairEncoder
from uav_encoder.model import per_image_mse, to_gray8
from uav_encoder.online import OnlineConfig, OnlineTrainer
from uav_encoder.synthetic import synthetic_pair


def _naive(model, front, floor):
    """Encode as a straightforward callback would: convert and allocate on every call."""
    x = torch.tensor(np.stack([to_gray8(front), to_gray8(floor)]), dtype=torch.float32)
    x = (x / 255.0).unsqueeze(1)
    with torch.no_grad():
        code = model.encode(x)
        loss = per_image_mse(model.decode(code), x)
    return code.reshape(2, -1).numpy().copy(), loss.numpy().copy()


def _latencies(fn, pairs, n):
    out = np.empty(n)
    for i in range(n):
        f, g = pairs[i % len(pairs)]
        t = time.perf_counter()
        fn(f, g)
        out[i] = time.perf_counter() - t
    return out


def _paced(enc, pairs, seconds, period, trainer=None):
    """Encode one pair per period for ``seconds``; returns (codes/s, latencies, misses)."""
    n = int(seconds / period)
    lat = np.empty(n)
    misses = 0
    start = time.perf_counter()
    for i in range(n):
        f, g = pairs[i % len(pairs)]
        t = time.perf_counter()
        enc.encode(f, g)
        if trainer is not None:
            trainer.add(enc.gray)
        lat[i] = time.perf_counter() - t
        wake = start + (i + 1) * period
        now = time.perf_counter()
        if now > wake:
            misses += 1
        else:
            time.sleep(wake - now)
    return n / (time.perf_counter() - start), lat, misses


def bench_node(pairs, n):
    """Lock-step pairs through ``encoder_node``; returns (CPU ms per pair, round trips [s])."""
    import rclpy
    from sensor_msgs.msg import Image
    from uav_common import topics
    from uav_common.process import die_with_parent
    from uav_common.qos import sensor_qos
    from uav_msgs.msg import ImageCodes
    from bench_agent import _cpu_s
    os.environ['ROS_DOMAIN_ID'] = str(random.randint(100, 200))   # a domain of its own
    ns = f'benchenc{os.getpid()}'                                 # and a namespace
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen(
        [str(root / 'install/uav_encoder/lib/uav_encoder/encoder_node'), '--ros-args', '-r',
         f'__ns:=/{ns}', '--params-file', str(root / 'config/encoder.yaml'),
         '-p', 'mode:=lockstep', '--log-level', 'warn'],
        stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True,
        preexec_fn=die_with_parent)
    rclpy.init()
    node = rclpy.create_node('bench_encoder_client')
    qos = sensor_qos('lockstep')
    pubs = [node.create_publisher(Image, topics.resolve(ns, t), qos)
            for t in (topics.CAMERA_FRONT_IMAGE, topics.CAMERA_FLOOR_IMAGE)]
    got = set()
    sub = node.create_subscription(
        ImageCodes, topics.resolve(ns, topics.ENCODER_CODES),
        lambda m: got.add(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec), qos)
    msgs = [[Image(height=64, width=64, encoding='rgb8', step=192, data=img.tobytes())
             for img in pair] for pair in pairs]

    def spin_until(predicate, timeout):
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.01)
        return predicate()

    def one(i):
        stamp = 1_000_000_000 + i * 50_000_000
        t = time.perf_counter()
        for k, msg in enumerate(msgs[i % len(msgs)]):
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            pubs[k].publish(msg)
        if not spin_until(lambda: stamp in got, 10.0):
            raise SystemExit(f'bench_encoder: no codes for pair {i} within 10 s')
        return time.perf_counter() - t
    try:
        if not spin_until(lambda: all(p.get_subscription_count() for p in pubs)
                          and sub.get_publisher_count(), 60.0):
            raise SystemExit('bench_encoder: encoder_node did not come up within 60 s')
        time.sleep(0.5)                                 # its readers matched our writers
        for i in range(50):                             # warm-up, as the graph's first steps
            one(i)
        cpu0 = _cpu_s(proc.pid)
        trips = np.array([one(50 + i) for i in range(n)])
        cpu = (_cpu_s(proc.pid) - cpu0) / n * 1e3
    finally:
        node.destroy_node()
        rclpy.shutdown()
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
    return cpu, trips


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--checkpoint', default=str(DEFAULT_CHECKPOINT))
    p.add_argument('--data', default=None, help='image set .npz to encode (default synthetic)')
    p.add_argument('--calls', type=int, default=2000)
    p.add_argument('--seconds', type=float, default=10.0, help='per paced run')
    p.add_argument('--period', type=float, default=0.05, help='control period [s]')
    p.add_argument('--node-pairs', type=int, default=0,
                   help='pairs through the encoder_node process in lock-step (0: skip)')
    a = p.parse_args()
    if a.node_pairs > 0:
        from uav_common.dds_profile import require_profile
        require_profile('bench_encoder --node-pairs')
    torch.set_num_threads(1)
    model, meta = load_checkpoint(a.checkpoint)
    if a.data:
        from uav_encoder.dataset import ImageSet
        images = ImageSet.load(a.data)
        pairs = [(images.front[i], images.floor[i]) for i in range(min(len(images), 256))]
    else:
        rng = np.random.default_rng(0)
        pairs = [synthetic_pair(rng) for _ in range(64)]
    print(f'machine: {platform.processor() or platform.machine()}, torch {torch.__version__}, '
          f'1 thread; {len(pairs)} {"pairs of " + a.data if a.data else "synthetic pairs"}; '
          f'checkpoint {a.checkpoint} (code {meta["code_size"]}x{meta["code_size"]})')

    plain = PairEncoder(copy.deepcopy(model), channels_last=False)   # default layout: the
    enc = PairEncoder(model)        # baselines' model; channels-last (converts ``model``)
    for fn in (enc.encode, plain.encode, lambda f, g: _naive(plain.model, f, g)):
        _latencies(fn, pairs, 200)  # warm-up
    base = _latencies(lambda f, g: _naive(plain.model, f, g), pairs, a.calls)
    flat = _latencies(plain.encode, pairs, a.calls)
    fast = _latencies(enc.encode, pairs, a.calls)
    for name, lat in (('naive baseline', base), ('PairEncoder, default layout', flat),
                      ('PairEncoder', fast)):
        print(f'{name:27s}: mean {lat.mean() * 1e3:.3f} ms, p50 {np.median(lat) * 1e3:.3f} ms, '
              f'p99 {np.percentile(lat, 99) * 1e3:.3f} ms, {1 / lat.mean():.0f} pairs/s, '
              f'{100 * lat.mean() / a.period:.1f} % of a {a.period * 1e3:.0f} ms period')
    print(f'speed-up PairEncoder / baseline: {base.mean() / fast.mean():.2f}x; channels-last / '
          f'default layout time: {fast.mean() / flat.mean():.2f}')

    rate0, lat0, miss0 = _paced(enc, pairs, a.seconds, a.period)
    trainer = OnlineTrainer(model, enc.lock, OnlineConfig()).start()
    rate1, lat1, miss1 = _paced(enc, pairs, a.seconds, a.period, trainer)
    st = trainer.stats
    trainer.stop()
    for name, rate, lat, miss in (('online off', rate0, lat0, miss0),
                                  ('online on', rate1, lat1, miss1)):
        print(f'{name:10s}: {rate:.2f} codes/s (target {1 / a.period:.0f}), latency p50 '
              f'{np.median(lat) * 1e3:.2f} ms, p99 {np.percentile(lat, 99) * 1e3:.2f} ms, '
              f'max {lat.max() * 1e3:.2f} ms, {miss} missed periods of {len(lat)}')
    print(f'code rate with / without online training: {rate1 / rate0:.3f}; trainer: '
          f'{st.batches_trained} batches trained ({st.converged} reached loss <= '
          f'{trainer.config.loss_threshold}), {st.batches_dropped} dropped, '
          f'{st.epochs} Adam steps, {st.images_seen} images')
    if a.node_pairs > 0:
        cpu, trips = bench_node(pairs, a.node_pairs)
        print(f'encoder_node, lock-step, {a.node_pairs} pairs: CPU {cpu:.2f} ms per pair, '
              f'round trip p50 {np.median(trips) * 1e3:.2f} ms, p99 '
              f'{np.percentile(trips, 99) * 1e3:.2f} ms ({1 / trips.mean():.0f} pairs/s)')


if __name__ == '__main__':
    main()
