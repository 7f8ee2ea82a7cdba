"""State estimation for the tandem autopilot (planar x-z, z up)."""

from autopilot.estimation.ekf import (
    EkfCounters,
    EkfHealth,
    EkfParams,
    Innovation,
    PlanarEkf,
)

__all__ = ["EkfCounters", "EkfHealth", "EkfParams", "Innovation", "PlanarEkf"]
