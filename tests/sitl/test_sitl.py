"""Two-process SITL over real UDP: tandem fly starts tandem-sim and tandem-autopilot."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from gcs_tools.fly import fly
from gcs_tools.logs import Log

STEP = str(Path(__file__).parent.parent / "data" / "step.toml")


def _near(log, topic, t0, t1):
    return [r for r in log.get(topic) if t0 <= r["t_s"] <= t1]


@pytest.mark.parametrize("controller", ["full", "pid"])
def test_takeoff_hold_and_step_with_the_ekf_in_the_loop(tmp_path, controller):
    s = fly(STEP, controller=controller, seed=1, out=str(tmp_path / controller))
    assert s["problems"] == [] and s["exit_codes"] == {"simulator": 0, "autopilot": 0}
    assert not s["crashed"] and s["faults"] == 0
    ap = Log(s["logs"]["autopilot"])
    hold = _near(ap, "/autopilot/truth", 6.5, 8.0)            # climbed to 3 m and holds
    assert hold and all(abs(r["z_m"] - 3.0) < 0.4 and abs(r["x_m"]) < 0.4 for r in hold)
    after = _near(ap, "/autopilot/truth", 13.0, 16.0)         # the 2 m step in x, settled
    assert after and all(abs(r["x_m"] - 2.0) < 0.3 and abs(r["z_m"] - 3.0) < 0.3 for r in after)
    est = _near(ap, "/autopilot/estimate", 5.0, 16.0)
    truth = {r["t_s"]: r for r in ap.get("/autopilot/truth")}
    errs = [abs(r["x"][0] - truth[r["t_s"]]["x_m"]) + abs(r["x"][1] - truth[r["t_s"]]["z_m"]) for r in est]
    assert max(errs) < 0.5                                    # the EKF follows the truth
    modes = [r["message"] for r in ap.get("/autopilot/log")]
    assert "armed" in modes and "mode STANDBY -> TAKEOFF" in modes and "mode HOLD -> REFERENCE" in modes


def test_fly_json_summary_and_determinism(tmp_path):
    def run(out):
        p = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "fly", STEP, "--seed", "3", "--json",
                            "--out", str(tmp_path / out), "--set", "scenario.duration_s=10"],
                           capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, p.stderr
        return json.loads(p.stdout.strip().splitlines()[-1])
    a, b = run("a"), run("b")
    for key in ("scenario", "controller", "seed", "sim_time_s", "wall_time_s", "real_time_factor",
                "rms_position_error_m", "max_position_error_m", "phases", "parameter_estimates", "crashed"):
        assert key in a
    assert a["scenario"] == "step" and a["controller"] == "full" and a["seed"] == 3 and a["sim_time_s"] == 10.0
    assert a["phases"][0].keys() >= {"name", "t_start_s", "t_end_s", "rms_position_error_m", "max_position_error_m"}
    pe = a["parameter_estimates"]
    assert len(pe["a_out_hat"]) == 2 and len(pe["a_in_true"]) == 2
    # lockstep: the same seed gives the same flight, bit for bit
    for key in ("rms_position_error_m", "max_position_error_m", "parameter_estimates"):
        assert a[key] == b[key]
    assert Path(a["logs"]["autopilot"]).read_bytes() != b""


def test_a_plant_change_splits_the_phases(tmp_path):
    s = fly("paper-appendix-robust", seed=0, out=str(tmp_path / "r"),
            sets=["scenario.duration_s=8", "plant_change=[{t_s = 4.0, m_p_kg = 1.0, l_p_m = 0.3, c_t = 0.92}]"])
    assert s["problems"] == [] and not s["crashed"]
    assert [p["name"] for p in s["phases"]] == ["before change", "after change 1"]
    assert s["phases"][1]["t_start_s"] == 4.0
    # the true parameters after the change: a_out = [(3+1)/0.92, 1.57/0.92]
    assert s["parameter_estimates"]["a_out_true"] == pytest.approx([4.0 / 0.92, 1.57 / 0.92])
    assert s["rms_position_error_m"] < 0.5


def test_a_process_that_fails_makes_fly_fail(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[wind]\nintensity = -1\n")
    p = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "fly", str(bad), "--out", str(tmp_path / "x")],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode != 0
    assert "wind.intensity" in p.stderr and "Traceback" not in p.stderr


def test_sitl_uploads_the_scenario_s_lists_for_the_ground_station(tandem_sitl):
    """`tandem sitl paper-main` (the pytest plugin's vehicle, lockstep max): its obstacles and
    mission are on the vehicle when it says ready, and it stops cleanly."""
    from gcs_tools.client import Vehicle, mission_download
    from gcs_tools.missionfile import FENCE, MISSION
    from gcs_tools.pytest_plugin import stop
    run = tandem_sitl("paper-main", connect=False)
    line = next(ln for ln in run.output().splitlines() if "tandem sitl: ready" in ln)
    assert "uploaded the scenario fence of 3, mission of 5" in line, run.output()
    v = Vehicle(f"udpin:127.0.0.1:{run.gcs_port}", timeout_s=10)
    try:
        mission = mission_download(v, MISSION)
        assert [it.command for it in mission] == [22, 16, 16, 16, 21]
        assert [it.params[0] for it in mission_download(v, FENCE)] == [2.0, 2.5, 1.5]
    finally:
        v.close()
    stop(run)                                   # SIGTERM: the clean stop (the plugin would SIGKILL a hang)
    assert run.returncode == 0 and "tandem sitl: stopped; logs in" in run.output(), run.output()


def test_the_outer_law_stops_adapting_after_touch_down(tmp_path):
    """hover: take off, hold, land. Once the estimate is on the ground in LAND, the ground carries
    the weight and neither law adapts: the estimates learned in flight are kept."""
    s = fly("hover", out=str(tmp_path / "h"), plots=False)
    assert s["problems"] == [] and s["ground_station"]["landed"]
    ap = Log(s["logs"]["autopilot"])
    mode = {r["t_s"]: r["mode"] for r in ap.get("/autopilot/reference")}
    est = {r["t_s"]: r["x"][1] for r in ap.get("/autopilot/estimate")}
    down = [r for r in ap.get("/autopilot/control")
            if mode.get(r["t_s"]) == "LAND" and est.get(r["t_s"], 1.0) < 0.15 and r.get("a_hat_out")]
    assert len(down) >= 5, len(down)
    assert all(r["a_hat_out"] == down[0]["a_hat_out"] and r["a_hat_in"] == down[0]["a_hat_in"] for r in down)
    flying = [r["a_hat_out"] for r in ap.get("/autopilot/control")
              if mode.get(r["t_s"]) in ("TAKEOFF", "HOLD", "LAND") and est.get(r["t_s"], 0.0) > 0.5 and r.get("a_hat_out")]
    assert len({tuple(a) for a in flying}) > 1            # in the air it does adapt
