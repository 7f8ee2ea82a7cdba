"""The mission stepper: the Commander's mission items flown one after another.

``MissionExecutor`` is a part of the ``Commander`` (a base class: it flies through the
commander's mode, trajectory source and events, and reads its state fields ``mission``,
``mission_index``, ``mission_state``, ``reached``, ``_phase``, ``_hold_until``, ``_target``,
``_land_seq``, ``_speed``). Point to point: on the kinodynamic planner's legs among the fence's obstacles (``PLN_ENABLE`` 1,
planning/mission_plan.py: the vehicle holds until the leg it needs is planned), or on
minimum-jerk segments (``PLN_ENABLE`` 0); an item is reached within its
acceptance radius (``param2`` of a waypoint, else ``NAV_ACC_RAD``) once its segment has ended, or
ten seconds after; then it holds for the item's hold time. ``DO_CHANGE_SPEED`` sets the cruise
speed, payload and heading commands are passed over (and reported), ``NAV_DELAY`` holds,
``NAV_RTL`` returns, ``NAV_LAND`` lands (reached on the ground). Past the last item: mission
complete, hold. After a jump of the position estimate (``Commander.rejoin``: the leg's or the
waypoint's reference blended back from where the estimate is) the next leg starts once the
blend is over (``_settled``), from rest.

Replanning with the estimates (``PLN_REPLAN_EST`` 1, docs/planner.md): in a mission, airborne and
past its take-off, with no planning under way, when the adaptive loops' estimate
(``plant_estimate``, a ``messages.PlantEstimate`` the core hands over each tick) differs from
what the current plan assumed by more than ``PLN_REPLAN_TOL``, the legs not yet flown are planned
again with it (``MissionPlan.replan``); the leg being flown keeps its plan, and a leg reached
before its new plan is ready flies its old one.
"""
from __future__ import annotations

import math

from ..messages import EventKind as K
from ..planning.mission_plan import MissionPlan, PlannedLeg, PlanVehicle, describe, replan_change
from ..planning.reference import Hold, MinJerk, Shifted
from tandem_common.modes import MISSION

AIRBORNE_Z_M = 0.3       # above this the estimate may start a replan (the status's "airborne")


class MissionExecutor:
    _mplan: MissionPlan | None = None     # the mission's planning (planning/mission_plan.py)
    _mplan_from: tuple | None = None      # (index, x, z) it was planned from
    _plan_failure: str | None = None      # why a leg of the planned mission has no plan
    _last_xz: tuple = (0.0, 0.0)          # the vehicle's position at the last tick (home before any)
    plant_estimate = None                 # the adaptive loops' estimates (messages.PlantEstimate), or None

    def set_mission(self, items: list) -> None:
        self.mission = list(items)
        self.mission_index = 0
        self.mission_state = "ready" if items else "none"
        self.plan_ahead()

    def plan_ahead(self) -> None:
        """Plan the mission from where the vehicle is (home before the first sensor frame) as soon
        as mission or fence change outside a mission, so that a start from there flies at once."""
        self._mplan, self._mplan_from, self._plan_failure = None, None, None
        if self.params["PLN_ENABLE"] and self.mission and self.mode != MISSION:
            x, z = self._last_xz
            self._new_plan(0, x, z, None)

    def _new_plan(self, index: int, x: float, z: float, speed) -> None:
        self._mplan = MissionPlan.for_mission(self.mission, index, x, z, self.fence, self.params, speed)
        self._mplan_from = (index, x, z)
        self._plan_failure = None

    def _plan_fits(self, index: int, x: float, z: float) -> bool:
        """The plan made ahead starts at this item and within NAV_ACC_RAD of the vehicle."""
        f = self._mplan_from
        return (f is not None and f[0] == index
                and math.hypot(x - f[1], z - f[2]) <= self.params["NAV_ACC_RAD"])

    def start_mission(self, t_s: float, x: float, z: float, index: int | None = None) -> None:
        if index is not None:
            self.mission_index = index
        if self.mission_index >= len(self.mission):   # a finished mission starts again from its first item
            self.mission_index = 0
        if self.mission_index == 0:                    # from the start: the cruise speed; a resume keeps it
            self._speed = None
        self.mission_state = "active"
        self._target = None
        if not self.params["PLN_ENABLE"]:
            self._mplan = None
        elif not (self.mission_index == 0 and self._mplan is not None and self._plan_fits(0, x, z)
                  and self._plan_failure is None):
            self._new_plan(self.mission_index, x, z, self._speed)
        self._set_mode(t_s, MISSION, self._wait_source(x, z))
        self._begin_item(t_s, x, z)

    def replan(self, t_s: float, x: float, z: float) -> None:
        """The fence changed: during the mission, stop where the vehicle is and plan the rest
        again; otherwise plan the mission again from here."""
        if self.mode == MISSION and self.mission_state == "active" and self._mplan is not None:
            self._event(t_s, K.PLAN, "fence changed: replanning the mission", state="replan")
            self.start_mission(t_s, x, z, self.mission_index)
        else:
            self._last_xz = (x, z)
            self.plan_ahead()

    def planning_tick(self, t_s: float, x: float, z: float) -> None:
        """Outside a mission: go on planning the mission ahead (within the tick's budget)."""
        self._last_xz = (x, z)
        if self._mplan is not None and self.mode != MISSION:
            self._planning_step(t_s, x, z)

    @staticmethod
    def _wait_source(x: float, z: float):
        """What to fly while a leg is being planned: hold, or idle on the ground."""
        return Hold(x, z) if z > 0.3 else Hold(x, -1.0)

    def cruise_speed(self) -> float:
        """The mission's last DO_CHANGE_SPEED (or a ground station's), else NAV_CRUISE_SPEED."""
        return self._speed or self.params["NAV_CRUISE_SPEED"]

    def set_speed(self, speed_mps: float | None) -> None:
        """MAV_CMD_DO_CHANGE_SPEED from a ground station (None: back to NAV_CRUISE_SPEED)."""
        self._speed = speed_mps

    def _fly_to(self, t_s: float, x: float, z: float, tx: float, tz: float, speed: float) -> None:
        self._target = (tx, tz)
        lp = self._mplan.leg_for(self.mission_index) if self._mplan is not None else None
        if lp is None:
            self._phase = "fly"
            self.source = MinJerk.for_speed(x, z, tx, tz, t_s, speed)
            return
        self._phase = "plan"                 # hold until the leg's plan exists (see _mission_step)
        self.source = self._wait_source(x, z)
        self._fly_planned(t_s, x, z)

    def _fly_planned(self, t_s: float, x: float, z: float) -> None:
        plan = self._mplan.fly(self.mission_index)
        self._report_planning(t_s, x, z)          # (a replan dropped for the old plan)
        if plan is not None:
            self._phase = "fly"
            self.source = PlannedLeg(plan, t_s)

    def _replan_check(self, t_s: float, z: float) -> None:
        """PLN_REPLAN_EST: replan the legs not yet flown when the estimate has moved by more than
        PLN_REPLAN_TOL from what the plan assumed (module docstring: when it is looked at)."""
        p, mp, est = self.params, self._mplan, self.plant_estimate
        if (not p["PLN_REPLAN_EST"] or mp is None or est is None or not mp.finished or z <= AIRBORNE_Z_M
                or self.mission_state != "active" or self.mission_index >= len(self.mission)):
            return
        from . import mission as MI
        if self._phase in ("fly", "plan") and self.mission[self.mission_index].raw.command == MI.NAV_TAKEOFF:
            return                      # the lift-off's adaptation transient (from CTL_INIT_SCALE)
        model = int(p["PLN_MODEL"])
        new = PlanVehicle.from_estimate(est.a_out, est.a_in)
        used = mp.vehicle
        change = replan_change(used, new, p["PLN_REPLAN_TOL"], model)
        if change is None:
            return
        legs = mp.replan(new)
        if not legs:
            return
        which = f"leg {legs[0]}" if len(legs) == 1 else f"legs {legs[0]}-{legs[-1]}"
        reason = (f"the estimate (m+m_p)/c_t = {new.a_out1:.2f} kg against {used.a_out1:.2f} kg planned "
                  f"({100.0 * change:+.0f} %, PLN_REPLAN_TOL {p['PLN_REPLAN_TOL']:g})")
        self._event(t_s, K.PLAN, f"replanning {which}: {reason}", state="replan", reason="estimate", legs=legs,
                    change=change, a_out_used=used.a_out1, a_out_hat=list(est.a_out), a_in_hat=list(est.a_in))

    def _settled(self, t_s: float) -> bool:
        """Not blending out a jump (``Commander.rejoin``): the next leg may start from rest."""
        src = self.source
        return not isinstance(src, Shifted) or t_s >= src.t_end_s

    def _planning_step(self, t_s: float, x: float, z: float) -> bool:
        """Spend this tick's planning budget; report finished legs. False: a leg has no plan
        (the mission is stopped and the vehicle holds)."""
        mp = self._mplan
        if mp is None:
            return True
        if not mp.finished:
            mp.step(int(self.params["PLN_ITER_TICK"]))
        return self._report_planning(t_s, x, z)

    def _report_planning(self, t_s: float, x: float, z: float) -> bool:
        """Report what the mission's planning did since the last call (False: a leg has no plan)."""
        mp = self._mplan
        ok = True
        for kind, n, lp in mp.events():
            leg = lp.leg
            where = describe(leg, n)
            if kind in ("planned", "replanned"):
                pl, pr = lp.plan, lp.planner
                extra = {} if kind == "planned" else {"reason": "estimate", "a_out_used": lp.vehicle.a_out1}
                self._event(t_s, K.PLAN, f"{where} {kind}: cost {pl.cost:.2f}, {pl.duration_s:.1f} s, "
                            f"{pr.nodes} nodes" + (f", {lp.vehicle.describe()}" if extra else ""),
                            state=kind, leg=n, seq=leg.seq, cost=pl.cost,
                            duration_s=pl.duration_s, iterations=pr.iterations, nodes=pr.nodes,
                            first_solution_iteration=pr.first_solution_iteration,
                            path_xz=[[round(a, 3), round(b, 3)] for a, b in mp.samples_of(lp)], **extra)
            elif kind == "replan_failed":
                self._event(t_s, K.PLAN, f"{where}: replan failed ({lp.error}): keeping the old plan",
                            state=kind, leg=n, seq=leg.seq, why=lp.error, reason="estimate")
            elif kind == "replan_dropped":
                self._event(t_s, K.PLAN, f"{where}: flying the old plan (the replan was not ready)",
                            state=kind, leg=n, seq=leg.seq, reason="estimate")
            else:
                self._event(t_s, K.PLAN, f"mission {where}: {lp.error}" + (": holding" if self.mode == MISSION else ""),
                            state="failed", leg=n, seq=leg.seq, why=lp.error)
                ok = False
            # reported: the plan is all the flight needs; the search tree (nodes, connections, the
            # clearance grid: 1-7 MB a leg) is let go, not kept until the next mission replaces it
            lp.planner = None
        if not ok:
            self._plan_failure = next(e.text for e in reversed(self.events) if e.kind == K.PLAN)
            self._mplan = None
            if self.mode == MISSION:
                self.mission_state = "ready"
                self.hold(t_s, x, z)
        return ok

    def _begin_item(self, t_s: float, x: float, z: float) -> None:
        from . import mission as MI
        while self.mission_index < len(self.mission):
            it = self.mission[self.mission_index]
            cmd = it.raw.command
            if cmd == MI.DO_CHANGE_SPEED:
                sp = it.raw.params[1]
                self._speed = None if sp == -1 else sp
                self._reach(t_s)
                continue
            if cmd in MI.PASSED_OVER:
                self._event(t_s, K.ITEM_PASSED_OVER, f"mission item {it.raw.seq}: command {cmd} passed over "
                            f"(no {MI.PASSED_OVER[cmd]} on this vehicle)", seq=it.raw.seq, command=cmd)
                self._reach(t_s)
                continue
            if cmd == MI.NAV_DELAY:     # hold where the last item left the vehicle
                tx, tz = self._target if self._target is not None else (x, z)
                self.source = Hold(tx, tz)
                self._phase = "hold"
                self._hold_until = t_s + it.raw.params[0]
                self._reach(t_s)
                return
            if cmd == MI.NAV_RTL:
                self._reach(t_s)
                self.mission_state = "complete"
                self.rtl(t_s, x, z)
                return
            if cmd == MI.NAV_TAKEOFF:
                self._fly_to(t_s, x, z, x if it.x_m is None else it.x_m, it.z_m, self.params["NAV_TKO_SPEED"])
                return
            if cmd == MI.NAV_LAND:
                tx = x if it.x_m is None else it.x_m
                if abs(tx - x) > self._acceptance(it):
                    self._fly_to(t_s, x, z, tx, z, self.cruise_speed())
                else:
                    self._phase = "land"
                return
            tx = x if it.x_m is None else it.x_m
            self._fly_to(t_s, x, z, tx, it.z_m, self.cruise_speed())
            return
        self.mission_state = "complete"
        self._event(t_s, K.MISSION_COMPLETE, "mission complete")
        self.hold(t_s, x, z)

    def _acceptance(self, it) -> float:
        from . import mission as MI
        r = it.raw.params[1] if it.raw.command == MI.NAV_WAYPOINT else 0.0
        return r if r > 0.0 else self.params["NAV_ACC_RAD"]

    def _reach(self, t_s: float) -> None:
        seq = self.mission[self.mission_index].raw.seq
        self.reached.append((t_s, seq))
        self._event(t_s, K.ITEM_REACHED, f"mission item {seq} reached", seq=seq)
        self.mission_index += 1

    def _mission_step(self, t_s: float, x: float, z: float) -> None:
        from . import mission as MI
        self._replan_check(t_s, z)
        if not self._planning_step(t_s, x, z):
            return
        if self._phase == "plan" and self._settled(t_s):
            self._fly_planned(t_s, x, z)
        if self._phase == "fly" and t_s >= self.source.t_end_s:
            it = self.mission[self.mission_index]      # (in "hold" the index is already the next item's)
            cmd = it.raw.command
            tx, tz = self._target
            if math.hypot(x - tx, z - tz) <= self._acceptance(it) or t_s >= self.source.t_end_s + 10.0:
                if cmd == MI.NAV_LAND:
                    self._phase = "land"
                else:
                    self._phase = "hold"
                    self.source = Hold(tx, tz)
                    hold = it.raw.params[0] if cmd in (MI.NAV_WAYPOINT, MI.NAV_LOITER_TIME) else 0.0
                    self._hold_until = t_s + hold
                    self._reach(t_s)
        if self._phase == "land":
            self._land_seq = self.mission[self.mission_index].raw.seq
            self.land(t_s, x, z)
            return
        if self._phase == "hold" and t_s >= self._hold_until and self._settled(t_s):
            self._begin_item(t_s, x, z)

