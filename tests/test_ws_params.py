"""Every node refuses a parameter it does not declare (rclpy would ignore it silently): the
process exits with code 2 and one line naming it, before it does any work. The sim and the
recorder have their own tests (test_sim_node, test_bag_ros)."""
import pytest

from conftest import ROOT

NODES = {
    'trainer': ROOT / 'install/uav_agent/lib/uav_agent/trainer',
    'policy': ROOT / 'install/uav_agent/lib/uav_agent/policy',
    'pid': ROOT / 'install/uav_agent/lib/uav_agent/pid',
    'encoder': ROOT / 'install/uav_encoder/lib/uav_encoder/encoder_node',
    'contract_check': ROOT / 'install/uav_common/lib/uav_common/contract_check',
    'player': ROOT / 'install/uav_bag/lib/uav_bag/player',
}


@pytest.mark.ros
@pytest.mark.parametrize('name', sorted(NODES))
def test_node_exits_naming_an_unknown_parameter(spawn, name, tmp_path):
    # a typo of a real parameter: 'total_step' for the trainer's total_steps, etc.
    typo = {'trainer': 'total_step', 'policy': 'checkpiont', 'pid': 'episode',
            'encoder': 'code_sise', 'contract_check': 'duration', 'player': 'rat'}[name]
    proc = spawn([str(NODES[name]), '--ros-args', '-r', '__ns:=/typo', '-p', f'{typo}:=3'],
                 cwd=tmp_path)
    assert proc.wait(60) == 2, proc.output[-2000:]   # bad input: exit 2 (README)
    out = proc.output
    assert f"unknown parameters ['{typo}']" in out, out[-2000:]
    assert 'launched the graph' not in out     # refused before any work
    # one line naming it, no traceback (the README's "Bad input is one line and exit code 2")
    assert 'Traceback' not in out, out[-2000:]
    errors = [line for line in out.splitlines() if ': error: ' in line]
    assert len(errors) == 1 and typo in errors[0], out[-2000:]


@pytest.mark.ros
def test_a_typo_in_a_parameter_file_is_refused_and_other_nodes_entries_are_not(spawn, tmp_path):
    """Overrides from ``--params-file`` count too (read as rcl reads them: ``/**``, the node's
    own key, wildcards); a section for another node is not this node's business."""
    good = tmp_path / 'good.yaml'
    good.write_text('/**:\n  ros__parameters: {use_sim_time: false}\n'
                    '/typo/pid:\n  ros__parameters: {episodes: 0}\n'
                    '/typo/sim:\n  ros__parameters: {not_a_pid_parameter: 1}\n')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**/pid:\n  ros__parameters: {gains: {kp_pos_z: 1.0, kp_poss: 2.0}}\n')
    exe = str(NODES['pid'])
    proc = spawn([exe, '--ros-args', '-r', '__ns:=/typo', '--params-file', str(bad)],
                 cwd=tmp_path)
    assert proc.wait(60) != 0
    assert "unknown parameters ['gains.kp_poss']" in proc.output, proc.output[-2000:]
    ok = spawn([exe, '--ros-args', '-r', '__ns:=/typo', '--params-file', str(good), '-p',
                'mode:=realtime'], cwd=tmp_path)
    ok.wait_line('real-time: answering', timeout=60)
    assert 'unknown parameters' not in ok.output


#: long-lived nodes whose parameters are asked for over ROS: argv, extra arguments
DESCRIBED = {
    'sim': ([str(ROOT / 'install/uav_sim/lib/uav_sim/sim_node')], []),
    'encoder': ([str(NODES['encoder'])], []),
    'pid': ([str(NODES['pid'])], ['-p', 'mode:=realtime']),
    'policy': ([str(NODES['policy'])], ['-p', 'checkpoint:=sc1', '-p', 'mode:=realtime']),
    # attached to no sim: it waits for sim/reset (spinning) instead of launching a graph
    'trainer': ([str(NODES['trainer'])], ['-p', 'attach:=true', '-p', 'run_dir:=runs',
                                          '-p', 'startup_timeout_s:=120.0']),
    # no driver in /desc: it waits for odometry, then observes (spinning) for duration_s
    'contract_check': ([str(NODES['contract_check'])], ['-p', 'duration_s:=120.0']),
}


def _described(spawn, ros_node, argv, tmp_path):
    """Start ``argv`` as /desc/described and return its parameter names and descriptors.

    Asked for through its list_parameters and describe_parameters services; use_sim_time left
    out.
    """
    from rcl_interfaces.srv import DescribeParameters, ListParameters
    from conftest import spin_until
    proc = spawn(argv, cwd=tmp_path)
    node = ros_node('describer')
    lister = node.create_client(ListParameters, '/desc/described/list_parameters')
    describer = node.create_client(DescribeParameters, '/desc/described/describe_parameters')
    assert spin_until(node, lambda: lister.service_is_ready() and describer.service_is_ready(),
                      60), proc.output[-2000:]

    def call(client, request):
        future = client.call_async(request)
        assert spin_until(node, future.done, 30), proc.output[-2000:]
        return future.result()
    names = [n for n in call(lister, ListParameters.Request()).result.names
             if n != 'use_sim_time']
    return names, call(describer, DescribeParameters.Request(names=names)).descriptors


@pytest.mark.ros
@pytest.mark.parametrize('name', sorted(DESCRIBED))
def test_every_parameter_is_declared_with_a_descriptor(spawn, ros_node, name, tmp_path):
    """README "Configuration": every ROS parameter is declared with a ParameterDescriptor
    (description, range, read-only for rates and shapes), as ``ros2 param describe`` reads
    it: asked for through the node's own describe_parameters service."""
    argv, extra = DESCRIBED[name]
    names, descriptors = _described(spawn, ros_node, argv + [
        '--ros-args', '-r', '__ns:=/desc', '-r', '__node:=described', *extra], tmp_path)
    assert len(names) >= 4, names
    assert [d.name for d in descriptors] == names
    assert [d.name for d in descriptors if not d.description.strip()] == []
    ranged = {d.name for d in descriptors if d.floating_point_range or d.integer_range}
    assert ranged, 'no parameter carries its range'
    read_only = {d.name for d in descriptors if d.read_only}
    settable = {'sim': {'command_timeout', 'lockstep_warn_after'},
                'encoder': {'log_period'}}.get(name, set())
    assert set(names) - read_only == settable    # only the run-time knobs stay settable
    if name == 'sim':
        assert {'physics_hz', 'control_hz', 'camera_hz'} <= read_only & ranged
    if name == 'encoder':
        assert 'code_size' in read_only & ranged
    if name == 'trainer':
        assert {'seed', 'total_steps', 'vehicles'} <= ranged
    if name == 'contract_check':    # every number; hover_pwm within the PWM range
        assert {'duration_s', 'min_rate_hz', 'hover_pwm', 'command_timeout_s',
                'discovery_s'} <= ranged
        pwm = [d.floating_point_range[0] for d in descriptors if d.name == 'hover_pwm'][0]
        assert (pwm.from_value, pwm.to_value) == (0.0, 100.0)


@pytest.mark.ros
@pytest.mark.parametrize('name', ['recorder', 'player'])
def test_the_recorder_and_the_player_describe_every_parameter(spawn, ros_node, name, tmp_path):
    """The recorder and the player declare every parameter with a described, read-only descriptor.

    README "Configuration" for the bag nodes, asked for over their own services while they
    run (the player serves them from a thread while it plays); the recorder's parameters are
    the keys of config/recorder.yaml.
    """
    import yaml
    if name == 'recorder':
        names, found = _described(spawn, ros_node, [
            str(ROOT / 'install/uav_bag/lib/uav_bag/recorder'), '--ros-args', '-r',
            '__ns:=/desc', '-r', '__node:=described', '-p', 'output_dir:=bags'], tmp_path)
        descriptors = [(d.name, d.description, d.read_only) for d in found]
        shipped = yaml.safe_load((ROOT / 'config' / 'recorder.yaml').read_text())
        assert sorted(set(names) - {'start_type_description_service'}) == sorted(
            shipped['/**']['ros__parameters'])      # rclpy's own parameter aside
    else:       # two messages 1 s apart, looped: the player keeps playing while it is asked
        from rclpy.serialization import serialize_message
        from std_msgs.msg import String
        from uav_bag import BagWriter
        writer = BagWriter(str(tmp_path / 'one'), 'one')
        channel = writer.add_topic('/one', 'std_msgs/msg/String')
        for t_ns in (1, 1_000_000_001):
            writer.write(channel, serialize_message(String(data='x')), t_ns)
        writer.close()
        names, found = _described(spawn, ros_node, [
            str(ROOT / 'install/uav_bag/lib/uav_bag/player'), '--ros-args', '-r', '__ns:=/desc',
            '-r', '__node:=described', '-p', f'bag:={tmp_path / "one"}', '-p', 'loop:=true',
            '-p', 'wait_for_subscribers:=false'], tmp_path)
        descriptors = [(d.name, d.description, d.read_only) for d in found]
        assert {'bag', 'rate', 'include', 'exclude', 'remap', 'clock_mode', 'loop'} <= set(names)
    # every number carries its range (README, "Configuration"), the bools and texts none
    numeric = {d.name for d in found if d.type in (2, 3)}     # PARAMETER_INTEGER, _DOUBLE
    ranged = {d.name for d in found if d.floating_point_range or d.integer_range}
    assert numeric and ranged == numeric, (numeric, ranged)
    assert len(names) >= 10, names
    assert [d[0] for d in descriptors] == names
    assert [d[0] for d in descriptors if not d[1].strip()] == []
    assert [d[0] for d in descriptors if not d[2]] == []       # all read-only
