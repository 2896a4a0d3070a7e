"""Plots, report and the evaluate command; the bag path gives the in-process metrics."""
import json
import sys

import numpy as np
import pytest

from uav_agent.evaluation import metrics as M
from uav_agent.evaluation import plots, protocol as P, report
from uav_agent.loop import start_state
from uav_agent.task import TaskConfig
from uav_sim.airframe import load_airframe


@pytest.fixture(scope='module')
def flown():
    from uav_sim.world import World, WorldConfig
    world = World(WorldConfig(scenario='SC0', rangers=False))
    specs = P.build_protocol(P.ProtocolConfig(limit=3))
    trajs = P.run_in_process(P.PidPolicy(load_airframe('thesis'), world.dt), specs, world)
    world.close()
    return trajs


def _is_png(path):
    with open(path, 'rb') as f:
        head = f.read(8)
    return head == b'\x89PNG\r\n\x1a\n'


def test_plots_are_png_and_not_blank(tmp_path, flown):
    import matplotlib.image as mpimg
    from uav_sim.scene import load_scene
    scene = load_scene('SC2')
    paths = [plots.plot_returns([1.0, 5.0, 3.0, 300.0], tmp_path / 'r.png',
                                breakpoints=[(2, 'SC1')]),
             plots.plot_paths(flown, tmp_path / 'p.png', scene=scene, arena=scene.flight_limit),
             plots.plot_final_state(flown[0], tmp_path / 'f.png'),
             plots.plot_angular_velocity(flown[0], tmp_path / 'a.png'),
             plots.plot_distance(flown, tmp_path / 'd.png')]
    for path in paths:
        assert _is_png(path)
        img = mpimg.imread(path)
        assert img.shape[0] > 200 and img.shape[1] > 300
        # more than a blank canvas: many distinct colours
        assert len(np.unique(img.reshape(-1, img.shape[-1])[:, :3], axis=0)) > 50
    with pytest.raises(ValueError, match='at least one'):
        plots.plot_returns([], tmp_path / 'e.png')


def test_report_lists_every_metric(tmp_path, flown):
    per, summary = M.evaluate_episodes(flown)
    figs, rep = report.make_figures(flown, per, tmp_path, name='PID')
    path = report.write_report(tmp_path, summary, per, flown, {'policy': 'PID', 'scenario':
                                                               'SC0'}, figs, rep)
    text = open(path, encoding='utf-8').read()
    for key in list(M.EPISODE_METRICS) + list(M.RATE_METRICS):
        assert f'| {key} |' in text, key
    for col in ('Mean Reward', 'Sum Reward', 'Best Path', 'Traveled Path', '% Efficiency'):
        assert col in text
    for fig in figs.values():
        assert f'({fig.split("/")[-1]})' in text
    data = json.loads((tmp_path / 'metrics.json').read_text())
    assert len(data['episodes']) == 3
    assert data['summary']['mean']['episode_return'] == pytest.approx(
        summary.mean['episode_return'])
    assert len((tmp_path / 'episodes.csv').read_text().splitlines()) == 4


def test_evaluate_command_end_to_end(tmp_path, capsys):
    from uav_agent.evaluation.cli import main
    rc = main(['--policy', 'pid', '--scenario', 'SC0', '--out', str(tmp_path), '--limit', '2'])
    assert rc == 0
    assert 'survival 100.0 %' in capsys.readouterr().out
    for name in ('report.md', 'metrics.json', 'eval_paths.png', 'eval_returns.png',
                 'eval_final_state.png', 'eval_angular_velocity.png'):
        assert (tmp_path / name).stat().st_size > 0


def test_evaluate_command_rejects_bad_input(tmp_path, capsys):
    from uav_agent.evaluation.cli import main
    assert main(['--policy', str(tmp_path / 'missing.pt'), '--out', str(tmp_path),
                 '--limit', '1']) == 2
    assert 'missing.pt' in capsys.readouterr().err
    assert main(['--scenario', 'SC1', '--episodes', '0', '--out', str(tmp_path)]) == 2
    assert 'sampled > 0' in capsys.readouterr().err
    assert main(['--bag', str(tmp_path / 'nope.mcap'), '--out', str(tmp_path)]) == 2


def test_bag_gives_the_same_metrics_as_in_process(tmp_path, flown):
    """Write the flights as the recorder would (CDR, MCAP), rebuild them from the bag."""
    from rclpy.serialization import serialize_message
    from uav_common import convert, topics
    from uav_bag.writer import BagWriter
    from uav_msgs.msg import MotorCommand
    from uav_sim.world import World, WorldConfig

    world = World(WorldConfig(scenario='SC0', rangers=False))
    specs = P.build_protocol(P.ProtocolConfig(limit=3))
    policy = P.PidPolicy(load_airframe('thesis'), world.dt)
    writer = BagWriter(str(tmp_path / 'bag'), 'eval')
    msgs = convert.StepMessages(0.5, 3.0)
    handles = {}
    for name, msg in msgs.items():
        handles[name] = writer.add_topic(topics.resolve('uav', name),
                                         type(msg).__module__.split('.')[0] + '/msg/'
                                         + type(msg).__name__)
    cmd_handle = writer.add_topic(topics.resolve('uav', topics.MOTOR_COMMAND),
                                  'uav_msgs/msg/MotorCommand')
    cmd = MotorCommand()
    task = TaskConfig()
    for spec in specs:
        state = world.reset(seed=spec.seed, start=start_state(spec.start))
        policy.reset(state)
        for k in range(task.max_steps + 1):
            msgs.fill(state)
            for name, msg in msgs.items():
                writer.write(handles[name], serialize_message(msg), state.stamp_ns)
            if k == task.max_steps:
                break
            pwm = policy.act(state).copy()
            convert.fill_command(cmd, state.stamp_ns, pwm)
            writer.write(cmd_handle, serialize_message(cmd), state.stamp_ns + 1)
            state = world.step(pwm)
    writer.close()
    world.close()
    from_bag = P.trajectories_from_bag(str(tmp_path / 'bag'))
    assert len(from_bag) == len(flown) == 3
    for a, b in zip(from_bag, flown):
        ma, mb = M.episode_metrics(a), M.episode_metrics(b)
        for key in M.EPISODE_METRICS:
            assert ma[key] == pytest.approx(mb[key], rel=1e-6, abs=1e-9, nan_ok=True), key
    assert 'rclpy' in sys.modules  # this test serialised with rclpy; the reader did not need it
    # the same bag through the command (README: "and from a recorded bag (--bag)")
    from uav_agent.evaluation.cli import main
    assert main(['--bag', str(tmp_path / 'bag'), '--out', str(tmp_path / 'out')]) == 0
    data = json.loads((tmp_path / 'out' / 'metrics.json').read_text())
    assert len(data['episodes']) == 3
    per, summary = M.evaluate_episodes(flown)
    assert data['summary']['mean']['mean_distance'] == pytest.approx(
        summary.mean['mean_distance'], rel=1e-6)
    assert 'bag ' in (tmp_path / 'out' / 'report.md').read_text()


def test_arena_limit_on_ends_the_sc0_corners_that_leave_it(tmp_path, capsys):
    """``evaluate --arena-limit on`` (README, PID baseline: 93.5 % of the 216 corners): the
    PID leaves the flight limit from corner 154 (the 6th of ``--limit 8``'s spread), which
    counts only with the limit on (SC0's default, ``auto``, is off)."""
    from uav_agent.evaluation.cli import main
    for limit, survival in (('auto', '100.0 %'), ('on', '87.5 %')):
        out = tmp_path / limit
        assert main(['--policy', 'pid', '--scenario', 'SC0', '--out', str(out), '--limit',
                     '8', '--arena-limit', limit]) == 0
        assert f'survival {survival}' in capsys.readouterr().out
    ends = [e['end_reason'] for e in
            json.loads((tmp_path / 'on' / 'metrics.json').read_text())['episodes']]
    assert ends.count('outside_arena') == 1 and ends[5] == 'outside_arena', ends


def test_graph_eval_primes_the_image_chain_by_resetting_until_a_step_completes():
    """``evaluate --graph`` of an image stage: a first reset whose codes are lost (the sim's
    image writers not yet matched to the encoder) is retried with a short timeout, which is
    then restored; five lost in a row are an error naming it."""
    from uav_agent.errors import ObservationTimeout
    from uav_agent.ros.graph_eval import _prime

    class Stepper:
        reset_timeout_s = 30.0

        def __init__(self, lost):
            self.lost, self.calls = lost, []

        def reset(self, seed=None):
            self.calls.append(self.reset_timeout_s)
            if len(self.calls) <= self.lost:
                raise ObservationTimeout('codes lost', ('encoder/codes',))

    st = Stepper(lost=2)
    _prime(st)
    assert st.calls == [3.0, 3.0, 3.0] and st.reset_timeout_s == 30.0
    st = Stepper(lost=5)
    with pytest.raises(ObservationTimeout, match='codes lost'):
        _prime(st)
    assert len(st.calls) == 5 and st.reset_timeout_s == 30.0
