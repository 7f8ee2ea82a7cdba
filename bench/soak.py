"""A soak: an hour of simulated flight of repeated missions, with wind and injected faults.

    python bench/soak.py [--sim-hours H] [--seed S] [--wind I] [--faults A,B] [--out DIR] [--json]

Starts ``tandem-sim`` and ``tandem-autopilot`` in lockstep as fast as they go, with a relay
between them (a process of its own, loopback) that times every tick and can take the GPS away or
lose frames, and a ground station (the tandem pytest plugin's ``GroundStation``, its waits in
simulated time) on the autopilot's MAVLink port. The scenario is ``ground`` with wind (``--wind``,
default 1) and a plant change every 450 s of simulated time (the payload, alternately 1 and 2 kg,
and the thrust coefficient, alternately 0.9 and 1.0). Until ``--sim-hours`` (1) of simulated time
have passed it flies, in turn:

- a mission (seeded: take-off, three waypoints up to 20 m out and 3-10 m up, land back at home),
  uploaded, flown to completion and disarmed;
- a hover at 5 m with one fault, in turn: GPS lost for 6 s (the vehicle holds on the IMU and
  the barometer, then takes the fixes back), the ground station silent for 5 s of wall time
  (``COM_GCSL_ACT`` 1: hold, then "regained"), 20 % of the simulator link's datagrams lost each
  way for 3 s (lockstep resends), a burst of 5,000 valid and fuzzed ground-station datagrams
  (bench/fuzz.py's), and a landing.

Printed: the simulated and wall time, missions flown, faults survived (the vehicle still flying,
armed, within 2 m of where it was, after each), the resident memory of both processes when the
first mission starts and at the end (target: growth under 10 %), the tick latency percentiles
(wall time from a frame leaving the relay for the autopilot to its reply coming back: the
autopilot's tick and two loopback hops), the longest wait for a frame (a stall: over 1 s), and
whether the simulator saw a crash. A fault whose signs do not come (no "GPS lost", say) is
counted as a failure of that fault, and the soak goes on. Any other wait that runs out or a refused
command (the vehicle did not land, would not arm) stops the soak there, with what was flown so far; a refused arming is
first tried again for 5 s of simulated time (as a user's script would), and every refusal is
printed with its reason. ``--faults`` picks the faults injected in turn.
"""
from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import math
import os
import random
import selectors
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
MSG_HIL_ACTUATOR_CONTROLS, MSG_HIL_SENSOR, MSG_HIL_GPS = 93, 107, 113


# -- the relay (its own process: ``--relay SIM_PORT``) ---------------------------------------------

def relay_main(sim_port: int) -> int:
    """autopilot <-> this <-> simulator. Commands on stdin: ``gps_off S`` (no HIL_GPS for S
    simulated seconds), ``loss P S`` (lose P of the datagrams each way for S wall seconds), each
    answered with a JSON line once taken, ``report`` (a JSON line: latency histogram, longest frame
    gap, counts)."""
    from tandem_common.mavlink import frame_spans, leading_u64
    sim = ("127.0.0.1", sim_port)
    down = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)      # the autopilot writes here
    down.bind(("127.0.0.1", 0))
    up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)        # to the simulator
    up.bind(("127.0.0.1", 0))
    for s in (down, up):
        s.setblocking(False)
    print(down.getsockname()[1], flush=True)
    rng = random.Random(7)
    state = {"gps_off_until_us": -1, "loss": 0.0, "loss_until": 0.0, "t_us": 0}
    sent_at: dict[int, float] = {}
    hist = [0] * 2000                  # latency in 50 us bins up to 100 ms, the last bin beyond
    counts = {"frames": 0, "replies": 0, "gps_dropped": 0, "lost": 0}
    longest_gap = [0.0]
    last_frame = [None]
    lock = threading.Lock()

    def commands():
        for line in sys.stdin:
            words = line.split()
            with lock:
                if words[:1] == ["gps_off"]:
                    state["gps_off_until_us"] = state["t_us"] + int(float(words[1]) * 1e6)
                    print(json.dumps({"ok": "gps_off", "t_us": state["t_us"]}), flush=True)
                elif words[:1] == ["loss"]:
                    state["loss"], state["loss_until"] = float(words[1]), time.monotonic() + float(words[2])
                    print(json.dumps({"ok": "loss", "t_us": state["t_us"]}), flush=True)
                elif words[:1] == ["report"]:
                    print(json.dumps({"hist_50us": hist, "longest_frame_gap_s": longest_gap[0], **counts}), flush=True)
        os._exit(0)

    threading.Thread(target=commands, daemon=True).start()
    client = None
    sel = selectors.DefaultSelector()
    sel.register(down, selectors.EVENT_READ, "up")
    sel.register(up, selectors.EVENT_READ, "down")
    while True:
        for key, _ in sel.select(0.5):
            try:
                data, addr = key.fileobj.recvfrom(65535)
            except (BlockingIOError, ConnectionRefusedError, OSError):
                continue
            now = time.monotonic()
            with lock:
                lossy = state["loss"] > 0 and now < state["loss_until"]
                if lossy and rng.random() < state["loss"]:
                    counts["lost"] += 1
                    continue
                if key.data == "up":
                    client = addr
                    for start, end, mid in frame_spans(data):
                        if mid == MSG_HIL_ACTUATOR_CONTROLS:
                            t0 = sent_at.pop(leading_u64(data, start), None)
                            if t0 is not None:
                                hist[min(int((now - t0) / 50e-6), len(hist) - 1)] += 1
                                counts["replies"] += 1
                    up.sendto(data, sim)
                    continue
                if client is None:
                    continue
                out = data
                for start, end, mid in list(frame_spans(data)):
                    if mid == MSG_HIL_SENSOR:
                        t_us = leading_u64(data, start)
                        state["t_us"] = t_us
                        sent_at[t_us] = now
                        if len(sent_at) > 1000:
                            sent_at.clear()
                        counts["frames"] += 1
                        if last_frame[0] is not None:
                            longest_gap[0] = max(longest_gap[0], now - last_frame[0])
                        last_frame[0] = now
                    elif mid == MSG_HIL_GPS and state["t_us"] < state["gps_off_until_us"]:
                        out = out.replace(data[start:end], b"", 1)
                        counts["gps_dropped"] += 1
            down.sendto(out, client)


class RelayProcess:
    def __init__(self, sim_port: int):
        self.p = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--relay", str(sim_port)],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=HERE)
        self.port = int(self.p.stdout.readline())

    def say(self, line: str) -> None:
        self.p.stdin.write(line + "\n")
        self.p.stdin.flush()

    def do(self, line: str) -> dict:
        """A fault command (``gps_off``, ``loss``), once the relay has taken it: its answer (the
        frames' time then). Waiting for it keeps a busy relay thread from starting the outage after
        the ground station has begun to wait for its signs (at 12x real time, 0.8 s late was 10 s
        of simulated time: the soak's wait ran out before the GPS went)."""
        self.say(line)
        return json.loads(self.p.stdout.readline())

    def report(self) -> dict:
        self.say("report")
        return json.loads(self.p.stdout.readline())

    def close(self) -> None:
        try:
            self.p.stdin.close()
        except OSError:
            pass
        try:
            self.p.wait(5)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait()


def percentiles(hist: list[int], ps=(50, 90, 99, 99.9, 100)) -> dict:
    total = sum(hist)
    out = {}
    for p in ps:
        want, acc = total * p / 100.0, 0
        for i, n in enumerate(hist):
            acc += n
            if acc >= want and n:
                out[p] = (i + 1) * 50e-6 if i < len(hist) - 1 else math.inf
                break
    return out


def rss_mb(pid: int) -> float | None:
    """A process's resident memory (bench/flood.py reads it)."""
    return _fuzz_module()._flood_module().rss_mb(pid)


# -- the flight -------------------------------------------------------------------------------------

SCENARIO = """[scenario]
extends = "ground"
name = "soak"
description = "ground with wind and a plant change every 450 s (bench/soak.py)"
duration_s = 0.0

[wind]
intensity = {wind}

{changes}
"""


def _scenario(path: Path, hours: float, wind: float) -> None:
    changes = []
    for k in range(1, int(hours * 3600 / 450) + 2):
        m_p, c_t = (1.0, 0.9) if k % 2 else (2.0, 1.0)
        changes.append(f"[[plant_change]]\nt_s = {450.0 * k}\nm_p_kg = {m_p}\nc_t = {c_t}\n")
    path.write_text(SCENARIO.format(wind=wind, changes="\n".join(changes)))


@functools.lru_cache(maxsize=None)           # loaded once
def _fuzz_module():
    spec = importlib.util.spec_from_file_location("fuzzgen", HERE / "bench" / "fuzz.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _read_for(v, wall_s: float) -> None:
    """Read telemetry for ``wall_s`` of wall time (the ground station's heartbeat goes on if on)."""
    end = time.monotonic() + wall_s
    while time.monotonic() < end:
        v.client.recv(["LOCAL_POSITION_NED", "HEARTBEAT"], min(0.2, max(0.01, end - time.monotonic())))


FAULTS = ("gps_loss", "gcs_loss", "hil_loss", "fuzz_burst")
ARM_RETRY_S = 5.0      # a refused arming is tried again for this long (simulated time) before the soak stops


def _arm(v, result: dict, say, retry_s: float = ARM_RETRY_S) -> None:
    """Arm as a user's script would: a refusal is tried again every 0.5 s of simulated time for
    ``retry_s``; each refusal is counted and its reason kept (``arm_refusals``), and one that lasts
    raises (the soak stops there and says why)."""
    from gcs_tools.pytest_plugin import TandemError
    t0 = v.seen.t_s or 0.0
    while True:
        res, words = v.arm(check=False)
        if res == 0:
            return
        refusals = result.setdefault("arm_refusals", [])
        refusals.append(f"at sim time {v.seen.t_s:.1f} s: {words}")
        if (v.seen.t_s or 0.0) - t0 >= retry_s:
            raise TandemError(f"arm: refused for {retry_s:g} s of simulated time: {words} "
                              f"(last seen at {v.seen.describe()})")
        say(f"soak: arming refused at sim time {v.seen.t_s:.1f} s ({words}); trying again")
        v.wait_sim_s(0.5)


def _inject(v, relay, fault: str, k: int, fz) -> None:
    """One fault, and its signs awaited (a ``TandemError`` when one does not come)."""
    if fault == "gps_loss":
        relay.do("gps_off 6")
        v.wait_text("GPS lost", timeout_s=10)
        v.wait_text("GPS regained", timeout_s=30)
    elif fault == "gcs_loss":
        v.gcs_heartbeat = False
        v.wait_text("ground station lost", timeout_s=600, wall_timeout_s=30)
        _read_for(v, 2.0)                    # silent 5 s in all: COM_GCS_TO 3 s, then 2 s more
        v.gcs_heartbeat = True
        v.wait_text("ground station regained", timeout_s=600, wall_timeout_s=30)
    elif fault == "hil_loss":
        relay.do("loss 0.2 3")
        _read_for(v, 3.0)
        v.wait_sim_s(1.0)
    else:
        gen = fz.Packets(seed=k)
        h, p = v.client.address.rsplit(":", 1)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        for _ in range(5000):
            try:
                s.sendto(gen.next() or b"\0", (h, int(p)))
            except OSError:
                pass
        s.close()
        v.wait_sim_s(2.0)


def run(sim_hours: float = 1.0, seed: int = 0, wind: float = 1.0, out: str | None = None, say=print,
        faults: tuple = FAULTS) -> dict:
    from gcs_tools.client import Vehicle, local_port, open_connection
    from gcs_tools.pytest_plugin import GroundStation, TandemError
    out = Path(out or tempfile.mkdtemp(prefix="soak-"))
    out.mkdir(parents=True, exist_ok=True)
    scen = out / "soak.toml"
    _scenario(scen, sim_hours, wind)
    sim = subprocess.Popen([sys.executable, "-m", "simulator.app", "--scenario", str(scen), "--seed", str(seed),
                            "--port", "0", "--json", "--log", str(out / "sim.mcap"), "--log-rate-hz", "10",
                            "--timeout-s", "60"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=HERE)
    line = sim.stdout.readline()
    if "listening on udp" not in line:
        raise RuntimeError(f"the simulator did not start: {line}{sim.stderr.read()}")
    relay = RelayProcess(int(line.split()[4].rsplit(":", 1)[1]))
    conn = open_connection("udpin:127.0.0.1:0")
    ap = subprocess.Popen([sys.executable, "-m", "autopilot.app", "--sim", f"127.0.0.1:{relay.port}", "--scenario",
                           str(scen), "--seed", str(seed), "--gcs", f"127.0.0.1:{local_port(conn)}", "--json",
                           "--log", str(out / "autopilot.mcap"), "--log-rate-hz", "10"],
                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=HERE)
    fz = _fuzz_module()
    rng = random.Random(seed)
    end_s = sim_hours * 3600.0
    result = {"missions": 0, "faults": {}, "failures": []}
    wall0 = time.monotonic()
    v = None
    try:
        v = GroundStation(Vehicle(conn=conn, timeout_s=60.0, gcs_heartbeat=True))
        v.stream_state()
        v.param_set("COM_DISARM_PRFLT", -1.0)       # lockstep max: no pre-flight auto-disarm
        v.param_set("COM_GCSL_ACT", 1.0)            # ground station lost: hold
        v.param_set("MAV_GCS_ENFORCE", 1.0)         # the fuzz bursts come from other system ids too
        rss0 = None
        k = 0
        while (v.seen.t_s or 0.0) < end_s:
            # a mission
            pts = [(rng.uniform(-20, 20), rng.uniform(3, 10)) for _ in range(3)]
            items = [{"command": "takeoff", "z_m": 5.0}] + \
                [{"command": "waypoint", "x_m": round(x, 2), "z_m": round(z, 2)} for x, z in pts] + \
                [{"command": "waypoint", "x_m": 0.0, "z_m": 5.0}, {"command": "land", "x_m": 0.0}]
            v.upload_mission(items)
            _arm(v, result, say)
            if rss0 is None:
                rss0 = {"simulator": rss_mb(sim.pid), "autopilot": rss_mb(ap.pid)}
                result["rss_start_mb"] = rss0
                say(f"soak: first mission at sim time {v.seen.t_s:.0f} s; memory {rss0}")
            v.start_mission()
            v.wait_mission_complete(timeout_s=400, disarmed=True)
            result["missions"] += 1
            if result["missions"] == 1:              # warm: the planner, the imports, the first caches
                result["rss_warm_mb"] = {"simulator": rss_mb(sim.pid), "autopilot": rss_mb(ap.pid)}
            # a hover with a fault
            fault = faults[k % len(faults)]
            k += 1
            _arm(v, result, say)
            v.takeoff(5.0)
            v.wait_altitude(5.0, tol_m=0.3, timeout_s=60)
            v.wait_sim_s(3.0)
            here = (v.seen.north_m, v.seen.alt_m)
            t_fault = v.seen.t_s
            gps_dropped0 = relay.report()["gps_dropped"] if fault == "gps_loss" else None
            signs = True
            try:
                _inject(v, relay, fault, k, fz)
            except TandemError as e:     # the fault's signs did not come: a failure of this fault, and go on
                why = str(e).splitlines()[0]
                if gps_dropped0 is not None:
                    why += f" (the relay dropped {relay.report()['gps_dropped'] - gps_dropped0} GPS messages)"
                result["failures"].append(f"{fault} at sim time {t_fault:.0f} s: {why}")
                say(f"soak: {fault} at sim time {t_fault:.0f} s: {why}")
                signs = False
            v.wait_sim_s(2.0)
            s = v.seen
            dev = math.hypot(s.north_m - here[0], s.alt_m - here[1])
            ok = signs and s.armed and s.landed_state == "IN_AIR" and dev < 2.0 and sim.poll() is None and ap.poll() is None
            got = result["faults"].setdefault(fault, {"injected": 0, "survived": 0, "max_deviation_m": 0.0})
            got["injected"] += 1
            got["survived"] += int(ok)
            got["max_deviation_m"] = max(got["max_deviation_m"], round(dev, 3))
            if not ok and signs:
                result["failures"].append(f"{fault} at sim time {t_fault:.0f} s: {s.describe()}, {dev:.2f} m off")
            v.land()
            v.wait_disarmed(timeout_s=120)
            result.setdefault("rss_track", []).append((round(v.seen.t_s), rss_mb(sim.pid), rss_mb(ap.pid)))
            if result["missions"] % 5 == 0:
                say(f"soak: sim time {v.seen.t_s:.0f} s, wall {time.monotonic() - wall0:.0f} s, "
                    f"{result['missions']} missions, memory simulator {rss_mb(sim.pid):.1f} MB, "
                    f"autopilot {rss_mb(ap.pid):.1f} MB")
        result["rss_end_mb"] = {"simulator": rss_mb(sim.pid), "autopilot": rss_mb(ap.pid)}
        result["sim_time_s"] = v.seen.t_s
    except TandemError as e:
        result["failures"].append(f"stopped: {e}")
        result["sim_time_s"] = v.seen.t_s if v is not None else None
        result["rss_end_mb"] = {"simulator": rss_mb(sim.pid), "autopilot": rss_mb(ap.pid)}
    finally:
        result["wall_time_s"] = time.monotonic() - wall0
        try:
            rep = relay.report()
            result["tick_latency_s"] = percentiles(rep["hist_50us"])
            result["longest_frame_gap_s"] = rep["longest_frame_gap_s"]
            result["relay"] = {k2: rep[k2] for k2 in ("frames", "replies", "gps_dropped", "lost")}
        except (OSError, ValueError):
            pass
        if v is not None:
            v.close()
        for p in (ap, sim):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        summaries = {}
        for name, p in (("autopilot", ap), ("simulator", sim)):
            try:
                o, _ = p.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()
                o, _ = p.communicate()
            lines = [ln for ln in (o or "").splitlines() if ln.startswith("{")]
            summaries[name] = json.loads(lines[-1]) if lines else None
            result[f"{name}_exit"] = p.returncode
        relay.close()
    sim_s = summaries.get("simulator") or {}
    ap_s = summaries.get("autopilot") or {}
    result["crashed"] = sim_s.get("crashed")
    result["controller_faults"] = ap_s.get("faults")
    result["frames"] = sim_s.get("frames")
    result["out"] = str(out)
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sim-hours", type=float, default=1.0, help="simulated hours to fly (default 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--wind", type=float, default=1.0, help="wind.intensity (default 1)")
    ap.add_argument("--faults", default=",".join(FAULTS), help=f"the faults injected in turn (default {','.join(FAULTS)})")
    ap.add_argument("--out", default=None, help="folder for the logs (default: a temporary one)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--relay", type=int, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.relay is not None:
        return relay_main(a.relay)
    faults = tuple(f for f in a.faults.split(",") if f)
    if not faults or not set(faults) <= set(FAULTS):
        ap.error(f"--faults {a.faults}: each one of {', '.join(FAULTS)}")
    # SIGTERM (a CI job's timeout, say) unwinds as Ctrl-C does: run()'s cleanup stops both programs and the relay
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    r = run(a.sim_hours, a.seed, a.wind, a.out, faults=faults)
    r["load_average"] = os.getloadavg()
    if a.json:
        print(json.dumps(r, default=str))
    else:
        lat = r.get("tick_latency_s", {})
        print(f"simulated {r.get('sim_time_s') or 0:.0f} s in {r['wall_time_s']:.0f} s of wall time; "
              f"{r['missions']} missions flown; faults " +
              ", ".join(f"{k} {f['survived']}/{f['injected']} survived (max {f['max_deviation_m']:.2f} m off)"
                        for k, f in r["faults"].items()))
        m0, mw, m1 = r.get("rss_start_mb") or {}, r.get("rss_warm_mb") or {}, r.get("rss_end_mb") or {}
        for name in ("simulator", "autopilot"):
            if m0.get(name) and m1.get(name) and mw.get(name):
                print(f"memory {name}: {m0[name]:.1f} MB before the first mission, {mw[name]:.1f} MB after it, "
                      f"{m1[name]:.1f} MB at the end ({100 * (m1[name] / mw[name] - 1):+.1f} % from after the first "
                      f"mission, {100 * (m1[name] / m0[name] - 1):+.1f} % from before it)")
        print("tick latency (frame out to reply back, wall): " +
              ", ".join(f"p{k:g} {1e3 * v:.2f} ms" for k, v in lat.items()) +
              f"; longest wait for a frame {r.get('longest_frame_gap_s', 0):.3f} s; relay {r.get('relay')}")
        print(f"machine load average at the end (1, 5, 15 min): {', '.join(f'{x:.1f}' for x in r['load_average'])}")
        print(f"memory track (sim time s, simulator MB, autopilot MB): {r.get('rss_track')}")
        print(f"crashed: {r['crashed']}; controller faults {r['controller_faults']}; exits: autopilot "
              f"{r.get('autopilot_exit')}, simulator {r.get('simulator_exit')}; logs in {r['out']}")
        for a_ in r.get("arm_refusals", []):
            print("arming refused (tried again): " + a_)
        for f in r["failures"]:
            print("FAILED: " + f)
    m0, m1 = r.get("rss_warm_mb") or {}, r.get("rss_end_mb") or {}
    growth_ok = all(m0.get(n) and m1.get(n) and m1[n] < 1.10 * m0[n] for n in ("simulator", "autopilot"))
    ok = (not r["failures"] and not r["crashed"] and growth_ok and r.get("longest_frame_gap_s", 9) < 1.0
          and (r.get("sim_time_s") or 0) >= a.sim_hours * 3600 * 0.99)
    print("target (memory growth < 10 % after the first mission, no stall, no crash, every fault survived): " + ("met" if ok else "MISSED"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
