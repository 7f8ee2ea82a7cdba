"""Flight-log cost: analysis time with figures, log sizes, and what logging costs the SITL.

    python bench/analyze.py [--scenario paper-appendix-robust] [--rates 0,50,250]

Flies the 300 s scenario once per per-tick log rate (``--log-rate-hz``; 0 writes events and
1 Hz status only), then times ``tandem analyze RUN --plots`` on the 50 Hz run. Targets (issue 5):
analysis with plots in at most 5 s, both logs together at most 30 MB, and logging costing at most
10 % of the SITL's wall time. Wall times on a shared machine are noisy: compare within one run.
Exits 1 when a target is missed (each miss is printed as ``MISSED``), 2 when a step failed.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gcs_tools.fly import fly  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-appendix-robust")
    ap.add_argument("--rates", default="0,50,250")
    ap.add_argument("--target-analyze-s", type=float, default=5.0, help="target for analyze with plots (default 5)")
    a = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="tandem-bench-analyze-"))
    rows = {}
    missed: list[str] = []
    for r in (float(x) for x in a.rates.split(",")):
        s = fly(a.scenario, out=str(out / f"rate{r:g}"), log_rate_hz=r, plots=False)
        size = sum(Path(p).stat().st_size for p in s["logs"].values())
        rows[r] = (s["wall_time_s"], size, out / f"rate{r:g}")
        print(f"log rate {r:5g} Hz: flight {s['wall_time_s']:6.2f} s wall, logs {size / 1e6:6.1f} MB", flush=True)
        if size > 30e6:
            missed.append(f"log rate {r:g} Hz: logs {size / 1e6:.1f} MB > 30 MB")
    base = rows.get(0.0, (None,))[0]
    if base:
        for r, (wall, size, _) in rows.items():
            if r:
                cost = 100 * (wall / base - 1)
                print(f"log rate {r:5g} Hz costs {cost:+5.1f} % of the SITL's wall time "
                      f"(target <= 10 %), logs {size / 30e6:.2f} of 30 MB")
                if cost > 10.0:
                    missed.append(f"log rate {r:g} Hz costs {cost:+.1f} % of the SITL's wall time > 10 %")
    run = rows.get(50.0, next(iter(rows.values())))[2]
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "analyze", str(run), "--plots", str(run / "plots")],
                       capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if p.returncode != 0:
        print(p.stderr, file=sys.stderr)
        return 2
    target = a.target_analyze_s
    print(f"tandem analyze with plots of the {run.name} run: {dt:.2f} s (target <= {target:g} s: {dt / target:.2f})")
    if dt > target:
        missed.append(f"tandem analyze with plots: {dt:.2f} s > {target:g} s")
    for m in missed:
        print(f"MISSED: {m}")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
