"""Cascaded PID baseline: position -> velocity -> attitude -> body rate -> motor PWM.

A classical baseline scored with the same metrics as the SAC policy. Each loop is saturated
(issue 7: an unsaturated PID crashes from the corner starts):

1. position: e = target - p, horizontal error clipped to ``pos_error_max_xy``, vertical to
   ``pos_error_max_z``; v_des = kp_pos * e, clipped to ``vel_max_xy`` / ``vel_max_z``.
2. velocity (world frame): a_des = kp_vel (v_des - v) + ki_vel * integral, horizontal norm
   clipped to g tan(``tilt_max``), vertical to [-``acc_down_max``, ``acc_up_max``].
3. thrust vector F = m (a_des + g e_z); its direction is the desired body z axis (tilt clipped
   to ``tilt_max``), the desired heading is ``yaw_target``; collective thrust = F . body z
   (the projection: less thrust while the body points away from F). While the body z axis is
   more than ``recovery_angle`` from F (a steep start) the collective drops to the minimum and
   the rotors only make torque: thrust while tilted shoves the vehicle sideways out of the
   arena, and each unit of torque already costs collective (no rotor goes below T(0)).
4. attitude: SO(3) error e_R = vee(R_d^T R - R^T R_d) / 2 -> w_des = -k_att e_R, clipped to
   ``rate_max``.
5. rates: tau = I k_rate (w_des - w) + w x I w (gyroscopic feed-forward), yaw torque clipped to
   ``yaw_torque_max``.
6. mixer: rotor thrusts from [collective, tau] through the airframe geometry (yaw torque
   linearised at hover: dtau/dT = c_yaw / T'(pwm_hover)), shifted to keep the roll/pitch
   torque when a rotor would leave [T(0), T(100)], then the thrust curve (eq. 4.1) is inverted
   to PWM. The airframe (uav_sim) is the one home of the constants.

Consumes :class:`uav_common.state.StepState`, returns PWM (4,) float32 in motor order
1 FL, 2 FR, 3 RR, 4 RL. Deterministic; :meth:`PidController.reset` clears the integrators.
Pure numpy, no rclpy.
"""
from dataclasses import dataclass, fields
import math
from pathlib import Path

import numpy as np
import yaml

from uav_sim.airframe import GRAVITY, PWM_MAX, PWM_MIN


class PidConfigError(ValueError):
    """A PID configuration key or value that cannot be used (names file, key and value)."""


@dataclass(frozen=True)
class PidConfig:
    """Gains and limits of the cascaded controller (gentle: the thesis airframe has T/W 11)."""

    kp_pos_xy: float = 1.5
    """Horizontal position gain [1/s] (m/s of velocity demand per m of error)."""
    kp_pos_z: float = 1.5
    """Vertical position gain [1/s]."""
    pos_error_max_xy: float = 1.5
    """Saturation of the horizontal position error [m]."""
    pos_error_max_z: float = 0.6
    """Saturation of the vertical position error [m]."""
    vel_max_xy: float = 1.5
    """Horizontal velocity demand limit [m/s]."""
    vel_max_z: float = 1.0
    """Vertical velocity demand limit [m/s]."""
    kp_vel_xy: float = 2.5
    """Horizontal velocity gain [1/s] (m/s^2 per m/s)."""
    kp_vel_z: float = 3.0
    """Vertical velocity gain [1/s]."""
    kd_vel_xy: float = 0.0
    """Horizontal velocity derivative gain [1] (m/s^2 per m/s^2 of measured acceleration,
    finite difference of two steps): brakes the sideways shove of a steep start early."""
    ki_vel_xy: float = 0.3
    """Horizontal velocity integral gain [1/s^2]."""
    ki_vel_z: float = 1.5
    """Vertical velocity integral gain [1/s^2] (removes a steady-state z error)."""
    integral_max: float = 1.0
    """Anti-windup clamp of each velocity-integral term [m/s^2]."""
    tilt_max: float = 0.6
    """Largest commanded tilt of the body z axis from vertical [rad] (34 deg)."""
    acc_up_max: float = 3.0
    """Largest upward acceleration demand [m/s^2]."""
    acc_down_max: float = 3.0
    """Largest downward acceleration demand [m/s^2]."""
    k_att_rp: float = 5.0
    """Roll/pitch attitude gain [1/s] (rad/s per rad)."""
    k_att_yaw: float = 0.6
    """Yaw attitude gain [1/s] (gentle: yaw rate costs 0.1 per rad/s in eq. 4.3)."""
    yaw_target: float = 0.0
    """Desired heading [rad, world ENU, from +x]."""
    rate_max_rp: float = 3.5
    """Roll/pitch rate demand limit [rad/s]."""
    rate_max_yaw: float = 0.6
    """Yaw rate demand limit [rad/s]."""
    k_rate_rp: float = 8.0
    """Roll/pitch rate gain [1/s] (rad/s^2 per rad/s)."""
    k_rate_yaw: float = 3.0
    """Yaw rate gain [1/s]."""
    yaw_torque_max: float = 0.01
    """Limit of the commanded yaw torque [N m] (yaw authority costs thrust headroom)."""
    thrust_boost_max: float = 3.0
    """Largest rise of the collective above the demand to make room for torque [N] (3 x the thesis
    airframe's weight: the flip of a steep start needs the torque)."""
    recovery_angle: float = 0.6
    """Angle between body z and the demanded thrust beyond which the collective is cut to the
    minimum while the attitude recovers [rad]."""

    def __post_init__(self):
        """Every value finite; gains >= 0; limits > 0."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise PidConfigError(f'PidConfig.{f.name}={value!r} must be a finite number')
            if f.name == 'yaw_target':
                continue
            if value < 0 or (value == 0 and not f.name.startswith(('k', 'ki'))):
                raise PidConfigError(f'PidConfig.{f.name}={value!r} must be '
                                     f'{">= 0" if f.name.startswith("k") else "> 0"}')
        if not self.tilt_max < math.pi / 2:
            raise PidConfigError(f'PidConfig.tilt_max={self.tilt_max!r} must be < pi/2')


def load_pid_config(path) -> PidConfig:
    """Read a PidConfig from YAML.

    Either the pid node's ROS parameter file (``gains`` under the one node entry's
    ``ros__parameters``, as ``config/pid.yaml``) or a plain field -> value map.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8')) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise PidConfigError(f'{path}: cannot read PID config: {exc}') from exc
    if isinstance(data, dict) and len(data) == 1:
        entry = next(iter(data.values()))
        if isinstance(entry, dict) and 'ros__parameters' in entry:
            data = (entry['ros__parameters'] or {}).get('gains', {})
    if not isinstance(data, dict):
        raise PidConfigError(f'{path}: top level must be a mapping')
    known = {f.name for f in fields(PidConfig)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise PidConfigError(f'{path}: unknown PID keys {unknown}; known: {sorted(known)}')
    try:
        return PidConfig(**{k: float(v) for k, v in data.items()})
    except (TypeError, ValueError) as exc:
        raise PidConfigError(f'{path}: {exc}') from exc


def quat_to_matrix(q, out=None):
    """Rotation matrix (3, 3) base_link -> world from quaternion (x, y, z, w) (normalised)."""
    x, y, z, w = q
    n = x * x + y * y + z * z + w * w
    s = 2.0 / n if n > 0 else 0.0
    if out is None:
        out = np.empty((3, 3))
    out[0, 0] = 1 - s * (y * y + z * z)
    out[0, 1] = s * (x * y - z * w)
    out[0, 2] = s * (x * z + y * w)
    out[1, 0] = s * (x * y + z * w)
    out[1, 1] = 1 - s * (x * x + z * z)
    out[1, 2] = s * (y * z - x * w)
    out[2, 0] = s * (x * z - y * w)
    out[2, 1] = s * (y * z + x * w)
    out[2, 2] = 1 - s * (x * x + y * y)
    return out


def _clip_norm(vec, limit):
    norm = math.hypot(vec[0], vec[1])
    if norm > limit:
        vec[0] *= limit / norm
        vec[1] *= limit / norm


class PidController:
    """The cascaded controller for one airframe; ``act(state) -> pwm`` at the control period."""

    def __init__(self, airframe, dt: float, config: PidConfig = PidConfig()):
        """Precompute the mixer for ``airframe`` (uav_sim Airframe), control period ``dt`` [s]."""
        if not (math.isfinite(dt) and dt > 0):
            raise PidConfigError(f'control period dt={dt!r} must be > 0')
        self.airframe = airframe
        self.config = config
        self.dt = float(dt)
        self.mass = float(airframe.mass)
        self.inertia = np.asarray(airframe.inertia, dtype=np.float64)
        self.a2, self.a1, self.a0 = (float(c) for c in airframe.thrust_coeffs)
        self.t_min = float(airframe.thrust(PWM_MIN))
        self.t_max = float(airframe.thrust(PWM_MAX))
        hover = airframe.hover_pwm()
        slope = 2.0 * self.a2 * hover + self.a1
        pos = np.asarray(airframe.rotor_positions, dtype=np.float64)
        signs = np.asarray(airframe.yaw_signs, dtype=np.float64)
        mix = np.vstack([np.ones(4), pos[:, 1], -pos[:, 0],
                         airframe.yaw_torque_coeff * signs / slope])
        self.unmix = np.linalg.inv(mix)
        self._cos_recovery = math.cos(config.recovery_angle)
        self._rot = np.empty((3, 3))
        self._rot_d = np.empty((3, 3))
        self._wrench = np.zeros(4)
        self._integral = np.zeros(3)
        self._prev_vel = np.zeros(3)
        self._has_prev = False
        self._pwm = np.zeros(4, dtype=np.float32)

    def reset(self):
        """Clear the velocity integrators (call at every episode start)."""
        self._integral[:] = 0.0
        self._has_prev = False

    def thrust_to_pwm(self, thrust):
        """Invert eq. 4.1 per rotor: thrust [N] (4,) -> PWM [%] (4,) float64 in [0, 100]."""
        t = np.clip(thrust, self.t_min, self.t_max)
        if self.a2 == 0.0:
            pwm = (t - self.a0) / self.a1
        else:
            pwm = (-self.a1 + np.sqrt(self.a1 * self.a1 - 4.0 * self.a2 * (self.a0 - t))) \
                / (2.0 * self.a2)
        return np.clip(pwm, PWM_MIN, PWM_MAX)

    def _mix(self, wrench):
        """Rotor thrusts [N] (4,) for [collective, tau_x, tau_y, tau_z], inside [T(0), T(100)].

        The collective may rise by up to ``thrust_boost_max`` above the demand to make room for
        the torque (no rotor goes below T(0)); beyond that the torque is scaled down, so a big
        torque demand cannot turn into a climb or a sideways shove.
        """
        per_rotor = self.unmix[:, 0] * wrench[0]          # = collective / 4 each
        torque_part = self.unmix[:, 1:] @ wrench[1:]
        lo, hi = float(torque_part.min()), float(torque_part.max())
        base = float(per_rotor[0])
        room_up = (wrench[0] + self.config.thrust_boost_max) / 4.0
        scale = 1.0
        if lo < 0.0:   # lowest rotor: base' + k lo >= t_min with base' <= room_up
            scale = min(scale, max(0.0, (room_up - self.t_min) / -lo))
        if hi > 0.0:   # highest rotor: base + k hi <= t_max
            scale = min(scale, max(0.0, (self.t_max - max(base, self.t_min)) / hi))
        torque_part *= scale
        shift = max(0.0, self.t_min - (base + scale * lo))
        thrust = per_rotor + shift + torque_part
        return np.clip(thrust, self.t_min, self.t_max)

    def act(self, state, out=None):
        """PWM (4,) float32 [%] for ``state`` (uav_common.state.StepState); writes ``out``."""
        cfg = self.config
        rot = quat_to_matrix(state.orientation, self._rot)
        vel = rot @ np.asarray(state.linear_velocity, dtype=np.float64)   # body -> world
        err = np.asarray(state.target, dtype=np.float64) - state.position
        _clip_norm(err, cfg.pos_error_max_xy)
        err[2] = min(max(err[2], -cfg.pos_error_max_z), cfg.pos_error_max_z)
        v_des = np.array([cfg.kp_pos_xy * err[0], cfg.kp_pos_xy * err[1], cfg.kp_pos_z * err[2]])
        _clip_norm(v_des, cfg.vel_max_xy)
        v_des[2] = min(max(v_des[2], -cfg.vel_max_z), cfg.vel_max_z)
        ev = v_des - vel
        if self._has_prev:
            accel = (vel - self._prev_vel) / self.dt
        else:
            accel = np.zeros(3)
        self._prev_vel[:] = vel
        self._has_prev = True
        ki = (cfg.ki_vel_xy, cfg.ki_vel_xy, cfg.ki_vel_z)
        for i in range(3):
            if ki[i] > 0:
                self._integral[i] = min(max(self._integral[i] + ev[i] * self.dt,
                                            -cfg.integral_max / ki[i]), cfg.integral_max / ki[i])
        acc = np.array([cfg.kp_vel_xy * ev[0], cfg.kp_vel_xy * ev[1], cfg.kp_vel_z * ev[2]])
        acc += np.array(ki) * self._integral
        acc[:2] -= cfg.kd_vel_xy * accel[:2]
        acc[2] = min(max(acc[2], -cfg.acc_down_max), cfg.acc_up_max)
        force = self.mass * (acc + np.array([0.0, 0.0, GRAVITY]))
        force[2] = max(force[2], 1e-3)
        _clip_norm(force, force[2] * math.tan(cfg.tilt_max))
        z_d = force / np.linalg.norm(force)
        x_c = np.array([math.cos(cfg.yaw_target), math.sin(cfg.yaw_target), 0.0])
        y_d = np.cross(z_d, x_c)
        y_d /= np.linalg.norm(y_d)
        rot_d = self._rot_d
        rot_d[:, 0] = np.cross(y_d, z_d)
        rot_d[:, 1] = y_d
        rot_d[:, 2] = z_d
        e_mat = rot_d.T @ rot - rot.T @ rot_d
        e_rot = 0.5 * np.array([e_mat[2, 1], e_mat[0, 2], e_mat[1, 0]])
        w_des = np.array([-cfg.k_att_rp * e_rot[0], -cfg.k_att_rp * e_rot[1],
                          -cfg.k_att_yaw * e_rot[2]])
        np.clip(w_des[:2], -cfg.rate_max_rp, cfg.rate_max_rp, out=w_des[:2])
        w_des[2] = min(max(w_des[2], -cfg.rate_max_yaw), cfg.rate_max_yaw)
        w = np.asarray(state.angular_velocity, dtype=np.float64)
        k_rate = np.array([cfg.k_rate_rp, cfg.k_rate_rp, cfg.k_rate_yaw])
        tau = self.inertia * k_rate * (w_des - w) + np.cross(w, self.inertia * w)
        tau[2] = min(max(tau[2], -cfg.yaw_torque_max), cfg.yaw_torque_max)
        wrench = self._wrench
        along = float(force @ rot[:, 2])
        if along < float(np.linalg.norm(force)) * self._cos_recovery:
            along = 0.0
        wrench[0] = max(along, 4.0 * self.t_min)
        wrench[1:] = tau
        thrust = self._mix(wrench)
        pwm = self.thrust_to_pwm(thrust)
        if out is None:
            out = self._pwm
        out[:] = pwm
        return out


def _clip_norm_rows(vec, limit):
    """Scale each row's (x, y) down to at most ``limit`` (scalar or (N,)) in place."""
    norm = np.hypot(vec[:, 0], vec[:, 1])
    scale = np.where(norm > limit, limit / np.where(norm > 0, norm, 1.0), 1.0)
    vec[:, 0] *= scale
    vec[:, 1] *= scale


class BatchPidController:
    """:class:`PidController` for N vehicles at once (numpy over the batch), for planning.

    ``act(position, quaternion, velocity, rates, target) -> pwm (N, 4)``: world position (N, 3),
    quaternion (N, 4) x, y, z, w, **world-frame** velocity (N, 3) (``StepState`` holds it in
    base_link; :class:`uav_sim.rigid_model.BatchState` in world), body rates (N, 3), target
    (N, 3) or (3,). The same cascade, gains and mixer as the scalar controller, step for step
    (src/uav_agent/test/test_eval_pid_batch.py: to float32 rounding along flights); its
    integrators and previous velocity are per vehicle, :meth:`reset` clears them.
    """

    def __init__(self, airframe, dt: float, n: int, config: PidConfig = PidConfig()):
        """Hold the state of ``n`` vehicles of ``airframe`` at control period ``dt`` [s]."""
        self._one = PidController(airframe, dt, config)
        self.airframe, self.dt, self.config = airframe, self._one.dt, config
        self.n = int(n)
        self.reset()

    def reset(self):
        """Clear every vehicle's integrators."""
        self.integral = np.zeros((self.n, 3))
        self.prev_vel = np.zeros((self.n, 3))
        self.has_prev = False

    def act(self, position, quaternion, velocity, rates, target):
        """PWM (N, 4) float64 [%] of the cascade for each vehicle."""
        one, cfg = self._one, self._one.config
        n = len(position)
        if n != self.n:
            raise ValueError(f'BatchPidController holds {self.n} vehicles, got {n} states')
        from uav_sim.rigid_model import rotation_matrices
        rot = rotation_matrices(quaternion)
        vel = np.asarray(velocity, dtype=np.float64)
        err = np.broadcast_to(target, (n, 3)) - position
        _clip_norm_rows(err, cfg.pos_error_max_xy)
        err[:, 2] = np.clip(err[:, 2], -cfg.pos_error_max_z, cfg.pos_error_max_z)
        v_des = err * np.array([cfg.kp_pos_xy, cfg.kp_pos_xy, cfg.kp_pos_z])
        _clip_norm_rows(v_des, cfg.vel_max_xy)
        v_des[:, 2] = np.clip(v_des[:, 2], -cfg.vel_max_z, cfg.vel_max_z)
        ev = v_des - vel
        accel = (vel - self.prev_vel) / one.dt if self.has_prev else np.zeros((n, 3))
        self.prev_vel = vel.copy()
        self.has_prev = True
        ki = np.array([cfg.ki_vel_xy, cfg.ki_vel_xy, cfg.ki_vel_z])
        on = ki > 0
        bound = cfg.integral_max / np.where(on, ki, 1.0)
        self.integral = np.where(on, np.clip(self.integral + ev * one.dt, -bound, bound),
                                 self.integral)
        acc = ev * np.array([cfg.kp_vel_xy, cfg.kp_vel_xy, cfg.kp_vel_z]) + ki * self.integral
        acc[:, :2] -= cfg.kd_vel_xy * accel[:, :2]
        acc[:, 2] = np.clip(acc[:, 2], -cfg.acc_down_max, cfg.acc_up_max)
        force = one.mass * (acc + np.array([0.0, 0.0, GRAVITY]))
        force[:, 2] = np.maximum(force[:, 2], 1e-3)
        _clip_norm_rows(force, force[:, 2] * math.tan(cfg.tilt_max))
        z_d = force / np.linalg.norm(force, axis=1, keepdims=True)
        x_c = np.array([math.cos(cfg.yaw_target), math.sin(cfg.yaw_target), 0.0])
        y_d = np.cross(z_d, x_c)
        y_d /= np.linalg.norm(y_d, axis=1, keepdims=True)
        rot_d = np.stack([np.cross(y_d, z_d), y_d, z_d], axis=2)
        e_mat = np.einsum('nji,njk->nik', rot_d, rot) - np.einsum('nji,njk->nik', rot, rot_d)
        e_rot = 0.5 * np.stack([e_mat[:, 2, 1], e_mat[:, 0, 2], e_mat[:, 1, 0]], axis=1)
        w_des = -e_rot * np.array([cfg.k_att_rp, cfg.k_att_rp, cfg.k_att_yaw])
        w_des[:, :2] = np.clip(w_des[:, :2], -cfg.rate_max_rp, cfg.rate_max_rp)
        w_des[:, 2] = np.clip(w_des[:, 2], -cfg.rate_max_yaw, cfg.rate_max_yaw)
        w = np.asarray(rates, dtype=np.float64)
        inertia = one.inertia
        k_rate = np.array([cfg.k_rate_rp, cfg.k_rate_rp, cfg.k_rate_yaw])
        tau = inertia * k_rate * (w_des - w) + np.cross(w, inertia * w)
        tau[:, 2] = np.clip(tau[:, 2], -cfg.yaw_torque_max, cfg.yaw_torque_max)
        along = np.einsum('ni,ni->n', force, rot[:, :, 2])
        along = np.where(along < np.linalg.norm(force, axis=1) * one._cos_recovery, 0.0, along)
        collective = np.maximum(along, 4.0 * one.t_min)
        # the mixer, as PidController._mix, per row
        per_rotor = one.unmix[:, 0][None] * collective[:, None]
        torque_part = tau @ one.unmix[:, 1:].T
        lo, hi = torque_part.min(axis=1), torque_part.max(axis=1)
        base = per_rotor[:, 0]
        room_up = (collective + cfg.thrust_boost_max) / 4.0
        scale = np.ones(n)
        neg = lo < 0.0
        scale = np.where(neg, np.minimum(scale, np.maximum(
            0.0, (room_up - one.t_min) / np.where(neg, -lo, 1.0))), scale)
        pos = hi > 0.0
        scale = np.where(pos, np.minimum(scale, np.maximum(
            0.0, (one.t_max - np.maximum(base, one.t_min)) / np.where(pos, hi, 1.0))), scale)
        torque_part *= scale[:, None]
        shift = np.maximum(0.0, one.t_min - (base + scale * lo))
        thrust = np.clip(per_rotor + shift[:, None] + torque_part, one.t_min, one.t_max)
        return one.thrust_to_pwm(thrust)
