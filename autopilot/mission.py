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
- Supported commands (ArduCopter's meaning of each; what differs is said below):
  navigation: NAV_TAKEOFF, NAV_WAYPOINT, NAV_LAND, NAV_RETURN_TO_LAUNCH, NAV_LOITER_UNLIM,
  NAV_LOITER_TURNS, NAV_LOITER_TIME, NAV_DELAY; do / condition: DO_CHANGE_SPEED, DO_JUMP,
  DO_SET_HOME, DO_SET_ROI_LOCATION, DO_SET_ROI_NONE, DO_SET_ROI (modes none and location),
  CONDITION_DELAY, CONDITION_YAW. Anything else is refused with MAV_MISSION_UNSUPPORTED and a
  reason naming the item's seq and command. Fence and rally items are
  :mod:`autopilot.fence_rally`'s.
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
- NAV_LOITER_UNLIM: fly to the location (latitude = longitude = 0: where it is; z = 0: at the
  current altitude, as ArduCopter's loiters) and hold there until the mission is moved on.
- NAV_LOITER_TIME: the same, for param1 seconds counted from the arrival, then on.
- NAV_LOITER_TURNS: param1 turns (> 0), param3 radius, m (negative: counter-clockwise, as
  ArduPilot reads it; |radius| in [1, 255], ArduCopter keeps it in a byte); the location is the
  centre: fly to the nearest point of the circle, circle it param1 times, go on from there.
- NAV_DELAY: hold where it is for param1 seconds (param1 = -1, a time of day, is refused: the
  vehicle has simulation time, no clock).
- DO_JUMP: param1 the seq to jump to, param2 the repeat count (-1: for ever). As AP_Mission:
  when the mission reaches the jump, it jumps if it has jumped fewer than param2 times
  (counting from the mission's start), else goes on past it; the counts are per jump item.
- CONDITION_DELAY: param1 seconds; the DO_ items after it wait that long (the navigation item
  goes on), as ArduCopter's conditions gate the DO_ commands.
- CONDITION_YAW: param1 angle, deg; param2 rate, deg/s (0: the guidance default); param3
  direction (-1 counter-clockwise, 1 clockwise, 0 the shorter way); param4 0 absolute, 1
  relative (to the current heading target). The DO_ items after it wait until the heading is
  within 2 degrees (ArduCopter's verify).
- DO_SET_ROI_LOCATION (and DO_SET_ROI with param1 = 3, MAV_ROI_LOCATION): the heading follows
  the region of interest (the nose points at it); DO_SET_ROI_NONE (DO_SET_ROI param1 = 0)
  ends that, the heading held where it is. A later yaw (an item's param4, CONDITION_YAW)
  replaces the ROI, as ArduCopter's auto-yaw modes replace each other.
- DO_SET_HOME: param1 = 1 (or the position all zero): home is the current position; else the
  item's location. The mission emits it (:class:`SetHome`); the vehicle moves its home, and RTL
  goes to the new one.

Timing of DO_ and CONDITION_ items: they run when the mission reaches them, that is when the
navigation item before them is done, while the next navigation item flies (PX4's order, and
this vehicle's since DO_CHANGE_SPEED; ArduCopter starts them with the navigation item before
them). A navigation item that completes drops the DO_ items still waiting on a condition, as
AP_Mission does.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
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
CMD_LOITER_UNLIM = mavlink.MAV_CMD_NAV_LOITER_UNLIM  # 17
CMD_LOITER_TURNS = mavlink.MAV_CMD_NAV_LOITER_TURNS  # 18
CMD_LOITER_TIME = mavlink.MAV_CMD_NAV_LOITER_TIME  # 19
CMD_NAV_DELAY = mavlink.MAV_CMD_NAV_DELAY  # 93
CMD_CONDITION_DELAY = mavlink.MAV_CMD_CONDITION_DELAY  # 112
CMD_CONDITION_YAW = mavlink.MAV_CMD_CONDITION_YAW  # 115
CMD_JUMP = mavlink.MAV_CMD_DO_JUMP  # 177
CMD_SET_HOME = mavlink.MAV_CMD_DO_SET_HOME  # 179
CMD_ROI_LOCATION = mavlink.MAV_CMD_DO_SET_ROI_LOCATION  # 195
CMD_ROI_NONE = mavlink.MAV_CMD_DO_SET_ROI_NONE  # 197
CMD_ROI = mavlink.MAV_CMD_DO_SET_ROI  # 201 (deprecated; MAVProxy and Mission Planner send it)
ROI_MODE_NONE, ROI_MODE_LOCATION = mavlink.MAV_ROI_NONE, mavlink.MAV_ROI_LOCATION  # 0, 3

FRAME_GLOBAL = mavlink.MAV_FRAME_GLOBAL  # 0, z AMSL
FRAME_MISSION = mavlink.MAV_FRAME_MISSION  # 2, no position
FRAME_RELATIVE_ALT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT  # 3, z above home
FRAME_GLOBAL_INT = mavlink.MAV_FRAME_GLOBAL_INT  # 5 (deprecated alias of 0)
FRAME_RELATIVE_ALT_INT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT  # 6 (deprecated alias of 3)
FRAME_TERRAIN_ALT = mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT  # 10, refused
FRAME_TERRAIN_ALT_INT = mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT  # 11, refused

NAV_COMMANDS = frozenset({CMD_TAKEOFF, CMD_WAYPOINT, CMD_LAND, CMD_RTL, CMD_LOITER_UNLIM,
                          CMD_LOITER_TURNS, CMD_LOITER_TIME, CMD_NAV_DELAY})
DO_COMMANDS = frozenset({CMD_CHANGE_SPEED, CMD_JUMP, CMD_SET_HOME, CMD_ROI_LOCATION,
                         CMD_ROI_NONE, CMD_ROI, CMD_CONDITION_DELAY, CMD_CONDITION_YAW})
# navigation items without a position of their own
POSITIONLESS_NAV = frozenset({CMD_RTL, CMD_NAV_DELAY})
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
MAX_TURNS = 255.0  # NAV_LOITER_TURNS: ArduPilot keeps the turns in a byte ...
MIN_RADIUS_M, MAX_RADIUS_M = 1.0, 255.0  # ... and the radius in another (m)
MAX_YAW_RATE_DPS = 360.0
MAX_JUMPS = 64  # DO_JUMP items in one mission (AP_MISSION_MAX_NUM_DO_JUMP_COMMANDS is 15-100)
SPEED_HORIZONTAL, SPEED_CLIMB, SPEED_DESCENT = "horizontal", "climb", "descent"
_SPEED_TYPES = {0: SPEED_HORIZONTAL, 1: SPEED_HORIZONTAL, 2: SPEED_CLIMB, 3: SPEED_DESCENT}


@dataclass(frozen=True)
class MissionItem:
    """One mission item, field for field MISSION_ITEM_INT (the mission_type is the list's)."""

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

    def to_msg(self, target_system: int = 0, target_component: int = 0,
               mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION):
        """As a pymavlink MISSION_ITEM_INT message (of mission_type: MISSION, FENCE, RALLY)."""
        return mavlink.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command, self.current,
            self.autocontinue, self.param1, self.param2, self.param3, self.param4, self.x, self.y,
            self.z, mission_type,
        )


def command_name(cmd: int) -> str:
    """MAV_CMD's name without the prefix ("NAV_LOITER_TURNS"), or the number if unknown."""
    entry = mavlink.enums["MAV_CMD"].get(cmd)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else f"command {cmd}"


def item_name(item: MissionItem) -> str:
    """How a refusal names the item: "seq 3 NAV_LOITER_TURNS"."""
    return f"seq {item.seq} {command_name(item.command)}"


# NaN may stand in these params ("the default"): item yaw on takeoff, waypoint and land
_NAN_OK: dict[int, set[int]] = {CMD_TAKEOFF: {4}, CMD_WAYPOINT: {4}, CMD_LAND: {4}}


def validate_item(
    item: MissionItem,
    home_lat_deg: float | None = None,
    home_lon_deg: float | None = None,
) -> tuple[bool, int, str]:
    """Whether the vehicle can fly this item: (ok, MAV_MISSION_RESULT, reason).

    Refusals: MAV_MISSION_UNSUPPORTED (command), MAV_MISSION_UNSUPPORTED_FRAME (terrain or other
    frames), MAV_MISSION_INVALID_PARAMn (n = 1..4 params, 5 = x/latitude, 6 = y/longitude,
    7 = z/altitude) for non-finite or out-of-range values. With a home given, a position farther
    than MAX_RANGE_M from it is refused as x (the flat-earth conversion would be wrong). The
    reason starts with the item's seq and command name ("seq 3 NAV_LOITER_TURNS: ...").
    A DO_JUMP's target is checked by :meth:`Mission.from_items` (it needs the whole mission).
    """
    cmd, frame = item.command, item.frame
    name = item_name(item)
    if cmd not in SUPPORTED_COMMANDS:
        return False, RESULT_UNSUPPORTED, f"{name}: not supported by this vehicle"
    # the items that carry a position
    positioned = (cmd in NAV_COMMANDS and cmd not in POSITIONLESS_NAV) or cmd == CMD_ROI_LOCATION \
        or (cmd == CMD_ROI and item.param1 == ROI_MODE_LOCATION) \
        or (cmd == CMD_SET_HOME and item.param1 != 1 and (item.x or item.y or item.z))
    if positioned and frame not in NAV_FRAMES:
        why = ("terrain-relative altitude needs terrain data"
               if frame in (FRAME_TERRAIN_ALT, FRAME_TERRAIN_ALT_INT) else "unsupported frame")
        return False, RESULT_UNSUPPORTED_FRAME, f"{name}: frame {frame}: {why}"
    if not positioned and cmd not in (CMD_RTL,) and frame not in DO_FRAMES:
        return False, RESULT_UNSUPPORTED_FRAME, f"{name}: frame {frame} for an item " \
                                                "without a position"

    def bad(n: int, why: str) -> tuple[bool, int, str]:
        code = RESULT_INVALID_PARAM[n]
        assert code is not None, n  # n is 1..7
        return False, code, f"{name}: param{n} {why}"

    nan_ok = _NAN_OK.get(cmd, set())
    for n, v in enumerate(item.params, start=1):
        if not (math.isfinite(v) or (n in nan_ok and math.isnan(v))):
            return bad(n, f"= {v} is not finite")
    if not math.isfinite(item.z):
        return bad(7, f"(z) = {item.z} is not finite")
    p1, p2, p3, p4 = item.params
    if cmd == CMD_CHANGE_SPEED:
        if int(p1) not in _SPEED_TYPES or p1 != int(p1):
            return bad(1, f"= {p1}: speed type must be 0, 1, 2 or 3")
        if p2 > MAX_SPEED_MPS or (p2 < 0 and p2 != -1):
            return bad(2, f"= {p2} m/s: speed must be -1 (no change) or in "
                          f"[0, {MAX_SPEED_MPS:g}]")
        return True, RESULT_ACCEPTED, ""
    if cmd == CMD_JUMP:
        if p1 != int(p1) or not 1 <= p1 <= 65535:
            return bad(1, f"= {p1}: the target must be a mission seq (1 or more)")
        if p2 != int(p2) or p2 < -1 or p2 > 65535:
            return bad(2, f"= {p2}: the repeat count must be a whole number, -1 for ever")
        return True, RESULT_ACCEPTED, ""
    if cmd in (CMD_CONDITION_DELAY, CMD_NAV_DELAY):
        if cmd == CMD_NAV_DELAY and p1 < 0:
            return bad(1, f"= {p1}: a delay to a time of day needs a clock (not supported)")
        if not 0.0 <= p1 <= MAX_HOLD_S:
            return bad(1, f"= {p1} s: the delay must be in [0, {MAX_HOLD_S:g}]")
        return True, RESULT_ACCEPTED, ""
    if cmd == CMD_CONDITION_YAW:
        if p4 not in (0.0, 1.0):
            return bad(4, f"= {p4}: 0 (absolute) or 1 (relative)")
        if p4 == 0.0 and not 0.0 <= p1 <= 360.0:
            return bad(1, f"= {p1} deg: an absolute heading is in [0, 360]")
        if abs(p1) > 360.0:
            return bad(1, f"= {p1} deg: a turn is at most 360")
        if not 0.0 <= p2 <= MAX_YAW_RATE_DPS:
            return bad(2, f"= {p2} deg/s: the rate is in [0, {MAX_YAW_RATE_DPS:g}]")
        if p3 not in (-1.0, 0.0, 1.0):
            return bad(3, f"= {p3}: direction is -1, 0 or 1")
        return True, RESULT_ACCEPTED, ""
    if cmd == CMD_ROI and p1 not in (ROI_MODE_NONE, ROI_MODE_LOCATION):
        return False, RESULT_UNSUPPORTED, (f"{name}: param1 = {p1}: ROI mode not supported "
                                           "(only 0 none and 3 location)")
    if cmd == CMD_SET_HOME and p1 not in (0.0, 1.0):
        return bad(1, f"= {p1}: 1 (the current position) or 0 (the item's location)")
    if cmd in (CMD_RTL, CMD_ROI_NONE) or (cmd == CMD_ROI and p1 == ROI_MODE_NONE) or \
            not positioned:
        return True, RESULT_ACCEPTED, ""
    if cmd == CMD_WAYPOINT:
        if not 0.0 <= p1 <= MAX_HOLD_S:
            return bad(1, f"= {p1} s: hold time must be in [0, {MAX_HOLD_S:g}]")
        if not 0.0 <= p2 <= 100.0:
            return bad(2, f"= {p2} m: acceptance radius must be in [0, 100]")
    if cmd == CMD_LOITER_TIME and not 0.0 <= p1 <= MAX_HOLD_S:
        return bad(1, f"= {p1} s: loiter time must be in [0, {MAX_HOLD_S:g}]")
    if cmd == CMD_LOITER_TURNS:
        if not 0.0 < p1 <= MAX_TURNS:
            return bad(1, f"= {p1}: turns must be in (0, {MAX_TURNS:g}]")
        if not MIN_RADIUS_M <= abs(p3) <= MAX_RADIUS_M:
            return bad(3, f"= {p3} m: |radius| must be in [{MIN_RADIUS_M:g}, "
                          f"{MAX_RADIUS_M:g}] (negative: counter-clockwise)")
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


NavKind = Literal["takeoff", "waypoint", "land", "rtl", "loiter", "loiter_time", "loiter_turns",
                  "delay"]
_KIND: dict[int, NavKind] = {CMD_TAKEOFF: "takeoff", CMD_WAYPOINT: "waypoint", CMD_LAND: "land",
                             CMD_RTL: "rtl", CMD_LOITER_UNLIM: "loiter",
                             CMD_LOITER_TIME: "loiter_time", CMD_LOITER_TURNS: "loiter_turns",
                             CMD_NAV_DELAY: "delay"}
# kinds flown to their position and stopped at, as a waypoint with a hold is
STOP_KINDS = frozenset({"loiter", "loiter_time"})


@dataclass(frozen=True)
class SpeedChange:
    """A DO_CHANGE_SPEED, executed when the mission reaches its seq."""

    seq: int
    kind: str  # "horizontal", "climb" or "descent"
    speed_mps: float


@dataclass(frozen=True)
class ConditionDelay:
    """CONDITION_DELAY: the DO_ items after it wait delay_s."""

    seq: int
    delay_s: float


@dataclass(frozen=True)
class ConditionYaw:
    """CONDITION_YAW: a heading target; the DO_ items after it wait until it is reached."""

    seq: int
    angle_rad: float  # absolute (north = 0) or, relative, the turn's size (>= 0 clockwise)
    relative: bool
    direction: int  # -1 counter-clockwise, 1 clockwise, 0 the shorter way
    rate_radps: float | None  # None: the guidance default


@dataclass(frozen=True)
class SetRoi:
    """DO_SET_ROI_LOCATION / DO_SET_ROI_NONE: the nose points at pos_ned_m (None: ROI off)."""

    seq: int
    pos_ned_m: tuple[float, float, float] | None


@dataclass(frozen=True)
class SetHome:
    """DO_SET_HOME: home moves to (lat, lon, alt AMSL), or to the current position (None)."""

    seq: int
    lat_lon_alt: tuple[float, float, float] | None


Action = SpeedChange | ConditionDelay | ConditionYaw | SetRoi | SetHome


@dataclass(frozen=True)
class Jump:
    """DO_JUMP: to ``target`` (a seq), ``repeat`` times (-1: for ever)."""

    seq: int
    target: int
    repeat: int


@dataclass(frozen=True)
class Waypoint:
    """A navigation target in NED metres from home, with what the item asks for there.

    The leg flown towards a waypoint runs from the previous waypoint (the previous target) to it.
    """

    seq: int  # the mission item's seq (for MISSION_CURRENT / MISSION_ITEM_REACHED)
    kind: NavKind
    pos_ned_m: tuple[float, float, float]  # north, east, down from home (down < 0 above it)
    here: bool  # north and east are taken from the vehicle when the item starts
    hold_s: float = 0.0  # waypoint, loiter_time, delay: the hold (loiter: inf)
    accept_radius_m: float | None = None  # None: the guidance default
    yaw_rad: float | None = None  # None: keep the heading mode
    speed_changes: tuple[SpeedChange, ...] = ()  # DO_CHANGE_SPEED items just before this one
    alt_here: bool = False  # loiters with z = 0: at the altitude it has when the item starts
    turns: float = 0.0  # loiter_turns: how many
    radius_m: float = 0.0  # loiter_turns: the circle's radius (pos_ned_m is its centre)
    ccw: bool = False  # loiter_turns: counter-clockwise seen from above

    @property
    def alt_m(self) -> float:
        """Height above home, m."""
        return -self.pos_ned_m[2]


Step = Waypoint | Action | Jump | None  # what each seq is (None: home, seq 0)


def _nav_waypoint(it: MissionItem, home_lat: float, home_lon: float, home_alt: float,
                  pending: list[SpeedChange]) -> Waypoint:
    kind = _KIND[it.command]
    here = kind in ("takeoff", "rtl", "delay") or (it.x == 0 and it.y == 0)
    alt_here = kind == "delay" or (kind in ("loiter", "loiter_time", "loiter_turns")
                                   and it.z == 0.0)
    if kind in ("rtl", "delay"):
        ned = np.zeros(3)
    else:
        ned = _to_ned(it, home_lat, home_lon, home_alt, here)
        if kind == "land":
            ned[2] = 0.0  # lands on the ground (no terrain: the home level)
    yaw = it.param4 if kind in ("takeoff", "waypoint", "land") else math.nan
    hold = {"waypoint": float(it.param1), "loiter_time": float(it.param1),
            "delay": float(it.param1), "loiter": math.inf}.get(kind, 0.0)
    return Waypoint(
        seq=it.seq, kind=kind, pos_ned_m=(float(ned[0]), float(ned[1]), float(ned[2])),
        here=here, hold_s=hold,
        accept_radius_m=(float(it.param2) if kind == "waypoint" and it.param2 > 0.0
                         else None),
        yaw_rad=math.radians(yaw) if math.isfinite(yaw) else None,
        speed_changes=tuple(pending), alt_here=alt_here,
        turns=float(it.param1) if kind == "loiter_turns" else 0.0,
        radius_m=abs(float(it.param3)) if kind == "loiter_turns" else 0.0,
        ccw=kind == "loiter_turns" and it.param3 < 0.0,
    )


def _to_ned(it: MissionItem, home_lat: float, home_lon: float, home_alt: float,
            here: bool = False) -> np.ndarray:
    alt_amsl = it.z if it.frame in AMSL_FRAMES else home_alt + it.z
    lat, lon = (home_lat, home_lon) if here else (it.lat_deg, it.lon_deg)
    ned = geodetic_to_ned(lat, lon, alt_amsl, home_lat, home_lon, home_alt)
    if here:
        ned[:2] = 0.0
    return ned


def _action(it: MissionItem, home_lat: float, home_lon: float, home_alt: float) -> Step:
    cmd = it.command
    if cmd == CMD_CHANGE_SPEED:
        if it.param2 > 0.0:
            return SpeedChange(it.seq, _SPEED_TYPES[int(it.param1)], it.param2)
        return None  # no change
    if cmd == CMD_JUMP:
        return Jump(it.seq, int(it.param1), int(it.param2))
    if cmd == CMD_CONDITION_DELAY:
        return ConditionDelay(it.seq, float(it.param1))
    if cmd == CMD_CONDITION_YAW:
        return ConditionYaw(it.seq, math.radians(it.param1), it.param4 == 1.0, int(it.param3),
                            math.radians(it.param2) if it.param2 > 0.0 else None)
    if cmd == CMD_ROI_LOCATION or (cmd == CMD_ROI and it.param1 == ROI_MODE_LOCATION):
        ned = _to_ned(it, home_lat, home_lon, home_alt)
        return SetRoi(it.seq, (float(ned[0]), float(ned[1]), float(ned[2])))
    if cmd in (CMD_ROI_NONE, CMD_ROI):
        return SetRoi(it.seq, None)
    assert cmd == CMD_SET_HOME, cmd
    if it.param1 == 1 or not (it.x or it.y or it.z):
        return SetHome(it.seq, None)
    alt = it.z if it.frame in AMSL_FRAMES else home_alt + it.z
    return SetHome(it.seq, (it.lat_deg, it.lon_deg, float(alt)))


@dataclass(frozen=True)
class Mission:
    """A validated mission: the items as uploaded and the waypoints guidance flies.

    ``steps[seq]`` is what item seq is (a :class:`Waypoint`, an action, a :class:`Jump`, or
    None: home, a DO_CHANGE_SPEED that changes nothing); :meth:`next_nav` walks them.
    """

    items: tuple[MissionItem, ...]
    waypoints: tuple[Waypoint, ...]
    home_lat_deg: float
    home_lon_deg: float
    home_alt_m: float  # AMSL
    steps: tuple[Step, ...] = ()

    @staticmethod
    def from_items(items: Sequence[MissionItem], home_lat: float, home_lon: float,
                   home_alt: float) -> Mission:
        """Build the waypoints. ``items[0]`` is home (ArduPilot's convention) and is not flown.

        Raises ValueError naming the first item :func:`validate_item` refuses, a seq out of
        order, or a DO_JUMP whose target is not a later or earlier item of this mission.
        """
        items = tuple(items)
        for i, it in enumerate(items):
            if it.seq != i:
                raise ValueError(f"mission item {i} has seq {it.seq}: items must be 0, 1, 2, ...")
        wps: list[Waypoint] = []
        steps: list[Step] = [None]
        pending: list[SpeedChange] = []
        n_jumps = 0
        for it in items[1:]:
            ok, _, reason = validate_item(it, home_lat, home_lon)
            if not ok:
                raise ValueError(f"mission refused: {reason}")
            if it.command in NAV_COMMANDS:
                wp = _nav_waypoint(it, home_lat, home_lon, home_alt, pending)
                wps.append(wp)
                steps.append(wp)
                pending = []
                continue
            step = _action(it, home_lat, home_lon, home_alt)
            if isinstance(step, SpeedChange):
                pending.append(step)
            if isinstance(step, Jump):
                n_jumps += 1
                if not 1 <= step.target < len(items) or step.target == step.seq:
                    raise ValueError(f"mission refused: {item_name(it)}: param1 = "
                                     f"{step.target}: no item to jump to (1 to "
                                     f"{len(items) - 1}, not itself)")
                if n_jumps > MAX_JUMPS:
                    raise ValueError(f"mission refused: {item_name(it)}: more than "
                                     f"{MAX_JUMPS} DO_JUMP items")
            steps.append(step)
        return Mission(items, tuple(wps), float(home_lat), float(home_lon), float(home_alt),
                       tuple(steps))

    def nav_index(self, seq: int) -> int | None:
        """Index in ``waypoints`` of the first navigation item at or after ``seq``."""
        for i, wp in enumerate(self.waypoints):
            if wp.seq >= seq:
                return i
        return None

    def index_of(self, seq: int) -> int:
        """Index in ``waypoints`` of the navigation item seq."""
        return next(i for i, wp in enumerate(self.waypoints) if wp.seq == seq)

    def next_nav(self, seq: int, jumps: Mapping[int, int]
                 ) -> tuple[int | None, tuple[Action, ...], dict[int, int]]:
        """Walk the mission from item ``seq`` to the next navigation item, as AP_Mission does:
        (its index in ``waypoints`` or None at the end, the actions met on the way in order,
        the jump counts after the walk). ``jumps`` (seq of a DO_JUMP -> times it jumped) is not
        changed. A jump jumps while its count is below its repeat count (-1: always) and is
        passed over after that; a walk that meets no navigation item in 2 * len(items) steps
        (jumps with nothing to fly between them) ends the mission.
        """
        steps = self.steps or (None,) * len(self.items)
        counts = dict(jumps)
        actions: list[Action] = []
        s = max(seq, 1)
        for _ in range(2 * len(steps) + 2):
            if s >= len(steps):
                return None, tuple(actions), counts
            step = steps[s]
            if isinstance(step, Waypoint):
                return self.index_of(step.seq), tuple(actions), counts
            if isinstance(step, Jump):
                done = counts.get(step.seq, 0)
                if step.repeat < 0 or done < step.repeat:
                    counts[step.seq] = done + 1
                    s = step.target
                    continue
            elif step is not None:
                actions.append(step)
            s += 1
        return None, tuple(actions), counts

    def flows_on(self, i: int) -> bool:
        """Whether waypoint i is followed in item order by waypoint i + 1 with no DO_JUMP
        between them (guidance may then pass it at speed)."""
        if i + 1 >= len(self.waypoints):
            return False
        a, b = self.waypoints[i].seq, self.waypoints[i + 1].seq
        return not any(isinstance(st, Jump) for st in self.steps[a + 1:b])

    def path_ned_m(self, start_ned_m=(0.0, 0.0, 0.0), rtl_alt_m: float = 10.0) -> np.ndarray:
        """(N, 3) polyline the mission flies, from ``start_ned_m`` (home, on the ground).

        Takeoff is a vertical climb, land a horizontal approach at the current height then a
        vertical descent, RTL a climb to at least ``rtl_alt_m``, the return, the descent; a
        loiter is its location (a circle's centre), a delay adds nothing. Jumps are not
        followed (each item once, in order).
        """
        pts = [np.asarray(start_ned_m, dtype=float)]
        for wp in self.waypoints:
            prev = pts[-1]
            tgt = np.asarray(wp.pos_ned_m, dtype=float)
            if wp.alt_here:
                tgt[2] = prev[2]
            if wp.kind == "takeoff":
                pts.append(np.array([prev[0], prev[1], min(prev[2], tgt[2])]))
            elif wp.kind == "delay":
                continue
            elif wp.kind in ("waypoint", "loiter", "loiter_time", "loiter_turns"):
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
