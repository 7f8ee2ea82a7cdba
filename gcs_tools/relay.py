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
