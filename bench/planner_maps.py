"""The maps of the planner benchmark (``bench/planner.py``), as plain data.

Every map lies in the vertical plane of the vehicle: ``x`` forward, ``z`` up, metres. It has a
bounded box ``bounds = (x_min, x_max, z_min, z_max)`` (the inclusion boundary; the ground is at
``z = 0``), exclusion ``circles`` ``(x, z, r)``, exclusion ``polygons`` (vertex lists, counter-
clockwise), and ``start`` and ``goal`` states ``(x, z, xd, zd)`` (both at rest here). The
clearance margin and the vehicle's limits are not part of a map: both planners take them from the
planner's ``World`` defaults (``PLN_*`` parameters), so a map says only where things are.

- ``open``: no obstacle, 40 m forward at 5 m height.
- ``gap``: a wall from the ground to the top of the box at ``x = 20 m``, 1 m thick, with a 3 m gap
  between ``z = 6`` and ``z = 9``; start and goal low on either side.
- ``slalom``: the three circles of the ``paper-main`` fence (8, 5, r 2), (22, 7, r 2.5),
  (33, 1.5, r 1.5) and four more, alternately high and low, so that no straight climb or
  straight line gets through.
- ``corridor``: two blocks leave a 2.5 m high passage 16 m long (``z`` from 5 to 7.5): the only
  way from the low start to the high goal.
"""
from __future__ import annotations

MAPS: dict[str, dict] = {
    "open": {
        "bounds": (-5.0, 45.0, 0.0, 15.0),
        "circles": [],
        "polygons": [],
        "start": (0.0, 5.0, 0.0, 0.0),
        "goal": (40.0, 5.0, 0.0, 0.0),
    },
    "gap": {
        "bounds": (-5.0, 45.0, 0.0, 15.0),
        "circles": [],
        "polygons": [
            [(19.5, 0.0), (20.5, 0.0), (20.5, 6.0), (19.5, 6.0)],     # below the gap
            [(19.5, 9.0), (20.5, 9.0), (20.5, 15.0), (19.5, 15.0)],   # above it
        ],
        "start": (0.0, 3.0, 0.0, 0.0),
        "goal": (40.0, 3.0, 0.0, 0.0),
    },
    "slalom": {
        "bounds": (-5.0, 45.0, 0.0, 15.0),
        "circles": [
            (8.0, 5.0, 2.0), (22.0, 7.0, 2.5), (33.0, 1.5, 1.5),     # the paper-main fence
            (15.0, 2.0, 2.0), (15.0, 11.5, 2.5), (28.0, 11.0, 2.0), (38.0, 9.0, 1.5),
        ],
        "polygons": [],
        "start": (0.0, 5.0, 0.0, 0.0),
        "goal": (40.0, 6.0, 0.0, 0.0),
    },
    "corridor": {
        "bounds": (-5.0, 45.0, 0.0, 15.0),
        "circles": [],
        "polygons": [
            [(12.0, 0.0), (28.0, 0.0), (28.0, 5.0), (12.0, 5.0)],     # floor block
            [(12.0, 7.5), (28.0, 7.5), (28.0, 15.0), (12.0, 15.0)],   # ceiling block
        ],
        "start": (0.0, 2.0, 0.0, 0.0),
        "goal": (40.0, 10.0, 0.0, 0.0),
    },
}


def names() -> list[str]:
    return list(MAPS)
