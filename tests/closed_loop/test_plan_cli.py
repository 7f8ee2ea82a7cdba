"""``tandem plan``: the vehicle's own planner on a scenario, without flying."""
import json
import subprocess
import sys
from pathlib import Path

DATA = Path(__file__).resolve().parent.parent / "data"


def plan(*args):
    return subprocess.run([sys.executable, "-m", "gcs_tools.cli", "plan", *args], capture_output=True, text=True,
                          timeout=300)


def test_plan_prints_the_mission_plan_as_json_the_same_twice():
    r = plan("paper-main", "--budget", "150", "--seed", "1", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ("cost", "duration_s", "first_solution_s", "iterations", "nodes", "samples", "min_clearance_m",
                "max_thrust_n", "max_pitch_rad"):
        assert key in out
    assert out["budget"] == 150 and out["seed"] == 1 and out["iterations"] == 4 * 150 and len(out["legs"]) == 4
    assert out["cost"] > out["duration_s"] > 0 and out["first_solution_s"] <= out["plan_wall_s"]
    t = [s[0] for s in out["samples"]]
    assert t[0] == 0.0 and abs(t[-1] - out["duration_s"]) < 1e-3 and all(b >= a for a, b in zip(t, t[1:]))
    assert all(len(s) == 7 for s in out["samples"])
    assert out["min_clearance_m"] > 0.25                      # half the arm, at least, from every surface
    assert out["max_thrust_n"] <= 2 * 80.0 * 0.85 + 1e-6      # PLN_THR_MARGIN of 2 c_t T_max
    again = json.loads(plan("paper-main", "--budget", "150", "--seed", "1", "--json").stdout)
    assert again["samples"] == out["samples"] and again["cost"] == out["cost"]


def test_plan_prints_a_table_for_people():
    r = plan("paper-main", "--budget", "60")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("paper-main: cost ") and "leg 4 to item 3 at x = 40.0 m, z = 6.0 m" in r.stdout
    assert "t_s       x_m       z_m" in r.stdout


def test_a_waypoint_inside_an_obstacle_is_a_clear_error_and_exit_2():
    r = plan(str(DATA / "plan-blocked.toml"))
    assert r.returncode == 2 and r.stdout == ""
    assert "plan-blocked.toml: leg 2 (to item 1 at x = 8.0 m, z = 5.5 m): goal" in r.stderr
    assert "Traceback" not in r.stderr
    r = plan("no-such-scenario")
    assert r.returncode == 2 and "no-such-scenario" in r.stderr and "Traceback" not in r.stderr
    r = plan("paper-main", "--param", "PLN_ITER=0")
    assert r.returncode == 2 and "PLN_ITER" in r.stderr and "Traceback" not in r.stderr
