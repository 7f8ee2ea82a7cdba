"""A campaign's results: the table (one row per run, Parquet through pyarrow and CSV), the
aggregate per scenario, condition and controller (mean, p95 and worst RMS, crashes, failures) as
Markdown, and its figure."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from tandem_common.controllers import CONTROLLERS

from .execute import ROW_FIELDS

FLOAT_FIELDS = ("rms_m", "peak_m", "rms_flight_m", "peak_flight_m", "sim_time_s", "wall_time_s", "cpu_time_s",
                "real_time_factor")
JSON_FIELDS = ("phases", "phases_skip", "estimates")     # lists and tables: JSON text in the table
INT_FIELDS = ("index", "seed", "draw", "items_reached", "mission_items")
BOOL_FIELDS = ("crashed", "mission_completed")


def columns(rows: list[dict]) -> list[str]:
    """The table's columns: the fixed ones, the perturbation keys after ``condition``."""
    extra = list(dict.fromkeys(k for r in rows for k in r if k not in ROW_FIELDS))
    i = ROW_FIELDS.index("condition") + 1
    return list(ROW_FIELDS[:i]) + extra + list(ROW_FIELDS[i:])


def write_table(rows: list[dict], out: Path) -> tuple[Path, Path]:
    """``results.parquet`` and ``results.csv`` (the same columns; a value a run lacks is empty)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    cols = columns(rows)
    fields = []
    for c in cols:
        vals = [r.get(c) for r in rows]
        if c in FLOAT_FIELDS:
            t = pa.float64()
        elif c in INT_FIELDS:
            t = pa.int64()
        elif c in BOOL_FIELDS:
            t = pa.bool_()
        elif c in ROW_FIELDS:
            t = pa.string()
        else:                   # a perturbation: numbers as float64, anything else as text
            nums = all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in vals)
            t = pa.float64() if nums else pa.string()
        if t == pa.string():
            vals = [None if v is None else _text(v) for v in vals]
        elif t == pa.float64():
            vals = [None if v is None else float(v) for v in vals]
        fields.append((c, pa.array(vals, type=t)))
    table = pa.table(dict(fields))
    pq_path, csv_path = out / "results.parquet", out / "results.csv"
    pq.write_table(table, pq_path)
    with open(csv_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: None if r.get(k) is None else _text(r[k]) if k in JSON_FIELDS else r[k] for k in cols})
    return pq_path, csv_path


def _text(v) -> str:
    return json.dumps(v) if isinstance(v, (list, dict)) else str(v)


def percentile(vals: list[float], q: float) -> float:
    import numpy as np
    return float(np.percentile(np.asarray(vals, dtype=float), q))


def aggregate(rows: list[dict]) -> list[dict]:
    """Per scenario, condition and controller (in the order of the runs): runs, mean / p95
    (numpy's linear interpolation) / worst RMS over the runs that flew (crashed ones included),
    crashes, failed (failed or timed out)."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["condition"], r["controller"]), []).append(r)
    out = []
    for (sc, cond, ctl), g in groups.items():
        vals = [r["rms_m"] for r in g if r["status"] in ("ok", "crashed") and r["rms_m"] is not None]
        out.append({"scenario": sc, "condition": cond, "controller": ctl, "runs": len(g), "flown": len(vals),
                    "mean_rms_m": sum(vals) / len(vals) if vals else None,
                    "p95_rms_m": percentile(vals, 95) if vals else None, "worst_rms_m": max(vals) if vals else None,
                    "crashes": sum(1 for r in g if r["status"] == "crashed"),
                    "failed": sum(1 for r in g if r["status"] in ("failed", "timeout"))})
    return out


def _f(v, nd=3) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{nd}f}"


def markdown(name: str, rows: list[dict], agg: list[dict], figure: str | None, how: str = "") -> str:
    lines = [f"# Campaign {name}", "", f"{len(rows)} runs: " + ", ".join(
        f"{sum(1 for r in rows if r['status'] == s)} {s}" for s in ("ok", "crashed", "failed", "timeout")) + "."]
    if how:
        lines += ["", how]
    lines += ["", "RMS: position error after each scenario's skip_s; mean, p95 and worst over the runs that flew "
              "(crashed ones included).", "",
              "| scenario | condition | controller | runs | mean RMS (m) | p95 RMS (m) | worst RMS (m) | crashes | failed |",
              "|---|---|---|---|---|---|---|---|---|"]
    for a in agg:
        lines.append(f"| {a['scenario']} | {a['condition']} | {a['controller'] or '(scenario)'} | {a['runs']} | "
                     f"{_f(a['mean_rms_m'])} | {_f(a['p95_rms_m'])} | {_f(a['worst_rms_m'])} | {a['crashes']} | "
                     f"{a['failed']} |")
    bad = [r for r in rows if r["status"] != "ok"]
    if bad:
        lines += ["", "## Runs that crashed or failed", "", "| run | scenario | controller | seed | condition | status | "
                  "reason | logs |", "|---|---|---|---|---|---|---|---|"]
        for r in bad:
            reason = (r["reason"] or "").replace("|", "/").replace("\n", " ")
            lines.append(f"| {r['run_id']} | {r['scenario']} | {r['controller'] or '(scenario)'} | {r['seed']} | "
                         f"{r['condition']} | {r['status']} | {reason} | {r['log_dir'] or '-'} |")
    if figure:
        lines += ["", f"![RMS per run, by condition and controller]({figure})"]
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], path: Path) -> str:
    """Each run's RMS (log scale) per condition, one colour per controller; x: crashed, a triangle
    at the top: failed."""
    from ..plots import _save, plt
    conds = list(dict.fromkeys((r["scenario"], r["condition"]) for r in rows))
    ctls = list(dict.fromkeys(r["controller"] for r in rows))
    ctls.sort(key=lambda c: CONTROLLERS.index(c) if c in CONTROLLERS else -1)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.5 * len(conds) + 3), 4.2))
    finite = [r["rms_m"] for r in rows if r["rms_m"] is not None and math.isfinite(r["rms_m"]) and r["rms_m"] > 0]
    top = max(finite) * 2 if finite else 1.0
    width = 0.8 / max(len(ctls), 1)
    for k, c in enumerate(ctls):
        for status, marker in (("ok", "o"), ("crashed", "x")):
            pts = [(conds.index((r["scenario"], r["condition"])) + (k - (len(ctls) - 1) / 2) * width, r["rms_m"])
                   for r in rows if r["controller"] == c and r["status"] == status and r["rms_m"]]
            if pts:
                ax.plot(*zip(*pts), marker, ls="", ms=4, color=f"C{k}",
                        label=(c or "(scenario)") if status == "ok" else None)
        bad = [conds.index((r["scenario"], r["condition"])) + (k - (len(ctls) - 1) / 2) * width
               for r in rows if r["controller"] == c and r["status"] in ("failed", "timeout")]
        if bad:
            ax.plot(bad, [top] * len(bad), "v", ls="", ms=6, color=f"C{k}")
    ax.set_xticks(range(len(conds)))
    ax.set_xticklabels([f"{s}\n{c}" if len({s for s, _ in conds}) > 1 else c for s, c in conds], rotation=90,
                       fontsize=7)
    ax.set(ylabel="RMS position error (m)", yscale="log", title="RMS per run (x: crashed, triangle: failed)")
    ax.grid(True, which="both", alpha=0.3)
    if ctls:
        ax.legend(loc="best", fontsize=8)
    return _save(fig, Path(path))


def write(name: str, rows: list[dict], out: Path, how: str = "") -> dict:
    """Every file of the results into ``out``; their paths."""
    out = Path(out)
    pq_path, csv_path = write_table(rows, out)
    agg = aggregate(rows)
    fig = plot(rows, out / "report.png") if rows else None
    md = out / "report.md"
    md.write_text(markdown(name, rows, agg, Path(fig).name if fig else None, how))
    return {"parquet": str(pq_path), "csv": str(csv_path), "report": str(md), "figure": fig}
