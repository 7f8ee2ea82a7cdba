"""Replanning with the adaptive loops' estimates (PLN_REPLAN_EST 0 against 1) on paper-main.

    python bench/replan_est.py [--seeds 0-4] [--variants main,heavy,limit] [--json] [--from-rows FILE]

Each flight is the in-process lockstep flight as ``tandem fly`` flies it
(``gcs_tools.lockstep.fly_summary``, the ``full`` controller). Variants:

- ``main``: paper-main as it is (Table I's plant change at 36 s: m_p 1 kg, l_p 0.3 m, c_t 0.92);
- ``heavy``: the change at 16 s (during leg 2, before two planned legs) to a payload of 6 kg
  (``(m+m_p)/c_t`` 9.8 kg against the nominal 5 kg), with the projection bound ``CTL_AOUT1_MAX``
  raised to 12 kg so that the outer estimate can reach it.
- ``limit``: as ``heavy`` with 8.5 kg (``(m+m_p)/c_t`` 12.5 kg, hover at 77 % of full thrust;
  the planner's own thrust limit, ``PLN_THR_MARGIN`` 0.15, binds on the nominal plan's peak) and
  ``CTL_AOUT1_MAX`` 14.

Per flight: RMS position error after the plant change (the second phase), whether the mission
completed (last item reached, landed, disarmed), the time from the mission's start to its last
item, the closest approach to an obstacle, the largest rotor command (fraction of T_max) and the
share of the time in the air (above 0.3 m) a rotor sat at a limit (0 or 1), the replans and how
they ended. The table gives each variant and setting over the seeds: mean (and worst) of each
figure, completions, crashes. ``--json`` prints one object per flight instead;
``--from-rows FILE`` prints the table of such a file without flying.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gcs_tools.lockstep import fly_summary  # noqa: E402
from gcs_tools.logs import Log  # noqa: E402
from tandem_common.events import EventKind  # noqa: E402
from tandem_common.validate import seed_list  # noqa: E402

VARIANTS = {
    "main": ((), ()),
    "heavy": (("plant_change=[{t_s = 16.0, m_p_kg = 6.0, l_p_m = 0.3, c_t = 0.92}]",), ("CTL_AOUT1_MAX=12",)),
    "limit": (("plant_change=[{t_s = 16.0, m_p_kg = 8.5, l_p_m = 0.3, c_t = 0.92}]",), ("CTL_AOUT1_MAX=14",)),
}


def fly_one(variant: str, seed: int, replan: int) -> dict:
    sets, params = VARIANTS[variant]
    with tempfile.TemporaryDirectory(prefix="replan-est-") as d:
        s = fly_summary("paper-main", seed, "full", sets=sets, params=params + (f"PLN_REPLAN_EST={replan}",),
                        keep_logs=d)
        ap, sim = Log(f"{d}/autopilot.mcap"), Log(f"{d}/sim.mcap")
        armed = [r for r in sim.get("/sim/truth") if r["armed"] and r["z_m"] > 0.3]     # in the air
        events = ap.get("/autopilot/events")
    u = [max(r["u_L"], r["u_R"]) for r in armed]
    lo = [min(r["u_L"], r["u_R"]) for r in armed]
    start = next((e["t_s"] for e in events if e["kind"] == EventKind.MODE_CHANGE
                  and e.get("fields", {}).get("to") == "MISSION"), None)
    last = str(s["ground_station"]["mission_items"] - 1)
    end = next((e["t_s"] for e in events if e["kind"] == EventKind.ITEM_REACHED
                and str(e.get("fields", {}).get("seq")) == last), None)
    states = [e.get("fields", {}).get("state") for e in events if e["kind"] == EventKind.PLAN]
    phases = s["phases"]
    return {"variant": variant, "seed": seed, "PLN_REPLAN_EST": replan,
            "rms_after_change_m": phases[1]["rms_position_error_m"] if len(phases) > 1 else None,
            "rms_m": s["rms_position_error_m"], "mission_completed": bool(s["mission_completed"]),
            "crashed": bool(s["crashed"]), "time_to_complete_s": (end - start) if s["mission_completed"] else None,
            "min_obstacle_clearance_m": s["min_obstacle_clearance_m"], "max_thrust_ratio": max(u) if u else None,
            "at_limit_fraction": (sum(1 for a, b in zip(u, lo) if a >= 1.0 or b <= 0.0) / len(u)) if u else None,
            "replans": states.count("replan"), "replanned": states.count("replanned"),
            "replan_failed": states.count("replan_failed"), "replan_dropped": states.count("replan_dropped"),
            "a_out_hat_end": s["parameter_estimates"]["a_out_hat"], "wall_time_s": s["wall_time_s"]}


def _mean(v):
    v = [x for x in v if x is not None]
    return sum(v) / len(v) if v else None


def _f(v, fmt="{:.3f}"):
    return "-" if v is None else fmt.format(v)


def table(rows: list[dict]) -> str:
    out = ["| variant | PLN_REPLAN_EST | RMS after the change (m), mean / worst | completed | crashed | "
           "time to complete (s), mean | min clearance (m), mean / least | max thrust ratio, mean / most | "
           "rotor at a limit | replans (replanned / failed / dropped) |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for variant in dict.fromkeys(r["variant"] for r in rows):
        for est in (0, 1):
            g = [r for r in rows if r["variant"] == variant and r["PLN_REPLAN_EST"] == est]
            if not g:
                continue
            rms = [r["rms_after_change_m"] for r in g]
            clr = [r["min_obstacle_clearance_m"] for r in g]
            thr = [r["max_thrust_ratio"] for r in g]
            worst = max((x for x in rms if x is not None), default=None)
            least = min((x for x in clr if x is not None), default=None)
            most = max((x for x in thr if x is not None), default=None)
            out.append(f"| {variant} | {est} | {_f(_mean(rms))} / {_f(worst)} | "
                       f"{sum(r['mission_completed'] for r in g)}/{len(g)} | {sum(r['crashed'] for r in g)} | "
                       f"{_f(_mean([r['time_to_complete_s'] for r in g]), '{:.1f}')} | "
                       f"{_f(_mean(clr))} / {_f(least)} | {_f(_mean(thr))} / {_f(most)} | "
                       f"{_f(_mean([r['at_limit_fraction'] for r in g]), '{:.1%}')} | "
                       f"{sum(r['replans'] for r in g)} ({sum(r['replanned'] for r in g)} / "
                       f"{sum(r['replan_failed'] for r in g)} / {sum(r['replan_dropped'] for r in g)}) |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-4", help="seeds: 0-4 or 0,2,3")
    ap.add_argument("--variants", default="main,heavy,limit", help=f"of {', '.join(VARIANTS)}")
    ap.add_argument("--json", action="store_true", help="one JSON object per flight instead of the table")
    ap.add_argument("--from-rows", metavar="FILE", help="print the table of a --json output without flying")
    a = ap.parse_args(argv)
    if a.from_rows:
        try:
            rows = [json.loads(line) for line in Path(a.from_rows).read_text().splitlines() if line.strip()]
        except (OSError, json.JSONDecodeError) as e:
            ap.error(f"--from-rows {a.from_rows}: {e}")
        print(table(rows))
        return 0
    variants = [v for v in a.variants.split(",") if v]
    bad = [v for v in variants if v not in VARIANTS]
    if bad:
        ap.error(f"--variants: {', '.join(bad)}: unknown (known: {', '.join(VARIANTS)})")
    try:
        seeds = seed_list(a.seeds)
    except ValueError as e:
        ap.error(f"--seeds {a.seeds!r}: {e}")
    rows = []
    for v in variants:
        for seed in seeds:
            for est in (0, 1):
                r = fly_one(v, seed, est)
                rows.append(r)
                if a.json:
                    print(json.dumps(r), flush=True)
                else:
                    print(f"{v} seed {seed} PLN_REPLAN_EST {est}: RMS after {_f(r['rms_after_change_m'])} m, "
                          f"completed {r['mission_completed']}, replans {r['replans']}", file=sys.stderr, flush=True)
    if not a.json:
        print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
