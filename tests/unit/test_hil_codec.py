"""The HIL link's precompiled packing (``tandem_common.mavlink.Packer``) gives pymavlink's bytes,
and the fast decoder reads the replies as pymavlink's parser does; both links' codecs use them."""
from __future__ import annotations

import math
import random
from dataclasses import replace

import pytest

from autopilot.link.hil import HilCodec as AutopilotCodec
from simulator.link import HilCodec as SimCodec
from simulator.link import _i16, FIELDS_BARO, FIELDS_IMU, GRAVITY_MG
from simulator.sensors import BaroSample, GpsFix, ImuSample
from tandem_common.geo import PlaneFrame
from tandem_common.mavlink import FastDecoder, Packer, mavlink, new_parser, pack, parse_datagram


def _reference_frame(mav, kept: dict, t_us, state, f_body, imu, baro, gps, truth_global, truth_vel_ned, yaw, cog_cdeg):
    """The frame as the simulator encoded it before the packer: pymavlink messages reused frame
    after frame (``kept``), packed by pymavlink's generic encoder."""
    s = kept.setdefault("sensor", mavlink.MAVLink_hil_sensor_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                                      0.0, 0.0, 0.0, 0.0, 0, 0))
    tr = kept.setdefault("truth", mavlink.MAVLink_hil_state_quaternion_message(0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                                                                0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    g = kept.setdefault("gps", mavlink.MAVLink_hil_gps_message(0, 3, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 10, 0, 0))
    _, _, th, _, _, thd, _, _ = state
    tr.time_usec = t_us
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    cp, sp = math.cos(0.5 * th), math.sin(0.5 * th)
    tr.attitude_quaternion = [cy * cp, -sy * sp, cy * sp, sy * cp]
    tr.pitchspeed = thd
    lat, lon, alt = truth_global
    tr.lat, tr.lon, tr.alt = int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000.0))
    vn, ve, vd = truth_vel_ned
    tr.vx, tr.vy, tr.vz = _i16(vn * 100.0), _i16(ve * 100.0), _i16(vd * 100.0)
    tr.true_airspeed = tr.ind_airspeed = min(int(math.sqrt(vn * vn + ve * ve + vd * vd) * 100.0), 65535)
    tr.xacc, tr.zacc = _i16(f_body[0] * GRAVITY_MG), _i16(f_body[1] * GRAVITY_MG)
    parts = [pack(mav, tr)]
    if gps is not None:
        g.time_usec = gps.sample_time_us
        g.lat, g.lon = int(round(gps.lat_deg * 1e7)), int(round(gps.lon_deg * 1e7))
        g.alt = int(round(gps.alt_m * 1000.0))
        g.eph, g.epv = min(int(round(gps.eph_m * 100.0)), 65534), min(int(round(gps.epv_m * 100.0)), 65534)
        vn, ve, vd = gps.vel_ned_mps
        g.vn, g.ve, g.vd = _i16(vn * 100.0), _i16(ve * 100.0), _i16(vd * 100.0)
        gs = math.hypot(vn, ve)
        g.vel = min(int(round(gs * 100.0)), 65534)
        g.cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100.0)) % 36000 if gs > 0.2 else cog_cdeg
        parts.append(pack(mav, g))
    s.time_usec = t_us
    s.xacc, s.zacc, s.ygyro = imu.fx_mps2, imu.fz_mps2, imu.gyro_y_radps
    fields = FIELDS_IMU
    if baro is not None:
        s.abs_pressure, s.pressure_alt, s.temperature = baro.pressure_hpa, baro.alt_m, baro.temperature_degc
        fields |= FIELDS_BARO
    s.fields_updated = fields
    parts.append(pack(mav, s))
    return b"".join(parts)


@pytest.mark.parametrize("heading_deg", [0.0, 37.5, 271.0])
def test_the_simulators_frames_are_pymavlinks_bytes(heading_deg):
    rng = random.Random(int(heading_deg))
    codec = SimCodec(heading_deg)
    ref_mav, kept = new_parser(codec.mav.srcSystem, codec.mav.srcComponent), {}
    yaw, cog = math.radians(heading_deg), int(round((heading_deg % 360.0) * 100.0))
    for k in range(600):                  # > 256 frames: the sequence number wraps
        u = rng.uniform
        big = 1e3 if k % 7 == 0 else 1.0  # now and then past the int16 fields' range (clamped)
        state = (u(-50, 50), u(0, 30), u(-1, 1), u(-9, 9) * big, u(-9, 9) * big, u(-3, 3), 5.0, 5.0)
        f_body = (u(-20, 20) * big, u(-30, 10) * big)
        imu = ImuSample(u(-20, 20), u(-30, 10), u(-3, 3))
        baro = BaroSample(u(900, 1100), u(-10, 600), u(-20, 40)) if k % 5 == 0 else None   # baro fields keep
        gps = None                                                                        # the last reading
        if k % 10 == 3:
            slow = k % 20 == 3                                     # below 0.2 m/s: the heading's course
            vel = (u(-0.1, 0.1), u(-0.1, 0.1), u(-1, 1)) if slow else (u(-15, 15), u(-15, 15), u(-3, 3))
            gps = GpsFix(k * 4000 - 1000, 47.39 + u(-1e-3, 1e-3), 8.54 + u(-1e-3, 1e-3), u(400, 600), vel,
                         u(0.3, 900.0), u(0.5, 900.0))
        glob = (47.39 + u(-1e-3, 1e-3), 8.54 + u(-1e-3, 1e-3), u(400, 600))
        ned = (u(-15, 15) * big, u(-15, 15), u(-5, 5))
        got = codec.encode_frame(k * 4000, state, f_body, imu, baro, gps, glob, ned)
        want = _reference_frame(ref_mav, kept, k * 4000, state, f_body, imu, baro, gps, glob, ned, yaw, cog)
        assert got == want, k
    assert codec.mav.seq == ref_mav.seq


def test_the_autopilots_replies_are_pymavlinks_bytes_and_the_simulator_reads_them():
    rng = random.Random(3)
    codec = AutopilotCodec(PlaneFrame(47.39, 8.54, 488.0, 0.0), 7)
    ref = new_parser(7, mavlink.MAV_COMP_ID_AUTOPILOT1)
    sim = SimCodec()
    for k in range(300):
        left, right = (0.0, 0.0) if k % 11 == 0 else (rng.uniform(0, 1), rng.uniform(0, 1))
        armed = k % 3 != 0
        got = codec.actuators(k * 4000, left, right, armed)
        want = pack(ref, mavlink.MAVLink_hil_actuator_controls_message(
            k * 4000, [left, right] + [0.0] * 14, mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0, 0))
        assert got == want, k
        fast = sim.replies(got)
        slow, bad = parse_datagram(new_parser(1, 1), got)
        assert bad == 0 and fast == [(m.time_usec, m.controls, m.mode) for m in slow]
    assert sim.stats.bad_packets == sim.stats.other_messages == 0


def test_the_packer_trims_as_pymavlink_does_and_refuses_a_signing_link():
    mav, ref = new_parser(1, 1), new_parser(1, 1)
    p = Packer(mavlink.MAVLink_hil_sensor_message)
    zeros = (0,) + (0.0,) * 13 + (0, 0)
    assert p.pack(mav, *zeros) == pack(ref, mavlink.MAVLink_hil_sensor_message(*zeros))   # one payload byte kept
    mav.signing.sign_outgoing = True
    with pytest.raises(ValueError, match="HIL_SENSOR"):
        p.pack(mav, *zeros)


def test_the_simulators_replies_fall_back_to_pymavlink_for_what_the_fast_path_cannot_vouch_for():
    ap = new_parser(1, mavlink.MAV_COMP_ID_AUTOPILOT1)
    reply = pack(ap, mavlink.MAVLink_hil_actuator_controls_message(4000, [0.5, 0.25] + [0.0] * 14, 128, 0))
    off = pack(ap, mavlink.MAVLink_heartbeat_message(2, 0, 0, 0, mavlink.MAV_STATE_POWEROFF, 3))
    other = pack(ap, mavlink.MAVLink_statustext_message(6, b"hello", 0, 0))
    sim = SimCodec()
    assert sim.replies(reply + other) == [(4000, [0.5, 0.25] + [0.0] * 14, 128)] and sim.stats.other_messages == 1
    broken = bytearray(reply)
    broken[12] ^= 0x01
    assert sim.replies(bytes(broken)) == [] and sim.stats.bad_packets == 1          # bad CRC: counted, not read
    assert not sim.peer_ended and sim.replies(off) == [] and sim.peer_ended        # the fast path's heartbeat
    d = FastDecoder([mavlink.MAVLink_hil_actuator_controls_message])
    assert d.decode(reply[:-1]) is None and d.decode(b"\xfe" + reply[1:]) is None    # truncated, MAVLink 1


def test_frames_and_replies_carried_in_process_are_what_the_bytes_decode_to():
    """The in-process lockstep's fused hand-over (``frame_carried`` -> ``decode_carried``, and
    ``actuators_carried``) gives the ``SensorFrame`` (its GPS fix in) and the reply that packing the
    datagram and decoding it give, to the last bit (compared by ``repr``: the sign of a zero
    counts), with or without GPS, baro and out-of-range fields; without the truth message the same
    frame less its ``truth``; the sequence numbers and counters as the byte path leaves them."""
    rng = random.Random(13)
    home = PlaneFrame(47.39, 8.54, 488.0, 37.5)
    sim, sim_bytes = SimCodec(37.5), SimCodec(37.5)
    ap, ap_bytes = AutopilotCodec(home, 7), AutopilotCodec(home, 7)
    for k in range(400):
        u = rng.uniform
        big = 1e3 if k % 7 == 0 else 1.0
        state = (u(-50, 50) * big, u(0, 30), u(-1, 1), u(-9, 9) * big, u(-9, 9), 0.0 if k % 13 == 0 else u(-3, 3),
                 5.0, 5.0)
        imu = ImuSample(u(-20, 20) * big, -0.0 if k % 17 == 0 else u(-30, 10), 0.0 if k % 9 == 0 else u(-3, 3))
        baro = BaroSample(u(400, 600), u(900, 1100), u(-20, 40)) if k % 5 == 0 else None
        gps = (GpsFix(k * 4000 - 1000, 47.39 + u(-1e-3, 1e-3), 8.54 + u(-1e-3, 1e-3), u(400, 600),
                      (u(-15, 15) * big, u(-15, 15), u(-3, 3)), u(0.3, 900.0), u(0.5, 900.0)) if k % 10 == 3 else None)
        f_body = (u(-20, 20) * big, u(-30, 10))
        truth = k % 4 != 1
        data = sim_bytes.encode_frame(k * 4000, state, f_body, imu, baro, gps, home.to_global(state[0], state[1]),
                                      home.vel_to_ned(state[3], state[4], 0.0))
        got = ap_bytes.decode_datagram(data)
        want = got.frame if not got.gps else replace(got.frame, gps=tuple(got.gps))
        if not truth:
            want = replace(want, truth=None)
        assert want.gps == (() if gps is None else want.gps) and (want.truth is not None) == truth
        carried = ap.decode_carried(sim.frame_carried(k * 4000, state, f_body, imu, baro, gps, home, truth))
        assert repr(carried) == repr(want), k
        left, right = (0.0, -0.0) if k % 11 == 0 else (u(-0.5, 1.5), u(0, 1) * big)
        armed = k % 3 != 0
        [(t, controls, mode)] = sim_bytes.replies(ap_bytes.actuators(k * 4000, left, right, armed))
        assert repr(ap.actuators_carried(k * 4000, left, right, armed)) == repr((t, tuple(controls[:2]), mode)), k
    assert sim.mav.seq == sim_bytes.mav.seq and ap.mav.seq == ap_bytes.mav.seq
    assert ap.stats == ap_bytes.stats
    with pytest.raises(OverflowError):                       # beyond float32: both paths refuse it
        ap_bytes.actuators(0, 1e39, 0.0, True)
    with pytest.raises(OverflowError):
        ap.actuators_carried(0, 1e39, 0.0, True)


def test_the_carried_sensor_message_keeps_the_last_baro_whichever_path_took_it():
    """``frame_carried`` builds HIL_SENSOR from float32 copies of the baro fields, kept between
    readings: on a codec that also packed a datagram (``encode_frame`` took the last reading), the
    next carried frame without a reading still sends that reading, as the datagram would."""
    home = PlaneFrame(47.39, 8.54, 488.0, 0.0)
    state, f_body = (1.0, 20.0, 0.1, 0.5, -0.2, 0.01, 24.0, 24.0), (0.3, -9.7)
    imu = ImuSample(0.123456789, -9.87654321, 0.0123456789)
    tg, tv = home.to_global(state[0], state[1]), home.vel_to_ned(state[3], state[4], 0.0)
    st = mavlink.MAVLink_hil_sensor_message.unpacker
    mixed = SimCodec(0.0)
    for k, baro in enumerate((BaroSample(508.123456789, 954.987654321, 11.6969), None,
                              BaroSample(509.5, 953.25, 11.5), None)):
        want = st.unpack(st.pack(*SimCodec._sensor_values(mixed, k * 4000, imu, baro)))   # (state kept)
        if k % 2 == 0:      # the datagram's path takes the reading, the carried path sends it on
            mixed.encode_frame(k * 4000, state, f_body, imu, baro, None, tg, tv)
        else:
            assert repr(mixed.frame_carried(k * 4000, state, f_body, imu, baro, None, home, False)[2]) == repr(want)


def test_the_fast_decoders_builders_group_arrays_as_the_segments_say():
    """``FastDecoder``'s per-kind builders (``_builder``) give the message ``kind(*_grouped(vals,
    segments))`` gives, field for field, for every kind with an array field the links decode
    (HIL_STATE_QUATERNION's quaternion in the middle, HIL_ACTUATOR_CONTROLS' controls)."""
    from tandem_common.mavlink import _builder, _grouped
    for cls, segments in ((mavlink.MAVLink_hil_state_quaternion_message, ((0, 1, False), (1, 5, True), (5, 19, False))),
                          (mavlink.MAVLink_hil_actuator_controls_message, ((0, 2, False), (2, 18, True), (18, 19, False)))):
        d = FastDecoder([cls])
        kind = d._kinds[cls.id][3]
        vals = tuple(float(i) + 0.25 for i in range(segments[-1][1]))
        built = d._kinds[cls.id][4](vals)               # the builder decode uses for this kind
        assert built == kind(*_grouped(vals, segments)) == _builder(kind, segments)(vals)
        assert type(built) is kind and [type(v) for v in built] == [type(v) for v in kind(*_grouped(vals, segments))]


def test_frame_spans_walk_a_datagram_by_its_headers_and_leading_u64_reads_a_trimmed_time():
    """tandem_common.mavlink.frame_spans (the relays' and taps' walk over a datagram's frames) and
    leading_u64 (a time_usec sent first, its trailing zero bytes trimmed by MAVLink 2)."""
    from tandem_common.mavlink import frame_spans, leading_u64, mavlink, new_parser, pack
    mav = new_parser(1, 1)
    a = pack(mav, mavlink.MAVLink_system_time_message(256, 7))       # time_unix_usec 256: trimmed
    b = pack(mav, mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
    spans = list(frame_spans(a + b))
    assert spans == [(0, len(a), mavlink.MAVLINK_MSG_ID_SYSTEM_TIME),
                     (len(a), len(a) + len(b), mavlink.MAVLINK_MSG_ID_HEARTBEAT)]
    assert leading_u64(a, 0) == 256
    assert list(frame_spans(b"\x00" + a)) == [] and list(frame_spans(a[:5])) == []
