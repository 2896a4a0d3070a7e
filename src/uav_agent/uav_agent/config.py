"""Typed configuration of the agent and the trainer, built from YAML-style dicts. Pure Python.

YAML layout (every key optional; unknown keys are refused with the key named)::

    preset: fast            # SAC preset: fast | thesis; ``sac:`` overrides its fields
    seed: 1
    airframe: thesis
    scenario: SC0
    sac: {batch_size: 256}
    observation: {velocity_frame: world}
    task: {max_distance: 19.5}
    pwm_map: {mode: hover}
    trainer: {total_steps: 100000, time_budget_s: 1200}
    policy: {integral_gain: 0.5}   # how the deterministic policy is flown (uav_agent.setpoint)
"""
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
import json

import yaml

from uav_common import yaml_strict

from uav_agent.action import PwmMapConfig
from uav_agent.errors import AgentConfigError
from uav_agent.observation import ObservationConfig
from uav_agent.sac import preset, SACConfig
from uav_agent.setpoint import PolicyConfig
from uav_agent.task import TaskConfig


@dataclass(frozen=True)
class TrainerConfig:
    """Run-level settings of training (budget, logging, evaluation, checkpoints)."""

    total_steps: int = 150_000
    """Stop after this many environment steps (0 = no step budget)."""
    time_budget_s: float = 1200.0
    """Stop after this much wall time [s] (0 = none)."""
    log_every_s: float = 10.0
    """Progress line and TensorBoard scalars every this many wall seconds."""
    eval_every_steps: int = 25_000
    """Deterministic evaluation every this many steps (0 = only at the end)."""
    eval_starts: int = 24
    """Starts of each periodic evaluation."""
    eval_set: str = 'sampled'
    """Starts of periodic evaluations (the selection check), drawn once with ``eval_seed``:
    ``sampled`` = from the scenario's training start grid; ``tilted`` = grid positions other
    than the corner positions with the corner attitudes (each angle -0.785, 0 or 0.785 rad):
    as hard as the corner test and disjoint from it; ``corners`` = a fixed spread of the 216
    corner starts (then the final test is not independent of the selection)."""
    eval_online: bool = False
    """With ``sac.actor_ema``: also check the online (not averaged) actor on the same starts,
    logged as ``<eval_set>-online`` rows of ``evals.csv`` (a paired comparison; selection and
    checkpoints keep using the averaged actor)."""
    eval_seed: int = 1000
    """Seed of the held-out evaluation starts."""
    keep_best: bool = True
    """Save the actor of the best periodic evaluation (most survived, then least mean
    distance) as ``actor_best.pt``; the final evaluation tests it beside the last actor."""
    final_eval_starts: int = 216
    """Corner starts of the evaluation at the end of training (0 = none)."""
    final_continuous_starts: int = 100
    """Fresh continuous starts of the final test, beside the corners (0 = none): x, y in
    [-1.5, 1.5], z in [1.2, 2.2] m, roll, pitch, yaw in [-0.785, 0.785] rad, uniform, drawn
    with ``continuous_seed``; never used for selection (uav_agent.loop.continuous_starts)."""
    continuous_seed: int = 2024
    """Seed of the continuous starts of the final test."""
    checkpoint_every_s: float = 30.0
    """Full trainer checkpoint every this many wall seconds (and at the end): what a kill -9
    can lose. A save of 150k transitions takes 0.12-0.29 s (``bench_agent.py
    --checkpoint-only``)."""
    run_dir: str = 'runs'
    """Directory under which each run gets ``<run_dir>/<run_name>/`` (checkpoints, logs)."""
    run_name: str = ''
    """Run name; empty = ``<scenario>-<preset>-s<seed>-<time>``."""
    init_from: str = ''
    """Start the networks from this checkpoint (a packaged policy name such as ``sc0``, an
    actor or a trainer checkpoint): function-preserving for the groups the stage adds
    (uav_agent.learner.Learner.start_from); '' = random initialisation. Ignored on resume."""
    previous_check: float = 0.0
    """With ``init_from``: through this fraction of ``total_steps`` (and at step 0, the
    switch) every periodic check also flies the previous stage's check: its scenario, task and
    held-out starts (the first ``eval_starts`` of its own periodic checks), with this actor and
    this stage's observation; rows in ``previous_checks.csv``, drawn by ``python -m
    uav_agent.curve --previous``. Shows whether a stage forgets the last one. 0 = off."""
    retry_failed: float = 0.0
    """Probability that a training episode ended by a terminal state is followed by one from
    the same start and target (uav_agent.loop.EpisodeRunner); 0 = off."""
    tilted_starts: float = 0.0
    """Probability that a training episode starts with roll, pitch and yaw each at +-0.785 rad
    (random signs), position uniform in the corners' box (uav_agent.loop.tilted_start); SC0
    only; 0 = every start from the world's sampler."""
    observation_timeout_s: float = 5.0
    """Wall time to wait for a lock-step observation before the episode is cut [s]."""
    torch_threads: int = 1
    """torch intra-op threads (1: the sim needs the other core)."""

    def __post_init__(self):
        """Validate choices."""
        if not 0.0 <= self.retry_failed < 1.0:
            raise AgentConfigError(f'trainer.retry_failed must be in [0, 1), got '
                                   f'{self.retry_failed}')
        if self.eval_starts < 1:
            raise AgentConfigError(f'trainer.eval_starts must be >= 1, got {self.eval_starts}')
        if not 0.0 <= self.previous_check <= 1.0:
            raise AgentConfigError(f'trainer.previous_check must be in [0, 1], got '
                                   f'{self.previous_check}')
        if not 0.0 <= self.tilted_starts <= 1.0:
            raise AgentConfigError(f'trainer.tilted_starts must be in [0, 1], got '
                                   f'{self.tilted_starts}')
        if self.eval_set not in ('sampled', 'tilted', 'corners'):
            raise AgentConfigError(f"trainer.eval_set: {self.eval_set!r} is not 'sampled', "
                                   "'tilted' or 'corners'")


@dataclass(frozen=True)
class AgentConfig:
    """Everything that defines a learning run (stored in checkpoints)."""

    preset: str = 'fast'
    """SAC preset name the ``sac`` field started from."""
    seed: int = 1
    """Seed of the world sampler, network initialisation, exploration and replay sampling."""
    airframe: str = 'thesis'
    """Airframe profile (uav_sim.airframe): thesis | ardrone2."""
    scenario: str = 'SC0'
    """Scenario trained."""
    sac: SACConfig = field(default_factory=lambda: preset('fast'))
    """SAC hyper-parameters."""
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    """Observation layout settings."""
    task: TaskConfig = field(default_factory=TaskConfig)
    """Reward and end of episode."""
    pwm_map: PwmMapConfig = field(default_factory=PwmMapConfig)
    """Action -> PWM mapping."""
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    """Run-level settings."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    """How the deterministic policy is flown (checks, final test, deployment); not training."""


_SECTIONS = {'sac': SACConfig, 'observation': ObservationConfig, 'task': TaskConfig,
             'pwm_map': PwmMapConfig, 'trainer': TrainerConfig, 'policy': PolicyConfig}


def _build(cls, base, data, where):
    if data is None:
        return base
    if not isinstance(data, dict):
        raise AgentConfigError(f'{where}: expected a mapping, got {type(data).__name__}')
    names = {f.name: f for f in fields(cls)}
    for key in data:
        if key not in names:
            raise AgentConfigError(f'{where}.{key}: unknown key; allowed: {sorted(names)}')
    values = {}
    for key, value in data.items():
        current = getattr(base, key)
        if isinstance(current, tuple):
            value = tuple(value)
        elif isinstance(current, bool):
            if not isinstance(value, bool):
                raise AgentConfigError(f'{where}.{key}: expected true/false, got {value!r}')
        elif isinstance(current, (int, float)) and not isinstance(current, bool):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise AgentConfigError(f'{where}.{key}: expected a number, got {value!r}')
            if isinstance(current, float):
                value = float(value)
            elif not float(value).is_integer():
                raise AgentConfigError(f'{where}.{key}: expected an integer, got {value!r}')
            else:
                value = int(value)
        elif isinstance(current, str) and not isinstance(value, str):
            raise AgentConfigError(f'{where}.{key}: expected a string, got {value!r}')
        values[key] = value
    return replace(base, **values)


def agent_config_from_dict(data, source='<dict>'):
    """Validate a mapping (the YAML layout above) into an :class:`AgentConfig`."""
    data = dict(data or {})
    top = {f.name for f in fields(AgentConfig)}
    for key in data:
        if key not in top:
            raise AgentConfigError(f'{source}: {key}: unknown key; allowed: {sorted(top)}')
    name = data.get('preset', 'fast')
    try:
        base_sac = preset(name)
        sections = {key: _build(cls, base_sac if key == 'sac' else cls(), data.get(key),
                                f'{source}: {key}')
                    for key, cls in _SECTIONS.items()}
    except AgentConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise AgentConfigError(f'{source}: {exc}') from None
    cfg = AgentConfig(preset=name, **sections,
                      **{k: data[k] for k in ('seed', 'airframe', 'scenario') if k in data})
    if cfg.seed is None or isinstance(cfg.seed, bool) or not isinstance(cfg.seed, int):
        raise AgentConfigError(f'{source}: seed: expected an integer, got {cfg.seed!r}')
    if cfg.trainer.tilted_starts > 0 and cfg.scenario != 'SC0':
        raise AgentConfigError(f'{source}: trainer.tilted_starts: SC0 only (its starts are '
                               f'drawn in the SC0 corners\' box), scenario is {cfg.scenario}')
    if cfg.sac.shapes_anchor:
        from uav_agent.observation import stage_mask, SLICES
        mask = stage_mask(cfg.observation.stage)
        if (not mask[SLICES['UAV_Ultrasonic_Sensors']].all() or
                not mask[SLICES['UAV_Position_Env']].all() or
                cfg.observation.ranger_encoding != 'proximity'):
            raise AgentConfigError(f'{source}: sac.{cfg.sac.shapes_anchor} needs the rangers '
                                   f'as proximity and UAV_Position_Env (stage '
                                   f'{cfg.observation.stage}, encoding '
                                   f'{cfg.observation.ranger_encoding!r})')
        if cfg.sac.anchor_avoid_gain > 0:
            from uav_agent.avoidance import check_teacher
            try:
                check_teacher(cfg.policy, cfg.observation)
            except AgentConfigError as exc:
                raise AgentConfigError(f'{source}: {exc}') from None
    return cfg


def config_file(name):
    """Path of ``config/<name>``: the workspace's (``UAV_WS``) if there, else the installed one.

    The installed copy is ``share/uav_agent/config/<name>`` (found through the ament index).
    """
    import os
    from pathlib import Path
    ws = os.environ.get('UAV_WS')
    if ws and (Path(ws) / 'config' / name).is_file():
        return str(Path(ws) / 'config' / name)
    from ament_index_python.packages import get_package_share_directory
    return str(Path(get_package_share_directory('uav_agent')) / 'config' / name)


def load_agent_config(path):
    """Read a YAML file into an :class:`AgentConfig` (errors name the file and key)."""
    try:
        with open(path) as f:
            data = yaml_strict.safe_load(f)
    except OSError as exc:
        raise AgentConfigError(f'{path}: cannot read: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        raise AgentConfigError(f'{path}: malformed YAML: {exc}') from None
    return agent_config_from_dict(data, source=str(path))


def to_dict(cfg):
    """Plain-data (JSON-safe) form of a config dataclass."""
    def conv(value):
        if is_dataclass(value):
            return {k: conv(v) for k, v in asdict(value).items()}
        if isinstance(value, dict):
            return {k: conv(v) for k, v in value.items()}
        if isinstance(value, tuple):
            return [conv(v) for v in value]
        return value
    return conv(cfg)


def to_json(cfg):
    """JSON text of a config (sorted keys)."""
    return json.dumps(to_dict(cfg), sort_keys=True)


def from_json(text):
    """Inverse of :func:`to_json` for :class:`AgentConfig`."""
    data = json.loads(text)
    return agent_config_from_dict(data, source='<checkpoint config>')
