"""Transfers through the ground-station link's budget (``autopilot/link/gcs.py``), over real UDP on
loopback, in-process: the message a transfer awaits is never dropped for its sender's share of a
poll, the share is charged for work and not for empty polls, and the HIL link serves the
ground-station link while it waits for a frame (``HilClient.recv(..., talk=...)``)."""
import math
import socket
import struct
import time

import pytest

from autopilot import app
from autopilot.link import gcs as G
from autopilot.link.hil import HilClient
from autopilot.link.mav import decode_frames, mavlink as m, new_parser, pack


def _vehicle():
    ap, home, _ = app._configure(app.build_parser().parse_args([]))
    return ap.handle(), home


class Station:
    """A ground station on its own loopback socket (system id 255)."""

    def __init__(self, link):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.to = link.address
        self.mav, self.rx = new_parser(255, 190), new_parser(255, 190)
        self.seen: list = []

    def send(self, msg) -> None:
        self.sock.sendto(pack(self.mav, msg), self.to)

    def got(self, kind) -> list:
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                break
            self.seen.extend(msg for msg, _ in decode_frames(self.rx, data, 1000)[0])
        return [x for x in self.seen if x.get_type() == kind]

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def link():
    vehicle, home = _vehicle()
    g = G.GcsLink(vehicle, home, 1, ("127.0.0.1", 0), None)
    st = Station(g)
    yield g, st
    st.close()
    g.close()


def _item(seq: int):
    lat = 47.397742 + math.degrees((1.0 + seq) / 6378137.0)
    return m.MAVLink_mission_item_int_message(1, 1, seq, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, m.MAV_CMD_NAV_WAYPOINT,
                                              0, 1, 0.0, 1.0, 0.0, 0.0, int(lat * 1e7), int(8.545594 * 1e7), 5.0, 0)


def _upload_queued(g, st, n):
    """MISSION_COUNT, the first request read, then all ``n`` items and a MISSION_REQUEST_LIST
    queued at once; polled until the download's MISSION_COUNT comes back (or 50 polls)."""
    st.send(m.MAVLink_mission_count_message(1, 1, n, 0))
    g.poll()
    assert [r.seq for r in st.got("MISSION_REQUEST_INT")] == [0]
    for seq in range(n):
        st.send(_item(seq))
    st.send(m.MAVLink_mission_request_list_message(1, 1, 0))
    polls = 0
    while not st.got("MISSION_COUNT") and polls < 50:
        g.poll()
        polls += 1
        time.sleep(0.002)                  # the link's share refills
    return polls


def test_the_items_a_transfer_awaits_are_never_dropped_for_their_senders_share(link, monkeypatch):
    """A poll handles at most POLL_PER_SENDER messages from one sender and dropped the rest: a
    station that answered each MISSION_REQUEST_INT within the same poll had its ninth item
    dropped, and the upload waited MIS_RETRY_S for each such item (the 10x slower upload in SITL).
    The items here are queued at once (one thread cannot answer during a poll), and each request
    is stamped as if asked before they came (``awaiting``'s time 0: as a fast station's answers
    come after each request): each one, awaited in turn, is handled, nothing is dropped, and the
    station's next message after the upload (a download's MISSION_REQUEST_LIST) is not dropped
    either."""
    g, st = link
    assert g._stamped                      # Linux: the kernel's arrival times
    monkeypatch.setattr(G.GcsLink, "awaiting",
                        lambda self, addr: setattr(self, "_awaited", (addr, time.perf_counter() + G.LINGER_S, 0)))
    n = 3 * G.POLL_MESSAGES + 4
    polls = _upload_queued(g, st, n)
    acks = st.got("MISSION_ACK")
    assert acks and acks[-1].type == m.MAV_MISSION_ACCEPTED, [a.type for a in acks]
    assert [r.seq for r in st.got("MISSION_REQUEST_INT")] == list(range(n))    # each asked once: none lost
    assert g.stats.dropped_datagrams == 0 and g.stats.dropped_messages == 0
    assert st.got("MISSION_COUNT")[-1].count == n
    assert polls <= n // 4                      # many items a poll, not one a tick


def test_a_senders_backlog_keeps_to_its_share(link):
    """Only a datagram that arrived after its request is let past the share (the kernel's time
    stamp): items queued before they were asked for are a sender's backlog, a flood as any other,
    and past its share in a poll they are dropped."""
    g, st = link
    _upload_queued(g, st, 3 * G.POLL_PER_SENDER)
    assert g.stats.dropped_datagrams >= G.POLL_PER_SENDER
    assert not any(a.type == m.MAV_MISSION_ACCEPTED for a in st.got("MISSION_ACK"))


def test_an_empty_poll_costs_the_link_nothing(link, monkeypatch):
    """The link's share is charged for reading and handling datagrams: the read that finds the
    socket empty is not work (polled every tick and while the frame is awaited, it emptied the
    bucket that a transfer needs)."""
    g, st = link
    monkeypatch.setattr(G, "LINK_SHARE", 0.0)     # no refill: what is charged shows
    g._tokens_s = 0.001
    for _ in range(20000):
        g.poll()
    assert g._tokens_s == 0.001
    st.send(m.MAVLink_mission_request_list_message(1, 1, 0))
    assert _until(lambda: g.poll()) and g._tokens_s < 0.001     # a datagram's work is charged


def test_with_its_share_spent_a_poll_reads_nothing(link):
    g, st = link
    st.send(m.MAVLink_mission_request_list_message(1, 1, 0))
    g._tokens_s, g._tokens_t = -0.001, time.perf_counter()
    assert g.poll() == 0 and not st.got("MISSION_COUNT")
    g._tokens_s = G.LINK_BURST_S
    assert g.poll() == 1 and st.got("MISSION_COUNT")


@pytest.mark.parametrize("spin_s", [0.002, 0.0])
def test_the_hil_link_serves_a_conversation_while_it_waits_for_a_frame(link, spin_s):
    """While a ground station is talking, the autopilot reads its link as datagrams come, also
    while it waits for the simulator's next frame (polling, or blocked in select), instead of once
    a tick: here no frame comes, and the station's request is answered during the wait."""
    g, st = link
    sim = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sim.bind(("127.0.0.1", 0))
    _, home = _vehicle()
    hil = HilClient("127.0.0.1", sim.getsockname()[1], home, 1, spin_s)
    try:
        st.send(m.MAVLink_mission_request_list_message(1, 1, 0))
        assert _until(lambda: g.poll())                          # a conversation is going on
        assert g.in_conversation(time.perf_counter())
        st.got("MISSION_COUNT")
        st.seen.clear()
        st.send(m.MAVLink_mission_request_list_message(1, 1, 0))
        t0 = time.perf_counter()
        assert hil.recv(0.01, None, g) is None                   # no frame: timed out
        assert time.perf_counter() - t0 >= 0.01
        assert st.got("MISSION_COUNT")                           # answered meanwhile
        g.last_rx_s -= G.CONVERSATION_S                          # the conversation is over: not read
        st.send(m.MAVLink_mission_request_list_message(1, 1, 0))
        assert hil.recv(0.01, None, g) is None
        time.sleep(0.005)
        assert len(st.got("MISSION_COUNT")) == 1
    finally:
        hil.close()
        sim.close()


def _until(cond, s=0.5):
    end = time.monotonic() + s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.001)
    return False


@pytest.mark.parametrize("machine, expected", [("x86_64", 35), ("aarch64", 35), ("mips64", None), ("sparc64", None),
                                               ("parisc64", None), ("alpha", None)])
def test_unnamed_socket_options_are_set_by_number_only_where_the_number_is_the_generic_one(monkeypatch, machine, expected):
    """SO_TIMESTAMPNS has no name in Python's socket module; its number differs on some machines
    (alpha, mips, parisc, sparc), where setting 35 would set another option: there it stays off."""
    monkeypatch.delattr(socket, "SO_TIMESTAMPNS", raising=False)
    monkeypatch.setattr(G.sys, "platform", "linux")
    monkeypatch.setattr(G.platform, "machine", lambda: machine)
    assert G._linux_sockopt("SO_TIMESTAMPNS", 35) == expected
    monkeypatch.setattr(G.sys, "platform", "darwin")
    assert G._linux_sockopt("SO_TIMESTAMPNS", 35) is None


def test_the_arrival_stamp_is_the_kernels_on_this_machine():
    """Where the option is on, a datagram carries a 16-byte timespec within a second of the wall clock."""
    if G.SO_TIMESTAMPNS is None:
        pytest.skip("no kernel arrival stamps on this platform")
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.bind(("127.0.0.1", 0))
        rx.setsockopt(socket.SOL_SOCKET, G.SO_TIMESTAMPNS, 1)
        rx.settimeout(2.0)
        tx.sendto(b"x", rx.getsockname())
        _, anc, _, _ = rx.recvmsg(16, socket.CMSG_SPACE(16))
        stamps = [v for level, kind, v in anc if level == socket.SOL_SOCKET and kind == G.SO_TIMESTAMPNS]
        assert stamps and len(stamps[0]) == 16
        sec, ns = struct.unpack("qq", stamps[0])
        assert abs(sec + ns * 1e-9 - time.time()) < 1.0
    finally:
        rx.close()
        tx.close()
