"""A mission flown through the kinodynamic planner: its legs, the fence as the planner's world,
a planner stepped a bounded number of iterations per control tick, and each planned leg as a
trajectory source (``sample(t) -> Reference``). Pure: no I/O, no wall clock.

Decisions (docs/planner.md, "In the autopilot"):

- The vehicle stops at every waypoint: a leg runs from one mission position at rest to the next
  at rest. The mission's semantics stay those of the minimum-jerk stepper (acceptance radius,
  hold time, take-off, land), the legs are independent (a change of one leg does not move the
  others) and a leg planned ahead is valid whatever the vehicle did before it.
- Legs are planned in order when the mission starts (and again when the fence changes), one
  planner at a time, ``PLN_ITER_TICK`` iterations per tick, each leg until ``PLN_ITER``
  iterations are spent (anytime: its best plan then is the leg's plan). A leg is flown only once
  its budget is spent; until then the vehicle holds where it is. The budget is counted in
  iterations, never in wall time, so a flight is the same whatever the machine's load.
- A leg's horizontal speed limit is the lesser of ``PLN_V_MAX_MPS`` and the cruise speed at that
  point of the mission (``NAV_CRUISE_SPEED`` or the mission's ``DO_CHANGE_SPEED``); a take-off
  leg's vertical limit is the lesser of ``PLN_VZ_MAX_MPS`` and ``NAV_TKO_SPEED``.
- A leg that starts on the ground (a take-off) lowers the ground of its world to just below its
  start, so the climb may begin there; the obstacles stay as they are.
- Replanning with the estimates (``PLN_REPLAN_EST``): ``MissionPlan.replan`` plans the legs not
  yet flown again with a ``PlanVehicle`` from the adaptive loops' estimates, within the same
  per-tick budget; each such leg keeps its old plan as its fallback, flown if the vehicle gets
  there before the new plan is ready (the replan of that leg is then dropped) or if the replan
  fails. Legs run from rest to rest, so a leg swapped before it starts never makes the reference
  jump; the leg being flown is not replanned. ``replan_change`` says when it is due.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from ..control.interface import Reference
from .kinodynamic import LinearModel, PolyConnection
from .rrt_star import Plan, Planner, PlanningError
from .world import Limits, World


# -- the fence as the planner's world -------------------------------------------------------------
@dataclass(frozen=True)
class FenceShapes:
    """The fence's shapes in plane coordinates: exclusion circles ``(x, z, r)`` and polygons
    (vertex lists), and the inclusion boundary (a circle or a polygon), if any."""
    circles: tuple = ()
    polygons: tuple = ()
    boundary: object = None


def fence_shapes(items) -> FenceShapes:
    """Group validated fence items (``commander.mission.Item``: consecutive polygon vertices with
    the same command form one polygon). More than one inclusion shape: the first is the boundary
    (a vehicle in the vertical plane has one flyable region)."""
    from ..commander import mission as MI     # (here: commander imports this module)
    circles, polygons, inclusions = [], [], []
    i = 0
    while i < len(items):
        it = items[i]
        cmd = it.raw.command
        if cmd in (MI.FENCE_CIRCLE_EX, MI.FENCE_CIRCLE_IN):
            c = (it.x_m, it.z_m, it.raw.params[0])
            (circles if cmd == MI.FENCE_CIRCLE_EX else inclusions).append(c)
            i += 1
            continue
        n = int(it.raw.params[0])
        poly = tuple((v.x_m, v.z_m) for v in items[i:i + n])
        (polygons if cmd == MI.FENCE_POLY_EX else inclusions).append(poly)
        i += n
    return FenceShapes(tuple(circles), tuple(polygons), inclusions[0] if inclusions else None)


# -- the vehicle a plan assumes -------------------------------------------------------------------
@dataclass(frozen=True)
class PlanVehicle:
    """What a plan assumes of the vehicle, in the adaptive loops' terms: ``a_out1 = (m+m_p)/c_t``
    and ``a_in = (I_yy/c_t, -m_p l_p g/c_t)``. ``estimated`` False: the nominal ``VEH_*``, which
    the planner reads as it always has (the same floats).

    The double integrator's plans depend on the vehicle only through the thrust limits
    ``F_min <= (m+m_p) |(xdd, zdd + g)| <= F_max`` with ``F = 2 c_t T_max (...)``: through the
    ratio ``(m+m_p)/c_t`` alone, which is ``a_out1``. So an estimated vehicle keeps ``VEH_CT`` and
    ``VEH_TMAX`` and takes the mass ``a_out1 VEH_CT``. The hover model (``PLN_MODEL`` 1) also
    takes ``I_yy = a_in1 VEH_CT`` and the payload's pitch term ``m_p l_p g/I_yy = -a_in2/a_in1``."""
    a_out1: float
    a_in: tuple = (math.nan, math.nan)
    estimated: bool = False

    @staticmethod
    def nominal(p) -> "PlanVehicle":
        m, mp, ct = p["VEH_MASS"], p["VEH_PAY_MASS"], p["VEH_CT"]
        I = m * p["VEH_ARM_L"] ** 2 / 8.0 + mp * p["VEH_PAY_ARM"] ** 2
        return PlanVehicle((m + mp) / ct, (I / ct, -mp * p["VEH_PAY_ARM"] * p["VEH_GRAVITY"] / ct))

    @staticmethod
    def from_estimate(a_out, a_in) -> "PlanVehicle":
        return PlanVehicle(float(a_out[0]), (float(a_in[0]), float(a_in[1])), True)

    def terms(self, model: int) -> tuple:
        """The numbers a plan of this model depends on."""
        return (self.a_out1,) if model == 0 else (self.a_out1, self.a_in[0], self.a_in[1])

    def usable(self, model: int) -> bool:
        """Finite, a positive mass (and inertia for the hover model)."""
        t = self.terms(model)
        return all(map(math.isfinite, t)) and t[0] > 0.0 and (model == 0 or t[1] > 0.0)

    def describe(self) -> str:
        return f"(m+m_p)/c_t = {self.a_out1:.2f} kg" + (" (estimated)" if self.estimated else " (nominal)")


def replan_change(used: PlanVehicle, est: PlanVehicle, tol: float, model: int) -> float | None:
    """The relative change of the estimate from the vehicle the plan used, when it is more than
    ``tol`` (``PLN_REPLAN_TOL``) in any number the model's plans depend on (``terms``); None when
    the estimate is within it or not usable."""
    if not est.usable(model):
        return None
    worst = 0.0
    for u, e in zip(used.terms(model), est.terms(model)):
        if abs(u) > 0.0:
            d = (e - u) / abs(u)
            if abs(d) > abs(worst):
                worst = d
    return worst if abs(worst) > tol else None


def model_from_params(p, vehicle: PlanVehicle | None = None) -> LinearModel:
    """``PLN_MODEL``: 0 the double integrator per axis (closed form), 1 the hover linearisation
    of eq. 3 with the nominal vehicle, or the estimated one (numerical ``tau*``)."""
    if int(p["PLN_MODEL"]) == 1:
        if vehicle is not None and vehicle.estimated:
            ct = p["VEH_CT"]
            return LinearModel.hover(vehicle.a_out1 * ct, vehicle.a_in[0] * ct, -vehicle.a_in[1] / vehicle.a_in[0],
                                     p["VEH_GRAVITY"], p["PLN_R"])
        return LinearModel.hover_linearisation(p["VEH_MASS"], p["VEH_PAY_MASS"], p["VEH_ARM_L"],
                                               p["VEH_PAY_ARM"], p["VEH_GRAVITY"], p["PLN_R"])
    return LinearModel.double_integrator_2d(p["PLN_R"])


# -- legs ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Leg:
    """From ``(x0, z0)`` at rest to ``(x1, z1)`` at rest, for the mission item at ``index``."""
    index: int
    seq: int
    x0_m: float
    z0_m: float
    x1_m: float
    z1_m: float
    v_max_mps: float
    vz_max_mps: float


def mission_legs(items, index: int, x_m: float, z_m: float, p, speed_mps: float | None = None) -> list[Leg]:
    """The legs that the mission stepper (commander/executor.py) will fly from item ``index``
    with the vehicle at ``(x_m, z_m)``: it walks the items as the stepper does (speed changes,
    passed-over and delay items fly no leg; a return to launch ends the planned part)."""
    from ..commander import mission as MI
    legs = []
    x, z = x_m, z_m
    speed = speed_mps
    for k in range(index, len(items)):
        it = items[k]
        cmd = it.raw.command
        if cmd == MI.DO_CHANGE_SPEED:
            sp = it.raw.params[1]
            speed = None if sp == -1 else sp
            continue
        if cmd in MI.PASSED_OVER or cmd == MI.NAV_DELAY:
            continue
        if cmd == MI.NAV_RTL:
            break
        cruise = speed or p["NAV_CRUISE_SPEED"]
        vmax, vzmax = min(p["PLN_V_MAX_MPS"], cruise), p["PLN_VZ_MAX_MPS"]
        if cmd == MI.NAV_TAKEOFF:
            tx, tz = (x if it.x_m is None else it.x_m), it.z_m
            vzmax = min(vzmax, p["NAV_TKO_SPEED"])
        elif cmd == MI.NAV_LAND:
            tx, tz = (x if it.x_m is None else it.x_m), z
            if abs(tx - x) <= p["NAV_ACC_RAD"]:
                break                   # lands where it is: the descent is not planned
        else:
            tx = x if it.x_m is None else it.x_m
            tz = z if it.z_m is None else it.z_m
        legs.append(Leg(k, it.raw.seq, x, z, tx, tz, vmax, vzmax))
        x, z = tx, tz
        if cmd == MI.NAV_LAND:
            break
    return legs


def leg_world(shapes: FenceShapes, leg: Leg, p, vehicle: PlanVehicle | None = None) -> World:
    """The leg's world: the fence, the ground, and the limits of the nominal vehicle, or of an
    estimated one (mass ``a_out1 VEH_CT``: the same thrust limits per ``(m+m_p)/c_t``)."""
    if vehicle is not None and vehicle.estimated:
        m, mp = vehicle.a_out1 * p["VEH_CT"], 0.0
    else:
        m, mp = p["VEH_MASS"], p["VEH_PAY_MASS"]
    lim = Limits.from_vehicle(m, mp, p["VEH_CT"], p["VEH_TMAX"], p["PLN_THR_MARGIN"],
                              leg.v_max_mps, leg.vz_max_mps, p["PLN_PITCHMAX_RAD"], p["VEH_GRAVITY"])
    margin = p["PLN_MARGIN_M"]
    ground = 0.0
    if min(leg.z0_m, leg.z1_m) < margin + 0.05:      # a take-off (or a leg near the ground)
        ground = min(leg.z0_m, leg.z1_m) - margin - 0.05
    return World(shapes.circles, shapes.polygons, shapes.boundary, ground, margin, p["VEH_ARM_L"], lim)


def leg_bounds(shapes: FenceShapes, leg: Leg, world: World, pad_m: float = 10.0):
    """Where to sample: the inclusion boundary's box if there is one, else the leg's box with the
    obstacles it meets, grown by ``pad_m``, above the ground."""
    b = world.bounds()
    if b is not None:
        return b
    xs = [leg.x0_m, leg.x1_m]
    zs = [leg.z0_m, leg.z1_m]
    lo_x, hi_x = min(xs) - pad_m, max(xs) + pad_m
    for (cx, cz, r) in shapes.circles:
        if lo_x <= cx <= hi_x:
            zs += [cz - r, cz + r]
    for poly in shapes.polygons:
        for vx, vz in poly:
            if lo_x <= vx <= hi_x:
                zs.append(vz)
    zl = max(min(zs) - pad_m, world.ground_z_m if world.ground_z_m is not None else -math.inf)
    return (lo_x, hi_x), (zl, max(zs) + pad_m)


def describe(leg: Leg, n: int) -> str:
    return (f"leg {n} (to item {leg.seq} at x = {leg.x1_m:.1f} m, z = {leg.z1_m:.1f} m)")


def check_mission(items, index: int, x_m: float, z_m: float, fence_items, p, speed_mps=None) -> str | None:
    """Why the mission cannot be planned from here (a leg's start or end is not clear of the
    fence, the ground or the boundary), or None. Cheap: no planning."""
    shapes = fence_shapes(fence_items)
    model = model_from_params(p)
    for n, leg in enumerate(mission_legs(items, index, x_m, z_m, p, speed_mps), 1):
        try:
            w = leg_world(shapes, leg, p)
            Planner(model, w, model.state_from(leg.x0_m, leg.z0_m), model.state_from(leg.x1_m, leg.z1_m), 0,
                    leg_bounds(shapes, leg, w))
        except (PlanningError, ValueError) as e:
            return f"{describe(leg, n)}: {e}"
    return None


# -- a planned leg as a trajectory source ---------------------------------------------------------
class PlannedLeg:
    """A leg's plan flown from ``t0_s``: ``sample(t) -> Reference`` (held at the goal after its
    end), ``t_end_s``, ``x1_m``, ``z1_m`` (as ``MinJerk``). The double integrator's pieces are
    evaluated in closed form with plain floats (a few microseconds a tick); other models through
    ``Plan.sample``."""

    def __init__(self, plan: Plan, t0_s: float):
        self.plan, self.t0_s = plan, float(t0_s)
        self.t_end_s = self.t0_s + plan.duration_s
        g = plan.connections[-1].x1
        self.x1_m, self.z1_m = float(g[0]), float(g[1])
        self._starts = [float(t) for t in plan.t_starts[:-1]]
        self._poly = all(isinstance(c, PolyConnection) and c.k == 2 for c in plan.connections)
        if self._poly:
            self._pieces = [(float(c.x0[0]), float(c.x0[1]), float(c.x0[2]), float(c.x0[3]),
                             float(c.alpha[0]), float(c.alpha[1]), float(c.beta[0]), float(c.beta[1]), c.tau_s)
                            for c in plan.connections]

    def sample(self, t_s: float) -> Reference:
        t = t_s - self.t0_s
        if t >= self.plan.duration_s:
            return Reference(self.x1_m, 0.0, 0.0, self.z1_m, 0.0, 0.0)
        t = max(t, 0.0)
        if self._poly:
            i = max(bisect.bisect_right(self._starts, t) - 1, 0)
            x0, z0, u0, w0, ax, az, bx, bz, _ = self._pieces[i]
            s = t - self._starts[i]
            s2, s3 = s * s, s * s * s
            return Reference(x0 + u0 * s + ax * s2 / 2.0 + bx * s3 / 6.0, u0 + ax * s + bx * s2 / 2.0, ax + bx * s,
                             z0 + w0 * s + az * s2 / 2.0 + bz * s3 / 6.0, w0 + az * s + bz * s2 / 2.0, az + bz * s,
                             bx, bz)
        x, z, xd, zd, xdd, zdd = (float(v) for v in self.plan.sample(t))
        return Reference(x, xd, xdd, z, zd, zdd)


# -- the mission's planning, spread over ticks ----------------------------------------------------
@dataclass
class LegPlan:
    leg: Leg
    planner: Planner | None = None
    plan: Plan | None = None
    error: str | None = None           # why it failed (no plan within the budget, a bad start)
    vehicle: PlanVehicle | None = None  # what it is planned with (None: the nominal vehicle)
    fallback: Plan | None = None       # a replan's old plan: flown until the new one is ready
    flown: bool = False                # the vehicle has started it: no more planning

    @property
    def done(self) -> bool:
        return self.plan is not None or self.error is not None


@dataclass
class MissionPlan:
    """The legs of a mission and their planning, ``step(iterations)`` at a time. ``events()``
    hands out what happened since the last call: ``(kind, leg number, LegPlan)`` with kind
    ``"planned"`` or ``"failed"``, and for a replan (``replan``) ``"replanned"``,
    ``"replan_failed"`` (the old plan stays) or ``"replan_dropped"`` (the vehicle reached the leg
    first and flies its old plan). ``vehicle``: what the latest (re)plan assumed."""
    legs: list[LegPlan]
    shapes: FenceShapes
    model: LinearModel
    params: object
    budget: int
    seed: int
    vehicle: PlanVehicle | None = None
    _current: int = 0
    _events: list = field(default_factory=list)

    @staticmethod
    def for_mission(items, index, x_m, z_m, fence_items, p, speed_mps=None) -> "MissionPlan":
        legs = [LegPlan(leg) for leg in mission_legs(items, index, x_m, z_m, p, speed_mps)]
        return MissionPlan(legs, fence_shapes(fence_items), model_from_params(p), p,
                           max(1, int(p["PLN_ITER"])), int(p["PLN_SEED"]), PlanVehicle.nominal(p))

    def leg_for(self, index: int) -> LegPlan | None:
        """The planned leg of mission item ``index`` (None: the item flies no planned leg)."""
        for lp in self.legs:
            if lp.leg.index == index:
                return lp
        return None

    @property
    def finished(self) -> bool:
        return self._current >= len(self.legs)

    def replan(self, vehicle: PlanVehicle) -> list[int]:
        """Plan every leg not yet flown again with ``vehicle`` (the numbers of those legs; none:
        nothing to replan). A leg with a plan keeps it as its fallback; the planning starts over
        from the first of them, with the same seeds (so a leg whose limits do not bind comes out
        the same)."""
        todo = [n for n, lp in enumerate(self.legs) if not lp.flown]
        if not todo:
            return []
        for n in todo:
            lp = self.legs[n]
            if lp.plan is not None:
                lp.fallback = lp.plan
            lp.planner, lp.plan, lp.error, lp.vehicle = None, None, None, vehicle
        self._current = todo[0]
        self.vehicle = vehicle
        return [n + 1 for n in todo]

    def fly(self, index: int) -> Plan | None:
        """The plan to fly for mission item ``index`` now (None: none yet; hold): its plan, or
        the old one while its replan is not ready (that replan is then dropped). The leg counts
        as flown from here on."""
        lp = self.leg_for(index)
        if lp is None:
            return None
        if lp.plan is None and lp.fallback is not None:
            lp.plan, lp.planner = lp.fallback, None
            n = self.legs.index(lp)
            self._events.append(("replan_dropped", n + 1, lp))
            if self._current == n:
                self._current += 1
        if lp.plan is not None:
            lp.flown = True
        return lp.plan

    def step(self, iterations: int) -> None:
        """Spend up to ``iterations`` planner iterations on the legs still to plan, in order."""
        left = int(iterations)
        while left > 0 and not self.finished:
            lp = self.legs[self._current]
            n = self._current + 1
            if lp.done or lp.flown:
                self._current += 1
                continue
            if lp.planner is None:
                leg = lp.leg
                try:
                    model = self.model if lp.vehicle is None or int(self.params["PLN_MODEL"]) == 0 else \
                        model_from_params(self.params, lp.vehicle)
                    w = leg_world(self.shapes, leg, self.params, lp.vehicle)
                    if lp.vehicle is not None and lp.vehicle.estimated and not bool(w.limits.accel_ok(0.0, 0.0)):
                        lim = w.limits
                        raise PlanningError(f"hovering takes {lim.mass_kg * lim.g:.0f} N, more than the thrust limit "
                                            f"{lim.f_max_n:.0f} N (2 VEH_CT VEH_TMAX (1 - PLN_THR_MARGIN))")
                    lp.planner = Planner(model, w, model.state_from(leg.x0_m, leg.z0_m),
                                         model.state_from(leg.x1_m, leg.z1_m), self.seed + n,
                                         leg_bounds(self.shapes, leg, w))
                except (PlanningError, ValueError) as e:
                    lp.error = str(e)
                    self._finish(n, lp)
                    continue
            k = min(left, self.budget - lp.planner.iterations)
            lp.planner.step(k)
            left -= k
            if lp.planner.iterations >= self.budget:
                if lp.planner.best is not None:
                    lp.plan = lp.planner.best
                else:
                    lp.error = f"no feasible plan within {self.budget} iterations (PLN_ITER)"
                self._finish(n, lp)

    def _finish(self, n: int, lp: LegPlan) -> None:
        if lp.fallback is None:
            kind = "planned" if lp.plan is not None else "failed"
        elif lp.plan is not None:
            kind, lp.fallback = "replanned", None
        else:                            # the replan failed: the old plan stays
            kind, lp.plan, lp.fallback = "replan_failed", lp.fallback, None
        self._events.append((kind, n, lp))
        self._current += 1

    def events(self) -> list:
        out, self._events = self._events, []
        return out

    @staticmethod
    def samples_of(lp: LegPlan, rate_hz: float = 5.0) -> list[tuple]:
        """A planned leg as ``(x, z)`` points (for the log and the figures), its end included."""
        if lp.plan is None:
            return []
        d = lp.plan.duration_s
        t = np.append(np.arange(0.0, d, 1.0 / rate_hz), d)
        x, z, *_ = lp.plan.sample(t)
        return [(float(a), float(b)) for a, b in zip(x, z)]
