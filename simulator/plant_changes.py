"""Time-triggered plant changes (Tables I and III): new values for any plant parameter at a time."""
from __future__ import annotations

import math
from dataclasses import replace

from .plant import PlantParams


class PlantChanges:
    """Hands out the changes whose time has come, once each, in time order."""

    def __init__(self, changes: tuple[tuple[float, dict[str, float]], ...]):
        # times in whole microseconds, as the frame clock counts
        self._pending = [(int(round(t * 1e6)), dict(c)) for t, c in changes]
        self.applied: list[tuple[int, dict[str, float]]] = []
        self.next_us: float = self._pending[0][0] if self._pending else math.inf   # the next change's time

    def due(self, t_us: int, p: PlantParams) -> PlantParams | None:
        """The new parameters if a change is due at or before t_us, else None."""
        new = None
        while self._pending and self._pending[0][0] <= t_us:
            t, change = self._pending.pop(0)
            new = replace(new or p, **change)
            self.applied.append((t, change))
        self.next_us = self._pending[0][0] if self._pending else math.inf
        return new
