"""The paper's nonlinear planar-quadrotor plant (eq. 2, signs of docs/conventions.md) with rotor lag.

Pure functions on plain floats: the state is a tuple

    (x_m, z_m, th_rad, xd_mps, zd_mps, thd_radps, T_L_N, T_R_N)

with x forward, z up, th positive nose-up, and the two rotor thrusts as states of the
first-order rotor lag ``T = c_t/(tau s + 1) T_d`` (section II-B). Rotor L sits at +x (front),
rotor R at -x (rear), so ``M = (T_L - T_R) l/2`` is positive nose-up.

    (m+m_p) xdd = -F sin(th) - c_d |xd - w_x| (xd - w_x)
    (m+m_p) zdd =  F cos(th) - c_d |zd - w_z| (zd - w_z) - (m+m_p) g
    I_yy   thdd =  m_p l_p g sin(th) + M
    F = T_L + T_R + F_W,   M = (T_L - T_R) l/2 + M_W,   I_yy = m l^2/8 + m_p l_p^2

``w_x``, ``w_z`` is the steady wind (zero unless the scenario sets one); ``F_W``, ``M_W`` the
filtered-white-noise wind of eqs. 8-9, held over a frame. Plain floats and no numpy: this
runs 1000 times a simulated second and numpy's per-call cost on six numbers is larger than
the arithmetic.

The hot path (``rk4_step``, ``step_frame``, ``ground_contact``, ``frame_sensed``) is
written as kernels of ``tandem_common.jit`` on the constants packed once per parameter set
(``Derived.packed``): compiled by numba when it is installed, the same code as Python otherwise
(tests/unit/test_jit.py checks that both give the same bits).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tandem_common import jit
from tandem_common.jit import kernel

STATE_NAMES = ("x_m", "z_m", "th_rad", "xd_mps", "zd_mps", "thd_radps", "T_L_N", "T_R_N")


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters; names, defaults, ranges and docs are declared in ``scenario.py``."""

    l_m: float
    m_kg: float
    m_p_kg: float
    l_p_m: float
    c_t: float
    c_d_kg_per_m: float
    tau_s: float
    T_max_N: float
    g_mps2: float

    @property
    def I_yy_kgm2(self) -> float:
        """Pitch inertia, recomputed from the current payload: m l^2/8 + m_p l_p^2."""
        return self.m_kg * self.l_m ** 2 / 8.0 + self.m_p_kg * self.l_p_m ** 2

    @property
    def mass_kg(self) -> float:
        return self.m_kg + self.m_p_kg

    def hover_thrust_per_rotor_N(self) -> float:
        """Actual thrust per rotor that holds hover: (m+m_p) g / 2."""
        return self.mass_kg * self.g_mps2 / 2.0


@dataclass(frozen=True)
class Derived:
    """Constants derived once per parameter set (so the hot path only multiplies)."""

    inv_mass: float
    inv_I: float
    half_l: float
    payload_moment: float  # m_p l_p g
    c_d: float
    g: float
    inv_tau: float
    c_t: float
    T_max: float
    wind_x: float
    wind_z: float
    # the constants above in the kernels' order (``_rk4``'s ``k``): a tuple, an array when compiled
    packed: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        k = (float(self.inv_mass), float(self.inv_I), float(self.half_l), float(self.payload_moment),
             float(self.c_d), float(self.g), float(self.inv_tau), float(self.c_t), float(self.T_max),
             float(self.wind_x), float(self.wind_z))
        if jit.ENABLED:     # the compiled kernels take an array (unboxed faster than a tuple)
            k = np.array(k, dtype=np.float64)
            k.flags.writeable = False
        object.__setattr__(self, "packed", k)


def derive(p: PlantParams, steady_wind_x_mps: float = 0.0, steady_wind_z_mps: float = 0.0) -> Derived:
    """The constants of ``p`` for the hot path (and, the first time in a process, the kernels
    loaded or compiled: ``_warm_up``)."""
    d = _derive(p, steady_wind_x_mps, steady_wind_z_mps)
    _warm_up(d)
    return d


@jit.warm_up
def _warm_up(d: Derived) -> None:
    """The kernels' first calls, on the flight's types, before its first frame (``tandem_common.jit``)."""
    s = (0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0)
    _step_frame(s, 1.0, 1.0, 0.0, 0.0, d.packed, 0.001, 1, True)
    _frame_sensed(s, 0.5, 0.5, 0.0, 0.0, 0.0, d.packed, 0.001, 1, True)
    _rk4(s, 1.0, 1.0, 0.0, 0.0, d.packed, 0.001)
    _ground(s)
    _force(s, 0.0, d.packed)
    _commanded(0.5, 1.0, 1.0)


def _derive(p: PlantParams, steady_wind_x_mps: float, steady_wind_z_mps: float) -> Derived:
    return Derived(
        inv_mass=1.0 / p.mass_kg,
        inv_I=1.0 / p.I_yy_kgm2,
        half_l=0.5 * p.l_m,
        payload_moment=p.m_p_kg * p.l_p_m * p.g_mps2,
        c_d=p.c_d_kg_per_m,
        g=p.g_mps2,
        inv_tau=1.0 / p.tau_s,
        c_t=p.c_t,
        T_max=p.T_max_N,
        wind_x=steady_wind_x_mps,
        wind_z=steady_wind_z_mps,
    )


def commanded_thrust_N(control: float, d: Derived) -> float:
    """Thrust the rotor settles to for a command given as a fraction of T_max: c_t T_d in [0, T_max]."""
    return _commanded(control, d.c_t, d.T_max)


@kernel
def _commanded(control: float, c_t: float, T_max: float) -> float:
    """``commanded_thrust_N`` on its two constants (``frame_sensed``'s kernel calls it too)."""
    t = c_t * control * T_max
    if t < 0.0:
        return 0.0
    if t > T_max:
        return T_max
    return t


def derivatives(s: tuple, Tc_L: float, Tc_R: float, F_W: float, M_W: float, d: Derived) -> tuple:
    """dX/dt of eq. 2 plus the rotor lag; Tc_* are the commanded (settling) thrusts."""
    _, _, th, xd, zd, thd, T_L, T_R = s
    sn = math.sin(th)
    F = T_L + T_R + F_W
    vx = xd - d.wind_x
    vz = zd - d.wind_z
    return (
        xd,
        zd,
        thd,
        (-F * sn - d.c_d * abs(vx) * vx) * d.inv_mass,
        (F * math.cos(th) - d.c_d * abs(vz) * vz) * d.inv_mass - d.g,
        (d.payload_moment * sn + (T_L - T_R) * d.half_l + M_W) * d.inv_I,
        (Tc_L - T_L) * d.inv_tau,
        (Tc_R - T_R) * d.inv_tau,
    )


def rk4_step(s: tuple, Tc_L: float, Tc_R: float, F_W: float, M_W: float, d: Derived, h: float) -> tuple:
    """One classical Runge-Kutta step of length h with the inputs held (``_rk4``)."""
    return _rk4(s, Tc_L, Tc_R, F_W, M_W, d.packed, h)


@kernel
def _rk4(s: tuple, Tc_L: float, Tc_R: float, F_W: float, M_W: float, k: tuple, h: float) -> tuple:
    """``rk4_step`` on the packed constants ``k`` (``Derived.packed``).

    ``derivatives`` written out four times: the same arithmetic as calling it, at less than half
    the interpreter's cost (a test checks that both agree).
    """
    sin, cos = math.sin, math.cos
    inv_m, inv_I, hl, pm, cd, g, it, _, _, wx, wz = k
    x, z, th, xd, zd, thd, TL, TR = s
    hh = 0.5 * h
    # k1
    sn = sin(th); vx = xd - wx; vz = zd - wz; F = TL + TR + F_W
    a1 = (-F * sn - cd * abs(vx) * vx) * inv_m
    b1 = (F * cos(th) - cd * abs(vz) * vz) * inv_m - g
    c1 = (pm * sn + (TL - TR) * hl + M_W) * inv_I
    l1 = (Tc_L - TL) * it; r1 = (Tc_R - TR) * it
    # k2 at s + h/2 k1
    th2 = th + hh * thd; xd2 = xd + hh * a1; zd2 = zd + hh * b1; thd2 = thd + hh * c1
    TL2 = TL + hh * l1; TR2 = TR + hh * r1
    sn = sin(th2); vx = xd2 - wx; vz = zd2 - wz; F = TL2 + TR2 + F_W
    a2 = (-F * sn - cd * abs(vx) * vx) * inv_m
    b2 = (F * cos(th2) - cd * abs(vz) * vz) * inv_m - g
    c2 = (pm * sn + (TL2 - TR2) * hl + M_W) * inv_I
    l2 = (Tc_L - TL2) * it; r2 = (Tc_R - TR2) * it
    # k3 at s + h/2 k2
    th3 = th + hh * thd2; xd3 = xd + hh * a2; zd3 = zd + hh * b2; thd3 = thd + hh * c2
    TL3 = TL + hh * l2; TR3 = TR + hh * r2
    sn = sin(th3); vx = xd3 - wx; vz = zd3 - wz; F = TL3 + TR3 + F_W
    a3 = (-F * sn - cd * abs(vx) * vx) * inv_m
    b3 = (F * cos(th3) - cd * abs(vz) * vz) * inv_m - g
    c3 = (pm * sn + (TL3 - TR3) * hl + M_W) * inv_I
    l3 = (Tc_L - TL3) * it; r3 = (Tc_R - TR3) * it
    # k4 at s + h k3
    th4 = th + h * thd3; xd4 = xd + h * a3; zd4 = zd + h * b3; thd4 = thd + h * c3
    TL4 = TL + h * l3; TR4 = TR + h * r3
    sn = sin(th4); vx = xd4 - wx; vz = zd4 - wz; F = TL4 + TR4 + F_W
    a4 = (-F * sn - cd * abs(vx) * vx) * inv_m
    b4 = (F * cos(th4) - cd * abs(vz) * vz) * inv_m - g
    c4 = (pm * sn + (TL4 - TR4) * hl + M_W) * inv_I
    l4 = (Tc_L - TL4) * it; r4 = (Tc_R - TR4) * it
    h6 = h / 6.0
    return (
        x + h6 * (xd + 2.0 * xd2 + 2.0 * xd3 + xd4),
        z + h6 * (zd + 2.0 * zd2 + 2.0 * zd3 + zd4),
        th + h6 * (thd + 2.0 * thd2 + 2.0 * thd3 + thd4),
        xd + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
        zd + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4),
        thd + h6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4),
        TL + h6 * (l1 + 2.0 * l2 + 2.0 * l3 + l4),
        TR + h6 * (r1 + 2.0 * r2 + 2.0 * r3 + r4),
    )


def rk4_step_reference(s: tuple, Tc_L: float, Tc_R: float, F_W: float, M_W: float, d: Derived, h: float) -> tuple:
    """Textbook RK4 on ``derivatives``: the specification ``rk4_step`` is tested against."""
    args = (Tc_L, Tc_R, F_W, M_W, d)
    k1 = derivatives(s, *args)
    k2 = derivatives(tuple(a + 0.5 * h * b for a, b in zip(s, k1)), *args)
    k3 = derivatives(tuple(a + 0.5 * h * b for a, b in zip(s, k2)), *args)
    k4 = derivatives(tuple(a + h * b for a, b in zip(s, k3)), *args)
    return tuple(a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4))


def ground_contact(s: tuple) -> tuple[tuple, float | None]:
    """Keep the vehicle on or above the ground z = 0.

    Returns the corrected state and, when the vehicle has just hit the ground, its vertical
    speed at impact (positive, m/s); None when it was not moving into the ground. On the
    ground the skids hold it: no vertical or horizontal motion and the body is levelled.
    """
    s, impact = _ground(s)
    return s, (None if impact < 0.0 else impact)


@kernel
def _ground(s: tuple) -> tuple:
    """``ground_contact`` with -1.0 for "not moving into the ground" (a kernel returns floats)."""
    if s[1] > 0.0 or (s[1] == 0.0 and s[4] > 0.0):
        return s, -1.0
    impact = -s[4] if s[4] < 0.0 else 0.0
    return (s[0], 0.0, 0.0, 0.0, 0.0, 0.0, s[6], s[7]), impact


def step_frame(s: tuple, Tc_L: float, Tc_R: float, F_W: float, M_W: float, d: Derived,
               h: float, n: int, ground: bool = True) -> tuple[tuple, float]:
    """Advance n RK4 steps of length h with the frame's inputs held (zero-order hold).

    Returns the new state and the largest touch-down speed seen in the frame (0.0 if none).
    """
    if n <= 0:
        return s, 0.0
    return _step_frame(s, Tc_L, Tc_R, F_W, M_W, d.packed, h, n, ground)


@kernel
def _step_frame(s: tuple, Tc_L: float, Tc_R: float, F_W: float, M_W: float, k: tuple,
                h: float, n: int, ground: bool) -> tuple:
    """``step_frame`` on the packed constants: a frame's steps and ground checks in one call."""
    impact_max = 0.0
    for _ in range(n):
        s = _rk4(s, Tc_L, Tc_R, F_W, M_W, k, h)
        if ground and s[1] <= 0.0:
            s, impact = _ground(s)
            if impact > impact_max:
                impact_max = impact
    return s, impact_max


def frame_sensed(s: tuple, u_L: float, u_R: float, F_W: float, M_W: float, F_W_next: float, d: Derived,
                 h: float, n: int, ground: bool = True) -> tuple[tuple, float, float, float]:
    """A frame as the session flies it among no obstacles, in one call: the rotor commands
    ``u_L``, ``u_R`` (fractions of T_max) as ``commanded_thrust_N``'s thrusts, ``step_frame``
    with them, and ``specific_force_body`` of the new state under ``F_W_next``, the wind force
    of the frame that begins there. Returns the new state, the touch-down speed
    (``step_frame``'s) and the specific force's (x, z) in body FRD: the same arithmetic as the
    three calls, to the bit (tests/unit/test_plant.py, tests/unit/test_jit.py)."""
    return _frame_sensed(s, u_L, u_R, F_W, M_W, F_W_next, d.packed, h, n, ground)


@kernel
def _frame_sensed(s: tuple, u_L: float, u_R: float, F_W: float, M_W: float, F_W_next: float, k: tuple,
                  h: float, n: int, ground: bool) -> tuple:
    """``frame_sensed`` on the packed constants."""
    ct, T_max = k[7], k[8]
    s, impact = _step_frame(s, _commanded(u_L, ct, T_max), _commanded(u_R, ct, T_max), F_W, M_W, k, h, n, ground)
    fx, fz = _force(s, F_W_next, k)
    return s, impact, fx, fz


@kernel
def _force(s: tuple, F_W: float, k: tuple) -> tuple:
    """``specific_force_body`` on the packed constants: thrust and wind force along body up, drag
    along the air velocity, the ground's normal force making up the weight at rest; then world to
    body (forward = (cos th, sin th), down = (sin th, -cos th))."""
    inv_m, cd, g, wx, wz = k[0], k[4], k[5], k[9], k[10]
    z, th, xd, zd, T_L, T_R = s[1], s[2], s[3], s[4], s[6], s[7]
    sn, cs = math.sin(th), math.cos(th)
    vx = xd - wx
    vz = zd - wz
    fx_w = (-(T_L + T_R + F_W) * sn - cd * abs(vx) * vx) * inv_m
    fz_w = ((T_L + T_R + F_W) * cs - cd * abs(vz) * vz) * inv_m
    if z <= 0.0 and fz_w < g and zd <= 0.0:
        fx_w, fz_w = 0.0, g
    return fx_w * cs + fz_w * sn, fx_w * sn - fz_w * cs


NEIGHBOURHOOD_M = 1.0   # step_frame_among: how far the centre may move in a frame on one choice of shapes


def step_frame_among(s: tuple, Tc_L: float, Tc_R: float, F_W: float, M_W: float, d: Derived, h: float, n: int,
                     ground: bool, obstacles, clear: bool = True) -> tuple[tuple, float, tuple[int, float] | None, bool]:
    """``step_frame`` among solid obstacles (a ``tandem_common.obstacles.Obstacles``): after every
    RK4 step the rotor arm (length l, centred on (x, z), along th) is checked against each shape.

    A step that would bring the arm into contact is not taken: the obstacle stops the vehicle
    where it was, velocities and pitch rate zero, the rotor lags running on (it holds it as the
    ground does). A vehicle inside a shape at the start of the frame (``clear`` False: it started
    there) moves freely, so that it can leave. Returns the state, the largest touch-down speed
    (as ``step_frame``), the first contact of the frame as (index of the shape, speed at contact
    in m/s) or None, and whether the state returned is clear (the next frame's ``clear``).

    The shapes that can be reached are chosen once a frame, by bounding box, for a centre within
    ``NEIGHBOURHOOD_M`` (per axis) of where the frame starts; a step that goes farther (hundreds of
    m/s) is checked against them all.
    """
    impact_max = 0.0
    contact = None
    hl = d.half_l
    R = NEIGHBOURHOOD_M
    x0, z0 = s[0], s[1]
    near = obstacles.candidates(x0, z0, hl + R)
    for _ in range(n):
        s1 = rk4_step(s, Tc_L, Tc_R, F_W, M_W, d, h)
        if ground and s1[1] <= 0.0:
            s1, impact = ground_contact(s1)
            if impact is not None and impact > impact_max:
                impact_max = impact
        x, z = s1[0], s1[1]
        if -R <= x - x0 <= R and -R <= z - z0 <= R:
            k = obstacles.arm_contact(x, z, s1[2], hl, near) if near else None
        else:
            k = obstacles.arm_contact(x, z, s1[2], hl)
        if k is None:
            clear = True
        else:
            if contact is None:
                contact = (k, math.hypot(s1[3], s1[4]))
            if clear:
                s1 = (s[0], s[1], s[2], 0.0, 0.0, 0.0, s1[6], s1[7])
        s = s1
    return s, impact_max, contact, clear


def specific_force_body(s: tuple, F_W: float, d: Derived) -> tuple[float, float]:
    """Accelerometer reading without errors: (acceleration - gravity) in body FRD (x fwd, z down).

    Thrust and wind force act along body up, drag along the air velocity. At hover the
    reading is (0, -g). The arithmetic is ``_force``'s, which ``frame_sensed``'s compiled call
    also holds: the session's frames among no obstacles have it from there; this is the first
    frame's, and the frame's after a plant change or among obstacles.
    """
    return _force(s, F_W, d.packed)
