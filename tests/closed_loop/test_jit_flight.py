"""A flight with the compiled kernels (``tandem_common.jit``) is the flight without them, and
processes that compile at once, into the same empty cache, fly it too.

Each flight runs in its own process (``TANDEM_JIT`` is read at import): ``fly_summary`` of a short
``paper-appendix-robust`` (wind, a plant change) with its logs kept; the summaries and every record
of both logs must be the same.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from tandem_common import jit

ROOT = Path(__file__).resolve().parents[2]
needs_numba = pytest.mark.skipif(not jit.ENABLED, reason="numba not installed (or TANDEM_JIT=0): nothing compiled")

_FLY = """
import json, sys, time
t0 = time.process_time()
from gcs_tools.lockstep import fly_summary
from tandem_common import jit
s = fly_summary("paper-appendix-robust", 3, duration_s=12.0, keep_logs=sys.argv[1],
                sets=("wind.intensity=1.0", "plant_change=[{t_s = 6.0, m_p_kg = 1.0}]"))
for k in ("wall_time_s", "real_time_factor"):
    s.pop(k, None)
print(json.dumps({"enabled": jit.ENABLED, "summary": s, "cpu_s": time.process_time() - t0}, sort_keys=True, default=str))
"""


def _start(out: Path, **env) -> subprocess.Popen:
    out.mkdir()
    return subprocess.Popen([sys.executable, "-c", _FLY, str(out)], cwd=str(ROOT), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ, **env))


def _result(p: subprocess.Popen) -> dict:
    out, err = p.communicate(timeout=900)
    assert p.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def _records(path: Path) -> list:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()]


def _logs(d: Path) -> tuple:
    return _records(d / "sim.mcap"), _records(d / "autopilot.mcap")


@needs_numba
def test_a_flight_with_the_kernels_is_the_flight_without_and_two_cold_compiles_agree(tmp_path):
    cache = tmp_path / "numba-cache"                         # empty: both processes compile
    a = _start(tmp_path / "a", NUMBA_CACHE_DIR=str(cache))
    b = _start(tmp_path / "b", NUMBA_CACHE_DIR=str(cache))
    ra, rb = _result(a), _result(b)
    assert ra["enabled"] and rb["enabled"] and any(cache.rglob("*.nbi"))
    warm = _result(_start(tmp_path / "warm", NUMBA_CACHE_DIR=str(cache)))   # loads what they wrote
    py = _result(_start(tmp_path / "py", TANDEM_JIT="0"))
    assert not py["enabled"]
    assert py["summary"]["sim_time_s"] >= 11.9
    for r in (ra, rb, warm):
        assert r["summary"] == py["summary"]
    want = _logs(tmp_path / "py")
    assert len(want[0]) > 500 and len(want[1]) > 500
    for d in ("a", "b", "warm"):
        assert _logs(tmp_path / d) == want
