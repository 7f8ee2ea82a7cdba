"""Second-order command filter giving ``th_d`` and its first two derivatives.

The paper's inner loop (eqs. 29-33) needs ``thd_d`` and ``thdd_d`` but does not say where they
come from.  We use a command filter (as in command-filtered backstepping) rather than analytic
differentiation of eq. 26: differentiating ``th_d = -atan2(u2, u1)`` twice needs ``u1_dot``,
``u1_ddot``, ... which contain the measured accelerations and jerks, the adaptation rates and the
derivative of ``sat``, none of which the autopilot has cleanly.  The filter is

    y_ddot = wn^2 (u - y) - 2 wn y_dot          (critically damped, zeta = 1, DC gain 1)

with ``u`` the raw outer-loop ``th_d``.  The inner loop tracks the filter's consistent triple
``(y, y_dot, y_ddot)`` so ``thd_d`` really is the derivative of the ``th_d`` being tracked.

Discretisation: the input is held over the tick (zero-order hold) and the filter is advanced with
its *exact* transition for that hold, so it is stable and exact for any ``dt`` (no Euler error):
with ``e = y - u``, ``B = y_dot + wn e`` and ``E = exp(-wn dt)``

    e(dt) = (e + B dt) E,        y_dot(dt) = (y_dot - wn B dt) E.

``filter_step`` returns the outputs at the start of the tick (``y``, ``y_dot``), the *mean*
acceleration over the tick ``y_ddot = (y_dot(dt) - y_dot)/dt`` (all causal: they use the current
input only), and the state advanced to the end of the tick.  The mean rather than the
instantaneous ``wn^2 (u - y) - 2 wn y_dot`` is used because under the hold the instantaneous
acceleration jumps by ``wn^2 du`` at every sample: at the start of the tick it leads the
continuous-time value by ``wn^2 u_dot dt/2`` (0.5 rad/s^2 for a 0.3 rad, 2 rad/s sine at 250 Hz),
while the mean is within ``O(dt^2)``.  For ``dt = 0`` the instantaneous value is returned.  The error ``u - y`` is wrapped to ``(-pi, pi]`` so an ``atan2``
wrap of ``u`` does not kick the filter by ``2 pi``.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Tuple

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_exp = math.exp


def wrap_pi(a: float) -> float:
    """Angle wrapped to ``(-pi, pi]`` (identity for ``|a| <= pi``, cheap in that case)."""
    if -_PI < a <= _PI:
        return a
    a = math.fmod(a + _PI, _TWO_PI)
    if a <= 0.0:
        a += _TWO_PI
    return a - _PI


class FilterState(NamedTuple):
    y: float = 0.0
    y_dot: float = 0.0


def filter_step(
    y: float, y_dot: float, u: float, wn: float, dt: float
) -> Tuple[float, float, float, float, float]:
    """One tick: ``(y, y_dot, y_ddot, y_next, y_dot_next)``.

    The first three are the outputs at the start of the tick, the last two the state at its end.
    """
    e = y - u
    if e > _PI or e <= -_PI:  # wrap_pi(e), called only when it has something to do
        e = wrap_pi(e)
    B = y_dot + wn * e
    E = _exp(-wn * dt)
    e1 = (e + B * dt) * E
    yd1 = (y_dot - wn * B * dt) * E
    if dt > 0.0:
        y_ddot = (yd1 - y_dot) / dt
    else:
        y_ddot = -wn * wn * e - 2.0 * wn * y_dot
    y1 = y + (e1 - e)
    if y1 > _PI or y1 <= -_PI:
        y1 = wrap_pi(y1)
    return y, y_dot, y_ddot, y1, yd1
