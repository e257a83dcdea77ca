"""The mission model: MAVLink mission items in, navigation waypoints in NED metres out.

Pure (no sockets, clocks or files). The vehicle wrapper receives MISSION_ITEM_INT messages, checks
each with :func:`validate_item` (refusing the upload with the returned MAV_MISSION_RESULT code),
and builds a :class:`Mission` with :meth:`Mission.from_items`, which :mod:`autopilot.guidance`
flies.

Conventions
-----------
- **Item 0 is home**, as ArduPilot stores it (PX4 does not: its seq 0 is the first real item and
  home travels separately in HOME_POSITION). We follow ArduPilot because MAVProxy's ``wp`` module
  and Mission Planner expect it (MAVProxy skips seq 0 when it draws and edits, and writes it into
  .waypoints files); QGroundControl does the same when it talks to an ArduPilot vehicle. Item 0 is
  never flown: the vehicle's own home (``home_lat``, ``home_lon``, ``home_alt`` of
  :meth:`Mission.from_items`) is the origin of the NED frame.
- Supported commands: NAV_TAKEOFF, NAV_WAYPOINT, NAV_LAND, NAV_RETURN_TO_LAUNCH, DO_CHANGE_SPEED.
- Frames: GLOBAL_RELATIVE_ALT(_INT) (z above home) and GLOBAL(_INT) (z AMSL, converted with the
  home altitude) for navigation commands; MAV_FRAME_MISSION (or any of the former, as ArduPilot
  ignores the frame of a DO_ command) for DO_CHANGE_SPEED. Terrain frames are refused (no terrain
  data): MAV_MISSION_UNSUPPORTED_FRAME.
- ``x`` and ``y`` are latitude and longitude in degrees * 1e7 (MISSION_ITEM_INT), ``z`` metres.
- NAV_TAKEOFF climbs vertically where the vehicle is (ArduCopter: the item's latitude and
  longitude are ignored); param4 = yaw, deg (NaN = keep the heading).
- NAV_WAYPOINT: param1 = hold time, s; param2 = acceptance radius, m (0 = the guidance default);
  param4 = yaw, deg (NaN = the guidance's heading mode). Latitude = longitude = 0 means "at the
  current horizontal position" (ArduPilot's convention).
- NAV_LAND: fly to the item's latitude and longitude at the current altitude, then descend until
  landed; latitude = longitude = 0 lands where the vehicle is. param4 = yaw, deg (NaN = keep).
- DO_CHANGE_SPEED: param1 = speed type (0 airspeed, 1 ground speed: both set the horizontal
  cruise speed of this helicopter; 2 climb, 3 descent speed), param2 = speed, m/s (-1 or 0 = no
  change). It takes effect when the mission reaches it, i.e. from the next navigation item on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from autopilot.lib.geodesy import deg_to_e7, e7_to_deg, geodetic_to_ned

# -- the MAVLink numbers this module speaks -------------------------------------------------------
CMD_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT  # 16
CMD_RTL = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH  # 20
CMD_LAND = mavlink.MAV_CMD_NAV_LAND  # 21
CMD_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF  # 22
CMD_CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED  # 178

FRAME_GLOBAL = mavlink.MAV_FRAME_GLOBAL  # 0, z AMSL
FRAME_MISSION = mavlink.MAV_FRAME_MISSION  # 2, no position
FRAME_RELATIVE_ALT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT  # 3, z above home
FRAME_GLOBAL_INT = mavlink.MAV_FRAME_GLOBAL_INT  # 5 (deprecated alias of 0)
FRAME_RELATIVE_ALT_INT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT  # 6 (deprecated alias of 3)
FRAME_TERRAIN_ALT = mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT  # 10, refused
FRAME_TERRAIN_ALT_INT = mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT  # 11, refused

NAV_COMMANDS = frozenset({CMD_TAKEOFF, CMD_WAYPOINT, CMD_LAND, CMD_RTL})
DO_COMMANDS = frozenset({CMD_CHANGE_SPEED})
SUPPORTED_COMMANDS = NAV_COMMANDS | DO_COMMANDS
AMSL_FRAMES = frozenset({FRAME_GLOBAL, FRAME_GLOBAL_INT})
RELATIVE_FRAMES = frozenset({FRAME_RELATIVE_ALT, FRAME_RELATIVE_ALT_INT})
NAV_FRAMES = AMSL_FRAMES | RELATIVE_FRAMES
DO_FRAMES = NAV_FRAMES | {FRAME_MISSION}

RESULT_ACCEPTED = mavlink.MAV_MISSION_ACCEPTED
RESULT_UNSUPPORTED_FRAME = mavlink.MAV_MISSION_UNSUPPORTED_FRAME
RESULT_UNSUPPORTED = mavlink.MAV_MISSION_UNSUPPORTED
RESULT_INVALID_PARAM = (  # index 1..7 -> MAV_MISSION_INVALID_PARAM1..PARAM7 (x = 5, y = 6, z = 7)
    None,
    mavlink.MAV_MISSION_INVALID_PARAM1,
    mavlink.MAV_MISSION_INVALID_PARAM2,
    mavlink.MAV_MISSION_INVALID_PARAM3,
    mavlink.MAV_MISSION_INVALID_PARAM4,
    mavlink.MAV_MISSION_INVALID_PARAM5_X,
    mavlink.MAV_MISSION_INVALID_PARAM6_Y,
    mavlink.MAV_MISSION_INVALID_PARAM7,
)

MAX_SPEED_MPS = 10.0  # DO_CHANGE_SPEED above this is refused (the linear model's hover envelope)
MAX_ALT_M = 1000.0  # |z| beyond this is refused
MAX_HOLD_S = 3600.0
MAX_RANGE_M = 10_000.0  # farther from home than this is refused (flat-earth conversion)
SPEED_HORIZONTAL, SPEED_CLIMB, SPEED_DESCENT = "horizontal", "climb", "descent"
_SPEED_TYPES = {0: SPEED_HORIZONTAL, 1: SPEED_HORIZONTAL, 2: SPEED_CLIMB, 3: SPEED_DESCENT}


@dataclass(frozen=True)
class MissionItem:
    """One mission item, field for field MISSION_ITEM_INT (mission_type: always MISSION)."""

    seq: int
    frame: int  # MAV_FRAME
    command: int  # MAV_CMD
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0  # latitude, deg * 1e7
    y: int = 0  # longitude, deg * 1e7
    z: float = 0.0  # altitude, m (meaning set by the frame)

    @property
    def lat_deg(self) -> float:
        return e7_to_deg(self.x)

    @property
    def lon_deg(self) -> float:
        return e7_to_deg(self.y)

    @property
    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)

    @staticmethod
    def from_msg(msg) -> MissionItem:
        """From a pymavlink MISSION_ITEM_INT or MISSION_ITEM (lat/lon in degrees) message."""
        if msg.get_type() == "MISSION_ITEM":
            x, y = deg_to_e7(msg.x), deg_to_e7(msg.y)
        else:
            x, y = int(msg.x), int(msg.y)
        return MissionItem(
            seq=int(msg.seq), frame=int(msg.frame), command=int(msg.command),
            current=int(msg.current), autocontinue=int(msg.autocontinue),
            param1=float(msg.param1), param2=float(msg.param2), param3=float(msg.param3),
            param4=float(msg.param4), x=x, y=y, z=float(msg.z),
        )

    def to_msg(self, target_system: int = 0, target_component: int = 0):
        """As a pymavlink MISSION_ITEM_INT message (mission_type MISSION)."""
        return mavlink.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command, self.current,
            self.autocontinue, self.param1, self.param2, self.param3, self.param4, self.x, self.y,
            self.z, mavlink.MAV_MISSION_TYPE_MISSION,
        )


def validate_item(
    item: MissionItem,
    home_lat_deg: float | None = None,
    home_lon_deg: float | None = None,
) -> tuple[bool, int, str]:
    """Whether the vehicle can fly this item: (ok, MAV_MISSION_RESULT, reason).

    Refusals: MAV_MISSION_UNSUPPORTED (command), MAV_MISSION_UNSUPPORTED_FRAME (terrain or other
    frames), MAV_MISSION_INVALID_PARAMn (n = 1..4 params, 5 = x/latitude, 6 = y/longitude,
    7 = z/altitude) for non-finite or out-of-range values. With a home given, a position farther
    than MAX_RANGE_M from it is refused as x (the flat-earth conversion would be wrong).
    """
    cmd, frame = item.command, item.frame
    if cmd not in SUPPORTED_COMMANDS:
        return False, RESULT_UNSUPPORTED, f"seq {item.seq}: command {cmd} is not supported"
    if cmd in NAV_COMMANDS and cmd != CMD_RTL and frame not in NAV_FRAMES:
        why = ("terrain-relative altitude needs terrain data"
               if frame in (FRAME_TERRAIN_ALT, FRAME_TERRAIN_ALT_INT) else "unsupported frame")
        return False, RESULT_UNSUPPORTED_FRAME, f"seq {item.seq}: frame {frame}: {why}"
    if cmd in DO_COMMANDS and frame not in DO_FRAMES:
        return False, RESULT_UNSUPPORTED_FRAME, f"seq {item.seq}: frame {frame} for a DO_ command"

    def bad(n: int, why: str) -> tuple[bool, int, str]:
        code = RESULT_INVALID_PARAM[n]
        assert code is not None, n  # n is 1..7
        return False, code, f"seq {item.seq}: param{n} {why}"

    # yaw (param4) may be NaN ("keep the heading mode") on takeoff, waypoint and land
    nan_ok = {4} if cmd in (CMD_TAKEOFF, CMD_WAYPOINT, CMD_LAND) else set()
    for n, v in enumerate(item.params, start=1):
        if not (math.isfinite(v) or (n in nan_ok and math.isnan(v))):
            return bad(n, f"= {v} is not finite")
    if not math.isfinite(item.z):
        return bad(7, f"(z) = {item.z} is not finite")
    if cmd == CMD_CHANGE_SPEED:
        if int(item.param1) not in _SPEED_TYPES or item.param1 != int(item.param1):
            return bad(1, f"= {item.param1}: speed type must be 0, 1, 2 or 3")
        if item.param2 > MAX_SPEED_MPS or (item.param2 < 0 and item.param2 != -1):
            return bad(2, f"= {item.param2} m/s: speed must be -1 (no change) or in "
                          f"[0, {MAX_SPEED_MPS:g}]")
        return True, RESULT_ACCEPTED, ""
    if cmd == CMD_RTL:
        return True, RESULT_ACCEPTED, ""
    if cmd == CMD_WAYPOINT:
        if not 0.0 <= item.param1 <= MAX_HOLD_S:
            return bad(1, f"= {item.param1} s: hold time must be in [0, {MAX_HOLD_S:g}]")
        if not 0.0 <= item.param2 <= 100.0:
            return bad(2, f"= {item.param2} m: acceptance radius must be in [0, 100]")
    if not -90e7 <= item.x <= 90e7:
        return bad(5, f"(x) = {item.x}: latitude * 1e7 out of [-90e7, 90e7]")
    if not -180e7 <= item.y <= 180e7:
        return bad(6, f"(y) = {item.y}: longitude * 1e7 out of [-180e7, 180e7]")
    if abs(item.z) > MAX_ALT_M:
        return bad(7, f"(z) = {item.z} m out of [-{MAX_ALT_M:g}, {MAX_ALT_M:g}]")
    if home_lat_deg is not None and home_lon_deg is not None and (item.x or item.y):
        ne = geodetic_to_ned(item.lat_deg, item.lon_deg, 0.0, home_lat_deg, home_lon_deg, 0.0)
        if math.hypot(ne[0], ne[1]) > MAX_RANGE_M:
            return bad(5, f"(x, y): {math.hypot(ne[0], ne[1]):.0f} m from home, beyond "
                          f"{MAX_RANGE_M:g} m")
    return True, RESULT_ACCEPTED, ""


NavKind = Literal["takeoff", "waypoint", "land", "rtl"]
_KIND: dict[int, NavKind] = {CMD_TAKEOFF: "takeoff", CMD_WAYPOINT: "waypoint", CMD_LAND: "land",
                             CMD_RTL: "rtl"}


@dataclass(frozen=True)
class SpeedChange:
    """A DO_CHANGE_SPEED, executed when the mission reaches its seq."""

    seq: int
    kind: str  # "horizontal", "climb" or "descent"
    speed_mps: float


@dataclass(frozen=True)
class Waypoint:
    """A navigation target in NED metres from home, with what the item asks for there.

    The leg flown towards a waypoint runs from the previous waypoint (the previous target) to it.
    """

    seq: int  # the mission item's seq (for MISSION_CURRENT / MISSION_ITEM_REACHED)
    kind: NavKind
    pos_ned_m: tuple[float, float, float]  # north, east, down from home (down < 0 above it)
    here: bool  # north and east are taken from the vehicle when the item starts
    hold_s: float = 0.0
    accept_radius_m: float | None = None  # None: the guidance default
    yaw_rad: float | None = None  # None: keep the heading mode
    speed_changes: tuple[SpeedChange, ...] = ()  # DO_CHANGE_SPEED items just before this one

    @property
    def alt_m(self) -> float:
        """Height above home, m."""
        return -self.pos_ned_m[2]


@dataclass(frozen=True)
class Mission:
    """A validated mission: the items as uploaded and the waypoints guidance flies."""

    items: tuple[MissionItem, ...]
    waypoints: tuple[Waypoint, ...]
    home_lat_deg: float
    home_lon_deg: float
    home_alt_m: float  # AMSL

    @staticmethod
    def from_items(items: Sequence[MissionItem], home_lat: float, home_lon: float,
                   home_alt: float) -> Mission:
        """Build the waypoints. ``items[0]`` is home (ArduPilot's convention) and is not flown.

        Raises ValueError naming the first item :func:`validate_item` refuses, or a seq out of
        order.
        """
        items = tuple(items)
        for i, it in enumerate(items):
            if it.seq != i:
                raise ValueError(f"mission item {i} has seq {it.seq}: items must be 0, 1, 2, ...")
        wps: list[Waypoint] = []
        pending: list[SpeedChange] = []
        for it in items[1:]:
            ok, _, reason = validate_item(it, home_lat, home_lon)
            if not ok:
                raise ValueError(f"mission refused: {reason}")
            if it.command == CMD_CHANGE_SPEED:
                if it.param2 > 0.0:
                    pending.append(SpeedChange(it.seq, _SPEED_TYPES[int(it.param1)], it.param2))
                continue
            kind = _KIND[it.command]
            here = kind in ("takeoff", "rtl") or (it.x == 0 and it.y == 0)
            if kind == "rtl":
                ned = np.zeros(3)
            else:
                alt_amsl = it.z if it.frame in AMSL_FRAMES else home_alt + it.z
                lat, lon = (home_lat, home_lon) if here else (it.lat_deg, it.lon_deg)
                ned = geodetic_to_ned(lat, lon, alt_amsl, home_lat, home_lon, home_alt)
                if here:
                    ned[:2] = 0.0
                if kind == "land":
                    ned[2] = 0.0  # lands on the ground (no terrain: the home level)
            yaw = it.param4 if kind in ("takeoff", "waypoint", "land") else math.nan
            wps.append(Waypoint(
                seq=it.seq, kind=kind, pos_ned_m=(float(ned[0]), float(ned[1]), float(ned[2])),
                here=here,
                hold_s=float(it.param1) if kind == "waypoint" else 0.0,
                accept_radius_m=(float(it.param2) if kind == "waypoint" and it.param2 > 0.0
                                 else None),
                yaw_rad=math.radians(yaw) if math.isfinite(yaw) else None,
                speed_changes=tuple(pending),
            ))
            pending = []
        return Mission(items, tuple(wps), float(home_lat), float(home_lon), float(home_alt))

    def nav_index(self, seq: int) -> int | None:
        """Index in ``waypoints`` of the first navigation item at or after ``seq``."""
        for i, wp in enumerate(self.waypoints):
            if wp.seq >= seq:
                return i
        return None

    def path_ned_m(self, start_ned_m=(0.0, 0.0, 0.0), rtl_alt_m: float = 10.0) -> np.ndarray:
        """(N, 3) polyline the mission flies, from ``start_ned_m`` (home, on the ground).

        Takeoff is a vertical climb, land a horizontal approach at the current height then a
        vertical descent, RTL a climb to at least ``rtl_alt_m``, the return, the descent.
        """
        pts = [np.asarray(start_ned_m, dtype=float)]
        for wp in self.waypoints:
            prev = pts[-1]
            tgt = np.asarray(wp.pos_ned_m, dtype=float)
            if wp.kind == "takeoff":
                pts.append(np.array([prev[0], prev[1], min(prev[2], tgt[2])]))
            elif wp.kind == "waypoint":
                pts.append(np.array([prev[0], prev[1], tgt[2]]) if wp.here else tgt)
            elif wp.kind == "land":
                n, e = (prev[0], prev[1]) if wp.here else (tgt[0], tgt[1])
                pts.append(np.array([n, e, prev[2]]))
                pts.append(np.array([n, e, 0.0]))
            else:  # rtl
                d = min(prev[2], -rtl_alt_m)
                pts.append(np.array([prev[0], prev[1], d]))
                pts.append(np.array([0.0, 0.0, d]))
                pts.append(np.zeros(3))
        return np.vstack(pts)


def _point_to_polyline(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance from each of (N, 3) points to the (M, 3) polyline."""
    if len(poly) == 1:
        return np.linalg.norm(points - poly[0], axis=1)
    a, b = poly[:-1], poly[1:]  # (S, 3)
    ab = b - a
    len2 = np.einsum("ij,ij->i", ab, ab)
    ap = points[:, None, :] - a[None, :, :]  # (N, S, 3)
    t = np.einsum("nsj,sj->ns", ap, ab) / np.where(len2 > 0.0, len2, 1.0)
    t = np.clip(np.where(len2 > 0.0, t, 0.0), 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=2).min(axis=1)


def path_error_m(pos_ned, mission: Mission, start_ned_m=(0.0, 0.0, 0.0),
                 rtl_alt_m: float = 10.0):
    """Distance (m) from a position (3,) -- or each of (N, 3) positions -- to the mission's path.

    The path is :meth:`Mission.path_ned_m`: the polyline through the waypoints from the takeoff
    point (home on the ground unless ``start_ned_m`` says otherwise). Returns a float for one
    position and an (N,) array for many.
    """
    p = np.asarray(pos_ned, dtype=float)
    poly = mission.path_ned_m(start_ned_m, rtl_alt_m)
    if p.ndim == 1:
        return float(_point_to_polyline(p[None, :], poly)[0])
    return _point_to_polyline(p, poly)
