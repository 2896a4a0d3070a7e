"""The one mapping from the actor's output a in [-1, 1]^4 to motor PWM [%] (pure numpy).

Modes (``PwmMapConfig.mode``):

- ``original``: ``pwm = clip(100 a, 0, 100)``, the thesis / reference code. Half of a squashed
  Gaussian centred on 0 lands on PWM 0, a dead zone that slows early learning (the reference code);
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
- ``smooth``: the same three points as ``hover`` (a = -1, 0, +1 -> 0, h, ``hover_max_pwm``)
  joined by one cubic with slope ``hover_slope`` [PWM per unit a] at a = 0 (0 = h)::

      pwm = h + c1 a + c2 a^2 + c3 a^3,   c1 = hover_slope,
      c2 = (high + low - 2 h) / 2,        c3 = (high - low) / 2 - c1

  The ``hover`` map has a kink at the operating point: its slope is (high - h) above hover and
  h below (51 vs 9 PWM per unit for the thesis airframe), so a Gaussian action centred on 0
  flies on average more thrust than its mean (about +1.3 PWM, +7.6 % thrust, at sigma 0.08,
  pre-tanh) and the deterministic policy (the mean, as evaluated) is biased low. The cubic
  has one slope at hover (the fine control) and little curvature there (bias 0.1 PWM at the
  same sigma), and keeps the range of ``hover``. The config is refused if the cubic is not
  increasing on [-1, 1].

``boost_from`` k in (0, 1) (hover mode; 0 = off): the top of the range is stretched. Up to
a = k the map is the hover map; from k to 1 it rises linearly from there to ``boost_pwm``::

      pwm = pwm_k + (a - k) (boost_pwm - pwm_k) / (1 - k)   for a > k,  pwm_k = h + k (high - h)

An actor trained with the plain map and switched to the boosted one acts as before wherever
it commands a <= k (``sc1`` exceeds 0.9 in 37 of 21,392 steps from the steep starts), and
gains thrust beyond: the recovery from a 45 deg start needs more than PWM 60 for about half of
the starts that fail (docs/curriculum.md, SC1).

Output is always clipped to [0, 100]. :meth:`PwmMap.to_action` inverts the map (used to put the
last command back into action units for the observation).
"""
from dataclasses import dataclass

import numpy as np

from uav_agent.errors import AgentConfigError

PWM_MIN = 0.0
PWM_MAX = 100.0
ACT_DIM = 4
"""Actions: one value per motor, in [-1, 1]."""
MODES = ('original', 'affine', 'hover', 'smooth')
_INVERSE_GRID = 8193


@dataclass(frozen=True)
class PwmMapConfig:
    """How actions become PWM."""

    mode: str = 'hover'
    """One of ``original``, ``affine``, ``hover`` (module doc)."""
    hover_max_pwm: float = 0.0
    """Hover and smooth modes: PWM at a = +1 [%]; 0 = min(4.5 x hover PWM, 100)."""
    hover_slope: float = 0.0
    """Smooth mode only: d PWM / d a at a = 0 [PWM per unit action]; 0 = the hover PWM."""
    boost_from: float = 0.0
    """Hover mode only: 0 = off; k in (0, 1): above a = k the map rises linearly to
    ``boost_pwm`` at a = 1 (module doc)."""
    boost_pwm: float = 100.0
    """PWM at a = 1 with ``boost_from`` [%], above the hover map's value at k, <= 100."""


class PwmMap:
    """Action -> PWM; see the module doc. ``low``/``mid``/``high``: PWM at a = -1, 0, +1."""

    def __init__(self, config: PwmMapConfig, hover_pwm: float = 0.0):
        """Build the map; ``hover_pwm`` [%] is the airframe's hover PWM (hover mode only)."""
        if config.mode == 'original':
            low, mid, high = -100.0, 0.0, 100.0
        elif config.mode == 'affine':
            low, mid, high = 0.0, 50.0, 100.0
        elif config.mode in ('hover', 'smooth'):
            if not (0.0 < hover_pwm < PWM_MAX):
                raise AgentConfigError(f'pwm_map.mode {config.mode} needs a hover PWM in '
                                       f'(0, 100), got {hover_pwm!r}')
            high = config.hover_max_pwm if config.hover_max_pwm > 0 else min(4.5 * hover_pwm,
                                                                             PWM_MAX)
            if not (hover_pwm < high <= PWM_MAX):
                raise AgentConfigError(f'pwm_map.hover_max_pwm={high!r} must be in (hover PWM '
                                       f'{hover_pwm:.3g}, 100]')
            low, mid = 0.0, float(hover_pwm)
        else:
            raise AgentConfigError(f'pwm_map.mode: unknown mode {config.mode!r}; '
                                   f'expected one of {MODES}')
        self._set(config, low, mid, high)

    def _set(self, config, low, mid, high):
        self.config = config
        self.low, self.mid, self.high = float(low), float(mid), float(high)
        self._neg = self.mid - self.low
        self._pos = self.high - self.mid
        self._cubic = None
        self._boost = None
        if not config.boost_from and config.boost_pwm != PWM_MAX:
            raise AgentConfigError(f'pwm_map.boost_pwm={config.boost_pwm!r} has no effect '
                                   'without boost_from (set both, or neither)')
        if config.boost_from:
            k = float(config.boost_from)
            if config.mode != 'hover' or not 0.0 < k < 1.0:
                raise AgentConfigError(f'pwm_map.boost_from={config.boost_from!r}: a boost '
                                       f'needs mode hover (got {config.mode!r}) and k in (0, 1)')
            at_k = self.mid + k * self._pos
            if not at_k < config.boost_pwm <= PWM_MAX:
                raise AgentConfigError(f'pwm_map.boost_pwm={config.boost_pwm!r} must be in '
                                       f'(PWM {at_k:.4g} at a = {k:g}, 100]')
            self._boost = (np.float32(k), np.float32(at_k),
                           np.float32((config.boost_pwm - at_k) / (1.0 - k)))
        if config.mode == 'smooth':
            c1 = config.hover_slope if config.hover_slope > 0 else self.mid - self.low
            c2 = (self.high + self.low - 2.0 * self.mid) / 2.0
            c3 = (self.high - self.low) / 2.0 - c1
            grid = np.linspace(-1.0, 1.0, _INVERSE_GRID)
            slope = c1 + 2.0 * c2 * grid + 3.0 * c3 * grid * grid
            if config.hover_slope < 0 or slope.min() <= 0.0:
                raise AgentConfigError(
                    f'pwm_map.hover_slope={config.hover_slope!r}: the smooth map through PWM '
                    f'{self.low:.4g}, {self.mid:.4g}, {self.high:.4g} is not increasing on '
                    f'[-1, 1] with that slope (it must lie in (0, {self.high - self.low:.4g}) '
                    'and fit the curvature)')
            self._cubic = (np.float32(c1), np.float32(c2), np.float32(c3))
            self._grid_a = grid
            self._grid_pwm = self.mid + grid * (c1 + grid * (c2 + grid * c3))

    @property
    def params(self):
        """(low, mid, high) PWM [%] at a = -1, 0, +1: what a checkpoint stores."""
        return (self.low, self.mid, self.high)

    @property
    def pwm_range(self):
        """(PWM at a = -1, PWM at a = +1) [%]: the commands the map can send (boost included)."""
        low, high = self.to_pwm(np.array([-1.0, 1.0, -1.0, 1.0], np.float32))[:2]
        return float(low), float(high)

    @classmethod
    def from_params(cls, config, params):
        """Rebuild from :attr:`params` (as stored in an actor checkpoint)."""
        m = cls(PwmMapConfig('affine'))
        m._set(config, *(float(v) for v in params))
        return m

    def to_pwm(self, action, out=None):
        """Map action (4,) in [-1, 1] to PWM (4,) float32 [%] in [0, 100]; writes ``out``."""
        if out is None:
            out = np.empty(4, dtype=np.float32)
        a = np.asarray(action, dtype=np.float32)
        if self._cubic is not None:
            c1, c2, c3 = self._cubic
            np.multiply(a, c1 + a * (c2 + a * c3), out=out, casting='unsafe')
        else:
            np.multiply(a, np.where(a < 0.0, self._neg, self._pos), out=out, casting='unsafe')
        out += self.mid
        if self._boost is not None:
            k, at_k, slope = self._boost
            np.copyto(out, at_k + (a - k) * slope, where=a > k, casting='unsafe')
        np.clip(out, PWM_MIN, PWM_MAX, out=out)
        return out

    def to_pwm_torch(self, action):
        """:meth:`to_pwm` for a torch tensor (..., 4), differentiable (uav_agent.apg).

        The same map and clip as :meth:`to_pwm`; the gradient is the map's slope (0 where the
        clip bites).
        """
        import torch
        a = action
        if self._cubic is not None:
            c1, c2, c3 = (float(c) for c in self._cubic)
            out = self.mid + a * (c1 + a * (c2 + a * c3))
        else:
            out = self.mid + a * torch.where(a < 0.0, self._neg, self._pos)
        if self._boost is not None:
            k, at_k, slope = (float(c) for c in self._boost)
            out = torch.where(a > k, at_k + (a - k) * slope, out)
        return out.clamp(PWM_MIN, PWM_MAX)

    def to_action(self, pwm):
        """PWM [%] -> action units (inverse of the map; float32, same shape).

        Smooth mode: interpolated on a dense table of the cubic (error < 1e-6 in a).
        """
        if self._cubic is not None:
            return np.interp(np.asarray(pwm, dtype=np.float64), self._grid_pwm,
                             self._grid_a).astype(np.float32)
        pwm = np.asarray(pwm, dtype=np.float32)
        d = pwm - self.mid
        a = np.asarray(d / np.where(d < 0.0, self._neg, self._pos), dtype=np.float32)
        if self._boost is not None:
            k, at_k, slope = self._boost
            np.copyto(a, k + (pwm - at_k) / slope, where=pwm > at_k, casting='unsafe')
        return a

    def describe(self):
        """Short text for logs."""
        if self._boost is not None:
            k, at_k, _ = self._boost
            text = (f'{self.config.mode}: a = -1, 0, {float(k):g}, +1 -> PWM {self.low:.4g}, '
                    f'{self.mid:.4g}, {float(at_k):.4g}, {self.config.boost_pwm:.4g} (boosted '
                    f'above {float(k):g})')
        else:
            text = (f'{self.config.mode}: a = -1, 0, +1 -> PWM {self.low:.4g}, {self.mid:.4g}, '
                    f'{self.high:.4g}')
        if self._cubic is not None:
            text += f' (cubic, slope {float(self._cubic[0]):.4g} at a = 0)'
        return text + ' (clipped to [0, 100])'
