"""``tandem sitl``: simulator and autopilot kept running for any ground station.

Like ``sim_vehicle.py`` or ``make px4_sitl``: it starts both programs, prints one line when the
vehicle is ready to arm, with the address to connect to, and stops both cleanly on Ctrl-C or
SIGTERM.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from .fly import run_dir, stop_processes


def _upload_scenario_lists(scenario: str, vehicle_addr: str) -> str:
    """The scenario's fence, rally points and mission, uploaded as a ground station would (the
    vehicle answers whoever talks to it); what was uploaded, in words. Raises FlyError."""
    from simulator import scenario as scn

    from .client import ClientError, Vehicle, mission_upload
    from .fly import FlyError, LIST_NAMES
    from .missionfile import FENCE, MISSION, RALLY
    from .scenario_plan import ScenarioPlanError, from_scenario
    try:
        plan = from_scenario(scn.load(scenario))
    except (scn.ScenarioError, ScenarioPlanError) as e:
        raise FlyError(str(e)) from None
    if not any(plan.lists.values()):
        return ""
    host, _, port = vehicle_addr.rpartition(":")
    try:
        v = Vehicle(f"udpout:{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{port}", timeout_s=10.0)
    except ClientError as e:
        raise FlyError(f"uploading the scenario's lists: {e}") from None
    done = []
    try:
        for kind in (FENCE, RALLY, MISSION):
            items = plan.lists[kind]
            if items:
                result, words = mission_upload(v, items, kind, timeout_s=20.0)
                if result != 0:
                    raise FlyError(f"the vehicle refused the scenario's {LIST_NAMES[kind]}: {words}")
                done.append(f"{LIST_NAMES[kind]} of {len(items)}")
    except ClientError as e:
        raise FlyError(f"uploading the scenario's lists: {e}") from None
    finally:
        v.close()
    return ", ".join(done)


def sitl(scenario: str = "ground", speed: float | None = 1.0, gcs: str = "127.0.0.1:14550", seed: int = 0,
         out: str | None = None, log_rate_hz: float = 50.0, ready_timeout_s: float = 60.0,
         upload: bool = True) -> int:
    """``upload``: once ready, upload the scenario's [fence], [rally] and [mission] (its obstacles
    and plan; the mission waits for a ground station to start it)."""
    d = run_dir(out, scenario, "sitl", seed)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    mode = ["--lockstep"] if speed is None else ["--realtime", "--speed", str(speed)]
    sim = subprocess.Popen([sys.executable, "-m", "simulator.app", "--scenario", scenario, "--seed", str(seed),
                            "--port", "0", "--duration-s", "0", "--log", str(d / "sim.mcap"),
                            "--log-rate-hz", str(log_rate_hz), *mode], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, env=env)
    line = sim.stdout.readline()
    if "listening on udp" not in line:
        sim.wait(10)
        print(f"tandem sitl: the simulator did not start: {(line + sim.stderr.read()).strip()}", file=sys.stderr)
        return 1
    port = int(line.split()[4].rsplit(":", 1)[1])
    ap = subprocess.Popen([sys.executable, "-m", "autopilot.app", "--sim", f"127.0.0.1:{port}", "--scenario", scenario,
                           "--seed", str(seed), "--gcs", gcs, "--log", str(d / "autopilot.mcap"),
                           "--log-rate-hz", str(log_rate_hz)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True, env=env)
    ready = threading.Event()
    link_line: list[str] = []

    def follow(stream, tag):
        for text in stream:
            if "ground-station link on udp" in text:
                link_line.append(text.strip())
            if "ready to arm" in text:
                ready.set()
            if "error" in text.lower():
                print(f"{tag}: {text.rstrip()}", file=sys.stderr, flush=True)

    threading.Thread(target=follow, args=(ap.stderr, "tandem-autopilot"), daemon=True).start()
    threading.Thread(target=follow, args=(sim.stderr, "tandem-sim"), daemon=True).start()
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    code = 0
    try:
        end = time.monotonic() + ready_timeout_s
        while not ready.is_set() and not stop.is_set() and time.monotonic() < end:
            if sim.poll() is not None or ap.poll() is not None:
                break
            time.sleep(0.05)
        if ready.is_set():
            vehicle = link_line[0].split("on udp ", 1)[1].split(",")[0] if link_line else "?"
            uploaded = ""
            if upload and link_line:
                from .fly import FlyError
                try:
                    uploaded = _upload_scenario_lists(scenario, vehicle)
                except FlyError as e:
                    print(f"tandem sitl: {e}", file=sys.stderr, flush=True)
                    code = 1
                    stop.set()
            if not stop.is_set():
                print(f"tandem sitl: ready: the vehicle sends to udp {gcs} (connect with udpin:0.0.0.0:{gcs.rsplit(':', 1)[1]}) "
                      f"and answers on udp {vehicle}; {f'uploaded the scenario {uploaded}; ' if uploaded else ''}"
                      f"logs in {d}", flush=True)
            while not stop.is_set() and sim.poll() is None and ap.poll() is None:
                time.sleep(0.1)
        elif not stop.is_set():
            print("tandem sitl: the vehicle did not become ready", file=sys.stderr)
            code = 1
        if (sim.poll() is not None or ap.poll() is not None) and not stop.is_set():
            print(f"tandem sitl: a process ended (simulator {sim.poll()}, autopilot {ap.poll()})", file=sys.stderr)
            code = 1
    finally:
        stop_processes(ap, sim)
        for s, h in old.items():
            signal.signal(s, h)
    print(f"tandem sitl: stopped; logs in {Path(d)}", flush=True)
    return code
