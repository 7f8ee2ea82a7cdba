"""Fuzzed packets against a flying vehicle: no crash, no stall.

    python bench/fuzz.py [--packets N] [--rate R] [--seed S] [--alt M] [--json]

Starts ``tandem sitl ground`` in real time (loopback only) with ``MAV_GCS_ENFORCE 1``, arms and
takes off to ``--alt`` (5 m) as the ground station (system id 255) and, once the vehicle hovers,
sends ``--packets`` (1,000,000) fuzzed datagrams to the vehicle's MAVLink port from another
process, at up to ``--rate`` (20,000) a second from 16 source ports: the families of
``FAMILIES`` (random bytes, MAVLink frames with random payloads, unknown message ids, bad CRCs,
truncated and signed-looking frames, and messages of every type of the common dialect with drawn
fields: NaN, inf, extremes, other system ids, wrong targets, hostile values of the commands a
ground station may send). Meanwhile the ground station reads the telemetry, asks for a parameter
(``PARAM_REQUEST_READ``) every 0.5 s, and counts a stall: a telemetry gap, or a parameter read
unanswered, longer than 1 s of wall time. Printed: the packets sent by family, the hover's
largest deviation, the longest telemetry gap, the stalls, and the vehicle's own counts from its
log's summary (accepted, refused by reason, dropped by its link budget).
Target (issue 14): 0 crashes (both processes alive, the vehicle still in its hover), 0 stalls.

The generators are the library form: ``random_packet(rng)`` (this bench) and ``build(cls, pick)``
with ``FIELD_SPECS`` (tests/sitl/test_fuzz.py draws the same messages with hypothesis).
"""
from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import math
import os
import random
import struct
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
GCS_SYSID = 255
VEHICLE_SYSID = 1

# -- the values a fuzzer draws ----------------------------------------------------------------------

FLOAT32_MAX = 3.4028234663852886e38
FLOAT_EXTREMES = (math.nan, math.inf, -math.inf, 1e30, -1e30, FLOAT32_MAX, -FLOAT32_MAX, 0.0, -0.0, 1e-45,
                  -1e-45, 1e9, -1e9, 21196.0, 1.0, 0.5)
INT_RANGES = {"int8_t": (-2 ** 7, 2 ** 7 - 1), "uint8_t": (0, 2 ** 8 - 1), "int16_t": (-2 ** 15, 2 ** 15 - 1),
              "uint16_t": (0, 2 ** 16 - 1), "int32_t": (-2 ** 31, 2 ** 31 - 1), "uint32_t": (0, 2 ** 32 - 1),
              "int64_t": (-2 ** 63, 2 ** 63 - 1), "uint64_t": (0, 2 ** 64 - 1)}
ALL_TYPES = sorted((cls for cls in m.mavlink_map.values()), key=lambda c: c.id)
TARGETED = [c for c in ALL_TYPES if "target_system" in c.fieldnames]
# what a ground station may send the vehicle that only reads (answered to anyone)
READ_TYPES = [m.MAVLink_param_request_read_message, m.MAVLink_param_request_list_message,
              m.MAVLink_mission_request_list_message, m.MAVLink_mission_request_int_message,
              m.MAVLink_mission_request_message, m.MAVLink_mission_ack_message, m.MAVLink_ping_message,
              m.MAVLink_heartbeat_message, m.MAVLink_file_transfer_protocol_message]


def field_specs(cls) -> list[tuple]:
    """What each constructor argument of ``cls`` is: ("f",) float, ("i", lo, hi) integer,
    ("c", n) chars, ("a", n, spec) an array."""
    out = []
    for name, typ in zip(cls.fieldnames, cls.fieldtypes):
        n = cls.array_lengths[cls.ordered_fieldnames.index(name)]
        if typ in ("float", "double"):
            one = ("f",)
        elif typ == "char":
            out.append(("c", max(n, 1)))
            continue
        else:
            one = ("i", *INT_RANGES[typ])
        out.append(("a", n, one) if n else one)
    return out


FIELD_SPECS = {cls: field_specs(cls) for cls in ALL_TYPES}


def build(cls, pick, fields: dict | None = None):
    """A ``cls`` message with every field from ``pick(spec)`` (``fields`` overrides by name)."""
    fields = fields or {}
    args = []
    for name, spec in zip(cls.fieldnames, FIELD_SPECS[cls]):
        if name in fields:
            args.append(fields[name])
        elif spec[0] == "a":
            args.append([pick(spec[2]) for _ in range(spec[1])])
        else:
            args.append(pick(spec))
    return cls(*args)


def random_value(rng: random.Random, spec: tuple):
    kind = spec[0]
    if kind == "f":
        u = rng.random()
        if u < 0.4:
            return rng.choice(FLOAT_EXTREMES)
        if u < 0.7:
            return rng.uniform(-1e4, 1e4)
        return struct.unpack("<f", rng.getrandbits(32).to_bytes(4, "little"))[0]     # any float32, NaNs included
    if kind == "i":
        lo, hi = spec[1], spec[2]
        return rng.choice((lo, hi, 0, 1, lo + 1, hi - 1)) if rng.random() < 0.3 else rng.randint(lo, hi)
    if kind == "c":
        return bytes(rng.getrandbits(8) for _ in range(rng.randint(0, spec[1])))
    raise ValueError(spec)


# -- whole packets ----------------------------------------------------------------------------------

def _crc(data: bytes, extra: int) -> int:
    crc = mavutil.x25crc(data)
    crc.accumulate(bytes([extra]))
    return crc.crc


def raw_frame(msgid: int, payload: bytes, sysid: int, compid: int, seq: int, extra: int | None = None,
              flags: int = 0) -> bytes:
    """A MAVLink 2 frame; ``extra``: the CRC over it with that CRC_EXTRA (None: a random bad CRC is
    up to the caller)."""
    head = struct.pack("<BBBBBBB", len(payload), flags, 0, seq, sysid, compid, msgid & 0xFF) + \
        struct.pack("<H", (msgid >> 8) & 0xFFFF)
    body = head + payload
    crc = _crc(body, extra if extra is not None else 0)
    return b"\xfd" + body + struct.pack("<H", crc)


KNOWN_IDS = set(m.mavlink_map)
FAMILIES = ("garbage", "frame_noise", "truncated", "unknown_id", "signed_forgery", "stranger", "wrong_target",
            "read", "hostile_command", "hostile_param", "hostile_setpoint")


class Packets:
    """Seeded fuzzed datagrams, one family after another (``FAMILIES``); ``counts`` by family."""

    def __init__(self, seed: int = 0, families: tuple | None = None):
        self.rng = random.Random(seed)
        self.families = tuple(families or FAMILIES)
        self.counts = {f: 0 for f in self.families}
        self.seq = 0
        self.encoders: dict[int, m.MAVLink] = {}
        self.param_names = _param_names()

    def _mav(self, sysid: int) -> m.MAVLink:
        mav = self.encoders.get(sysid)
        if mav is None:
            mav = self.encoders[sysid] = m.MAVLink(None, srcSystem=sysid, srcComponent=190)
        return mav

    def _pack(self, msg, sysid: int) -> bytes:
        mav = self._mav(sysid)
        try:
            data = msg.pack(mav, force_mavlink1=False)
        except (struct.error, OverflowError, TypeError, ValueError):
            data = b""
        mav.seq = (mav.seq + 1) % 256
        return data

    def next(self) -> bytes:
        r = self.rng
        family = r.choice(self.families)
        self.counts[family] += 1
        pick = lambda spec: random_value(r, spec)                                          # noqa: E731
        if family == "garbage":
            return bytes(r.getrandbits(8) for _ in range(r.randint(1, 280)))
        if family in ("frame_noise", "truncated", "unknown_id", "signed_forgery"):
            msgid = r.randint(0, 2 ** 24 - 1) if family == "unknown_id" else r.choice(ALL_TYPES).id
            while family == "unknown_id" and msgid in KNOWN_IDS:
                msgid = r.randint(0, 2 ** 24 - 1)
            payload = bytes(r.getrandbits(8) for _ in range(r.randint(0, 255)))
            sysid = r.randint(0, 255)
            if family == "signed_forgery":        # flagged signed, a made-up signature, the right CRC
                frame = raw_frame(msgid, payload, sysid, 190, r.getrandbits(8), m.mavlink_map[msgid].crc_extra,
                                  flags=0x01)
                return frame + bytes(r.getrandbits(8) for _ in range(13))
            extra = r.getrandbits(8) if family != "frame_noise" else m.mavlink_map[msgid].crc_extra
            frame = raw_frame(msgid, payload, sysid, r.randint(0, 255), r.getrandbits(8), extra)
            if family == "frame_noise":           # the right CRC_EXTRA, then a byte flipped or not
                if r.random() < 0.5:
                    i = r.randrange(1, len(frame))
                    frame = frame[:i] + bytes([frame[i] ^ (1 << r.randrange(8))]) + frame[i + 1:]
                return frame
            if family == "truncated":
                return frame[:r.randint(1, max(1, len(frame) - 1))]
            return frame
        if family == "stranger":                  # any message, any fields, from another system id
            cls = r.choice(ALL_TYPES)
            return self._pack(build(cls, pick), r.choice([r.randint(1, 254), 0, 1, 254, 245]))
        if family == "wrong_target":              # the ground station's id, another vehicle's target
            cls = r.choice(TARGETED)
            target = r.choice([r.randint(2, 255), 2, 255])
            return self._pack(build(cls, pick, {"target_system": target}), GCS_SYSID)
        if family == "read":
            cls = r.choice(READ_TYPES)
            fields = {"target_system": VEHICLE_SYSID} if "target_system" in cls.fieldnames else {}
            if cls is m.MAVLink_param_request_read_message and r.random() < 0.5:
                fields["param_id"] = r.choice(self.param_names).encode()
            return self._pack(build(cls, pick, fields), GCS_SYSID)
        if family == "hostile_command":           # a disarm or arm whose values are not exactly 0/1, 21196
            cls = r.choice([m.MAVLink_command_long_message, m.MAVLink_command_int_message])
            p1 = r.choice([math.nan, math.inf, -math.inf, 0.4, -1.0, 2.0, 1e30, -0.0 + 1e-7])
            fields = {"target_system": VEHICLE_SYSID, "command": m.MAV_CMD_COMPONENT_ARM_DISARM, "param1": p1}
            if r.random() < 0.5:
                fields["param2"] = 21196.0
            return self._pack(build(cls, pick, fields), GCS_SYSID)
        if family == "hostile_param":             # a real parameter set to a value no range holds
            name = r.choice(self.param_names)
            value = r.choice([math.nan, math.inf, -math.inf, 1e30, -1e30, FLOAT32_MAX, -FLOAT32_MAX])
            msg = m.MAVLink_param_set_message(VEHICLE_SYSID, 1, name.encode(), value, m.MAV_PARAM_TYPE_REAL32)
            return self._pack(msg, GCS_SYSID)
        # hostile_setpoint: offboard targets with non-finite or huge values, the vehicle not in OFFBOARD
        return self._pack(build(m.MAVLink_set_position_target_local_ned_message, pick,
                                {"target_system": VEHICLE_SYSID, "coordinate_frame": r.choice([1, 1, 1, 7, 8, 9, 255])}),
                          GCS_SYSID)


def _param_names() -> list[str]:
    from autopilot import params as P
    return sorted(P.BY_NAME)


def send(host: str, port: int, packets: int, rate: float, seed: int, sockets: int = 16,
         families: tuple | None = None) -> dict:
    """Send ``packets`` fuzzed datagrams at up to ``rate`` a second; the counts by family."""
    gen = Packets(seed, families)
    socks = _flood_module().loopback_sockets(sockets)
    addr = (host, port)
    sent = 0
    t0 = time.perf_counter()
    while sent < packets:
        due = min(packets, int((time.perf_counter() - t0) * rate) + 1)
        while sent < due:
            data = gen.next()
            if data:
                try:
                    socks[sent % sockets].sendto(data, addr)
                except (BlockingIOError, OSError):
                    pass
            sent += 1
        if sent < packets and (time.perf_counter() - t0) * rate < sent:
            time.sleep(0.0005)
    for s in socks:
        s.close()
    return {"sent": sent, "seconds": time.perf_counter() - t0, "by_family": gen.counts}


# -- the flight ---------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=None)           # loaded once
def _flood_module():
    spec = importlib.util.spec_from_file_location("flood", HERE / "bench" / "flood.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def summary_of(log_path: Path) -> dict | None:
    """The autopilot's end-of-session summary from its log (metadata "summary")."""
    from gcs_tools.logs import Log
    if not log_path.exists():
        return None
    meta = Log(str(log_path)).metadata.get("summary")
    return {k: json.loads(v) for k, v in meta.items()} if meta else None


def run(packets: int = 1_000_000, rate: float = 20_000, seed: int = 0, alt_m: float = 5.0,
        out: str | None = None, say=print, realtime: bool = False, families: tuple | None = None) -> dict:
    """Fly, fuzz, measure; the figures as a dict (RuntimeError when the set-up fails)."""
    fl = _flood_module()
    gcs_port = fl._free_port()
    out = Path(out or tempfile.mkdtemp(prefix="fuzz-"))
    pace = ["--speed", "1"] if realtime else ["--lockstep-max"]
    cmd = [sys.executable, "-m", "gcs_tools.cli", "sitl", "ground", *pace, "--gcs", f"127.0.0.1:{gcs_port}",
           "--sim-port", "0", "--vehicle-port", "0", "--no-upload", "--out", str(out)]
    sitl = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=HERE)
    conn = None
    result: dict = {}
    try:
        line = sitl.stdout.readline()
        if "ready" not in line:
            raise RuntimeError(f"tandem sitl did not start: {line}{sitl.stderr.read()}")
        vport = int(line.split("answers on udp ", 1)[1].split(";")[0].split()[0].rsplit(":", 1)[1])
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=GCS_SYSID, dialect="common")
        if conn.wait_heartbeat(timeout=20) is None:
            raise RuntimeError("no heartbeat from the vehicle")
        conn.mav.param_set_send(1, 1, b"MAV_GCS_ENFORCE", 1.0, m.MAV_PARAM_TYPE_REAL32)
        if fl._wait(conn, "PARAM_VALUE", lambda p: p.param_id == "MAV_GCS_ENFORCE" and p.param_value == 1.0, 5) is None:
            raise RuntimeError("MAV_GCS_ENFORCE 1 was not taken")
        if fl._wait(conn, "SYS_STATUS", lambda s: s.onboard_control_sensors_health & m.MAV_SYS_STATUS_PREARM_CHECK,
                    60) is None:
            raise RuntimeError("the vehicle did not become ready to arm")
        if fl._command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) != m.MAV_RESULT_ACCEPTED:
            raise RuntimeError("arming refused")
        if fl._command(conn, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt_m) != m.MAV_RESULT_ACCEPTED:
            raise RuntimeError("take-off refused")
        if fl._wait(conn, "LOCAL_POSITION_NED", lambda p: abs(-p.z - alt_m) < 0.15 and abs(p.vz) < 0.1, 60) is None:
            raise RuntimeError(f"the vehicle did not reach {alt_m:g} m")
        hover = None
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            p = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
            if p is not None:
                hover = (p.x, p.z)
        ap_pid = fl._autopilot_pid(sitl.pid)
        sim_pid = next((p for p in fl._children(sitl.pid) if p != ap_pid), None)
        rss0 = fl.rss_mb(ap_pid) if ap_pid else None
        say(f"fuzz: hovering at {-hover[1]:.2f} m; {packets:,} fuzzed datagrams at up to {rate:,.0f}/s to "
            f"udp 127.0.0.1:{vport}; autopilot memory {rss0 or 0:.1f} MB")
        sender = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--send", f"127.0.0.1:{vport}",
                                   "--packets", str(packets), "--rate", str(rate), "--seed", str(seed),
                                   *(["--families", ",".join(families)] if families else [])],
                                  stdout=subprocess.PIPE, text=True, cwd=HERE)
        t_start = last = time.monotonic()
        gap = dev = 0.0
        stalls = 0
        in_stall = False
        asked = answered = 0
        ask_at, asked_t = t_start, None
        longest_param_wait = 0.0
        watch_end = None
        mode_ok = True
        while True:
            now = time.monotonic()
            if sender.poll() is not None and watch_end is None:
                watch_end = now + 2.0                # the fuzz, and 2 s after it
            if watch_end is not None and now >= watch_end:
                break
            if now >= ask_at and asked_t is None:
                conn.mav.param_request_read_send(1, 1, b"CTL_K_Z", -1)
                asked += 1
                asked_t, ask_at = now, now + 0.5
            msg = conn.recv_match(blocking=True, timeout=0.05)
            now = time.monotonic()
            if asked_t is not None and now - asked_t > 1.0 and not in_stall:
                stalls += 1                           # a parameter read unanswered for 1 s
                in_stall = True
            if msg is None or msg.get_type() == "BAD_DATA":
                if now - last > 1.0 and not in_stall:
                    stalls += 1
                    in_stall = True
                gap = max(gap, now - last)
                continue
            gap = max(gap, now - last)
            last = now
            t = msg.get_type()
            if t == "PARAM_VALUE" and msg.param_id == "CTL_K_Z" and asked_t is not None:
                answered += 1
                longest_param_wait = max(longest_param_wait, now - asked_t)
                asked_t = None
                in_stall = False
            elif t == "LOCAL_POSITION_NED":
                dev = max(dev, math.hypot(msg.x - hover[0], msg.z - hover[1]))
                if asked_t is None:
                    in_stall = False
            elif t == "HEARTBEAT" and msg.get_srcSystem() == 1:
                mode_ok = mode_ok and bool(msg.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
        sent = json.loads(sender.stdout.read().strip() or "{}")
        alive = {"autopilot": ap_pid is not None and Path(f"/proc/{ap_pid}").exists(),
                 "simulator": sim_pid is not None and Path(f"/proc/{sim_pid}").exists()}
        rss1 = fl.rss_mb(ap_pid) if ap_pid else None
        fl._command(conn, m.MAV_CMD_NAV_LAND)
        result = {"sent": sent, "max_deviation_m": dev, "max_telemetry_gap_s": gap, "stalls": stalls,
                  "param_reads": asked, "param_answers": answered, "longest_param_wait_s": longest_param_wait,
                  "armed_throughout": mode_ok, "alive": alive, "rss_start_mb": rss0, "rss_end_mb": rss1}
    finally:
        if conn is not None:
            conn.close()
        (_, err), = stop(sitl, wait_s=60, collect=True)
    s = summary_of(out / "autopilot.mcap")
    from gcs_tools.logs import Log
    log = Log(str(out / "autopilot.mcap")) if (out / "autopilot.mcap").exists() else None
    # the log records the parameters at the start and at every change: one change is ours
    # (MAV_GCS_ENFORCE 1), any other one came through the fuzz
    changes = log.get("/autopilot/params")[2:] if log else []
    result["params_changed_by_fuzz"] = sorted({k for rec in changes for k, v in rec["params"].items()
                                               if v != log.get("/autopilot/params")[1]["params"].get(k)})
    result["sitl_exit"] = sitl.returncode
    result["vehicle"] = s.get("gcs_link") if s else None
    result["vehicle_outcome"] = s.get("outcome") if s else None
    result["vehicle_faults"] = s.get("faults") if s else None
    result["sim_crashed"] = "crash" in (err or "").lower()
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--packets", type=int, default=1_000_000, help="fuzzed datagrams (default 1,000,000)")
    ap.add_argument("--rate", type=float, default=20_000, help="at most this many a second (default 20,000)")
    ap.add_argument("--seed", type=int, default=0, help="the fuzzer's seed (default 0)")
    ap.add_argument("--alt", type=float, default=5.0, help="hover altitude, m (default 5)")
    ap.add_argument("--realtime", action="store_true",
                    help="fly in real time (default: lockstep as fast as it goes, so that the machine's load "
                         "cannot make a late tick look like the fuzzer's doing)")
    ap.add_argument("--families", default=None, help=f"comma-separated subset of {', '.join(FAMILIES)}")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--send", default=None, help=argparse.SUPPRESS)    # the sender process
    a = ap.parse_args(argv)
    families = tuple(a.families.split(",")) if a.families else None
    if families and not set(families) <= set(FAMILIES):
        ap.error(f"--families {a.families}: unknown {', '.join(sorted(set(families) - set(FAMILIES)))} "
                 f"(known: {', '.join(FAMILIES)})")
    if a.send:
        host, _, port = a.send.rpartition(":")
        print(json.dumps(send(host, int(port), a.packets, a.rate, a.seed, families=families)), flush=True)
        return 0
    r = run(a.packets, a.rate, a.seed, a.alt, realtime=a.realtime, families=families)
    if a.json:
        print(json.dumps(r))
    else:
        s = r["sent"]
        print(f"sent {s.get('sent', 0):,} fuzzed datagrams in {s.get('seconds', 0):.1f} s "
              f"({s.get('sent', 0) / max(s.get('seconds', 1e-9), 1e-9):,.0f}/s): "
              + ", ".join(f"{k} {v:,}" for k, v in s.get("by_family", {}).items()))
        print(f"hover deviation up to {r['max_deviation_m']:.3f} m; longest telemetry gap "
              f"{r['max_telemetry_gap_s']:.3f} s; stalls {r['stalls']}; parameter reads answered "
              f"{r['param_answers']}/{r['param_reads']} (longest wait {r['longest_param_wait_s']:.3f} s); "
              f"armed throughout: {r['armed_throughout']}; processes alive at the end: {r['alive']}; "
              f"autopilot memory {r['rss_start_mb'] or 0:.1f} -> {r['rss_end_mb'] or 0:.1f} MB")
        v = r["vehicle"] or {}
        print("the vehicle's counts: " + ", ".join(f"{k} {n:,}" for k, n in v.items() if n))
        print(f"the autopilot's outcome: {r['vehicle_outcome']}; controller faults {r['vehicle_faults']}; "
              f"parameters the fuzz changed: {r['params_changed_by_fuzz'] or 'none'}; tandem sitl exit {r['sitl_exit']}")
    ok = (r["stalls"] == 0 and not r["params_changed_by_fuzz"] and all(r["alive"].values()) and r["armed_throughout"] and r["max_deviation_m"] < 0.5
          and not (r["vehicle"] or {}).get("handler_errors"))
    print("target (0 crashes, 0 stalls, hover within 0.5 m, no handler error): " + ("met" if ok else "MISSED"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
