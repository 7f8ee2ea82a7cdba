"""``tandem``: the ground-station tools.

    tandem fly SCENARIO [--controller NAME] [--seed N] [--feedback estimate|truth] [--json]
                        [--out DIR] [--set SECTION.KEY=VALUE ...] [--param NAME=VALUE ...]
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
        s = fly(a.scenario, a.controller, a.seed, a.feedback, a.out, a.set, a.param, a.log_rate_hz)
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
        for p in s["problems"]:
            print(f"  problem: {p}")
    return 0 if not s["problems"] else 1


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
    f.set_defaults(func=cmd_fly)
    return ap


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    return a.func(a)


if __name__ == "__main__":
    sys.exit(main())
