"""Who may command the vehicle, and a link no input can starve: the ground-station link
(``autopilot/link/gcs.py``) over real UDP on loopback, in-process (a vehicle on the ground, no
simulator), and the signing core (``tandem_common/signing.py``)."""
import math
import os
import socket
import stat
import time
import tracemalloc

import pytest

from autopilot import app
from autopilot.link import commands as CMD
from autopilot.link import gcs as G
from autopilot.link.mav import mavlink as m, new_parser, pack
from tandem_common import signing as S

KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))


def _vehicle():
    ap, home, _ = app._configure(app.build_parser().parse_args([]))
    return ap.handle(), home


class Station:
    """A ground station on its own loopback socket: system id, optional key."""

    def __init__(self, link, sysid=255, key=None, link_id=0):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.addr = self.sock.getsockname()
        self.link = link
        self.mav = new_parser(sysid, 190)
        self.rx = new_parser(sysid, 190)
        self.seen: list = []
        if key is not None:
            self.mav.signing.secret_key, self.mav.signing.sign_outgoing = key, True
            self.mav.signing.link_id, self.mav.signing.timestamp = link_id, S.now_timestamp()

    def raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.link.address)

    def send(self, msg) -> bytes:
        data = pack(self.mav, msg)
        self.raw(data)
        return data

    def command(self, cmd, *p):
        p = list(p) + [0.0] * (7 - len(p))
        return self.send(m.MAVLink_command_long_message(1, 1, cmd, 0, *p))

    def frames(self) -> list:
        """(message, frame bytes) of every frame received since the last call (kept for ``got``)."""
        out = []
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                break
            for msg, frame in G.decode_frames(self.rx, data, 1000)[0]:
                out.append((msg, frame))
        self.seen.extend(out)
        return out

    def got(self, kind) -> list:
        """Every message of this kind received so far (until ``forget``)."""
        self.frames()
        return [msg for msg, _ in self.seen if msg.get_type() == kind]

    def forget(self) -> None:
        self.frames()
        self.seen = []

    def close(self):
        self.sock.close()


@pytest.fixture
def link():
    vehicle, home = _vehicle()
    g = G.GcsLink(vehicle, home, 1, ("127.0.0.1", 0), None)
    made = []

    def station(**kw):
        s = Station(g, **kw)
        made.append(s)
        return s
    g.station = station
    yield g
    for s in made:
        s.close()
    g.close()


def _serve(g, until=lambda: False, s=0.3):
    end = time.monotonic() + s
    while time.monotonic() < end:
        g.service()
        if until():
            return True
        time.sleep(0.002)
    return until()


def _ack(st, g, cmd, timeout=0.5):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        g.service()
        for msg in st.got("COMMAND_ACK"):
            if msg.command == cmd:
                return msg.result
        time.sleep(0.002)
    return None


# -- the signing core -------------------------------------------------------------------------
def _signed_frame(key, sysid=255, ts=None, link_id=0):
    mav = new_parser(sysid, 190)
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = key, True, link_id
    mav.signing.timestamp = S.now_timestamp() if ts is None else ts
    return m.MAVLink_command_long_message(1, 1, m.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav)


def test_verifier_takes_pymavlink_signatures_refuses_replays_and_forgeries():
    v = S.Verifier(KEY)
    a = _signed_frame(KEY)
    assert v.check(a) is None
    assert v.check(a) == "replay"                                   # the same frame again
    forged = _signed_frame(OTHER_KEY, ts=2 ** 48 - 1)               # the wrong key, the largest timestamp
    assert v.check(forged) == "bad signature"
    assert v.check(_signed_frame(KEY)) is None                      # the forgery moved nothing: the stream goes on
    flipped = bytearray(_signed_frame(KEY))
    flipped[-1] ^= 1
    assert v.check(bytes(flipped)) == "bad signature"
    stale = _signed_frame(KEY, sysid=7, ts=S.now_timestamp() - 120 * 100_000)
    assert v.check(stale) == "old"                                  # a new stream two minutes behind
    assert v.check(pack(new_parser(255, 190), m.MAVLink_ping_message(0, 0, 0, 0))) == "not signed"
    for sysid in range(1, 300 % 255):                               # bounded: only good signatures add streams
        v.check(_signed_frame(KEY, sysid=sysid, link_id=sysid))
    assert len(v.streams) <= S.MAX_STREAMS


def test_key_files(tmp_path):
    f = tmp_path / "k.key"
    key = S.write_key(str(f))
    assert len(key) == 32 and f.read_bytes() == key and stat.S_IMODE(os.stat(f).st_mode) == 0o600
    assert S.load_key(str(f)) == key
    with pytest.raises(S.SigningKeyError, match="exists"):
        S.write_key(str(f))                                          # never over an existing key
    h = tmp_path / "k.hex"
    h.write_text(key.hex() + "\n")
    assert S.load_key(str(h)) == key
    bad = tmp_path / "bad"
    bad.write_bytes(b"short")
    with pytest.raises(S.SigningKeyError, match=r"bad: not a key .*5 bytes.*tandem keygen"):
        S.load_key(str(bad))
    (tmp_path / "zero").write_bytes(bytes(32))
    with pytest.raises(S.SigningKeyError, match="all zeros"):
        S.load_key(str(tmp_path / "zero"))
    with pytest.raises(S.SigningKeyError, match="missing"):
        S.load_key(str(tmp_path / "missing"))


# -- where the link listens -------------------------------------------------------------------
def test_the_link_binds_loopback_by_default():
    vehicle, home = _vehicle()
    g = G.GcsLink(vehicle, home)
    try:
        assert g.sock.getsockname()[0] == "127.0.0.1"
    finally:
        g.close()
    assert app.build_parser().parse_args([]).gcs_bind.startswith("127.0.0.1:")


def test_a_remote_ground_station_with_a_loopback_bind_is_a_usage_error(capsys):
    code = app.main(["--gcs", "192.0.2.1:14550", "--wait-s", "0.1"])
    assert code == app.EXIT_USAGE
    err = capsys.readouterr().err
    assert "not on this machine" in err and "--gcs-bind 0.0.0.0" in err


# -- forced disarm --------------------------------------------------------------------------
class _Msg:
    command = m.MAV_CMD_COMPONENT_ARM_DISARM


@pytest.mark.parametrize("p1,p2,want", [
    (0.0, 21196.0, ("Disarm", True)), (1.0, 0.0, ("Arm", False)), (0.0, 0.0, ("Disarm", False)),
    (math.nan, 21196.0, None), (math.inf, 21196.0, None), (0.4, 21196.0, None), (2.0, 0.0, None),
    (0.0, 21196.4, ("Disarm", False)), (0.0, math.nan, ("Disarm", False))])
def test_a_forced_disarm_needs_param1_exactly_0_and_param2_exactly_21196(p1, p2, want):
    got = CMD.decode(_Msg(), (p1, p2, 0, 0, 0, 0, 0), False, None, 0.0)
    if want is None:
        assert isinstance(got, CMD.Reply) and got.result == m.MAV_RESULT_DENIED and "param1" in got.text
    else:
        assert (type(got).__name__, got.force) == want


# -- signing on the link ----------------------------------------------------------------------
def test_with_a_key_unsigned_changes_are_refused_and_what_goes_out_is_signed(link):
    link.set_key(KEY)
    good = link.station(key=KEY)
    stranger = link.station()
    stranger.command(m.MAV_CMD_DO_SET_MODE, 1, 4, 3)                  # unsigned: HOLD
    assert _ack(stranger, link, m.MAV_CMD_DO_SET_MODE) == m.MAV_RESULT_DENIED
    assert link.stats.unsigned_refused == 1
    texts = [t.text for t in stranger.got("STATUSTEXT")]
    stranger.send(m.MAVLink_param_set_message(1, 1, b"CTL_K_X", 7.0, m.MAV_PARAM_TYPE_REAL32))
    _serve(link)
    assert link.vehicle.params["CTL_K_X"] == 6.0 and link.stats.unsigned_refused == 2
    good.send(m.MAVLink_param_set_message(1, 1, b"CTL_K_X", 7.0, m.MAV_PARAM_TYPE_REAL32))
    assert _serve(link, lambda: link.vehicle.params["CTL_K_X"] == 7.0)
    _serve(link, s=0.05)
    got = good.frames()
    check = S.Verifier(KEY)
    assert got and all(check.check(frame) is None for _, frame in got)   # the vehicle signs what it sends
    assert any("not signed" in t for t in texts)


def test_frames_with_a_random_signature_or_replayed_are_dropped_unanswered(link):
    link.set_key(KEY)
    good = link.station(key=KEY)
    forger = link.station(key=OTHER_KEY)
    forger.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
    _serve(link, s=0.1)
    assert link.stats.bad_signatures == 1 and not forger.got("COMMAND_ACK")
    data = good.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert _ack(good, link, m.MAV_CMD_REQUEST_MESSAGE) == m.MAV_RESULT_ACCEPTED
    forger.raw(data)                                                  # a captured frame, sent again
    _serve(link, s=0.1)
    assert link.stats.replays == 1 and not forger.got("COMMAND_ACK")
    mangled = bytearray(data)
    mangled[-8] ^= 0xFF                                               # a newer timestamp: signature no longer fits
    forger.raw(bytes(mangled))
    _serve(link, s=0.1)
    assert link.stats.bad_signatures == 2


def test_unsigned_reads_follow_mav_sign_reads(link):
    link.set_key(KEY)
    reader = link.station()
    reader.send(m.MAVLink_param_request_read_message(1, 1, b"CTL_K_X", -1))
    assert _serve(link, lambda: reader.got("PARAM_VALUE"))
    link.vehicle.params.set("MAV_SIGN_READS", 0)
    reader.forget()
    reader.send(m.MAVLink_param_request_read_message(1, 1, b"CTL_K_X", -1))
    assert not _serve(link, lambda: reader.got("PARAM_VALUE"), s=0.1)


def test_without_a_key_a_signed_frame_is_dropped(link):
    st = link.station(key=OTHER_KEY)
    st.command(m.MAV_CMD_DO_SET_MODE, 1, 4, 3)
    _serve(link, s=0.1)
    assert link.stats.signed_without_key == 1 and not st.got("COMMAND_ACK")


def test_setup_signing_unsigned_only_while_no_key_is_set(link):
    first, second = link.station(), link.station(sysid=200)
    first.send(m.MAVLink_setup_signing_message(1, 1, list(KEY), S.now_timestamp()))
    assert _serve(link, lambda: link.signing)
    second.send(m.MAVLink_setup_signing_message(1, 1, list(OTHER_KEY), S.now_timestamp()))
    _serve(link, s=0.1)
    assert link.verifier.key == KEY and link.stats.unsigned_refused == 1
    signed = link.station(key=KEY)
    signed.send(m.MAVLink_setup_signing_message(1, 1, [0] * 32, 0))     # all zeros, signed: signing off
    assert _serve(link, lambda: not link.signing)


def test_setup_signing_must_name_this_vehicle_and_is_refused_while_armed(link):
    import dataclasses
    st = link.station()
    st.send(m.MAVLink_setup_signing_message(0, 0, list(KEY), S.now_timestamp()))      # broadcast
    st.send(m.MAVLink_setup_signing_message(7, 1, list(KEY), S.now_timestamp()))      # another vehicle
    _serve(link, s=0.1)
    assert not link.signing and link.stats.other_system == 2
    link.vehicle._ap._status = dataclasses.replace(link.vehicle.status, armed=True)   # as a tick publishes it
    st.send(m.MAVLink_setup_signing_message(1, 1, list(KEY), S.now_timestamp()))
    assert _serve(link, lambda: any("refused: armed" in t.text for t in st.got("STATUSTEXT")))
    assert not link.signing


# -- system ids -----------------------------------------------------------------------------
def test_enforced_ground_station_system_id(link):
    link.vehicle.params.set("MAV_GCS_ENFORCE", 1)
    gcs, stranger = link.station(sysid=255), link.station(sysid=77)
    stranger.command(m.MAV_CMD_DO_FLIGHTTERMINATION, 1)
    assert _ack(stranger, link, m.MAV_CMD_DO_FLIGHTTERMINATION) == m.MAV_RESULT_DENIED
    stranger.send(m.MAVLink_mission_clear_all_message(1, 1, m.MAV_MISSION_TYPE_FENCE))
    assert _serve(link, lambda: any(a.type == m.MAV_MISSION_DENIED for a in stranger.got("MISSION_ACK")))
    assert link.stats.sysid_refused == 2
    gcs.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert _ack(gcs, link, m.MAV_CMD_REQUEST_MESSAGE) == m.MAV_RESULT_ACCEPTED
    gcs.send(m.MAVLink_mission_clear_all_message(1, 1, m.MAV_MISSION_TYPE_FENCE))
    assert _serve(link, lambda: any(a.type == m.MAV_MISSION_ACCEPTED for a in gcs.got("MISSION_ACK")))
    stranger.send(m.MAVLink_param_request_read_message(1, 1, b"CTL_K_X", -1))    # reads stay open
    assert _serve(link, lambda: stranger.got("PARAM_VALUE"))


def test_a_set_that_would_lock_its_sender_out_is_refused(link):
    st = link.station(sysid=100)
    st.send(m.MAVLink_param_set_message(1, 1, b"MAV_GCS_ENFORCE", 1.0, m.MAV_PARAM_TYPE_REAL32))
    _serve(link, s=0.1)
    assert link.vehicle.params["MAV_GCS_ENFORCE"] == 0
    assert "MAV_GCS_SYSID to 100 first" in "".join(t.text for t in st.got("STATUSTEXT"))


def test_only_the_ground_station_s_heartbeats_feed_the_link_loss_failsafe(link):
    stranger = link.station(sysid=77)
    stranger.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    _serve(link, s=0.05)
    assert link.last_gcs_heartbeat_s is None
    link.set_key(KEY)
    gcs = link.station(sysid=255)                 # the right system id, but unsigned while signing is on
    gcs.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    _serve(link, s=0.05)
    assert link.last_gcs_heartbeat_s is None
    link.station(sysid=255, key=KEY).send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID,
                                                                      0, 0, 0, 3))
    assert _serve(link, lambda: link.last_gcs_heartbeat_s is not None)


def test_set_message_interval_changes_the_sender_s_stream_only(link):
    a, b = link.station(), link.station(sysid=77)
    for st in (a, b):
        st.send(m.MAVLink_ping_message(0, 0, 0, 0))
    _serve(link, s=0.05)
    b.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_HEARTBEAT, -1)       # off, for b
    assert _ack(b, link, m.MAV_CMD_SET_MESSAGE_INTERVAL) == m.MAV_RESULT_ACCEPTED
    a.forget(), b.forget()
    _serve(link, s=1.3)
    assert len(a.got("HEARTBEAT")) >= 1 and not b.got("HEARTBEAT")


def test_an_upload_in_progress_cannot_be_replaced_by_another_system(link):
    a, b = link.station(), link.station(sysid=77)
    a.send(m.MAVLink_mission_count_message(1, 1, 2, 0))
    assert _serve(link, lambda: a.got("MISSION_REQUEST_INT"))
    b.send(m.MAVLink_mission_count_message(1, 1, 1, 0))
    assert _serve(link, lambda: any(x.type == m.MAV_MISSION_DENIED for x in b.got("MISSION_ACK")))
    assert link.missions.up is not None and link.missions.up["src"] == (255, 190)


# -- refusals to the sender only, rate limited ------------------------------------------------
@pytest.fixture
def unbudgeted(monkeypatch):
    """The link's time share lifted, for tests about what it answers rather than how much."""
    monkeypatch.setattr(G, "LINK_SHARE", 1.0)
    monkeypatch.setattr(G, "LINK_BURST_S", 1.0)


def test_refusals_go_to_their_sender_only_and_within_its_rate(link, unbudgeted):
    watcher, noisy = link.station(), link.station(sysid=77)
    watcher.send(m.MAVLink_ping_message(0, 0, 0, 0))
    _serve(link, s=0.05)
    watcher.forget()
    for _ in range(100):
        noisy.command(m.MAV_CMD_NAV_LAND)          # "not flying": refused, with a reason
        link.poll()
    _serve(link, s=0.1)
    assert not watcher.got("STATUSTEXT")
    texts = noisy.got("STATUSTEXT")
    assert 1 <= len(texts) <= G.TEXT_BURST + 2 and link.stats.texts_suppressed >= 70


# -- the budget -----------------------------------------------------------------------------
def test_a_poll_is_bounded_and_a_flooding_sender_cannot_take_the_others_share(link):
    flood, gcs = link.station(sysid=77), link.station()
    data = pack(flood.mav, m.MAVLink_command_long_message(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0,
                                                          m.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0))
    for _ in range(200):                            # fewer than the socket's buffer holds (about 250)
        flood.raw(data)
    gcs.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    t0 = time.perf_counter()
    link.poll()
    took = time.perf_counter() - t0
    assert took < 0.05                              # 1 ms of handling, 0.5 ms of dropping (slack for a loaded machine)
    for _ in range(20):
        link.poll()
    assert _ack(gcs, link, m.MAV_CMD_REQUEST_MESSAGE) == m.MAV_RESULT_ACCEPTED
    assert link.stats.dropped_datagrams > 0
    big = b"".join(pack(flood.mav, m.MAVLink_param_request_read_message(1, 1, b"", 0)) for _ in range(1400))
    flood.raw(big[:65000])                          # a 64 KB datagram of parameter reads
    t0 = time.perf_counter()
    link.poll()
    assert time.perf_counter() - t0 < 0.05 and link.stats.dropped_messages >= 1


def test_the_link_takes_at_most_its_share_of_the_time(link):
    flood = link.station(sysid=77)
    data = pack(flood.mav, m.MAVLink_command_long_message(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0,
                                                          m.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0))
    busy = 0.0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 0.5:        # a sender that never stops, polled as fast as possible
        for _ in range(20):
            flood.raw(data)
        t = time.thread_time()              # the link counts its CPU time (wall time counts other processes too)
        link.poll()
        busy += time.thread_time() - t
        flood.forget()
    wall = time.perf_counter() - t0
    assert link.stats.commands > 10
    assert busy < G.LINK_SHARE * wall + G.LINK_BURST_S + 0.05, (busy, wall)    # the peeks' syscalls: the slack


def test_the_peer_table_is_bounded_and_expires(link):
    stations = [link.station(sysid=10 + i) for i in range(G.PEERS_MAX + 8)]
    for st in stations:
        st.send(m.MAVLink_ping_message(0, 0, 0, 0))
    _serve(link, s=0.1)
    assert len(link.peers) == G.PEERS_MAX and link.stats.peers_refused == 8
    for p in link.peers.values():
        p.heard_s -= G.PEER_EXPIRY_S + 1
    link.service()
    assert not link.peers and link.stats.peers_expired == G.PEERS_MAX
    for st in stations:
        st.forget()
    _serve(link, s=1.2)
    assert not any(st.got("HEARTBEAT") for st in stations)          # telemetry only to live peers


def test_memory_stays_flat_over_many_commands(link, unbudgeted):
    st = link.station()

    def drain():
        while True:
            try:
                st.sock.recv(65535)
            except BlockingIOError:
                return
    mavs = [new_parser(s, 190) for s in range(1, 251)]
    datagrams = [pack(mv, m.MAVLink_command_long_message(1, 1, m.MAV_CMD_DO_CHANGE_SPEED, 0, 1, -2, 0, 0, 0, 0, 0))
                 for mv in mavs]

    def burst(n):
        for i in range(n):
            st.raw(datagrams[i % len(datagrams)])
            if i % 100 == 99:
                while True:
                    before = link.stats.datagrams_in
                    link.poll()
                    drain()
                    if link.stats.datagrams_in == before:
                        break
    burst(1000)
    handled = link.stats.commands
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    burst(6000)                          # 250 system ids: more command-cache keys than it keeps
    grown = tracemalloc.get_traced_memory()[0] - base
    tracemalloc.stop()
    assert link.stats.commands - handled >= 500 and len(link._cache) <= G.CACHE_MAX
    assert grown < 200_000, grown
