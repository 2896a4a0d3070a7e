"""Every node refuses a parameter it does not declare (rclpy would ignore it silently): the
process exits non-zero naming it, before it does any work. The sim and the recorder have
their own tests (test_sim_node, test_bag_ros)."""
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
    assert proc.wait(60) != 0
    assert f"unknown parameters ['{typo}']" in proc.output, proc.output[-2000:]
    assert 'launched the graph' not in proc.output     # refused before any work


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
