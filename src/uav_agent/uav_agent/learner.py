"""The learning agent as one object: SAC + replay + PWM map + task + counters (no rclpy).

Both paths (the in-process loop and the trainer node) drive a :class:`Learner` the same way:
``act`` -> send PWM -> ``learn`` (overlaps the sim's step) -> receive state -> ``record``.
"""
from dataclasses import replace
import time

import numpy as np
import torch

from uav_agent.action import ACT_DIM, PwmMap, PwmMapConfig
from uav_agent.config import AgentConfig
from uav_agent.errors import CheckpointError
from uav_agent.observation import ObservationBuilder, OBS_DIM, scaling_id, stage_mask
from uav_agent.replay import ReplayBuffer
from uav_agent.sac import lr_at, SAC, target_entropy_at
from uav_agent.task import Task


def hover_pwm_of(airframe_name):
    """Hover PWM [%] of an airframe profile (from uav_sim's airframe file)."""
    from uav_sim.airframe import load_airframe
    return float(load_airframe(airframe_name).hover_pwm())


def make_pwm_map(config: AgentConfig):
    """Build the :class:`PwmMap` of a config (reads the airframe's hover PWM when needed)."""
    hover = hover_pwm_of(config.airframe) if config.pwm_map.mode in ('hover', 'smooth') else 0.0
    return PwmMap(config.pwm_map, hover)


def make_task(config: AgentConfig, pwm_map: PwmMap):
    """Build the :class:`Task` (observation builder + reward + end) for ``config``."""
    builder = ObservationBuilder(config.observation, pwm_map)
    return Task(config.task, builder)


def _ranger_floor(config: AgentConfig):
    """Return the rangers' floor model of ``sac.anchor_release`` / ``anchor_free_space``."""
    if config.sac.anchor_release == 0 and not config.sac.anchor_free_space:
        return None
    from uav_agent.obstacles import ranger_floor
    return ranger_floor(config.airframe, config.observation.env_position_scale)


def _teacher(config: AgentConfig):
    """Return the avoidance's observation shift of ``sac.anchor_avoid_gain`` (None if off)."""
    if config.sac.anchor_avoid_gain == 0:
        return None
    from uav_agent.avoidance import ObservationShift
    return ObservationShift(config.sac.anchor_avoid_gain, config.policy, config.observation,
                            config.airframe)


class Learner:
    """SAC learner with its replay buffer, RNGs and counters."""

    def __init__(self, config: AgentConfig, pwm_map: PwmMap = None):
        """Seed every stochastic part from ``config.seed`` (0 is a valid seed)."""
        self.config = config
        seed = config.seed
        self.np_rng = np.random.default_rng(seed if seed is not None else None)
        self.torch_gen = torch.Generator()
        if seed is not None:
            self.torch_gen.manual_seed(int(seed))
        else:
            self.torch_gen.seed()
        self.sac = SAC(config.sac, OBS_DIM, ACT_DIM, self.torch_gen, _ranger_floor(config),
                       _teacher(config))
        self.buffer = ReplayBuffer(config.sac.buffer_size, OBS_DIM, ACT_DIM,
                                   np.random.default_rng(self.np_rng.integers(2 ** 63)))
        self.pwm_map = pwm_map if pwm_map is not None else make_pwm_map(config)
        self.demos = None
        """Demonstrations (a full ReplayBuffer) of ``sac.demos``, or None."""
        self._demo_rows = 0
        if config.sac.demos:
            from uav_agent import demos
            self.demos, meta = demos.load(config.sac.demos, config, self.pwm_map.params,
                                          np.random.default_rng(self.np_rng.integers(2 ** 63)))
            self._demo_rows = int(round(config.sac.demo_ratio * config.sac.batch_size))
            self.demos_sha256 = meta['sha256']
            self.demos_text = (f'demonstrations: {len(self.demos)} transitions of '
                               f'{meta.get("demonstrations", "?")} episodes from '
                               f'{config.sac.demos} ({self._demo_rows} of each batch of '
                               f'{config.sac.batch_size})')
        self.augment = None
        if config.sac.augment_mirror:
            from uav_agent.symmetry import check_stage, MirrorAugmenter
            check_stage(config.observation.stage)
            self.augment = MirrorAugmenter(self.torch_gen)
        self.env_steps = 0
        """Environment steps recorded."""
        self.episodes = 0
        """Episodes finished."""
        self.wall_s = 0.0
        """Wall time spent training before this process (restored on resume) [s]."""
        self._update_credit = 0.0
        self.started_from = ''
        """Source of :meth:`start_from` ('' = random initialisation)."""
        self._action = np.zeros(ACT_DIM, dtype=np.float32)
        self._t0 = time.monotonic()

    def start_from(self, source):
        """Load actor and critics from ``source``: the start of a curriculum stage.

        ``source``: a packaged name such as ``sc0``, an actor or a trainer checkpoint.
        Returns a description.

        Function-preserving for the groups the new stage adds: their first-layer input
        weights are set to zero in the actor, the critics and the targets, so the networks
        compute exactly what they computed on the old stage's observation. Groups the new
        stage drops read zero from now on; their mean value over the source run's replay
        (``obs_mean`` of the checkpoint, when stored) is folded into the first-layer biases, so
        at that mean the networks still compute what they computed. Replay, counters and
        schedules start fresh; the started actor acts from the first step (no uniform random
        warm-up; updates still wait for ``learning_starts`` transitions). Networks,
        observation scaling, PWM map and airframe must match, except
        ``observation.position_clip``, which a next stage may add (it saturates only errors
        beyond the clip, which SC0 starts do not reach), and the PWM map's boost
        (``pwm_map.boost_from``: the actions below the knee command what they commanded).
        """
        from uav_agent import checkpoint
        src, weights, meta = checkpoint.load_start(source)
        c = self.config
        problems = []
        unboosted = {k: getattr(PwmMapConfig(), k) for k in ('boost_from', 'boost_pwm')}
        for what, old, new in (('airframe', src.airframe, c.airframe),
                               ('pwm_map', replace(src.pwm_map, **unboosted),
                                replace(c.pwm_map, **unboosted)),
                               ('observation scaling',
                                scaling_id(src.observation), scaling_id(c.observation))):
            if old != new:
                problems.append(f'{what} {old!r} != {new!r}')
        for key in ('policy_hidden', 'policy_activation', 'q_hidden', 'q_activation',
                    'critic_layer_norm', 'variant'):
            if getattr(src.sac, key) != getattr(c.sac, key):
                problems.append(f'sac.{key} {getattr(src.sac, key)!r} != '
                                f'{getattr(c.sac, key)!r}')
        if problems:
            raise CheckpointError(f'{source}: cannot start from it: ' + '; '.join(problems))
        sac = self.sac
        added = np.flatnonzero(stage_mask(c.observation.stage) &
                               ~stage_mask(src.observation.stage))
        dropped = np.flatnonzero(stage_mask(src.observation.stage) &
                                 ~stage_mask(c.observation.stage))
        try:
            sac.actor.load_state_dict(weights['actor'])
            loaded = ['actor']
            for name in ('q', 'q_target'):
                module = getattr(sac, name)
                if name in weights and module is not None:
                    module.load_state_dict(weights[name])
                    loaded.append(name)
        except RuntimeError as exc:
            raise CheckpointError(f'{source}: weights do not fit: '
                                  f'{str(exc).splitlines()[0][:200]}') from None
        idx = torch.as_tensor(added, dtype=torch.long)
        folded = 0
        with torch.no_grad():
            sac.actor.trunk[0].weight[:, idx] = 0.0
            for name in loaded[1:]:
                getattr(sac, name).net[0].weight[:, idx, :] = 0.0
            mean = meta.get('obs_mean')
            if mean is not None and len(dropped):
                drop = torch.as_tensor(dropped, dtype=torch.long)
                x = torch.as_tensor(mean, dtype=torch.float32)[drop]
                first = sac.actor.trunk[0]
                first.bias += first.weight[:, drop] @ x
                first.weight[:, drop] = 0.0
                for name in loaded[1:]:
                    layer = getattr(sac, name).net[0]          # (E, in, out), bias (E, 1, out)
                    layer.bias += (x @ layer.weight[:, drop, :]).unsqueeze(1)
                    layer.weight[:, drop, :] = 0.0
                folded = len(dropped)
            if 'log_alpha' in weights and sac.log_alpha.requires_grad:
                sac.log_alpha.copy_(weights['log_alpha'])
            if 'q' in loaded and 'q_target' not in loaded and sac.q_target is not None:
                sac.q_target.load_state_dict(sac.q.state_dict())
                loaded.append('q_target (= q)')
        if sac.actor_avg is not None:
            sac.actor_avg.load_state_dict(sac.actor.state_dict())
        sac.set_anchor()
        self.started_from = str(source)
        return (f'started from {source} ({src.observation.stage}, {meta.get("env_steps", "?")}'
                f' steps): loaded {", ".join(loaded)}; {len(added)} new input values '
                f'zero-weighted, {len(dropped)} dropped ({folded} folded into the biases)')

    def act(self, obs):
        """Exploration action (4,) float32 in [-1, 1]: uniform before ``learning_starts``."""
        if self.env_steps < self.config.sac.learning_starts and not self.started_from:
            self._action[:] = self.np_rng.uniform(-1.0, 1.0, ACT_DIM)
            return self._action.copy()
        return self.sac.act(obs)

    def act_deterministic(self, obs):
        """Deterministic action tanh(mu) (4,) float32 (of the averaged actor when on)."""
        return self.sac.act(obs, deterministic=True)

    def act_online(self, obs):
        """Deterministic action tanh(mu) of the online actor (4,) float32."""
        with torch.inference_mode():
            a = self.sac.actor(torch.from_numpy(np.asarray(obs, np.float32))[None])
        return a[0].numpy().copy()

    def record(self, obs, action, reward, next_obs, terminated, truncated):
        """Store a transition and count the step."""
        self.buffer.add(obs, action, reward, next_obs, terminated, truncated)
        self.env_steps += 1
        if self.env_steps > self.config.sac.learning_starts:
            self._update_credit += self.config.sac.updates_per_step

    def learn(self):
        """Run the gradient steps that are due (update-to-data ratio); returns how many."""
        c = self.config.sac
        n = 0
        if len(self.buffer) < c.batch_size:
            return 0
        self.sac.target_entropy = target_entropy_at(c, self.env_steps)
        if c.lr_decay_steps:
            self.sac.set_lr(lr_at(c, self.env_steps))
        k = self._demo_rows
        while self._update_credit >= 1.0:
            batch = self.buffer.sample(c.batch_size - k)
            if k:
                batch = tuple(torch.cat(pair) for pair in zip(batch, self.demos.sample(k)))
            self.sac.update(self.augment(batch) if self.augment is not None else batch)
            self._update_credit -= 1.0
            n += 1
        return n

    def elapsed_s(self):
        """Total training wall time including earlier (resumed) sessions [s]."""
        return self.wall_s + (time.monotonic() - self._t0)
