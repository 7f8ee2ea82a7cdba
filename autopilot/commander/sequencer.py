"""The commander: flight mode, armed state and the trajectory source, one decision per tick.

Modes (their names follow PX4's): ``STANDBY`` (disarmed on the ground), ``TAKEOFF`` (climb to
the take-off altitude on a minimum-jerk profile), ``HOLD`` (hold a point), ``REFERENCE`` (fly a
built-in reference such as eq. 42), ``RTL`` (back to x = 0 at no less than ``NAV_RTL_ALT``, then
land), ``LAND`` (descend at the landing speed until landing is detected), ``LANDED`` (armed on
the ground until the auto-disarm delay; then ``STANDBY``).

A scenario may ask for an unattended start (``[start]``): arm at ``arm_at_s``, take off to
``takeoff_alt_m`` or start the reference at ``reference_at_s``, land at ``land_at_s``. The
ground-station interface drives the same transitions through ``request(...)``.

Landing is detected when the estimate is within ``0.5 m`` of the ground, its vertical speed
below ``0.3 m/s``, and the reference already below the vehicle, for one second: the vehicle is
pushing into the ground and not moving (PX4's land detector asks the same of thrust and speed).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..control.interface import Reference
from .. import params as P
from ..planning.reference import Descent, Hold, MinJerk, PaperCircle

from tandem_common.modes import HOLD, LAND, LANDED, MISSION, OFFBOARD, REFERENCE, RTL, STANDBY, TAKEOFF, Mode  # noqa: F401
from tandem_common.validate import number


class PlanError(ValueError):
    """A ``[start]`` or ``[reference]`` section that cannot be flown; names the key and value."""


@dataclass(frozen=True)
class StartPlan:
    arm_at_s: float | None = None
    takeoff_alt_m: float | None = None
    reference_at_s: float | None = None
    land_at_s: float | None = None


def _num(section: str, d: dict, key: str, lo: float | None = None, hi: float | None = None) -> float | None:
    if key not in d:
        return None
    return number(d[key], f"key '{section}.{key}'", lo, hi, error=PlanError)


def parse_start(d: dict) -> StartPlan:
    known = {"arm_at_s", "takeoff_alt_m", "reference_at_s", "land_at_s"}
    for k in d:
        if k not in known:
            raise PlanError(f"key 'start.{k}' = {d[k]!r}: unknown key (known: {', '.join(sorted(known))})")
    return StartPlan(_num("start", d, "arm_at_s", 0.0), _num("start", d, "takeoff_alt_m", 0.5, 1000.0),
                     _num("start", d, "reference_at_s", 0.0), _num("start", d, "land_at_s", 0.0))


def parse_reference(d: dict):
    """``[reference]``: kind = "paper-circle" (eq. 42) or "setpoints" (piecewise-constant points)."""
    kind = d.get("kind")
    if kind == "paper-circle":
        known = {"kind", "center_x_m", "center_z_m", "T1_s", "T2_s", "radius_m", "wobble_m"}
        for k in d:
            if k not in known:
                raise PlanError(f"key 'reference.{k}' = {d[k]!r}: unknown key (known: {', '.join(sorted(known))})")
        kw = {k: _num("reference", d, k) for k in known - {"kind"} if k in d}
        for k in ("T1_s", "T2_s"):
            if k in kw and not kw[k] > 0:
                raise PlanError(f"key 'reference.{k}' = {d[k]!r}: must be > 0")
        return PaperCircle(**kw)
    if kind == "setpoints":
        pts = d.get("points")
        if not isinstance(pts, list) or not pts or not all(
                isinstance(p, list) and len(p) == 3 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in p)
                for p in pts):
            raise PlanError(f"key 'reference.points' = {pts!r}: must be a list of [t_s, x_m, z_m]")
        return Setpoints(tuple(sorted((float(t), float(x), float(z)) for t, x, z in pts)))
    raise PlanError(f"key 'reference.kind' = {kind!r}: must be \"paper-circle\" or \"setpoints\"")


@dataclass(frozen=True)
class Setpoints:
    """Hold (x, z) of the latest point whose time has come (a step reference)."""
    points: tuple[tuple[float, float, float], ...]

    def sample(self, t_s: float) -> Reference:
        x, z = self.points[0][1], self.points[0][2]
        for t, px, pz in self.points:
            if t <= t_s:
                x, z = px, pz
        return Reference(x, 0.0, 0.0, z, 0.0, 0.0)


@dataclass
class Commander:
    params: P.ParamStore
    plan: StartPlan = field(default_factory=StartPlan)
    reference: object | None = None           # a built-in reference (PaperCircle, Setpoints)
    mode: Mode = STANDBY
    armed: bool = False
    source: object = None
    events: list = field(default_factory=list)
    _landed_since: float | None = None
    _disarm_at: float | None = None
    mission: list = field(default_factory=list)      # validated mission Items (commander/mission.py)
    mission_index: int = 0
    mission_state: str = "none"                      # none, ready, active, complete
    reached: list = field(default_factory=list)      # (t_s, seq) of items reached, for MISSION_ITEM_REACHED
    _phase: str = ""
    _hold_until: float = 0.0
    _target: tuple | None = None        # where the last mission segment went
    _land_seq: int | None = None
    _speed: float | None = None
    _done: set = field(default_factory=set)

    def _event(self, t_s: float, text: str) -> None:
        self.events.append((t_s, text))

    def _set_mode(self, t_s: float, mode: str, source) -> None:
        if mode != self.mode:
            self._event(t_s, f"mode {self.mode} -> {mode}")
        self.mode, self.source = mode, source

    # -- requests (from the plan, later from the ground station) -----------------------------
    def arm(self, t_s: float) -> None:
        if not self.armed:
            self.armed = True
            self._event(t_s, "armed")

    def disarm(self, t_s: float) -> None:
        if self.armed:
            self.armed = False
            self._event(t_s, "disarmed")
        self._set_mode(t_s, STANDBY, None)

    def takeoff(self, t_s: float, x: float, z: float, alt_m: float) -> None:
        self.arm(t_s)
        prof = MinJerk.for_speed(x, z, x, alt_m, t_s, self.params["NAV_TKO_SPEED"])
        self._set_mode(t_s, TAKEOFF, prof)

    def hold(self, t_s: float, x: float, z: float) -> None:
        self._set_mode(t_s, HOLD, Hold(x, z))

    def goto(self, t_s: float, x: float, z: float, tx: float, tz: float, speed_mps: float | None = None) -> None:
        """Fly to (tx, tz) on a minimum-jerk segment and hold there (PX4's reposition: mode HOLD)."""
        self._set_mode(t_s, HOLD, MinJerk.for_speed(x, z, tx, tz, t_s, speed_mps or self.cruise_speed()))

    def start_reference(self, t_s: float) -> None:
        if self.reference is None:
            return
        self.arm(t_s)
        ref = self.reference
        if isinstance(ref, PaperCircle):
            ref = PaperCircle(ref.center_x_m, ref.center_z_m, ref.T1_s, ref.T2_s, t_s, ref.radius_m, ref.wobble_m)
        self._set_mode(t_s, REFERENCE, ref)

    # -- the mission: point to point on minimum-jerk segments (the planner will replace them) -------
    def set_mission(self, items: list) -> None:
        self.mission = list(items)
        self.mission_index = 0
        self.mission_state = "ready" if items else "none"

    def start_mission(self, t_s: float, x: float, z: float, index: int | None = None) -> None:
        if index is not None:
            self.mission_index = index
        if self.mission_index >= len(self.mission):   # a finished mission starts again from its first item
            self.mission_index = 0
        if self.mission_index == 0:                    # from the start: the cruise speed; a resume keeps it
            self._speed = None
        self.mission_state = "active"
        self._target = None
        self._set_mode(t_s, MISSION, Hold(x, z))
        self._begin_item(t_s, x, z)

    def cruise_speed(self) -> float:
        """The mission's last DO_CHANGE_SPEED (or a ground station's), else NAV_CRUISE_SPEED."""
        return self._speed or self.params["NAV_CRUISE_SPEED"]

    def set_speed(self, speed_mps: float | None) -> None:
        """MAV_CMD_DO_CHANGE_SPEED from a ground station (None: back to NAV_CRUISE_SPEED)."""
        self._speed = speed_mps

    def _fly_to(self, t_s: float, x: float, z: float, tx: float, tz: float, speed: float) -> None:
        self._target = (tx, tz)
        self._phase = "fly"
        self.source = MinJerk.for_speed(x, z, tx, tz, t_s, speed)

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
                self._event(t_s, f"mission item {it.raw.seq}: command {cmd} passed over "
                                 f"(no {MI.PASSED_OVER[cmd]} on this vehicle)")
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
        self._event(t_s, "mission complete")
        self.hold(t_s, x, z)

    def _acceptance(self, it) -> float:
        from . import mission as MI
        r = it.raw.params[1] if it.raw.command == MI.NAV_WAYPOINT else 0.0
        return r if r > 0.0 else self.params["NAV_ACC_RAD"]

    def _reach(self, t_s: float) -> None:
        seq = self.mission[self.mission_index].raw.seq
        self.reached.append((t_s, seq))
        self._event(t_s, f"mission item {seq} reached")
        self.mission_index += 1

    def _mission_step(self, t_s: float, x: float, z: float) -> None:
        from . import mission as MI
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
        if self._phase == "hold" and t_s >= self._hold_until:
            self._begin_item(t_s, x, z)

    def offboard(self, t_s: float, source) -> None:
        """Fly the ground station's setpoints (``source.sample(t)``, see core.OffboardSetpoint)."""
        self._set_mode(t_s, OFFBOARD, source)

    def idle_on_ground(self, t_s: float, x: float, disarm_after_s: float) -> None:
        """Armed on the ground, rotors at idle (no thrust); disarm after the delay (< 0: never)."""
        self._set_mode(t_s, LANDED, Hold(x, -1.0))
        self._disarm_at = t_s + disarm_after_s if disarm_after_s >= 0.0 else None

    def rtl(self, t_s: float, x: float, z: float) -> None:
        """Return to launch: to x = 0 at no less than NAV_RTL_ALT, then land (PX4's RTL)."""
        alt = max(z, self.params["NAV_RTL_ALT"])
        self._set_mode(t_s, RTL, MinJerk.for_speed(x, z, 0.0, alt, t_s, self.params["NAV_RTL_SPEED"]))

    def land(self, t_s: float, x: float, z: float) -> None:
        self._landed_since = None
        self._set_mode(t_s, LAND, Descent(x, z, t_s, self.params["NAV_LAND_SPEED"]))

    # -- the tick -----------------------------------------------------------------------------
    def step(self, t_s: float, x: float, z: float, zd: float) -> Reference | None:
        """Advance the plan and the mode machine; the reference to fly, or None when disarmed."""
        plan = self.plan
        if plan.arm_at_s is not None and "arm" not in self._done and t_s >= plan.arm_at_s:
            self._done.add("arm")
            if plan.takeoff_alt_m is not None:
                self.takeoff(t_s, x, z, plan.takeoff_alt_m)
            else:                       # a start in the air: hold where the vehicle is
                self.arm(t_s)
                self.hold(t_s, x, z)
        if plan.reference_at_s is not None and "ref" not in self._done and t_s >= plan.reference_at_s and self.armed:
            self._done.add("ref")
            self.start_reference(t_s)
        if plan.land_at_s is not None and "land" not in self._done and t_s >= plan.land_at_s and self.armed:
            self._done.add("land")
            self.land(t_s, x, z)
        if self.mode == TAKEOFF and t_s >= self.source.t_end_s:
            self.hold(t_s, self.source.x1_m, self.source.z1_m)
        if self.mode == RTL and t_s >= self.source.t_end_s:
            self.land(t_s, self.source.x1_m, self.source.z1_m)
        if self.mode == MISSION:
            self._mission_step(t_s, x, z)
        if self.mode == LAND:
            ref_z = self.source.sample(t_s).z_d_m
            if z < 0.5 and abs(zd) < 0.3 and ref_z < z - 0.3:
                if self._landed_since is None:
                    self._landed_since = t_s
                elif t_s - self._landed_since >= 1.0:
                    self._event(t_s, "landed")
                    if self._land_seq is not None:        # a mission's land item is reached on the ground
                        self.reached.append((t_s, self._land_seq))
                        self._event(t_s, f"mission item {self._land_seq} reached")
                        self._land_seq = None
                        self.mission_index += 1
                        self.mission_state = "complete"
                    self.idle_on_ground(t_s, x, self.params["COM_DISARM_LAND"])
            else:
                self._landed_since = None
        if self.mode == LANDED and self._disarm_at is not None and t_s >= self._disarm_at:
            self.disarm(t_s)
        if not self.armed or self.source is None:
            return None
        return self.source.sample(t_s)
