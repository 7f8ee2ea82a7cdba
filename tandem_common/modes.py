"""The flight modes, one vocabulary for the vehicle and every tool, and their MAVLink numbers.

``Mode`` names the vehicle's modes (PX4's names; ``str`` values, so ``Mode.HOLD == "HOLD"`` and
logs and JSON carry the plain name). ``STANDBY`` is disarmed on the ground, ``LANDED`` armed on the
ground at idle, ``REFERENCE`` a built-in reference such as the paper's eq. 42 circle.

How ground stations name them: the vehicle says ``MAV_AUTOPILOT_PX4`` in its HEARTBEAT and
reports PX4's custom-mode layout (``custom_mode = main << 16 | sub << 24``). A ground station picks
its table of mode names by the autopilot type: for ``MAV_AUTOPILOT_PX4`` pymavlink
(``mavutil.mode_string_v10``, so MAVProxy and pymavlink scripts), MAVSDK and QGroundControl all
decode PX4's layout; for ``MAV_AUTOPILOT_GENERIC`` (what the vehicle said before) pymavlink and
MAVProxy read a quadrotor's custom mode as an ArduCopter number and printed ``Mode(17039360)``,
while MAVSDK read PX4's layout. No other choice is named right by all three: ArduPilot's numbers
with ``MAV_AUTOPILOT_ARDUPILOTMEGA`` would be, but would make MAVSDK and QGroundControl treat the
vehicle as ArduPilot (its parameters, its mission conventions), which it is not. The trade-off:
a ground station now treats the vehicle as PX4. MAVSDK sets some behaviour by PX4 parameter
names (``set_takeoff_altitude`` is ``MIS_TAKEOFF_ALT``): the parameter protocol serves those few
as aliases (``autopilot/link/param_proto.py``); QGroundControl's PX4 pages may look for other PX4
parameters (not tried here). MAVProxy's ``mode NAME`` command fails for any PX4 autopilot
(pymavlink hands its PX4 table's tuple on as a number: "required argument is not a float"):
MAVProxy users change modes with commands (``long MISSION_START``, ``takeoff 3``, ``long
NAV_RETURN_TO_LAUNCH``, ``long NAV_LAND``). The vehicle still accepts ArduCopter's numbers
(``SET_MODE``, and ``MAV_CMD_DO_SET_MODE`` with the plain custom-mode flag) for scripts.

Two modes have no PX4 name. ``REFERENCE`` is reported as PX4's first external AUTO sub-mode
(``AUTO`` / 11, the slot PX4 gives modes it does not define itself, whose names come from
``AVAILABLE_MODES``): tools that read the standard-modes messages and ``tandem`` show REFERENCE,
pymavlink and MAVProxy print ``UNKNOWN`` and MAVSDK ``Unknown`` -- rather than calling it MISSION,
which it is not (no mission items, no ``MISSION_CURRENT`` progress). ``STANDBY`` and ``LANDED``
are PX4's ``AUTO.READY`` (MAVSDK: Ready; pymavlink's table lacks it: ``UNKNOWN``), told apart by
the armed flag.

The MAVLink standard-modes messages (``AVAILABLE_MODES``, ``CURRENT_MODE``) carry ``STANDARD``
(``MAV_STANDARD_MODE`` where one fits) and ``AVAILABLE``, one entry per reported custom mode, with
our names in ``mode_name``.

The vehicle accepts PX4's layout and ArduCopter's mode numbers (what pymavlink and MAVProxy send
for a non-PX4 autopilot): a custom mode below 65536 can never be a PX4-layout value, so both are
understood without ambiguity.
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
PX4_AUTO_EXTERNAL1 = 11          # PX4's first sub-mode for modes it does not define (named by AVAILABLE_MODES)


def px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


# what the vehicle reports for each of its modes
REPORTED = {
    STANDBY: px4(PX4_AUTO, PX4_AUTO_READY), TAKEOFF: px4(PX4_AUTO, PX4_AUTO_TAKEOFF),
    HOLD: px4(PX4_AUTO, PX4_AUTO_LOITER), REFERENCE: px4(PX4_AUTO, PX4_AUTO_EXTERNAL1),
    MISSION: px4(PX4_AUTO, PX4_AUTO_MISSION), RTL: px4(PX4_AUTO, PX4_AUTO_RTL),
    LAND: px4(PX4_AUTO, PX4_AUTO_LAND), LANDED: px4(PX4_AUTO, PX4_AUTO_READY), OFFBOARD: px4(PX4_OFFBOARD),
}

# MAV_STANDARD_MODE (MAVLink common): POSITION_HOLD 1, SAFE_RECOVERY 5 (RTL), MISSION 6, LAND 7, TAKEOFF 8;
# the others are NON_STANDARD (0)
STD_NON_STANDARD, STD_POSITION_HOLD, STD_SAFE_RECOVERY, STD_MISSION, STD_LAND, STD_TAKEOFF = 0, 1, 5, 6, 7, 8
STANDARD = {HOLD: STD_POSITION_HOLD, RTL: STD_SAFE_RECOVERY, MISSION: STD_MISSION, LAND: STD_LAND,
            TAKEOFF: STD_TAKEOFF}
# AVAILABLE_MODES: one entry per reported custom mode, in this order (STANDBY stands for LANDED
# too: the same AUTO.READY); the flag: a ground station cannot ask for it (MAV_MODE_PROPERTY_NOT_USER_SELECTABLE)
AVAILABLE = ((STANDBY, False), (TAKEOFF, True), (HOLD, True), (MISSION, True), (REFERENCE, False), (RTL, True),
             (LAND, True), (OFFBOARD, True))
assert sorted(REPORTED[mode] for mode, _ in AVAILABLE) == sorted(set(REPORTED.values()))


def by_custom_mode(custom_mode: int, armed: bool | None = None) -> Mode | None:
    """The mode a reported ``custom_mode`` is (``armed``: the heartbeat's armed flag, which tells
    LANDED from STANDBY), or None for a value the vehicle never reports."""
    if custom_mode == REPORTED[STANDBY]:
        return LANDED if armed else STANDBY
    return _BY_REPORTED.get(int(custom_mode))


_BY_REPORTED = {v: mode for mode, v in REPORTED.items() if mode not in (STANDBY, LANDED)}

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
