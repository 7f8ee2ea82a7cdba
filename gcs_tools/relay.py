"""A lossy UDP relay between one ground station and a vehicle, for tests and benchmarks.

It drops and duplicates datagrams at random (seeded), each way: what a poor radio link does to
MAVLink, on loopback.
"""
from __future__ import annotations

import random
import socket
import threading


class LossyRelay:
    def __init__(self, vehicle_addr: tuple, loss: float, dup: float = 0.0, seed: int = 0):
        self.vehicle_addr, self.loss, self.dup = vehicle_addr, loss, dup
        self.rng = random.Random(seed)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.client = None
        self.dropped = self.duplicated = self.passed = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._pump, daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except (socket.timeout, OSError):
                continue
            if addr != self.vehicle_addr:
                self.client = addr
                dest = self.vehicle_addr
            elif self.client is not None:
                dest = self.client
            else:
                continue
            if self.rng.random() < self.loss:
                self.dropped += 1
                continue
            self.passed += 1
            self.sock.sendto(data, dest)
            if self.rng.random() < self.dup:
                self.duplicated += 1
                self.sock.sendto(data, dest)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.sock.close()


class ImpairedRelay:
    """client <-> relay <-> upstream, on loopback: each datagram, each way, is dropped
    (``loss``), duplicated (``dup``), delayed by up to ``delay_s`` (``delay``: the share delayed)
    or held back ``reorder_s`` so that later ones overtake it (``reorder``). Seeded: the
    decisions for the k-th datagram of a direction depend only on the seed, the direction and k.

    The client is whoever writes to ``port`` (the last one seen); the upstream peer sees one
    address, the relay's (the simulator takes its first peer as its autopilot). ``tap(way, data)``,
    if given, returns the datagrams to send instead (``way``: "up" from the client, "down" to it):
    to read or rewrite what passes. Runs in a thread; ``close()`` stops it."""

    def __init__(self, upstream: tuple, loss: float = 0.0, dup: float = 0.0, delay: float = 0.0,
                 delay_s: float = 0.0, reorder: float = 0.0, reorder_s: float = 0.0, seed: int = 0, tap=None):
        import heapq
        import selectors
        self._heapq, self._selectors = heapq, selectors
        self.upstream = upstream
        self.loss, self.dup, self.delay, self.delay_s = loss, dup, delay, delay_s
        self.reorder, self.reorder_s = reorder, reorder_s
        self.tap = tap
        self.rng = {"up": random.Random(f"{seed}-up"), "down": random.Random(f"{seed}-down")}
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)     # the client's side
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)       # the upstream's side
        self.up.bind(("127.0.0.1", 0))
        self.up.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.client = None
        self.counts = {w: {"in": 0, "dropped": 0, "duplicated": 0, "delayed": 0, "reordered": 0, "out": 0}
                       for w in ("up", "down")}
        self._queue: list = []            # (due, n, way, data)
        self._n = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._pump, daemon=True)
        self._thread.start()

    def _decide(self, way: str, data: bytes, now: float) -> None:
        r, c = self.rng[way], self.counts[way]
        c["in"] += 1
        u_loss, u_dup, u_delay, u_amount, u_reorder = (r.random() for _ in range(5))
        if u_loss < self.loss:
            c["dropped"] += 1
            return
        due = now
        if u_reorder < self.reorder:
            c["reordered"] += 1
            due += self.reorder_s
        elif u_delay < self.delay:
            c["delayed"] += 1
            due += u_amount * self.delay_s
        copies = 2 if u_dup < self.dup else 1
        c["duplicated"] += copies - 1
        for _ in range(copies):
            self._n += 1
            self._heapq.heappush(self._queue, (due, self._n, way, data))

    def _send(self, way: str, data: bytes) -> None:
        out = [data] if self.tap is None else self.tap(way, data)
        for d in out:
            try:
                if way == "up":
                    self.up.sendto(d, self.upstream)
                elif self.client is not None:
                    self.sock.sendto(d, self.client)
                else:
                    continue
                self.counts[way]["out"] += 1
            except OSError:
                pass

    def _pump(self) -> None:
        import time
        sel = self._selectors.DefaultSelector()
        sel.register(self.sock, self._selectors.EVENT_READ, "up")
        sel.register(self.up, self._selectors.EVENT_READ, "down")
        while not self._stop.is_set():
            now = time.monotonic()
            while self._queue and self._queue[0][0] <= now:
                _, _, way, data = self._heapq.heappop(self._queue)
                self._send(way, data)
            wait = min(0.05, max(0.0, self._queue[0][0] - now)) if self._queue else 0.05
            for key, _ in sel.select(wait):
                for _ in range(64):            # what is queued, a bounded number at a time
                    try:
                        data, addr = key.fileobj.recvfrom(65535)
                    except (BlockingIOError, ConnectionRefusedError, OSError):
                        break
                    if key.data == "up":
                        self.client = addr
                    self._decide(key.data, data, time.monotonic())
        sel.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.sock.close()
        self.up.close()
