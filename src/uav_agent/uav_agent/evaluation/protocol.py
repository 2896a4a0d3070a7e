"""The fixed, seeded evaluation protocol and the runs that produce episode trajectories.

Protocol per scenario (:func:`build_protocol`): SC0 = the 216 corner starts of the thesis'
robustness test, ``continuous`` fresh starts uniform in the same box (never used for selection),
plus ``sampled`` starts drawn by the world's start sampler;
SC1-SC3 = ``sampled`` starts and targets. Sampled episode ``i`` resets the world with seed
``seed + i``, so a protocol is the same on every run and every machine.

Three sources give the same :class:`~uav_agent.evaluation.metrics.EpisodeTrajectory` through
one :class:`TrajectoryRecorder` (reward and end of episode from :mod:`uav_agent.task`, the
agent's own functions, so the scores are those the agent trains on):

- :func:`run_in_process`: a :class:`uav_sim.world.World` and a :class:`Policy` in this process;
- :func:`trajectories_from_bag`: odom, target, status and motors/command of a recorded bag;
- the graph (:mod:`uav_agent.evaluation.graph`): the sim node and a policy node (``pid`` or
  ``policy``) in lock-step, observed by the evaluator, which also drives the resets.

Pure Python (numpy, torch only for an actor); no rclpy.
"""
from dataclasses import dataclass
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np

from uav_agent.errors import ObservationTimeout
from uav_agent.evaluation.metrics import EpisodeTrajectory
from uav_agent.evaluation.pid import PidConfig, PidController, quat_to_matrix
from uav_agent.loop import (CONTINUOUS_SEED, continuous_starts, corner_starts, EvalResult,
                            SeededStart, start_state, STEADY_WINDOW_STEPS, SUCCESS_RADIUS_M)
from uav_agent.setpoint import NOMINAL_DT_S, PolicyConfig, SetpointIntegrator
from uav_agent.task import (EndReason, end_reason, EpisodeStats, reward, TaskConfig,
                            TERMINAL_REASONS)
from uav_common.convert import quat_to_rpy

SCENARIOS = ('SC0', 'SC1', 'SC2', 'SC3')
#: EndReason -> metrics end-reason name
REASON_NAMES = {r: r.name.lower() for r in EndReason}


class ProtocolError(ValueError):
    """A protocol setting that cannot be used (names the key and value)."""


@dataclass(frozen=True)
class ProtocolConfig:
    """Which episodes make up an evaluation."""

    scenario: str = 'SC0'
    """Scenario: SC0, SC1, SC2 or SC3."""
    corners: bool = True
    """SC0 only: include the 216 corner starts (x, y +-1.5, z 1.2/2.2, angles 0/+-0.785)."""
    sampled: int = 0
    """Number of starts (and, SC1-SC3, targets) drawn by the world's sampler."""
    continuous: int = 0
    """SC0 only: fresh continuous starts, uniform in the corners' box (x, y in [-1.5, 1.5],
    z in [1.2, 2.2] m, roll, pitch, yaw in [-0.785, 0.785] rad; uav_agent.loop)."""
    continuous_seed: int = CONTINUOUS_SEED
    """Seed of the continuous starts (the trainer's final test uses the same default)."""
    seed: int = 7
    """Seed of sampled episode 0; episode i uses ``seed + i``."""
    max_steps: int = 250
    """Episode horizon [steps] (12.5 s at 20 Hz), a time limit."""
    limit: int = 0
    """Keep only this many episodes, evenly spread over the protocol (0 = all)."""

    def __post_init__(self):
        """Check values."""
        if self.scenario not in SCENARIOS:
            raise ProtocolError(f'scenario {self.scenario!r} is not one of {SCENARIOS}')
        if self.sampled < 0 or self.continuous < 0 or self.limit < 0 or self.max_steps < 1:
            raise ProtocolError(f'sampled={self.sampled}, continuous={self.continuous}, '
                                f'limit={self.limit} must be >= 0 and max_steps='
                                f'{self.max_steps} >= 1')
        if self.continuous and self.scenario != 'SC0':
            raise ProtocolError(f'continuous starts are defined for SC0 only, not '
                                f'{self.scenario}')
        if self.scenario != 'SC0' and self.sampled == 0:
            raise ProtocolError(f'{self.scenario} has no corner set: set sampled > 0')
        if self.scenario == 'SC0' and not self.corners and self.sampled == 0 and \
                self.continuous == 0:
            raise ProtocolError('SC0 with corners off needs sampled > 0 or continuous > 0')


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode of a protocol."""

    label: str
    """Human-readable name (``corner 17``, ``sampled 3``)."""
    seed: Optional[int]
    """Seed passed to the world's reset (None = continue the world's stream)."""
    start: Optional[Tuple[np.ndarray, np.ndarray]]
    """(position (3,) [m, world], rpy (3,) [rad]) or None to let the sampler draw it."""
    target: Optional[np.ndarray] = None
    """Target [m, world] (3,) or None for the scenario's target."""


def build_protocol(config: ProtocolConfig) -> List[EpisodeSpec]:
    """Return the ordered episode list of ``config`` (deterministic)."""
    specs: List[EpisodeSpec] = []
    if config.scenario == 'SC0' and config.corners:
        for i, (pos, rpy) in enumerate(corner_starts()):
            specs.append(EpisodeSpec(label=f'corner {i}', seed=config.seed + 100000 + i,
                                     start=(pos, rpy)))
    for i, start in enumerate(continuous_starts(config.continuous, config.continuous_seed)):
        specs.append(EpisodeSpec(label=f'continuous {i}', seed=config.seed + 200000 + i,
                                 start=start))
    for i in range(config.sampled):
        specs.append(EpisodeSpec(label=f'sampled {i}', seed=config.seed + i, start=None))
    if config.limit and config.limit < len(specs):
        idx = np.linspace(0, len(specs) - 1, config.limit).round().astype(int)
        specs = [specs[i] for i in idx]
    return specs


def pinned(specs: Sequence[EpisodeSpec], world, level=False,
           target_on_start=False) -> List[EpisodeSpec]:
    """Write out the start and target each spec's seed draws in ``world``, then change them.

    ``level``: the start's roll and pitch set to 0, its position and yaw kept (same seed: a
    scene's people move as in the seeded episode; the level hull is not checked against the
    obstacles again); ``target_on_start``: the target moved onto the start position (no seed:
    the world's stream goes on; ``scripts/hold_at_start.py``).
    """
    out = []
    for spec in specs:
        state = world.reset(seed=spec.seed, start=start_state(spec.start), target=spec.target)
        position = np.array(state.position)
        rpy = np.array(quat_to_rpy(state.orientation), dtype=np.float64)
        if level:
            rpy[:2] = 0.0
        if target_on_start:
            out.append(EpisodeSpec(label=spec.label, seed=None, start=(position, rpy),
                                   target=position.copy()))
        else:
            out.append(EpisodeSpec(label=spec.label, seed=spec.seed, start=(position, rpy),
                                   target=np.array(state.target)))
    return out


class TrajectoryRecorder:
    """Accumulates the StepStates and commands of one episode into an EpisodeTrajectory.

    ``start(state)`` with the step-0 state, then ``add(pwm, next_state)`` per step; it returns
    the end reason (EndReason.NONE while the episode goes on). Arrays are preallocated for
    ``max_steps`` steps. Reward and end of episode are uav_agent.task's.
    """

    def __init__(self, task_config: TaskConfig = TaskConfig()):
        """Preallocate for ``task_config.max_steps``."""
        self.task = task_config
        n = task_config.max_steps
        self._t = np.zeros(n + 1)
        self._pos = np.zeros((n + 1, 3))
        self._vel = np.zeros((n + 1, 3))
        self._rpy = np.zeros((n + 1, 3))
        self._rates = np.zeros((n + 1, 3))
        self._coll = np.zeros(n + 1, dtype=bool)
        self._with = ''
        self._pwm = np.zeros((n, 4))
        self._rew = np.zeros(n)
        self._target = np.zeros(3)
        self._k = 0
        self._t0 = 0
        self.reason = EndReason.NONE
        self._rot = np.empty((3, 3))

    def _put(self, k, state):
        self._t[k] = (state.stamp_ns - self._t0) * 1e-9
        self._pos[k] = state.position
        rot = quat_to_matrix(state.orientation, self._rot)
        self._vel[k] = rot @ state.linear_velocity
        self._rpy[k] = quat_to_rpy(state.orientation)
        self._rates[k] = state.angular_velocity
        self._coll[k] = state.collision
        if state.collision and not self._with:
            self._with = str(getattr(state, 'collision_with', '') or '')

    def start(self, state):
        """Begin an episode at ``state`` (step 0)."""
        self._k = 0
        self._t0 = int(state.stamp_ns)
        self._target[:] = state.target
        self.reason = EndReason.NONE
        self._with = ''
        self._put(0, state)

    @property
    def steps(self):
        """Steps recorded so far."""
        return self._k

    def add(self, pwm, state):
        """Record command ``pwm`` (4,) [%] and the state it led to; returns the EndReason."""
        if self._k >= self.task.max_steps:
            raise ProtocolError(f'episode already has max_steps={self.task.max_steps} steps')
        self._pwm[self._k] = pwm
        self._rew[self._k] = reward(self.task, state)
        self._k += 1
        self._put(self._k, state)
        self.reason = end_reason(self.task, state)
        if self.reason == EndReason.NONE and self._k >= self.task.max_steps:
            self.reason = EndReason.TIME_LIMIT   # the recorder's step count is the horizon
        return self.reason

    def finish(self, reason=None, scenario='SC0', episode=0, label=''):
        """Return the recorded episode as an EpisodeTrajectory (copies)."""
        reason = self.reason if reason is None else reason
        n = self._k
        if n < 1:
            raise ProtocolError('episode has no step: nothing to score')
        return EpisodeTrajectory(
            t=self._t[:n + 1].copy(), position=self._pos[:n + 1].copy(),
            velocity=self._vel[:n + 1].copy(), rpy=self._rpy[:n + 1].copy(),
            angular_velocity=self._rates[:n + 1].copy(), pwm=self._pwm[:n].copy(),
            target=self._target.copy(), reward=self._rew[:n].copy(),
            end_reason=REASON_NAMES[EndReason(reason)], scenario=scenario, episode=episode,
            label=label, collision=self._coll[:n + 1].copy(), collision_with=self._with)


def episode_stats(traj: EpisodeTrajectory, task_config: TaskConfig, episode_id, stamp_ns=0):
    """Return the :class:`uav_agent.task.EpisodeStats` of a recorded episode.

    Counted as :class:`uav_agent.task.Task` counts it: distances after each step (positions
    1..n), the path flown, the return with the terminal penalty; for ``uav_msgs/EpisodeReport``
    and the trainer's checks.
    """
    reason = EndReason[traj.end_reason.upper()]
    terminated = reason in TERMINAL_REASONS
    d = np.linalg.norm(traj.target - traj.position, axis=1)
    after = d[1:] if len(d) > 1 else d
    ret = float(np.sum(traj.reward)) - (task_config.terminal_penalty if terminated else 0.0)
    return EpisodeStats(
        episode_id=int(episode_id), steps=int(traj.steps), episode_return=ret,
        end_reason=reason, terminated=terminated, truncated=not terminated,
        travelled_path=float(np.sum(np.linalg.norm(np.diff(traj.position, axis=0), axis=1))),
        shortest_path=float(d[0]), final_error=float(d[-1]), mean_distance=float(after.mean()),
        scenario=traj.scenario, stamp_ns=int(stamp_ns))


class Policy:
    """What the protocol drives: ``reset(state)`` at step 0, ``act(state) -> pwm (4,) [%]``."""

    name = 'policy'

    def reset(self, state):
        """Start of an episode (step-0 state)."""

    def warm_up(self):
        """Run once before the first real command (first calls of a network are slow)."""

    def act(self, state):
        """PWM (4,) float32 [%] in [0, 100] answering ``state``."""
        raise NotImplementedError


class PidPolicy(Policy):
    """The cascaded PID baseline (:mod:`uav_agent.evaluation.pid`)."""

    name = 'pid'

    def __init__(self, airframe, dt, config: PidConfig = PidConfig()):
        """Build the controller for ``airframe`` at control period ``dt`` [s]."""
        self.controller = PidController(airframe, dt, config)

    def reset(self, state):
        """Clear the integrators."""
        self.controller.reset()

    def act(self, state):
        """PWM from the cascade."""
        return self.controller.act(state)


class TaskPolicy(Policy):
    """A deterministic ``act_fn(obs) -> action (4,)`` over a Task's observations.

    The actions are mapped to PWM by ``pwm_map``; the trainer's checks fly one. ``policy``
    (:class:`uav_agent.setpoint.PolicyConfig`): the set-point integrator and the reactive
    avoidance (uav_agent.avoidance; of ``airframe``'s rangers) it is flown with (both off by
    default); ``dt`` [s]: the nominal control period it integrates over.
    """

    name = 'task'

    def __init__(self, act_fn, task, pwm_map, policy: PolicyConfig = PolicyConfig(),
                 dt=NOMINAL_DT_S, airframe='thesis'):
        """``task`` builds the observations (its builder is reset per episode)."""
        from uav_agent.avoidance import Avoider
        self.act_fn = act_fn
        self.task = task
        self.pwm_map = pwm_map
        self.integrator = SetpointIntegrator(policy, dt)
        self.avoider = Avoider(policy, airframe, task.builder.config.position_clip)
        self._obs = None
        self._pwm = np.zeros(4, dtype=np.float32)

    def _shown(self, state):
        return self.avoider.shift(self.integrator.shift(state))

    def reset(self, state):
        """Start an episode: reset the observation builder, the integrator and the avoider."""
        self.integrator.reset()
        self.avoider.reset()
        self._obs = self.task.reset(self._shown(state))
        self._fresh = True

    def act(self, state):
        """PWM of ``act_fn`` on the observation of ``state``."""
        if not self._fresh:
            self._obs = self.task.builder.build(self._shown(state))
        self._fresh = False
        return self.pwm_map.to_pwm(self.act_fn(self._obs), out=self._pwm)


class ActorPolicy(TaskPolicy):
    """A trained SAC actor (uav_agent actor checkpoint), deterministic: a = tanh(mu).

    The one deployable policy object: the actor, its checkpoint's PWM map, observation,
    set-point integrator and reactive avoidance (the checkpoint's ``policy`` config;
    ``integral_gain`` overrides the integrator's gain, 0 = the raw actor; ``avoid_gain`` the
    avoidance's, uav_agent.avoidance; ``airframe`` the vehicle flown, whose rangers the
    avoidance reads: default the checkpoint's; ``avoid_keep_side`` its side rule;
    ``position_clip`` the saturation of the position error it reads). ``zero``:
    observation groups read as 0 by the actor (an ablation: ``rangers``, ``codes`` or Table
    4.1 names; :func:`uav_agent.observation.zero_mask`).
    """

    name = 'sac'

    def __init__(self, path, stage=None, integral_gain=None, zero=(), avoid_gain=None,
                 airframe=None, avoid_keep_side=None, position_clip=None):
        """Load ``path`` with the agent's loader.

        ``stage`` overrides the observation stage, ``position_clip`` [m] (> 0) the saturation
        of the position error the actor reads (its checkpoint's ``observation.position_clip``).
        """
        import dataclasses

        import torch

        from uav_agent.action import PwmMap
        from uav_agent.checkpoint import load_actor
        from uav_agent.observation import ObservationBuilder, OBS_DIM, zero_mask
        from uav_agent.task import Task
        self._zero = zero_mask(zero)
        self.actor, self.config, pwm_params, self.meta = load_actor(path)
        obs_cfg = self.config.observation
        if stage is not None:
            obs_cfg = dataclasses.replace(obs_cfg, stage=stage)
        if position_clip is not None:
            if not position_clip > 0:
                raise ValueError(f'position_clip must be > 0 [m], got {position_clip}')
            obs_cfg = dataclasses.replace(obs_cfg, position_clip=float(position_clip))
        # the checkpoint's own PWM map: the policy acts as it was trained
        pwm_map = PwmMap.from_params(self.config.pwm_map, pwm_params)
        task = Task(self.config.task, ObservationBuilder(obs_cfg, pwm_map))
        policy = self.config.policy
        if integral_gain is not None:
            policy = dataclasses.replace(policy, integral_gain=float(integral_gain))
        if avoid_gain is not None:
            policy = dataclasses.replace(policy, avoid_gain=float(avoid_gain))
        if avoid_keep_side is not None:
            policy = dataclasses.replace(policy, avoid_keep_side=bool(avoid_keep_side))
        super().__init__(self._forward, task, pwm_map, policy,
                         airframe=airframe or self.config.airframe)
        self._torch = torch
        self._obs_t = torch.zeros(1, OBS_DIM)
        self.path = str(path)

    def _forward(self, obs):
        self._obs_t[0] = self._torch.from_numpy(obs)
        if self._zero.any():
            self._obs_t[0, self._zero] = 0.0
        with self._torch.inference_mode():
            return self.actor(self._obs_t)[0].numpy()

    def warm_up(self):
        """One forward pass on a zero observation (torch's first call takes ~0.3 s)."""
        self._forward(np.zeros(self._obs_t.shape[1], dtype=np.float32))


def fly_episode(stepper, policy, recorder, spec, scenario, episode):
    """Fly one :class:`EpisodeSpec` through ``stepper``; returns its EpisodeTrajectory.

    The one episode loop of evaluation and deployment: ``stepper`` is a
    :class:`uav_agent.loop.WorldStepper` (in-process) or a :class:`uav_agent.ros.graph.
    GraphStepper` (the graph evaluation, the ``policy`` and ``pid`` nodes). ``scenario`` None:
    the world's (from the first state).
    """
    state = stepper.reset(seed=spec.seed, start=spec.start, target=spec.target)
    scenario = state.scenario if scenario is None else scenario
    recorder.start(state)
    policy.reset(state)
    reason = EndReason.NONE
    pwm = np.zeros(4, dtype=np.float32)
    while reason == EndReason.NONE:
        np.clip(policy.act(state), 0.0, 100.0, out=pwm)
        stepper.send(pwm)
        try:
            state = stepper.receive()
        except ObservationTimeout:
            reason = EndReason.OBSERVATION_TIMEOUT
            break
        reason = recorder.add(pwm, state)
    return recorder.finish(reason=reason, scenario=scenario, episode=episode, label=spec.label)


def evaluate(act_fn, stepper, task, pwm_map, starts, policy: PolicyConfig = PolicyConfig(),
             airframe='thesis'):
    """Fly one deterministic episode per start; returns :class:`uav_agent.loop.EvalResult`.

    ``act_fn(obs) -> action (4,)`` on the observations of ``task``, flown with the set-point
    integrator and the reactive avoidance (of ``airframe``'s rangers) of ``policy``;
    ``starts``: (position,
    rpy) tuples or :class:`uav_agent.loop.SeededStart` (the world draws start and target from
    the seed). An episode survives when it ends by the time limit (no collision, not too far,
    in arena). The trainer's periodic checks and final test.
    """
    flown = TaskPolicy(act_fn, task, pwm_map, policy, airframe=airframe)
    recorder = TrajectoryRecorder(task.config)
    stats, steady = [], []
    for i, start in enumerate(starts):
        if isinstance(start, SeededStart):
            spec = EpisodeSpec(label=f'seed {start.seed}', seed=start.seed, start=None)
        else:
            spec = EpisodeSpec(label=f'start {i}', seed=None, start=start)
        traj = fly_episode(stepper, flown, recorder, spec, None, i)
        s = episode_stats(traj, task.config, i + 1)
        d = np.linalg.norm(traj.target - traj.position, axis=1)[1:]   # after each step
        steady.append(float(d[-STEADY_WINDOW_STEPS:].mean()) if len(d) else s.final_error)
        stats.append(s)
    survived = sum(1 for s in stats if s.end_reason == EndReason.TIME_LIMIT)
    reasons = {}
    for s in stats:
        reasons[s.end_reason.name] = reasons.get(s.end_reason.name, 0) + 1
    md = [s.mean_distance for s in stats]
    eff = [s.shortest_path / max(s.travelled_path, s.shortest_path)
           if max(s.travelled_path, s.shortest_path) > 1e-9 else 1.0 for s in stats]
    ok = [s.end_reason == EndReason.TIME_LIMIT and s.final_error <= SUCCESS_RADIUS_M
          for s in stats]
    return EvalResult(episodes=len(stats), survived=survived,
                      survival_rate=survived / max(1, len(stats)),
                      mean_distance=float(np.mean(md)), worst_mean_distance=float(np.max(md)),
                      mean_return=float(np.mean([s.episode_return for s in stats])),
                      end_reasons=reasons, ss_error=float(np.mean(steady)),
                      success=int(sum(ok)),
                      spl=float(np.mean([e * k for e, k in zip(eff, ok)])),
                      path_efficiency=float(np.mean(eff)))


def run_in_process(policy: Policy, specs: Sequence[EpisodeSpec], world,
                   task_config: TaskConfig = TaskConfig(),
                   progress: Optional[Callable[[int, EpisodeTrajectory], None]] = None,
                   encoder=None):
    """Fly ``specs`` with ``policy`` in ``world`` (a uav_sim World); returns trajectories.

    ``progress(i, trajectory)`` is called after each episode. ``encoder``: fills each state's
    image codes (:class:`uav_agent.codes.InProcessEncoder`, the encoder in the loop) when the
    policy's stage reads them.
    """
    from uav_agent.loop import WorldStepper
    stepper = WorldStepper(world, encoder=encoder)
    recorder = TrajectoryRecorder(task_config)
    out: List[EpisodeTrajectory] = []
    for i, spec in enumerate(specs):
        traj = fly_episode(stepper, policy, recorder, spec, world.config.scenario, i)
        out.append(traj)
        if progress is not None:
            progress(i, traj)
    return out


def _stamp_ns(header):
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def trajectories_from_bag(path, namespace='uav', task_config: TaskConfig = TaskConfig()):
    """Rebuild every episode of a recorded bag (odom, target, status, motors/command).

    Steps are matched by header.stamp (the lock-step key); an episode is the run of steps with
    one ``status.episode_id``; a step without its command (the last one of an episode) ends
    it. Messages are decoded from the stored schemas (no ROS install needed). Returns a list of
    EpisodeTrajectory, in episode order; raises uav_common's BagError for a bad file and
    ProtocolError if the bag holds no complete step.
    """
    from uav_common import topics
    from uav_bag import reader
    from uav_common.state import StepState

    names = {topics.resolve(namespace, n): n for n in
             (topics.ODOM, topics.TARGET, topics.STATUS, topics.MOTOR_COMMAND)}
    steps = {}      # stamp -> (StepState, set of topics seen)
    commands = {}   # stamp -> pwm
    required = {topics.ODOM, topics.TARGET, topics.STATUS}
    for topic, msg, _ in reader.read_messages(str(path), topics=list(names),
                                              decode='dynamic'):
        kind = names[topic]
        stamp = _stamp_ns(msg.header)
        if kind == topics.MOTOR_COMMAND:
            commands[stamp] = np.array(msg.pwm, dtype=np.float32)
            continue
        st, seen = steps.setdefault(stamp, (StepState(stamp_ns=stamp), set()))
        seen.add(kind)
        if kind == topics.ODOM:
            p, o = msg.pose.pose.position, msg.pose.pose.orientation
            st.position = np.array([p.x, p.y, p.z])
            st.orientation = np.array([o.x, o.y, o.z, o.w])
            v, w = msg.twist.twist.linear, msg.twist.twist.angular
            st.linear_velocity = np.array([v.x, v.y, v.z])
            st.angular_velocity = np.array([w.x, w.y, w.z])
        elif kind == topics.TARGET:
            st.target = np.array([msg.point.x, msg.point.y, msg.point.z])
        else:
            st.episode_id, st.step = int(msg.episode_id), int(msg.step)
            st.collision, st.collision_with = bool(msg.collision), str(msg.collision_with)
            st.inside_arena = bool(msg.inside_arena)
            st.scenario = str(msg.scenario)
    complete = [st for _, (st, seen) in sorted(steps.items()) if required <= seen]
    if not complete:
        raise ProtocolError(f'{path}: no step with odom, target and status on one stamp under '
                            f'namespace {namespace!r}')
    episodes = []
    current = []
    for st in complete:
        if current and (st.episode_id != current[-1].episode_id or st.step <= current[-1].step):
            episodes.append(current)
            current = []
        current.append(st)
    if current:
        episodes.append(current)
    recorder = TrajectoryRecorder(task_config)
    out = []
    for i, ep in enumerate(episodes):
        if ep[0].step != 0 or len(ep) < 2:
            continue  # the bag started mid-episode or holds a single observation
        recorder.start(ep[0])
        reason = EndReason.NONE
        for prev, st in zip(ep[:-1], ep[1:]):
            cmd = commands.get(prev.stamp_ns)
            if cmd is None or recorder.steps >= task_config.max_steps:
                break
            reason = recorder.add(cmd, st)
            if reason != EndReason.NONE:
                break
        if recorder.steps == 0:
            continue
        if reason == EndReason.NONE:
            reason = EndReason.OBSERVATION_TIMEOUT   # the bag stops before the episode's end
        out.append(recorder.finish(reason, scenario=ep[0].scenario, episode=len(out),
                                   label=f'episode {ep[0].episode_id}'))
    if not out:
        raise ProtocolError(f'{path}: no episode starting at step 0 with commands')
    return out
