"""CPU time of the two SITL processes per flight, optionally against another checkout in the same run.

    python bench/sitl_cpu.py [--against CHECKOUT] [--reps N] [--duration-s S]

Flies paper-appendix-robust (seed 0, S simulated seconds, lockstep, no polling: ``--spin-us 0``,
so CPU time is work, not waiting) with ``tandem-sim`` and ``tandem-autopilot`` as two processes,
and reads each one's user + system CPU time from the operating system. With ``--against`` the
other checkout (its own ``.venv``) flies alternately with this one (this, other, other, this,
...), so both see the same load; the ratio of the means is the figure to quote. Each flight's
wall time from the autopilot's start is printed too, with its real-time factor (blocking, not
polling: below ``tandem fly``'s); on a shared machine wall-clock factors swing by 2x between
runs, CPU time per process far less.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent


def fly(checkout: Path, duration_s: float) -> tuple[float, float, float]:
    py = str(checkout / ".venv" / "bin" / "python") if (checkout / ".venv").exists() else sys.executable
    sim = subprocess.Popen([py, "-m", "simulator.app", "--scenario", "paper-appendix-robust", "--seed", "0",
                            "--port", "0", "--duration-s", str(duration_s), "--spin-us", "0"], cwd=checkout,
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    port = int(sim.stdout.readline().split()[4].rsplit(":", 1)[1])
    wall0 = time.perf_counter()
    ap = subprocess.Popen([py, "-m", "autopilot.app", "--sim", f"127.0.0.1:{port}", "--scenario",
                           "paper-appendix-robust", "--set", f"scenario.duration_s={duration_s}", "--gcs", "none",
                           "--spin-us", "0"], cwd=checkout, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cpu = []
    for p in (ap, sim):
        _, status, ru = os.wait4(p.pid, 0)
        if status != 0:
            raise SystemExit(f"{checkout}: a process failed (status {status})")
        cpu.append(ru.ru_utime + ru.ru_stime)
    return cpu[0], cpu[1], time.perf_counter() - wall0


def main() -> int:
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("--against", type=Path, default=None, help="another checkout of the project, with its .venv")
    a.add_argument("--reps", type=int, default=3)
    a.add_argument("--duration-s", type=float, default=100.0)
    args = a.parse_args()
    sides = {"this": HERE} | ({"other": args.against.resolve()} if args.against else {})
    got: dict[str, list] = {k: [] for k in sides}
    frames = args.duration_s * 250
    for i in range(args.reps):
        order = list(sides.items())
        for name, path in order if i % 2 == 0 else order[::-1]:   # ABBA: neither side always goes first
            ap, sim, wall = fly(path, args.duration_s)
            got[name].append((ap, sim, wall))
            print(f"run {i + 1}/{args.reps} {name}: autopilot {ap:.2f} s, simulator {sim:.2f} s CPU; "
                  f"{wall:.2f} s wall from the autopilot's start ({args.duration_s / wall:.1f}x)", flush=True)
    for name, runs in got.items():
        ap = statistics.mean(r[0] for r in runs)
        sim = statistics.mean(r[1] for r in runs)
        wall = statistics.median(r[2] for r in runs)
        print(f"{name} ({sides[name]}): autopilot {ap / frames * 1e6:.0f} us/frame, simulator {sim / frames * 1e6:.0f} "
              f"us/frame (CPU, start-up included, mean of {len(runs)}); median wall {wall:.2f} s "
              f"({args.duration_s / wall:.1f}x, load average {os.getloadavg()[0]:.1f})")
    if args.against:
        r = [statistics.mean(r[k] for r in got["this"]) / statistics.mean(r[k] for r in got["other"]) for k in (0, 1)]
        print(f"this / other: autopilot {r[0]:.2f}, simulator {r[1]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
