"""The geofence and the rally points: MAVLink's FENCE and RALLY mission types, as pure logic.

Items come in by the mission protocol with mission_type FENCE or RALLY
(:mod:`autopilot.mission_protocol`; seq from 0, no home), each checked by
:func:`validate_fence_item` / :func:`validate_rally_item`, the whole list by
:meth:`Fence.from_items` / :func:`rally_points_ned`. No sockets, clocks or files.

Fence items (as ArduPilot's AC_PolyFence_loader and QGroundControl send them, frame GLOBAL or
GLOBAL_RELATIVE_ALT, the altitude unused):

- NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION: param1 radius, m; x, y the centre.
- NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION: param1 the polygon's vertex count (at least
  3), x, y one vertex; a polygon is that many consecutive items of the same command and count.
- NAV_FENCE_RETURN_POINT is refused (UNSUPPORTED: the fence's RTL goes to the nearest rally
  point or home, as ArduCopter's does).

The fence (:class:`FenceConfig`, ArduCopter's parameter names): FENCE_ENABLE; FENCE_TYPE a
bitmask, 1 maximum altitude (FENCE_ALT_MAX above home), 2 a circle of FENCE_RADIUS round home,
4 the uploaded zones (inclusion zones must all contain the vehicle, exclusion zones none);
FENCE_ACTION what a breach does: 0 report only, 1 RTL, 2 land, 3 SmartRTL-or-RTL and 5
SmartRTL-or-land (no SmartRTL here: RTL), 4 brake-or-land (a brake is a hold: AUTO.LOITER).
:func:`breaches` says which fences the vehicle is outside of; the commander acts on a new one
(:meth:`autopilot.vehicle.commander.Commander.fence_breach`).

Rally points: NAV_RALLY_POINT, x, y, z (the altitude in the item's frame). RTL goes to the
nearest of home and the rally points (ArduPilot with RALLY_INCL_HOME = 1), lands there.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from autopilot.lib.geodesy import geodetic_to_ned
from autopilot.mission import (
    AMSL_FRAMES,
    MAX_RANGE_M,
    NAV_FRAMES,
    RESULT_ACCEPTED,
    RESULT_INVALID_PARAM,
    RESULT_UNSUPPORTED,
    RESULT_UNSUPPORTED_FRAME,
    MissionItem,
    item_name,
)

CMD_FENCE_RETURN = mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT  # 5000, refused
CMD_POLY_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION  # 5001
CMD_POLY_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION  # 5002
CMD_CIRCLE_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION  # 5003
CMD_CIRCLE_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION  # 5004
CMD_RALLY = mavlink.MAV_CMD_NAV_RALLY_POINT  # 5100
FENCE_COMMANDS = frozenset({CMD_POLY_INCLUSION, CMD_POLY_EXCLUSION, CMD_CIRCLE_INCLUSION,
                            CMD_CIRCLE_EXCLUSION})
POLYGON_COMMANDS = frozenset({CMD_POLY_INCLUSION, CMD_POLY_EXCLUSION})
INCLUSION = frozenset({CMD_POLY_INCLUSION, CMD_CIRCLE_INCLUSION})
MAX_VERTICES = 100
MAX_FENCE_RADIUS_M = MAX_RANGE_M

TYPE_ALT_MAX, TYPE_CIRCLE, TYPE_POLYGON = 1, 2, 4  # FENCE_TYPE bits (ArduPilot's)
ACTION_REPORT, ACTION_RTL, ACTION_LAND, ACTION_SMART_RTL, ACTION_BRAKE, ACTION_SMART_LAND = \
    range(6)
ACTION_NAMES = {0: "report only", 1: "RTL", 2: "land", 3: "SmartRTL or RTL (RTL)",
                4: "brake or land (hold)", 5: "SmartRTL or land (RTL)"}


def _bad(item: MissionItem, n: int, why: str) -> tuple[bool, int, str]:
    code = RESULT_INVALID_PARAM[n]
    assert code is not None, n
    return False, code, f"{item_name(item)}: param{n} {why}"


def _check_position(item: MissionItem, home_lat: float | None,
                    home_lon: float | None) -> tuple[bool, int, str]:
    if item.frame not in NAV_FRAMES:
        return False, RESULT_UNSUPPORTED_FRAME, f"{item_name(item)}: frame {item.frame} " \
                                                "not supported"
    if not -90e7 <= item.x <= 90e7:
        return _bad(item, 5, f"(x) = {item.x}: latitude * 1e7 out of [-90e7, 90e7]")
    if not -180e7 <= item.y <= 180e7:
        return _bad(item, 6, f"(y) = {item.y}: longitude * 1e7 out of [-180e7, 180e7]")
    if home_lat is not None and home_lon is not None:
        ne = geodetic_to_ned(item.lat_deg, item.lon_deg, 0.0, home_lat, home_lon, 0.0)
        if math.hypot(ne[0], ne[1]) > MAX_RANGE_M:
            return _bad(item, 5, f"(x, y): {math.hypot(ne[0], ne[1]):.0f} m from home, "
                                 f"beyond {MAX_RANGE_M:g} m")
    return True, RESULT_ACCEPTED, ""


def validate_fence_item(item: MissionItem, home_lat: float | None = None,
                        home_lon: float | None = None) -> tuple[bool, int, str]:
    """Whether a FENCE item is one the vehicle can enforce: (ok, MAV_MISSION_RESULT, reason)."""
    if item.command not in FENCE_COMMANDS:
        why = (" (the fence's RTL goes to the nearest rally point or home)"
               if item.command == CMD_FENCE_RETURN else "")
        return False, RESULT_UNSUPPORTED, f"{item_name(item)}: not a fence item this vehicle " \
                                          f"supports{why}"
    if not math.isfinite(item.param1):
        return _bad(item, 1, f"= {item.param1} is not finite")
    if item.command in POLYGON_COMMANDS:
        if item.param1 != int(item.param1) or not 3 <= item.param1 <= MAX_VERTICES:
            return _bad(item, 1, f"= {item.param1}: a polygon has 3 to {MAX_VERTICES} "
                                 "vertices")
    elif not 0.0 < item.param1 <= MAX_FENCE_RADIUS_M:
        return _bad(item, 1, f"= {item.param1} m: the radius must be in (0, "
                             f"{MAX_FENCE_RADIUS_M:g}]")
    return _check_position(item, home_lat, home_lon)


def validate_rally_item(item: MissionItem, home_lat: float | None = None,
                        home_lon: float | None = None) -> tuple[bool, int, str]:
    """Whether a RALLY item is a rally point: (ok, MAV_MISSION_RESULT, reason)."""
    if item.command != CMD_RALLY:
        return False, RESULT_UNSUPPORTED, f"{item_name(item)}: a rally list holds only " \
                                          "NAV_RALLY_POINT items"
    if not math.isfinite(item.z) or abs(item.z) > 1000.0:
        return _bad(item, 7, f"(z) = {item.z} m: not an altitude")
    return _check_position(item, home_lat, home_lon)


@dataclass(frozen=True)
class Zone:
    """One uploaded fence zone in NED metres from home: a circle or a polygon."""

    seq: int  # its first item
    inclusion: bool
    center_ne_m: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 0.0  # a circle; 0 for a polygon
    vertices_ne_m: tuple[tuple[float, float], ...] = ()

    def contains(self, north: float, east: float) -> bool:
        if not self.vertices_ne_m:
            return math.hypot(north - self.center_ne_m[0],
                              east - self.center_ne_m[1]) <= self.radius_m
        return point_in_polygon(north, east, self.vertices_ne_m)


def point_in_polygon(x: float, y: float, poly: Sequence[tuple[float, float]]) -> bool:
    """Even-odd rule (a ray towards +y), for a simple polygon given by its vertices."""
    inside = False
    n = len(poly)
    for i in range(n):
        (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % n]
        if (x1 > x) != (x2 > x):
            y_cross = y1 + (x - x1) * (y2 - y1) / (x2 - x1)
            if y < y_cross:
                inside = not inside
    return inside


def _ne(item: MissionItem, home_lat: float, home_lon: float) -> tuple[float, float]:
    ned = geodetic_to_ned(item.lat_deg, item.lon_deg, 0.0, home_lat, home_lon, 0.0)
    return float(ned[0]), float(ned[1])


@dataclass(frozen=True)
class Fence:
    """The uploaded zones (possibly none)."""

    zones: tuple[Zone, ...] = ()

    @staticmethod
    def from_items(items: Sequence[MissionItem], home_lat: float, home_lon: float) -> Fence:
        """Build the zones; ValueError naming the item that is wrong (a refused item, a
        polygon whose vertices do not agree on the count, seq out of order)."""
        zones: list[Zone] = []
        i = 0
        while i < len(items):
            it = items[i]
            if it.seq != i:
                raise ValueError(f"fence item {i} has seq {it.seq}: items must be 0, 1, 2, ...")
            ok, _, why = validate_fence_item(it, home_lat, home_lon)
            if not ok:
                raise ValueError(f"fence refused: {why}")
            if it.command in POLYGON_COMMANDS:
                n = int(it.param1)
                group = items[i:i + n]
                for v in group:
                    if v.command != it.command or v.param1 != it.param1:
                        raise ValueError(
                            f"fence refused: {item_name(v)}: vertex of the {n}-vertex polygon "
                            f"starting at seq {it.seq}, but it says {v.param1:g} vertices of "
                            f"command {v.command}")
                if len(group) < n:
                    raise ValueError(f"fence refused: {item_name(it)}: a polygon of {n} "
                                     f"vertices with only {len(group)} items")
                zones.append(Zone(it.seq, it.command in INCLUSION, vertices_ne_m=tuple(
                    _ne(v, home_lat, home_lon) for v in group)))
                i += n
            else:
                zones.append(Zone(it.seq, it.command in INCLUSION,
                                  center_ne_m=_ne(it, home_lat, home_lon),
                                  radius_m=float(it.param1)))
                i += 1
        return Fence(tuple(zones))


class _Params(Protocol):  # a ParamStore, or a dict of the FENCE_ parameters
    def __getitem__(self, name: str, /) -> Any: ...


@dataclass(frozen=True)
class FenceConfig:
    """The FENCE_ parameters (autopilot.ap_params), ArduCopter's names and defaults."""

    enable: bool = False  # FENCE_ENABLE
    types: int = TYPE_ALT_MAX | TYPE_CIRCLE | TYPE_POLYGON  # FENCE_TYPE
    action: int = ACTION_RTL  # FENCE_ACTION
    alt_max_m: float = 100.0  # FENCE_ALT_MAX
    radius_m: float = 300.0  # FENCE_RADIUS

    @staticmethod
    def from_params(p: _Params) -> FenceConfig:
        return FenceConfig(enable=bool(p["FENCE_ENABLE"]), types=int(p["FENCE_TYPE"]),
                           action=int(p["FENCE_ACTION"]), alt_max_m=float(p["FENCE_ALT_MAX"]),
                           radius_m=float(p["FENCE_RADIUS"]))


def breaches(pos_ned_m, config: FenceConfig, fence: Fence) -> tuple[str, ...]:
    """The fences the vehicle (NED metres from home) is outside of, by name: "altitude",
    "circle" (FENCE_RADIUS round home), "zone N" (the uploaded zone starting at seq N); () when
    the fence is off or the vehicle inside."""
    if not config.enable:
        return ()
    n, e, d = (float(v) for v in pos_ned_m[:3])
    out: list[str] = []
    if config.types & TYPE_ALT_MAX and -d > config.alt_max_m:
        out.append("altitude")
    if config.types & TYPE_CIRCLE and math.hypot(n, e) > config.radius_m:
        out.append("circle")
    if config.types & TYPE_POLYGON:
        for z in fence.zones:
            if z.contains(n, e) != z.inclusion:
                out.append(f"zone {z.seq}")
    return tuple(out)


def rally_points_ned(items: Sequence[MissionItem], home_lat: float, home_lon: float,
                     home_alt: float) -> tuple[np.ndarray, ...]:
    """The rally points in NED metres from home; ValueError naming an item refused."""
    out = []
    for i, it in enumerate(items):
        if it.seq != i:
            raise ValueError(f"rally item {i} has seq {it.seq}: items must be 0, 1, 2, ...")
        ok, _, why = validate_rally_item(it, home_lat, home_lon)
        if not ok:
            raise ValueError(f"rally refused: {why}")
        alt = it.z if it.frame in AMSL_FRAMES else home_alt + it.z
        out.append(np.asarray(geodetic_to_ned(it.lat_deg, it.lon_deg, alt, home_lat, home_lon,
                                              home_alt), dtype=float))
    return tuple(out)


__all__ = [
    "Fence",
    "FenceConfig",
    "Zone",
    "breaches",
    "point_in_polygon",
    "rally_points_ned",
    "validate_fence_item",
    "validate_rally_item",
]
