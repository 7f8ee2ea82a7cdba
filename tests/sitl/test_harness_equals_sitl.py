"""The in-process lockstep harness (tests/closed_loop/harness.py) flies what the two processes fly:
the same scenario and seed give the same simulator truth log, record for record, byte for byte."""
import subprocess
import sys


from closed_loop import harness
from simpeer import finish, sim_truth, start_sim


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
    sitl, here = sim_truth(tmp_path / "sim.mcap"), sim_truth(tmp_path / "harness.mcap")
    assert len(sitl) == len(here) == 201
    assert sitl == here



def test_frames_received_twice_change_nothing(tmp_path):
    """A frame the autopilot gets twice (the simulator resends it when a tick is slower than its
    resend delay, GPS fix included) is answered again, and its fix must not be taken twice. A
    relay that duplicates every datagram both ways: the flight is still the harness's, byte for byte."""
    from gcs_tools.relay import LossyRelay
    scenario, seed, duration = "paper-appendix-robust", 1, "4"
    sim, port = start_sim("--scenario", scenario, "--seed", str(seed), "--duration-s", duration,
                          "--log", str(tmp_path / "sim.mcap"))
    relay = LossyRelay(("127.0.0.1", port), loss=0.0, dup=1.0, seed=0)
    try:
        ap = subprocess.run([sys.executable, "-m", "autopilot.app", "--sim", f"127.0.0.1:{relay.port}",
                             "--scenario", scenario, "--set", f"scenario.duration_s={duration}", "--gcs", "none"],
                            capture_output=True, text=True, timeout=60)
        code, summary, err = finish(sim)
    finally:
        relay.close()
    assert code == 0 and ap.returncode == 0, (err, ap.stderr)
    assert relay.duplicated > 400 and summary["duplicate_replies"] > 100, (relay.duplicated, summary)
    harness.fly(scenario, seed, float(duration), truth_log=str(tmp_path / "harness.mcap"))
    assert sim_truth(tmp_path / "sim.mcap") == sim_truth(tmp_path / "harness.mcap")
