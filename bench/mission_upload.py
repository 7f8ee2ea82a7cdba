"""Mission upload speed: a 100-item mission on loopback and through a relay losing 20 % each way.

    python bench/mission_upload.py [--items 100] [--repeat 5] [--loss 0.2] [--timeout-s 120]
                                   [--params] [--against CHECKOUT [--rounds 3]]

Starts ``tandem sitl ground --lockstep-max`` on free ports and uploads with the project's client
(``gcs_tools.client.mission_upload``), checking each upload by downloading it again. Targets
(issue 4): under 1 s of wall time on loopback, under 5 s at 20 % loss. Prints medians and the
worst, and their ratio to the targets; one progress line per upload as it goes. Exits 1 when a
median misses its target or a trial's upload or download gives up (a lost exchange under loss,
e.g. no ``MISSION_COUNT``): each printed as ``MISSED``; 2 when the vehicle did not start or an
upload was refused.

``--params`` also times a parameter list (``Vehicle.param_list``) after each loopback upload.
``--against CHECKOUT``: the vehicle from that checkout of the project too (its code, this client
and interpreter), ``--rounds`` rounds alternated with this one's, each a fresh ``tandem sitl``;
the medians are printed per checkout (the targets are checked for this one).
"""
from __future__ import annotations

import argparse
import math
import os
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


def _sitl(checkout: Path, port: int) -> subprocess.Popen:
    """``tandem sitl ground --lockstep-max`` from ``checkout`` (older ones take no port options)."""
    ports = ["--sim-port", "0", "--vehicle-port", "0"] if "vehicle-port" in (checkout / "gcs_tools" / "sitl.py").read_text() else []
    env = dict(os.environ, PYTHONPATH=str(checkout))
    return subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "sitl", "ground", "--lockstep-max", "--gcs",
                             f"127.0.0.1:{port}", *ports, "--out", "runs/bench-mission-upload"], cwd=checkout, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _round(checkout: Path, a, items, say) -> tuple[dict, list, list] | None:
    """One ``tandem sitl`` from ``checkout``: {trial name: upload times}, parameter list times,
    the trials given up; None if the vehicle did not start or an upload was refused."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    p = _sitl(checkout, port)
    if "ready" not in p.stdout.readline():
        print(f"sitl did not start: {p.stderr.read()}", file=sys.stderr)
        return None
    say(f"tandem sitl ready ({checkout}); {a.repeat} uploads of {a.items} items on loopback, then {a.repeat} "
        f"through a relay losing {a.loss:.0%} each way (each checked by a download)")
    results, params, failed = {}, [], []
    try:
        v = Vehicle(f"udpin:127.0.0.1:{port}", 10.0)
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
                    if a.params and not loss:
                        t1 = time.perf_counter()
                        n = len(v.param_list())
                        params.append(time.perf_counter() - t1)
                except ClientError as e:      # an exchange given up (under loss): a failed trial, not a crash
                    failed.append(f"{name} {k + 1}/{a.repeat}: {e}")
                    say(f"  {name} {k + 1}/{a.repeat}: FAILED after {time.perf_counter() - t0:.1f} s: {e}")
                    continue
                finally:
                    if relay is not None:
                        if client is not None:
                            client.close()
                        relay.close()
                times.append(took)
                extra = f", {n} parameters listed in {params[-1]:.3f} s" if a.params and not loss else ""
                say(f"  {name} {k + 1}/{a.repeat}: upload {took:.3f} s ({words}), download checked "
                    f"({len(down)} items) after {time.perf_counter() - t0:.1f} s{extra}")
                if code != 0 or len(down) != a.items:
                    print(f"{name}: upload failed: {words}", file=sys.stderr)
                    return None
            results[name] = times
    finally:
        stop(p, wait_s=30)
    return results, params, failed


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--items", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--targets-s", default="1,5", help="median targets on loopback and at 20 %% loss (default 1,5)")
    ap.add_argument("--loss", type=float, default=0.20, help="the relay's loss each way (default 0.2)")
    ap.add_argument("--timeout-s", type=float, default=120.0, help="one upload's or download's time limit (default 120)")
    ap.add_argument("--params", action="store_true", help="also time a parameter list after each loopback upload")
    ap.add_argument("--against", type=Path, default=None, help="another checkout of the project, alternated with this one")
    ap.add_argument("--rounds", type=int, default=None, help="rounds per checkout (default 1; 3 with --against)")
    a = ap.parse_args()
    lat0, lon0 = 47.397742, 8.545594
    items = [Item(3, 16, (0.0, 1.0, 0.0, 0.0), lat0 + math.degrees((1.0 + i) / 6378137.0), lon0, 5.0 + i % 9)
             for i in range(a.items)]
    here = Path(__file__).resolve().parent.parent
    sides = {"this": here} | ({"other": a.against.resolve()} if a.against else {})
    rounds = a.rounds if a.rounds is not None else (3 if a.against else 1)
    got = {side: ({}, [], []) for side in sides}
    for r in range(rounds):
        for side, checkout in sides.items():
            one = _round(checkout, a, items, lambda text: print(text, flush=True))
            if one is None:
                return 2
            for name, times in one[0].items():
                got[side][0].setdefault(name, []).extend(times)
            got[side][1].extend(one[1])
            got[side][2].extend(one[2])
    missed = []
    for side, (results, params, failed) in got.items():
        label = f" ({side}: {sides[side]})" if a.against else ""
        for (name, times), target in zip(results.items(), map(float, a.targets_s.split(","))):
            if not times:
                if side == "this":
                    missed.append(f"{name}: no trial completed")
                continue
            med = statistics.median(times)
            print(f"{a.items}-item upload, {name}{label}: median {med:.3f} s, worst {max(times):.3f} s over "
                  f"{len(times)} (target < {target:g} s: median/target {med / target:.2f})")
            if med >= target and side == "this":
                missed.append(f"{name}: median {med:.3f} s >= {target:g} s")
        if params:
            print(f"parameter list{label}: median {statistics.median(params):.3f} s, worst {max(params):.3f} s "
                  f"over {len(params)}")
        if side == "this":
            missed += [f"trial failed: {f}" for f in failed]
    for m in missed:
        print(f"MISSED: {m}")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
