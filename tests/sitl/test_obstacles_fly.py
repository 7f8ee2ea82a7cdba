"""`tandem fly` among solid obstacles: ``mission_completed`` and ``min_obstacle_clearance_m`` in
its summary and its human output; a flight into an exclusion circle is a crash (exit 3), from
scenarios of this folder's ``data`` (not the built-in ones)."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from gcs_tools.fly import fly
from gcs_tools.logs import Log

DATA = Path(__file__).resolve().parent.parent / "data"


def test_a_clear_mission_is_completed_and_its_clearance_measured(tmp_path):
    s = fly(str(DATA / "obstacle-mission.toml"), out=str(tmp_path / "run"), plots=False, timeout_s=120)
    assert s["problems"] == [] and not s["crashed"] and s["mission_completed"] is True, s
    # the circle (3, 8) r 1 over a path flown at 3 to 4 m: about 3.5 m, never less than 2.5
    c = s["min_obstacle_clearance_m"]
    assert 2.5 < c < 4.0
    truth = Log(s["logs"]["simulator"]).get("/sim/truth")
    assert c == pytest.approx(min(((r["x_m"] - 3.0) ** 2 + (r["z_m"] - 8.0) ** 2) ** 0.5 for r in truth) - 1.0, abs=0.02)


def test_cut_short_the_mission_is_not_completed(tmp_path):
    s = fly(str(DATA / "obstacle-mission.toml"), out=str(tmp_path / "run"), plots=False, timeout_s=120,
            sets=["scenario.duration_s=6"])
    assert s["problems"] == [] and s["mission_completed"] is False and not s["ground_station"]["landed"]


def test_a_scenario_without_fence_has_no_clearance(tmp_path):
    s = fly("hover", out=str(tmp_path / "run"), plots=False, sets=["scenario.duration_s=3"])
    assert s["min_obstacle_clearance_m"] is None and s["mission_completed"] is False


def test_flying_into_an_obstacle_is_a_crash(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "fly", str(DATA / "obstacle-crash.toml"),
                        "--no-plots", "--out", str(out)], capture_output=True, text=True, timeout=180)
    assert r.returncode == 3, r.stdout + r.stderr
    assert "CRASHED" in r.stdout and "obstacles: closest approach of the path's centre" in r.stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["crashed"] and isinstance(s["mission_completed"], bool)
    crash = [e for e in Log(str(out / "sim.mcap")).get("/sim/events") if e["event"] == "crash"]
    assert crash and crash[0]["obstacle"] == "fence.circles[0]"
    # the arm stopped the centre short of the circle (r 0.8): it came within the half arm, not inside
    assert 0.0 <= s["min_obstacle_clearance_m"] < 0.5
    logs = [m["message"] for m in Log(str(out / "sim.mcap")).get("/sim/log")]
    assert any(m.startswith("crash:") and "obstacle=fence.circles[0]" in m for m in logs)
