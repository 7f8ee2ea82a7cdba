"""Baseline 'pid': a planar port of PX4's multicopter cascade (position -> velocity -> thrust
vector -> attitude -> rate -> mixer), as a fair peer for the paper's adaptive controller.

Frames and signs follow ``docs/conventions.md`` (``z`` up, pitch ``th`` positive nose-up, rotor L at
``+x``).  PX4 works in NED; every formula below is PX4's, rewritten for ``z`` up.

Structure (PX4 source it ports, v1.14)
--------------------------------------

1. Position P (``PositionControl::_positionControl``)::

       vx_sp = clamp(MPC_XY_P (x_d - x) + xd_d, +-vel_max_x)
       vz_sp = clamp(MPC_Z_P  (z_d - z) + zd_d, [-vel_max_dn, vel_max_up])

2. Velocity PID (``PositionControl::_velocityControl``), derivative on the measured acceleration
   (PX4's ``_vel_dot``, here a first-order low-pass of the differenced velocity at
   ``vel_deriv_cutoff_hz``, PX4's MPC_VELD_LP)::

       a_sp = K_P (v_sp - v) + vel_int - K_D a_meas + a_d          (per axis, m/s^2)

   Anti-windup as PX4: vertical integration stops while the vertical thrust is at its bound and
   the error pushes further into it, and ``|int_z| <= g``; horizontal *tracking* anti-windup
   ``e_int = e - (2/K_P,x) (a_sp,x - a_produced,x)`` (Rundqwist) where ``a_produced,x`` is what
   the limited thrust vector really gives.  A backstop ``|int_x| <= vel_int_max_x_mps2`` is
   added (PX4 relies on the tracking term alone).

3. Acceleration -> thrust vector (``PositionControl::_accelerationControl``)::

       tilt  = atan2(a_x, g + a_z) limited to +-tilt_max        (MPC_TILTMAX_AIR)
       F_z   = T_h (g + a_z)/g,   F = max(F_z / cos(tilt), F_min)
       th_d  = -tilt      (xdd = -F sin(th)/(m+m_p): forward acceleration needs nose DOWN)

   then PX4's thrust limiting: vertical priority with a horizontal margin (MPC_THR_XY_MARG) under
   ``F_max`` (MPC_THR_MAX); ``th_d`` and ``F`` are recomputed from the limited vector.
   ``T_h`` (newtons, before ``c_t``) is the hover thrust: PX4's MPC_THR_HOVER as the initial
   value (here ``mass_nominal_kg g``) refined by a hover-thrust estimator (below).

4. Attitude P (``AttitudeControl::update``)::

       thd_sp = clamp(MC_PITCH_P wrap(th_d - th), +-MC_PITCHRATE_MAX)

5. Rate PID (``RateControl::update``), D on the measured angular acceleration (filtered
   differenced gyro, PX4's IMU_DGYRO_CUTOFF), output in PX4's *normalised* torque::

       tau = K_P e + rate_int - K_D thdd_meas + K_FF thd_sp,   e = thd_sp - thd
       M_T,d = torque_scale_Nm tau

   Integrator as PX4: ``i_factor = max(0, 1 - (e / 400 deg/s)^2)``, clamp ``+-MC_PR_INT_LIM``,
   frozen in the direction in which the mixer could not deliver the moment.

   Unit scaling: PX4's normalised torque 1 is (after its allocator normalisation) roughly the
   full differential authority of the vehicle.  Here that is ``T_max l/2 = 20 N m`` (one rotor at
   ``T_max``, the other at 0), so ``torque_scale_Nm = T_max l/2`` by default.  With the nominal
   ``I_yy = 0.414 kg m^2`` PX4's default MC_PITCHRATE_P 0.15 would give a rate-loop bandwidth of
   ``0.15 * 20 / 0.414 = 7.2 rad/s``: too slow for MC_PITCH_P 6.5 on top of it and the payload's
   unstable pitch pole ``sqrt(m_p l_p g / I_yy) = 4.4 rad/s`` (see the gains table).

6. Mixer (eqs. 34-35) with PX4-style desaturation that keeps the *moment* (attitude priority)::

       T_L,d = F/2 + M/l,   T_R,d = F/2 - M/l

   If the two commands do not fit in ``[0, T_max]``, the collective ``F`` is shifted (down or,
   with ``airmode``, also up: PX4's MC_AIRMODE = 1 "roll/pitch") so that the full moment fits;
   only if ``2 |M|/l > T_max`` is the moment itself reduced to full differential authority.
   ``saturated`` is set when the raw mix did not fit (collective shifted and/or moment reduced,
   or a rotor clipped).  Without ``airmode`` (PX4's default MC_AIRMODE = 0) the collective may
   only be reduced; what still does not fit is clipped per rotor.  We default to airmode
   because this vehicle's payload moment ``m_p l_p g sin(th)`` (5.5 N m at 45 deg) exceeds the
   moment authority left at MPC_THR_MIN (4.8 N m).

Hover-thrust estimator (PX4's ``mc_hover_thrust_estimator``, first-order version)
-------------------------------------------------------------------------------

PX4 runs a one-state Kalman filter on ``a_z = g (F_z / T_h - 1)``.  Here::

    r    = clip(a_z,meas - g (F_z,f / T_h - 1), +-hte_resid_max_mps2)
    T_h <- clamp(T_h (1 - dt r / (g hte_tau_s)), [hte_min_frac, hte_max_frac] 2 T_max)

with ``a_z,meas`` the filtered velocity derivative and ``F_z,f`` the vertical component
``(T_L,d + T_R,d) cos(th)`` of the previous tick's mixer output through the same low-pass (so
both carry about the same delay; the rotor lag is not modelled, the slow ``hte_tau_s`` makes
that harmless).  The
clip bounds the rate of change (PX4 gates outliers by a test ratio).  It runs only above
``hte_min_alt_m`` (PX4 runs it only when its land detector says "in air"; this core has no land
detector input and the ground is at ``z = 0``).  When ``T_h`` changes, the vertical integrator is
shifted exactly as PX4's ``PositionControl::updateHoverThrust`` so the thrust is continuous:
``int_z += (a_sp,z + g) T_h,old/T_h,new - g - a_sp,z``.

What it knows and what it gets wrong: the geometry and limits (``l``, ``T_max``, ``g``) exactly;
a nominal total mass (the default ``PlantModel``'s ``m + m_p = 5 kg``) only as the initial hover
thrust.  It knows nothing of the payload moment, of ``c_t`` or of drag: the velocity and rate
integrators and the hover-thrust estimator absorb them, as on PX4.

Gains: PX4 default vs chosen here (and why)
-------------------------------------------

=====================  ==================  ===============  ==========================================
PX4 parameter          PX4 default         chosen           why
=====================  ==================  ===============  ==========================================
MPC_XY_P               0.95 1/s            0.95 1/s         kept
MPC_Z_P                1.0 1/s             1.0 1/s          kept
MPC_XY_VEL_MAX         12 m/s              5 m/s            the paper's reference reaches ~3.3 m/s;
                                                            5 leaves room for correction; 12 is out
                                                            of reach (drag at 12 m/s is 226 N)
MPC_Z_VEL_MAX_UP       3 m/s               5 m/s            eq. 42 climbs at up to ~3.3 m/s
MPC_Z_VEL_MAX_DN       1.5 m/s             5 m/s            eq. 42 descends at ~3.3 m/s (PX4's low
                                                            limit guards a real vortex ring state,
                                                            which this plant does not model)
MPC_XY_VEL_P_ACC       1.8 1/s             3.0 1/s          stiffer against the unmodelled drag
                                                            (c_d |v| v: 3.9 N at 1.6 m/s); circle RMS
                                                            0.23 -> 0.12 m (see "Pitch loop")
MPC_XY_VEL_I_ACC       0.4 1/s^2           1.0 1/s^2        faster rejection of drag and payload
                                                            (PI damping Kp/(2 sqrt Ki): 1.4 -> 1.5)
MPC_XY_VEL_D_ACC       0.2                 0.2              kept
MPC_Z_VEL_P_ACC        4.0 1/s             4.0 1/s          kept
MPC_Z_VEL_I_ACC        2.0 1/s^2           2.0 1/s^2        kept
MPC_Z_VEL_D_ACC        0.0                 0.0              kept
MPC_VELD_LP            5 Hz                5 Hz             kept
MPC_TILTMAX_AIR        45 deg              45 deg           kept
MPC_THR_HOVER          0.5 (normalised)    m_nom g = 49 N   this vehicle's nominal hover thrust
MPC_THR_MIN            0.12                0.12 (19.2 N)    kept (fraction of F_max = 2 T_max)
MPC_THR_MAX            1.0                 1.0 (160 N)      kept
MPC_THR_XY_MARG        0.3                 0.3              kept
HTE (Kalman)           ~s convergence      tau 2 s, clip 3  first-order version (see above)
MC_PITCH_P             6.5 1/s             3.0 1/s          see "Pitch loop" below
MC_PITCHRATE_MAX       220 deg/s           220 deg/s        kept
MC_PITCHRATE_P         0.15                0.35             x 20 N m = 7 N m s/rad: rate bandwidth
                                                            17 rad/s with I_yy 0.414 (PX4's 0.15
                                                            gives 7.2 rad/s); see "Pitch loop"
MC_PITCHRATE_I         0.2                 1.0              x 20 = 20 N m/rad; see "Pitch loop"
MC_PITCHRATE_D         0.003               0.003            kept (x 20 = 0.06 N m s^2/rad)
MC_PITCHRATE_FF        0.0                 0.0              kept
MC_PR_INT_LIM          0.3                 0.3              kept (6 N m, > payload moment at 45 deg)
IMU_DGYRO_CUTOFF       30 Hz               30 Hz            kept
MC_AIRMODE             0 (disabled)        1 (roll/pitch)   see the mixer
=====================  ==================  ===============  ==========================================

Each "chosen" value is the default of the autopilot's registry parameter of that name
(``autopilot/params.py``; ``registry.PID`` maps it to its ``PIDParams`` field, degrees to radians
for MPC_TILTMAX_AIR and MC_PITCHRATE_MAX); what PX4 has no parameter for is ``PID_*``: the
velocity-integrator bounds PID_VINT_MAX_X/Z, the hover-thrust estimator PID_HTE_* and the torque
scale PID_TORQUE_SCL.  A parameter set in flight takes effect at the next tick.

Pitch loop.  Linearised about hover (payload stiffness ``m_p l_p g = 7.85 N m/rad``, nominal
``I_yy = 0.414``, rotor lag ``tau = 0.05 s``, D on a 30 Hz-filtered derivative).  The payload
makes the pitch open-loop unstable (pole ``+sqrt(7.85/0.414) = +4.4 rad/s``), so the rate
integrator has to hold ``m_p l_p g sin(th)`` whenever the vehicle is tilted, and the rate PI's
zero ``-I/P`` is no longer cancelled by a nearby pole as on an ordinary multicopter: it sets
the attitude overshoot.  PX4's (MC_PITCH_P, MC_PITCHRATE_P, MC_PITCHRATE_I) = (6.5, 0.15, 0.2)
give poles ``-1.4 +- 5.5j`` (damping 0.24), ``-2.2``, ``-18.4``, the zero at ``-1.33`` and a
93 % overshoot of a pitch-setpoint step (linear model).  The chosen (3.0, 0.35, 1.0) give
``-3.6 +- 1.6j``, ``-8.1 +- 11.4j`` (damping 0.58), the zero at ``-2.86`` and 4.7 % overshoot;
after the Table III change (``I_yy = 0.184``, ``c_t = 0.92``) ``-3.3 +- 0.6j``,
``-10.1 +- 21.5j`` (damping 0.43) and no overshoot.  On the nonlinear plant a 20 m x step
(tilt setpoint jumping to the 45 deg limit) peaks at 45.3 deg of pitch with these gains, at
61 deg with (4.0, 0.225, 0.3), and PX4's pitch gains with the chosen velocity gains make the
2 m x step diverge (the vehicle flips).  With PX4's velocity gains (1.8, 0.4) instead of
(3.0, 1.0) the 5 m / 20 s circle is tracked at 0.23 m RMS instead of 0.12 m (the remaining
error is mostly the unmodelled drag).

Safety: a non-finite input (state, reference, ``dt``), a negative ``dt`` or a non-finite result
gives a safe output (level, collective = hover estimate ``T_h`` split evenly, zero moment,
``fault`` set) and the state unchanged.

``ControlOutput`` fields: ``th_d_rad`` the pitch setpoint, ``thd_d_radps`` the pitch-rate
setpoint, ``thdd_d_radps2`` 0.0 (the cascade has none), ``F_T_d_N`` / ``M_T_d_Nm`` collective and
moment before the mixer's desaturation, ``u1`` / ``u2`` the vertical / forward components of the
thrust vector, ``th_d_cmd_rad`` equal to ``th_d_rad`` (no command filter); ``s``, ``a_hat_*`` do
not apply (NaN / None).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import NamedTuple, Tuple

from .interface import ControlOutput, PlantModel, Reference, VehicleConstants, VehicleState, safe_output
from .command_filter import wrap_pi
from .mixer import mix_desaturate

__all__ = ["PIDParams", "PIDState", "PIDController", "make_pid_controller", "mix_desaturate"]

_isfinite = math.isfinite
_atan2 = math.atan2
_sqrt = math.sqrt
_sin = math.sin
_cos = math.cos
_PI = math.pi
_TWO_PI = 2.0 * math.pi
_I_FACTOR_RATE = math.radians(400.0)  # PX4 RateControl: i_factor reference error


def _nominal_mass_kg() -> float:
    pm = PlantModel()
    return pm.m_kg + pm.m_p_kg


@dataclass(frozen=True, slots=True)
class PIDParams:
    """Gains and limits of the PX4-style cascade (SI units; PX4 names in the comments)."""

    vehicle: VehicleConstants = VehicleConstants()
    mass_nominal_kg: float = field(default_factory=_nominal_mass_kg)  # -> MPC_THR_HOVER
    # position P
    pos_P_x_1ps: float = 0.95  # MPC_XY_P
    pos_P_z_1ps: float = 1.0  # MPC_Z_P
    vel_max_x_mps: float = 5.0  # MPC_XY_VEL_MAX (PX4 12)
    vel_max_up_mps: float = 5.0  # MPC_Z_VEL_MAX_UP (PX4 3)
    vel_max_dn_mps: float = 5.0  # MPC_Z_VEL_MAX_DN (PX4 1.5)
    # velocity PID (acceleration units)
    vel_P_x_1ps: float = 3.0  # MPC_XY_VEL_P_ACC (PX4 1.8)
    vel_I_x_1ps2: float = 1.0  # MPC_XY_VEL_I_ACC (PX4 0.4)
    vel_D_x: float = 0.2  # MPC_XY_VEL_D_ACC
    vel_P_z_1ps: float = 4.0  # MPC_Z_VEL_P_ACC
    vel_I_z_1ps2: float = 2.0  # MPC_Z_VEL_I_ACC
    vel_D_z: float = 0.0  # MPC_Z_VEL_D_ACC
    vel_int_max_x_mps2: float = 9.81  # backstop (PX4: tracking anti-windup only)
    vel_int_max_z_mps2: float = 9.81  # PX4: |vel_int_z| <= g
    vel_deriv_cutoff_hz: float = 5.0  # MPC_VELD_LP
    # thrust vector
    tilt_max_rad: float = math.radians(45.0)  # MPC_TILTMAX_AIR
    thr_min_frac: float = 0.12  # MPC_THR_MIN, fraction of F_max
    thr_max_frac: float = 1.0  # MPC_THR_MAX
    thr_xy_margin_frac: float = 0.3  # MPC_THR_XY_MARG
    # hover-thrust estimator
    hte_enabled: bool = True
    hte_tau_s: float = 2.0
    hte_resid_max_mps2: float = 3.0
    hte_min_frac: float = 0.1  # PX4 HTE clamps hover thrust to [0.1, 0.9]
    hte_max_frac: float = 0.9
    hte_min_alt_m: float = 0.3  # stand-in for PX4's land detector (ground at z = 0)
    # attitude P
    att_P_pitch_1ps: float = 3.0  # MC_PITCH_P (PX4 6.5)
    rate_max_radps: float = math.radians(220.0)  # MC_PITCHRATE_MAX
    # rate PID, PX4 normalised torque units (x torque_scale_Nm -> N m)
    rate_P: float = 0.35  # MC_PITCHRATE_P (PX4 0.15)
    rate_I: float = 1.0  # MC_PITCHRATE_I (PX4 0.2)
    rate_D: float = 0.003  # MC_PITCHRATE_D
    rate_FF: float = 0.0  # MC_PITCHRATE_FF
    rate_int_lim: float = 0.3  # MC_PR_INT_LIM
    rate_deriv_cutoff_hz: float = 30.0  # IMU_DGYRO_CUTOFF
    torque_scale_Nm: float = 0.0  # 0: T_max l/2 (full differential authority)
    airmode: bool = True  # MC_AIRMODE (PX4 0)
    # derived in __post_init__ (one tuple, unpacked once per step)
    _k: tuple = field(init=False, repr=False, compare=False, default=())

    def __post_init__(self) -> None:
        for name in ("mass_nominal_kg", "vel_deriv_cutoff_hz", "rate_deriv_cutoff_hz", "hte_tau_s",
                     "vel_P_x_1ps"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0")
        if not 0.0 < self.tilt_max_rad < 0.5 * math.pi:
            raise ValueError("tilt_max_rad must be in (0, pi/2)")
        if not self.torque_scale_Nm >= 0.0:
            raise ValueError("torque_scale_Nm must be >= 0 (0: T_max l/2)")
        v = self.vehicle
        F_max = 2.0 * v.T_max_N * self.thr_max_frac
        S = self.torque_scale_Nm if self.torque_scale_Nm > 0.0 else v.T_max_N * v.l_m * 0.5
        k = (
            v.g_mps2,
            self.pos_P_x_1ps, self.pos_P_z_1ps,
            self.vel_max_x_mps, self.vel_max_up_mps, self.vel_max_dn_mps,
            self.vel_P_x_1ps, self.vel_I_x_1ps2, self.vel_D_x,
            self.vel_P_z_1ps, self.vel_I_z_1ps2, self.vel_D_z,
            self.vel_int_max_x_mps2, self.vel_int_max_z_mps2,
            1.0 / (_TWO_PI * self.vel_deriv_cutoff_hz),  # tau of the velocity-derivative LPF
            self.tilt_max_rad, math.cos(self.tilt_max_rad),
            2.0 * v.T_max_N * self.thr_min_frac,  # F_min
            F_max,
            F_max * self.thr_xy_margin_frac,
            self.hte_enabled, self.hte_tau_s, self.hte_resid_max_mps2,
            self.hte_min_frac * 2.0 * v.T_max_N, self.hte_max_frac * 2.0 * v.T_max_N,
            self.hte_min_alt_m,
            self.att_P_pitch_1ps, self.rate_max_radps,
            self.rate_P, self.rate_I, self.rate_D, self.rate_FF, self.rate_int_lim,
            1.0 / (_TWO_PI * self.rate_deriv_cutoff_hz),
            S,
            v.l_m, v.T_max_N, self.airmode,
            2.0 / self.vel_P_x_1ps,  # PX4 ARW gain
        )
        object.__setattr__(self, "_k", k)

    @property
    def hover_thrust0_N(self) -> float:
        """Initial hover thrust (newtons, before ``c_t``): ``mass_nominal_kg g``."""
        return self.mass_nominal_kg * self.vehicle.g_mps2

    @property
    def torque_scale_used_Nm(self) -> float:
        return self._k[34]

    def with_(self, **changes) -> "PIDParams":
        """A copy with some fields changed (``dataclasses.replace``)."""
        return replace(self, **changes)


class PIDState(NamedTuple):
    """Integrators, filters and the hover-thrust estimate (immutable)."""

    vel_int_x: float  # m/s^2
    vel_int_z: float  # m/s^2
    rate_int: float  # PX4 normalised torque
    hover_thrust_N: float  # T_h, newtons before c_t
    acc_x_f: float  # filtered velocity derivative (m/s^2)
    acc_z_f: float
    thdd_f: float  # filtered pitch-rate derivative (rad/s^2)
    Fz_f: float  # filtered vertical thrust command of the previous ticks (HTE)
    xd_prev: float
    zd_prev: float
    thd_prev: float
    F_prev: float  # collective delivered by the mixer at the previous tick (T_L,d + T_R,d)
    acc_z_sp_prev: float  # vertical acceleration setpoint of the previous tick (updateHoverThrust)
    ready: bool = False  # False until the first tick seeds the filters
    t_s: float = 0.0


class PIDController:
    """``interface.Controller`` for the PX4-style cascade ('pid')."""

    __slots__ = ("name",)

    def __init__(self) -> None:
        self.name = "pid"

    def default_params(self) -> PIDParams:
        return PIDParams()

    def init_state(self, params: PIDParams) -> PIDState:
        Th = params.hover_thrust0_N
        return PIDState(0.0, 0.0, 0.0, Th, 0.0, 0.0, 0.0, Th, 0.0, 0.0, 0.0, Th, 0.0, False, 0.0)

    def _safe(self, st: PIDState, p: PIDParams, reason: str) -> Tuple[ControlOutput, PIDState]:
        F = st.hover_thrust_N
        if not (_isfinite(F) and F > 0.0):
            F = p.hover_thrust0_N
        return safe_output(F, p.vehicle.T_max_N, reason), st

    def step(
        self, st: PIDState, vs: VehicleState, ref: Reference, p: PIDParams, dt_s: float
    ) -> Tuple[ControlOutput, PIDState]:
        x = vs.x_m
        z = vs.z_m
        th = vs.th_rad
        xd = vs.xd_mps
        zd = vs.zd_mps
        thd = vs.thd_radps
        x_d = ref.x_d_m
        z_d = ref.z_d_m
        if not _isfinite(x + z + th + xd + zd + thd + dt_s + x_d + ref.xd_d_mps + ref.xdd_d_mps2
                         + z_d + ref.zd_d_mps + ref.zdd_d_mps2):
            return self._safe(st, p, "nonfinite_input")
        if dt_s < 0.0:
            return self._safe(st, p, "negative_dt")
        (g, Kpx, Kpz, vmx, vup, vdn, Kvx, Kix, Kdx, Kvz, Kiz, Kdz, imx, imz, tau_v,
         tilt_max, cos_tilt_max, F_min, F_max, F_xy_marg, hte_on, hte_tau, hte_rmax, Th_lo, Th_hi,
         hte_alt, Katt, qmax, Kq, Iq, Dq, FFq, qint_lim, tau_q, S, l, Tmax, airmode,
         arw_gain) = p._k

        # ---- measured accelerations: differenced, low-passed (PX4 _vel_dot / gyro derivative) ----
        Th = st.hover_thrust_N
        if st.ready and dt_s > 0.0:
            inv_dt = 1.0 / dt_s
            av = dt_s / (dt_s + tau_v)
            axf = st.acc_x_f + av * ((xd - st.xd_prev) * inv_dt - st.acc_x_f)
            azf = st.acc_z_f + av * ((zd - st.zd_prev) * inv_dt - st.acc_z_f)
            aq = dt_s / (dt_s + tau_q)
            qdf = st.thdd_f + aq * ((thd - st.thd_prev) * inv_dt - st.thdd_f)
            Fzf = st.Fz_f + av * (st.F_prev * _cos(th) - st.Fz_f)
            int_z = st.vel_int_z
            # ---- hover-thrust estimator + PX4 updateHoverThrust ----
            if hte_on and z > hte_alt:
                r = azf - g * (Fzf / Th - 1.0)
                if r > hte_rmax:
                    r = hte_rmax
                elif r < -hte_rmax:
                    r = -hte_rmax
                Th_new = Th * (1.0 - dt_s * r / (g * hte_tau))
                if Th_new < Th_lo:
                    Th_new = Th_lo
                elif Th_new > Th_hi:
                    Th_new = Th_hi
                a_prev = st.acc_z_sp_prev
                int_z += (a_prev + g) * Th / Th_new - g - a_prev
                Th = Th_new
        else:
            axf = st.acc_x_f
            azf = st.acc_z_f
            qdf = st.thdd_f
            Fzf = st.Fz_f
            int_z = st.vel_int_z
        int_x = st.vel_int_x

        # ---- position P -> velocity setpoint (+ feed-forward), limited ----
        vx_sp = Kpx * (x_d - x) + ref.xd_d_mps
        if vx_sp > vmx:
            vx_sp = vmx
        elif vx_sp < -vmx:
            vx_sp = -vmx
        vz_sp = Kpz * (z_d - z) + ref.zd_d_mps
        if vz_sp > vup:
            vz_sp = vup
        elif vz_sp < -vdn:
            vz_sp = -vdn

        # ---- velocity PID -> acceleration setpoint (+ feed-forward) ----
        evx = vx_sp - xd
        evz = vz_sp - zd
        ax_sp = Kvx * evx + int_x - Kdx * axf + ref.xdd_d_mps2
        az_sp = Kvz * evz + int_z - Kdz * azf + ref.zdd_d_mps2

        # ---- acceleration -> thrust vector, tilt limit (PX4 _accelerationControl) ----
        gz = g + az_sp
        if gz > 0.0:
            tilt = _atan2(ax_sp, gz)
            if tilt > tilt_max:
                tilt = tilt_max
            elif tilt < -tilt_max:
                tilt = -tilt_max
        else:  # asks for downward specific force: lean by the limit toward a_x (level if none)
            tilt = tilt_max if ax_sp > 0.0 else (-tilt_max if ax_sp < 0.0 else 0.0)
        ct = _cos(tilt)
        F = Th * gz / g / ct
        if F < F_min:
            F = F_min
        Tx = F * _sin(tilt)
        Tz = F * ct
        # vertical anti-windup (PX4): stop integrating into the thrust bounds
        evz_i = evz
        if (Tz <= F_min and evz <= 0.0) or (Tz >= F_max and evz >= 0.0):
            evz_i = 0.0
        # vertical priority with a horizontal margin
        aTx = abs(Tx)
        alloc_h = aTx if aTx < F_xy_marg else F_xy_marg
        Fmax2 = F_max * F_max
        Tz_max = _sqrt(Fmax2 - alloc_h * alloc_h)
        if Tz > Tz_max:
            Tz = Tz_max
        rem = Fmax2 - Tz * Tz
        Tx_max = _sqrt(rem) if rem > 0.0 else 0.0
        if aTx > Tx_max:
            Tx = Tx_max if Tx > 0.0 else -Tx_max
        # horizontal tracking anti-windup (Rundqwist, PX4)
        ax_prod = Tx * g / Th
        ax_lim = ax_prod if ax_sp * ax_sp > ax_prod * ax_prod else ax_sp
        evx_i = evx - arw_gain * (ax_sp - ax_lim)
        int_x += Kix * evx_i * dt_s
        if int_x > imx:
            int_x = imx
        elif int_x < -imx:
            int_x = -imx
        int_z += Kiz * evz_i * dt_s
        if int_z > imz:
            int_z = imz
        elif int_z < -imz:
            int_z = -imz
        F = _sqrt(Tx * Tx + Tz * Tz)
        th_d = -_atan2(Tx, Tz)  # nose down for a forward thrust component

        # ---- attitude P -> rate setpoint ----
        e_th = th_d - th
        if e_th > _PI or e_th <= -_PI:
            e_th = wrap_pi(e_th)
        q_sp = Katt * e_th
        if q_sp > qmax:
            q_sp = qmax
        elif q_sp < -qmax:
            q_sp = -qmax

        # ---- rate PID -> moment ----
        e_q = q_sp - thd
        rint = st.rate_int
        M = S * (Kq * e_q + rint - Dq * qdf + FFq * q_sp)

        # ---- mixer with attitude-priority desaturation ----
        TL, TR, satd, msat = mix_desaturate(F, M, l, Tmax, airmode)

        # ---- rate integrator (PX4): i_factor, frozen toward the saturated side, clamped ----
        e_i = e_q
        if (msat > 0 and e_i > 0.0) or (msat < 0 and e_i < 0.0):
            e_i = 0.0
        i_f = e_q / _I_FACTOR_RATE
        i_f = 1.0 - i_f * i_f
        if i_f < 0.0:
            i_f = 0.0
        rint += i_f * Iq * e_i * dt_s
        if rint > qint_lim:
            rint = qint_lim
        elif rint < -qint_lim:
            rint = -qint_lim

        if not _isfinite(TL + TR + F + M + int_x + int_z + rint + Th + axf + azf + qdf + Fzf):
            return self._safe(st, p, "nonfinite_result")

        out = ControlOutput(
            TL, TR, F, M, th_d, q_sp, 0.0,
            u1=Tz, u2=Tx, saturated=satd, th_d_cmd_rad=th_d,
        )
        new = PIDState(int_x, int_z, rint, Th, axf, azf, qdf, Fzf, xd, zd, thd, TL + TR, az_sp, True,
                       st.t_s + dt_s)
        return out, new


def make_pid_controller() -> PIDController:
    """Factory for ``variants.make_controller('pid')``."""
    return PIDController()
