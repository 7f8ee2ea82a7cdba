"""The flight modes, one vocabulary for the vehicle and every tool, and their MAVLink numbers.

``Mode`` names the vehicle's modes (PX4's names; ``str`` values, so ``Mode.HOLD == "HOLD"`` and
logs and JSON carry the plain name). ``STANDBY`` is disarmed on the ground, ``LANDED`` armed on the
ground at idle, ``REFERENCE`` a built-in reference such as the paper's eq. 42 circle.

The vehicle reports PX4's custom-mode layout (``custom_mode = main << 16 | sub << 24``), which
MAVSDK and QGroundControl read for a generic autopilot. It accepts PX4's layout and ArduCopter's
mode numbers (what pymavlink and MAVProxy send for a non-PX4 autopilot): a custom mode below
65536 can never be a PX4-layout value, so both are understood without ambiguity.
"""
from __future__ import annotations

from enum import StrEnum


class Mode(StrEnum):
    STANDBY = "STANDBY"
    TAKEOFF = "TAKEOFF"
    HOLD = "HOLD"
    REFERENCE = "REFERENCE"
    MISSION = "MISSION"
    RTL = "RTL"
    LAND = "LAND"
    LANDED = "LANDED"
    OFFBOARD = "OFFBOARD"


STANDBY, TAKEOFF, HOLD, REFERENCE, MISSION = Mode.STANDBY, Mode.TAKEOFF, Mode.HOLD, Mode.REFERENCE, Mode.MISSION
RTL, LAND, LANDED, OFFBOARD = Mode.RTL, Mode.LAND, Mode.LANDED, Mode.OFFBOARD

# PX4 main modes and AUTO sub-modes
PX4_MANUAL, PX4_ALTCTL, PX4_POSCTL, PX4_AUTO, PX4_ACRO, PX4_OFFBOARD, PX4_STABILIZED = 1, 2, 3, 4, 5, 6, 7
PX4_AUTO_READY, PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER, PX4_AUTO_MISSION, PX4_AUTO_RTL, PX4_AUTO_LAND = 1, 2, 3, 4, 5, 6


def px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


# what the vehicle reports for each of its modes
REPORTED = {
    STANDBY: px4(PX4_AUTO, PX4_AUTO_READY), TAKEOFF: px4(PX4_AUTO, PX4_AUTO_TAKEOFF),
    HOLD: px4(PX4_AUTO, PX4_AUTO_LOITER), REFERENCE: px4(PX4_AUTO, PX4_AUTO_MISSION),
    MISSION: px4(PX4_AUTO, PX4_AUTO_MISSION), RTL: px4(PX4_AUTO, PX4_AUTO_RTL),
    LAND: px4(PX4_AUTO, PX4_AUTO_LAND), LANDED: px4(PX4_AUTO, PX4_AUTO_READY), OFFBOARD: px4(PX4_OFFBOARD),
}

_PX4_REQUEST = {
    (PX4_AUTO, PX4_AUTO_TAKEOFF): TAKEOFF, (PX4_AUTO, PX4_AUTO_LOITER): HOLD, (PX4_AUTO, PX4_AUTO_MISSION): MISSION,
    (PX4_AUTO, PX4_AUTO_RTL): RTL, (PX4_AUTO, PX4_AUTO_LAND): LAND, (PX4_POSCTL, 0): HOLD, (PX4_ALTCTL, 0): HOLD,
    (PX4_OFFBOARD, 0): OFFBOARD,
}
# ArduCopter: 3 AUTO, 4 GUIDED, 5 LOITER, 6 RTL, 9 LAND, 16 POSHOLD, 17 BRAKE
_ARDU_REQUEST = {3: MISSION, 4: HOLD, 5: HOLD, 6: RTL, 9: LAND, 16: HOLD, 17: HOLD}
NAMES = {"TAKEOFF": TAKEOFF, "HOLD": HOLD, "LOITER": HOLD, "POSCTL": HOLD, "GUIDED": HOLD, "AUTO": MISSION,
         "MISSION": MISSION, "RTL": RTL, "LAND": LAND, "OFFBOARD": OFFBOARD}


def requested_mode(custom_mode: int) -> str | None:
    """The vehicle mode a ``custom_mode`` asks for (PX4 layout or ArduCopter number), or None."""
    custom_mode = int(custom_mode)
    if custom_mode >= 65536:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return _PX4_REQUEST.get((main, sub if main == PX4_AUTO else 0))
    return _ARDU_REQUEST.get(custom_mode)
