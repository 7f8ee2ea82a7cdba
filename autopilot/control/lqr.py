"""Baseline 'lqr': LQR about hover with integral action on ``x`` and ``z`` (second peer).

Frames and signs follow ``docs/conventions.md`` (``z`` up, pitch ``th`` positive nose-up).

Model (eq. 3 of the paper, the linearisation of eq. 2 about hover ``th = 0``, ``F = m g/c_t``,
zero velocity, drag terms vanish there), nominal parameters from ``params.plant``
(``m = m + m_p``, ``I_yy``, ``k_p = m_p l_p g``, ``c_t``)::

    state  e = [x - x_r, z - z_r, th - th_r, xd - xd_r, zd - zd_r, thd - thd_r, i_x, i_z]
    i_x' = x - x_d,   i_z' = z - z_d                      (integral action, augmented state)
    xd'  = -g th
    zd'  = c_t dF / m
    thd' = (k_p th + c_t M) / I_yy
    u = [dF, M] = u_ff - K e,     K = R^-1 B^T P,  P from scipy.linalg.solve_continuous_are

``K`` (2 x 8) is computed once, when the params object is built (``LQRParams.__post_init__``);
``step`` is plain Python floats.

Feed-forward of the reference acceleration (the natural flat-output trim of the planar vehicle):
the trim pitch ``th_r = -atan2(xdd_d, g + zdd_d)`` (nose down for a forward acceleration, as
``xdd = -F sin(th)/m``) and its rate ``thd_r`` from the reference jerk when the reference
provides it (0 otherwise) enter ``e``; the collective carries
``F_ff = m sqrt(xdd_d^2 + (g + zdd_d)^2) / c_t`` and the moment ``M_ff = -k_p sin(th_r) / c_t``
(what holds the trim pitch against the nominal payload moment).  Then
``F_T,d = F_ff - K_F e`` and ``M_T,d = M_ff - K_M e``.

Integral action rejects what the nominal model gets wrong at hover: a wrong mass or ``c_t``
(vertical force offset -> ``i_z``) and a payload moment / offset that does not match the nominal
one (pitch trim -> ``x`` offset -> ``i_x``).  Anti-windup: conditional integration (both
integrators are frozen while the mixer saturates; an axis integrates only while its velocity
error is below ``int_vel_band_mps``, so a step transient does not charge the integrator: without
this band the 2 m x step overshoots 24 %, with it 6 %) plus a clamp ``|i| <= int_max_m_s``.  The
position error fed to the LQR (and to its integrators) is clipped to ``+-pos_err_max_m`` per
axis, so a large step asks for a bounded tilt instead of the linear model's unbounded answer (the
same role as PX4's velocity limit); the trim pitch is limited to ``+-tilt_max_rad``.

Weights (Bryson's rule, ``Q_ii = 1/dev_i^2``, ``R_jj = 1/dev_j^2``; defaults and why):

==========  ==========  ==================================================================
weight      default     why
==========  ==========  ==================================================================
x, z        0.25 m      position first: translational poles ~2-3 rad/s, the same range as
                        the PID cascade's outer loops
th          0.5 rad     tilt is cheap up to ~30 deg (the pitch is a means, not a goal)
xd, zd      1.0 m/s     damping of the translational modes
thd         2.0 rad/s   damping of the pitch mode
i_x, i_z    0.5 m s     integral poles at -0.5 rad/s: offsets die in a few seconds without
                        making the step response ring
dF          10 N        ~20 % of hover thrust per 0.25 m of error (K_z = 51 N/m)
M           2 N m       keeps the fastest design pole at -5.5 rad/s, well below the rotor
                        lag's 1/tau = 20 rad/s that the design model ignores.  With the lag
                        the closed loop's least damped pair is -5.8 +- 10j (damping 0.50)
                        with the nominal plant and -6.3 +- 20j (0.30) after the Table III
                        change (I_yy 0.184, c_t 0.92)
==========  ==========  ==================================================================

The deviations are the autopilot's registry parameters LQR_DEV_X ... LQR_DEV_M, the limits
LQR_POS_ERR_MAX, LQR_INT_MAX, LQR_INT_VBAND, LQR_TILT_MAX (degrees), LQR_AIRMODE (``registry.LQR``
maps them); a parameter set in flight re-solves ``K`` for the next tick.

Resulting gains (defaults; rows dF, M; columns x, z, th, xd, zd, thd, i_x, i_z)::

    K_F = [  0,     50.86,  0,      0,     24.67, 0,     0,    20.0]
    K_M = [-11.45,  0,     38.26,  -8.39,  0,     5.715, -4.0,  0  ]

Mixer: the same attitude-priority desaturation as the 'pid' baseline (``mixer.mix_desaturate``,
airmode-like: the collective is shifted so that the full moment fits; only a moment beyond full
differential authority is reduced).

Safety: non-finite input, negative ``dt`` or a non-finite result -> safe output (level, hover
thrust ``m g/c_t`` split evenly, zero moment, ``fault`` set), state unchanged.

``ControlOutput``: ``th_d_rad`` / ``thd_d_radps`` the trim pitch and its rate (``th_r``,
``thd_r``), ``thdd_d_radps2`` 0.0, ``F_T_d_N`` / ``M_T_d_Nm`` before desaturation,
``th_d_cmd_rad`` = ``th_d_rad``; ``u1``, ``u2``, ``s``, ``a_hat_*`` do not apply (NaN / None).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import NamedTuple, Tuple

from .interface import ControlOutput, PlantModel, Reference, VehicleConstants, VehicleState, safe_output
from .command_filter import wrap_pi
from .mixer import mix_desaturate

__all__ = ["LQRParams", "LQRState", "LQRController", "make_lqr_controller", "lqr_design"]

_isfinite = math.isfinite
_atan2 = math.atan2
_sqrt = math.sqrt
_sin = math.sin
_PI = math.pi

STATE_NAMES = ("x", "z", "th", "xd", "zd", "thd", "i_x", "i_z")


def lqr_design(p: "LQRParams"):
    """``(A, B, Q, R, K, P)`` of the augmented hover model (numpy arrays; construction time only)."""
    import numpy as np
    from scipy.linalg import solve_continuous_are

    pm = p.plant
    g = p.vehicle.g_mps2
    m = pm.m_kg + pm.m_p_kg
    I = pm.I_yy_kgm2
    kp = pm.m_p_kg * pm.l_p_m * g
    ct = pm.c_t
    A = np.zeros((8, 8))
    B = np.zeros((8, 2))
    A[0, 3] = A[1, 4] = A[2, 5] = 1.0
    A[3, 2] = -g
    A[5, 2] = kp / I
    A[6, 0] = A[7, 1] = 1.0
    B[4, 0] = ct / m
    B[5, 1] = ct / I
    dev = (p.dev_x_m, p.dev_z_m, p.dev_th_rad, p.dev_xd_mps, p.dev_zd_mps, p.dev_thd_radps,
           p.dev_ix_m_s, p.dev_iz_m_s)
    Q = np.diag([1.0 / (d * d) for d in dev])
    R = np.diag([1.0 / (p.dev_F_N ** 2), 1.0 / (p.dev_M_Nm ** 2)])
    P = solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P)
    return A, B, Q, R, K, P


@dataclass(frozen=True, slots=True)
class LQRParams:
    """Nominal model, Bryson weights and limits; ``K`` is solved here, once."""

    vehicle: VehicleConstants = VehicleConstants()
    plant: PlantModel = PlantModel()  # nominal model (m, m_p, l_p, c_t; c_d unused)
    dev_x_m: float = 0.25
    dev_z_m: float = 0.25
    dev_th_rad: float = 0.5
    dev_xd_mps: float = 1.0
    dev_zd_mps: float = 1.0
    dev_thd_radps: float = 2.0
    dev_ix_m_s: float = 0.5
    dev_iz_m_s: float = 0.5
    dev_F_N: float = 10.0
    dev_M_Nm: float = 2.0
    pos_err_max_m: float = 1.0  # position error clip (per axis) fed to the LQR
    int_max_m_s: float = 2.0  # |i_x|, |i_z| bound
    int_vel_band_mps: float = 0.5  # integrate an axis only while |velocity error| < this
    tilt_max_rad: float = math.radians(45.0)  # limit of the trim pitch th_r
    airmode: bool = True
    # derived in __post_init__
    K: Tuple[Tuple[float, ...], Tuple[float, ...]] = field(init=False, default=((), ()))
    _k: tuple = field(init=False, repr=False, compare=False, default=())

    def __post_init__(self) -> None:
        for name in ("dev_x_m", "dev_z_m", "dev_th_rad", "dev_xd_mps", "dev_zd_mps",
                     "dev_thd_radps", "dev_ix_m_s", "dev_iz_m_s", "dev_F_N", "dev_M_Nm",
                     "pos_err_max_m", "int_max_m_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0")
        if not 0.0 < self.tilt_max_rad < 0.5 * math.pi:
            raise ValueError("tilt_max_rad must be in (0, pi/2)")
        pm = self.plant
        if not (pm.m_kg + pm.m_p_kg > 0.0 and pm.c_t > 0.0):
            raise ValueError("nominal mass and c_t must be > 0")
        *_, K, _ = lqr_design(self)
        Kt = (tuple(float(v) for v in K[0]), tuple(float(v) for v in K[1]))
        object.__setattr__(self, "K", Kt)
        g = self.vehicle.g_mps2
        m = pm.m_kg + pm.m_p_kg
        k = (
            g,
            m / pm.c_t,  # F_ff per unit specific force
            pm.m_p_kg * pm.l_p_m * g / pm.c_t,  # M_ff per unit sin(th_r)
            self.pos_err_max_m, self.int_max_m_s, self.tilt_max_rad,
            self.vehicle.l_m, self.vehicle.T_max_N, self.airmode, self.int_vel_band_mps,
        ) + Kt[0] + Kt[1]
        object.__setattr__(self, "_k", k)

    @property
    def hover_thrust_N(self) -> float:
        """Nominal hover collective (newtons, before ``c_t``): ``m g / c_t``."""
        pm = self.plant
        return (pm.m_kg + pm.m_p_kg) * self.vehicle.g_mps2 / pm.c_t

    def with_(self, **changes) -> "LQRParams":
        """A copy with some fields changed (re-solves the Riccati equation)."""
        return replace(self, **changes)


class LQRState(NamedTuple):
    """Integral states (m s) and time."""

    i_x: float = 0.0
    i_z: float = 0.0
    t_s: float = 0.0


class LQRController:
    """``interface.Controller`` for the hover LQR ('lqr')."""

    __slots__ = ("name",)

    def __init__(self) -> None:
        self.name = "lqr"

    def default_params(self) -> LQRParams:
        return LQRParams()

    def init_state(self, params: LQRParams) -> LQRState:
        return LQRState(0.0, 0.0, 0.0)

    def _safe(self, st: LQRState, p: LQRParams, reason: str) -> Tuple[ControlOutput, LQRState]:
        return safe_output(p.hover_thrust_N, p.vehicle.T_max_N, reason), st

    def step(
        self, st: LQRState, vs: VehicleState, ref: Reference, p: LQRParams, dt_s: float
    ) -> Tuple[ControlOutput, LQRState]:
        xdd_d = ref.xdd_d_mps2
        zdd_d = ref.zdd_d_mps2
        if not _isfinite(vs.x_m + vs.z_m + vs.th_rad + vs.xd_mps + vs.zd_mps + vs.thd_radps + dt_s
                         + ref.x_d_m + ref.xd_d_mps + xdd_d + ref.z_d_m + ref.zd_d_mps + zdd_d):
            return self._safe(st, p, "nonfinite_input")
        if dt_s < 0.0:
            return self._safe(st, p, "negative_dt")
        (g, m_ct, kp_ct, emax, imax, tmax, l, Tmax, airmode, vband,
         F0, F1, F2, F3, F4, F5, F6, F7, M0, M1, M2, M3, M4, M5, M6, M7) = p._k

        # ---- reference trim from the reference acceleration (and jerk, if given) ----
        b = g + zdd_d
        den = xdd_d * xdd_d + b * b
        if b > 0.0:
            th_r = -_atan2(xdd_d, b)
            jx = ref.xddd_d_mps3
            jz = ref.zddd_d_mps3
            thd_r = -(b * jx - xdd_d * jz) / den if _isfinite(jx + jz) else 0.0
        else:  # reference asks for downward specific force: no meaningful trim tilt
            th_r = 0.0
            thd_r = 0.0
        if th_r > tmax:
            th_r = tmax
            thd_r = 0.0
        elif th_r < -tmax:
            th_r = -tmax
            thd_r = 0.0
        s_r = _sin(th_r)
        F_ff = m_ct * _sqrt(den)
        M_ff = -kp_ct * s_r

        # ---- error state ----
        ex = vs.x_m - ref.x_d_m
        if ex > emax:
            ex = emax
        elif ex < -emax:
            ex = -emax
        ez = vs.z_m - ref.z_d_m
        if ez > emax:
            ez = emax
        elif ez < -emax:
            ez = -emax
        eth = vs.th_rad - th_r
        if eth > _PI or eth <= -_PI:
            eth = wrap_pi(eth)
        exd = vs.xd_mps - ref.xd_d_mps
        ezd = vs.zd_mps - ref.zd_d_mps
        ethd = vs.thd_radps - thd_r
        ix = st.i_x
        iz = st.i_z

        F = F_ff - (F0 * ex + F1 * ez + F2 * eth + F3 * exd + F4 * ezd + F5 * ethd + F6 * ix
                    + F7 * iz)
        M = M_ff - (M0 * ex + M1 * ez + M2 * eth + M3 * exd + M4 * ezd + M5 * ethd + M6 * ix
                    + M7 * iz)

        # ---- mixer with attitude-priority desaturation ----
        TL, TR, satd, _ = mix_desaturate(F, M, l, Tmax, airmode)
        if not satd:
            # ---- integral action (conditional integration: only while unsaturated) ----
            if -vband < exd < vband:
                ix += ex * dt_s
            if -vband < ezd < vband:
                iz += ez * dt_s
            if ix > imax:
                ix = imax
            elif ix < -imax:
                ix = -imax
            if iz > imax:
                iz = imax
            elif iz < -imax:
                iz = -imax

        if not _isfinite(TL + TR + F + M + ix + iz):
            return self._safe(st, p, "nonfinite_result")
        out = ControlOutput(TL, TR, F, M, th_r, thd_r, 0.0, saturated=satd, th_d_cmd_rad=th_r)
        return out, LQRState(ix, iz, st.t_s + dt_s)


def make_lqr_controller() -> LQRController:
    """Factory for ``variants.make_controller('lqr')``."""
    return LQRController()
