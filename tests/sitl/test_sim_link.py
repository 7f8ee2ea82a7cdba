"""tandem-sim as a process over real UDP with a scripted peer: lockstep, losses, bad input, exits."""
import hashlib
import math
import time

import pytest

from simpeer import Peer, finish, mavlink, start_sim

HOVER_U = 5.0 * 9.81 / 2 / 80.0   # Table I hover command, fraction of T_max


def _hover(peer):
    return lambda k, msgs, s: [peer.actuators(s.time_usec, HOVER_U, HOVER_U)]


def test_lockstep_frames_sensors_and_truth():
    p, port = start_sim("--scenario", "hover", "--duration-s", "2", "--set", "initial.z_m=10")
    peer = Peer(port)
    got = peer.run(_hover(peer))
    code, summary, err = finish(p)
    assert code == 0, err
    frames = [m for d in got for m in d if m.get_type() == "HIL_SENSOR"]
    truth = [m for d in got for m in d if m.get_type() == "HIL_STATE_QUATERNION"]
    gps = [m for d in got for m in d if m.get_type() == "HIL_GPS"]
    assert len(frames) == 500 == summary["frames"]          # 2 s at 250 Hz, each answered
    assert [f.time_usec for f in frames] == [4000 * k for k in range(500)]
    assert len(truth) == 500 and [t.time_usec for t in truth] == [f.time_usec for f in frames]
    assert all(f.fields_updated & 0x3F == 0x3F for f in frames)                # IMU every frame
    baro = [k for k, f in enumerate(frames) if f.fields_updated & 0x800]
    assert baro[:3] == [0, 5, 10] and len(baro) == 100                         # 50 Hz
    assert 18 <= len(gps) <= 20                                                # 10 Hz, 0.1 s late
    assert gps[0].time_usec == 0                                               # carries its sample time
    # at hover thrust in the air the vehicle stays put: accelerometer about -g, altitude 10 m
    zacc = sum(f.zacc for f in frames) / len(frames)
    assert zacc == pytest.approx(-9.81, abs=0.3)
    assert truth[-1].alt == pytest.approx((488.0 + 10.0) * 1000, abs=5)
    assert abs(frames[-1].pressure_alt - 498.0) < 0.6
    assert summary["resends"] == 0 and summary["late_replies"] == 0 and not summary["crashed"]
    peer.close()


def test_a_dropped_frame_or_reply_is_resent_and_the_run_completes():
    p, port = start_sim("--scenario", "hover", "--duration-s", "1", "--resend-s", "0.1")
    peer = Peer(port)
    seen = []

    def policy(k, msgs, s):
        seen.append(s.time_usec)
        if k in (10, 11):      # ignore frame 10 (a lost frame) and its resend (a lost reply)
            return []
        if k == 40:            # the reply sent twice: the second is a duplicate
            return [peer.actuators(s.time_usec, HOVER_U, HOVER_U)] * 2
        if k == 60:            # a stale reply first: late
            return [peer.actuators(s.time_usec - 8000, 0.9, 0.9), peer.actuators(s.time_usec, HOVER_U, HOVER_U)]
        return [peer.actuators(s.time_usec, HOVER_U, HOVER_U)]

    peer.run(policy)
    code, summary, err = finish(p)
    assert code == 0, err
    assert seen[10] == seen[11] == seen[12] == 40000      # the same frame came three times
    # (a slow peer on a loaded machine may cause more resends, and then more duplicates)
    assert summary["frames"] == 250 and summary["resends"] >= 2
    assert summary["duplicate_replies"] >= 1 and summary["late_replies"] >= 1
    peer.close()


def test_bad_packets_nan_and_out_of_range_controls_are_counted_not_fatal():
    p, port = start_sim("--scenario", "hover", "--duration-s", "0.4")
    peer = Peer(port)
    hb = mavlink.MAVLink_heartbeat_message(2, 0, 0, 0, 3, 3).pack(peer.mav)

    def policy(k, msgs, s):
        good = peer.actuators(s.time_usec, HOVER_U, HOVER_U)
        if k == 3:
            return [b"\xfd\x01garbage that is not mavlink", good]
        if k == 4:
            raw = good.pack(peer.mav)
            return [raw[:-5], good]                      # truncated, then the real one
        if k == 5:
            raw = bytearray(good.pack(peer.mav)); raw[12] ^= 0xFF
            return [bytes(raw), good]                    # bad CRC
        if k == 6:
            return [peer.actuators(s.time_usec, math.nan, math.inf)]
        if k == 7:
            return [peer.actuators(s.time_usec, 2.0, -1.0)]
        if k == 8:
            return [mavlink.MAVLink_param_request_list_message(1, 1), good]
        return [hb + good.pack(peer.mav)]               # two messages in one datagram
    peer.run(policy)
    code, summary, err = finish(p)
    assert code == 0, err
    assert summary["frames"] == 100
    assert summary["bad_packets"] >= 3
    assert summary["non_finite_controls"] == 2 and summary["clamped_controls"] == 2
    assert summary["other_messages"] == 1
    assert "Traceback" not in err
    peer.close()


def test_silence_ends_the_run_with_a_clear_message_and_exit_3():
    p, port = start_sim("--scenario", "hover", "--duration-s", "10", "--timeout-s", "0.5", "--resend-s", "0.1")
    peer = Peer(port)
    peer.run(lambda k, msgs, s: [peer.actuators(s.time_usec, 0, 0)] if k < 20 else [], max_frames=21)
    code, summary, err = finish(p)
    assert code == 3
    assert "autopilot silent for 0.5 s" in err and "Traceback" not in err
    assert summary["frames"] == 20 and summary["resends"] >= 3
    peer.close()


def test_no_autopilot_at_all():
    p, _ = start_sim("--scenario", "hover", "--wait-s", "0.3")
    code, summary, err = finish(p)
    assert code == 3 and "no autopilot within 0.3 s" in err


def _closed_loop_stream(seed: int) -> str:
    """A peer whose commands depend on what it senses: same seed, same flight, bit for bit."""
    p, port = start_sim("--scenario", "paper-appendix", "--seed", str(seed), "--duration-s", "1")
    peer = Peer(port)
    h = hashlib.sha256()

    def policy(k, msgs, s):
        for m in msgs:
            h.update(m.get_msgbuf()[10:-2])      # payloads, without sequence numbers and CRC
        u = 0.4 + 0.02 * (s.zacc + 9.81) - 0.05 * s.ygyro
        return [peer.actuators(s.time_usec, u + 0.01 * s.xacc, u - 0.01 * s.xacc)]
    peer.run(policy)
    code, summary, err = finish(p)
    assert code == 0, err
    peer.close()
    return h.hexdigest()


def test_same_seed_same_flight_bit_for_bit():
    a, b, c = _closed_loop_stream(3), _closed_loop_stream(3), _closed_loop_stream(4)
    assert a == b and a != c


def test_realtime_mode_paces_to_the_wall_clock():
    p, port = start_sim("--scenario", "hover", "--duration-s", "1", "--realtime", "--speed", "4")
    peer = Peer(port)
    t0 = time.perf_counter()
    peer.run(_hover(peer))
    wall = time.perf_counter() - t0
    code, summary, err = finish(p)
    assert code == 0, err
    assert summary["frames"] == 250
    assert wall >= 0.9 * 1.0 / 4          # a second of flight at 4x takes at least ~0.25 s
    peer.close()


def test_broken_scenario_exits_2_with_one_line_naming_file_key_value(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[wind]\nintensity = -1.0\n")
    p = __import__("subprocess").run([__import__("sys").executable, "-m", "simulator.app", "--scenario", str(bad)],
                                     capture_output=True, text=True, timeout=30)
    assert p.returncode == 2
    lines = [l for l in p.stderr.splitlines() if l.strip()]
    assert len(lines) == 1
    assert str(bad) in lines[0] and "wind.intensity" in lines[0] and "-1.0" in lines[0]
