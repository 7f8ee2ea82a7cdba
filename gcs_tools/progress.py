"""A one-line progress bar on standard error, drawn only when it is a terminal."""
from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, label: str, total: float, unit: str = "", stream=None, note=None):
        """``note()``: a text shown after the bar when ``update`` is given none (the flight's state)."""
        self.label, self.total, self.unit = label, max(total, 1e-9), unit
        self.note = note
        self.stream = stream or sys.stderr
        self.enabled = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._t0 = time.perf_counter()
        self._last = 0.0

    def update(self, done: float, note: str | None = None) -> None:
        if not self.enabled:
            return
        if note is None:
            note = self.note() if self.note is not None else ""
        now = time.perf_counter()
        if now - self._last < 0.1 and done < self.total:
            return
        self._last = now
        frac = min(max(done / self.total, 0.0), 1.0)
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        self.stream.write(f"\r{self.label} [{bar}] {done:.0f}/{self.total:.0f}{self.unit} "
                          f"{now - self._t0:.0f} s {note}   ")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\r" + " " * 100 + "\r")
            self.stream.flush()
