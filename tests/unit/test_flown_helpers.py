"""What flies is what is tested: the controllers' steps give bit for bit what the unit-tested
helpers (boundary layer, regressors, command filter, mixer) give, over many random inputs."""
import math
import random

import pytest

from autopilot.control.command_filter import filter_step, wrap_pi
from autopilot.control.interface import Reference, VehicleState
from autopilot.control.mixer import clamp_thrusts, mix, mix_desaturate
from autopilot.control.sliding import (
    boundary_layer,
    dead_zone,
    inner_law,
    inner_regressor,
    outer_regressor,
    sat,
)
from autopilot.control.variants import make_controller

N = 3000


def _rng(seed=0):
    return random.Random(seed)


def test_boundary_layer_is_sat_and_dead_zone_bit_for_bit():
    rng = _rng()
    for k in range(N):
        Phi = rng.choice([1e-3, 0.1, 0.4, 0.5, rng.uniform(1e-3, 10.0)])
        s = rng.choice([Phi, -Phi, 0.0, rng.gauss(0.0, 2.0 * Phi), rng.gauss(0.0, 50.0)])
        q, sd = boundary_layer(s, Phi)
        assert q == sat(s / Phi)
        assert sd == s - Phi * sat(s / Phi) == dead_zone(s, Phi)


def test_regressors_are_the_papers_rows():
    rng = _rng(1)
    for k in range(N):
        zdd_r, xdd_r, zd, xd, th = (rng.gauss(0.0, 3.0) for _ in range(5))
        assert outer_regressor(zdd_r, xdd_r, zd, xd, 9.81) == ((zdd_r + 9.81, abs(zd) * zd), (xdd_r, abs(xd) * xd))
        assert outer_regressor(zdd_r, xdd_r, zd, xd, 9.81, True) == ((zdd_r + 9.81, 0.0), (xdd_r, 0.0))
        assert inner_regressor(zdd_r, th) == (zdd_r, math.sin(th))
        assert inner_regressor(zdd_r, th, True) == (zdd_r, th)


def _filter_reference(y, y_dot, u, wn, dt):
    # the filter as command_filter.py documents it (wrap_pi called unconditionally)
    e = wrap_pi(y - u)
    B = y_dot + wn * e
    E = math.exp(-wn * dt)
    e1 = (e + B * dt) * E
    yd1 = (y_dot - wn * B * dt) * E
    y_ddot = (yd1 - y_dot) / dt if dt > 0.0 else -wn * wn * e - 2.0 * wn * y_dot
    return y, y_dot, y_ddot, wrap_pi(y + (e1 - e)), yd1


def test_filter_step_skips_only_wraps_that_do_nothing():
    rng = _rng(2)
    for k in range(N):
        y = rng.uniform(-math.pi, math.pi)
        u = rng.choice([rng.uniform(-math.pi, math.pi), -y, y + rng.choice([-1, 1]) * (math.pi - 1e-9), math.pi])
        args = (y, rng.gauss(0.0, 5.0), u, rng.uniform(1.0, 50.0), rng.choice([0.0, 0.004, 0.02, 1.0]))
        assert filter_step(*args) == _filter_reference(*args)


def _inputs(rng):
    """Near hover (inside the boundary layers, rotors unsaturated) or far from it."""
    c = rng.choice([0.05, 0.2, 1.0])
    vs = VehicleState(*(rng.gauss(0.0, c * s) for s in (2.0, 2.0, 0.6, 2.0, 2.0, 2.0)))
    ref = Reference(*(rng.gauss(0.0, c * s) for s in (2.0, 2.0, 3.0, 2.0, 2.0, 3.0)))
    return vs, ref, rng.choice([0.004, 0.004, 0.001, 0.02, 0.0])


@pytest.mark.parametrize("name", ["full", "nonadaptive", "linear"])
@pytest.mark.parametrize("airmode", [False, True])
@pytest.mark.parametrize("projection", [False, True])
def test_sliding_step_is_its_helpers_bit_for_bit(name, airmode, projection):
    ctl = make_controller(name)
    p = ctl.default_params().with_(airmode=airmode, projection=projection, k_th_balanced=projection,
                                   u1_min=20.0 if projection else 0.0, cmd_wn_radps=8.0)
    veh = p.vehicle
    rng = _rng(3)
    n_sat = n_in = 0
    for k in range(N // 3):
        if k % 50 == 0:          # now and then from the initial estimates again
            st = ctl.init_state(p)
        vs, ref, dt = _inputs(rng)
        out, new = ctl.step(st, vs, ref, p, dt)
        assert out.fault is None
        # the three boundary layers
        for i, Phi in enumerate((p.Phi_x, p.Phi_z, p.Phi_th)):
            assert out.s_delta[i] == boundary_layer(out.s[i], Phi)[1]
        # the command filter, seeded at the raw th_d on the first tick
        y0, yd0 = (st.th_f, st.thd_f) if st.filt_ready else (out.th_d_cmd_rad, 0.0)
        f = filter_step(y0, yd0, out.th_d_cmd_rad, p.cmd_wn_radps, dt)
        assert (out.th_d_rad, out.thd_d_radps, out.thdd_d_radps2, new.th_f, new.thd_f) == f
        # the inner law on the filtered command
        M, s_th, s_dth, _, _, _ = inner_law(vs.th_rad, vs.thd_radps, f[0], f[1], f[2], st.a_in1, st.a_in2, p)
        assert (out.M_T_d_Nm, out.s[2], out.s_delta[2]) == (M, s_th, s_dth)
        # the mixer and its clamp
        if airmode:
            assert (out.T_L_d_N, out.T_R_d_N, out.saturated) == mix_desaturate(
                out.F_T_d_N, out.M_T_d_Nm, veh.l_m, veh.T_max_N, True)[:3]
        else:
            assert (out.T_L_d_N, out.T_R_d_N, out.saturated) == clamp_thrusts(
                *mix(out.F_T_d_N, out.M_T_d_Nm, veh.l_m), veh.T_max_N)
        st = new
        n_sat += out.saturated
        n_in += abs(out.s[2]) < p.Phi_th
    assert 0 < n_sat < N // 3 and 0 < n_in < N // 3   # both sides of the clamp and of the layer


@pytest.mark.parametrize("name", ["pid", "lqr"])
@pytest.mark.parametrize("airmode", [False, True])
def test_baseline_mixer_is_mix_desaturate_bit_for_bit(name, airmode):
    ctl = make_controller(name)
    p = ctl.default_params().with_(airmode=airmode)
    rng = _rng(4)
    n_sat = 0
    for k in range(N // 3):
        if k % 50 == 0:
            st = ctl.init_state(p)
        vs, ref, dt = _inputs(rng)
        out, st = ctl.step(st, vs, ref, p, dt)
        assert out.fault is None
        got = (out.T_L_d_N, out.T_R_d_N, out.saturated)
        assert got == mix_desaturate(out.F_T_d_N, out.M_T_d_Nm, p.vehicle.l_m, p.vehicle.T_max_N, airmode)[:3]
        n_sat += out.saturated
    assert 0 < n_sat < N // 3   # both branches of the mixer were exercised
