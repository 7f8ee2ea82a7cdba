"""Controller speed: microseconds per ``step`` for each controller, on a fixed set of inputs.

    python bench/ctl_step.py [--ticks N] [--reps R] [--against REV]

The inputs are the ``N`` vehicle states and references of a closed-loop flight (250 Hz, a small
plant model, seeded noise) of each controller with the registry's default parameters, replayed
with the controller state threaded through.  The figure is the
median over ``R`` repetitions of the mean time per step.  ``--against REV`` also loads the control
package as it was at git revision ``REV`` (``git show``, no checkout) and times both side by side,
interleaved, and says whether the two give the same outputs bit for bit.
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import math
import random
import statistics
import subprocess
import sys
import time
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

NAMES = ("full", "nonadaptive", "linear", "pid", "lqr")
MODULES = ("interface", "command_filter", "mixer", "sliding", "pid", "lqr", "variants")
DT_S = 0.004


def load_revision(rev: str, pkg: str = "_ctl_ref") -> types.ModuleType:
    """``autopilot.control`` at ``rev`` as the package ``pkg`` (its ``variants`` module)."""
    package = types.ModuleType(pkg)
    package.__path__ = []
    sys.modules[pkg] = package
    for name in MODULES:
        src = subprocess.run(["git", "show", f"{rev}:autopilot/control/{name}.py"], cwd=ROOT,
                             capture_output=True, text=True)
        if src.returncode != 0:
            continue   # a module that did not exist yet
        spec = importlib.util.spec_from_loader(f"{pkg}.{name}", loader=None)
        mod = importlib.util.module_from_spec(spec)
        mod.__package__ = pkg
        sys.modules[spec.name] = mod
        exec(compile(src.stdout, f"{rev}:autopilot/control/{name}.py", "exec"), mod.__dict__)
        setattr(package, name, mod)
    return sys.modules[f"{pkg}.variants"]


def flight(ctl, params, iface, n: int, seed: int = 0) -> list:
    """``n`` (VehicleState, Reference) pairs of a closed-loop flight of ``ctl`` along a slow
    figure in the x-z plane (a small rigid-body model of eq. 2, nominal plant, Euler at 1 kHz,
    a little state noise): what the controller sees in flight."""
    rng = random.Random(seed)
    m, mp, lp, ct, cd, l, g = 3.0, 2.0, 0.4, 1.0, 1.57, 0.5, 9.81
    mt = m + mp
    I = m * l * l / 8.0 + mp * lp * lp
    x, z, th, xd, zd, thd = 0.0, 5.0, 0.0, 0.0, 0.0, 0.0
    TL = TR = 0.25 * mt * g
    st = ctl.init_state(params)
    out = []
    for k in range(n):
        t = k * DT_S
        w1, w2 = 0.5, 0.3
        ref = iface.Reference(3.0 * math.sin(w1 * t), 3.0 * w1 * math.cos(w1 * t),
                              -3.0 * w1 * w1 * math.sin(w1 * t), 5.0 + math.sin(w2 * t),
                              w2 * math.cos(w2 * t), -w2 * w2 * math.sin(w2 * t))
        vs = iface.VehicleState(x + rng.gauss(0, 0.01), z + rng.gauss(0, 0.01), th + rng.gauss(0, 0.002),
                                xd + rng.gauss(0, 0.02), zd + rng.gauss(0, 0.02), thd + rng.gauss(0, 0.01))
        out.append((vs, ref))
        o, st = ctl.step(st, vs, ref, params, DT_S)
        TL, TR = o.T_L_d_N, o.T_R_d_N
        F = ct * (TL + TR)
        M = ct * (TL - TR) * 0.5 * l
        for _ in range(4):
            h = DT_S / 4
            xdd = (-F * math.sin(th) - cd * abs(xd) * xd) / mt
            zdd = (F * math.cos(th) - cd * abs(zd) * zd) / mt - g
            thdd = (M + mp * lp * g * math.sin(th)) / I
            x, z, th = x + h * xd, z + h * zd, th + h * thd
            xd, zd, thd = xd + h * xdd, zd + h * zdd, thd + h * thdd
    return out


def registry_params(name: str, ctl):
    """The controller's parameters as the autopilot builds them from the registry's defaults."""
    from autopilot import params as P
    from autopilot.control import registry
    return registry.controller_params(name, ctl, P.ParamStore())


def as_class(p, cls):
    """``p``'s init fields given to ``cls`` (the same params for the other revision's class)."""
    return cls(**{f.name: getattr(p, f.name) for f in dataclasses.fields(p) if f.init})


def run(ctl, params, data) -> list:
    st = ctl.init_state(params)
    outs = []
    for vs, ref in data:
        o, st = ctl.step(st, vs, ref, params, DT_S)
        outs.append(o)
    return outs


def time_once(ctl, params, data) -> float:
    """Mean microseconds per step over ``data``."""
    step = ctl.step
    st = ctl.init_state(params)
    t0 = time.perf_counter_ns()
    for vs, ref in data:
        _, st = step(st, vs, ref, params, DT_S)
    return (time.perf_counter_ns() - t0) / 1e3 / len(data)


def same(a: list, b: list) -> bool:
    def key(o):
        return repr(tuple(getattr(o, f) for f in type(o).__slots__))
    return all(key(x) == key(y) for x, y in zip(a, b))


# (helper, call as the step makes it, the same computation written inline)
CALLS = (
    ("boundary_layer", "q, sd = boundary_layer(s, Phi)",
     "q = s / Phi\nq = 1.0 if q > 1.0 else (-1.0 if q < -1.0 else q)\nsd = s - Phi * q"),
    ("outer_regressor", "(a, b), (c, d) = outer_regressor(zdd_r, xdd_r, zd, xd, g, False)",
     "a = zdd_r + g\nb = abs(zd) * zd\nc = xdd_r\nd = abs(xd) * xd"),
    ("inner_regressor", "a, b = inner_regressor(thdd_r, th, False)", "a = thdd_r\nb = _sin(th)"),
    ("filter_step", "y0, yd0, ydd, y1, yd1 = filter_step(y, yd, u, wn, dt)",
     "e = y - u\nif e > _PI or e <= -_PI: e = wrap_pi(e)\nB = yd + wn * e\nE = _exp(-wn * dt)\n"
     "e1 = (e + B * dt) * E\ny1 = wrap_pi(y + (e1 - e))\nyd1 = (yd - wn * B * dt) * E\n"
     "ydd = (yd1 - yd) / dt if dt > 0.0 else -wn * wn * e - 2.0 * wn * yd"),
    ("mix", "TL, TR = mix(F, M, l)", "half = 0.5 * F\ndm = M / l\nTL = half + dm\nTR = half - dm"),
    ("clamp_thrusts", "TL1, TR1, sd = clamp_thrusts(TL, TR, Tmax)",
     "sd = False\nTL1 = TL\nTR1 = TR\nif TL1 < 0.0: TL1 = 0.0; sd = True\n"
     "elif TL1 > Tmax: TL1 = Tmax; sd = True\nif TR1 < 0.0: TR1 = 0.0; sd = True\n"
     "elif TR1 > Tmax: TR1 = Tmax; sd = True"),
)
# how often SlidingController.step calls each (boundary_layer: s_z, s_x and inner_law's s_th;
# inner_regressor: inner_law and the adaptation)
PER_STEP = {"boundary_layer": 3, "outer_regressor": 1, "inner_regressor": 2, "filter_step": 1,
            "mix": 1, "clamp_thrusts": 1}
CALL_SETUP = """
import math
from autopilot.control.sliding import boundary_layer, outer_regressor, inner_regressor
from autopilot.control.command_filter import filter_step, wrap_pi
from autopilot.control.mixer import mix, clamp_thrusts
_sin, _exp, _PI = math.sin, math.exp, math.pi
s, Phi, zdd_r, xdd_r, zd, xd, g, thdd_r, th = 0.7, 0.4, 0.3, -0.2, 0.5, -1.1, 9.81, 0.4, 0.05
y, yd, u, wn, dt, F, M, l, TL, TR, Tmax = 0.05, 0.1, 0.07, 8.0, 0.004, 49.0, 0.3, 0.5, 25.1, 23.9, 80.0
"""


def call_costs(reps: int, number: int = 20000) -> dict:
    """Per helper: (us per call, us for the same lines inline), medians of ``reps``."""
    import timeit
    out = {}
    for name, call, inline in CALLS:
        tc, ti = [], []
        for _ in range(reps):
            tc.append(timeit.timeit(call, CALL_SETUP, number=number) / number * 1e6)
            ti.append(timeit.timeit(inline, CALL_SETUP, number=number) / number * 1e6)
        out[name] = (statistics.median(tc), statistics.median(ti))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=5000)
    ap.add_argument("--reps", type=int, default=9)
    ap.add_argument("--against", metavar="REV", help="also time the control package at this git revision")
    args = ap.parse_args(argv)

    from autopilot.control import interface as iface
    from autopilot.control.variants import make_controller
    sides = {"now": (make_controller, iface)}
    if args.against:
        ref_variants = load_revision(args.against)
        sides[args.against] = (ref_variants.make_controller, sys.modules["_ctl_ref.interface"])

    print(f"us per controller step, median of {args.reps} x {args.ticks} ticks")
    header = f"{'controller':<12}" + "".join(f"{s:>12}" for s in sides)
    if args.against:
        header += f"{'change':>9}  outputs"
    print(header)
    steps = {}
    for name in NAMES:
        ctl = make_controller(name)
        p = registry_params(name, ctl)
        data = flight(ctl, p, iface, args.ticks)
        built = {"now": (ctl, p, data)}
        if args.against:
            old = sides[args.against][0](name)
            built[args.against] = (old, as_class(p, type(old.default_params())), data)
        times = {side: [] for side in sides}
        for _ in range(args.reps):   # interleaved, so load changes hit both sides alike
            for side, (ctl, p, data) in built.items():
                times[side].append(time_once(ctl, p, data))
        med = {side: statistics.median(v) for side, v in times.items()}
        line = f"{name:<12}" + "".join(f"{med[s]:>12.2f}" for s in sides)
        if args.against:
            now, old = med["now"], med[args.against]
            outs = [run(*b) for b in built.values()]
            line += f"{100.0 * (now - old) / old:>+8.1f}%  {'SAME' if same(*outs) else 'DIFFER'}"
        print(line)
        steps[name] = med["now"]
    full_us = statistics.median(steps[n] for n in ("full", "nonadaptive", "linear"))
    print(f"\nhelper calls of the sliding step (median sliding step {full_us:.2f} us; a call's cost is"
          " its time less the same lines inline)")
    print(f"{'helper':<17}{'calls/step':>11}{'call us':>9}{'inline us':>10}{'cost us':>9}{'% of step':>10}")
    for name, (tc, ti) in call_costs(args.reps).items():
        n = PER_STEP[name]
        print(f"{name:<17}{n:>11}{tc:>9.3f}{ti:>10.3f}{tc - ti:>9.3f}{100.0 * n * (tc - ti) / full_us:>9.1f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
