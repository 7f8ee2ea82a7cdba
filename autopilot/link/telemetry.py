"""Telemetry: a ``VehicleStatus`` turned into MAVLink messages (pure functions, no socket).

Streamed: ``HEARTBEAT``, ``SYS_STATUS``, ``EXTENDED_SYS_STATE``, ``ATTITUDE``,
``LOCAL_POSITION_NED``, ``GLOBAL_POSITION_INT``, ``HOME_POSITION``, ``MISSION_CURRENT``,
``GPS_RAW_INT``, ``VFR_HUD``, ``CURRENT_MODE`` (also at each mode change), at PX4's normal rates
(``DEFAULT_INTERVALS``, seconds). ``AVAILABLE_MODES`` on request. The HEARTBEAT says
``MAV_AUTOPILOT_PX4``: why, in ``tandem_common/modes.py``.

The controller's estimates go out as ``NAMED_VALUE_FLOAT`` (251, as ArduPilot streams its own
named values), at 1 Hz, several a period: one message per value, all of them each period
(``messages`` gives them; ``message`` gives one message per id). The names (``ESTIMATE_NAMES``):
``AHAT_O1``, ``AHAT_O2`` (``a_hat_out`` = ((m+m_p)/c_t, c_d/c_t)), ``AHAT_I1``, ``AHAT_I2``
(``a_hat_in`` = (I_yy/c_t, -m_p l_p g/c_t)) and, when the law has a wind estimate (``CTL_WIND``),
``WHAT_FX``, ``WHAT_FZ``, ``WHAT_M`` (``w_hat``: x force N, z force N, moment N m, before c_t).
Nothing for a law without estimates (pid, lqr), nor before the first control tick.

No value can make an encoder raise: ``message`` rounds with ``to_int`` (NaN to 0, infinities
to the largest integer) and clamps every field to its wire type with ``fit`` (an integer to its
range, a float to float32's), so a state of 1e30 m goes out as the nearest value the field can
carry instead of stopping the process in ``struct.pack``.
"""
from __future__ import annotations

import math

from tandem_common import modes as M

from ..messages import LandedState, VehicleStatus
from .mav import (MAV_MODE_PROPERTY_NOT_USER_SELECTABLE, MAVLINK_MSG_ID_CURRENT_MODE, MAVLink_available_modes_message,
                  MAVLink_current_mode_message, mavlink as m)

DEFAULT_INTERVALS = {
    m.MAVLINK_MSG_ID_HEARTBEAT: 1.0, m.MAVLINK_MSG_ID_SYS_STATUS: 1.0, m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    m.MAVLINK_MSG_ID_ATTITUDE: 1 / 15, m.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.2,
    m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.2, m.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
    m.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0, m.MAVLINK_MSG_ID_GPS_RAW_INT: 0.2, m.MAVLINK_MSG_ID_VFR_HUD: 0.25,
    MAVLINK_MSG_ID_CURRENT_MODE: 1.0, m.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 1.0,
}
A_OUT_NAMES = ("AHAT_O1", "AHAT_O2")          # a_hat_out[0], a_hat_out[1]
A_IN_NAMES = ("AHAT_I1", "AHAT_I2")           # a_hat_in[0], a_hat_in[1]
W_HAT_NAMES = ("WHAT_FX", "WHAT_FZ", "WHAT_M")   # w_hat: x force, z force, moment
ESTIMATE_NAMES = A_OUT_NAMES + A_IN_NAMES + W_HAT_NAMES
_LANDED = {LandedState.ON_GROUND: m.MAV_LANDED_STATE_ON_GROUND, LandedState.TAKEOFF: m.MAV_LANDED_STATE_TAKEOFF,
           LandedState.LANDING: m.MAV_LANDED_STATE_LANDING, LandedState.IN_AIR: m.MAV_LANDED_STATE_IN_AIR}
_MISSION_STATE = {"none": m.MISSION_STATE_NO_MISSION, "ready": m.MISSION_STATE_NOT_STARTED,
                  "active": m.MISSION_STATE_ACTIVE, "complete": m.MISSION_STATE_COMPLETE}


_INT_RANGES = {"int8_t": (-2 ** 7, 2 ** 7 - 1), "uint8_t": (0, 2 ** 8 - 1), "int16_t": (-2 ** 15, 2 ** 15 - 1),
               "uint16_t": (0, 2 ** 16 - 1), "int32_t": (-2 ** 31, 2 ** 31 - 1), "uint32_t": (0, 2 ** 32 - 1),
               "int64_t": (-2 ** 63, 2 ** 63 - 1), "uint64_t": (0, 2 ** 64 - 1)}
_FLT_MAX = 3.4028234663852886e38


def to_int(v: float) -> int:
    """``int(round(v))`` for any float: NaN gives 0, the infinities the largest 64-bit integers
    (``fit`` then clamps to the field)."""
    if v != v:
        return 0
    return int(round(min(max(v, -9.2e18), 9.2e18)))


def _fit_value(v, t: str):
    r = _INT_RANGES.get(t)
    if r is not None:
        if isinstance(v, int):
            return v if r[0] <= v <= r[1] else min(max(v, r[0]), r[1])
        return v
    if t == "float" and isinstance(v, float) and not -_FLT_MAX <= v <= _FLT_MAX and v == v:
        return math.copysign(_FLT_MAX, v)
    return v


def fit(msg):
    """``msg`` with every field clamped to what its wire type can carry (in place; returned)."""
    for name, t, n in zip(msg.fieldnames, msg.fieldtypes, msg.array_lengths):
        v = getattr(msg, name)
        if n and isinstance(v, list):
            setattr(msg, name, [_fit_value(e, t) for e in v])
        else:
            nv = _fit_value(v, t)
            if nv is not v:
                setattr(msg, name, nv)
    return msg


def time_boot_ms(st: VehicleStatus) -> int:
    """Simulated time since the start (the autopilot boots with the simulation)."""
    return int(st.t_us // 1000) & 0xFFFFFFFF


def heartbeat(st: VehicleStatus):
    base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (m.MAV_MODE_FLAG_SAFETY_ARMED if st.armed else 0)
    if st.mode != M.STANDBY:
        base |= m.MAV_MODE_FLAG_AUTO_ENABLED | m.MAV_MODE_FLAG_GUIDED_ENABLED | m.MAV_MODE_FLAG_STABILIZE_ENABLED
    state = m.MAV_STATE_ACTIVE if st.armed else m.MAV_STATE_STANDBY
    if not st.booted:
        state = m.MAV_STATE_BOOT          # no frame from the simulator yet
    if st.faults and st.armed or st.booted and not st.controlling:
        state = m.MAV_STATE_CRITICAL      # faults in flight, or no sensor frames: not controlling
    return m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, base,
                                       M.REPORTED.get(st.mode, 0), state, 3)


def current_mode(mode):
    """CURRENT_MODE: the standard mode where one fits, the custom mode the HEARTBEAT reports; the
    intended custom mode is not tracked (0, "not known")."""
    return MAVLink_current_mode_message(M.STANDARD.get(mode, M.STD_NON_STANDARD), M.REPORTED.get(mode, 0), 0)


def available_modes(index: int = 0) -> list:
    """AVAILABLE_MODES for the mode of this 1-based ``index``, or for every mode (0); [] for none."""
    n = len(M.AVAILABLE)
    out = []
    for i, (mode, selectable) in enumerate(M.AVAILABLE, 1):
        if index in (0, i):
            out.append(MAVLink_available_modes_message(
                n, i, M.STANDARD.get(mode, M.STD_NON_STANDARD), M.REPORTED[mode],
                0 if selectable else MAV_MODE_PROPERTY_NOT_USER_SELECTABLE, str(mode).encode()))
    return out


def home_position(home):
    return m.MAVLink_home_position_message(int(round(home.lat_deg * 1e7)), int(round(home.lon_deg * 1e7)),
                                           int(round(home.alt_m * 1000)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                           0.0, 0.0, 0.0)


def mission_current(st: VehicleStatus):
    n = st.mission_count
    state = _MISSION_STATE[st.mission_state]
    if st.mission_state == "active" and st.mode != M.MISSION:
        state = m.MISSION_STATE_PAUSED
    seq = min(st.mission_index, max(n - 1, 0))
    return m.MAVLink_mission_current_message(seq, n, state, 0)


def named_estimates(st: VehicleStatus) -> list:
    """The controller's latest estimates as ``NAMED_VALUE_FLOAT`` s, one per value (names: the
    module docstring); [] without estimates (pid, lqr, no control tick yet)."""
    est = st.estimate
    if est is None:
        return []
    values = [*zip(A_OUT_NAMES, est.a_out), *zip(A_IN_NAMES, est.a_in)]
    if est.w_hat is not None:
        values += zip(W_HAT_NAMES, est.w_hat)
    tb = time_boot_ms(st)
    return [m.MAVLink_named_value_float_message(tb, name.encode(), float(v)) for name, v in values]


def messages(mid: int, st: VehicleStatus, home) -> list:
    """The messages ``mid`` has to say now (several for ``NAMED_VALUE_FLOAT``; [] when there is
    nothing to say yet); every field fits its type."""
    if mid == m.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
        return [fit(msg) for msg in named_estimates(st)]
    msg = _message(mid, st, home)
    return [fit(msg)] if msg is not None else []


def message(mid: int, st: VehicleStatus, home):
    """The message ``mid`` now (for ``NAMED_VALUE_FLOAT`` the first of ``messages``), or None when
    there is nothing to say yet; every field fits its type."""
    got = messages(mid, st, home)
    return got[0] if got else None


def _message(mid: int, st: VehicleStatus, home):
    vs = st.state
    tb = time_boot_ms(st)
    if mid == m.MAVLINK_MSG_ID_HEARTBEAT:
        return heartbeat(st)
    if mid == MAVLINK_MSG_ID_CURRENT_MODE:
        return current_mode(st.mode)
    if mid == m.MAVLINK_MSG_ID_SYS_STATUS:
        present = (m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | m.MAV_SYS_STATUS_SENSOR_GPS)
        h = st.ekf
        healthy = m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL
        healthy |= m.MAV_SYS_STATUS_SENSOR_GPS if h.gps_fresh else 0
        healthy |= m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE if h.baro_fresh else 0
        if not st.controlling:                            # no sensor frames: none of them is healthy
            healthy = 0
        present |= m.MAV_SYS_STATUS_PREARM_CHECK          # QGroundControl's "ready to fly"
        healthy |= m.MAV_SYS_STATUS_PREARM_CHECK if st.booted and st.pre_arm_failure is None and st.controlling else 0
        # the fence is healthy unless breached (as ArduPilot reports an absent fence: healthy; a 0
        # here is read by MAVProxy as "fence breach")
        healthy |= 0 if st.fence_breached else m.MAV_SYS_STATUS_GEOFENCE
        return m.MAVLink_sys_status_message(present, present, healthy, 0, 16000, -1, -1, 0, 0, 0, 0, 0, 0)
    if mid == m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
        return m.MAVLink_extended_sys_state_message(m.MAV_VTOL_STATE_MC, _LANDED[st.landed_state])
    if mid == m.MAVLINK_MSG_ID_GPS_RAW_INT:
        g = st.gps
        if g is None:
            return None
        return m.MAVLink_gps_raw_int_message(g.t_us, g.fix_type, g.lat_e7, g.lon_e7, g.alt_mm, g.eph, g.epv,
                                             g.vel_cmps, g.cog_cdeg, g.satellites)
    if mid == m.MAVLINK_MSG_ID_HOME_POSITION:
        return home_position(home) if vs is not None else None
    if mid == m.MAVLINK_MSG_ID_MISSION_CURRENT:
        return mission_current(st) if vs is not None else None
    if vs is None:
        return None
    if mid == m.MAVLINK_MSG_ID_VFR_HUD:      # no airspeed sensor: ground speed in both fields
        gs = abs(vs.xd_mps)
        hdg = int(round(home.heading_deg + (180.0 if vs.xd_mps < -0.1 else 0.0))) % 360
        throttle = to_int(50.0 * (st.left + st.right)) if st.armed else 0
        return m.MAVLink_vfr_hud_message(gs, gs, hdg, throttle, home.alt_m + vs.z_m, vs.zd_mps)
    if mid == m.MAVLINK_MSG_ID_ATTITUDE:
        return m.MAVLink_attitude_message(tb, 0.0, vs.th_rad, math.radians(home.heading_deg), 0.0, vs.thd_radps, 0.0)
    n, e, d = home.vel_to_ned(vs.x_m, vs.z_m)   # position: the same rotation as velocity
    vn, ve, vd = home.vel_to_ned(vs.xd_mps, vs.zd_mps)
    if mid == m.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
        return m.MAVLink_local_position_ned_message(tb, n, e, d, vn, ve, vd)
    if mid == m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
        lat, lon, alt = home.to_global(vs.x_m, vs.z_m)
        hdg = int(round(home.heading_deg % 360.0 * 100)) % 36000
        return m.MAVLink_global_position_int_message(tb, to_int(lat * 1e7), to_int(lon * 1e7),
                                                     to_int(alt * 1000), to_int(vs.z_m * 1000),
                                                     to_int(vn * 100), to_int(ve * 100),
                                                     to_int(vd * 100), hdg)
    return None
