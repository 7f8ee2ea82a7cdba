"""The pytest plugin (gcs_tools/pytest_plugin.py) as a user meets it: a user's test flown with the
``tandem_vehicle`` fixture; user test files run by pytest in a subprocess (``-p tandem``, the
entry point's name) that fail, or are interrupted mid-flight, after which no process of the run is
alive and its ports are free."""
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
from tandem_common.children import stop as stop_children


# the README's user test, as it is there (test_the_readme_shows_this_test checks), and more
def test_take_off_fly_a_mission_and_land(tandem_vehicle):
    v = tandem_vehicle
    v.upload_mission([{"command": "takeoff", "z_m": 4.0},
                      {"command": "waypoint", "x_m": 10.0, "z_m": 4.0},
                      {"command": "land", "x_m": 10.0}])
    v.arm()
    v.start_mission()
    v.wait_altitude(4.0, timeout_s=30)
    v.wait_mission_complete(timeout_s=120)
    v.wait_disarmed()
    assert abs(v.seen.north_m - 10.0) < 0.5
    assert v.seen.reached == [0, 1, 2] and v.sim_time_s > 10.0


def test_the_readme_shows_this_test():
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    block = readme.split("def test_take_off_fly_a_mission_and_land", 1)[1].split("```", 1)[0]
    assert "def test_take_off_fly_a_mission_and_land" + block in Path(__file__).read_text()


def test_two_vehicles_in_one_test_each_on_ports_of_their_own_and_bad_input_answered(tandem_sitl):
    a, b = tandem_sitl(seed=0), tandem_sitl(seed=1)
    assert a.run.gcs_port != b.run.gcs_port and a.run.vehicle_addr != b.run.vehicle_addr
    a.arm()
    a.takeoff(2.0)
    a.wait_altitude(2.0, timeout_s=30)
    assert not b.seen.armed and b.wait_mode("STANDBY", timeout_s=5) == "STANDBY"   # b did not hear a's commands
    with pytest.raises(AssertionError, match="wait_mode.'SPORT'.: unknown mode"):
        a.wait_mode("SPORT")
    with pytest.raises(AssertionError, match="set_mode.'SPORT'.: mode 'SPORT': unknown"):
        b.set_mode("SPORT")
    with pytest.raises(AssertionError, match=r"upload_mission: key 'mission.items\[0\].command' = 'fly'"):
        b.upload_mission([{"command": "fly", "z_m": 3.0}])
    with pytest.raises(AssertionError, match="param_set.NO_SUCH_PARAM, 1.: .*no parameter 'NO_SUCH_PARAM'"):
        b.param_set("no_such_param", 1.0)
    with pytest.raises(AssertionError, match="land: the vehicle refused: .*not flying"):
        b.land()
    assert b.land(check=False)[0] != 0
    with pytest.raises(AssertionError, match=r"tandem_sitl\(scenario='nope', seed=0\): tandem sitl exited with code 2"):
        tandem_sitl("nope")
    with pytest.raises(AssertionError, match="lockstep='fast': must be one of 'max', 'realtime'"):
        tandem_sitl(lockstep="fast")


# -- user test files run by pytest in a subprocess -----------------------------------------

USER_TESTS = '''
import pytest

def test_passes(tandem_vehicle):
    tandem_vehicle.wait_sim_s(1.0)

def test_expects_too_much(tandem_vehicle):
    v = tandem_vehicle
    v.arm()
    v.takeoff(3.0)
    v.wait_altitude(50.0, timeout_s=15)

def test_expects_a_bad_scenario(tandem_sitl):
    with pytest.raises(AssertionError, match="exited with code 2"):
        tandem_sitl("nope")

def test_starts_a_bad_scenario(tandem_sitl):
    tandem_sitl("nope")

@pytest.mark.tandem(params={"COM_DISARM_PRFLT": -1})
def test_flies_until_interrupted(tandem_vehicle):
    v = tandem_vehicle
    v.arm()
    v.takeoff(5.0)
    v.wait_altitude(5.0, timeout_s=30)
    print("flying", v.log_dir, flush=True)
    v.wait_sim_s(3600.0)
'''


def _ctrl_c_as_in_a_terminal() -> None:
    """In the child, before exec: Ctrl-C not ignored. A process inherits an ignored SIGINT, and this
    suite's own may have one (a pytest-xdist worker, a job started in the background by a shell):
    the user's session would then never see the Ctrl-C this test sends it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _pytest(tmp_path: Path, *args: str, **kw) -> subprocess.Popen:
    (tmp_path / "test_user.py").write_text(textwrap.dedent(USER_TESTS))
    (tmp_path / "pytest.ini").write_text("[pytest]\n")             # its own rootdir, not the project's
    return subprocess.Popen([sys.executable, "-m", "pytest", "-p", "tandem", "-p", "no:cacheprovider",
                             "--rootdir", str(tmp_path), str(tmp_path / "test_user.py"), *args],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=_ctrl_c_as_in_a_terminal, **kw)


def _pids_of(log_dir: str) -> list[int]:
    """The processes whose command line names the run's log folder (tandem sitl: --out; simulator
    and autopilot: --log)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if log_dir in cmd and state != "Z":
            pids.append(int(d.name))
    return pids


def _udp_ports(pids: list[int]) -> set[int]:
    """The UDP ports the processes hold (their sockets' inodes in /proc/net/udp)."""
    inodes = set()
    for pid in pids:
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
        except OSError:
            continue
    ports = set()
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        f = line.split()
        if f[9] in inodes:
            ports.add(int(f[1].rsplit(":", 1)[1], 16))
    return ports


def _bindable(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def test_a_failing_user_test_says_what_it_expected_what_it_saw_and_where_the_logs_are(tmp_path):
    """Two runs of the user's file at once (as pytest-xdist runs tests): each its own ports."""
    runs = []
    for name in ("a", "b"):
        d = tmp_path / name
        d.mkdir()
        runs.append((d, _pytest(d, "-k", "passes or too_much or bad_scenario", "--tandem-keep-logs",
                                "--tandem-log-dir", "kept")))
    for d, p in runs:
        out, _ = p.communicate(timeout=300)
        assert p.returncode == 1, out                                   # two tests failed
        assert "2 failed, 2 passed" in out, out
        line = next(ln for ln in out.splitlines() if ln.startswith("E ") and "TandemError" in ln)
        assert "expected altitude 50 m (within 0.3 m): not within 15 s of simulated time" in line
        assert "last seen at sim time" in line and "mode HOLD, armed" in line, line
        assert abs(float(re.search(r"altitude (-?[0-9.]+) m, north", line).group(1)) - 3.0) < 0.2, line
        logs = d / "kept" / "test_user.py_test_expects_too_much" / "ground-s0-1"
        assert f"logs: {logs}" in line
        assert f"vehicle logs: {logs}" in out                          # the report's own section
        assert (logs / "sim.mcap").stat().st_size > 0 and (logs / "autopilot.mcap").stat().st_size > 0
        assert not (d / "kept" / "test_user.py_test_passes").exists()  # a passing test's logs: removed
        # a vehicle that did not start: its folder (its tandem sitl output) kept when the test
        # failed, removed when the test expected it and passed
        assert "no such scenario" in (d / "kept" / "test_user.py_test_starts_a_bad_scenario" / "nope-s0-1"
                                      / "tandem-sitl.log").read_text()
        assert not (d / "kept" / "test_user.py_test_expects_a_bad_scenario").exists()
        assert _pids_of(str(d / "kept")) == []


def test_without_keep_logs_the_failure_names_the_temporary_folder(tmp_path):
    p = _pytest(tmp_path, "-k", "too_much", "--basetemp", str(tmp_path / "bt"))
    out, _ = p.communicate(timeout=300)
    assert p.returncode == 1, out
    logs = tmp_path / "bt" / "tandem" / "test_user.py_test_expects_too_much" / "ground-s0-1"
    assert f"logs: {logs}" in out and "--tandem-keep-logs keeps them" in out
    assert (logs / "sim.mcap").exists()
    assert _pids_of(str(tmp_path / "bt")) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_mid_flight_leaves_no_process_and_no_port(tmp_path, sig):
    stacks = tmp_path / "stacks.txt"        # SIGUSR1: the user session's threads' stacks (if it hangs)
    (tmp_path / "conftest.py").write_text("import faulthandler, signal\n"
                                          f"faulthandler.register(signal.SIGUSR1, open({str(stacks)!r}, 'w'))\n")
    p = _pytest(tmp_path, "-s", "-k", "interrupted", "--basetemp", str(tmp_path / "bt"))
    lines: queue.Queue = queue.Queue()
    reader = threading.Thread(target=lambda: [lines.put(ln) for ln in p.stdout] + [lines.put(None)], daemon=True)
    reader.start()
    seen, log_dir = [], None
    try:
        end = time.monotonic() + 180
        while log_dir is None and time.monotonic() < end:
            try:
                line = lines.get(timeout=1.0)
            except queue.Empty:
                continue
            if line is None:
                break
            seen.append(line)
            found = re.search(r"flying (\S+)", line)          # (after pytest's "test_user.py ")
            log_dir = found.group(1) if found else None
        assert log_dir is not None, "".join(seen)
        pids = _pids_of(log_dir)
        assert len(pids) == 3, pids                                    # tandem sitl, simulator, autopilot
        ports = _udp_ports(pids + [p.pid])                             # theirs and the ground station's
        assert len(ports) >= 3, ports
        time.sleep(0.5)                                                # mid-flight (hovering)
        p.send_signal(sig)
        try:
            p.wait(timeout=60)
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGUSR1)
            time.sleep(1.0)
            pytest.fail(f"still running 60 s after signal {sig}; its stacks:\n{stacks.read_text()}\n"
                        + "".join(seen))
    finally:
        stop_children(p, sig=signal.SIGINT, wait_s=60)                 # (this test failed: leave nothing either)
    reader.join(10)
    while not lines.empty():
        seen.append(lines.get() or "")
    out = "".join(seen)
    assert p.returncode == 2 and "KeyboardInterrupt" in out, out       # pytest: interrupted
    assert _pids_of(log_dir) == [], out
    assert all(_bindable(port) for port in ports), (ports, [port for port in ports if not _bindable(port)])
