"""The fallback after a fault: hold the vehicle level and let it down, with no controller state.

When the controller faults (or there is no finite estimate to fly on) the core still has to
command the rotors. Hover thrust split evenly is not enough: the payload makes pitch open-loop
unstable (``I_yy thdd = m_p l_p g sin(th) + M``), and the vehicle tumbled in 2.5 s. This law is
the simplest one that holds it: a pitch moment that cancels the payload's and places the pitch
poles at ``OMEGA_RADPS`` with damping ``ZETA`` about a small pitch that brakes the horizontal
speed (``xdd = -F sin th / (m + m_p)``: nose up slows a forward motion),

    th_d = clip(K_XD xd, +-TH_MAX)
    M = -m_p l_p g sin(th) - I_yy (OMEGA^2 (th - th_d) + 2 ZETA OMEGA thd),

and a total thrust that tracks a descent at the landing speed, tilted by the pitch,

    F = (m + m_p) (g + K_VZ (-v_land - zd)) / max(cos th, 0.5),

mixed with attitude priority (``mixer.mix_desaturate``). Without a pitch estimate it damps the
measured rate only (``th`` taken as 0). Pure: the nominal model in, rotor commands out.
"""
from __future__ import annotations

import math

from .interface import PlantModel
from .mixer import mix_desaturate

OMEGA_RADPS = 6.0
ZETA = 0.9
K_VZ = 2.0           # 1/s: vertical speed error to acceleration
K_XD = 0.15          # rad per m/s: horizontal speed to pitch
TH_MAX = 0.2         # rad: the largest pitch it asks for


def fallback_thrusts(th_rad: float, thd_radps: float, xd_mps: float, zd_mps: float, model: PlantModel,
                     land_speed_mps: float, T_max_N: float) -> tuple[float, float]:
    """Rotor commands ``(T_L, T_R)`` in N (the actuator's units: thrust / c_t), in ``[0, T_max]``.
    A value that is not finite counts as 0 (no pitch, rate or speed known)."""
    th = th_rad if math.isfinite(th_rad) else 0.0
    thd = thd_radps if math.isfinite(thd_radps) else 0.0
    xd = xd_mps if math.isfinite(xd_mps) else 0.0
    zd = zd_mps if math.isfinite(zd_mps) else 0.0
    th = max(-1.0, min(1.0, th))
    th_d = max(-TH_MAX, min(TH_MAX, K_XD * xd))
    I = model.I_yy_kgm2
    M = (-model.m_p_kg * model.l_p_m * model.g_mps2 * math.sin(th)
         - I * (OMEGA_RADPS ** 2 * (th - th_d) + 2.0 * ZETA * OMEGA_RADPS * thd))
    m = model.m_kg + model.m_p_kg
    a = max(0.0, model.g_mps2 + K_VZ * (-land_speed_mps - zd))
    F = m * a / max(math.cos(th), 0.5)
    TL, TR, _, _ = mix_desaturate(F / model.c_t, M / model.c_t, model.l_m, T_max_N)
    return TL, TR
