"""The paper's appendix, reproduced in the two-process SITL and turned into numbers.

    python bench/paper_appendix.py [--seeds 0-4] [--controllers full-literal,full,nonadaptive,linear,pid]
                                   [--feedback truth,estimate] [--wind 1,0] [--workers 1] [--in-process]
                                   [--out DIR] [--resume] [--json FILE]

The flights are the campaign ``bench/paper_appendix.toml`` (``tandem campaign`` flies the same
100 runs and writes its own table and report), and this script a thin command line over the
campaign's runner that prints the paper's table from the campaign's rows. Each run is a flight as
``tandem fly`` flies it (simulator and autopilot as processes over UDP, both logging; with
``--in-process`` the lockstep harness, the same figures): the ``paper-appendix`` scenario (Table
III plant with its change at 150 s, eq. 42, Table IV gains) for ``full-literal`` (the paper's law
as printed), ``paper-appendix-robust`` (the same with the documented fixes) for ``full``,
``nonadaptive`` (appendix B), ``linear`` (appendix C) and the PX4-style ``pid`` peer; with truth
feedback (as the paper did) and with the EKF in the loop; with unit-intensity wind and with wind
off; over the seeds. It prints one table: RMS and peak position error per phase, also with the
first 20 s of the flight left out, and the final parameter estimates against truth; then the
issue's targets, as ratios measured in this run.

``--workers 1`` (the default) flies one run after another in this process, so the SITL speed
line is that of a flight with the machine to itself; ``--workers 2`` flies them on a Dask
``LocalCluster``. The selection options narrow (or widen, for the seeds) the spec's runs; a run's
id is the campaign's, so ``--out`` with ``--resume`` continues a cut-short benchmark.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gcs_tools import campaign  # noqa: E402
from gcs_tools.campaign import driver, report  # noqa: E402
from gcs_tools.campaign.spec import FEEDBACKS, CampaignError  # noqa: E402
from tandem_common.validate import seed_list  # noqa: E402

SPEC_FILE = Path(__file__).resolve().parent / "paper_appendix.toml"
CONFIGS = {
    "full-literal": ("paper-appendix", "full"),
    "full": ("paper-appendix-robust", "full"),
    "nonadaptive": ("paper-appendix-robust", "nonadaptive"),
    "linear": ("paper-appendix-robust", "linear"),
    "pid": ("paper-appendix-robust", "pid"),
}
WIND_KEY = "wind.intensity"
DIVERGED_M = 5.0   # an RMS error above this in a phase counts as divergence


def config_of(scenario: str, controller: str | None) -> str:
    """The table's name of a (scenario, controller) of the spec."""
    for name, sc in CONFIGS.items():
        if sc == (scenario, controller):
            return name
    raise KeyError((scenario, controller))


def runs(configs, feedback, winds, seeds, spec_file: str = str(SPEC_FILE)) -> list[campaign.Run]:
    """The spec's runs for this selection, in the order the table lists them: configuration x
    feedback x wind x seed (the campaign's own order is scenario x wind x seed x controller x
    feedback; the runs, and their ids, are the same)."""
    spec = campaign.load(spec_file)
    entries = []
    for e in spec.scenarios:
        own = tuple(c for c in (e.controllers or spec.controllers) if config_of(e.label, c) in configs)
        if own:
            entries.append(dataclasses.replace(e, controllers=own))
    spec = dataclasses.replace(spec, scenarios=entries, seeds=list(seeds), feedback=tuple(feedback),
                               grid={**spec.grid, WIND_KEY: tuple(float(w) for w in winds)})
    plan = campaign.expand(spec)
    order = {(c, fb, float(w), s): i for i, (c, fb, w, s) in enumerate(
        (c, fb, w, s) for c in configs for fb in feedback for w in winds for s in seeds)}
    return sorted(plan, key=lambda r: order[(config_of(r.label, r.controller), r.feedback,
                                             float(dict(r.values)[WIND_KEY]), r.seed)])


def bench_row(r: dict) -> dict:
    """A campaign row as this table's row (a run that failed: its figures None, its reason in ``problems``)."""
    ph, sk = r.get("phases") or [], r.get("phases_skip") or []
    rtf, sim_s = r.get("real_time_factor"), r.get("sim_time_s")
    return {"config": config_of(r["scenario"], r["controller"]), "feedback": r["feedback"], "wind": r[WIND_KEY],
            "seed": r["seed"], "wall_time_s": sim_s / rtf if rtf and sim_s else r.get("wall_time_s"), "rtf": rtf,
            "crashed": bool(r.get("crashed")), "problems": [r["reason"]] if r["status"] in ("failed", "timeout") else [],
            "rms": r.get("rms_flight_m"), "peak": r.get("peak_flight_m"),
            "pre": ph[0]["rms_m"] if ph else None, "pre_peak": ph[0]["peak_m"] if ph else None,
            "post": ph[-1]["rms_m"] if ph else None, "post_peak": ph[-1]["peak_m"] if ph else None,
            "pre20": sk[0]["rms_m"] if sk else None, "post20": sk[-1]["rms_m"] if sk else None,
            "rms20": r.get("rms_m"), "est": r.get("estimates") or {}}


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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--controllers", default=",".join(CONFIGS))
    ap.add_argument("--feedback", default="truth,estimate")
    ap.add_argument("--wind", default="1,0")
    ap.add_argument("--workers", type=int, default=1, help="1 (default): one flight after another; more: Dask")
    ap.add_argument("--in-process", action="store_true", help="the lockstep harness instead of the two-process SITL")
    ap.add_argument("--out", default="runs/bench-paper-appendix")
    ap.add_argument("--resume", action="store_true", help="continue the benchmark in --out")
    ap.add_argument("--json", default=None, help="also write every run's figures to this file")
    a = ap.parse_args(argv)
    configs = [c for c in a.controllers.split(",") if c]
    bad = [c for c in configs if c not in CONFIGS]
    if bad or not configs:
        ap.error(f"--controllers {a.controllers!r}: known configurations are {', '.join(CONFIGS)}")
    if a.workers < 1:
        ap.error(f"--workers {a.workers}: at least 1")
    feedback = [f for f in a.feedback.split(",") if f]
    if not feedback or any(f not in FEEDBACKS for f in feedback):
        ap.error(f"--feedback {a.feedback!r}: one or more of {', '.join(FEEDBACKS)}")
    try:
        winds = [float(w) for w in a.wind.split(",")]
    except ValueError:
        ap.error(f"--wind {a.wind!r}: wind intensities like 1,0")
    try:
        seeds = seed_list(a.seeds)
    except ValueError as e:
        ap.error(f"--seeds {a.seeds!r}: {e}")
    try:
        plan = runs(configs, feedback, winds, seeds)
    except CampaignError as e:
        ap.error(str(e))
    n, count = len(plan), [0]

    def progress(row: dict) -> None:
        r = bench_row(row)
        count[0] += 1
        what = (f"RMS 20-150 {_f(r['pre20'])} 170-300 {_f(r['post20'])} m, {r['wall_time_s']:.1f} s wall"
                if not r["problems"] else f"FAILED: {r['problems'][0]} (logs: {row['log_dir']})")
        print(f"[{count[0]}/{n}] {r['config']:<12} {r['feedback']:<8} wind {r['wind']:g} seed {r['seed']}: {what}"
              f"{'  CRASHED' if r['crashed'] else ''}", file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    try:
        with open(os.devnull, "w") as quiet:
            out = driver.run(plan, a.out, a.workers, None, a.in_process, campaign.load(str(SPEC_FILE)).logs,
                             a.resume, serial=a.workers <= 1, stream=quiet, on_row=progress)
    except CampaignError as e:
        ap.error(str(e))
    rows = [bench_row(r) for r in out.rows]
    if out.rows:
        report.write("paper-appendix", out.rows, Path(a.out),
                     f"`python bench/paper_appendix.py {' '.join(argv if argv is not None else sys.argv[1:])}`")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    print(table(rows))
    print()
    for line in targets(rows):
        print("- " + line)
    print(f"\n{len(rows)} flights in {time.perf_counter() - t0:.0f} s"
          + (f" ({out.resumed} resumed)" if out.resumed else ""))
    if out.interrupted:
        print(f"interrupted: {len(rows)}/{n} runs done; --resume --out {a.out} flies the rest", file=sys.stderr)
        return 130
    return 1 if any(r["problems"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
