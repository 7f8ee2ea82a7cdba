"""What the compiled kernels (``tandem_common.jit``) save a call, against the same code as Python.

    python bench/kernels.py [--calls 50000] [--repeat 5]

Times, per call, each public entry of the kernels in two processes, one with ``TANDEM_JIT=0``
(the Python) and one compiled (numba; the cache warm after the first run):

- the simulator's frame (``simulator.plant.step_frame``: 4 RK4 steps at 1000 Hz physics with the
  ground check);
- the EKF's prediction, all of it (``PlanarEkf.predict_imu``) and its kernel alone
  (``ekf.predict_step``: the state step, ``P = F P F' + Q``, the guards);
- the sliding law's tick (``SlidingController.step``, paper-appendix-robust's options:
  integral surfaces, projection, balanced ``k_th``, the tilt bound with ``f_align``).

Also the compiled process's start: the CPU time of its first calls (numba's import, and loading
the cache or compiling). Timings are the fastest of ``--repeat`` runs on the process's CPU clock;
run it with ``nice``. The kernels' bits are tests/unit/test_jit.py's business, not this file's.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _best(fn, calls: int, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        fn(calls)
        best = min(best, time.process_time() - t0)
    return best / calls * 1e6       # us a call


def measure(calls: int, repeat: int) -> dict:
    """This process's figures (us a call), with the kernels as ``TANDEM_JIT`` says."""
    sys.path.insert(0, str(ROOT))
    from autopilot import params as P
    from autopilot.control import sliding as S
    from autopilot.control.interface import Reference, VehicleState
    from autopilot.core import ekf_params
    from autopilot.estimation import ekf as E
    from simulator import plant
    from tandem_common import jit

    d = plant.derive(plant.PlantParams(0.5, 3.0, 2.0, 0.4, 1.0, 1.57, 0.05, 80.0, 9.81), 0.3, 0.0)
    s0 = (0.0, 10.0, 0.05, 1.0, 0.2, 0.0, 24.5, 24.5)
    e = E.PlanarEkf(ekf_params(P.ParamStore()))
    e.initialise(0.0, [0.0, 1.0, 0.01, 0.1, 0.0, 0.0, 0.0, 0.0], e.initial_covariance())
    ctl = S.SlidingController()
    p = S.SlidingParams(integral=True, projection=True, k_th_balanced=True, u1_min=20.0, f_align=True)
    st = ctl.init_state(p)
    vs, ref = VehicleState(0.1, 5.0, 0.01, 0.2, 0.1, 0.0), Reference(0.0, 0.0, 0.0, 5.0, 0.0, 0.0)

    t0 = time.process_time()                 # the first calls: numba's import, the cache or a compile
    plant.step_frame(s0, 24.6, 24.4, 1.0, 0.1, d, 0.001, 4, True)
    e.predict_imu(0.004, 0.0, 0.0, -9.81)
    st = ctl.step(st, vs, ref, p, 0.004)[1]
    first_s = time.process_time() - t0

    def frame(n):
        s = s0
        for _ in range(n):
            s, _ = plant.step_frame(s, 24.6, 24.4, 1.0, 0.1, d, 0.001, 4, True)

    def predict(n):
        t = e.t_s
        for i in range(n):
            e.predict_imu(t + (i + 1) * 0.004, 0.001, 0.01, -9.81)

    kf = e._kf

    def predict_kernel(n):
        x, F, Pm, Q, env = kf.x.copy(), kf.F.copy(), kf.P.copy(), kf.Q, e._envelope
        for _ in range(n):
            Pm, _ = E.predict_step(x, F, Pm, Q, 0.001, 0.01, -9.81, 0.004, 9.81, env)

    def law(n):
        for _ in range(n):
            ctl.step(st, vs, ref, p, 0.004)

    out = {"enabled": jit.ENABLED, "first_s": first_s}
    for name, fn in (("step_frame", frame), ("predict_imu", predict),
                     ("predict_step", predict_kernel), ("sliding step", law)):
        out[name] = _best(fn, calls, repeat)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=50_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--measure", action="store_true", help=argparse.SUPPRESS)   # the child's part
    a = ap.parse_args(argv)
    if a.measure:
        print(json.dumps(measure(a.calls, a.repeat)))
        return 0
    runs = {}
    for label, flag in (("Python", "0"), ("compiled", "1")):
        r = subprocess.run([sys.executable, __file__, "--measure", "--calls", str(a.calls), "--repeat", str(a.repeat)],
                           env=dict(os.environ, TANDEM_JIT=flag), capture_output=True, text=True, check=True)
        runs[label] = json.loads(r.stdout.strip().splitlines()[-1])
    py, nb = runs["Python"], runs["compiled"]
    if not nb["enabled"]:
        print("kernels: numba is not installed: nothing compiled")
        return 1
    print(f"kernels, us a call (fastest of {a.repeat} x {a.calls:,}), Python against compiled:")
    for name in ("step_frame", "predict_imu", "predict_step", "sliding step"):
        print(f"  {name:22s} {py[name]:7.2f} {nb[name]:7.2f}   {py[name] / nb[name]:4.1f}x   {py[name] - nb[name]:+.2f} us")
    print(f"first calls of the compiled process (numba's import, its cache or a compile): {nb['first_s']:.2f} s of CPU")
    return 0


if __name__ == "__main__":
    sys.exit(main())
