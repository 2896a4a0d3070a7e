"""Analytic policy gradients through the rigid model of the airframe (torch, no rclpy).

Every stage actor fails from steep starts near the flight limit within the first second
(docs/curriculum.md, "Where they fail"); SAC fine-tuning, retried starts, searched demonstrations
and a DAgger round labelled by a search have not taught the recovery. ``uav_sim.rigid_model`` is
the world's free flight to rounding; :class:`TorchRigidModel` is the same integration in torch, so
the return of an actor's first ``horizon`` steps from a batch of starts is a differentiable
function of its weights and can be climbed directly (the short-horizon analytic gradient of
SHAC, Xu et al. 2022, without its learnt critic): the loss of :func:`rollout_loss` is the
stage reward (thesis eq. 4.3 with the stage's options) minus a smooth stand-in for the
terminal penalty (a quadratic barrier that reaches the penalty at the flight limit, the floor
or a static body, and is 0 beyond ``barrier_margin`` inside), and :func:`anchor_loss` holds
the actor to its start's actions on states of the start's own flights elsewhere. Where
that gradient stalls (a start the actor fails whatever its small changes), :func:`rescue`
searches open-loop action sequences that survive it in the same model: a teacher whose
actions the actor can be pulled toward (:func:`anchor_loss` on the rescue's states).

What the model does not have is given from outside, without gradient: the ranger readings
(a callable that casts the rays of each state, e.g. in a PyBullet world of the scene). Stages
whose observation has camera codes are refused (no images in the model); an actor that reads
no codes may still be flown in a scene with obstacles (SC2's, with SC1's observation). SC3's
people walk their paths as in the world (:class:`TorchPeople`); they are obstacles there and
the rangers see them. Frames and units as ``uav_sim.rigid_model``.
"""
from dataclasses import dataclass

import numpy as np
import torch

from uav_agent.errors import AgentConfigError
from uav_agent.observation import (IMAGE_GROUPS, OBS_DIM, RANGE_MAX, SLICES, STAGES,
                                   stage_mask)
from uav_sim.airframe import GRAVITY


def rotation_matrices(q):
    """Body-to-world rotation matrices (N, 3, 3) of unit quaternions (N, 4) x, y, z, w."""
    x, y, z, w = q.unbind(1)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    return torch.stack([
        torch.stack([1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)], dim=-1),
        torch.stack([2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)], dim=-1),
        torch.stack([2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)], dim=-1)], dim=1)


def _turn(q, angle):
    """Turn quaternions (N, 4) by world-frame rotation vectors (N, 3); smooth at angle 0."""
    theta = torch.sqrt((angle * angle).sum(1) + 1e-24)
    half = 0.5 * theta
    scale = torch.sin(half) / theta
    dx, dy, dz = (angle * scale[:, None]).unbind(1)
    dw = torch.cos(half)
    x, y, z, w = q.unbind(1)
    out = torch.stack([dw * x + dx * w + dy * z - dz * y,
                       dw * y - dx * z + dy * w + dz * x,
                       dw * z + dx * y - dy * x + dz * w,
                       dw * w - dx * x - dy * y - dz * z], dim=1)
    return out / out.norm(dim=1, keepdim=True)


class TorchRigidModel:
    """``uav_sim.rigid_model.RigidModel`` in torch: the same substeps, differentiable."""

    def __init__(self, airframe, physics_hz=240, control_hz=20, dtype=torch.float32):
        from uav_sim.rigid_model import RigidModel
        ref = RigidModel(airframe, physics_hz, control_hz)     # its checks and constants
        self.airframe = airframe
        self.substeps = ref.substeps
        self.dt = ref.dt
        self._h = ref._h
        self._moment, self._yaw, self._inertia = (
            torch.tensor(np.asarray(a), dtype=dtype) for a in (ref._moment, ref._yaw,
                                                               ref._inertia))
        self._mass = ref._mass
        self._coeffs = tuple(float(c) for c in airframe.thrust_coeffs)

    def step(self, p, q, v, w, pwm):
        """State (p, q, v, w) after one control period under ``pwm`` (N, 4) [%] (new tensors)."""
        a2, a1, a0 = self._coeffs
        pwm = pwm.clamp(0.0, 100.0)
        thrust = (a2 * pwm + a1) * pwm + a0                                   # (N, 4)
        total = thrust.sum(1)
        torque = torch.cat([thrust @ self._moment, (pwm @ self._yaw)[:, None]], dim=1)
        h, inertia = self._h, self._inertia
        down = torch.zeros_like(v)
        down[:, 2] = GRAVITY
        for _ in range(self.substeps):
            rot = rotation_matrices(q)
            v = v + h * (rot[:, :, 2] * (total / self._mass)[:, None] - down)
            w = w + h * (torque - torch.cross(w, w * inertia, dim=1)) / inertia
            p = p + h * v
            q = _turn(q, torch.einsum('nij,nj->ni', rot, w) * h)
        return p, q, v, w


class TorchObservation:
    """:class:`uav_agent.observation.ObservationBuilder`'s vector from model states (B, 54).

    Same groups, order and scaling; the rangers (B, 10) [m, +inf = nothing] and the inside
    flag come in from outside (no gradient). Refuses a stage with camera codes.
    """

    def __init__(self, config):
        """``config``: the actor's ObservationConfig."""
        if any(name in IMAGE_GROUPS for name in STAGES[config.stage]):
            raise AgentConfigError(f'uav_agent.apg: stage {config.stage} reads camera codes, '
                                   'which the rigid model has no images for')
        self.config = config
        self.mask = torch.as_tensor(stage_mask(config.stage), dtype=torch.float32)
        self._enabled = set(STAGES[config.stage])

    def __call__(self, p, q, v, w, target, last_action, ranges, inside, path):
        """Observation (B, 54) float32; ``path`` (B,) the path flown so far [m]."""
        cfg = self.config
        en = self._enabled
        n = p.shape[0]
        rot = rotation_matrices(q)
        err = p - target
        if cfg.position_clip > 0:
            norm = torch.sqrt((err * err).sum(1, keepdim=True) + 1e-12)
            err = err * torch.clamp(cfg.position_clip / norm, max=1.0)
        if cfg.position_knee > 0:
            k = cfg.position_knee
            err = torch.sign(err) * k * torch.log1p(err.abs() / k)
        vel = v if cfg.velocity_frame == 'world' else torch.einsum('nji,nj->ni', rot, v)
        parts = [err * cfg.position_scale, rot.reshape(n, 9), w * cfg.rate_scale,
                 vel * cfg.velocity_scale, last_action]
        zeros = p.new_zeros
        if 'UAV_Ultrasonic_Sensors' in en:
            r = torch.nan_to_num(torch.as_tensor(ranges, dtype=p.dtype), posinf=RANGE_MAX)
            r = r.clamp(max=RANGE_MAX) / RANGE_MAX
            parts.append(1.0 - r if cfg.ranger_encoding == 'proximity' else r)
        else:
            parts.append(zeros(n, 10))
        parts.append(torch.as_tensor(inside, dtype=p.dtype).reshape(n, 1)
                     if 'UAV_Global_Limit' in en else zeros(n, 1))
        parts.append((path * cfg.path_scale).reshape(n, 1) if 'UAV_Travelled_Path' in en
                     else zeros(n, 1))
        parts.append(zeros(n, SLICES['UAV_Position_Env'].start
                           - SLICES['UAV_Last_Floor_Image'].start))
        parts.append(p * cfg.env_position_scale if 'UAV_Position_Env' in en else zeros(n, 3))
        out = torch.cat(parts, dim=1)
        assert out.shape[1] == OBS_DIM
        return out * self.mask.to(out.dtype)


class TorchObstacles:
    """Signed clearance (N,) [m] of vehicles to a scene's static boxes, cylinders and spheres.

    Each body's signed distance to the position (negative inside), less, with
    ``hull_half_extents``, the hull box's support along the direction away from the body (its
    extent that way: exact against a flat face, the box's own attitude counted), less
    ``clearance``; the smallest over the bodies. Without the hull, a position grown by
    ``clearance`` alone (``uav_sim.rigid_model.StaticObstacles.hits`` grows boxes per axis, so
    it also hits within sqrt(3) x ``clearance`` of a corner). +inf without bodies.
    Differentiable almost everywhere.
    """

    def __init__(self, scene, clearance=0.0, hull_half_extents=None):
        from uav_common.convert import quat_to_matrix, rpy_to_quat
        self.clearance = float(clearance)
        self.hull = None if hull_half_extents is None else torch.as_tensor(
            np.asarray(hull_half_extents, dtype=np.float64), dtype=torch.float32)
        self._shapes = []
        for body in scene.bodies:
            if body.shape == 'plane':
                continue
            rot = torch.as_tensor(quat_to_matrix(rpy_to_quat(body.rpy)), dtype=torch.float32)
            self._shapes.append((body.shape, torch.as_tensor(body.position, dtype=torch.float32),
                                 rot, torch.as_tensor(body.size, dtype=torch.float32)))

    def __call__(self, p, rot=None):
        """Return the signed clearance (N,) of positions ``p`` (N, 3).

        ``rot`` (N, 3, 3) body -> world, needed with the hull.
        """
        if self.hull is not None and rot is None:
            raise ValueError('TorchObstacles with a hull box needs the rotations')
        best = torch.full((p.shape[0],), float('inf'), dtype=p.dtype)
        for body in self._shapes:
            d = _body_sdf(body, p)
            if self.hull is not None:
                with torch.enable_grad():
                    probe = p.detach().requires_grad_(True)
                    away, = torch.autograd.grad(_body_sdf(body, probe).sum(), probe)
                d = d - support(rot, away, self.hull.to(p.dtype))
            best = torch.minimum(best, d)
        return best - self.clearance


def support(rot, direction, half_extents):
    """Return the extent (N,) [m] of boxes along ``direction`` (N, 3).

    The boxes: ``half_extents`` (3,), attitudes ``rot`` (N, 3, 3) body -> world; the direction
    is normalised here (no gradient through it).
    """
    n = direction.detach()
    n = n / n.norm(dim=1, keepdim=True).clamp(min=1e-12)
    return (torch.einsum('nji,nj->ni', rot.to(n.dtype), n).abs()
            * half_extents.to(n.dtype)).sum(1)


def _body_sdf(body, p):
    """Signed distance (N,) of positions ``p`` to one body (shape, centre, rotation, size)."""
    shape, centre, rot, size = body
    local = (p - centre.to(p.dtype)) @ rot.to(p.dtype)
    size = size.to(p.dtype)
    if shape == 'box':
        return _box_sdf(local, size)
    if shape == 'cylinder':
        radial = torch.sqrt(local[:, 0] ** 2 + local[:, 1] ** 2 + 1e-12) - size[0]
        axial = local[:, 2].abs() - size[1] / 2
        return _sdf(torch.stack([radial, axial], dim=1))
    return torch.sqrt((local * local).sum(1) + 1e-12) - size[0]


def _box_sdf(local, half):
    """Signed distance of points (N, k) to a centred box of half sizes ``half`` (k,)."""
    return _sdf(local.abs() - half)


def _sdf(q):
    """Signed distance from per-axis excesses q (N, k) over a box's faces (> 0: outside)."""
    outside = torch.sqrt((q.clamp(min=0.0) ** 2).sum(1) + 1e-12)
    inside = q.max(dim=1).values.clamp(max=0.0)
    return torch.where((q > 0).any(dim=1), outside, inside)


class TorchPeople:
    """A scene's walking people in model rollouts: where they stand, the clearance to them.

    Each person is the world's capsule (feet on z = 0) walking its ``PersonPath`` at its speed
    from its episode's phase (``uav_sim.world.World.people_phases``); they do not react to the
    vehicle, so their positions are given (no gradient) and only the vehicle's is
    differentiated.
    """

    def __init__(self, scene, control_hz, hull_half_extents=None):
        """Walk the people of ``scene`` at ``control_hz`` steps per second.

        With ``hull_half_extents`` the clearance is less the hull box's support (as
        :class:`TorchObstacles`), else it is the position's.
        """
        from uav_sim.scene import PersonPath
        self.specs = tuple(scene.people)
        self._paths = [PersonPath(spec) for spec in self.specs]
        self.hull = None if hull_half_extents is None else torch.as_tensor(
            np.asarray(hull_half_extents, dtype=np.float64), dtype=torch.float32)
        self.dt = 1.0 / float(control_hz)

    def positions(self, phases, step):
        """Return where each person stands, (N, P, 2) numpy [m].

        At control ``step`` (N,) of the episodes whose phases are ``phases`` (N, P).
        """
        phases = np.asarray(phases, dtype=np.float64)
        t = np.asarray(step, dtype=np.float64) * self.dt
        return np.stack([path.xy(phases[:, k] + spec.speed * t) for k, (path, spec) in
                         enumerate(zip(self._paths, self.specs))], axis=1).reshape(
                             len(phases), len(self.specs), 2)

    def __call__(self, p, xy, rot=None):
        """Return the signed clearance (N,) [m] of positions ``p`` (N, 3) to the people.

        The people stand at ``xy`` (N, P, 2); ``rot`` (N, 3, 3) body -> world, needed with
        the hull. +inf without people.
        """
        if self.hull is not None and rot is None:
            raise ValueError('TorchPeople with a hull box needs the rotations')
        best = torch.full((p.shape[0],), float('inf'), dtype=p.dtype)
        xy = torch.as_tensor(xy, dtype=p.dtype)
        for k, spec in enumerate(self.specs):
            dz = p[:, 2] - p[:, 2].detach().clamp(spec.radius, spec.height - spec.radius)
            gap = torch.cat([p[:, :2] - xy[:, k], dz[:, None]], dim=1)     # from the axis
            d = torch.sqrt((gap * gap).sum(1) + 1e-12) - spec.radius
            if self.hull is not None:
                d = d - support(rot, gap, self.hull.to(p.dtype))
            best = torch.minimum(best, d)
        return best


@dataclass(frozen=True)
class ApgConfig:
    """Settings of the analytic policy gradient (:func:`rollout_loss`, :func:`anchor_loss`)."""

    horizon: int = 30
    """Control steps flown through the model per start (1.5 s at 20 Hz)."""
    barrier_margin: float = 0.2
    """[m] the barrier is 0 this far inside the flight limit, the floor and static bodies,
    and reaches the task's terminal penalty on them (quadratic in between, growing beyond)."""
    lookahead_s: float = 0.5
    """[s] after the last step, the barrier also on position + velocity x this (a vehicle
    still flying out at the horizon is charged for it)."""
    anchor_weight: float = 10.0
    """w in + w mean ||a - a_start||^2 on the anchor states (the start actor's flights)."""
    gamma: float = 0.99
    """Discount of the rollout's rewards."""
    reward_weight: float = 1.0
    """Weight of the stage reward in the loss (0: the barrier alone, i.e. only survival)."""
    detour_weight: float = 0.0
    """Per metre of detour, charged each step: the step's length less the distance to the
    target it gains (0 on a straight line at the target, whatever the speed), so a flight's
    sum is its path less its progress, what path efficiency and SPL count (0: off)."""
    progress_weight: float = 0.0
    """Per metre gained on the target, credited each step while the rollout lives (0: off).
    Beyond the task's ``distance_clip`` the stage reward is flat, and the detour charge is 0
    for a vehicle that stalls, so a stall in front of a body costs nothing there; this credit
    makes it cost (the true distance, not clipped). No credit after an end: an end forfeits
    the progress it would have made."""

    def __post_init__(self):
        """Check values."""
        if self.horizon < 1 or self.barrier_margin <= 0 or self.lookahead_s < 0 \
                or self.anchor_weight < 0 or not 0 < self.gamma <= 1 or self.reward_weight < 0 \
                or self.detour_weight < 0 or self.progress_weight < 0:
            raise AgentConfigError(f'uav_agent.apg: bad ApgConfig {self}')


def _limit_clearance(p, bounds):
    """Signed distance (N,) [m] of positions to the flight limit's faces (negative outside)."""
    lo = p.new_tensor([bounds.xmin, bounds.ymin, bounds.zmin])
    hi = p.new_tensor([bounds.xmax, bounds.ymax, bounds.zmax])
    return torch.minimum(p - lo, hi - p).min(dim=1).values


def clearance(p, q, bounds, hull_half_extents, obstacles=None, floor=0.0):
    """Return the smallest signed distance (N,) [m] to the flight limit, floor and bodies.

    The hull's low corner is measured to ``floor``. Negative where the task ends the episode
    (outside the limit, the hull below the floor, the hull into a body: ``obstacles``,
    a :class:`TorchObstacles`, called with the rotations): the model's stand-in for the
    terminal checks of ``uav_agent.evaluation.recovery.model_ends`` (not its ``max_distance``
    and non-finite checks: a rollout of 1.5 s does not fly 19.5 m).
    """
    hull = p.new_tensor(hull_half_extents)
    rot = rotation_matrices(q)
    low = p[:, 2] - rot[:, 2, :].abs() @ hull - floor
    out = torch.minimum(_limit_clearance(p, bounds), low)
    if obstacles is not None:
        out = torch.minimum(out, obstacles(p, rot))
    return out


def barrier(c, margin, penalty):
    """Penalty (N,) of clearances ``c``: 0 beyond ``margin``, ``penalty`` at 0, quadratic."""
    return penalty * (1.0 - c / margin).clamp(min=0.0) ** 2


def stage_reward(task, p, w, target):
    """Return the reward (N,) of eq. 4.3 with the task's distance clip (uav_agent.task.reward).

    No term that needs the velocity (``k_cross_track`` is refused by :func:`rollout_loss`).
    """
    d = torch.sqrt(((target - p) ** 2).sum(1) + 1e-12)
    if task.distance_clip > 0:
        d = d.clamp(max=task.distance_clip)
    return (task.r_alive - task.k_distance * d - task.k_roll * w[:, 0].abs()
            - task.k_pitch * w[:, 1].abs() - task.k_yaw * w[:, 2].abs())


@dataclass
class Starts:
    """A batch of episode starts for :func:`rollout_loss` (torch, float32, world frame)."""

    position: torch.Tensor
    quaternion: torch.Tensor
    velocity: torch.Tensor
    rates: torch.Tensor
    target: torch.Tensor
    last_action: torch.Tensor
    """(N, 4) the last command in action units (PwmMap.to_action of StepState.last_command)."""
    ranges: torch.Tensor
    """(N, 10) the first state's ranger readings [m]."""
    path: torch.Tensor = None
    """(N,) the path flown before the start [m] (None: 0, an episode's first state)."""
    step: torch.Tensor = None
    """(N,) the start's control step since its episode's reset (None: 0)."""
    phases: torch.Tensor = None
    """(N, P) float64, each person's arc length at its episode's step 0 [m]
    (``World.people_phases``; None: no people, P = 0)."""

    def __post_init__(self):
        """Fill the defaults."""
        n = self.position.shape[0]
        if self.path is None:
            self.path = self.position.new_zeros(n)
        if self.step is None:
            self.step = torch.zeros(n, dtype=torch.long)
        if self.phases is None:
            self.phases = torch.zeros((n, 0), dtype=torch.float64)

    @classmethod
    def of(cls, step_states, pwm_map, path=None, phases=None):
        """One start per ``StepState``, via ``BatchState.stack``.

        ``pwm_map``: the actor's PwmMap (the last command back in action units); ``path``:
        (N,) the path flown before each state [m] (None: 0, each an episode's first state);
        ``phases``: (N, P) the people's phases of each state's episode (None: no people).
        """
        from uav_sim.rigid_model import BatchState
        b = BatchState.stack(step_states)

        def f32(a):
            return torch.tensor(np.asarray(a), dtype=torch.float32)
        return cls(f32(b.position), f32(b.quaternion), f32(b.velocity), f32(b.rates),
                   f32([s.target for s in step_states]),
                   f32([pwm_map.to_action(s.last_command) for s in step_states]),
                   f32([s.ranges for s in step_states]),
                   None if path is None else f32(path),
                   torch.tensor([s.step for s in step_states], dtype=torch.long),
                   None if phases is None else torch.tensor(np.asarray(phases, dtype=float)
                                                            .reshape(len(step_states), -1)))

    def take(self, index):
        """Return the starts at ``index``."""
        return Starts(*(getattr(self, f)[index] for f in self.__dataclass_fields__))


def rollout_loss(actor, model, observe, pwm_map, task, bounds, starts, config: ApgConfig,
                 rangers=None, obstacles=None, floor=0.0, people=None, value=None):
    """Fly ``actor`` (deterministic, tanh(mu)) from ``starts`` through ``model``.

    ``observe``: a :class:`TorchObservation`; ``pwm_map``: the actor's PwmMap; ``task``: its
    TaskConfig (reward and terminal penalty); ``rangers``: callable (positions (N, 3),
    rotations (N, 3, 3), numpy) -> ranges (N, 10) [m] for every later state (None: the
    start's readings held), called with ``people=`` (N, P, 2) where ``people`` (a
    :class:`TorchPeople`) walks the starts' people (their clearance is then charged as a
    body's, against where they stand at the step's start and at its end); ``value``:
    callable (observations (N, 54), actions (N, 4)) -> (N,), the value of the state the
    horizon reaches (e.g. the start's soft-Q critics, :func:`critic_value`):
    added discounted, weighted as the reward, for the rollouts still alive (SHAC's form).
    Returns (loss, ended, closest): loss a scalar, minus the mean
    discounted return per step with the barrier in place of the terminal penalty (and each
    step's detour charged, ``config.detour_weight``, and its progress credited,
    ``config.progress_weight``); ended (N,)
    bool, which rollouts reached a negative clearance within the horizon (a model-side count
    of failures); closest (N,) [m], each rollout's smallest clearance up to its end (for
    picking the starts at risk).
    """
    if task.k_cross_track:
        raise AgentConfigError('uav_agent.apg: task.k_cross_track is not modelled')
    if pwm_map.config.mode == 'original':
        # its clip at PWM 0 makes the observed last command max(a, 0), not the action
        raise AgentConfigError("uav_agent.apg: pwm_map mode 'original' is not supported (its "
                               'last command does not read back as the action)')
    hull = model.airframe.hull_half_extents
    penalty = max(task.terminal_penalty, 1.0)
    p, q, v, w = starts.position, starts.quaternion, starts.velocity, starts.rates
    target, last, ranges = starts.target, starts.last_action, starts.ranges
    path = starts.path
    total = p.new_zeros(p.shape[0])
    ended = torch.zeros(p.shape[0], dtype=torch.bool)
    closest = torch.full((p.shape[0],), float('inf'))
    discount = 1.0
    seen = {}
    for k in range(config.horizon):
        with torch.no_grad():
            inside = (_limit_clearance(p, bounds) >= 0).float()
        obs = observe(p, q, v, w, target, last, ranges, inside, path)
        a = actor(obs)
        p_next, q, v, w = model.step(p, q, v, w, pwm_map.to_pwm_torch(a))
        length = torch.sqrt(((p_next - p) ** 2).sum(1) + 1e-12)
        path = path + length
        if config.detour_weight or config.progress_weight:
            gained = (torch.sqrt(((target - p) ** 2).sum(1) + 1e-12)
                      - torch.sqrt(((target - p_next) ** 2).sum(1) + 1e-12))
            total = total - discount * (~ended).float() * (
                config.detour_weight * (length - gained) - config.progress_weight * gained)
        p, last = p_next, a
        c = clearance(p, q, bounds, hull, obstacles, floor)
        if people is not None:
            # the world checks contacts while the people stand where they were at the step's
            # start and moves them after it (the rangers see them moved): both charged
            rot = rotation_matrices(q)
            before = people.positions(starts.phases.numpy(), starts.step.numpy() + k)
            xy = people.positions(starts.phases.numpy(), starts.step.numpy() + k + 1)
            c = torch.minimum(c, torch.minimum(people(p, before, rot), people(p, xy, rot)))
            seen = {'people': xy}
        # as the episode would: the step that ends it is charged (the barrier, at most 4 x
        # the penalty), nothing after it (a model vehicle flies on through the limit)
        alive = (~ended).float()
        closest = torch.where(ended, closest, torch.minimum(closest, c.detach()))
        total = total + discount * alive * (
            config.reward_weight * stage_reward(task, p, w, target)
            - barrier(c.clamp(min=-config.barrier_margin), config.barrier_margin, penalty))
        ended = ended | (c < 0).detach()
        discount *= config.gamma
        if rangers is not None:
            with torch.no_grad():
                ranges = torch.as_tensor(rangers(p.detach().numpy(),
                                                 rotation_matrices(q).detach().numpy(),
                                                 **seen), dtype=p.dtype)
    if value is not None:
        with torch.no_grad():
            inside = (_limit_clearance(p, bounds) >= 0).float()
        obs = observe(p, q, v, w, target, last, ranges, inside, path)
        total = total + discount * (~ended).float() * config.reward_weight * value(
            obs, actor(obs))
    if config.lookahead_s > 0:
        ahead = clearance(p + v * config.lookahead_s, q, bounds, hull, obstacles, floor)
        if people is not None:
            lead = int(round(config.lookahead_s / people.dt))
            ahead = torch.minimum(ahead, people(p + v * config.lookahead_s, people.positions(
                starts.phases.numpy(), starts.step.numpy() + config.horizon + lead),
                rotation_matrices(q)))
        total = total - discount * (~ended).float() * barrier(
            ahead.clamp(min=-config.barrier_margin), config.barrier_margin, penalty)
    loss = -total.mean() / config.horizon
    return loss, ended, closest


def model_of_world(world):
    """Return (model, rangers, scene) for rolling a world out in the rigid model.

    ``model`` a :class:`TorchRigidModel` of its airframe at its rates; ``rangers`` the
    :class:`uav_sim.rigid_model.StaticRangers` ``read`` of its scene; ``scene`` the keyword
    arguments of :func:`rollout_loss` for its bodies, floor and (SC3) walking people, each
    charged with the hull box's clearance.
    """
    from uav_sim.rigid_model import StaticObstacles, StaticRangers
    af, wc = world.airframe, world.config
    half = af.hull_half_extents
    rangers = StaticRangers(world.scene, half, wc.ray_count, wc.ranger_fov, wc.ranger_max_range)
    scene = dict(obstacles=TorchObstacles(world.scene, hull_half_extents=half),
                 floor=StaticObstacles(world.scene, float(np.linalg.norm(half))).floor,
                 people=(TorchPeople(world.scene, wc.control_hz, hull_half_extents=half)
                         if world.scene.people else None))
    return TorchRigidModel(af, wc.physics_hz, wc.control_hz), rangers.read, scene


def critic_value(config, weights):
    """Return the soft-Q value callable (obs, actions) -> (N,) of a checkpoint's critics.

    ``config``: its AgentConfig; ``weights``: ``checkpoint.load_start``'s dict (its target
    critics where stored, else its critics; the ensemble's minimum, as SAC's target). Frozen.
    """
    from uav_agent.sac import Critic
    key = 'q_target' if 'q_target' in weights else 'q'
    if key not in weights:
        raise AgentConfigError('uav_agent.apg: the checkpoint stores no critics')
    c = config.sac
    state = weights[key]
    ensemble = next(iter(state.values())).shape[0]
    critic = Critic(ensemble, OBS_DIM + 4, hidden=c.q_hidden, activation=c.q_activation,
                    layer_norm=c.critic_layer_norm)
    critic.load_state_dict(state)
    critic.requires_grad_(False)
    critic.eval()

    def value(obs, actions):
        return critic(torch.cat([obs, actions], dim=1)).min(0).values
    return value


def anchor_loss(actor, obs, actions):
    """Mean squared distance (scalar) of ``actor``'s actions on ``obs`` to ``actions``."""
    return ((actor(obs) - actions) ** 2).sum(1).mean()


class Recorded(torch.nn.Module):
    """An actor flown by :func:`rollout_loss` with its actions kept.

    ``actions``: one (N, 4) per step, detached (the first guess of an open-loop search).
    """

    def __init__(self, actor):
        super().__init__()
        self.actor, self.actions = actor, []

    def forward(self, obs):
        a = self.actor(obs)
        self.actions.append(a.detach())
        return a

    def sequences(self):
        """Return the kept actions as :class:`OpenLoop` parameters (N, steps, 4)."""
        return open_loop_parameters(torch.stack(self.actions, dim=1))


def open_loop_parameters(actions):
    """Return the :class:`OpenLoop` parameters u that fly ``actions`` (in [-1, 1]): atanh."""
    return torch.atanh(actions.clamp(-0.999, 0.999))


class OpenLoop(torch.nn.Module):
    """Free action sequences (N, H, 4) flown in place of an actor, whatever it observes.

    Step k gives tanh(u[:, k]); reset ``k`` to 0 before each rollout. Records the
    observations it is called with (``seen``) when that is a list.
    """

    def __init__(self, u):
        super().__init__()
        self.u = torch.nn.Parameter(u)
        self.k = 0
        self.seen = None

    def forward(self, obs):
        if self.seen is not None:
            self.seen.append(obs.detach())
        a = torch.tanh(self.u[:, self.k])
        self.k += 1
        return a


def rescue(model, observe, pwm_map, task, bounds, starts, config: ApgConfig, restarts=16,
           iterations=150, lr=0.05, steps=10, generator=None, actor=None, noise=1.5,
           rangers=None, **scene):
    """Search open-loop action sequences that survive ``starts`` in the model: a teacher.

    For each start, ``restarts`` sequences of ``config.horizon`` actions (tanh of free
    parameters drawn N(0, ``noise``^2) from ``generator``; with ``actor``, around what it does
    there: its own rollout's actions, the first sequence exactly, the others with that noise
    added before the tanh, so that the rescue found is near the actor's flight) are climbed
    together by Adam (``lr``, ``iterations`` steps) on :func:`rollout_loss` with the barrier
    alone (no reward, no detour, gamma 1: survival is what the actor misses there), the scene's
    static bodies and people charged as in training (``**scene``). ``rangers`` (as
    :func:`rollout_loss`'s) casts the readings of the actor's rollout and of the observations
    returned; the search itself holds the start's (open loop, a sequence does not read them).
    Of each start's sequences that the model does not end, the one nearest the actor's own
    actions over the first ``steps`` is taken (the least change of its flight; without
    ``actor``, the one keeping the largest clearance).

    Returns (saved, obs, actions): ``saved`` (M,) long, the indices of the starts with a
    surviving sequence; ``obs`` (M * steps, D) the observations of the first ``steps``
    states of those sequences' rollouts (what an actor reads there) and ``actions``
    (M * steps, 4) the sequences' actions at them (the targets of :func:`anchor_loss`).
    """
    if steps < 1 or steps > config.horizon or restarts < 1 or iterations < 0:
        raise AgentConfigError(f'uav_agent.apg: rescue needs 1 <= steps <= horizon '
                               f'({config.horizon}), restarts >= 1 and iterations >= 0; got '
                               f'steps {steps}, restarts {restarts}, iterations {iterations}')
    n = starts.position.shape[0]
    search = ApgConfig(horizon=config.horizon, barrier_margin=config.barrier_margin,
                       lookahead_s=config.lookahead_s, anchor_weight=0.0, gamma=1.0,
                       reward_weight=0.0, detour_weight=0.0)
    many = starts.take(torch.arange(n).repeat_interleave(restarts))
    u = noise * torch.randn((n * restarts, config.horizon, 4), generator=generator)
    if actor is not None:
        flying = Recorded(actor)
        with torch.no_grad():
            rollout_loss(flying, model, observe, pwm_map, task, bounds, starts, search,
                         rangers=rangers, **scene)
        own = flying.sequences()
        u = u + own.repeat_interleave(restarts, dim=0)
        u[::restarts] = own
    plan = OpenLoop(u)
    opt = torch.optim.Adam(plan.parameters(), lr=lr)
    for _ in range(iterations):
        plan.k = 0
        loss, _, _ = rollout_loss(plan, model, observe, pwm_map, task, bounds, many, search,
                                  **scene)
        opt.zero_grad()
        (loss * len(plan.u)).backward()       # each sequence's own loss, the mean undone
        opt.step()
    plan.k, plan.seen = 0, []
    with torch.no_grad():
        _, ended, closest = rollout_loss(plan, model, observe, pwm_map, task, bounds, many,
                                         search, rangers=rangers, **scene)
    score = closest
    if actor is not None:
        with torch.no_grad():
            change = torch.tanh(plan.u[:, :steps]) - torch.tanh(own).repeat_interleave(
                restarts, dim=0)[:, :steps]
        score = -(change ** 2).sum((1, 2))
    score = torch.where(ended, torch.full_like(score, -float('inf')), score)
    score = score.view(n, restarts)
    best = score.argmax(1)
    saved = torch.nonzero(torch.isfinite(score.max(1).values)).flatten()
    rows = saved * restarts + best[saved]
    obs = torch.stack(plan.seen[:steps], dim=1)[rows]                   # (M, steps, D)
    with torch.no_grad():
        actions = torch.tanh(plan.u[rows, :steps])                      # (M, steps, 4)
    return saved, obs.reshape(-1, obs.shape[-1]), actions.reshape(-1, 4)
