"""The geofence and rally points (issue 17 part 5): pure logic, the protocol, the breach.

Given fence and rally items as QGroundControl uploads them (mission types FENCE and RALLY),
When the vehicle's MissionServer receives them, or the fence logic checks a position, or the
commander sees a breach, Then: the lists round-trip and persist across a restart, a malformed
item is refused naming it and nothing changes, a breach is named and acts as FENCE_ACTION says,
and the .plan file's geoFence and rallyPoints sections read back as the items.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot.fence_rally import (
    CMD_CIRCLE_EXCLUSION,
    CMD_CIRCLE_INCLUSION,
    CMD_FENCE_RETURN,
    CMD_POLY_INCLUSION,
    CMD_RALLY,
    Fence,
    FenceConfig,
    breaches,
    point_in_polygon,
    rally_points_ned,
)
from autopilot.lib.geodesy import deg_to_e7, ned_to_geodetic
from autopilot.mission import FRAME_GLOBAL, FRAME_RELATIVE_ALT, MissionItem
from autopilot.mission_protocol import MissionServer
from autopilot.vehicle.commander import Commander, NavAction
from gcs_tools.mission_files import DEFAULT_HOME, load_plan, save_mission
from tests.test_mission_protocol import Gcs, short_mission

FENCE, RALLY = M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY
LAT, LON, ALT = DEFAULT_HOME


def xy(n: float, e: float) -> tuple[int, int]:
    lat, lon, _ = ned_to_geodetic((n, e, 0.0), LAT, LON, ALT)
    return deg_to_e7(lat), deg_to_e7(lon)


def fence_items() -> list[MissionItem]:
    """A 4-vertex inclusion square 20 m on a side round home, an exclusion circle in it."""
    square = [(-10.0, -10.0), (-10.0, 10.0), (10.0, 10.0), (10.0, -10.0)]
    items = [MissionItem(i, FRAME_GLOBAL, CMD_POLY_INCLUSION, param1=4.0,
                         x=xy(*p)[0], y=xy(*p)[1]) for i, p in enumerate(square)]
    x, y = xy(5.0, 5.0)
    items.append(MissionItem(4, FRAME_GLOBAL, CMD_CIRCLE_EXCLUSION, param1=2.0, x=x, y=y))
    return items


def rally_items() -> list[MissionItem]:
    return [MissionItem(i, FRAME_RELATIVE_ALT, CMD_RALLY, x=xy(*p)[0], y=xy(*p)[1], z=6.0)
            for i, p in enumerate([(8.0, -3.0), (-20.0, 0.0)])]


ON = FenceConfig(enable=True)


# -- the fence's geometry ------------------------------------------------------------------------

def test_zones_say_which_fence_is_breached():
    f = Fence.from_items(fence_items(), LAT, LON)
    assert [z.inclusion for z in f.zones] == [True, False]
    assert breaches([0.0, 0.0, -5.0], ON, f) == ()
    assert breaches([12.0, 0.0, -5.0], ON, f) == ("zone 0",)  # outside the square
    assert breaches([5.0, 5.5, -5.0], ON, f) == ("zone 4",)  # inside the exclusion circle
    assert breaches([0.0, 0.0, -120.0], ON, f) == ("altitude",)  # FENCE_ALT_MAX 100
    assert breaches([0.0, 400.0, -5.0], ON, f) == ("circle", "zone 0")  # FENCE_RADIUS 300
    assert breaches([12.0, 0.0, -5.0], FenceConfig(enable=False), f) == ()
    assert breaches([12.0, 0.0, -120.0], FenceConfig(enable=True, types=1), f) == ("altitude",)


def test_point_in_polygon_matches_a_dense_grid_of_a_concave_polygon():
    # an L shape: the unit square's [0, 2] x [0, 2] without [1, 2] x [1, 2]
    poly = [(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)]
    rng = np.random.default_rng(17)
    for x, y in rng.uniform(-0.5, 2.5, size=(400, 2)):
        want = 0 < x < 2 and 0 < y < 2 and not (x > 1 and y > 1)
        assert point_in_polygon(x, y, poly) == want, (x, y)


def test_a_polygon_whose_vertices_disagree_is_refused_naming_the_vertex():
    items = fence_items()
    items[2] = MissionItem(**{**items[2].__dict__, "param1": 5.0})
    with pytest.raises(ValueError, match="seq 2 NAV_FENCE_POLYGON_VERTEX_INCLUSION"):
        Fence.from_items(items, LAT, LON)
    with pytest.raises(ValueError, match="only 3 items"):
        Fence.from_items(fence_items()[:3], LAT, LON)


def test_rally_points_in_ned_with_their_altitude_above_home():
    pts = rally_points_ned(rally_items(), *DEFAULT_HOME)
    assert np.allclose(pts[0], (8.0, -3.0, -6.0), atol=0.02)


# -- the protocol ------------------------------------------------------------------------------

@pytest.fixture
def server(tmp_path):
    return MissionServer(M.MAVLink(None, 1, 1), tmp_path / "m.waypoints", DEFAULT_HOME)


def test_fence_and_rally_upload_download_and_survive_a_restart(server, tmp_path):
    gcs = Gcs(server)
    assert gcs.upload(short_mission())[0].type == M.MAV_MISSION_ACCEPTED
    mission = gcs.download()
    for mtype, items in ((FENCE, fence_items()), (RALLY, rally_items())):
        ack, asked = gcs.upload(items, mtype=mtype)
        assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == mtype
        assert asked == list(range(len(items)))
        assert gcs.download(mtype=mtype) == items
    assert len(server.fence.zones) == 2 and len(server.rally_ned) == 2
    assert gcs.download() == mission  # the mission is untouched
    again = MissionServer(M.MAVLink(None, 1, 1), tmp_path / "m.waypoints", DEFAULT_HOME)
    assert again.load_warnings == []
    assert Gcs(again).download(mtype=FENCE) == fence_items()
    assert Gcs(again).download(mtype=RALLY) == rally_items()
    assert (tmp_path / "m.fence.waypoints").exists() and (tmp_path / "m.rally.waypoints").exists()


@pytest.mark.parametrize("mtype, bad, code, words", [
    (FENCE, MissionItem(1, FRAME_GLOBAL, CMD_FENCE_RETURN), M.MAV_MISSION_UNSUPPORTED,
     "seq 1 NAV_FENCE_RETURN_POINT: not a fence item"),
    (FENCE, MissionItem(1, FRAME_GLOBAL, CMD_CIRCLE_INCLUSION, param1=-5.0),
     M.MAV_MISSION_INVALID_PARAM1, "seq 1 NAV_FENCE_CIRCLE_INCLUSION: param1"),
    (FENCE, MissionItem(1, FRAME_GLOBAL, CMD_POLY_INCLUSION, param1=2.0),
     M.MAV_MISSION_INVALID_PARAM1, "3 to 100 vertices"),
    (RALLY, MissionItem(1, FRAME_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT),
     M.MAV_MISSION_UNSUPPORTED, "seq 1 NAV_WAYPOINT: a rally list holds only"),
    (RALLY, MissionItem(1, FRAME_RELATIVE_ALT, CMD_RALLY, z=math.nan),
     M.MAV_MISSION_INVALID_PARAM7, "seq 1 NAV_RALLY_POINT: param7"),
])
def test_a_bad_fence_or_rally_item_is_refused_naming_it_and_nothing_changes(
        server, mtype, bad, code, words):
    gcs = Gcs(server)
    good = fence_items() if mtype == FENCE else rally_items()
    assert gcs.upload(good, mtype=mtype)[0].type == M.MAV_MISSION_ACCEPTED
    store = server.stores[mtype].path
    before = store.read_bytes()
    new = [good[0], bad]
    gcs.send("mission_count", 1, 1, len(new), mtype)
    gcs.item(new[0], mtype=mtype)
    replies = gcs.item(bad, mtype=mtype)
    ack = replies[0]
    assert ack.get_type() == "MISSION_ACK" and ack.type == code and ack.mission_type == mtype
    text = " ".join(m.text for m in replies[1:] if m.get_type() == "STATUSTEXT")
    assert words in text, text
    assert gcs.download(mtype=mtype) == good and store.read_bytes() == before


def test_a_whole_fence_that_is_not_a_fence_is_refused_invalid(server):
    gcs = Gcs(server)
    bad = fence_items()[:3]  # a 4-vertex polygon with 3 vertices
    ack, _ = gcs.upload(bad, mtype=FENCE)
    assert ack.type == M.MAV_MISSION_INVALID and ack.mission_type == FENCE
    assert server.list_of(FENCE) == [] and server.fence.zones == ()


def test_clear_of_one_type_and_of_all(server):
    gcs = Gcs(server)
    gcs.upload(short_mission())
    gcs.upload(fence_items(), mtype=FENCE)
    gcs.upload(rally_items(), mtype=RALLY)
    (ack,) = gcs.send("mission_clear_all", 1, 1, RALLY)
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == RALLY
    assert server.list_of(RALLY) == [] and len(server.list_of(FENCE)) == 5
    assert len(server.items) > 1
    (ack,) = gcs.send("mission_clear_all", 1, 1, M.MAV_MISSION_TYPE_ALL)
    assert ack.type == M.MAV_MISSION_ACCEPTED
    assert server.list_of(FENCE) == [] and len(server.items) == 1 and server.fence.zones == ()


def test_one_upload_at_a_time_whatever_its_type(server):
    gcs = Gcs(server)
    (req,) = gcs.send("mission_count", 1, 1, 5, FENCE)
    assert req.get_type() == "MISSION_REQUEST_INT" and req.mission_type == FENCE
    other = Gcs(server, sysid=254)
    assert other.send("mission_count", 1, 1, 2, RALLY)[0].type == M.MAV_MISSION_DENIED
    (ack,) = gcs.item(rally_items()[0], mtype=RALLY)  # not the type being uploaded
    assert ack.type == M.MAV_MISSION_ERROR and ack.mission_type == RALLY
    assert gcs.upload(fence_items(), mtype=FENCE)[0].type == M.MAV_MISSION_ACCEPTED


# -- the breach ---------------------------------------------------------------------------------

@pytest.mark.parametrize("action, mode, nav", [
    (1, "AUTO.RTL", NavAction.RTL), (2, "AUTO.LAND", NavAction.LAND),
    (4, "AUTO.LOITER", NavAction.HOLD), (0, "AUTO.MISSION", None)])
def test_a_new_breach_acts_as_fence_action_says_once(action, mode, nav):
    c = Commander()
    c.armed, c.landed, c.mode = True, False, "AUTO.MISSION"
    assert c.fence_breach((), action).notices == ()
    d = c.fence_breach(("zone 0",), action)
    assert d.texts[0] == "fence breach: zone 0" and d.nav is nav and c.mode == mode
    assert c.fence_breach(("zone 0",), action).notices == ()  # the same breach: once
    assert c.fence_breach((), action).texts == ["fence breach cleared"]


def test_no_breach_action_on_the_ground_or_while_already_returning():
    c = Commander()
    c.armed = True
    assert c.fence_breach(("circle",), 1).notices == ()  # landed
    c.landed = False  # took off outside the fence: the breach acts now
    assert c.fence_breach(("circle",), 1).nav is NavAction.RTL and c.mode == "AUTO.RTL"
    c.fence_breached = ()
    d = c.fence_breach(("altitude",), 1)
    assert d.texts == ["fence breach: altitude"] and d.nav is None and c.mode == "AUTO.RTL"


# -- the .plan file ------------------------------------------------------------------------------

def test_plan_geofence_and_rally_points_as_qgroundcontrol_writes_them(tmp_path):
    """A .plan written by hand in QGroundControl's layout reads back as the items, and
    save_mission writes the same layout."""
    hx, hy = xy(0.0, 0.0)
    square = [[ned_to_geodetic((n, e, 0.0), LAT, LON, ALT)[k] for k in (0, 1)]
              for n, e in [(-10, -10), (-10, 10), (10, 10), (10, -10)]]
    plan = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "geoFence": {"version": 2, "circles": [
                {"circle": {"center": [LAT, LON], "radius": 30}, "inclusion": True,
                 "version": 1}],
                "polygons": [{"inclusion": True, "polygon": square, "version": 1}]},
            "rallyPoints": {"version": 2, "points": [[LAT, LON, 7.5]]},
            "mission": {"version": 2, "firmwareType": 3, "vehicleType": 4, "cruiseSpeed": 2,
                        "hoverSpeed": 2, "globalPlanAltitudeMode": 1,
                        "plannedHomePosition": [LAT, LON, ALT], "items": []}}
    path = tmp_path / "qgc.plan"
    path.write_text(json.dumps(plan))
    mission, fence, rally = load_plan(path)
    assert len(mission) == 1
    assert [f.command for f in fence] == [CMD_POLY_INCLUSION] * 4 + [CMD_CIRCLE_INCLUSION]
    assert fence[4].param1 == 30.0 and (fence[4].x, fence[4].y) == (hx, hy)
    assert Fence.from_items(fence, LAT, LON).zones[0].inclusion
    assert [(r.command, r.z) for r in rally] == [(CMD_RALLY, 7.5)]
    out = tmp_path / "again.plan"
    save_mission(out, mission, fence, rally)
    assert load_plan(out) == (mission, fence, rally)
    with pytest.raises(ValueError, match="no fence or rally"):
        save_mission(tmp_path / "x.waypoints", mission, fence, rally)


def test_a_plans_do_jump_names_its_target_by_doJumpId(tmp_path):
    """QGroundControl numbers items by doJumpId (not always their seq); a DO_JUMP's param1 is
    the target's doJumpId and loads as the target's seq; one naming no item is refused."""
    def entry(jump_id, command, params, frame=FRAME_RELATIVE_ALT):
        return {"type": "SimpleItem", "autoContinue": True, "command": command,
                "doJumpId": jump_id, "frame": frame, "params": params}

    items = [entry(10, 22, [0, 0, 0, None, LAT, LON, 5]),
             entry(11, 16, [0, 0, 0, None, LAT + 1e-4, LON, 5]),
             entry(12, 16, [0, 0, 0, None, LAT, LON + 1e-4, 5]),
             entry(13, M.MAV_CMD_DO_JUMP, [11, 2, 0, 0, 0, 0, 0], frame=2)]
    plan = {"fileType": "Plan", "version": 1,
            "mission": {"version": 2, "plannedHomePosition": [LAT, LON, ALT], "items": items}}
    path = tmp_path / "jump.plan"
    path.write_text(json.dumps(plan))
    mission, _, _ = load_plan(path)
    assert mission[4].command == M.MAV_CMD_DO_JUMP and mission[4].param1 == 2.0  # seq of id 11
    again = tmp_path / "again.plan"
    save_mission(again, mission)
    assert load_plan(again)[0] == mission
    items[3]["params"][0] = 99
    path.write_text(json.dumps(plan))
    with pytest.raises(ValueError, match="doJumpId 99"):
        load_plan(path)
