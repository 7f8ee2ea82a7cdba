"""The test tiers, and the shared fixture: a running `tandem sitl` with a ground-station port of its own.

Every test is marked by its folder: ``tests/closed_loop`` -> ``closed_loop``, ``tests/sitl`` ->
``sitl``; ``tests/unit`` carries no mark. ``pytest -m "not sitl"`` runs the quick tiers.
"""
import socket
import subprocess
import sys
from pathlib import Path

import pytest

TIERS = ("closed_loop", "sitl")


def pytest_collection_modifyitems(config, items):
    for item in items:
        tier = Path(str(item.fspath)).parent.name
        if tier in TIERS:
            item.add_marker(getattr(pytest.mark, tier))


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture(scope="module")
def sitl_process(tmp_path_factory):
    """(process, port): tandem sitl ground --lockstep-max sending to 127.0.0.1:port."""
    port = free_udp_port()
    p = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "sitl", "ground", "--lockstep-max",
                          "--gcs", f"127.0.0.1:{port}", "--sim-port", "0", "--vehicle-port", "0",
                          "--out", str(tmp_path_factory.mktemp("sitl"))],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = p.stdout.readline()
    assert "ready" in line, line + p.stderr.read()
    yield p, port
    p.terminate()
    out, err = p.communicate(timeout=30)
    assert p.returncode == 0 and "stopped" in out, err
