"""A killed run's logs (issue 14): the stock ``mcap`` reader refuses a log whose writer was
SIGKILLed; ``tandem logs recover`` rewrites it as a valid, indexed MCAP with every whole record,
and ``tandem analyze`` reports the simulated span the records cover (it said 0.0 s)."""
from __future__ import annotations

import json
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
