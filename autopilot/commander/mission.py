"""Mission, fence and rally items in the vertical plane: validation and the mission's flight.

The vehicle flies in the vertical plane through home along ``NAV_PLANE_HDG``. Positions:

- global frames (``MAV_FRAME_GLOBAL``, ``GLOBAL_RELATIVE_ALT``, their ``_INT`` forms): latitude and
  longitude are projected onto the plane: the along-track distance is ``x``; an item more than
  ``NAV_XTRACK_TOL`` metres off the plane is refused with ``MAV_MISSION_INVALID_PARAM6_Y``. The
  altitude is ``z`` (AMSL in ``GLOBAL``, above home in ``GLOBAL_RELATIVE_ALT``).
- ``MAV_FRAME_LOCAL_NED``: ``x`` north, ``y`` east, ``z`` down, metres from home (``MISSION_ITEM_INT``
  carries x and y times 1e7, as every ground station sends them); projected the same way.

Fence items are obstacles in that plane: an exclusion circle (5004) or polygon (5002, ``param1``
vertices) is given by centre or vertices in any of the frames above, the position's along-track
coordinate being ``x`` and its altitude ``z`` (in ``LOCAL_NED``: ``z`` down), so a circle of radius
``param1`` is a disc in the x-z plane. Inclusion shapes (5001, 5003) bound where the vehicle may be.

Every position is checked in every frame and list before the list replaces the old one: a
coordinate that is NaN or infinite (other than the "here" below), a latitude beyond 90 deg or a
longitude beyond 180 deg, or a point more than ``MAX_DISTANCE_M`` from home along the plane or
in height, is refused with ``INVALID_PARAM5_X`` (x, latitude), ``INVALID_PARAM6_Y`` (y,
longitude, cross-track) or ``INVALID_PARAM7`` (altitude).

"Here": in a global frame, latitude and longitude both 0 (how ArduPilot and MAVProxy write it) or
either NaN (PX4's way) in a take-off, land or loiter item mean where the vehicle is when the item
starts (``x_m`` None), the altitude still counting. In a waypoint they are refused: ArduPilot
would fly to 0 N 0 E.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

# MAV_CMD numbers
NAV_WAYPOINT, NAV_LOITER_TIME, NAV_RTL, NAV_LAND, NAV_TAKEOFF, DO_CHANGE_SPEED = 16, 19, 20, 21, 22, 178
FENCE_POLY_IN, FENCE_POLY_EX, FENCE_CIRCLE_IN, FENCE_CIRCLE_EX, RALLY_POINT = 5001, 5002, 5003, 5004, 5100
NAV_DELAY = 93
# payload and heading commands ground stations put into missions (MAVSDK's gimbal and camera
# actions, QGroundControl's ROI and yaw): accepted and passed over, as the vehicle has no
# camera or gimbal and keeps the plane's heading; each is reported when passed
PASSED_OVER = {115: "yaw", 195: "region of interest", 197: "region of interest", 201: "region of interest",
               203: "camera", 204: "mount", 205: "mount", 206: "camera trigger", 214: "camera trigger",
               530: "camera", 531: "camera", 532: "camera", 1000: "gimbal", 1001: "gimbal",
               2000: "camera", 2001: "camera", 2500: "video", 2501: "video"}
MISSION_CMDS = (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_RTL, NAV_LAND, NAV_TAKEOFF, DO_CHANGE_SPEED, NAV_DELAY,
                *PASSED_OVER)
FENCE_CMDS = (FENCE_POLY_IN, FENCE_POLY_EX, FENCE_CIRCLE_IN, FENCE_CIRCLE_EX)
# MAV_FRAME numbers
F_GLOBAL, F_LOCAL_NED, F_MISSION, F_GLOBAL_REL, F_GLOBAL_INT, F_GLOBAL_REL_INT = 0, 1, 2, 3, 5, 6
GLOBAL_FRAMES = (F_GLOBAL, F_GLOBAL_REL, F_GLOBAL_INT, F_GLOBAL_REL_INT)
# items whose latitude/longitude 0/0 or NaN mean "where the vehicle is when the item starts" (as ArduPilot)
HERE_CMDS = (NAV_TAKEOFF, NAV_LAND, NAV_LOITER_TIME)
# MAV_MISSION_RESULT numbers
ACCEPTED, ERROR, UNSUPPORTED_FRAME, UNSUPPORTED, NO_SPACE, INVALID = 0, 1, 2, 3, 4, 5
INVALID_PARAM1, INVALID_PARAM2, INVALID_PARAM3, INVALID_PARAM4 = 6, 7, 8, 9
INVALID_PARAM5_X, INVALID_PARAM6_Y, INVALID_PARAM7, INVALID_SEQUENCE, DENIED = 10, 11, 12, 13, 14
MAX_ITEMS = 500
MAX_DISTANCE_M = 10_000.0     # how far from home (along the plane, or in height) an item may be


class ItemError(ValueError):
    def __init__(self, result: int, text: str):
        super().__init__(text)
        self.result = result


@dataclass(frozen=True)
class RawItem:
    """An item as it came over the link (positions decoded: degrees, metres)."""
    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    params: tuple          # param1..param4
    x: float               # latitude (deg) or local x (m)
    y: float               # longitude (deg) or local y (m)
    z: float               # altitude (m) or local z down (m)


@dataclass(frozen=True)
class Item:
    """A validated item in plane coordinates."""
    raw: RawItem
    x_m: float | None      # along-track; None where the item has no position or means "here"
    z_m: float | None      # height above home


def to_plane(raw: RawItem, frame_ref, what: str = "item") -> tuple[float | None, float | None, float]:
    """(x along-track, z above home, cross-track) of an item's position, or ItemError (``what``
    names the item in it: "item", "fence item", "rally item")."""
    if raw.frame in GLOBAL_FRAMES:
        if not (math.isfinite(raw.x) and math.isfinite(raw.y)):
            return None, None, 0.0
        if abs(raw.x) > 90.0:
            raise ItemError(INVALID_PARAM5_X, f"{what} {raw.seq}: latitude {raw.x:.7f} is not a latitude")
        if abs(raw.y) > 180.0:
            raise ItemError(INVALID_PARAM6_Y, f"{what} {raw.seq}: longitude {raw.y:.7f} is not a longitude")
        x, y, _ = frame_ref.to_plane(raw.x, raw.y, frame_ref.alt_m)
        return _bounded(raw, what, x, _height(raw, frame_ref), y)
    if raw.frame == F_LOCAL_NED:
        for v, axis, result in ((raw.x, "x", INVALID_PARAM5_X), (raw.y, "y", INVALID_PARAM6_Y),
                                (raw.z, "z", INVALID_PARAM7)):
            if not math.isfinite(v):
                raise ItemError(result, f"{what} {raw.seq}: local {axis} = {v!r} m is not a position")
        psi = math.radians(frame_ref.heading_deg)
        c, s = math.cos(psi), math.sin(psi)
        return _bounded(raw, what, raw.x * c + raw.y * s, -raw.z, -raw.x * s + raw.y * c)
    if raw.frame == F_MISSION:
        return None, None, 0.0
    raise ItemError(UNSUPPORTED_FRAME, f"item {raw.seq}: frame {raw.frame} is not supported "
                                       "(global, global relative-altitude, local NED, mission)")


def _bounded(raw: RawItem, what: str, x: float, z: float, cross: float) -> tuple[float, float, float]:
    """The plane position if it is finite, else ItemError. A NaN altitude passes here (a land item
    may leave it out); the per-list checks decide. How far: ``_within``, after the cross-track check."""
    if not math.isfinite(x):
        raise ItemError(INVALID_PARAM5_X, f"{what} {raw.seq}: along-track {x!r} m is not a position")
    if not math.isfinite(cross):
        raise ItemError(INVALID_PARAM6_Y, f"{what} {raw.seq}: cross-track {cross!r} m is not a position")
    if math.isinf(z):
        raise ItemError(INVALID_PARAM7, f"{what} {raw.seq}: altitude {z!r} m is not a height")
    return x, z, cross


def _within(raw: RawItem, what: str, x: float | None, z: float | None) -> None:
    """ItemError if the position is more than MAX_DISTANCE_M from home along the plane or in height."""
    if x is not None and abs(x) > MAX_DISTANCE_M:
        raise ItemError(INVALID_PARAM5_X, f"{what} {raw.seq}: {x:g} m along the plane from home, "
                                          f"more than {MAX_DISTANCE_M:g} m")
    if z is not None and abs(z) > MAX_DISTANCE_M:
        raise ItemError(INVALID_PARAM7, f"{what} {raw.seq}: altitude {z:g} m from home's, more than "
                                        f"{MAX_DISTANCE_M:g} m")


def _needs_height(raw: RawItem, what: str, z: float | None) -> float:
    if z is None or not math.isfinite(z):
        raise ItemError(INVALID_PARAM7, f"{what} {raw.seq}: altitude {z!r} is not a height")
    return z


def _height(raw: RawItem, frame_ref) -> float:
    """A global-frame item's altitude above home (AMSL in GLOBAL and GLOBAL_INT)."""
    return raw.z - frame_ref.alt_m if raw.frame in (F_GLOBAL, F_GLOBAL_INT) else raw.z


def means_here(raw: RawItem) -> bool:
    """Latitude and longitude both 0 (ArduPilot, MAVProxy) or not finite (PX4's NaN), in a global frame."""
    return raw.frame in GLOBAL_FRAMES and ((raw.x == 0.0 and raw.y == 0.0)
                                           or not (math.isfinite(raw.x) and math.isfinite(raw.y)))


def validate_mission(raw: RawItem, frame_ref, xtrack_tol_m: float) -> Item:
    p1, p2, p3, p4 = raw.params
    cmd = raw.command
    if cmd not in MISSION_CMDS:
        raise ItemError(UNSUPPORTED, f"item {raw.seq}: command {cmd} is not supported in a mission "
                                     "(16 waypoint, 19 loiter time, 20 RTL, 21 land, 22 takeoff, 93 delay, "
                                     "178 change speed; camera, gimbal, ROI and yaw commands are passed over)")
    if cmd in PASSED_OVER:
        return Item(raw, None, None)
    if cmd == NAV_DELAY:
        if not (math.isfinite(p1) and 0.0 <= p1 <= 3600.0):
            raise ItemError(INVALID_PARAM1, f"item {raw.seq}: delay {p1} s outside [0, 3600] "
                                            "(a time of day, -1, is not supported)")
        return Item(raw, None, None)
    if cmd in (NAV_RTL, DO_CHANGE_SPEED):
        if cmd == DO_CHANGE_SPEED and not (math.isfinite(p2) and (p2 == -1 or 0.1 <= p2 <= 10.0)):
            raise ItemError(INVALID_PARAM2, f"item {raw.seq}: change speed {p2} m/s outside [0.1, 10] (or -1)")
        return Item(raw, None, None)
    if means_here(raw):
        if cmd not in HERE_CMDS:
            raise ItemError(INVALID_PARAM5_X, f"item {raw.seq}: position {raw.x:g}/{raw.y:g}: latitude/longitude "
                                              "0/0 means 'here' only for take-off, land and loiter items; "
                                              "a waypoint needs its latitude and longitude")
        x, z, cross = None, _height(raw, frame_ref), 0.0
    else:
        x, z, cross = to_plane(raw, frame_ref)
    if abs(cross) > xtrack_tol_m:
        raise ItemError(INVALID_PARAM6_Y, f"item {raw.seq}: {abs(cross):.1f} m off the flight plane "
                                          f"(tolerance {xtrack_tol_m:g} m along heading {frame_ref.heading_deg:g} deg)")
    _within(raw, "item", x, z)
    if cmd in (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_TAKEOFF) and (z is None or not math.isfinite(z)):
        raise ItemError(INVALID_PARAM7, f"item {raw.seq}: no altitude")
    if z is not None and math.isfinite(z) and not (-1.0 <= z <= 1000.0) and cmd != NAV_LAND:
        raise ItemError(INVALID_PARAM7, f"item {raw.seq}: altitude {z:.1f} m above home outside [0, 1000]")
    if cmd == NAV_WAYPOINT:
        if not (math.isfinite(p1) and 0.0 <= p1 <= 3600.0):
            raise ItemError(INVALID_PARAM1, f"item {raw.seq}: hold time {p1} s outside [0, 3600]")
        if not (math.isfinite(p2) and 0.0 <= p2 <= 100.0):
            raise ItemError(INVALID_PARAM2, f"item {raw.seq}: acceptance radius {p2} m outside [0, 100]")
    if cmd == NAV_LOITER_TIME and not (math.isfinite(p1) and 0.0 <= p1 <= 3600.0):
        raise ItemError(INVALID_PARAM1, f"item {raw.seq}: loiter time {p1} s outside [0, 3600]")
    if cmd == NAV_TAKEOFF and not (0.5 <= z <= 500.0):
        raise ItemError(INVALID_PARAM7, f"item {raw.seq}: take-off altitude {z:.1f} m outside [0.5, 500]")
    return Item(raw, x, z)


def validate_fence(items: list[RawItem], frame_ref, xtrack_tol_m: float) -> list[Item]:
    out, i = [], 0
    while i < len(items):
        raw = items[i]
        if raw.command not in FENCE_CMDS:
            raise ItemError(UNSUPPORTED, f"fence item {raw.seq}: command {raw.command} is not a fence shape "
                                         "(5001/5002 polygon vertices, 5003/5004 circles)")
        x, z, cross = to_plane(raw, frame_ref, "fence item")
        if x is None:
            raise ItemError(INVALID_PARAM5_X, f"fence item {raw.seq}: no position")
        if abs(cross) > xtrack_tol_m:
            raise ItemError(INVALID_PARAM6_Y, f"fence item {raw.seq}: {abs(cross):.1f} m off the flight plane")
        _within(raw, "fence item", x, _needs_height(raw, "fence item", z))
        if raw.command in (FENCE_CIRCLE_IN, FENCE_CIRCLE_EX):
            if not (math.isfinite(raw.params[0]) and 0.0 < raw.params[0] <= MAX_DISTANCE_M):
                raise ItemError(INVALID_PARAM1, f"fence item {raw.seq}: radius {raw.params[0]} m must be in "
                                                f"(0, {MAX_DISTANCE_M:g}]")
            out.append(Item(raw, x, z))
            i += 1
            continue
        n = raw.params[0]
        if not (math.isfinite(n) and n >= 3 and n == int(n) and i + int(n) <= len(items)):
            raise ItemError(INVALID_PARAM1, f"fence item {raw.seq}: polygon vertex count {n} is not 3 or more "
                                            "vertices that follow")
        for j in range(i, i + int(n)):
            r = items[j]
            if r.command != raw.command or r.params[0] != n:
                raise ItemError(INVALID_SEQUENCE, f"fence item {r.seq}: polygon vertex {j - i + 1} of {int(n)} "
                                                  f"must repeat command {raw.command} and count {int(n)}")
            xv, zv, cv = to_plane(r, frame_ref, "fence item")
            if xv is None:
                raise ItemError(INVALID_PARAM5_X, f"fence item {r.seq}: no position")
            if abs(cv) > xtrack_tol_m:
                raise ItemError(INVALID_PARAM6_Y, f"fence item {r.seq}: {abs(cv):.1f} m off the flight plane")
            _within(r, "fence item", xv, _needs_height(r, "fence item", zv))
            out.append(Item(r, xv, zv))
        i += int(n)
    return out


def validate_rally(raw: RawItem, frame_ref, xtrack_tol_m: float) -> Item:
    if raw.command != RALLY_POINT:
        raise ItemError(UNSUPPORTED, f"rally item {raw.seq}: command {raw.command} is not a rally point (5100)")
    x, z, cross = to_plane(raw, frame_ref, "rally item")
    if x is None:
        raise ItemError(INVALID_PARAM5_X, f"rally item {raw.seq}: no position")
    if abs(cross) > xtrack_tol_m:
        raise ItemError(INVALID_PARAM6_Y, f"rally item {raw.seq}: {abs(cross):.1f} m off the flight plane")
    _within(raw, "rally item", x, _needs_height(raw, "rally item", z))
    return Item(raw, x, z)


MISSION, FENCE, RALLY = 0, 1, 2     # MAV_MISSION_TYPE


def validate_list(mission_type: int, raws: list[RawItem], frame_ref, xtrack_tol_m: float) -> list[Item]:
    """The whole list checked (ItemError with the specific MAV_MISSION_RESULT on the first fault)."""
    if mission_type == MISSION:
        return [validate_mission(r, frame_ref, xtrack_tol_m) for r in raws]
    if mission_type == FENCE:
        return validate_fence(raws, frame_ref, xtrack_tol_m)
    if mission_type == RALLY:
        return [validate_rally(r, frame_ref, xtrack_tol_m) for r in raws]
    raise ItemError(UNSUPPORTED, f"mission type {mission_type} is not supported (0 mission, 1 fence, 2 rally)")


def startable(items: list[Item], on_ground: bool) -> str | None:
    """Why a mission cannot start now, or None."""
    if not items:
        return "no mission"
    if on_ground:
        for it in items:
            if it.raw.command == NAV_TAKEOFF:
                return None
            if it.raw.command in (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LAND, NAV_DELAY):
                return f"on the ground and item {it.raw.seq} comes before any take-off"
    return None
