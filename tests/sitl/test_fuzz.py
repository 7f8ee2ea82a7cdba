"""A fuzz suite for both links against the real processes over loopback UDP, with hypothesis
(derandomized: the same examples every run, no example database).

The ground-station link: a vehicle hovering at 5 m (``tandem sitl ground``, lockstep as fast as
it goes, ``MAV_GCS_ENFORCE 1``) gets batches of random bytes, MAVLink-shaped frames (random
payloads, unknown ids, bad CRCs, truncated, flagged signed), messages of every type of the common
dialect with drawn fields (NaN, inf, extremes) from other system ids, messages from the ground
station's system id to other targets, reads and hostile values from the ground station itself,
and floods. The HIL link: a relay between simulator and autopilot rewrites frames both ways
(non-finite and out-of-range sensor values, frame times that jump, garbage, truncation, foreign
messages, actuator commands no rotor can take) and a stranger writes to the simulator's port.

After every batch the vehicle still hovers where it was (within 0.5 m), armed in HOLD, its
telemetry flows, it answers a PARAM_REQUEST_READ with the value in force, and no handler failed
(a "not handled" STATUSTEXT). The message generators are bench/fuzz.py's (``python bench/fuzz.py``
sends 1,000,000 of them)."""
from __future__ import annotations

import collections
import importlib.util
import math
import os
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as m  # noqa: E402

from gcs_tools.relay import ImpairedRelay  # noqa: E402
from simpeer import start_sim  # noqa: E402
from tandem_common.children import stop as stop_children  # noqa: E402

pytestmark = pytest.mark.sitl

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("fuzzgen", ROOT / "bench" / "fuzz.py")
F = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(F)

HOVER_ALT_M = 5.0
BOUND_M = 0.5
WATCHED = ("CTL_K_Z", "CTL_K_X", "VEH_TMAX", "COM_GCS_TO", "NAV_MAX_DIST", "MAV_GCS_ENFORCE")


def fuzz_settings(n: int):
    return settings(max_examples=n, derandomize=True, deadline=None, database=None, print_blob=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.filter_too_much])


# -- hypothesis strategies over bench/fuzz.py's field specs ------------------------------------------

EXTREME_FLOATS = st.sampled_from(F.FLOAT_EXTREMES)


def value_of(spec):
    if spec[0] == "f":
        return st.one_of(EXTREME_FLOATS, st.floats(width=32))
    if spec[0] == "i":
        lo, hi = spec[1], spec[2]
        return st.one_of(st.sampled_from((lo, hi, 0, 1)), st.integers(lo, hi))
    if spec[0] == "c":
        return st.binary(max_size=spec[1])
    raise ValueError(spec)


@st.composite
def message(draw, classes, fields=None):
    """A message of one of ``classes`` with drawn fields; ``fields(cls, draw)`` fixes some."""
    cls = draw(st.sampled_from(classes))
    fixed = fields(cls, draw) if fields else {}
    return F.build(cls, lambda spec: draw(value_of(spec)), fixed)


def packed(msg, sysid: int) -> bytes:
    mav = m.MAVLink(None, srcSystem=sysid, srcComponent=190)
    return msg.pack(mav)


@st.composite
def frame(draw):
    """MAVLink-shaped bytes: a header with a known or unknown id, a drawn payload, a right or
    wrong CRC, cut short or flagged signed."""
    known = draw(st.booleans())
    msgid = draw(st.sampled_from(sorted(F.KNOWN_IDS))) if known else draw(
        st.integers(0, 2 ** 24 - 1).filter(lambda i: i not in F.KNOWN_IDS))
    payload = draw(st.binary(max_size=255))
    extra = m.mavlink_map[msgid].crc_extra if known and draw(st.booleans()) else draw(st.integers(0, 255))
    signed = draw(st.booleans())
    data = F.raw_frame(msgid, payload, draw(st.integers(0, 255)), draw(st.integers(0, 255)),
                       draw(st.integers(0, 255)), extra, flags=1 if signed else 0)
    if signed:
        data += draw(st.binary(min_size=13, max_size=13))
    cut = draw(st.integers(0, len(data)))
    return data[:cut] if draw(st.booleans()) else data


# -- the vehicle and its checks ---------------------------------------------------------------------

class Target:
    def __init__(self, v, n_sockets: int = 8):
        self.v = v
        host, port = v.run.vehicle_addr.rsplit(":", 1)
        self.addr = (host, int(port))
        self.socks = []
        for _ in range(n_sockets):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            self.socks.append(s)
        self.k = 0
        self.sent = 0
        self.batches = 0
        self.hover = None
        self.params: dict[str, float] = {}

    def send(self, datagrams) -> None:
        for d in datagrams:
            if not d:
                continue
            try:
                self.socks[self.k % len(self.socks)].sendto(d, self.addr)
            except OSError:
                pass
            self.k += 1
            self.sent += 1

    def still_flying(self, what: str) -> None:
        """The vehicle hovers where it was, armed in HOLD, streams, answers a parameter read."""
        __tracebackhide__ = True
        v = self.v
        self.batches += 1
        for name, value in self.params.items():                 # PARAM_REQUEST_READ, the value in force
            got = v.param_get(name)
            assert got == value, f"after {what}: {name} = {got}, was {value}"
        n0 = v._heard.get("LOCAL_POSITION_NED", 0)
        v.wait_until(lambda s: v._heard.get("LOCAL_POSITION_NED", 0) > n0 + 2, "telemetry", 2.0,
                     wall_timeout_s=10.0)
        s = v.seen
        dev = math.hypot(s.north_m - self.hover[0], s.alt_m - self.hover[1])
        assert dev < BOUND_M, f"after {what}: {dev:.2f} m from the hover ({s.describe()})"
        assert s.armed and s.mode == "HOLD", f"after {what}: {s.describe()}"
        bad = [t for t in v.texts if "not handled" in t]
        assert not bad, f"after {what}: {bad}"


@pytest.fixture(scope="module")
def target(tandem_sitl_module):
    v = tandem_sitl_module("ground", upload=False, params={"MAV_GCS_ENFORCE": 1})
    v.arm()
    v.takeoff(HOVER_ALT_M)
    v.wait_altitude(HOVER_ALT_M, tol_m=0.1, timeout_s=30)
    v.wait_mode("HOLD", timeout_s=30)
    v.wait_sim_s(3.0)
    t = Target(v)
    t.hover = (v.seen.north_m, v.seen.alt_m)
    t.params = {name: v.param_get(name) for name in WATCHED}
    assert t.params["MAV_GCS_ENFORCE"] == 1.0
    yield t
    for s in t.socks:
        s.close()


@fuzz_settings(40)
@given(batch=st.lists(st.binary(min_size=1, max_size=400), min_size=1, max_size=30))
def test_random_bytes(target, batch):
    target.send(batch)
    target.still_flying(f"{len(batch)} datagrams of random bytes")


@fuzz_settings(40)
@given(batch=st.lists(frame(), min_size=1, max_size=20), glue=st.booleans())
def test_mavlink_shaped_frames(target, batch, glue):
    """Known and unknown ids, right and wrong CRCs, cut short, flagged signed (the vehicle has no
    key: dropped); ``glue``: all in one datagram."""
    target.send([b"".join(batch)] if glue else batch)
    target.still_flying(f"{len(batch)} MAVLink-shaped frames")


def _stranger_fields(cls, draw):
    return {}


@fuzz_settings(60)
@given(batch=st.lists(st.tuples(message(F.ALL_TYPES, _stranger_fields),
                                st.one_of(st.integers(0, 254), st.sampled_from((0, 1, 245, 254)))),
                      min_size=1, max_size=12))
def test_any_message_with_drawn_fields_from_another_system_id(target, batch):
    """Every type of the common dialect, every field drawn (NaN, inf, extremes, any target), from
    a system id that is not the ground station's: what changes anything is refused
    (MAV_GCS_ENFORCE 1), what reads is answered, nothing fails."""
    target.send([packed(msg, sysid) for msg, sysid in batch])
    target.still_flying("messages from " + ", ".join(f"{msg.get_type()} (system {sysid})" for msg, sysid in batch))


def _other_target(cls, draw):
    return {"target_system": draw(st.integers(2, 255))}


@fuzz_settings(40)
@given(batch=st.lists(message(F.TARGETED, _other_target), min_size=1, max_size=12))
def test_messages_for_another_vehicle_from_the_ground_station(target, batch):
    """The ground station's own system id, a target system that is not this vehicle: ignored."""
    target.send([packed(msg, F.GCS_SYSID) for msg in batch])
    target.still_flying("messages for another vehicle: " + ", ".join(msg.get_type() for msg in batch))


def _to_us(cls, draw):
    fields = {"target_system": draw(st.sampled_from((0, F.VEHICLE_SYSID)))} if "target_system" in cls.fieldnames else {}
    if cls is m.MAVLink_param_request_read_message and draw(st.booleans()):
        fields["param_id"] = draw(st.sampled_from(WATCHED + ("NO_SUCH", "ctl_k_z", ""))).encode()
    return fields


@st.composite
def hostile(draw):
    """From the ground station to this vehicle: what must be refused whatever the values."""
    kind = draw(st.sampled_from(("disarm", "param", "setpoint")))
    if kind == "disarm":            # arm/disarm whose param1 is not exactly 0 or 1
        cls = draw(st.sampled_from((m.MAVLink_command_long_message, m.MAVLink_command_int_message)))
        p1 = draw(st.one_of(st.sampled_from((math.nan, math.inf, -math.inf, 0.4, 2.0, -1.0, 1e30)),
                            st.floats(width=32).filter(lambda x: x not in (0.0, 1.0))))
        return F.build(cls, lambda spec: draw(value_of(spec)),
                       {"target_system": F.VEHICLE_SYSID, "command": m.MAV_CMD_COMPONENT_ARM_DISARM,
                        "param1": p1, "param2": draw(st.sampled_from((21196.0, 0.0, math.nan)))})
    if kind == "param":             # a parameter we watch set to a value no range holds
        value = draw(st.sampled_from((math.nan, math.inf, -math.inf, 1e30, -1e30, F.FLOAT32_MAX, -F.FLOAT32_MAX)))
        return m.MAVLink_param_set_message(F.VEHICLE_SYSID, 1, draw(st.sampled_from(WATCHED)).encode(), value,
                                           m.MAV_PARAM_TYPE_REAL32)
    return F.build(m.MAVLink_set_position_target_local_ned_message, lambda spec: draw(value_of(spec)),
                   {"target_system": F.VEHICLE_SYSID, "coordinate_frame": draw(st.sampled_from((1, 7, 8, 9, 0)))})


@fuzz_settings(50)
@given(batch=st.lists(st.one_of(message(F.READ_TYPES, _to_us), hostile()), min_size=1, max_size=12))
def test_reads_and_hostile_values_from_the_ground_station(target, batch):
    """The ground station's system id, this vehicle: reads with drawn fields (answered), and a
    disarm whose param1 is NaN, inf or 0.4, parameters set to NaN, inf or 1e30, offboard setpoints
    with drawn values while not in OFFBOARD (all refused or not flown)."""
    target.send([packed(msg, F.GCS_SYSID) for msg in batch])
    target.still_flying("from the ground station: " + ", ".join(msg.get_type() for msg in batch))


def test_a_flood_of_fuzz(target):
    """20,000 of bench/fuzz.py's datagrams (all families) as fast as they go, from 8 ports."""
    gen = F.Packets(seed=14)
    sent0 = target.sent
    t0 = time.monotonic()
    for _ in range(40):
        target.send([gen.next() for _ in range(500)])
    took = time.monotonic() - t0
    target.still_flying(f"a flood of 20,000 fuzzed datagrams in {took:.1f} s")
    assert target.sent - sent0 > 19_000


# -- the HIL link -----------------------------------------------------------------------------------

HIL_TYPES = {"HIL_SENSOR": m.MAVLink_hil_sensor_message, "HIL_GPS": m.MAVLink_hil_gps_message,
             "HIL_STATE_QUATERNION": m.MAVLink_hil_state_quaternion_message}
BAD_FLOATS = (math.nan, math.inf, -math.inf, 1e30, -1e30, F.FLOAT32_MAX, -F.FLOAT32_MAX, 1e9, -1e9)


def _bad_value(cls, name):
    spec = F.FIELD_SPECS[cls][cls.fieldnames.index(name)]
    one = spec[2] if spec[0] == "a" else spec
    if one[0] == "f":
        v = st.sampled_from(BAD_FLOATS)
    else:
        v = st.sampled_from((one[1], one[2]))
    return v.map(lambda x: [x] * spec[1]) if spec[0] == "a" else v


@st.composite
def hil_mutation(draw):
    """(way, frames, kind, detail): what the relay does to the next ``frames`` datagrams."""
    kind = draw(st.sampled_from(("field", "field", "field", "garbage", "truncate", "append", "foreign", "actuator")))
    frames = draw(st.integers(1, 4))
    if kind == "field":
        t = draw(st.sampled_from(sorted(HIL_TYPES)))
        cls = HIL_TYPES[t]
        name = draw(st.sampled_from([n for n in cls.fieldnames if n not in ("id",)]))
        return ("down", frames, kind, (t, name, draw(_bad_value(cls, name))))
    if kind == "garbage":
        return ("down", frames, kind, draw(st.binary(min_size=1, max_size=300)))
    if kind == "truncate":
        return ("down", frames, kind, draw(st.integers(0, 60)))
    if kind == "append":
        return ("down", frames, kind, draw(st.binary(min_size=1, max_size=120)))
    if kind == "foreign":                   # another message of any type in the datagram
        msg = draw(message(F.ALL_TYPES))
        return ("down", frames, kind, packed(msg, draw(st.integers(0, 255))))
    cls = m.MAVLink_hil_actuator_controls_message
    bad = draw(st.lists(st.one_of(st.sampled_from(BAD_FLOATS + (-1.0, 2.0)), st.floats(width=32)), min_size=16,
                        max_size=16))
    return ("up", draw(st.integers(1, 2)), kind, bad)


class HilRig:
    """simulator <-> relay (tap) <-> autopilot, lockstep, and a ground station on the autopilot's
    link; the relay applies queued mutations and keeps the simulator's truth (HIL_STATE_QUATERNION)."""

    def __init__(self, tmp: Path):
        from gcs_tools.client import Vehicle, local_port, open_connection
        from gcs_tools.pytest_plugin import GroundStation
        self.sim, self.sim_port = start_sim("--scenario", "hover", "--duration-s", "0", "--timeout-s", "30")
        self.pending: collections.deque = collections.deque()
        self.lock = threading.Lock()
        self.truth = None                 # (t_s, alt_m, lat_e7)
        self.truth_n = 0
        self.applied = collections.Counter()
        self.parser = m.MAVLink(None)
        self.relay = ImpairedRelay(("127.0.0.1", self.sim_port), tap=self.tap)
        conn = open_connection("udpin:127.0.0.1:0")
        self.ap = subprocess.Popen([sys.executable, "-m", "autopilot.app", "--sim", f"127.0.0.1:{self.relay.port}",
                                    "--scenario", "hover", "--set", "start.land_at_s=100000", "--gcs",
                                    f"127.0.0.1:{local_port(conn)}", "--json", "--log", str(tmp / "autopilot.mcap")],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.v = GroundStation(Vehicle(conn=conn, timeout_s=60.0, gcs_heartbeat=True))
        self.v.stream_state()

    def _truth_of(self, data: bytes) -> None:
        try:
            msgs = self.parser.parse_buffer(data) or []
        except Exception:
            return
        for msg in msgs:
            if msg.get_type() == "HIL_STATE_QUATERNION":
                self.truth = (msg.time_usec / 1e6, msg.alt / 1000.0, msg.lat)
                self.truth_n += 1

    def tap(self, way: str, data: bytes) -> list:
        if way == "down":
            self._truth_of(data)          # what the simulator said, before any mutation
        with self.lock:
            if not self.pending or self.pending[0][0] != way:
                return [data]
            w, left, kind, detail = self.pending[0]
            if left <= 1:
                self.pending.popleft()
            else:
                self.pending[0] = (w, left - 1, kind, detail)
        self.applied[kind] += 1
        if kind == "garbage":
            return [detail]
        if kind == "truncate":
            return [data[:detail]]
        if kind in ("append", "foreign"):
            return [data + detail]
        try:
            msgs = m.MAVLink(None).parse_buffer(data) or []
        except Exception:
            return [data]
        out = b""
        mav = m.MAVLink(None, srcSystem=1, srcComponent=51 if way == "down" else 1)
        for msg in msgs:
            if kind == "field" and msg.get_type() == detail[0]:
                setattr(msg, detail[1], detail[2])
            elif kind == "actuator" and msg.get_type() == "HIL_ACTUATOR_CONTROLS":
                msg.controls = list(detail)
            try:
                out += msg.pack(mav)
            except (struct.error, OverflowError, TypeError, ValueError):
                out += b"\xfd\x00"          # what cannot be encoded: a broken frame instead
        return [out]

    def close(self) -> dict | None:
        import json
        self.v.close()
        (out, _), = stop_children(self.ap, wait_s=30, collect=True)
        self.relay.close()
        stop_children(self.sim, wait_s=30, collect=True)
        lines = [ln for ln in (out or "").splitlines() if ln.startswith("{")]
        return json.loads(lines[-1]) if lines else None


@pytest.fixture(scope="module")
def hil(tmp_path_factory):
    rig = HilRig(tmp_path_factory.mktemp("hil"))
    try:
        v = rig.v
        v.wait_mode("HOLD", timeout_s=40)
        v.wait_sim_s(3.0)
        rig.hover_truth = rig.truth
        rig.param = v.param_get("CTL_K_Z")
        rig.stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rig.stranger.bind(("127.0.0.1", 0))
        yield rig
    finally:
        summary = rig.close()
        rig.summary = summary
    assert summary is not None and summary.get("faults", 0) == 0, summary


def _hil_still_flying(rig, what: str) -> None:
    __tracebackhide__ = True
    v = rig.v
    t_end = time.monotonic() + 30.0
    while rig.pending and time.monotonic() < t_end:          # the mutations were applied
        time.sleep(0.002)
    assert not rig.pending, f"{what}: not applied (the flight stopped?)"
    v.wait_sim_s(0.5)
    assert v.param_get("CTL_K_Z") == rig.param
    t, alt, lat = rig.truth
    north_m = (lat - rig.hover_truth[2]) * 1e-7 * math.pi / 180 * 6378137.0
    up_m = alt - rig.hover_truth[1]
    assert math.hypot(north_m, up_m) < BOUND_M, f"after {what}: the vehicle is {north_m:.2f} m north, {up_m:.2f} m up"
    s = v.seen
    assert s.armed and s.mode == "HOLD", f"after {what}: {s.describe()}"
    assert rig.ap.poll() is None and rig.sim.poll() is None, f"after {what}: a process ended"
    bad = [x for x in v.texts if "not handled" in x]
    assert not bad, bad


@fuzz_settings(30)
@given(batch=st.lists(hil_mutation(), min_size=1, max_size=4))
def test_hil_frames_rewritten_with_hostile_values(hil, batch):
    """Sensor, GPS and state fields set to NaN, inf, 1e30 or their type's extremes (time stamps
    included) for 1 to 4 frames, datagrams replaced by garbage, cut short, with garbage or a
    foreign message appended, rotor commands no rotor can take: the hover holds."""
    with hil.lock:
        hil.pending.extend(batch)
    _hil_still_flying(hil, "HIL mutations " + ", ".join(f"{k}x{n} {d if k == 'field' else ''}"
                                                        for _, n, k, d in batch))


@fuzz_settings(20)
@given(batch=st.lists(st.one_of(st.binary(min_size=1, max_size=300), frame(),
                                message([m.MAVLink_hil_actuator_controls_message, m.MAVLink_heartbeat_message]).map(
                                    lambda msg: packed(msg, 1))), min_size=1, max_size=20))
def test_a_stranger_writing_to_the_simulator_s_port(hil, batch):
    """The simulator takes its first peer (the relay, here) for its autopilot: a stranger's
    datagrams, rotor commands and heartbeats included, are counted and dropped."""
    for d in batch:
        hil.stranger.sendto(d, ("127.0.0.1", hil.sim_port))
    _hil_still_flying(hil, f"{len(batch)} datagrams from a stranger to the simulator")
