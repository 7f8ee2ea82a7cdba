"""The paper's robust adaptive sliding controller (section IV) and its appendix variants.

Follows ``docs/conventions.md`` exactly (sign convention of eqs. 3 and 26, ``z`` up, pitch nose-up).

Outer loop (eqs. 19-27)::

    zt = z - z_d,  xt = x - x_d
    s_z = zt_dot + lam_z zt,              s_x = xt_dot + lam_x xt
    zdd_r = zdd_d - lam_z zt_dot,         xdd_r = xdd_d - lam_x xt_dot
    Y_out = [[zdd_r + g, |zd| zd],
             [xdd_r,     |xd| xd]]
    a_out = [(m+m_p)/c_t, c_d/c_t]        (one vector, shared by both rows)
    [u1, u2] = Y_out a_hat_out - [k_z sat(s_z/Phi_z), k_x sat(s_x/Phi_x)]
    s_d = s - Phi sat(s/Phi)              (dead zone)
    a_hat_out_dot = -Y_out^T diag(gamma_z, gamma_x) [s_dz, s_dx]
    th_d = -atan2(u2, u1),   F_T,d = sqrt(u1^2 + u2^2)

Per-axis gamma.  The paper's Table IV gives gamma_x and gamma_z but the law (eq. 23) has one
scalar gamma on a vector shared by both rows.  We weight the *rows* (the sliding variables):
``a_hat_out_dot = -Y_out^T diag(gamma_z, gamma_x) s_d``.  This keeps the paper's stability proof:
with ``V = 1/2 (m+m_p)/c_t s_d^T diag(gamma_z, gamma_x) s_d + 1/2 a~^T a~`` one gets
``V_dot = -sum_i gamma_i k_i s_d,i sat(s_i/Phi_i) <= 0`` (ideal inner loop, no wind), and for
``gamma_x = gamma_z = gamma`` it is exactly eq. 23.  A zero gamma on one axis stops that axis
from driving the adaptation.

Inner loop (eqs. 29-33)::

    tht = th - th_d,  s_th = tht_dot + lam_th tht,  thdd_r = thdd_d - lam_th tht_dot
    Y_in = [thdd_r, sin(th)],   a_in = [I_yy/c_t, -m_p l_p g/c_t]
    M_T,d = Y_in a_hat_in - k_th sat(s_th/Phi_th)
    a_hat_in_dot = -gamma_th Y_in^T s_dth          (Gamma = gamma_th I)

``th_d``, ``thd_d``, ``thdd_d`` come from the command filter of ``command_filter.py`` (critically
damped, ``cmd_wn_radps``) applied to the raw ``th_d`` of eq. 26; ``ControlOutput.th_d_rad`` is the
filtered value the inner loop tracks, ``th_d_cmd_rad`` the raw one.

Mixer (eqs. 34-35, ``mixer.py``): ``T_L,d = F_T,d/2 + M_T,d/l``, ``T_R,d = F_T,d/2 - M_T,d/l``,
then each clamped to ``[0, T_max]`` (``saturated`` flag).  This is consistent with
``M = (T_L - T_R) l/2``: see ``mixer.py``.

Adaptation is integrated with the tick's ``dt`` by explicit Euler, using the regressor and the
sliding variables of this tick: ``a_hat(t+dt) = a_hat(t) + dt a_hat_dot(t)``.

Variants (``SlidingParams.variant``, the one parameter that picks them; paper appendix):

* ``'full'``        the law above, initial estimates ``init_scale`` (0.5) x true;
* ``'nonadaptive'`` appendix B: no adaptation (whatever the gammas) and initial estimates equal
                    to the true values of ``params.plant`` (unless ``a_hat_*0`` are given);
* ``'linear'``      appendix C: ``a_hat_out[1] = 0`` and not adapted, ``sin(th)`` replaced by
                    ``th`` in ``Y_in``; other estimates start at 0.5 x true and adapt.

Options beyond the literal law, all off by default:

* ``projection``: clip each estimate to ``[a_*_min, a_*_max]`` after each update (an estimate at
  a bound whose rate points outward stays at the bound);
* ``k_D_x``, ``k_D_z``, ``k_D_th``: an extra ``- k_D s`` term in ``u1``, ``u2``, ``M_T,d``;
* ``airmode``: when a rotor would leave ``[0, T_max]``, shift the collective so that the moment
  is delivered whole (PX4's airmode, ``mixer.mix_desaturate``) instead of clipping each rotor;
* ``collective_first``: when a rotor would leave ``[0, T_max]``, cut the moment so that the sum
  stays ``F_T,d`` (``mixer.mix_collective_first``); the core sets it on the ground in LAND;
* ``k_th_balanced``: use ``k_th = lam_th Phi_th a_hat_in[0]`` (Slotine's balance condition
  ``k/Phi = lam I_hat``; the literal Table IV ``k_th = 0.05`` is then ignored while
  ``a_hat_in[0] > 0``).
* ``u1_min``: eq. 26 uses ``max(u1, u1_min)``: ``th_d = -atan2(u2, max(u1, u1_min))`` (``F_T,d``
  is unchanged).  The tilt-command gain ``dth_d/du2 ~ 1/u1`` grows as the collective falls (an
  upward wind gust along the thrust axis plus drag while descending leave ~10 N of a 40 N
  weight), so each GPS-rate step of the estimated state became a 0.1 rad step of ``th_d``, a
  ``thdd_d`` spike of ``wn^2`` times that through the command filter and a moment spike beyond
  the rotors' authority ``F l/2`` at that collective; the rotors saturated and the vehicle
  tumbled.  The bound caps that gain at ``1/u1_min`` (CTL_U1_MIN, about half the hover thrust).
* ``f_align``: below ``u1_min``, ``F_T,d`` is the demand's component along the thrust axis
  ``(u2, u1_min)/n`` of that ``th_d``, never negative (``thrust_command``), instead of eq. 27's
  ``|u|``, which grows again as ``u1`` goes negative: a demand to descend faster than free fall
  (a lift gust; a stiff ``lam_z``) became more thrust, up, and the vehicle climbed away from the
  reference (appendix circle, seed 7 with ``lam`` 4: 4.97 m; seed 10 crashed).

* ``integral``: integral sliding surfaces (Slotine and Li, sec. 7.1.3) on every loop,
  ``s = e_dot + lam e + lam_I int e`` with ``e_ddot_r = e_ddot_d - lam e_dot - lam_I e`` (so
  ``zdd_r``, ``xdd_r``, ``thdd_r`` of eqs. 20-21 and 31 take ``- lam_I e``, and the regressors
  and the adaptation use them): inside a boundary layer the law becomes a PID, and a slowly
  varying wind no longer leaves a bias (about 0.05 rad of pitch at cruise on ``paper-main``).
  ``lam_I = lam^2/4`` puts both roots of ``s = 0`` at ``-lam/2``; Slotine's
  ``e_dot + 2 lam' e + lam'^2 int e`` is ``lam = 2 lam'``, ``lam_I = lam'^2``.
* ``wind``: an adaptive estimate ``w_hat = (w_x, w_z, w_th)`` of the wind force and moment
  (before ``c_t``; the paper's future work): ``u1 -= w_z``, ``u2 -= w_x``, ``M_T,d -= w_th``,
  ``w_hat_dot = diag(gamma_w) s`` (on ``s``, not ``s_d``: it must integrate inside the boundary
  layer), projected onto ``|w_hat| <= w_max``. With ``V + sum w~^2/(2 gamma_w)`` the proof's
  ``V_dot = -sum gamma_i k_i s_d,i sat(s_i/Phi_i)`` is unchanged (ideal inner loop). Not in the
  ``nonadaptive`` variant. ``ControlOutput.w_hat`` is the estimate used in the tick.
* anti-windup of both: ``int e`` and ``w_hat`` do not move in a tick whose rotor commands were
  clamped (``saturated``); while ``u1 < u1_min`` (an upward gust has taken the collective below
  what eq. 26 uses) x does not integrate and z only in the direction that raises ``u1``; nor do they
  move while ``integrate`` is False (the autopilot's ground parameters, in
  TAKEOFF and LAND on the ground), and each is clipped to its bound (``e_int_max_*``, ``w_max_*``).
* ``aw_adapt`` (bits): anti-windup of the adaptation (``adaptation_anti_windup``). While a rotor
  command is clamped, the estimates' step loses its component that would deepen the clamp, to
  first order in the demand; the rest of the step adapts. Bit 1: ``a_hat_out`` (more collective
  with a rotor above ``T_max``, less with one below 0); bit 4: ``a_hat_in`` (more or less moment
  as the clamped rotor says). Bit 2: while ``u1 < u1_min``, the outer step loses its component
  that would lower ``u1``.

Safety: if any input (state, reference, dt) is non-finite, or ``dt < 0``, or a result is, the
step returns a safe output (thrust ``a_hat_out[0] g`` split evenly, zero moment, ``th_d = 0``,
``fault`` set, internals NaN) and returns the state unchanged.

``ControlOutput.a_hat_out`` / ``a_hat_in`` are the estimates *used* in this tick's law (the
returned state holds the updated ones).

Observed behaviour worth knowing (tests/test_control.py):

* With Table IV's literal ``k_th = 0.05`` (``k_th/Phi_th = 0.5`` against the balanced
  ``lam_th I_yy = 2.5``) the inner loop alone, started 0.5 rad from a *constant* ``th_d`` with
  0.5 x true estimates, satisfies ``V_dot = -k_th s_d sat(s/Phi) <= 0`` exactly but drains very
  slowly: ``|s_th|`` is still about 1 rad/s after 20 s (th stalls near 0.02 rad), while with
  ``k_th_balanced`` it enters the boundary layer after about 2.5 s and stays there.  In the
  full closed loop (small pitch errors, moving ``th_d``) the literal gains hold and step fine.
* The sampled law (moment held over the tick, Euler adaptation) breaks ``V_dot <= 0`` by
  ``O(dt)``: in that pitch-only run, V falls by only about 40 % of the accumulated
  continuous-time dissipation at 250 Hz (87 % at 1 kHz); the gap halves with ``dt``.
* The non-finite guard does not bound *finite* nonsense: a single absurd (finite) estimator
  sample can drive the estimates far off; turn ``projection`` on to bound them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import NamedTuple, Optional, Tuple

import numpy as np

from tandem_common import jit
from tandem_common.jit import kernel

from .command_filter import filter_step, wrap_pi
from .mixer import clamp_thrusts, mix, mix_collective_first, mix_desaturate
from .interface import ControlOutput, PlantModel, Reference, VehicleConstants, VehicleState, safe_output

VARIANTS = ("full", "nonadaptive", "linear")

_isfinite = math.isfinite
_atan2 = math.atan2
_sqrt = math.sqrt
_sin = math.sin


def sat(x: float) -> float:
    """Saturation: ``x`` clipped to ``[-1, 1]``."""
    if x > 1.0:
        return 1.0
    if x < -1.0:
        return -1.0
    return x


def _clip(x: float, bound: float) -> float:
    """``x`` clipped to ``[-bound, bound]`` (the projection of a symmetric bound)."""
    return bound if x > bound else (-bound if x < -bound else x)


def boundary_layer(s: float, Phi: float) -> Tuple[float, float]:
    """``(sat(s/Phi), s - Phi sat(s/Phi))``: the robustness term's switch and the dead-zone
    sliding variable ``s_d`` of one loop, in one call (what the step uses for every loop)."""
    q = s / Phi
    q = 1.0 if q > 1.0 else (-1.0 if q < -1.0 else q)  # sat, without a second call
    return q, s - Phi * q


def dead_zone(s: float, Phi: float) -> float:
    """``s_d = s - Phi sat(s/Phi)``: zero inside the boundary layer ``|s| <= Phi``."""
    return boundary_layer(s, Phi)[1]


def outer_regressor(
    zdd_r: float, xdd_r: float, zd: float, xd: float, g: float, linear: bool = False
) -> Tuple[Tuple[float, float], Tuple[float, float]]:
    """``Y_out`` (rows z, x).  ``linear`` drops the drag column (appendix C)."""
    if linear:
        return ((zdd_r + g, 0.0), (xdd_r, 0.0))
    return ((zdd_r + g, abs(zd) * zd), (xdd_r, abs(xd) * xd))


def inner_regressor(thdd_r: float, th: float, linear: bool = False) -> Tuple[float, float]:
    """``Y_in = [thdd_r, sin(th)]`` (``[thdd_r, th]`` for the linear variant)."""
    return (thdd_r, th if linear else _sin(th))


def thrust_command(u1: float, u2: float, u1_min: float = 0.0, align: bool = False) -> Tuple[float, float]:
    """``(th_d, F_T,d)`` from the outer law's demand ``(u2, u1)`` (x and z force, before ``c_t``).

    Eqs. 26-27, ``th_d = -atan2(u2, u1)``, ``F_T,d = sqrt(u1^2 + u2^2)``, with ``max(u1, u1_min)``
    in eq. 26. Below ``u1_min`` with ``align``, ``F_T,d`` is the demand's component along the
    thrust axis ``(u2, u1_min)/n`` the vehicle is told to take, and never negative: eq. 27's
    ``|u|`` grows again as ``u1`` goes negative, so a demand to descend faster than the rotors
    can (a lift gust, a stiff ``lam_z``) became more thrust, up, and the vehicle climbed away."""
    if u1 >= u1_min:
        return -_atan2(u2, u1), _sqrt(u1 * u1 + u2 * u2)
    th = -_atan2(u2, u1_min)
    if not align:
        return th, _sqrt(u1 * u1 + u2 * u2)
    n = _sqrt(u2 * u2 + u1_min * u1_min)
    F = (u2 * u2 + u1 * u1_min) / n if n > 0.0 else 0.0
    return th, (F if F > 0.0 else 0.0)


def _sat_of(s: float, Phi: float) -> float:
    return sat(s / Phi)


def _half_space(d: Tuple[float, float], g: Tuple[float, float], sign: float) -> Tuple[float, float]:
    """The step ``d`` projected onto ``{d : sign g.d <= 0}`` (unchanged if it is already inside)."""
    gd = g[0] * d[0] + g[1] * d[1]
    if sign * gd <= 0.0:
        return d
    gg = g[0] * g[0] + g[1] * g[1]
    if not gg > 0.0:
        return d
    r = gd / gg
    return d[0] - r * g[0], d[1] - r * g[1]


def adaptation_anti_windup(
    a1: float, a2: float, b1: float, b2: float,
    a1n: float, a2n: float, b1n: float, b2n: float,
    mode: int, TL: float, TR: float, T_max: float, u1: float, u2: float, u1_min: float,
    Yz: Tuple[float, float], Yx: Tuple[float, float], dM_db: Tuple[float, float],
    linear: bool = False, align: bool = False,
) -> Tuple[float, float, float, float]:
    """The adaptation's step ``a_hat(t+dt) - a_hat(t)`` projected so that it does not deepen a
    saturation (anti-windup of the adaptation; ``mode`` bits as ``SlidingParams.aw_adapt``).

    A rotor command ``T_L,d``, ``T_R,d`` of eqs. 34-35 (before the clamp, or ``airmode``'s shift)
    outside ``[0, T_max]``: the rotor above ``T_max`` must not be asked for more, the one below 0
    for less.

    Bit 1, the outer estimates: the collective ``F_T,d`` moves both rotors by ``dF/2``; while one
    is above ``T_max`` (and none below 0) the outer step may not raise ``F_T,d``, while one is
    below 0 (and none above) not lower it; with one above and one below it is left alone. To first
    order ``dF = c . (Y_z . da, Y_x . da)`` with ``c`` the unit thrust axis (``(u1, u2)/F``, or
    ``(u1_min, u2)/n`` below ``u1_min`` with ``f_align``).

    Bit 4, the inner estimates: the moment moves ``T_L`` by ``+dM/l`` and ``T_R`` by ``-dM/l``;
    ``M_T,d`` may not rise while ``T_L > T_max`` or ``T_R < 0``, nor fall while ``T_R > T_max``
    or ``T_L < 0`` (both rotors above ``T_max``, or both below 0: left alone, as the collective
    is). ``dM = dM_db . db`` with ``dM_db = (thdd_r - dk/db1 sat(s_th/Phi_th), sin th)``.

    A step with a component that deepens the clamp loses that component (projection onto the
    half-space); the rest adapts as before, and a step that relieves the clamp is untouched.

    Bit 2, ``u1 < u1_min``: the outer step may not lower ``u1`` (``Y_z . da >= 0``).

    With both on the outer estimates, the projections are applied in turn and the step is dropped
    if the second undid the first."""
    da = (a1n - a1, a2n - a2)
    db = (b1n - b1, b2n - b2)
    out_cons = []       # (gradient, sign): sign g . da must be <= 0
    if mode & 2 and u1 < u1_min:
        out_cons.append(((Yz[0], Yz[1]), -1.0))
    hi_l, hi_r, lo_l, lo_r = TL > T_max, TR > T_max, TL < 0.0, TR < 0.0
    if mode & 1:
        hi, lo = hi_l or hi_r, lo_l or lo_r
        if hi != lo:
            if align and u1 < u1_min:
                c1, c2 = u1_min, u2
            else:
                c1, c2 = u1, u2
            n = _sqrt(c1 * c1 + c2 * c2)
            if n > 0.0:
                c1 /= n
                c2 /= n
                out_cons.append(((c1 * Yz[0] + c2 * Yx[0], c1 * Yz[1] + c2 * Yx[1]), 1.0 if hi else -1.0))
    if mode & 4:
        up = hi_l or lo_r       # M rising deepens it
        down = hi_r or lo_l     # M falling deepens it
        if up != down:
            db2 = _half_space(db, dM_db, 1.0 if up else -1.0)
            if db2 is not db:
                b1n, b2n = b1 + db2[0], b2 + db2[1]
    if linear:
        out_cons = [((g[0], 0.0), s_) for g, s_ in out_cons]
    da0 = da
    for g, s_ in out_cons:
        da = _half_space(da, g, s_)
    if len(out_cons) > 1 and any(s_ * (g[0] * da[0] + g[1] * da[1]) > 1e-15 for g, s_ in out_cons):
        da = (0.0, 0.0)
    if da is not da0:
        a1n, a2n = a1 + da[0], (a2 if linear else a2 + da[1])
    return a1n, a2n, b1n, b2n


@dataclass(frozen=True, slots=True)
class SlidingParams:
    """Gains (Table IV defaults), variant and options of the sliding controller."""

    variant: str = "full"
    vehicle: VehicleConstants = VehicleConstants()
    plant: PlantModel = PlantModel()  # true values: initial estimates and 'nonadaptive'
    Phi_x: float = 0.4
    Phi_z: float = 0.4
    Phi_th: float = 0.1
    lam_x: float = 2.0
    lam_z: float = 2.0
    lam_th: float = 6.0
    k_x: float = 6.0
    k_z: float = 6.0
    k_th: float = 0.05
    gamma_x: float = 0.2
    gamma_z: float = 0.2
    gamma_th: float = 2.0
    init_scale: float = 0.5  # initial estimates = init_scale x true ('full', 'linear')
    a_hat_out0: Optional[Tuple[float, float]] = None  # explicit initial estimates override
    a_hat_in0: Optional[Tuple[float, float]] = None
    cmd_wn_radps: float = 20.0  # command filter natural frequency (zeta = 1)
    projection: bool = False
    a_out_min: Tuple[float, float] = (0.5, 0.0)
    a_out_max: Tuple[float, float] = (50.0, 10.0)
    a_in_min: Tuple[float, float] = (0.01, -50.0)
    a_in_max: Tuple[float, float] = (10.0, 50.0)
    k_D_x: float = 0.0
    k_D_z: float = 0.0
    k_D_th: float = 0.0
    k_th_balanced: bool = False
    airmode: bool = False  # True: the mixer keeps the moment and shifts the collective (PX4 airmode)
    collective_first: bool = False  # True: a rotor out of range cuts the moment, never adds to the sum (on the ground in LAND)
    u1_min: float = 0.0  # th_d = -atan2(u2, max(u1, u1_min)): bounds the tilt-command gain 1/u1
    f_align: bool = False  # below u1_min, F_T,d = the demand's component along th_d's thrust axis, >= 0
    # integral sliding surfaces s = e_dot + lam e + lam_I int e (Slotine and Li, sec. 7.1.3)
    integral: bool = False
    lam_I_x: float = 2.0  # 1/s^2; with lam 2 the roots of s = 0 are -1 +- i (lam^2/4: a double root)
    lam_I_z: float = 2.0
    lam_I_th: float = 9.0
    e_int_max_x: float = 2.0  # bound of int e (m s, m s, rad s): anti-windup
    e_int_max_z: float = 2.0
    e_int_max_th: float = 0.1
    # adaptive wind estimate w_hat = (x force, z force, moment), before c_t (the paper's future work)
    wind: bool = False
    gamma_w_x: float = 2.0  # w_hat_dot = gamma_w s (N per m/s per s; N m per rad/s per s)
    gamma_w_z: float = 2.0
    gamma_w_th: float = 1.0
    w_max_x: float = 20.0  # projection bounds |w_hat| <= w_max (N, N, N m)
    w_max_z: float = 20.0
    w_max_th: float = 3.0
    integrate: bool = True  # False freezes int e and w_hat (the autopilot: on the ground)
    # anti-windup of the adaptation (bits): while a rotor is clamped the step of a_hat is projected so
    # as not to deepen the clamp, 1 of a_hat_out (the collective), 4 of a_hat_in (the moment);
    # 2 while u1 < u1_min, a_hat_out's so as not to lower u1 further
    aw_adapt: int = 0
    # derived in __post_init__
    adapt: bool = field(init=False, default=True)
    linear: bool = field(init=False, default=False)
    # the law's parameters as the compiled law takes them (``_pack``), None when it cannot
    packed: Optional[np.ndarray] = field(init=False, default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, not {self.variant!r}")
        for name in ("Phi_x", "Phi_z", "Phi_th", "cmd_wn_radps"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0")
        object.__setattr__(self, "adapt", self.variant != "nonadaptive")
        object.__setattr__(self, "linear", self.variant == "linear")
        object.__setattr__(self, "packed", _pack(self))

    def with_(self, **changes) -> "SlidingParams":
        """A copy with some fields changed (``dataclasses.replace``)."""
        return replace(self, **changes)


def sliding_params(variant: str = "full", **overrides) -> SlidingParams:
    """Defaults for ``variant`` (Table IV gains), with overrides."""
    return SlidingParams(variant=variant, **overrides)


class SlidingState(NamedTuple):
    """Adaptive estimates and command-filter state (immutable)."""

    a_out1: float
    a_out2: float
    a_in1: float
    a_in2: float
    th_f: float = 0.0  # command filter: th_d being tracked
    thd_f: float = 0.0
    filt_ready: bool = False  # False until the first tick seeds the filter with th_d
    t_s: float = 0.0  # integrated time (for logs)
    ei_x: float = 0.0  # int e of the integral sliding surfaces (x, z: m s; th: rad s)
    ei_z: float = 0.0
    ei_th: float = 0.0
    w_x: float = 0.0  # wind estimate w_hat: force (x, z) and moment, before c_t
    w_z: float = 0.0
    w_th: float = 0.0


def initial_estimates(p: SlidingParams) -> Tuple[float, float, float, float]:
    a_out = p.plant.a_out
    a_in = p.plant.a_in
    scale = 1.0 if p.variant == "nonadaptive" else p.init_scale
    ao = p.a_hat_out0 if p.a_hat_out0 is not None else (scale * a_out[0], scale * a_out[1])
    ai = p.a_hat_in0 if p.a_hat_in0 is not None else (scale * a_in[0], scale * a_in[1])
    a1, a2, b1, b2 = float(ao[0]), float(ao[1]), float(ai[0]), float(ai[1])
    if p.linear:
        a2 = 0.0
    if p.projection:
        a1 = min(max(a1, p.a_out_min[0]), p.a_out_max[0])
        a2 = min(max(a2, p.a_out_min[1]), p.a_out_max[1])
        b1 = min(max(b1, p.a_in_min[0]), p.a_in_max[0])
        b2 = min(max(b2, p.a_in_min[1]), p.a_in_max[1])
    return a1, a2, b1, b2


def inner_law(
    th: float,
    thd: float,
    th_d: float,
    thd_d: float,
    thdd_d: float,
    b1: float,
    b2: float,
    p: SlidingParams,
    ei: float = 0.0,
    w: float = 0.0,
) -> Tuple[float, float, float, float, float, float]:
    """Inner loop: ``(M_T,d, s_th, s_dth, b1_dot, b2_dot, thdd_r)`` (rates 0 if not adapting).
    ``ei`` is ``int tht`` (used when ``p.integral``), ``w`` the wind moment estimate (subtracted)."""
    lam = p.lam_th
    Phi = p.Phi_th
    tht = wrap_pi(th - th_d)
    thtd = thd - thd_d
    if p.integral:
        lI = p.lam_I_th
        s = thtd + lam * tht + lI * ei
        thdd_r = thdd_d - lam * thtd - lI * tht
    else:
        s = thtd + lam * tht
        thdd_r = thdd_d - lam * thtd
    _, y2 = inner_regressor(thdd_r, th, p.linear)
    if p.k_th_balanced and b1 > 0.0:
        k = lam * Phi * b1
    else:
        k = p.k_th
    sq, sd = boundary_layer(s, Phi)
    M = thdd_r * b1 + y2 * b2 - w - k * sq - p.k_D_th * s
    if p.adapt:
        gs = p.gamma_th * sd
        return M, s, sd, -thdd_r * gs, -y2 * gs, thdd_r
    return M, s, sd, 0.0, 0.0, thdd_r


class SlidingController:
    """``interface.Controller`` for the paper's law; ``variant`` picks the default params."""

    __slots__ = ("name", "variant")

    def __init__(self, variant: str = "full") -> None:
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, not {variant!r}")
        self.name = variant
        self.variant = variant

    def default_params(self) -> SlidingParams:
        return SlidingParams(variant=self.variant)

    def init_state(self, params: SlidingParams) -> SlidingState:
        a1, a2, b1, b2 = initial_estimates(params)
        return SlidingState(a1, a2, b1, b2, 0.0, 0.0, False, 0.0)

    # ------------------------------------------------------------------------------------------
    def _safe(self, st: SlidingState, p: SlidingParams, reason: str) -> Tuple[ControlOutput, SlidingState]:
        return (safe_output(st.a_out1 * p.vehicle.g_mps2, p.vehicle.T_max_N, reason,
                            a_hat_out=(st.a_out1, st.a_out2), a_hat_in=(st.a_in1, st.a_in2)), st)

    def step(
        self,
        st: SlidingState,
        vs: VehicleState,
        ref: Reference,
        p: SlidingParams,
        dt_s: float,
    ) -> Tuple[ControlOutput, SlidingState]:
        """One tick of the law: the compiled ``_law`` when it can take ``p`` (``p.packed``),
        else ``step_python``; both give the same bits (tests/unit/test_jit.py)."""
        k = p.packed
        if k is None:
            return self.step_python(st, vs, ref, p, dt_s)
        (status, TL, TR, F, M, y, yd, ydd, s_x, s_z, s_th, s_dx, s_dz, s_dth, u1, u2, satd, th_cmd,
         a1n, a2n, b1n, b2n, y_next, yd_next, ei_x, ei_z, ei_th, w_xn, w_zn, w_thn) = _law(
            *st, vs.x_m, vs.z_m, vs.th_rad, vs.xd_mps, vs.zd_mps, vs.thd_radps, ref.x_d_m, ref.xd_d_mps,
            ref.xdd_d_mps2, ref.z_d_m, ref.zd_d_mps, ref.zdd_d_mps2, dt_s, k)
        if status:
            return self._safe(st, p, _FAULTS[status])
        out = ControlOutput(
            TL, TR, F, M, y, yd, ydd,
            (s_x, s_z, s_th), (s_dx, s_dz, s_dth),
            (st.a_out1, st.a_out2), (st.a_in1, st.a_in2),
            u1, u2, satd, None, th_cmd,
            (st.w_x, st.w_z, st.w_th) if p.wind and p.adapt else None,
        )
        return out, SlidingState(a1n, a2n, b1n, b2n, y_next, yd_next, True, st.t_s + dt_s,
                                 ei_x, ei_z, ei_th, w_xn, w_zn, w_thn)

    def step_python(
        self,
        st: SlidingState,
        vs: VehicleState,
        ref: Reference,
        p: SlidingParams,
        dt_s: float,
    ) -> Tuple[ControlOutput, SlidingState]:
        """The law as Python: the specification ``_law`` is tested against, and the step for the
        options ``_law`` does not hold (``aw_adapt``)."""
        x = vs.x_m
        z = vs.z_m
        th = vs.th_rad
        xd = vs.xd_mps
        zd = vs.zd_mps
        thd = vs.thd_radps
        # One finiteness check for everything (a sum is non-finite iff some term is, barring
        # overflow, which is also worth a fault).
        if not _isfinite(
            x + z + th + xd + zd + thd + dt_s
            + ref.x_d_m + ref.xd_d_mps + ref.xdd_d_mps2 + ref.z_d_m + ref.zd_d_mps + ref.zdd_d_mps2
        ):
            return self._safe(st, p, "nonfinite_input")
        if dt_s < 0.0:
            return self._safe(st, p, "negative_dt")
        g = p.vehicle.g_mps2
        linear = p.linear

        # ---- outer loop (eqs. 19-27) ----
        lz = p.lam_z
        lx = p.lam_x
        Pz = p.Phi_z
        Px = p.Phi_x
        ztd = zd - ref.zd_d_mps
        xtd = xd - ref.xd_d_mps
        zt = z - ref.z_d_m
        xt = x - ref.x_d_m
        s_z = ztd + lz * zt
        s_x = xtd + lx * xt
        zdd_r = ref.zdd_d_mps2 - lz * ztd
        xdd_r = ref.xdd_d_mps2 - lx * xtd
        integral = p.integral
        if integral:   # integral sliding surfaces: s = e_dot + lam e + lam_I int e
            s_z += p.lam_I_z * st.ei_z
            s_x += p.lam_I_x * st.ei_x
            zdd_r -= p.lam_I_z * zt
            xdd_r -= p.lam_I_x * xt
        wind = p.wind and p.adapt
        w_x = st.w_x if wind else 0.0
        w_z = st.w_z if wind else 0.0
        w_th = st.w_th if wind else 0.0
        (Yz1, Yz2), (Yx1, Yx2) = outer_regressor(zdd_r, xdd_r, zd, xd, g, linear)
        a1 = st.a_out1
        a2 = st.a_out2
        sz, s_dz = boundary_layer(s_z, Pz)
        sx, s_dx = boundary_layer(s_x, Px)
        u1 = Yz1 * a1 + Yz2 * a2 - w_z - p.k_z * sz - p.k_D_z * s_z
        u2 = Yx1 * a1 + Yx2 * a2 - w_x - p.k_x * sx - p.k_D_x * s_x
        # eq. 26; with u1_min > 0 the pitch command uses max(u1, u1_min), so that at a low
        # collective (dth_d/du2 = u1/F^2 ~ 1/u1) a small step in u2 is not a large step in th_d
        th_cmd, F = thrust_command(u1, u2, p.u1_min, p.f_align)

        # ---- command filter on th_d (command_filter.py); the first tick seeds it at th_d ----
        if st.filt_ready:
            y, yd, ydd, y_next, yd_next = filter_step(st.th_f, st.thd_f, th_cmd, p.cmd_wn_radps, dt_s)
        else:
            y, yd, ydd, y_next, yd_next = filter_step(th_cmd, 0.0, th_cmd, p.cmd_wn_radps, dt_s)

        # ---- inner loop (eqs. 29-33): the same inner_law the unit tests check ----
        b1 = st.a_in1
        b2 = st.a_in2
        M, s_th, s_dth, _, _, thdd_r = inner_law(th, thd, y, yd, ydd, b1, b2, p, st.ei_th, w_th)
        Yt1, Yt2 = inner_regressor(thdd_r, th, linear)

        # ---- mixer (eqs. 34-35) ----
        veh = p.vehicle
        TL, TR = mix(F, M, veh.l_m)

        # ---- adaptation, explicit Euler over dt ----
        if p.adapt:
            gz = p.gamma_z * s_dz * dt_s
            gx = p.gamma_x * s_dx * dt_s
            a1n = a1 - (Yz1 * gz + Yx1 * gx)
            a2n = 0.0 if linear else a2 - (Yz2 * gz + Yx2 * gx)
            gt = p.gamma_th * s_dth * dt_s
            b1n = b1 - Yt1 * gt
            b2n = b2 - Yt2 * gt
            if p.aw_adapt:
                kb = 0.0   # dk_th/db1 sat(s_th/Phi_th) of the balanced k_th = lam_th Phi_th b1
                if p.k_th_balanced and b1 > 0.0:
                    kb = p.lam_th * p.Phi_th * _sat_of(s_th, p.Phi_th)
                a1n, a2n, b1n, b2n = adaptation_anti_windup(
                    a1, a2, b1, b2, a1n, a2n, b1n, b2n, p.aw_adapt, TL, TR, veh.T_max_N, u1, u2, p.u1_min,
                    (Yz1, Yz2), (Yx1, Yx2), (thdd_r - kb, Yt2), linear, p.f_align)
            if p.projection:
                lo = p.a_out_min
                hi = p.a_out_max
                a1n = min(max(a1n, lo[0]), hi[0])
                if not linear:
                    a2n = min(max(a2n, lo[1]), hi[1])
                lo = p.a_in_min
                hi = p.a_in_max
                b1n = min(max(b1n, lo[0]), hi[0])
                b2n = min(max(b2n, lo[1]), hi[1])
        else:
            a1n = a1
            a2n = a2
            b1n = b1
            b2n = b2

        # ---- clamp ----
        if not _isfinite(TL + TR + a1n + a2n + b1n + b2n + y_next + yd_next + ydd):
            return self._safe(st, p, "nonfinite_result")
        if p.collective_first:
            TL, TR, satd = mix_collective_first(F, M, veh.l_m, veh.T_max_N)
        elif p.airmode:
            TL, TR, satd, _ = mix_desaturate(F, M, veh.l_m, veh.T_max_N, True)
        else:
            TL, TR, satd = clamp_thrusts(TL, TR, veh.T_max_N)

        # ---- integral action and wind estimate: anti-windup (frozen while a rotor is clamped or
        # the autopilot says so, i.e. on the ground), bounds by projection ----
        ei_x, ei_z, ei_th = st.ei_x, st.ei_z, st.ei_th
        w_xn, w_zn, w_thn = w_x, w_z, w_th
        if p.integrate and not satd:
            # below u1_min the collective no longer delivers the outer demand (eq. 26 uses u1_min):
            # x stops integrating, and z only integrates the way that raises u1 again
            low = u1 < p.u1_min
            if integral:
                if not low:
                    ei_x = _clip(ei_x + xt * dt_s, p.e_int_max_x)
                if not (low and zt > 0.0):
                    ei_z = _clip(ei_z + zt * dt_s, p.e_int_max_z)
                ei_th = _clip(ei_th + wrap_pi(th - y) * dt_s, p.e_int_max_th)
            if wind:
                if not low:
                    w_xn = _clip(w_x + p.gamma_w_x * s_x * dt_s, p.w_max_x)
                if not (low and s_z > 0.0):
                    w_zn = _clip(w_z + p.gamma_w_z * s_z * dt_s, p.w_max_z)
                w_thn = _clip(w_th + p.gamma_w_th * s_th * dt_s, p.w_max_th)

        out = ControlOutput(
            TL, TR, F, M, y, yd, ydd,
            (s_x, s_z, s_th), (s_dx, s_dz, s_dth),
            (a1, a2), (b1, b2),
            u1, u2, satd, None, th_cmd,
            (w_x, w_z, w_th) if wind else None,
        )
        return out, SlidingState(a1n, a2n, b1n, b2n, y_next, yd_next, True, st.t_s + dt_s,
                                 ei_x, ei_z, ei_th, w_xn, w_zn, w_thn)


# ------------------------------------------------------------------ the compiled law
_FAULTS = (None, "nonfinite_input", "negative_dt", "nonfinite_result")

_PACKED_FLOATS = ("lam_z", "lam_x", "Phi_z", "Phi_x", "lam_I_z", "lam_I_x", "k_z", "k_D_z", "k_x", "k_D_x",
                  "u1_min", "cmd_wn_radps", "lam_th", "Phi_th", "lam_I_th", "k_th", "k_D_th", "gamma_th",
                  "gamma_z", "gamma_x", "e_int_max_x", "e_int_max_z", "e_int_max_th", "gamma_w_x", "gamma_w_z",
                  "gamma_w_th", "w_max_x", "w_max_z", "w_max_th")


def _pack(p: SlidingParams) -> Optional[tuple]:
    """``p`` as the floats ``_law`` takes (flags as 1.0 / 0.0), once per parameter set; None
    when the law runs as Python: kernels off (``tandem_common.jit``), ``aw_adapt`` set (its
    projections stay Python), or a parameter that is not a float (an int bound clips to an int in
    Python, which the kernel's floats would not reproduce)."""
    if not jit.ENABLED or p.aw_adapt:
        return None
    v = p.vehicle
    values = ([v.g_mps2, v.l_m, v.T_max_N] + [getattr(p, n) for n in _PACKED_FLOATS]
              + list(p.a_out_min) + list(p.a_out_max) + list(p.a_in_min) + list(p.a_in_max))
    if not all(type(x) is float for x in values) or len(values) != 3 + len(_PACKED_FLOATS) + 8:
        return None
    flags = (p.integral, p.wind and p.adapt, p.linear, p.f_align, p.k_th_balanced, p.adapt, p.projection,
             p.collective_first, p.airmode, p.integrate)
    k = np.array(values + [1.0 if f else 0.0 for f in flags], dtype=np.float64)
    k.flags.writeable = False           # an array: numba unboxes it in a fraction of a tuple's time
    _warm_up(k)
    return k


@jit.warm_up
def _warm_up(k: np.ndarray) -> None:
    """``_law``'s first call, on the flight's types, as the first parameters are packed (not at the
    first tick: ``tandem_common.jit``)."""
    _law(1.0, 0.1, 1.0, 0.1, 0.0, 0.0, False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
         0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.004, k)


@kernel
def _law(a1, a2, b1, b2, th_f, thd_f, filt_ready, t_s, ei_x0, ei_z0, ei_th0, w_x0, w_z0, w_th0,
         x, z, th, xd, zd, thd, x_d, xd_d, xdd_d, z_d, zd_d, zdd_d, dt_s, k):
    """``SlidingController.step_python``'s arithmetic on floats (the state's fields, the vehicle's
    state, the reference, ``dt``; ``k``: ``_pack``'s array), in its
    order, with ``thrust_command``, ``filter_step``, ``inner_law``, the mixers and ``wrap_pi``
    written in: ``(status, T_L, T_R, F, M, th_d, thd_d, thdd_d, s_x, s_z, s_th, s_dx, s_dz, s_dth,
    u1, u2, saturated, th_d_cmd, then the next state's a_out1, a_out2, a_in1, a_in2, th_f, thd_f,
    ei_x, ei_z, ei_th, w_x, w_z, w_th)``; ``status`` indexes ``_FAULTS`` (0: healthy)."""
    (g, l_m, T_max, lz, lx, Pz, Px, lIz, lIx, k_z, k_D_z, k_x, k_D_x, u1_min, wn, lam, Phi, lI, k_th,
     k_D_th, gamma_th, gamma_z, gamma_x, ei_max_x, ei_max_z, ei_max_th, gw_x, gw_z, gw_th, w_max_x, w_max_z,
     w_max_th, ao_lo0, ao_lo1, ao_hi0, ao_hi1, ai_lo0, ai_lo1, ai_hi0, ai_hi1,
     f_integral, f_wind, f_linear, f_align, f_bal, f_adapt, f_proj, f_cfirst, f_air, f_integrate) = k
    nan = math.nan
    if not math.isfinite(x + z + th + xd + zd + thd + dt_s + x_d + xd_d + xdd_d + z_d + zd_d + zdd_d):
        return (1, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, False, nan,
                nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan)
    if dt_s < 0.0:
        return (2, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, False, nan,
                nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan)
    integral = f_integral != 0.0
    linear = f_linear != 0.0
    wind = f_wind != 0.0
    PI = math.pi

    # ---- outer loop (eqs. 19-27) ----
    ztd = zd - zd_d
    xtd = xd - xd_d
    zt = z - z_d
    xt = x - x_d
    s_z = ztd + lz * zt
    s_x = xtd + lx * xt
    zdd_r = zdd_d - lz * ztd
    xdd_r = xdd_d - lx * xtd
    if integral:
        s_z += lIz * ei_z0
        s_x += lIx * ei_x0
        zdd_r -= lIz * zt
        xdd_r -= lIx * xt
    w_x = w_x0 if wind else 0.0
    w_z = w_z0 if wind else 0.0
    w_th = w_th0 if wind else 0.0
    if linear:
        Yz1, Yz2, Yx1, Yx2 = zdd_r + g, 0.0, xdd_r, 0.0
    else:
        Yz1, Yz2, Yx1, Yx2 = zdd_r + g, abs(zd) * zd, xdd_r, abs(xd) * xd
    q = s_z / Pz
    sz = 1.0 if q > 1.0 else (-1.0 if q < -1.0 else q)
    s_dz = s_z - Pz * sz
    q = s_x / Px
    sx = 1.0 if q > 1.0 else (-1.0 if q < -1.0 else q)
    s_dx = s_x - Px * sx
    u1 = Yz1 * a1 + Yz2 * a2 - w_z - k_z * sz - k_D_z * s_z
    u2 = Yx1 * a1 + Yx2 * a2 - w_x - k_x * sx - k_D_x * s_x
    # thrust_command
    if u1 >= u1_min:
        th_cmd, F = -math.atan2(u2, u1), math.sqrt(u1 * u1 + u2 * u2)
    else:
        th_cmd = -math.atan2(u2, u1_min)
        if f_align == 0.0:
            F = math.sqrt(u1 * u1 + u2 * u2)
        else:
            n = math.sqrt(u2 * u2 + u1_min * u1_min)
            Fa = (u2 * u2 + u1 * u1_min) / n if n > 0.0 else 0.0
            F = Fa if Fa > 0.0 else 0.0

    # ---- command filter (filter_step) ----
    if filt_ready:
        fy, fyd = th_f, thd_f
    else:
        fy, fyd = th_cmd, 0.0
    e = fy - th_cmd
    if e > PI or e <= -PI:
        e = _wrap_pi(e)
    B = fyd + wn * e
    E = math.exp(-wn * dt_s)
    e1 = (e + B * dt_s) * E
    yd_next = (fyd - wn * B * dt_s) * E
    if dt_s > 0.0:
        ydd = (yd_next - fyd) / dt_s
    else:
        ydd = -wn * wn * e - 2.0 * wn * fyd
    y_next = fy + (e1 - e)
    if y_next > PI or y_next <= -PI:
        y_next = _wrap_pi(y_next)
    y, yd = fy, fyd

    # ---- inner loop (inner_law) ----
    tht = _wrap_pi(th - y)
    thtd = thd - yd
    if integral:
        s_th = thtd + lam * tht + lI * ei_th0
        thdd_r = ydd - lam * thtd - lI * tht
    else:
        s_th = thtd + lam * tht
        thdd_r = ydd - lam * thtd
    Yt2 = th if linear else math.sin(th)
    if f_bal != 0.0 and b1 > 0.0:
        kk = lam * Phi * b1
    else:
        kk = k_th
    q = s_th / Phi
    sq = 1.0 if q > 1.0 else (-1.0 if q < -1.0 else q)
    s_dth = s_th - Phi * sq
    M = thdd_r * b1 + Yt2 * b2 - w_th - kk * sq - k_D_th * s_th
    Yt1 = thdd_r

    # ---- mixer (mix) ----
    half = 0.5 * F
    dm = M / l_m
    TL, TR = half + dm, half - dm

    # ---- adaptation, explicit Euler over dt ----
    if f_adapt != 0.0:
        gz = gamma_z * s_dz * dt_s
        gx = gamma_x * s_dx * dt_s
        a1n = a1 - (Yz1 * gz + Yx1 * gx)
        a2n = 0.0 if linear else a2 - (Yz2 * gz + Yx2 * gx)
        gt = gamma_th * s_dth * dt_s
        b1n = b1 - Yt1 * gt
        b2n = b2 - Yt2 * gt
        if f_proj != 0.0:               # min(max(v, lo), hi) as Python's min and max decide
            a1n = _min_max(a1n, ao_lo0, ao_hi0)
            if not linear:
                a2n = _min_max(a2n, ao_lo1, ao_hi1)
            b1n = _min_max(b1n, ai_lo0, ai_hi0)
            b2n = _min_max(b2n, ai_lo1, ai_hi1)
    else:
        a1n = a1
        a2n = a2
        b1n = b1
        b2n = b2

    # ---- clamp ----
    if not math.isfinite(TL + TR + a1n + a2n + b1n + b2n + y_next + yd_next + ydd):
        return (3, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, False, nan,
                nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan)
    if f_cfirst != 0.0:                 # mix_collective_first
        Fc = 0.0 if F < 0.0 else (2.0 * T_max if F > 2.0 * T_max else F)
        half = 0.5 * Fc
        dm = M / l_m
        room = half if half < T_max - half else T_max - half
        satd = Fc != F
        if dm > room:
            dm, satd = room, True
        elif dm < -room:
            dm, satd = -room, True
        TL, TR = half + dm, half - dm
    elif f_air != 0.0:                  # mix_desaturate(..., airmode=True)
        half = 0.5 * F
        dm = M / l_m
        TL = half + dm
        TR = half - dm
        if 0.0 <= TL <= T_max and 0.0 <= TR <= T_max:
            satd = False
        else:
            adm = abs(dm)
            if 2.0 * adm > T_max:
                adm = 0.5 * T_max
                dm = adm if dm > 0.0 else -adm
                half = adm
            elif half < adm:
                half = adm
            elif half > T_max - adm:
                half = T_max - adm
            TL = half + dm
            TR = half - dm
            satd = True
    else:                               # clamp_thrusts
        satd = False
        if TL < 0.0:
            TL, satd = 0.0, True
        elif TL > T_max:
            TL, satd = T_max, True
        if TR < 0.0:
            TR, satd = 0.0, True
        elif TR > T_max:
            TR, satd = T_max, True

    # ---- integral action and wind estimate: anti-windup, bounds by projection ----
    ei_x, ei_z, ei_th = ei_x0, ei_z0, ei_th0
    w_xn, w_zn, w_thn = w_x, w_z, w_th
    if f_integrate != 0.0 and not satd:
        low = u1 < u1_min
        if integral:
            if not low:
                ei_x = _clip_k(ei_x + xt * dt_s, ei_max_x)
            if not (low and zt > 0.0):
                ei_z = _clip_k(ei_z + zt * dt_s, ei_max_z)
            ei_th = _clip_k(ei_th + _wrap_pi(th - y) * dt_s, ei_max_th)
        if wind:
            if not low:
                w_xn = _clip_k(w_x + gw_x * s_x * dt_s, w_max_x)
            if not (low and s_z > 0.0):
                w_zn = _clip_k(w_z + gw_z * s_z * dt_s, w_max_z)
            w_thn = _clip_k(w_th + gw_th * s_th * dt_s, w_max_th)
    return (0, TL, TR, F, M, y, yd, ydd, s_x, s_z, s_th, s_dx, s_dz, s_dth, u1, u2, satd, th_cmd,
            a1n, a2n, b1n, b2n, y_next, yd_next, ei_x, ei_z, ei_th, w_xn, w_zn, w_thn)


@kernel
def _wrap_pi(a: float) -> float:
    """``command_filter.wrap_pi`` for the kernel (``np.fmod``: numba has no ``math.fmod``; both
    are C's ``fmod``, exact)."""
    if -math.pi < a <= math.pi:
        return a
    a = np.fmod(a + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


@kernel
def _clip_k(x: float, bound: float) -> float:
    """``_clip`` for the kernel."""
    return bound if x > bound else (-bound if x < -bound else x)


@kernel
def _min_max(v: float, lo: float, hi: float) -> float:
    """``min(max(v, lo), hi)`` as Python's builtins choose (the first argument unless the other is
    strictly larger / smaller: NaN and signed zeros as they do)."""
    m = lo if lo > v else v
    return hi if hi < m else m
