"""What a planned mission keeps: its plans, not its search (the soak's memory growth, issue 14).

Before: each sample the planner drew was a row view of its draw buffer, so every connection to
a sample kept a whole buffer (64 groups of 32 draws) alive: 40-70 MB for one of bench/soak.py's
missions, held until the next mission replaced it; and the commander kept each leg's search
(nodes, connections, clearance grid) after its plan was made."""
import platform
import sys

import numpy as np

from autopilot import params as P
from autopilot.commander import mission as MI
from autopilot.commander.commander import Commander
from autopilot.planning import mission_plan as MP
from autopilot.planning.rrt_star import Planner
from tandem_common.memory import release_free_memory


def item(seq, command, x=None, z=None, params=(0.0, 0.0, 0.0, 0.0)):
    raw = MI.RawItem(seq, 6, command, 0, 1, tuple(params), 0.0, 0.0, 0.0)
    return MI.Item(raw, x, z)


# a mission of bench/soak.py's kind: take-off, three waypoints, back, land
SOAK_MISSION = [item(0, MI.NAV_TAKEOFF, None, 5.0), item(1, MI.NAV_WAYPOINT, -13.09, 8.69),
                item(2, MI.NAV_WAYPOINT, 17.37, 4.61), item(3, MI.NAV_WAYPOINT, -9.43, 9.16),
                item(4, MI.NAV_WAYPOINT, 0.0, 5.0), item(5, MI.NAV_LAND, 0.0, 0.0)]


def test_a_sample_owns_its_values_it_is_not_a_view_of_the_draw_buffer():
    mp = MP.MissionPlan.for_mission(SOAK_MISSION, 0, 0.0, 0.0, [], P.ParamStore({}))
    mp.step(1)
    planner = mp.legs[0].planner
    assert isinstance(planner, Planner)
    drawn = 0
    for _ in range(40):
        s = planner._sample()
        if s is not None:
            drawn += 1
            assert s.base is None and not np.shares_memory(s, planner._buf_S)
    assert drawn > 10


def test_the_commander_lets_each_search_go_once_its_plan_is_reported():
    c = Commander(P.ParamStore({"PLN_ITER": 40, "PLN_ITER_TICK": 20}))
    c.set_mission(SOAK_MISSION)
    t = 0.0
    for _ in range(40):                                  # on the ground, disarmed: planning ahead
        c.step(t, 0.0, 0.0, 0.0)
        t += 0.004
    mp = c._mplan
    assert mp.finished
    assert [e.fields["state"] for e in c.events if e.kind == "plan"] == ["planned"] * len(mp.legs)
    assert sum(e.fields["nodes"] for e in c.events if e.kind == "plan") > len(mp.legs)
    assert all(lp.plan is not None and lp.planner is None for lp in mp.legs)
    c.arm(t)
    c.start_mission(t, 0.0, 0.0)                         # flown from the plans alone
    assert isinstance(c.source, MP.PlannedLeg)


def test_freed_memory_is_given_back_where_the_c_library_can():
    glibc = sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"
    assert release_free_memory() is glibc
