"""Local flat-earth conversion between WGS-84 geodetic coordinates and local NED metres.

Around a home point (lat0, lon0, alt0) — degrees, degrees, metres AMSL — the tangent plane is
approximated with the WGS-84 radii of curvature at lat0 (a = 6378137 m, e² = 6.69437999014e-3)::

    R_N (prime vertical) = a / sqrt(1 - e² sin² lat0)
    R_M (meridian)       = a (1 - e²) / (1 - e² sin² lat0)^(3/2)

    north = (lat - lat0) · R_M                 (angles in radians)
    east  = (lon - lon0) · R_N cos lat0
    down  = alt0 - alt

This is the linearisation ArduPilot and PX4 use for short distances: the horizontal error grows
roughly as d² / (2 R) (≈ 0.08 m at 1 km, ≈ 8 m at 10 km); keep flights within a few km of home.
Longitude differences are wrapped to (-180°, 180°].
"""
from __future__ import annotations

import numpy as np

__all__ = ["WGS84_A", "WGS84_E2", "earth_radii", "geodetic_to_ned", "ned_to_geodetic"]

WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3


def earth_radii(lat0_deg: float) -> tuple[float, float]:
    """(R_M meridian, R_N prime-vertical) radii of curvature in metres at latitude lat0_deg."""
    s = np.sin(np.radians(lat0_deg))
    w = 1.0 - WGS84_E2 * s * s
    return WGS84_A * (1.0 - WGS84_E2) / w ** 1.5, WGS84_A / np.sqrt(w)


def geodetic_to_ned(lat, lon, alt, lat0: float, lon0: float, alt0: float):
    """Degrees, degrees, metres AMSL → (north, east, down) metres relative to home."""
    r_m, r_n = earth_radii(lat0)
    dlat = np.radians(np.asarray(lat, dtype=np.float64) - lat0)
    dlon = np.radians((np.asarray(lon, dtype=np.float64) - lon0 + 180.0) % 360.0 - 180.0)
    north = dlat * r_m
    east = dlon * r_n * np.cos(np.radians(lat0))
    down = alt0 - np.asarray(alt, dtype=np.float64)
    return north, east, down


def ned_to_geodetic(north, east, down, lat0: float, lon0: float, alt0: float):
    """(north, east, down) metres relative to home → (lat deg, lon deg, alt m AMSL)."""
    r_m, r_n = earth_radii(lat0)
    lat = lat0 + np.degrees(np.asarray(north, dtype=np.float64) / r_m)
    lon = lon0 + np.degrees(np.asarray(east, dtype=np.float64) / (r_n * np.cos(np.radians(lat0))))
    lon = (lon + 180.0) % 360.0 - 180.0
    alt = alt0 - np.asarray(down, dtype=np.float64)
    return lat, lon, alt
