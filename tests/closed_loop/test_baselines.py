"""Baselines 'pid' (PX4-style cascade, autopilot/control/pid.py) and 'lqr' (hover LQR with
integral action, autopilot/control/lqr.py).

Hand-computed values use the defaults: g = 9.81, nominal mass 5 kg (hover thrust
T_h = 49.05 N), l = 0.5 m, T_max = 80 N; PID gains MPC_XY_P 0.95, MPC_Z_P 1.0, vel P/I/D
x 3.0/1.0/0.2, z 4.0/2.0/0.0, vel limits 5 m/s, tilt 45 deg, F_min = 0.12 * 160 = 19.2 N,
F_max = 160 N, MC_PITCH_P 3.0, rate P/I/D 0.35/1.0/0.003, torque scale T_max l/2 = 20 N m.

Closed loops fly the simulator's nonlinear plant (simulator/plant.py: eq. 2, rotor lag
tau = 0.05 s, thrust limits, ground at z = 0) with RK4 at 1000 Hz, the controller at 250 Hz on
truth feedback, no wind, true payload m_p = 2 kg, l_p = 0.4 m (Table I).
"""

import math

import pytest

from autopilot.control.interface import (
    ControlOutput,
    Controller,
    PlantModel,
    Reference,
    VehicleState,
    hover_reference,
)
from autopilot.control.lqr import LQRController, LQRParams, lqr_design
from autopilot.control.pid import PIDController, PIDParams, PIDState, mix_desaturate
from autopilot.control.variants import available_controllers, make_controller
from simulator.plant import PlantParams, commanded_thrust_N, derive, step_frame

G = 9.81
TH0 = 5.0 * G  # nominal hover thrust, 49.05 N
DT = 0.004
TABLE_I = dict(l_m=0.5, m_kg=3.0, m_p_kg=2.0, l_p_m=0.4, c_t=1.0, c_d_kg_per_m=1.57, tau_s=0.05,
               T_max_N=80.0, g_mps2=9.81)
NAMES = ("pid", "lqr")


def ctrl(name, **overrides):
    c = make_controller(name)
    p = c.default_params()
    if overrides:
        p = p.with_(**overrides)
    return c, p, c.init_state(p)


AT_REST_5M = VehicleState(0.0, 5.0, 0.0, 0.0, 0.0, 0.0)


# ---------------------------------------------------------------------------------------------
# registry and protocol


@pytest.mark.parametrize("name", NAMES)
def test_registry_builds_baselines(name):
    assert name in available_controllers()
    c = make_controller(name)
    assert isinstance(c, Controller)
    assert c.name == name
    assert isinstance(c, PIDController if name == "pid" else LQRController)
    p = c.default_params()
    st = c.init_state(p)
    out, st2 = c.step(st, AT_REST_5M, hover_reference(0.0, 5.0), p, DT)
    assert isinstance(out, ControlOutput) and out.fault is None and out.is_finite()
    # at rest on the setpoint with the nominal model: level, hover thrust, no moment
    assert out.th_d_rad == pytest.approx(0.0, abs=1e-12)
    assert out.F_T_d_N == pytest.approx(TH0)
    assert out.M_T_d_Nm == pytest.approx(0.0, abs=1e-12)
    assert out.T_L_d_N == pytest.approx(TH0 / 2) and out.T_R_d_N == pytest.approx(TH0 / 2)
    assert not out.saturated
    # internals that do not apply stay NaN / None
    assert all(math.isnan(v) for v in out.s) and out.a_hat_out is None and out.a_hat_in is None
    # immutable params and state
    with pytest.raises(Exception):
        p.mass_nominal_kg = 1.0 if name == "pid" else None  # type: ignore[misc]
    assert type(st2) is type(st)


# ---------------------------------------------------------------------------------------------
# PID: hand-computed single steps


def test_pid_pure_x_error_hand_values():
    c, p, st = ctrl("pid")
    out, new = c.step(st, AT_REST_5M, hover_reference(1.0, 5.0), p, DT)
    # position P: vx_sp = 0.95 * 1 = 0.95 m/s; velocity P: ax_sp = 3.0 * 0.95 = 2.85 m/s^2
    # (integrator 0, no derivative on the first tick, no feed-forward); vertical: az_sp = 0
    tilt = math.atan2(2.85, G)  # 0.28274 rad = 16.2 deg
    assert out.th_d_rad == pytest.approx(-tilt)  # nose DOWN for a forward acceleration
    assert out.th_d_rad < 0.0
    F = TH0 / math.cos(tilt)  # 51.078 N: vertical component stays T_h
    assert out.F_T_d_N == pytest.approx(F)
    assert out.u1 == pytest.approx(TH0) and out.u2 == pytest.approx(TH0 * 2.85 / G)  # 14.25 N
    # attitude P: thd_sp = 3.0 * (-0.28274) = -0.8482 rad/s
    assert out.thd_d_radps == pytest.approx(-3.0 * tilt)
    assert out.thdd_d_radps2 == 0.0
    # rate P: M = 20 N m * 0.35 * (-0.8482) = -5.9375 N m (nose down)
    M = 20.0 * 0.35 * (-3.0 * tilt)
    assert out.M_T_d_Nm == pytest.approx(M)
    assert out.M_T_d_Nm == pytest.approx(-5.9375, abs=1e-4)
    assert out.T_L_d_N == pytest.approx(F / 2 + M / 0.5)  # 13.66 N (front rotor slows)
    assert out.T_R_d_N == pytest.approx(F / 2 - M / 0.5)  # 37.41 N
    assert not out.saturated
    # integrators: int_x = I * e_v * dt, rate_int = i_factor * I * e_q * dt
    assert new.vel_int_x == pytest.approx(1.0 * 0.95 * DT)
    assert new.vel_int_z == 0.0
    e_q = -3.0 * tilt
    i_f = 1.0 - (e_q / math.radians(400.0)) ** 2  # 0.985
    assert new.rate_int == pytest.approx(i_f * 1.0 * e_q * DT)
    assert new.hover_thrust_N == TH0  # HTE does not run on the first tick


def test_pid_feedforward_and_velocity_terms():
    c, p, st = ctrl("pid")
    # on the reference, which accelerates forward at 1 m/s^2 and up at 0.5: a_sp = a_ff
    ref = Reference(0.0, 0.0, 1.0, 5.0, 0.0, 0.5)
    out, _ = c.step(st, AT_REST_5M, ref, p, DT)
    assert out.th_d_rad == pytest.approx(-math.atan2(1.0, G + 0.5))
    assert out.u1 == pytest.approx(TH0 * (G + 0.5) / G)  # F_z = T_h (g + a_z)/g
    assert out.u2 == pytest.approx(TH0 * 1.0 / G)
    # reference velocity feed-forward and z velocity P: vz_sp = zd_d = 1, az_sp = 4.0 * (1 - 0.2)
    ref = Reference(0.0, 0.0, 0.0, 5.0, 1.0, 0.0)
    vs = VehicleState(0.0, 5.0, 0.0, 0.0, 0.2, 0.0)
    out, _ = c.step(st, vs, ref, p, DT)
    assert out.th_d_rad == pytest.approx(0.0)
    assert out.F_T_d_N == pytest.approx(TH0 * (G + 3.2) / G)


def test_pid_tilt_and_velocity_limits():
    c, p, st = ctrl("pid")
    # 100 m x error: vx_sp limited to 5 m/s -> ax_sp = 15 -> atan(15/g) = 56.8 deg -> 45 deg
    out, _ = c.step(st, AT_REST_5M, hover_reference(100.0, 5.0), p, DT)
    assert out.th_d_rad == pytest.approx(-math.radians(45.0))
    assert out.F_T_d_N == pytest.approx(TH0 / math.cos(math.radians(45.0)))  # vertical kept
    out_b, _ = c.step(st, AT_REST_5M, hover_reference(-100.0, 5.0), p, DT)
    assert out_b.th_d_rad == pytest.approx(math.radians(45.0))
    # a 45 deg pitch error asks for 3.0 * 0.785 = 2.36 rad/s, under the 220 deg/s rate limit
    assert out.thd_d_radps == pytest.approx(-3.0 * math.radians(45.0))
    # the rate limit acts for a large attitude error: nose up 1 rad while asking -45 deg
    # (3.0 * -1.785 = -5.36 rad/s -> -3.84 rad/s)
    vs = VehicleState(0.0, 5.0, 1.0, 0.0, 0.0, 0.0)
    out, _ = c.step(st, vs, hover_reference(100.0, 5.0), p, DT)
    assert out.thd_d_radps == pytest.approx(-math.radians(220.0))
    # the x velocity limit: a 100 m and a 10 m error give the same setpoint (both limited)
    o100, _ = c.step(st, AT_REST_5M, hover_reference(100.0, 5.0), p.with_(tilt_max_rad=1.5), DT)
    o10, _ = c.step(st, AT_REST_5M, hover_reference(10.0, 5.0), p.with_(tilt_max_rad=1.5), DT)
    assert o100.th_d_rad == o10.th_d_rad == pytest.approx(-math.atan2(15.0, G))
    # climb limited to 5 m/s: az_sp = 4.0 * 5 = 20 -> F = T_h (g + 20)/g = 149.0 N
    out, _ = c.step(st, AT_REST_5M, hover_reference(0.0, 100.0), p, DT)
    assert out.F_T_d_N == pytest.approx(TH0 * (G + 20.0) / G)
    # descent: az_sp = -20 < -g: level and the collective floor MPC_THR_MIN = 19.2 N
    out, _ = c.step(st, AT_REST_5M, hover_reference(0.0, -100.0), p, DT)
    assert out.th_d_rad == 0.0
    assert out.F_T_d_N == pytest.approx(0.12 * 160.0)
    assert out.is_finite()


def test_pid_tilt_limit_holds_on_the_plant():
    """A 20 m x step: the vehicle never pitches much beyond the 45 deg limit."""
    log = fly("pid", lambda t: hover_reference(20.0 if t >= 0.5 else 0.0, 10.0), 8.0,
              X0=(0.0, 10.0, 0.0, 0.0, 0.0, 0.0))
    assert min(o.th_d_rad for _, _, _, o, _ in log) == pytest.approx(-math.radians(45.0))
    assert max(abs(s[2]) for _, s, _, _, _ in log) < math.radians(50.0)
    assert max(abs(s[3]) for _, s, _, _, _ in log) < 5.5  # the 5 m/s velocity limit holds


# ---------------------------------------------------------------------------------------------
# PID: anti-windup


def _hold(c, p, st, vs, ref, n):
    for _ in range(n):
        out, st = c.step(st, vs, ref, p, DT)
    return out, st


def test_pid_vertical_integrator_bounded_and_frozen_at_thrust_floor():
    c, p, st = ctrl("pid", hte_enabled=False)
    # vehicle stuck 1.5 m below its setpoint: int_z grows (2.0 * 1.5 m/s * 10 s = 30), but
    # never beyond g
    out, s1 = _hold(c, p, st, AT_REST_5M, hover_reference(0.0, 6.5), 2500)  # 10 s
    assert s1.vel_int_z == pytest.approx(G)
    # far below: the collective reaches F_max = 160 N first and integration stops there:
    # T_h (g + 4.0 * 5 + int_z)/g = 160  ->  int_z = 160 g / T_h - g - 20 = 2.19 m/s^2
    out, s1 = _hold(c, p, st, AT_REST_5M, hover_reference(0.0, 100.0), 2500)
    assert out.F_T_d_N == pytest.approx(160.0, abs=0.1)
    # (to within one integration step, 2.0 * 5 * dt = 0.04)
    assert s1.vel_int_z == pytest.approx(160.0 * G / TH0 - G - 20.0, abs=0.045)
    # stuck above a far setpoint: the collective sits on its floor, vertical integration stops
    out, s2 = _hold(c, p, st, AT_REST_5M, hover_reference(0.0, -100.0), 2500)
    assert out.F_T_d_N == pytest.approx(19.2)
    assert s2.vel_int_z == 0.0
    # a downward error that leaves the collective above its floor does integrate:
    # 0.5 m above -> e_v = -0.5 m/s, a_z = -2 m/s^2, F = 39 N; 1 s: int_z = 2.0 * -0.5 * 1
    out, s3 = _hold(c, p, st, AT_REST_5M, hover_reference(0.0, 4.5), 250)
    assert out.F_T_d_N > 19.2
    assert s3.vel_int_z == pytest.approx(-1.0, rel=1e-9)


def test_pid_horizontal_tracking_antiwindup():
    c, p, st = ctrl("pid", hte_enabled=False)
    # stuck far behind in x: ax_sp wants > tan(45 deg) g.  PX4's tracking anti-windup settles
    # where e_int = e_v - (2/K_P)(a_sp - a_produced) = 0: a_sp = g + K_P e_v / 2, so
    # int_x = a_sp - K_P e_v = g - K_P e_v / 2 = 9.81 - 3.0 * 5 / 2 = 2.31 m/s^2
    out, s = _hold(c, p, st, AT_REST_5M, hover_reference(100.0, 5.0), 25000)  # 100 s
    assert s.vel_int_x == pytest.approx(G - 3.0 * 5.0 / 2.0, abs=1e-3)
    assert out.th_d_rad == pytest.approx(-math.radians(45.0))
    # without the tracking term (huge K_P -> tiny ARW gain 2/K_P would differ): the backstop
    # clamp is the other bound
    assert abs(s.vel_int_x) <= p.vel_int_max_x_mps2


def test_pid_rate_integrator_frozen_when_moment_saturates():
    c, p, st = ctrl("pid")
    # nose up 0.8 rad, pitching up at 2 rad/s, asked to go -45 deg: thd_sp = 3.0 * -1.585,
    # limited to -3.84 rad/s, e_q = -3.84 - 2 = -5.84, M = 20 * 0.35 * (-5.84) = -40.9 N m:
    # 2 |M|/l = 163 N > T_max, the moment is cut to
    # full differential authority (front rotor 0, rear T_max) and the integrator is frozen
    vs = VehicleState(0.0, 5.0, 0.8, 0.0, 0.0, 2.0)
    out, new = c.step(st, vs, hover_reference(100.0, 5.0), p, DT)
    assert out.saturated
    assert out.T_L_d_N == 0.0 and out.T_R_d_N == 80.0
    assert new.rate_int == 0.0
    # the same error with room in the mixer does integrate
    vs = VehicleState(0.0, 5.0, 0.0, 0.0, 0.0, 0.0)
    out, new = c.step(st, vs, hover_reference(3.0, 5.0), p, DT)
    assert not out.saturated and new.rate_int < 0.0
    # and it is clamped to MC_PR_INT_LIM = 0.3 (a small error, so that the mixer has room:
    # thd_sp = 3.0 * -0.144 = -0.43 rad/s, M = 20 (0.35 * -0.43 - 0.3) = -9.0 N m at the clamp)
    _, s = _hold(c, p, st, vs, hover_reference(0.5, 5.0), 5000)
    assert s.rate_int == pytest.approx(-0.3)


# ---------------------------------------------------------------------------------------------
# PID: hover-thrust estimator


def test_pid_hover_thrust_update_keeps_thrust_continuous():
    """PX4 updateHoverThrust: when T_h changes, int_z is shifted so the thrust is unchanged."""
    c, p, _ = ctrl("pid")
    # at rest on the setpoint, hover estimate 40 N, but 49.05 N was delivered and the vehicle
    # did not accelerate: the estimator raises T_h; the thrust must stay 40 N (a_sp_prev = 0)
    st = PIDState(0.0, 0.0, 0.0, 40.0, 0.0, 0.0, 0.0, TH0, 0.0, 0.0, 0.0, TH0, 0.0, True, 1.0)
    out, new = c.step(st, AT_REST_5M, hover_reference(0.0, 5.0), p, DT)
    # residual r = 0 - g (49.05/40 - 1) = -2.22 m/s^2 -> T_h *= 1 + dt 2.22/(g 2 s)
    r = -G * (TH0 / 40.0 - 1.0)
    Th_new = 40.0 * (1.0 - DT * r / (G * 2.0))
    assert new.hover_thrust_N == pytest.approx(Th_new)
    assert new.hover_thrust_N > 40.0
    assert out.F_T_d_N == pytest.approx(40.0)
    assert new.vel_int_z == pytest.approx(G * 40.0 / Th_new - G)
    # the residual is clipped at 3 m/s^2: a huge mismatch changes T_h at a bounded rate
    st = st._replace(hover_thrust_N=20.0)
    _, new = c.step(st, AT_REST_5M, hover_reference(0.0, 5.0), p, DT)
    assert new.hover_thrust_N == pytest.approx(20.0 * (1.0 + DT * 3.0 / (G * 2.0)))
    # below hte_min_alt_m (on the ground) it does not run
    _, new = c.step(st, VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), hover_reference(0.0, 5.0),
                    p, DT)
    assert new.hover_thrust_N == 20.0


# ---------------------------------------------------------------------------------------------
# mixer


def test_mixer_desaturation_keeps_the_moment():
    l, Tm = 0.5, 80.0
    # in range: eqs. 34-35 exactly, M = (T_L - T_R) l/2
    TL, TR, sat, ms = mix_desaturate(50.0, 2.0, l, Tm)
    assert (TL, TR, sat, ms) == (29.0, 21.0, False, 0)
    assert (TL - TR) * l / 2 == pytest.approx(2.0) and TL + TR == pytest.approx(50.0)
    # too much collective: shifted down, moment kept (85/65 -> 80/60)
    TL, TR, sat, ms = mix_desaturate(150.0, 5.0, l, Tm)
    assert (TL, TR) == pytest.approx((80.0, 60.0)) and sat and ms == 0
    assert (TL - TR) * l / 2 == pytest.approx(5.0)
    # too little collective (airmode): shifted up, moment kept (15/-5 -> 20/0)
    TL, TR, sat, ms = mix_desaturate(10.0, 5.0, l, Tm)
    assert (TL, TR) == pytest.approx((20.0, 0.0)) and sat and ms == 0
    # negative moment, mirrored
    TL, TR, sat, ms = mix_desaturate(10.0, -5.0, l, Tm)
    assert (TL, TR) == pytest.approx((0.0, 20.0)) and sat and ms == 0
    # the moment alone exceeds full differential authority (T_max l/2 = 20 N m): reduced
    TL, TR, sat, ms = mix_desaturate(50.0, 25.0, l, Tm)
    assert (TL, TR, sat, ms) == (80.0, 0.0, True, 1)
    TL, TR, sat, ms = mix_desaturate(50.0, -25.0, l, Tm)
    assert (TL, TR, sat, ms) == (0.0, 80.0, True, -1)
    # PX4 without airmode: collective may only go down; at the floor the moment is clipped
    TL, TR, sat, ms = mix_desaturate(10.0, 5.0, l, Tm, airmode=False)
    assert (TL, TR) == pytest.approx((15.0, 0.0)) and sat and ms == 1
    TL, TR, sat, ms = mix_desaturate(150.0, 5.0, l, Tm, airmode=False)
    assert (TL, TR) == pytest.approx((80.0, 60.0)) and sat and ms == 0
    # every case within [0, T_max]
    for F in (-50.0, 0.0, 10.0, 80.0, 170.0, 400.0):
        for M in (-40.0, -5.0, 0.0, 5.0, 40.0):
            for am in (True, False):
                TL, TR, _, _ = mix_desaturate(F, M, l, Tm, am)
                assert 0.0 <= TL <= Tm and 0.0 <= TR <= Tm


# ---------------------------------------------------------------------------------------------
# LQR


def test_lqr_gains_solved_once_and_correct(monkeypatch):
    p = LQRParams()
    A, B, Q, R, K, P = lqr_design(p)
    import numpy as np

    # the Riccati equation holds and A - B K is Hurwitz
    res = A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T @ P) + Q
    assert np.max(np.abs(res)) < 1e-6 * np.max(np.abs(P))
    assert np.max(np.linalg.eigvals(A - B @ K).real) < -0.4
    assert p.K[0] == pytest.approx(tuple(K[0])) and p.K[1] == pytest.approx(tuple(K[1]))
    # model of eq. 3 about hover: xdd = -g th, zdd = dF/m, thdd = (m_p l_p g th + M)/I_yy
    assert A[3, 2] == -G and B[4, 0] == pytest.approx(1 / 5.0)
    assert A[5, 2] == pytest.approx(2.0 * 0.4 * G / 0.41375) and B[5, 1] == pytest.approx(1 / 0.41375)
    # signs: x ahead -> nose-up moment; z low -> more thrust; integral on x and z
    assert p.K[1][0] < 0.0 and p.K[0][1] > 0.0 and p.K[1][6] < 0.0 and p.K[0][7] > 0.0
    # with the rotor lag (tau 0.05 s) the closed loop stays stable and damped (doc: 0.50)
    tau = 0.05
    Al = np.zeros((10, 10))
    Al[:8, :8] = A
    Al[:8, 8:] = B
    Al[8:, :8] = -K / tau
    Al[8:, 8:] = -np.eye(2) / tau
    ev = np.linalg.eigvals(Al)
    assert max(ev.real) < 0.0
    assert min(-e.real / abs(e) for e in ev if abs(e.imag) > 1e-9) > 0.45
    # step() never solves again: it runs with scipy's solver broken
    import scipy.linalg

    def boom(*a, **k):
        raise AssertionError("solve_continuous_are called in step")

    monkeypatch.setattr(scipy.linalg, "solve_continuous_are", boom)
    c = LQRController()
    st = c.init_state(p)
    for _ in range(10):
        out, st = c.step(st, AT_REST_5M, hover_reference(0.5, 5.0), p, DT)
    assert out.fault is None
    with pytest.raises(AssertionError):
        LQRParams(dev_x_m=0.3)  # construction is where it solves


def test_lqr_hand_values():
    c, p, st = ctrl("lqr")
    KF, KM = p.K
    # pure x error of +0.5 m (vehicle ahead of the setpoint): M = -K_M[x] * 0.5 > 0, nose up
    vs = VehicleState(0.5, 5.0, 0.0, 0.0, 0.0, 0.0)
    out, new = c.step(st, vs, hover_reference(0.0, 5.0), p, DT)
    assert out.M_T_d_Nm == pytest.approx(-KM[0] * 0.5) and out.M_T_d_Nm > 0.0
    assert out.F_T_d_N == pytest.approx(TH0)  # x does not couple into thrust at hover
    assert new.i_x == pytest.approx(0.5 * DT) and new.i_z == 0.0
    # z error of -0.2 m: F = m g - K_F[z] (-0.2)
    vs = VehicleState(0.0, 4.8, 0.0, 0.0, 0.0, 0.0)
    out, new = c.step(st, vs, hover_reference(0.0, 5.0), p, DT)
    assert out.F_T_d_N == pytest.approx(TH0 + KF[1] * 0.2)
    assert new.i_z == pytest.approx(-0.2 * DT)
    # the error is clipped at pos_err_max_m = 1 m per axis
    o5, _ = c.step(st, VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), hover_reference(0.0, 5.0), p, DT)
    o1, _ = c.step(st, VehicleState(0.0, 4.0, 0.0, 0.0, 0.0, 0.0), hover_reference(0.0, 5.0), p, DT)
    assert o5.F_T_d_N == pytest.approx(o1.F_T_d_N) == pytest.approx(TH0 + KF[1] * 1.0)
    for x, clipped in ((3.0, 1.0), (-3.0, -1.0)):
        o, n = c.step(st, VehicleState(x, 5.0, 0.0, 0.0, 0.0, 0.0), hover_reference(0.0, 5.0), p, DT)
        assert o.M_T_d_Nm == pytest.approx(-KM[0] * clipped)
        assert n.i_x == pytest.approx(clipped * DT)
    # reference-acceleration feed-forward: trim pitch, collective and payload moment
    ref = Reference(0.0, 0.0, 1.0, 5.0, 0.0, 0.0)
    th_r = -math.atan2(1.0, G)
    vs = VehicleState(0.0, 5.0, th_r, 0.0, 0.0, 0.0)
    out, _ = c.step(st, vs, ref, p, DT)
    assert out.th_d_rad == pytest.approx(th_r) and out.th_d_rad < 0.0
    assert out.F_T_d_N == pytest.approx(5.0 * math.hypot(1.0, G))
    assert out.M_T_d_Nm == pytest.approx(-2.0 * 0.4 * G * math.sin(th_r))
    # trim rate from the jerk: d/dt of -atan2(xdd, g) with xddd = 0.5
    ref = Reference(0.0, 0.0, 0.0, 5.0, 0.0, 0.0, xddd_d_mps3=0.5)
    out, _ = c.step(st, AT_REST_5M, ref, p, DT)
    assert out.thd_d_radps == pytest.approx(-0.5 / G)


def test_lqr_antiwindup():
    c, p, st = ctrl("lqr")
    # integrates only while the velocity error is inside the band (0.5 m/s)
    vs = VehicleState(0.5, 4.8, 0.0, 0.0, 0.0, 0.0)
    _, s1 = c.step(st, vs, hover_reference(0.0, 5.0), p, DT)
    vs_fast = VehicleState(0.5, 4.8, 0.0, 0.6, -0.6, 0.0)
    _, s2 = c.step(st, vs_fast, hover_reference(0.0, 5.0), p, DT)
    assert s1.i_x > 0.0 and s1.i_z < 0.0
    assert s2.i_x == 0.0 and s2.i_z == 0.0
    # bounded by int_max_m_s = 2 m s
    _, s = _hold(c, p, st, vs, hover_reference(0.0, 5.0), 5000)  # 20 s of 0.5 m: 10 m s
    assert s.i_x == pytest.approx(2.0) and s.i_z == pytest.approx(-2.0)
    # frozen while the mixer saturates
    vs_sat = VehicleState(1.0, 5.0, 1.0, 0.0, 0.0, 0.0)  # large moment demand
    out, s3 = c.step(st, vs_sat, hover_reference(0.0, 5.0), p, DT)
    assert out.saturated and s3.i_x == 0.0 and s3.i_z == 0.0
    assert 0.0 <= out.T_L_d_N <= 80.0 and 0.0 <= out.T_R_d_N <= 80.0


# ---------------------------------------------------------------------------------------------
# non-finite inputs


@pytest.mark.parametrize(
    "vs,ref,dt,reason",
    [
        (VehicleState(0.0, 5.0, float("nan"), 0.0, 0.0, 0.0), hover_reference(0.0, 5.0), DT,
         "nonfinite_input"),
        (VehicleState(0.0, 5.0, 0.0, 0.0, 0.0, 0.0), hover_reference(float("inf"), 5.0), DT,
         "nonfinite_input"),
        (VehicleState(0.0, 5.0, 0.0, 0.0, 0.0, 0.0), Reference(0, 0, float("nan"), 5, 0, 0), DT,
         "nonfinite_input"),
        (VehicleState(0.0, 5.0, 0.0, 0.0, 0.0, 0.0), hover_reference(0.0, 5.0), float("nan"),
         "nonfinite_input"),
        (VehicleState(1e308, 5.0, 0.0, 1e308, 0.0, 0.0), hover_reference(0.0, 5.0), DT,
         "nonfinite_input"),
        (VehicleState(0.0, 5.0, 0.0, 0.0, 0.0, 0.0), hover_reference(0.0, 5.0), -DT,
         "negative_dt"),
    ],
)
@pytest.mark.parametrize("name", NAMES)
def test_nonfinite_input_gives_finite_flagged_output(name, vs, ref, dt, reason):
    c, p, st = ctrl(name)
    # a state with history, to check it is returned unchanged
    for _ in range(5):
        _, st = c.step(st, VehicleState(0.1, 4.9, 0.0, 0.0, 0.0, 0.0), hover_reference(0, 5), p, DT)
    out, new = c.step(st, vs, ref, p, dt)
    assert out.fault == reason
    assert out.is_finite()
    for v in (out.T_L_d_N, out.T_R_d_N, out.F_T_d_N, out.M_T_d_Nm, out.th_d_rad,
              out.thd_d_radps, out.thdd_d_radps2):
        assert math.isfinite(v)
    assert new is st
    # level, hover thrust from the estimate / nominal model split evenly, zero moment
    Th = st.hover_thrust_N if name == "pid" else TH0
    assert out.th_d_rad == 0.0 and out.M_T_d_Nm == 0.0
    assert out.T_L_d_N == out.T_R_d_N == pytest.approx(0.5 * Th)
    # and it recovers on the next good input
    out2, _ = c.step(new, AT_REST_5M, hover_reference(0.0, 5.0), p, DT)
    assert out2.fault is None and out2.is_finite()


@pytest.mark.parametrize("name", NAMES)
def test_extreme_finite_inputs_stay_finite(name):
    c, p, st = ctrl(name)
    for vs in (VehicleState(0.0, 5.0, 0.0, 1e150, -1e150, 1e150),
               VehicleState(1e200, -1e200, 1e3, 0.0, 0.0, 0.0)):
        for _ in range(3):
            out, st = c.step(st, vs, hover_reference(0.0, 5.0), p, DT)
            assert out.is_finite()
            assert 0.0 <= out.T_L_d_N <= 80.0 and 0.0 <= out.T_R_d_N <= 80.0
            assert all(math.isfinite(v) for v in st)


# ---------------------------------------------------------------------------------------------
# closed loop on the simulator's nonlinear plant


def fly(name, ref_fn, t_end, X0=(0.0, 5.0, 0.0, 0.0, 0.0, 0.0), params=None, change=None,
        dt=DT, n_sub=4):
    """Fly ``name`` on simulator/plant.py; ``change = (t, {plant field: value})``.

    Returns ``[(t, state, ref, out, ctrl_state)]`` sampled before each control tick.
    """
    c = make_controller(name)
    p = params if params is not None else c.default_params()
    st = c.init_state(p)
    P = PlantParams(**TABLE_I)
    d = derive(P)
    T0 = 0.0 if X0[1] <= 0.0 else P.hover_thrust_per_rotor_N()
    s = tuple(X0) + (T0, T0)
    changed = False
    log = []
    for k in range(int(round(t_end / dt))):
        t = k * dt
        if change is not None and not changed and t >= change[0]:
            d = derive(PlantParams(**{**TABLE_I, **change[1]}))
            changed = True
        ref = ref_fn(t)
        out, st_new = c.step(st, VehicleState(*s[:6]), ref, p, dt)
        assert out.fault is None and out.is_finite()
        log.append((t, s, ref, out, st))
        st = st_new
        s, _ = step_frame(s, commanded_thrust_N(out.T_L_d_N / d.T_max, d),
                          commanded_thrust_N(out.T_R_d_N / d.T_max, d), 0.0, 0.0, d,
                          dt / n_sub, n_sub)
    return log


def _pos_err(s, ref):
    return math.hypot(s[0] - ref.x_d_m, s[1] - ref.z_d_m)


def _half_mass_params(name):
    if name == "pid":
        return PIDParams(mass_nominal_kg=2.5)
    return LQRParams(plant=PlantModel(m_kg=1.5, m_p_kg=1.0))  # 0.5 x both masses


@pytest.mark.parametrize("name", NAMES)
def test_closed_loop_takeoff_hold_with_half_nominal_mass(name):
    """From the ground to a 5 m hold, the controller believing 2.5 kg (true 5 kg)."""
    log = fly(name, lambda t: hover_reference(0.0, 5.0), 25.0, X0=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
              params=_half_mass_params(name))
    assert max(s[1] for _, s, _, _, _ in log) > 4.5  # it did take off
    late = [_pos_err(s, r) for t, s, r, _, _ in log if t >= 10.0]  # measured: < 0.1 from 7.3 s
    assert max(late) < 0.1
    assert max(late[-250:]) < 0.01
    assert max(s[1] for _, s, _, _, _ in log) < 6.0  # no wild overshoot
    if name == "pid":  # the hover-thrust estimator found the true hover thrust
        assert log[-1][4].hover_thrust_N == pytest.approx(TH0, rel=0.03)


@pytest.mark.parametrize("name", NAMES)
def test_closed_loop_hold_through_ct_change(name):
    """Hover at 5 m; c_t drops 1.0 -> 0.92 at t = 10 s (8 % thrust loss).

    Measured: peak dip 0.125 m (pid) / 0.078 m (lqr), back within 5 cm by t = 13.9 / 12.1 s.
    """
    log = fly(name, lambda t: hover_reference(0.0, 5.0), 30.0, change=(10.0, {"c_t": 0.92}))
    before = [_pos_err(s, r) for t, s, r, _, _ in log if 5.0 <= t < 10.0]
    dip = [_pos_err(s, r) for t, s, r, _, _ in log if t >= 10.0]
    late = [_pos_err(s, r) for t, s, r, _, _ in log if t >= 15.0]
    assert max(before) < 0.01
    assert 0.02 < max(dip) < 0.3  # the change was felt, and recovered from
    assert max(late) < 0.1
    assert max(late[-250:]) < 0.02
    if name == "pid":
        assert log[-1][4].hover_thrust_N == pytest.approx(TH0 / 0.92, rel=0.02)


@pytest.mark.parametrize("name", NAMES)
def test_closed_loop_x_step_overshoot(name):
    """2 m step in x at t = 1 s from a 5 m hover: overshoot < 30 %, settles, z barely moves.

    Measured: overshoot 0.7 % (pid) / 6.4 % (lqr), within 5 cm after 2.3 / 4.5 s, peak pitch
    27 / 22 deg, altitude excursion 5.4 / 3.1 cm.
    """
    log = fly(name, lambda t: hover_reference(2.0 if t >= 1.0 else 0.0, 5.0), 15.0)
    xs = [s[0] for _, s, _, _, _ in log]
    overshoot = (max(xs) - 2.0) / 2.0
    assert overshoot < 0.30
    assert max(xs) > 1.95  # it got there
    assert all(abs(s[0] - 2.0) < 0.05 for t, s, _, _, _ in log if t >= 8.0)
    assert max(abs(s[1] - 5.0) for _, s, _, _, _ in log) < 0.2
    assert max(abs(s[2]) for _, s, _, _, _ in log) < math.radians(45.0)
    for t, s, _, o, _ in log:  # nose down while accelerating forward at the start
        if 1.1 <= t <= 1.3:
            assert s[2] < 0.0
            if name == "pid":
                assert o.th_d_rad < 0.0
        if 1.3 <= t <= 1.5:
            assert s[3] > 0.0


def circle(R=5.0, T=20.0, zc=8.0):
    w = 2.0 * math.pi / T

    def f(t):
        c, s = math.cos(w * t), math.sin(w * t)
        return Reference(R * c, -R * w * s, -R * w * w * c, zc + R * s, R * w * c, -R * w * w * s,
                         R * w ** 3 * s, -R * w ** 3 * c)

    return f


# RMS bound for the 5 m / 20 s circle (t > 20 s, two laps).  Neither controller knows the drag
# c_d |v| v: with v = R w sin(w t) (R w = 1.57 m/s) its fundamental is an unmodelled
# acceleration of (8 / 3 pi) (c_d/m) (R w)^2 = 0.66 m/s^2 at w = 0.314 rad/s on each axis.  For
# the PID cascade (position P K_p, velocity PI K_v, K_i; attitude taken as ideal) the error per
# unit disturbance is |jw / ((jw)^3 + K_v (jw)^2 + (K_v K_p + K_i) jw + K_i K_p)|: 0.233 s^2 in x
# (3.0, 0.95, 1.0) and 0.128 s^2 in z (4.0, 1.0, 2.0), i.e. 0.108 m and 0.060 m RMS, 0.124 m in
# all.  Measured: pid 0.129 m (x 0.113, z 0.063, peak 0.17 m), lqr 0.110 m (peak 0.16 m).  The
# bound is 1.3 x the PID estimate; the PID without its acceleration feed-forward measures
# 0.17 m RMS and without velocity and acceleration feed-forward 1.6 m (lqr 1.3 m).
CIRCLE_RMS_BOUND_M = 0.16


@pytest.mark.parametrize("name", NAMES)
def test_closed_loop_tracks_slow_circle(name):
    R, T, zc = 5.0, 20.0, 8.0
    log = fly(name, circle(R, T, zc), 60.0, X0=(R, zc, 0.0, 0.0, R * 2 * math.pi / T, 0.0))
    e = [_pos_err(s, r) for t, s, r, _, _ in log if t >= 20.0]
    rms = math.sqrt(sum(v * v for v in e) / len(e))
    assert rms < CIRCLE_RMS_BOUND_M
    assert max(e) < 0.25
    assert not any(o.saturated for _, _, _, o, _ in log)
