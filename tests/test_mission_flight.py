"""A QGroundControl plan with loiters, a jump and a geofence, flown over MAVLink (issue 17 part
5): heli-sitl and heli-autopilot as processes in lockstep, the plan uploaded by the ground
station as QGC uploads one (fence, rally, mission), armed and started.

Given the plan (takeoff; one turn of a 2 m loiter circle; two waypoints and a DO_JUMP back to
the first, repeated twice; a 1 s loiter; DO_SET_HOME; a waypoint outside the fence's 15 m
inclusion circle), When it flies, Then the items are reached in the order the jump makes
(MISSION_ITEM_REACHED and MISSION_CURRENT show it jumping back), the circle is flown on its
radius, home moves where DO_SET_HOME was met, and crossing the fence
is announced and returns the vehicle (FENCE_ACTION 1, RTL) to the rally point nearer than home,
where it lands; the waypoint beyond the fence is never reached. One short flight in simulation
time (about 80 s) holds all of it, as flights are the suite's main cost.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.geodesy import geodetic_to_ned
from gcs_tools.mission_files import DEFAULT_HOME, load_plan, loiter_jump_fence, shipped

LAT, LON, ALT = DEFAULT_HOME
CIRCLE_C, CIRCLE_R = (4.0, 0.0), 2.0
RALLY = (9.0, -3.0)
FENCE_R = 15.0


def _key(it) -> tuple:
    """An item's fields, NaN comparable."""
    return tuple("nan" if v != v else v for v in it.__dict__.values())


def test_plan_with_loiters_a_jump_and_a_fence_flies_and_the_breach_returns_to_rally(
        stack, tmp_path):
    items, fence, rally = loiter_jump_fence(*DEFAULT_HOME)  # the plan, as built
    plan = shipped("loiter_jump_fence.plan")  # ... and as shipped for users, the one flown
    assert [[_key(i) for i in lst] for lst in load_plan(plan)] == \
        [[_key(i) for i in lst] for lst in (items, fence, rally)]
    s = stack(ap_params={"FENCE_ENABLE": 1, "WPNAV_RTL_ALT": 4.0, "MAV_RATE_EXTRA": 10.0})
    gcs = s.gcs
    # QGroundControl plans a fence and rally points only for a vehicle that says it takes them
    with gcs.subscribe(["AUTOPILOT_VERSION"], gcs._from(1)) as w:
        gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        version = w.get(10.0)
    caps = mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | \
        mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    assert version is not None and version.capabilities & caps == caps
    gcs.mission.upload_file(plan)
    back = tmp_path / "downloaded.plan"  # mission, fence and rally, as QGC saves a plan
    gcs.mission.download_file(back)
    got_items, got_fence, got_rally = load_plan(back)
    assert (got_fence, got_rally) == (fence, rally)
    assert [(i.command, i.x, i.y) for i in got_items[1:]] == \
        [(i.command, i.x, i.y) for i in items[1:]]
    # seq 0 is the vehicle's home, learnt from the plant's first fixes (within their noise)
    assert abs(got_items[0].x - items[0].x) < 30 and abs(got_items[0].y - items[0].y) < 30
    reached, current, texts, pos = [], [], [], []
    breach_at = None
    clock = gcs.telemetry.vehicle_time_s
    types = ["MISSION_ITEM_REACHED", "MISSION_CURRENT", "STATUSTEXT", "EXTENDED_SYS_STATE",
             "LOCAL_POSITION_NED"]
    with gcs.subscribe(types, gcs._from(1)) as w:
        gcs.action.arm()
        gcs.mission.start()
        t0 = clock()
        landed = False
        while not landed:
            m = w.get(20.0)
            assert m is not None, "the vehicle went silent"
            now = clock()
            assert now is None or t0 is None or now - t0 < 240.0, (reached, texts[-5:])
            t = m.get_type()
            if t == "MISSION_ITEM_REACHED":
                reached.append(m.seq)
            elif t == "MISSION_CURRENT" and (not current or current[-1] != m.seq):
                current.append(m.seq)
            elif t == "STATUSTEXT":
                texts.append(m.text)
                if m.text.startswith("fence breach") and breach_at is None:
                    breach_at = len(pos)
            elif t == "LOCAL_POSITION_NED":
                pos.append((current[-1] if current else 0, m.x, m.y, m.z))
            elif t == "EXTENDED_SYS_STATE" and breach_at is not None:
                landed = m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    # the jump: 3, 4 flown three times, then on; the waypoint beyond the fence never reached
    assert reached[:9] == [1, 2, 3, 4, 3, 4, 3, 4, 6], reached
    assert 8 not in reached and 9 not in reached
    # DO_SET_HOME (item 7, "here") after the loiter at (3, 0): the mission's home moved there
    assert any(t.startswith("home set to") for t in texts), texts
    home = gcs.mission.download()[0]
    ne = geodetic_to_ned(home.lat_deg, home.lon_deg, home.z, *DEFAULT_HOME)
    assert math.hypot(ne[0] - 3.0, ne[1]) < 1.5 and abs(ne[2] + 4.0) < 0.5, ne
    assert current[:10] == [0, 1, 2, 3, 4, 3, 4, 3, 4, 6] or \
        current[:9] == [1, 2, 3, 4, 3, 4, 3, 4, 6], current
    # the circle: on its radius once on it (the NED positions from the plant's telemetry)
    p = np.array(pos)
    on = p[p[:, 0] == 2]
    d = np.hypot(on[:, 1] - CIRCLE_C[0], on[:, 2] - CIRCLE_C[1])
    circling = d[np.argmax(np.abs(d - CIRCLE_R) < 0.5):]
    assert len(circling) > 20 and np.abs(circling - CIRCLE_R).max() < 1.0, circling
    assert np.ptp(np.unwrap(np.arctan2(on[:, 2] - CIRCLE_C[1], on[:, 1] - CIRCLE_C[0]))) > 5.5
    # the breach: announced as the fence was crossed, then RTL to the rally point, landed there
    assert breach_at is not None and any("fence breach: zone 0" in t for t in texts), texts
    n, e = p[breach_at, 1], p[breach_at, 2]
    assert abs(math.hypot(n, e) - FENCE_R) < 1.5, (n, e)
    assert "RTL" in gcs.telemetry.flight_mode
    last = p[-1]
    assert math.hypot(last[1] - RALLY[0], last[2] - RALLY[1]) < 1.5 and abs(last[3]) < 0.5
