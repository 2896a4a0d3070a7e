#!/usr/bin/env python3
"""Benchmark of uav_sim: core control steps/s, per-sensor cost, lock-step steps/s via sim_node.

Usage (after ``source env.sh``)::

    python scripts/bench_sim.py                # everything, ~1-2 min on 2 cores
    python scripts/bench_sim.py --seconds 0.5 --no-node

Core: ``World.step`` at 240 Hz physics / 20 Hz control with hover PWM plus noise, a reset every
250 steps (episode horizon), for SC0..SC3 with sensors off / rangers / rangers + cameras.
Sensors: direct timing of one ranger read (10 cones) and one camera render, per scenario.
Node: ``sim_node`` in its own process and a minimal lock-step client here (subscribes to every
step topic, rebuilds the StepState with ``uav_common.lockstep``, answers with a command), once
with message subscriptions (``StepCollector``, the baseline) and once raw (``RawStepCollector``
on CDR bytes, command sent as bytes); ratios are to the message client of the same case.
"""
import argparse
import os
from pathlib import Path
import random
import subprocess
import sys
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _core(scenario, rangers, cameras, seconds):
    from uav_sim.world import World, WorldConfig
    world = World(WorldConfig(scenario=scenario, rangers=rangers, cameras=cameras), seed=0)
    rng = np.random.default_rng(0)
    hover = world.airframe.hover_pwm()
    noise = rng.normal(0.0, 0.5, (256, 4))
    world.reset()
    steps, t0, c0 = 0, time.perf_counter(), time.process_time()
    while True:
        for k in range(50):
            state = world.step(hover + noise[(steps + k) % 256])
            if state.step >= 250:
                world.reset()
        steps += 50
        elapsed = time.perf_counter() - t0
        if elapsed > seconds:
            break
    cpu = time.process_time() - c0
    world.close()
    return steps / elapsed, steps / cpu


def _sensor_costs(scenario, n):
    from uav_sim.world import StartState, World, WorldConfig
    world = World(WorldConfig(scenario=scenario, rangers=True, cameras=True), seed=0)
    world.reset(start=StartState(position=[0.3, 0.2, 1.5]))
    import pybullet as pb
    cid = world.client_id
    pos, quat = pb.getBasePositionAndOrientation(world._body, physicsClientId=cid)
    pos = np.array(pos)
    rot = np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
    clock = time.process_time          # CPU time of this process: robust to a loaded machine

    def cost(fn, count):
        t0 = clock()
        for _ in range(count):
            fn()
        return (clock() - t0) / count * 1e6

    front, floor = world.cameras
    out = {
        'rangers (10 x 16 rays)': cost(lambda: world.rangers.read(pos, rot), n),
        'front camera': cost(lambda: front.render(pos, rot), max(n // 10, 5)),
        'floor camera': cost(lambda: floor.render(pos, rot), max(n // 10, 5)),
        'contacts (per substep)': cost(
            lambda: pb.getContactPoints(bodyA=world._body, physicsClientId=cid), n),
        'physics substep': cost(lambda: pb.stepSimulation(physicsClientId=cid), n),
    }
    world.close()
    return out


def _group_cpu(pgid):
    """CPU seconds (user + system) of every live process in process group ``pgid``."""
    total = 0
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat') as stream:
                fields = stream.read().rsplit(')', 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid:          # fields after the name: state ppid pgrp ...
            total += int(fields[11]) + int(fields[12])
    return total / os.sysconf('SC_CLK_TCK')


def _node(scenario, cameras, seconds, raw=False):
    """Lock-step steps/s of sim_node with a minimal client in this process (``raw``: CDR)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from geometry_msgs.msg import PointStamped, PoseStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Image, Imu
    from uav_msgs.msg import MotorCommand, RangeArray, VehicleStatus
    from uav_msgs.srv import ResetEpisode

    from uav_common import qos, topics
    from uav_common.convert import fill_command, fill_reset_request
    from uav_common.cdr import command_bytes
    from uav_common.lockstep import RawStepCollector, required_topics, StepCollector
    from uav_common.process import die_with_parent

    ns = 'bench'
    proc = subprocess.Popen(
        ['ros2', 'run', 'uav_sim', 'sim_node', '--ros-args', '-r', f'__ns:=/{ns}',
         '-p', f'scenario:={scenario}', '-p', f'cameras:={str(cameras).lower()}',
         '-p', 'seed:=0', '--log-level', 'warn'],
        stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True,
        preexec_fn=die_with_parent)
    rclpy.init()
    node = rclpy.create_node('bench_client')
    types = {topics.ODOM: Odometry, topics.POSE: PoseStamped, topics.IMU: Imu,
             topics.RANGE: RangeArray, topics.STATUS: VehicleStatus,
             topics.TARGET: PointStamped, topics.CAMERA_FRONT_IMAGE: Image,
             topics.CAMERA_FLOOR_IMAGE: Image}
    required = required_topics(images=cameras)
    collector = (RawStepCollector if raw else StepCollector)(required)
    pub = node.create_publisher(MotorCommand, topics.resolve(ns, topics.MOTOR_COMMAND),
                                qos.command_qos())
    cmd = MotorCommand()
    pwm = np.full(4, 9.0079, dtype=np.float32)
    count = [0]

    def on_msg(name, msg):
        state = collector.add(name, msg)
        if state is not None:
            count[0] += 1
            pub.publish(command_bytes(state.stamp_ns, pwm) if raw
                        else fill_command(cmd, state.stamp_ns, pwm))

    for name in required:
        node.create_subscription(types[name], topics.resolve(ns, name),
                                 lambda m, n=name: on_msg(n, m), qos.sensor_qos(qos.LOCKSTEP),
                                 raw=raw)
    client = node.create_client(ResetEpisode, topics.resolve(ns, topics.SRV_RESET))
    # ~1.5x the SingleThreadedExecutor's rate for a client with many subscriptions; always spun
    # with a finite timeout (rclpy 7.1.5: without one it busy-loops and serves nothing)
    try:
        from rclpy.experimental.events_executor import EventsExecutor
        executor = EventsExecutor()
    except ImportError:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        if not client.wait_for_service(timeout_sec=60.0):
            raise RuntimeError('sim_node did not come up (no sim/reset within 60 s)')
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() == 0 or any(
                node.count_publishers(topics.resolve(ns, n)) == 0 for n in required):
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise RuntimeError('sim_node topics did not match within 30 s')
        future = client.call_async(fill_reset_request(ResetEpisode.Request(), seed=0))
        while not future.done():
            executor.spin_once(timeout_sec=0.05)
        warm = time.monotonic() + 0.5
        while time.monotonic() < warm:
            executor.spin_once(timeout_sec=0.05)
        start_count, t0 = count[0], time.perf_counter()
        c0, s0 = time.process_time(), _group_cpu(proc.pid)
        while time.perf_counter() - t0 < seconds:
            executor.spin_once(timeout_sec=1.0)
        steps = count[0] - start_count
        cpu_client, cpu_sim = time.process_time() - c0, _group_cpu(proc.pid) - s0
        rate = (steps / (time.perf_counter() - t0), steps / (cpu_client + cpu_sim),
                cpu_sim / steps * 1e6, cpu_client / steps * 1e6)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
    return rate


def main():
    """Run the benchmark and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=2.0, help='time per core case [s]')
    parser.add_argument('--node-seconds', type=float, default=5.0,
                        help='time per lock-step node case [s]')
    parser.add_argument('--no-node', action='store_true', help='skip the node benchmark')
    args = parser.parse_args()
    # a private ROS domain so that the benchmark neither sees nor disturbs other graphs
    os.environ['ROS_DOMAIN_ID'] = str(random.randint(150, 230))
    if not args.no_node:
        from uav_common.dds_profile import require_profile
        require_profile('bench_sim')
    print(f'uav_sim benchmark: {os.cpu_count()} CPUs, physics 240 Hz, control 20 Hz, '
          f'ray_count 16, images 64x64 (ER_TINY_RENDERER)')
    load = os.getloadavg()[0]
    print(f'load average {load:.1f} on {os.cpu_count()} CPUs: "wall" is what this run got, '
          f'"cpu" = steps per CPU second (what an idle core would give)')
    print('\ncore World.step, control steps/s wall / cpu (x real time = /20)')
    print(f'{"scenario":<9}{"sensors off":>15}{"rangers":>15}{"rangers+cams":>15}'
          f'{"ratio to SC0 off (cpu)":>26}')
    base = None
    for scenario in ('SC0', 'SC1', 'SC2', 'SC3'):
        row = [_core(scenario, False, False, args.seconds),
               _core(scenario, True, False, args.seconds),
               _core(scenario, True, True, args.seconds)]
        base = base or row[0][1]
        ratios = ' '.join(f'{cpu / base:.2f}' for _, cpu in row)
        print(f'{scenario:<9}' + ''.join(f'{f"{w:.0f} / {c:.0f}":>15}' for w, c in row)
              + f'{ratios:>26}')
    print(f'(baseline: SC0 sensors off = {base:.0f} steps per CPU second)')
    print('\nper-sensor cost [us of CPU per call]')
    costs = {s: _sensor_costs(s, 400) for s in ('SC0', 'SC2', 'SC3')}
    print(f'{"sensor":<26}' + ''.join(f'{s:>10}' for s in costs))
    for key in costs['SC0']:
        print(f'{key:<26}' + ''.join(f'{costs[s][key]:>10.1f}' for s in costs))
    if not args.no_node:
        print('\nlock-step through sim_node (separate process) + minimal client')
        print(f'{"case":<24}{"client":<9}{"steps/s wall":>14}{"per CPU s":>11}'
              f'{"sim us/step":>13}{"client us/step":>16}{"ratio (cpu)":>13}')
        for scenario, cameras in (('SC0', False), ('SC2', True)):
            label = f'{scenario} rangers' + (' + cameras' if cameras else '')
            base = None
            for raw in (False, True):
                wall, cpu, sim_us, client_us = _node(scenario, cameras, args.node_seconds, raw)
                base = base or cpu
                print(f'{label:<24}{"raw" if raw else "messages":<9}{wall:>14.0f}{cpu:>11.0f}'
                      f'{sim_us:>13.0f}{client_us:>16.0f}{cpu / base:>13.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
