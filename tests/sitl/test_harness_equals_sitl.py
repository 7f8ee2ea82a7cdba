"""The in-process lockstep harness (tests/closed_loop/harness.py) flies what the two processes fly:
the same scenario and seed give the same simulator truth log, record for record, byte for byte."""
import subprocess
import sys

from mcap.reader import make_reader

from closed_loop import harness
from simpeer import finish, start_sim


def _truth(path) -> list:
    with open(path, "rb") as f:
        return [(m.log_time, m.data) for _, _, m in make_reader(f).iter_messages(topics=["/sim/truth"])]


def test_the_harness_flies_what_the_two_processes_fly(tmp_path):
    scenario, seed, duration = "paper-appendix-robust", 3, "4"
    sim, port = start_sim("--scenario", scenario, "--seed", str(seed), "--duration-s", duration,
                          "--log", str(tmp_path / "sim.mcap"))
    ap = subprocess.run([sys.executable, "-m", "autopilot.app", "--sim", f"127.0.0.1:{port}", "--scenario", scenario,
                         "--set", f"scenario.duration_s={duration}", "--gcs", "none"],
                        capture_output=True, text=True, timeout=60)
    code, summary, err = finish(sim)
    assert code == 0 and ap.returncode == 0, (err, ap.stderr)
    harness.fly(scenario, seed, float(duration), truth_log=str(tmp_path / "harness.mcap"))
    sitl, here = _truth(tmp_path / "sim.mcap"), _truth(tmp_path / "harness.mcap")
    assert len(sitl) == len(here) == 201
    assert sitl == here
