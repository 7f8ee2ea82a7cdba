"""pytest plugin ``tandem``: SITL tests against the real simulator and autopilot processes.

Shipped with the package and registered through the ``pytest11`` entry point, so ``pytest``
finds it after ``pip install tandem`` (without the entry point: ``pytest -p gcs_tools.pytest_plugin``).

Fixtures:

- ``tandem_vehicle``: one vehicle for the test (scenario ``ground``, seed 0, lockstep as fast as
  it goes), as a connected ``GroundStation``. ``@pytest.mark.tandem(scenario=..., seed=...,
  params={...}, ...)`` on the test changes what it starts (the arguments of ``tandem_sitl``).
- ``tandem_sitl``: the factory, ``tandem_sitl(scenario="ground", seed=0, params=None,
  lockstep="max", speed=1.0, upload=True, connect=True, gcs_heartbeat=True, state_hz=50.0)``;
  call it more than once for several vehicles. ``tandem_sitl_module``: the same, shared by a module's tests.
  Under ``lockstep="max"`` the pre-flight auto-disarm is off (``COM_DISARM_PRFLT = -1``) unless
  ``params`` sets it: simulated time there outruns the test's commands.

Each vehicle is ``tandem sitl`` on ports of its own (the ground-station port is bound before the
processes start, the simulator's and the vehicle's are the free ports the system gives), so tests
in parallel (pytest-xdist) do not clash. Waits count SIMULATED time, the vehicle's
``time_boot_ms``, with a wall-time guard against a hang: a loaded machine makes them slower, not
wrong (the vehicle streams on the wall clock: see STATE and GRACE_WALL_S). A wait that runs out fails (``TandemError``, an ``AssertionError``) with what it expected,
what it last saw (value, mode, simulated time) and the run's log folder.

Teardown stops the processes (SIGTERM, then SIGKILL for their whole process group) and closes the
ports also when the test fails, a wait runs out, or the run is interrupted (Ctrl-C; SIGTERM is
turned into the same interruption when nothing else handles it). Should pytest itself be killed
(SIGKILL), Linux sends ``tandem sitl`` SIGTERM as its parent dies (``PR_SET_PDEATHSIG``; the
parent is the thread that started the vehicle: start vehicles from the test's own thread).

Logs: each vehicle writes ``sim.mcap``, ``autopilot.mcap`` and ``tandem-sitl.log`` into a folder of
its own, removed when its tests pass. A failed test names the folder in its report. It is in
pytest's temporary folder (pytest keeps the last few sessions); with ``--tandem-keep-logs`` it is
under ``--tandem-log-dir`` (default ``tandem-logs``) and stays.
"""
from __future__ import annotations

import atexit
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

LOCKSTEPS = ("max", "realtime")
READY_TIMEOUT_S = 120.0          # wall time for the two processes to start and the vehicle to be ready
STOP_TIMEOUT_S = 30.0            # wall time for tandem sitl to stop its processes before SIGKILL
LANDED_STATES = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}
MISSION_STATES = {0: "unknown", 1: "none", 2: "not started", 3: "active", 4: "paused", 5: "complete"}
MISSION_STATE_COMPLETE = 5
PREARM_CHECK = 0x10000000         # MAV_SYS_STATUS_PREARM_CHECK
# what every wait listens to (the state is updated from every message, whatever the wait reads)
TRACKED = ["HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "LOCAL_POSITION_NED", "ATTITUDE",
           "GLOBAL_POSITION_INT", "MISSION_CURRENT", "MISSION_ITEM_REACHED", "SYSTEM_TIME"]
# The vehicle streams telemetry on the wall clock (HEARTBEAT at 1 Hz ...), so at lockstep-max a
# second of it spans many simulated seconds. The ground station asks for the state it waits on at
# STATE_HZ (wall), and a wait whose simulated time has run out still reads until each of these
# (or the message it waits for) has come once more, for at most GRACE_WALL_S: it fails on the
# state at its deadline, not on a report from before it.
STATE = ["HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "LOCAL_POSITION_NED", "MISSION_CURRENT"]
STATE_HZ = 50.0
GRACE_WALL_S = 3.0

_FAILED = pytest.StashKey[bool]()   # a test (or a test of the module) failed: its vehicles' logs are kept
_ACTIVE: list["SitlRun"] = []     # the runs alive in this process (teardown, atexit, failure reports)


class TandemError(AssertionError):
    """A wait that ran out, a refused command, a vehicle that did not start: a test failure."""


def wall_guard_s(timeout_s: float) -> float:
    """The wall-time guard of a wait of ``timeout_s`` simulated seconds: generous (a loaded machine
    runs lockstep slower than real time), only there to end a hang."""
    return max(60.0, 10.0 * timeout_s)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# -- what the ground station has seen ---------------------------------------------------------

class Seen:
    """The vehicle's last reported state, updated from every message received."""

    def __init__(self):
        self.t_s: float | None = None          # simulated time (time_boot_ms)
        self.n_timed = 0                        # messages heard that carried it
        self.mode = "?"
        self.armed = False
        self.ready = False                     # SYS_STATUS: pre-arm checks pass
        self.north_m = self.east_m = self.alt_m = None
        self.vel_ned_mps: tuple | None = None
        self.landed_state = "?"
        self.mission_seq: int | None = None
        self.mission_total = 0
        self.mission_state = "?"
        self.reached: list[int] = []

    def see(self, msg) -> None:
        kind = msg.get_type()
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None:
            self.t_s = tb / 1000.0
            self.n_timed += 1
        if kind == "HEARTBEAT":
            from .client import mode_name
            self.armed = bool(msg.base_mode & 128)
            self.mode = mode_name(msg.custom_mode, self.armed)
        elif kind == "SYS_STATUS":
            self.ready = bool(msg.onboard_control_sensors_health & PREARM_CHECK)
        elif kind == "LOCAL_POSITION_NED":
            self.north_m, self.east_m, self.alt_m = msg.x, msg.y, -msg.z
            self.vel_ned_mps = (msg.vx, msg.vy, msg.vz)
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = LANDED_STATES.get(msg.landed_state, str(msg.landed_state))
        elif kind == "MISSION_CURRENT":
            self.mission_seq, self.mission_total = msg.seq, msg.total
            self.mission_state = MISSION_STATES.get(getattr(msg, "mission_state", 0), "?")
        elif kind == "MISSION_ITEM_REACHED":
            if msg.seq not in self.reached:
                self.reached.append(msg.seq)

    def describe(self) -> str:
        def f(v):
            return "?" if v is None else f"{v:.2f} m"
        t = "?" if self.t_s is None else f"{self.t_s:.1f} s"
        mission = ""
        if self.mission_total:
            mission = (f", mission item {self.mission_seq}/{self.mission_total} ({self.mission_state}), "
                       f"reached {self.reached}")
        return (f"sim time {t}: mode {self.mode}, {'armed' if self.armed else 'disarmed'}, "
                f"landed state {self.landed_state}, altitude {f(self.alt_m)}, north {f(self.north_m)}, "
                f"east {f(self.east_m)}{mission}")


# -- the processes of one vehicle -------------------------------------------------------------

def _term_with_parent() -> None:
    """In the child, before exec (Linux): SIGTERM when the process that started it dies, even by
    SIGKILL, so tandem sitl stops simulator and autopilot when pytest is killed outright."""
    if sys.platform.startswith("linux"):
        import ctypes
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)     # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass


class SitlRun:
    """``tandem sitl`` for one vehicle: started, watched, stopped (process group and ports)."""

    def __init__(self, scenario: str, seed: int, log_dir: Path, lockstep: str = "max", speed: float = 1.0,
                 upload: bool = True):
        if lockstep not in LOCKSTEPS:
            raise TandemError(f"tandem_sitl: lockstep={lockstep!r}: must be one of {', '.join(map(repr, LOCKSTEPS))}")
        if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
            raise TandemError(f"tandem_sitl: speed={speed!r}: must be a number above 0")
        self.scenario, self.seed, self.log_dir = scenario, seed, Path(log_dir)
        self.lockstep, self.speed, self.upload = lockstep, float(speed), upload
        self.proc: subprocess.Popen | None = None
        self.gcs_port: int | None = None
        self.vehicle_addr: str | None = None
        self.failed = False                  # a test that used it failed: keep the logs
        self.returncode: int | None = None
        self._out = None

    @property
    def out_path(self) -> Path:
        return self.log_dir / "tandem-sitl.log"

    def start(self, gcs_port: int, ready_timeout_s: float = READY_TIMEOUT_S) -> None:
        """Start and wait for its "ready" line; TandemError (with its output) when it does not come."""
        self.gcs_port = gcs_port
        self.log_dir.mkdir(parents=True, exist_ok=True)
        mode = ["--lockstep-max"] if self.lockstep == "max" else ["--speed", repr(self.speed)]
        cmd = [sys.executable, "-m", "gcs_tools.cli", "sitl", self.scenario, *mode, "--seed", str(self.seed),
               "--gcs", f"127.0.0.1:{gcs_port}", "--sim-port", "0", "--vehicle-port", "0",
               "--out", str(self.log_dir)] + ([] if self.upload else ["--no-upload"])
        self._out = open(self.out_path, "w")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        # a session of its own: a Ctrl-C in the terminal reaches pytest only, whose teardown stops
        # the vehicle; killpg then reaches simulator and autopilot too
        self.proc = subprocess.Popen(cmd, stdout=self._out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=env, start_new_session=True, preexec_fn=_term_with_parent)
        _ACTIVE.append(self)
        end = time.monotonic() + ready_timeout_s
        while True:
            text = self.output()
            line = next((ln for ln in text.splitlines() if "tandem sitl: ready" in ln), None)
            if line is not None:
                self.vehicle_addr = line.split("answers on udp ", 1)[1].split(";")[0].strip()
                return
            if not self.alive() or time.monotonic() > end:
                why = (f"exited with code {self.proc.wait()}" if not self.alive()
                       else f"was not ready within {ready_timeout_s:g} s of wall time")
                tail = "\n".join(text.strip().splitlines()[-10:])
                raise TandemError(f"tandem_sitl(scenario={self.scenario!r}, seed={self.seed}): tandem sitl {why}; "
                                  f"logs: {self.log_dir}\n{tail}")
            time.sleep(0.05)

    def output(self) -> str:
        try:
            return self.out_path.read_text(errors="replace")
        except OSError:
            return ""

    def alive(self) -> bool:
        """Whether tandem sitl runs. Its exit is not collected here (``os.waitid`` with
        ``WNOWAIT``): until ``stop`` reaps it, its process id, the group's id, cannot be reused."""
        p = self.proc
        if p is None or p.returncode is not None:
            return False
        if not hasattr(os, "waitid"):
            return p.poll() is None
        try:
            return os.waitid(os.P_PID, p.pid, os.WEXITED | os.WNOWAIT | os.WNOHANG) is None
        except ChildProcessError:
            return p.poll() is None

    def stop(self) -> None:
        """SIGTERM to tandem sitl (it stops both processes and closes their ports), SIGKILL for the
        whole process group after ``STOP_TIMEOUT_S`` or if this is itself interrupted."""
        p = self.proc
        if p is None:
            return
        try:
            if self.alive():
                os.kill(p.pid, signal.SIGTERM)         # (not Popen.send_signal: it would collect the exit)
                end = time.monotonic() + STOP_TIMEOUT_S
                while self.alive() and time.monotonic() < end:
                    time.sleep(0.05)
        finally:
            try:
                os.killpg(p.pid, signal.SIGKILL)       # whatever is left of simulator and autopilot
            except (ProcessLookupError, PermissionError):
                pass
            p.wait()                                    # (collected only now: see alive)
            if self.returncode is None:
                self.returncode = p.returncode
            if self._out is not None:
                self._out.close()
            if self in _ACTIVE:
                _ACTIVE.remove(self)


# -- the ground station -----------------------------------------------------------------------

class GroundStation:
    """A connected ground station (``gcs_tools.client.Vehicle``, as ``.client``) with the usual
    verbs, and waits in simulated time. Verbs return what the client returns, and raise
    ``TandemError`` on a refusal unless ``check=False``. (``__tracebackhide__``: a failure points
    at the test's line, not at these frames.)"""

    def __init__(self, client, run: SitlRun | None = None):
        self.client = client
        self.run = run
        self.seen = Seen()
        self._heard: dict[str, int] = {}       # messages received, by type
        self.conn.message_hooks.append(self._hook)

    # the connection and what was heard
    @property
    def conn(self):
        return self.client.conn

    @property
    def texts(self) -> list[str]:
        """Every STATUSTEXT heard so far."""
        return self.client.texts

    @property
    def sim_time_s(self) -> float | None:
        return self.seen.t_s

    @property
    def log_dir(self) -> Path | None:
        return self.run.log_dir if self.run is not None else None

    @property
    def gcs_heartbeat(self) -> bool:
        """Whether this sends a ground station's heartbeat once a second while it reads (off: the
        vehicle takes the ground station for lost after COM_GCS_TO)."""
        return self.client.gcs_heartbeat

    @gcs_heartbeat.setter
    def gcs_heartbeat(self, on: bool) -> None:
        self.client.gcs_heartbeat = bool(on)
        if on:
            self.client.keep_alive()

    def _hook(self, conn, msg) -> None:
        if msg.get_srcSystem() == self.client.target_system and msg.get_type() != "BAD_DATA":
            self.seen.see(msg)
            self._heard[msg.get_type()] = self._heard.get(msg.get_type(), 0) + 1

    def stream_state(self, rate_hz: float = STATE_HZ) -> None:
        """Ask for the messages the waits read (``STATE``) at ``rate_hz`` (wall time)."""
        from . import client          # (its dialect: pymavlink is the client's to import)
        for kind in STATE:
            mid = getattr(client.m, f"MAVLINK_MSG_ID_{kind}")
            self._checked(f"message interval of {kind}", lambda: self.client.set_interval(mid, rate_hz), True)

    def close(self) -> None:
        self.client.close()

    # verbs
    def _call(self, what: str, fn):
        """``fn()``, its ClientError (no answer, a bad name) as a TandemError saying what was asked."""
        __tracebackhide__ = True
        from .client import ClientError
        n = len(self.texts)
        try:
            return fn()
        except ClientError as e:
            said = self.texts[n:][-3:]
            raise TandemError(f"{what}: {e}" + (f"; the vehicle said {said}" if said else "")
                              + f" (last seen at {self.seen.describe()}){self._logs()}") from None

    def _checked(self, what: str, fn, check: bool):
        __tracebackhide__ = True
        answer = self._call(what, fn)
        result, words = answer
        if check and result != 0:
            raise TandemError(f"{what}: the vehicle refused: {words} (last seen at {self.seen.describe()}){self._logs()}")
        return answer

    def command(self, command: int, *params: float, check: bool = False, **kw) -> tuple[int, str]:
        """COMMAND_LONG (with retries); (result, in words)."""
        __tracebackhide__ = True
        return self._checked(f"command {command}", lambda: self.client.command(command, *params, **kw), check)

    def arm(self, force: bool = False, check: bool = True, ready_timeout_s: float = 30.0):
        """Wait (simulated time) until SYS_STATUS says the pre-arm checks pass, then arm."""
        __tracebackhide__ = True
        if not force:
            self.wait_until(lambda s: s.ready, "the pre-arm checks to pass (SYS_STATUS)", ready_timeout_s)
        return self._checked("arm", lambda: self.client.arm(force), check)

    def disarm(self, force: bool = False, check: bool = True):
        __tracebackhide__ = True
        return self._checked("disarm", lambda: self.client.disarm(force), check)

    def takeoff(self, alt_m: float, check: bool = True):
        __tracebackhide__ = True
        return self._checked(f"takeoff({alt_m:g})", lambda: self.client.takeoff(alt_m), check)

    def land(self, check: bool = True):
        __tracebackhide__ = True
        return self._checked("land", self.client.land, check)

    def rtl(self, check: bool = True):
        __tracebackhide__ = True
        return self._checked("rtl", self.client.rtl, check)

    def set_mode(self, name: str, check: bool = True):
        __tracebackhide__ = True
        return self._checked(f"set_mode({name!r})", lambda: self.client.set_mode(name), check)

    def start_mission(self, check: bool = True):
        __tracebackhide__ = True
        self.seen.reached.clear()
        self.seen.mission_state = "?"
        return self._checked("start_mission", self.client.start, check)

    def param_get(self, name: str) -> float:
        __tracebackhide__ = True
        return self._call(f"param_get({name.upper()})", lambda: self.client.param_get(name))

    def param_set(self, name: str, value: float, check: bool = True) -> tuple[bool, float, str]:
        """(accepted, value in force, why not)."""
        __tracebackhide__ = True
        ok, now, why = self._call(f"param_set({name.upper()}, {value:g})", lambda: self.client.param_set(name, value))
        if check and not ok:
            raise TandemError(f"param_set({name.upper()}, {value:g}): refused: {why} (in force: {now:g}){self._logs()}")
        return ok, now, why

    def upload_mission(self, mission, mission_type: int = 0, check: bool = True) -> tuple[int, str]:
        """``mission``: a WPL 110 or ``.plan`` file, a list of ``missionfile.Item``, or a list of
        dicts as a scenario's ``[mission] items`` writes them (``{"command": "takeoff", "z_m": 4}``,
        plane coordinates). ``mission_type``: 0 mission, 1 fence, 2 rally."""
        __tracebackhide__ = True
        from .client import mission_upload
        items = self._items(mission, mission_type)
        if mission_type == 0:
            self.seen.reached.clear()
            self.seen.mission_state = "?"
        return self._checked(f"upload_mission ({len(items)} items)",
                             lambda: mission_upload(self.client, items, mission_type), check)

    def download_mission(self, mission_type: int = 0) -> list:
        __tracebackhide__ = True
        from .client import mission_download
        return self._call("download_mission", lambda: mission_download(self.client, mission_type))

    def clear_mission(self, mission_type: int = 0, check: bool = True) -> tuple[int, str]:
        __tracebackhide__ = True
        from .client import mission_clear
        return self._checked("clear_mission", lambda: mission_clear(self.client, mission_type), check)

    def _items(self, mission, mission_type: int) -> list:
        from . import missionfile as MF
        if isinstance(mission, (str, os.PathLike)):
            try:
                return MF.load(str(mission))[mission_type]
            except MF.MissionFileError as e:
                raise TandemError(f"upload_mission: {e}") from None
        mission = list(mission)
        if mission and all(isinstance(it, dict) for it in mission):
            import dataclasses

            from simulator import scenario as scn

            from .scenario_plan import ScenarioPlanError, frame_of, mission_of, params_of
            where = "upload_mission"
            try:
                sc = scn.load(self.run.scenario if self.run is not None else "ground")
                sc = dataclasses.replace(sc, path=where, foreign={**sc.foreign, "mission": {"items": mission}})
                return mission_of(sc, frame_of(sc, params_of(sc)[1]))
            except (scn.ScenarioError, ScenarioPlanError) as e:
                raise TandemError(str(e)) from None
        return mission

    # waits, in simulated time
    def _logs(self) -> str:
        return f"; logs: {self.log_dir}" if self.log_dir is not None else ""

    def _fail(self, what: str, how: str, t0: float | None, w0: float, texts_from: int):
        __tracebackhide__ = True
        t = self.seen.t_s
        sim = f"{t - t0:.1f} s" if t is not None and t0 is not None else "?"
        new = self.texts[texts_from:][-5:]
        raise TandemError(f"expected {what}: {how} (waited {sim} of simulated time, "
                          f"{time.monotonic() - w0:.1f} s of wall time); last seen at {self.seen.describe()}"
                          + (f"; last texts {new}" if new else "") + self._logs())

    def _catch_up(self, max_messages: int = 20000, max_wall_s: float = 0.5) -> None:
        """Read what is already queued (bounded in count and time), so that a wait counts its
        simulated time from the vehicle's time now, not from the last message this test read: a
        vehicle left unread (while the test started another, say) runs on in lockstep, and its
        backlog would otherwise look like simulated time spent in the wait."""
        end = time.monotonic() + max_wall_s
        for _ in range(max_messages):
            msg = self.conn.recv_match(blocking=False)
            if msg is None or time.monotonic() > end:
                return
            if msg.get_type() == "STATUSTEXT" and msg.get_srcSystem() == self.client.target_system:
                self.client._text(msg)

    def wait_until(self, cond, what: str, timeout_s: float = 30.0, wall_timeout_s: float | None = None,
                   types: list[str] | None = None, fresh: list[str] | None = None, catch_up: bool = False):
        """Read until ``cond(seen)`` is true (``seen``: ``Seen``, updated from every message); fail
        after ``timeout_s`` of simulated time (and a fresh report of ``fresh``, default ``STATE``,
        see GRACE_WALL_S), or ``wall_timeout_s`` of wall time (default ``wall_guard_s(timeout_s)``),
        or when the vehicle's processes end. Returns ``seen``."""
        __tracebackhide__ = True
        wall = wall_guard_s(timeout_s) if wall_timeout_s is None else wall_timeout_s
        fresh = STATE if fresh is None else fresh
        w0 = time.monotonic()
        n_texts = len(self.texts)
        if catch_up:                 # the waits on the vehicle's state (which read and drop other messages anyway)
            self._catch_up()
        # The simulated time is counted from the first report heard in this wait, not from the last
        # one read before it: that one can be old. A vehicle left unread runs on in lockstep while
        # its socket keeps the oldest reports; once those are read, the next report can be a minute
        # of simulated time later, and counted from the old one the wait would fail at once
        # (seen in a test's take-off: the ACK came, then a report 58 s on, in 0.02 s of wall time).
        n0, t0 = self.seen.n_timed, None
        late = None                  # (wall time, messages heard) when the simulated time ran out
        while True:
            _raise_signalled()
            if cond(self.seen):
                return self.seen
            if t0 is None and self.seen.n_timed > n0:
                t0 = self.seen.t_s
            if late is None and t0 is not None and self.seen.t_s is not None and self.seen.t_s - t0 >= timeout_s:
                late = (time.monotonic(), dict(self._heard))
            if late is not None and (time.monotonic() - late[0] > GRACE_WALL_S or all(
                    self._heard.get(k, 0) > late[1].get(k, 0) for k in fresh)):
                self._fail(what, f"not within {timeout_s:g} s of simulated time", t0, w0, n_texts)
            if time.monotonic() - w0 > wall:
                self._fail(what, f"not within the wall-time guard of {wall:g} s", t0, w0, n_texts)
            if self.run is not None and not self.run.alive():
                self._fail(what, "the vehicle's processes ended (tandem sitl exited; its output: "
                           f"{self.run.out_path})", t0, w0, n_texts)
            self.client.recv(types or TRACKED, 0.2)

    def wait_message(self, kind: str, cond=None, timeout_s: float = 10.0, missing_ok: bool = False,
                     wall_timeout_s: float | None = None):
        """The next ``kind`` message (for which ``cond(msg)`` holds) within ``timeout_s`` of
        simulated time; ``missing_ok``: None instead of a failure."""
        __tracebackhide__ = True
        got = []

        def take(seen):
            return bool(got)

        def hook(conn, msg):
            if (not got and msg.get_type() == kind and msg.get_srcSystem() == self.client.target_system
                    and (cond is None or cond(msg))):
                got.append(msg)
        self.conn.message_hooks.append(hook)
        try:
            self.wait_until(take, f"a {kind}" + (" that meets the condition" if cond else ""), timeout_s,
                            wall_timeout_s, types=[kind] + [t for t in TRACKED if t != kind], fresh=[kind])
        except TandemError:
            if missing_ok:
                return None
            raise
        finally:
            self.conn.message_hooks.remove(hook)
        return got[0]

    def wait_text(self, text: str, timeout_s: float = 30.0, since: int | None = None,
                  wall_timeout_s: float | None = None) -> str:
        """The first STATUSTEXT containing ``text`` heard after index ``since`` of ``texts``
        (default: from now on)."""
        __tracebackhide__ = True
        start = len(self.texts) if since is None else since
        found = []

        def cond(seen):
            found[:] = [t for t in self.texts[start:] if text in t][:1]
            return bool(found)
        self.wait_until(cond, f"a STATUSTEXT containing {text!r}", timeout_s, wall_timeout_s)
        return found[0]

    def wait_sim_s(self, dt_s: float) -> float:
        """Let ``dt_s`` of simulated time pass (reading telemetry); the simulated time now."""
        __tracebackhide__ = True
        t0, n0 = [None], self.seen.n_timed

        def cond(seen):              # counted from the first report heard in it (see wait_until)
            if t0[0] is None and seen.n_timed > n0:
                t0[0] = seen.t_s
            return t0[0] is not None and seen.t_s - t0[0] >= dt_s
        self.wait_until(cond, f"{dt_s:g} s of simulated time to pass", dt_s + 5.0, fresh=[])
        return self.seen.t_s

    def wait_altitude(self, alt_m: float, tol_m: float = 0.3, timeout_s: float = 30.0) -> float:
        """Altitude above home within ``tol_m`` of ``alt_m``; returns it."""
        __tracebackhide__ = True
        self.wait_until(lambda s: s.alt_m is not None and abs(s.alt_m - alt_m) <= tol_m,
                        f"altitude {alt_m:g} m (within {tol_m:g} m)", timeout_s, catch_up=True)
        return self.seen.alt_m

    def wait_position(self, north_m: float, alt_m: float, east_m: float | None = None, tol_m: float = 0.5,
                      timeout_s: float = 60.0) -> tuple[float, float, float]:
        """Within ``tol_m`` (straight-line distance) of north, altitude (and east, if given) from
        home; returns (north, east, altitude)."""
        __tracebackhide__ = True
        def dist(s):
            if s.north_m is None:
                return math.inf
            d2 = (s.north_m - north_m) ** 2 + (s.alt_m - alt_m) ** 2
            return math.sqrt(d2 + ((s.east_m - east_m) ** 2 if east_m is not None else 0.0))
        where = f"north {north_m:g} m, altitude {alt_m:g} m" + (f", east {east_m:g} m" if east_m is not None else "")
        self.wait_until(lambda s: dist(s) <= tol_m, f"position {where} (within {tol_m:g} m)", timeout_s, catch_up=True)
        return self.seen.north_m, self.seen.east_m, self.seen.alt_m

    def wait_mode(self, name: str, timeout_s: float = 30.0) -> str:
        """Mode ``name`` (``tandem_common.modes`` names and aliases: HOLD, MISSION, RTL, LAND,
        LANDED, STANDBY ...)."""
        __tracebackhide__ = True
        from tandem_common import modes as M
        key = name.upper()
        try:
            want = str(M.NAMES[key]) if key in M.NAMES else str(M.Mode(key))
        except ValueError:
            raise TandemError(f"wait_mode({name!r}): unknown mode (known: "
                              f"{', '.join(sorted(set(M.NAMES) | {str(x) for x in M.Mode}))})") from None
        self.wait_until(lambda s: s.mode == want, f"mode {want}", timeout_s, catch_up=True)
        return want

    def wait_disarmed(self, timeout_s: float = 60.0) -> None:
        """Disarmed (HEARTBEAT), on the ground (EXTENDED_SYS_STATE): after a landing."""
        __tracebackhide__ = True
        self.wait_until(lambda s: not s.armed and s.landed_state == "ON_GROUND", "disarmed on the ground", timeout_s, catch_up=True)

    def wait_mission_complete(self, timeout_s: float = 120.0, disarmed: bool = False) -> list[int]:
        """The mission's last item reached (MISSION_ITEM_REACHED, or MISSION_CURRENT saying
        complete); ``disarmed``: and then disarmed on the ground. Returns the items reached."""
        __tracebackhide__ = True
        def done(s):
            last = s.mission_total - 1 if s.mission_total else None
            complete = s.mission_state == "complete" or (last is not None and last in s.reached)
            return complete and (not disarmed or (not s.armed and s.landed_state == "ON_GROUND"))
        self.wait_until(done, "the mission complete" + (" and the vehicle disarmed" if disarmed else ""), timeout_s, catch_up=True)
        return list(self.seen.reached)


# -- starting and stopping --------------------------------------------------------------------

def _connect(run: SitlRun, gcs_heartbeat: bool, timeout_s: float = 30.0) -> GroundStation:
    from .client import ClientError, Vehicle
    conn = _PENDING.pop(run)
    try:
        client = Vehicle(conn=conn, timeout_s=timeout_s, alive=run.alive, gcs_heartbeat=gcs_heartbeat)
    except ClientError as e:
        raise TandemError(f"tandem_sitl: {e}; logs: {run.log_dir}") from None
    return GroundStation(client, run)


_PENDING: dict = {}       # run -> its ground-station connection, opened before the processes start


def _with_defaults(params: dict | None, lockstep: str) -> dict:
    """The parameters to set on a new vehicle: the test's, and under ``lockstep="max"``
    ``COM_DISARM_PRFLT = -1`` unless the test sets it. As fast as it goes, simulated time runs many
    times faster than a test's commands, and the pre-flight auto-disarm (10 s simulated) would
    disarm the vehicle between a test's arm and its take-off (seen in CI)."""
    given = {str(k).upper(): v for k, v in (params or {}).items()}
    if lockstep == "max":
        given.setdefault("COM_DISARM_PRFLT", -1.0)
    return given


def start(scenario: str = "ground", seed: int = 0, params: dict | None = None, lockstep: str = "max",
          speed: float = 1.0, upload: bool = True, connect: bool = True, gcs_heartbeat: bool = True,
          log_dir: Path | str = "tandem-run", state_hz: float | None = STATE_HZ):
    """Start one vehicle; a ``GroundStation`` (``connect``), else its ``SitlRun`` (the ground-station
    port, ``.gcs_port``, is then left for another ground station to bind); ``state_hz``: the rate
    asked for the messages the waits read (None: the vehicle's own rates). The caller stops it
    with ``stop``. Raises TandemError, with the processes stopped, when it cannot start."""
    run = SitlRun(scenario, seed, Path(log_dir), lockstep, speed, upload)
    gs = None
    try:
        if connect:
            from .client import local_port, open_connection
            conn = open_connection("udpin:127.0.0.1:0")      # bound first: no other process can take it
            _PENDING[run] = conn
            run.start(local_port(conn))
            gs = _connect(run, gcs_heartbeat)
            if state_hz:
                gs.stream_state(state_hz)
            for name, value in _with_defaults(params, lockstep).items():
                gs.param_set(name, value)
            return gs
        run.start(_free_udp_port())
        return run
    except BaseException:
        stop(gs if gs is not None else run)
        raise


def stop(what) -> None:
    """Close the ground station (if any) and stop the processes; never raises for a process that
    had to be killed."""
    run = what.run if isinstance(what, GroundStation) else what
    try:
        if isinstance(what, GroundStation):
            what.close()
        conn = _PENDING.pop(run, None)
        if conn is not None:
            conn.close()
    finally:
        if run is not None:
            run.stop()


def _stop_all() -> None:
    for run in list(_ACTIVE):
        run.stop()


atexit.register(_stop_all)


# -- pytest hooks and fixtures ----------------------------------------------------------------

def pytest_addoption(parser):
    g = parser.getgroup("tandem", "tandem SITL vehicles (gcs_tools.pytest_plugin)")
    g.addoption("--tandem-keep-logs", action="store_true",
                help="keep the logs (MCAP) of the vehicles of failed tests under --tandem-log-dir")
    g.addoption("--tandem-log-dir", default="tandem-logs", metavar="DIR",
                help="where --tandem-keep-logs keeps them (default: tandem-logs, from where pytest runs)")


_SIGNALLED: list[int] = []       # Ctrl-C or SIGTERM, not yet raised by a wait (see _interrupt)


def _interrupt(signum, frame):
    """Ctrl-C or SIGTERM: KeyboardInterrupt, so pytest's teardown runs and stops the vehicles.
    Also remembered: a KeyboardInterrupt raised while a finaliser (``__del__``) runs is printed and
    dropped by Python, and the test would go on flying; the waits raise it again (``_raise_signalled``)."""
    _SIGNALLED.append(signum)
    raise KeyboardInterrupt(f"signal {signum}")


def _raise_signalled() -> None:
    if _SIGNALLED:
        signum = _SIGNALLED.pop()
        _SIGNALLED.clear()
        raise KeyboardInterrupt(f"signal {signum}")


def pytest_configure(config):
    config.addinivalue_line("markers", "tandem(**kwargs): the arguments of tandem_sitl for the tandem_vehicle fixture")
    # SIGTERM (a CI job cancelled) as Ctrl-C; both remembered (_interrupt). Only where the handlers
    # are Python's own (a user's or another plugin's handler stays).
    if threading.current_thread() is threading.main_thread():
        if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
            signal.signal(signal.SIGTERM, _interrupt)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, _interrupt)


def pytest_keyboard_interrupt(excinfo):
    _SIGNALLED.clear()               # pytest has it: the session ends


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if rep.failed:
        for node in (item, item.getparent(pytest.Module)):    # (a module's vehicles too)
            if node is not None:
                node.stash[_FAILED] = True
    if rep.failed and _ACTIVE:
        keep = item.config.getoption("tandem_keep_logs")
        for run in _ACTIVE:
            run.failed = True
        where = ", ".join(str(r.log_dir) for r in _ACTIVE)
        rep.sections.append(("tandem", f"vehicle logs: {where}" + (
            "" if keep else " (in pytest's temporary folder; --tandem-keep-logs keeps them)")))


class _Factory:
    def __init__(self, request, root: Path, name: str):
        self.request, self.root, self.name = request, root, name
        self.started: list = []
        self.unstarted: list[Path] = []      # the folders of vehicles that failed to start

    def __call__(self, scenario: str = "ground", seed: int = 0, params: dict | None = None, lockstep: str = "max",
                 speed: float = 1.0, upload: bool = True, connect: bool = True, gcs_heartbeat: bool = True,
                 state_hz: float | None = STATE_HZ):
        n = len(self.started) + 1
        d = self.root / self.name / f"{Path(str(scenario)).stem}-s{seed}-{n}"
        if d.exists():
            shutil.rmtree(d)
        try:
            got = start(scenario, seed, params, lockstep, speed, upload, connect, gcs_heartbeat, d, state_hz)
        except BaseException:
            self.unstarted.append(d)         # kept only if the test fails (a test may expect this)
            raise
        self.started.append(got)
        return got

    def finish(self) -> None:
        errors = []
        for got in self.started:
            run = got.run if isinstance(got, GroundStation) else got
            stop(got)
            if run.returncode not in (0, -signal.SIGKILL) and not run.failed:
                errors.append(f"tandem sitl exited with code {run.returncode}; logs: {run.log_dir}\n"
                              + "\n".join(run.output().strip().splitlines()[-10:]))
                run.failed = True
            if not run.failed:
                shutil.rmtree(run.log_dir, ignore_errors=True)
        if not self.request.node.stash.get(_FAILED, False):
            for d in self.unstarted:
                shutil.rmtree(d, ignore_errors=True)
        dirs = [(got.run if isinstance(got, GroundStation) else got).log_dir for got in self.started] + self.unstarted
        for d in dirs:                  # the test's folder, when nothing is left in it
            try:
                d.parent.rmdir()
            except OSError:
                pass
        if errors:
            raise TandemError("; ".join(errors))


def _root(request, tmp_path_factory) -> Path:
    config = request.config
    if config.getoption("tandem_keep_logs"):
        d = Path(config.getoption("tandem_log_dir"))
        return d if d.is_absolute() else Path(config.invocation_params.dir) / d
    return tmp_path_factory.getbasetemp() / "tandem"


def _name(node) -> str:
    return re.sub(r"[^\w.-]+", "_", node.nodeid).strip("_")[-120:] or "session"


@pytest.fixture
def tandem_sitl(request, tmp_path_factory):
    """Factory: ``tandem_sitl(scenario, seed, params, lockstep, speed, upload, connect,
    gcs_heartbeat, state_hz)`` starts a vehicle for this test and returns its ``GroundStation`` (or its
    ``SitlRun`` with ``connect=False``); all are stopped at the test's end."""
    f = _Factory(request, _root(request, tmp_path_factory), _name(request.node))
    try:
        yield f
    finally:
        f.finish()


@pytest.fixture(scope="module")
def tandem_sitl_module(request, tmp_path_factory):
    """``tandem_sitl`` for a module: its vehicles are shared by the module's tests."""
    f = _Factory(request, _root(request, tmp_path_factory), _name(request.node))
    try:
        yield f
    finally:
        f.finish()


@pytest.fixture
def tandem_vehicle(request, tandem_sitl):
    """A vehicle for this test (``ground``, seed 0, lockstep max; ``@pytest.mark.tandem(...)``
    changes it), as a connected ``GroundStation``."""
    marker = request.node.get_closest_marker("tandem")
    return tandem_sitl(**(marker.kwargs if marker else {}))
