"""The one mapping from the actor's output a in [-1, 1]^4 to motor PWM [%] (pure numpy).

Modes (``PwmMapConfig.mode``):

- ``original``: ``pwm = clip(100 a, 0, 100)``, the thesis / reference code. Half of a squashed
  Gaussian centred on 0 lands on PWM 0, a dead zone that slows early learning (constants.md);
  kept only to reproduce the original.
- ``affine``: ``pwm = 50 + 50 a``, [-1, 1] -> [0, 100] with no dead zone.
- ``hover`` (default): hover-centred, two slopes, no dead zone: a = -1 -> 0, a = 0 -> the
  airframe's hover PWM h, a = +1 -> ``hover_max_pwm`` (default min(4.5 h, 100))::

      pwm = h (1 + a)                    for a < 0
      pwm = h + a (hover_max_pwm - h)    for a >= 0

  An untrained actor (a ~ 0) already roughly holds altitude. With the thesis airframe (h ~ 9 of
  100, thrust-to-weight 11) the affine map spends 90 % of its range on thrust that only crashes
  the vehicle. The top matters: with 3 h (PWM 27, thrust-to-weight 2.2) SAC rarely recovered
  from the double 45 deg corner-start tilts; 4.5 h (PWM 40, thrust-to-weight 3.4) did (81 %
  vs 33 % of those starts after ~40 k steps, seed 1).

Output is always clipped to [0, 100]. :meth:`PwmMap.to_action` inverts the map (used to put the
last command back into action units for the observation).
"""
from dataclasses import dataclass

import numpy as np

from uav_agent.errors import AgentConfigError

PWM_MIN = 0.0
PWM_MAX = 100.0
MODES = ('original', 'affine', 'hover')


@dataclass(frozen=True)
class PwmMapConfig:
    """How actions become PWM."""

    mode: str = 'hover'
    """One of ``original``, ``affine``, ``hover`` (module doc)."""
    hover_max_pwm: float = 0.0
    """Hover mode only: PWM at a = +1 [%]; 0 = min(4.5 x hover PWM, 100)."""


class PwmMap:
    """Action -> PWM; see the module doc. ``low``/``mid``/``high``: PWM at a = -1, 0, +1."""

    def __init__(self, config: PwmMapConfig, hover_pwm: float = 0.0):
        """Build the map; ``hover_pwm`` [%] is the airframe's hover PWM (hover mode only)."""
        if config.mode == 'original':
            low, mid, high = -100.0, 0.0, 100.0
        elif config.mode == 'affine':
            low, mid, high = 0.0, 50.0, 100.0
        elif config.mode == 'hover':
            if not (0.0 < hover_pwm < PWM_MAX):
                raise AgentConfigError(f'pwm_map.mode hover needs a hover PWM in (0, 100), '
                                       f'got {hover_pwm!r}')
            high = config.hover_max_pwm if config.hover_max_pwm > 0 else min(4.5 * hover_pwm,
                                                                             PWM_MAX)
            if not (hover_pwm < high <= PWM_MAX):
                raise AgentConfigError(f'pwm_map.hover_max_pwm={high!r} must be in (hover PWM '
                                       f'{hover_pwm:.3g}, 100]')
            low, mid = 0.0, float(hover_pwm)
        else:
            raise AgentConfigError(f'pwm_map.mode: unknown mode {config.mode!r}; '
                                   f'expected one of {MODES}')
        self.config = config
        self.low, self.mid, self.high = float(low), float(mid), float(high)
        self._neg = self.mid - self.low
        self._pos = self.high - self.mid

    @property
    def params(self):
        """(low, mid, high) PWM [%] at a = -1, 0, +1: what a checkpoint stores."""
        return (self.low, self.mid, self.high)

    @classmethod
    def from_params(cls, config, params):
        """Rebuild from :attr:`params` (as stored in an actor checkpoint)."""
        m = cls(PwmMapConfig('affine'))
        m.config = config
        m.low, m.mid, m.high = (float(v) for v in params)
        m._neg, m._pos = m.mid - m.low, m.high - m.mid
        return m

    def to_pwm(self, action, out=None):
        """Map action (4,) in [-1, 1] to PWM (4,) float32 [%] in [0, 100]; writes ``out``."""
        if out is None:
            out = np.empty(4, dtype=np.float32)
        a = np.asarray(action, dtype=np.float32)
        np.multiply(a, np.where(a < 0.0, self._neg, self._pos), out=out, casting='unsafe')
        out += self.mid
        np.clip(out, PWM_MIN, PWM_MAX, out=out)
        return out

    def to_action(self, pwm):
        """PWM [%] -> action units (inverse of the map; float32, same shape)."""
        d = np.asarray(pwm, dtype=np.float32) - self.mid
        return (d / np.where(d < 0.0, self._neg, self._pos)).astype(np.float32)

    def describe(self):
        """Short text for logs."""
        return (f'{self.config.mode}: a = -1, 0, +1 -> PWM {self.low:.4g}, {self.mid:.4g}, '
                f'{self.high:.4g} (clipped to [0, 100])')
