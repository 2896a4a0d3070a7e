"""Gymnasium environment around the in-process sim core, driven by the same :class:`Task`.

Observation: the (54,) float32 vector of :mod:`uav_agent.observation`; action: (4,) float32 in
[-1, 1] mapped to PWM by the configured :class:`uav_agent.action.PwmMap`. ``reset`` accepts
``options={'start': (position, rpy) | StartState, 'target': (3,)}``. ``info`` carries the PWM
applied (``pwm``) and the end reason name (``end_reason``); the last StepState is
``env.last_state`` (kept out of ``info``: its sim-time stamp never repeats across resets).
No rclpy.
"""
import gymnasium as gym
import numpy as np

from uav_agent.config import AgentConfig
from uav_agent.learner import make_pwm_map, make_task
from uav_agent.loop import WorldStepper
from uav_agent.observation import OBS_DIM


class UavEnv(gym.Env):
    """One quadrotor in a uav_sim World, thesis reward and end of episode."""

    metadata = {'render_modes': []}

    def __init__(self, config: AgentConfig = None, world=None):
        """Build the World from ``config`` unless one is given (it is then not closed here)."""
        from uav_agent.session import make_world
        self.config = config or AgentConfig()
        self.pwm_map = make_pwm_map(self.config)
        self.task = make_task(self.config, self.pwm_map)
        self._own_world = world is None
        if world is None:
            stage = self.config.observation.stage
            world = make_world(self.config, rangers=stage != 'SC0')
        self.world = world
        self.stepper = WorldStepper(world)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        self._pwm = np.zeros(4, dtype=np.float32)
        self.last_state = None
        """StepState of the last reset or step."""

    def reset(self, *, seed=None, options=None):
        """Start an episode; ``seed`` reseeds the world's sampler (0 is a valid seed)."""
        super().reset(seed=seed)
        options = options or {}
        state = self.stepper.reset(seed=seed, start=options.get('start'),
                                   target=options.get('target'))
        self.last_state = state
        return self.task.reset(state), {}

    def step(self, action):
        """Apply ``action`` for one control period (0.05 s)."""
        action = np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)
        pwm = self.pwm_map.to_pwm(action, out=self._pwm)
        self.stepper.send(pwm)
        state = self.stepper.receive()
        obs, r, terminated, truncated, reason = self.task.step(state)
        self.last_state = state
        info = {'pwm': pwm.copy(), 'end_reason': reason.name}
        return obs, float(r), bool(terminated), bool(truncated), info

    def close(self):
        """Close the World if this env created it."""
        if self._own_world:
            self.world.close()
