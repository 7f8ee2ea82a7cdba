"""The controller's estimates as NAMED_VALUE_FLOAT telemetry (link/telemetry.py): the names, the
values as float32 carries them, no value that makes the encoder raise, nothing for a law without
estimates or before the first control tick; the core's status carrying the law in use's
estimates; the link streaming them all each period and SET_MESSAGE_INTERVAL (251) changing that."""
import math
import socket
import struct
import time
from dataclasses import replace

import pytest

from autopilot import params as P
from autopilot.commander.commander import StartPlan
from autopilot.control.interface import VehicleState
from autopilot.core import Autopilot
from autopilot.link import telemetry as T
from autopilot.link.gcs import GcsLink
from autopilot.link.mav import mavlink, new_parser, pack
from autopilot.messages import Disarm, PlantEstimate, SensorFrame
from tandem_common.geo import PlaneFrame

HOME = PlaneFrame(47.397742, 8.545594, 488.0, 30.0)
NVF = mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT
HOVER = VehicleState(0.0, 10.0, 0.0, 0.0, 0.0, 0.0)


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def _flown(params: dict | None = None, ticks: int = 30) -> Autopilot:
    """An autopilot holding in the air on the truth for ``ticks`` control ticks."""
    ap = Autopilot(P.ParamStore(params or {}), StartPlan(arm_at_s=0.0), None, "truth", (0.0, 10.0, 0.0, 0.0, 0.0))
    for k in range(ticks):
        ap.tick(SensorFrame(4000 * k, 0.0, 0.0, -9.81, None, (), HOVER))
    return ap


def _decoded(msgs) -> list:
    """The messages packed by the vehicle's encoder and decoded by pymavlink's parser."""
    tx, rx = new_parser(1, 1), new_parser(255, 190)
    return [got for msg in msgs for got in rx.parse_buffer(pack(tx, msg)) or []]


def test_the_names_and_values_of_the_sliding_laws_estimates():
    ap = _flown()
    est = ap.status.estimate
    assert est is not None and est.a_out == (ap.ctl_state.a_out1, ap.ctl_state.a_out2)
    got = _decoded(T.messages(NVF, ap.status, HOME))
    assert [g.name for g in got] == ["AHAT_O1", "AHAT_O2", "AHAT_I1", "AHAT_I2"]
    assert [g.value for g in got] == [_f32(v) for v in (*est.a_out, *est.a_in)]
    assert got[0].value == pytest.approx(0.5 * 5.0)        # CTL_INIT_SCALE x (m + m_p)/c_t of the nominal model
    assert {g.time_boot_ms for g in got} == {T.time_boot_ms(ap.status)} and got[0].time_boot_ms > 0
    assert all(len(n) <= 10 for n in T.ESTIMATE_NAMES) and len(set(T.ESTIMATE_NAMES)) == len(T.ESTIMATE_NAMES)


def test_the_wind_estimate_goes_out_with_ctl_wind_only():
    ap = _flown({"CTL_WIND": 1})
    got = _decoded(T.messages(NVF, ap.status, HOME))
    assert [g.name for g in got] == ["AHAT_O1", "AHAT_O2", "AHAT_I1", "AHAT_I2", "WHAT_FX", "WHAT_FZ", "WHAT_M"]
    assert ap.status.estimate.w_hat is not None
    assert [g.value for g in got[4:]] == [_f32(v) for v in ap.status.estimate.w_hat]
    st = replace(ap.status, estimate=PlantEstimate((5.0, 1.5), (0.4, -7.8), (1.25, -3.5, 0.125)))
    assert [g.value for g in _decoded(T.messages(NVF, st, HOME))[4:]] == [1.25, -3.5, 0.125]


@pytest.mark.parametrize("ctl", ["pid", "lqr"])
def test_nothing_for_a_law_without_estimates(ctl):
    ap = _flown({"CTL_TYPE": P.CONTROLLERS.index(ctl)})
    assert ap.controller_name == ctl and ap.status.armed and ap.last.control is not None
    assert ap.status.estimate is None and T.messages(NVF, ap.status, HOME) == [] and T.message(NVF, ap.status, HOME) is None


def test_nothing_before_the_first_control_tick():
    ap = Autopilot(P.ParamStore(), StartPlan(), None, "truth", (0.0, 10.0, 0.0, 0.0, 0.0))
    assert T.messages(NVF, ap.status, HOME) == []
    ap.tick(SensorFrame(0, 0.0, 0.0, -9.81, None, (), HOVER))     # a frame, but disarmed: no control tick
    assert not ap.status.armed and ap.status.estimate is None and T.messages(NVF, ap.status, HOME) == []


def test_a_change_of_law_drops_the_old_laws_estimates():
    ap = _flown()
    assert ap.status.estimate is not None
    v = ap.handle()
    assert v.submit(Disarm(force=True)).accepted                 # the law may change only disarmed
    ap.tick(SensorFrame(4000 * 40, 0.0, 0.0, -9.81, None, (), HOVER), v.take())
    assert not ap.status.armed and ap.status.estimate is not None   # the last estimates of the law in use
    ap.store.set("CTL_TYPE", P.CONTROLLERS.index("lqr"))
    ap.tick(SensorFrame(4000 * 41, 0.0, 0.0, -9.81, None, (), HOVER))
    assert ap.controller_name == "lqr" and ap.status.estimate is None and T.messages(NVF, ap.status, HOME) == []


@pytest.mark.parametrize("v", [math.nan, math.inf, -math.inf, 1e300, -1e39, 3.4e38])
def test_no_value_makes_the_encoder_raise(v):
    st = replace(_flown(ticks=2).status, estimate=PlantEstimate((v, v), (v, 1.0), (v, -v, v)))
    got = _decoded(T.messages(NVF, st, HOME))
    assert [g.name for g in got] == list(T.ESTIMATE_NAMES)
    for g in got:
        if math.isnan(v):
            assert math.isnan(g.value) or g.value == 1.0
        else:
            assert abs(g.value) <= 3.4028234663852886e38 and g.value != 0.0


def test_the_link_streams_them_all_each_period_and_the_interval_changes_that():
    """A GcsLink on loopback, streaming to a socket of the test's: the seven names in one period,
    at 1 Hz by default; SET_MESSAGE_INTERVAL(251, 0.25 s) from a peer, then -1 (off)."""
    ap = _flown({"CTL_WIND": 1})
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.2)
    link = GcsLink(ap.handle(), HOME, target=None)
    try:
        gcs = new_parser(255, 190)

        def heard(until_s: float, now: list) -> list:
            """Service the link at simulated wall times up to ``until_s``; the NAMED_VALUE_FLOATs heard."""
            names = []
            while now[0] <= until_s:
                link.service(now[0])
                now[0] += 0.05
            rx.settimeout(0.05)
            try:
                while True:
                    for msg in gcs.parse_buffer(rx.recv(65535)) or []:
                        if msg.get_type() == "NAMED_VALUE_FLOAT":
                            names.append(msg.name)
            except socket.timeout:
                pass
            return names

        # the test's socket becomes a peer by talking to the link: a command to stream 251 at 4 Hz
        cmd = gcs.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, NVF, 250000, 0, 0, 0, 0, 0)
        rx.sendto(pack(gcs, cmd), link.address)
        now = [time.monotonic()]            # (the link's clock; heard from within PEER_EXPIRY_S)
        names = heard(now[0] + 2.0, now)
        assert names.count("AHAT_O1") >= 8 and names[:7] == list(T.ESTIMATE_NAMES)   # 4 Hz for 2 s, all seven each time
        assert all(names.count(n) == names.count("AHAT_O1") for n in T.ESTIMATE_NAMES)
        cmd = gcs.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, NVF, 0, 0, 0, 0, 0, 0)
        rx.sendto(pack(gcs, cmd), link.address)
        heard(now[0] + 0.1, now)
        names = heard(now[0] + 4.0, now)                                           # the default: 1 Hz
        assert 3 <= names.count("AHAT_O1") <= 5 and names.count("WHAT_M") == names.count("AHAT_O1")
        cmd = gcs.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, NVF, -1, 0, 0, 0, 0, 0)
        rx.sendto(pack(gcs, cmd), link.address)
        heard(now[0] + 0.1, now)
        assert heard(now[0] + 3.0, now) == []                                     # off
    finally:
        link.close()
        rx.close()
