"""The one controller table (autopilot/control/registry.py) against the parameter registry."""
import dataclasses
import math

import pytest

from autopilot import params as P
from autopilot.commander.commander import StartPlan
from autopilot.control import registry
from autopilot.control.interface import VehicleState
from autopilot.control.variants import available_controllers, make_controller
from autopilot.core import Autopilot
from autopilot.messages import SensorFrame

# registry parameters that are not controller gains (the estimator, navigation, the commander,
# the links, the planner) and the one that picks the controller
NOT_GAINS = ("EKF_", "NAV_", "COM_", "MIS_", "MAV_", "PLN_")
# parameter-dataclass fields that are deliberately not registry parameters
UNMAPPED = {
    # explicit estimate overrides; integrate: the autopilot's freeze of int e and w_hat on the ground;
    # collective_first: its mixer after a touch-down in LAND
    "full": {"variant", "vehicle", "plant", "a_hat_out0", "a_hat_in0", "integrate", "collective_first"},
    "pid": {"vehicle", "mass_nominal_kg"},   # the nominal mass only seeds the hover-thrust estimate
    "lqr": {"vehicle", "plant"},
}
UNMAPPED["nonadaptive"] = UNMAPPED["linear"] = UNMAPPED["full"]


def mapped_names():
    names = set(registry.VEHICLE) | set(registry.PLANT)
    for e in registry.CONTROLLERS.values():
        names |= set(e.params)
    return names


def init_fields(name):
    return {f.name: f for f in dataclasses.fields(make_controller(name).default_params()) if f.init}


def test_the_table_names_the_registrys_controllers():
    assert set(registry.CONTROLLERS) == set(P.CONTROLLERS)
    assert set(available_controllers()) == set(P.CONTROLLERS)
    assert P.BY_NAME["CTL_TYPE"].hi == len(P.CONTROLLERS) - 1
    for name in registry.CONTROLLERS:
        assert make_controller(name).name == name
    with pytest.raises(KeyError, match="available: full"):
        make_controller("no-such-controller")


def test_every_controller_parameter_is_mapped_and_every_mapped_name_is_declared():
    mapped = mapped_names()
    for p in P.PARAMS:
        if p.name.startswith(("CTL_", "PID_", "LQR_", "VEH_")) and p.name != "CTL_TYPE":
            assert p.name in mapped, f"{p.name} is declared but no controller reads it"
        elif not p.name.startswith(NOT_GAINS) and p.name != "CTL_TYPE":
            assert p.name in mapped, f"{p.name}: neither a mapped gain nor of {NOT_GAINS}"
    for name in mapped:
        assert name in P.BY_NAME, f"{name} is mapped but not declared in params.py"


@pytest.mark.parametrize("name", sorted(registry.CONTROLLERS))
def test_every_mapped_field_exists_and_every_gain_field_is_mapped(name):
    fields = init_fields(name)
    e = registry.CONTROLLERS[name]
    seen = set()
    for pname, spec in e.params.items():
        f = registry.field_of(spec)
        assert f.field in fields, f"{pname} -> {f.field}: no such field in {name}'s parameters"
        default = getattr(make_controller(name).default_params(), f.field)
        if f.index is not None:
            assert isinstance(default, tuple) and 0 <= f.index < len(default)
        if P.BY_NAME[pname].kind == "bool":
            assert f.convert is bool, f"{pname} is a 0/1 switch: convert it with bool"
        seen.add(f.field)
    assert set(fields) - seen == UNMAPPED[name], "a gain that is not a registry parameter"


@pytest.mark.parametrize("name", ["pid", "lqr"])
def test_baseline_defaults_are_todays_values(name):
    ctl = make_controller(name)
    base = ctl.default_params()
    p = registry.controller_params(name, ctl, P.ParamStore())
    assert p.vehicle == registry.vehicle_constants(P.ParamStore())
    for f in init_fields(name):
        if f not in ("vehicle", "plant"):
            assert getattr(p, f) == getattr(base, f), f   # bit for bit (degrees -> radians too)


@pytest.mark.parametrize("name", sorted(registry.CONTROLLERS))
def test_every_value_in_range_builds_the_controller(name):
    # a value the registry accepts must never make the parameter dataclass refuse (the autopilot
    # rebuilds it at the next tick: a refusal there would be a crash in flight)
    ctl = make_controller(name)
    for pname in registry.CONTROLLERS[name].params:
        d = P.BY_NAME[pname]
        for v in (d.lo, d.hi):
            store = P.ParamStore()
            try:
                store.set(pname, v)
            except P.ParamError:     # a projection bound beyond its partner: refused as a pair
                continue
            p = registry.controller_params(name, ctl, store)
            f = registry.field_of(registry.CONTROLLERS[name].params[pname])
            got = getattr(p, f.field) if f.index is None else getattr(p, f.field)[f.index]
            assert got == f.convert(v)


def test_projection_bounds_and_switches_convert():
    store = P.ParamStore({"CTL_AOUT2_MAX": 4.5, "CTL_AIN1_MIN": 0.07, "CTL_PROJ": 0, "CTL_AIRMODE": 1})
    p = registry.controller_params("full", make_controller("full"), store)
    assert p.a_out_max == (7.5, 4.5) and p.a_in_min == (0.07, -22.0)
    assert p.projection is False and p.airmode is True
    q = registry.controller_params("pid", make_controller("pid"), P.ParamStore({"MPC_TILTMAX_AIR": 30}))
    assert q.tilt_max_rad == math.radians(30.0)


def _ap(ctl_type):
    ap = Autopilot(P.ParamStore({"CTL_TYPE": ctl_type}), StartPlan(arm_at_s=0.0), None, "truth",
                   (0.0, 10.0, 0.0, 0.0, 0.0))
    return ap


@pytest.mark.parametrize("name, pname, value, field", [
    ("pid", "MC_PITCH_P", 5.0, "att_P_pitch_1ps"),
    ("lqr", "LQR_DEV_TH", 0.2, "dev_th_rad"),
    ("full", "CTL_K_TH", 0.5, "k_th"),
])
def test_a_gain_set_in_flight_reaches_the_controller_at_the_next_tick(name, pname, value, field):
    tilted = VehicleState(0.0, 10.0, 0.1, 0.0, 0.0, 0.0)
    runs = []
    for change in (False, True):
        ap = _ap(P.CONTROLLERS.index(name))
        ap.tick(SensorFrame(0, 0.0, 0.0, -9.81, None, (), tilted))
        if change:
            ap.store.set(pname, value)
        if name == "full":
            ap.store.set("CTL_KTH_BAL", 0)      # so that CTL_K_TH is the k_th in use
        out = ap.tick(SensorFrame(4000, 0.0, 0.0, -9.81, None, (), tilted)).output
        runs.append((ap, out))
    (ap0, out0), (ap1, out1) = runs
    assert getattr(ap1.ctl_params, field) == value != getattr(ap0.ctl_params, field)
    assert out1.control.M_T_d_Nm != out0.control.M_T_d_Nm
