"""Mission upload speed: a 100-item mission on loopback and through a relay losing 20 % each way.

    python bench/mission_upload.py [--items 100] [--repeat 5] [--loss 0.2] [--timeout-s 120]

Starts ``tandem sitl ground --lockstep-max`` on free ports and uploads with the project's client
(``gcs_tools.client.mission_upload``), checking each upload by downloading it again. Targets
(issue 4): under 1 s of wall time on loopback, under 5 s at 20 % loss. Prints medians and the
worst, and their ratio to the targets; one progress line per upload as it goes. Exits 1 when a
median misses its target or a trial's upload or download gives up (a lost exchange under loss,
e.g. no ``MISSION_COUNT``): each printed as ``MISSED``; 2 when the vehicle did not start or an
upload was refused.
"""
from __future__ import annotations

import argparse
import math
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gcs_tools.client import ClientError, Vehicle, mission_download, mission_upload  # noqa: E402
from gcs_tools.missionfile import Item  # noqa: E402
from gcs_tools.relay import LossyRelay  # noqa: E402
from tandem_common.children import stop  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--items", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--targets-s", default="1,5", help="median targets on loopback and at 20 %% loss (default 1,5)")
    ap.add_argument("--loss", type=float, default=0.20, help="the relay's loss each way (default 0.2)")
    ap.add_argument("--timeout-s", type=float, default=120.0, help="one upload's or download's time limit (default 120)")
    a = ap.parse_args()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    p = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "sitl", "ground", "--lockstep-max", "--gcs",
                          f"127.0.0.1:{port}", "--sim-port", "0", "--vehicle-port", "0", "--out", "runs/bench-mission-upload"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if "ready" not in p.stdout.readline():
        print(f"sitl did not start: {p.stderr.read()}", file=sys.stderr)
        return 2
    print(f"tandem sitl ready; {a.repeat} uploads of {a.items} items on loopback, then {a.repeat} through a "
          f"relay losing {a.loss:.0%} each way (each checked by a download)", flush=True)
    lat0, lon0 = 47.397742, 8.545594
    items = [Item(3, 16, (0.0, 1.0, 0.0, 0.0), lat0 + math.degrees((1.0 + i) / 6378137.0), lon0, 5.0 + i % 9)
             for i in range(a.items)]
    try:
        v = Vehicle(f"udpin:127.0.0.1:{port}", 10.0)
        results = {}
        failed: list[str] = []
        for name, loss in (("loopback", 0.0), (f"{a.loss:.0%} loss each way", a.loss)):
            times = []
            for k in range(a.repeat):
                relay = None
                client = v
                t0 = time.perf_counter()
                try:
                    if loss:
                        v.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
                        relay = LossyRelay(next(iter(v.conn.clients)), loss, 0.0, seed=k)
                        client = None
                        client = Vehicle(f"udpout:127.0.0.1:{relay.port}", min(20.0, a.timeout_s),
                                         source_system=250 - k)
                        t0 = time.perf_counter()
                    code, words = mission_upload(client, items, 0, timeout_s=a.timeout_s)
                    took = time.perf_counter() - t0
                    down = mission_download(client, 0, a.timeout_s) if code == 0 else []
                except ClientError as e:      # an exchange given up (under loss): a failed trial, not a crash
                    failed.append(f"{name} {k + 1}/{a.repeat}: {e}")
                    print(f"  {name} {k + 1}/{a.repeat}: FAILED after {time.perf_counter() - t0:.1f} s: {e}", flush=True)
                    continue
                finally:
                    if relay is not None:
                        if client is not None:
                            client.close()
                        relay.close()
                times.append(took)
                print(f"  {name} {k + 1}/{a.repeat}: upload {took:.3f} s ({words}), download checked "
                      f"({len(down)} items) after {time.perf_counter() - t0:.1f} s", flush=True)
                if code != 0 or len(down) != a.items:
                    print(f"{name}: upload failed: {words}", file=sys.stderr)
                    return 2
            results[name] = times
    finally:
        stop(p, wait_s=30)
    missed = [f"trial failed: {f}" for f in failed]
    for (name, times), target in zip(results.items(), map(float, a.targets_s.split(","))):
        if not times:
            missed.append(f"{name}: no trial completed")
            continue
        med = statistics.median(times)
        print(f"{a.items}-item upload, {name}: median {med:.3f} s, worst {max(times):.3f} s over {a.repeat} "
              f"(target < {target:g} s: median/target {med / target:.2f})")
        if med >= target:
            missed.append(f"{name}: median {med:.3f} s >= {target:g} s")
    for m in missed:
        print(f"MISSED: {m}")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
