"""Labelled camera image sets from the simulator core (uav_sim.World): the data generator.

For each scenario (SC0-SC3) and episode: reset the world with a random start pose (uniform
position inside the arena less a margin, uniform heading, small random roll/pitch), then
``frames_per_episode`` times: hover for a few control steps (the people walk on) and record the
front and floor images. An episode ends early on a collision (e.g. a start inside an obstacle,
whose view would be no camera view) or on leaving the arena; the collision flag is only known
after a step, hence at least one step before each frame.
Everything random comes from one seeded ``np.random.Generator``. Pure Python (PyBullet), no rclpy.
"""
from dataclasses import asdict, dataclass
import math
from typing import Callable, Optional

import numpy as np

from uav_encoder.dataset import ImageSet


@dataclass(frozen=True)
class GenerateConfig:
    """How to fly the sim for images."""

    scenarios: tuple = ('SC0', 'SC1', 'SC2', 'SC3')
    """Scenarios to visit, each with the same number of episodes."""
    episodes_per_scenario: int = 25
    """Random start poses per scenario."""
    frames_per_episode: int = 10
    """Image pairs recorded per episode (the first at the start pose)."""
    steps_between_frames: int = 4
    """Control steps of hovering before each recorded pair (people keep walking), >= 1."""
    margin: float = 0.3
    """Distance of start positions from the arena's walls, floor and ceiling [m]."""
    max_height: float = 2.5
    """Highest start altitude [m, world z] (also capped by the arena)."""
    max_tilt: float = 0.15
    """Roll and pitch of start poses uniform in [-max_tilt, max_tilt] [rad]."""
    airframe: str = 'thesis'
    """Airframe of the sim (its hover PWM is applied between frames)."""

    def __post_init__(self):
        """Check ranges; messages name the field."""
        for name in ('episodes_per_scenario', 'frames_per_episode'):
            if int(getattr(self, name)) < 1:
                raise ValueError(f'GenerateConfig.{name} must be >= 1, got '
                                 f'{getattr(self, name)!r}')
        if self.steps_between_frames < 1:
            raise ValueError(f'GenerateConfig.steps_between_frames must be >= 1, got '
                             f'{self.steps_between_frames!r}')
        if not self.scenarios:
            raise ValueError('GenerateConfig.scenarios is empty')
        object.__setattr__(self, 'scenarios', tuple(self.scenarios))


def generate_images(config: GenerateConfig = GenerateConfig(), seed: int = 0,
                    progress: Optional[Callable[[str, int], None]] = None) -> ImageSet:
    """Fly the sim core through ``config.scenarios`` -> an :class:`ImageSet` (seeded).

    ``progress(scenario, pairs_so_far)`` is called after each episode.
    """
    from uav_sim.airframe import load_airframe
    from uav_sim.world import StartState, World, WorldConfig

    if seed is None:
        raise ValueError('generate_images needs a seed (an int) for a reproducible set')
    rng = np.random.default_rng(seed)
    hover = np.full(4, load_airframe(config.airframe).hover_pwm(), dtype=np.float32)
    rows = {k: [] for k in ('front', 'floor', 'scenario', 'position', 'orientation',
                            'stamp_ns', 'episode')}
    skipped = 0
    world = World(WorldConfig(scenario=config.scenarios[0], airframe=config.airframe,
                              cameras=True), seed=int(rng.integers(2**31)))
    try:
        for scenario in config.scenarios:
            for _ in range(config.episodes_per_scenario):
                a = world.arena
                m = config.margin
                pos = np.array([rng.uniform(a.xmin + m, a.xmax - m),
                                rng.uniform(a.ymin + m, a.ymax - m),
                                rng.uniform(a.zmin + m, max(a.zmin + m,
                                                            min(a.zmax - m, config.max_height)))])
                rpy = np.array([rng.uniform(-config.max_tilt, config.max_tilt),
                                rng.uniform(-config.max_tilt, config.max_tilt),
                                rng.uniform(-math.pi, math.pi)])
                start = StartState(position=pos, rpy=rpy, linear_velocity=np.zeros(3),
                                   angular_velocity=np.zeros(3))
                state = world.reset(seed=int(rng.integers(2**31)), scenario=scenario,
                                    start=start)
                for _ in range(config.frames_per_episode):
                    for _ in range(config.steps_between_frames):
                        state = world.step(hover)
                    if state.collision or not state.inside_arena:
                        skipped += 1  # e.g. a start inside an obstacle: not a camera view
                        break
                    rows['front'].append(np.array(state.image_front, dtype=np.uint8))
                    rows['floor'].append(np.array(state.image_floor, dtype=np.uint8))
                    rows['scenario'].append(scenario)
                    rows['position'].append(np.array(state.position, dtype=np.float64))
                    rows['orientation'].append(np.array(state.orientation, dtype=np.float64))
                    rows['stamp_ns'].append(int(state.stamp_ns))
                    rows['episode'].append(int(state.episode_id))
                if progress is not None:
                    progress(scenario, len(rows['front']))
    finally:
        world.close()
    if not rows['front']:
        raise RuntimeError('generate_images: every episode started in a collision; no images')
    return ImageSet(front=np.stack(rows['front']), floor=np.stack(rows['floor']),
                    scenario=np.array(rows['scenario']),
                    position=np.stack(rows['position']),
                    orientation=np.stack(rows['orientation']),
                    stamp_ns=np.array(rows['stamp_ns'], dtype=np.int64),
                    episode=np.array(rows['episode'], dtype=np.int64),
                    metadata={'source': 'uav_sim.World', 'seed': seed,
                              'generate_config': {**asdict(config),
                                                  'scenarios': list(config.scenarios)},
                              'episodes_cut_short': skipped})
