"""The autopilot tick's quicker paths give what the plain ones give, to the bit.

- ``PaperCircle.sample`` (eq. 42 with its coefficients made once) against ``sample_as_written``
  (the paper's expression term by term);
- ``core._finite_state`` (one ``isfinite`` of the sum) against the check of each component.

(The EKF's selected updates against filterpy's: tests/unit/test_ekf.py; the log writer's batches
against mcap's own: tests/unit/test_mcap_fast_paths.py.)
"""
from __future__ import annotations

import dataclasses
import math
import random

from autopilot.control.interface import VehicleState
from autopilot.core import _finite_state
from autopilot.planning.reference import PaperCircle


def _bits(r) -> list:
    return [float(v).hex() for v in dataclasses.astuple(r)]


def test_the_circles_sample_is_eq_42_as_written_to_the_bit():
    rng = random.Random(4)
    circles = [PaperCircle(), PaperCircle(0.0, 15.0, 20.0, 5.0, 0.0), PaperCircle(t0_s=3.7)]
    circles += [PaperCircle(rng.uniform(-50, 50), rng.uniform(0, 40), rng.uniform(1, 60), rng.uniform(0.5, 20),
                            rng.uniform(0, 100), rng.uniform(0.1, 30), rng.uniform(0, 2)) for _ in range(20)]
    for c in circles:
        for t in [0.0, 1e-9, 0.004, 2.5, 1e4] + [rng.uniform(-10, 400) for _ in range(200)]:
            assert _bits(c.sample(t)) == _bits(c.sample_as_written(t)), (c, t)
    moved = dataclasses.replace(circles[3], radius_m=3.0)     # replace() makes the coefficients anew
    assert _bits(moved.sample(7.0)) == _bits(moved.sample_as_written(7.0))
    assert circles[0] == PaperCircle() and hash(circles[0]) == hash(PaperCircle())


def test_the_finite_state_check_is_the_check_of_each_component():
    big = 1.7e308
    cases = [(0.0,) * 6, (1.0, 2.0, -0.1, 3.0, -4.0, 0.5), (big, big, 0.0, 0.0, 0.0, 0.0),   # the sum overflows
             (-big, -big, big, 0.0, 0.0, 0.0)]
    for bad in (math.nan, math.inf, -math.inf):
        for k in range(6):
            v = [0.5] * 6
            v[k] = bad
            cases.append(tuple(v))
    cases.append((math.inf, -math.inf, 0.0, 0.0, 0.0, 0.0))
    for c in cases:
        assert _finite_state(VehicleState(*c)) == all(map(math.isfinite, c)), c

