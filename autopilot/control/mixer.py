"""Mixer: desired total thrust and pitching moment -> desired rotor thrusts (eqs. 34-35).

    T_L,d = F_T,d/2 + M_T,d/l,     T_R,d = F_T,d/2 - M_T,d/l

Consistency with the plant (docs/conventions.md: ``M = (T_L - T_R) l/2``, rotors at +-l/2): the mixer
gives ``T_L,d - T_R,d = 2 M_T,d/l``, hence ``(T_L,d - T_R,d) l/2 = M_T,d`` and
``T_L,d + T_R,d = F_T,d``.  So dividing by ``l`` (not ``l/2``) in eqs. 34-35 is exactly the
inverse of the paper's own moment definition ``M_T,d = (T_L,d - T_R,d) l/2``: there is no
factor-of-two error; ``l`` is the rotor-to-rotor distance and each moment arm is ``l/2``.
(``tests/test_control.py::test_mixer_inverts_moment_definition`` checks it.)

The clamp to ``[0, T_max]`` is applied per rotor afterwards, as the paper's actuators are bounded
there (``clamp_thrusts``: it does not try to preserve the moment over the total thrust), or, with
``mix_desaturate(..., airmode=True)``, the way PX4's airmode does it: the collective is shifted so
that the moment is delivered whole (attitude before thrust), and only a moment beyond full
differential authority is cut.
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


def mix_collective_first(F_N: float, M_Nm: float, l_m: float, T_max_N: float) -> Tuple[float, float, bool]:
    """Eqs. 34-35 where a rotor that would leave ``[0, T_max]`` gives up moment, never thrust to
    the sum: the total stays within ``[0, F_N]`` (``F_N`` itself clipped to ``[0, 2 T_max]``), and
    the moment is cut to what fits around it (PX4's mixer without airmode at the bottom: roll and
    pitch are reduced to unsaturate). Per-rotor clipping instead raises the sum whenever a rotor
    would go negative, by as much as the moment asks for. ``(T_L, T_R, saturated)``."""
    F = 0.0 if F_N < 0.0 else (2.0 * T_max_N if F_N > 2.0 * T_max_N else F_N)
    half = 0.5 * F
    dm = M_Nm / l_m
    room = half if half < T_max_N - half else T_max_N - half    # how far each rotor may move from half
    sat = F != F_N
    if dm > room:
        dm, sat = room, True
    elif dm < -room:
        dm, sat = -room, True
    return half + dm, half - dm, sat


def mix_desaturate(
    F_N: float, M_Nm: float, l_m: float, T_max_N: float, airmode: bool = True
) -> Tuple[float, float, bool, int]:
    """Mixer (eqs. 34-35) with attitude-priority desaturation.

    Returns ``(T_L, T_R, saturated, moment_sat)`` with both thrusts in ``[0, T_max]`` and
    ``moment_sat`` = +1 / -1 when the delivered moment ``(T_L - T_R) l/2`` is less positive /
    less negative than ``M_Nm`` (0 when the full moment is delivered).
    """
    half = 0.5 * F_N
    dm = M_Nm / l_m
    TL = half + dm
    TR = half - dm
    if 0.0 <= TL <= T_max_N and 0.0 <= TR <= T_max_N:
        return TL, TR, False, 0
    adm = abs(dm)
    if airmode:
        if 2.0 * adm > T_max_N:  # the moment alone does not fit: full differential authority
            adm = 0.5 * T_max_N
            dm = adm if dm > 0.0 else -adm
            half = adm
        elif half < adm:  # shift the collective up so the low rotor reaches 0
            half = adm
        elif half > T_max_N - adm:  # shift it down so the high rotor reaches T_max
            half = T_max_N - adm
        TL = half + dm
        TR = half - dm
    else:
        # PX4 MC_AIRMODE = 0: the collective may only be reduced; then clip per rotor
        hi = TL if TL > TR else TR
        if hi > T_max_N:
            shift = hi - T_max_N
            if shift > half:
                shift = half if half > 0.0 else 0.0
            TL -= shift
            TR -= shift
        TL = 0.0 if TL < 0.0 else (T_max_N if TL > T_max_N else TL)
        TR = 0.0 if TR < 0.0 else (T_max_N if TR > T_max_N else TR)
    M_del = (TL - TR) * 0.5 * l_m
    tol = 1e-9 * (1.0 + abs(M_Nm))
    if M_del < M_Nm - tol:
        msat = 1
    elif M_del > M_Nm + tol:
        msat = -1
    else:
        msat = 0
    return TL, TR, True, msat
