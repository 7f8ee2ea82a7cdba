"""The failsafes over the real processes: simulator and autopilot as two programs, with a relay
between them on loopback (``gcs_tools.relay.ImpairedRelay``, lossless here) whose tap can take the
GPS away or rewrite the IMU's samples, and a ground station on the autopilot's MAVLink port.
Each failsafe is announced in ``STATUSTEXT``, seen in the telemetry's state (the ``SYS_STATUS``
health bits, the heartbeat's mode and state), and written to the flight log's
``/autopilot/events``. The same failsafes in lockstep, with their figures:
``tests/closed_loop/test_guarded_flights.py``."""
from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as m  # noqa: E402

from gcs_tools import missionfile as MF  # noqa: E402
from gcs_tools.client import Vehicle, local_port, open_connection  # noqa: E402
from gcs_tools.logs import Log  # noqa: E402
from gcs_tools.pytest_plugin import GroundStation  # noqa: E402
from gcs_tools.relay import ImpairedRelay  # noqa: E402
from tandem_common.mavlink import frame_spans, leading_u64  # noqa: E402

pytestmark = pytest.mark.sitl

HIL_SENSOR, HIL_GPS = m.MAVLINK_MSG_ID_HIL_SENSOR, m.MAVLINK_MSG_ID_HIL_GPS
GPS_BIT, FENCE_BIT = m.MAV_SYS_STATUS_SENSOR_GPS, m.MAV_SYS_STATUS_GEOFENCE
HOME_LAT, HOME_LON = 47.397742, 8.545594         # the ground scenario's home (x north)


class Tap:
    """The relay's tap on the frames to the autopilot: drops ``HIL_GPS`` while the frames' time is
    before ``gps_off_until_us``, and sets fields of ``HIL_SENSOR`` to values (``imu_fields``)
    while it is before ``imu_until_us`` (the frame packed again, CRC and all, by pymavlink)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.t_us = 0
        self.gps_off_until_us = -1
        self.imu_until_us, self.imu_fields = -1, {}
        self.gps_dropped = self.imu_rewritten = 0
        self._mav = m.MAVLink(None)

    def gps_off(self, s: float) -> None:
        with self.lock:
            self.gps_off_until_us = self.t_us + int(s * 1e6)

    def imu(self, fields: dict, s: float) -> None:
        with self.lock:
            self.imu_fields, self.imu_until_us = dict(fields), self.t_us + int(s * 1e6)

    def __call__(self, way: str, data: bytes) -> list:
        if way != "down":
            return [data]
        out = []
        with self.lock:
            for start, end, mid in frame_spans(data):
                frame = data[start:end]
                if mid == HIL_SENSOR:
                    self.t_us = leading_u64(frame, 0)
                    if self.t_us < self.imu_until_us:
                        frame = self._rewrite(frame)
                elif mid == HIL_GPS and self.t_us < self.gps_off_until_us:
                    self.gps_dropped += 1
                    continue
                out.append(frame)
        return [b"".join(out)] if out else []

    def _rewrite(self, frame: bytes) -> bytes:
        msg = self._mav.decode(bytearray(frame))
        for field, value in self.imu_fields.items():
            setattr(msg, field, value)
        packer = m.MAVLink(None, srcSystem=msg.get_srcSystem(), srcComponent=msg.get_srcComponent())
        packer.seq = msg.get_seq()
        self.imu_rewritten += 1
        return bytes(msg.pack(packer))


class Rig:
    """``ground`` with its wind: the two programs, the tapped relay and a ground station."""

    def __init__(self, tmp_path):
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.logs = tmp_path
        self.sim = subprocess.Popen([sys.executable, "-m", "simulator.app", "--scenario", "ground", "--seed", "0",
                                     "--port", "0", "--json", "--log", str(tmp_path / "sim.mcap"), "--timeout-s", "30"],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        self.ap = self.relay = self.v = None
        line = self.sim.stdout.readline()
        assert "listening on udp" in line, line
        self.tap = Tap()
        self.relay = ImpairedRelay(("127.0.0.1", int(line.split()[4].rsplit(":", 1)[1])), tap=self.tap)
        conn = open_connection("udpin:127.0.0.1:0")
        self.ap = subprocess.Popen([sys.executable, "-m", "autopilot.app", "--sim", f"127.0.0.1:{self.relay.port}",
                                    "--scenario", "ground", "--seed", "0", "--gcs", f"127.0.0.1:{local_port(conn)}",
                                    "--json", "--log", str(tmp_path / "autopilot.mcap")],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        self.v = GroundStation(Vehicle(conn=conn, timeout_s=30.0, gcs_heartbeat=True))
        self.v.stream_state()

    def stop(self) -> None:
        """Both programs ended (their logs closed), the relay and the station closed; again: nothing."""
        if self.v is not None:
            self.v.close()
            self.v = None
        procs = [p for p in (self.ap, self.sim) if p is not None]
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate()
        if self.relay is not None:
            self.relay.close()
            self.relay = None

    def failsafes(self) -> list[dict]:
        """The failsafe events of the autopilot's log (after ``stop``)."""
        return [r for r in Log(str(self.logs / "autopilot.mcap")).get("/autopilot/events") if r.get("kind") == "failsafe"]


@pytest.fixture
def rig(tmp_path):
    r = None
    try:
        r = Rig(tmp_path)
        yield r
    finally:
        if r is not None:
            r.stop()


def _health(v) -> int:
    return v.wait_message("SYS_STATUS", timeout_s=3.0).onboard_control_sensors_health


def _text(v, needle: str, timeout_s: float) -> str:
    """The whole STATUSTEXT containing ``needle`` (its MAVLink 2 chunks joined: read on a little)."""
    since = len(v.texts)
    v.wait_text(needle, timeout_s=timeout_s, since=since)
    v.wait_sim_s(0.3)
    return next(t for t in v.texts[since:] if needle in t)


def _up(v, alt_m: float = 5.0) -> None:
    v.arm()
    v.takeoff(alt_m)
    v.wait_altitude(alt_m, tol_m=0.3, timeout_s=40)
    v.wait_sim_s(2.0)


def test_gps_lost_then_back_and_a_geofence_breach_over_the_two_programs(rig):
    """In a 5 m hover: the GPS taken away for 4 s ("GPS lost": HOLD, the GPS health bit down, the
    vehicle within 1 m; then "GPS regained", the bit up); then an inclusion fence uploaded that
    leaves the vehicle outside it, with ``COM_FENCE_ACT`` 3 ("geofence breach": LAND, the
    geofence bit down until it is inside again, and the landing). All in the log's events (the
    return's action is ``nothing`` here: the fixes came back where the estimate was)."""
    v, tap = rig.v, rig.tap
    _up(v)
    assert _health(v) & GPS_BIT
    here = (v.seen.north_m, v.seen.alt_m)
    tap.gps_off(4.0)
    lost = _text(v, "GPS lost", timeout_s=5)
    assert "hold" in lost, lost
    v.wait_until(lambda s: s.mode == "HOLD", "HOLD", 2.0)
    assert not _health(v) & GPS_BIT
    v.wait_text("GPS regained", timeout_s=10)
    assert tap.gps_dropped > 20
    v.wait_sim_s(2.0)
    assert _health(v) & GPS_BIT
    s = v.seen
    assert s.armed and s.landed_state == "IN_AIR"
    assert abs(s.north_m - here[0]) < 1.0 and abs(s.alt_m - here[1]) < 1.0, (s.describe(), here)

    v.param_set("COM_FENCE_ACT", 3.0)
    # a circle of 2.5 m round (0, 1) m in the plane: home inside it, the 5 m hover outside
    fence = [MF.Item(3, m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, (2.5, 0.0, 0.0, 0.0), HOME_LAT, HOME_LON, 1.0)]
    assert v.upload_mission(fence, MF.FENCE) == (0, "accepted")
    breach = _text(v, "geofence breach", timeout_s=5)
    assert "outside the inclusion shape" in breach and breach.endswith("land"), breach
    v.wait_until(lambda s: s.mode == "LAND", "LAND", 2.0)
    assert not _health(v) & FENCE_BIT
    v.wait_disarmed(timeout_s=60)
    assert _health(v) & FENCE_BIT                     # on the ground at home: inside the fence again
    v.wait_sim_s(1.0)

    rig.stop()
    triggers = [(e["fields"]["trigger"], e["fields"]["action"]) for e in rig.failsafes()]
    assert [t for t, _ in triggers] == ["gps_lost", "gps_regained", "fence_breach", "fence_cleared"], triggers
    assert triggers[0][1] == "hold" and triggers[2][1] == "land", triggers


def test_an_estimator_thrown_out_of_its_envelope_in_flight_lands_over_the_two_programs(rig):
    """The GPS taken away in a 20 m hover and, for 5 s, the accelerometer reading 155 m/s^2 forward
    (inside a MEMS accelerometer's 16 g, so no sample is rejected) with the gyro reading 0: the
    estimated pitch stays where it was, so the estimated speed grows by about 155 m/s each second
    and passes the estimator's envelope (300 m/s) in about 2 s; the estimator resets, and the
    failsafe announces it and lands; the heartbeat says LAND, and the log has the event. (With the
    gyro left alone the vehicle tumbles on the estimate and the speed's growth depends on how: one
    CI run took more than 10 s. What the vehicle does meanwhile is not this test's: the
    closed-loop tests fly the guards' figures.)"""
    v, tap = rig.v, rig.tap
    _up(v, 20.0)
    tap.gps_off(12.0)
    tap.imu({"xacc": 155.0, "ygyro": 0.0}, 5.0)
    text = _text(v, "estimator reset", timeout_s=6)
    assert "envelope" in text and text.endswith(": land"), text
    assert tap.imu_rewritten > 100
    v.wait_until(lambda s: s.mode == "LAND", "LAND", 2.0)
    rig.stop()
    fs = [(e["fields"]["trigger"], e["fields"]["action"]) for e in rig.failsafes()]
    assert ("estimator_reset", "land") in fs, fs
