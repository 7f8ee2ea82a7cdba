"""paper-main without its onboard planner, in lockstep and in-process as ``tandem fly`` flies it.
The mission flown through the planner (around the three solid obstacles, completed, the planned legs
reported) is tests/sitl/test_planned_fly.py's, flown once over UDP as a user runs it (it was flown
here too, the same flight: tests/sitl/test_lockstep_equals_fly.py); in the quick tier,
tests/closed_loop/test_replan_est_flight.py completes it with a heavier payload."""
from gcs_tools import lockstep


def test_without_the_planner_paper_main_hits_an_obstacle():
    """The straight legs cross the circles: the simulator's solid obstacles end that flight."""
    s = lockstep.fly_summary("paper-main", 0, params=("PLN_ENABLE=0",), duration_s=30.0)
    assert s["crashed"]
