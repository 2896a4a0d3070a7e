"""Bad input a user can make gets one line naming the file or key, exit code 2, no traceback
(``UAV_DEBUG=1`` asks for it), and no node is launched for it."""
import pytest

from conftest import ROOT

LIB = ROOT / 'install'
TRAINER = str(LIB / 'uav_agent/lib/uav_agent/trainer')
SIM = str(LIB / 'uav_sim/lib/uav_sim/sim_node')
POLICY = str(LIB / 'uav_agent/lib/uav_agent/policy')
RECORDER = str(LIB / 'uav_bag/lib/uav_bag/recorder')
PLAYER = str(LIB / 'uav_bag/lib/uav_bag/player')
CONTRACT = str(LIB / 'uav_common/lib/uav_common/contract_check')


def _cases(tmp):
    bad_params = tmp / 'bad_params.yaml'
    bad_params.write_text('trainer:\n  ros__parameters:\n    seed: [1\n')
    bad_cfg = tmp / 'bad_lr.yaml'
    bad_cfg.write_text('seed: 1\nsac: {lr: -1}\n')
    bad_key = tmp / 'bad_key.yaml'
    bad_key.write_text('seed: 1\ntrainer: {total_step: 5}\n')
    corrupt = tmp / 'corrupt.pt'
    corrupt.write_bytes(b'not a checkpoint' * 10)
    return {
        'missing config': ([TRAINER, '--ros-args', '-p', 'config:=/nope/trainer.yaml'],
                           '/nope/trainer.yaml'),
        'wrong parameter type': ([TRAINER, '--ros-args', '-p', 'seed:=abc'], "'seed'"),
        'unknown start': ([TRAINER, '--ros-args', '-p', 'init_from:=nope'], 'nope'),
        'malformed params file': ([TRAINER, '--ros-args', '--params-file', str(bad_params)],
                                  str(bad_params)),
        'bad config value': ([TRAINER, '--ros-args', '-p', f'config:={bad_cfg}'], 'sac.lr'),
        'unknown config key': ([TRAINER, '--ros-args', '-p', f'config:={bad_key}'],
                               'total_step'),
        'unknown scenario': ([SIM, '--ros-args', '-p', 'scenario:=SC9'], 'SC9'),
        'bad rates': ([SIM, '--ros-args', '-p', 'physics_hz:=250'], 'physics_hz'),
        'corrupt checkpoint': ([POLICY, '--ros-args', '-p', f'checkpoint:={corrupt}'],
                               str(corrupt)),
        'recorder queue out of range': ([RECORDER, '--ros-args', '-p', 'queue_depth:=0'],
                                        'Parameter queue_depth out of range'),
        'player rate out of range': ([PLAYER, '--ros-args', '-p', 'bag:=/nope', '-p',
                                      'rate:=-1.0'], 'Parameter rate out of range'),
        'contract check PWM out of range': ([CONTRACT, '--ros-args', '-p', 'hover_pwm:=150.0'],
                                            'Parameter hover_pwm out of range'),
    }


CASES = ['missing config', 'wrong parameter type', 'unknown start', 'malformed params file',
         'bad config value', 'unknown config key', 'unknown scenario', 'bad rates',
         'corrupt checkpoint', 'recorder queue out of range', 'player rate out of range',
         'contract check PWM out of range']


@pytest.mark.ros
@pytest.mark.parametrize('case', CASES)
def test_bad_input_is_one_line_naming_it_and_exit_2(spawn, tmp_path, case):
    argv, named = _cases(tmp_path)[case]
    proc = spawn(argv + ['-r', '__ns:=/bad'], cwd=tmp_path)
    assert proc.wait(60) == 2, proc.output[-2000:]
    out = proc.output
    assert 'Traceback' not in out and 'launched the graph' not in out, out[-2000:]
    errors = [line for line in out.splitlines() if ': error: ' in line]
    assert len(errors) == 1 and named in errors[0], out[-2000:]
    # rcl itself may add one "[ERROR] ... [rcl]" line for a params file; nothing else
    assert len([line for line in out.splitlines() if line.strip()]) <= 2, out[-2000:]


@pytest.mark.ros
@pytest.mark.parametrize('how', ['UAV_DEBUG=1', '--log-level debug'])
def test_uav_debug_or_debug_log_level_adds_the_traceback(spawn, tmp_path, how):
    env = {'UAV_DEBUG': '1'} if how == 'UAV_DEBUG=1' else {}
    extra = ['--log-level', 'debug'] if how != 'UAV_DEBUG=1' else []
    proc = spawn([TRAINER, '--ros-args', '-p', 'config:=/nope/trainer.yaml'] + extra,
                 cwd=tmp_path, env=env)
    assert proc.wait(60) == 2
    assert 'Traceback' in proc.output and 'trainer: error: /nope/trainer.yaml' in proc.output
