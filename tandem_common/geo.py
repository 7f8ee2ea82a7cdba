"""The flight plane: global positions (WGS-84, flat earth about home) to plane coordinates.

x is along the plane's heading (clockwise from north), z up from the home altitude, y the
cross-track offset to the right (ideally zero: the vehicle cannot leave its plane).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6378137.0


@dataclass(frozen=True)
class PlaneFrame:
    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float = 0.0

    def __post_init__(self):
        # what every conversion computes from the frame alone, computed once (the same values)
        psi = math.radians(self.heading_deg)
        object.__setattr__(self, "_cs", (math.cos(psi), math.sin(psi)))
        object.__setattr__(self, "_coslat", math.cos(math.radians(self.lat_deg)))

    def to_plane(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """(x, y_cross, z) in metres."""
        north = math.radians(lat_deg - self.lat_deg) * EARTH_RADIUS_M
        east = math.radians(lon_deg - self.lon_deg) * EARTH_RADIUS_M * self._coslat
        c, s = self._cs
        return north * c + east * s, -north * s + east * c, alt_m - self.alt_m

    def to_global(self, x_m: float, z_m: float, y_m: float = 0.0) -> tuple[float, float, float]:
        """Plane coordinates (x along the heading, z up, y cross-track to the right) to
        latitude, longitude, altitude (flat earth about home: centimetres over kilometres)."""
        c, s = self._cs
        north, east = x_m * c - y_m * s, x_m * s + y_m * c
        lat = self.lat_deg + math.degrees(north / EARTH_RADIUS_M)
        lon = self.lon_deg + math.degrees(east / (EARTH_RADIUS_M * self._coslat))
        return lat, lon, self.alt_m + z_m

    def vel_to_plane(self, vn: float, ve: float, vd: float) -> tuple[float, float, float]:
        """NED velocity to (xd, yd_cross, zd)."""
        c, s = self._cs
        return vn * c + ve * s, -vn * s + ve * c, -vd

    def vel_to_ned(self, xd: float, zd: float, yd: float | None = None) -> tuple[float, float, float]:
        """Plane velocity (xd along the heading, zd up, yd cross-track to the right) to NED.

        Without ``yd`` the cross-track terms are left out rather than added as zeros, so that
        both forms compute what their callers always computed, to the sign of a zero."""
        c, s = self._cs
        if yd is None:
            return xd * c, xd * s, -zd
        return xd * c - yd * s, xd * s + yd * c, -zd


def pitch_from_quaternion(w: float, x: float, y: float, z: float) -> float:
    """Pitch of a ZYX (yaw-pitch-roll) attitude quaternion, radians, positive nose-up."""
    v = 2.0 * (w * y - z * x)
    return math.asin(max(-1.0, min(1.0, v)))
