"""MAVProxy as a user runs it without a terminal, against `tandem sitl` over real UDP.

A MAVProxy session reads its commands from a pipe (as `cmds | mavproxy.py --master=...` does) and
the test reads what it prints; it connects to the port the vehicle answers on
(`--master=udpout:127.0.0.1:VPORT`). The test keeps a pymavlink connection of its own on the
port the vehicle sends to (`--gcs`), so what the vehicle did is checked from the vehicle's own
messages, not from MAVProxy's account of them. Covered: the connection and the parameter download,
`param set` / `param show` / `param fetch` and a refused set, `wp load` of a QGC WPL 110 file, `wp
list` and `wp save` compared item by item with the file, `arm throttle`, `long MISSION_START` and the
mission flown to its landing and the vehicle's own disarm; and the one-line form `mavproxy.py
--non-interactive --cmd="wp load FILE"`.
"""
import math
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as m  # noqa: E402

from autopilot import params as P  # noqa: E402
from tandem_common.children import stop as stop_children  # noqa: E402

HOME_LAT, HOME_LON = 47.397742, 8.545594          # the ground scenario's home; plane heading 0: x is north
R = 6378137.0
N_PARAMS = len(P.PARAMS)
# take off to 5 m; a waypoint 10 m north at 6 m (hold 0.5 s, acceptance radius 0.8 m); land there
MISSION = [(3, 22, 0.0, 0.0, 0.0, 5.0), (3, 16, 0.5, 0.8, 10.0, 6.0), (3, 21, 0.0, 0.0, 10.0, 0.0)]
PROMPT = r"(?:^|> )"                               # MAVProxy's prompt may stand before a line


def mavproxy_exe() -> str | None:
    beside = Path(sys.executable).parent / "mavproxy.py"
    if beside.exists():
        return str(beside)
    return shutil.which("mavproxy.py")


def lat_of(x_m: float) -> float:
    return HOME_LAT + math.degrees(x_m / R)


def write_wpl(path: Path, rows) -> Path:
    """rows: (frame, command, p1, p2, x_m_north, alt_m): QGC WPL 110, as a ground station writes it."""
    lines = ["QGC WPL 110"]
    for i, (frame, cmd, p1, p2, x, z) in enumerate(rows):
        lines.append("\t".join(str(v) for v in (i, 0, frame, cmd, p1, p2, 0, 0, f"{lat_of(x):.8f}",
                                                f"{HOME_LON:.8f}", z, 1)))
    path.write_text("\n".join(lines) + "\n")
    return path


def read_wpl(path: Path) -> list[dict]:
    lines = path.read_text().split("\n")
    assert lines[0].strip() == "QGC WPL 110", lines[0]
    out = []
    for line in lines[1:]:
        if not line.strip():
            continue
        f = line.split()
        assert len(f) == 12, line
        out.append(dict(seq=int(f[0]), frame=int(f[2]), command=int(f[3]), params=[float(v) for v in f[4:8]],
                        lat=float(f[8]), lon=float(f[9]), alt=float(f[10]), auto=int(f[11])))
    return out


def same_items(got: list[dict], want: list[dict], deg_tol: float) -> None:
    assert len(got) == len(want)
    for i, (g, w) in enumerate(zip(got, want)):
        assert (g["frame"], g["command"], g["auto"]) == (w["frame"], w["command"], w["auto"]), i
        assert g["params"] == pytest.approx(w["params"], abs=1e-6), i
        assert g["lat"] == pytest.approx(w["lat"], abs=deg_tol) and g["lon"] == pytest.approx(w["lon"], abs=deg_tol), i
        assert g["alt"] == pytest.approx(w["alt"], abs=1e-4), i


class Recorder:
    """Things arriving on a thread (lines, messages), kept in order; wait for one after a mark."""

    def __init__(self):
        self.items: list = []
        self.closed = False                      # no more will come (the process ended)
        self._cv = threading.Condition()

    def add(self, item) -> None:
        with self._cv:
            self.items.append(item)
            self._cv.notify_all()

    def close(self) -> None:
        with self._cv:
            self.closed = True
            self._cv.notify_all()

    def mark(self) -> int:
        with self._cv:
            return len(self.items)

    def wait(self, pred, timeout: float, since: int = 0):
        """The first item from index `since` on for which pred is true, or None after timeout."""
        end = time.monotonic() + timeout
        i = since
        with self._cv:
            while True:
                while i < len(self.items):
                    if pred(self.items[i]):
                        return self.items[i]
                    i += 1
                left = end - time.monotonic()
                if left <= 0 or self.closed:
                    return None
                self._cv.wait(left)

    def since(self, mark: int) -> list:
        with self._cv:
            return list(self.items[mark:])


class Monitor:
    """The test's own pymavlink connection on the port the vehicle sends to (udpin), read on a thread."""

    KEEP = frozenset({"HEARTBEAT", "EXTENDED_SYS_STATE", "MISSION_ITEM_REACHED", "PARAM_VALUE", "STATUSTEXT",
                      "GLOBAL_POSITION_INT", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK", "SYS_STATUS"})

    def __init__(self, port: int):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=254, source_component=190,
                                               dialect="common")
        self.rec = Recorder()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            if msg is not None and msg.get_type() in self.KEEP and msg.get_srcSystem() == 1:
                self.rec.add(msg)

    def wait(self, kind, cond=lambda msg: True, timeout=10.0, since=0):
        return self.rec.wait(lambda msg: msg.get_type() == kind and cond(msg), timeout, since)

    def download(self, timeout=10.0) -> list[dict]:
        """The vehicle's mission, read by this connection itself (MISSION_REQUEST_LIST, _REQUEST_INT)."""
        mark = self.rec.mark()
        self.conn.mav.mission_request_list_send(1, 1, 0)
        count = self.wait("MISSION_COUNT", lambda c: c.target_system == 254, timeout, mark)
        assert count is not None
        items = []
        for seq in range(count.count):
            mark = self.rec.mark()
            self.conn.mav.mission_request_int_send(1, 1, seq, 0)
            it = self.wait("MISSION_ITEM_INT", lambda i, seq=seq: i.target_system == 254 and i.seq == seq,
                           timeout, mark)
            assert it is not None, seq
            items.append(dict(seq=it.seq, frame=it.frame, command=it.command,
                              params=[it.param1, it.param2, it.param3, it.param4],
                              lat=it.x * 1e-7, lon=it.y * 1e-7, alt=it.z, auto=it.autocontinue))
        self.conn.mav.mission_ack_send(1, 1, m.MAV_MISSION_ACCEPTED, 0)
        return items

    def close(self):
        self._stop.set()
        self._thread.join(5)
        self.conn.close()


class MAVProxy:
    """mavproxy.py as a child process: commands written to its standard input, its output read line by line."""

    def __init__(self, args: list[str], cwd: Path, stdin=subprocess.PIPE):
        self.out = Recorder()
        env = dict(os.environ, PYTHONUNBUFFERED="1")          # lines as they are printed, through the pipe
        self.p = subprocess.Popen([EXE, *args], stdin=stdin, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True, cwd=str(cwd), env=env)
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        for line in self.p.stdout:
            self.out.add(line.rstrip("\n"))
        self.out.close()                          # MAVProxy has exited: stop waiting for it

    def send(self, command: str) -> int:
        """Type one command line; returns the output mark from which to look for its answer."""
        mark = self.out.mark()
        self.p.stdin.write(command + "\n")
        self.p.stdin.flush()
        return mark

    def expect(self, pattern: str, since: int = 0, timeout: float = 20.0) -> re.Match:
        rx = re.compile(pattern)
        line = self.out.wait(lambda s: rx.search(s) is not None, timeout, since)
        assert line is not None, f"MAVProxy never printed /{pattern}/; it printed:\n" + self.text(since)
        return rx.search(line)

    def expect_lines(self, pattern: str, n: int, since: int = 0, timeout: float = 20.0) -> list[re.Match]:
        """The first n lines from `since` on that match."""
        rx = re.compile(pattern)
        seen = []

        def nth(line):
            match = rx.search(line)
            if match is not None:
                seen.append(match)
            return len(seen) == n
        self.out.wait(nth, timeout, since)
        assert len(seen) == n, f"MAVProxy printed {len(seen)} of {n} lines /{pattern}/:\n" + self.text(since)
        return seen

    def text(self, since: int = 0) -> str:
        return "\n".join(self.out.since(since))

    def close(self) -> None:
        if self.p.stdin is not None and not self.p.stdin.closed:
            try:
                self.p.stdin.close()                        # end of input: MAVProxy stops
            except OSError:
                pass
        stop_children(self.p, grace_s=20, wait_s=10)
        self._thread.join(5)


EXE = mavproxy_exe()
pytestmark = pytest.mark.skipif(EXE is None, reason="MAVProxy is not installed (pip install -e '.[test]')")


@pytest.fixture(scope="module")
def monitor(sitl_process):
    """(Monitor, VPORT): the test's own connection, and the port the vehicle answers on."""
    _, port = sitl_process
    mon = Monitor(port)
    hb = mon.wait("HEARTBEAT", timeout=15)
    assert hb is not None
    vport = next(iter(mon.conn.clients))[1]              # where the vehicle sends from: it answers there
    yield mon, vport
    mon.close()


@pytest.fixture(scope="module")
def session(monitor, tmp_path_factory):
    """One MAVProxy session for the module, commands on its standard input, as a user's script pipes them."""
    _, vport = monitor
    mp = MAVProxy([f"--master=udpout:127.0.0.1:{vport}", "--no-state"], tmp_path_factory.mktemp("mavproxy"))
    # MAVProxy first tries MAVLink FTP for the parameters; the vehicle does not serve it and says so
    # with a NAK at once, so MAVProxy reads them with PARAM_REQUEST_LIST (about 2 s, not its 10 s
    # FTP timeout)
    mp.expect(r"Received (\d+) parameters", timeout=90)
    yield mp
    mp.close()


def test_mavproxy_connects_and_reads_every_parameter_without_false_alarms(session, monitor):
    mon, _ = monitor
    assert session.expect(r"Detected vehicle (\d+):(\d+)").groups() == ("1", "1")
    assert int(session.expect(r"Received (\d+) parameters").group(1)) == N_PARAMS
    # no geofence has failed: MAVProxy's fence module, which reads SYS_STATUS, announces no breach
    text = session.text()
    assert "fence breach" not in text and "Traceback" not in text, text
    status = mon.wait("SYS_STATUS", timeout=10, since=mon.rec.mark())
    assert status is not None and status.onboard_control_sensors_health & m.MAV_SYS_STATUS_GEOFENCE


def test_mavproxy_param_set_show_fetch_and_a_refusal(session, monitor):
    mon, _ = monitor
    name, default = "NAV_CRUISE_SPEED", P.BY_NAME["NAV_CRUISE_SPEED"].default
    mark = session.send("param show CTL_LAM_TH")
    assert float(session.expect(PROMPT + r"CTL_LAM_TH\s+(\S+)\s*$", mark).group(1)) == pytest.approx(6.0)

    k = mon.rec.mark()
    session.send(f"param set {name} 3.5")
    value = mon.wait("PARAM_VALUE", lambda v: v.param_id == name, 10, k)        # the vehicle's answer
    assert value is not None and value.param_value == pytest.approx(3.5)
    mark = session.send(f"param fetch {name}")                                   # read back from the vehicle
    assert float(session.expect(name + r" = (\S+)", mark).group(1)) == pytest.approx(3.5)
    mark = session.send(f"param show {name}")
    assert float(session.expect(PROMPT + name + r"\s+(\S+)\s*$", mark).group(1)) == pytest.approx(3.5)

    mark = session.send(f"param set {name} 50")                                 # out of range [0.1, 10]: refused
    session.expect(rf"AP: PARAM_SET refused: {name} = 50(\.0)?: out of range \[0\.1, 10\]", mark)
    session.expect(rf"Failed to set {name} to 50 \(invalid returned value 3\.5\)", mark)
    mark = session.send(f"param show {name}")
    assert float(session.expect(PROMPT + name + r"\s+(\S+)\s*$", mark).group(1)) == pytest.approx(3.5)

    k = mon.rec.mark()
    session.send(f"param set {name} {default}")
    value = mon.wait("PARAM_VALUE", lambda v: v.param_id == name, 10, k)
    assert value is not None and value.param_value == pytest.approx(default)


def test_mavproxy_one_line_cmd_uploads_a_wpl_file(monitor, tmp_path):
    """`mavproxy.py --non-interactive --cmd="wp load FILE"`: the commands run before the first
    heartbeat, so MAVProxy needs the vehicle's ids (--target-system/--target-component) and a
    port to send to (udpout); the test downloads the mission itself and compares it with the file."""
    mon, vport = monitor
    rows = [(3, 22, 0.0, 0.0, 0.0, 4.0), (3, 16, 0.0, 0.0, 3.0, 4.5), (3, 16, 1.0, 0.5, 7.0, 5.5),
            (3, 21, 0.0, 0.0, 7.0, 0.0)]
    f = write_wpl(tmp_path / "one-line.waypoints", rows)
    mp = MAVProxy([f"--master=udpout:127.0.0.1:{vport}", "--target-system=1", "--target-component=1",
                   "--no-state", "--non-interactive", f"--cmd=wp load {f.name}"], tmp_path, stdin=subprocess.DEVNULL)
    try:
        mp.expect(rf"Loaded {len(rows)} waypoints from", timeout=60)
        mp.expect(rf"Sent all {len(rows)} waypoints", timeout=60)
        mp.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", timeout=30)
    finally:
        mp.p.terminate()                                 # --non-interactive runs until told to stop
        mp.close()
    same_items(mon.download(), read_wpl(f), deg_tol=1.5e-7)     # the vehicle keeps degrees x 1e7


def test_mavproxy_wp_load_list_save_arm_fly_the_mission_and_land(session, monitor, tmp_path):
    mon, _ = monitor
    k = mon.rec.mark()
    session.send("param set COM_DISARM_PRFLT -1")       # lockstep-max: simulated time runs ~25x the wall clock
    value = mon.wait("PARAM_VALUE", lambda v: v.param_id == "COM_DISARM_PRFLT", 10, k)
    assert value is not None and value.param_value == -1.0

    f = write_wpl(tmp_path / "mission.waypoints", MISSION)
    want = read_wpl(f)
    n = len(MISSION)
    mark = session.send(f"wp load {f}")
    session.expect(rf"Loaded {n} waypoints from", mark)
    session.expect(rf"Sent all {n} waypoints", mark)
    session.expect(rf"AP: mission of {n} items accepted", mark)
    session.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", mark)

    mark = session.send("wp list")                       # downloaded and printed, 10 decimals
    rx = (PROMPT + r"(\d+) (\d+) (-?[\d.]+) (-?[\d.]+) (-?[\d.]+) p1=(\S+) p2=(\S+) p3=(\S+) p4=(\S+) "
          r"cur=(\d) auto=(\d)\s*$")
    session.expect(rf"Requesting {n} waypoints", mark)
    listed = [dict(command=int(g[0]), frame=int(g[1]), lat=float(g[2]), lon=float(g[3]), alt=float(g[4]),
                   params=[float(v) for v in g[5:9]], auto=int(g[10]))
              for g in (x.groups() for x in session.expect_lines(rx, n, mark))]
    same_items(listed, want, deg_tol=1.5e-7)             # the vehicle keeps degrees x 1e7

    saved = tmp_path / "back.waypoints"
    mark = session.send(f"wp save {saved}")
    session.expect(rf"Saved {n} waypoints to", mark)
    same_items(read_wpl(saved), want, deg_tol=1.5e-6)    # pymavlink writes 6 decimals (0.1 m)
    same_items(mon.download(), want, deg_tol=1.5e-7)     # and what the vehicle holds, read directly

    k = mon.rec.mark()
    mark = session.send("arm throttle")
    session.expect(r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", mark)
    session.expect(PROMPT + r"ARMED\s*$", mark)
    assert mon.wait("HEARTBEAT", lambda h: h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, 10, k) is not None

    k = mon.rec.mark()
    # the vehicle says MAV_AUTOPILOT_PX4: MAVProxy's `mode NAME` fails for PX4 in pymavlink (its
    # table's tuples), so the mission is started as a command
    mark = session.send("long MISSION_START")
    session.expect(r"Got COMMAND_ACK: MISSION_START: ACCEPTED", mark)
    session.expect(r"AP: mode LANDED -> MISSION", mark)
    reached = []
    end = time.monotonic() + 90
    while len(reached) < n and time.monotonic() < end:
        msg = mon.wait("MISSION_ITEM_REACHED", lambda r: r.seq not in reached, 1.0, k)
        if msg is not None:
            reached.append(msg.seq)
    assert reached == list(range(n)), (reached, session.text(mark))
    assert mon.wait("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, 30, k) is not None
    after = mon.rec.mark()                              # the vehicle disarmed itself after landing
    assert mon.wait("EXTENDED_SYS_STATE", lambda e: e.landed_state == m.MAV_LANDED_STATE_ON_GROUND, 10, after)
    session.expect(r"AP: landed", mark, timeout=30)
    session.expect(r"AP: disarmed", mark, timeout=30)
    session.expect(PROMPT + r"DISARMED\s*$", mark, timeout=30)

    flown = [p for p in mon.rec.since(k) if p.get_type() == "GLOBAL_POSITION_INT"]
    assert max(p.relative_alt for p in flown) / 1000 == pytest.approx(6.0, abs=0.8)    # up to the waypoint
    pos = mon.wait("GLOBAL_POSITION_INT", timeout=10, since=mon.rec.mark())
    north = math.radians(pos.lat * 1e-7 - HOME_LAT) * R
    assert north == pytest.approx(10.0, abs=1.0) and abs(pos.relative_alt) < 300       # landed at the last item
