"""Latitude, longitude and altitude against NED offsets from home, and MAVLink's degrees * 1e7.

The conversion is flat-earth (a local tangent plane at home, WGS-84's equatorial radius): exact
enough within the missions' 10 km range (autopilot.mission.MAX_RANGE_M). Every degree <-> 1e7
conversion in the project goes through :func:`deg_to_e7` and :func:`e7_to_deg`, so all of them
round the same way.
"""

from __future__ import annotations

import math

import numpy as np

EARTH_RADIUS_M = 6_378_137.0
# The home every default uses: the plant's SIM_HOME_* defaults, the shipped missions' home, the
# autopilot's guess before it learns home from the plant (University of South Florida, Tampa):
# lat deg, lon deg, alt m AMSL. The one place these coordinates are written.
DEFAULT_HOME = (28.0587, -82.4139, 10.0)
E7_INVALID = 2**31 - 1  # deg_to_e7 of a non-finite value: out of range as latitude and longitude


def ned_to_geodetic(pos_ned_m, lat0_deg: float, lon0_deg: float, alt0_m: float):
    """Flat-earth conversion of a NED offset from home to latitude, longitude, altitude."""
    n, e, d = (float(v) for v in pos_ned_m)
    lat = lat0_deg + math.degrees(n / EARTH_RADIUS_M)
    lon = lon0_deg + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))))
    return lat, lon, alt0_m - d


def geodetic_to_ned(lat_deg: float, lon_deg: float, alt_m: float, lat0_deg: float,
                    lon0_deg: float, alt0_m: float) -> np.ndarray:
    """Inverse of ned_to_geodetic."""
    n = math.radians(lat_deg - lat0_deg) * EARTH_RADIUS_M
    e = math.radians(lon_deg - lon0_deg) * EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))
    return np.array([n, e, alt0_m - alt_m])


def deg_to_e7(deg: float) -> int:
    """Degrees to degrees * 1e7 (MAVLink's int32 latitude and longitude), rounded to nearest.

    A non-finite value becomes :data:`E7_INVALID`, which a mission check refuses.
    """
    if not math.isfinite(deg):
        return E7_INVALID
    return int(round(deg * 1e7))


def e7_to_deg(e7: int) -> float:
    """Degrees * 1e7 back to degrees."""
    return e7 * 1e-7


def lat_lon_e7(lat_deg: float, lon_deg: float) -> tuple[int, int]:
    """(lat, lon) * 1e7 for telemetry: rounded as :func:`deg_to_e7`, clipped to the valid range,
    0 where not finite (a message field must hold something)."""
    def clip(x: float, limit: int) -> int:
        return max(-limit, min(limit, deg_to_e7(x))) if math.isfinite(x) else 0
    return clip(lat_deg, 900_000_000), clip(lon_deg, 1_800_000_000)
