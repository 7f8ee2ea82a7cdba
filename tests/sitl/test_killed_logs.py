"""A killed run's logs (issue 14): the stock ``mcap`` reader refuses a log whose writer was
SIGKILLed; ``tandem logs recover`` rewrites it as a valid, indexed MCAP with every whole record,
and ``tandem analyze`` reports the simulated span the records cover (it said 0.0 s)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from mcap.reader import make_reader

from simpeer import Peer, start_sim

pytestmark = pytest.mark.sitl


def _stock_read(path) -> int:
    """Messages read through the stock reader's index (what other MCAP tools do)."""
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        reader.get_summary()
        return sum(1 for _ in reader.iter_messages())


def _killed_sim_log(tmp_path, frames: int = 2500) -> str:
    """The simulator's truth log after a SIGKILL in the middle of a session: a peer answers
    ``frames`` frames (10 s simulated), then the simulator, waiting for the next reply, is killed.
    A kill between two chunk writes leaves whole chunks; one during a write leaves a record cut
    short, which the last bytes cut off here stand for."""
    log = str(tmp_path / "sim.mcap")
    sim, port = start_sim("--scenario", "hover", "--duration-s", "0", "--log", log)
    peer = Peer(port)
    try:
        peer.run(lambda k, msgs, s: [peer.actuators(s.time_usec, 0.3, 0.3)], max_frames=frames)
    finally:
        sim.send_signal(signal.SIGKILL)
        sim.wait(10)
        peer.close()
    with open(log, "r+b") as fh:
        fh.truncate(max(fh.seek(0, 2) - 7, 0))
    return log


def test_recover_rewrites_a_killed_log_that_the_stock_reader_then_reads(tmp_path):
    log = _killed_sim_log(tmp_path)
    with pytest.raises(Exception):               # the stock reader: no summary, a cut record
        _stock_read(log)
    p = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "logs", "recover", log], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0 and "recovered" in p.stdout, p.stdout + p.stderr
    n = _stock_read(log)
    assert n > 100
    again = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "logs", "recover", log], capture_output=True,
                           text=True, timeout=60)
    assert again.returncode == 0 and "whole already" in again.stdout and _stock_read(log) == n


def test_analyze_reports_the_simulated_span_of_a_killed_run(tmp_path):
    """The same run folder read by tandem analyze: the simulated span from the records."""
    run = tmp_path / "run"
    run.mkdir()
    sim_log = _killed_sim_log(run)
    from gcs_tools.lockstep import fly             # an autopilot log beside it (whole), from a lockstep flight
    fly("hover", 0, 2.0, autopilot_log=str(run / "autopilot.mcap"))
    from gcs_tools.logs import Log
    span = Log(sim_log).last_time_s
    assert span and span > 1.0
    p = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "analyze", str(run), "--json"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout.strip().splitlines()[-1])
    assert s["sim_time_s"] == pytest.approx(span) and not s["logs_complete"]["simulator"]


def _child(pid: int, module: str, wait_s: float = 60.0) -> int:
    """The pid of ``pid``'s child running ``python -m module`` (waiting for it to start)."""
    from pathlib import Path
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        for d in Path("/proc").iterdir():
            if not d.name.isdigit():
                continue
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
                cmd = (d / "cmdline").read_bytes().split(b"\0")
            except (OSError, IndexError, ValueError):
                continue
            if ppid == pid and module.encode() in cmd:
                return int(d.name)
        time.sleep(0.1)
    raise AssertionError(f"no child {module} of {pid}")


def _flown_log_bytes(path, t_s: float, wait_s: float = 60.0) -> None:
    """Wait until ``path`` holds about ``t_s`` of records (a chunk a simulated second)."""
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        try:
            if os.path.getsize(path) > 20_000 * t_s:
                return
        except OSError:
            pass
        time.sleep(0.1)


def _kill_child_mid_run(argv: list[str], run, module: str, log: str) -> tuple[int, str, str]:
    """Start ``python -m gcs_tools.cli ARGV`` writing into ``run``, SIGKILL its child ``python -m
    module`` once ``run/log`` holds about 3 s of records, and wait for it: (exit code, out, err)."""
    p = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", *argv, "--out", str(run)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        child = _child(p.pid, module)
        _flown_log_bytes(run / log, 3.0)
        os.kill(child, signal.SIGKILL)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    return p.returncode, out, err


@pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="reads /proc (Linux)")
def test_tandem_fly_recovers_the_log_of_a_child_killed_under_it(tmp_path):
    """tandem fly sees the simulator killed (SIGKILL) mid-flight: it says so, and the log that
    process left without an index is rewritten so that the stock mcap reader reads it."""
    run = tmp_path / "run"
    code, out, err = _kill_child_mid_run(["fly", "hover", "--set", "scenario.duration_s=600", "--no-plots", "--json",
                                          "--param", "COM_LINK_TO=2"], run, "simulator.app", "sim.mcap")
    assert code == 1, out + err
    summary = json.loads(out.strip().splitlines()[-1])
    said = [s for s in summary["problems"] if "tandem-sim was killed (signal 9): its log recovered up to" in s]
    assert said, summary["problems"]
    assert _stock_read(run / "sim.mcap") > 100 and _stock_read(run / "autopilot.mcap") > 100


@pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="reads /proc (Linux)")
def test_tandem_sitl_recovers_the_log_of_a_child_killed_under_it(tmp_path):
    """tandem sitl sees the autopilot killed (SIGKILL): it stops, says the log was recovered,
    and the stock mcap reader reads it."""
    from conftest import free_udp_port
    run = tmp_path / "run"
    code, out, err = _kill_child_mid_run(["sitl", "ground", "--lockstep-max", "--gcs", f"127.0.0.1:{free_udp_port()}",
                                          "--sim-port", "0", "--vehicle-port", "0"], run, "autopilot.app",
                                         "autopilot.mcap")
    assert code != 0 and "autopilot.mcap recovered (the process was killed): up to t = " in err, out + err
    assert _stock_read(run / "autopilot.mcap") > 100
