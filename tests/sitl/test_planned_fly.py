"""``tandem fly`` of the paper's main mission through the onboard planner, as a user runs it: two
processes over UDP, the obstacles solid in the simulator, the mission uploaded, armed and started
over MAVLink."""
import json
import subprocess
import sys
from pathlib import Path

DATA = Path(__file__).resolve().parent.parent / "data"


def fly(*args):
    return subprocess.run([sys.executable, "-m", "gcs_tools.cli", "fly", *args, "--no-plots", "--json"],
                          capture_output=True, text=True, timeout=600)


def test_paper_main_completes_its_mission_with_positive_clearance(tmp_path):
    """Around the three solid obstacles, the mission completed, the planned legs reported in the
    log and drawn for Foxglove (this was also flown in-process, tests/closed_loop/test_planned_mission.py:
    the same flight, tests/sitl/test_lockstep_equals_fly.py; flown once, here)."""
    import jsonschema

    from autopilot.log.flight_log import SCHEMAS
    from gcs_tools.logs import Log
    r = fly("paper-main", "--out", str(tmp_path / "run"))
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads(r.stdout.splitlines()[-1])
    assert s["mission_completed"] and not s["crashed"]
    # the centre's closest approach to an obstacle's surface: more than half the arm (0.25 m)
    assert s["min_obstacle_clearance_m"] > 0.25
    texts = s["ground_station"]["statustext"]
    assert any(t.startswith("leg 1 (to item 0") and " planned: cost " in t for t in texts), texts
    ap = Log(str(tmp_path / "run" / "autopilot.mcap"))
    plans = [e for e in ap.get("/autopilot/events") if e["kind"] == "plan"]
    assert [e["fields"]["leg"] for e in plans] == [1, 2, 3, 4]
    assert all(e["fields"]["state"] == "planned" and e["fields"]["cost"] > 0 for e in plans)
    scene = ap.get("/autopilot/plan")
    assert [m["entities"][0]["id"] for m in scene] == ["plan-leg-1", "plan-leg-2", "plan-leg-3", "plan-leg-4"]
    for m in scene:                                   # what Foxglove reads: valid against its schema
        jsonschema.validate(m, SCHEMAS["/autopilot/plan"])
        assert len(m["entities"][0]["lines"][0]["points"]) > 2


def test_a_mission_through_an_obstacle_is_refused_at_start_naming_the_leg(tmp_path):
    r = fly(str(DATA / "plan-blocked.toml"), "--out", str(tmp_path / "run"))
    assert r.returncode == 1
    s = json.loads(r.stdout.splitlines()[-1])
    assert any("mission start refused: leg 2 (to item 1 at x = 8.0 m, z = 5.5 m): goal" in p for p in s["problems"]), s
    assert not s["crashed"] and s["ground_station"]["reached"] == []
