"""The test tiers, and the shared fixture: a running `tandem sitl` with a ground-station port of its own.

The SITL fixtures come from the tandem pytest plugin (gcs_tools/pytest_plugin.py, loaded through
its pytest11 entry point): ``tandem_vehicle``, ``tandem_sitl``, ``tandem_sitl_module``.

Every test is marked by its folder: ``tests/closed_loop`` -> ``closed_loop``, ``tests/sitl`` ->
``sitl``; ``tests/unit`` carries no mark. ``pytest -m "not sitl"`` runs the quick tiers.
"""
import socket
import subprocess
import sys
from pathlib import Path

import pytest

TIERS = ("closed_loop", "sitl")


def pytest_sessionstart(session):
    """The compiled kernels (tandem_common/jit.py) made once, before any test or pytest-xdist
    worker starts: a fresh clone has no numba cache, and every process that finds none compiles
    them itself (about 15 s of CPU), dozens of SITL processes at once at the start of a run, each
    holding up its vehicle's start. A 0.01 s in-process flight compiles them into the cache, which
    every later process loads (a cache already there: about 1 s)."""
    if hasattr(session.config, "workerinput"):      # an xdist worker: its controller has done it
        return
    r = subprocess.run([sys.executable, "-c", "from gcs_tools.lockstep import fly; fly('hover', 0, duration_s=0.01)"],
                       cwd=str(Path(__file__).resolve().parent.parent), capture_output=True, text=True, timeout=900)
    if r.returncode != 0:
        raise pytest.UsageError(f"the flight's kernels did not compile:\n{r.stderr[-3000:]}")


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
def sitl_process(tandem_sitl_module):
    """(process, port): tandem sitl ground --lockstep-max sending to 127.0.0.1:port, for a ground
    station of the test's own (MAVSDK, MAVProxy, pymavlink) to bind. The tandem pytest plugin's
    (gcs_tools/pytest_plugin.py): it stops the processes, and fails the module's teardown if
    tandem sitl did not exit cleanly."""
    run = tandem_sitl_module("ground", connect=False)
    yield run.proc, run.gcs_port
