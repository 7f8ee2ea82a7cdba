"""The paper's appendix, reproduced in the two-process SITL and turned into numbers.

    python bench/paper_appendix.py [--seeds 0-4] [--controllers full-literal,full,nonadaptive,linear,pid]
                                   [--feedback truth,estimate] [--wind 1,0] [--out DIR] [--json FILE]

Each run is ``tandem fly`` (simulator and autopilot as processes over UDP, both logging): the
``paper-appendix`` scenario (Table III plant with its change at 150 s, eq. 42, Table IV gains)
for ``full-literal`` (the paper's law as printed), ``paper-appendix-robust`` (the same with the
documented fixes) for ``full``, ``nonadaptive`` (appendix B), ``linear`` (appendix C) and the
PX4-style ``pid`` peer; with truth feedback (as the paper did) and with the EKF in the loop;
with unit-intensity wind and with wind off; over the seeds. It prints one table: RMS and peak
position error per phase, also with the first 20 s of the flight left out, and the final
parameter estimates against truth; then the issue's targets, as ratios measured in this run.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gcs_tools import analysis  # noqa: E402
from gcs_tools.fly import fly  # noqa: E402
from gcs_tools.logs import Log  # noqa: E402

CONFIGS = {
    "full-literal": ("paper-appendix", "full"),
    "full": ("paper-appendix-robust", "full"),
    "nonadaptive": ("paper-appendix-robust", "nonadaptive"),
    "linear": ("paper-appendix-robust", "linear"),
    "pid": ("paper-appendix-robust", "pid"),
}
DIVERGED_M = 5.0   # an RMS error above this in a phase counts as divergence


def seeds_arg(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def one(config: str, feedback: str, wind: float, seed: int, out: Path) -> dict:
    scenario, controller = CONFIGS[config]
    d = out / f"{config}-{feedback}-w{wind:g}-s{seed}"
    s = fly(scenario, controller=controller, seed=seed, feedback=feedback, out=str(d),
            sets=[f"wind.intensity={wind}"], plots=False)
    ap, sim = Log(s["logs"]["autopilot"]), Log(s["logs"]["simulator"])
    skip = analysis.summarize(ap, sim, skip_s=20.0)
    return {"config": config, "feedback": feedback, "wind": wind, "seed": seed,
            "wall_time_s": s["wall_time_s"], "rtf": s["real_time_factor"], "crashed": s["crashed"],
            "problems": s["problems"],
            "rms": s["rms_position_error_m"], "peak": s["max_position_error_m"],
            "pre": s["phases"][0]["rms_position_error_m"], "pre_peak": s["phases"][0]["max_position_error_m"],
            "post": s["phases"][-1]["rms_position_error_m"], "post_peak": s["phases"][-1]["max_position_error_m"],
            "pre20": skip["phases"][0]["rms_position_error_m"], "post20": skip["phases"][-1]["rms_position_error_m"],
            "rms20": skip["rms_position_error_m"], "est": s["parameter_estimates"]}


def _m(vals):
    vals = [v for v in vals if v is not None]
    return statistics.mean(vals) if vals else float("nan")


def _f(v, nd=3):
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{nd}f}"


def table(rows: list[dict]) -> str:
    lines = ["| controller | feedback | wind | seeds | RMS 0-150 s | RMS 20-150 s | peak 0-150 s | RMS 150-300 s | "
             "RMS 170-300 s | peak 150-300 s | RMS 20-300 s | diverged | a_hat_out (true) | a_hat_in (true) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    groups = {}
    for r in rows:
        groups.setdefault((r["config"], r["feedback"], r["wind"]), []).append(r)
    for (c, fb, w), g in groups.items():
        div = sum(1 for r in g if r["crashed"] or (r["post"] or 0) > DIVERGED_M or (r["pre"] or 0) > DIVERGED_M)
        e = g[0]["est"]

        def vec(key):
            v = [r["est"].get(key) for r in g if r["est"].get(key)]
            return "[" + ", ".join(f"{_m([x[i] for x in v]):.2f}" for i in range(2)) + "]" if v else "-"
        true_out = "[" + ", ".join(f"{x:.2f}" for x in e.get("a_out_true", [])) + "]"
        true_in = "[" + ", ".join(f"{x:.2f}" for x in e.get("a_in_true", [])) + "]"
        lines.append(f"| {c} | {fb} | {w:g} | {len(g)} | {_f(_m(r['pre'] for r in g))} | {_f(_m(r['pre20'] for r in g))} | "
                     f"{_f(max(r['pre_peak'] or 0 for r in g))} | {_f(_m(r['post'] for r in g))} | "
                     f"{_f(_m(r['post20'] for r in g))} | {_f(max(r['post_peak'] or 0 for r in g))} | "
                     f"{_f(_m(r['rms20'] for r in g))} | {div}/{len(g)} | {vec('a_out_hat')} ({true_out}) | "
                     f"{vec('a_in_hat')} ({true_in}) |")
    return "\n".join(lines)


def targets(rows: list[dict]) -> list[str]:
    def pick(config, fb="estimate", w=1.0):
        return [r for r in rows if r["config"] == config and r["feedback"] == fb and r["wind"] == w]
    out = []
    full = pick("full")
    if full:
        worst = max(max(r["pre20"] or math.inf, r["post20"] or math.inf) for r in full)
        div = sum(1 for r in full if r["crashed"] or max(r["pre20"] or 0, r["post20"] or 0) > DIVERGED_M)
        out.append(f"full, EKF, unit wind: worst per-phase RMS after the first 20 s {worst:.3f} m "
                   f"(target <= 0.25) {'PASS' if worst <= 0.25 else 'FAIL'}; diverged {div}/{len(full)}")
        for other, key, bound, what in (("nonadaptive", "post", 3.0, "after the change"),
                                        ("linear", "rms", 3.0, "over the run"),
                                        ("pid", "post", 1 / 0.7, "after the change (pid/full)")):
            o = pick(other)
            if o:
                ratio = _m(r[key] for r in o) / _m(r[key] for r in full)
                out.append(f"{other} / full RMS {what}: {ratio:.2f}x (target >= {bound:.2f}) "
                           f"{'PASS' if ratio >= bound else 'FAIL'}")
        rt = [r["rtf"] for r in rows if r["rtf"]]
        wall = [r["wall_time_s"] for r in rows]
        out.append(f"SITL speed: median {statistics.median(rt):.1f}x real time, 300 s flight in median "
                   f"{statistics.median(wall):.1f} s of wall time (target <= 15 s, >= 20x)")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--controllers", default=",".join(CONFIGS))
    ap.add_argument("--feedback", default="truth,estimate")
    ap.add_argument("--wind", default="1,0")
    ap.add_argument("--out", default="runs/bench-paper-appendix")
    ap.add_argument("--json", default=None, help="also write every run's figures to this file")
    a = ap.parse_args()
    out = Path(a.out)
    rows = []
    plan = [(c, fb, float(w), s) for c in a.controllers.split(",") for fb in a.feedback.split(",")
            for w in a.wind.split(",") for s in seeds_arg(a.seeds)]
    t0 = time.perf_counter()
    for i, (c, fb, w, s) in enumerate(plan, 1):
        r = one(c, fb, w, s, out)
        rows.append(r)
        print(f"[{i}/{len(plan)}] {c:<12} {fb:<8} wind {w:g} seed {s}: RMS 20-150 {_f(r['pre20'])} "
              f"170-300 {_f(r['post20'])} m, {r['wall_time_s']:.1f} s wall{'  CRASHED' if r['crashed'] else ''}",
              file=sys.stderr, flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    print(table(rows))
    print()
    for line in targets(rows):
        print("- " + line)
    print(f"\n{len(plan)} flights in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
