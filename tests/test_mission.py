"""Mission model (validate_item, Mission.from_items, the path) and mission files.

Given items as a ground station uploads them, Then the refusals carry the right
MAV_MISSION_RESULT, the waypoints land at the right NED metres, and the files round-trip exactly
(the shipped double circle equals what double_circle() builds).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from pymavlink import mavwp
from pymavlink.dialects.v20 import common as mavlink

from autopilot.lib.geodesy import geodetic_to_ned
from autopilot.mission import (
    CMD_CHANGE_SPEED,
    CMD_LAND,
    CMD_RTL,
    CMD_TAKEOFF,
    CMD_WAYPOINT,
    FRAME_GLOBAL,
    FRAME_GLOBAL_INT,
    FRAME_MISSION,
    FRAME_RELATIVE_ALT,
    FRAME_RELATIVE_ALT_INT,
    Mission,
    MissionItem,
    path_error_m,
    validate_item,
)
from gcs_tools.mission_files import (
    DEFAULT_HOME,
    double_circle,
    load_mission,
    save_mission,
    shipped,
)

LAT, LON, ALT = DEFAULT_HOME
HX, HY = round(LAT * 1e7), round(LON * 1e7)


def same(a: MissionItem, b: MissionItem, tol=1e-6) -> bool:
    """Field-by-field equality with NaN == NaN and a float tolerance (files print 6 decimals)."""
    for f in a.__dataclass_fields__:
        x, y = getattr(a, f), getattr(b, f)
        if isinstance(x, float) or isinstance(y, float):
            if math.isnan(x) and math.isnan(y):
                continue
            if not math.isclose(x, y, rel_tol=0.0, abs_tol=tol):
                return False
        elif x != y:
            return False
    return True


def wp(seq, north=0.0, east=0.0, alt=10.0, frame=FRAME_RELATIVE_ALT, cmd=CMD_WAYPOINT, **kw):
    lat, lon, _ = _geo(north, east)
    return MissionItem(seq, frame, cmd, x=round(lat * 1e7), y=round(lon * 1e7), z=alt, **kw)


def _geo(north, east):
    from autopilot.lib.geodesy import ned_to_geodetic
    return ned_to_geodetic((north, east, 0.0), LAT, LON, ALT)


HOME = MissionItem(0, FRAME_GLOBAL, CMD_WAYPOINT, x=HX, y=HY, z=ALT)


# -- validate_item ------------------------------------------------------------------------------

@pytest.mark.parametrize("item, code", [
    (wp(1, frame=mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
    (wp(1, frame=mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT),
     mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
    (wp(1, frame=mavlink.MAV_FRAME_LOCAL_NED), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
    (wp(1, cmd=mavlink.MAV_CMD_NAV_SPLINE_WAYPOINT), mavlink.MAV_MISSION_UNSUPPORTED),
    (MissionItem(1, FRAME_MISSION, mavlink.MAV_CMD_DO_SET_SERVO, param1=1, param2=2),
     mavlink.MAV_MISSION_UNSUPPORTED),
    (MissionItem(1, FRAME_RELATIVE_ALT, CMD_WAYPOINT, x=91 * 10**7, y=HY, z=10),
     mavlink.MAV_MISSION_INVALID_PARAM5_X),
    (MissionItem(1, FRAME_RELATIVE_ALT, CMD_WAYPOINT, x=HX, y=-181 * 10**7, z=10),
     mavlink.MAV_MISSION_INVALID_PARAM6_Y),
    (wp(1, alt=math.nan), mavlink.MAV_MISSION_INVALID_PARAM7),
    (wp(1, alt=5000.0), mavlink.MAV_MISSION_INVALID_PARAM7),
    (wp(1, param1=math.nan), mavlink.MAV_MISSION_INVALID_PARAM1),
    (wp(1, param1=-1.0), mavlink.MAV_MISSION_INVALID_PARAM1),
    (wp(1, param2=math.inf), mavlink.MAV_MISSION_INVALID_PARAM2),
    (wp(1, param4=math.inf), mavlink.MAV_MISSION_INVALID_PARAM4),
    (MissionItem(1, FRAME_MISSION, CMD_CHANGE_SPEED, param1=1, param2=50.0),
     mavlink.MAV_MISSION_INVALID_PARAM2),
    (MissionItem(1, FRAME_MISSION, CMD_CHANGE_SPEED, param1=7, param2=2.0),
     mavlink.MAV_MISSION_INVALID_PARAM1),
    (MissionItem(1, FRAME_MISSION, CMD_CHANGE_SPEED, param1=1, param2=2.0, param4=math.nan),
     mavlink.MAV_MISSION_INVALID_PARAM4),
    (MissionItem(1, FRAME_RELATIVE_ALT, CMD_RTL, param1=math.nan),
     mavlink.MAV_MISSION_INVALID_PARAM1),
])
def test_validate_item_refuses_with_the_mission_result_code(item, code):
    ok, result, reason = validate_item(item)
    assert not ok and result == code and f"seq {item.seq}" in reason


def test_validate_item_refuses_far_from_home_only_with_a_home():
    far = wp(1, north=20_000.0)
    assert validate_item(far)[0]
    ok, code, reason = validate_item(far, LAT, LON)
    assert not ok and code == mavlink.MAV_MISSION_INVALID_PARAM5_X and "from home" in reason


def test_validate_item_accepts_the_supported_items():
    for item in double_circle(*DEFAULT_HOME):
        assert validate_item(item, LAT, LON) == (True, mavlink.MAV_MISSION_ACCEPTED, "")
    for item in [wp(1, frame=FRAME_RELATIVE_ALT_INT), wp(1, frame=FRAME_GLOBAL_INT, alt=30.0),
                 wp(1, param4=math.nan), MissionItem(1, FRAME_MISSION, CMD_RTL),
                 MissionItem(1, FRAME_RELATIVE_ALT, CMD_CHANGE_SPEED, param1=2, param2=0.5),
                 MissionItem(1, FRAME_MISSION, CMD_CHANGE_SPEED, param1=1, param2=-1)]:
        assert validate_item(item)[0], item


# -- Mission.from_items -------------------------------------------------------------------------

def test_from_items_converts_frames_and_params_to_ned_waypoints():
    items = [
        HOME,
        MissionItem(1, FRAME_RELATIVE_ALT, CMD_TAKEOFF, x=HX + 50, y=HY, z=8.0, param4=math.nan),
        MissionItem(2, FRAME_MISSION, CMD_CHANGE_SPEED, param1=1, param2=3.0),
        MissionItem(3, FRAME_MISSION, CMD_CHANGE_SPEED, param1=2, param2=0.7),
        wp(4, north=30.0, east=-20.0, alt=12.0, param1=4.0, param2=2.5, param4=90.0),
        wp(5, north=10.0, east=5.0, alt=40.0, frame=FRAME_GLOBAL, param4=math.nan),  # AMSL
        MissionItem(6, FRAME_RELATIVE_ALT, CMD_WAYPOINT, z=15.0),  # lat = lon = 0: here
        MissionItem(7, FRAME_RELATIVE_ALT, CMD_RTL),
        wp(8, cmd=CMD_LAND, north=3.0, alt=0.0),
    ]
    m = Mission.from_items(items, LAT, LON, ALT)
    assert [w.seq for w in m.waypoints] == [1, 4, 5, 6, 7, 8]
    assert [w.kind for w in m.waypoints] == ["takeoff", "waypoint", "waypoint", "waypoint",
                                            "rtl", "land"]
    to, w4, w5, w6, rtl, land = m.waypoints
    assert to.here and to.pos_ned_m == (0.0, 0.0, -8.0)  # takeoff: vertical, where it is
    assert np.allclose(w4.pos_ned_m, (30.0, -20.0, -12.0), atol=0.02)
    assert (w4.hold_s, w4.accept_radius_m) == (4.0, 2.5)
    assert w4.yaw_rad == pytest.approx(math.pi / 2)
    assert [(s.seq, s.kind, s.speed_mps) for s in w4.speed_changes] == [
        (2, "horizontal", 3.0), (3, "climb", 0.7)]
    assert np.allclose(w5.pos_ned_m, (10.0, 5.0, -30.0), atol=0.02)
    assert w5.accept_radius_m is None and w5.yaw_rad is None  # 30 m above home, keep yaw
    assert w6.yaw_rad == 0.0  # param4 = 0 is a yaw (north), as the spec says; NaN keeps it
    assert w6.here and w6.alt_m == 15.0
    assert rtl.pos_ned_m == (0.0, 0.0, 0.0)
    assert not land.here and np.allclose(land.pos_ned_m, (3.0, 0.0, 0.0), atol=0.02)
    assert m.nav_index(2) == 1 and m.nav_index(8) == 5 and m.nav_index(9) is None


def test_from_items_refuses_a_bad_item_or_sequence():
    with pytest.raises(ValueError, match="seq 1 NAV_WAYPOINT: frame 10"):
        Mission.from_items([HOME, wp(1, frame=10)], LAT, LON, ALT)
    with pytest.raises(ValueError, match="seq"):
        Mission.from_items([HOME, wp(2)], LAT, LON, ALT)


def test_mission_item_message_round_trip():
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    for item in double_circle(*DEFAULT_HOME)[:5]:
        buf = item.to_msg(1, 1).pack(mav)
        msg = mav.parse_char(buf)
        assert msg.get_type() == "MISSION_ITEM_INT"
        assert same(MissionItem.from_msg(msg), item, tol=1e-5)  # float32 params and z
    legacy = mavlink.MAVLink_mission_item_message(1, 1, 3, 3, 16, 0, 1, 0, 0, 0, 0, LAT, LON, 5.0)
    assert MissionItem.from_msg(legacy).x == HX


def test_path_error_is_the_distance_to_the_polyline():
    items = [HOME, MissionItem(1, FRAME_RELATIVE_ALT, CMD_TAKEOFF, z=10.0),
             wp(2, north=20.0, alt=10.0), wp(3, cmd=CMD_LAND, north=20.0, alt=0.0)]
    m = Mission.from_items(items, LAT, LON, ALT)
    path = m.path_ned_m()
    assert np.allclose(path, [[0, 0, 0], [0, 0, -10], [20, 0, -10], [20, 0, -10], [20, 0, 0]],
                       atol=0.01)
    assert path_error_m([0.0, 0.0, -5.0], m) == pytest.approx(0.0, abs=1e-9)  # on the climb
    assert path_error_m([10.0, 3.0, -10.0], m) == pytest.approx(3.0, abs=0.01)
    assert path_error_m([10.0, 0.0, -6.0], m) == pytest.approx(4.0, abs=0.01)
    many = path_error_m(np.array([[10.0, 3.0, -10.0], [25.0, 0.0, -2.0]]), m)
    assert many.shape == (2,) and many == pytest.approx([3.0, 5.0], abs=0.01)


# -- files and the double circle ----------------------------------------------------------------

def test_double_circle_layout():
    items = double_circle(*DEFAULT_HOME)
    assert len(items) == 52 and [it.seq for it in items] == list(range(52))
    assert (items[0].command, items[0].frame, items[0].z) == (CMD_WAYPOINT, FRAME_GLOBAL, ALT)
    assert (items[1].command, items[1].z) == (CMD_TAKEOFF, 10.0)
    assert (items[2].command, items[2].param1, items[2].param2) == (CMD_CHANGE_SPEED, 1.0, 2.0)
    assert items[-1].command == CMD_LAND and (items[-1].x, items[-1].y) == (HX, HY)
    circle = items[3:-1]
    assert len(circle) == 48 and all(it.command == CMD_WAYPOINT for it in circle)
    assert all(it.frame == FRAME_RELATIVE_ALT and math.isnan(it.param4) for it in circle)
    ned = np.array([geodetic_to_ned(it.lat_deg, it.lon_deg, 0.0, LAT, LON, 0.0) for it in circle])
    radius = np.hypot(ned[:, 0] - 10.0, ned[:, 1])
    assert np.allclose(radius, 10.0, atol=0.02)  # centre 10 m north of home
    assert np.allclose(ned[-1, :2], 0.0, atol=0.02) and np.allclose(ned[23, :2], 0, atol=0.02)
    assert ned[0, 1] < 0.0  # the first leg heads west: clockwise seen from above
    ang = np.degrees(np.unwrap(np.arctan2(ned[:, 1], ned[:, 0] - 10.0)))
    assert np.allclose(np.diff(ang), 15.0, atol=0.2)
    alts = np.array([it.z for it in circle])
    assert alts[23] == pytest.approx(20.0) and alts[-1] == pytest.approx(10.0)
    assert np.all(np.diff(alts[:24]) > 0) and np.all(np.diff(alts[24:]) < 0)
    # rebuilt around another home and at another speed
    other = double_circle(47.0, 8.0, 400.0, speed_mps=1.5)
    assert other[2].param2 == 1.5 and other[0].z == 400.0


@pytest.mark.parametrize("name", ["double_circle.waypoints", "double_circle.plan"])
def test_shipped_files_equal_double_circle(name):
    loaded = load_mission(shipped(name))
    built = double_circle(*DEFAULT_HOME)
    assert len(loaded) == len(built)
    for a, b in zip(loaded, built, strict=True):
        assert same(a, b), (a, b)


def test_shipped_waypoints_read_by_plain_mavwp():
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(shipped("double_circle.waypoints"))) == 52
    assert loader.wp(51).command == CMD_LAND


def test_shipped_plan_is_qgc_json():
    doc = json.loads(shipped("double_circle.plan").read_text())
    assert doc["fileType"] == "Plan" and doc["version"] == 1
    mission = doc["mission"]
    assert mission["version"] == 2 and mission["plannedHomePosition"] == [LAT, LON, ALT]
    assert len(mission["items"]) == 51
    for jump_id, entry in enumerate(mission["items"], start=1):
        assert entry["type"] == "SimpleItem" and entry["doJumpId"] == jump_id
        assert len(entry["params"]) == 7 and entry["autoContinue"] is True
    assert mission["items"][0]["params"][3] is None  # NaN yaw is null


def test_shipped_unknown_name():
    with pytest.raises(FileNotFoundError, match="double_circle"):
        shipped("nope.waypoints")


@pytest.mark.parametrize("suffix", [".waypoints", ".plan"])
def test_file_round_trip(tmp_path, suffix):
    rng = np.random.default_rng(3)
    items = [HOME]
    for seq in range(1, 30):
        north, east = rng.uniform(-500, 500, 2)
        lat, lon, _ = _geo(north, east)
        items.append(MissionItem(
            seq, int(rng.choice([FRAME_RELATIVE_ALT, FRAME_GLOBAL, FRAME_RELATIVE_ALT_INT])),
            int(rng.choice([CMD_WAYPOINT, CMD_LAND])), 0, 1,
            round(float(rng.uniform(0, 10)), 3), round(float(rng.uniform(0, 5)), 3), 0.0,
            math.nan if seq % 3 else round(float(rng.uniform(-180, 180)), 3),
            round(lat * 1e7), round(lon * 1e7), round(float(rng.uniform(0, 100)), 3)))
    items.append(MissionItem(30, FRAME_MISSION, CMD_CHANGE_SPEED, param1=1, param2=4.5,
                             param3=-1))
    path = tmp_path / f"m{suffix}"
    save_mission(path, items)
    back = load_mission(path)
    assert len(back) == len(items)
    for a, b in zip(back, items, strict=True):
        assert same(a, b), (a, b)  # x, y exact to 1e-7 degrees


def test_unknown_file_type(tmp_path):
    with pytest.raises(ValueError, match="unknown mission file type"):
        save_mission(tmp_path / "m.kml", [HOME])
