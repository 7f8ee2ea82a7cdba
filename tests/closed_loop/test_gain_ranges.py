"""Every gain's declared range is one the loop flies a hover over: in a hover at 5 m (in the air
from the start, tests/data/hover-air.toml), each gain is set at 1 s to its minimum, then in
another flight to its maximum, and the vehicle must hold within 1 m to the end (7 s), or the set
must be refused with the reason (the projection bounds are checked as pairs). The default
controller's ``CTL_*`` gains, and every parameter of the ``pid`` and ``lqr`` baselines flown
with that controller (those flights run about three times faster). Before the ranges were
narrowed, CTL_K_X = 99 or CTL_LAM_X = 50 set in flight crashed the vehicle, and so did
MC_PITCHRATE_P = 0, MPC_THR_MAX = 0.01, LQR_DEV_X = 0.001; PID_HTE_MAX = 0 stopped the
autopilot with a ZeroDivisionError (docs/parameters.md). 166 flights: in the full suite only,
flown two at a time (tests/closed_loop/parallel.py) as the module starts, each test checking its own."""
import math
from pathlib import Path

import pytest

from autopilot import params as P

import harness
import parallel

pytestmark = pytest.mark.sitl          # about a minute and a half: the full suite's tier, not the quick one

HOVER = str(Path(__file__).resolve().parents[1] / "data" / "hover-air.toml")
GAINS = [p for p in P.PARAMS if p.name.startswith("CTL_") and p.kind == "float" and p.name != "CTL_INIT_SCALE"]
PID = [p for p in P.PARAMS if p.name.startswith(("MPC_", "MC_", "PID_", "IMU_")) and p.kind == "float"]
LQR = [p for p in P.PARAMS if p.name.startswith("LQR_") and p.kind == "float"]
CASES = ([(None, p.name, end) for p in GAINS for end in ("lo", "hi")]
         + [("pid", p.name, end) for p in PID for end in ("lo", "hi")]
         + [("lqr", p.name, end) for p in LQR for end in ("lo", "hi")]
         + [("pid", name, "nonzero_lo") for name in P.NONZERO_LO])   # 0 is "derived": its least other value


def _hover(controller, name, value):
    """The hover with ``name`` set to ``value`` at 1 s: (what the set returned or the refusal,
    crashed, largest distance from the hover point in m)."""
    said = []

    def script(t_s, vehicle):
        if t_s >= 1.0 and not said:
            try:
                said.append(vehicle.params.set(name, value))
            except P.ParamError as e:
                said.append(e)

    f = harness.fly(HOVER, 0, None, controller=controller, script=script, record_every=25)
    err = max(math.hypot(r["truth"][0], r["truth"][1] - 5.0) for r in f.records)
    return said[0], f.sim.crashed, err


def _value(name, end):
    return P.NONZERO_LO[name] if end == "nonzero_lo" else getattr(P.BY_NAME[name], end)


@pytest.fixture(scope="module")
def hovers(request):
    """The flights of the cases this run selected, submitted at once to a pool of processes:
    {(controller, name, end): future}."""
    wanted = [item.callspec.params for item in request.session.items
              if item.module is request.module and hasattr(item, "callspec")]
    cases = [(c["controller"], c["name"], c["end"]) for c in wanted]
    with parallel.pool() as pool:
        yield {case: pool.submit(_hover, case[0], case[1], _value(case[1], case[2])) for case in cases}


@pytest.mark.parametrize("controller, name, end", CASES, ids=[f"{c or 'full'}-{n}-{e}" for c, n, e in CASES])
def test_a_hover_holds_at_each_gains_minimum_and_maximum(controller, name, end, hovers):
    value = _value(name, end)
    said, crashed, err = hovers[(controller, name, end)].result()
    if isinstance(said, P.ParamError):        # refused, with the reason: nothing changed
        assert "is above" in str(said) and name.startswith("CTL_A"), said
        return
    assert said == value
    assert not crashed and err < 1.0, f"{name} = {value:g} ({controller or 'full'}): error {err:.2f} m"


def test_a_derived_parameter_takes_0_or_at_least_its_least_value():
    store = P.ParamStore()
    assert store.set("PID_TORQUE_SCL", 0.0) == 0.0 and store.set("PID_TORQUE_SCL", 10.0) == 10.0
    with pytest.raises(P.ParamError, match="PID_TORQUE_SCL = 5.0: 0 .derived from the vehicle. or at least 10 N m"):
        store.set("PID_TORQUE_SCL", 5.0)
    assert store["PID_TORQUE_SCL"] == 10.0
