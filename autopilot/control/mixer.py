"""Mixer: desired total thrust and pitching moment -> desired rotor thrusts (eqs. 34-35).

    T_L,d = F_T,d/2 + M_T,d/l,     T_R,d = F_T,d/2 - M_T,d/l

Consistency with the plant (paper-notes: ``M = (T_L - T_R) l/2``, rotors at +-l/2): the mixer
gives ``T_L,d - T_R,d = 2 M_T,d/l``, hence ``(T_L,d - T_R,d) l/2 = M_T,d`` and
``T_L,d + T_R,d = F_T,d``.  So dividing by ``l`` (not ``l/2``) in eqs. 34-35 is exactly the
inverse of the paper's own moment definition ``M_T,d = (T_L,d - T_R,d) l/2``: there is no
factor-of-two error; ``l`` is the rotor-to-rotor distance and each moment arm is ``l/2``.
(``tests/test_control.py::test_mixer_inverts_moment_definition`` checks it.)

The clamp to ``[0, T_max]`` is applied per rotor afterwards, as the paper's actuators are bounded
there; it does not try to preserve the moment over the total thrust.
"""

from __future__ import annotations

from typing import Tuple


def mix(F_T_d_N: float, M_T_d_Nm: float, l_m: float) -> Tuple[float, float]:
    """Eqs. 34-35: ``(T_L,d, T_R,d)`` from total thrust and nose-up moment (no clamp)."""
    half = 0.5 * F_T_d_N
    dm = M_T_d_Nm / l_m
    return half + dm, half - dm


def unmix(T_L_N: float, T_R_N: float, l_m: float) -> Tuple[float, float]:
    """Plant side: ``(F, M) = (T_L + T_R, (T_L - T_R) l/2)``."""
    return T_L_N + T_R_N, (T_L_N - T_R_N) * 0.5 * l_m


def clamp_thrusts(T_L_N: float, T_R_N: float, T_max_N: float) -> Tuple[float, float, bool]:
    """Clamp each rotor to ``[0, T_max]``; the flag is True when either clamp acted."""
    sat = False
    if T_L_N < 0.0:
        T_L_N, sat = 0.0, True
    elif T_L_N > T_max_N:
        T_L_N, sat = T_max_N, True
    if T_R_N < 0.0:
        T_R_N, sat = 0.0, True
    elif T_R_N > T_max_N:
        T_R_N, sat = T_max_N, True
    return T_L_N, T_R_N, sat


def mix_and_clamp(
    F_T_d_N: float, M_T_d_Nm: float, l_m: float, T_max_N: float
) -> Tuple[float, float, bool]:
    """``mix`` then ``clamp_thrusts``: ``(T_L,d, T_R,d, saturated)``."""
    half = 0.5 * F_T_d_N
    dm = M_T_d_Nm / l_m
    return clamp_thrusts(half + dm, half - dm, T_max_N)
