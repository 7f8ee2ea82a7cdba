"""The sliding law's integral surfaces and wind estimate (autopilot/control/sliding.py): hand values
of one step, the anti-windup (saturation, low collective, the autopilot's freeze, the bounds), the wind estimate
converging on a constant wind in a closed loop on the planar plant, and its projection bounds.

Table IV gains, Table III plant: a_out = (5, 1.57), a_in = (0.414, -7.848)."""

import math

import pytest

from autopilot.control.interface import PlantModel, Reference, VehicleState, hover_reference
from autopilot.control.sliding import SlidingController

G = 9.81
TRUE = PlantModel()
EXACT = dict(a_hat_out0=TRUE.a_out, a_hat_in0=TRUE.a_in)


def ctrl(**overrides):
    c = SlidingController("full")
    p = c.default_params().with_(**overrides)
    return c, p, c.init_state(p)


def test_integral_surfaces_hand_values():
    """s = e_dot + lam e + lam_I int e, the reference acceleration gains -lam_I e, and int e grows
    by e dt (x, z) and by the pitch error against the filtered th_d (th)."""
    c, p, st = ctrl(integral=True, lam_I_x=2.0, lam_I_z=3.0, lam_I_th=9.0, **EXACT)
    st = st._replace(ei_x=0.1, ei_z=-0.2, ei_th=0.01)
    vs = VehicleState(0.5, 10.2, 0.0, 0.1, -0.1, 0.0)
    ref = Reference(0.0, 0.0, 0.0, 10.0, 0.0, 0.0)
    out, st2 = c.step(st, vs, ref, p, 0.004)
    s_x, s_z, s_th = out.s
    assert s_x == pytest.approx(0.1 + 2.0 * 0.5 + 2.0 * 0.1)       # 1.3
    assert s_z == pytest.approx(-0.1 + 2.0 * 0.2 + 3.0 * -0.2)     # -0.3
    assert st2.ei_x == pytest.approx(0.1 + 0.5 * 0.004)
    assert st2.ei_z == pytest.approx(-0.2 + 0.2 * 0.004)
    assert st2.ei_th == pytest.approx(0.01 + (0.0 - out.th_d_rad) * 0.004)
    # u1 = a1 (zdd_r + g) + a2 |zd| zd - k_z sat(s_z/Phi_z), zdd_r = -lam_z zd - lam_I_z zt
    zdd_r = -2.0 * -0.1 - 3.0 * 0.2
    assert out.u1 == pytest.approx(5.0 * (zdd_r + G) + 1.57 * -0.01 - 6.0 * (-0.3 / 0.4))
    # and the inner surface has the integral too
    tht = 0.0 - out.th_d_rad
    assert s_th == pytest.approx(0.0 - out.thd_d_radps + 6.0 * tht + 9.0 * 0.01)
    # off: the paper's surfaces, and int e stays where it is
    c, p, st = ctrl(integral=False, **EXACT)
    out, st2 = c.step(st._replace(ei_x=0.1), vs, ref, p, 0.004)
    assert out.s[0] == pytest.approx(0.1 + 2.0 * 0.5) and st2.ei_x == 0.1


def test_anti_windup_saturation_freeze_and_bounds():
    ref = hover_reference(0.0, 10.0)
    far = VehicleState(30.0, -20.0, 0.0, 0.0, 0.0, 0.0)         # 30 m off: the rotors clamp
    c, p, st = ctrl(integral=True, wind=True, **EXACT)
    out, st2 = c.step(st, far, ref, p, 0.004)
    assert out.saturated
    assert (st2.ei_x, st2.ei_z, st2.ei_th, st2.w_x, st2.w_z, st2.w_th) == (0.0,) * 6
    # not saturated but frozen by the autopilot (on the ground): nothing moves either
    near = VehicleState(0.3, 10.2, 0.0, 0.0, 0.0, 0.0)
    out, st2 = c.step(st, near, ref, p.with_(integrate=False), 0.004)
    assert not out.saturated
    assert (st2.ei_x, st2.ei_z, st2.ei_th, st2.w_x, st2.w_z, st2.w_th) == (0.0,) * 6
    out, st2 = c.step(st, near, ref, p, 0.004)
    assert st2.ei_x > 0.0 and st2.ei_z > 0.0 and st2.w_x > 0.0 and st2.w_z > 0.0
    # an upward gust: climbing at 3 m/s, u1 falls below u1_min (here 40 N, about 25 N left):
    # x stops integrating, z does not integrate the way that would lower u1 further
    gust = VehicleState(0.3, 10.3, 0.0, 0.0, 3.0, 0.0)
    q = p.with_(u1_min=40.0)
    out, st2 = c.step(st, gust, ref, q, 0.004)
    assert out.u1 < 40.0 and not out.saturated
    assert (st2.ei_x, st2.ei_z, st2.w_x, st2.w_z) == (0.0,) * 4
    out, st2 = c.step(st, VehicleState(0.3, 9.7, 0.0, 0.0, 3.0, 0.0), ref, q, 0.004)   # below it: z integrates
    assert out.u1 < 40.0 and not out.saturated and st2.ei_z < 0.0 and st2.ei_x == 0.0
    # the bounds: a held error integrates up to e_int_max and stays there
    q = p.with_(e_int_max_x=0.05, e_int_max_z=0.02, wind=False, gamma_x=0.0, gamma_z=0.0, gamma_th=0.0)
    for _ in range(200):
        out, st = c.step(st, near, ref, q, 0.004)
        assert not out.saturated
    assert st.ei_x == 0.05 and st.ei_z == 0.02
    # and comes back when the error changes sign
    out, st = c.step(c.init_state(q)._replace(ei_x=0.05, ei_z=0.02), VehicleState(-0.3, 9.8, 0.0, 0.0, 0.0, 0.0),
                     ref, q, 0.004)
    assert not out.saturated and st.ei_x < 0.05 and st.ei_z < 0.02


def _rhs(X, TL, TR, wind):
    x, z, th, xd, zd, thd = X
    Fx, Fz, Mw = wind
    mt = TRUE.m_kg + TRUE.m_p_kg
    F = TRUE.c_t * (TL + TR)
    M = TRUE.c_t * (TL - TR) * TRUE.l_m / 2
    return (xd, zd, thd,
            (-F * math.sin(th) - TRUE.c_d_kgpm * abs(xd) * xd + Fx) / mt,
            (F * math.cos(th) - TRUE.c_d_kgpm * abs(zd) * zd + Fz) / mt - G,
            (TRUE.m_p_kg * TRUE.l_p_m * G * math.sin(th) + M + Mw) / TRUE.I_yy_kgm2)


def _hold(force, t_end=30.0, dt=0.004, n_sub=4, **overrides):
    """Hold (0, 15) on the planar plant with a constant wind force (x, z, world frame) and moment."""
    c, p, st = ctrl(**overrides)
    X = [0.0, 15.0, 0.0, 0.0, 0.0, 0.0]
    out = None
    for _ in range(int(round(t_end / dt))):
        out, st = c.step(st, VehicleState(*X), hover_reference(0.0, 15.0), p, dt)
        assert out.fault is None and out.is_finite()
        h = dt / n_sub
        for _ in range(n_sub):
            k1 = _rhs(X, out.T_L_d_N, out.T_R_d_N, force)
            k2 = _rhs([a + 0.5 * h * b for a, b in zip(X, k1)], out.T_L_d_N, out.T_R_d_N, force)
            k3 = _rhs([a + 0.5 * h * b for a, b in zip(X, k2)], out.T_L_d_N, out.T_R_d_N, force)
            k4 = _rhs([a + h * b for a, b in zip(X, k3)], out.T_L_d_N, out.T_R_d_N, force)
            X = [a + h / 6 * (b + 2 * c_ + 2 * d + e) for a, b, c_, d, e in zip(X, k1, k2, k3, k4)]
    return X, st, out


WIND = (3.0, -4.0, 0.6)   # N, N, N m


def test_wind_estimate_converges_on_a_constant_wind():
    """With the model right (exact estimates, no parameter adaptation) the wind estimate converges
    on the wind (c_t = 1, so w_hat is the wind itself) and the position error on zero."""
    X, st, out = _hold(WIND, wind=True, integral=False, gamma_x=0.0, gamma_z=0.0, gamma_th=0.0,
                       k_th_balanced=True, Phi_th=0.5, **EXACT)
    assert st.w_x == pytest.approx(WIND[0], abs=0.1)
    assert st.w_z == pytest.approx(WIND[1], abs=0.1)
    assert st.w_th == pytest.approx(WIND[2], abs=0.02)
    assert out.w_hat == pytest.approx((st.w_x, st.w_z, st.w_th), abs=1e-3)
    assert abs(X[0]) < 0.01 and abs(X[1] - 15.0) < 0.01
    # the paper's law in the same wind: the boundary layers leave a bias
    X0, st0, out0 = _hold(WIND, wind=False, integral=False, gamma_x=0.0, gamma_z=0.0, gamma_th=0.0,
                          k_th_balanced=True, Phi_th=0.5, **EXACT)
    assert out0.w_hat is None
    assert math.hypot(X0[0], X0[1] - 15.0) > 0.1


def test_integral_surfaces_remove_the_bias_of_a_constant_wind():
    """The full law (adapting from 0.5 x true) with integral surfaces holds the point in a
    constant wind; without them the same law leaves a bias of tens of centimetres and a pitch
    offset inside the boundary layer."""
    common = dict(k_th_balanced=True, Phi_th=0.5, projection=True, a_out_min=(1.5, 0.5))
    X, st, _ = _hold(WIND, t_end=40.0, integral=True, **common)
    assert abs(X[0]) < 0.01 and abs(X[1] - 15.0) < 0.01
    X0, _, _ = _hold(WIND, t_end=40.0, integral=False, **common)
    assert math.hypot(X0[0], X0[1] - 15.0) > 5 * math.hypot(X[0], X[1] - 15.0)


def test_wind_projection_bounds():
    """A wind beyond the bounds: each estimate stops at its bound and moves back inward as soon as
    its rate points inward."""
    X, st, _ = _hold((8.0, -8.0, 0.6), t_end=10.0, wind=True, w_max_x=1.0, w_max_z=2.0, w_max_th=0.3,
                     gamma_x=0.0, gamma_z=0.0, gamma_th=0.0, k_th_balanced=True, Phi_th=0.5, **EXACT)
    assert (st.w_x, st.w_z, st.w_th) == (1.0, -2.0, 0.3)
    c, p, _ = ctrl(wind=True, w_max_x=1.0, w_max_z=2.0, w_max_th=0.3, gamma_x=0.0, gamma_z=0.0, gamma_th=0.0,
                   k_th_balanced=True, Phi_th=0.5, **EXACT)
    at_bounds = c.init_state(p)._replace(w_x=1.0, w_z=-2.0, w_th=0.3)
    out, st2 = c.step(at_bounds, VehicleState(-0.05, 15.05, -0.02, 0.0, 0.0, -0.05), hover_reference(0.0, 15.0), p, 0.004)
    assert not out.saturated
    assert st2.w_x < 1.0 and st2.w_z > -2.0 and st2.w_th < 0.3
    # off, or in the non-adaptive variant: no estimate at all
    c = SlidingController("nonadaptive")
    p = c.default_params().with_(wind=True)
    out, st3 = c.step(c.init_state(p), VehicleState(0.5, 14.5, 0.0, 0.0, 0.0, 0.0), hover_reference(0.0, 15.0), p, 0.004)
    assert out.w_hat is None and st3.w_x == 0.0
