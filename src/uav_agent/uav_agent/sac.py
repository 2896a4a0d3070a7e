"""Soft Actor-Critic (pure torch): the modern form and the thesis form, presets, networks.

- ``variant='modern'`` (default; Haarnoja et al. 2018b): twin soft-Q networks and their Polyak
  targets, clipped double-Q target, automatic temperature (target entropy -|A|).
- ``variant='thesis'`` (Algorithm 2.1 / SAC v1 as the reference code ran it): value network V and
  target V (Polyak), ``num_q`` soft-Q networks (Algorithm 2.1 updates two; the reference code
  had one), fixed temperature alpha.

Actor: tanh-squashed Gaussian, log-std clamped to [-20, 2]. Q networks of one agent are stored as
one ensemble (weights (E, in, out), evaluated with ``baddbmm``) so twin critics cost one pass.
All randomness (initial weights, exploration noise, reparameterisation noise) comes from one
injected ``torch.Generator``; the replay buffer samples with an injected ``np.random.Generator``.
"""
from dataclasses import dataclass, replace
import functools
import math

import numpy as np
import torch
from torch import nn

from uav_agent.errors import AgentConfigError
from uav_agent.observation import SLICES

_COS_TILT = SLICES['UAV_Rotation_Matrix'].stop - 1
"""Index of R[2][2] = cos(tilt) in an observation (the rotation matrix is row-major)."""

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
ACTIVATIONS = {'tanh': nn.Tanh, 'relu': nn.ReLU}


@dataclass(frozen=True)
class SACConfig:
    """SAC hyper-parameters (defaults = the ``fast`` preset; ``PRESETS`` has both)."""

    variant: str = 'modern'
    """``modern`` (twin Q + target Q + auto temperature) or ``thesis`` (V + target V, fixed)."""
    batch_size: int = 256
    """Transitions per gradient step."""
    buffer_size: int = 300_000
    """Replay capacity [transitions] (preallocated)."""
    gamma: float = 0.99
    """Discount."""
    lr: float = 1e-3
    """Adam learning rate of every network and the temperature."""
    lr_end: float = 1e-3
    """Learning rate reached after ``lr_decay_steps`` of learning (every network)."""
    lr_decay_steps: int = 0
    """Environment steps after ``learning_starts`` over which the learning rate moves
    linearly from ``lr`` to ``lr_end`` (0 = constant ``lr``)."""
    tau: float = 0.005
    """Polyak factor of the target networks."""
    updates_per_step: float = 1.0
    """Gradient steps per environment step (fractional: e.g. 0.5 = one every 2 steps)."""
    learning_starts: int = 2_000
    """Environment steps of uniform random actions before learning starts."""
    policy_hidden: tuple = (64, 64)
    """Actor hidden layer widths."""
    policy_activation: str = 'tanh'
    """Actor activation (``tanh`` as Table 4.2; the reference code ran ReLU by mistake)."""
    q_hidden: tuple = (128, 128)
    """Soft-Q (and V) hidden layer widths."""
    q_activation: str = 'relu'
    """Critic activation."""
    num_q: int = 2
    """Soft-Q networks (thesis variant only; modern always uses 2)."""
    alpha: float = 0.2
    """Initial (modern) or fixed (thesis) temperature."""
    auto_alpha: bool = True
    """Tune the temperature towards ``target_entropy`` (modern only)."""
    target_entropy: float = -4.0
    """Target policy entropy [nats] (-|A|)."""
    target_entropy_end: float = -4.0
    """Target entropy reached after ``entropy_anneal_steps`` of learning [nats]."""
    entropy_anneal_steps: int = 0
    """Environment steps after ``learning_starts`` over which the target entropy moves
    linearly from ``target_entropy`` to ``target_entropy_end`` (0 = constant). A noisy policy
    settles elsewhere than its mean: annealing lets the deterministic policy (as evaluated)
    hover where the stochastic one learnt to."""
    alpha_min: float = 0.0
    """Floor of the automatic temperature (0 = none): alpha never falls below it."""
    grad_clip: float = 0.0
    """Global-norm gradient clip of every network, 0 = off."""
    actor_delay_updates: int = 0
    """Gradient updates at the start (``updates`` counts from 0 in a fresh learner and after
    ``Learner.start_from``) during which only the critics learn: actor and temperature stay as
    they are. A stage switch starts from critics that valued the previous stage's reward;
    letting the actor follow them before they have fitted the new one unlearns the policy
    it started from (an SC1 run from sc0 without it fell from 23/24 to 4/24 successes within
    8,000 updates)."""
    anchor_weight: float = 0.0
    """0 = off. w > 0: the actor loss gets w * mean ||tanh(mu(s)) - a_0(s)||^2, a_0 the
    deterministic actor the run started from (``Learner.start_from``; a frozen copy, saved
    with the trainer state): a stage keeps what the previous stage learnt where the new
    critic has nothing better to say, and moves where its gradient is strong."""
    anchor_release: float = 0.0
    """0 = off. p in (0, 1]: the anchor holds only away from obstacles. Its weight on a
    sample falls linearly from ``anchor_weight`` where the eight horizontal rangers see
    nothing but the floor (obstacle proximity 0, uav_agent.obstacles) to 0 where the
    obstacle proximity reaches p (an obstacle within about (1 - p) x 3 m, less the floor
    margin of uav_agent.obstacles): a stage that switches
    the rangers on keeps the previous stage's flight in free space and lets the critic move
    the actor near obstacles. Needs the rangers (as proximity) and ``UAV_Position_Env``.
    Measured: it does not keep the previous stage (docs/curriculum.md, SC2)."""
    anchor_free_space: bool = False
    """Compare the actor with its start on the state with the obstacles removed: the anchor
    term is w * ||tanh(mu(s~)) - a_0(s~)||^2, s~ = s with every ranger that reads nearer than
    the floor set to the floor's reading (uav_agent.obstacles). The flight the start actor
    knew is held at every state; what the actor does beyond it where the rangers see an
    obstacle, pi(s) - pi(s~), is free to learn. Needs what ``anchor_release`` needs."""
    anchor_avoid_gain: float = 0.0
    """0 = off. g > 0: the anchor's teacher is the start actor flown with the reactive
    avoidance of gain g [m] (uav_agent.avoidance.ObservationShift: the policy config's
    ``avoid_turn`` and ``avoid_fade``, the side chosen afresh at each state): the anchor term
    is w * ||tanh(mu(s)) - a_0(shift(s))||^2, so the actor learns to do on its own what the
    avoidance makes of its start, on the states it flies itself (DAgger-like). Equal to the
    plain anchor where no ranger sees an obstacle. Needs what ``anchor_release`` needs, and
    ``observation.position_knee`` 0 and 0.3 m < ``policy.avoid_fade`` <= ``position_clip``
    (uav_agent.avoidance.check_teacher)."""
    anchor_release_tilt: float = 0.0
    """0 = off. theta > 0 [deg]: the anchor lets go of tilted states. Its weight on a sample
    is ``anchor_weight`` up to a tilt of theta / 2 (the angle between the body's z axis and
    the world's, from the observation's rotation matrix), falling linearly to 0 at theta and
    beyond: the recovery from a tilted start (SC1-SC3 start up to 45 deg in roll and pitch)
    is left to the critic while the near-level flight stays held. Multiplies the other
    shapes' weights; needs ``anchor_weight`` > 0."""
    demos: str = ''
    """'' = off. A demonstrations file (uav_agent.demos, made by scripts/recovery_demos.py
    for this run's layout, PWM map and task): ``demo_ratio`` of every update's batch is drawn
    from it, the rest from the replay (a fixed share of prior data in each batch, as RLPD's
    symmetric sampling, which draws half), so
    transitions the actor cannot produce yet (recoveries from steep starts) reach the critic
    from the first update. A bare name is one of the packaged files (uav_agent/data/demos,
    ``sc1_recoveries``), a relative path is taken from the working directory; read when the
    learner is built (again on resume)."""
    demo_ratio: float = 0.25
    """Share of each batch drawn from ``demos``, in (0, 1) (unused without them)."""
    augment_mirror: bool = False
    """Replace each sampled transition by a random one of its four mirror images
    (uav_agent.symmetry: reflections through the vertical planes of the target; SC0 groups
    only): four transitions for each one flown, the same policy on mirrored starts."""
    critic_layer_norm: bool = False
    """Layer normalisation after every hidden layer of the critics (and their targets), before
    the activation (Ball et al. 2023, RLPD; Nauman et al. 2024): bounded critic features. On
    SC0 it steadied the late periodic checks (docs/learner_sweep.md); it costs ~25 % of the
    update rate."""
    caps_temporal: float = 0.0
    """CAPS temporal smoothness weight (Mysore et al. 2021): adds
    ``caps_temporal * mean ||tanh(mu(s')) - tanh(mu(s))||`` to the actor loss (0 = off)."""
    caps_spatial: float = 0.0
    """CAPS spatial smoothness weight: adds ``caps_spatial * mean ||tanh(mu(s + e)) -
    tanh(mu(s))||``, e ~ N(0, ``caps_sigma``^2) on the enabled observation values (0 = off):
    it lowers the deterministic policy's gain (against limit cycles)."""
    caps_sigma: float = 0.05
    """Std of the spatial-smoothness perturbation [observation units]."""
    actor_ema: float = 0.0
    """Polyak factor of an averaged copy of the actor, updated after every actor step (0 =
    off). When on, the averaged actor is the deterministic policy: evaluation, the best-actor
    selection and the deployment checkpoint use it; exploration keeps the online actor."""

    @property
    def shapes_anchor(self):
        """Name of the option that shapes the anchor ('' if none; each needs the rangers)."""
        for name in ('anchor_release', 'anchor_free_space', 'anchor_avoid_gain'):
            if getattr(self, name):
                return name
        return ''

    def __post_init__(self):
        """Validate values."""
        if self.variant not in ('modern', 'thesis'):
            raise AgentConfigError(f"sac.variant: {self.variant!r} is not 'modern' or 'thesis'")
        if not self.anchor_weight >= 0:
            raise AgentConfigError(f'sac.anchor_weight must be >= 0, got {self.anchor_weight}')
        if not 0.0 <= self.anchor_release <= 1.0:
            raise AgentConfigError(f'sac.anchor_release must be in [0, 1], got '
                                   f'{self.anchor_release}')
        if not self.anchor_avoid_gain >= 0:
            raise AgentConfigError(f'sac.anchor_avoid_gain must be >= 0, got '
                                   f'{self.anchor_avoid_gain}')
        if not 0.0 <= self.anchor_release_tilt <= 180.0:
            raise AgentConfigError(f'sac.anchor_release_tilt must be in [0, 180] deg, got '
                                   f'{self.anchor_release_tilt}')
        if not 0.0 < self.demo_ratio < 1.0:
            raise AgentConfigError(f'sac.demo_ratio must be in (0, 1), got {self.demo_ratio}')
        if not isinstance(self.demos, str):
            raise AgentConfigError(f'sac.demos must be a file path or \'\', got '
                                   f'{self.demos!r}')
        if self.demos and not 1 <= round(self.demo_ratio * self.batch_size) < self.batch_size:
            raise AgentConfigError(f'sac.demo_ratio {self.demo_ratio} of a batch of '
                                   f'{self.batch_size} draws no demonstration or no replay row')
        if self.anchor_release_tilt > 0 and self.anchor_weight == 0:
            raise AgentConfigError('sac.anchor_release_tilt shapes the anchor: it needs '
                                   'anchor_weight > 0')
        if self.shapes_anchor and self.anchor_weight == 0:
            raise AgentConfigError(f'sac.{self.shapes_anchor} shapes the anchor: it needs '
                                   f'anchor_weight > 0')
        if self.anchor_weight > 0 and self.variant == 'thesis':
            raise AgentConfigError("sac.anchor_weight: the anchor is a term of the 'modern' "
                                   "variant's actor loss; variant 'thesis' has none")
        if self.anchor_avoid_gain > 0 and (self.anchor_release > 0 or self.anchor_free_space):
            raise AgentConfigError('sac.anchor_avoid_gain replaces the anchor\'s target: it '
                                   'does not combine with anchor_release / anchor_free_space')
        for key in ('lr', 'alpha'):
            if not getattr(self, key) > 0:
                raise AgentConfigError(f'sac.{key} must be > 0, got {getattr(self, key)}')
        if self.actor_delay_updates < 0 or (self.actor_delay_updates and
                                            self.variant != 'modern'):
            raise AgentConfigError(f'sac.actor_delay_updates must be >= 0 (and 0 with the '
                                   f'thesis variant), got {self.actor_delay_updates}')
        for key in ('batch_size', 'buffer_size'):
            if getattr(self, key) < 1:
                raise AgentConfigError(f'sac.{key} must be >= 1, got {getattr(self, key)}')
        if self.batch_size > self.buffer_size:
            raise AgentConfigError(f'sac.batch_size {self.batch_size} exceeds buffer_size '
                                   f'{self.buffer_size}')
        if not 0.0 < self.gamma <= 1.0:
            raise AgentConfigError(f'sac.gamma must be in (0, 1], got {self.gamma}')
        if not 0.0 < self.tau <= 1.0:
            raise AgentConfigError(f'sac.tau must be in (0, 1], got {self.tau}')
        if self.updates_per_step < 0:
            raise AgentConfigError(f'sac.updates_per_step must be >= 0, got '
                                   f'{self.updates_per_step}')
        for key in ('policy_activation', 'q_activation'):
            if getattr(self, key) not in ACTIVATIONS:
                raise AgentConfigError(f'sac.{key}: {getattr(self, key)!r} not in '
                                       f'{sorted(ACTIVATIONS)}')
        if self.lr_decay_steps < 0 or not self.lr_end > 0:
            raise AgentConfigError(f'sac.lr_decay_steps must be >= 0 and sac.lr_end > 0, got '
                                   f'{self.lr_decay_steps} and {self.lr_end}')
        if self.entropy_anneal_steps < 0:
            raise AgentConfigError(f'sac.entropy_anneal_steps must be >= 0, got '
                                   f'{self.entropy_anneal_steps}')
        for key in ('caps_temporal', 'caps_spatial'):
            if getattr(self, key) < 0:
                raise AgentConfigError(f'sac.{key} must be >= 0, got {getattr(self, key)}')
        if not self.caps_sigma > 0:
            raise AgentConfigError(f'sac.caps_sigma must be > 0, got {self.caps_sigma}')
        if self.alpha_min < 0:
            raise AgentConfigError(f'sac.alpha_min must be >= 0, got {self.alpha_min}')
        if not 0.0 <= self.actor_ema < 1.0:
            raise AgentConfigError(f'sac.actor_ema must be in [0, 1), got {self.actor_ema}')
        if self.num_q < 1:
            raise AgentConfigError(f'sac.num_q must be >= 1, got {self.num_q}')
        object.__setattr__(self, 'policy_hidden', tuple(int(h) for h in self.policy_hidden))
        object.__setattr__(self, 'q_hidden', tuple(int(h) for h in self.q_hidden))


#: Table 4.2 exactly, with the reference code's SAC v1 (V + target V, fixed alpha = 1, tau 0.01,
#: learning once the buffer holds one batch). Two Q networks as Algorithm 2.1 line 10.
THESIS = SACConfig(variant='thesis', batch_size=4000, buffer_size=5_000_000, gamma=0.99,
                   lr=1e-4, tau=0.01, updates_per_step=1.0, learning_starts=4000,
                   policy_hidden=(64, 64), policy_activation='tanh', q_hidden=(256, 256),
                   q_activation='relu', num_q=2, alpha=1.0, auto_alpha=False)

#: Tuned for wall time on a 2-core CPU; each departure from THESIS and why:
FAST = SACConfig(
    variant='modern',            # twin Q + auto temperature: no alpha to tune per reward scale
    batch_size=256,              # 16x cheaper updates; SAC benchmarks learn well at 256
    buffer_size=300_000,         # holds the whole run (< 300 k steps): nothing is forgotten
    gamma=0.99,
    lr=1e-3,                     # small nets, few updates: 1e-4 learns too slowly in minutes
    tau=0.005,                   # standard modern value; targets lag less noise than 0.01 v1
    updates_per_step=1.0,
    learning_starts=2_000,       # a few random episodes to seed the critics, then learn
    policy_hidden=(64, 64), policy_activation='tanh',
    q_hidden=(128, 128),         # 4x cheaper than 256-256 with no loss on this 22-value task
    q_activation='relu', alpha=0.2, auto_alpha=True, target_entropy=-4.0)

PRESETS = {'thesis': THESIS, 'fast': FAST}


def preset(name, **overrides):
    """Return the SACConfig of preset ``name`` with ``overrides`` applied (keys checked)."""
    if name not in PRESETS:
        raise AgentConfigError(f'unknown SAC preset {name!r}; expected one of {sorted(PRESETS)}')
    unknown = set(overrides) - set(SACConfig.__dataclass_fields__)
    if unknown:
        raise AgentConfigError(f'unknown SAC keys {sorted(unknown)}')
    return replace(PRESETS[name], **overrides)


class EnsembleLinear(nn.Module):
    """E independent linear layers evaluated at once: (E, B, in) -> (E, B, out)."""

    def __init__(self, ensemble, in_features, out_features, generator=None):
        """Weights initialised as nn.Linear does (uniform +-1/sqrt(in)), per member."""
        super().__init__()
        bound = 1.0 / math.sqrt(in_features)
        w = torch.empty(ensemble, in_features, out_features)
        w.uniform_(-bound, bound, generator=generator)
        b = torch.empty(ensemble, 1, out_features).uniform_(-bound, bound, generator=generator)
        self.weight = nn.Parameter(w)
        self.bias = nn.Parameter(b)

    def forward(self, x):
        """(E, B, in) -> (E, B, out)."""
        return torch.baddbmm(self.bias, x, self.weight)


class EnsembleLayerNorm(nn.Module):
    """Layer normalisation over the features of each member, with a per-member affine."""

    def __init__(self, ensemble, features):
        """Gain 1, shift 0 (as nn.LayerNorm starts)."""
        super().__init__()
        self.weight = nn.Parameter(torch.ones(ensemble, 1, features))
        self.bias = nn.Parameter(torch.zeros(ensemble, 1, features))
        self.features = features

    def forward(self, x):
        """(E, B, F) -> (E, B, F)."""
        return torch.addcmul(self.bias, nn.functional.layer_norm(x, (self.features,)),
                             self.weight)


class Critic(nn.Module):
    """E soft-Q (input obs+action) or value (input obs) networks as one ensemble."""

    def __init__(self, ensemble, in_dim, hidden, activation, generator=None, layer_norm=False):
        """MLP ``in_dim -> hidden... -> 1`` per member (LayerNorm before each activation)."""
        super().__init__()
        dims = (in_dim,) + tuple(hidden)
        layers = []
        for a, b in zip(dims[:-1], dims[1:]):
            layers.append(EnsembleLinear(ensemble, a, b, generator))
            if layer_norm:
                layers.append(EnsembleLayerNorm(ensemble, b))
            layers.append(ACTIVATIONS[activation]())
        layers.append(EnsembleLinear(ensemble, dims[-1], 1, generator))
        self.net = nn.Sequential(*layers)
        self.ensemble = ensemble

    def forward(self, x):
        """(B, in) -> (E, B)."""
        return self.net(x.unsqueeze(0).expand(self.ensemble, -1, -1)).squeeze(-1)


def _linear(a, b, generator):
    layer = nn.Linear(a, b)
    bound = 1.0 / math.sqrt(a)
    with torch.no_grad():
        layer.weight.uniform_(-bound, bound, generator=generator)
        layer.bias.uniform_(-bound, bound, generator=generator)
    return layer


class Actor(nn.Module):
    """Tanh-squashed Gaussian policy: obs (B, obs_dim) -> action (B, act_dim) in [-1, 1]."""

    def __init__(self, obs_dim, act_dim, hidden, activation, generator=None):
        """MLP trunk, then mean and log-std heads."""
        super().__init__()
        dims = (obs_dim,) + tuple(hidden)
        layers = []
        for a, b in zip(dims[:-1], dims[1:]):
            layers += [_linear(a, b, generator), ACTIVATIONS[activation]()]
        self.trunk = nn.Sequential(*layers)
        self.mu = _linear(dims[-1], act_dim, generator)
        self.log_std = _linear(dims[-1], act_dim, generator)
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.hidden, self.activation = tuple(hidden), activation

    def forward(self, obs):
        """Deterministic action tanh(mu) (B, act_dim)."""
        return torch.tanh(self.mu(self.trunk(obs)))

    def sample(self, obs, generator=None, with_mean=False):
        """Reparameterised sample: (action (B, A), log-prob (B,)) with the tanh correction.

        ``with_mean``: also return the deterministic action tanh(mu) (B, A) of the same pass
        (what :meth:`forward` computes, without a second pass through the trunk).
        """
        h = self.trunk(obs)
        mu = self.mu(h)
        log_std = self.log_std(h).clamp(LOG_STD_MIN, LOG_STD_MAX)
        std = log_std.exp()
        eps = torch.randn(mu.shape, generator=generator)
        u = mu + std * eps
        a = torch.tanh(u)
        log_prob = (-0.5 * eps.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        # log(1 - tanh(u)^2), numerically stable form
        squash = 2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u))
        log_prob = log_prob - squash.sum(-1)
        if with_mean:
            return a, log_prob, torch.tanh(mu)
        return a, log_prob


def _polyak(target, source, tau):
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters()):
            t.mul_(1.0 - tau).add_(s, alpha=tau)


class SAC:
    """The learner: networks, optimisers, temperature, ``act`` and ``update``."""

    def __init__(self, config: SACConfig, obs_dim, act_dim, generator: torch.Generator,
                 rangers=None, teacher=None):
        """Build every network from ``generator`` (seeded by the caller).

        ``rangers``: a :class:`uav_agent.obstacles.RangerFloor` (what the rangers read without
        obstacles), required by ``anchor_release`` and ``anchor_free_space``; ``teacher``: the
        observation shift of ``anchor_avoid_gain`` (obs -> obs, e.g.
        :class:`uav_agent.avoidance.ObservationShift`), required by it.
        """
        uses = config.anchor_release > 0 or config.anchor_free_space
        if uses and rangers is None:
            raise AgentConfigError('sac.anchor_release / anchor_free_space need the rangers\' '
                                   'floor model')
        if config.anchor_avoid_gain > 0 and teacher is None:
            raise AgentConfigError('sac.anchor_avoid_gain needs the avoidance\'s observation '
                                   'shift')
        self.config = config
        self._rangers = rangers if uses else None
        self._teacher = teacher if config.anchor_avoid_gain > 0 else None
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.generator = generator
        c = config
        self.actor = Actor(obs_dim, act_dim, c.policy_hidden, c.policy_activation, generator)
        self.actor_avg = None
        if c.actor_ema > 0:
            self.actor_avg = Actor(obs_dim, act_dim, c.policy_hidden, c.policy_activation)
            self.actor_avg.load_state_dict(self.actor.state_dict())
            self.actor_avg.requires_grad_(False)
        self.anchor = None
        """Frozen start actor of ``anchor_weight`` (a copy of the initial actor until
        :meth:`set_anchor`)."""
        if c.anchor_weight > 0:
            self.anchor = Actor(obs_dim, act_dim, c.policy_hidden, c.policy_activation)
            self.set_anchor()
        n_q = 2 if c.variant == 'modern' else c.num_q
        critic = functools.partial(Critic, hidden=c.q_hidden, activation=c.q_activation,
                                   layer_norm=c.critic_layer_norm)
        self.q = critic(n_q, obs_dim + act_dim, generator=generator)
        if c.variant == 'modern':
            self.q_target = critic(n_q, obs_dim + act_dim)
            self.q_target.load_state_dict(self.q.state_dict())
            self.q_target.requires_grad_(False)
            self.v = self.v_target = None
        else:
            self.q_target = None
            self.v = critic(1, obs_dim, generator=generator)
            self.v_target = critic(1, obs_dim)
            self.v_target.load_state_dict(self.v.state_dict())
            self.v_target.requires_grad_(False)
        self.log_alpha = torch.tensor(math.log(c.alpha), requires_grad=c.auto_alpha and
                                      c.variant == 'modern')
        # fused Adam: one kernel per optimiser step (2.5x faster than the default loop on CPU)
        adam = functools.partial(torch.optim.Adam, lr=c.lr, fused=True)
        self.actor_opt = adam(self.actor.parameters())
        self.q_opt = adam(self.q.parameters())
        self.v_opt = adam(self.v.parameters()) if self.v is not None else None
        self.alpha_opt = adam([self.log_alpha]) if self.log_alpha.requires_grad else None
        self.updates = 0
        """Gradient steps taken."""
        self.target_entropy = c.target_entropy
        """Target entropy in use (the learner anneals it, see ``entropy_anneal_steps``)."""
        self._obs_t = torch.zeros(1, obs_dim)
        self.last_info = {}
        """Losses of the last update as 0-d tensors (no .item() sync on the hot path)."""

    @property
    def alpha(self):
        """Current temperature (float)."""
        return float(self.log_alpha.detach().exp())

    def anchor_gate(self, obs):
        """Per-sample factor (B,) of the anchor's weight.

        1 far from obstacles, falling linearly to 0 where the obstacle proximity reaches
        ``anchor_release``.
        """
        near = self._rangers.obstacle_proximity(obs)
        return (1.0 - near / self.config.anchor_release).clamp(0.0, 1.0)

    def tilt_gate(self, obs):
        """Per-sample factor (B,) of the anchor's weight from the tilt (``anchor_release_tilt``).

        1 up to half the angle, 0 from the angle on; the cosine of the tilt is the rotation
        matrix's (base_link -> world, row-major in the observation) last entry.
        """
        cos_tilt = obs[:, _COS_TILT].clamp(-1.0, 1.0)
        tilt = torch.rad2deg(torch.acos(cos_tilt))
        full = self.config.anchor_release_tilt
        return ((full - tilt) / (0.5 * full)).clamp(0.0, 1.0)

    def set_anchor(self):
        """Freeze the current actor as the anchor of ``anchor_weight`` (no-op when off)."""
        if self.anchor is not None:
            self.anchor.load_state_dict(self.actor.state_dict())
            self.anchor.requires_grad_(False)

    @property
    def policy(self):
        """The deterministic policy's actor: the averaged one when ``actor_ema`` is on."""
        return self.actor_avg if self.actor_avg is not None else self.actor

    def act(self, obs, deterministic=False, out=None):
        """One action (act_dim,) float32 in [-1, 1] for obs (obs_dim,) float32."""
        with torch.inference_mode():
            self._obs_t[0].copy_(torch.from_numpy(np.asarray(obs, dtype=np.float32)))
            if deterministic:
                a = self.policy(self._obs_t)
            else:
                a, _ = self.actor.sample(self._obs_t, self.generator)
        a = a[0].numpy()
        if out is not None:
            out[:] = a
            return out
        return a.copy()

    def set_lr(self, lr):
        """Set the learning rate of every optimiser."""
        for opt in (self.actor_opt, self.q_opt, self.v_opt, self.alpha_opt):
            if opt is not None:
                for group in opt.param_groups:
                    group['lr'] = lr

    def _step(self, opt, loss, params):
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.config.grad_clip > 0:
            nn.utils.clip_grad_norm_(params, self.config.grad_clip)
        opt.step()

    def _caps_loss(self, obs, next_obs, mean):
        """CAPS temporal + spatial smoothness of ``mean``, tanh(mu) of ``obs``; None when off."""
        c = self.config
        if c.caps_temporal <= 0 and c.caps_spatial <= 0:
            return None
        loss = mean.new_zeros(())
        if c.caps_temporal > 0:
            loss = loss + c.caps_temporal * (self.actor(next_obs) - mean).norm(dim=-1).mean()
        if c.caps_spatial > 0:
            # perturb only the values the stage enables (disabled groups read exactly 0)
            live = (obs != 0).any(0).to(obs.dtype)
            noise = torch.randn(obs.shape, generator=self.generator) * (c.caps_sigma * live)
            loss = loss + c.caps_spatial * (self.actor(obs + noise) - mean).norm(dim=-1).mean()
        return loss

    def update(self, batch):
        """One gradient step on ``batch`` = (obs, act, rew, next_obs, terminated) tensors.

        Shapes: obs/next_obs (B, obs_dim), act (B, act_dim), rew (B,), terminated (B,) float
        (1 = terminal: no bootstrap; truncated transitions carry 0 and are bootstrapped).
        Returns ``last_info`` (dict of 0-d tensors).
        """
        obs, act, rew, next_obs, term = batch
        c = self.config
        alpha = self.log_alpha.detach().exp()
        not_done = 1.0 - term
        if c.variant == 'modern':
            with torch.no_grad():
                a2, logp2 = self.actor.sample(next_obs, self.generator)
                q_next = self.q_target(torch.cat([next_obs, a2], -1)).min(0).values
                y = rew + c.gamma * not_done * (q_next - alpha * logp2)
            q = self.q(torch.cat([obs, act], -1))
            q_loss = 0.5 * (q - y.unsqueeze(0)).pow(2).mean(1).sum()
            self._step(self.q_opt, q_loss, self.q.parameters())
            if self.updates < c.actor_delay_updates:
                return self._critic_only(q_loss, q)
            # actor (critic frozen for this pass)
            self.q.requires_grad_(False)
            a_pi, logp, mean = self.actor.sample(obs, self.generator, with_mean=True)
            q_pi = self.q(torch.cat([obs, a_pi], -1)).min(0).values
            actor_loss = (alpha * logp - q_pi).mean()
            smooth = self._caps_loss(obs, next_obs, mean)
            if smooth is not None:
                actor_loss = actor_loss + smooth
            anchor = None
            if self.anchor is not None:
                at, now = obs, mean
                if c.anchor_free_space:
                    at = self._rangers.without_obstacles(obs)
                    now = self.actor(at)
                with torch.no_grad():
                    a0 = self.anchor(at if self._teacher is None else self._teacher(obs))
                anchor = (now - a0).pow(2).sum(-1)
                if c.anchor_release > 0:
                    anchor = anchor * self.anchor_gate(obs)
                if c.anchor_release_tilt > 0:
                    anchor = anchor * self.tilt_gate(obs)
                anchor = anchor.mean()
                actor_loss = actor_loss + c.anchor_weight * anchor
            self._step(self.actor_opt, actor_loss, self.actor.parameters())
            self.q.requires_grad_(True)
            if self.alpha_opt is not None:
                alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
                self.alpha_opt.zero_grad(set_to_none=True)
                alpha_loss.backward()
                self.alpha_opt.step()
                if c.alpha_min > 0:
                    with torch.no_grad():
                        self.log_alpha.clamp_(min=math.log(c.alpha_min))
            _polyak(self.q_target, self.q, c.tau)
            self.last_info = {'loss/q': q_loss.detach(), 'loss/actor': actor_loss.detach(),
                              'q/mean': q_pi.detach().mean(), 'entropy': -logp.detach().mean()}
            if smooth is not None:
                self.last_info['loss/caps'] = smooth.detach()
            if anchor is not None:
                self.last_info['loss/anchor'] = anchor.detach()
        else:
            # Algorithm 2.1: J_V, J_Q (each Q), policy, Polyak on V
            a_pi, logp, mean = self.actor.sample(obs, self.generator, with_mean=True)
            q_pi_all = self.q(torch.cat([obs, a_pi], -1))
            q_pi = q_pi_all.min(0).values
            v = self.v(obs)[0]
            v_loss = 0.5 * (v - (q_pi - alpha * logp).detach()).pow(2).mean()
            self._step(self.v_opt, v_loss, self.v.parameters())
            with torch.no_grad():
                y = rew + c.gamma * not_done * self.v_target(next_obs)[0]
            q = self.q(torch.cat([obs, act], -1))
            q_loss = 0.5 * (q - y.unsqueeze(0)).pow(2).mean(1).sum()
            self._step(self.q_opt, q_loss, self.q.parameters())
            self.q.requires_grad_(False)
            q_pi = self.q(torch.cat([obs, a_pi], -1)).min(0).values
            actor_loss = (alpha * logp - q_pi).mean()
            smooth = self._caps_loss(obs, next_obs, mean)
            if smooth is not None:
                actor_loss = actor_loss + smooth
            self._step(self.actor_opt, actor_loss, self.actor.parameters())
            self.q.requires_grad_(True)
            _polyak(self.v_target, self.v, c.tau)
            self.last_info = {'loss/q': q_loss.detach(), 'loss/v': v_loss.detach(),
                              'loss/actor': actor_loss.detach(), 'q/mean': q_pi.detach().mean(),
                              'entropy': -logp.detach().mean()}
        if self.actor_avg is not None:
            _polyak(self.actor_avg, self.actor, c.actor_ema)
        self.updates += 1
        return self.last_info

    def _critic_only(self, q_loss, q):
        """Finish an update of the critic warm-up (``actor_delay_updates``)."""
        _polyak(self.q_target, self.q, self.config.tau)
        self.last_info = {'loss/q': q_loss.detach(), 'q/mean': q.detach().mean()}
        self.updates += 1
        return self.last_info

    # state for checkpoints ---------------------------------------------------------------
    def modules(self):
        """Name -> module/optimiser of everything with state."""
        out = {'actor': self.actor, 'q': self.q, 'actor_opt': self.actor_opt,
               'q_opt': self.q_opt}
        if self.q_target is not None:
            out['q_target'] = self.q_target
        if self.actor_avg is not None:
            out['actor_avg'] = self.actor_avg
        if self.anchor is not None:
            out['anchor'] = self.anchor
        if self.v is not None:
            out.update(v=self.v, v_target=self.v_target, v_opt=self.v_opt)
        if self.alpha_opt is not None:
            out['alpha_opt'] = self.alpha_opt
        return out


def _schedule(start, end, steps, config, env_steps):
    if steps <= 0:
        return start
    f = min(1.0, max(0.0, (env_steps - config.learning_starts) / steps))
    return start + f * (end - start)


def lr_at(config: SACConfig, env_steps):
    """Learning rate of the schedule after ``env_steps`` environment steps."""
    return _schedule(config.lr, config.lr_end, config.lr_decay_steps, config, env_steps)


def target_entropy_at(config: SACConfig, env_steps):
    """Target entropy of the schedule after ``env_steps`` environment steps [nats]."""
    return _schedule(config.target_entropy, config.target_entropy_end,
                     config.entropy_anneal_steps, config, env_steps)


def default_generator(seed):
    """Return a torch.Generator seeded with ``seed`` (None = nondeterministic)."""
    g = torch.Generator()
    if seed is not None:
        g.manual_seed(int(seed))
    else:
        g.seed()
    return g
