"""The adaptive estimates' starting point (``CTL_INIT_SCALE``, the nominal model ``VEH_*``) set
after boot: a ground station sets the scenario's parameters over MAVLink once the autopilot runs,
so a set while disarmed must start the controller from the new initial state, as a fresh boot
with the value would. While armed the parameter protocol refuses it (tests/unit/test_guards.py)
and the core keeps the flying state."""
import pytest

from autopilot import params as P
from autopilot.commander.commander import StartPlan
from autopilot.control.interface import VehicleState
from autopilot.core import Autopilot
from autopilot.link.mav import mavlink, new_parser
from autopilot.link.param_proto import ParamProto
from autopilot.messages import SensorFrame
from tandem_common.geo import PlaneFrame

HOME = PlaneFrame(47.397742, 8.545594, 488.0, 30.0)
AIR = VehicleState(0.0, 10.0, 0.0, 0.0, 0.0, 0.0)


def _frame(k: int, st: VehicleState = AIR) -> SensorFrame:
    return SensorFrame(4000 * k, 0.0, 0.0, -9.81, None, (), st)


def _ground(**params) -> Autopilot:
    """A disarmed autopilot on truth feedback, as booted with ``params``."""
    return Autopilot(P.ParamStore(params), StartPlan(), None, "truth", None, HOME)


def _fresh_state(**params):
    ap = _ground(**params)
    return ap.ctl.init_state(ap.ctl_params)


@pytest.mark.parametrize("name, value", [("CTL_INIT_SCALE", 1.0), ("CTL_INIT_SCALE", 0.8), ("VEH_MASS", 4.0),
                                         ("VEH_CT", 1.1), ("VEH_PAY_ARM", 0.3)])
def test_a_set_while_disarmed_starts_the_estimates_as_a_fresh_boot_would(name, value):
    ap = _ground()
    assert not ap.commander.armed
    assert ap.ctl_state.a_out1 == pytest.approx(2.5)            # 0.5 x (3 + 2) kg / 1
    ap.store.set(name, value)
    ap.tick(_frame(0))
    assert ap.ctl_state == _fresh_state(**{name: value})
    assert ap.ctl_state != _fresh_state()


def test_init_scale_one_is_the_nominal_model():
    ap = _ground()
    ap.store.set("CTL_INIT_SCALE", 1.0)
    ap.tick(_frame(0))
    a = ap.ctl_params.plant
    assert (ap.ctl_state.a_out1, ap.ctl_state.a_out2) == pytest.approx(a.a_out)
    assert (ap.ctl_state.a_in1, ap.ctl_state.a_in2) == pytest.approx(a.a_in)


def test_a_gain_keeps_what_was_learned_and_an_initial_estimate_resets_all_of_it():
    """After a flight (here: a learned state put in by hand, disarmed) a gain change keeps the
    estimates, the integrals and the wind estimate; a new starting point drops them all."""
    ap = _ground()
    learned = ap.ctl_state._replace(a_out1=4.1, a_in1=0.6, ei_x=0.3, ei_z=-0.2, w_x=1.5, t_s=30.0)
    ap.ctl_state = learned
    ap.store.set("CTL_K_X", 4.0)
    ap.store.set("CTL_AOUT1_MAX", 7.0)        # a bound the initial estimate is inside: no change
    ap.tick(_frame(0))
    assert ap.ctl_state == learned
    ap.store.set("CTL_INIT_SCALE", 1.0)
    ap.tick(_frame(1))
    assert ap.ctl_state == _fresh_state(CTL_INIT_SCALE=1.0, CTL_K_X=4.0, CTL_AOUT1_MAX=7.0)
    ap.store.set("CTL_INIT_SCALE", 1.0)       # the same value again: nothing to re-initialise
    ap.ctl_state = learned
    ap.tick(_frame(2))
    assert ap.ctl_state == learned


def test_while_armed_the_core_keeps_the_flying_state():
    """A set that reaches the store in flight (the protocol refuses it; an in-process script need
    not go through it) leaves the flight exactly as it would have been."""
    flights = []
    for set_it in (False, True):
        ap = Autopilot(P.ParamStore(), StartPlan(arm_at_s=0.0), None, "truth", (0.0, 10.0, 0.0, 0.0, 0.0), HOME)
        vehicle = ap.handle()
        states = []
        for k in range(60):
            if set_it and k == 30:
                ap.store.set("CTL_INIT_SCALE", 1.0)
            ap.tick(_frame(k), vehicle.take())
            states.append(ap.ctl_state)
        assert ap.commander.armed
        flights.append(states)
    assert flights[0] == flights[1]
    assert flights[0][-1] != _fresh_state()                    # it flew: the state moved


def test_the_parameter_protocol_sets_it_on_the_ground_and_the_next_tick_starts_from_it():
    from test_guards import _GcsRecorder as Gcs      # what the parameter protocol needs of the link

    ap = _ground()
    gcs = Gcs()
    proto = ParamProto(gcs, ap.handle())
    msg = mavlink.MAVLink_param_set_message(1, 1, b"CTL_INIT_SCALE", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    msg.pack(new_parser(255, 190))
    proto.on_set(msg, None)
    assert gcs.stats.params_refused == 0 and ap.store["CTL_INIT_SCALE"] == 1.0
    ap.tick(_frame(0))
    assert ap.ctl_state.a_out1 == pytest.approx(5.0)
