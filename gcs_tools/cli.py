"""``tandem``: the ground-station tools.

    tandem fly SCENARIO [--controller NAME] [--seed N] [--feedback estimate|truth] [--json]
                        [--out DIR] [--set SECTION.KEY=VALUE ...] [--param NAME=VALUE ...] [--no-plots]
                        [--allow-crash]
    tandem analyze RUN_DIR|LOG... [--plots DIR] [--json] [--skip-s S]
    tandem compare RUN_DIR... [--plots DIR] [--json]
    tandem logs recover RUN_DIR|LOG...
    tandem sitl [SCENARIO] [--speed X | --lockstep-max] [--instance N] [--gcs HOST:PORT] [--no-upload]
                [--gcs-bind ADDR] [--signing-key FILE]
    tandem keygen FILE
    tandem arm|disarm|land|rtl [--force] | start [--arm]      [--connect CONN | --instance N] [--sysid ID]
    tandem takeoff ALT | mode NAME | param list|get|set|load|save ... | watch

Exit codes: 2 is a usage error everywhere (a bad scenario, option, file or value: nothing was
done). ``tandem fly``: 0 flown (no crash, every mission item reached, both processes exited
cleanly), 1 a process failed or the vehicle refused the flight's set-up, 3 the vehicle crashed
(``--allow-crash``: 0), 4 the mission was not completed. ``tandem sitl``: 0 stopped on Ctrl-C or
SIGTERM, 1 a process failed, 2 a usage error (a bad scenario, a UDP port in use). Client commands:
0 accepted, 1 refused or no answer, 2 no vehicle or a bad argument.
"""
from __future__ import annotations

import argparse
import json
import sys

from tandem_common.validate import PORT, SEED, SYSTEM_ID, OneLineParser, arg_number

CONTROLLERS = ("full", "nonadaptive", "linear", "pid", "lqr")

SITL_HELP = """Start simulator and autopilot and keep them running for any ground station (QGroundControl,
MAVProxy, MAVSDK, the tandem client commands) until Ctrl-C.

Several vehicles side by side: --instance N gives each its own ports and system id, as PX4 SITL
instances do:

  what                                   instance N   instance 0
  GCS port (the vehicle sends there)     14550 + N    14550   tandem ... --instance N, or --connect udpin:0.0.0.0:14550
  vehicle's MAVLink port (it listens)    18570 + N    18570   --connect udpout:127.0.0.1:18570
  simulator port (autopilot <-> sim)     4560 + N     4560
  MAV_SYS_ID                             1 + N        1

A port that another process holds is reported before anything starts (exit 2).
While the vehicle is armed a status line comes every few seconds (simulated time, mode, armed, altitude)."""


def _fmt(v, unit="m"):
    return "-" if v is None else f"{v:.3f} {unit}"


FLY_EXIT_CODES = """exit codes (for CI):
  0  flown: no crash, every mission item reached, both processes exited cleanly
  1  a process failed, or the vehicle refused the flight's set-up (parameters, mission, arming)
  2  usage error: a bad scenario, --set, --param or option (nothing was flown)
  3  the vehicle crashed (--allow-crash: 0, for studies that crash on purpose)
  4  the vehicle did not complete its mission (not every item reached)"""


def cmd_plan(a) -> int:
    from .plan import PlanError, plan_scenario
    try:
        r = plan_scenario(a.scenario, a.budget, a.seed, a.set, a.param)
    except PlanError as e:
        print(f"tandem plan: {e}", file=sys.stderr)
        return 2
    if a.json:
        print(json.dumps(r))
        return 0
    print(f"{r['scenario']}: cost {r['cost']:.3f}, tau {r['duration_s']:.2f} s, first solution in "
          f"{r['first_solution_s'] * 1e3:.0f} ms, {r['iterations']} iterations, {r['nodes']} nodes "
          f"(budget {r['budget']} a leg, seed {r['seed']}, {r['plan_wall_s']:.2f} s in all)")
    clear = r["min_clearance_m"]
    print(f"  clearance {'-' if clear is None else f'{clear:.2f} m'}, thrust up to {r['max_thrust_n']:.1f} N, "
          f"pitch up to {r['max_pitch_rad']:.3f} rad")
    for leg in r["legs"]:
        print(f"  leg {leg['leg']} to item {leg['seq']} at x = {leg['to'][0]:.1f} m, z = {leg['to'][1]:.1f} m: "
              f"cost {leg['cost']:.3f}, {leg['duration_s']:.2f} s, {leg['nodes']} nodes, first solution at "
              f"iteration {leg['first_solution_iteration']}")
    print("  t_s       x_m       z_m      xd_mps    zd_mps    xdd_mps2  zdd_mps2")
    for row in r["samples"]:
        print("  " + "".join(f"{v:<10.3f}" for v in row))
    return 0


CAMPAIGN_EXIT_CODES = """exit codes:
  0  every run flew (crashed runs included: a crash is a result, counted in the report)
  1  a run failed or timed out (a row with its reason and logs), or the scheduler was unreachable
  2  a bad spec or option (nothing was flown)
  130  interrupted: the runs done so far are kept; --resume flies the rest"""


def cmd_campaign(a) -> int:
    from .campaign import CampaignError, campaign
    from .campaign.driver import SchedulerError
    if a.workers < 1:
        print(f"tandem campaign: --workers {a.workers}: at least 1", file=sys.stderr)
        return 2
    if a.scheduler and not a.scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        print(f"tandem campaign: --scheduler {a.scheduler!r}: expected an address like tcp://HOST:PORT", file=sys.stderr)
        return 2
    try:
        outcome, files, runs, d = campaign(a.spec, a.out, a.workers, a.scheduler, a.resume, a.in_process)
    except CampaignError as e:
        print(f"tandem campaign: {e}", file=sys.stderr)
        return 2
    except SchedulerError as e:
        print(f"tandem campaign: {e}", file=sys.stderr)
        return 1
    rows = outcome.rows
    bad = [r for r in rows if r["status"] in ("failed", "timeout")]
    crashed = sum(1 for r in rows if r["status"] == "crashed")
    print(f"{len(rows)}/{len(runs)} runs ({outcome.flown} flown in {outcome.wall_s:.0f} s on {outcome.workers} "
          f"worker(s), {outcome.resumed} resumed): {len(rows) - len(bad) - crashed} ok, {crashed} crashed, "
          f"{len(bad)} failed")
    if files:
        print(f"  results: {files['parquet']}, {files['csv']}")
        print(f"  report: {files['report']}")
    for r in bad:
        print(f"  {r['status']}: run {r['run_id']} ({r['scenario']} {r['controller'] or ''} seed {r['seed']} "
              f"{r['condition']}): {r['reason']}; logs {r['log_dir']}")
    if outcome.interrupted:
        print(f"tandem campaign: interrupted: {len(rows)} of {len(runs)} runs done; `tandem campaign {a.spec} "
              f"--out {d} --resume` flies the rest", file=sys.stderr)
        return 130
    return 1 if bad else 0


def cmd_fly(a) -> int:
    from .fly import EXIT_FAILED, EXIT_USAGE, FlyError, exit_code, fly
    try:
        s = fly(a.scenario, a.controller, a.seed, a.feedback, a.out, a.set, a.param, a.log_rate_hz,
                plots=not a.no_plots, signing_key=a.signing_key)
    except FlyError as e:
        print(f"tandem fly: {e}", file=sys.stderr)
        return EXIT_USAGE if e.usage else EXIT_FAILED
    code = exit_code(s, a.allow_crash)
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
        if pe.get("w_hat"):
            print(f"  w_hat     {[round(v, 3) for v in pe['w_hat']]} (wind estimate: x, z force N, moment N m, before c_t)")
        g = s.get("ground_station") or {}
        if g:
            up = ", ".join(f"{k} {n}" for k, n in g["uploaded"].items() if n) or "nothing"
            started = {"scenario": "the scenario's [start]", "ground station": "this ground station",
                       "none": "nobody (no mission, no [start])"}[g["start"]]
            print(f"  ground station: {g['params_set']} parameters set, uploaded {up}; started by {started}"
                  + (f"; mission items reached {len(g['reached'])}/{g['mission_items']}" if g["mission_items"] else "")
                  + ("; landed and disarmed" if g["landed"] else "")
                  + ((", mission completed" if s.get("mission_completed") else ", mission not completed")
                     if g["mission_items"] else ""))
        c = s.get("min_obstacle_clearance_m")
        if c is not None:
            print(f"  obstacles: closest approach of the path's centre {c:.3f} m"
                  + ("  (inside one)" if c < 0.0 else "  (touching)" if c == 0.0 else ""))
        print(f"  logs: {s['logs']['autopilot']}, {s['logs']['simulator']}")
        if s.get("plots"):
            print(f"  plots: {', '.join(s['plots'])}")
        for p in s["problems"]:
            print(f"  problem: {p}")
        g = s.get("ground_station") or {}
        if code == 4:
            print(f"  mission not completed: {len(g.get('reached', []))} of {g.get('mission_items')} items reached")
    return code


def _open(paths):
    from .analysis import RunError, open_run
    try:
        return open_run(paths)
    except RunError as e:
        print(f"tandem: {e}", file=sys.stderr)
        return None


def cmd_logs_recover(a) -> int:
    """Rewrite killed logs as valid, indexed MCAP files (every whole record kept)."""
    from pathlib import Path
    from .logs import recover
    files = []
    for p in a.paths:
        path = Path(p)
        if path.is_dir():
            files += sorted(path.glob("*.mcap"))
        elif path.is_file():
            files.append(path)
        else:
            print(f"tandem logs recover: {p}: no such run folder or log", file=sys.stderr)
            return 2
    if not files:
        print(f"tandem logs recover: no MCAP log in {' '.join(a.paths)}", file=sys.stderr)
        return 2
    for f in files:
        try:
            got = recover(str(f))
        except (OSError, ValueError) as e:
            print(f"tandem logs recover: {f}: {e}", file=sys.stderr)
            return 1
        span = "no message" if got["last_time_s"] is None else f"to t = {got['last_time_s']:.3f} s"
        print(f"{f}: {'whole already' if got['was_whole'] else 'recovered'}: {got['messages']} messages "
              f"on {got['channels']} channels, {span}; rewritten indexed")
    return 0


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
    if s.get("failed"):
        print(f"  this run FAILED: {s['failed']}")
    print(f"  position error: RMS {_fmt(s['rms_position_error_m'])}, peak {_fmt(s['max_position_error_m'])}"
          f"{'  CRASHED' if s['crashed'] else ''}")
    for p in s["phases"]:
        print(f"  {p['name']:<15} {p['t_start_s']:7.1f}-{p['t_end_s']:7.1f} s  RMS {_fmt(p['rms_position_error_m'])}"
              f"  peak {_fmt(p['max_position_error_m'])}")
    for leg in s["legs"]:
        err = "on the ground" if leg.get("on_ground") else f"RMS {_fmt(leg['rms_position_error_m'])}"
        print(f"  leg {leg['mode']:<10} {leg['t_start_s']:7.1f}-{leg['t_end_s']:7.1f} s  {err}")
    for it in s["mission_items"]:
        print(f"  mission item {it['seq']} reached at {it['t_s']:.1f} s after a {it['leg_s']:.1f} s leg, "
              f"RMS {_fmt(it['rms_position_error_m'])}")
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
              f"{[round(v, 3) for v in e['a_in_true']]})" + (f", w_hat {[round(v, 3) for v in e['w_hat']]}" if e.get("w_hat") else ""))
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


def cmd_sitl(a) -> int:
    from .sitl import sitl
    return sitl(a.scenario, None if a.lockstep_max else a.speed, a.gcs, a.seed, a.out, upload=not a.no_upload,
                instance=a.instance, sim_port=a.sim_port, vehicle_port=a.vehicle_port, gcs_bind=a.gcs_bind,
                signing_key=a.signing_key)


def cmd_keygen(a) -> int:
    from tandem_common.signing import SigningKeyError, write_key
    try:
        write_key(a.file)
    except SigningKeyError as e:
        print(f"tandem keygen: {e}", file=sys.stderr)
        return 2
    print(f"tandem keygen: wrote a 32-byte MAVLink signing key to {a.file} (mode 0600); give it to the vehicle and "
          f"the ground station with --signing-key {a.file}")
    return 0


def _vehicle(a):
    from .client import ClientError, Vehicle, load_signing_key
    try:
        key = load_signing_key(getattr(a, "signing_key", None))
        v = Vehicle(a.connect or f"udpin:0.0.0.0:{14550 + a.instance}", a.timeout, sysid=a.sysid,
                    gcs_heartbeat=a.command == "watch", others_s=0.3, signing_key=key)
    except ClientError as e:
        print(f"tandem: {e}", file=sys.stderr)
        return None
    print(f"tandem: vehicle {v.describe()}", file=sys.stderr, flush=True)
    return v


NOT_ARMED_HINT = ("mission start refused: not armed — the vehicle disarms itself COM_DISARM_PRFLT{value} after "
                  "arming without a take-off: arm and start within that time, or use `tandem start --arm`")


def _start(v, arm: bool) -> int:
    from .client import ClientError, m
    if arm:
        code, words = v.arm()
        print(f"arm: {words}")
        if code != m.MAV_RESULT_ACCEPTED:
            return 1
    code, words = v.start()
    if code == m.MAV_RESULT_ACCEPTED or "not armed" not in words:
        print(f"mission start: {words}")
        return 0 if code == m.MAV_RESULT_ACCEPTED else 1
    try:
        value = f" = {v.param_get('COM_DISARM_PRFLT'):g} s"
    except ClientError:
        value = " s"
    print(NOT_ARMED_HINT.format(value=value))
    return 1


def _result(what: str, res) -> int:
    from .client import m
    code, words = res
    print(f"{what}: {words}")
    return 0 if code == m.MAV_RESULT_ACCEPTED else 1


def cmd_vehicle(a) -> int:
    from .client import ClientError
    v = _vehicle(a)
    if v is None:
        return 2
    try:
        if a.command == "arm":
            return _result("arm", v.arm(a.force))
        if a.command == "disarm":
            return _result("disarm", v.disarm(a.force))
        if a.command == "takeoff":
            return _result(f"takeoff to {a.alt:g} m", v.takeoff(a.alt))
        if a.command == "land":
            return _result("land", v.land())
        if a.command == "rtl":
            return _result("return to launch", v.rtl())
        if a.command == "start":
            return _start(v, a.arm)
        if a.command == "mode":
            return _result(f"mode {a.name}", v.set_mode(a.name))
        if a.command == "param":
            return _param(v, a)
        if a.command in ("mission", "fence", "rally"):
            return _mission(v, a)
        if a.command == "watch":
            return _watch(v, a)
    except ClientError as e:
        print(f"tandem: {e}", file=sys.stderr)
        return 1
    finally:
        v.close()
    return 2


def _param(v, a) -> int:
    if a.action == "list":
        values = v.param_list()
        for name, value in sorted(values.items()):
            print(f"{name:<16} {value:g}")
        print(f"{len(values)} parameters", file=sys.stderr)
        return 0
    name = getattr(a, "name", "").upper()      # parameter names are upper case (as MAVProxy does)
    if a.action == "get":
        print(f"{name} {v.param_get(name):g}")
        return 0
    if a.action == "set":
        ok, now, why = v.param_set(name, a.value)
        print(f"{name} = {now:g}" + ("" if ok else f"  (refused: {why})"))
        return 0 if ok else 1
    if a.action == "save":
        values = v.param_list()
        with open(a.file, "w") as fh:
            for name, value in sorted(values.items()):
                fh.write(f"{name} {value!r}\n")
        print(f"{len(values)} parameters saved to {a.file}")
        return 0
    if a.action == "load":        # 'NAME VALUE' per line, as tandem param save and MAVProxy write
        bad = done = 0
        try:
            fh = open(a.file)
        except OSError as e:
            print(f"tandem: {a.file}: cannot read: {e.strerror}", file=sys.stderr)
            return 2
        with fh:
            for n, line in enumerate(fh, 1):
                parts = line.split("#", 1)[0].replace(",", " ").split()
                if not parts:
                    continue
                try:
                    name, value = parts[0], float(parts[1])
                except (IndexError, ValueError):
                    print(f"{a.file}:{n}: expected 'NAME VALUE', got {line.strip()!r}", file=sys.stderr)
                    bad += 1
                    continue
                ok, now, why = v.param_set(name, value)
                if not ok:
                    print(f"{a.file}:{n}: {name.upper()} = {value:g} refused: {why}", file=sys.stderr)
                    bad += 1
                else:
                    done += 1
        print(f"{a.file}: {done} parameters set" + (f", {bad} lines refused or unreadable" if bad else "")
              + ("" if done or bad else " (the file holds no 'NAME VALUE' line)"))
        return 0 if bad == 0 else 1
    return 2


# MAV_FRAME_GLOBAL, GLOBAL_RELATIVE_ALT, GLOBAL_INT, GLOBAL_RELATIVE_ALT_INT, GLOBAL_TERRAIN_ALT(_INT)
GLOBAL_FRAMES = (0, 3, 5, 6, 10, 11)


def _mission(v, a) -> int:
    from . import missionfile as MF
    from .client import mission_clear, mission_download, mission_upload
    mtype = {"mission": MF.MISSION, "fence": MF.FENCE, "rally": MF.RALLY}[a.command]
    if a.action == "upload":
        try:
            lists = MF.load(a.file)
        except MF.MissionFileError as e:
            print(f"tandem: {e}", file=sys.stderr)
            return 2
        todo = [mtype] if a.command != "mission" else [t for t in (MF.MISSION, MF.FENCE, MF.RALLY) if lists[t] or t == MF.MISSION]
        code = 0
        for t in todo:
            result, words = mission_upload(v, lists[t], t)
            print(f"{['mission', 'fence', 'rally'][t]} upload of {len(lists[t])} items: {words}")
            code = code or (0 if result == 0 else 1)
        return code
    if a.action == "download":
        items = mission_download(v, mtype)
        if a.file:
            MF.save_wpl(a.file, items)
            print(f"{len(items)} items saved to {a.file}" + (f" (the vehicle has no {a.command} items)" if not items else ""))
        else:
            if not items:
                print(f"the vehicle has no {a.command} items")
            for i, it in enumerate(items):
                if it.frame in GLOBAL_FRAMES:
                    where = f"lat {it.x:.7f} lon {it.y:.7f} alt {it.z:.2f}"
                else:
                    where = f"x {it.x:.3f} y {it.y:.3f} z {it.z:.2f}"
                print(f"{i:3d} frame {it.frame} cmd {it.command:5d} p [{', '.join(f'{p:g}' for p in it.params)}] {where}")
        return 0
    if a.action == "clear":
        result, words = mission_clear(v, mtype)
        print(f"{a.command} clear: {words}")
        return 0 if result == 0 else 1
    return 2


def _watch(v, a) -> int:
    """A live status line; on a terminal it is redrawn in place, piped to a file it prints at most
    one line a second (and every STATUSTEXT as it comes). ``watch`` is a ground station for as long
    as it runs (it sends GCS heartbeats: see ``gcs_tools.client``)."""
    import time as _t
    from .client import mode_name
    tty = sys.stdout.isatty()
    end = _t.monotonic() + a.seconds if a.seconds else float("inf")
    st = {}
    last_line_s = -float("inf")
    v.keep_alive()
    while _t.monotonic() < end:
        msg = v.recv(["HEARTBEAT", "LOCAL_POSITION_NED", "MISSION_CURRENT", "ATTITUDE"], min(1.0, max(0.05, end - _t.monotonic())))
        for text in v.texts:
            print(f"\n  {text}" if tty else f"  {text}", flush=True)
        v.texts.clear()
        if msg is None:
            continue
        st[msg.get_type()] = msg
        hb, lp = st.get("HEARTBEAT"), st.get("LOCAL_POSITION_NED")
        if hb is None:
            continue
        armed = bool(hb.base_mode & 128)
        pos = f"x {lp.x:7.2f} z {-lp.z:6.2f} m" if lp else ""
        t = f"t {lp.time_boot_ms / 1000:7.1f} s" if lp else ""
        line = f"{mode_name(hb.custom_mode, armed):<8} {'ARMED' if armed else 'disarmed':<8} {pos} {t}"
        if tty:
            print("\r" + line + "   ", end="", flush=True)
        elif _t.monotonic() - last_line_s >= 1.0:
            last_line_s = _t.monotonic()
            print(line, flush=True)
    if tty:
        print()
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="tandem", description="Ground-station tools for the tandem SITL.")
    sub = ap.add_subparsers(dest="command", required=True)
    f = sub.add_parser("fly", help="start simulator and autopilot, fly a scenario, print a summary",
                       epilog=FLY_EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter)
    f.add_argument("scenario", help="built-in scenario name or a TOML file")
    f.add_argument("--controller", choices=CONTROLLERS, default=None, help="override the scenario's controller")
    f.add_argument("--seed", type=SEED, default=0)
    f.add_argument("--feedback", choices=("estimate", "truth"), default="estimate")
    f.add_argument("--json", action="store_true", help="print the summary as one JSON object on the last line")
    f.add_argument("--out", default=None, help="folder for the run's logs (default: a new folder under ./runs/)")
    f.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="scenario override")
    f.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="autopilot parameter")
    f.add_argument("--log-rate-hz", type=arg_number(0.0, 1e6, lo_open=True), default=50.0, help="rate of the per-tick log records")
    f.add_argument("--no-plots", action="store_true", help="do not draw the run's figures")
    f.add_argument("--allow-crash", action="store_true", help="exit 0 when the vehicle crashes (studies)")
    f.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing between the vehicle and this ground station with this key (tandem keygen)")
    f.set_defaults(func=cmd_fly)
    ca = sub.add_parser("campaign", help="many flights on Dask: a grid or Monte Carlo draws, a table and a report",
                        epilog=CAMPAIGN_EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter,
                        description="Fly every run of SPEC.toml (docs/campaigns.md) and write results.parquet, "
                                    "results.csv, report.md and report.png into the output folder.")
    ca.add_argument("spec", metavar="SPEC.toml")
    ca.add_argument("--workers", type=int, default=2, help="workers of the local Dask cluster (default 2)")
    ca.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="an existing Dask cluster's scheduler, tcp://HOST:PORT (instead of a local one)")
    ca.add_argument("--out", default=None, metavar="DIR", help="output folder (default runs/campaign-NAME)")
    ca.add_argument("--resume", action="store_true", help="continue the campaign in --out: skip the runs done")
    ca.add_argument("--in-process", action="store_true",
                    help="fly each run in the worker's process (lockstep harness) instead of the two-process SITL")
    ca.set_defaults(func=cmd_campaign)
    pn = sub.add_parser("plan", help="plan a scenario's mission among its fence without flying",
                        description="The vehicle's own planner (PLN_* parameters) from home on the ground: "
                                    "cost, duration, time to the first solution, nodes, and the plan at 50 Hz. "
                                    "Exit code 2: a bad scenario, or a leg with no plan.")
    pn.add_argument("scenario", help="built-in scenario name or a TOML file")
    pn.add_argument("--budget", type=arg_number(1, 1_000_000, whole=True), default=None, metavar="N", help="iterations a leg (PLN_ITER)")
    pn.add_argument("--seed", type=SEED, default=None, help="planner seed (PLN_SEED)")
    pn.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="scenario override")
    pn.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="autopilot parameter")
    pn.add_argument("--json", action="store_true", help="one JSON object")
    pn.set_defaults(func=cmd_plan)
    an = sub.add_parser("analyze", help="metrics and figures of a run from its logs")
    an.add_argument("paths", nargs="+", metavar="RUN_DIR|LOG", help="a run folder, or its two MCAP files")
    an.add_argument("--plots", default=None, metavar="DIR", help="draw the figures into DIR")
    an.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    an.add_argument("--skip-s", type=arg_number(0.0, 1e9), default=0.0, help="leave out the first seconds of each phase")
    an.set_defaults(func=cmd_analyze)
    lg = sub.add_parser("logs", help="log maintenance: recover a killed run's logs")
    lgs = lg.add_subparsers(dest="logs_command", required=True)
    rc = lgs.add_parser("recover", help="rewrite killed MCAP logs as valid, indexed ones (every whole record kept)")
    rc.add_argument("paths", nargs="+", metavar="RUN_DIR|LOG", help="a run folder (its *.mcap), or MCAP files")
    rc.set_defaults(func=cmd_logs_recover)
    co = sub.add_parser("compare", help="a table of several runs' metrics, and an overlay of their paths")
    co.add_argument("runs", nargs="+", metavar="RUN_DIR")
    co.add_argument("--plots", default=None, metavar="DIR", help="draw the overlay into DIR")
    co.add_argument("--json", action="store_true")
    co.set_defaults(func=cmd_compare)
    si = sub.add_parser("sitl", help="run simulator and autopilot for a ground station until Ctrl-C",
                        description=SITL_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    si.add_argument("scenario", nargs="?", default="ground")
    sp = si.add_mutually_exclusive_group()
    sp.add_argument("--speed", type=arg_number(0.0, 1e6, lo_open=True), default=1.0, help="real time times X (default 1)")
    sp.add_argument("--lockstep-max", action="store_true", help="lockstep, as fast as the two processes go")
    si.add_argument("--instance", type=arg_number(0, 254, whole=True), default=0, metavar="N",
                    help="vehicle N of several side by side: every port + N, MAV_SYS_ID 1 + N (see the table above)")
    si.add_argument("--gcs", default=None, help="where the vehicle sends its MAVLink (default 127.0.0.1:14550 + N)")
    si.add_argument("--vehicle-port", type=PORT, default=None, metavar="PORT",
                    help="UDP port the vehicle listens on for ground stations (default 18570 + N; 0: any free one)")
    si.add_argument("--sim-port", type=PORT, default=None, metavar="PORT",
                    help="UDP port between simulator and autopilot (default 4560 + N; 0: any free one)")
    si.add_argument("--gcs-bind", default="127.0.0.1", metavar="ADDR",
                    help="address the vehicle's MAVLink port binds (default 127.0.0.1: this machine only; "
                         "0.0.0.0 opens it to the network, see docs/security.md)")
    si.add_argument("--signing-key", default=None, metavar="FILE",
                    help="MAVLink 2 signing with this key (tandem keygen): the vehicle signs and refuses unsigned "
                         "commands; give ground stations the same key")
    si.add_argument("--seed", type=SEED, default=0)
    si.add_argument("--out", default=None, help="folder for the logs (default: a new folder under ./runs/)")
    si.add_argument("--no-upload", action="store_true",
                    help="do not upload the scenario's [fence], [rally] and [mission] once the vehicle is ready")
    si.set_defaults(func=cmd_sitl)
    kg = sub.add_parser("keygen", help="write a new MAVLink 2 signing key (32 random bytes, mode 0600) to FILE",
                        description="A new random key for MAVLink 2 message signing, written to FILE (never over an "
                                    "existing file). Give it to the vehicle and the ground station with "
                                    "--signing-key FILE (docs/security.md).")
    kg.add_argument("file", metavar="FILE")
    kg.set_defaults(func=cmd_keygen)

    def connection_args(c, defaults=True):
        c.add_argument("--connect", default=None if defaults else argparse.SUPPRESS,
                       help="pymavlink connection (default udpin:0.0.0.0:14550 + the --instance)")
        c.add_argument("--instance", type=arg_number(0, 254, whole=True), default=0 if defaults else argparse.SUPPRESS, metavar="N",
                       help="the vehicle of `tandem sitl --instance N` (listen on its GCS port 14550 + N)")
        c.add_argument("--timeout", type=arg_number(0.0, 1e6, lo_open=True), default=10.0 if defaults else argparse.SUPPRESS,
                       help="seconds to wait for the vehicle (default 10)")
        c.add_argument("--sysid", type=SYSTEM_ID, default=None if defaults else argparse.SUPPRESS,
                       help="talk to the vehicle with this MAVLink system id (needed when several answer)")
        c.add_argument("--signing-key", default=None if defaults else argparse.SUPPRESS, metavar="FILE",
                       help="sign with this key (tandem keygen), for a vehicle that has it")

    def vehicle_cmd(name, help_text, **extra):
        c = sub.add_parser(name, help=help_text)
        connection_args(c)
        c.set_defaults(func=cmd_vehicle, command=name, **extra)
        return c
    for name, text in (("arm", "arm (pre-arm checks apply; --force skips them)"), ("disarm", "disarm (--force in flight)")):
        vehicle_cmd(name, text).add_argument("--force", action="store_true")
    vehicle_cmd("takeoff", "take off to ALT metres above home").add_argument("alt", type=arg_number())
    vehicle_cmd("land", "land where the vehicle is")
    vehicle_cmd("rtl", "return to launch and land")
    vehicle_cmd("start", "start the mission (--arm: arm first, in one step)").add_argument(
        "--arm", action="store_true", help="arm, then start at once (the vehicle disarms itself "
        "COM_DISARM_PRFLT s after arming without a take-off: simulated time, fast with --lockstep-max)")
    vehicle_cmd("mode", "set the flight mode").add_argument("name", help="HOLD, TAKEOFF, MISSION, RTL, LAND, ...")
    pa = vehicle_cmd("param", "list, get, set, load or save parameters")
    psub = pa.add_subparsers(dest="action", required=True)
    connection_args(psub.add_parser("list"), False)
    pg = psub.add_parser("get")
    pg.add_argument("name")
    ps = psub.add_parser("set")
    ps.add_argument("name")
    ps.add_argument("value", type=arg_number())
    pl = psub.add_parser("load")
    pl.add_argument("file")
    pv = psub.add_parser("save")
    pv.add_argument("file")
    for c in (pg, ps, pl, pv):
        connection_args(c, False)
    for kind in ("mission", "fence", "rally"):
        mc = vehicle_cmd(kind, f"upload, download or clear the {kind} list")
        msub = mc.add_subparsers(dest="action", required=True)
        up = msub.add_parser("upload")
        up.add_argument("file", help="QGC WPL 110 or QGroundControl .plan")
        down = msub.add_parser("download")
        down.add_argument("file", nargs="?", default=None, help="write a QGC WPL 110 file (default: print)")
        cl = msub.add_parser("clear")
        for c in (up, down, cl):
            connection_args(c, False)
    vehicle_cmd("watch", "a live status line").add_argument("--seconds", type=arg_number(0.0, 1e9), default=0.0,
                                                            help="stop after this long (default: until Ctrl-C)")
    return ap


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    try:
        return a.func(a)
    except BrokenPipeError:          # `tandem ... | head`: the reader left; stop quietly, as Unix tools do
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except KeyboardInterrupt:
        print("tandem: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
