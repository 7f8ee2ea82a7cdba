"""The payload sweep: the controllers over a grid of plants they do not know.

    python bench/payload_sweep.py [--quick] [--grid m_p=0,1,2,3 l_p=0,0.3,0.6 c_t=0.8,1.0,1.2]
                                  [--seeds 0-2] [--controllers full,pid,lqr]
                                  [--scenarios paper-appendix-robust,paper-main] [--duration-s S]
                                  [--plant-change drop|keep] [--workers 2] [--json] [--out DIR]
                                  [--from-rows ROWS.jsonl]

Each flight is the in-process lockstep flight (``gcs_tools.lockstep.fly_summary``: simulator and
autopilot in one process, the real HIL datagrams through both codecs, the EKF in the loop, unit
wind as the scenarios have it), flown as ``tandem fly`` flies it, with the figures ``tandem fly
--json`` gives. Only the simulator's plant changes, through ``--set plant.m_p_kg=...``,
``plant.l_p_m``, ``plant.c_t``: the autopilot never reads ``[plant]``, so every controller keeps
its nominal model (Table I) and the plant is unknown to it.

The scenarios' own ``[[plant_change]]`` entries set absolute values (``m_p`` 1 kg, ``l_p`` 0.3 m,
``c_t`` 0.92 at 36 s in ``paper-main``, at 150 s in the appendix): kept, every grid point would
end in the same plant, and the sweep would measure the grid only before the change. So by
default (``--plant-change drop``) the grid point is the plant for the whole flight
(``plant_change=[]``); ``--plant-change keep`` sets only the initial plant and keeps the change.
``m_p = 0`` makes ``l_p`` irrelevant (no payload, no arm): those grid points are one plant, flown
once at the grid's first ``l_p``, so the full grid is 30 plants, not 36.

The figure per flight is its RMS position error after ``skip_s`` (the appendix: the first 20 s,
the take-off transient of a vehicle started with the thrusts of Table III's plant, as the
appendix targets; ``paper-main``: the whole flight, as ``tandem fly --json`` reports it; both
in flight only, ``gcs_tools.analysis.in_flight``: not the ground modes, nor samples with the
vehicle and its reference both on the ground). The
table gives, per scenario and controller, mean, median, p95 (numpy's linear interpolation) and worst of
that RMS over all flights, crashes, and for each peer the share of plants where ``full`` beats it
(its mean RMS over the seeds lower; a crash on any seed loses) and the plants where ``full``
crashed but the peer did not. ``--json`` prints one object per flight instead (JSON lines).
``--out DIR`` writes ``rows.jsonl`` as the flights end, then ``rows.csv``, ``summary.md``,
``aggregate.json`` and ``rms_per_plant.png`` (mean RMS per plant,
one line per controller, a cross where a controller crashed); ``--from-rows`` reads back the
``rows.jsonl`` of a sweep and prints (and writes) its table and figure without flying.

The sweep is a ``tandem campaign`` spec, ``bench/payload_sweep.toml`` (its grid, scenarios and
controllers are this script's defaults; ``tandem campaign bench/payload_sweep.toml --in-process``
flies the whole sweep), and this script a thin command line over the campaign's runner: ``specs(...)``
builds the list of ``RunSpec``, ``run_all(specs, workers)`` flies them (``workers`` > 1: on a Dask
``LocalCluster``; 1: one after another in this process) and returns one result row (a flat dict)
per spec, in order.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from itertools import product
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gcs_tools import campaign  # noqa: E402
from gcs_tools.campaign import driver  # noqa: E402
from gcs_tools.campaign.execute import execute  # noqa: E402
from tandem_common.controllers import CONTROLLERS  # noqa: E402
from tandem_common.validate import seed_list  # noqa: E402

SPEC_FILE = Path(__file__).resolve().parent / "payload_sweep.toml"
SPEC = campaign.load(str(SPEC_FILE))
GRID_KEYS = {"m_p": ("plant.m_p_kg", 0.0, 10.0), "l_p": ("plant.l_p_m", 0.0, 2.0), "c_t": ("plant.c_t", 0.3, 2.0)}
SCENARIOS = {e.label: e.skip_s for e in SPEC.scenarios}            # name: skip_s
CONTROLLERS_DEFAULT = tuple(SPEC.controllers)
GRID = {k: tuple(float(v) for v in SPEC.grid[key]) for k, (key, _, _) in GRID_KEYS.items()}
QUICK_GRID = {"m_p": (0.0, 3.0), "l_p": (0.3,), "c_t": (0.8, 1.2)}
REFERENCE = "full"          # the controller the share compares with its peers
ROW_FIELDS = ("scenario", "controller", "seed", "m_p_kg", "l_p_m", "c_t", "plant_change", "skip_s", "duration_s", "rms_m",
              "peak_m", "rms_flight_m", "peak_flight_m", "crashed", "items_reached", "mission_items",
              "sim_time_s", "wall_time_s", "cpu_time_s", "error")


class SweepError(ValueError):
    pass


@dataclass(frozen=True)
class RunSpec:
    """One flight: a scenario, a controller, a seed and the plant the simulator flies."""
    scenario: str
    controller: str
    seed: int
    m_p_kg: float
    l_p_m: float
    c_t: float
    skip_s: float = 0.0
    duration_s: float | None = None
    plant_change: str = "drop"      # drop: the plant for the whole flight; keep: the initial plant only

    def sets(self) -> tuple[str, ...]:
        out = (f"plant.m_p_kg={self.m_p_kg!r}", f"plant.l_p_m={self.l_p_m!r}", f"plant.c_t={self.c_t!r}")
        return out + (("plant_change=[]",) if self.plant_change == "drop" else ())

    @property
    def plant(self) -> tuple[float, float, float]:
        return (self.m_p_kg, self.l_p_m, self.c_t)


def plants(grid: dict) -> list[tuple[float, float, float]]:
    """(m_p, l_p, c_t) of the grid; with m_p = 0, l_p only once (the grid's first)."""
    out = []
    for m_p, l_p, c_t in product(grid["m_p"], grid["l_p"], grid["c_t"]):
        if m_p == 0.0 and l_p != grid["l_p"][0]:
            continue
        out.append((float(m_p), float(l_p), float(c_t)))
    return out


def specs(scenarios, controllers, grid: dict, seeds, duration_s: float | None = None,
          plant_change: str = "drop", skip_s: float | None = None) -> list[RunSpec]:
    """Every flight of the sweep: scenario x plant x seed x controller (in that order)."""
    return [RunSpec(sc, c, s, m_p, l_p, c_t, SCENARIOS.get(sc, 0.0) if skip_s is None else skip_s, duration_s,
                    plant_change)
            for sc in scenarios for (m_p, l_p, c_t) in plants(grid) for s in seeds for c in controllers]


def campaign_run(spec: RunSpec) -> campaign.Run:
    """The campaign's run of a spec: its plant as ``--set`` overrides, the duration last."""
    sets = spec.sets() + ((f"scenario.duration_s={spec.duration_s!r}",) if spec.duration_s is not None else ())
    return campaign.Run(spec.scenario, spec.scenario, spec.controller, spec.seed, sets, (), spec.skip_s,
                        values=(("m_p_kg", spec.m_p_kg), ("l_p_m", spec.l_p_m), ("c_t", spec.c_t)))


def sweep_row(spec: RunSpec, r: dict) -> dict:
    """A campaign row as this sweep's flat row (``error``: why it could not be flown, the figures then None)."""
    row = {k: None for k in ROW_FIELDS}
    row.update(scenario=spec.scenario, controller=spec.controller, seed=spec.seed, m_p_kg=spec.m_p_kg,
               l_p_m=spec.l_p_m, c_t=spec.c_t, plant_change=spec.plant_change, skip_s=spec.skip_s,
               duration_s=spec.duration_s)
    if r["status"] in ("failed", "timeout"):
        row["error"] = r["reason"]
        return row
    row.update({k: r[k] for k in ("rms_m", "peak_m", "rms_flight_m", "peak_flight_m", "crashed", "items_reached",
                                  "mission_items", "sim_time_s", "wall_time_s", "cpu_time_s")})
    return row


def row_key(r) -> tuple:
    """What names a flight of the sweep, from a spec or from its row: its plant, and its length
    (``--duration-s``; a row without one, written before rows had it, is a whole flight)."""
    get = (lambda k: getattr(r, k)) if isinstance(r, RunSpec) else r.__getitem__
    duration_s = r.duration_s if isinstance(r, RunSpec) else r.get("duration_s")
    return (get("scenario"), get("controller"), int(get("seed")), float(get("m_p_kg")), float(get("l_p_m")),
            float(get("c_t")), get("plant_change"), None if duration_s is None else float(duration_s))


def resumed_rows(path: Path, plan: list[RunSpec]) -> dict:
    """The rows of ``path`` that are flights of ``plan`` and were flown (no ``error``), by key;
    a missing file is an empty sweep."""
    if not path.exists():
        return {}
    wanted, out = {row_key(sp) for sp in plan}, {}
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            r = json.loads(line)
            key = row_key(r)
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{path}, line {n}: not a row of this sweep ({e})") from None
        if key in wanted and not r.get("error"):
            out[key] = r
    return out


def run_one(spec: RunSpec) -> dict:
    """Fly one spec in this process (the campaign's in-process run); its flat row."""
    with tempfile.TemporaryDirectory(prefix="sweep-") as tmp:
        return sweep_row(spec, execute(campaign_run(spec), 0, tmp, in_process=True))


def run_all(run_specs: list[RunSpec], workers: int = 2, progress=None) -> list[dict]:
    """One row per spec, in the order of the specs: the campaign's in-process runs on a Dask
    ``LocalCluster`` of ``workers`` processes (1: one after another in this process).
    ``progress(i, n, row)`` is called as each flight ends."""
    runs = [campaign_run(sp) for sp in run_specs]
    n, count = len(runs), [0]

    def on_row(r):
        count[0] += 1
        if progress:
            progress(count[0], n, sweep_row(run_specs[r["index"]], r))

    with tempfile.TemporaryDirectory(prefix="sweep-") as tmp, open(os.devnull, "w") as quiet:
        out = driver.run(runs, tmp, workers, in_process=True, serial=workers <= 1, stream=quiet, on_row=on_row)
    if out.interrupted:
        raise KeyboardInterrupt
    return [sweep_row(sp, r) for sp, r in zip(run_specs, out.rows)]


# -- the aggregate -------------------------------------------------------------------------------
def _percentile(vals: list[float], q: float) -> float:
    import numpy as np
    return float(np.percentile(np.asarray(vals, dtype=float), q))


def _per_plant(rows: list[dict]) -> dict:
    """{(scenario, controller): {plant: mean RMS over the seeds, inf if any seed crashed or failed}}."""
    acc: dict = {}
    for r in rows:
        key = (r["scenario"], r["controller"])
        plant = (r["m_p_kg"], r["l_p_m"], r["c_t"])
        acc.setdefault(key, {}).setdefault(plant, []).append(
            math.inf if r["crashed"] or r["error"] or r["rms_m"] is None else r["rms_m"])
    return {k: {p: (sum(v) / len(v) if all(math.isfinite(x) for x in v) else math.inf) for p, v in d.items()}
            for k, d in acc.items()}


def aggregate(rows: list[dict], reference: str = REFERENCE) -> list[dict]:
    """Per scenario and controller: flights, mean / p95 / worst RMS (flights with a figure),
    crashes, failed; for a peer of ``reference``: plants compared, plants where ``reference``
    beats it, plants where ``reference`` crashed and it did not."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["controller"]), []).append(r)
    pp = _per_plant(rows)
    crashed_on: dict = {}
    for r in rows:
        if r["crashed"]:
            crashed_on.setdefault((r["scenario"], r["controller"]), set()).add((r["m_p_kg"], r["l_p_m"], r["c_t"]))
    sc_order = list(dict.fromkeys(r["scenario"] for r in rows))
    order = sorted(groups, key=lambda k: (sc_order.index(k[0]), k[1] != reference,
                                          CONTROLLERS.index(k[1]) if k[1] in CONTROLLERS else len(CONTROLLERS)))
    out = []
    for sc, c in order:
        g = groups[(sc, c)]
        vals = [r["rms_m"] for r in g if r["rms_m"] is not None and not r["error"]]
        a = {"scenario": sc, "controller": c, "flights": len(g), "plants": len(pp[(sc, c)]),
             "mean_rms_m": sum(vals) / len(vals) if vals else None,
             "median_rms_m": _percentile(vals, 50) if vals else None,
             "p95_rms_m": _percentile(vals, 95) if vals else None, "worst_rms_m": max(vals) if vals else None,
             "crashes": sum(1 for r in g if r["crashed"]), "failed": sum(1 for r in g if r["error"]),
             "compared_plants": None, "reference_beats": None, "reference_crashed_where_it_flew": None}
        ref = pp.get((sc, reference))
        if c != reference and ref is not None:
            mine = pp[(sc, c)]
            common = [p for p in mine if p in ref]
            a["compared_plants"] = len(common)
            a["reference_beats"] = sum(1 for p in common if ref[p] < mine[p])
            ref_crash = crashed_on.get((sc, reference), set())
            a["reference_crashed_where_it_flew"] = sum(1 for p in common if p in ref_crash
                                                       and p not in crashed_on.get((sc, c), set()))
        out.append(a)
    return out


def _f(v, nd=3) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{nd}f}"


def table(agg: list[dict], reference: str = REFERENCE) -> str:
    lines = [f"| scenario | controller | flights (plants) | mean RMS (m) | median RMS (m) | p95 RMS (m) | "
             f"worst RMS (m) | crashes | {reference} beats it on | {reference} crashed where it flew |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for a in agg:
        share = "-" if a["compared_plants"] is None else (
            f"{a['reference_beats']}/{a['compared_plants']} plants "
            f"({100.0 * a['reference_beats'] / a['compared_plants']:.0f} %)" if a["compared_plants"] else "0/0")
        crash = "-" if a["reference_crashed_where_it_flew"] is None else str(a["reference_crashed_where_it_flew"])
        failed = f", {a['failed']} failed" if a["failed"] else ""
        lines.append(f"| {a['scenario']} | {a['controller']} | {a['flights']} ({a['plants']}) | {_f(a['mean_rms_m'])} | "
                     f"{_f(a['median_rms_m'])} | {_f(a['p95_rms_m'])} | {_f(a['worst_rms_m'])} | {a['crashes']}{failed} | {share} | {crash} |")
    return "\n".join(lines)


def per_flight(rows: list[dict]) -> str:
    """Mean wall and CPU time per flight and scenario, in the worker (the CPU time is what the
    machine's load does not change)."""
    out = []
    for sc in dict.fromkeys(r["scenario"] for r in rows):
        g = [r for r in rows if r["scenario"] == sc and r["wall_time_s"]]
        if g:
            cpu = [r["cpu_time_s"] for r in g if r.get("cpu_time_s")]
            out.append(f"{sc}: {sum(r['sim_time_s'] for r in g) / len(g):.0f} s flights, "
                       f"{sum(r['wall_time_s'] for r in g) / len(g):.1f} s wall"
                       + (f", {sum(cpu) / len(cpu):.1f} s CPU" if cpu else "") + " per flight")
    return "\n".join(out)


# -- files -------------------------------------------------------------------------------------
def write_csv(rows: list[dict], path: Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(ROW_FIELDS))
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in ROW_FIELDS})


def plot(rows: list[dict], path: Path) -> str:
    """Mean RMS over the seeds per plant, one line per controller, a panel per scenario; a cross
    at the top of the panel where a controller crashed on that plant."""
    from gcs_tools.plots import _save, plt
    pp = _per_plant(rows)
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    fig, axes = plt.subplots(len(scenarios), 1, figsize=(11, 3.6 * len(scenarios)), squeeze=False)
    for ax, sc in zip(axes[:, 0], scenarios):
        plant_list = sorted({p for (s, _), d in pp.items() if s == sc for p in d})
        xs = list(range(len(plant_list)))
        finite = [v for (s, _), d in pp.items() if s == sc for v in d.values() if math.isfinite(v)]
        top = max(finite) * 1.3 if finite else 1.0
        for k, c in enumerate(controllers):
            d = pp.get((sc, c), {})
            ys = [d.get(p, math.nan) for p in plant_list]
            ax.plot(xs, [y if math.isfinite(y) else math.nan for y in ys], marker="o", ms=3, lw=1, color=f"C{k}",
                    label=c)
            bad = [x for x, y in zip(xs, ys) if not math.isfinite(y)]
            if bad:
                ax.plot(bad, [top * 0.8 ** k] * len(bad), "x", color=f"C{k}", ms=7)   # one row per controller
        ax.set_xticks(xs)
        ax.set_xticklabels([f"{m:g}/{l:g}/{c:g}" for m, l, c in plant_list], rotation=90, fontsize=7)
        ax.set(ylabel="RMS position error (m)", yscale="log",
               title=f"{sc}: mean RMS over the seeds per plant (m_p kg / l_p m / c_t); x: crashed")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("plant")
    return _save(fig, Path(path))


# -- the command line ----------------------------------------------------------------------------
def seeds_arg(text: str) -> list[int]:
    try:
        return seed_list(text)
    except ValueError as e:
        raise SweepError(f"--seeds {text!r}: {e}") from None


def grid_arg(items: list[str], base: dict) -> dict:
    """``KEY=V,V,...`` overrides of the grid (keys m_p, l_p, c_t)."""
    grid = dict(base)
    for it in items:
        key, eq, vals = it.partition("=")
        if not eq or key not in GRID_KEYS:
            raise SweepError(f"--grid {it!r}: expected KEY=V,V,... with KEY one of {', '.join(GRID_KEYS)}")
        _, lo, hi = GRID_KEYS[key]
        try:
            nums = tuple(float(v) for v in vals.split(","))
        except ValueError:
            raise SweepError(f"--grid {it!r}: the values must be numbers") from None
        bad = [v for v in nums if not (lo <= v <= hi)]
        if bad:
            raise SweepError(f"--grid {it!r}: {bad[0]:g} is outside [{lo:g}, {hi:g}]")
        grid[key] = nums
    return grid


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="the small grid: m_p 0,3, l_p 0.3, c_t 0.8,1.2, seed 0 (unless --seeds)")
    ap.add_argument("--grid", nargs="+", default=[], metavar="KEY=V,V", help="m_p=..., l_p=..., c_t=...")
    ap.add_argument("--seeds", default=None, help="default 0-2 (--quick: 0)")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS_DEFAULT))
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--duration-s", type=float, default=None, help="shorten every flight to this")
    ap.add_argument("--plant-change", choices=("drop", "keep"), default="drop",
                    help="drop (default): the grid plant for the whole flight; keep: the scenario's changes too")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", action="store_true", help="print one JSON object per flight (and no table)")
    ap.add_argument("--out", default=None, help="write rows.csv, summary.md and rms_per_plant.png here")
    ap.add_argument("--resume", action="store_true",
                    help="with --out: keep the flights already in DIR/rows.jsonl and fly only the rest")
    ap.add_argument("--from-rows", default=None, metavar="ROWS.jsonl",
                    help="fly nothing: the table (and with --out the files) of the rows a sweep wrote")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    try:
        grid = grid_arg(a.grid, QUICK_GRID if a.quick else GRID)
        seeds = seeds_arg(a.seeds or ("0" if a.quick else "0-2"))
        controllers = [c for c in a.controllers.split(",") if c]
        bad = [c for c in controllers if c not in CONTROLLERS]
        if bad or not controllers:
            raise SweepError(f"--controllers {a.controllers!r}: known controllers are {', '.join(CONTROLLERS)}")
        scenarios = [s for s in a.scenarios.split(",") if s]
        if not scenarios:
            raise SweepError("--scenarios: no scenario")
        if a.workers < 1:
            raise SweepError(f"--workers {a.workers}: at least 1")
        if a.duration_s is not None and not a.duration_s > 0:
            raise SweepError(f"--duration-s {a.duration_s:g}: must be above 0")
        if a.resume and not a.out:
            raise SweepError("--resume needs --out DIR (the sweep whose rows.jsonl it goes on with)")
    except SweepError as e:
        ap.error(str(e))
    plan = specs(scenarios, controllers, grid, seeds, a.duration_s, a.plant_change)
    t0 = time.perf_counter()
    if a.from_rows:
        try:
            rows = [json.loads(line) for line in Path(a.from_rows).read_text().splitlines() if line.strip()]
        except (OSError, json.JSONDecodeError) as e:
            ap.error(f"--from-rows {a.from_rows}: {e}")
        return _report(a, argv, rows, None)

    def progress(i, n, r):
        what = (f"RMS {_f(r['rms_m'])} m, {r['wall_time_s']:.1f} s" if not r["error"] else f"FAILED: {r['error']}")
        print(f"[{i}/{n}] {r['scenario']} {r['controller']} seed {r['seed']} m_p {r['m_p_kg']:g} l_p {r['l_p_m']:g} "
              f"c_t {r['c_t']:g}: {what}{'  CRASHED' if r['crashed'] else ''}", file=sys.stderr, flush=True)

    done: dict = {}
    if a.resume:
        try:
            done = resumed_rows(Path(a.out) / "rows.jsonl", plan)
        except (OSError, ValueError) as e:
            ap.error(f"--resume: {e}")
    todo = [sp for sp in plan if row_key(sp) not in done]
    print(f"{len(todo)} flights on {a.workers} worker(s)"
          + (f" ({len(done)} already in {Path(a.out) / 'rows.jsonl'})" if a.resume else ""), file=sys.stderr, flush=True)
    log = None
    if a.out:
        Path(a.out).mkdir(parents=True, exist_ok=True)
        # as the flights end: a cut-short sweep keeps them (--resume appends to them)
        log = open(Path(a.out) / "rows.jsonl", "a" if a.resume else "w")

    def report(i, n, r):
        progress(i, n, r)
        if log is not None:
            log.write(json.dumps(r) + "\n")
            log.flush()

    try:
        new = dict(zip(map(row_key, todo), run_all(todo, a.workers, report))) if todo else {}
    finally:
        if log is not None:
            log.close()
    rows = [done.get(row_key(sp)) or new[row_key(sp)] for sp in plan]
    return _report(a, argv, rows, time.perf_counter() - t0)


def _report(a, argv, rows: list[dict], wall: float | None) -> int:
    agg = aggregate(rows)
    how = (f"{len(rows)} flights in {wall:.0f} s on {a.workers} worker(s)" if wall is not None
           else f"{len(rows)} flights read from {a.from_rows}")
    failed = [r for r in rows if r["error"]]
    if a.json:
        for r in rows:
            print(json.dumps(r))
    else:
        print(table(agg))
        print(f"\n{how}")
        print(per_flight(rows))
    if a.out:
        d = Path(a.out)
        d.mkdir(parents=True, exist_ok=True)
        write_csv(rows, d / "rows.csv")
        cmd = "python bench/payload_sweep.py " + " ".join(argv if argv is not None else sys.argv[1:])
        (d / "summary.md").write_text(f"`{cmd}`\n\n{table(agg)}\n\n{how}\n{per_flight(rows)}\n")
        (d / "aggregate.json").write_text(json.dumps(agg, indent=1))
        plot(rows, d / "rms_per_plant.png")
        print(f"wrote {d / 'rows.csv'}, {d / 'summary.md'}, {d / 'rms_per_plant.png'}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
