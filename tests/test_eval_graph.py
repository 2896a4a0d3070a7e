"""Evaluation through the ROS graph equals the in-process evaluation; the PID policy node."""
import csv
import sys

import numpy as np
import pytest

from conftest import ROOT, spin_until


def _episodes(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.mark.ros
def test_graph_evaluation_matches_in_process(tmp_path):
    import subprocess
    base = [sys.executable, '-m', 'uav_agent.evaluation.cli', '--policy', 'pid',
            '--scenario', 'SC0', '--limit', '3', '--prefix', 'e_']
    for name, extra in (('graph', ['--graph']), ('inproc', [])):
        res = subprocess.run(base + ['--out', str(tmp_path / name)] + extra, capture_output=True,
                             text=True, timeout=240)
        assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    graph = _episodes(tmp_path / 'graph' / 'episodes.csv')
    inproc = _episodes(tmp_path / 'inproc' / 'episodes.csv')
    assert [r['label'] for r in graph] == [r['label'] for r in inproc] and len(graph) == 3
    for g, i in zip(graph, inproc):
        assert g['end_reason'] == i['end_reason'] and g['steps'] == i['steps']
        for key in ('episode_return', 'mean_distance', 'final_error', 'travelled_path'):
            # the start attitude crosses the graph as a quaternion: equal to ~1e-9
            assert float(g[key]) == pytest.approx(float(i[key]), rel=1e-6, abs=1e-9), key
    assert 'ROS graph' in (tmp_path / 'graph' / 'report.md').read_text()


@pytest.mark.ros
def test_graph_evaluation_of_an_image_stage_runs_the_encoder_node_and_matches(tmp_path):
    """``evaluate --graph`` of an actor that reads the image codes (the packaged ``sc2t``, SC2):
    the graph is config/graph_sc2.yaml's sim with both cameras and its encoder node in
    lock-step, and each episode ends as in-process with the encoder in the loop, to the last
    digit (the same renders, the same checkpoint, one torch thread)."""
    import subprocess
    base = [sys.executable, '-m', 'uav_agent.evaluation.cli', '--policy', 'sc2t',
            '--scenario', 'SC2', '--episodes', '2', '--prefix', 'e_']
    outs = {}
    for name, extra in (('graph', ['--graph']), ('inproc', [])):
        res = subprocess.run(base + ['--out', str(tmp_path / name)] + extra, capture_output=True,
                             text=True, timeout=240)
        outs[name] = res.stdout + res.stderr
        assert res.returncode == 0, outs[name][-3000:]
    assert '[launch] started encoder' in outs['graph'] and 'pairs encoded' in outs['graph']
    graph = _episodes(tmp_path / 'graph' / 'episodes.csv')
    inproc = _episodes(tmp_path / 'inproc' / 'episodes.csv')
    assert len(graph) == len(inproc) == 2
    for g, i in zip(graph, inproc):
        assert g['end_reason'] == i['end_reason'] and g['steps'] == i['steps']
        for key in ('episode_return', 'mean_distance', 'final_error', 'travelled_path'):
            assert float(g[key]) == pytest.approx(float(i[key]), rel=1e-6, abs=1e-9), key
    assert 'ROS graph (sim_node + encoder_node in lock-step)' in (
        tmp_path / 'graph' / 'report.md').read_text()


@pytest.mark.ros
def test_pid_node_flies_lockstep_episodes_and_reports_them(spawn, ros_node):
    from uav_msgs.msg import EpisodeReport
    from uav_common import qos
    sim = spawn([ROOT / 'install/uav_sim/lib/uav_sim/sim_node', '--ros-args', '-r',
                 '__ns:=/uav', '-p', 'mode:=lockstep', '-p', 'rangers:=false'])
    sim.wait_line('sim ready', timeout=60)
    node = ros_node('report_listener')
    reports = []
    node.create_subscription(EpisodeReport, '/uav/agent/episode', reports.append,
                             qos.report_qos())
    pid = spawn([ROOT / 'install/uav_agent/lib/uav_agent/pid', '--ros-args', '-r',
                 '__ns:=/uav', '-p', 'episodes:=2'])
    assert spin_until(node, lambda: len(reports) >= 2, 120), pid.output[-3000:]
    assert pid.wait(timeout=30) == 0
    for rep in reports[:2]:
        assert rep.steps == 250 and rep.truncated and not rep.terminated
        assert rep.end_reason == EpisodeReport.END_TIME_LIMIT
        assert 0.0 < rep.mean_distance < 1.0 and rep.episode_return > 150
        assert np.isfinite(rep.travelled_path) and rep.travelled_path > 0
