"""``tandem``: the ground-station tools.

    tandem fly SCENARIO [--controller NAME] [--seed N] [--feedback estimate|truth] [--json]
                        [--out DIR] [--set SECTION.KEY=VALUE ...] [--param NAME=VALUE ...] [--no-plots]
    tandem analyze RUN_DIR|LOG... [--plots DIR] [--json] [--skip-s S]
    tandem compare RUN_DIR... [--plots DIR] [--json]
"""
from __future__ import annotations

import argparse
import json
import sys

CONTROLLERS = ("full", "nonadaptive", "linear", "pid", "lqr")


def _fmt(v, unit="m"):
    return "-" if v is None else f"{v:.3f} {unit}"


def cmd_fly(a) -> int:
    from .fly import FlyError, fly
    try:
        s = fly(a.scenario, a.controller, a.seed, a.feedback, a.out, a.set, a.param, a.log_rate_hz,
                plots=not a.no_plots)
    except FlyError as e:
        print(f"tandem fly: {e}", file=sys.stderr)
        return 1
    if a.json:
        print(json.dumps(s))
    else:
        print(f"{s['scenario']} / {s['controller']} / seed {s['seed']} / feedback {s['feedback']}: "
              f"{s['sim_time_s'] or 0:.1f} s simulated in {s['wall_time_s']:.1f} s ({s['real_time_factor'] or 0:.1f}x)")
        print(f"  position error: RMS {_fmt(s.get('rms_position_error_m'))}, peak {_fmt(s.get('max_position_error_m'))}"
              f"{'  CRASHED' if s['crashed'] else ''}")
        for p in s.get("phases", []):
            print(f"  {p['name']:<15} {p['t_start_s']:7.1f}-{p['t_end_s']:7.1f} s  RMS {_fmt(p['rms_position_error_m'])}"
                  f"  peak {_fmt(p['max_position_error_m'])}")
        pe = s.get("parameter_estimates") or {}
        if pe.get("a_out_hat"):
            print(f"  a_hat_out {[round(v, 3) for v in pe['a_out_hat']]} (true {[round(v, 3) for v in pe.get('a_out_true', [])]})")
            print(f"  a_hat_in  {[round(v, 3) for v in pe['a_in_hat']]} (true {[round(v, 3) for v in pe.get('a_in_true', [])]})")
        print(f"  logs: {s['logs']['autopilot']}, {s['logs']['simulator']}")
        if s.get("plots"):
            print(f"  plots: {', '.join(s['plots'])}")
        for p in s["problems"]:
            print(f"  problem: {p}")
    return 0 if not s["problems"] else 1


def _open(paths):
    from .analysis import RunError, open_run
    try:
        return open_run(paths)
    except RunError as e:
        print(f"tandem: {e}", file=sys.stderr)
        return None


def cmd_analyze(a) -> int:
    from .analysis import analyze
    from .progress import Progress
    bar = Progress("analyzing", 3)
    bar.update(0, "reading logs")
    run = _open(a.paths)
    if run is None:
        return 2
    bar.update(1, "metrics")
    s = analyze(run, a.skip_s)
    if a.plots:
        from .plots import plot_run
        bar.update(2, "plots")
        s["plots"] = plot_run(run, a.plots)
    bar.close()
    if a.json:
        print(json.dumps(s))
        return 0
    print(f"{s['scenario']} / {s['controller']} / seed {s['seed']} / feedback {s['feedback']}: "
          f"{s['sim_time_s'] or 0:.1f} s simulated, real-time factor {s['real_time_factor'] or 0:.1f}"
          f"{'' if all(s['logs_complete'].values()) else '  (a log was cut short: read up to its last chunk)'}")
    print(f"  position error: RMS {_fmt(s['rms_position_error_m'])}, peak {_fmt(s['max_position_error_m'])}"
          f"{'  CRASHED' if s['crashed'] else ''}")
    for p in s["phases"]:
        print(f"  {p['name']:<15} {p['t_start_s']:7.1f}-{p['t_end_s']:7.1f} s  RMS {_fmt(p['rms_position_error_m'])}"
              f"  peak {_fmt(p['max_position_error_m'])}")
    for leg in s["legs"]:
        print(f"  leg {leg['mode']:<10} {leg['t_start_s']:7.1f}-{leg['t_end_s']:7.1f} s  RMS {_fmt(leg['rms_position_error_m'])}")
    for r in s["reconvergence"]:
        v = r["reconverged_after_s"]
        print(f"  re-converged {'after ' + format(v, '.1f') + ' s' if v is not None else 'never'} from the change at {r['t_change_s']:.1f} s")
    pt, sat, ekf = s["pitch"], s["saturation"], s["ekf"]
    print(f"  pitch tracking: RMS {_fmt(pt['rms_pitch_error_rad'], 'rad')}; saturated commands "
          f"{100 * (sat['commanded_saturation_fraction'] or 0):.1f} %")
    print("  EKF RMS error: " + ", ".join(f"{k} {_fmt(v, '')}" for k, v in ekf["rms_error"].items()))
    for sensor, n in ekf["nis"].items():
        inside = n["fraction_inside_95"]
        print(f"  NIS {sensor}: mean {n['mean_nis']:.2f} (dof {n['dof']}), {100 * inside:.0f} % inside the 95 % bounds, "
              f"{n['rejected']} rejected of {n['count']}" if inside is not None else f"  NIS {sensor}: mean {n['mean_nis']:.2f}")
    for e in s["estimates_per_phase"]:
        print(f"  at {e['t_s']:.1f} s: a_hat_out {[round(v, 3) for v in e['a_out_hat']]} (true "
              f"{[round(v, 3) for v in e['a_out_true']]}), a_hat_in {[round(v, 3) for v in e['a_in_hat']]} (true "
              f"{[round(v, 3) for v in e['a_in_true']]})")
    for f in s.get("plots", []):
        print(f"  plot: {f}")
    return 0


def cmd_compare(a) -> int:
    from .analysis import analyze
    runs = []
    for p in a.runs:
        r = _open([p])
        if r is None:
            return 2
        runs.append(r)
    rows = [(r, analyze(r)) for r in runs]
    plots = []
    if a.plots:
        from .plots import plot_compare
        plots = plot_compare(runs, a.plots)
    if a.json:
        print(json.dumps({"runs": [dict(s, run=r.path) for r, s in rows], "plots": plots}))
        return 0
    names = [p["name"] for p in rows[0][1]["phases"]]
    head = "| run | controller | feedback | RMS | peak | " + " | ".join(f"RMS {n}" for n in names) + " | crashed |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for r, s in rows:
        ph = " | ".join(_fmt(p["rms_position_error_m"]) for p in s["phases"])
        print(f"| {r.name} | {s['controller']} | {s['feedback']} | {_fmt(s['rms_position_error_m'])} | "
              f"{_fmt(s['max_position_error_m'])} | {ph} | {s['crashed']} |")
    for f in plots:
        print(f"plot: {f}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tandem", description="Ground-station tools for the tandem SITL.")
    sub = ap.add_subparsers(dest="command", required=True)
    f = sub.add_parser("fly", help="start simulator and autopilot, fly a scenario, print a summary")
    f.add_argument("scenario", help="built-in scenario name or a TOML file")
    f.add_argument("--controller", choices=CONTROLLERS, default=None, help="override the scenario's controller")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--feedback", choices=("estimate", "truth"), default="estimate")
    f.add_argument("--json", action="store_true", help="print the summary as one JSON object on the last line")
    f.add_argument("--out", default=None, help="folder for the run's logs (default: a new folder under ./runs/)")
    f.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="scenario override")
    f.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="autopilot parameter")
    f.add_argument("--log-rate-hz", type=float, default=50.0, help="rate of the per-tick log records")
    f.add_argument("--no-plots", action="store_true", help="do not draw the run's figures")
    f.set_defaults(func=cmd_fly)
    an = sub.add_parser("analyze", help="metrics and figures of a run from its logs")
    an.add_argument("paths", nargs="+", metavar="RUN_DIR|LOG", help="a run folder, or its two MCAP files")
    an.add_argument("--plots", default=None, metavar="DIR", help="draw the figures into DIR")
    an.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    an.add_argument("--skip-s", type=float, default=0.0, help="leave out the first seconds of each phase")
    an.set_defaults(func=cmd_analyze)
    co = sub.add_parser("compare", help="a table of several runs' metrics, and an overlay of their paths")
    co.add_argument("runs", nargs="+", metavar="RUN_DIR")
    co.add_argument("--plots", default=None, metavar="DIR", help="draw the overlay into DIR")
    co.add_argument("--json", action="store_true")
    co.set_defaults(func=cmd_compare)
    return ap


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    return a.func(a)


if __name__ == "__main__":
    sys.exit(main())
