"""The planner core alone: time to the first plan and cost against iterations and CPU time, on an
open map, on one with a wall and a gap, and
among circles (double integrator, the default parameters).

    .venv/bin/python bench/planner_core.py                 # 2 s per map
    .venv/bin/python bench/planner_core.py --seconds 60    # the long run the 2 s cost is held against
    .venv/bin/python bench/planner_core.py --iterations 3000   # mean CPU per iteration, the maps
                                                            # and the paper-main mission's legs

Times are the process's CPU time (``time.process_time``), so a busy machine slows the figures
less than wall time would; the planner itself counts only iterations.
"""
from __future__ import annotations

import argparse
import os
import time

# one BLAS thread: the planner's matrices are tiny, and threaded OpenBLAS on a busy machine makes
# each small expm/eigvals call many times slower (docs/planner.md)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from autopilot import params
from autopilot.planning.kinodynamic import LinearModel
from autopilot.planning.rrt_star import Planner
from autopilot.planning.world import Limits, World

BOX = [(0.0, 0.0), (40.0, 0.0), (40.0, 20.0), (0.0, 20.0)]


def maps(p):
    lim = Limits.from_params(p)
    kw = dict(boundary=BOX, margin_m=p["PLN_MARGIN_M"], arm_l_m=p["VEH_ARM_L"], limits=lim)
    return {
        "open": World(**kw),
        # a 2 m thick wall at x = 19..21 with a 3 m gap at z = 8..11
        "wall": World(polygons=[[(19, 0), (21, 0), (21, 8), (19, 8)], [(19, 11), (21, 11), (21, 20), (19, 20)]], **kw),
        # circles across the straight line
        "forest": World(circles=[(10, 5, 1.5), (16, 8, 2.0), (20, 3, 1.5), (26, 6, 2.0), (31, 4, 1.5), (14, 1.5, 1.0)], **kw),
    }


# the paper-main mission's legs as the autopilot plans them (take-off to 5 m, then the waypoints,
# each at rest; cruise 2 m/s, take-off climb 1 m/s; no inclusion boundary: the leg's box with the
# obstacles it meets, grown by 10 m, above the ground, lowered below a take-off's start)
PAPER_MAIN_CIRCLES = [(8.0, 5.0, 2.0), (22.0, 7.0, 2.5), (33.0, 1.5, 1.5)]
PAPER_MAIN_LEGS = [((0.0, 0.0), (0.0, 5.0), 2.0, 1.0), ((0.0, 5.0), (15.0, 8.0), 2.0, 3.0),
                   ((15.0, 8.0), (30.0, 4.0), 2.0, 3.0), ((30.0, 4.0), (40.0, 6.0), 2.0, 3.0)]


def paper_main_legs(p):
    out = []
    for n, ((x0, z0), (x1, z1), vmax, vzmax) in enumerate(PAPER_MAIN_LEGS):
        lim = Limits.from_vehicle(p["VEH_MASS"], p["VEH_PAY_MASS"], p["VEH_CT"], p["VEH_TMAX"], p["PLN_THR_MARGIN"],
                                  vmax, vzmax, p["PLN_PITCHMAX_RAD"], p["VEH_GRAVITY"])
        m = p["PLN_MARGIN_M"]
        ground = min(z0, z1) - m - 0.05 if min(z0, z1) < m + 0.05 else 0.0
        w = World(PAPER_MAIN_CIRCLES, (), None, ground, m, p["VEH_ARM_L"], lim)
        lo, hi = min(x0, x1) - 10.0, max(x0, x1) + 10.0
        zs = [z0, z1] + [cz + k * r for cx, cz, r in PAPER_MAIN_CIRCLES if lo <= cx <= hi for k in (-1, 1)]
        bounds = ((lo, hi), (max(min(zs) - 10.0, ground), max(zs) + 10.0))
        out.append((f"paper-main leg {n + 1}", w, (x0, z0), (x1, z1), bounds, n))
    return out


def per_iteration(model, p, iterations, **kw):
    """Mean CPU per iteration over the first ``iterations``, the maps and the paper-main legs."""
    runs = [(name, w, (2.0, 5.0), (38.0, 5.0), None, 0) for name, w in maps(p).items()] + paper_main_legs(p)
    for name, w, a, b, bounds, seed in runs:
        t0 = time.process_time()
        pl = Planner(model, w, model.state_from(*a), model.state_from(*b), seed=seed, bounds=bounds, **kw)
        t1 = time.process_time()
        pl.step(iterations)
        t = time.process_time() - t1
        it = pl.first_solution_iteration
        first = "none" if it is None else f"iteration {it}, cost {pl.cost_history[it - 1]:.3f}"
        note = " (optimal at once: no iteration works)" if pl.optimal and it == 1 else ""
        print(f"{name}: {t / iterations * 1e3:.3f} ms CPU per iteration{note} (set-up {(t1 - t0) * 1e3:.1f} ms), "
              f"{pl.nodes} nodes; first plan {first}; best {pl.best_cost:.3f}, lower bound {pl.lower_bound:.3f}")


def run(model, world, seed, seconds, chunk=10, marks=(0.05, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0, 60.0),
        **kw):
    p = Planner(model, world, model.state_from(2.0, 5.0), model.state_from(38.0, 5.0), seed=seed, **kw)
    t0 = time.process_time()
    first = None
    at = {}
    while True:
        p.step(chunk)
        t = time.process_time() - t0
        if first is None and p.best is not None:
            first = (t, p.first_solution_iteration, p.cost_history[p.first_solution_iteration - 1])
        for m in marks:
            if m <= seconds and m not in at and t >= m:
                at[m] = (p.iterations, p.best_cost)
        if t >= seconds or p.optimal:
            break
    return p, first, at


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--radius-scale", type=float, default=None)
    ap.add_argument("--goal-every", type=int, default=None)
    ap.add_argument("--no-kdtree", action="store_true", help="scan all nodes instead of the k-d tree")
    ap.add_argument("--maps", nargs="+", default=None)
    ap.add_argument("--iterations", type=int, default=None,
                    help="mean CPU per iteration over this many, the maps and the paper-main legs")
    a = ap.parse_args(argv)
    p = params.ParamStore().as_dict()
    model = LinearModel.double_integrator_2d(p["PLN_R"])
    kw = {}
    if a.radius_scale is not None:
        kw["radius_scale"] = a.radius_scale
    if a.goal_every is not None:
        kw["goal_every"] = a.goal_every
    if a.no_kdtree:
        kw["kdtree"] = False
    if a.iterations:
        per_iteration(model, p, a.iterations, **kw)
        return
    for name, world in maps(p).items():
        if a.maps and name not in a.maps:
            continue
        for seed in a.seeds:
            pl, first, at = run(model, world, seed, a.seconds, **kw)
            f = "none" if first is None else f"{first[0] * 1e3:.1f} ms CPU, iteration {first[1]}, cost {first[2]:.3f}"
            print(f"{name} seed {seed}: first plan {f}; lower bound {pl.lower_bound:.3f}")
            for m, (it, c) in sorted(at.items()):
                print(f"   {m:5.2f} s: iteration {it:6d}, best {c:.3f}")
            if pl.optimal:
                print(f"   optimal (the lower bound) after {pl.iterations} iterations")
            print(f"   {pl.iterations} iterations, {pl.nodes} nodes, {pl.stats}")
            h = pl.cost_history
            marks = [i for i in (10, 100, 300, 1000, 3000, 10000, 30000) if i <= len(h)]
            print("   by iteration: " + ", ".join(f"{i}: {h[i - 1]:.3f}" for i in marks))


if __name__ == "__main__":
    main()
