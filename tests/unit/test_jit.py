"""The compiled kernels (``tandem_common.jit``) give the Python's bits.

Each kernel's outputs on many random inputs (and on states a flight reaches) are computed here, in
this process (compiled when numba is installed), and in a subprocess with ``TANDEM_JIT=0`` (the
same code as Python), and compared to the last bit (the float64 values' bit patterns, so NaN,
infinities and signed zeros count). The sliding law's compiled ``_law`` is also compared in
process with ``SlidingController.step_python``, which is plain Python in both modes.
"""
from __future__ import annotations

import itertools
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tandem_common import jit

HERE = Path(__file__).resolve().parent
needs_numba = pytest.mark.skipif(not jit.ENABLED, reason="numba not installed (or TANDEM_JIT=0): nothing compiled")


def _bits(values) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).view(np.uint64)


# ------------------------------------------------------------------ the cases, deterministic
def _plant_outputs(n: int = 3000) -> dict:
    from simulator import plant
    rng = np.random.default_rng(13)
    d = plant.derive(plant.PlantParams(0.5, 3.0, 2.0, 0.4, 1.0, 1.57, 0.05, 80.0, 9.81), 0.3, -0.1)
    out = {"rk4": [], "frame": [], "ground": [], "sensed": []}
    for i in range(n):
        s = tuple(float(v) for v in rng.standard_normal(8) * (5, 0.3, 1.0, 4, 4, 3, 15, 15) + (0, 0.1, 0, 0, 0, 0, 25, 25))
        if i % 7 == 0:
            s = (s[0], 0.0) + s[2:]                    # on the ground
        Tc_L, Tc_R, F_W, M_W = (float(v) for v in rng.standard_normal(4) * (20, 20, 3, 0.5) + (25, 25, 0, 0))
        out["rk4"].append(plant.rk4_step(s, Tc_L, Tc_R, F_W, M_W, d, 0.001))
        st, impact = plant.step_frame(s, Tc_L, Tc_R, F_W, M_W, d, 0.001, 4, i % 5 != 0)
        out["frame"].append(st + (impact,))
        g, imp = plant.ground_contact(s)
        out["ground"].append(g + (-1.0 if imp is None else imp,))
        st, impact, fx, fz = plant.frame_sensed(s, Tc_L / 80.0, Tc_R / 80.0, F_W, M_W, -F_W, d, 0.001, 4, i % 5 != 0)
        out["sensed"].append(st + (impact, fx, fz))
    s = (0.0, 0.5, 0.05, 1.0, -0.5, 0.0, 24.5, 24.5)       # a flight: climb, descend, touch down
    flight = []
    for i in range(5000):
        c = 30.0 if i < 1000 else (15.0 if i < 3000 else 24.0)
        s, impact = plant.step_frame(s, c, c + 0.05 * math.sin(i * 0.01), 0.5, 0.01, d, 0.001, 4, True)
        flight.append(s + (impact,))
    out["flight"] = flight
    from simulator.wind import Wind              # the wind's blocks (_wind_block), three of them
    for name, force, moment in (("wind", ((15.0, 6.0, 5.0), (-40.0, 16.0, 8.0)), ((2.0, 4.0, 4.0),)),
                                ("wind_mixed", ((3.0, 0.0, 2.0),), ((1.5, 2.0, 3.0), (0.5, 0.0, 1.0)))):
        w = Wind(np.random.default_rng(17), 0.004, 1.3, force, moment)
        out[name] = [v for _ in range(3 * 2048) for v in w.step()] + w._w
    return {k: _bits(v) for k, v in out.items()}


def _predict_input(rng, i: int) -> tuple:
    """A random predict's input (x, P, F, gyro, accel x, accel z): every 11th at the envelope's
    edge, every 13th with a P whose sum overflows, every 17th with a NaN in P."""
    from autopilot.estimation import ekf as E
    x = rng.standard_normal(E.NX) * (50, 20, 3.5, 30, 30, 0.5, 3, 3)
    if i % 11 == 0:
        x[3] = 299.999                              # at the envelope
    A = rng.standard_normal((E.NX, E.NX)) * 10.0 ** rng.integers(-6, 3, (E.NX, E.NX))
    Pm = A @ A.T
    if i % 13 == 0:
        Pm[2, 3] = Pm[3, 2] = 1.5e308               # the sum overflows
    if i % 17 == 0:
        Pm[1, 1] = np.nan
    w, ax, az = (float(v) for v in rng.standard_normal(3) * (2, 5, 5) + (0, 0, -9.81))
    return x, Pm, np.eye(E.NX), w, ax, az


def _ekf_outputs(n: int = 3000) -> dict:
    from autopilot import params as P
    from autopilot.core import ekf_params
    from autopilot.estimation import ekf as E
    rng = np.random.default_rng(14)
    out = {"x": [], "F": [], "P": [], "status": []}
    env = np.array(E.EkfParams().envelope, dtype=float)
    Q = E.process_noise(E.EkfParams(), 0.004)
    for i in range(n):
        x, Pm, F, w, ax, az = _predict_input(rng, i)
        dt = float(rng.uniform(0.001, 0.02))
        Pn, status = E.predict_step(x, F, Pm, Q, w, ax, az, dt, 9.81, env)
        out["x"].append(x)
        out["F"].append(F.ravel())
        out["P"].append(Pn.ravel())
        out["status"].append(float(status))
    upd = {"x": [], "P": [], "yS": [], "nis": [], "status": [], "hist": []}  # the baro's gate and update
    for i in range(n):
        A = rng.standard_normal((E.NX, E.NX)) * 10.0 ** rng.integers(-6, 3, (E.NX, E.NX))
        Pm = A @ A.T
        if i % 7 == 0:
            Pm[:, 3] = Pm[3, :] = 0.0                   # a decorrelated state: zeros in K
        if i % 11 == 0:
            Pm[E.IZ, :] = Pm[:, E.IZ] = -0.0
            Pm[E.IZ, E.IZ] = 1e-3
        if i % 19 == 0:
            Pm[E.IZ, E.IZ] = (-1.0, 0.0, np.inf, np.nan)[(i // 19) % 4]   # rejected, or left to Python
        if i % 13 == 0:
            Pm[2, 3] = Pm[3, 2] = 1.5e308               # P's sum overflows
        x = rng.standard_normal(E.NX) * 10.0
        x[i % E.NX] = -0.0
        if i % 5 == 0:
            x[4] = 299.99 * np.sign(Pm[4, E.IZ])        # at the envelope: the correction may leave it
        xs = x + rng.standard_normal(E.NX) * 0.01       # the state at a delayed sample's time
        z = np.array([xs[E.IZ] + rng.standard_normal() * 10.0 ** rng.integers(-3, 2)])
        R = np.array([[rng.uniform(1e-4, 1.0)]])
        hist = rng.standard_normal((3, E.NX))
        xn, Pn, y, S, nis, status = E.scalar_update(x, xs, Pm, E.IZ, z, R, 10.83, 2.0, env, hist)
        upd["hist"].append(hist.ravel())
        upd["x"].append(xn)
        upd["P"].append(Pn.ravel())
        upd["yS"].append([y[0], S[0, 0]])
        upd["nis"].append(nis)
        upd["status"].append(float(status))
    out.update({"upd_" + k: v for k, v in upd.items()})
    gps = {"x": [], "P": [], "status": [], "hist": []}   # the GPS's update after scipy's inverse
    idx = np.array(E._GPS_IDX, dtype=np.intp)
    for i in range(n):
        A = rng.standard_normal((E.NX, E.NX)) * 10.0 ** rng.integers(-4, 1, (E.NX, E.NX))
        Pm = A @ A.T
        if i % 3 == 0:
            Pm = np.dot(np.dot(A, Pm), A.T) * 1e-2      # symmetric to rounding only: scipy's LU
        if i % 7 == 0:
            Pm[:, 3] = Pm[3, :] = 0.0
        if i % 13 == 0:
            Pm[2, 5] = Pm[5, 2] = 1.5e308               # P's sum overflows
        x = rng.standard_normal(E.NX) * 10.0
        x[i % E.NX] = -0.0
        if i % 5 == 0:
            x[3] = 299.99                               # at the envelope
        y = rng.standard_normal(4) * 10.0 ** rng.integers(-3, 1)
        R = np.diag(rng.uniform(1e-3, 1.0, 4))
        SI = E._inv_as_scipy(Pm[np.ix_(idx, idx)] + R)
        hist = rng.standard_normal((3, E.NX))
        xn, Pn, status = E.gain_update(x, Pm, idx, y, SI, R, env, hist)
        gps["x"].append(xn)
        gps["P"].append(Pn.ravel())
        gps["status"].append(float(status))
        gps["hist"].append(hist.ravel())
    out.update({"gps_" + k: v for k, v in gps.items()})
    pf = {"status": [], "x": [], "F": [], "P": [], "hist": [], "state": []}   # the whole predict step
    limits = np.array([35.0, 157.0, 0.05, 9.81, 0.25])
    for i in range(n):
        x, Pm, F, w, ax, az = _predict_input(rng, i)
        if i % 23 == 0:
            (w, ax, az) = ((40.0, ax, az), (w, -160.0, az), (w, ax, 158.0))[(i // 23) % 3]   # past full scale
        t_prev = float(rng.uniform(0.0, 100.0))
        dt = (0.004, 0.004 * (1 + 1e-4), 0.0045, 0.08, 0.0, -0.004)[i % 6]       # jitter, new Q, clamped, bad
        state = np.array([0.004 if i % 6 != 3 else 0.05, float(i % 4), 0.1, -9.8, 0.01])
        hist_t = np.full(4, np.nan)
        hist_x = rng.standard_normal((4, E.NX))
        status = E.predict_frame(x, F, Pm, Q, t_prev, t_prev + dt, w, ax, az, limits, env, hist_t, hist_x, i % 4,
                                 state)
        pf["status"].append(float(status))
        pf["x"].append(x)
        pf["F"].append(F.ravel())
        pf["P"].append(Pm.ravel())
        pf["hist"].append(np.concatenate([hist_t, hist_x.ravel()]))
        pf["state"].append(state)
    out.update({"pf_" + k: v for k, v in pf.items()})
    gi = {"y": [], "S": [], "nis": [], "status": []}   # the GPS gate up to its NIS
    for i in range(n):
        A = rng.standard_normal((E.NX, E.NX)) * 10.0 ** rng.integers(-4, 1, (E.NX, E.NX))
        Pm = A @ A.T
        if i % 3 == 0:
            Pm = np.dot(np.dot(A, Pm), A.T) * 1e-2
        if i % 17 == 0:
            Pm[3, 3] = (np.nan, np.inf, 1.5e308)[(i // 17) % 3]
        if i % 29 == 0:
            Pm[:, 1] = Pm[1, :] = 0.0                   # with R's entry 0 below: a singular S
        x = rng.standard_normal(E.NX) * 10.0
        m = 6
        ht = np.sort(rng.uniform(0.0, 1.0, m))
        hist_t = np.roll(ht, i % m)                     # a ring: the oldest at the write index
        if i % 5 == 0:
            hist_t[(i % m + rng.integers(0, m)) % m] = np.nan   # an empty slot
        if i % 7 == 0:
            hist_t[(i + 1) % m] = hist_t[i % m]         # two samples at one time
        hist_x = rng.standard_normal((m, E.NX)) * 10.0
        t_s = float((rng.uniform(-0.2, 1.2), ht[i % m], 2.0, -1.0)[i % 4])
        z = x[idx] + rng.standard_normal(4) * 10.0 ** rng.integers(-3, 1)
        if i % 31 == 0:
            z[2] = np.nan
        R = np.diag(rng.uniform(1e-3, 1.0, 4))
        if i % 29 == 0:
            R[1, 1] = 0.0
        try:
            y, S, nis, status = E.gps_innovation(x, Pm, hist_t, hist_x, t_s, i % 9 != 0, idx, z, R)
        except np.linalg.LinAlgError:
            y, S, nis, status = np.zeros(0), np.zeros((0, 0)), -1.0, 9.0
        gi["y"].append(np.concatenate([y, np.full(4 - y.shape[0], 7.0)]))
        gi["S"].append(np.concatenate([S.ravel(), np.full(16 - S.size, 7.0)]))
        gi["nis"].append(float(nis))
        gi["status"].append(float(status))
    out.update({"gi_" + k: v for k, v in gi.items()})
    e = E.PlanarEkf(ekf_params(P.ParamStore()))         # a filter's run: predictions and updates
    e.initialise(0.0, [0.0, 1.0, 0.01, 0.1, 0.0, 0.0, 0.0, 0.0], e.initial_covariance())
    run = []
    for i in range(1, 3001):
        t = i * 0.004
        w, ax, az = (float(v) for v in rng.standard_normal(3) * (0.02, 0.2, 0.2) + (0.0, 0.1, -9.81))
        e.predict_imu(t, w, ax, az)
        if i % 5 == 0:
            e.update_baro(t, 1.0 + 0.01 * math.sin(t))
        if i % 50 == 0:
            e.update_gps(t - 0.1, 0.1 * t, 1.0, 0.1, 0.0)
        if i % 50 == 25:
            e.update_gps(t - 0.0013 * (i % 7), 0.1 * t + (5.0 if i % 400 == 25 else 0.0), 1.0, 0.1, 0.0)
        run.append(np.concatenate([e.x, e.P.ravel(), e._hist_x.ravel(), e._pstate,
                                   [e.last_innovation["gps"].nis if "gps" in e.last_innovation else 7.0]]))
    out["run"] = run
    out["counters"] = [[float(getattr(e.counters, f)) for f in ("imu_steps", "nonfinite_resets", "envelope_resets",
                                                                 "gps_accepted", "gps_rejected")]]
    return {k: _bits(v) for k, v in out.items()}


def _control_cases():
    from autopilot.control import sliding as S
    flags = ("integral", "wind", "projection", "k_th_balanced", "airmode", "collective_first", "f_align", "integrate")
    variants = []
    for variant in S.VARIANTS:
        for on in itertools.product((False, True), repeat=len(flags)):
            kw = dict(zip(flags, on))
            if kw["airmode"] and kw["collective_first"]:
                continue
            kD = 0.3 * (len(variants) % 2)                     # the derivative terms in every other case
            variants.append(S.SlidingParams(variant=variant, u1_min=20.0 if kw["f_align"] else 0.0,
                                            k_D_x=kD, k_D_z=kD, k_D_th=0.5 * kD, **kw))
    return variants


def _control_outputs(per: int = 12) -> dict:
    from autopilot.control import sliding as S
    from autopilot.control.interface import Reference, VehicleState
    rng = np.random.default_rng(15)
    ctl = S.SlidingController()
    rows = []
    for p in _control_cases():
        st = ctl.init_state(p)
        for i in range(per):
            v = rng.standard_normal(6) * (3, 3, 0.6, 4, 4, 3) + (0, 5, 0, 0, 0, 0)
            r = rng.standard_normal(6) * (3, 2, 3, 3, 2, 3) + (0, 0, 0, 5, 0, 0)
            if i == per - 1:
                v[2] = 4.0                                # a wrap of the pitch error
            if i == per - 2:
                r[2] = 1e3                                # a saturating demand
            vs = VehicleState(*(float(a) for a in v))
            ref = Reference(*(float(a) for a in r))
            dt = 0.004 if i != 3 else 0.0
            out, st = ctl.step(st, vs, ref, p, dt)
            rows.append(_control_row(out, st))
        for bad in ((math.nan, 0.004), (0.0, -0.004)):     # the faults
            vs = VehicleState(bad[0], 1.0, 0.0, 0.0, 0.0, 0.0)
            out, st2 = ctl.step(st, vs, Reference(0.0, 0.0, 0.0, 1.0, 0.0, 0.0), p, bad[1])
            rows.append(_control_row(out, st2))
    return {"law": _bits(rows)}


def _control_row(out, st) -> list:
    from autopilot.control.sliding import SlidingState
    vals = [out.T_L_d_N, out.T_R_d_N, out.F_T_d_N, out.M_T_d_Nm, out.th_d_rad, out.thd_d_radps, out.thdd_d_radps2,
            *out.s, *out.s_delta, *(out.a_hat_out or (7.0, 7.0)), *(out.a_hat_in or (7.0, 7.0)), out.u1, out.u2,
            float(out.saturated), out.th_d_cmd_rad, *(out.w_hat or (7.0, 7.0, 7.0)),
            float((None, "nonfinite_input", "negative_dt", "nonfinite_result").index(out.fault))]
    vals += [float(getattr(st, f)) for f in SlidingState._fields]
    return vals


def _all_outputs() -> dict:
    out = {}
    for name, fn in (("plant", _plant_outputs), ("ekf", _ekf_outputs), ("control", _control_outputs)):
        out.update({f"{name}.{k}": v for k, v in fn().items()})
    return out


def _python_outputs(tmp_path) -> dict:
    """The same cases computed with ``TANDEM_JIT=0`` in a subprocess."""
    path = tmp_path / "python.npz"
    env = dict(os.environ, TANDEM_JIT="0", PYTHONPATH=str(HERE))
    code = ("import numpy as np, test_jit as t; from tandem_common import jit; assert not jit.ENABLED; "
            f"np.savez({str(path)!r}, **t._all_outputs())")
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=str(HERE.parent.parent), timeout=600)
    with np.load(path) as f:
        return dict(f)


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    py = _python_outputs(tmp_path_factory.mktemp("jit"))
    return py, _all_outputs()


# ------------------------------------------------------------------ the tests
@needs_numba
@pytest.mark.parametrize("key", ["plant.rk4", "plant.frame", "plant.ground", "plant.flight", "plant.sensed",
                                 "plant.wind", "plant.wind_mixed"])
def test_the_plant_kernels_give_the_pythons_bits(both, key):
    py, nb = both
    assert py[key].shape == nb[key].shape and py[key].size > 1000
    assert np.array_equal(py[key], nb[key])


@needs_numba
@pytest.mark.parametrize("key", ["ekf.x", "ekf.F", "ekf.P", "ekf.status", "ekf.run", "ekf.counters"])
def test_the_ekf_predict_kernel_gives_the_pythons_bits(both, key):
    py, nb = both
    assert py[key].shape == nb[key].shape
    assert np.array_equal(py[key], nb[key])


@needs_numba
@pytest.mark.parametrize("key", ["ekf.upd_x", "ekf.upd_P", "ekf.upd_yS", "ekf.upd_nis", "ekf.upd_status",
                                 "ekf.upd_hist"])
def test_the_ekf_baro_update_kernel_gives_the_pythons_bits(both, key):
    py, nb = both
    assert py[key].shape == nb[key].shape
    assert np.array_equal(py[key], nb[key])


@needs_numba
@pytest.mark.parametrize("key", ["ekf.gps_x", "ekf.gps_P", "ekf.gps_status", "ekf.gps_hist"])
def test_the_ekf_gps_update_kernel_gives_the_pythons_bits(both, key):
    py, nb = both
    assert py[key].shape == nb[key].shape
    assert np.array_equal(py[key], nb[key])
    if key == "ekf.gps_status":
        assert set(nb[key].view(np.float64).tolist()) == {1.0, 3.0, 4.0}


@needs_numba
@pytest.mark.parametrize("key", ["ekf.pf_status", "ekf.pf_x", "ekf.pf_F", "ekf.pf_P", "ekf.pf_hist", "ekf.pf_state"])
def test_the_ekf_predict_frame_kernel_gives_the_pythons_bits(both, key):
    py, nb = both
    assert py[key].shape == nb[key].shape
    assert np.array_equal(py[key], nb[key])
    if key == "ekf.pf_status":      # every answer, with and without the clamp
        assert set(nb[key].view(np.float64).tolist()) == {0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 8.0, 9.0, 10.0}


@needs_numba
@pytest.mark.parametrize("key", ["ekf.gi_y", "ekf.gi_S", "ekf.gi_nis", "ekf.gi_status"])
def test_the_gps_gate_kernel_gives_the_pythons_bits(both, key):
    py, nb = both
    assert py[key].shape == nb[key].shape
    assert np.array_equal(py[key], nb[key])
    if key == "ekf.gi_status":      # solved, left to Python, too old, singular
        assert set(nb[key].view(np.float64).tolist()) == {0.0, 1.0, 2.0, 9.0}


def _gate_as_before(x, Pm, hist_t, hist_x, t_s, delayed, idx, z, R):
    """The GPS gate as ``PlanarEkf._fuse`` computed it before ``gps_innovation``: ``_state_at``'s
    look-up (``np.argmax`` over the history), numpy's selections and ``solve``."""
    xs = x
    if delayed:
        older = hist_t <= t_s
        if not older.any():
            return None
        j = int(np.argmax(np.where(older, hist_t, -np.inf)))
        k = (j + 1) % hist_t.shape[0]
        tj, tk = hist_t[j], hist_t[k]
        xs = hist_x[j] if not (tk > tj) else hist_x[j] + (t_s - tj) / (tk - tj) * (hist_x[k] - hist_x[j])
    y = z - xs[idx]
    S = Pm[np.ix_(idx, idx)] + R
    try:
        nis = float(y @ np.linalg.solve(S, y))
    except np.linalg.LinAlgError:
        nis = math.inf
    return y, S, nis


@needs_numba
def test_the_gps_gate_kernel_is_the_filters_python_gate():
    """``gps_innovation`` gives what ``_fuse`` computed in Python before it (the delayed state by
    ``np.argmax``, ``y``, ``S``, numpy's ``solve``), to the bit, in process, on random inputs and on
    the gates of a filter's run."""
    from autopilot import params as P
    from autopilot.core import ekf_params
    from autopilot.estimation import ekf as E
    rng = np.random.default_rng(20)
    idx = np.array(E._GPS_IDX, dtype=np.intp)
    cases = []
    for i in range(3000):
        A = rng.standard_normal((E.NX, E.NX)) * 10.0 ** rng.integers(-4, 1, (E.NX, E.NX))
        Pm = A @ A.T + np.diag(rng.uniform(1e-6, 1.0, E.NX))
        m = 126
        t0 = float(rng.uniform(0.0, 300.0))
        ht = t0 + 0.004 * np.arange(m) + rng.standard_normal(m) * 1e-6
        hist_t = np.roll(ht, i % m)
        if i % 4 == 0:
            hist_t[i % m:] = np.nan                     # a history not yet full
        hist_x = rng.standard_normal((m, E.NX)) * 10.0
        t_s = float(t0 + rng.uniform(-0.05, 0.55))
        x = rng.standard_normal(E.NX) * 10.0
        cases.append((x, Pm, hist_t, hist_x, t_s, True, idx, x[idx] + rng.standard_normal(4) * 0.3,
                      np.diag(rng.uniform(1e-3, 1.0, 4))))
    e = E.PlanarEkf(ekf_params(P.ParamStore()))         # and a filter's own gates
    e.initialise(0.0, [0.0, 1.0, 0.01, 0.1, 0.0, 0.0, 0.0, 0.0], e.initial_covariance())
    for i in range(1, 5001):
        t = i * 0.004
        w, ax, az = (float(v) for v in rng.standard_normal(3) * (0.02, 0.2, 0.2) + (0.0, 0.1, -9.81))
        e.predict_imu(t, w, ax, az)
        if i % 25 == 0:
            t_s = t - 0.004 * (i % 31)
            z = np.array([0.1 * t_s, 1.0, 0.1, 0.0])
            cases.append((e._kf.x.copy(), e._kf.P.copy(), e._hist_t.copy(), e._hist_x.copy(), t_s, t_s < e.t_s, idx,
                          z, e._R_gps))
            e.update_gps(t_s, *z)
    solved = 0
    for i, c in enumerate(cases):
        y, S, nis, status = E.gps_innovation(*c)
        before = _gate_as_before(*c)
        if before is None:
            assert status == E.GATE_TOO_OLD, i
            continue
        assert status == E.GATE_SOLVED, i
        assert np.array_equal(_bits(y), _bits(before[0])) and np.array_equal(_bits(S), _bits(before[1])), i
        assert _bits(float(nis)) == _bits(before[2]), i
        solved += 1
    assert solved > 2500


@needs_numba
def test_the_predict_frame_kernel_is_the_filters_python_predict():
    """``predict_frame`` does what ``predict_imu`` did in Python around ``predict_step`` before it
    (the full scale, dt and its clamp, the history's push, the levelling averages), to the bit, in
    process."""
    from autopilot.estimation import ekf as E
    rng = np.random.default_rng(21)
    env = np.array(E.EkfParams().envelope, dtype=float)
    Q = E.process_noise(E.EkfParams(), 0.004)
    limits = np.array([35.0, 157.0, 0.05, 9.81, 0.25])
    x = np.array([0.0, 1.0, 0.01, 0.1, 0.0, 0.0, 0.0, 0.0])
    Pm = np.diag(rng.uniform(1e-3, 1.0, E.NX))
    hist_t, hist_x = np.full(126, np.nan), np.zeros((126, E.NX))
    state = np.array([0.004, 0.0, 0.0, 0.0, 0.0])
    F = np.eye(E.NX)
    x0, P0, F0, hx0, ht0 = x.copy(), Pm.copy(), F.copy(), hist_x.copy(), hist_t.copy()
    n_rest, rest = 0, [0.0, 0.0, 0.0]
    t = 0.0
    for i in range(5000):
        t_new = t + 0.004 + rng.standard_normal() * 1e-7
        dt = t_new - t
        w, ax, az = (float(v) for v in rng.standard_normal(3) * (0.05, 0.5, 0.5) + (0.0, 0.1, -9.81))
        status = E.predict_frame(x, F, Pm, Q, t, t_new, w, ax, az, limits, env, hist_t, hist_x, i % 126, state)
        assert status == E.PREDICT_OK, i
        P_new, st = E.predict_step(x0, F0, P0, Q, w, ax, az, dt, 9.81, env)
        assert st == E.PREDICT_OK
        P0 = P_new
        ht0[i % 126] = t_new
        hx0[i % 126] = x0
        n_rest += 1
        a = max(1.0 / n_rest, min(1.0, dt / 0.25))
        rest = [rest[0] + a * (ax - rest[0]), rest[1] + a * (az - rest[1]), rest[2] + a * (w - rest[2])]
        assert np.array_equal(_bits(x), _bits(x0)) and np.array_equal(_bits(Pm), _bits(P0)), i
        assert np.array_equal(_bits(F), _bits(F0)) and np.array_equal(_bits(hist_x), _bits(hx0)), i
        assert np.array_equal(_bits(hist_t), _bits(ht0)), i
        assert np.array_equal(_bits(state), _bits([0.004, float(n_rest)] + rest)), i
        t = t_new


@needs_numba
def test_the_scalar_fuse_kernel_is_scalar_update_in_place():
    from autopilot.estimation import ekf as E
    rng = np.random.default_rng(22)
    env = np.array(E.EkfParams().envelope, dtype=float)
    seen = set()
    for i in range(3000):
        A = rng.standard_normal((E.NX, E.NX)) * 10.0 ** rng.integers(-4, 1)
        Pm = A @ A.T + np.diag(rng.uniform(1e-6, 1.0, E.NX))
        if i % 19 == 0:
            Pm[E.IZ, E.IZ] = (-1.0, np.inf, np.nan)[(i // 19) % 3]
        if i % 13 == 0:
            Pm[2, 3] = Pm[3, 2] = 1.5e308
        x = rng.standard_normal(E.NX) * 10.0
        if i % 5 == 0:
            x[4] = 299.99 * np.sign(Pm[4, E.IZ])
        z = np.array([x[E.IZ] + rng.standard_normal() * 10.0 ** rng.integers(-3, 1)])
        R = np.array([[rng.uniform(1e-3, 1.0)]])
        hist = rng.standard_normal((3, E.NX))
        h2 = hist.copy()
        x2, P2 = x.copy(), Pm.copy()
        xn, Pn, y, S, nis, status = E.scalar_update(x, x, Pm, E.IZ, z, R, 10.83, 2.0, env, hist)
        y2, S2, nis2, status2 = E.scalar_fuse(x2, x2, P2, E.IZ, z, R, 10.83, 2.0, env, h2)
        assert status2 == status and _bits(nis2) == _bits(nis), i
        assert np.array_equal(_bits(y2), _bits(y)) and np.array_equal(_bits(S2), _bits(S)), i
        assert np.array_equal(_bits(h2), _bits(hist)), i
        written = status not in (E.UPDATE_REJECTED, E.UPDATE_IN_PYTHON)
        assert np.array_equal(_bits(x2), _bits(xn if written else x)), i
        assert np.array_equal(_bits(P2), _bits(Pn if written else Pm)), i
        seen.add(int(status))
    assert seen == {0, 1, 2, 3, 4}


@needs_numba
def test_the_gps_update_kernel_is_the_filters_python_update():
    """``gain_update`` fuses what ``update_selected`` with scipy's inverse and the symmetrisation
    fused before it, to the bit, in process."""
    from autopilot.estimation import ekf as E
    rng = np.random.default_rng(19)
    idx = np.array(E._GPS_IDX, dtype=np.intp)
    env = np.full(E.NX, 1e6)
    for i in range(2000):
        A = rng.standard_normal((E.NX, E.NX)) * 10.0 ** rng.integers(-4, 1)
        Pm = A @ A.T + np.diag(rng.uniform(1e-6, 1.0, E.NX))
        if i % 2:
            Pm = np.dot(np.dot(np.eye(E.NX) + 0.01 * A, Pm), (np.eye(E.NX) + 0.01 * A).T)
        x = rng.standard_normal(E.NX) * 10.0
        R = np.diag(rng.uniform(1e-3, 1.0, 4))
        z = x[idx] + rng.standard_normal(4) * 0.1
        y = z - x[idx]
        S = Pm[np.ix_(idx, idx)] + R
        hist = rng.standard_normal((3, E.NX))
        hist_before = hist.copy()
        xn, Pn, status = E.gain_update(x, Pm, idx, y, E._inv_as_scipy(S), R, env, hist)
        assert status == E.UPDATE_FUSED
        f = E._ImuDrivenEKF(9.81)
        f.x, f.P = x.copy(), Pm.copy()
        f.update_selected(z, idx, S, R, y)
        assert np.array_equal(_bits(f.x), _bits(xn)) and np.array_equal(_bits(0.5 * (f.P + f.P.T)), _bits(Pn)), i
        hist_before += f.x - x
        assert np.array_equal(_bits(hist_before), _bits(hist)), i


@needs_numba
def test_the_baro_update_cases_reach_every_status(both):
    status = both[1]["ekf.upd_status"].view(np.float64)
    assert set(status.tolist()) == {0.0, 1.0, 2.0, 3.0, 4.0}


@needs_numba
def test_the_baro_update_kernel_is_the_filters_python_update(both):
    """The kernel fuses what ``update_selected`` and the symmetrisation fused before it, to the bit,
    in process: the same inputs through ``_ImuDrivenEKF.update_selected`` (plain Python)."""
    from autopilot.estimation import ekf as E
    rng = np.random.default_rng(18)
    fused = 0
    for i in range(2000):
        A = rng.standard_normal((E.NX, E.NX)) * 10.0 ** rng.integers(-4, 1)
        Pm = A @ A.T + np.diag(rng.uniform(1e-6, 1.0, E.NX))
        x = rng.standard_normal(E.NX) * 10.0
        z = np.array([x[E.IZ] + rng.standard_normal() * 0.1])
        R = np.array([[rng.uniform(1e-3, 1.0)]])
        hist = rng.standard_normal((3, E.NX))
        hist_before = hist.copy()
        env = np.full(E.NX, 1e6)
        xn, Pn, y, S, nis, status = E.scalar_update(x, x, Pm, E.IZ, z, R, 10.83, 2.0, env, hist)
        s00 = float(S[0, 0])
        assert _bits(nis) == _bits(float(z[0] - x[E.IZ]) ** 2 / s00)
        if status != E.UPDATE_FUSED:
            continue
        f = E._ImuDrivenEKF(9.81)
        f.x, f.P = x.copy(), Pm.copy()
        f.update_selected(z, [E.IZ], S, R, y)
        assert np.array_equal(_bits(f.x), _bits(xn)) and np.array_equal(_bits(0.5 * (f.P + f.P.T)), _bits(Pn)), i
        hist_before += f.x - x
        assert np.array_equal(_bits(hist_before), _bits(hist)), i
        fused += 1
    assert fused > 1000


@needs_numba
def test_the_ekf_cases_reach_every_status(both):
    status = both[1]["ekf.status"].view(np.float64)
    assert set(status.tolist()) == {0.0, 1.0, 2.0}


@needs_numba
def test_the_sliding_kernel_gives_the_pythons_bits(both):
    py, nb = both
    assert py["control.law"].shape == nb["control.law"].shape and py["control.law"].shape[0] > 5000
    assert np.array_equal(py["control.law"], nb["control.law"])


@needs_numba
def test_the_sliding_kernel_against_step_python_in_process():
    """``step`` (the compiled ``_law``) against ``step_python`` along the same runs, every option
    the kernel holds; the step is taken from ``step_python``'s state so the runs stay together."""
    from autopilot.control import sliding as S
    from autopilot.control.interface import Reference, VehicleState
    rng = np.random.default_rng(16)
    ctl = S.SlidingController()
    n = 0
    for p in _control_cases():
        assert p.packed is not None
        st = ctl.init_state(p)
        for i in range(10):
            vs = VehicleState(*(float(a) for a in rng.standard_normal(6) * (3, 3, 0.6, 4, 4, 3) + (0, 5, 0, 0, 0, 0)))
            ref = Reference(*(float(a) for a in rng.standard_normal(6) * (3, 2, 3, 3, 2, 3) + (0, 0, 0, 5, 0, 0)))
            a, sa = ctl.step(st, vs, ref, p, 0.004)
            b, sb = ctl.step_python(st, vs, ref, p, 0.004)
            assert _bits(_control_row(a, sa)).tolist() == _bits(_control_row(b, sb)).tolist(), (p, i)
            assert (a.fault, a.saturated) == (b.fault, b.saturated)
            st = sb
            n += 1
    assert n > 3000


def test_the_law_runs_as_python_for_what_the_kernel_does_not_hold():
    from autopilot.control import sliding as S
    assert S.SlidingParams(aw_adapt=5).packed is None
    assert S.SlidingParams(a_out_min=(1, 0.0)).packed is None          # an int bound: Python's ints
    assert (S.SlidingParams().packed is None) == (not jit.ENABLED)


@pytest.mark.parametrize("scale", [1.0, 1e-300, 1e150, 1e307])
def test_the_pairwise_sum_of_P_is_numpys(scale):
    from autopilot.estimation import ekf as E
    rng = np.random.default_rng(17)
    py = jit.python_of(E._sum64)
    for _ in range(300):
        with np.errstate(over="ignore"):
            P = rng.standard_normal((8, 8)) * scale * 10.0 ** rng.integers(-8, 8, (8, 8))
        with np.errstate(over="ignore", invalid="ignore"):
            want = float(np.add.reduce(P, None))
        for f in (py, E._sum_P):
            with np.errstate(over="ignore", invalid="ignore"):
                got = f(P)
            assert np.array_equal(_bits(got), _bits(want)) or (math.isnan(got) and math.isnan(want))


def test_the_jit_switch(tmp_path):
    """``TANDEM_JIT=0`` turns the kernels off; a value other than 0 or 1 is reported, not a traceback."""
    code = "from tandem_common import jit; print(jit.ENABLED)"
    env = dict(os.environ, PYTHONPATH=str(HERE.parent.parent))
    off = subprocess.run([sys.executable, "-c", code], env=dict(env, TANDEM_JIT="0"), capture_output=True, text=True)
    assert off.stdout.strip() == "False" and not off.stderr
    odd = subprocess.run([sys.executable, "-c", code], env=dict(env, TANDEM_JIT="yes"), capture_output=True, text=True)
    assert odd.returncode == 0 and odd.stdout.strip() == str(jit.ENABLED)
    assert "TANDEM_JIT='yes' is not 0 or 1" in odd.stderr


@needs_numba
def test_the_kernels_are_ready_before_the_first_frame():
    """Making the flight's objects (the plant's constants, the EKF, the law's parameters, the
    simulation and its wind) loads or compiles the kernels, so that the first frame of a
    two-process flight does not wait for them (its wall-clock watchdog would call that a sensor
    fault)."""
    code = """
from autopilot import params as P
from autopilot.control import sliding as S
from autopilot.core import ekf_params
from autopilot.estimation import ekf as E
from simulator import plant
kernels = lambda: [E.predict_step, E.scalar_update, E.gain_update, E.predict_frame, E.scalar_fuse, E.gps_innovation,
                   S._law, plant._step_frame, plant._rk4, plant._ground, plant._frame_sensed]
assert not any(getattr(k, "signatures", None) for k in kernels())
plant.derive(plant.PlantParams(0.5, 3.0, 2.0, 0.4, 1.0, 1.57, 0.05, 80.0, 9.81))
E.PlanarEkf(ekf_params(P.ParamStore()))
S.SlidingParams()
print([len(k.signatures) for k in kernels()])
from simulator import wind
from simulator.scenario import load
from simulator.session import Simulation
assert not getattr(wind._wind_block, "signatures", None)
Simulation(load("paper-appendix-robust"), 0)      # its first frame's wind: the first block, compiled
print(len(wind._wind_block.signatures))
"""
    r = subprocess.run([sys.executable, "-c", code], cwd=str(HERE.parent.parent), capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["[1,"] + ["1,"] * 9 + ["1]", "1"]
