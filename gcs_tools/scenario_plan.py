"""What a scenario asks of its ground station: parameters, mission, fence and rally, as MAVLink items.

``tandem fly`` (and ``tandem sitl --upload``) read these sections of a scenario and send them to
the vehicle over MAVLink, as a user's ground station would:

- ``[autopilot]``: ``controller`` becomes ``CTL_TYPE``, ``params`` the other ``PARAM_SET``\\ s.
  Parameters read at start-up only (``NAV_PLANE_HDG``, ``MAV_SYS_ID``) go on the autopilot's
  command line instead. Here they are checked to be numbers; which names exist and their ranges
  the vehicle checks (it answers each ``PARAM_SET``, and refuses a scenario with a bad one when it
  starts).
- ``[mission] items``: a list of ``{command = ..., ...}`` in plane coordinates (``x_m`` forward
  along the flight plane, ``z_m`` up from home):

  ============  ===============================================================  =========
  command       keys                                                             MAV_CMD
  ============  ===============================================================  =========
  takeoff       ``z_m``; ``x_m`` (default: where the vehicle starts)             22
  waypoint      ``x_m``, ``z_m``; ``acceptance_radius_m``, ``hold_s`` (0)         16
  loiter_time   ``x_m``, ``z_m``, ``time_s``                                     19
  change_speed  ``speed_mps``                                                    178
  land          ``x_m`` (default: the previous item's)                           21
  rtl           (none)                                                           20
  ============  ===============================================================  =========

- ``[fence]``: ``circles = [{x_m, z_m, radius_m, inclusion}]`` and
  ``polygons = [{vertices = [[x_m, z_m], ...], inclusion}]``: obstacles (exclusion) and bounds
  (inclusion) in the x-z plane.
- ``[rally]``: ``points = [{x_m, z_m}]``.

Items are sent in ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT``: latitude and longitude of the point
``x_m`` along the plane from home, altitude ``z_m`` above home (README, "The vertical plane").
Every fault is a ``ScenarioPlanError`` naming the file, the key and the value.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from tandem_common import sections
from tandem_common.geo import PlaneFrame
from tandem_common.obstacles import Circle, fence_entries
from tandem_common.scenario import ScenarioError
from tandem_common.validate import number

from .missionfile import FENCE, MISSION, RALLY, Item

F_GLOBAL_REL_INT = 6
_MISSION_KEYS = {
    "takeoff": ({"z_m"}, {"x_m"}),
    "waypoint": ({"x_m", "z_m"}, {"acceptance_radius_m", "hold_s"}),
    "loiter_time": ({"x_m", "z_m", "time_s"}, set()),
    "change_speed": ({"speed_mps"}, set()),
    "land": (set(), {"x_m"}),
    "rtl": (set(), set()),
}


class ScenarioPlanError(ValueError):
    pass


@dataclass
class GroundPlan:
    params: dict[str, float] = field(default_factory=dict)        # PARAM_SET, in this order
    boot_params: dict[str, float] = field(default_factory=dict)   # the autopilot's --param
    lists: dict[int, list[Item]] = field(default_factory=lambda: {MISSION: [], FENCE: [], RALLY: []})

    @property
    def mission(self) -> list[Item]:
        return self.lists[MISSION]


MAX_DISTANCE_M = 10_000.0   # the vehicle refuses items further from home (autopilot/commander/mission.py)


def _number(where: str, key: str, v, lo: float | None = None, hi: float | None = None) -> float:
    if lo is None and hi is None and key.endswith(("x_m", "z_m", "][0]", "][1]")):   # a position
        lo, hi = -MAX_DISTANCE_M, MAX_DISTANCE_M
    try:
        return number(v, f"key '{key}'", lo, hi, unit="m" if lo == -MAX_DISTANCE_M else "")
    except ValueError as e:
        raise ScenarioPlanError(f"{where}: {e}") from None


def _table(where: str, key: str, v) -> dict:
    if not isinstance(v, dict):
        raise ScenarioPlanError(f"{where}: key '{key}' = {v!r}: must be a table")
    return v


def _list(where: str, key: str, v) -> list:
    if not isinstance(v, list):
        raise ScenarioPlanError(f"{where}: key '{key}' = {v!r}: must be a list")
    return v


def _only(where: str, section: str, d: dict, known: set) -> None:
    for k in d:
        if k not in known:
            raise ScenarioPlanError(f"{where}: key '{section}.{k}' = {d[k]!r}: unknown key "
                                    f"(known: {', '.join(sorted(known))})")


def params_of(sc, extra: list[str] = ()) -> tuple[dict[str, float], dict[str, float]]:
    """(PARAM_SETs, start-up parameters) from the scenario's [autopilot] and ``NAME=VALUE`` texts."""
    try:
        sec = sections.autopilot_section(sc)
        out: dict[str, float] = {}
        if sec.controller is not None:
            out["CTL_TYPE"] = float(sec.ctl_type())
        out.update(sec.params)
        for text in extra:
            k, v = sections.param_assignment(text)
            out[k] = v
    except ValueError as e:      # ScenarioError is a ValueError; so are param_assignment's
        raise ScenarioPlanError(str(e)) from None
    boot = {k: v for k, v in out.items() if k in sections.BOOT_ONLY}
    return {k: v for k, v in out.items() if k not in sections.BOOT_ONLY}, boot


def frame_of(sc, boot: dict[str, float]) -> PlaneFrame:
    return sections.home_frame(sc, boot.get("NAV_PLANE_HDG"))


def _item(frame: PlaneFrame, command: int, params: tuple, x_m: float, z_m: float) -> Item:
    lat, lon, _ = frame.to_global(x_m, z_m)
    return Item(F_GLOBAL_REL_INT, command, tuple(float(p) for p in params), lat, lon, float(z_m))


def mission_of(sc, frame: PlaneFrame) -> list[Item]:
    where = sc.path
    sec = _table(where, "mission", sc.foreign.get("mission", {}))
    _only(where, "mission", sec, {"items"})
    items: list[Item] = []
    x_prev = float(sc.values["initial"]["x_m"])
    for i, it in enumerate(_list(where, "mission.items", sec.get("items", []))):
        key = f"mission.items[{i}]"
        it = _table(where, key, it)
        cmd = it.get("command")
        if cmd not in _MISSION_KEYS:
            raise ScenarioPlanError(f"{where}: key '{key}.command' = {cmd!r}: must be one of "
                                    f"{', '.join(_MISSION_KEYS)}")
        need, may = _MISSION_KEYS[cmd]
        for k in need:
            if k not in it:
                raise ScenarioPlanError(f"{where}: key '{key}.{k}' is missing (a {cmd} needs {', '.join(sorted(need))})")
        _only(where, key, it, need | may | {"command"})
        num = {k: _number(where, f"{key}.{k}", it[k]) for k in it if k != "command"}
        x = num.get("x_m", x_prev)
        if cmd == "takeoff":
            items.append(_item(frame, 22, (0, 0, 0, math.nan), x, num["z_m"]))
        elif cmd == "waypoint":
            items.append(_item(frame, 16, (num.get("hold_s", 0.0), num.get("acceptance_radius_m", 0.0), 0, math.nan),
                               x, num["z_m"]))
        elif cmd == "loiter_time":
            items.append(_item(frame, 19, (num["time_s"], 0, 0, math.nan), x, num["z_m"]))
        elif cmd == "change_speed":
            items.append(Item(2, 178, (1.0, num["speed_mps"], -1.0, 0.0), 0.0, 0.0, 0.0))
        elif cmd == "land":
            items.append(_item(frame, 21, (0, 0, 0, math.nan), x, 0.0))
        else:
            items.append(Item(2, 20, (0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0))
        x_prev = x
    return items


def fence_of(sc, frame: PlaneFrame) -> list[Item]:
    """The fence items of ``[fence]``, validated as the simulator reads its obstacles
    (``tandem_common.obstacles.fence_entries``): circles, then polygons, in the file's order."""
    try:
        entries = fence_entries(sc.foreign.get("fence", {}), sc.path)
    except ScenarioError as e:
        raise ScenarioPlanError(str(e)) from None
    items: list[Item] = []
    for e in entries:
        sh = e.shape
        if isinstance(sh, Circle):
            items.append(_item(frame, 5003 if e.inclusion else 5004, (sh.radius_m, 0, 0, 0), sh.x_m, sh.z_m))
        else:
            for vx, vz in sh.vertices:
                items.append(_item(frame, 5001 if e.inclusion else 5002, (len(sh.vertices), 0, 0, 0), vx, vz))
    return items


def rally_of(sc, frame: PlaneFrame) -> list[Item]:
    where = sc.path
    sec = _table(where, "rally", sc.foreign.get("rally", {}))
    _only(where, "rally", sec, {"points"})
    items = []
    for i, pt in enumerate(_list(where, "rally.points", sec.get("points", []))):
        key = f"rally.points[{i}]"
        pt = _table(where, key, pt)
        _only(where, key, pt, {"x_m", "z_m"})
        for k in ("x_m", "z_m"):
            if k not in pt:
                raise ScenarioPlanError(f"{where}: key '{key}.{k}' is missing")
        items.append(_item(frame, 5100, (0, 0, 0, 0), _number(where, f"{key}.x_m", pt["x_m"]),
                           _number(where, f"{key}.z_m", pt["z_m"])))
    return items


def from_scenario(sc, extra_params: list[str] = ()) -> GroundPlan:
    """Everything the ground station sends for this scenario (ScenarioPlanError on a fault)."""
    params, boot = params_of(sc, extra_params)
    frame = frame_of(sc, boot)
    return GroundPlan(params, boot, {MISSION: mission_of(sc, frame), FENCE: fence_of(sc, frame),
                                     RALLY: rally_of(sc, frame)})
