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
  null, autoContinue, doJumpId). The home is plannedHomePosition, not an item; loading puts it
  back as item 0 (frame GLOBAL, NAV_WAYPOINT, z AMSL).

Frames: the files use MAV_FRAME_GLOBAL_RELATIVE_ALT (3), what Mission Planner and QGroundControl
write (the _INT variant, 6, is the deprecated alias; the vehicle accepts both), and
MAV_FRAME_MISSION (2) for DO_CHANGE_SPEED.

``python -m gcs_tools.mission_files`` rewrites the shipped double-circle files.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from autopilot.lib import geodesy
from autopilot.lib.geodesy import deg_to_e7, ned_to_geodetic
from autopilot.mission import (
    CMD_CHANGE_SPEED,
    CMD_LAND,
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


def _plan_dict(items: Sequence[MissionItem]) -> dict:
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
        "geoFence": {"circles": [], "polygons": [], "version": 2},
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
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def _load_plan(path: Path) -> list[MissionItem]:
    doc = json.loads(path.read_text())
    if doc.get("fileType") != "Plan":
        raise ValueError(f"{path}: fileType {doc.get('fileType')!r}, expected 'Plan'")
    mission = doc["mission"]
    lat, lon, alt = (float(v) for v in mission["plannedHomePosition"])
    items = [MissionItem(0, FRAME_GLOBAL, CMD_WAYPOINT, x=deg_to_e7(lat), y=deg_to_e7(lon), z=alt)]
    for entry in mission["items"]:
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


def save_mission(path, items: Sequence[MissionItem]) -> None:
    """Write items (item 0 = home) as .waypoints or .plan, chosen by the suffix."""
    path = Path(path)
    if path.suffix == PLAN_SUFFIX:
        path.write_text(json.dumps(_plan_dict(items), indent=4) + "\n")
    elif path.suffix in WAYPOINT_SUFFIXES:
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


def shipped(name: str) -> Path:
    """Path of a mission shipped with gcs_tools (package data), e.g. "double_circle.waypoints"."""
    folder = resources.files("gcs_tools").joinpath("missions")
    res = folder.joinpath(name)
    if not res.is_file():
        names = sorted(p.name for p in folder.iterdir() if p.is_file())
        raise FileNotFoundError(f"no shipped mission {name!r}; shipped: {', '.join(names)}")
    return Path(str(res))


def write_shipped(folder=None) -> list[Path]:
    """(Re)write the shipped double-circle files (default: the package's missions folder)."""
    folder = Path(folder) if folder is not None else Path(__file__).parent / "missions"
    folder.mkdir(parents=True, exist_ok=True)
    items = double_circle(*DEFAULT_HOME)
    paths = [folder / "double_circle.waypoints", folder / "double_circle.plan"]
    for p in paths:
        save_mission(p, items)
    return paths


if __name__ == "__main__":
    for written in write_shipped(sys.argv[1] if len(sys.argv) > 1 else None):
        print(written)
