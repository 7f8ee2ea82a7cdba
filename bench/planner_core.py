"""The planner core alone: time to the first plan and cost against iterations and CPU time, on an
open map, on one with a wall and a gap, and
among circles (double integrator, the default parameters).

    .venv/bin/python bench/planner_core.py                 # 2 s per map
    .venv/bin/python bench/planner_core.py --seconds 60    # the long run the 2 s cost is held against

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
