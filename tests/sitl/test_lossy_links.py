"""Both links through a poor radio, on loopback: a relay (``gcs_tools.relay.ImpairedRelay``,
seeded) that drops, duplicates, delays and reorders datagrams each way.

- The ground-station link at 30 % loss: a 40-item mission, a fence and rally points go up and
  come back exact (the client's and the vehicle's mission-protocol retries).
- The lockstep HIL link at 5 % loss (and duplicates and late datagrams): the flight is the
  lossless one, byte for byte (the simulator resends a frame whose reply did not come; the
  autopilot answers a frame it has had again without running it twice, and ignores a stale one).
"""
from __future__ import annotations

import math
import subprocess
import sys
import time

import pytest

from closed_loop import harness
from gcs_tools import missionfile as MF
from gcs_tools.client import Vehicle, mission_download, mission_upload
from gcs_tools.relay import ImpairedRelay
from simpeer import finish, sim_truth, start_sim

pytestmark = pytest.mark.sitl

HOME_LAT, HOME_LON = 47.397742, 8.545594


def test_the_lockstep_hil_link_at_5_percent_loss_flies_the_lossless_flight_bit_for_bit(tmp_path):
    scenario, seed, duration = "paper-appendix-robust", 0, "6"
    sim, port = start_sim("--scenario", scenario, "--seed", str(seed), "--duration-s", duration,
                          "--log", str(tmp_path / "sim.mcap"))
    relay = ImpairedRelay(("127.0.0.1", port), loss=0.05, dup=0.02, delay=0.02, delay_s=0.08, seed=5)
    try:
        ap = subprocess.run([sys.executable, "-m", "autopilot.app", "--sim", f"127.0.0.1:{relay.port}",
                             "--scenario", scenario, "--set", f"scenario.duration_s={duration}", "--gcs", "none",
                             "--json"], capture_output=True, text=True, timeout=240)
        code, summary, err = finish(sim, timeout=60)
    finally:
        relay.close()
        if sim.poll() is None:
            sim.kill()
    assert code == 0 and ap.returncode == 0, (err, ap.stderr)
    c = relay.counts
    assert c["up"]["dropped"] > 20 and c["down"]["dropped"] > 20, c        # the loss happened, both ways
    assert c["up"]["duplicated"] > 5 and c["down"]["delayed"] > 5, c
    assert summary["resends"] > 40 and not summary["crashed"], summary
    harness.fly(scenario, seed, float(duration), truth_log=str(tmp_path / "lossless.mcap"))
    lossy, lossless = sim_truth(tmp_path / "sim.mcap"), sim_truth(tmp_path / "lossless.mcap")
    assert len(lossy) == len(lossless) == 301
    assert lossy == lossless


def _lat(north_m: float) -> float:
    return HOME_LAT + math.degrees(north_m / 6378137.0)


def test_missions_fence_and_rally_go_up_and_come_back_exact_at_30_percent_loss(tandem_sitl):
    """30 % loss each way, 5 % duplicated, 10 % delayed up to 0.2 s, 5 % held back 0.3 s
    (overtaken by later datagrams): what goes up comes back item for item."""
    run = tandem_sitl("ground", upload=False, connect=False)
    host, port = run.vehicle_addr.rsplit(":", 1)
    relay = ImpairedRelay((host, int(port)), loss=0.30, dup=0.05, delay=0.10, delay_s=0.2, reorder=0.05,
                          reorder_s=0.3, seed=30)
    lossy = None
    try:
        lossy = Vehicle(f"udpout:127.0.0.1:{relay.port}", 30.0, source_system=255)
        lists = {
            MF.MISSION: [MF.Item(3, 16, (0.0, 1.0, 0.0, 0.0), _lat(1.0 + i), HOME_LON, 5.0 + (i % 7))
                         for i in range(40)],
            MF.FENCE: [MF.Item(3, 5004, (30.0, 0, 0, 0), _lat(40.0), HOME_LON, 0.0)],       # an exclusion circle
            MF.RALLY: [MF.Item(3, 5100, (0, 0, 0, 0), _lat(-3.0), HOME_LON, 4.0)],
        }
        t0 = time.monotonic()
        for kind, items in lists.items():
            code, words = mission_upload(lossy, items, kind, timeout_s=120.0)
            assert code == 0, (kind, words)
        for kind, items in lists.items():
            back = mission_download(lossy, kind, timeout_s=120.0)
            assert [(b.command, b.params, round(b.z, 3)) for b in back] == \
                [(a.command, tuple(float(p) for p in a.params), round(a.z, 3)) for a in items], kind
            assert all(abs(a.x - b.x) < 2e-7 and abs(a.y - b.y) < 2e-7 for a, b in zip(items, back)), kind
        took = time.monotonic() - t0
        c = relay.counts
        assert c["up"]["dropped"] > 20 and c["down"]["dropped"] > 20 and c["down"]["reordered"] > 2, c
        assert took < 120.0, took
    finally:
        if lossy is not None:
            lossy.close()
        relay.close()
