"""The vehicle side of the mission protocol (autopilot.mission_protocol), driven directly.

Given a MissionServer and a ground station built from a pymavlink MAVLink object (sysid 255,
compid 190), every message goes through the wire both ways (packed, then decoded), When the GCS
uploads, downloads, clears, or misbehaves, Then the replies follow the protocol and the accepted
mission (in memory and in its file) changes only when a new one is fully accepted.
"""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.lib.geodesy import ned_to_geodetic
from autopilot.mission import (
    CMD_TAKEOFF,
    CMD_WAYPOINT,
    FRAME_RELATIVE_ALT,
    Mission,
    MissionItem,
)
from autopilot.mission_protocol import MissionServer, home_item
from autopilot.mission_store import MissionStore, load_waypoints
from gcs_tools.mission_files import DEFAULT_HOME, double_circle, load_mission

HOME = DEFAULT_HOME
LAT, LON, ALT = HOME
GCS_SYS, GCS_COMP = 255, 190
LINK = "udp:gcs"
M = mavlink2

MISSION = M.MAV_MISSION_TYPE_MISSION
ACCEPTED = M.MAV_MISSION_ACCEPTED


# -- the ground station -----------------------------------------------------------------------

_decoder = mavlink2.MAVLink(None, 0, 0)


def wire(msg, sender):
    """msg as the other end receives it: packed by sender's MAVLink object, then decoded."""
    return _decoder.decode(bytearray(msg.pack(sender)))


class Gcs:
    """A ground station: builds messages as (sysid, compid) and receives the vehicle's."""

    def __init__(self, server: MissionServer, sysid=GCS_SYS, compid=GCS_COMP, link=LINK):
        self.server = server
        self.mav = mavlink2.MAVLink(None, sysid, compid)
        self.link = link
        self.now = 0.0

    def send(self, name: str, *args, **kw) -> list:
        """Send name_encode(*args); the vehicle's replies as received (links checked)."""
        msg = wire(getattr(self.mav, f"{name}_encode")(*args, **kw), self.mav)
        return self.receive(self.server.handle(msg, self.link, self.now))

    def receive(self, replies) -> list:
        out = []
        for msg, link in replies:
            assert link == self.link
            out.append(wire(msg, self.server.mav))
        return out

    def tick(self, dt: float) -> list:
        self.now += dt
        return self.receive(self.server.tick(self.now))

    def item(self, it: MissionItem, legacy=False, seq=None, target=(1, 1),
             mtype=MISSION) -> list:
        seq = it.seq if seq is None else seq
        if legacy:
            return self.send("mission_item", *target, seq, it.frame, it.command, it.current,
                             it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                             it.lat_deg, it.lon_deg, it.z, mtype)
        return self.send("mission_item_int", *target, seq, it.frame, it.command, it.current,
                         it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x,
                         it.y, it.z, mtype)

    def upload(self, items, legacy=False, mtype=MISSION):
        """The GCS side of an upload, answering every request: (final ACK, requested seqs)."""
        replies = self.send("mission_count", 1, 1, len(items), mtype)
        asked = []
        while True:
            assert len(replies) >= 1, "the vehicle stopped answering"
            first = replies[0]
            if first.get_type() == "MISSION_ACK":
                assert (first.target_system, first.target_component) == (GCS_SYS, GCS_COMP)
                return first, asked
            assert first.get_type() == "MISSION_REQUEST_INT", first
            assert (first.target_system, first.target_component) == (GCS_SYS, GCS_COMP)
            assert first.mission_type == mtype
            asked.append(first.seq)
            replies = self.item(items[first.seq], legacy=legacy, mtype=mtype)

    def download(self, legacy=False, mtype=MISSION) -> list:
        (count,) = self.send("mission_request_list", 1, 1, mtype)
        assert count.get_type() == "MISSION_COUNT"
        assert (count.target_system, count.target_component) == (GCS_SYS, GCS_COMP)
        got = []
        for seq in range(count.count):
            (msg,) = self.send("mission_request" if legacy else "mission_request_int",
                               1, 1, seq, mtype)
            assert msg.get_type() == ("MISSION_ITEM" if legacy else "MISSION_ITEM_INT")
            assert msg.seq == seq and msg.target_system == GCS_SYS
            assert msg.mission_type == mtype
            got.append(MissionItem.from_msg(msg))
        assert self.send("mission_ack", 1, 1, ACCEPTED, mtype) == []
        return got


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def same(a: MissionItem, b: MissionItem, tol=1e-5, xy_tol=0) -> bool:
    """Field-by-field, NaN == NaN, floats within tol, x and y within xy_tol (1e-7 deg)."""
    for f in a.__dataclass_fields__:
        x, y = getattr(a, f), getattr(b, f)
        if isinstance(x, float) or isinstance(y, float):
            if math.isnan(x) and math.isnan(y):
                continue
            if not math.isclose(x, y, rel_tol=0.0, abs_tol=tol):
                return False
        elif f in ("x", "y"):
            if abs(x - y) > xy_tol:
                return False
        elif x != y:
            return False
    return True


def same_list(a, b, **kw) -> bool:
    return len(a) == len(b) and all(same(x, y, **kw) for x, y in zip(a, b, strict=True))


def acks(replies) -> list[int]:
    return [m.type for m in replies if m.get_type() == "MISSION_ACK"]


def texts(replies) -> list[str]:
    return [m.text for m in replies if m.get_type() == "STATUSTEXT"]


def wp(seq, north=5.0, east=0.0, alt=10.0, **kw) -> MissionItem:
    lat, lon, _ = ned_to_geodetic((north, east, 0.0), LAT, LON, ALT)
    return MissionItem(seq, FRAME_RELATIVE_ALT, CMD_WAYPOINT, x=round(lat * 1e7),
                       y=round(lon * 1e7), z=alt, **kw)


def short_mission(n_wp=3, north0=5.0) -> list[MissionItem]:
    items = [home_item(*HOME), MissionItem(1, FRAME_RELATIVE_ALT, CMD_TAKEOFF, z=10.0)]
    items += [wp(2 + k, north=north0 + 3.0 * k) for k in range(n_wp)]
    return items


@pytest.fixture
def path(tmp_path):
    return tmp_path / "mission.waypoints"


@pytest.fixture
def server(path):
    return MissionServer(mavlink2.MAVLink(None, 1, 1), path, HOME)


@pytest.fixture
def gcs(server):
    return Gcs(server)


@pytest.fixture
def loaded(server, gcs, path):
    """A server holding short_mission(); returns (server, gcs, its file's bytes)."""
    ack, _ = gcs.upload(short_mission())
    assert ack.type == ACCEPTED
    return server, gcs, path.read_bytes()


def assert_intact(server, path, old_bytes, old_items=None):
    """The old mission is still the one held and on disk."""
    old_items = short_mission() if old_items is None else old_items
    assert same_list(server.items, old_items)
    assert path.read_bytes() == old_bytes
    assert not server.uploading


# -- upload and download ------------------------------------------------------------------------

def test_double_circle_upload_then_download_is_equal(server, gcs, path):
    """Given the shipped double circle, When uploaded and downloaded, Then the same items."""
    items = double_circle(*HOME)
    changes = []
    server.on_change = changes.append
    ack, asked = gcs.upload(items)
    assert ack.type == ACCEPTED and ack.mission_type == MISSION
    assert asked == list(range(len(items)))  # one at a time, in order
    assert same_list(server.items, items)  # floats through float32 on the wire
    assert len(changes) == 1 and changes[0] == server.items
    down = gcs.download()
    assert same_list(down, server.items, tol=0.0)  # exact: the vehicle sends what it holds
    assert same_list(down, items)
    Mission.from_items(down, *HOME)  # flyable
    assert same_list(load_mission(path), items)  # persisted, readable by gcs_tools


def test_legacy_mission_item_upload(server, gcs):
    """A GCS answering MISSION_REQUEST_INT with MISSION_ITEM (float degrees) still uploads."""
    items = short_mission()
    ack, _ = gcs.upload(items, legacy=True)
    assert ack.type == ACCEPTED
    # float32 degrees: 1 ulp at 82 deg is 7.6e-6 deg = 76 in 1e-7 deg
    assert same_list(server.items, items, xy_tol=80)


def test_legacy_mission_request_download_gets_mission_item(loaded):
    server, gcs, _ = loaded
    down = gcs.download(legacy=True)
    assert same_list(down, server.items, xy_tol=80)


def test_seq_0_is_the_vehicles_home(server, gcs):
    """Whatever the GCS sends at seq 0 is accepted, unchecked; the vehicle's home is kept."""
    items = short_mission()
    items[0] = MissionItem(0, 99, 12345, param1=math.nan, x=2**31 - 1, z=-5e6)
    ack, _ = gcs.upload(items)
    assert ack.type == ACCEPTED
    assert gcs.download()[0] == home_item(*HOME)
    server.set_home(LAT + 1e-4, LON, ALT + 2.0)
    assert gcs.download()[0] == home_item(LAT + 1e-4, LON, ALT + 2.0)


def test_empty_mission_downloads_as_home_only(server, gcs):
    assert gcs.download() == [home_item(*HOME)]


def test_download_beyond_the_end(loaded):
    server, gcs, _ = loaded
    count, ack = gcs.send("mission_request_int", 1, 1, len(server.items), MISSION)
    assert count.get_type() == "MISSION_COUNT" and count.count == len(server.items)
    assert ack.type == M.MAV_MISSION_INVALID_SEQUENCE


def test_same_gcs_restarts_upload(loaded, path):
    server, gcs, _ = loaded
    gcs.send("mission_count", 1, 1, 10, MISSION)
    gcs.item(home_item(*HOME))
    new = short_mission(2, north0=20.0)
    ack, asked = gcs.upload(new)  # a new count from the same GCS: from seq 0 again
    assert ack.type == ACCEPTED and asked[0] == 0
    assert same_list(server.items, new)


def test_lost_item_is_rerequested_and_upload_completes(server, gcs):
    """Given the GCS's answer to request 2 is lost, When ticks pass, Then 2 is asked again."""
    items = short_mission()
    gcs.send("mission_count", 1, 1, len(items), MISSION)
    gcs.item(items[0])
    (req,) = gcs.item(items[1])
    assert req.seq == 2  # ... and the answer is lost
    assert gcs.tick(0.5) == []  # before timeout_s (1.5 s)
    (again,) = gcs.tick(1.0)
    assert again.get_type() == "MISSION_REQUEST_INT" and again.seq == 2
    for it in items[2:-1]:
        (req,) = gcs.item(it)
        assert req.seq == it.seq + 1
    (ack,) = gcs.item(items[-1])
    assert ack.type == ACCEPTED
    assert same_list(server.items, items)


def test_duplicate_item_rerequests_the_expected_one(server, gcs):
    """ArduPilot's tolerance: a repeat of an item already received is ignored, the expected one
    asked for again, and the upload completes."""
    items = short_mission()
    gcs.send("mission_count", 1, 1, len(items), MISSION)
    gcs.item(items[0])
    gcs.item(items[1])
    (req,) = gcs.item(items[1])  # our request for 2 crossed the GCS's resend of 1
    assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 2
    for it in items[2:-1]:
        gcs.item(it)
    (ack,) = gcs.item(items[-1])
    assert ack.type == ACCEPTED


def test_lost_ack_repeat_of_last_item_gets_the_ack_again(server, gcs):
    items = short_mission()
    ack, _ = gcs.upload(items)
    assert ack.type == ACCEPTED
    (again,) = gcs.item(items[-1])  # the GCS did not see the ACK and resends the last item
    assert again.get_type() == "MISSION_ACK" and again.type == ACCEPTED


# -- refusals: the old mission stays ------------------------------------------------------------

def test_seq_beyond_the_requested_one_aborts(loaded, path):
    server, gcs, old = loaded
    new = short_mission(4, north0=30.0)
    gcs.send("mission_count", 1, 1, len(new), MISSION)
    gcs.item(new[0])
    replies = gcs.item(new[3])  # asked for 1
    assert acks(replies) == [M.MAV_MISSION_INVALID_SEQUENCE]
    assert_intact(server, path, old)
    assert acks(gcs.item(new[1])) == [M.MAV_MISSION_ERROR]  # the upload is over


def test_too_many_items_no_space(path):
    server = MissionServer(mavlink2.MAVLink(None, 1, 1), path, HOME, max_items=10)
    gcs = Gcs(server)
    ack, _ = gcs.upload(short_mission())
    assert ack.type == ACCEPTED
    old = path.read_bytes()
    replies = gcs.send("mission_count", 1, 1, 11, MISSION)
    assert acks(replies) == [M.MAV_MISSION_NO_SPACE]
    assert replies[0] is not None and texts(replies)
    assert acks(gcs.send("mission_count", 1, 1, 65535, MISSION)) == [M.MAV_MISSION_NO_SPACE]
    assert_intact(server, path, old)


def _bad(**kw) -> MissionItem:
    base = wp(4)
    fields = {f: getattr(base, f) for f in base.__dataclass_fields__} | kw
    return MissionItem(**fields)


@pytest.mark.parametrize("bad, code", [
    (_bad(frame=M.MAV_FRAME_GLOBAL_TERRAIN_ALT), M.MAV_MISSION_UNSUPPORTED_FRAME),
    (_bad(frame=M.MAV_FRAME_LOCAL_NED), M.MAV_MISSION_UNSUPPORTED_FRAME),
    (_bad(command=M.MAV_CMD_NAV_SPLINE_WAYPOINT), M.MAV_MISSION_UNSUPPORTED),
    (_bad(command=M.MAV_CMD_DO_SET_SERVO, frame=M.MAV_FRAME_MISSION), M.MAV_MISSION_UNSUPPORTED),
    (_bad(x=91 * 10**7), M.MAV_MISSION_INVALID_PARAM5_X),  # latitude 91 deg
    (_bad(y=-181 * 10**7), M.MAV_MISSION_INVALID_PARAM6_Y),
    (_bad(x=round((LAT + 1.0) * 1e7)), M.MAV_MISSION_INVALID_PARAM5_X),  # 111 km from home
    (_bad(z=math.nan), M.MAV_MISSION_INVALID_PARAM7),
    (_bad(param1=math.inf), M.MAV_MISSION_INVALID_PARAM1),
    (_bad(param2=-3.0), M.MAV_MISSION_INVALID_PARAM2),
])
def test_bad_item_refuses_upload_with_its_code(loaded, path, bad, code):
    server, gcs, old = loaded
    new = short_mission(5, north0=40.0)
    new[4] = bad
    ack, asked = gcs.upload(new)
    assert ack.type == code and ack.mission_type == MISSION
    assert asked == [0, 1, 2, 3, 4]  # refused as soon as it arrived
    assert_intact(server, path, old)


def test_legacy_item_with_nan_latitude_refused(loaded, path):
    server, gcs, old = loaded
    new = short_mission()
    gcs.send("mission_count", 1, 1, len(new), MISSION)
    gcs.item(new[0])
    replies = gcs.send("mission_item", 1, 1, 1, FRAME_RELATIVE_ALT, CMD_WAYPOINT, 0, 1,
                       0.0, 0.0, 0.0, 0.0, math.nan, LON, 10.0, MISSION)
    assert acks(replies) == [M.MAV_MISSION_INVALID_PARAM5_X]
    assert_intact(server, path, old)


def test_second_uploader_is_denied_and_first_completes(loaded, path):
    server, gcs, old = loaded
    other = Gcs(server, sysid=254, compid=190, link="udp:other")
    new = short_mission(3, north0=50.0)
    (req,) = gcs.send("mission_count", 1, 1, len(new), MISSION)
    gcs.item(new[0])
    assert acks(other.send("mission_count", 1, 1, 2, MISSION)) == [M.MAV_MISSION_DENIED]
    assert acks(other.item(new[1])) == [M.MAV_MISSION_DENIED]
    assert acks(other.send("mission_request_list", 1, 1, MISSION)) == [M.MAV_MISSION_DENIED]
    assert acks(other.send("mission_clear_all", 1, 1, MISSION)) == [M.MAV_MISSION_ERROR]
    assert acks(Gcs(server, 255, 191).send("mission_count", 1, 1, 2, MISSION)) \
        == [M.MAV_MISSION_DENIED]  # same sysid, another component: another GCS
    assert_intact_items = same_list(server.items, short_mission())
    assert assert_intact_items and path.read_bytes() == old  # nothing changed mid-transfer
    for it in new[1:-1]:
        (req,) = gcs.item(it)
        assert req.seq == it.seq + 1
    (ack,) = gcs.item(new[-1])
    assert ack.type == ACCEPTED
    assert same_list(server.items, new)


def test_timeout_rerequests_then_cancels(loaded, path):
    server, gcs, old = loaded
    retries = server.retries
    gcs.send("mission_count", 1, 1, 5, MISSION)
    gcs.item(home_item(*HOME))
    assert gcs.tick(1.4) == []
    for _ in range(retries):
        (req,) = gcs.tick(1.5)
        assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 1
        assert gcs.tick(1.0) == []
    replies = gcs.tick(0.5)
    assert acks(replies) == [M.MAV_MISSION_OPERATION_CANCELLED]
    assert replies[0].target_system == GCS_SYS and replies[0].target_component == GCS_COMP
    assert_intact(server, path, old)
    assert gcs.tick(10.0) == []
    ack, _ = gcs.upload(short_mission(2, north0=60.0))  # a new upload works
    assert ack.type == ACCEPTED


def test_gcs_cancels_upload_with_an_ack(loaded, path):
    server, gcs, old = loaded
    gcs.send("mission_count", 1, 1, 5, MISSION)
    gcs.item(home_item(*HOME))
    assert gcs.send("mission_ack", 1, 1, M.MAV_MISSION_OPERATION_CANCELLED, MISSION) == []
    assert_intact(server, path, old)
    assert gcs.tick(100.0) == []


def test_unsaveable_mission_is_refused(tmp_path):
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("x")
    server = MissionServer(mavlink2.MAVLink(None, 1, 1), blocker / "m.waypoints", HOME)
    ack, _ = Gcs(server).upload(short_mission())
    assert ack.type == M.MAV_MISSION_ERROR
    assert server.items == [home_item(*HOME)]


def test_custom_validator_refusal_code(path):
    def no_waypoints(item, lat, lon):
        if item.command == CMD_WAYPOINT:
            return False, M.MAV_MISSION_DENIED, "no waypoints today"
        return True, ACCEPTED, ""

    server = MissionServer(mavlink2.MAVLink(None, 1, 1), path, HOME, validate=no_waypoints)
    replies_ack, _ = Gcs(server).upload(short_mission())
    assert replies_ack.type == M.MAV_MISSION_DENIED
    assert not path.exists()


# -- clear, current, other mission types, addressing --------------------------------------------

def test_clear_all(loaded, path):
    server, gcs, _ = loaded
    changes = []
    server.on_change = changes.append
    (ack,) = gcs.send("mission_clear_all", 1, 1, MISSION)
    assert ack.type == ACCEPTED and ack.mission_type == MISSION
    assert server.items == [home_item(*HOME)] and changes == [[home_item(*HOME)]]
    assert MissionServer(mavlink2.MAVLink(None, 1, 1), path, HOME).items == server.items
    (ack,) = gcs.send("mission_clear_all", 1, 1, M.MAV_MISSION_TYPE_ALL)
    assert ack.type == ACCEPTED and ack.mission_type == M.MAV_MISSION_TYPE_ALL


def test_count_zero_clears(loaded, path):
    server, gcs, _ = loaded
    (ack,) = gcs.send("mission_count", 1, 1, 0, MISSION)
    assert ack.type == ACCEPTED
    assert server.items == [home_item(*HOME)]
    assert load_waypoints(path) == [home_item(*HOME)]


def test_set_current(loaded):
    server, gcs, _ = loaded
    seen = []
    server.on_set_current = seen.append
    (cur,) = gcs.send("mission_set_current", 1, 1, 3)
    assert cur.get_type() == "MISSION_CURRENT" and cur.seq == 3
    assert cur.total == len(server.items) - 1  # ArduPilot: home not counted
    assert server.current == 3 and seen == [3]
    for bad in (len(server.items), 65535):
        replies = gcs.send("mission_set_current", 1, 1, bad)
        assert [m.get_type() for m in replies] == ["STATUSTEXT"]
        assert server.current == 3
    assert server.set_current(2) and server.current == 2 and seen == [3, 2]
    assert not server.set_current(-1) and not server.set_current(99)
    # seq 0 (home) restarts the mission at its first item, as ArduPilot (DroneKit's example)
    (cur,) = gcs.send("mission_set_current", 1, 1, 0)
    assert cur.get_type() == "MISSION_CURRENT" and cur.seq == 1
    assert server.current == 1 and seen == [3, 2, 0]


def test_set_current_without_mission(server, gcs):
    replies = gcs.send("mission_set_current", 1, 1, 1)
    assert texts(replies) and server.current == 0
    cur = wire(server.current_message(), server.mav)
    assert cur.total == 0 and cur.mission_state == M.MISSION_STATE_NO_MISSION


@pytest.mark.parametrize("mtype", [M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY])
def test_fence_and_rally_start_empty_and_other_types_are_unsupported(loaded, path, mtype):
    server, gcs, old = loaded
    (count,) = gcs.send("mission_request_list", 1, 1, mtype)
    assert count.get_type() == "MISSION_COUNT" and count.count == 0
    assert count.mission_type == mtype
    (ack,) = gcs.send("mission_count", 1, 1, 3, 7)  # no such mission type
    assert ack.type == M.MAV_MISSION_UNSUPPORTED and ack.mission_type == 7
    assert_intact(server, path, old)


def test_only_messages_for_us(loaded):
    server, gcs, _ = loaded
    assert gcs.send("mission_request_list", 2, 1, MISSION) == []  # another vehicle
    assert gcs.send("mission_request_list", 1, 100, MISSION) == []  # another component
    (count,) = gcs.send("mission_request_list", 0, 0, MISSION)  # broadcast
    assert count.count == len(server.items)
    assert gcs.send("heartbeat", M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0) == []
    assert gcs.send("param_request_list", 1, 1) == []
    assert server.handle(object(), LINK, 0.0) == []


def test_replies_go_on_the_requesters_link(loaded):
    server, gcs, _ = loaded
    other = Gcs(server, sysid=254, compid=1, link=("udp", 14551))
    (count,) = other.send("mission_request_list", 1, 1, MISSION)  # Gcs.receive checks the link
    assert (count.target_system, count.target_component) == (254, 1)


# -- persistence --------------------------------------------------------------------------------

def test_persistence_across_restart(loaded, path):
    server, _, _ = loaded
    text = path.read_text()
    assert text.startswith("QGC WPL 110\n")
    lat_field = text.splitlines()[3].split("\t")[8]
    assert len(lat_field.split(".")[1]) == 8  # 8 decimals, as gcs_tools writes
    again = MissionServer(mavlink2.MAVLink(None, 1, 1), path, HOME)
    assert again.load_warnings == []
    assert same_list(again.items, server.items)
    Gcs(again).download()


def test_no_file_no_path(tmp_path):
    s = MissionServer(mavlink2.MAVLink(None, 1, 1), None, HOME)
    ack, _ = Gcs(s).upload(short_mission())
    assert ack.type == ACCEPTED and list(tmp_path.iterdir()) == []
    s2 = MissionServer(mavlink2.MAVLink(None, 1, 1), tmp_path / "none.waypoints", HOME)
    assert s2.items == [home_item(*HOME)] and s2.load_warnings == []


def _replace_last(b: bytes, old: bytes, new: bytes) -> bytes:
    i = b.rindex(old)
    return b[:i] + new + b[i + len(old):]


def _truncate(b: bytes) -> bytes:
    return b[: len(b) * 2 // 3]


@pytest.mark.parametrize("damage", [
    _truncate,  # cut mid-line
    lambda b: b"",  # empty
    lambda b: b[: b.rindex(b"\n", 0, len(b) - 1) + 1].replace(b"\t", b" ", 1)[:-5],
    lambda b: b"\x00\xff\xfe garbage" + b,
    lambda b: b.replace(b"QGC WPL 110", b"QGC WPL 999"),
    lambda b: b.replace(b"\n3\t", b"\n7\t", 1),  # seq out of order
    lambda b: b.replace(b"\n2\t", b"\n2\tx\t", 1),  # 13 fields
    lambda b: _replace_last(b, b"\t16\t", b"\t31\t"),  # a command we refuse (not home's)
    lambda b: _replace_last(b, b"\t16\t", b"\tsixteen\t"),  # not a number
])
def test_corrupt_file_is_set_aside(loaded, path, damage):
    server, _, good = loaded
    bad = damage(good)
    assert bad != good
    path.write_bytes(bad)
    again = MissionServer(mavlink2.MAVLink(None, 1, 1), path, HOME)
    assert again.load_warnings and any(".corrupt" in w for w in again.load_warnings)
    corrupt = path.with_name(path.name + ".corrupt")
    assert corrupt.read_bytes() == bad
    if b"\t31\t" in bad:  # reads back, but a mission the vehicle refuses: starts empty
        assert again.items == [home_item(*HOME)]
        assert not path.exists()
    else:  # damaged: the last good copy (<path>.bak, written before each save) restored
        assert same_list(again.items, server.items)
        assert path.read_bytes() == good
        assert any(".bak is used" in w for w in again.load_warnings)
    ack, _ = Gcs(again).upload(short_mission())  # and the vehicle works on
    assert ack.type == ACCEPTED and path.exists()


def test_file_written_atomically_leaves_no_temp(loaded, path):
    # no temp files; the last good copy beside the file (autopilot.lib.atomic.backup_path)
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name, path.name + ".bak"]
    assert MissionStore(path).load()[1] == []


# -- garbage ------------------------------------------------------------------------------------

class _Raw:
    """A message built by hand with whatever fields (no wire, no header checks)."""

    def __init__(self, kind, src=(GCS_SYS, GCS_COMP), **fields):
        self._kind, self._src = kind, src
        self.__dict__.update(fields)

    def get_type(self):
        return self._kind

    def get_srcSystem(self):
        return self._src[0]

    def get_srcComponent(self):
        return self._src[1]


def test_garbage_values_are_refused_with_a_code(loaded, path):
    server, gcs, old = loaded

    def send(kind, **fields):
        msg = _Raw(kind, **({"target_system": 1, "target_component": 1,
                             "mission_type": MISSION} | fields))
        return [wire(m, server.mav) for m, _ in server.handle(msg, LINK, 0.0)]

    assert acks(send("MISSION_COUNT", count=-5)) == [M.MAV_MISSION_ERROR]
    assert acks(send("MISSION_COUNT", count=math.nan)) == [M.MAV_MISSION_ERROR]
    assert acks(send("MISSION_COUNT", count=10**9)) == [M.MAV_MISSION_NO_SPACE]
    assert acks(send("MISSION_REQUEST_INT", seq=-1)) == [M.MAV_MISSION_INVALID_SEQUENCE]
    assert acks(send("MISSION_COUNT", count=4, mission_type=None)) == [M.MAV_MISSION_UNSUPPORTED]
    (req,) = send("MISSION_COUNT", count=4)
    assert req.seq == 0
    assert acks(send("MISSION_ITEM_INT", seq=-1)) == [M.MAV_MISSION_INVALID_SEQUENCE]
    send("MISSION_COUNT", count=4)
    fields = {f: getattr(home_item(*HOME), f) for f in home_item(*HOME).__dataclass_fields__}
    assert acks(send("MISSION_ITEM_INT", **(fields | {"frame": math.nan}))) \
        == [M.MAV_MISSION_ERROR]  # not even an item
    assert_intact(server, path, old)
    assert server.handle(_Raw("MISSION_COUNT", src=(None, 1), target_system=1,
                              target_component=1, count=3, mission_type=0), LINK, 0.0) == []


def test_a_clock_that_is_not_a_number_does_not_wedge_an_upload(loaded, path):
    server, gcs, old = loaded
    gcs.now = math.nan
    gcs.send("mission_count", 1, 1, 4, MISSION)
    assert gcs.tick(math.nan) == []
    gcs.now = 10.0
    (req,) = gcs.tick(0.0)  # the first real time re-requests
    assert req.seq == 0
    for _ in range(server.retries - 1):  # that was the first retry
        assert len(gcs.tick(2.0)) == 1
    assert acks(gcs.tick(2.0)) == [M.MAV_MISSION_OPERATION_CANCELLED]
    assert_intact(server, path, old)


_RAW_VALUES = st.one_of(st.none(), st.integers(-2**40, 2**40), st.floats(), st.text(max_size=3),
                        st.booleans(), st.just(b"\x00"))
_KINDS = ["MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
          "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
          "MISSION_SET_CURRENT"]
_FIELDS = ["seq", "count", "frame", "command", "current", "autocontinue", "param1", "param2",
           "param3", "param4", "x", "y", "z", "type", "mission_type"]


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.sampled_from(_KINDS),
                          st.dictionaries(st.sampled_from(_FIELDS), _RAW_VALUES),
                          st.sampled_from([(GCS_SYS, GCS_COMP), (1, 1), (-1, 300), ("a", None)])),
                max_size=12))
def test_hand_built_garbage_never_raises(tmp_path, msgs):
    server = MissionServer(mavlink2.MAVLink(None, 1, 1), tmp_path / "g.waypoints", HOME)
    for t, (kind, fields, src) in enumerate(msgs):
        msg = _Raw(kind, src, target_system=1, target_component=1, **fields)
        for reply, _ in server.handle(msg, LINK, float(t)) + server.tick(float(t) + 0.1):
            reply.pack(server.mav)  # every reply encodes
    Mission.from_items(server.items, *HOME)
    assert server.items[0] == home_item(*HOME)


# a pool of items a GCS might send: most valid, some refused
_VALID = [wp(1, north=n, alt=a) for n in (0.0, 5.0, 20.0) for a in (5.0, 15.0)]
_VALID.append(MissionItem(1, FRAME_RELATIVE_ALT, CMD_TAKEOFF, z=10.0))
_FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
                    st.sampled_from([0.0, -1.0, 1.0, 5.0]))
_ITEMS = st.one_of(
    st.sampled_from(_VALID), st.sampled_from(_VALID), st.sampled_from(_VALID),
    st.builds(MissionItem, seq=st.just(1), frame=st.integers(0, 20),
              command=st.sampled_from([16, 20, 21, 22, 178, 31, 177, 0, 65535]),
              current=st.integers(0, 3), autocontinue=st.integers(0, 1),
              param1=_FLOATS, param2=_FLOATS, param3=_FLOATS, param4=_FLOATS,
              x=st.integers(-2**31, 2**31 - 1), y=st.integers(-2**31, 2**31 - 1), z=_FLOATS),
)
_PEERS = [(GCS_SYS, GCS_COMP), (254, 190)]
_COUNT = st.tuples(st.just("count"), st.sampled_from([0, 1, 2, 3, 4, 700, 701, 65535]),
                   st.sampled_from([0, 0, 0, 1, 2, 255]))
_ANSWER = st.tuples(st.just("answer"), _ITEMS, st.booleans())  # answer the last request
# a whole upload by one GCS (home + the items), stopping after `answers` answers
_UPLOAD = st.tuples(st.just("upload"), st.lists(_ITEMS, min_size=1, max_size=5),
                    st.integers(0, 7), st.booleans())
_ACTION = st.one_of(
    _UPLOAD, _UPLOAD, _COUNT, _ANSWER,
    st.tuples(st.just("item"), _ITEMS, st.integers(0, 65535)),  # any seq
    st.tuples(st.just("request"), st.integers(0, 65535), st.booleans()),
    st.tuples(st.just("list"), st.sampled_from([0, 1, 2, 255])),
    st.tuples(st.just("ack"), st.integers(0, 20)),
    st.tuples(st.just("clear"), st.sampled_from([0, 1, 255])),
    st.tuples(st.just("current"), st.integers(0, 65535)),
    st.tuples(st.just("tick"), st.floats(0.0, 5.0)),
)


@settings(max_examples=200, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.sampled_from([0, 0, 0, 1]), _ACTION), max_size=40))
def test_random_mission_traffic_never_corrupts_the_mission(tmp_path, actions):
    """Given two GCSs sending any mission messages, When the vehicle answers, Then it never
    raises, every reply encodes, and the mission (memory and file) changes only with an
    ACCEPTED ack to the GCS whose upload or clear completed, and it is always flyable."""
    path = tmp_path / "p.waypoints"
    path.unlink(missing_ok=True)
    server = MissionServer(mavlink2.MAVLink(None, 1, 1), path, HOME)
    gcss = [Gcs(server, *peer, link=f"link{k}") for k, peer in enumerate(_PEERS)]
    last_req = [None, None]
    now = 0.0
    for who, action in actions:
        g = gcss[who]
        g.now = now
        before = server.items
        kind = action[0]
        if kind == "upload":
            items, answers, legacy = [home_item(*HOME), *action[1]], action[2], action[3]
            replies = g.send("mission_count", 1, 1, len(items), MISSION)
            for _ in range(answers):
                reqs = [r for r in replies if r.get_type() == "MISSION_REQUEST_INT"]
                if not reqs:
                    break
                replies = g.item(items[reqs[0].seq], legacy=legacy, seq=reqs[0].seq)
        elif kind == "count":
            replies = g.send("mission_count", 1, 1, action[1], action[2])
        elif kind == "answer":
            it, legacy = action[1], action[2]
            seq = last_req[who] if last_req[who] is not None else 0
            replies = g.item(it, legacy=legacy, seq=seq)
        elif kind == "item":
            replies = g.item(action[1], seq=action[2])
        elif kind == "request":
            replies = g.send("mission_request" if action[2] else "mission_request_int",
                             1, 1, action[1], MISSION)
        elif kind == "list":
            replies = g.send("mission_request_list", 1, 1, action[1])
        elif kind == "ack":
            replies = g.send("mission_ack", 1, 1, action[1], MISSION)
        elif kind == "clear":
            replies = g.send("mission_clear_all", 1, 1, action[1])
        elif kind == "current":
            replies = g.send("mission_set_current", 1, 1, action[1])
        else:
            now += action[1]
            replies = []
            for msg, link in server.tick(now):
                k = [o.link for o in gcss].index(link)
                (r,) = gcss[k].receive([(msg, link)]) if msg.get_type() != "STATUSTEXT" \
                    else (None,)
                if r is not None and r.get_type() == "MISSION_REQUEST_INT":
                    last_req[k] = r.seq
                    assert msg.target_system == _PEERS[k][0]
        for r in replies:
            if r.get_type() == "MISSION_REQUEST_INT":
                last_req[who] = r.seq
        after = server.items
        for a in acks(replies):
            event(f"ack {a}")
        if after != before:
            assert ACCEPTED in acks(replies), (action, replies)
            event(f"new mission of {len(after)} items")
        assert after[0] == home_item(*HOME)
        Mission.from_items(after, *HOME)
        if path.exists():
            assert same_list(load_waypoints(path), after)
        else:
            assert after == [home_item(*HOME)]
