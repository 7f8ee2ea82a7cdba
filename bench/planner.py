"""Planner benchmark: our kinodynamic RRT* against OMPL on the same maps, scored by one judge.

    python bench/planner.py [--maps open,gap,slalom,corridor] [--planners ours,ompl-rrt,ompl-rrtstar]
                            [--seed 0] [--quick] [--long] [--json]

Per map and planner: the wall time to the first feasible plan, the best cost after 0.5 s, 2 s and
10 s of wall time (``--quick``: 0.1, 0.4 and 2 s), and the nodes in the tree at the end; with
``--long`` also our planner's best after 60 s (the target: "within 10 % of its 60 s best after
2 s"). ``--json`` prints one object per line (``map``, ``planner``, ``first_solution_s``,
``cost_0_5s``, ``cost_2s``, ``cost_10s``, ``nodes``, and more); without it, a Markdown table.
OMPL is the optional extra ``bench`` (``pip install -e .[bench]``); without it only ``ours`` runs.

The maps (``bench/planner_maps.py``) lie in the vertical plane, the ground at ``z = 0``; start
and goal at rest. Both sides plan the same dynamics, the 2-D double integrator (state
``[x, z, xd, zd]``, input the acceleration ``u = (xdd, zdd)``), under the same limits (those of
the planner's ``World``: clearance margin plus half the arm, speed per axis, pitch
``|atan2(xdd, zdd + g)|`` and thrust ``(m + m_p) |(xdd, zdd + g)|`` within ``[F_min, F_max]``),
for the same cost, eq. 11 ``integral (1 + u^T R u) dt`` with the planner's ``R``.

The judge. Whatever a planner returns is sampled at 1 ms as ``(x, z, xd, zd, xdd, zdd)``; the
judge checks every sample against the map's obstacles, box and ground (with the margin) and the
limits (a relative tolerance of 1e-6), measures how far the last sample is from the goal, and
integrates eq. 11 over the samples (trapezoids). Its cost is the one in the table, for every
planner; a plan it rejects is shown as ``infeasible`` and does not count.

The OMPL side, and why. The strongest fit for this problem in OMPL is the control-based SST
(``ompl.control.SST``, asymptotically near-optimal for kinodynamic systems) on the same ODE with
an objective that is eq. 11: OMPL 2's ``OptimizationObjective.controlCost(control, steps)`` can
be overridden from Python and SST adds it to every motion. But the PyPI wheels (ompl 2.0.0 and
2.0.1, the newest; the source of 2.0.2 too) bind ``SST`` (and ``PDST``) without a constructor, so
no SST can be made from Python. What is left, both run here:

- ``ompl-rrt``: control-based RRT (``ompl.control.RRT``, goal bias 0.05) on the same ODE, the
  exact discretisation of the double integrator under a constant input over each propagation step
  (0.05 s, 1 to 10 steps per motion). The input is sampled as specific thrust ``f`` in
  ``[F_min, F_max] / (m + m_p)`` and tilt ``phi`` in ``[-pitch_max, pitch_max]``,
  ``u = (f sin phi, f cos phi - g)``: exactly the set of accelerations that the thrust and pitch
  limits allow, no box inside it. Speed limits are state bounds. A state is valid when its
  clearance exceeds what the vehicle can move in half a step (``|v| dt/2 + a_max dt^2/8``), so
  nothing is skipped between checked states. RRT stops at its first solution and does not
  optimise, so it is run anytime by restarts (a fresh tree each time, the cheapest plan by its
  eq.-11 cost kept): the usual way to give a non-optimising planner a cost that falls with time.
  The goal is a region: within 0.5 (Euclidean in ``[x, z, xd, zd]``, metres and m/s) of the goal
  state; the judge reports how far the plan ends from it.
- ``ompl-rrtstar``: geometric RRT* (``ompl.geometric.RRTstar``, path length, asymptotically
  optimal) in ``(x, z)``, its motions checked exactly as whole segments (a Python
  ``MotionValidator``: distances from the segment to circles and polygon edges), 1 cm kept beyond
  the clearance for the timing's drift (below 1 mm: the timed trajectory follows the 10 cm points
  with a constant input between them). Each improved path is shortened and B-spline-smoothed by
  OMPL's ``PathSimplifier``, resampled every 10 cm and timed by us for the double integrator: a
  forward-backward pass (rest at both ends) with the acceleration, tangential and normal together,
  bounded by ``0.95 k rho``, ``rho`` the radius of the largest disc of accelerations that the
  thrust and pitch limits all allow (conservative), the speed by the limits per axis times ``s``;
  ``k`` from 1 down to 0.1 and ``s`` from 1 down to 0.65 (21 timings), the cheapest in eq. 11
  kept (the correction for a path planner that optimises length, not eq. 11: eq. 11 with
  ``R = 0.5`` wants gentle accelerations and less than the top speed). The post-processing counts in its wall time. It plans the geometry well and
  fast but knows nothing of the dynamics.

Nodes: ours, the tree's nodes (after pruning) at the last checkpoint; ``ompl-rrt``, the states of
all its trees summed over restarts; ``ompl-rrtstar``, the vertices of its tree. Our planner is
budgeted in iterations: it is stepped one iteration at a time until its first plan, then in
batches of 20, the clock read between them; a plan counts at a checkpoint when the batch (or, for
OMPL, the solve call and its post-processing) that made it ended by then; RRT*'s first solve stops
at its first solution, later ones run in slices of 0.05 s growing to 0.5 s. The judge's own
time is not counted for anyone. OMPL's callbacks (propagation, validity) are Python, as all of
our planner is; both run single-threaded.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from planner_maps import MAPS  # noqa: E402

PLANNERS = ("ours", "ompl-rrt", "ompl-rrtstar")
CHECKPOINTS_S = (0.5, 2.0, 10.0)
QUICK_CHECKPOINTS_S = (0.1, 0.4, 2.0)
LONG_S = 60.0
JUDGE_DT_S = 1e-3
LIMIT_TOL = 1e-6
GOAL_TOL = 0.5          # OMPL control goal region radius in [x, z, xd, zd]
PROP_STEP_S = 0.05      # OMPL control propagation step
ACCEL_SCALES = (1.0, 0.6, 0.4, 0.28, 0.2, 0.14, 0.1)   # geometric RRT*: the timings tried, k
SPEED_SCALES = (1.0, 0.8, 0.65)                         # and the speed limits scaled by these
RESAMPLE_M = 0.1        # geometric RRT*: point spacing of the path that is timed
RRTSTAR_SLACK_M = 0.01  # geometric RRT*: kept beyond the clearance, for its timing's (sub-mm) drift
OUR_BATCH = 20          # iterations per step() call of our planner


# ============================================================================================
# the envelope: the limits both planners obey, taken from the planner's World
# ============================================================================================

@dataclass(frozen=True)
class Envelope:
    clearance_m: float       # margin plus half the arm: kept from every obstacle and box side
    ground_margin_m: float   # kept above the ground (z = 0)
    v_max_mps: float         # |xd|
    vz_max_mps: float        # |zd|
    pitch_max_rad: float     # |atan2(xdd, zdd + g)|
    f_min_mps2: float        # F_min / (m + m_p)
    f_max_mps2: float        # F_max / (m + m_p)
    g_mps2: float
    r_weight: float          # R = r_weight I (eq. 11)

    @property
    def rho_mps2(self) -> float:
        """Radius of the largest disc of accelerations ``u`` about 0 inside the admissible set
        (specific thrust ``(u_x, u_z + g)`` of norm in ``[f_min, f_max]``, tilt <= pitch_max)."""
        g = self.g_mps2
        return min(self.f_max_mps2 - g, g - self.f_min_mps2, g * math.sin(self.pitch_max_rad))

    @property
    def a_max_mps2(self) -> float:
        """The largest ``|u|`` in the admissible set (a corner of the annular sector)."""
        g, th = self.g_mps2, self.pitch_max_rad
        return max(math.sqrt(f * f - 2.0 * f * g * math.cos(th) + g * g)
                   for f in (self.f_min_mps2, self.f_max_mps2))


def envelope(world, r_weight: float) -> Envelope:
    """The limits of the planner's ``World`` as the judge and OMPL read them."""
    return Envelope(**_world_limits(world), r_weight=float(r_weight))


# ============================================================================================
# geometry of a map (plain data), vectorised for the judge and scalar for OMPL's callbacks
# ============================================================================================

def _polygon_signed_distance(P: np.ndarray, poly) -> np.ndarray:
    """Distance from points ``P (n, 2)`` to the polygon's boundary, negative inside."""
    V = np.asarray(poly, float)
    W = np.roll(V, -1, axis=0)
    d = np.full(len(P), np.inf)
    inside = np.zeros(len(P), bool)
    for a, b in zip(V, W):
        e = b - a
        t = np.clip(((P - a) @ e) / (e @ e), 0.0, 1.0)
        q = a + t[:, None] * e
        d = np.minimum(d, np.hypot(*(P - q).T))
        crosses = (a[1] > P[:, 1]) != (b[1] > P[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            xi = a[0] + (P[:, 1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
        inside ^= crosses & (P[:, 0] < xi)
    return np.where(inside, -d, d)


def clearance(m: dict, env: Envelope, P: np.ndarray) -> np.ndarray:
    """How far points ``P (n, 2)`` are beyond what they must keep (>= 0 is clear): the
    envelope's clearance from every obstacle and box side, its ground margin above ``z = 0``."""
    P = np.atleast_2d(np.asarray(P, float))
    x0, x1, z0, z1 = m["bounds"]
    c = np.minimum.reduce([P[:, 0] - x0, x1 - P[:, 0], P[:, 1] - z0, z1 - P[:, 1]])
    for cx, cz, r in m["circles"]:
        c = np.minimum(c, np.hypot(P[:, 0] - cx, P[:, 1] - cz) - r)
    for poly in m["polygons"]:
        c = np.minimum(c, _polygon_signed_distance(P, poly))
    return np.minimum(c - env.clearance_m, P[:, 1] - env.ground_margin_m)


class ScalarClearance:
    """``clearance`` for one point in plain Python (OMPL calls it per state)."""

    def __init__(self, m: dict, env: Envelope):
        self.bounds = m["bounds"]
        self.circles = [tuple(map(float, c)) for c in m["circles"]]
        self.polys = [[tuple(map(float, v)) for v in poly] for poly in m["polygons"]]
        self.need = env.clearance_m
        self.ground = env.ground_margin_m

    def __call__(self, x: float, z: float) -> float:
        x0, x1, z0, z1 = self.bounds
        c = min(x - x0, x1 - x, z - z0, z1 - z)
        for cx, cz, r in self.circles:
            c = min(c, math.hypot(x - cx, z - cz) - r)
        for V in self.polys:
            d = math.inf
            inside = False
            n = len(V)
            for i in range(n):
                ax, az = V[i]
                bx, bz = V[(i + 1) % n]
                ex, ez = bx - ax, bz - az
                t = ((x - ax) * ex + (z - az) * ez) / (ex * ex + ez * ez)
                t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
                d = min(d, math.hypot(x - ax - t * ex, z - az - t * ez))
                if (az > z) != (bz > z) and x < ax + (z - az) * ex / ez:
                    inside = not inside
            c = min(c, -d if inside else d)
        return min(c - self.need, z - self.ground)

    def segment_clear(self, ax: float, az: float, bx: float, bz: float, slack: float) -> bool:
        """Whether the whole straight segment from ``a`` to ``b`` keeps ``slack`` beyond the
        clearance (exact: the box and the ground are convex, so both ends suffice for them;
        circles by the distance to the segment; polygons by the distance between the segment
        and each edge, zero where they cross)."""
        if min(self(ax, az), self(bx, bz)) < slack:
            return False
        need = self.need + slack
        for cx, cz, r in self.circles:
            if _point_segment(cx, cz, ax, az, bx, bz) < r + need:
                return False
        for V in self.polys:
            n = len(V)
            for i in range(n):
                px, pz = V[i]
                qx, qz = V[(i + 1) % n]
                if _segment_segment(ax, az, bx, bz, px, pz, qx, qz) < need:
                    return False
        return True


def _point_segment(px, pz, ax, az, bx, bz) -> float:
    ex, ez = bx - ax, bz - az
    L2 = ex * ex + ez * ez
    t = 0.0 if L2 == 0.0 else max(0.0, min(1.0, ((px - ax) * ex + (pz - az) * ez) / L2))
    return math.hypot(px - ax - t * ex, pz - az - t * ez)


def _segment_segment(ax, az, bx, bz, px, pz, qx, qz) -> float:
    def orient(ux, uz, vx, vz, wx, wz):
        return (vx - ux) * (wz - uz) - (vz - uz) * (wx - ux)
    d1 = orient(px, pz, qx, qz, ax, az)
    d2 = orient(px, pz, qx, qz, bx, bz)
    d3 = orient(ax, az, bx, bz, px, pz)
    d4 = orient(ax, az, bx, bz, qx, qz)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)):
        return 0.0
    return min(_point_segment(ax, az, px, pz, qx, qz), _point_segment(bx, bz, px, pz, qx, qz),
               _point_segment(px, pz, ax, az, bx, bz), _point_segment(qx, qz, ax, az, bx, bz))


# ============================================================================================
# the judge
# ============================================================================================

@dataclass
class Verdict:
    feasible: bool
    cost: float                  # eq. 11 over the samples
    duration_s: float
    min_clearance_m: float       # beyond the envelope's clearance (>= 0 when feasible)
    goal_error: float            # |last sample - goal| in [x, z, xd, zd]
    why: str = ""


def judge(m: dict, env: Envelope, t: np.ndarray, S: np.ndarray) -> Verdict:
    """Score a trajectory sampled at times ``t`` as rows ``(x, z, xd, zd, xdd, zdd)``."""
    t = np.asarray(t, float)
    S = np.asarray(S, float)
    x, z, xd, zd, ax, az = S.T
    why = []
    if not (np.all(np.isfinite(S)) and np.all(np.diff(t) > 0)):
        return Verdict(False, math.inf, float(t[-1] - t[0]), -math.inf, math.inf, "not finite")
    clr = clearance(m, env, S[:, :2])
    if clr.min() < -LIMIT_TOL:
        k = int(np.argmin(clr))
        why.append(f"obstacle at t={t[k]:.3f} s ({x[k]:.2f}, {z[k]:.2f}) by {-clr[k]:.3f} m")
    tol = 1.0 + LIMIT_TOL
    if np.abs(xd).max() > env.v_max_mps * tol:
        why.append(f"|xd| {np.abs(xd).max():.3f} > {env.v_max_mps} m/s")
    if np.abs(zd).max() > env.vz_max_mps * tol:
        why.append(f"|zd| {np.abs(zd).max():.3f} > {env.vz_max_mps} m/s")
    pitch = np.abs(np.arctan2(ax, az + env.g_mps2))
    if pitch.max() > env.pitch_max_rad * tol:
        why.append(f"pitch {pitch.max():.4f} > {env.pitch_max_rad} rad")
    f = np.hypot(ax, az + env.g_mps2)
    if f.max() > env.f_max_mps2 * tol or f.min() < env.f_min_mps2 / tol:
        why.append(f"thrust/(m+m_p) in [{f.min():.3f}, {f.max():.3f}], "
                   f"limits [{env.f_min_mps2:.3f}, {env.f_max_mps2:.3f}] m/s^2")
    integrand = 1.0 + env.r_weight * (ax * ax + az * az)
    cost = float(np.sum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(t)))
    goal = np.asarray(m["goal"], float)
    goal_error = float(np.linalg.norm(S[-1, :4] - goal))
    start_error = float(np.linalg.norm(S[0, :4] - np.asarray(m["start"], float)))
    if start_error > 1e-6:
        why.append(f"starts {start_error:.3g} from the start state")
    return Verdict(not why, cost, float(t[-1] - t[0]), float(clr.min()), goal_error, "; ".join(why))


def dense_times(duration_s: float, dt: float = JUDGE_DT_S) -> np.ndarray:
    n = max(2, int(math.ceil(duration_s / dt)) + 1)
    return np.linspace(0.0, duration_s, n)


def piecewise_constant(x0, us, durations, dt: float = JUDGE_DT_S):
    """Samples ``(t, rows)`` of the double integrator from ``x0 = (x, z, xd, zd)`` under the
    constant inputs ``us[i]`` held for ``durations[i]`` (exact, closed form); both ends of every
    piece are sampled (the input steps there)."""
    p = np.array(x0[:2], float)
    v = np.array(x0[2:4], float)
    ts, rows, t_off = [], [], 0.0
    for u, d in zip(us, durations):
        u = np.asarray(u, float)
        if d <= 0.0:
            continue
        n = max(2, int(math.ceil(d / dt)) + 1)
        tt = np.linspace(0.0, d, n)
        if ts:
            tt = tt[1:]    # the knot's first sample is already there (with the previous input)
            tt[0] = max(tt[0], 1e-9)
        P = p + np.outer(tt, v) + 0.5 * np.outer(tt * tt, u)
        Vv = v + np.outer(tt, u)
        ts.append(t_off + tt)
        rows.append(np.column_stack([P, Vv, np.broadcast_to(u, (len(tt), 2))]))
        p = p + v * d + 0.5 * u * d * d
        v = v + u * d
        t_off += d
    t = np.concatenate(ts)
    S = np.vstack(rows)
    # a knot appears once; make time strictly increasing for the judge
    keep = np.concatenate([[True], np.diff(t) > 0])
    return t[keep], S[keep]


def eq11_piecewise(us, durations, r_weight: float) -> float:
    """Eq. 11 of constant inputs ``us`` held for ``durations``, exactly."""
    U = np.asarray(us, float).reshape(-1, 2)
    return float(np.sum(np.asarray(durations, float) * (1.0 + r_weight * np.sum(U * U, axis=1))))


# ============================================================================================
# runs: each returns candidates (ready_s, cost_own, sampler) and the node count
# ============================================================================================

@dataclass
class Run:
    planner: str
    candidates: list = field(default_factory=list)   # (ready_s, own_cost, make_samples)
    nodes: int = 0
    node_trace: list = field(default_factory=list)   # (elapsed_s, nodes), ours only
    note: str = ""


class Clock:
    """Wall time that counts only what the planner does (the judge stops it)."""

    def __init__(self):
        self.spent = 0.0
        self._t0 = None

    def start(self):
        self._t0 = time.perf_counter()

    def stop(self) -> float:
        self.spent += time.perf_counter() - self._t0
        self._t0 = None
        return self.spent


def run_ours(m: dict, budget_s: float, seed: int) -> tuple[Run, Envelope]:
    model, world, planner = _our_planner(m, seed)
    env = envelope(world, _r_weight(model))
    run = Run("ours")
    clock = Clock()
    last = math.inf
    while clock.spent < budget_s:
        clock.start()
        planner.step(1 if planner.best is None else OUR_BATCH)   # the first plan timed finely
        ready = clock.stop()
        run.node_trace.append((ready, int(planner.nodes)))
        if planner.best_cost < last:
            last = planner.best_cost
            run.candidates.append((ready, float(last), _our_samples(planner.best)))
    run.nodes = int(planner.nodes)
    return run, env


_OMPL_SEEDED: list = []


def _ompl_seed(seed: int) -> None:
    """OMPL's random generators take one seed per process, before the first planner runs (its
    runs stop on wall time, so they repeat only roughly anyway)."""
    from ompl import util as ou
    ou.setLogLevel(ou.LOG_WARN)
    if not _OMPL_SEEDED:
        ou.RNG.setSeed(int(seed) + 1)
        _OMPL_SEEDED.append(seed)


def run_ompl_rrt(m: dict, env: Envelope, budget_s: float, seed: int) -> Run:
    from ompl import base as ob, control as oc
    _ompl_seed(seed)
    g = env.g_mps2
    space = ob.RealVectorStateSpace(4)
    b = ob.RealVectorBounds(4)
    x0, x1, z0, z1 = m["bounds"]
    for i, (lo, hi) in enumerate([(x0, x1), (z0, z1), (-env.v_max_mps, env.v_max_mps),
                                  (-env.vz_max_mps, env.vz_max_mps)]):
        b.setLow(i, lo)
        b.setHigh(i, hi)
    space.setBounds(b)
    cspace = oc.RealVectorControlSpace(space, 2)
    cb = ob.RealVectorBounds(2)
    cb.setLow(0, env.f_min_mps2)
    cb.setHigh(0, env.f_max_mps2)
    cb.setLow(1, -env.pitch_max_rad)
    cb.setHigh(1, env.pitch_max_rad)
    cspace.setBounds(cb)
    si = oc.SpaceInformation(space, cspace)
    free = ScalarClearance(m, env)
    dt = PROP_STEP_S
    a_slack = env.a_max_mps2 * dt * dt / 8.0
    vx_max, vz_max = env.v_max_mps, env.vz_max_mps

    def valid(s) -> bool:
        vx, vz = s[2], s[3]
        if abs(vx) > vx_max or abs(vz) > vz_max:
            return False
        return free(s[0], s[1]) >= math.hypot(vx, vz) * dt / 2.0 + a_slack

    def propagate(s, c, d, out):
        f, phi = c[0], c[1]
        ux, uz = f * math.sin(phi), f * math.cos(phi) - g
        out[0] = s[0] + s[2] * d + 0.5 * ux * d * d
        out[1] = s[1] + s[3] * d + 0.5 * uz * d * d
        out[2] = s[2] + ux * d
        out[3] = s[3] + uz * d

    si.setStateValidityChecker(valid)
    si.setStatePropagator(propagate)
    si.setPropagationStepSize(dt)
    si.setMinMaxControlDuration(1, 10)
    si.setup()
    start, goal = si.allocState(), si.allocState()
    for i in range(4):
        start[i] = float(m["start"][i])
        goal[i] = float(m["goal"][i])
    run = Run("ompl-rrt", note=f"goal region {GOAL_TOL}")
    clock = Clock()
    best_own = math.inf
    while clock.spent < budget_s:
        clock.start()
        pdef = ob.ProblemDefinition(si)
        pdef.setStartAndGoalStates(start, goal, GOAL_TOL)
        planner = oc.RRT(si)
        planner.setGoalBias(0.05)
        planner.setProblemDefinition(pdef)
        planner.setup()
        planner.solve(ob.timedPlannerTerminationCondition(max(budget_s - clock.spent, 1e-3)))
        data = ob.PlannerData(si)
        planner.getPlannerData(data)
        run.nodes += int(data.numVertices())
        item = None
        if pdef.hasExactSolution():
            path = pdef.getSolutionPath()
            us, ds = [], []
            for k in range(path.getControlCount()):
                c = path.getControl(k)
                f, phi = c[0], c[1]
                us.append((f * math.sin(phi), f * math.cos(phi) - g))
                ds.append(path.getControlDuration(k))
            own = eq11_piecewise(us, ds, env.r_weight)
            if own < best_own:
                best_own = own
                item = (own, us, ds)
        ready = clock.stop()
        if item is not None:
            own, us, ds = item
            x_start = tuple(m["start"])
            run.candidates.append((ready, own, lambda us=us, ds=ds: piecewise_constant(x_start, us, ds)))
    return run


def path_geometry(P: np.ndarray):
    """Segment lengths, unit tangents at the points and the curvature (turn angle per length)
    of a dense polyline ``P (n, 2)``."""
    d = np.diff(P, axis=0)
    ds = np.hypot(*d.T)
    keep = np.concatenate([[True], ds > 1e-9])
    P = P[keep]
    d = np.diff(P, axis=0)
    ds = np.hypot(*d.T)
    T = d / ds[:, None]                                   # segment tangents
    Tp = np.vstack([T[:1], T[:-1] + T[1:], T[-1:]])       # at the points: mean of the neighbours
    Tp /= np.hypot(*Tp.T)[:, None]
    kappa = np.zeros(len(Tp))
    cross = T[:-1, 0] * T[1:, 1] - T[:-1, 1] * T[1:, 0]
    dot = np.sum(T[:-1] * T[1:], axis=1)
    kappa[1:-1] = np.abs(np.arctan2(cross, dot)) / (0.5 * (ds[:-1] + ds[1:]))
    return ds, Tp, kappa


def time_parametrise(P: np.ndarray, env: Envelope, a_lim: float, geometry=None, speed_scale=1.0):
    """Rest-to-rest timing of the polyline ``P (n, 2)`` (dense, a few cm between points) for the
    double integrator: a forward-backward pass with the speed along the path bounded by the
    limits per axis (times ``speed_scale``) and by the curvature (``v^2 kappa <= a_lim``), the
    acceleration by ``a_lim`` (tangential and normal together). Returns the inputs and durations of the segments, constant
    input over each."""
    ds, Tp, kappa = geometry or path_geometry(P)
    with np.errstate(divide="ignore"):
        v_lim = np.minimum.reduce([
            np.where(kappa > 1e-12, np.sqrt(a_lim / np.maximum(kappa, 1e-12)), np.inf),
            speed_scale * env.v_max_mps / np.maximum(np.abs(Tp[:, 0]), 1e-12),
            speed_scale * env.vz_max_mps / np.maximum(np.abs(Tp[:, 1]), 1e-12),
        ])
    v_lim[0] = v_lim[-1] = 0.0
    v = v_lim.tolist()
    k = kappa.tolist()
    L = ds.tolist()
    a2 = a_lim * a_lim
    sqrt = math.sqrt
    for i in range(len(L)):                                 # forward
        w = v[i] * v[i]
        n = w * k[i]
        v[i + 1] = min(v[i + 1], sqrt(w + 2.0 * sqrt(max(a2 - n * n, 0.0)) * L[i]))
    for i in range(len(L) - 1, -1, -1):                     # backward
        w = v[i + 1] * v[i + 1]
        n = w * k[i + 1]
        v[i] = min(v[i], sqrt(w + 2.0 * sqrt(max(a2 - n * n, 0.0)) * L[i]))
    v = np.array(v)
    dt = 2.0 * ds / np.maximum(v[:-1] + v[1:], 1e-12)
    V = v[:, None] * Tp
    U = (V[1:] - V[:-1]) / dt[:, None]
    return U, dt


def run_ompl_rrtstar(m: dict, env: Envelope, budget_s: float, seed: int) -> Run:
    from ompl import base as ob, geometric as og
    _ompl_seed(seed)
    space = ob.RealVectorStateSpace(2)
    b = ob.RealVectorBounds(2)
    x0, x1, z0, z1 = m["bounds"]
    b.setLow(0, x0)
    b.setHigh(0, x1)
    b.setLow(1, z0)
    b.setHigh(1, z1)
    space.setBounds(b)
    si = ob.SpaceInformation(space)
    free = ScalarClearance(m, env)
    slack = RRTSTAR_SLACK_M

    class Segments(ob.MotionValidator):
        def checkMotion(self, s1, s2):
            return free.segment_clear(s1[0], s1[1], s2[0], s2[1], slack)

    si.setStateValidityChecker(lambda s: free(s[0], s[1]) >= slack)
    validator = Segments(si)       # held here for as long as the planner runs
    si.setMotionValidator(validator)
    si.setup()
    start, goal = si.allocState(), si.allocState()
    for i in range(2):
        start[i] = float(m["start"][i])
        goal[i] = float(m["goal"][i])
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(start, goal, 1e-6)
    pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    planner = og.RRTstar(si)
    planner.setProblemDefinition(pdef)
    planner.setup()
    simplifier = og.PathSimplifier(si)
    run = Run("ompl-rrtstar")
    clock = Clock()
    best_len = math.inf
    x_start = tuple(m["start"])
    slice_s = 0.05
    while clock.spent < budget_s:
        clock.start()
        ptc = ob.timedPlannerTerminationCondition(min(slice_s, max(budget_s - clock.spent, 1e-3)))
        if not pdef.hasExactSolution():    # the first plan: stop the moment there is one
            ptc = ob.plannerOrTerminationCondition(ptc, ob.exactSolnPlannerTerminationCondition(pdef))
        planner.solve(ptc)
        item = None
        if pdef.hasExactSolution():
            length = float(planner.bestCost().value())
            if length < best_len - 1e-9:
                best_len = length
                item = _smooth_and_time(pdef.getSolutionPath(), si, simplifier, env)
        ready = clock.stop()
        slice_s = min(slice_s * 1.5, 0.5)
        if item is not None:
            own, us, ds = item
            run.candidates.append((ready, own, lambda us=us, ds=ds: piecewise_constant(x_start, us, ds)))
    data = ob.PlannerData(si)
    planner.getPlannerData(data)
    run.nodes = int(data.numVertices())
    return run


def _smooth_and_time(path, si, simplifier, env: Envelope):
    from ompl import geometric as og
    copy = og.PathGeometric(si)
    for k in range(path.getStateCount()):
        copy.append(path.getState(k))
    simplifier.reduceVertices(copy)
    simplifier.smoothBSpline(copy, 3)
    pts = np.array([(copy.getState(k)[0], copy.getState(k)[1]) for k in range(copy.getStateCount())])
    # resample evenly along the polyline
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(3, int(math.ceil(s[-1] / RESAMPLE_M)) + 1)
    ss = np.linspace(0.0, s[-1], n)
    P = np.column_stack([np.interp(ss, s, pts[:, 0]), np.interp(ss, s, pts[:, 1])])
    geometry = path_geometry(P)
    best = None
    for k in ACCEL_SCALES:
        for sv in SPEED_SCALES:
            U, dt = time_parametrise(P, env, 0.95 * k * env.rho_mps2, geometry, sv)
            own = eq11_piecewise(U, dt, env.r_weight)
            if best is None or own < best[0]:
                best = (own, U, dt)
    return best


# ============================================================================================
# our planner (the planner library's API)
# ============================================================================================

def _params() -> dict:
    from autopilot.params import ParamStore
    return ParamStore().as_dict()


def _our_world(m: dict):
    """The planner's ``World`` of a map: its obstacles, the box as the inclusion boundary, the
    ground at 0, the margin and limits of the default parameters (``PLN_*``, ``VEH_*``)."""
    from autopilot.planning.world import Limits, World
    p = _params()
    x0, x1, z0, z1 = m["bounds"]
    box = [(x0, z0), (x1, z0), (x1, z1), (x0, z1)]
    return World(circles=m["circles"], polygons=m["polygons"], boundary=box, ground_z_m=0.0,
                 margin_m=p["PLN_MARGIN_M"], arm_l_m=p["VEH_ARM_L"], limits=Limits.from_params(p))


def _world_limits(world) -> dict:
    L = world.limits
    return {"clearance_m": world.clearance_m, "ground_margin_m": world.margin_m,
            "v_max_mps": L.v_max_mps, "vz_max_mps": L.vz_max_mps, "pitch_max_rad": L.pitch_max_rad,
            "f_min_mps2": L.f_min_n / L.mass_kg, "f_max_mps2": L.f_max_n / L.mass_kg, "g_mps2": L.g}


def _our_planner(m: dict, seed: int):
    from autopilot.planning.kinodynamic import LinearModel
    from autopilot.planning.rrt_star import Planner
    model = LinearModel.double_integrator_2d(_params()["PLN_R"])
    world = _our_world(m)
    planner = Planner(model, world, model.state_from(*m["start"]), model.state_from(*m["goal"]), seed)
    return model, world, planner


def _r_weight(model) -> float:
    return float(model.consts["r"])


def _our_samples(plan):
    def make():
        t = dense_times(plan.duration_s)
        rows = np.column_stack([np.asarray(a, float) for a in plan.sample(t)])
        return t, rows
    return make


# ============================================================================================
# scoring and output
# ============================================================================================

def score(m: dict, env: Envelope, run: Run, checkpoints, nodes_at: float | None = None) -> dict:
    """The judged figures of a run; ``nodes`` at ``nodes_at`` seconds where the run traced them
    (ours, which may run on to 60 s), else at its end."""
    nodes = run.nodes
    if run.node_trace and nodes_at is not None:
        nodes = max([n for t, n in run.node_trace if t <= nodes_at] or [1])
    out = {"planner": run.planner, "nodes": nodes}
    verdicts = {}

    def verdict(i):
        if i not in verdicts:
            t, S = run.candidates[i][2]()
            verdicts[i] = judge(m, env, t, S)
        return verdicts[i]

    first = next((i for i in range(len(run.candidates)) if verdict(i).feasible), None)
    out["first_solution_s"] = run.candidates[first][0] if first is not None else None
    if run.candidates and not verdict(0).feasible:
        out["first_rejected"] = verdict(0).why
    for cp in checkpoints:
        ready = [i for i, c in enumerate(run.candidates) if c[0] <= cp]
        key = _cost_key(cp)
        if not ready:
            out[key] = None
            continue
        i = min(ready, key=lambda j: run.candidates[j][1])
        v = verdict(i)
        out[key] = v.cost if v.feasible else "infeasible"
        if not v.feasible:
            out.setdefault("rejected", v.why)
        out["goal_error_" + key[5:]] = round(v.goal_error, 4)
    return out


def _cost_key(cp: float) -> str:
    names = {0.5: "0_5s", 2.0: "2s", 10.0: "10s", 60.0: "60s"}
    return "cost_" + names.get(cp, f"{cp:g}s".replace(".", "_"))


def fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, str):
        return v
    return f"{v:.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--maps", default=",".join(MAPS))
    ap.add_argument("--planners", default=",".join(PLANNERS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="checkpoints 0.1, 0.4, 2 s instead of 0.5, 2, 10 s")
    ap.add_argument("--long", action="store_true", help=f"also our planner's best after {LONG_S:g} s")
    ap.add_argument("--json", action="store_true", help="one JSON object per line")
    a = ap.parse_args(argv)
    maps = [s for s in a.maps.split(",") if s]
    planners = [s for s in a.planners.split(",") if s]
    bad = [s for s in maps if s not in MAPS] + [s for s in planners if s not in PLANNERS]
    if bad:
        ap.error(f"unknown map or planner {', '.join(bad)} (maps: {', '.join(MAPS)}; "
                 f"planners: {', '.join(PLANNERS)})")
    if any(p.startswith("ompl") for p in planners):
        try:
            import ompl  # noqa: F401
        except ImportError:
            ap.error("the OMPL planners need the 'bench' extra: pip install -e .[bench]")
    checkpoints = QUICK_CHECKPOINTS_S if a.quick else CHECKPOINTS_S
    rows = []
    for name in maps:
        m = MAPS[name]
        budget = checkpoints[-1]
        ours_budget = LONG_S if a.long else budget
        run, env = run_ours(m, ours_budget if "ours" in planners else 0.0, a.seed)
        for p in planners:
            if p == "ours":
                cps = tuple(checkpoints) + ((LONG_S,) if a.long else ())
                r = run
            elif p == "ompl-rrt":
                cps, r = checkpoints, run_ompl_rrt(m, env, budget, a.seed)
            else:
                cps, r = checkpoints, run_ompl_rrtstar(m, env, budget, a.seed)
            row = {"map": name, **score(m, env, r, cps, nodes_at=budget), "checkpoints_s": list(cps),
                   "seed": a.seed}
            if p == "ours" and a.long:
                row["nodes_60s"] = r.nodes
            rows.append(row)
            if a.json:
                print(json.dumps(row), flush=True)
    if not a.json:
        names = [_cost_key(c) for c in checkpoints]
        head = ["map", "planner", "first plan (s)"] + [f"cost @ {c:g} s" for c in checkpoints]
        if a.long:
            head.append(f"ours @ {LONG_S:g} s")
        head.append("nodes")
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
        for r in rows:
            cells = [r["map"], r["planner"], fmt(r["first_solution_s"])] + [fmt(r.get(k)) for k in names]
            if a.long:
                cells.append(fmt(r.get("cost_60s")))
            cells.append(str(r["nodes"]))
            print("| " + " | ".join(cells) + " |")
        notes = [f"- {r['map']}, {r['planner']}: the judge rejected {what}: {r[k]}"
                 for r in rows for k, what in (("first_rejected", "its first plan"),
                                               ("rejected", "a plan at a checkpoint")) if k in r]
        for line in ([""] + notes if notes else []) + targets(rows, checkpoints, a.long):
            print(line)
    return 0


def targets(rows, checkpoints, long: bool) -> list[str]:
    """The issue's targets for our planner: a first plan within 0.2 s on the open and gap maps;
    after 2 s within 10 % of its own best after 60 s (``--long``)."""
    out = []
    for r in rows:
        if r["planner"] != "ours":
            continue
        if r["map"] in ("open", "gap"):
            t = r["first_solution_s"]
            ok = t is not None and t <= 0.2
            out.append(f"- {r['map']}: ours, first plan {fmt(t)} s (target 0.2 s): {'met' if ok else 'MISSED'}")
        c2, c60 = r.get("cost_2s"), r.get("cost_60s")
        if long and isinstance(c2, float) and isinstance(c60, float):
            ex = 100.0 * (c2 / c60 - 1.0)
            out.append(f"- {r['map']}: ours after 2 s, {ex:.1f} % above its 60 s best (target 10 %): "
                       f"{'met' if ex <= 10.0 else 'MISSED'}")
    if out:
        out.insert(0, "")
    return out


if __name__ == "__main__":
    rc = main()
    if "ompl" in sys.modules:
        # OMPL's Python bindings keep our callbacks alive from C++, and nanobind lists them as
        # leaks at interpreter exit: leave without that noise once the output is flushed
        import os
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    sys.exit(rc)
