#!/usr/bin/env python3
"""Agent benchmark: SAC updates/s, training steps/s in-process and through the ROS graph.

Prints, from one run on this machine (torch on 1 thread, as the trainer runs):
  - SAC updates/s at batch 256 (``fast`` preset networks), of the main job's learner
    (``config/trainer_sc0.yaml``'s ``sac`` section: layer-normalised critics, mirror
    augmentation) and at batch 4000 (``thesis`` preset: Table 4.2 networks and batch);
  - in-process training steps/s (World + Task + SAC, one update per step, the main job's
    learner);
  - graph training steps/s (sim_node process, lock-step over DDS, the trainer's GraphStepper,
    learning overlapped with the sim's step) and the ratio graph / in-process (target >= 0.9);
  - the same two without learning (the pure stepping cost of each path);
  - the trainer checkpoint: save time and size with 150,000 transitions in the replay (the cost
    of ``trainer.checkpoint_every_s``); ``--checkpoint-only`` prints this figure alone.

``--fleet``: instead, N vehicles into one learner through the graph (N sim processes in
namespaces uav0.., the trainer's GraphSteppers and FleetRunner, the main job's learner) for
N = 1, 2, 4 at update-to-data ratios 1, 0.25 and 0 (stepping only): env steps/s (all vehicles),
updates/s, the trainer's CPU and each sim's CPU [% of one core].

``--stages SC0 SC1 SC2 SC3``: instead, each stage's real training run through its own graph
(``ros2 run uav_agent trainer`` with ``config/trainer_<stage>.yaml``: its sim with rangers and,
in SC2, both cameras, the encoder node in lock-step in SC2, the recorder writing every topic),
timed for ``--seconds`` after a warm-up of the same length: training steps/s from the trainer's
own progress lines (the stage's learner with its full update: the critics' warm-up of the
stage configs is skipped; no checks in the window), and the CPU each process of the graph spent
per step over the same window (Linux /proc): their sum bounds the rate the machine's cores can
give, however well the processes overlap.

Usage: ``source env.sh && python scripts/bench_agent.py [--seconds 10]
[--checkpoint-only | --fleet [--vehicles 1 2 4] [--utd 1 0.25 0] | --stages SC0 SC2]``.
Must run where DDS is confined to loopback (env.sh sets the profile).
"""
import argparse
import os
import re
from pathlib import Path
import subprocess
import sys
import threading
import time

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


MAIN_CONFIG = ROOT / 'config' / 'trainer_sc0.yaml'


def _main_sac():
    from uav_agent.config import load_agent_config
    return load_agent_config(MAIN_CONFIG).sac


def bench_updates(preset_name, seconds):
    import dataclasses

    from uav_agent.replay import ReplayBuffer
    from uav_agent.sac import preset, SAC
    from uav_agent.symmetry import MirrorAugmenter
    if preset_name == 'main':
        c = dataclasses.replace(_main_sac(), buffer_size=20_000)
    else:
        c = preset(preset_name, buffer_size=20_000)
    gen = torch.Generator().manual_seed(0)
    sac = SAC(c, 54, 4, gen)
    augment = MirrorAugmenter(gen) if c.augment_mirror else (lambda batch: batch)
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(20_000, 54, 4, np.random.default_rng(0))
    for _ in range(max(c.batch_size, 5000)):
        buf.add(rng.normal(size=54), rng.uniform(-1, 1, 4), rng.normal(), rng.normal(size=54),
                False, False)
    for _ in range(3):
        sac.update(augment(buf.sample(c.batch_size)))
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        sac.update(augment(buf.sample(c.batch_size)))
        n += 1
    return n / (time.perf_counter() - t0), c


def _config(learn):
    import dataclasses

    from uav_agent.config import agent_config_from_dict
    cfg = agent_config_from_dict({'seed': 0})
    return dataclasses.replace(cfg, sac=dataclasses.replace(
        _main_sac(), learning_starts=300, updates_per_step=float(learn)))


def bench_steps(stepper, learn, seconds, warmup=600, fleet=False):
    """Training steps/s of one stepper (``fleet``: a list, all vehicles' transitions/s).

    ``learn``: a bool (one update per step or none) or an update-to-data ratio. With
    ``fleet`` returns (steps/s, updates/s, trainer CPU seconds per wall second).
    """
    from uav_agent.learner import Learner, make_task
    from uav_agent.loop import EpisodeRunner, FleetRunner, vehicle_seed
    cfg = _config(learn)
    learner = Learner(cfg)
    steppers = stepper if fleet else [stepper]
    runners = [EpisodeRunner(learner, st, make_task(cfg, learner.pwm_map),
                             seed=vehicle_seed(0, k), vehicle=k) for k, st in enumerate(steppers)]
    runner = FleetRunner(runners) if fleet else runners[0]
    for _ in range(max(1, warmup // len(steppers))):
        runner.step()
    steps0, updates0 = learner.env_steps, learner.sac.updates
    cpu0, t0 = time.process_time(), time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        runner.step()
    wall = time.perf_counter() - t0
    rate = (learner.env_steps - steps0) / wall
    if not fleet:
        return rate
    return rate, (learner.sac.updates - updates0) / wall, (time.process_time() - cpu0) / wall


def _cpu_s(pid):
    """User + system CPU seconds of process ``pid`` so far (Linux /proc)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def bench_fleet(vehicle_counts, ratios, seconds):
    """Print the N vehicles x update-to-data ratio table (see the module doc)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from uav_agent.loop import vehicle_seed
    from uav_agent.ros.contract import required_topics
    from uav_agent.ros.graph import GraphStepper
    from uav_common import topics
    from uav_common.process import die_with_parent
    sim_exe = ROOT / 'install/uav_sim/lib/uav_sim/sim_node'
    print('| vehicles | updates per transition | env steps/s (all) | updates/s | trainer CPU '
          '| CPU per sim |')
    print('|---|---|---|---|---|---|')
    rclpy.init()
    try:
        for n in vehicle_counts:
            names = [f'bench{k}' for k in range(n)]
            sims = []
            for k, ns in enumerate(names):
                remaps = [a for src, dst in topics.fleet_remaps(ns) for a in
                          ('-r', f'{src}:={dst}')]
                sims.append(subprocess.Popen(
                    [str(sim_exe), '--ros-args', '-r', f'__ns:=/{ns}', *remaps, '-p',
                     'rangers:=false', '-p', f'seed:={vehicle_seed(0, k)}'],
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                    start_new_session=True, preexec_fn=die_with_parent))
            node = rclpy.create_node(f'bench_fleet{n}', namespace='/bench')
            ex = SingleThreadedExecutor()
            ex.add_node(node)
            try:
                steppers = [GraphStepper(node, ex, required_topics('SC0'), timeout_s=10.0,
                                         namespace=ns) for ns in names]
                if not all(st.wait_for_sim(60.0) for st in steppers):
                    sys.exit('bench_agent: a sim_node did not come up within 60 s')
                for utd in ratios:
                    cpu0 = [_cpu_s(p.pid) for p in sims]
                    t0 = time.perf_counter()
                    rate, updates, trainer_cpu = bench_steps(steppers, utd, seconds, fleet=True)
                    wall = time.perf_counter() - t0      # warm-up included, as in cpu0
                    sim_cpu = [(_cpu_s(p.pid) - c) / wall for p, c in zip(sims, cpu0)]
                    print(f'| {n} | {utd:g} | {rate:.1f} | {updates:.1f} | '
                          f'{100 * trainer_cpu:.0f} % | '
                          f'{100 * sum(sim_cpu) / len(sim_cpu):.0f} % |', flush=True)
            finally:
                ex.remove_node(node)
                node.destroy_node()
                for p in sims:
                    p.send_signal(2)
                for p in sims:
                    try:
                        p.wait(10)
                    except subprocess.TimeoutExpired:
                        p.kill()
    finally:
        rclpy.shutdown()


_PYTHON = re.compile(r'python[0-9.]*')
"""An interpreter's name (python, python3, python3.11): the script after it names the process."""


def _descendants(root):
    """{pid: executable name} of ``root`` and every process below it (Linux /proc)."""
    parents, names = {}, {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text()
            argv = (entry / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        parents[int(entry.name)] = int(stat.rsplit(')', 1)[1].split()[1])
        exe = [a for a in argv[:2] if a and not _PYTHON.fullmatch(Path(a.decode(
            errors='replace')).name)]
        names[int(entry.name)] = Path((exe or argv)[0].decode(errors='replace')).name
    out, frontier = {root: names.get(root, '?')}, [root]
    while frontier:
        frontier = [pid for pid, ppid in parents.items() if ppid in frontier and pid not in out]
        out.update({pid: names[pid] for pid in frontier})
    return out


def _tree_cpu(root):
    """{executable name: CPU seconds} summed over ``root``'s process tree (gone ones skipped)."""
    cpu = {}
    for pid, name in _descendants(root).items():
        try:
            cpu[name] = cpu.get(name, 0.0) + _cpu_s(pid)
        except OSError:
            pass
    return cpu


def bench_stage(stage, seconds):
    """Training steps/s of ``stage``'s own run through its graph (see the module doc).

    Returns (steps/s, steps counted, seconds counted, MB of bag written, {process: CPU ms per
    step over the same window}): the CPU of the trainer's process tree (trainer, launcher,
    sim_node, encoder_node, recorder) is read at the progress lines that open and close the
    window.
    """
    import tempfile

    import yaml
    line_re = re.compile(r'steps (\d+) \| .*? wall (\d+) s')
    with tempfile.TemporaryDirectory() as tmp:
        data = yaml.safe_load((ROOT / 'config' / f'trainer_{stage.lower()}.yaml').read_text())
        data['trainer'].update(previous_check=0.0, eval_every_steps=0, final_eval_starts=0,
                               final_continuous_starts=0, checkpoint_every_s=3600.0,
                               total_steps=0, time_budget_s=2 * seconds, log_every_s=2.0)
        if 'sac' in data:   # the full update (actor too), not the critics' warm-up
            data['sac']['actor_delay_updates'] = 0
        cfg = Path(tmp) / 'trainer.yaml'
        cfg.write_text(yaml.safe_dump(data))
        proc = subprocess.Popen(
            [str(ROOT / 'scripts/bin/ros2'), 'run', 'uav_agent', 'trainer', '--ros-args',
             '-p', f'config:={cfg}', '-p', f'run_dir:={tmp}/runs', '-p', 'run_name:=bench',
             '-p', f'bag_dir:={tmp}/bags'],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        lines, window = [], []      # window: (steps, wall, CPU by process) at progress lines
        watchdog = threading.Timer(4 * seconds + 300, proc.kill)   # a hung trainer ends it
        watchdog.start()
        try:
            for line in proc.stdout:
                lines.append(line)
                m = line_re.search(line)
                if m and float(m.group(2)) >= seconds:
                    window.append((int(m.group(1)), float(m.group(2)), _tree_cpu(proc.pid)))
            proc.wait()
        finally:
            watchdog.cancel()
            if proc.poll() is None:
                proc.kill()
        out = ''.join(lines)
        if proc.returncode != 0:
            sys.exit(f'bench_agent: the {stage} trainer failed (exit {proc.returncode}):\n'
                     f'{out[-3000:]}')
        bag_mb = sum(f.stat().st_size for f in Path(tmp, 'bags').rglob('*.mcap')) / 1e6
    if len(window) < 2:
        sys.exit(f'bench_agent: too few progress lines of the {stage} trainer:\n{out[-3000:]}')
    (n0, w0, c0), (n1, w1, c1) = window[0], window[-1]
    cpu = {name: 1e3 * (c1[name] - c0.get(name, 0.0)) / (n1 - n0) for name in c1}
    return (n1 - n0) / (w1 - w0), n1 - n0, w1 - w0, bag_mb, cpu


def bench_checkpoint(transitions=150_000, repeats=3):
    """Save the main job's trainer state with ``transitions`` in the replay; (s list, MB)."""
    import tempfile
    from uav_agent import checkpoint
    from uav_agent.config import load_agent_config
    from uav_agent.learner import Learner
    learner = Learner(load_agent_config(MAIN_CONFIG))
    rng = np.random.default_rng(0)
    obs = rng.normal(size=54).astype(np.float32)
    act = np.zeros(4, np.float32)
    for _ in range(transitions):
        learner.buffer.add(obs, act, 0.0, obs, False, False)
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, 'trainer.pt')
        for _ in range(repeats):
            t0 = time.perf_counter()
            checkpoint.save_trainer(path, learner)
            times.append(time.perf_counter() - t0)
        size = os.path.getsize(path) / 1e6
    return times, size


def _print_checkpoint():
    times, size = bench_checkpoint()
    print(f'trainer checkpoint, 150,000 transitions: {size:.1f} MB, save '
          f'{min(times):.2f}-{max(times):.2f} s ({len(times)} saves; at a 30 s period '
          f'{100 * max(times) / 30:.1f} % of the run at most)')


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0, help='per measurement [s]')
    parser.add_argument('--checkpoint-only', action='store_true',
                        help='print the checkpoint figure alone')
    parser.add_argument('--fleet', action='store_true',
                        help='N vehicles into one learner through the graph (table)')
    parser.add_argument('--vehicles', type=int, nargs='+', default=[1, 2, 4])
    parser.add_argument('--utd', type=float, nargs='+', default=[1.0, 0.25, 0.0],
                        help='update-to-data ratios of --fleet')
    parser.add_argument('--stages', nargs='+', choices=('SC0', 'SC1', 'SC2', 'SC3'),
                        help="each stage's training run through its own graph (steps/s)")
    args = parser.parse_args()
    if not args.checkpoint_only:
        from uav_common.dds_profile import require_profile
        require_profile('bench_agent')
    torch.set_num_threads(1)
    if args.stages:
        print(f'# bench_agent --stages on {os.cpu_count()} CPUs, torch {torch.__version__}, '
              f'{args.seconds:g} s counted after {args.seconds:g} s of warm-up per stage; '
              f'load average {os.getloadavg()[0]:.2f}')
        cores = os.cpu_count()
        print(f'| stage | graph | training steps/s | steps counted | bag MB | CPU ms per step: '
              f'trainer / sim / encoder / recorder (sum; {cores} cores give at most '
              f'{cores * 1000:,} / sum steps/s) |')
        print('|---|---|---|---|---|---|')
        graphs = {'SC0': 'sim + recorder', 'SC1': 'sim (rangers) + recorder',
                  'SC2': 'sim (rangers, 2 cameras) + encoder node + recorder',
                  'SC3': 'sim (rangers, people) + recorder'}
        names = ('trainer', 'sim_node', 'encoder_node', 'recorder')
        for stage in args.stages:
            rate, n, wall, mb, cpu = bench_stage(stage, args.seconds)
            parts = [cpu.get(name, 0.0) for name in names]
            total = sum(cpu.values())
            print(f'| {stage} | {graphs[stage]} | {rate:.1f} | {n} in {wall:.0f} s | '
                  f'{mb:.1f} | {" / ".join(f"{v:.1f}" for v in parts)} ({total:.1f}; '
                  f'{cores * 1000 / total:.0f}) |', flush=True)
        return
    if args.fleet:
        print(f'# bench_agent --fleet on {os.cpu_count()} CPUs, torch {torch.__version__}, '
              f'1 thread, {args.seconds:g} s per figure; load average '
              f'{os.getloadavg()[0]:.2f}')
        bench_fleet(args.vehicles, args.utd, args.seconds)
        return
    if args.checkpoint_only:
        _print_checkpoint()
        return
    s = args.seconds
    print(f'# bench_agent on {os.cpu_count()} CPUs, torch {torch.__version__}, 1 thread, '
          f'{s:g} s per figure; load average {os.getloadavg()[0]:.2f}')
    for name in ('fast', 'main', 'thesis'):
        rate, c = bench_updates(name, s)
        print(f'SAC updates/s, batch {c.batch_size:4d} ({name}: {c.variant}, policy '
              f'{c.policy_hidden}, critics {c.q_hidden}, layer norm {c.critic_layer_norm}, '
              f'mirror {c.augment_mirror}): {rate:8.1f}')

    from uav_agent.loop import WorldStepper
    from uav_agent.session import make_world
    world = make_world(_config(True), rangers=False)
    inproc = {learn: bench_steps(WorldStepper(world), learn, s) for learn in (False, True)}
    world.close()

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from uav_agent.ros.graph import GraphStepper
    from uav_agent.ros.contract import required_topics
    from uav_common.process import die_with_parent
    sim_exe = ROOT / 'install/uav_sim/lib/uav_sim/sim_node'
    sim = subprocess.Popen([str(sim_exe), '--ros-args', '-r', '__ns:=/bench', '-p',
                            'rangers:=false', '-p', 'seed:=0'], stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, start_new_session=True,
                           preexec_fn=die_with_parent)
    graph = {}
    background = {}
    try:
        rclpy.init()
        node = rclpy.create_node('bench_agent', namespace='/bench')
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        stepper = GraphStepper(node, ex, required_topics('SC0'), timeout_s=10.0)
        if not stepper.wait_for_sim(60.0):
            sys.exit('bench_agent: sim_node did not come up within 60 s')
        for learn in (False, True):
            graph[learn] = bench_steps(stepper, learn, s)
        bg = GraphStepper(node, ex, required_topics('SC0'), timeout_s=10.0, background=True)
        stepper.close()
        for sub in stepper._subs:
            node.destroy_subscription(sub)
        for learn in (False, True):
            background[learn] = bench_steps(bg, learn, s)
        bg.close()
        node.destroy_node()
        rclpy.shutdown()
    finally:
        sim.send_signal(2)
        try:
            sim.wait(10)
        except subprocess.TimeoutExpired:
            sim.kill()
    print(f'stepping only, steps/s:      in-process {inproc[False]:8.1f} | graph '
          f'{graph[False]:8.1f} | ratio {graph[False] / inproc[False]:.2f}')
    print(f'training (main), steps/s:    in-process {inproc[True]:8.1f} | graph '
          f'{graph[True]:8.1f} | ratio {graph[True] / inproc[True]:.2f} (target >= 0.9)')
    print(f'graph, spin thread (background_spin:=true): stepping {background[False]:8.1f} | '
          f'training {background[True]:8.1f} | training ratio '
          f'{background[True] / inproc[True]:.2f}')
    _print_checkpoint()


if __name__ == '__main__':
    main()
