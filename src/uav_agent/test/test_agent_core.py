"""Agent core: observation layout and masks, reward, end of episode, PWM map, config."""
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from uav_common.state import StepState


def _state(**kw):
    s = StepState(target=np.array([0.0, 0.0, 1.7]), position=np.array([0.0, 0.0, 1.7]))
    for k, v in kw.items():
        setattr(s, k, np.asarray(v, dtype=getattr(s, k).dtype) if isinstance(
            getattr(s, k), np.ndarray) else v)
    return s


def test_core_does_not_import_rclpy():
    code = ('import sys; import uav_agent.observation, uav_agent.task, uav_agent.sac, '
            'uav_agent.replay, uav_agent.checkpoint, uav_agent.env, uav_agent.session, '
            'uav_agent.loop, uav_agent.learner, uav_agent.action, uav_agent.config; '
            "assert 'rclpy' not in sys.modules, 'rclpy imported'")
    subprocess.run([sys.executable, '-c', code], check=True)


def test_layout_has_table_4_1_groups_in_order():
    from uav_agent.observation import GROUPS, OBS_DIM, SLICES
    names = [n for n, _ in GROUPS]
    assert names == ['UAV_Position_X_Y_Z', 'UAV_Rotation_Matrix', 'UAV_Angular_Velocity',
                     'UAV_Linear_Velocity', 'UAV_Propellers_Action', 'UAV_Ultrasonic_Sensors',
                     'UAV_Global_Limit', 'UAV_Travelled_Path', 'UAV_Last_Floor_Image',
                     'UAV_Last_Front_Image', 'UAV_Currently_Floor_Image',
                     'UAV_Currently_Front_Image', 'UAV_Autoencoder_Loss_Rate',
                     'UAV_Position_Env']
    # accumulated column of Table 4.1
    assert [SLICES[n].stop for n in names] == [3, 12, 15, 18, 22, 32, 33, 34, 38, 42, 46, 50,
                                               51, 54]
    assert OBS_DIM == 54


def test_stage_masks_follow_table_5_1():
    from uav_agent.observation import stage_mask, needs_images
    assert stage_mask('SC0').sum() == 22 and stage_mask('SC0')[:22].all()
    assert stage_mask('SC1').sum() == 22 + 10 + 1 + 3
    assert stage_mask('SC2').sum() == 54
    assert stage_mask('SC3').sum() == 22 + 10 + 1 + 1 + 3
    assert [needs_images(s) for s in ('SC0', 'SC1', 'SC2', 'SC3')] == [False, False, True, False]
    from uav_agent.errors import AgentConfigError
    with pytest.raises(AgentConfigError, match='SC9'):
        stage_mask('SC9')


def _builder(stage='SC0', **kw):
    from uav_agent.action import PwmMap, PwmMapConfig
    from uav_agent.observation import ObservationBuilder, ObservationConfig
    pwm_map = PwmMap(PwmMapConfig('hover', hover_max_pwm=27.0), hover_pwm=9.0)
    return ObservationBuilder(ObservationConfig(stage=stage, **kw), pwm_map)


def test_observation_values_and_scaling_sc0():
    b = _builder(rate_scale=0.25, velocity_scale=0.5)
    # yaw 90 deg: quaternion (0, 0, sin 45, cos 45)
    q = [0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)]
    s = _state(position=[1.0, -2.0, 2.2], orientation=q, angular_velocity=[0.4, -0.8, 2.0],
               linear_velocity=[1.0, 0.0, 0.0], last_command=[9.0, 27.0, 0.0, 4.5],
               ranges=np.full(10, 1.5), code_front=np.ones(4), code_floor=np.ones(4),
               code_loss=0.5)
    b.reset(s)
    o = b.build(s)
    assert o.dtype == np.float32 and o.shape == (54,)
    np.testing.assert_allclose(o[0:3], [1.0, -2.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(o[3:12].reshape(3, 3), [[0, -1, 0], [1, 0, 0], [0, 0, 1]],
                               atol=1e-6)
    np.testing.assert_allclose(o[12:15], [0.1, -0.2, 0.5], atol=1e-6)
    # body +x velocity while yawed 90 deg is world +y (world frame default)
    np.testing.assert_allclose(o[15:18], [0.0, 0.5, 0.0], atol=1e-6)
    np.testing.assert_allclose(o[18:22], [0.0, 1.0, -1.0, -0.5], atol=1e-6)
    # everything outside SC0 reads zero although the state carries ranges and codes
    assert np.all(o[22:] == 0.0)


def test_observation_ranger_encodings_and_position_clip():
    from uav_agent.errors import AgentConfigError
    from uav_agent.observation import layout_id, ObservationConfig
    ranges = np.array([np.inf, 0.0, 0.75] + [3.0] * 7, np.float32)
    s = _state(position=[6.0, 8.0, 1.7], ranges=ranges)
    b = _builder(stage='SC1', ranger_encoding='range')
    b.reset(s)
    np.testing.assert_allclose(b.build(s)[22:25], [1.0, 0.0, 0.25], atol=1e-6)
    b = _builder(stage='SC1', position_clip=2.5)
    b.reset(s)
    o = b.build(s)
    np.testing.assert_allclose(o[22:25], [0.0, 1.0, 0.75], atol=1e-6)
    # 10 m away along (0.6, 0.8, 0): saturated at 2.5 m, direction kept
    np.testing.assert_allclose(o[0:3], [1.5, 2.0, 0.0], atol=1e-6)
    near = _state(position=[1.0, -2.0, 2.2])
    b.reset(near)
    np.testing.assert_allclose(b.build(near)[0:3], [1.0, -2.0, 0.5], atol=1e-6)  # |e| < c
    # neutral values keep the layout id of checkpoints written before the options existed
    assert layout_id(ObservationConfig(position_clip=0.0, ranger_encoding='proximity')) == \
        layout_id(ObservationConfig())
    assert layout_id(ObservationConfig(position_clip=2.5)) != layout_id(ObservationConfig())
    assert layout_id(ObservationConfig(ranger_encoding='range')) != \
        layout_id(ObservationConfig())
    for bad in ({'position_clip': -1.0}, {'ranger_encoding': 'sonar'}):
        with pytest.raises(AgentConfigError, match=next(iter(bad))):
            ObservationConfig(**bad)


def test_observation_body_frame_velocity_and_later_stages():
    b = _builder(velocity_frame='body')
    q = [0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)]
    s = _state(orientation=q, linear_velocity=[1.0, 0.0, 0.0])
    b.reset(s)
    np.testing.assert_allclose(b.build(s)[15:18], [0.5, 0.0, 0.0], atol=1e-6)
    b = _builder(stage='SC2')
    s0 = _state(position=[0.0, 0.0, 1.0], ranges=np.array([np.inf] + [1.5] * 9, np.float32),
                code_front=np.full(4, 2.0), code_floor=np.full(4, 3.0), code_loss=0.01)
    b.reset(s0)
    o0 = b.build(s0)
    s1 = _state(position=[0.0, 3.0, 5.0], code_front=np.full(4, 4.0),
                code_floor=np.full(4, 5.0), inside_arena=False)
    o1 = b.build(s1)
    # proximity 1 - r / 3 m: nothing in range (inf) reads 0, like a disabled group
    assert o0[22] == 0.0 and np.allclose(o0[23:32], 0.5)
    assert o0[32] == 1.0 and o1[32] == 0.0                         # global limit
    np.testing.assert_allclose(o1[33], 5.0 * 0.1, atol=1e-6)       # travelled path 5 m
    np.testing.assert_allclose(o1[34:38], 3.0)                     # last floor = previous
    np.testing.assert_allclose(o1[38:42], 2.0)                     # last front = previous
    np.testing.assert_allclose(o1[42:46], 5.0)                     # current floor
    np.testing.assert_allclose(o1[46:50], 4.0)                     # current front
    np.testing.assert_allclose(o0[50], 0.1, atol=1e-6)             # loss * 10
    np.testing.assert_allclose(o1[51:54], [0.0, 0.6, 1.0], atol=1e-6)


def test_reward_matches_hand_computed_values():
    from uav_agent.task import reward, TaskConfig
    c = TaskConfig()
    s = _state(position=[1.0, 2.0, 1.7 + 2.0], angular_velocity=[1.0, -2.0, 3.0])
    # 1.5 - 1.0 * 3 - 0.05 * 1 - 0.05 * 2 - 0.1 * 3
    assert reward(c, s) == pytest.approx(-1.95)
    assert reward(c, _state()) == pytest.approx(1.5)
    s = _state(position=[0.3, 0.0, 1.3], angular_velocity=[0.0, 0.0, -0.5])
    assert reward(c, s) == pytest.approx(1.5 - 0.5 - 0.05)


def test_terminated_and_truncated_are_kept_apart():
    from uav_agent.task import EndReason, Task, TaskConfig
    task = Task(TaskConfig(), _builder())
    task.reset(_state())
    cases = [
        (dict(step=10), EndReason.NONE, False, False),
        (dict(step=249), EndReason.NONE, False, False),
        (dict(step=250), EndReason.TIME_LIMIT, False, True),
        (dict(step=250, collision=True), EndReason.COLLISION, True, False),
        (dict(step=3, collision=True), EndReason.COLLISION, True, False),
        (dict(step=3, position=[19.6, 0.0, 1.7]), EndReason.TOO_FAR, True, False),
        (dict(step=3, position=[19.4, 0.0, 1.7]), EndReason.NONE, False, False),
        (dict(step=3, inside_arena=False), EndReason.OUTSIDE_ARENA, True, False),
    ]
    for kw, reason, term, trunc in cases:
        _, _, t1, t2, why = task.step(_state(**kw))
        assert (why, t1, t2) == (reason, term, trunc), kw


def test_episode_stats_accumulate():
    from uav_agent.task import Task, TaskConfig
    task = Task(TaskConfig(max_steps=2), _builder())
    task.reset(_state(position=[0.0, 0.0, 0.7]))
    task.step(_state(step=1, position=[0.0, 0.0, 1.2]))
    task.step(_state(step=2, position=[0.0, 0.0, 1.7]))
    s = task.stats
    assert s.steps == 2 and s.truncated and not s.terminated
    assert s.shortest_path == pytest.approx(1.0) and s.final_error == pytest.approx(0.0)
    assert s.mean_distance == pytest.approx(0.25) and s.travelled_path == pytest.approx(1.0)
    assert s.episode_return == pytest.approx(1.5 - 0.5 + 1.5)


def test_pwm_map_modes():
    from uav_agent.action import PwmMap, PwmMapConfig
    from uav_agent.errors import AgentConfigError
    a = np.array([-1.0, -0.5, 0.0, 1.0], np.float32)
    np.testing.assert_allclose(PwmMap(PwmMapConfig('original')).to_pwm(a), [0, 0, 0, 100])
    np.testing.assert_allclose(PwmMap(PwmMapConfig('affine')).to_pwm(a), [0, 25, 50, 100])
    m = PwmMap(PwmMapConfig('hover'), hover_pwm=9.0)
    np.testing.assert_allclose(m.to_pwm(a), [0, 4.5, 9, 40.5])        # default top = 4.5 hover
    np.testing.assert_allclose(m.to_pwm([0.5, 0.25, -0.25, -0.75]), [24.75, 16.875, 6.75, 2.25])
    np.testing.assert_allclose(m.to_action(m.to_pwm(a)), a, atol=1e-6)
    m40 = PwmMap(PwmMapConfig('hover', 40.0), 9.0)
    np.testing.assert_allclose(m40.to_pwm(a), [0, 4.5, 9, 40])
    np.testing.assert_allclose(m40.to_pwm(np.array([5.0, -5, 0, 0])), [100, 0, 9, 9])
    again = PwmMap.from_params(m40.config, m40.params)
    np.testing.assert_array_equal(again.to_pwm(a), m40.to_pwm(a))
    with pytest.raises(AgentConfigError, match='hover_max_pwm'):
        PwmMap(PwmMapConfig('hover', 5.0), 9.0)
    with pytest.raises(AgentConfigError, match='mode'):
        PwmMap(PwmMapConfig('cubic'))
    with pytest.raises(AgentConfigError, match='hover PWM'):
        PwmMap(PwmMapConfig('hover'), hover_pwm=0.0)


def test_pwm_map_smooth_is_one_cubic_with_the_hover_points():
    from uav_agent.action import PwmMap, PwmMapConfig
    from uav_agent.errors import AgentConfigError
    m = PwmMap(PwmMapConfig('smooth', 60.0), hover_pwm=9.0)
    a = np.array([-1.0, 0.0, 1.0, 0.5], np.float32)
    # c1 = 9 (hover slope default = h), c2 = (60 - 18) / 2 = 21, c3 = 30 - 9 = 21
    np.testing.assert_allclose(m.to_pwm(a), [0, 9, 60, 9 + 4.5 + 5.25 + 2.625], rtol=1e-6)
    grid = np.linspace(-1, 1, 401, dtype=np.float32)
    pwm = np.concatenate([m.to_pwm(grid[i:i + 4]) for i in range(0, 400, 4)])
    assert np.all(np.diff(pwm) > 0)                       # increasing, no kink to cross
    eps = 1e-3                                            # one slope through hover
    up = (m.to_pwm(np.full(4, eps, np.float32)) - 9.0) / eps
    down = (9.0 - m.to_pwm(np.full(4, -eps, np.float32))) / eps
    np.testing.assert_allclose(up, down, rtol=0.01)
    np.testing.assert_allclose(m.to_action(pwm), grid[:400], atol=1e-5)
    again = PwmMap.from_params(m.config, m.params)
    np.testing.assert_array_equal(again.to_pwm(a), m.to_pwm(a))
    # the mean PWM of a noisy action centred on hover stays near hover (the hover map's
    # kink puts it 1.3 PWM above at sigma 0.08)
    noise = np.tanh(np.random.default_rng(0).normal(0, 0.08, (4000, 4))).astype(np.float32)
    kinked = PwmMap(PwmMapConfig('hover', 60.0), hover_pwm=9.0)
    bias = [np.mean([mm.to_pwm(x) for x in noise]) - 9.0 for mm in (m, kinked)]
    assert abs(bias[0]) < 0.3 < 1.0 < bias[1]
    with pytest.raises(AgentConfigError, match='not increasing'):
        PwmMap(PwmMapConfig('smooth', 60.0, hover_slope=1.0), hover_pwm=9.0)
    with pytest.raises(AgentConfigError, match='not increasing'):
        PwmMap(PwmMapConfig('smooth', 60.0, hover_slope=80.0), hover_pwm=9.0)


def test_pwm_map_boost_stretches_only_the_top_of_the_hover_map():
    """pwm_map.boost_from / boost_pwm: up to a = k the hover map itself; from k to 1 a line
    to boost_pwm; the inverse undoes both; a checkpoint's params rebuild it with its config."""
    from uav_agent.action import PwmMap, PwmMapConfig
    from uav_agent.errors import AgentConfigError
    plain = PwmMap(PwmMapConfig('hover', 60.0), hover_pwm=9.0)
    boost = PwmMap(PwmMapConfig('hover', 60.0, boost_from=0.9, boost_pwm=100.0), hover_pwm=9.0)
    grid = np.linspace(-1, 1, 2000, dtype=np.float32).reshape(-1, 4)
    below = grid <= 0.9
    p_plain = np.stack([plain.to_pwm(g) for g in grid])
    p_boost = np.stack([boost.to_pwm(g) for g in grid])
    np.testing.assert_array_equal(p_boost[below], p_plain[below])
    np.testing.assert_allclose(boost.to_pwm(np.array([0.9, 0.95, 1.0, 2.0], np.float32)),
                               [54.9, 77.45, 100.0, 100.0], rtol=1e-5)
    assert np.all(np.diff(p_boost.ravel()) >= 0)
    np.testing.assert_allclose(np.stack([boost.to_action(p) for p in p_boost]), grid,
                               atol=2e-5)
    again = PwmMap.from_params(boost.config, boost.params)
    np.testing.assert_array_equal(again.to_pwm(grid[-1]), boost.to_pwm(grid[-1]))
    assert 'a = -1, 0, 0.9, +1 -> PWM 0, 9, 54.9, 100 (boosted above 0.9)' in boost.describe()
    assert plain.pwm_range == (0.0, 60.0) and boost.pwm_range == (0.0, 100.0)
    with pytest.raises(AgentConfigError, match=r'boost_from=0.9: a boost needs mode hover'):
        PwmMap(PwmMapConfig('smooth', 60.0, boost_from=0.9), hover_pwm=9.0)
    with pytest.raises(AgentConfigError, match=r'boost_from=1.5: .* k in \(0, 1\)'):
        PwmMap(PwmMapConfig('hover', 60.0, boost_from=1.5), hover_pwm=9.0)
    with pytest.raises(AgentConfigError, match=r'boost_pwm=50.0 must be in \(PWM 54.9 at'):
        PwmMap(PwmMapConfig('hover', 60.0, boost_from=0.9, boost_pwm=50.0), hover_pwm=9.0)
    with pytest.raises(AgentConfigError, match=r'boost_pwm=90.0 has no effect without boost_'):
        PwmMap(PwmMapConfig('hover', 60.0, boost_pwm=90.0), hover_pwm=9.0)
    assert boost.to_action(np.float32(77.45)) == pytest.approx(0.95, abs=1e-5)


def test_thesis_preset_is_table_4_2():
    from uav_agent.sac import preset
    t = preset('thesis')
    assert (t.batch_size, t.buffer_size, t.gamma, t.lr, t.updates_per_step) == \
        (4000, 5_000_000, 0.99, 1e-4, 1.0)
    assert t.policy_hidden == (64, 64) and t.policy_activation == 'tanh'
    assert t.q_hidden == (256, 256) and t.q_activation == 'relu'
    assert t.variant == 'thesis' and not t.auto_alpha and t.alpha == 1.0


def test_config_refuses_unknown_keys_and_bad_values(tmp_path):
    from uav_agent.config import agent_config_from_dict, load_agent_config
    from uav_agent.errors import AgentConfigError
    with pytest.raises(AgentConfigError, match=r'sac\.batchsize'):
        agent_config_from_dict({'sac': {'batchsize': 3}})
    with pytest.raises(AgentConfigError, match='preset'):
        agent_config_from_dict({'preset': 'turbo'})
    with pytest.raises(AgentConfigError, match=r'trainer\.total_steps'):
        agent_config_from_dict({'trainer': {'total_steps': 'many'}})
    with pytest.raises(AgentConfigError, match='velocity_frame'):
        agent_config_from_dict({'observation': {'velocity_frame': 'ned'}})
    p = tmp_path / 'bad.yaml'
    p.write_text('sac: [1, 2\n')
    with pytest.raises(AgentConfigError, match='bad.yaml'):
        load_agent_config(p)
    c = agent_config_from_dict({'preset': 'thesis', 'sac': {'batch_size': 512}, 'seed': 0})
    assert c.sac.batch_size == 512 and c.sac.variant == 'thesis' and c.seed == 0


def test_root_configs_load():
    from pathlib import Path
    from uav_agent.config import load_agent_config
    root = Path(__file__).resolve().parents[1] / 'config'
    c = load_agent_config(root / 'trainer_sc0.yaml')
    assert c.scenario == 'SC0' and c.airframe == 'thesis'


def test_a_config_file_with_a_duplicate_key_is_refused(tmp_path):
    from uav_agent.config import load_agent_config
    from uav_agent.errors import AgentConfigError
    path = tmp_path / 'dup.yaml'
    path.write_text('pwm_map:\n  mode: hover\n  hover_max_pwm: 60\n  hover_max_pwm: 0\n')
    with pytest.raises(AgentConfigError, match=r"dup.yaml.*duplicate key 'hover_max_pwm'"):
        load_agent_config(path)
    for name in ('trainer_sc0.yaml', 'trainer_sc0_thesis.yaml'):  # the shipped ones load
        load_agent_config(Path(__file__).resolve().parents[1] / 'config' / name)


def test_the_thesis_sc0_config_is_what_the_readme_table_says():
    """README, "Configuration": `trainer_sc0_thesis.yaml` is SC0 with Table 4.2's SAC (V and
    target V, fixed temperature, batch 4000, buffer 5e6, lr 1e-4), the `original` PWM map, no
    tilted starts, no time budget and checks every 25 k steps."""
    from uav_agent.config import load_agent_config
    c = load_agent_config(Path(__file__).resolve().parents[1] / 'config' /
                          'trainer_sc0_thesis.yaml')
    assert c.scenario == 'SC0' and c.observation.stage == 'SC0'
    s = c.sac
    assert (s.variant, s.auto_alpha, s.batch_size, s.buffer_size, s.lr, s.lr_decay_steps) == (
        'thesis', False, 4000, 5_000_000, 1e-4, 0)
    assert c.pwm_map.mode == 'original'
    t = c.trainer
    assert (t.tilted_starts, t.time_budget_s, t.eval_every_steps) == (0.0, 0.0, 25000)
