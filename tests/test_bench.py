"""The benchmark scripts the README's "Measured figures" come from, each on a short setting
with every option the README names: each runs to the end and prints every figure it promises,
finite and positive. No figure is judged against a target here (unit tests never time
things: the README's readings are the scripts' own, on an idle machine)."""
import math
import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT

NUM = r'([\d.]+)'


def _bench(script, *args, timeout=300):
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / script), *args], cwd=ROOT,
                         capture_output=True, text=True, timeout=timeout)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out[-3000:]
    return res.stdout


def _figures(out, pattern, count=1):
    """The numbers of every line matching ``pattern`` (at least ``count`` lines), all > 0."""
    rows = [tuple(float(v) for v in m.groups()) for m in re.finditer(pattern, out)]
    assert len(rows) >= count, f'{pattern!r} not printed:\n{out[-3000:]}'
    for row in rows:
        assert all(math.isfinite(v) and v > 0 for v in row), (pattern, row)
    return rows


@pytest.mark.ros
def test_bench_sim_prints_core_sensor_and_node_figures():
    out = _bench('bench_sim.py', '--seconds', '0.2', '--node-seconds', '1')
    for sc in ('SC0', 'SC1', 'SC2', 'SC3'):    # wall / cpu per sensor set, ratios to SC0 off
        _figures(out, rf'\n{sc} +{NUM} / {NUM} +{NUM} / {NUM} +{NUM} / {NUM} ')
    for sensor in ('rangers', 'front camera', 'floor camera', 'physics substep'):
        _figures(out, rf'\n{sensor}[^\n]*? {NUM} +{NUM} +{NUM}\n')
    rows = _figures(out, r'\nSC[02][^\n]*?(?:messages|raw) +(\d+) +(\d+) +(\d+) +(\d+) +'
                         r'([\d.]+)', count=4)
    assert [r[-1] for r in rows][::2] == [1.0, 1.0]     # each case's baseline: its messages row


@pytest.mark.ros
def test_bench_bag_prints_writer_recorder_and_lockstep_figures():
    out = _bench('bench_bag.py', '--steps', '60', '--camera-steps', '30', '--rounds', '1')
    _figures(out, rf'core writer, step mix +: +{NUM} msg/s +{NUM} MB/s')
    _figures(out, rf'core writer, 64x64 rgb8 images : +{NUM} msg/s +{NUM} MB/s')
    for kind in ('MotorCommand', '64x64 rgb8 Image'):
        rows = re.findall(rf'recorder node, {kind} +: .*?recorded (\d+) of (\d+)', out)
        assert rows and rows[0][0] == rows[0][1], out      # nothing lost
    for part in ('no cameras, 60 steps', 'cameras, 30 steps'):
        assert re.search(rf'lock-step \({part} x 1 rounds\): without [\d ]+ steps/s, with '
                         r'recorder [\d ]+ steps/s -> slowdown of the medians [-+][\d.]+ %', out)
    _figures(out, rf'bag size \(no cameras\): {NUM} MB per 1,000 steps')
    _figures(out, rf'bag size \(cameras\): {NUM} MB per 1,000 steps')


@pytest.mark.ros
def test_bench_encoder_on_a_recorded_image_set(tmp_path):
    """``--data <set.npz>`` (the README's command): the pairs of an image set, not synthetic;
    ``--node-pairs``: the same pairs through the encoder_node process in lock-step."""
    from uav_encoder.dataset import ImageSet
    rng = np.random.default_rng(0)
    n = 8
    images = rng.integers(0, 255, size=(2, n, 64, 64, 3), dtype=np.uint8)
    path = ImageSet(front=images[0], floor=images[1], scenario=np.array(['SC2'] * n),
                    position=np.zeros((n, 3)), orientation=np.tile([0, 0, 0, 1.0], (n, 1)),
                    stamp_ns=np.arange(n, dtype=np.int64), episode=np.zeros(n, np.int64)
                    ).save(tmp_path / 'set.npz')
    out = _bench('bench_encoder.py', '--data', str(path), '--calls', '30', '--seconds', '0.3',
                 '--node-pairs', '20')
    assert f'{n} pairs of {path}' in out
    _figures(out, rf'encoder_node, lock-step, 20 pairs: CPU {NUM} ms per pair, round trip '
                  rf'p50 {NUM} ms, p99 {NUM} ms \((\d+) pairs/s\)')
    for name in ('naive baseline', 'PairEncoder, default layout', 'PairEncoder'):
        _figures(out, rf'\n{name} *: mean {NUM} ms, p50 {NUM} ms, p99 {NUM} ms, (\d+) pairs/s')
    _figures(out, rf'speed-up PairEncoder / baseline: {NUM}x; channels-last / default layout '
                  rf'time: {NUM}')
    _figures(out, rf'online off: {NUM} codes/s')
    _figures(out, rf'code rate with / without online training: {NUM}')


@pytest.mark.ros
def test_bench_agent_prints_updates_training_ratio_and_the_checkpoint_last():
    out = _bench('bench_agent.py', '--seconds', '1')
    for preset in ('fast', 'main', 'thesis'):
        _figures(out, rf'SAC updates/s, batch +\d+ \({preset}:[^\n]*\): +{NUM}')
    _figures(out, rf'stepping only, steps/s: +in-process +{NUM} \| graph +{NUM} \| ratio {NUM}')
    _figures(out, rf'training \(main\), steps/s: +in-process +{NUM} \| graph +{NUM} \| ratio '
                  rf'{NUM} \(target >= 0.9\)')
    _figures(out, rf'graph, spin thread[^\n]*stepping +{NUM} \| training +{NUM}')
    last = out.strip().splitlines()[-1]
    assert last.startswith('trainer checkpoint, 150,000 transitions: '), last   # printed last
    only = _bench('bench_agent.py', '--checkpoint-only')
    assert only.strip().splitlines()[-1].startswith('trainer checkpoint, 150,000 transitions')
    assert 'SAC updates/s' not in only
    _figures(only, rf'{NUM} MB, save {NUM}-{NUM} s \(3 saves')


@pytest.mark.ros
def test_bench_agent_fleet_and_stages_tables():
    out = _bench('bench_agent.py', '--fleet', '--vehicles', '1', '2', '--utd', '1', '0',
                 '--seconds', '1.5')
    rows = re.findall(r'\n\| (\d) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \| (\d+) % \| (\d+) % \|',
                      out)
    assert [(r[0], r[1]) for r in rows] == [('1', '1'), ('1', '0'), ('2', '1'), ('2', '0')], out
    for vehicles, utd, steps, updates, trainer, sim in rows:
        assert float(steps) > 0 and int(trainer) > 0 and int(sim) > 0, rows
        assert (float(updates) > 0) == (utd == '1'), rows      # stepping only: no update
    out = _bench('bench_agent.py', '--stages', 'SC2', '--seconds', '4')
    m = re.search(r'\n\| SC2 \| sim \(rangers, 2 cameras\) \+ encoder node \+ recorder \| '
                  rf'{NUM} \| (\d+) in [\d.]+ s \| {NUM} \| {NUM} / {NUM} / {NUM} / {NUM} '
                  rf'\({NUM}; (\d+)\) \|', out)
    assert m, out[-3000:]
    values = [float(v) for v in m.groups()]
    assert all(v > 0 for v in values), values          # the encoder node's CPU among them
    parts, total = values[3:7], values[7]
    assert sum(parts) == pytest.approx(total, abs=0.15), values


@pytest.mark.ros
@pytest.mark.timeout(900)
def test_make_bench_runs_every_bench_script_to_the_end():
    """``make bench`` (the README: "runs all"): every ``scripts/bench_*.py`` is in its loop,
    and the whole target, default settings, exits 0 with each script's closing figure."""
    dry = subprocess.run(['make', '-s', '-n', 'bench'], cwd=ROOT, capture_output=True,
                         text=True, timeout=60).stdout
    looped = set(re.search(r'for b in ([\w ]+); do', dry).group(1).split())
    assert looped == {p.stem[len('bench_'):] for p in (ROOT / 'scripts').glob('bench_*.py')}
    res = subprocess.run(['make', '-s', 'bench'], cwd=ROOT, capture_output=True, text=True,
                         timeout=850)
    out = res.stdout
    assert res.returncode == 0, (out + res.stderr)[-3000:]
    for closing in (rf'\nSC2 rangers \+ cameras +raw +{NUM} ',            # bench_sim
                    rf'\nbag size \(cameras\): {NUM} MB per 1,000 steps',    # bench_bag
                    rf'code rate with / without online training: {NUM}',    # bench_encoder
                    rf'trainer checkpoint, 150,000 transitions: {NUM} MB'):  # bench_agent
        _figures(out, closing)
