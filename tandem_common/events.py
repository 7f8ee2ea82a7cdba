"""The kinds of the autopilot's events: what the flight log's ``/autopilot/events`` channel and
the autopilot's end-of-session summary carry in ``kind``, and what the analysis reads (never the
text). Each event also has its ``text`` (what goes out as STATUSTEXT) and a few ``fields``:

- ``mode_change``: ``from``, ``to`` (``Mode`` names);
- ``item_reached``, ``item_passed_over``: ``seq``;
- ``armed``, ``disarmed``, ``mission_complete``, ``landed``, ``fault``, ``failsafe``.
"""
from __future__ import annotations

from enum import StrEnum


class EventKind(StrEnum):
    MODE_CHANGE = "mode_change"
    ARMED = "armed"
    DISARMED = "disarmed"
    ITEM_REACHED = "item_reached"
    ITEM_PASSED_OVER = "item_passed_over"
    MISSION_COMPLETE = "mission_complete"
    LANDED = "landed"
    FAULT = "fault"
    FAILSAFE = "failsafe"
