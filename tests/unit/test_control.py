"""Tests of the paper's adaptive sliding controller (autopilot.control: sliding, mixer, filter).

Expected numbers are worked by hand in the comments (Table IV gains, Table III true values:
a_out = (5, 1.57), a_in = (0.414, -7.848); initial estimates 0.5 x true = (2.5, 0.785),
(0.207, -3.924)).
"""

import math

import pytest

from autopilot.control.command_filter import filter_step, wrap_pi
from autopilot.control.interface import (
    ControlOutput,
    Controller,
    PlantModel,
    Reference,
    VehicleState,
    hover_reference,
)
from autopilot.control.mixer import clamp_thrusts, mix, mix_and_clamp, mix_collective_first, unmix
from autopilot.control.sliding import (
    SlidingParams,
    SlidingState,
    dead_zone,
    inner_law,
    inner_regressor,
    outer_regressor,
    sat,
    sliding_params,
)
from autopilot.control.variants import available_controllers, make_controller

G = 9.81
TRUE = PlantModel()


def ctrl(name="full", **overrides):
    c = make_controller(name)
    p = c.default_params().with_(**overrides) if overrides else c.default_params()
    return c, p, c.init_state(p)


# ---------------------------------------------------------------------------------------------
# building blocks


def test_true_parameter_vectors():
    assert TRUE.I_yy_kgm2 == pytest.approx(3.0 * 0.25 / 8 + 2.0 * 0.16)  # 0.414
    assert TRUE.I_yy_kgm2 == pytest.approx(0.41375)
    assert TRUE.a_out == pytest.approx((5.0, 1.57))
    assert TRUE.a_in == pytest.approx((0.41375, -2.0 * 0.4 * 9.81))  # g included (docs/conventions.md)


def test_sat():
    assert sat(0.5) == 0.5
    assert sat(-0.25) == -0.25
    assert sat(2.0) == 1.0
    assert sat(-3.0) == -1.0
    assert sat(1.0) == 1.0


def test_dead_zone():
    assert dead_zone(0.3, 0.4) == 0.0
    assert dead_zone(-0.4, 0.4) == 0.0
    assert dead_zone(0.5, 0.4) == pytest.approx(0.1)
    assert dead_zone(-0.6, 0.4) == pytest.approx(-0.2)


def test_outer_regressor_rows():
    # zdd_r = 1, xdd_r = -0.5, zd = -2, xd = 3: [[1 + g, |-2|(-2)], [-0.5, |3| 3]]
    Y = outer_regressor(1.0, -0.5, -2.0, 3.0, G)
    assert Y[0] == pytest.approx((10.81, -4.0))
    assert Y[1] == pytest.approx((-0.5, 9.0))
    Yl = outer_regressor(1.0, -0.5, -2.0, 3.0, G, linear=True)
    assert Yl[0] == pytest.approx((10.81, 0.0))
    assert Yl[1] == pytest.approx((-0.5, 0.0))


def test_inner_regressor_row():
    assert inner_regressor(-0.8, 0.3) == pytest.approx((-0.8, 0.29552020666))
    assert inner_regressor(-0.8, 0.3, linear=True) == pytest.approx((-0.8, 0.3))


def test_inner_law_hand_values():
    # th = 0.3, thd = 0.5, th_d = 0.1, thd_d = 0.2, thdd_d = 1.0, a_hat_in = (0.2, -3)
    # tht = 0.2, tht_dot = 0.3, s = 0.3 + 6*0.2 = 1.5, thdd_r = 1 - 6*0.3 = -0.8
    # M = -0.8*0.2 + sin(0.3)*(-3) - 0.05*sat(15) = -0.16 - 0.886561 - 0.05 = -1.096561
    # s_d = 1.5 - 0.1 = 1.4, a_dot = -2 * [-0.8, sin 0.3] * 1.4 = [2.24, -0.827457]
    p = SlidingParams()
    M, s, sd, b1d, b2d, thdd_r = inner_law(0.3, 0.5, 0.1, 0.2, 1.0, 0.2, -3.0, p)
    assert s == pytest.approx(1.5)
    assert thdd_r == pytest.approx(-0.8)
    assert M == pytest.approx(-1.0965606, abs=1e-6)
    assert sd == pytest.approx(1.4)
    assert b1d == pytest.approx(2.24)
    assert b2d == pytest.approx(-0.8274566, abs=1e-6)
    # linear variant: sin(th) -> th: M = -0.16 - 0.9 - 0.05
    M_lin = inner_law(0.3, 0.5, 0.1, 0.2, 1.0, 0.2, -3.0, SlidingParams(variant="linear"))[0]
    assert M_lin == pytest.approx(-1.11)


# ---------------------------------------------------------------------------------------------
# one controller step, by hand

VS1 = VehicleState(x_m=1.0, z_m=9.0, th_rad=0.0, xd_mps=0.5, zd_mps=-1.0, thd_radps=0.0)
REF1 = Reference(x_d_m=0.0, xd_d_mps=0.0, xdd_d_mps2=0.2, z_d_m=10.0, zd_d_mps=0.0, zdd_d_mps2=0.0)
# xt = 1, xt_dot = 0.5: s_x = 0.5 + 2 = 2.5, xdd_r = 0.2 - 2*0.5 = -0.8
# zt = -1, zt_dot = -1: s_z = -1 - 2 = -3, zdd_r = 0 + 2 = 2
# Y_out = [[11.81, -1], [-0.8, 0.25]], a_hat = (2.5, 0.785)
# u1 = 11.81*2.5 - 0.785 - 6*sat(-7.5) = 29.525 - 0.785 + 6 = 34.74
# u2 = -0.8*2.5 + 0.25*0.785 - 6*sat(6.25) = -2 + 0.19625 - 6 = -7.80375
U1, U2 = 34.74, -7.80375


def test_outer_loop_step_hand_values():
    c, p, st = ctrl("full")
    out, new = c.step(st, VS1, REF1, p, 0.01)
    assert out.fault is None
    assert out.s[0] == pytest.approx(2.5) and out.s[1] == pytest.approx(-3.0)
    assert out.u1 == pytest.approx(U1)
    assert out.u2 == pytest.approx(U2)
    assert out.F_T_d_N == pytest.approx(math.hypot(U1, U2))
    assert out.th_d_cmd_rad == pytest.approx(-math.atan2(U2, U1))
    assert out.th_d_cmd_rad == pytest.approx(0.220965, abs=1e-5)  # atan(7.80375/34.74)
    # first tick seeds the command filter at th_d with zero derivatives
    assert out.th_d_rad == pytest.approx(out.th_d_cmd_rad)
    assert out.thd_d_radps == 0.0 and out.thdd_d_radps2 == 0.0
    # dead zone: s_dz = -3 + 0.4 = -2.6, s_dx = 2.5 - 0.4 = 2.1
    assert out.s_delta[0] == pytest.approx(2.1) and out.s_delta[1] == pytest.approx(-2.6)
    # a1_dot = -(0.2*11.81*(-2.6) + 0.2*(-0.8)*2.1) = 6.4772
    # a2_dot = -(0.2*(-1)*(-2.6) + 0.2*0.25*2.1) = -0.625        (Euler, dt = 0.01)
    assert new.a_out1 == pytest.approx(2.5 + 0.064772)
    assert new.a_out2 == pytest.approx(0.785 - 0.00625)
    # inner loop: th = 0, thd = 0 -> tht = -0.2208, s_th = -1.325, Y_in = [0, 0]
    # M = -0.05*sat(-13.25) = +0.05 (nose-up towards the positive th_d); no inner adaptation
    assert out.s[2] == pytest.approx(-6.0 * out.th_d_cmd_rad)
    assert out.M_T_d_Nm == pytest.approx(0.05)
    assert (new.a_in1, new.a_in2) == (st.a_in1, st.a_in2)
    # mixer: T_L = F/2 + M/l, T_R = F/2 - M/l
    assert out.T_L_d_N == pytest.approx(out.F_T_d_N / 2 + 0.1)
    assert out.T_R_d_N == pytest.approx(out.F_T_d_N / 2 - 0.1)
    assert out.a_hat_out == (2.5, 0.785)  # estimates used this tick


def test_step_inner_matches_inner_law():
    c, p, st = ctrl("full")
    st = st._replace(th_f=0.1, thd_f=0.2, filt_ready=True, a_in1=0.2, a_in2=-3.0)
    vs = VehicleState(0.0, 10.0, 0.3, 0.0, 0.0, 0.5)
    ref = hover_reference(0.0, 10.0)
    out, new = c.step(st, vs, ref, p, 0.004)
    M, s, sd, b1d, b2d, thdd_r = inner_law(
        0.3, 0.5, out.th_d_rad, out.thd_d_radps, out.thdd_d_radps2, 0.2, -3.0, p
    )
    assert out.M_T_d_Nm == pytest.approx(M, rel=1e-12)
    assert out.s[2] == pytest.approx(s) and out.s_delta[2] == pytest.approx(sd)
    assert new.a_in1 == pytest.approx(0.2 + 0.004 * b1d)
    assert new.a_in2 == pytest.approx(-3.0 + 0.004 * b2d)


def test_dead_zone_stops_adaptation():
    # |s| inside every boundary layer: s_x = 0.1 + 2*0.1 = 0.3 < 0.4, s_z = -0.2 - 0.1*2... etc.
    c, p, st = ctrl("full")
    st = st._replace(th_f=0.01, thd_f=0.0, filt_ready=True)
    vs = VehicleState(0.1, 10.05, 0.0, 0.1, -0.2, 0.05)  # s_x = 0.3, s_z = -0.1
    out, new = c.step(st, vs, hover_reference(0.0, 10.0), p, 0.004)
    assert abs(out.s[0]) < p.Phi_x and abs(out.s[1]) < p.Phi_z and abs(out.s[2]) < p.Phi_th
    assert out.s_delta == (0.0, 0.0, 0.0)
    assert (new.a_out1, new.a_out2, new.a_in1, new.a_in2) == (
        st.a_out1, st.a_out2, st.a_in1, st.a_in2)


def test_adaptation_sign_positive_sd_positive_regressor_decreases():
    # z 1 m above z_d at rest: s_z = 2 > Phi, s_dz = 1.6, Y_z1 = g > 0 -> a_out1 decreases
    c, p, st = ctrl("full")
    out, new = c.step(st, VehicleState(0.0, 11.0, 0.0, 0.0, 0.0, 0.0), hover_reference(0.0, 10.0), p, 0.01)
    assert out.s_delta[1] == pytest.approx(1.6)
    assert new.a_out1 == pytest.approx(2.5 - 0.01 * 0.2 * G * 1.6)
    assert new.a_out1 < st.a_out1
    assert new.a_out2 == st.a_out2  # drag column zero at rest
    # inner: th_d = 0, th = 0.5 (s_th = 3 > Phi_th, s_dth = 2.9), Y_in2 = sin(0.5) > 0 -> a_in2 down
    st2 = st._replace(filt_ready=True)
    out2, new2 = c.step(st2, VehicleState(0.0, 10.0, 0.5, 0.0, 0.0, 0.0), hover_reference(0.0, 10.0), p, 0.01)
    assert out2.s_delta[2] == pytest.approx(2.9)
    assert new2.a_in2 == pytest.approx(st.a_in2 - 0.01 * 2.0 * math.sin(0.5) * 2.9)


def test_th_d_sign_positive_u2_noses_down_and_accelerates_forward():
    # vehicle 2 m behind x_d: s_x = -4 -> u2 = -6*sat(-10) = +6 > 0 -> th_d < 0 (nose down)
    c, p, st = ctrl("full")
    out, _ = c.step(st, VehicleState(-2.0, 10.0, 0.0, 0.0, 0.0, 0.0), hover_reference(0.0, 10.0), p, 0.004)
    assert out.u2 == pytest.approx(6.0)
    assert out.th_d_cmd_rad < 0.0
    # plant with th = th_d and F = c_t F_T,d: xdd = -F sin(th)/(m+m_p) = c_t u2/(m+m_p) > 0
    F, th = out.F_T_d_N, out.th_d_cmd_rad
    xdd = -F * math.sin(th) / (TRUE.m_kg + TRUE.m_p_kg)
    assert xdd > 0.0
    assert -F * math.sin(th) == pytest.approx(out.u2)
    assert F * math.cos(th) == pytest.approx(out.u1)


def test_mixer_values():
    assert mix(50.0, 2.0, 0.5) == pytest.approx((29.0, 21.0))
    assert mix(50.0, -2.0, 0.5) == pytest.approx((21.0, 29.0))
    assert clamp_thrusts(10.0, 20.0, 80.0) == (10.0, 20.0, False)
    assert mix_and_clamp(150.0, 10.0, 0.5, 80.0) == (80.0, 55.0, True)  # 95 -> 80
    assert mix_and_clamp(10.0, 5.0, 0.5, 80.0) == (15.0, 0.0, True)  # -5 -> 0


def test_the_collective_first_mixer_cuts_the_moment_and_never_adds_to_the_sum():
    """On the ground in LAND: where per-rotor clipping turns (F 10, M 5) into 15 N in all, the
    collective-first mixer keeps the sum at F and delivers what moment fits around it."""
    assert mix_collective_first(50.0, 2.0, 0.5, 80.0) == (pytest.approx(29.0), pytest.approx(21.0), False)
    TL, TR, sat = mix_collective_first(10.0, 5.0, 0.5, 80.0)        # eqs. 34-35: 15 and -5
    assert sat and (TL, TR) == (10.0, 0.0) and TL + TR == 10.0
    TL, TR, sat = mix_collective_first(10.0, -5.0, 0.5, 80.0)
    assert sat and (TL, TR) == (0.0, 10.0)
    TL, TR, sat = mix_collective_first(150.0, 10.0, 0.5, 80.0)      # near the top: the high rotor at T_max
    assert sat and TL == 80.0 and TL + TR == 150.0
    for F, M in ((-3.0, 1.0), (200.0, 0.0), (0.0, 7.0)):           # the sum within [0, 2 T_max], rotors in range
        TL, TR, sat = mix_collective_first(F, M, 0.5, 80.0)
        assert sat and 0.0 <= TL <= 80.0 and 0.0 <= TR <= 80.0 and TL + TR == min(max(F, 0.0), 160.0)


def test_mixer_inverts_moment_definition():
    # The plant's M = (T_L - T_R) l/2 and the mixer's /l are consistent: unmix(mix(F, M)) = (F, M)
    for F, M in ((49.05, 0.0), (50.0, 2.0), (30.0, -3.7)):
        TL, TR = mix(F, M, 0.5)
        assert unmix(TL, TR, 0.5) == pytest.approx((F, M))
        assert (TL - TR) * 0.5 / 2 == pytest.approx(M)  # l/2 = 0.25
        assert (TL - TR) * 0.5 != pytest.approx(M) or M == 0.0  # not (T_L - T_R) l


def test_thrust_clamp_flagged():
    c, p, st = ctrl("full")
    out, _ = c.step(st, VehicleState(0.0, 0.0, 0.0, 0.0, -20.0, 0.0), hover_reference(0.0, 10.0), p, 0.004)
    assert out.saturated
    assert 0.0 <= out.T_L_d_N <= 80.0 and 0.0 <= out.T_R_d_N <= 80.0
    assert out.F_T_d_N > 160.0  # unclamped demand is reported


# ---------------------------------------------------------------------------------------------
# command filter for th_d derivatives


def test_command_filter_tracks_sinusoid_derivatives():
    # u = A sin(w t); H(s) = wn^2/(s + wn)^2: steady state y = A|H| sin(w t + phi),
    # |H| = wn^2/(wn^2 + w^2), phi = -2 atan(w/wn) - w dt/2 (zero-order hold of the input)
    A, w, wn, dt = 0.3, 2.0, 20.0, 0.004
    mag = wn * wn / (wn * wn + w * w)
    phi = -2.0 * math.atan(w / wn) - w * dt / 2
    y, yd = 0.0, 0.0
    worst = [0.0, 0.0, 0.0]
    worst_raw = 0.0
    for k in range(int(6.0 / dt)):
        t = k * dt
        yo, ydo, yddo, y, yd = filter_step(y, yd, A * math.sin(w * t), wn, dt)
        if t > 2.0:  # after the transient (time constant 1/wn = 0.05 s)
            ph = w * t + phi
            worst[0] = max(worst[0], abs(yo - A * mag * math.sin(ph)))
            worst[1] = max(worst[1], abs(ydo - A * mag * w * math.cos(ph)))
            worst[2] = max(worst[2], abs(yddo + A * mag * w * w * math.sin(ph)))
            worst_raw = max(worst_raw, abs(ydo - A * w * math.cos(w * t)))
    assert worst[0] < 1e-4
    assert worst[1] < 1e-3 * A * w
    # y_ddot is the mean over the tick: the hold's half-sample delay cancels to O(dt^2)
    assert worst[2] < 0.01 * A * w * w
    # against the raw derivative the error is the filter's gain and lag (~2/wn s): ~21 %
    assert worst_raw < 1.05 * A * w * ((1.0 - mag) + abs(phi))


def test_command_filter_step_finite_no_overshoot():
    y, yd = 0.0, 0.0
    ys = []
    for k in range(500):
        u = 0.5 if k >= 10 else 0.0
        yo, ydo, yddo, y, yd = filter_step(y, yd, u, 20.0, 0.004)
        assert all(math.isfinite(v) for v in (yo, ydo, yddo, y, yd))
        ys.append(yo)
    assert max(ys) <= 0.5 + 1e-12  # critically damped
    assert ys[-1] == pytest.approx(0.5, abs=1e-6)
    # exact discretisation: a huge dt jumps to the input, still finite
    out = filter_step(0.0, 0.0, 1.0, 20.0, 10.0)
    assert out[3] == pytest.approx(1.0) and abs(out[4]) < 1e-6


def test_wrap_pi():
    assert wrap_pi(0.5) == 0.5
    assert wrap_pi(math.pi + 0.1) == pytest.approx(-math.pi + 0.1)
    assert wrap_pi(-math.pi - 0.1) == pytest.approx(math.pi - 0.1)
    assert wrap_pi(7.0) == pytest.approx(7.0 - 2 * math.pi)


def test_command_filter_in_controller_ramps_on_x_step():
    c, p, st = ctrl("full")
    vs = VehicleState(0.0, 10.0, 0.0, 0.0, 0.0, 0.0)
    out0, st = c.step(st, vs, hover_reference(0.0, 10.0), p, 0.004)
    out1, st = c.step(st, vs, hover_reference(1.0, 10.0), p, 0.004)  # x_d jumps 1 m
    # th_d command jumps, the tracked th_d does not (yet), its acceleration does
    assert out1.th_d_cmd_rad < -0.05
    assert out1.th_d_rad == pytest.approx(out0.th_d_rad)
    # mean acceleration over the tick from rest: wn^2 (u - y) exp(-wn dt)
    wn = p.cmd_wn_radps
    assert out1.thdd_d_radps2 == pytest.approx(
        wn * wn * (out1.th_d_cmd_rad - out0.th_d_rad) * math.exp(-wn * 0.004))
    out2, st = c.step(st, vs, hover_reference(1.0, 10.0), p, 0.004)
    assert out2.th_d_rad < out1.th_d_rad and out2.thd_d_radps < 0.0


# ---------------------------------------------------------------------------------------------
# Lyapunov property of the inner loop on the true pitch dynamics


def _pitch_rhs(th, thd, M, ct=1.0):
    # I thdd = m_p l_p g sin(th) + c_t M
    return thd, (TRUE.m_p_kg * TRUE.l_p_m * G * math.sin(th) + ct * M) / TRUE.I_yy_kgm2


def _V(th, thd, b1, b2, th_d, p, ct=1.0):
    s = thd + p.lam_th * (th - th_d)
    sd = dead_zone(s, p.Phi_th)
    a1, a2 = TRUE.I_yy_kgm2 / ct, -TRUE.m_p_kg * TRUE.l_p_m * G / ct
    return 0.5 * (TRUE.I_yy_kgm2 / ct) * sd * sd + 0.5 * ((b1 - a1) ** 2 + (b2 - a2) ** 2) / p.gamma_th


def _dissipation(th, thd, b1, th_d, p):
    # V_dot = -s_d (k_th sat(s/Phi) + k_D s) for the law (paper eq. 37 without wind)
    s = thd + p.lam_th * (th - th_d)
    k = p.lam_th * p.Phi_th * b1 if (p.k_th_balanced and b1 > 0.0) else p.k_th
    return dead_zone(s, p.Phi_th) * (k * sat(s / p.Phi_th) + p.k_D_th * s)


@pytest.mark.parametrize(
    "ct,options",
    [(1.0, {}), (0.92, {}), (1.0, {"k_th_balanced": True}), (1.0, {"k_D_th": 0.5})],
)
def test_inner_loop_lyapunov_non_increasing_continuous(ct, options):
    # closed loop [th, thd, a_hat_in] integrated as one ODE (RK4), constant th_d = 0.2,
    # start th = -0.3 at rest, a_hat_in = 0.5 x true; V = 1/2 (I/c_t) s_d^2 + 1/2 a~' G^-1 a~
    p = SlidingParams(**options)
    th_d = 0.2
    X = [-0.3, 0.0, 0.5 * TRUE.a_in[0], 0.5 * TRUE.a_in[1]]

    def f(X):
        th, thd, b1, b2 = X
        M, s, sd, b1d, b2d, _ = inner_law(th, thd, th_d, 0.0, 0.0, b1, b2, p)
        d_th, d_thd = _pitch_rhs(th, thd, M, ct)
        return (d_th, d_thd, b1d, b2d)

    h = 2e-4
    V0 = V_prev = _V(*X, th_d, p, ct)
    D_prev = _dissipation(X[0], X[1], X[2], th_d, p)
    worst_rise = 0.0
    dissipated = 0.0
    for _ in range(int(6.0 / h)):
        k1 = f(X)
        k2 = f([a + 0.5 * h * b for a, b in zip(X, k1)])
        k3 = f([a + 0.5 * h * b for a, b in zip(X, k2)])
        k4 = f([a + h * b for a, b in zip(X, k3)])
        X = [a + h / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(X, k1, k2, k3, k4)]
        V = _V(*X, th_d, p, ct)
        worst_rise = max(worst_rise, V - V_prev)
        V_prev = V
        D = _dissipation(X[0], X[1], X[2], th_d, p)
        dissipated += 0.5 * h * (D + D_prev)
        D_prev = D
    assert worst_rise < 1e-6 * V0  # non-increasing up to RK4 error across the kinks of sat()
    # energy balance: what V lost is exactly the dissipation -V_dot = s_d (k sat + k_D s)
    assert dissipated > 0.05 * V0
    assert V0 - V == pytest.approx(dissipated, rel=1e-3)
    if options.get("k_th_balanced"):
        # with the balanced k_th the pitch reaches the boundary layer within the 6 s
        s_end = X[1] + p.lam_th * (X[0] - th_d)
        assert abs(s_end) <= 1.01 * p.Phi_th


def _pitch_loop_discrete(dt, t_end=4.0, n_sub=4):
    # the real step() at rate 1/dt (moment held between ticks), plant by RK4 substeps; th_d is
    # constant because x = x_d with a constant xdd_d: s_x = s_z = 0, th_d = -atan(xdd_d/g)
    c, p, st = ctrl("full")
    xdd_d = 1.0
    th_d = -math.atan2(xdd_d, G)
    ref = Reference(0.0, 0.0, xdd_d, 10.0, 0.0, 0.0)
    th, thd = 0.3, 0.0
    V0 = V_prev = _V(th, thd, st.a_in1, st.a_in2, th_d, p)
    worst_rise = 0.0
    dissipated = 0.0
    for _ in range(int(round(t_end / dt))):
        dissipated += dt * _dissipation(th, thd, st.a_in1, th_d, p)
        out, st = c.step(st, VehicleState(0.0, 10.0, th, 0.0, 0.0, thd), ref, p, dt)
        assert out.th_d_rad == pytest.approx(th_d) and out.thdd_d_radps2 == pytest.approx(0.0, abs=1e-9)
        M = out.M_T_d_Nm
        h = dt / n_sub
        for _ in range(n_sub):
            k1 = _pitch_rhs(th, thd, M)
            k2 = _pitch_rhs(th + 0.5 * h * k1[0], thd + 0.5 * h * k1[1], M)
            k3 = _pitch_rhs(th + 0.5 * h * k2[0], thd + 0.5 * h * k2[1], M)
            k4 = _pitch_rhs(th + h * k3[0], thd + h * k3[1], M)
            th += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            thd += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        V = _V(th, thd, st.a_in1, st.a_in2, th_d, p)
        worst_rise = max(worst_rise, V - V_prev)
        V_prev = V
    return V0, V, worst_rise, dissipated


def test_inner_loop_lyapunov_discrete_controller():
    # Sample-and-hold of M and Euler adaptation break V_dot <= 0 by O(dt) per tick; as the tick
    # shrinks the discrete loop converges (first order) to the continuous energy balance.
    V0, V1, rise1, diss1 = _pitch_loop_discrete(0.001)
    _, V2, rise2, diss2 = _pitch_loop_discrete(0.0005)
    assert rise1 < 2e-3 * V0 and rise2 < 0.3 * rise1  # per-tick rises shrink ~ dt^2
    assert V1 < 0.95 * V0 and V2 < 0.95 * V0
    err1 = diss1 - (V0 - V1)
    err2 = diss2 - (V0 - V2)
    assert abs(err2) < 0.1 * diss2
    assert 1.6 < err1 / err2 < 2.5  # first-order convergence to V0 - V = dissipation


# ---------------------------------------------------------------------------------------------
# closed loop of outer + inner on an ideal planar plant


def _plant_rhs(X, TL, TR, P=TRUE):
    x, z, th, xd, zd, thd = X
    mt = P.m_kg + P.m_p_kg
    F = P.c_t * (TL + TR)
    M = P.c_t * (TL - TR) * P.l_m / 2
    return (
        xd, zd, thd,
        (-F * math.sin(th) - P.c_d_kgpm * abs(xd) * xd) / mt,
        (F * math.cos(th) - P.c_d_kgpm * abs(zd) * zd) / mt - G,
        (P.m_p_kg * P.l_p_m * G * math.sin(th) + M) / P.I_yy_kgm2,
    )


def _fly(name, t_end=18.0, t_step=8.0, x_step=1.0, dt=0.004, n_sub=4, **overrides):
    c, p, st = ctrl(name, **overrides)
    X = [0.0, 15.0, 0.0, 0.0, 0.0, 0.0]
    log = []
    for k in range(int(round(t_end / dt))):
        t = k * dt
        ref = hover_reference(x_step if t >= t_step else 0.0, 15.0)
        out, st = c.step(st, VehicleState(*X), ref, p, dt)
        assert out.fault is None and out.is_finite()
        h = dt / n_sub
        for _ in range(n_sub):
            k1 = _plant_rhs(X, out.T_L_d_N, out.T_R_d_N)
            k2 = _plant_rhs([a + 0.5 * h * b for a, b in zip(X, k1)], out.T_L_d_N, out.T_R_d_N)
            k3 = _plant_rhs([a + 0.5 * h * b for a, b in zip(X, k2)], out.T_L_d_N, out.T_R_d_N)
            k4 = _plant_rhs([a + h * b for a, b in zip(X, k3)], out.T_L_d_N, out.T_R_d_N)
            X = [a + h / 6 * (b + 2 * c_ + 2 * d + e) for a, b, c_, d, e in zip(X, k1, k2, k3, k4)]
        log.append((t, list(X), st))
    return log


@pytest.mark.parametrize("name", ["full", "nonadaptive", "linear"])
def test_closed_loop_hold_and_x_step(name):
    log = _fly(name)
    by_t = {round(t, 3): (X, st) for t, X, st in log}
    X8, _ = by_t[7.996]
    assert abs(X8[0]) < 0.05 and abs(X8[1] - 15.0) < 0.1  # held the point (from 0.5 x true)
    X_end = log[-1][1]
    # a few seconds after the 1 m step in x: inside the boundary layer |xt| <= Phi/lam = 0.2
    assert abs(X_end[0] - 1.0) < 0.05
    assert abs(X_end[1] - 15.0) < 0.1
    assert abs(X_end[2]) < 0.01 and abs(X_end[3]) < 0.02
    # the x step did happen fast enough: 0.9 m within 3 s
    X11, _ = by_t[11.0]
    assert X11[0] > 0.9


def test_closed_loop_full_adapts_mass_estimate():
    log = _fly("full", t_end=8.0)
    st = log[-1][2]
    # starts at 2.5, must have climbed near (m+m_p)/c_t = 5 to hover
    assert st.a_out1 == pytest.approx(5.0, abs=0.3)


# ---------------------------------------------------------------------------------------------
# variants, options, registry


def test_registry_and_protocol():
    names = available_controllers()
    for n in ("full", "nonadaptive", "linear"):
        assert n in names
        c = make_controller(n)
        assert isinstance(c, Controller)
        assert c.name == n
    with pytest.raises(KeyError):
        make_controller("no-such-controller")
    with pytest.raises(ValueError):
        SlidingParams(variant="bogus")


def test_variants_differ_as_specified():
    vs = VehicleState(1.0, 9.0, 0.4, 2.0, -1.0, 0.3)
    ref = REF1
    cf, pf, sf = ctrl("full")
    cn, pn, sn = ctrl("nonadaptive")
    sn0 = sn
    cl, pl, sl = ctrl("linear")
    # initial estimates: 0.5 x true / true / 0.5 x true with a_out2 = 0
    assert (sf.a_out1, sf.a_out2, sf.a_in1, sf.a_in2) == pytest.approx((2.5, 0.785, 0.206875, -3.924))
    assert (sn.a_out1, sn.a_out2, sn.a_in1, sn.a_in2) == pytest.approx((5.0, 1.57, 0.41375, -7.848))
    assert (sl.a_out1, sl.a_out2, sl.a_in1, sl.a_in2) == pytest.approx((2.5, 0.0, 0.206875, -3.924))
    for _ in range(20):
        of, sf = cf.step(sf, vs, ref, pf, 0.004)
        on, sn = cn.step(sn, vs, ref, pn, 0.004)
        ol, sl = cl.step(sl, vs, ref, pl, 0.004)
    # full adapts everything; nonadaptive nothing; linear all but a_out2 (kept at 0)
    assert sf.a_out1 != 2.5 and sf.a_out2 != 0.785 and sf.a_in1 != 0.206875 and sf.a_in2 != -3.924
    assert sn[:4] == sn0[:4]
    assert sl.a_out2 == 0.0 and sl.a_out1 != 2.5 and sl.a_in2 != -3.924
    # nonadaptive is 'no adaptation' whatever the gammas say
    cn2, pn2, sn2 = ctrl("nonadaptive", gamma_x=1.0, gamma_z=1.0, gamma_th=1.0)
    _, sn3 = cn2.step(sn2, vs, ref, pn2, 0.004)
    assert sn3[:4] == sn2[:4]
    # same estimates, same tick: linear differs from full by the drag column ...
    st0 = SlidingState(2.5, 0.785, 0.2, -3.0, 0.1, 0.0, True)
    of, _ = cf.step(st0, vs, ref, pf, 0.004)
    ol, _ = cl.step(st0._replace(a_out2=0.0), vs, ref, pl, 0.004)
    assert of.u1 - ol.u1 == pytest.approx(-1.0 * 0.785)  # |zd| zd a2 with zd = -1
    assert of.u2 - ol.u2 == pytest.approx(4.0 * 0.785)  # |xd| xd a2 with xd = 2
    # ... and by sin(th) -> th in Y_in (at rest the outer loops, hence th_d, agree)
    vs0 = VehicleState(1.0, 9.0, 0.4, 0.0, 0.0, 0.3)
    of, _ = cf.step(st0, vs0, ref, pf, 0.004)
    ol, _ = cl.step(st0._replace(a_out2=0.0), vs0, ref, pl, 0.004)
    assert of.th_d_cmd_rad == ol.th_d_cmd_rad
    assert of.M_T_d_Nm - ol.M_T_d_Nm == pytest.approx(-3.0 * (math.sin(0.4) - 0.4))


def test_projection_keeps_estimates_in_bounds():
    vs = VehicleState(0.0, 11.0, 0.0, 0.0, 0.0, 0.0)  # s_dz > 0, Y_z1 = g: drives a_out1 down
    ref = hover_reference(0.0, 10.0)
    c, p, st = ctrl("full", projection=True, a_out_min=(2.45, 0.0))
    for _ in range(500):
        _, st = c.step(st, vs, ref, p, 0.01)
        assert st.a_out1 >= 2.45
    assert st.a_out1 == 2.45  # stopped at the bound
    # and it moves back inward when the rate points inward
    _, st2 = c.step(st, VehicleState(0.0, 9.0, 0.0, 0.0, 0.0, 0.0), ref, p, 0.01)
    assert st2.a_out1 > 2.45
    # off by default: the literal law goes below
    c, p, st = ctrl("full")
    for _ in range(500):
        _, st = c.step(st, vs, ref, p, 0.01)
    assert st.a_out1 < 2.45
    # initial estimates are clipped too
    _, p3, st3 = ctrl("full", projection=True, a_in_min=(0.3, -50.0))
    assert st3.a_in1 == 0.3


def test_balanced_k_th_and_k_D_options():
    st = SlidingState(5.0, 1.57, 0.2, -3.0, 0.0, 0.0, True)
    vs = VehicleState(0.0, 10.0, 0.5, 0.0, 0.0, 0.0)  # s_th = 3 > Phi_th, Y_in = [-0, sin .5]
    ref = hover_reference(0.0, 10.0)
    c, p, _ = ctrl("full")
    lit, _ = c.step(st, vs, ref, p, 0.004)
    bal, _ = c.step(st, vs, ref, p.with_(k_th_balanced=True), 0.004)
    kd, _ = c.step(st, vs, ref, p.with_(k_D_th=0.5), 0.004)
    base = -3.0 * math.sin(0.5)  # thdd_r = 0
    assert lit.M_T_d_Nm == pytest.approx(base - 0.05)
    assert bal.M_T_d_Nm == pytest.approx(base - 6.0 * 0.1 * 0.2)  # k_th = lam Phi a_hat_in1
    assert kd.M_T_d_Nm == pytest.approx(base - 0.05 - 0.5 * 3.0)


def test_u1_min_bounds_tilt_command_not_thrust():
    # at rest on a hover point, reference xdd_d = -1: s = 0, Y_out = [[9.81, 0], [-1, 0]]
    st = SlidingState(1.0, 0.5, 0.2, -3.0, 0.0, 0.0, False)
    vs = VehicleState(0.0, 10.0, 0.0, 0.0, 0.0, 0.0)
    ref = Reference(x_d_m=0.0, xd_d_mps=0.0, xdd_d_mps2=-1.0, z_d_m=10.0, zd_d_mps=0.0, zdd_d_mps2=0.0)
    c, p, _ = ctrl("full")
    # u1 = 9.81 * 1.0 = 9.81, u2 = -1 * 1.0 = -1: literal th_d = atan(1/9.81) = 0.101586
    lit, _ = c.step(st, vs, ref, p, 0.004)
    assert lit.u1 == pytest.approx(9.81) and lit.u2 == pytest.approx(-1.0)
    assert lit.th_d_cmd_rad == pytest.approx(0.101586, abs=1e-6)
    # u1 below u1_min = 20: th_d = atan(1/20) = 0.049958, the thrust stays sqrt(u1^2 + u2^2)
    low, _ = c.step(st, vs, ref, p.with_(u1_min=20.0), 0.004)
    assert low.th_d_cmd_rad == pytest.approx(0.049958, abs=1e-6)
    assert low.th_d_rad == pytest.approx(low.th_d_cmd_rad)  # first tick seeds the filter
    assert low.F_T_d_N == pytest.approx(math.hypot(9.81, 1.0))
    assert low.u1 == pytest.approx(9.81)
    # u1 above u1_min: eq. 26 unchanged
    above, _ = c.step(st, vs, ref, p.with_(u1_min=5.0), 0.004)
    assert above.th_d_cmd_rad == lit.th_d_cmd_rad
    assert SlidingParams().u1_min == 0.0  # the literal law by default


@pytest.mark.parametrize(
    "vs,ref,dt,reason",
    [
        (VehicleState(0.0, 10.0, float("nan"), 0.0, 0.0, 0.0), hover_reference(0.0, 10.0), 0.004,
         "nonfinite_input"),
        (VehicleState(0.0, 10.0, 0.0, 0.0, 0.0, 0.0), hover_reference(float("inf"), 10.0), 0.004,
         "nonfinite_input"),
        (VehicleState(0.0, 10.0, 0.0, 0.0, 0.0, 0.0), hover_reference(0.0, 10.0), float("nan"),
         "nonfinite_input"),
        (VehicleState(1e308, 10.0, 0.0, 1e308, 0.0, 0.0), hover_reference(0.0, 10.0), 0.004,
         "nonfinite_input"),
        (VehicleState(0.0, 10.0, 0.0, 0.0, 0.0, 0.0), hover_reference(0.0, 10.0), -0.004,
         "negative_dt"),
        # finite inputs whose result overflows (|xd| xd = 1e300): caught on the way out
        (VehicleState(0.0, 10.0, 0.0, 1e150, 0.0, 0.0), hover_reference(0.0, 10.0), 0.004,
         "nonfinite_result"),
    ],
)
@pytest.mark.parametrize("name", ["full", "nonadaptive", "linear"])
def test_nonfinite_input_gives_finite_flagged_output(name, vs, ref, dt, reason):
    c, p, st = ctrl(name)
    out, new = c.step(st, vs, ref, p, dt)
    assert isinstance(out, ControlOutput)
    if name == "linear" and reason == "nonfinite_result":
        reason = None  # no drag column in the linear law: 1e150 m/s stays finite there
    assert out.fault == reason
    if reason is None:
        return
    assert out.is_finite()
    for v in (out.T_L_d_N, out.T_R_d_N, out.F_T_d_N, out.M_T_d_Nm, out.th_d_rad,
              out.thd_d_radps, out.thdd_d_radps2):
        assert math.isfinite(v)
    assert new is st  # adaptive state not updated
    # hover-ish from the current estimate, split evenly, no moment
    assert out.T_L_d_N == out.T_R_d_N == pytest.approx(0.5 * st.a_out1 * G)
    assert out.M_T_d_Nm == 0.0
    # and the controller recovers on the next good input
    out2, _ = c.step(new, VehicleState(0.0, 10.0, 0.0, 0.0, 0.0, 0.0), hover_reference(0.0, 10.0), p, 0.004)
    assert out2.fault is None


def test_sliding_params_factory():
    p = sliding_params("linear", k_x=3.0)
    assert p.linear and p.adapt and p.k_x == 3.0
    assert not sliding_params("nonadaptive").adapt
    # Table IV defaults
    d = SlidingParams()
    assert (d.Phi_x, d.Phi_z, d.Phi_th) == (0.4, 0.4, 0.1)
    assert (d.lam_x, d.lam_z, d.lam_th) == (2.0, 2.0, 6.0)
    assert (d.k_x, d.k_z, d.k_th) == (6.0, 6.0, 0.05)
    assert (d.gamma_x, d.gamma_z, d.gamma_th) == (0.2, 0.2, 2.0)
    assert not d.projection and not d.k_th_balanced and d.k_D_th == 0.0
