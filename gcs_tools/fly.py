"""``tandem fly``: a ground station that starts the simulator and the autopilot, flies a scenario
over MAVLink, and summarises the flight from the logs.

Both programs run as processes of their own (``python -m simulator.app``, ``python -m
autopilot.app``, the same as ``tandem-sim`` and ``tandem-autopilot``). In order:

1. the autopilot starts first, with its ground-station link towards this process; it serves that
   link while it waits for the simulator, so its clock has not started yet;
2. over MAVLink: the scenario's parameters (``PARAM_SET``, each checked against the
   ``PARAM_VALUE`` that comes back), then its fence, rally points and mission (the mission
   protocol, ``gcs_tools.scenario_plan`` says how the scenario's sections become items);
3. the simulator starts (lockstep, as fast as the two processes go); from here on simulated time
   runs;
4. a scenario with ``[start]`` arms and starts itself at the simulated times it gives; otherwise,
   with a mission, this ground station waits for the vehicle's pre-arm checks (``SYS_STATUS``),
   arms and sends ``MAV_CMD_MISSION_START``. So that this does not depend on the wall clock, it
   sets ``COM_RDY_HOLD_S``: the vehicle stops the lockstep clock at the tick it becomes ready
   until it is armed and started, and carries both out at the next tick;
5. it follows ``MISSION_CURRENT`` and ``MISSION_ITEM_REACHED`` on the progress bar; with
   ``COM_END_DISARM`` set, the vehicle ends the simulator's session at the frame it disarms after
   landing (or the scenario's duration is reached), and both processes exit.

Every step is thus tied to simulated time: the same scenario and seed give the same flight, bit
for bit, whoever started it.

Each writes its MCAP log into the run's folder (``./runs/<time>-<scenario>-<controller>-s<seed>``
unless ``--out`` says otherwise); the summary is computed from those logs.
"""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from tandem_common.children import child_env
from tandem_common.children import stop as stop_children
from tandem_common.signing import with_hil_key
from tandem_common.controllers import CONTROLLERS
from tandem_common.events import EventKind

from . import analysis
from .client import ClientError, Vehicle, load_signing_key, local_port, mission_upload, mode_name, open_connection
from .logs import Log, recover
from .missionfile import FENCE, MISSION, RALLY, save_wpl
from .progress import Progress
from .scenario_plan import GroundPlan, ScenarioPlanError, from_scenario

PREARM_CHECK = 0x10000000      # MAV_SYS_STATUS_PREARM_CHECK: the vehicle's pre-arm checks pass


# exit codes of `tandem fly` (a CI job can tell these apart)
EXIT_OK = 0          # flown: no crash, the mission (if any) completed, both processes exited cleanly
EXIT_FAILED = 1      # a process failed, or the flight could not be set up (the vehicle refused it ...)
EXIT_USAGE = 2       # a usage error: a bad scenario, override, parameter or option; nothing was flown
EXIT_CRASHED = 3     # the vehicle crashed (``--allow-crash``: 0 instead, for studies that crash on purpose)
EXIT_INCOMPLETE = 4  # the vehicle did not reach every mission item
FAILED_FILE = "FAILED"   # in the run folder of a run that failed: why


class FlyError(RuntimeError):
    """The flight could not be set up or flown; ``usage``: the input was wrong (exit 2)."""

    def __init__(self, message: str, usage: bool = False):
        super().__init__(message)
        self.usage = usage


def exit_code(summary: dict, allow_crash: bool = False) -> int:
    """The exit code of a flown summary (the codes above; a failed process outranks a crash, a
    crash outranks an incomplete mission)."""
    if summary.get("problems"):
        return EXIT_FAILED
    if summary.get("crashed") and not allow_crash:
        return EXIT_CRASHED
    g = summary.get("ground_station") or {}
    n = g.get("mission_items") or 0
    if n and not set(range(n)) <= set(g.get("reached") or ()) and not summary.get("crashed"):
        return EXIT_INCOMPLETE
    return EXIT_OK


def mark_failed(d: Path, why: str) -> None:
    """Leave the reason in the run folder, for `tandem analyze` to say."""
    try:
        (Path(d) / FAILED_FILE).write_text(why.rstrip() + "\n")
    except OSError:
        pass


def run_dir(base: str | None, scenario: str, controller: str | None, seed: int) -> Path:
    if base:
        d = Path(base)
    else:
        name = "-".join([time.strftime("%Y%m%d-%H%M%S"), Path(scenario).stem] + ([controller] if controller else [])
                        + [f"s{seed}"])
        d = Path("runs") / name
        n = 1
        while d.exists():
            n += 1
            d = Path("runs") / f"{name}-{n}"
    d.mkdir(parents=True, exist_ok=True)
    return d


def _follow(stream, lines: list, bar: Progress) -> None:
    """Read the simulator's stderr: progress lines move the bar, the rest is kept."""
    for line in stream:
        if line.startswith("progress "):
            try:
                t, total = map(float, line.split()[1:3])
            except ValueError:
                continue
            bar.total = total or bar.total
            bar.update(t)
        else:
            lines.append(line)


def _free_udp_port() -> int:
    """A free UDP port on loopback for the simulator (taken back at once: the simulator binds it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _collect(stream, lines: list) -> None:
    for line in stream:
        lines.append(line)


def stop_processes(*procs, wait_s: float = 10.0) -> None:
    """SIGTERM, then SIGKILL for whatever has not exited ``wait_s`` later (in all: at most about
    ``wait_s``, not ``wait_s`` per process): ``tandem_common.children.stop``."""
    stop_children(*procs, wait_s=wait_s)


def set_params(v, params: dict[str, float]) -> int:
    """PARAM_SET each, checking the PARAM_VALUE that comes back; sets refused because of another
    parameter (a MIN above its MAX) are tried again once the rest are in. Returns how many."""
    todo = dict(params)
    why: dict[str, str] = {}
    for _ in range(3):
        for name, value in list(todo.items()):
            ok, now, text = v.param_set(name, value)
            if ok:
                del todo[name]
            else:
                why[name] = f"{text} (in force: {now:g})"
        if not todo:
            return len(params)
    name = next(iter(todo))
    raise FlyError(f"the vehicle refused {name} = {todo[name]:g}: {why[name]}")


LIST_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally"}


def _setup(v, plan: GroundPlan, d: Path, scenario_path: str) -> dict:
    """Parameters, then fence, rally and mission, over MAVLink, before the simulator starts."""
    n = set_params(v, plan.params)
    uploaded = {}
    for kind in (FENCE, RALLY, MISSION):
        items = plan.lists[kind]
        uploaded[LIST_NAMES[kind]] = len(items)
        if not items:
            continue
        result, words = mission_upload(v, items, kind, timeout_s=20.0)
        if result != 0:
            raise FlyError(f"the vehicle refused the {LIST_NAMES[kind]} of {scenario_path}: {words}")
    if plan.mission:
        save_wpl(str(d / "mission.waypoints"), plan.mission)   # the same items, for `tandem mission upload`
    return {"params_set": n, "uploaded": uploaded}


class _Follow:
    """What the ground station has seen of the flight."""

    def __init__(self, n_items: int):
        self.n_items = n_items
        self.ready = self.armed = self.was_armed = False
        self.mode = "?"
        self.current = None
        self.reached: list[int] = []
        self.landed_state = None

    def note(self) -> str:
        item = f" item {self.current + 1}/{self.n_items}" if self.n_items and self.current is not None else ""
        return f"{self.mode}{' armed' if self.armed else ''}{item}"

    def see(self, msg) -> None:
        t = msg.get_type()
        if t == "HEARTBEAT":
            self.armed = bool(msg.base_mode & 128)
            self.was_armed |= self.armed
            self.mode = mode_name(msg.custom_mode, self.armed)
        elif t == "SYS_STATUS":
            self.ready = bool(msg.onboard_control_sensors_health & PREARM_CHECK)
        elif t == "MISSION_CURRENT":
            self.current = msg.seq
        elif t == "MISSION_ITEM_REACHED":
            if msg.seq not in self.reached:
                self.reached.append(msg.seq)
        elif t == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state


FOLLOW_TYPES = ["HEARTBEAT", "SYS_STATUS", "MISSION_CURRENT", "MISSION_ITEM_REACHED", "EXTENDED_SYS_STATE"]


def _arm_and_start(v, f: _Follow, has_mission: bool, wait_s: float = 30.0) -> str | None:
    """Wait for the vehicle's pre-arm checks, arm, start the mission; None, or what went wrong."""
    end = time.monotonic() + wait_s
    while not f.ready:
        if time.monotonic() > end:
            return f"the vehicle was not ready to arm within {wait_s:g} s" + (f" ({v.texts[-1]})" if v.texts else "")
        msg = v.recv(FOLLOW_TYPES, 0.1)
        if msg is not None:
            f.see(msg)
    result, words = v.arm()
    if result != 0:
        return f"the vehicle refused to arm: {words}"
    if has_mission:
        result, words = v.start()
        if result != 0:
            return f"the vehicle refused to start the mission: {words}"
    return None


def fly(scenario: str, controller: str | None = None, seed: int = 0, feedback: str = "estimate",
        out: str | None = None, sets: list[str] = (), params: list[str] = (), log_rate_hz: float = 50.0,
        timeout_s: float = 3600.0, plots: bool = True, signing_key: str | None = None) -> dict:
    """Fly once as a ground station; returns the summary (raises FlyError when the flight could not
    be set up: a bad scenario, a process that did not start, a refusal by the vehicle).
    ``signing_key``: a key file; the vehicle and this ground station sign with it (MAVLink 2)."""
    from simulator import scenario as scn
    try:
        sc = scn.load(scenario, list(sets))
    except scn.ScenarioError as e:
        raise FlyError(str(e), usage=True) from None
    extra = list(params) + ([f"CTL_TYPE={CONTROLLERS.index(controller)}"] if controller else [])
    try:
        plan = from_scenario(sc, extra)
    except ScenarioPlanError as e:
        raise FlyError(str(e), usage=True) from None
    try:
        key = load_signing_key(signing_key)
    except ClientError as e:
        raise FlyError(str(e), usage=True) from None
    unattended = "start" in sc.foreign          # the scenario arms and starts itself (deterministic)
    # the session ends at the frame the vehicle disarms; when this ground station arms and starts,
    # the clock waits for it at the moment the vehicle becomes ready (see the module's docstring)
    plan.params.setdefault("COM_END_DISARM", 1.0)
    if not unattended and plan.mission:
        plan.params.setdefault("COM_RDY_HOLD_S", 60.0)
    d = run_dir(out, scenario, controller, seed)
    sim_log, ap_log = d / "sim.mcap", d / "autopilot.mcap"
    env = with_hil_key(child_env(dict(os.environ, PYTHONUNBUFFERED="1")))   # the children exit with this
    # process, and the simulator takes as its peer only the autopilot holding this session key
    set_args = [a for s in sets for a in ("--set", s)]
    try:
        gcs_conn = open_connection("udpin:127.0.0.1:0", signing_key=key)
    except ClientError as e:
        raise FlyError(str(e)) from None
    sim_port = _free_udp_port()
    cmd = [sys.executable, "-m", "autopilot.app", "--sim", f"127.0.0.1:{sim_port}", "--scenario", scenario,
           "--seed", str(seed), "--gcs", f"127.0.0.1:{local_port(gcs_conn)}", "--gcs-setup", "--wait-s", "60",
           "--feedback", feedback, "--json", "--log", str(ap_log), "--log-rate-hz", str(log_rate_hz), *set_args,
           *(["--signing-key", signing_key] if signing_key else [])]
    for k, val in plan.boot_params.items():
        cmd += ["--param", f"{k}={val!r}"]
    wall0 = time.perf_counter()
    ap = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    ap_err_lines: list[str] = []
    ap_out_lines: list[str] = []
    collectors = [threading.Thread(target=_collect, args=(ap.stderr, ap_err_lines), daemon=True),
                  threading.Thread(target=_collect, args=(ap.stdout, ap_out_lines), daemon=True)]
    for t in collectors:
        t.start()
    sim = None
    try:
        try:
            v = Vehicle(conn=gcs_conn, timeout_s=30.0, alive=lambda: ap.poll() is None)
        except ClientError as e:
            ap.poll()
            raise FlyError(f"the autopilot did not answer: {_last_line(''.join(ap_err_lines)) or e}") from None
        try:
            gs = _setup(v, plan, d, sc.path)
        except ClientError as e:    # the upload or the set-up went unanswered: say what the autopilot said
            ap.poll()
            said = _last_line("".join(ap_err_lines))
            raise FlyError(f"setting up the flight: {e}" + (f" (the autopilot said: {said})" if said else "")) from None
        sim = subprocess.Popen([sys.executable, "-m", "simulator.app", "--scenario", scenario, "--seed", str(seed),
                                "--port", str(sim_port), "--json", "--progress", "--log", str(sim_log),
                                "--log-rate-hz", str(log_rate_hz), *set_args],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        line = sim.stdout.readline()
        if "listening on udp" not in line:
            sim.wait(10)
            raise FlyError(f"the simulator did not start: {(line + sim.stderr.read()).strip()}")
    except BaseException as e:
        stop_processes(sim, ap, wait_s=1.0)     # a refused run: nothing left to save, report at once
        gcs_conn.close()
        mark_failed(d, str(e) if isinstance(e, FlyError) else f"{type(e).__name__}: {e}")
        raise
    follow = _Follow(len(plan.mission))
    for mid, hz in ((0, 20.0), (1, 50.0), (245, 20.0), (42, 20.0)):   # HEARTBEAT, SYS_STATUS, EXT_SYS_STATE, MISSION_CURRENT
        try:
            v.set_interval(mid, hz)
        except ClientError:
            pass
    bar = Progress(f"flying {Path(scenario).stem}", 1.0, " s", note=follow.note)
    sim_err_lines: list[str] = []
    sim_out_lines: list[str] = []
    reader = threading.Thread(target=_follow, args=(sim.stderr, sim_err_lines, bar), daemon=True)
    reader.start()
    collectors.append(threading.Thread(target=_collect, args=(sim.stdout, sim_out_lines), daemon=True))
    collectors[-1].start()
    problems: list[str] = []
    started = unattended or not plan.mission
    gs["start"] = "scenario" if unattended else ("ground station" if plan.mission else "none")
    end = time.monotonic() + timeout_s
    try:
        while sim.poll() is None:
            if time.monotonic() > end:
                problems.append(f"the flight did not end within {timeout_s:g} s")
                break
            if not started:
                started = True
                why = _arm_and_start(v, follow, bool(plan.mission))
                if why:
                    problems.append(why)
                    break
            msg = v.recv(FOLLOW_TYPES, 0.1)
            if msg is None:
                continue
            follow.see(msg)
            if follow.was_armed and not follow.armed:   # landed and disarmed: the flight is over,
                try:                                    # and the vehicle ends the session itself
                    sim.wait(10)
                except subprocess.TimeoutExpired:
                    pass
                break
    finally:
        stop_processes(sim)
        try:
            ap.wait(30)
        except subprocess.TimeoutExpired:
            stop_processes(ap)
        reader.join(timeout=5)
        bar.close()
        v.close()
    wall = time.perf_counter() - wall0
    for t in collectors:           # both processes have ended: their pipes are at EOF
        t.join(timeout=5)
    sim_sum = _last_json("".join(sim_out_lines))
    ap_sum = _last_json("".join(ap_out_lines))
    sim_err, ap_err = "".join(sim_err_lines), "".join(ap_err_lines)
    for proc, log, who in ((sim, sim_log, "tandem-sim"), (ap, ap_log, "tandem-autopilot")):
        if proc.returncode is not None and proc.returncode < 0 and log.exists():    # killed: no index
            got = recover(str(log))
            problems.append(f"{who} was killed (signal {-proc.returncode}): its log recovered up to "
                            f"t = {got['last_time_s'] or 0.0:.1f} s")
    if sim.returncode != 0:
        problems.append(f"tandem-sim exited {sim.returncode}: {_last_line(sim_err)}")
    if ap.returncode != 0:
        problems.append(f"tandem-autopilot exited {ap.returncode}: {_last_line(ap_err)}")
    summary = {"scenario": (sim_sum or {}).get("scenario", Path(scenario).stem),
               "controller": (ap_sum or {}).get("controller", controller), "seed": seed, "feedback": feedback,
               "sim_time_s": (sim_sum or {}).get("sim_time_s"), "wall_time_s": wall,
               "real_time_factor": ((sim_sum or {}).get("sim_time_s") or 0.0) / wall if wall > 0 else None}
    summary["plots"] = []
    if sim_log.exists() and ap_log.exists():
        run = analysis.Run(Log(str(ap_log)), Log(str(sim_log)), str(d))
        if summary["sim_time_s"] is None:       # no summary from the simulator: the span of its log
            summary["sim_time_s"] = run.sim.last_time_s
        summary.update(analysis.summarize(run.ap, run.sim))
        if plots and run.ap.get("/autopilot/truth"):
            from .plots import plot_run
            summary["plots"] = plot_run(run, str(d))
    summary["crashed"] = bool((sim_sum or {}).get("crashed", summary.get("crashed", False)))
    events = [e for e in (ap_sum or {}).get("events", []) if isinstance(e, dict)]   # {t_s, kind, text, fields}
    kinds = {e.get("kind") for e in events}
    landed = EventKind.LANDED in kinds and (ap_sum or {}).get("armed") is False
    reached = [int(e["fields"]["seq"]) for e in events if e.get("kind") == EventKind.ITEM_REACHED]
    gs.update({"mission_items": len(plan.mission), "reached": sorted(set(reached) | set(follow.reached)),
               "was_armed": follow.was_armed or EventKind.ARMED in kinds, "landed": landed, "statustext": v.texts[-20:]})
    summary["ground_station"] = gs
    summary["mission_completed"] = analysis.mission_completed(events, len(plan.mission))
    summary.setdefault("min_obstacle_clearance_m", None)
    summary["logs"] = {"autopilot": str(ap_log), "simulator": str(sim_log)}
    summary["exit_codes"] = {"simulator": sim.returncode, "autopilot": ap.returncode}
    summary["problems"] = problems
    summary["link"] = {k: (sim_sum or {}).get(k) for k in ("resends", "late_replies", "duplicate_replies", "bad_packets")}
    summary["faults"] = (ap_sum or {}).get("faults")
    if problems:
        mark_failed(d, "; ".join(problems))
    with open(d / "summary.json", "w") as fh:
        json.dump(summary, fh, indent=1)
    return summary


def _last_json(text: str) -> dict | None:
    for line in reversed(text.splitlines()):
        if line.startswith("{"):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                return None
    return None


def _last_line(text: str) -> str:
    lines = [l for l in text.splitlines() if l.strip()]
    return lines[-1] if lines else ""
