"""``tandem sitl`` SIGKILLed used to leave the simulator and the autopilot running (the vehicle
flying on): its children now exit with it (``tandem_common/children.py``)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import free_udp_port
from tandem_common.children import stop as stop_children

pytestmark = pytest.mark.sitl


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"                   # a zombie has exited (its new parent may not reap it)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")
def test_sigkilled_tandem_sitl_takes_its_children_with_it(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "sitl", "ground", "--lockstep-max",
                          "--gcs", f"127.0.0.1:{free_udp_port()}", "--sim-port", "0", "--vehicle-port", "0",
                          "--out", str(tmp_path / "run")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        kids = []
        end = time.monotonic() + 60
        while time.monotonic() < end and len(kids) < 2:
            time.sleep(0.2)
            kids = [k for k in _children(p.pid) if _alive(k)]
        assert len(kids) == 2, kids
        time.sleep(1.0)                   # both flying their session
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        end = time.monotonic() + 10
        while time.monotonic() < end and any(_alive(k) for k in kids):
            time.sleep(0.1)
        assert not any(_alive(k) for k in kids), [k for k in kids if _alive(k)]
    finally:
        for k in _children(p.pid):
            try:
                os.kill(k, signal.SIGKILL)
            except ProcessLookupError:
                pass
        stop_children(p, sig=signal.SIGKILL)
