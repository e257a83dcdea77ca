"""Home learnt from the plant (autopilot.vehicle.home), not from a constant.

The plant's home is moved to Sydney (SIM_HOME_LAT/LON, another continent from the default):
the vehicle reports it (HOME_POSITION, GPS_GLOBAL_ORIGIN), flies a mission planned there and
lands where it should, every position checked against the plant's truth (SIM_STATE); an
autopilot killed in the air comes back with the same home (persisted: a fix in the air is
not home) and lands at it. DO_SET_HOME and its refusals.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.geodesy import deg_to_e7, geodetic_to_ned, ned_to_geodetic
from autopilot.mission import (
    CMD_LAND,
    CMD_TAKEOFF,
    CMD_WAYPOINT,
    FRAME_GLOBAL,
    FRAME_RELATIVE_ALT,
    MissionItem,
)
from gcs_tools.plant_link import sim_state_geodetic

SYDNEY = (-33.86, 151.21, 10.0)  # lat deg, lon deg, ground alt m AMSL (SIM_HOME_ALT default)
WP_NED = (20.0, 10.0, -6.0)  # the mission's one waypoint from home, m


def _mission(home) -> list[MissionItem]:
    hx, hy = deg_to_e7(home[0]), deg_to_e7(home[1])
    lat, lon, _ = ned_to_geodetic(WP_NED, *home)
    return [MissionItem(0, FRAME_GLOBAL, CMD_WAYPOINT, x=hx, y=hy, z=home[2]),
            MissionItem(1, FRAME_RELATIVE_ALT, CMD_TAKEOFF, param4=math.nan, x=hx, y=hy, z=6.0),
            MissionItem(2, FRAME_RELATIVE_ALT, CMD_WAYPOINT, param4=math.nan, x=deg_to_e7(lat),
                        y=deg_to_e7(lon), z=-WP_NED[2]),
            MissionItem(3, FRAME_RELATIVE_ALT, CMD_LAND, param4=math.nan, x=hx, y=hy, z=0.0)]


def _ned(lat_e7: int, lon_e7: int, alt_mm: int, home=SYDNEY):
    return geodetic_to_ned(lat_e7 * 1e-7, lon_e7 * 1e-7, alt_mm * 1e-3, *home)


def _truth_ned(m, home=SYDNEY):
    """SIM_STATE (the plant's truth: degrees, m AMSL) as NED from the plant's home."""
    return geodetic_to_ned(*sim_state_geodetic(m), *home)


def _learnt_home(s):
    """HOME_POSITION once home is learnt (the mean of the first fixes: 1.5 s of them)."""
    h = s.gcs.wait_message("HOME_POSITION", timeout_s=30, component=1)
    return s.gcs.wait_message("HOME_POSITION", lambda m: m.time_usec > h.time_usec + 1_500_000,
                              timeout_s=30, component=1)


def _texts(s) -> list[str]:
    return [t for _, _, _, t in s.gcs.statustexts]


@pytest.mark.timeout(600)
def test_a_home_on_another_continent_is_learnt_flown_kept_across_an_in_air_restart(stack):
    s = stack(sitl_params={"SIM_HOME_LAT": SYDNEY[0], "SIM_HOME_LON": SYDNEY[1]})
    # home as learnt from the plant's fixes: the plant's, to the navigation noise averaged
    home = _learnt_home(s)
    off = _ned(home.latitude, home.longitude, home.altitude)
    assert math.hypot(off[0], off[1]) < 0.1 and abs(off[2]) < 0.1, off
    assert s.gcs.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE,
                              mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN) == \
        mavlink.MAV_RESULT_ACCEPTED
    origin = s.gcs.last("GPS_GLOBAL_ORIGIN", component=1)
    assert (origin.latitude, origin.longitude, origin.altitude) == \
        (home.latitude, home.longitude, home.altitude)
    # the mission planned in Sydney is accepted (within 10 km of home) and read back
    items = _mission(SYDNEY)
    s.gcs.mission.upload(items)
    assert [(i.x, i.y) for i in s.gcs.mission.download()[1:]] == [(i.x, i.y) for i in items[1:]]
    truth: list = []
    with s.gcs.subscribe(["SIM_STATE"]) as w:
        def pump():
            while (m := w.get(0.0)) is not None:
                truth.append(m)

        s.gcs.action.arm()
        s.gcs.mission.start()
        # climbing to the waypoint: the autopilot is killed in the air (SIGKILL), restarted
        s.gcs.wait_message("MISSION_CURRENT", lambda m: m.seq == 2, timeout_s=120, component=1)
        s.gcs.wait_message("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 4000,
                           timeout_s=120, component=1)
        s.autopilot.popen.kill()
        s.autopilot.popen.wait()
        s.start_autopilot()
        assert any("in-air restart" in t for t in _texts(s)), _texts(s)
        again = s.gcs.wait_message("HOME_POSITION", timeout_s=30, component=1)
        assert (again.latitude, again.longitude, again.altitude) == \
            (home.latitude, home.longitude, home.altitude)  # the persisted home, not this fix
        # the vehicle's own position agrees with the plant's truth (decoded against home)
        pos = s.gcs.wait_message("GLOBAL_POSITION_INT", timeout_s=30, component=1)
        pump()
        here = _ned(pos.lat, pos.lon, pos.alt)
        assert truth and np_dist(here, _truth_ned(truth[-1])) < 2.0, (here, truth[-1])
        assert abs(pos.relative_alt * 1e-3 + here[2]) < 0.2  # height above the learnt home
        # in the air home does not move (the vehicle's frame is home)
        assert s.gcs.command_long(mavlink.MAV_CMD_DO_SET_HOME, 1) == mavlink.MAV_RESULT_DENIED
        s.gcs.mission.start()  # resumes the persisted mission: the waypoint, then land
        s.gcs.mission.wait_complete(timeout_s=300, last_seq=len(items) - 1)
        pump()
    assert not any("CRASH" in t for t in _texts(s)), _texts(s)
    path = [_truth_ned(m) for m in truth]
    # it flew over the waypoint (truth within 1.5 m of it) and landed at home (within 1 m)
    closest = min(np_dist(p, WP_NED) for p in path)
    assert closest < 1.5, closest
    end = path[-1]
    assert math.hypot(end[0], end[1]) < 1.0 and abs(end[2]) < 0.3, end


def np_dist(a, b) -> float:
    return math.dist([float(v) for v in a], [float(v) for v in b])


@pytest.mark.timeout(300)
def test_do_set_home_on_the_ground_its_refusals_and_a_restart_keep_it(stack):
    s = stack()
    first = _learnt_home(s)
    # param1 = 0: a given position (COMMAND_LONG degrees), 30 m north of the vehicle
    lat, lon, alt = ned_to_geodetic((30.0, 0.0, 0.0), first.latitude * 1e-7,
                                    first.longitude * 1e-7, first.altitude * 1e-3)
    assert s.gcs.command_long(mavlink.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat, lon, alt) == \
        mavlink.MAV_RESULT_ACCEPTED
    # COMMAND_LONG's parameters are float32: home is the position as sent (decimetres here)
    lat, lon, alt = (float(np.float32(v)) for v in (lat, lon, alt))
    moved = s.gcs.wait_message("HOME_POSITION", lambda m: m.latitude != first.latitude,
                               timeout_s=10, component=1)
    assert abs(_ned(moved.latitude, moved.longitude, moved.altitude,
                    (lat, lon, alt))).max() < 0.01
    # the vehicle now stands 30 m south of home: its local position says so
    lp = s.gcs.wait_message("LOCAL_POSITION_NED", timeout_s=10, component=1)
    assert lp.x == pytest.approx(-30.0, abs=0.3)
    # refusals: param1 not 0 or 1, a position out of range or 10 km away; nothing changes
    t0 = time.monotonic()
    far = ned_to_geodetic((20_000.0, 0.0, 0.0), lat, lon, alt)
    for params in [(2, 0, 0, 0, lat, lon, alt), (0, 0, 0, 0, 91.0, lon, alt),
                   (0, 0, 0, 0, *far[:2], alt), (0, 0, 0, 0, lat, lon, math.nan)]:
        assert s.gcs.command_long(mavlink.MAV_CMD_DO_SET_HOME, *params) == \
            mavlink.MAV_RESULT_DENIED, params
    said = " ".join(s.gcs.statustexts_since(t0))
    assert "not 0 or 1" in said and "not a valid position" in said and "beyond" in said, said
    same = s.gcs.wait_message("HOME_POSITION", timeout_s=10, component=1)
    assert (same.latitude, same.longitude) == (moved.latitude, moved.longitude)
    # param1 = 1: home where the vehicle is (COMMAND_INT: degrees * 1e7 unused)
    with s.gcs.subscribe(["COMMAND_ACK"], lambda m: m.command == mavlink.MAV_CMD_DO_SET_HOME
                         ) as acks, s.gcs.subscribe(["HOME_POSITION"], lambda m: (
                             m.latitude != moved.latitude)) as homes:  # listening, then send
        s.gcs.send("command_int", 1, 1, 0, mavlink.MAV_CMD_DO_SET_HOME, 0, 0, 1, 0, 0, 0, 0, 0,
                   0.0)
        ack, back = acks.get(10.0), homes.get(10.0)
    assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED, ack
    assert back is not None
    start = (first.latitude * 1e-7, first.longitude * 1e-7, first.altitude * 1e-3)
    d = _ned(back.latitude, back.longitude, back.altitude, start)
    assert math.hypot(d[0], d[1]) < 0.5, d  # back where the vehicle stands
    # DO_SET_HOME somewhere else, then an autopilot restart on the ground: home is learnt
    # again from the plant's fixes (ArduPilot resets home at boot), the same point as before
    assert s.gcs.command_long(mavlink.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat, lon, alt) == \
        mavlink.MAV_RESULT_ACCEPTED
    s.autopilot.stop()
    s.start_autopilot()
    again = _learnt_home(s)
    d = _ned(again.latitude, again.longitude, again.altitude, start)
    assert math.hypot(d[0], d[1]) < 0.1 and abs(d[2]) < 0.1, d
    # the plant restarted with its home in Sydney (SIM_HOME_* take effect at its restart): its
    # time goes back, and the vehicle learns the new home from the new fixes
    assert s.gcs.param.set("SIM_HOME_LAT", SYDNEY[0], component=25) == pytest.approx(SYDNEY[0])
    assert s.gcs.param.set("SIM_HOME_LON", SYDNEY[1], component=25) == pytest.approx(SYDNEY[1])
    assert s.gcs.command_long(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1, component=25) == \
        mavlink.MAV_RESULT_ACCEPTED
    s.gcs.wait_message("HOME_POSITION", lambda m: m.latitude < 0, timeout_s=30, component=1)
    sydney = _learnt_home(s)
    # (set over MAVLink, the plant's home is the float32 PARAM_SET carried: 0.6 m east here)
    as_sent = (float(np.float32(SYDNEY[0])), float(np.float32(SYDNEY[1])), SYDNEY[2])
    d = _ned(sydney.latitude, sydney.longitude, sydney.altitude, as_sent)
    assert math.hypot(d[0], d[1]) < 0.1 and abs(d[2]) < 0.1, d
