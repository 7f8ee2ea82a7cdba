"""The kinds of the autopilot's events: what the flight log's ``/autopilot/events`` channel and
the autopilot's end-of-session summary carry in ``kind``, and what the analysis reads (never the
text). Each event also has its ``text`` (what goes out as STATUSTEXT) and a few ``fields``:

- ``mode_change``: ``from``, ``to`` (``Mode`` names);
- ``item_reached``, ``item_passed_over``: ``seq``;
- ``plan``: the mission planner's progress: ``state`` (``planned``: ``leg``, ``seq``, ``cost``,
  ``duration_s``, ``iterations``, ``nodes``, ``first_solution_iteration``, ``path_xz`` (the leg's
  plan as ``[x, z]`` points at 5 Hz); ``failed``: ``leg``, ``seq``, ``why``; ``replan``);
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
    PLAN = "plan"
