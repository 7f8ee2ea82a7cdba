"""``tandem sitl``: simulator and autopilot kept running for any ground station.

Like ``sim_vehicle.py`` or ``make px4_sitl``: it starts both programs, prints one line when the
vehicle is ready to arm, with the address to connect to, then a status line every few seconds while
the vehicle is armed and at each change of mode (simulated time, mode, armed, altitude), and stops
both cleanly on Ctrl-C or SIGTERM.

Several vehicles side by side: ``--instance N`` shifts every port and the system id, as PX4 SITL
instances do:

    ====================================  ===========  ==============================
    what                                  instance N   instance 0
    ====================================  ===========  ==============================
    GCS port (the vehicle sends there)    14550 + N    14550: ``udpin:0.0.0.0:14550``
    vehicle's MAVLink port (it listens)   18570 + N    18570: ``udpout:127.0.0.1:18570``
    simulator port (autopilot <-> sim)    4560 + N     4560
    MAV_SYS_ID                            1 + N        1
    ====================================  ===========  ==============================

The vehicle's MAVLink port binds 127.0.0.1 (this machine only) unless ``--gcs-bind ADDR`` opens
it up (``0.0.0.0``: every interface); ``--signing-key FILE`` turns MAVLink 2 signing on
(docs/security.md).

``--gcs``, ``--vehicle-port`` and ``--sim-port`` override one port each (0: any free port). A port
the vehicle or simulator would bind that another process holds is found before anything starts:
the error names it and the way out, and the exit code is 2 (a usage error).
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from tandem_common.children import child_env
from tandem_common.signing import with_hil_key

from .fly import mark_failed, run_dir, stop_processes
from .logs import recover

GCS_PORT, VEHICLE_PORT, SIM_PORT = 14550, 18570, 4560
EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
STATUS_EVERY_S = 3.0


def instance_ports(instance: int) -> dict:
    """The ports and system id of SITL instance N (see the module's docstring)."""
    return {"gcs_port": GCS_PORT + instance, "vehicle_port": VEHICLE_PORT + instance,
            "sim_port": SIM_PORT + instance, "sysid": 1 + instance}


def port_in_use(host: str, port: int) -> bool:
    """True when a UDP socket cannot bind ``host:port`` (another process holds it)."""
    if port == 0:
        return False
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return True
    return False


def status_line(t_s: float | None, mode: str, armed: bool, alt_m: float | None) -> str:
    """The periodic line of a flight, as sim_vehicle.py prints one."""
    t = f"t {t_s:7.1f} s" if t_s is not None else "t       ? s"
    alt = f"alt {alt_m:6.2f} m" if alt_m is not None else "alt      ? m"
    return f"tandem sitl: {t}  {mode:<8} {'armed' if armed else 'disarmed':<8} {alt}"


def _connect(vehicle_addr: str, sysid: int, key: bytes | None = None):
    """A connection to the vehicle's MAVLink port (not a ground station: it sends no GCS heartbeat)."""
    from .client import Vehicle
    host, _, port = vehicle_addr.rpartition(":")
    return Vehicle(f"udpout:{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{port}", timeout_s=10.0, sysid=sysid,
                   signing_key=key)


def _upload_scenario_lists(scenario: str, v) -> str:
    """The scenario's fence, rally points and mission, uploaded as a ground station would (the
    vehicle answers whoever talks to it); what was uploaded, in words. Raises FlyError."""
    from simulator import scenario as scn

    from .client import ClientError, mission_upload
    from .fly import FlyError, LIST_NAMES
    from .missionfile import FENCE, MISSION, RALLY
    from .scenario_plan import ScenarioPlanError, from_scenario
    try:
        plan = from_scenario(scn.load(scenario))
    except (scn.ScenarioError, ScenarioPlanError) as e:
        raise FlyError(str(e)) from None
    if not any(plan.lists.values()):
        return ""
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
    return ", ".join(done)


def sitl(scenario: str = "ground", speed: float | None = 1.0, gcs: str | None = None, seed: int = 0,
         out: str | None = None, log_rate_hz: float = 50.0, ready_timeout_s: float = 60.0,
         upload: bool = True, instance: int = 0, sim_port: int | None = None, vehicle_port: int | None = None,
         status_every_s: float = STATUS_EVERY_S, gcs_bind: str = "127.0.0.1",
         signing_key: str | None = None) -> int:
    """``upload``: once ready, upload the scenario's [fence], [rally] and [mission] (its obstacles
    and plan; the mission waits for a ground station to start it). ``instance``: the ports and
    system id of the module's table; ``gcs``, ``sim_port``, ``vehicle_port`` override them
    (a port 0: any free one). ``gcs_bind``: the address the vehicle's MAVLink port binds (loopback
    unless opened up, e.g. 0.0.0.0). ``signing_key``: a key file; the vehicle signs and checks with it,
    and so does this program's own connection. Returns 0, 1 (a process failed) or 2 (a usage error:
    a held port, a bad key file)."""
    ports = instance_ports(instance)
    if not 1 <= ports["sysid"] <= 250:
        print(f"tandem sitl: --instance {instance}: must be 0 to 249 (MAV_SYS_ID 1 + N, at most 250)", file=sys.stderr)
        return EXIT_USAGE
    gcs = gcs or f"127.0.0.1:{ports['gcs_port']}"
    key = None
    if signing_key:
        from .client import ClientError, load_signing_key
        try:
            key = load_signing_key(signing_key)
        except ClientError as e:
            print(f"tandem sitl: {e}", file=sys.stderr)
            return EXIT_USAGE
    sim_port = ports["sim_port"] if sim_port is None else sim_port
    vehicle_port = ports["vehicle_port"] if vehicle_port is None else vehicle_port
    for what, host, port, option in (("simulator", "127.0.0.1", sim_port, "--sim-port"),
                                     ("vehicle's MAVLink", gcs_bind, vehicle_port, "--vehicle-port")):
        if port_in_use(host, port):
            print(f"tandem sitl: UDP port {port} ({what} port of instance {instance}) is in use by another process: "
                  f"stop that process (another tandem sitl?), or run this one as another instance "
                  f"(--instance {instance + 1}: every port + 1), or give {option} 0 for any free port", file=sys.stderr)
            return EXIT_USAGE
    d = run_dir(out, scenario, "sitl", seed)
    env = with_hil_key(child_env(dict(os.environ, PYTHONUNBUFFERED="1")))   # the children exit with this
    # process, and the simulator takes as its peer only the autopilot holding this session key
    mode = ["--lockstep"] if speed is None else ["--realtime", "--speed", str(speed)]
    sim = subprocess.Popen([sys.executable, "-m", "simulator.app", "--scenario", scenario, "--seed", str(seed),
                            "--port", str(sim_port), "--duration-s", "0", "--log", str(d / "sim.mcap"),
                            "--log-rate-hz", str(log_rate_hz), *mode], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, env=env)
    line = sim.stdout.readline()
    if "listening on udp" not in line:
        sim.wait(10)
        why = f"the simulator did not start: {(line + sim.stderr.read()).strip()}"
        print(f"tandem sitl: {why}", file=sys.stderr)
        mark_failed(d, why)
        return EXIT_USAGE if sim.returncode == EXIT_USAGE else EXIT_FAILED     # 2: a bad scenario
    port = int(line.split()[4].rsplit(":", 1)[1])
    ap = subprocess.Popen([sys.executable, "-m", "autopilot.app", "--sim", f"127.0.0.1:{port}", "--scenario", scenario,
                           "--seed", str(seed), "--gcs", gcs, "--gcs-bind", f"{gcs_bind}:{vehicle_port}",
                           "--param", f"MAV_SYS_ID={ports['sysid']}", "--log", str(d / "autopilot.mcap"),
                           "--log-rate-hz", str(log_rate_hz),
                           *(["--signing-key", signing_key] if signing_key else [])], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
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
    code = EXIT_OK
    failures: list[str] = []
    v = None
    try:
        end = time.monotonic() + ready_timeout_s
        while not ready.is_set() and not stop.is_set() and time.monotonic() < end:
            if sim.poll() is not None or ap.poll() is not None:
                break
            time.sleep(0.05)
        if ready.is_set():
            vehicle = link_line[0].split("on udp ", 1)[1].split(",")[0] if link_line else "?"
            uploaded = ""
            if link_line:
                from .client import ClientError
                from .fly import FlyError
                try:
                    v = _connect(vehicle, ports["sysid"], key)
                    if upload:
                        uploaded = _upload_scenario_lists(scenario, v)
                except (FlyError, ClientError) as e:
                    failures.append(str(e))
                    print(f"tandem sitl: {e}", file=sys.stderr, flush=True)
                    code = EXIT_FAILED
                    stop.set()
            if not stop.is_set():
                print(f"tandem sitl: ready: vehicle system id {ports['sysid']} (instance {instance}) sends to udp {gcs} "
                      f"(connect with udpin:0.0.0.0:{gcs.rsplit(':', 1)[1]}) "
                      f"and answers on udp {vehicle}{' (signed)' if key else ''}; "
                      f"{f'uploaded the scenario {uploaded}; ' if uploaded else ''}"
                      f"logs in {d}", flush=True)
            _serve(v, stop, sim, ap, status_every_s)
        elif not stop.is_set():
            failures.append("the vehicle did not become ready")
            print("tandem sitl: the vehicle did not become ready", file=sys.stderr)
            code = EXIT_FAILED
        if (sim.poll() is not None or ap.poll() is not None) and not stop.is_set():
            failures.append(f"a process ended (simulator {sim.poll()}, autopilot {ap.poll()})")
            print(f"tandem sitl: {failures[-1]}", file=sys.stderr)
            code = EXIT_FAILED
    finally:
        if v is not None:
            v.close()
        stop_processes(ap, sim)
        for s, h in old.items():
            signal.signal(s, h)
        for proc, name in ((sim, "sim.mcap"), (ap, "autopilot.mcap")):   # killed: its log has no index
            log = Path(d) / name
            if proc.returncode is not None and proc.returncode < 0 and log.exists():
                got = recover(str(log))
                print(f"tandem sitl: {name} recovered (the process was killed): up to t = "
                      f"{got['last_time_s'] or 0.0:.1f} s", file=sys.stderr, flush=True)
    if code != EXIT_OK:
        mark_failed(d, "; ".join(failures) or "tandem sitl failed")
    print(f"tandem sitl: stopped; logs in {Path(d)}", flush=True)
    return code


def _serve(v, stop, sim, ap, status_every_s: float) -> None:
    """Until stopped or a process ends: a status line every ``status_every_s`` while armed, at each
    change of mode, and as the vehicle disarms, from the vehicle's telemetry."""
    from .client import ClientError, mode_name
    hb = lp = None
    was_armed = False
    last_mode = None
    next_s = 0.0
    while not stop.is_set() and sim.poll() is None and ap.poll() is None:
        if v is None:
            time.sleep(0.1)
            continue
        try:
            msg = v.recv(["HEARTBEAT", "LOCAL_POSITION_NED"], 0.1)
        except (ClientError, OSError):
            msg = None
        if msg is None:
            continue
        if msg.get_type() == "HEARTBEAT":
            hb = msg
        else:
            lp = msg
        v.texts.clear()
        if hb is None:
            continue
        armed = bool(hb.base_mode & 128)
        mode = mode_name(hb.custom_mode, armed)
        now = time.monotonic()
        if (armed and (now >= next_s or mode != last_mode)) or (was_armed and not armed):
            next_s = now + status_every_s
            print(status_line(lp.time_boot_ms / 1000 if lp else None, mode, armed, -lp.z if lp else None), flush=True)
        was_armed, last_mode = armed, mode
