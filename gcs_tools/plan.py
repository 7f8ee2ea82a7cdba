"""``tandem plan``: the autopilot's mission planner without flying.

The scenario's mission and fence go the way ``tandem fly`` sends them (``scenario_plan``: MAVLink
items in the global frame, rounded as ``MISSION_ITEM_INT`` carries them), are read back as the vehicle reads them (``commander.mission``:
validated items in plane coordinates) and planned by the vehicle's own ``MissionPlan``
(``planning/mission_plan.py``) from home on the ground, leg by leg, ``PLN_ITER`` iterations a
leg (``--budget``), seed ``PLN_SEED`` (``--seed``). So this prints what the vehicle will fly.

This module and ``lockstep.py`` are the tools that run the autopilot's code in-process (the
layering test names them).
"""
from __future__ import annotations

import math
import time

import numpy as np

from autopilot import params as P
from autopilot.commander import mission as MI
from autopilot.planning.mission_plan import MissionPlan, check_mission, describe, fence_shapes
from autopilot.planning.world import World
from simulator import scenario as scn

from . import scenario_plan as SP
from .lockstep import wire_item

SAMPLE_HZ = 50.0


class PlanError(Exception):
    """A scenario that cannot be planned (exit code 2): a bad file, or a leg with no plan."""


def plan_scenario(scenario: str, budget: int | None = None, seed: int | None = None, sets=(), params=()) -> dict:
    """Plan ``scenario``'s mission among its fence: the figures of ``tandem plan --json``."""
    try:
        sc = scn.load(scenario, list(sets))
        gp = SP.from_scenario(sc, list(params))
    except (scn.ScenarioError, SP.ScenarioPlanError) as e:
        raise PlanError(str(e)) from None
    over = {**gp.boot_params, **gp.params}
    if budget is not None:
        over["PLN_ITER"] = budget
    if seed is not None:
        over["PLN_SEED"] = seed
    try:
        p = P.ParamStore(over)
    except P.ParamError as e:
        raise PlanError(f"{sc.path}: {e}") from None
    frame = SP.frame_of(sc, gp.boot_params)
    try:
        mission = MI.validate_list(MI.MISSION, [wire_item(k, it) for k, it in enumerate(gp.mission)], frame, p["NAV_XTRACK_TOL"])
        fence = MI.validate_list(MI.FENCE, [wire_item(k, it) for k, it in enumerate(gp.lists[SP.FENCE])], frame, p["NAV_XTRACK_TOL"])
    except MI.ItemError as e:
        raise PlanError(f"{sc.path}: {e}") from None
    if not mission:
        raise PlanError(f"{sc.path}: no [mission] to plan")
    why = MI.startable(mission, True) or check_mission(mission, 0, 0.0, 0.0, fence, p)
    if why:
        raise PlanError(f"{sc.path}: {why}")
    mp = MissionPlan.for_mission(mission, 0, 0.0, 0.0, fence, p)
    n = len(mp.legs)
    done_at, first = [None] * n, [None] * n
    t0 = time.perf_counter()
    while not mp.finished:      # a few iterations at a time, to time each leg's first solution
        mp.step(5)
        now = time.perf_counter() - t0
        for i, lp in enumerate(mp.legs):
            if lp.done and done_at[i] is None:
                done_at[i] = now
            if lp.planner is not None and first[i] is None and lp.planner.best is not None:
                first[i] = now
        for kind, k, lp in mp.events():
            if kind == "failed":
                raise PlanError(f"{sc.path}: {describe(lp.leg, k)}: {lp.error}")
    wall_s = time.perf_counter() - t0
    legs, samples, t_off = [], [], 0.0
    for i, lp in enumerate(mp.legs):
        pl, pr = lp.plan, lp.planner
        t = np.append(np.arange(0.0, pl.duration_s, 1.0 / SAMPLE_HZ), pl.duration_s)
        x, z, xd, zd, xdd, zdd = pl.sample(t)
        samples += [[round(t_off + float(a), 4), *(round(float(v), 5) for v in vals)]
                    for a, *vals in zip(t, x, z, xd, zd, xdd, zdd)]
        legs.append({"leg": i + 1, "seq": lp.leg.seq, "to": [lp.leg.x1_m, lp.leg.z1_m], "cost": pl.cost,
                     "duration_s": pl.duration_s, "iterations": pr.iterations, "nodes": pr.nodes,
                     "first_solution_iteration": pr.first_solution_iteration})
        t_off += pl.duration_s
    # a first feasible plan of the whole mission: each leg's time to its own first solution, summed
    # (the legs are planned one after another; a leg's clock starts when the previous leg's did end)
    began = [0.0] + done_at[:-1]
    first_total = sum(f - b for f, b in zip(first, began) if f is not None)
    a = np.array(samples)
    g = p["VEH_GRAVITY"]
    shapes = fence_shapes(fence)
    surfaces = World(shapes.circles, shapes.polygons, shapes.boundary, None, 0.0, 0.0)
    clear = surfaces.clearance(a[:, 1], a[:, 2])
    mass = p["VEH_MASS"] + p["VEH_PAY_MASS"]
    thrust = mass * np.hypot(a[:, 5], a[:, 6] + g)
    pitch = np.abs(np.arctan2(a[:, 5], a[:, 6] + g))
    return {"scenario": sc.name, "cost": sum(leg["cost"] for leg in legs),
            "duration_s": sum(leg["duration_s"] for leg in legs), "first_solution_s": first_total,
            "plan_wall_s": wall_s, "iterations": sum(leg["iterations"] for leg in legs),
            "nodes": sum(leg["nodes"] for leg in legs), "legs": legs,
            "min_clearance_m": float(clear.min()) if math.isfinite(clear.min()) else None,
            "max_thrust_n": float(thrust.max()), "max_pitch_rad": float(pitch.max()),
            "budget": int(p["PLN_ITER"]), "seed": int(p["PLN_SEED"]), "samples": samples}

