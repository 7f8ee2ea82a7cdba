"""Every gain's declared range is one the loop flies a hover over: in a hover at 5 m (in the air
from the start, tests/data/hover-air.toml), each ``CTL_*`` gain of the default controller is set
at 1 s to its minimum, then in another flight to its maximum, and the vehicle must hold within
1 m to the end (7 s), or the set must be refused with the reason (the projection bounds are
checked as pairs). Before the ranges were narrowed, CTL_K_X = 99 or CTL_LAM_X = 50 set in
flight crashed the vehicle (docs/parameters.md). 76 flights: in the full suite only."""
import math
from pathlib import Path

import pytest

from autopilot import params as P

import harness

pytestmark = pytest.mark.sitl          # about a minute: the full suite's tier, not the quick one

HOVER = str(Path(__file__).resolve().parents[1] / "data" / "hover-air.toml")
GAINS = [p for p in P.PARAMS if p.name.startswith("CTL_") and p.kind == "float" and p.name != "CTL_INIT_SCALE"]


@pytest.mark.parametrize("end", ["lo", "hi"])
@pytest.mark.parametrize("p", GAINS, ids=[p.name for p in GAINS])
def test_a_hover_holds_at_each_gains_minimum_and_maximum(p, end):
    value = getattr(p, end)
    said = []

    def script(t_s, vehicle):
        if t_s >= 1.0 and not said:
            try:
                said.append(vehicle.params.set(p.name, value))
            except P.ParamError as e:
                said.append(e)

    f = harness.fly(HOVER, 0, None, script=script, record_every=25)
    if isinstance(said[0], P.ParamError):        # refused, with the reason: nothing changed
        assert "is above" in str(said[0]) and p.name.startswith("CTL_A"), said
        return
    err = max(math.hypot(r["truth"][0], r["truth"][1] - 5.0) for r in f.records)
    assert not f.sim.crashed and err < 1.0, f"{p.name} = {value:g}: error {err:.2f} m"
