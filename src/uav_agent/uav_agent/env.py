"""Gymnasium environment around the in-process sim core, driven by the same :class:`Task`.

Observation: the (54,) float32 vector of :mod:`uav_agent.observation`; action: (4,) float32 in
[-1, 1] mapped to PWM by the configured :class:`uav_agent.action.PwmMap`. ``reset`` accepts
``options={'start': (position, rpy) | StartState, 'target': (3,)}``. ``info`` carries the PWM
applied (``pwm``) and the end reason name (``end_reason``); the last StepState is
``env.last_state`` (kept out of ``info``: its sim-time stamp never repeats across resets).
Registered with Gymnasium on import: ``gym.make('UavRl-SC0-v0')`` .. ``'UavRl-SC3-v0'`` build
the env of ``config/trainer_sc<n>.yaml`` (stage, reward, PWM map of that stage); the episode's
time limit is the task's own (``truncated``), so no TimeLimit wrapper is added. No rclpy.

Example::

    import gymnasium as gym
    import uav_agent.env  # noqa: F401  (registers the ids)
    env = gym.make('UavRl-SC1-v0')
    obs, info = env.reset(seed=0)
"""
import gymnasium as gym
import numpy as np

from uav_agent.config import AgentConfig
from uav_agent.learner import make_pwm_map, make_task
from uav_agent.loop import WorldStepper
from uav_agent.observation import OBS_DIM, observation_bounds


class UavEnv(gym.Env):
    """One quadrotor in a uav_sim World, thesis reward and end of episode."""

    metadata = {'render_modes': []}

    def __init__(self, config: AgentConfig = None, world=None):
        """Build the World of ``config`` unless one is given (it is then not closed here).

        The World has the stage's rangers and cameras; image stages get the encoder in the loop.
        """
        from uav_agent.session import make_encoder, make_world
        self.config = config or AgentConfig()
        self.pwm_map = make_pwm_map(self.config)
        self.task = make_task(self.config, self.pwm_map)
        self._own_world = world is None
        if world is None:
            world = make_world(self.config)        # the stage's rangers and cameras
        self.world = world
        # a stage that reads image codes gets the encoder in the loop (uav_agent.codes)
        self.stepper = WorldStepper(world, encoder=make_encoder(self.config))
        low, high = observation_bounds()
        self.observation_space = gym.spaces.Box(low, high, (OBS_DIM,), np.float32)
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


#: Gymnasium ids, one per scenario (the config of that stage's trainer)
ENV_IDS = {f'UavRl-{sc}-v0': sc for sc in ('SC0', 'SC1', 'SC2', 'SC3')}


def make_env(scenario='SC0', config=None):
    """Build the :class:`UavEnv` of ``scenario`` (the entry point of the registered ids).

    The config is ``config/trainer_<scenario>.yaml``, or the :class:`AgentConfig` given.
    """
    if config is None:
        from uav_agent.config import config_file, load_agent_config
        config = load_agent_config(config_file(f'trainer_{scenario.lower()}.yaml'))
    return UavEnv(config)


for _id, _scenario in ENV_IDS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point='uav_agent.env:make_env',
                     kwargs={'scenario': _scenario}, max_episode_steps=None,
                     disable_env_checker=True)
