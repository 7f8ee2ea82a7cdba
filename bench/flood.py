"""A flood of valid commands against a hovering vehicle: does the control loop keep flying?

    python bench/flood.py [--rate N] [--seconds S] [--alt M] [--sockets K] [--signing-key FILE]

Starts ``tandem sitl ground`` in real time (loopback only), arms and takes off to ``--alt`` (5 m)
as a ground station (system id 255) and, once the vehicle hovers, floods the vehicle's MAVLink
port from another process with ``--rate`` (50,000) valid ``COMMAND_LONG`` a second for
``--seconds`` (60): ``DO_CHANGE_SPEED`` "no change" and ``REQUEST_MESSAGE(HEARTBEAT)`` from 250
system ids over ``--sockets`` (64) source ports, one command a datagram. Printed: the commands
sent (and the rate reached), the hover's largest deviation from where it was (during the flood
and 2 s after), the longest gap in the ground station's telemetry (wall time), the autopilot's
resident memory at the flood's start and end, and the link's counters from its summary.
Target (issue 14): deviation under 0.5 m, telemetry gaps under 0.5 s, memory flat.

``run()`` is the library form (tests/sitl/test_flood.py floods 20,000 a second for 5 s).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as m  # noqa: E402

from tandem_common.children import stop  # noqa: E402

HERE = Path(__file__).resolve().parent.parent


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _autopilot_pid(sitl_pid: int) -> int | None:
    for pid in _children(sitl_pid):
        try:
            if b"autopilot.app" in Path(f"/proc/{pid}/cmdline").read_bytes():
                return pid
        except OSError:
            pass
    return None


def cpu_s(pid: int) -> float | None:
    """User + system CPU time of a process so far."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def loopback_sockets(n: int) -> list:
    """``n`` non-blocking UDP sockets bound to 127.0.0.1 (a flood's many senders, on loopback only)."""
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        socks.append(s)
    return socks


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def flood(host: str, port: int, rate: float, seconds: float, sockets: int = 64) -> int:
    """Send ``rate`` valid COMMAND_LONG a second for ``seconds``; returns how many were sent."""
    from tandem_common.mavlink import new_parser
    datagrams = []
    for sysid in range(1, 251):
        mav = new_parser(sysid, 190)
        cmd = (m.MAVLink_command_long_message(1, 1, m.MAV_CMD_DO_CHANGE_SPEED, 0, 1, -2, 0, 0, 0, 0, 0) if sysid % 2
               else m.MAVLink_command_long_message(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, m.MAVLINK_MSG_ID_HEARTBEAT,
                                                   0, 0, 0, 0, 0, 0))
        datagrams.append(cmd.pack(mav))
    socks = loopback_sockets(sockets)
    addr = (host, port)
    sent = 0
    t0 = time.perf_counter()
    end = t0 + seconds
    nd, ns = len(datagrams), len(socks)
    while True:
        now = time.perf_counter()
        if now >= end:
            break
        due = int((now - t0) * rate)
        while sent < due:
            try:
                socks[sent % ns].sendto(datagrams[sent % nd], addr)
            except (BlockingIOError, OSError):
                pass
            sent += 1
        time.sleep(0.0005)
    for s in socks:
        s.close()
    return sent


def _wait(conn, kind, cond=lambda msg: True, timeout=20.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.5)
        if msg is not None and cond(msg):
            return msg
    return None


def _command(conn, cmd, *p, timeout=5.0):
    p = list(p) + [0.0] * (7 - len(p))
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        conn.mav.command_long_send(1, 1, cmd, 0, *p)
        ack = _wait(conn, "COMMAND_ACK", lambda a: a.command == cmd, 1.0)
        if ack is not None:
            return ack.result
    return None


def run(rate: float = 50_000, seconds: float = 60.0, alt_m: float = 5.0, sockets: int = 64,
        signing_key: str | None = None, out: str | None = None, say=print) -> dict:
    """Fly, flood, measure; the figures as a dict (raises RuntimeError when the set-up fails)."""
    gcs_port = _free_port()
    out = out or tempfile.mkdtemp(prefix="flood-")
    cmd = [sys.executable, "-m", "gcs_tools.cli", "sitl", "ground", "--speed", "1", "--gcs", f"127.0.0.1:{gcs_port}",
           "--sim-port", "0", "--vehicle-port", "0", "--no-upload", "--out", out]
    if signing_key:
        cmd += ["--signing-key", signing_key]
    sitl = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=HERE)
    conn = None
    try:
        line = sitl.stdout.readline()
        if "ready" not in line:
            raise RuntimeError(f"tandem sitl did not start: {line}{sitl.stderr.read()}")
        vport = int(line.split("answers on udp ", 1)[1].split(";")[0].split()[0].rsplit(":", 1)[1])
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, dialect="common")
        if signing_key:
            from tandem_common.signing import load_key
            conn.setup_signing(load_key(signing_key), sign_outgoing=True)
        if conn.wait_heartbeat(timeout=20) is None:
            raise RuntimeError("no heartbeat from the vehicle")
        ready = _wait(conn, "SYS_STATUS", lambda s: s.onboard_control_sensors_health & m.MAV_SYS_STATUS_PREARM_CHECK, 60)
        if ready is None:
            raise RuntimeError("the vehicle did not become ready to arm")
        if _command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) != m.MAV_RESULT_ACCEPTED:
            raise RuntimeError("arming refused")
        if _command(conn, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt_m) != m.MAV_RESULT_ACCEPTED:
            raise RuntimeError("take-off refused")
        if _wait(conn, "LOCAL_POSITION_NED", lambda p: abs(-p.z - alt_m) < 0.15 and abs(p.vz) < 0.1, 60) is None:
            raise RuntimeError(f"the vehicle did not reach {alt_m:g} m")
        hover = None
        end = time.monotonic() + 2.0                 # settle, and take the hover point
        while time.monotonic() < end:
            p = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
            if p is not None:
                hover = (p.x, p.z)
        ap_pid = _autopilot_pid(sitl.pid)
        rss0 = rss_mb(ap_pid) if ap_pid else None
        cpu0, wall0 = (cpu_s(ap_pid) if ap_pid else None), time.monotonic()
        say(f"flood: hovering at {-hover[1]:.2f} m; {rate:,.0f} commands/s for {seconds:g} s at udp 127.0.0.1:{vport} "
            f"from {sockets} ports; autopilot memory {rss0:.1f} MB" if rss0 else "flood: autopilot pid not found")
        sender = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--send", f"127.0.0.1:{vport}",
                                   "--rate", str(rate), "--seconds", str(seconds), "--sockets", str(sockets)],
                                  stdout=subprocess.PIPE, text=True, cwd=HERE)
        t_start = time.monotonic()
        last = time.monotonic()
        gap = dev = 0.0
        n_pos = 0
        track: list = []
        watch_end = t_start + seconds + 2.0          # the flood, and 2 s after it
        sys_status = None
        while sender.poll() is None or time.monotonic() < watch_end:
            msg = conn.recv_match(blocking=True, timeout=0.05)
            now = time.monotonic()
            if msg is None or msg.get_type() == "BAD_DATA":
                gap = max(gap, now - last)
                continue
            gap = max(gap, now - last)
            last = now
            if msg.get_type() == "SYS_STATUS":
                sys_status = msg
            if msg.get_type() == "LOCAL_POSITION_NED":
                n_pos += 1
                dev = max(dev, math.hypot(msg.x - hover[0], msg.z - hover[1]))
                track.append((round(now - t_start, 2), round(msg.x, 2), round(-msg.z, 2)))
        sent = int(sender.stdout.read().strip() or 0)
        rss1 = rss_mb(ap_pid) if ap_pid else None
        cpu1, wall1 = (cpu_s(ap_pid) if ap_pid else None), time.monotonic()
        _command(conn, m.MAV_CMD_NAV_LAND)
        result = {"sent": sent, "rate_reached": sent / seconds, "max_deviation_m": dev, "max_telemetry_gap_s": gap,
                  "positions": n_pos, "track": track,
                  "autopilot_cpu": (cpu1 - cpu0) / (wall1 - wall0) if cpu0 is not None and cpu1 is not None else None,
                  "rss_start_mb": rss0, "rss_end_mb": rss1,
                  # the vehicle's own counts (SYS_STATUS, 16 bits): dropped past the link's budget, refused
                  "vehicle_dropped": sys_status.errors_comm if sys_status else None,
                  "vehicle_refused": sys_status.errors_count1 if sys_status else None}
    finally:
        if conn is not None:
            conn.close()
        stop(sitl, wait_s=30, collect=True)
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=50_000, help="commands a second (default 50,000)")
    ap.add_argument("--seconds", type=float, default=60.0, help="how long (default 60)")
    ap.add_argument("--alt", type=float, default=5.0, help="hover altitude, m (default 5)")
    ap.add_argument("--sockets", type=int, default=64, help="source ports the flood comes from (default 64)")
    ap.add_argument("--signing-key", default=None, metavar="FILE", help="fly with signing on (the flood is unsigned)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--send", default=None, help=argparse.SUPPRESS)    # the sender process
    a = ap.parse_args(argv)
    if a.send:
        host, _, port = a.send.rpartition(":")
        print(flood(host, int(port), a.rate, a.seconds, a.sockets), flush=True)
        return 0
    r = run(a.rate, a.seconds, a.alt, a.sockets, a.signing_key)
    if a.json:
        print(json.dumps(r))
        return 0
    print(f"sent {r['sent']:,} commands ({r['rate_reached']:,.0f}/s); hover deviation up to {r['max_deviation_m']:.3f} m; "
          f"longest telemetry gap {r['max_telemetry_gap_s']:.3f} s ({r['positions']} positions); "
          f"autopilot memory {r['rss_start_mb']:.1f} MB at the start, {r['rss_end_mb']:.1f} MB at the end, "
          f"its CPU {100 * (r['autopilot_cpu'] or 0):.0f} % of a core meanwhile; "
          f"the vehicle's SYS_STATUS: errors_comm (dropped, 16 bits) {r['vehicle_dropped']}, "
          f"errors_count1 (refused) {r['vehicle_refused']}")
    ok = r["max_deviation_m"] < 0.5 and r["max_telemetry_gap_s"] < 0.5
    print("target (deviation < 0.5 m, gaps < 0.5 s): " + ("met" if ok else "MISSED"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
