"""The commander: flight mode, armed state and the trajectory source, one decision per tick.

Modes (their names follow PX4's): ``STANDBY`` (disarmed on the ground), ``TAKEOFF`` (climb to
the take-off altitude on a minimum-jerk profile), ``HOLD`` (hold a point), ``REFERENCE`` (fly a
built-in reference such as eq. 42), ``RTL`` (back to x = 0 at no less than ``NAV_RTL_ALT``, then
land), ``LAND`` (descend at the landing speed until landing is detected), ``LANDED`` (armed on
the ground until the auto-disarm delay; then ``STANDBY``).

A scenario may ask for an unattended start (``[start]``): arm at ``arm_at_s``, take off to
``takeoff_alt_m`` or start the reference at ``reference_at_s``, land at ``land_at_s``. The
ground station drives the same transitions with commands (``messages.py``): ``REQUESTS`` is one
table, a check and a carry-out per command type. ``check`` answers at once against the latest
``VehicleStatus`` (the link's ACK); the carry-out runs at the next tick. The failsafes' reactions
live here too: ``GcsLost`` (``COM_GCSL_ACT``) and ``OffboardLost``, sent by the link, which only
times the silence.

Events are ``messages.Event`` values, collected in ``events`` (the core drains them each tick).
The mission stepper (items, acceptance, hold times) is in ``executor.py``.

Landing (``Landing``): the reference descends at ``NAV_LAND_SPEED`` down to ``LAND_FLOOR_M``,
0.3 m under the ground, and its position stays there: it never asks for a position deeper under
the ground (the earlier endless descent went on a metre below it while the detector waited, and
every controller pushed into the ground against a growing error), yet a little under it, and its
velocity stays at the landing speed as PX4's land setpoint does, so that the controllers keep the
skids loaded (thrust under hover) rather than hover on them: with the velocity zeroed at the
floor, ``full`` with the paper's surfaces (no integral) in a steady 1.5 m/s headwind lifted off
again after the touch-down and hovered 0.33 m up (its estimate over the weight by more than the
robustness gain), and with a floor of 0.1 or 0.2 m ``full`` and ``lqr`` hopped by a few cm.
Landing is detected from ground contact, as PX4's land detector does (``hit_ground``: commanded
down, no vertical movement): the reference at its floor, the estimate within ``0.5 m`` of the
ground and its vertical speed below ``0.3 m/s``, for one second. A tick that breaks the condition
resets that second only once the condition has stayed broken for ``LAND_RESET_S`` (a hysteresis
as PX4's, so that estimator noise on the skids cannot hold the detection off for ever).
A landing begun at or below the floor (a flight without ground) descends without end, as before.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from ..control.interface import Reference
from .. import params as P
from .. import messages as C
from ..messages import EventKind as K, Event, Verdict
from ..planning.reference import BrakingDescent, Descent, Hold, MinJerk, PaperCircle, Rejoin, Shifted
from .executor import MissionExecutor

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


LAND_FLOOR_M = -0.3      # the landing reference's floor: a little under the ground (z = 0)
LAND_DETECT_S = 1.0      # ground contact held this long: landed
LAND_RESET_S = 0.2       # ... and a break in it shorter than this does not restart the count
REJOIN_BRAKE_MPS2 = 2.5  # after the estimate jumped (Commander.rejoin): the braking's peak acceleration,
REJOIN_BACK_MPS2 = 1.0   # ... the way back's peak acceleration
REJOIN_BACK_MPS = 2.0    # ... and its peak speed (or the cruise speed, if lower)


@dataclass(frozen=True)
class Landing:
    """LAND's reference: ``descent`` (``planning.reference.Descent``) until it reaches ``floor_m``;
    then its position stays at ``floor_m`` while its velocity keeps the landing speed (PX4 keeps
    its land-speed velocity setpoint until the land detector fires): the push into the ground is
    the touch-down's and does not grow. ``floor_m`` None: no floor."""
    descent: Descent
    floor_m: float | None = LAND_FLOOR_M

    def at_floor(self, t_s: float) -> bool:
        return self.floor_m is not None and self.descent.sample(t_s).z_d_m <= self.floor_m

    def sample(self, t_s: float) -> Reference:
        r = self.descent.sample(t_s)
        if self.floor_m is None or r.z_d_m > self.floor_m:
            return r
        return Reference(r.x_d_m, r.xd_d_mps, r.xdd_d_mps2, self.floor_m, r.zd_d_mps, 0.0)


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
class Commander(MissionExecutor):
    params: P.ParamStore
    plan: StartPlan = field(default_factory=StartPlan)
    reference: object | None = None           # a built-in reference (PaperCircle, Setpoints)
    mode: Mode = STANDBY
    armed: bool = False
    source: object = None
    events: list = field(default_factory=list)
    _landed_since: float | None = None
    _contact_lost_at: float | None = None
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
    home: object | None = None                       # the flight plane (tandem_common.geo.PlaneFrame)
    fence: list = field(default_factory=list)        # validated fence Items (obstacles)
    rally: list = field(default_factory=list)
    offboard_sp: object | None = None                # the latest OffboardSetpoint (messages.py)
    gcs_lost: bool = False
    _fence_world_cache: tuple | None = None          # (fence list, World, boundary World) for the fence checks

    def _event(self, t_s: float, kind: K, text: str, **fields) -> None:
        self.events.append(Event(t_s, kind, text, fields))

    def _set_mode(self, t_s: float, mode: Mode, source) -> None:
        if mode != self.mode:
            self._event(t_s, K.MODE_CHANGE, f"mode {self.mode} -> {mode}", **{"from": str(self.mode), "to": str(mode)})
        self.mode, self.source = mode, source

    # -- requests (from the plan, later from the ground station) -----------------------------
    def arm(self, t_s: float) -> None:
        if not self.armed:
            self.armed = True
            self._event(t_s, K.ARMED, "armed")

    def disarm(self, t_s: float) -> None:
        if self.armed:
            self.armed = False
            self._event(t_s, K.DISARMED, "disarmed")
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

    def hold_point(self) -> tuple[float, float] | None:
        """Where HOLD holds (a point, a reposition's or a rejoin's end), or None in another mode."""
        src = self.source
        if self.mode != HOLD:
            return None
        if isinstance(src, Hold):
            return src.x_m, src.z_m
        if isinstance(src, (MinJerk, Rejoin)):
            return src.x1_m, src.z1_m
        return None

    def rejoin(self, t_s: float, x: float, z: float, xd: float, zd: float) -> tuple[float, float] | None:
        """The position estimate jumped (a GPS reset) and is now (x, z), moving at (xd, zd): re-plan
        the reference from there so that it does not step and the commanded acceleration stays
        bounded; the mode's goal in the world stays (docs/autopilot.md, "Rejoin"). Per mode:

        - HOLD (a point, a reposition, a rejoin): ``Rejoin`` from the estimate and its velocity
          back to the hold's point (braking at up to ``REJOIN_BRAKE_MPS2``, the way back at up to
          ``REJOIN_BACK_MPS2`` and ``REJOIN_BACK_MPS``, or the cruise speed if lower);
        - TAKEOFF, RTL, MISSION (a leg, planned or not, a waypoint's hold): the reference starts
          where the estimate is, with its velocity, and that offset from the mode's own reference
          is blended out, adding at most ``REJOIN_BACK_MPS2`` for the position's part and
          ``REJOIN_BRAKE_MPS2`` for the velocity's (``Shifted``; PX4's auto modes set their
          trajectory's state to the estimate at a reset), and the leg flies on to its goal;
        - LAND: ``BrakingDescent``: from the estimate and its velocity, brake horizontally and land
          where that stops, the descent going on from the estimate's height and climb rate;
        - REFERENCE, OFFBOARD: nothing (the built-in reference is the experiment's, and the ground
          station's setpoints are its own: the next one it sends is flown as it comes).

        Returns the goal that stays (for LAND where it lands), or None when nothing was re-planned."""
        mode, src = self.mode, self.source
        if mode == HOLD:
            target = self.hold_point()
            if target is None:
                return None
            self._set_mode(t_s, HOLD, Rejoin.for_limits(x, z, xd, zd, target[0], target[1], t_s, REJOIN_BRAKE_MPS2,
                                                        REJOIN_BACK_MPS2, min(REJOIN_BACK_MPS, self.cruise_speed())))
            return target
        on_its_way = mode in (TAKEOFF, RTL, MISSION) and hasattr(src, "x1_m")     # a segment, a leg, a blend
        at_waypoint = mode == MISSION and isinstance(src, Hold) and src.z_m > 0.0  # its hold, or a leg's plan
        if on_its_way or at_waypoint:
            if mode == MISSION and self.mission_state != "active":
                return None
            r = src.sample(t_s)
            self.source = Shifted.for_limits(src, x - r.x_d_m, z - r.z_d_m, xd - r.xd_d_mps, zd - r.zd_d_mps, t_s,
                                             REJOIN_BACK_MPS2, REJOIN_BRAKE_MPS2)
            if mode == MISSION and self._target is not None:
                return self._target
            return (src.x_m, src.z_m) if isinstance(src, Hold) else (src.x1_m, src.z1_m)
        if mode == LAND and isinstance(src, Landing):
            self._landed_since = self._contact_lost_at = None
            descent = BrakingDescent.for_limits(x, z, xd, zd, t_s, self.params["NAV_LAND_SPEED"], REJOIN_BRAKE_MPS2)
            self.source = Landing(descent, src.floor_m)
            return descent.x_m, 0.0
        return None

    def start_reference(self, t_s: float) -> None:
        if self.reference is None:
            return
        self.arm(t_s)
        ref = self.reference
        if isinstance(ref, PaperCircle):
            ref = PaperCircle(ref.center_x_m, ref.center_z_m, ref.T1_s, ref.T2_s, t_s, ref.radius_m, ref.wobble_m)
        self._set_mode(t_s, REFERENCE, ref)

    def offboard(self, t_s: float, source) -> None:
        """Fly the ground station's setpoints (``source.sample(t)``, see messages.OffboardSetpoint)."""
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
        self._landed_since = self._contact_lost_at = None
        descent = Descent(x, z, t_s, self.params["NAV_LAND_SPEED"])
        self._set_mode(t_s, LAND, Landing(descent, LAND_FLOOR_M if z > LAND_FLOOR_M else None))

    # -- the tick -----------------------------------------------------------------------------
    def step(self, t_s: float, x: float, z: float, zd: float, estimate: C.PlantEstimate | None = None) -> Reference | None:
        """Advance the plan and the mode machine; the reference to fly, or None when disarmed.
        ``estimate``: the adaptive loops' latest estimates (the mission planner may replan with
        them, ``PLN_REPLAN_EST``)."""
        self.plant_estimate = estimate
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
        else:
            self.planning_tick(t_s, x, z)
        if self.mode == LAND:
            src = self.source
            # ground contact (PX4 hit_ground): commanded onto the ground, low and not moving; without a
            # floor (a landing begun below it) the reference must be under the vehicle, as before
            down = src.at_floor(t_s) if src.floor_m is not None else src.sample(t_s).z_d_m < z - 0.3
            if z < 0.5 and abs(zd) < 0.3 and down:
                self._contact_lost_at = None
                if self._landed_since is None:
                    self._landed_since = t_s
                elif t_s - self._landed_since >= LAND_DETECT_S:
                    self._event(t_s, K.LANDED, "landed")
                    if self._land_seq is not None:        # a mission's land item is reached on the ground
                        self.reached.append((t_s, self._land_seq))
                        self._event(t_s, K.ITEM_REACHED, f"mission item {self._land_seq} reached", seq=self._land_seq)
                        self._land_seq = None
                        self.mission_index += 1
                        self.mission_state = "complete"
                    self.idle_on_ground(t_s, x, self.params["COM_DISARM_LAND"])
            elif self._landed_since is not None:    # hysteresis: a short break does not restart the count
                if self._contact_lost_at is None:
                    self._contact_lost_at = t_s
                elif t_s - self._contact_lost_at >= LAND_RESET_S:
                    self._landed_since = self._contact_lost_at = None
        if self.mode == LANDED and self._disarm_at is not None and t_s >= self._disarm_at:
            self.disarm(t_s)
        if not self.armed or self.source is None:
            return None
        return self.source.sample(t_s)

    # -- ground-station requests: one table, a check and a carry-out per command type ------------
    def check(self, cmd, status, pending=()) -> Verdict:
        """Check a command against the latest status (and the commands accepted but not yet
        carried out); an accepted one is carried out at the next tick (``at_once``: now)."""
        entry = REQUESTS.get(type(cmd))
        if entry is None:
            return Verdict(False, f"{type(cmd).__name__}: not supported")
        return entry[0](self, cmd, status, pending)

    def carry_out(self, cmd, t_s: float, vs, status) -> None:
        """Carry out an accepted command at a tick (``vs``: the state flown on at this tick;
        ``status``: the one it was checked against)."""
        REQUESTS[type(cmd)][1](self, cmd, t_s, vs, status)

    def react(self, cmd, t_s: float, vs, status) -> Verdict:
        """Check and, if accepted, carry out a command now (a failsafe's reaction)."""
        v = self.check(cmd, status)
        if v.accepted and v.act:
            self.carry_out(cmd, t_s, vs, status)
        return v


# checks: (commander, command, latest status, pending commands) -> Verdict
_OK = Verdict(True, "accepted")


def _arming(c: Commander, pending) -> bool:
    return c.armed or any(isinstance(p, C.Arm) for p in pending)   # an accepted arm not yet carried out


def _check_arm(c, cmd, st, pending):
    if _arming(c, pending):
        return Verdict(True, "already armed", act=False)
    why = None if cmd.force else st.pre_arm_failure
    return Verdict(False, f"arming refused: {why}") if why else _OK


def _check_disarm(c, cmd, st, pending):
    if c.armed and st.airborne and not cmd.force:
        return Verdict(False, "disarm refused: in flight (land first, or force)")
    return _OK


def _check_takeoff(c, cmd, st, pending):
    if cmd.alt_m is not None and not 0.5 <= cmd.alt_m <= 500.0:
        return Verdict(False, f"takeoff refused: altitude {cmd.alt_m:.1f} m above home outside [0.5, 500]")
    if not _arming(c, pending):
        return Verdict(False, "takeoff refused: not armed")
    if st.airborne and c.mode not in (HOLD, TAKEOFF, LANDED):
        return Verdict(False, f"takeoff refused: flying in {c.mode}")
    return _OK


def _check_flying(name: str):
    def check(c, cmd, st, pending):
        return _OK if st.airborne else Verdict(False, f"{name} refused: not flying")
    return check


def _check_speed(c, cmd, st, pending):
    sp = cmd.speed_mps
    if sp is not None and not 0.1 <= sp <= 10.0:
        return Verdict(False, f"change speed refused: {sp:g} m/s outside [0.1, 10]")
    return _OK


def _check_goto(c, cmd, st, pending):
    tol = c.params["NAV_XTRACK_TOL"]
    if abs(cmd.cross_track_m) > tol:
        return Verdict(False, f"reposition refused: {abs(cmd.cross_track_m):.1f} m off the flight plane "
                              f"(tolerance {tol:g} m)")
    if not st.airborne:
        return Verdict(False, "reposition refused: not flying (take off first)")
    if cmd.z_m is not None and not 0.5 <= cmd.z_m <= 1000.0:
        return Verdict(False, f"reposition refused: altitude {cmd.z_m:.1f} m above home outside [0.5, 1000]")
    why = _where_not(c, cmd.x_m, cmd.z_m)
    if why:
        return Verdict(False, f"reposition refused: {why}")
    sp = cmd.speed_mps
    if sp is not None and not 0.1 <= sp <= 10.0:
        return Verdict(False, f"reposition refused: speed {sp:g} m/s outside [0.1, 10]")
    return _OK


SETPOINT_SPEED_MPS, SETPOINT_ACCEL_MPS2 = 10.0, 10.0   # the largest offboard velocity and acceleration


def _where_not(c, x_m, z_m) -> str | None:
    """Why the point (a coordinate None: where the vehicle is) may not be flown to, or None:
    further than NAV_MAX_DIST from home, outside the fence's inclusion shape or inside one of
    its exclusion shapes."""
    lim = c.params["NAV_MAX_DIST"]
    if x_m is not None and abs(x_m) > lim:
        return f"{abs(x_m):.1f} m from home along the plane, more than NAV_MAX_DIST {lim:g} m"
    if x_m is None or z_m is None or not c.fence:
        return None
    if not _fence_worlds(c)[0].point_free(x_m, z_m):
        return f"({x_m:.1f}, {z_m:.1f}) m is outside the fence's inclusion shape or inside an exclusion shape"
    return None


def fence_breach(c, x_m: float, z_m: float) -> str | None:
    """Where the point breaches the fence (outside its inclusion shape, inside an exclusion
    shape), or None; no fence: None."""
    if not c.fence:
        return None
    world, boundary = _fence_worlds(c)
    if world.point_free(x_m, z_m):
        return None
    out = boundary is not None and not boundary.point_free(x_m, z_m)
    return f"({x_m:.1f}, {z_m:.1f}) m is {'outside the inclusion shape' if out else 'inside an exclusion shape'}"


def _fence_worlds(c):
    """The fence as a planner's world with no margin and no ground, and its inclusion shape alone
    (None without one); kept until the fence changes."""
    cached = c._fence_world_cache
    if cached is None or cached[0] is not c.fence:
        from ..planning.mission_plan import fence_shapes
        from ..planning.world import World
        s = fence_shapes(c.fence)
        boundary = None if s.boundary is None else World((), (), s.boundary, None, 0.0, 0.0)
        cached = (c.fence, World(s.circles, s.polygons, s.boundary, None, 0.0, 0.0), boundary)
        c._fence_world_cache = cached
    return cached[1], cached[2]


def _check_setpoint(c, cmd, st, pending):
    """An offboard setpoint is bounded as a reposition is: altitude, distance, fence, speed."""
    if cmd.z_m is not None and not 0.5 <= cmd.z_m <= 1000.0:
        return Verdict(False, f"setpoint refused: altitude {cmd.z_m:.1f} m above home outside [0.5, 1000]")
    why = _where_not(c, cmd.x_m, cmd.z_m)
    if why:
        return Verdict(False, f"setpoint refused: {why}")
    for v, what, lim in ((cmd.xd_mps, "speed", SETPOINT_SPEED_MPS), (cmd.zd_mps, "speed", SETPOINT_SPEED_MPS),
                         (cmd.xdd_mps2, "acceleration", SETPOINT_ACCEL_MPS2),
                         (cmd.zdd_mps2, "acceleration", SETPOINT_ACCEL_MPS2)):
        if v is not None and not abs(v) <= lim:
            return Verdict(False, f"setpoint refused: {what} {v:g} outside [-{lim:g}, {lim:g}]")
    return _OK


def _check_mission_start(c, cmd, st, pending):
    from . import mission as MI
    if not _arming(c, pending):
        return Verdict(False, "mission start refused: not armed")
    why = MI.startable(c.mission, not st.airborne)
    if why is None and c.params["PLN_ENABLE"] and st.state is not None:   # a leg that cannot be planned
        from ..planning.mission_plan import check_mission
        index = c.mission_index if c.mission_index < len(c.mission) else 0
        why = check_mission(c.mission, index, st.state.x_m, st.state.z_m, c.fence, c.params,
                            c._speed if index else None)
        if why is None and index == 0 and c._plan_failure and c._plan_fits(0, st.state.x_m, st.state.z_m):
            why = c._plan_failure            # planned ahead from here: a leg has no plan
    return Verdict(False, f"mission start refused: {why}") if why else _OK


def _check_offboard(c, cmd, st, pending):
    if not _arming(c, pending):
        return Verdict(False, "offboard refused: not armed")
    if c.offboard_sp is None or cmd.setpoint_age_s > c.params["COM_OF_LOSS_T"]:
        return Verdict(False, "offboard refused: no recent SET_POSITION_TARGET_LOCAL_NED (send setpoints first)")
    return _OK


def _check_set_current(c, cmd, st, pending):
    if not 0 <= cmd.seq < len(c.mission):
        return Verdict(False, f"set current refused: item {cmd.seq} is not in the mission of {len(c.mission)}")
    return _OK


def _validated(c, cmd):
    from . import mission as MI
    return MI.validate_list(cmd.mission_type, list(cmd.items), c.home, c.params["NAV_XTRACK_TOL"])


def _check_set_list(c, cmd, st, pending):
    """Validate an uploaded list whole (the old one stays unless every item is valid)."""
    from . import mission as MI
    if cmd.mission_type == MI.MISSION and c.mode == MISSION:
        return Verdict(False, "mission upload denied: the vehicle is flying the mission (switch to HOLD first)",
                       MI.DENIED)
    try:
        _validated(c, cmd)
    except MI.ItemError as e:
        return Verdict(False, str(e), e.result)
    return Verdict(True, f"{['mission', 'fence', 'rally'][cmd.mission_type]} of {len(cmd.items)} items accepted",
                   MI.ACCEPTED)


def _always(c, cmd, st, pending):
    return _OK


# carry-outs: (commander, command, t_s, state flown on, status checked against)
def _do_arm(c, cmd, t_s, vs, st):
    c.arm(t_s)
    if c.mode == STANDBY:      # armed on the ground: idle until a take-off (PX4 COM_DISARM_PRFLT)
        c.idle_on_ground(t_s, vs.x_m, c.params["COM_DISARM_PRFLT"])


def _do_goto(c, cmd, t_s, vs, st):        # a position not given stays where the vehicle is
    tx = vs.x_m if cmd.x_m is None else cmd.x_m
    tz = vs.z_m if cmd.z_m is None else cmd.z_m
    c.goto(t_s, vs.x_m, vs.z_m, tx, tz, cmd.speed_mps)


def _do_set_current(c, cmd, t_s, vs, st):
    if c.mode == MISSION:
        c.start_mission(t_s, vs.x_m, vs.z_m, cmd.seq)
    else:
        c.mission_index = cmd.seq


def _do_setpoint(c, cmd, t_s, vs, st):
    sp = cmd
    if c.offboard_sp is not None and c.mode == OFFBOARD and cmd.x_m is None:   # velocity only: keep the anchor
        sp = replace(cmd, here=c.offboard_sp.here)
    c.offboard_sp = sp
    if c.mode == OFFBOARD:
        c.source = sp     # the new setpoint takes over at once


def _do_set_list(c, cmd, t_s, vs, st):
    from . import mission as MI
    items = _validated(c, cmd)
    if cmd.mission_type == MI.MISSION:
        c.set_mission(items)
    elif cmd.mission_type == MI.FENCE:
        c.fence = items
        if vs is not None:             # (an upload before the first sensor frame has nothing to replan)
            c.replan(t_s, vs.x_m, vs.z_m)
    else:
        c.rally = items


def _do_terminate(c, cmd, t_s, vs, st):
    c._event(st.t_us / 1e6, K.FAILSAFE, "flight termination: rotors off", trigger="termination", action="disarm")
    c.disarm(t_s)


def _do_gcs_lost(c, cmd, t_s, vs, st):
    """COM_GCSL_ACT: what to do when the ground station has gone quiet (the link times it)."""
    c.gcs_lost = True
    act = int(c.params["COM_GCSL_ACT"])
    what = ("nothing", "hold", "rtl", "land")[act]
    t_ev = st.t_us / 1e6
    if act and st.airborne:
        v = c.react((None, C.Hold, C.Rtl, C.Land)[act](), t_s, vs, st)
        c._event(t_ev, K.FAILSAFE, f"ground station lost: {what}" + ("" if v.accepted else f" refused ({v.text})"),
                 trigger="gcs_lost", action=what, accepted=v.accepted)
    else:
        c._event(t_ev, K.FAILSAFE, "ground station lost", trigger="gcs_lost", action="nothing")


def _do_gcs_regained(c, cmd, t_s, vs, st):
    c.gcs_lost = False


def _do_offboard_lost(c, cmd, t_s, vs, st):
    """Offboard setpoints stopped (the link times them): hold in the air, else land."""
    v = c.react(C.Hold() if st.airborne else C.Land(), t_s, vs, st)
    c._event(st.t_us / 1e6, K.FAILSAFE, "offboard setpoints lost: hold" if v.accepted else f"offboard setpoints lost ({v.text})",
             trigger="offboard_lost", action="hold" if st.airborne else "land", accepted=v.accepted)


REQUESTS = {
    C.Arm: (_check_arm, _do_arm),
    C.Disarm: (_check_disarm, lambda c, cmd, t, vs, st: c.disarm(t)),
    C.Takeoff: (_check_takeoff, lambda c, cmd, t, vs, st: c.takeoff(t, vs.x_m, vs.z_m, cmd.alt_m or c.params["NAV_TKO_ALT"])),
    C.Land: (_check_flying("land"), lambda c, cmd, t, vs, st: c.land(t, vs.x_m, vs.z_m)),
    C.Rtl: (_check_flying("rtl"), lambda c, cmd, t, vs, st: c.rtl(t, vs.x_m, vs.z_m)),
    C.Hold: (_check_flying("hold"), lambda c, cmd, t, vs, st: c.hold(t, vs.x_m, vs.z_m)),
    C.ChangeSpeed: (_check_speed, lambda c, cmd, t, vs, st: c.set_speed(cmd.speed_mps)),
    C.Goto: (_check_goto, _do_goto),
    C.MissionStart: (_check_mission_start, lambda c, cmd, t, vs, st: c.start_mission(t, vs.x_m, vs.z_m)),
    C.Offboard: (_check_offboard, lambda c, cmd, t, vs, st: c.offboard(t, c.offboard_sp)),
    C.SetCurrent: (_check_set_current, _do_set_current),
    C.OffboardSetpoint: (_check_setpoint, _do_setpoint),
    C.SetList: (_check_set_list, _do_set_list),
    C.Terminate: (_always, _do_terminate),
    C.GcsLost: (_always, _do_gcs_lost),
    C.GcsRegained: (_always, _do_gcs_regained),
    C.OffboardLost: (_always, _do_offboard_lost),
}
