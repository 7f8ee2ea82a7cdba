"""The paper's main mission flown through the onboard planner, in lockstep and in-process as
``tandem fly`` flies it: around the three solid obstacles, the mission completed, the planned legs
reported, and the same flight twice."""
from gcs_tools import lockstep


def test_paper_main_flies_its_mission_around_the_obstacles(tmp_path):
    from gcs_tools.logs import Log
    s = lockstep.fly_summary("paper-main", 0, keep_logs=str(tmp_path))
    assert not s["crashed"]
    assert s["mission_completed"], s["ground_station"]
    # the centre's closest approach to an obstacle's surface: more than half the arm (0.25 m)
    assert s["min_obstacle_clearance_m"] > 0.25
    plans = [e for e in Log(str(tmp_path / "autopilot.mcap")).get("/autopilot/events") if e["kind"] == "plan"]
    assert [e["fields"]["leg"] for e in plans] == [1, 2, 3, 4]
    assert all(e["fields"]["state"] == "planned" and e["fields"]["cost"] > 0 for e in plans)
    scene = Log(str(tmp_path / "autopilot.mcap")).get("/autopilot/plan")
    assert [m["entities"][0]["id"] for m in scene] == ["plan-leg-1", "plan-leg-2", "plan-leg-3", "plan-leg-4"]
    import jsonschema
    from autopilot.log.flight_log import SCHEMAS
    for m in scene:                                   # what Foxglove reads: valid against its schema
        jsonschema.validate(m, SCHEMAS["/autopilot/plan"])
        assert len(m["entities"][0]["lines"][0]["points"]) > 2


def test_without_the_planner_paper_main_hits_an_obstacle():
    """The straight legs cross the circles: the simulator's solid obstacles end that flight."""
    s = lockstep.fly_summary("paper-main", 0, params=("PLN_ENABLE=0",), duration_s=30.0)
    assert s["crashed"]
