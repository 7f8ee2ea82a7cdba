"""``COMMAND_LONG``, ``COMMAND_INT`` and ``SET_MODE`` decoded into typed commands (``messages.py``).

``decode(msg, is_int, home)`` gives one of:

- a vehicle command (``Arm``, ``Takeoff``, ``Goto``, ...): the link submits it and ACKs the
  commander's verdict;
- a ``Reply``: a result the decoder can give by itself (a malformed or "no change" command, a
  refused one with its reason, ``UNSUPPORTED``);
- a ``LinkRequest``: a command about the link itself (``REQUEST_MESSAGE``,
  ``SET_MESSAGE_INTERVAL``, ...), served by the link.

Units and frames are settled here (altitudes AMSL or relative, latitude and longitude projected
onto the flight plane); what is allowed is the commander's. A new MAVLink command is one entry in
``DECODERS`` (and, for a new action, a command type and a row of the commander's table).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from tandem_common import modes as M

from .. import messages as C
from .mav import MAVLINK_MSG_ID_PROTOCOL_VERSION, mavlink as m

FORCE_MAGIC = 21196   # MAV_CMD_COMPONENT_ARM_DISARM param2: force
_RELATIVE = (m.MAV_FRAME_GLOBAL_RELATIVE_ALT, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


@dataclass(frozen=True)
class Reply:
    result: int
    text: str | None = None       # a refusal's reason (sent as STATUSTEXT)


@dataclass(frozen=True)
class LinkRequest:
    kind: str                     # "message", "capabilities", "interval"
    message_id: int = -1
    interval_us: float = 0.0
    index: int = 0                # REQUEST_MESSAGE param2 (AVAILABLE_MODES: 0 every mode, else the mode's index)


ACCEPTED = Reply(m.MAV_RESULT_ACCEPTED)
UNSUPPORTED = Reply(m.MAV_RESULT_UNSUPPORTED)


def _int(v: float, default: int = 0) -> int:
    """A command parameter as a whole number; NaN (MAVSDK's 'unused') and inf give the default."""
    return int(round(v)) if math.isfinite(v) else default


def _altitude(z, msg, is_int: bool, home) -> float | None:
    """An altitude above home: relative in a relative frame; otherwise an altitude above the home's
    AMSL altitude is AMSL (PX4, MAVSDK), one below it relative (ArduPilot, MAVProxy)."""
    relative = is_int and msg.frame in _RELATIVE
    return z if relative or z < home.alt_m - 100.0 else z - home.alt_m


def mode_command(custom_mode: int, setpoint_age_s: float):
    """The command a ``custom_mode`` asks for (PX4 layout or ArduCopter number), or a refusal."""
    want = M.requested_mode(custom_mode)
    if want is None:
        return Reply(m.MAV_RESULT_DENIED, f"mode change refused: custom mode {custom_mode} is not a mode of this vehicle")
    if want == M.MISSION:
        return C.MissionStart()
    if want == M.OFFBOARD:
        return C.Offboard(setpoint_age_s)
    return {M.TAKEOFF: C.Takeoff, M.HOLD: C.Hold, M.RTL: C.Rtl, M.LAND: C.Land}[want]()


def _arm(p, msg, is_int, home, ctx):
    """param1 exactly 1 (arm) or 0 (disarm): NaN, inf or anything else is refused, never read as a
    disarm; force only with param2 exactly 21196 (as PX4 and ArduPilot compare it)."""
    if p[0] not in (0.0, 1.0):           # NaN compares unequal to both
        return Reply(m.MAV_RESULT_DENIED, f"arm/disarm refused: param1 = {p[0]} (1 arm, 0 disarm)")
    force = p[1] == FORCE_MAGIC
    return C.Arm(force) if p[0] == 1.0 else C.Disarm(force)


def _takeoff(p, msg, is_int, home, ctx):
    z = p[6]
    alt = _altitude(z, msg, is_int, home) if z is not None and math.isfinite(z) and z != 0.0 else None
    return C.Takeoff(alt)


def _termination(p, msg, is_int, home, ctx):   # rotors off at once, wherever the vehicle is (PX4)
    return C.Terminate() if math.isfinite(p[0]) and p[0] > 0.5 else ACCEPTED


def _reposition(p, msg, is_int, home, ctx):
    """DO_REPOSITION: fly to a global position projected onto the plane, then hold (PX4)."""
    speed, x, y, z = p[0], p[4], p[5], p[6]
    lat, lon = (x * 1e-7, y * 1e-7) if is_int else (x, y)
    tx, cross = None, 0.0
    if math.isfinite(lat) and math.isfinite(lon) and not (lat == 0.0 and lon == 0.0):
        tx, cross, _ = home.to_plane(lat, lon, home.alt_m)
    tz = _altitude(z, msg, is_int, home) if z is not None and math.isfinite(z) else None
    sp = float(speed) if math.isfinite(speed) and speed > 0.0 else None
    return C.Goto(tx, tz, sp, cross)


def _pause_continue(p, msg, is_int, home, ctx):   # PX4: pause holds, continue resumes the mission
    if _int(p[0], -1) == 0:
        return C.Hold()
    if _int(p[0], -1) == 1:
        return C.MissionStart()
    return Reply(m.MAV_RESULT_DENIED, f"pause/continue refused: param1 = {p[0]} (0 pause, 1 continue)")


def _change_speed(p, msg, is_int, home, ctx):
    if not math.isfinite(p[1]) or p[1] == -2:
        return ACCEPTED      # "no change"
    return C.ChangeSpeed(None if p[1] == -1 else float(p[1]))


def _set_mode(p, msg, is_int, home, ctx):
    main, sub = _int(p[1]), _int(p[2])
    # PX4 (main, sub) when a sub mode is given or the base mode carries a flag besides
    # CUSTOM_MODE_ENABLED (MAVSDK sends 1|128 when armed; pymavlink's and MAVProxy's PX4 table,
    # used since the vehicle says MAV_AUTOPILOT_PX4, sends e.g. 81 for POSCTL, 29 for OFFBOARD);
    # otherwise an ArduCopter number (pymavlink's set_mode_apm sends 1)
    px4_style = sub != 0 or (_int(p[0]) & ~m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    return mode_command(M.px4(main, sub) if px4_style else main, ctx)


def _interval(p, msg, is_int, home, ctx):
    return LinkRequest("interval", _int(p[0], -1), p[1] if math.isfinite(p[1]) else 0.0)


DECODERS = {
    m.MAV_CMD_COMPONENT_ARM_DISARM: _arm,
    m.MAV_CMD_NAV_TAKEOFF: _takeoff,
    m.MAV_CMD_NAV_LAND: lambda *a: C.Land(),
    m.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda *a: C.Rtl(),
    m.MAV_CMD_NAV_LOITER_UNLIM: lambda *a: C.Hold(),
    m.MAV_CMD_DO_SET_HOME: lambda *a: Reply(m.MAV_RESULT_DENIED, "set home refused: home is the origin of the flight "
                                                                 "plane, fixed at start-up (the scenario's [home])"),
    m.MAV_CMD_DO_FLIGHTTERMINATION: _termination,
    m.MAV_CMD_DO_REPOSITION: _reposition,
    m.MAV_CMD_DO_PAUSE_CONTINUE: _pause_continue,
    m.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
    m.MAV_CMD_MISSION_START: lambda *a: C.MissionStart(),
    m.MAV_CMD_DO_SET_MISSION_CURRENT: lambda p, *a: C.SetCurrent(_int(p[0], -1)),
    m.MAV_CMD_DO_SET_MODE: _set_mode,
    m.MAV_CMD_REQUEST_MESSAGE: lambda p, *a: LinkRequest("message", _int(p[0], -1), index=_int(p[1])),
    m.MAV_CMD_REQUEST_PROTOCOL_VERSION: lambda *a: LinkRequest("message", MAVLINK_MSG_ID_PROTOCOL_VERSION),
    m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda *a: LinkRequest("capabilities"),
    m.MAV_CMD_SET_MESSAGE_INTERVAL: _interval,
}


def decode(msg, params: tuple, is_int: bool, home, setpoint_age_s: float):
    """One COMMAND_LONG / COMMAND_INT; ``params`` = (param1..param7), x y z for COMMAND_INT;
    ``setpoint_age_s``: wall time since the last offboard setpoint (a mode change to OFFBOARD)."""
    f = DECODERS.get(msg.command)
    return UNSUPPORTED if f is None else f(params, msg, is_int, home, setpoint_age_s)
