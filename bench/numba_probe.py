"""A study, not part of the project: what compiled kernels would save an in-process frame.

    pip install numba        # into a scratch environment: numba is not a dependency
    python bench/numba_probe.py [--calls 100000] [--repeat 5] [--frame-us 170]

Times, per call, today's Python against numba-compiled copies of the same arithmetic:

- the simulator's RK4 step (``simulator.plant.rk4_step``), and a frame's worth of them with the
  ground check (``plant.step_frame``: 4 steps at 1000 Hz physics, 250 Hz frames), the kernel
  taking and returning plain floats as the simulator holds them;
- the EKF's prediction (``PlanarEkf.predict_imu``: the IMU step of the state and its Jacobian,
  ``propagate_inplace``, and ``P = F P F' + Q``), the kernel working in place on the filter's
  arrays: once with ``np.dot`` inside (numba calls BLAS as numpy does), once with the products
  written as loops over the entries of ``F`` that are not those of the identity.

and says whether each kernel gives today's bits (the RK4 state after 100,000 steps; ``P`` after
10,000 predictions), then what the frame would cost with the kernels in place of today's code
(``--frame-us``: today's CPU time per frame, from ``bench/campaign.py --only split``). Nothing
in the project imports this file. Run it with ``nice``; timings are the fastest of ``--repeat``
runs on the process's CPU clock.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from autopilot import params as P  # noqa: E402
from autopilot.core import ekf_params  # noqa: E402
from autopilot.estimation import ekf as E  # noqa: E402
from simulator import plant  # noqa: E402

try:
    import numba
    from numba import njit
except ImportError:  # pragma: no cover - the study needs it
    sys.exit("numba_probe: numba is not installed (pip install numba into a scratch environment)")


# ------------------------------------------------------------------ RK4: plant.rk4_step's arithmetic
@njit(cache=False)
def rk4_nb(x, z, th, xd, zd, thd, TL, TR, Tc_L, Tc_R, F_W, M_W, inv_m, inv_I, hl, pm, cd, g, it, wx, wz, h):
    sin, cos = math.sin, math.cos
    hh = 0.5 * h
    sn = sin(th); vx = xd - wx; vz = zd - wz; F = TL + TR + F_W
    a1 = (-F * sn - cd * abs(vx) * vx) * inv_m
    b1 = (F * cos(th) - cd * abs(vz) * vz) * inv_m - g
    c1 = (pm * sn + (TL - TR) * hl + M_W) * inv_I
    l1 = (Tc_L - TL) * it; r1 = (Tc_R - TR) * it
    th2 = th + hh * thd; xd2 = xd + hh * a1; zd2 = zd + hh * b1; thd2 = thd + hh * c1
    TL2 = TL + hh * l1; TR2 = TR + hh * r1
    sn = sin(th2); vx = xd2 - wx; vz = zd2 - wz; F = TL2 + TR2 + F_W
    a2 = (-F * sn - cd * abs(vx) * vx) * inv_m
    b2 = (F * cos(th2) - cd * abs(vz) * vz) * inv_m - g
    c2 = (pm * sn + (TL2 - TR2) * hl + M_W) * inv_I
    l2 = (Tc_L - TL2) * it; r2 = (Tc_R - TR2) * it
    th3 = th + hh * thd2; xd3 = xd + hh * a2; zd3 = zd + hh * b2; thd3 = thd + hh * c2
    TL3 = TL + hh * l2; TR3 = TR + hh * r2
    sn = sin(th3); vx = xd3 - wx; vz = zd3 - wz; F = TL3 + TR3 + F_W
    a3 = (-F * sn - cd * abs(vx) * vx) * inv_m
    b3 = (F * cos(th3) - cd * abs(vz) * vz) * inv_m - g
    c3 = (pm * sn + (TL3 - TR3) * hl + M_W) * inv_I
    l3 = (Tc_L - TL3) * it; r3 = (Tc_R - TR3) * it
    th4 = th + h * thd3; xd4 = xd + h * a3; zd4 = zd + h * b3; thd4 = thd + h * c3
    TL4 = TL + h * l3; TR4 = TR + h * r3
    sn = sin(th4); vx = xd4 - wx; vz = zd4 - wz; F = TL4 + TR4 + F_W
    a4 = (-F * sn - cd * abs(vx) * vx) * inv_m
    b4 = (F * cos(th4) - cd * abs(vz) * vz) * inv_m - g
    c4 = (pm * sn + (TL4 - TR4) * hl + M_W) * inv_I
    l4 = (Tc_L - TL4) * it; r4 = (Tc_R - TR4) * it
    h6 = h / 6.0
    return (x + h6 * (xd + 2.0 * xd2 + 2.0 * xd3 + xd4),
            z + h6 * (zd + 2.0 * zd2 + 2.0 * zd3 + zd4),
            th + h6 * (thd + 2.0 * thd2 + 2.0 * thd3 + thd4),
            xd + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
            zd + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4),
            thd + h6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4),
            TL + h6 * (l1 + 2.0 * l2 + 2.0 * l3 + l4),
            TR + h6 * (r1 + 2.0 * r2 + 2.0 * r3 + r4))


@njit(cache=False)
def step_frame_nb(s, Tc_L, Tc_R, F_W, M_W, inv_m, inv_I, hl, pm, cd, g, it, wx, wz, h, n, ground):
    """plant.step_frame: n RK4 steps with the ground check, the state as a tuple of 8 floats."""
    impact_max = 0.0
    for _ in range(n):
        s = rk4_nb(s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], Tc_L, Tc_R, F_W, M_W,
                   inv_m, inv_I, hl, pm, cd, g, it, wx, wz, h)
        if ground and s[1] <= 0.0:
            if not (s[1] > 0.0 or (s[1] == 0.0 and s[4] > 0.0)):
                impact = -s[4] if s[4] < 0.0 else 0.0
                s = (s[0], 0.0, 0.0, 0.0, 0.0, 0.0, s[6], s[7])
                if impact > impact_max:
                    impact_max = impact
    return s, impact_max


# ------------------------------------------------------------------ EKF predict
@njit(cache=False)
def _propagate_nb(x, F, w_in, ax_in, az_in, dt, g, two_pi):
    px, pz, th, vx, vz, bg, bax, baz = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7]
    w = w_in - bg
    fx = ax_in - bax
    fz = az_in - baz
    hdt = 0.5 * dt
    thm = th + w * hdt
    c = math.cos(thm)
    s = math.sin(thm)
    ax = fx * c + fz * s
    az_g = fx * s - fz * c
    az = az_g - g
    hdt2 = hdt * dt
    th_new = th + w * dt
    if th_new > math.pi:
        th_new -= two_pi
    elif th_new < -math.pi:
        th_new += two_pi
    x[0] = px + vx * dt + ax * hdt2
    x[1] = pz + vz * dt + az * hdt2
    x[2] = th_new
    x[3] = vx + ax * dt
    x[4] = vz + az * dt
    dax_th = -az_g
    daz_th = ax
    dax_bg = -dax_th * hdt
    daz_bg = -daz_th * hdt
    # E._F_ENTRIES' order: (IX,IXD) (IZ,IZD) (ITH,IBG) (IXD,ITH..IBAZ) (IZD,..) (IX,..) (IZ,..)
    F[0, 3] = dt; F[1, 4] = dt; F[2, 5] = -dt
    F[3, 2] = dax_th * dt; F[3, 5] = dax_bg * dt; F[3, 6] = -c * dt; F[3, 7] = -s * dt
    F[4, 2] = daz_th * dt; F[4, 5] = daz_bg * dt; F[4, 6] = -s * dt; F[4, 7] = c * dt
    F[0, 2] = dax_th * hdt2; F[0, 5] = dax_bg * hdt2; F[0, 6] = -c * hdt2; F[0, 7] = -s * hdt2
    F[1, 2] = daz_th * hdt2; F[1, 5] = daz_bg * hdt2; F[1, 6] = -s * hdt2; F[1, 7] = c * hdt2


@njit(cache=False)
def predict_dot_nb(x, F, P, Q, w, ax, az, dt, g, two_pi):
    """propagate_inplace, then P = F P F' + Q with np.dot (BLAS, as numpy)."""
    _propagate_nb(x, F, w, ax, az, dt, g, two_pi)
    return np.dot(np.dot(F, P), F.T) + Q


@njit(cache=False)
def predict_loops_nb(x, F, P, Q, w, ax, az, dt, g, two_pi):
    """propagate_inplace, then P = F P F' + Q as loops (rows 0, 1, 3, 4 of F are not the identity's;
    the rest are): another order of sums, so other bits."""
    _propagate_nb(x, F, w, ax, az, dt, g, two_pi)
    n = 8
    A = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                f = F[i, k]
                if f != 0.0:
                    acc += f * P[k, j]
            A[i, j] = acc
    out = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                f = F[j, k]
                if f != 0.0:
                    acc += A[i, k] * f
            out[i, j] = acc + Q[i, j]
    return out


# ------------------------------------------------------------------ timing
def _best(fn, calls: int, repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.process_time()
        fn(calls)
        best = min(best, time.process_time() - t0)
    return best / calls * 1e6       # us a call


def rk4_figures(calls: int, repeat: int) -> dict:
    d = plant.derive(plant.PlantParams(0.5, 3.0, 2.0, 0.4, 1.0, 1.57, 0.05, 80.0, 9.81), 0.3, 0.0)
    s0 = (0.0, 10.0, 0.05, 1.0, 0.2, 0.0, 24.5, 24.5)
    k = (d.inv_mass, d.inv_I, d.half_l, d.payload_moment, d.c_d, d.g, d.inv_tau, d.wind_x, d.wind_z)
    h = 0.001

    def py(n):
        s = s0
        for _ in range(n):
            s = plant.rk4_step(s, 24.6, 24.4, 1.0, 0.1, d, h)
        return s

    def nb(n):
        s = s0
        for _ in range(n):
            s = rk4_nb(*s, 24.6, 24.4, 1.0, 0.1, *k, h)
        return s

    def py_frame(n):
        s = s0
        for _ in range(n):
            s, _ = plant.step_frame(s, 24.6, 24.4, 1.0, 0.1, d, h, 4, True)
        return s

    def nb_frame(n):
        s = s0
        for _ in range(n):
            s, _ = step_frame_nb(s, 24.6, 24.4, 1.0, 0.1, *k, h, 4, True)
        return s

    nb(1), nb_frame(1)                       # compile
    same = [a.hex() for a in py(100_000)] == [a.hex() for a in nb(100_000)]
    same_frame = [a.hex() for a in py_frame(25_000)] == [a.hex() for a in nb_frame(25_000)]
    return {"py": _best(py, calls, repeat), "nb": _best(nb, calls, repeat),
            "py_frame": _best(py_frame, calls // 4, repeat), "nb_frame": _best(nb_frame, calls // 4, repeat),
            "same": same, "same_frame": same_frame}


def _ekf():
    e = E.PlanarEkf(ekf_params(P.ParamStore()))
    e.initialise(0.0, [0.0, 1.0, 0.01, 0.1, 0.0, 0.0, 0.0, 0.0], e.initial_covariance())
    e.predict_imu(0.0, 0.0, 0.0, -9.81)
    return e


def ekf_figures(calls: int, repeat: int) -> dict:
    imu = (np.random.default_rng(0).standard_normal((calls, 3)) * (0.01, 0.1, 0.1) + (0.0, 0.0, -9.81)).tolist()
    dt, g, two_pi = 0.004, 9.81, 2.0 * math.pi

    def whole(n):                         # today's predict_imu, all of it (checks, history, averages)
        e = _ekf()
        for i in range(n):
            w, ax, az = imu[i]
            e.predict_imu((i + 1) * dt, w, ax, az)
        return e

    def core_py(n):                       # the part a kernel would replace
        e = _ekf()
        kf = e._kf
        kf.Q = E.process_noise(e.params, dt)
        for i in range(n):
            w, ax, az = imu[i]
            E.propagate_inplace(kf.x, kf.F, w, ax, az, dt, g)
            F = kf.F
            kf.P = np.dot(F, kf.P).dot(F.T) + kf.Q
        return kf

    def core_nb(kernel):
        def run(n):
            e = _ekf()
            kf = e._kf
            kf.Q = E.process_noise(e.params, dt)
            for i in range(n):
                w, ax, az = imu[i]
                kf.P = kernel(kf.x, kf.F, kf.P, kf.Q, w, ax, az, dt, g, two_pi)
            return kf
        return run

    dot_run, loop_run = core_nb(predict_dot_nb), core_nb(predict_loops_nb)
    dot_run(1), loop_run(1)               # compile
    n_bits = min(calls, 10_000)
    ref = core_py(n_bits)
    out = {"whole": _best(whole, calls, repeat), "core_py": _best(core_py, calls, repeat),
           "dot": _best(dot_run, calls, repeat), "loops": _best(loop_run, calls, repeat)}
    for name, run in (("dot", dot_run), ("loops", loop_run)):
        kf = run(n_bits)
        out[name + "_same_x"] = kf.x.tobytes() == ref.x.tobytes()
        out[name + "_same_P"] = kf.P.tobytes() == ref.P.tobytes()
        out[name + "_rel_P"] = float(np.max(np.abs(kf.P - ref.P)) / np.max(np.abs(ref.P)))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--frame-us", type=float, default=None,
                    help="today's CPU time per frame (us), to size the frame with the kernels")
    a = ap.parse_args(argv)
    print(f"numba {numba.__version__}, numpy {np.__version__}; {a.calls} calls, fastest of {a.repeat}")
    r = rk4_figures(a.calls, a.repeat)
    print(f"RK4 step: Python {r['py']:.2f} us, numba {r['nb']:.2f} us a call ({r['py'] / r['nb']:.1f}x); "
          f"the same bits after 100,000 steps: {r['same']}")
    print(f"a frame's 4 RK4 steps with the ground check (step_frame): Python {r['py_frame']:.2f} us, "
          f"numba {r['nb_frame']:.2f} us ({r['py_frame'] / r['nb_frame']:.1f}x); the same bits: {r['same_frame']}")
    k = ekf_figures(a.calls, a.repeat)
    print(f"EKF predict_imu today, all of it: {k['whole']:.2f} us a call; of it the state step and "
          f"F P F' + Q: {k['core_py']:.2f} us")
    for name, label in (("dot", "numba, np.dot inside"), ("loops", "numba, loops over F's entries")):
        print(f"  {label}: {k[name]:.2f} us ({k['core_py'] / k[name]:.1f}x); the same bits after 10,000 "
              f"predictions: x {k[name + '_same_x']}, P {k[name + '_same_P']} (largest difference in P "
              f"{k[name + '_rel_P']:.1e} of its largest entry)")
    saved_sim = r["py_frame"] - r["nb_frame"]
    best_ekf = min(k["dot"], k["loops"])
    saved_ekf = k["core_py"] - best_ekf
    print(f"saved a frame: simulator physics {saved_sim:.1f} us, EKF predict {saved_ekf:.1f} us "
          f"(the faster kernel), {saved_sim + saved_ekf:.1f} us in all (alone, unloaded per call)")
    if a.frame_us:
        f = a.frame_us - saved_sim - saved_ekf
        print(f"a frame of {a.frame_us:.0f} us would come to {f:.0f} us: {1e6 / 250.0 / f:.1f}x real time per "
              f"CPU second against {1e6 / 250.0 / a.frame_us:.1f}x (target 60x: 67 us)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
