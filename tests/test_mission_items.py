"""The mission items users plan beyond waypoints (issue 17 part 5), as pure logic.

Given a mission with loiters, delays, DO_JUMP, conditions, a region of interest, DO_SET_HOME or
rally points, When Mission.next_nav walks it or guidance flies it against the ideal point mass
of tests/test_guidance.py (50 Hz, simulation time), Then the items run in ArduCopter's order
and meaning: jump counts, loiter exits, the heading on the ROI, RTL to the nearest rally point;
and a malformed item is refused naming its seq and command.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot import loiter
from autopilot.guidance import Guidance
from autopilot.lib.frames import wrap_pi
from autopilot.lib.geodesy import geodetic_to_ned, ned_to_geodetic
from autopilot.mission import (
    CMD_CHANGE_SPEED,
    CMD_CONDITION_DELAY,
    CMD_CONDITION_YAW,
    CMD_JUMP,
    CMD_LAND,
    CMD_LOITER_TIME,
    CMD_LOITER_TURNS,
    CMD_LOITER_UNLIM,
    CMD_NAV_DELAY,
    CMD_ROI_LOCATION,
    CMD_ROI_NONE,
    CMD_RTL,
    CMD_SET_HOME,
    CMD_TAKEOFF,
    CMD_WAYPOINT,
    FRAME_GLOBAL,
    FRAME_MISSION,
    FRAME_RELATIVE_ALT,
    Mission,
    MissionItem,
    validate_item,
)
from gcs_tools.mission_files import DEFAULT_HOME
from tests.test_guidance import Log, PointMass

LAT, LON, ALT = DEFAULT_HOME


def geo(n: float, e: float) -> tuple[int, int]:
    lat, lon, _ = ned_to_geodetic((n, e, 0.0), LAT, LON, ALT)
    return round(lat * 1e7), round(lon * 1e7)


def pos_item(cmd: int, n: float = 0.0, e: float = 0.0, alt: float = 5.0, **kw) -> MissionItem:
    x, y = geo(n, e)
    if cmd == CMD_WAYPOINT:
        kw.setdefault("param4", math.nan)  # keep the heading (0 would be a yaw north)
    return MissionItem(0, FRAME_RELATIVE_ALT, cmd, x=x, y=y, z=alt, **kw)


def do(cmd: int, **kw) -> MissionItem:
    return MissionItem(0, FRAME_MISSION, cmd, **kw)


def mission(*items: MissionItem, takeoff_alt: float = 5.0) -> Mission:
    """Home, a takeoff, the items (seq given here), a land where it is."""
    hx, hy = geo(0.0, 0.0)
    out = [MissionItem(0, FRAME_GLOBAL, CMD_WAYPOINT, x=hx, y=hy, z=ALT),
           MissionItem(1, FRAME_RELATIVE_ALT, CMD_TAKEOFF, param4=math.nan, z=takeoff_alt)]
    for it in items:
        out.append(MissionItem(**{**it.__dict__, "seq": len(out)}))
    out.append(MissionItem(len(out), FRAME_RELATIVE_ALT, CMD_LAND, param4=math.nan))
    return Mission.from_items(out, *DEFAULT_HOME)


def fly(m: Mission, t_max: float = 300.0, psi: float = 0.0, rally=()) -> tuple[Guidance, Log]:
    g = Guidance(m)
    g.set_rally(rally)
    veh = PointMass(psi=psi)
    veh.step(g)
    ok, why = g.start()
    assert ok, why
    log = Log()
    veh.fly(g, t_max, until=lambda s: s.phase == "done", log=log)
    return g, log


def current_seqs(log: Log) -> list[int]:
    """MISSION_CURRENT's seq as it changes."""
    seqs = [s.seq for s in log.status]
    return [q for i, q in enumerate(seqs) if i == 0 or q != seqs[i - 1]]


# -- DO_JUMP ------------------------------------------------------------------------------------

def _jump_mission(repeat: int) -> Mission:
    # 1 takeoff, 2 A, 3 B, 4 jump to 2, 5 C, 6 land
    return mission(pos_item(CMD_WAYPOINT, 4.0), pos_item(CMD_WAYPOINT, 4.0, 4.0),
                   do(CMD_JUMP, param1=2, param2=repeat), pos_item(CMD_WAYPOINT, 0.0, 4.0))


def walk(m: Mission, n: int) -> list[int]:
    """The navigation seqs the mission visits, from its start, n at most."""
    jumps: dict[int, int] = {}
    i, _, jumps = m.next_nav(1, jumps)
    out = []
    while i is not None and len(out) < n:
        out.append(m.waypoints[i].seq)
        i, _, jumps = m.next_nav(m.waypoints[i].seq + 1, jumps)
    return out


def test_a_jump_repeated_twice_flies_its_loop_three_times_then_goes_on():
    assert walk(_jump_mission(2), 50) == [1, 2, 3, 2, 3, 2, 3, 5, 6]
    assert walk(_jump_mission(0), 50) == [1, 2, 3, 5, 6]  # repeat 0: passed over


def test_a_jump_for_ever_never_reaches_the_items_after_it():
    seqs = walk(_jump_mission(-1), 40)
    assert len(seqs) == 40 and 5 not in seqs and set(seqs[2:]) == {2, 3}


def test_next_nav_leaves_the_counts_it_is_given_alone():
    m = _jump_mission(2)
    given = {4: 1}
    i, _, after = m.next_nav(4, given)
    assert given == {4: 1} and after == {4: 2} and m.waypoints[i].seq == 2


def test_jump_with_nothing_to_fly_between_ends_the_walk():
    # 2 jumps to 3, 3 jumps to 2, for ever: no navigation item in between
    m = mission(do(CMD_JUMP, param1=3, param2=-1), do(CMD_JUMP, param1=2, param2=-1))
    assert m.next_nav(2, {})[0] is None


def test_guidance_shows_the_jump_in_the_current_item_and_completes():
    g, log = fly(_jump_mission(2))
    assert current_seqs(log) == [1, 2, 3, 2, 3, 2, 3, 5, 6]
    assert g.mission_state == "complete"
    assert log.reached == [1, 2, 3, 2, 3, 2, 3, 5, 6]


def test_a_mission_flown_again_counts_its_jumps_afresh():
    m = _jump_mission(1)
    m = Mission.from_items(m.items[:-1], *DEFAULT_HOME)  # no land: it ends in the air
    g = Guidance(m)
    veh = PointMass()
    veh.step(g)
    assert g.start()[0]
    log = Log()
    veh.fly(g, 200.0, until=lambda s: s.mission_state == "complete", log=log)
    assert log.reached == [1, 2, 3, 2, 3, 5] and g.phase == "loiter"
    assert g.start()[0] and g.current_seq == 1  # again from the start, airborne
    again = Log()
    veh.fly(g, 200.0, until=lambda s: s.mission_state == "complete", log=again)
    assert again.reached == log.reached


# -- loiters and delays --------------------------------------------------------------------------

@pytest.mark.parametrize("radius, turns", [(3.0, 2.0), (-3.0, 1.0)])
def test_loiter_turns_circles_its_radius_the_turns_asked_in_its_direction(radius, turns):
    m = mission(pos_item(CMD_LOITER_TURNS, 6.0, 0.0, 5.0, param1=turns, param3=radius),
                pos_item(CMD_WAYPOINT, 0.0, 0.0))
    g, log = fly(m)
    t, pos, _, _ = log.arrays()
    on = np.array([p == "circle" for p in log.phase])
    assert on.any() and g.mission_state == "complete"
    d = np.hypot(pos[on, 0] - 6.0, pos[on, 1])
    assert np.abs(d[50:] - abs(radius)).max() < 0.3  # on the circle once settled
    assert np.abs(pos[on, 2] + 5.0).max() < 0.2  # at the item's height
    bearing = np.unwrap(np.arctan2(pos[on, 1], pos[on, 0] - 6.0))
    swept = bearing[-1] - bearing[0]
    assert math.copysign(1.0, swept) == math.copysign(1.0, radius)  # + clockwise from above
    assert abs(swept) == pytest.approx(2 * math.pi * turns, abs=0.15)
    # it entered at the circle's nearest point: from home, south of the centre
    first = pos[on][0]
    assert np.hypot(first[0] - 3.0, first[1]) < 1.1


def test_loiter_time_holds_at_its_location_for_its_time_counted_from_arrival():
    m = mission(pos_item(CMD_LOITER_TIME, 5.0, 0.0, 0.0, param1=4.0))  # z = 0: this altitude
    _, log = fly(m)
    t, pos, _, _ = log.arrays()
    held = np.array([p == "loiter" for p in log.phase])
    assert (t[held][-1] - t[held][0]) == pytest.approx(4.0, abs=0.05)
    assert np.hypot(pos[held, 0] - 5.0, pos[held, 1]).max() < 1.0
    assert np.abs(pos[held, 2] + 5.0).max() < 0.3  # the takeoff's altitude kept


def test_loiter_unlim_holds_until_the_mission_is_moved_on():
    m = mission(pos_item(CMD_LOITER_UNLIM, 3.0, 3.0))
    g, log = fly(m, t_max=60.0)
    assert g.mission_state == "active" and log.phase[-1] == "loiter" and g.current_seq == 2
    _, pos, _, _ = log.arrays()
    assert np.hypot(pos[-1, 0] - 3.0, pos[-1, 1] - 3.0) < 0.2
    assert g.set_current(3) and g.current_seq == 3  # the ground station moves it on


def test_nav_delay_holds_where_it_is():
    m = mission(do(CMD_NAV_DELAY, param1=3.0))
    _, log = fly(m)
    t, pos, _, _ = log.arrays()
    held = np.array([s.seq == 2 for s in log.status])
    assert t[held][-1] - t[held][0] == pytest.approx(3.0, abs=0.05)
    assert np.ptp(pos[held], axis=0).max() < 0.1


# -- heading: ROI, CONDITION_YAW; CONDITION_DELAY --------------------------------------------

def test_the_heading_follows_the_region_of_interest_then_is_kept_after_roi_none():
    roi = (0.0, 15.0)
    m = mission(pos_item(CMD_ROI_LOCATION, *roi, alt=0.0),
                pos_item(CMD_WAYPOINT, 12.0, 0.0), do(CMD_ROI_NONE),
                pos_item(CMD_WAYPOINT, 12.0, -8.0))
    _, log = fly(m)
    t, pos, _, psi = log.arrays()
    seq = np.array([s.seq for s in log.status])
    leg = np.flatnonzero(seq == 3)
    bearing = np.arctan2(roi[1] - pos[:, 1], roi[0] - pos[:, 0])
    late = leg[2 * len(leg) // 3:]  # settled: the nose on the ROI as the bearing turns
    assert np.abs(wrap_pi(psi[late] - bearing[late])).max() < math.radians(3.0)
    assert np.ptp(bearing[leg]) > math.radians(30)  # and the bearing did turn
    after = np.flatnonzero(seq == 5)
    assert np.ptp(psi[after]) < math.radians(0.5)  # ROI off: the heading is held


def test_condition_yaw_turns_the_way_asked_and_holds_back_the_do_items_after_it():
    # relative 270 deg counter-clockwise, then a speed change that must wait for it
    m = mission(do(CMD_CONDITION_YAW, param1=270.0, param2=20.0, param3=-1, param4=1),
                do(CMD_CHANGE_SPEED, param1=1, param2=1.0), pos_item(CMD_WAYPOINT, 0.0, 15.0),
                takeoff_alt=3.0)
    g = Guidance(m)
    veh = PointMass(psi=0.0)
    veh.step(g)
    assert g.start()[0]
    log = Log()
    veh.fly(g, 200.0, until=lambda s: s.phase == "done", log=log)
    t, _, vel, psi = log.arrays()
    dpsi = np.diff(psi)
    assert dpsi.max() <= 1e-9  # counter-clockwise all the way (never the short way)
    assert psi.min() == pytest.approx(-1.5 * math.pi, abs=math.radians(2.5))
    assert np.abs(dpsi).max() / 0.02 <= math.radians(20.0) + 1e-9  # the rate asked for
    reached = t[np.argmax(psi <= -1.5 * math.pi + math.radians(2.0))]
    fast = t[np.hypot(vel[:, 0], vel[:, 1]) > 1.05]
    assert fast.size == 0 or fast.min() < reached  # 2 m/s before the turn's end...
    slow_from = t[np.argmax(t >= reached)]
    v = np.hypot(vel[:, 0], vel[:, 1])
    assert v[t > slow_from + 0.1].max() <= 1.0 + 1e-9  # ... 1 m/s once it is reached


def test_condition_delay_holds_the_do_items_after_it_for_its_time():
    m = mission(do(CMD_CONDITION_DELAY, param1=3.0), do(CMD_CHANGE_SPEED, param1=1, param2=1.0),
                pos_item(CMD_WAYPOINT, 30.0, 0.0))
    g = Guidance(m)
    veh = PointMass()
    veh.step(g)
    g.start()
    veh.fly(g, 100.0, until=lambda s: s.seq == 4)
    t0 = veh.t
    veh.fly(g, t0 + 2.9)
    assert g.cruise_mps == 2.0  # still waiting
    veh.fly(g, t0 + 3.1)
    assert g.cruise_mps == 1.0


def test_roi_and_fixed_yaw_helpers():
    assert loiter.roi_heading(np.zeros(3), np.array([0.0, 5.0, 0.0])) == pytest.approx(
        math.pi / 2)
    assert loiter.roi_heading(np.zeros(3), np.array([0.5, 0.0, -3.0])) is None  # overhead
    assert loiter.yaw_error(math.radians(-90), 0.0, 1) == pytest.approx(math.radians(270))
    assert loiter.yaw_error(math.radians(-90), 0.0, 0) == pytest.approx(math.radians(-90))
    yaw, d = loiter.fixed_yaw_target(math.radians(90), True, 0, 0.0)  # relative: clockwise
    assert (yaw, d) == (pytest.approx(math.pi / 2), 1)


# -- RTL: rally points, DO_SET_HOME ----------------------------------------------------------

def test_rtl_goes_to_the_nearest_of_home_and_the_rally_points():
    m = mission(pos_item(CMD_WAYPOINT, 20.0, 0.0))
    m = Mission.from_items([*m.items[:-1], MissionItem(len(m.items) - 1, FRAME_RELATIVE_ALT,
                                                       CMD_RTL)], *DEFAULT_HOME)
    rally = [np.array([16.0, 5.0, -8.0]), np.array([-30.0, 0.0, -8.0])]
    _, log = fly(m, rally=rally)
    _, pos, _, _ = log.arrays()
    assert np.hypot(pos[-1, 0] - 16.0, pos[-1, 1] - 5.0) < 1.0 and pos[-1, 2] == 0.0
    _, log = fly(m, rally=[np.array([-30.0, 0.0, -8.0])])  # home is nearer than that one
    _, pos, _, _ = log.arrays()
    assert np.hypot(pos[-1, 0], pos[-1, 1]) < 1.0


def test_do_set_home_is_reported_once_and_rtl_goes_to_the_new_home():
    x, y = geo(-6.0, 4.0)
    m = mission(pos_item(CMD_WAYPOINT, 10.0, 0.0),
                MissionItem(0, FRAME_RELATIVE_ALT, CMD_SET_HOME, x=x, y=y, z=2.0),
                pos_item(CMD_WAYPOINT, 10.0, 5.0))
    m = Mission.from_items([*m.items[:-1], MissionItem(len(m.items) - 1, FRAME_RELATIVE_ALT,
                                                       CMD_RTL)], *DEFAULT_HOME)
    g = Guidance(m)
    veh = PointMass()
    veh.step(g)
    assert g.start()[0]
    homes = []
    while veh.t < 300.0:  # the vehicle's part: apply the home, tell guidance where it is
        _, st = veh.step(g)
        if st.set_home is not None:
            homes.append(st.set_home)
            g.set_home_ned(geodetic_to_ned(*st.set_home, *DEFAULT_HOME))
        if st.phase == "done":
            break
    assert len(homes) == 1
    assert homes[0] == pytest.approx((x * 1e-7, y * 1e-7, ALT + 2.0), abs=1e-7)
    assert np.hypot(veh.pos[0] + 6.0, veh.pos[1] - 4.0) < 1.0


def test_do_set_home_here_reports_the_current_position():
    m = mission(pos_item(CMD_WAYPOINT, 8.0, 0.0), do(CMD_SET_HOME, param1=1))
    _, log = fly(m)
    (home,) = [s.set_home for s in log.status if s.set_home is not None]
    lat, lon, alt = ned_to_geodetic((8.0, 0.0, -5.0), *DEFAULT_HOME)
    # where it was when waypoint 2 was reached (within its 1 m acceptance radius)
    assert home[:2] == pytest.approx((lat, lon), abs=1e-5)
    assert home[2] == pytest.approx(alt, abs=0.1)
    assert home[0] < lat - 1e-7  # short of the waypoint: the vehicle's own position


# -- what is refused -------------------------------------------------------------------------

@pytest.mark.parametrize("item, code, words", [
    (pos_item(CMD_LOITER_TURNS, param1=0.0, param3=3.0), mavlink.MAV_MISSION_INVALID_PARAM1,
     "turns"),
    (pos_item(CMD_LOITER_TURNS, param1=1.0, param3=0.0), mavlink.MAV_MISSION_INVALID_PARAM3,
     "radius"),
    (pos_item(CMD_LOITER_TIME, param1=-2.0), mavlink.MAV_MISSION_INVALID_PARAM1, "loiter time"),
    (do(CMD_NAV_DELAY, param1=-1.0, param2=12), mavlink.MAV_MISSION_INVALID_PARAM1,
     "time of day"),
    (do(CMD_JUMP, param1=2.5, param2=1), mavlink.MAV_MISSION_INVALID_PARAM1, "target"),
    (do(CMD_JUMP, param1=2, param2=-2), mavlink.MAV_MISSION_INVALID_PARAM2, "repeat"),
    (do(CMD_CONDITION_YAW, param1=400.0), mavlink.MAV_MISSION_INVALID_PARAM1, "heading"),
    (do(CMD_CONDITION_YAW, param1=90.0, param3=2), mavlink.MAV_MISSION_INVALID_PARAM3,
     "direction"),
    (do(mavlink.MAV_CMD_DO_SET_ROI, param1=mavlink.MAV_ROI_TARGET),
     mavlink.MAV_MISSION_UNSUPPORTED, "ROI mode"),
    (pos_item(CMD_LOITER_UNLIM, alt=math.nan), mavlink.MAV_MISSION_INVALID_PARAM7, "finite"),
    (MissionItem(0, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, CMD_ROI_LOCATION, z=3.0),
     mavlink.MAV_MISSION_UNSUPPORTED_FRAME, "terrain"),
    (do(mavlink.MAV_CMD_DO_SET_SERVO, param1=5, param2=1500), mavlink.MAV_MISSION_UNSUPPORTED,
     "DO_SET_SERVO: not supported"),
])
def test_a_malformed_or_unsupported_item_is_refused_naming_it(item, code, words):
    item = MissionItem(**{**item.__dict__, "seq": 7})
    ok, result, reason = validate_item(item)
    name = mavlink.enums["MAV_CMD"][item.command].name.removeprefix("MAV_CMD_")
    assert not ok and result == code
    assert reason.startswith(f"seq 7 {name}: ") and words in reason


def test_a_jump_to_nowhere_or_to_itself_is_refused_by_the_mission():
    with pytest.raises(ValueError, match="seq 3 DO_JUMP: param1 = 9: no item to jump to"):
        mission(pos_item(CMD_WAYPOINT, 3.0), do(CMD_JUMP, param1=9, param2=1))
    with pytest.raises(ValueError, match="seq 2 DO_JUMP: param1 = 2"):
        mission(do(CMD_JUMP, param1=2, param2=1))


# -- over the protocol ---------------------------------------------------------------------------

def _server(tmp_path):
    from pymavlink.dialects.v20 import ardupilotmega as m2

    from autopilot.mission_protocol import MissionServer
    return MissionServer(m2.MAVLink(None, 1, 1), tmp_path / "m.waypoints", DEFAULT_HOME)


def test_a_px4_numbered_jump_targets_the_uploaders_numbering_and_reads_back_as_sent(tmp_path):
    """PX4 numbering (seq 0 a real item): DO_JUMP param1 = 1 is the uploader's item 1, which
    the vehicle holds as seq 2 behind its home; the download gives param1 = 1 back."""
    from tests.test_mission_protocol import Gcs

    server = _server(tmp_path)
    items = list(_jump_mission(2).items[1:])  # takeoff, A, B, jump, C, land: no home
    items = [MissionItem(**{**it.__dict__, "seq": i}) for i, it in enumerate(items)]
    items[3] = MissionItem(3, FRAME_MISSION, CMD_JUMP, param1=1, param2=2)  # to A (wire 1)
    ack, _ = Gcs(server).upload(items)
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED and server.px4_style
    to_first = [*items[:3], MissionItem(3, FRAME_MISSION, CMD_JUMP, param1=0, param2=0),
                *items[4:]]  # a jump to PX4's item 0 is a jump to a real item
    other = tmp_path / "other"
    other.mkdir()
    assert Gcs(_server(other)).upload(to_first)[0].type == mavlink.MAV_MISSION_ACCEPTED
    assert walk(server.mission, 50) == [1, 2, 3, 2, 3, 2, 3, 5, 6]  # internal seqs
    back = Gcs(server).download()
    assert [(b.seq, b.command, b.param1) for b in back] == \
        [(i.seq, i.command, i.param1) for i in items]
    again = Gcs(_server(tmp_path)).download()  # after a restart too
    assert [(b.seq, b.command, b.param1) for b in again] == \
        [(i.seq, i.command, i.param1) for i in items]


def test_an_unflyable_item_in_an_upload_is_refused_naming_it_and_the_old_mission_stays(tmp_path):
    from tests.test_mission_protocol import Gcs

    server = _server(tmp_path)
    gcs = Gcs(server)
    good = list(_jump_mission(2).items)
    assert gcs.upload(good)[0].type == mavlink.MAV_MISSION_ACCEPTED
    before = (tmp_path / "m.waypoints").read_bytes()
    for bad, code, text in (
            (pos_item(CMD_LOITER_TURNS, param1=1.0, param3=0.5),
             mavlink.MAV_MISSION_INVALID_PARAM3, "seq 3 NAV_LOITER_TURNS: param3 = 0.5 m"),
            (do(mavlink.MAV_CMD_DO_SET_SERVO, param1=5, param2=1500),
             mavlink.MAV_MISSION_UNSUPPORTED, "seq 3 DO_SET_SERVO: not supported"),
            (do(CMD_JUMP, param1=40, param2=1), mavlink.MAV_MISSION_INVALID,
             "seq 3 DO_JUMP: param1 = 40: no item to jump to")):
        new = list(good)
        new[3] = MissionItem(**{**bad.__dict__, "seq": 3})
        replies = gcs.send("mission_count", 1, 1, len(new), 0)
        while replies[0].get_type() == "MISSION_REQUEST_INT":
            replies = gcs.item(new[replies[0].seq])
        assert replies[0].get_type() == "MISSION_ACK" and replies[0].type == code
        said = " ".join(m.text for m in replies[1:])  # STATUSTEXT lines of 50
        assert text in said, said
        assert (tmp_path / "m.waypoints").read_bytes() == before
        assert [b.command for b in gcs.download()] == [g.command for g in good]


def test_set_current_zero_restarts_with_the_jump_counts_cleared():
    # AP_Mission::set_current_cmd(0): "the user wants to completely restart the mission"
    m = _jump_mission(1)
    g = Guidance(m)
    veh = PointMass()
    veh.step(g)
    assert g.start()[0]
    log = Log()
    veh.fly(g, 200.0, until=lambda s: s.seq == 5, log=log)  # the loop flown once, jump spent
    assert log.reached == [1, 2, 3, 2, 3]
    assert g.set_current(0) and g.current_seq == 1
    again = Log()
    veh.fly(g, 300.0, until=lambda s: s.phase == "done", log=again)
    assert again.reached == [1, 2, 3, 2, 3, 5, 6]  # the jump repeats again
