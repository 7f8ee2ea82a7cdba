"""``tandem fly paper-main`` in a steady headwind over the real two-process SITL: the integral
sliding surfaces hold the pitch on its command at cruise (issue 12's SITL check; the same flight
in-process, against the paper's law, is tests/closed_loop/test_integral_action.py). Measured: 0.0019
rad with the integral surfaces, 0.081 rad with the paper's law (``--param CTL_INT=0``, Table II's lam)."""
import json
import subprocess
import sys


def test_full_holds_the_pitch_at_cruise_in_a_steady_wind_over_sitl(tmp_path):
    from gcs_tools.logs import Log
    run = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "fly", "paper-main", "--controller", "full",
                        "--set", "wind.intensity=0", "--set", "wind.steady_x_mps=-1.5",
                        "--no-plots", "--json", "--out", str(run)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads(r.stdout.splitlines()[-1])
    assert s["mission_completed"] and not s["crashed"], s
    ap = Log(str(run / "autopilot.mcap"))
    truth = {t["t_s"]: t for t in ap.get("/autopilot/truth")}
    bias = [truth[c["t_s"]]["th_rad"] - c["th_d_rad"] for c in ap.get("/autopilot/control")
            if c["t_s"] in truth and abs(truth[c["t_s"]]["xd_mps"]) > 1.5 and truth[c["t_s"]]["z_m"] > 1.0]
    assert len(bias) > 100, len(bias)                  # a few seconds at cruise
    mean = sum(bias) / len(bias)
    assert abs(mean) < 0.01, mean
