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
    from autopilot.core import controller_params
    return controller_params(name, ctl, P.ParamStore())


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
    return 0


if __name__ == "__main__":
    sys.exit(main())
