"""The controller's estimates as a ground station sees them: NAMED_VALUE_FLOAT over real UDP from
tandem sitl, read with pymavlink (the tandem pytest plugin's vehicle), in a hover with the
paper's adaptive law (``full``); SET_MESSAGE_INTERVAL(251) stopping them and bringing them back."""
import time

NVF = 251                                         # MAVLINK_MSG_ID_NAMED_VALUE_FLOAT
SLIDING_NAMES = {"AHAT_O1", "AHAT_O2", "AHAT_I1", "AHAT_I2"}     # (autopilot/link/telemetry.py names them)


def _named_values(v, wall_s: float, stop_when_all: set | None = None) -> list:
    """The NAMED_VALUE_FLOATs the vehicle sends in ``wall_s`` of wall time (or until each name of
    ``stop_when_all`` has come once after the first message read)."""
    got, end = [], time.monotonic() + wall_s
    while time.monotonic() < end:
        msg = v.client.recv(["NAMED_VALUE_FLOAT"], min(0.5, max(end - time.monotonic(), 0.01)))
        if msg is None:
            continue
        got.append(msg)
        if stop_when_all and stop_when_all <= {g.name for g in got}:
            break
    return got


def test_a_hover_streams_the_adaptive_estimates_and_the_interval_stops_them(tandem_vehicle):
    v = tandem_vehicle                            # scenario ground: the Table I vehicle, controller full
    assert int(v.param_get("CTL_TYPE")) == 0 and int(v.param_get("CTL_WIND")) == 0
    nominal = (v.param_get("VEH_MASS") + v.param_get("VEH_PAY_MASS")) / v.param_get("VEH_CT")   # (m + m_p)/c_t
    v.arm()
    v.takeoff(3.0)
    v.wait_altitude(3.0, timeout_s=30)
    t_air_s = v.sim_time_s
    v.wait_sim_s(5.0)                             # hovering: the outer law has found the weight

    got = _named_values(v, 5.0, stop_when_all=SLIDING_NAMES)
    assert {g.name for g in got} == SLIDING_NAMES, [g.name for g in got]       # no wind estimate: no WHAT_*
    last = {g.name: g for g in got}
    assert all(g.time_boot_ms / 1e3 > t_air_s for g in last.values())      # the estimates of the hover
    a_out1 = last["AHAT_O1"].value
    assert abs(a_out1 - nominal) < 0.25 * nominal, (a_out1, nominal)        # started at 0.5 x nominal (CTL_INIT_SCALE)
    assert 0.0 < last["AHAT_I1"].value and last["AHAT_I2"].value < 0.0      # I_yy/c_t > 0; -m_p l_p g/c_t < 0 (l_p > 0)
    # pymavlink keeps the latest of each name apart (NAMED_VALUE_FLOAT's instance field, which
    # MAVProxy's "graph NAMED_VALUE_FLOAT[AHAT_O1].value" reads)
    assert all(v.conn.messages[f"NAMED_VALUE_FLOAT[{n}]"].name == n for n in SLIDING_NAMES)

    assert v.client.set_interval(NVF, -1)[0] == 0                          # off (ACCEPTED)
    quiet = _named_values(v, 2.5)
    assert quiet == [], [g.name for g in quiet]
    assert v.wait_message("HEARTBEAT", timeout_s=10) is not None           # the link itself goes on
    assert v.client.set_interval(NVF, 5.0)[0] == 0                         # back, at 5 Hz
    again = _named_values(v, 3.0)
    assert {g.name for g in again} == SLIDING_NAMES
    assert sum(g.name == "AHAT_O1" for g in again) >= 6                    # more than the default 1 Hz
