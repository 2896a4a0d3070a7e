"""Mirror symmetries of the quadrotor task, for replay augmentation. Pure numpy / torch.

The airframe (rotors on the diagonals, diagonal inertia, a box hull, spin directions -, +, -, +
for motors FL, FR, RR, RL) and the SC0 task (target above the floor, start grid symmetric
about it, reward and end of episode depending on distance, |body rates|, the floor) are
symmetric under reflection through the vertical planes x = target_x and y = target_y, applied
to the world and the body frame together. A reflection swaps the spin direction of a
propeller, so it maps each motor onto the neighbour with the opposite spin:

=========  =========================  =====================================================
element    motors (FL, FR, RR, RL)     observation (M = reflection matrix, det M = -1)
=========  =========================  =====================================================
mirror y   FR, FL, RL, RR              e' = M e, R' = M R M, omega' = -M omega, v' = M v
mirror x   RL, RR, FR, FL              same with the x reflection
both       RR, RL, FL, FR              the 180 deg rotation about z (det +1, omega' = M omega)
=========  =========================  =====================================================

Rewards and terminal flags are unchanged, so each stored transition stands for four. Only
the groups of the SC0 stage are covered (position error, rotation matrix, body rates,
velocity in the world or body frame, last command); a stage that enables other groups
(rangers, images, absolute position) is refused. ``test/test_agent_symmetry.py`` checks
the claim on PyBullet: mirrored starts and mirrored commands give the mirrored trajectory.
"""
import numpy as np
import torch

from uav_agent.errors import AgentConfigError
from uav_agent.observation import OBS_DIM, SLICES, STAGES

#: motor permutation of each element: new motor i takes the command of motor PERM[i]
MOTOR_PERMS = {'identity': (0, 1, 2, 3), 'mirror_y': (1, 0, 3, 2), 'mirror_x': (3, 2, 1, 0),
               'both': (2, 3, 0, 1)}
#: diagonal of the reflection (or rotation) matrix of each element
AXES = {'identity': (1, 1, 1), 'mirror_y': (1, -1, 1), 'mirror_x': (-1, 1, 1),
        'both': (-1, -1, 1)}
ELEMENTS = ('identity', 'mirror_y', 'mirror_x', 'both')
_SUPPORTED = frozenset(STAGES['SC0'])


def observation_map(element):
    """(index (54,), sign (54,)) with ``obs'[k] = sign[k] * obs[index[k]]`` for ``element``."""
    m = np.array(AXES[element], dtype=np.float32)
    det = float(np.prod(m))
    index = np.arange(OBS_DIM)
    sign = np.ones(OBS_DIM, dtype=np.float32)
    sign[SLICES['UAV_Position_X_Y_Z']] = m
    sign[SLICES['UAV_Rotation_Matrix']] = np.outer(m, m).reshape(9)
    sign[SLICES['UAV_Angular_Velocity']] = det * m
    sign[SLICES['UAV_Linear_Velocity']] = m          # world or body frame: same reflection
    act = SLICES['UAV_Propellers_Action']
    index[act] = act.start + np.array(MOTOR_PERMS[element])
    return index, sign


def check_stage(stage):
    """Refuse a stage with observation groups the mirror maps do not cover."""
    extra = sorted(set(STAGES[stage]) - _SUPPORTED)
    if extra:
        raise AgentConfigError(f'sac.augment_mirror: stage {stage} enables {extra}, which the '
                               'mirror maps do not cover (SC0 groups only)')


class MirrorAugmenter:
    """Replace each row of a replay batch by a uniformly drawn mirror image of itself."""

    def __init__(self, generator: torch.Generator):
        """Draw the element of each row from ``generator`` (seeded by the learner)."""
        maps = [observation_map(e) for e in ELEMENTS]
        self.obs_index = torch.from_numpy(np.stack([i for i, _ in maps]))      # (4, 54)
        self.obs_sign = torch.from_numpy(np.stack([s for _, s in maps]))       # (4, 54)
        self.act_index = torch.tensor([MOTOR_PERMS[e] for e in ELEMENTS])     # (4, 4)
        self.generator = generator

    def __call__(self, batch):
        """(obs, act, rew, next_obs, term) -> the same with every row mirrored at random."""
        obs, act, rew, next_obs, term = batch
        g = torch.randint(0, len(ELEMENTS), (obs.shape[0],), generator=self.generator)
        oi, os_ = self.obs_index[g], self.obs_sign[g]
        return (obs.gather(1, oi) * os_, act.gather(1, self.act_index[g]), rew,
                next_obs.gather(1, oi) * os_, term)
