"""``tandem-sim``: the simulator process.

    tandem-sim --scenario NAME|FILE --seed N [--port P] [--lockstep | --realtime --speed X]

Lockstep (the default): frame k+1 is computed only once the ``HIL_ACTUATOR_CONTROLS`` whose
``time_usec`` matches frame k has arrived; the frame is sent again after ``--resend-s`` of
silence, and after ``--timeout-s`` the run ends with exit code 3. Real time: frames are paced to
the wall clock times ``--speed`` and the latest reply is used; a simulator that falls more than
``--max-lag-s`` behind its pacing (it was stopped, or starved of CPU) resumes from where it is
instead of bursting frames to catch up (``pacing_resets``); a command older than
``simulation.esc_timeout_s`` of simulated time cuts the rotors to zero until the next one
(``esc_timeouts``), as an ESC's signal-loss timeout does.

The peer is the first sender; with a session key in ``TANDEM_HIL_KEY`` (``tandem fly`` and
``tandem sitl`` give both programs one) the first sender of a ``HEARTBEAT`` signed with it,
every other datagram before it counted (``refused_peers``) and ignored.

The autopilot may end the session itself with a ``HEARTBEAT`` in ``MAV_STATE_POWEROFF`` (it does
when it disarms and ``COM_END_DISARM`` is set): the run ends after the frame it last answered.

Exit codes: 0 the run ended (its duration reached, the autopilot ended it, or SIGINT/SIGTERM), 2 bad scenario or
arguments, 3 the autopilot went silent or never came.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import time

from tandem_common.validate import PORT, SEED, OneLineParser, arg_number

from . import scenario as scn
from .actuators import EscTimeout, RotorCommand
from .link import HilServer
from .session import Simulation

EXIT_OK, EXIT_USAGE, EXIT_SILENT = 0, 2, 3


class _Stop(Exception):
    pass


def _on_signal(signum, frame):
    raise _Stop()


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="tandem-sim", description="Planar-quadrotor simulator speaking MAVLink HIL over UDP.")
    ap.add_argument("--scenario", default="hover", help="built-in scenario name or a TOML file (default: hover)")
    ap.add_argument("--seed", type=SEED, default=0, help="seed of every random source (default 0)")
    ap.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    ap.add_argument("--port", type=PORT, default=4560, help="UDP port to bind; 0 takes a free one and prints it (default 4560)")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="step only on the autopilot's reply (default)")
    mode.add_argument("--realtime", action="store_true", help="pace frames to the wall clock")
    ap.add_argument("--speed", type=arg_number(0.0, 1e6, lo_open=True), default=1.0, help="wall-clock speed factor for --realtime (default 1)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override a scenario setting (repeatable), e.g. --set wind.intensity=1")
    ap.add_argument("--duration-s", type=arg_number(0.0, 1e9), default=None, help="override scenario.duration_s (0: run until stopped)")
    ap.add_argument("--resend-s", type=arg_number(0.0, 3600.0, lo_open=True), default=0.05, help="lockstep: resend the frame after this much silence (default 0.05)")
    ap.add_argument("--timeout-s", type=arg_number(0.0, 1e6, lo_open=True), default=10.0,
                    help="end with exit code 3 after this much silence from the autopilot in a session (default 10)")
    ap.add_argument("--wait-s", type=arg_number(0.0, 1e6, lo_open=True), default=60.0,
                    help="end with exit code 3 if no autopilot has come after this long (default 60)")
    ap.add_argument("--max-lag-s", type=arg_number(0.0, 3600.0, lo_open=True), default=0.25,
                    help="--realtime: fallen this far behind the wall clock (wall time), resume from now instead "
                         "of catching up (default 0.25)")
    ap.add_argument("--log", default=None, metavar="FILE", help="write the truth log (MCAP) to FILE")
    ap.add_argument("--log-rate-hz", type=arg_number(0.0, 1e6), default=50.0, help="rate of /sim/truth records (default 50; 0: events only)")
    ap.add_argument("--spin-us", type=arg_number(0.0, 1e6), default=2000.0,
                    help="lockstep: poll for the reply this long before blocking (default 2000; 0: always block)")
    ap.add_argument("--progress", action="store_true",
                    help="print 'progress T_S DURATION_S' to stderr about twice a second of wall time")
    ap.add_argument("--json", action="store_true", help="print the end-of-run summary as one JSON line")
    ap.add_argument("--list-scenarios", action="store_true", help="print the built-in scenario names and exit")
    return ap


def _say(msg: str) -> None:
    print(f"tandem-sim: {msg}", file=sys.stderr, flush=True)


def run(args) -> int:
    overrides = list(args.set)
    if args.duration_s is not None:
        overrides.append(f"scenario.duration_s={args.duration_s}")
    try:
        sc = scn.load(args.scenario, overrides)
    except scn.ScenarioError as e:
        _say(f"scenario error: {e}")
        return EXIT_USAGE
    if args.realtime and not args.speed > 0.0:
        _say(f"--speed {args.speed}: must be > 0")
        return EXIT_USAGE
    from tandem_common.signing import SigningKeyError, hil_key_from_env
    try:
        session_key = hil_key_from_env()
    except SigningKeyError as e:
        _say(f"error: {e}")
        return EXIT_USAGE
    sim = Simulation(sc, args.seed)
    try:
        link = HilServer(args.host, args.port, sc.values["home"]["heading_deg"],
                         0.0 if args.realtime else max(args.spin_us, 0.0) * 1e-6, session_key)
    except OSError as e:
        _say(f"cannot bind udp {args.host}:{args.port}: {e.strerror}")
        return EXIT_USAGE
    log = None
    if args.log:
        from .log import TruthLog
        try:
            log = TruthLog(args.log, sim, args.seed, args.log_rate_hz)
        except OSError as e:
            _say(f"cannot write the log {args.log}: {e.strerror}")
            link.close()
            return EXIT_USAGE
    host, port = link.address
    print(f"tandem-sim: listening on udp {host}:{port} scenario={sc.name} seed={args.seed} "
          f"mode={'realtime' if args.realtime else 'lockstep'}{' session-key' if session_key else ''}", flush=True)
    cmd = RotorCommand()
    counters = {"frames": 0, "resends": 0, "late_replies": 0, "duplicate_replies": 0, "future_replies": 0}
    if args.realtime:
        counters.update(pacing_resets=0, esc_timeouts=0)
    outcome, code = "duration reached", EXIT_OK
    wall0 = time.perf_counter()
    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if not _wait_for_peer(link, args.wait_s):
            outcome, code = f"no autopilot within {args.wait_s:g} s", EXIT_SILENT
            if link.stats.refused_peers:
                outcome += (f" ({link.stats.refused_peers} datagrams refused: not a heartbeat signed with the "
                            f"session key)")
        else:
            _say(f"peer {link.peer[0]}:{link.peer[1]} connected")
            wall0 = time.perf_counter()
            loop = _realtime if args.realtime else _lockstep
            outcome, code = loop(sim, link, cmd, counters, args, log)
    except _Stop:
        outcome, code = "stopped by signal", EXIT_OK
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    wall = time.perf_counter() - wall0
    link.send_end(f"sim end: {outcome}")
    link.close()
    summary = {
        "scenario": sc.name, "seed": args.seed, "outcome": outcome, "exit_code": code,
        "sim_time_s": sim.t_s, "wall_time_s": wall, "real_time_factor": sim.t_s / wall if wall > 0 else None,
        **counters, **link.stats.as_dict(), **cmd.stats.as_dict(),
        "crashed": sim.crashed, "events": sim.events,
    }
    if log is not None:
        log.close(summary)
    if args.json:
        print(json.dumps(summary), flush=True)
    else:
        _say(f"{outcome}: {counters['frames']} frames, {sim.t_s:.3f} s simulated in {wall:.2f} s "
             f"({summary['real_time_factor'] or 0:.1f}x), resends {counters['resends']}, "
             f"late {counters['late_replies']}, duplicate {counters['duplicate_replies']}, "
             f"bad packets {link.stats.bad_packets}, clamped {cmd.stats.clamped}, non-finite {cmd.stats.non_finite}, "
             f"crashed {sim.crashed}")
    if code == EXIT_SILENT:
        _say(f"error: {outcome}")
    return code


def _wait_for_peer(link: HilServer, wait_s: float) -> bool:
    """Until a peer is chosen (True) or ``wait_s`` has passed (False)."""
    end = time.perf_counter() + wait_s
    while link.peer is None:
        left = end - time.perf_counter()
        if left <= 0.0 or link.recv(left) is None:
            return False
    return True


def _lockstep(sim: Simulation, link: HilServer, cmd: RotorCommand, counters: dict, args, log) -> tuple[str, int]:
    frame = sim.frame
    if log is not None:
        log.frame(frame, cmd, counters)
    link.send(link_frame(link, sim, frame))
    last_heard = time.perf_counter()
    last_sent = last_heard
    next_progress = last_heard
    applied_us = -1
    while True:
        now = time.perf_counter()
        replies = link.recv(max(0.0005, min(args.resend_s - (now - last_sent), args.timeout_s - (now - last_heard))))
        now = time.perf_counter()
        if replies is None:
            if now - last_heard >= args.timeout_s:
                return f"autopilot silent for {args.timeout_s:g} s at t = {sim.t_s:.3f} s", EXIT_SILENT
            if now - last_sent >= args.resend_s:
                link.resend()
                counters["resends"] += 1
                last_sent = now
            continue
        last_heard = now
        for t_us, controls, mode in replies:
            if t_us == frame.t_us:
                cmd.set_from(controls, mode)
                applied_us = t_us
                frame = sim.advance(*cmd.fractions())
                counters["frames"] += 1
                if log is not None:
                    log.frame(frame, cmd, counters)
                if sim.finished:
                    return "duration reached", EXIT_OK
                link.send(link_frame(link, sim, frame))
                last_sent = time.perf_counter()
                if args.progress and last_sent >= next_progress:
                    next_progress = last_sent + 0.5
                    print(f"progress {sim.t_s:.3f} {(sim.end_us or 0) / 1e6:.3f}", file=sys.stderr, flush=True)
            elif t_us == applied_us:
                counters["duplicate_replies"] += 1
            elif t_us < frame.t_us:
                counters["late_replies"] += 1
            else:
                counters["future_replies"] += 1
        if link.peer_ended:
            return "the autopilot ended the session", EXIT_OK


def _realtime(sim: Simulation, link: HilServer, cmd: RotorCommand, counters: dict, args, log) -> tuple[str, int]:
    frame = sim.frame
    if log is not None:
        log.frame(frame, cmd, counters)
    link.send(link_frame(link, sim, frame))
    wall0 = time.perf_counter()
    last_heard = wall0
    applied_us = -1
    period = sim.frame_us * 1e-6 / args.speed
    esc = EscTimeout(int(round(sim.scenario.values["simulation"]["esc_timeout_s"] * 1e6)))
    k = 0
    while True:
        k += 1
        deadline = wall0 + k * period
        now = time.perf_counter()
        if now - deadline > args.max_lag_s:       # stopped or starved: resume from here, no burst of frames
            behind_s = now - deadline
            wall0, deadline = now - k * period, now
            last_heard = now                      # the silence was the simulator's, not the autopilot's
            counters["pacing_resets"] += 1
            _note(log, sim, f"pacing reset: {behind_s:.3f} s behind the wall clock at t = {sim.t_s:.3f} s, "
                            f"resumed without catching up")
        while True:  # take every reply until this frame is due
            now = time.perf_counter()
            replies = link.recv(max(0.0, deadline - now)) if now < deadline else link.recv(0.0)
            if replies is None:
                break
            last_heard = time.perf_counter()
            for t_us, controls, mode in replies:
                if t_us > applied_us and t_us <= frame.t_us:
                    cmd.set_from(controls, mode)
                    applied_us = t_us
                    esc.heard(frame.t_us)
                elif t_us == applied_us:
                    counters["duplicate_replies"] += 1
                elif t_us < applied_us:
                    counters["late_replies"] += 1
                else:
                    counters["future_replies"] += 1
            if time.perf_counter() >= deadline:
                break
        if link.peer_ended:
            return "the autopilot ended the session", EXIT_OK
        if time.perf_counter() - last_heard >= args.timeout_s:
            return f"autopilot silent for {args.timeout_s:g} s at t = {sim.t_s:.3f} s", EXIT_SILENT
        if esc.expired(frame.t_us):
            cmd.left = cmd.right = 0.0
            counters["esc_timeouts"] += 1
            _note(log, sim, f"ESC timeout: no actuator command for {esc.timeout_us / 1e6:g} s at t = {sim.t_s:.3f} s: "
                            f"rotors cut to zero until the next command")
        frame = sim.advance(*cmd.fractions())
        counters["frames"] += 1
        if log is not None:
            log.frame(frame, cmd, counters)
        if sim.finished:
            return "duration reached", EXIT_OK
        link.send(link_frame(link, sim, frame))


def _note(log, sim: Simulation, text: str) -> None:
    """A happening of the real-time link: on stderr and in the truth log's ``/sim/log``."""
    _say(text)
    if log is not None:
        log.note(sim.t_us, text)


def link_frame(link: HilServer, sim: Simulation, frame) -> bytes:
    return link.encode_frame(*frame_fields(sim, frame))


def frame_fields(sim: Simulation, frame) -> tuple:
    """The arguments of ``HilCodec.encode_frame`` for this frame."""
    s = frame.state
    return (frame.t_us, s, frame.f_body, frame.imu, frame.baro, frame.gps,
            sim.home.to_global(s[0], s[1]), sim.home.vel_to_ned(s[3], s[4], 0.0))


def main(argv: list[str] | None = None) -> int:
    from tandem_common.children import die_with_parent
    die_with_parent()                 # started by tandem sitl / tandem fly: exit with it
    args = build_parser().parse_args(argv)
    if args.list_scenarios:
        for n in scn.builtin_names():
            print(n)
        return EXIT_OK
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
