"""Mission files: QGC WPL 110 text (.waypoints) and QGroundControl .plan JSON; the double circle.

- ``.waypoints`` (also ``.txt``; the code is in :mod:`autopilot.mission_store`, which the vehicle
  persists its mission with): read with pymavlink's ``mavwp.MAVWPLoader`` (versions 100, 110),
  written in its QGC WPL 110 layout (tab separated: seq current frame command p1 p2 p3 p4 lat lon
  alt autocontinue) by a loader subclass that prints latitude and longitude with 8 decimals, as
  Mission Planner does: mavwp's own ``save`` prints 6 (0.11 m), which would not survive a
  round trip of MISSION_ITEM_INT's 1e-7 degrees. Item 0 is home (ArduPilot's convention, see
  autopilot.mission).
- ``.plan``: QGroundControl's JSON (fileType "Plan", version 1; mission version 2 with
  plannedHomePosition [lat, lon, alt AMSL] and SimpleItems: command, frame, params[7] with NaN as
  null, autoContinue, doJumpId: a DO_JUMP's param1 names its target's doJumpId, which loading
  turns into the target's seq and saving writes as the seq). The home is plannedHomePosition,
  not an item; loading puts it
  back as item 0 (frame GLOBAL, NAV_WAYPOINT, z AMSL). Its ``geoFence`` (version 2: circles
  ``{"circle": {"center": [lat, lon], "radius": m}, "inclusion": bool}`` and polygons
  ``{"polygon": [[lat, lon], ...], "inclusion": bool}``) and ``rallyPoints`` (version 2:
  ``points`` [[lat, lon, alt above home], ...]) are read by :func:`load_plan` as the FENCE and
  RALLY items QGroundControl uploads for them (NAV_FENCE_CIRCLE_* with the radius in param1,
  NAV_FENCE_POLYGON_VERTEX_* with the vertex count in param1, frame GLOBAL; NAV_RALLY_POINT in
  GLOBAL_RELATIVE_ALT), and written back by :func:`save_mission`.

Frames: the files use MAV_FRAME_GLOBAL_RELATIVE_ALT (3), what Mission Planner and QGroundControl
write (the _INT variant, 6, is the deprecated alias; the vehicle accepts both), and
MAV_FRAME_MISSION (2) for DO_CHANGE_SPEED.

``python -m gcs_tools.mission_files`` rewrites the shipped files: the double circle, and
``loiter_jump_fence.plan`` (:func:`loiter_jump_fence`).
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from dataclasses import replace
from importlib import resources
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from autopilot.fence_rally import (
    CMD_CIRCLE_EXCLUSION,
    CMD_CIRCLE_INCLUSION,
    CMD_POLY_EXCLUSION,
    CMD_POLY_INCLUSION,
    CMD_RALLY,
    POLYGON_COMMANDS,
)
from autopilot.lib import geodesy
from autopilot.lib.geodesy import deg_to_e7, ned_to_geodetic
from autopilot.mission import (
    CMD_CHANGE_SPEED,
    CMD_JUMP,
    CMD_LAND,
    CMD_LOITER_TIME,
    CMD_LOITER_TURNS,
    CMD_SET_HOME,
    CMD_TAKEOFF,
    CMD_WAYPOINT,
    FRAME_GLOBAL,
    FRAME_MISSION,
    FRAME_RELATIVE_ALT,
    MissionItem,
)
from autopilot.mission_store import PreciseWPLoader, load_waypoints, save_waypoints

DEFAULT_HOME = geodesy.DEFAULT_HOME  # lat deg, lon deg, alt m AMSL (the plant's SIM_HOME_*)
WAYPOINT_SUFFIXES = (".waypoints", ".txt", ".mission")
PLAN_SUFFIX = ".plan"


# -- .waypoints: the format lives in autopilot.mission_store (the vehicle persists with it) -----

_PreciseWPLoader = PreciseWPLoader
_load_waypoints = load_waypoints
_save_waypoints = save_waypoints


# -- .plan --------------------------------------------------------------------------------------

def _json_num(v: float):
    return None if math.isnan(v) else v


def _num(v) -> float:
    return math.nan if v is None else float(v)


def _fence_dict(fence: Sequence[MissionItem]) -> dict:
    circles, polygons = [], []
    i = 0
    while i < len(fence):
        it = fence[i]
        if it.command in POLYGON_COMMANDS:
            n = int(it.param1)
            polygons.append({"inclusion": it.command == CMD_POLY_INCLUSION,
                             "polygon": [[v.lat_deg, v.lon_deg] for v in fence[i:i + n]],
                             "version": 1})
            i += max(n, 1)
        else:
            circles.append({"circle": {"center": [it.lat_deg, it.lon_deg],
                                       "radius": it.param1},
                            "inclusion": it.command == CMD_CIRCLE_INCLUSION, "version": 1})
            i += 1
    return {"circles": circles, "polygons": polygons, "version": 2}


def _fence_items(doc: dict, path: Path) -> list[MissionItem]:
    fence: list[MissionItem] = []
    geo = doc.get("geoFence") or {}
    for poly in geo.get("polygons", []):
        pts = poly["polygon"]
        cmd = CMD_POLY_INCLUSION if poly.get("inclusion", True) else CMD_POLY_EXCLUSION
        for lat, lon in pts:
            fence.append(MissionItem(len(fence), FRAME_GLOBAL, cmd, param1=float(len(pts)),
                                     x=deg_to_e7(float(lat)), y=deg_to_e7(float(lon))))
    for c in geo.get("circles", []):
        lat, lon = c["circle"]["center"]
        cmd = CMD_CIRCLE_INCLUSION if c.get("inclusion", True) else CMD_CIRCLE_EXCLUSION
        fence.append(MissionItem(len(fence), FRAME_GLOBAL, cmd,
                                 param1=float(c["circle"]["radius"]),
                                 x=deg_to_e7(float(lat)), y=deg_to_e7(float(lon))))
    return fence


def _rally_items(doc: dict) -> list[MissionItem]:
    pts = (doc.get("rallyPoints") or {}).get("points", [])
    return [MissionItem(i, FRAME_RELATIVE_ALT, CMD_RALLY, x=deg_to_e7(float(p[0])),
                        y=deg_to_e7(float(p[1])), z=float(p[2])) for i, p in enumerate(pts)]


def _plan_dict(items: Sequence[MissionItem], fence: Sequence[MissionItem] = (),
               rally: Sequence[MissionItem] = ()) -> dict:
    if not items:
        raise ValueError("a .plan needs at least the home item (seq 0)")
    home = items[0]
    out = []
    for jump_id, it in enumerate(items[1:], start=1):
        has_pos = it.frame != FRAME_MISSION
        entry = {
            "autoContinue": bool(it.autocontinue),
            "command": it.command,
            "doJumpId": jump_id,
            "frame": it.frame,
            "params": [_json_num(it.param1), _json_num(it.param2), _json_num(it.param3),
                       _json_num(it.param4), it.lat_deg if has_pos else 0,
                       it.lon_deg if has_pos else 0, it.z if has_pos else 0],
            "type": "SimpleItem",
        }
        if has_pos:
            entry.update({"AMSLAltAboveTerrain": None, "Altitude": it.z,
                          "AltitudeMode": 1 if it.frame == FRAME_RELATIVE_ALT else 2})
        out.append(dict(sorted(entry.items())))
    return {
        "fileType": "Plan",
        "geoFence": _fence_dict(fence),
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": 2,
            "firmwareType": mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,  # home at seq 0
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 2,
            "items": out,
            "plannedHomePosition": [home.lat_deg, home.lon_deg, home.z],
            "vehicleType": mavlink.MAV_TYPE_HELICOPTER,
            "version": 2,
        },
        "rallyPoints": {"points": [[r.lat_deg, r.lon_deg, r.z] for r in rally], "version": 2},
        "version": 1,
    }


def load_plan(path) -> tuple[list[MissionItem], list[MissionItem], list[MissionItem]]:
    """A .plan's (mission, fence, rally) items: the mission with home as item 0, the fence and
    rally lists seq from 0. ValueError (KeyError, TypeError) for what is not a plan."""
    path = Path(path)
    doc = json.loads(path.read_text())
    try:
        return _load_plan(path), _fence_items(doc, path), _rally_items(doc)
    except (KeyError, TypeError, IndexError) as exc:
        raise ValueError(f"{path}: malformed geoFence or rallyPoints ({exc!r})") from exc


def _load_plan(path: Path) -> list[MissionItem]:
    doc = json.loads(path.read_text())
    if doc.get("fileType") != "Plan":
        raise ValueError(f"{path}: fileType {doc.get('fileType')!r}, expected 'Plan'")
    mission = doc["mission"]
    lat, lon, alt = (float(v) for v in mission["plannedHomePosition"])
    items = [MissionItem(0, FRAME_GLOBAL, CMD_WAYPOINT, x=deg_to_e7(lat), y=deg_to_e7(lon), z=alt)]
    jump_ids: dict[int, int] = {}  # QGC's doJumpId -> seq (a DO_JUMP's param1 is a doJumpId)
    for entry in mission["items"]:
        if "doJumpId" in entry:
            jump_ids[int(entry["doJumpId"])] = len(items)
        if entry.get("type") != "SimpleItem":
            raise ValueError(f"{path}: item type {entry.get('type')!r} is not supported "
                             f"(only SimpleItem; complex items such as surveys are not)")
        p = [_num(v) for v in entry["params"]]
        if len(p) != 7:
            raise ValueError(f"{path}: an item has {len(p)} params, expected 7")
        items.append(MissionItem(
            seq=len(items), frame=int(entry["frame"]), command=int(entry["command"]),
            autocontinue=int(bool(entry.get("autoContinue", True))),
            param1=p[0], param2=p[1], param3=p[2], param4=p[3],
            x=deg_to_e7(p[4]) if math.isfinite(p[4]) else 0,
            y=deg_to_e7(p[5]) if math.isfinite(p[5]) else 0,
            z=p[6] if math.isfinite(p[6]) else 0.0,
        ))
    for i, it in enumerate(items):
        if it.command == CMD_JUMP and math.isfinite(it.param1):
            target = jump_ids.get(int(it.param1))
            if target is None:
                raise ValueError(f"{path}: item {i} DO_JUMP to doJumpId {it.param1:g}, which "
                                 "no item has")
            items[i] = replace(it, param1=float(target))
    return items


# -- public -------------------------------------------------------------------------------------

def load_mission(path) -> list[MissionItem]:
    """Read a .waypoints (QGC WPL) or .plan (QGroundControl JSON) file; item 0 is home."""
    path = Path(path)
    if path.suffix == PLAN_SUFFIX:
        return _load_plan(path)
    if path.suffix in WAYPOINT_SUFFIXES:
        return _load_waypoints(path)
    raise ValueError(f"{path}: unknown mission file type (expected .waypoints or .plan)")


def save_mission(path, items: Sequence[MissionItem], fence: Sequence[MissionItem] = (),
                 rally: Sequence[MissionItem] = ()) -> None:
    """Write items (item 0 = home) as .waypoints or .plan, chosen by the suffix (a .plan also
    holds the fence and rally items; a .waypoints file cannot)."""
    path = Path(path)
    if path.suffix == PLAN_SUFFIX:
        path.write_text(json.dumps(_plan_dict(items, fence, rally), indent=4) + "\n")
    elif path.suffix in WAYPOINT_SUFFIXES:
        if fence or rally:
            raise ValueError(f"{path}: a .waypoints file holds no fence or rally points "
                             "(use .plan)")
        _save_waypoints(path, items)
    else:
        raise ValueError(f"{path}: unknown mission file type (expected .waypoints or .plan)")


def double_circle(home_lat: float, home_lon: float, home_alt: float, radius_m: float = 10.0,
                  alt_lo: float = 10.0, alt_hi: float = 20.0, speed_mps: float = 2.0,
                  step_deg: float = 15.0) -> list[MissionItem]:
    """Castillo's double circle as mission items (item 0 = home).

    Layout: 0 home (frame GLOBAL, z = home_alt AMSL); 1 NAV_TAKEOFF to alt_lo above home;
    2 DO_CHANGE_SPEED (ground speed) to speed_mps; then the two loops: a circle of radius_m whose
    centre is radius_m north of home, so it starts and ends above home, flown clockwise seen from
    above (north, east, south, west of the centre: the first leg heads west), one waypoint every
    step_deg, the height rising linearly with the angle from alt_lo to alt_hi over the first loop
    and back to alt_lo over the second (the start point is the takeoff point, so the waypoints are
    at step_deg, 2 step_deg, ..., 720 deg); last NAV_LAND at home. Waypoints: hold 0, default
    acceptance radius, yaw NaN (keep the heading). With the defaults: 52 items (seq 0..51), 48
    waypoints.
    """
    n_loop = round(360.0 / step_deg)
    if n_loop < 3 or abs(n_loop * step_deg - 360.0) > 1e-9:
        raise ValueError(f"step_deg={step_deg}: must divide 360 into at least 3 steps")
    home_x, home_y = deg_to_e7(home_lat), deg_to_e7(home_lon)
    items = [
        MissionItem(0, FRAME_GLOBAL, CMD_WAYPOINT, x=home_x, y=home_y, z=float(home_alt)),
        MissionItem(1, FRAME_RELATIVE_ALT, CMD_TAKEOFF, param4=math.nan, x=home_x, y=home_y,
                    z=float(alt_lo)),
        MissionItem(2, FRAME_MISSION, CMD_CHANGE_SPEED, param1=1.0, param2=float(speed_mps),
                    param3=-1.0),
    ]
    for k in range(1, 2 * n_loop + 1):
        ang = math.radians(180.0 + k * step_deg)  # from the centre; 180 deg = home (south)
        north = radius_m + radius_m * math.cos(ang)
        east = radius_m * math.sin(ang)
        frac = k / n_loop
        alt = alt_lo + (alt_hi - alt_lo) * (frac if k <= n_loop else 2.0 - frac)
        lat, lon, _ = ned_to_geodetic((north, east, 0.0), home_lat, home_lon, home_alt)
        items.append(MissionItem(len(items), FRAME_RELATIVE_ALT, CMD_WAYPOINT, param4=math.nan,
                                 x=deg_to_e7(lat), y=deg_to_e7(lon), z=round(alt, 6)))
    items.append(MissionItem(len(items), FRAME_RELATIVE_ALT, CMD_LAND, param4=math.nan,
                             x=home_x, y=home_y, z=0.0))
    return items


def loiter_jump_fence(home_lat: float, home_lon: float, home_alt: float
                      ) -> tuple[list[MissionItem], list[MissionItem], list[MissionItem]]:
    """A short plan of the items beyond waypoints, with a geofence and a rally point: (mission,
    fence, rally) items, NED metres from home below.

    Mission: 1 NAV_TAKEOFF to 4 m; 2 NAV_LOITER_TURNS, one clockwise turn of radius 2 m round
    (4, 0); 3, 4 waypoints (6, 3) and (3, 3); 5 DO_JUMP to 3, repeated twice (3, 4 are flown three
    times); 6 NAV_LOITER_TIME 1 s at (3, 0); 7 DO_SET_HOME there (param1 = 1, the current
    position); 8 a waypoint at (30, 0), beyond the fence; 9 NAV_LAND at home (not reached with
    the fence on). Fence: an inclusion circle of 15 m round the takeoff point. Rally: (9, -3)
    at 5 m. With FENCE_ENABLE = 1 the vehicle breaches the fence on its way to item 8 and
    returns (FENCE_ACTION 1, RTL) to the rally point, nearer than home, where it lands; about
    80 s of flight.
    """
    def xy(n: float, e: float) -> tuple[int, int]:
        lat, lon, _ = ned_to_geodetic((n, e, 0.0), home_lat, home_lon, home_alt)
        return deg_to_e7(lat), deg_to_e7(lon)

    rel = FRAME_RELATIVE_ALT
    hx, hy = xy(0.0, 0.0)

    def at(seq: int, cmd: int, n: float, e: float, **kw) -> MissionItem:
        x, y = xy(n, e)
        return MissionItem(seq, rel, cmd, x=x, y=y, z=4.0, **kw)

    items = [
        MissionItem(0, FRAME_GLOBAL, CMD_WAYPOINT, x=hx, y=hy, z=float(home_alt)),
        MissionItem(1, rel, CMD_TAKEOFF, param4=math.nan, x=hx, y=hy, z=4.0),
        at(2, CMD_LOITER_TURNS, 4.0, 0.0, param1=1.0, param3=2.0),
        at(3, CMD_WAYPOINT, 6.0, 3.0, param4=math.nan),
        at(4, CMD_WAYPOINT, 3.0, 3.0, param4=math.nan),
        MissionItem(5, FRAME_MISSION, CMD_JUMP, param1=3, param2=2),
        at(6, CMD_LOITER_TIME, 3.0, 0.0, param1=1.0),
        MissionItem(7, FRAME_MISSION, CMD_SET_HOME, param1=1.0),  # home: here
        at(8, CMD_WAYPOINT, 30.0, 0.0, param4=math.nan),
        MissionItem(9, rel, CMD_LAND, param4=math.nan, x=hx, y=hy),
    ]
    fence = [MissionItem(0, FRAME_GLOBAL, CMD_CIRCLE_INCLUSION, param1=15.0, x=hx, y=hy)]
    rx, ry = xy(9.0, -3.0)
    rally = [MissionItem(0, rel, CMD_RALLY, x=rx, y=ry, z=5.0)]
    return items, fence, rally


def shipped(name: str) -> Path:
    """Path of a mission shipped with gcs_tools (package data), e.g. "double_circle.waypoints"."""
    folder = resources.files("gcs_tools").joinpath("missions")
    res = folder.joinpath(name)
    if not res.is_file():
        names = sorted(p.name for p in folder.iterdir() if p.is_file())
        raise FileNotFoundError(f"no shipped mission {name!r}; shipped: {', '.join(names)}")
    return Path(str(res))


def write_shipped(folder=None) -> list[Path]:
    """(Re)write the shipped mission files (default: the package's missions folder)."""
    folder = Path(folder) if folder is not None else Path(__file__).parent / "missions"
    folder.mkdir(parents=True, exist_ok=True)
    items = double_circle(*DEFAULT_HOME)
    paths = [folder / "double_circle.waypoints", folder / "double_circle.plan"]
    for p in paths:
        save_mission(p, items)
    paths.append(folder / "loiter_jump_fence.plan")
    save_mission(paths[-1], *loiter_jump_fence(*DEFAULT_HOME))
    return paths


if __name__ == "__main__":
    for written in write_shipped(sys.argv[1] if len(sys.argv) > 1 else None):
        print(written)
