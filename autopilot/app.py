"""``tandem-autopilot``: the autopilot process.

    tandem-autopilot [--sim HOST:PORT] [--scenario NAME|FILE] [--controller NAME]
                     [--feedback estimate|truth] [--param NAME=VALUE ...] [--log FILE]
                     [--gcs HOST:PORT] [--gcs-bind HOST:PORT] [--signing-key FILE]

It connects to the simulator (default ``127.0.0.1:4560``), opens the session with a
``HEARTBEAT`` (signed with the HIL session key in ``TANDEM_HIL_KEY`` when there is one: the
simulator then takes only its sender; repeated until the first frame arrives, for ``--wait-s``;
the ground-station link is served meanwhile, so parameters and missions can be set before the
clock starts), and
runs one tick per ``HIL_SENSOR`` on the simulator's clock. A frame the simulator sends again (same ``time_usec``) is answered with
the same reply, not run twice; an older one is ignored (``stale_frames``), and one stamped more
than ``MAX_FRAME_STEP_US`` (1 s) ahead of the last one is rejected (``jump_frames``, a ``fault``
event), not adopted: adopting it made every later frame stale; five such frames in a row, each
the next of the one before, are the simulator's time that moved on while the autopilot was not
reading, and it follows them (``resync_frames``, a ``fault`` event; ``link/frameclock.py``). Once the session has started,
``SIM_QUIET_S`` (0.5 s) of wall time without a frame to run is reported at once (``SensorWatch``):
a ``failsafe`` event "sensor fault: no frame for 0.5 s: not controlling" (``STATUSTEXT``), and
the status says so (``HEARTBEAT`` ``MAV_STATE_CRITICAL``, no sensor healthy in ``SYS_STATUS``,
both sent at once) until frames come back. The session ends when the simulator says so (``HEARTBEAT`` in
``MAV_STATE_POWEROFF``), or after ``COM_LINK_TO`` seconds of wall-clock silence.

Exit codes: 0 the session ended normally, 2 bad arguments or scenario, 3 the simulator never
came or went silent.

This module is the composition root: it builds the core (``core.Autopilot``), the HIL link
(``link/hil.py``, which decodes the simulator's frames), the ground-station link and the log, and
wires them through ``TickResult`` and the ``VehicleHandle``.
"""
from __future__ import annotations

import argparse
import gc
import json
import signal
import sys
import time
from dataclasses import asdict, replace

from . import __version__
from . import params as P
from .commander.commander import PlanError, parse_reference, parse_start
from .core import Autopilot, VehicleHandle
from tandem_common import sections
from tandem_common.memory import release_free_memory
from tandem_common.validate import SYSTEM_ID, OneLineParser, arg_number
from tandem_common.geo import PlaneFrame
from .link.frameclock import JUMP, RESENT, RESYNC, STALE, FrameClock
from .link.hil import HilClient
from .messages import Event, EventKind

EXIT_OK, EXIT_USAGE, EXIT_SILENT = 0, 2, 3


def _say(msg: str) -> None:
    print(f"tandem-autopilot: {msg}", file=sys.stderr, flush=True)


class _Stop(BaseException):
    """SIGINT or SIGTERM. A ``BaseException``, as ``KeyboardInterrupt`` is: the ground-station
    link's guard around each message (``except Exception``, so that a bad message never stops the
    autopilot) must not swallow it. That guard used to catch it when the signal came while a
    message was being handled, and the process ran on until its parent gave up on it."""


def _on_signal(signum, frame):
    raise _Stop()


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="tandem-autopilot", description="Adaptive sliding-mode autopilot for a planar quadrotor, over MAVLink HIL.")
    ap.add_argument("--sim", default="127.0.0.1:4560", help="simulator address HOST:PORT (default 127.0.0.1:4560)")
    ap.add_argument("--scenario", default=None,
                    help="scenario NAME|FILE: its [home], [initial], [start], [reference] and [autopilot] sections")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="scenario override, as tandem-sim --set")
    ap.add_argument("--controller", default=None, choices=P.CONTROLLERS, help="override the scenario's controller")
    ap.add_argument("--feedback", default="estimate", choices=("estimate", "truth"),
                    help="what the controller flies on: the EKF's estimate (default) or ground truth (the paper's setting)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="set a parameter (repeatable)")
    ap.add_argument("--system-id", type=SYSTEM_ID, default=None, help="MAVLink system id (default: parameter MAV_SYS_ID, 1)")
    ap.add_argument("--seed", default=None, help="the run's seed, recorded in the log (the autopilot has no random source)")
    ap.add_argument("--gcs", default="127.0.0.1:14550",
                    help="ground station to send to, HOST:PORT (default 127.0.0.1:14550; 'none': no ground-station link); "
                         "whoever else talks to the vehicle is answered too")
    ap.add_argument("--gcs-bind", default="127.0.0.1:0",
                    help="local address of the ground-station link, HOST:PORT (default 127.0.0.1:0: this machine "
                         "only, a free port; 0.0.0.0:PORT opens it to the network)")
    ap.add_argument("--signing-key", default=None, metavar="FILE",
                    help="MAVLink 2 message signing with this key (32 bytes, `tandem keygen FILE`): what the vehicle "
                         "sends is signed, and unsigned messages that change anything are refused")
    ap.add_argument("--wait-s", type=arg_number(0.0), default=60.0,
                    help="wait this long (wall time) for the simulator's first frame, serving the ground station "
                         "meanwhile (default 60; 0: for ever)")
    ap.add_argument("--gcs-setup", action="store_true",
                    help="leave the scenario's [autopilot] parameters to the ground station (tandem fly sets them "
                         "over MAVLink before the simulator starts); they are still checked")
    ap.add_argument("--log", default=None, help="write the flight log (MCAP) to this file")
    ap.add_argument("--log-rate-hz", type=arg_number(0.0, lo_open=True), default=50.0, help="rate of the per-tick log records (default 50)")
    ap.add_argument("--spin-us", type=arg_number(0.0, 1e6), default=2000.0,
                    help="poll for the next frame this long before blocking (default 2000; 0: always block)")
    ap.add_argument("--json", action="store_true", help="print the end-of-session summary as one JSON line")
    return ap


def _configure(args) -> tuple[Autopilot, PlaneFrame, dict]:
    """Parameters, plan and home from the scenario and the command line; raises ValueError."""
    overrides: dict[str, float] = {}
    foreign: dict = {}
    home = sections.DEFAULT_HOME
    initial = None
    meta = {"scenario": None}
    if args.scenario:
        sc = sections.load(args.scenario, args.set)   # the shared sections; the others are other programs'
        meta["scenario"] = sc.name
        foreign = sc.foreign
        home = sections.home_frame(sc)
        ini = sc.values["initial"]
        if ini["z_m"] > 0.0:
            initial = (ini["x_m"], ini["z_m"], ini["th_rad"], ini["xd_mps"], ini["zd_mps"])
        ap_sec = sections.autopilot_section(sc)
        if ap_sec.controller is not None and not args.gcs_setup:
            overrides["CTL_TYPE"] = ap_sec.ctl_type()
        for k, v in ap_sec.params.items():
            try:
                P.check(k, v)
            except P.ParamError as e:
                raise ValueError(f"{sc.path}: key 'autopilot.params.{k}' = {v!r}: {getattr(e, 'why', e)}") from None
            if not args.gcs_setup or k in P.BOOT_ONLY:
                overrides[k] = v
        where = sc.path
    else:
        where = "command line"
    overrides.setdefault("NAV_PLANE_HDG", home.heading_deg)
    for text in args.param:
        k, v = sections.param_assignment(text)
        overrides[k] = v
    if args.controller:
        overrides["CTL_TYPE"] = P.CONTROLLERS.index(args.controller)
    try:
        store = P.ParamStore(overrides)
    except P.ParamError as e:
        raise ValueError(f"--param: {e}") from None
    home = PlaneFrame(home.lat_deg, home.lon_deg, home.alt_m, store["NAV_PLANE_HDG"])
    try:
        plan = parse_start(foreign.get("start", {}))
        reference = parse_reference(foreign["reference"]) if "reference" in foreign else None
    except PlanError as e:
        raise ValueError(f"{where}: {e}") from None
    ap = Autopilot(store, plan, reference, args.feedback, initial, home)
    return ap, home, meta


SIM_QUIET_S = 0.5     # wall time without a sensor frame to run after which the vehicle says it is not controlling


class SensorWatch:
    """Times the frames the vehicle runs (wall clock) and tells the core, and the ground station
    through ``post``, when they stop and when they are back."""

    def __init__(self, ap: Autopilot, post, quiet_s: float = SIM_QUIET_S):
        self.ap, self.post, self.quiet_s = ap, post, quiet_s
        self.last_wall: float | None = None     # None: no frame run yet (nothing to miss)
        self.t_s = 0.0                          # the simulated time of the last frame run

    def ran(self, now: float, t_s: float) -> None:
        if self.ap.sensor_loss is not None:
            self.ap.set_sensor_loss(None)
            self.post(Event(t_s, EventKind.FAILSAFE, f"sensor frames back after {now - self.last_wall:.1f} s: "
                            "controlling", {"trigger": "sensor_regained", "action": "nothing"}))
        self.last_wall, self.t_s = now, t_s

    def waited(self, now: float) -> None:
        """The clock was held on purpose (COM_RDY_HOLD_S): no frame was due."""
        self.last_wall = now

    def check(self, now: float) -> None:
        if self.last_wall is None or self.ap.sensor_loss is not None or now - self.last_wall <= self.quiet_s:
            return
        why = f"no frame for {self.quiet_s:g} s"
        self.ap.set_sensor_loss(why)
        self.post(Event(self.t_s, EventKind.FAILSAFE, f"sensor fault: {why}: not controlling",
                        {"trigger": "sensor_loss", "action": "nothing"}))


def _hold_for_ground_station(vehicle: VehicleHandle, gcs, hold_s: float) -> float:
    """COM_RDY_HOLD_S: the vehicle has just become ready to arm. Before the reply to this frame
    goes out (so, in lockstep, with the simulator's clock stopped), serve the ground station until
    it has armed the vehicle and given it something to do, or refused one of its commands (the
    ground station then has its answer: nothing to wait for), or ``hold_s`` of wall time has
    passed. Its commands are then carried out at the next tick, whatever the wall clock did: a
    flight started by a ground station repeats bit for bit. Returns the wall time held."""
    if hold_s <= 0.0:
        return 0.0
    t0 = time.perf_counter()
    end = t0 + hold_s
    refused = vehicle.refused
    while not vehicle.tasked() and vehicle.refused == refused and time.perf_counter() < end:
        gcs.service()
        time.sleep(0.0005)
    return time.perf_counter() - t0


def run(args) -> int:
    """The session; SIGINT and SIGTERM stop it cleanly from the start (set-up included)."""
    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return _run(args)
    except _Stop:                         # before the session (reading the scenario, opening the links)
        _say("stopped by signal before the session started")
        return EXIT_OK
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _run(args) -> int:
    try:
        ap, home, meta = _configure(args)
    except (ValueError, KeyError) as e:   # ScenarioError is a ValueError
        _say(f"error: {e}")
        return EXIT_USAGE
    host, _, port = args.sim.rpartition(":")
    from tandem_common.signing import SigningKeyError, hil_key_from_env
    try:
        session_key = hil_key_from_env()
    except SigningKeyError as e:
        _say(f"error: {e}")
        return EXIT_USAGE
    try:
        link = HilClient(host or "127.0.0.1", int(port), home, args.system_id or 1, max(args.spin_us, 0.0) * 1e-6,
                         session_key)
    except (ValueError, OverflowError, OSError) as e:
        _say(f"--sim {args.sim!r}: {e}")
        return EXIT_USAGE
    vehicle = ap.handle()
    gcs = None
    if args.gcs != "none":
        key = None
        if args.signing_key:
            from tandem_common.signing import SigningKeyError, load_key
            try:
                key = load_key(args.signing_key)
            except SigningKeyError as e:
                _say(f"error: --signing-key: {e}")
                link.close()
                return EXIT_USAGE
        try:
            gh, _, gp = args.gcs.rpartition(":")
            bh, _, bp = args.gcs_bind.rpartition(":")
            gh, bh = gh or "127.0.0.1", bh or "127.0.0.1"
            if bh.startswith("127.") and not (gh.startswith("127.") or gh == "localhost"):
                raise ValueError(f"the ground station {gh} is not on this machine, and the link binds {bh} (this "
                                 f"machine only): open it with --gcs-bind 0.0.0.0:{bp or 0} (or this host's address)")
            from .link.gcs import GcsLink
            gcs = GcsLink(vehicle, home, int(ap.store["MAV_SYS_ID"]) if args.system_id is None else args.system_id,
                          (bh, int(bp)), (gh, int(gp)), key)
        except (ValueError, OverflowError, OSError) as e:
            _say(f"error: --gcs {args.gcs!r} / --gcs-bind {args.gcs_bind!r}: {e}")
            link.close()
            return EXIT_USAGE
        print(f"tandem-autopilot: ground-station link on udp {gcs.address[0]}:{gcs.address[1]}, "
              f"sending to {args.gcs}{', signed' if key else ''}", file=sys.stderr, flush=True)
    events: list = []

    def post(ev: Event) -> None:        # an event of the composition root's own: summary, log, STATUSTEXT
        events.append(ev)
        if logger is not None:
            logger.event(ev)
        if gcs is not None:
            gcs.post([ev])

    watch = SensorWatch(ap, post)

    def serve() -> None:
        watch.check(time.perf_counter())
        gcs.service()
    idle = serve if gcs is not None else None
    announced_ready = False
    next_service = 0.0
    logger = None
    if args.log:
        from .log.flight_log import FlightLog
        try:
            logger = FlightLog(args.log, {**meta, "seed": args.seed, "version": __version__,
                                          "controller": ap.controller_name, "feedback": ap.feedback},
                               ap.store, ap.ekf, args.log_rate_hz, link.stats)
        except OSError as e:
            _say(f"cannot write the log {args.log}: {e.strerror}")
            link.close()
            return EXIT_USAGE
    timeout = ap.store["COM_LINK_TO"]
    # what start-up built (parameters, planner tables, the dialect's classes) lives as long as the
    # session: out of the collector's sight, a full collection no longer walks it (one took 0.2-0.3 s
    # in flight under a flood of commands, a stall the control tick cannot afford)
    gc.collect()
    gc.freeze()
    outcome, code = "simulator ended the session", EXIT_OK
    last_t = -1
    reply = b""
    pending_gps: list = []
    wall0 = time.perf_counter()
    held_s = 0.0
    was_armed = False
    armed_before = False
    jumped = False
    clock = FrameClock()
    try:
        link.hello()
        started = False
        while True:
            got = link.recv(0.2 if not started else timeout, idle, gcs)
            now = time.perf_counter()
            watch.check(now)
            if not started:
                if args.wait_s > 0 and now - wall0 > args.wait_s:
                    outcome, code = f"no simulator within {args.wait_s:g} s", EXIT_SILENT
                    break
                if got is None:
                    link.hello()          # the simulator may not be up yet (about every 0.2 s)
                    continue
            elif got is None:
                outcome, code = f"simulator silent for {timeout:g} s", EXIT_SILENT
                break
            frame = got.frame
            if got.gps and (frame is None or frame.t_us > last_t):   # a resent frame's fix was taken already
                pending_gps.extend(got.gps)
            if got.end:
                break
            if frame is None:
                continue
            started = True
            kind = clock.classify(frame.t_us)
            if kind == RESENT:                  # a resent frame: same answer (its GPS fix not taken twice)
                link.stats.duplicate_frames += 1
                link.send(reply)
                continue
            if kind == STALE:
                link.stats.stale_frames += 1
                continue
            if kind == JUMP:
                link.stats.jump_frames += 1
                if not jumped:               # one report per run of such frames
                    post(Event(last_t / 1e6, EventKind.FAULT,
                               f"simulator fault: frame at t = {frame.t_us / 1e6:.3f} s is "
                               f"{(frame.t_us - last_t) / 1e6:.3f} s ahead of the last one: rejected",
                               {"source": "simulator", "t_frame_s": frame.t_us / 1e6}))
                jumped = True
                continue
            if kind == RESYNC:
                link.stats.resync_frames += 1
                post(Event(frame.t_us / 1e6, EventKind.FAULT,
                           f"simulator time moved on {clock.gap_us / 1e6:.3f} s past the last frame run "
                           f"({clock.resync_frames} frames in a row): following it",
                           {"source": "simulator", "gap_s": clock.gap_us / 1e6}))
            jumped = False
            if pending_gps:                     # fixes since the last frame (normally one)
                frame = replace(frame, gps=tuple(pending_gps))
                pending_gps = []
            result = ap.tick(frame, vehicle.take())
            watch.ran(now, frame.t_us / 1e6)
            out = result.output
            if result.events:
                events.extend(result.events)
                if gcs is not None:
                    gcs.post(result.events)
            if not announced_ready and ap.pre_arm_failure() is None:
                announced_ready = True
                _say(f"ready to arm at t = {frame.t_us / 1e6:.1f} s")
                if gcs is not None:           # in lockstep the simulator waits for this reply
                    held_s += _hold_for_ground_station(vehicle, gcs, ap.store["COM_RDY_HOLD_S"])
                    watch.waited(time.perf_counter())
            reply = link.actuators(frame.t_us, out.left, out.right, out.armed)
            link.send(reply)
            was_armed |= out.armed
            end_session = was_armed and not out.armed and ap.store["COM_END_DISARM"]
            if gcs is not None and not end_session:
                now = time.perf_counter()
                if now >= next_service:            # the ground station at wall-clock rates
                    next_service = now + 0.005
                    gcs.service()
                elif gcs.in_conversation(now):     # a conversation (an upload, a download): read at each
                    gcs.poll()                     # tick, and as datagrams come while the frame is awaited
            last_t = frame.t_us
            link.stats.frames += 1
            if logger is not None:
                logger.tick(frame, result)
            if armed_before and not out.armed:
                # disarmed, the reply sent: a quiet point. What the flight freed (a mission's
                # planning, the temporaries of a burst of messages) goes back to the system, so the
                # resident size follows what is held, not its high water (0.5-2 ms, once a landing)
                gc.collect()
                release_free_memory()
            armed_before = out.armed
            if end_session:
                link.end()                    # the simulator stops after this frame
                outcome = "the vehicle disarmed: session ended (COM_END_DISARM)"
                break
    except _Stop:
        outcome = "stopped by signal"
    finally:
        for s in (signal.SIGINT, signal.SIGTERM):    # the session is over: the summary and the log
            signal.signal(s, signal.SIG_IGN)         # are written whole (SIGKILL still stops it)
        link.close()
        if gcs is not None:
            gcs.close()
    wall = time.perf_counter() - wall0
    summary = {"outcome": outcome, "exit_code": code, "controller": ap.controller_name, "feedback": ap.feedback,
               "sim_time_s": last_t / 1e6 if last_t >= 0 else 0.0, "wall_time_s": wall,
               "mode": ap.status.mode, "armed": ap.status.armed, "faults": ap.status.faults, "clock_held_s": held_s,
               "ekf": asdict(ap.ekf.counters),
               **link.stats.as_dict(), "gcs_link": gcs.stats.as_dict() if gcs is not None else None,
               "events": [e.as_dict() for e in events]}
    if logger is not None:
        logger.close(summary)
    if args.json:
        print(json.dumps(summary, default=str), flush=True)
    else:
        _say(f"{outcome}: {link.stats.frames} frames, mode {ap.status.mode}, faults {ap.status.faults}")
    if code == EXIT_SILENT:
        _say(f"error: {outcome}")
    return code


def main(argv: list[str] | None = None) -> int:
    from tandem_common.children import die_with_parent
    die_with_parent()                 # started by tandem sitl / tandem fly: exit with it
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
