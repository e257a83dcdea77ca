"""One vehicle identity every client decodes, and the standard modes microservice.

The vehicle claims MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_HELICOPTER, ArduCopter's mode numbers
in HEARTBEAT.custom_mode (autopilot.lib.mavlink.modes; the README's Identity says why). Here:

- the tables, against the clients' own decoders (pymavlink's mode_string_v10, which MAVProxy
  and DroneKit use; DroneKit's "mode available" rule);
- the standard modes exchange (autopilot.vehicle.standard_modes), message by message with
  pymavlink against the message definitions, as QGroundControl's StandardModes.cc asks;
- DroneKit (dronekit2) flying its own mission the way its mission example does;
- MAVProxy switching modes by name and naming them.
"""

from __future__ import annotations

import contextlib
import math
import socket
import threading
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mav_all
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_interop import HOME, MavProxy, _free_udp_port, vehicle  # noqa: F401  (a fixture)

from autopilot.lib.geodesy import ned_to_geodetic
from autopilot.lib.mavlink import modes
from autopilot.vehicle import standard_modes

HELI = mavlink.MAV_TYPE_HELICOPTER


# -- the tables ----------------------------------------------------------------------------------

def _heartbeat(name: str) -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(
        HELI, modes.AUTOPILOT, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        modes.custom_mode(name), mavlink.MAV_STATE_STANDBY, 3)


def test_every_vehicle_mode_decodes_in_pymavlink_and_dronekit_and_is_accepted_back():
    acm = mavutil.mode_mapping_bynumber(HELI)
    for name in modes.VEHICLE_MODES:
        hb = _heartbeat(name)
        shown = mavutil.mode_string_v10(hb)  # what MAVProxy prints and DroneKit reports
        assert shown == modes.arducopter_name(name) and not shown.startswith("Mode(")
        assert hb.custom_mode in acm  # DroneKit's _is_mode_available for an ArduPilot type
        # what a client sends back for that name comes back as the same mode
        back = modes.vehicle_mode(mavutil.mode_mapping_byname(HELI)[shown])
        assert back == ("GUIDED" if name == "AUTO.TAKEOFF" else name)
        assert modes.decode(hb.custom_mode, hb.autopilot) == back
    assert {modes.arducopter_name(n) for n in modes.VEHICLE_MODES} == \
        {"AUTO", "GUIDED", "LOITER", "RTL", "LAND", "POSHOLD"}
    # the PX4 encoding is still read, whole (SET_MODE) and as DO_SET_MODE param2/param3
    assert modes.vehicle_mode(modes.encode("AUTO.RTL")) == "AUTO.RTL"
    assert modes.vehicle_mode(4, 3) == "AUTO.LOITER" and modes.vehicle_mode(4, 0) == "GUIDED"
    assert modes.vehicle_mode(0) is None and modes.vehicle_mode(2) is None  # STABILIZE, ALT_HOLD


def test_mode_names_a_user_types_resolve_and_unknown_ones_are_refused():
    for typed, want in [("AUTO", "AUTO.MISSION"), ("mission", "AUTO.MISSION"),
                        ("hold", "AUTO.LOITER"), ("LOITER", "AUTO.LOITER"),
                        ("guided", "GUIDED"), ("POSHOLD", "POSCTL"), ("posctl", "POSCTL"),
                        ("takeoff", "AUTO.TAKEOFF"), ("RTL", "AUTO.RTL"), ("land", "AUTO.LAND")]:
        assert modes.resolve(typed) == want, typed
    assert modes.request_params("AUTO.MISSION") == (3, 0)  # ArduCopter's AUTO, as MAVProxy
    assert modes.vehicle_mode(*modes.request_params("AUTO.TAKEOFF")) == "AUTO.TAKEOFF"
    for bad in ("STABILIZE", "ACRO", "SPORT", ""):
        with pytest.raises(ValueError, match="this vehicle flies"):
            modes.resolve(bad)


def test_standard_modes_table_is_consistent_with_the_heartbeat():
    entries = standard_modes.MODES
    assert len({m.custom_mode for m in entries}) == len(entries)  # QGC keys modes by it
    std = [m.standard_mode for m in entries if m.standard_mode]
    assert len(set(std)) == len(std)
    flown = set(modes.VEHICLE_MODES) - {"AUTO.TAKEOFF"}  # reported as GUIDED
    assert {m.name for m in entries} == flown
    for i, m in enumerate(entries, start=1):
        assert standard_modes.by_index(i) is m
        if m.standard_mode:
            assert standard_modes.by_standard(float(m.standard_mode)) is m
    assert standard_modes.of_mode("AUTO.TAKEOFF").name == "GUIDED"
    for bad in (0.0, 2.0, 8.0, 99.0, 1.5, math.nan, -1.0):  # none, ORBIT, TAKEOFF, ...
        assert standard_modes.by_standard(bad) is None
    assert standard_modes.by_index(0) is None and standard_modes.by_index(len(entries) + 1) is None


def test_uploads_are_asked_for_as_ardupilot_asks_and_mavsdks_refusal_switches_to_int(tmp_path):
    """The vehicle asks upload items with MISSION_REQUEST (ArduPilot; DroneKit answers nothing
    else); MAVSDK refuses that with MISSION_ACK UNSUPPORTED "to tell the autopilot to use int",
    and the same upload goes on with MISSION_REQUEST_INT."""
    from autopilot.mission_protocol import MissionServer

    items = _square_items()
    for refuse in (False, True):
        server = MissionServer(mavlink.MAVLink(None, 1, 1), tmp_path / f"m{refuse}.waypoints",
                               HOME, legacy_requests=True)
        gcs = mavlink.MAVLink(None, 255, 190)

        def wire(msg, gcs=gcs):
            return gcs.parse_char(msg.pack(gcs))

        replies = [r for r, _ in server.handle(wire(gcs.mission_count_encode(1, 1, len(items),
                                                                             0)), "L", 0.0)]
        assert [r.get_type() for r in replies] == ["MISSION_REQUEST"] and replies[0].seq == 0
        if refuse:
            replies = [r for r, _ in server.handle(wire(gcs.mission_ack_encode(
                1, 1, mavlink.MAV_MISSION_UNSUPPORTED, 0)), "L", 0.0)]
            assert [r.get_type() for r in replies] == ["MISSION_REQUEST_INT"]
        kinds = set()
        while (reqs := [r for r in replies if r.get_type().startswith("MISSION_REQUEST")]):
            kinds.add(reqs[0].get_type())
            replies = [r for r, _ in server.handle(wire(items[reqs[0].seq].to_msg(1, 1)), "L",
                                                   0.0)]
        assert [r.type for r in replies if r.get_type() == "MISSION_ACK"] == [0]
        assert kinds == ({"MISSION_REQUEST_INT"} if refuse else {"MISSION_REQUEST"})
        assert len(server.items) == len(items)  # home + the uploaded items


def _square_items():
    from autopilot.mission import MissionItem
    from autopilot.mission_protocol import home_item

    frame = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    out = [home_item(*HOME)]
    for k, (n, e) in enumerate([(10.0, 0.0), (10.0, 10.0), (0.0, 0.0)], start=1):
        lat, lon, _ = ned_to_geodetic((n, e, -8.0), *HOME)
        out.append(MissionItem(k, frame, mavlink.MAV_CMD_NAV_WAYPOINT, x=round(lat * 1e7),
                               y=round(lon * 1e7), z=8.0))
    return out


# -- the standard modes exchange, message by message ----------------------------------------------

class RawGcs:
    """A bare pymavlink endpoint (the ``all`` dialect: common, ardupilotmega and development,
    where pymavlink 2.4.50 defines AVAILABLE_MODES) on a UDP port the vehicle sends to."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.mav = mav_all.MAVLink(None, 255, 190)
        self.mav.robust_parsing = True
        self.peer: tuple[str, int] | None = None
        self.seen: list = []
        self.history: list = []  # everything heard, in order

    def close(self) -> None:
        self.sock.close()

    def recv(self, timeout_s: float):
        """The next message from the autopilot (1, 1); None at the timeout."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            self.sock.settimeout(left)
            try:
                data, self.peer = self.sock.recvfrom(65535)
            except TimeoutError:
                return None
            for m in self.mav.parse_buffer(data) or []:
                ids = (m.get_srcSystem(), m.get_srcComponent())
                if m.get_type() != "BAD_DATA" and ids == (1, 1):
                    self.seen.append(m)
                    self.history.append(m)
            if self.seen:
                return self.seen.pop(0)
        return None

    def wait(self, kind: str, pred=lambda m: True, timeout_s: float = 20.0, log=None):
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            m = self.recv(left)
            if m is None:
                break
            if log is not None:
                log.append(m)
            if m.get_type() == kind and pred(m):
                return m
        raise TimeoutError(f"no {kind} in {timeout_s:g} s")

    def command(self, cmd: int, *params: float, log=None) -> int:
        """COMMAND_LONG to (1, 1); its COMMAND_ACK's result (the messages before it in log)."""
        assert self.peer is not None, "heard nothing from the vehicle yet"
        p = list(params) + [0.0] * (7 - len(params))
        self.sock.sendto(self.mav.command_long_encode(1, 1, cmd, 0, *p).pack(self.mav), self.peer)
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd, log=log).result


@pytest.fixture
def raw_gcs(vehicle):  # noqa: F811
    port = _free_udp_port()
    g = RawGcs(port)
    try:
        vehicle(port)
        g.wait("HEARTBEAT", timeout_s=60)
        yield g
    finally:
        g.close()


@pytest.mark.stack
def test_standard_modes_exchange_as_qgc_asks_and_set_standard_mode(raw_gcs):
    g, R = raw_gcs, mav_all
    hb = g.wait("HEARTBEAT")
    assert (hb.type, hb.autopilot) == (HELI, R.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert mavutil.mode_string_v10(hb) == "LOITER"  # the vehicle starts holding (AUTO.LOITER)
    # QGC's StandardModes.cc: index 1, then each next index until mode_index == number_modes
    got, index = [], 1
    while True:
        log: list = []
        assert g.command(R.MAV_CMD_REQUEST_MESSAGE, R.MAVLINK_MSG_ID_AVAILABLE_MODES, index,
                         log=log) == R.MAV_RESULT_ACCEPTED
        am = next((m for m in log if m.get_type() == "AVAILABLE_MODES"), None) or \
            g.wait("AVAILABLE_MODES")
        assert am.mode_index == index
        got.append(am)
        if am.mode_index >= am.number_modes:
            break
        index += 1
    n = got[0].number_modes
    assert n == len(got) == len(standard_modes.MODES) and {a.number_modes for a in got} == {n}
    by_name = {a.mode_name: a for a in got}
    assert set(by_name) == {"AUTO.LOITER", "POSCTL", "GUIDED", "AUTO.MISSION", "AUTO.RTL",
                            "AUTO.LAND"}
    # each custom_mode is what HEARTBEAT says in that mode, named as ArduPilot clients name it
    assert {k: mavutil.mode_string_acm(a.custom_mode) for k, a in by_name.items()} == \
        {"AUTO.LOITER": "LOITER", "POSCTL": "POSHOLD", "GUIDED": "GUIDED",
         "AUTO.MISSION": "AUTO", "AUTO.RTL": "RTL", "AUTO.LAND": "LAND"}
    assert {k: a.standard_mode for k, a in by_name.items() if a.standard_mode} == \
        {"POSCTL": R.MAV_STANDARD_MODE_POSITION_HOLD, "AUTO.MISSION": R.MAV_STANDARD_MODE_MISSION,
         "AUTO.RTL": R.MAV_STANDARD_MODE_SAFE_RECOVERY, "AUTO.LAND": R.MAV_STANDARD_MODE_LAND}
    # param2 = 0: all of them at once, each index once (the spec)
    log = []
    assert g.command(R.MAV_CMD_REQUEST_MESSAGE, R.MAVLINK_MSG_ID_AVAILABLE_MODES, 0,
                     log=log) == R.MAV_RESULT_ACCEPTED
    while len([m for m in log if m.get_type() == "AVAILABLE_MODES"]) < n:
        log.append(g.wait("AVAILABLE_MODES"))
    assert sorted(m.mode_index for m in log if m.get_type() == "AVAILABLE_MODES") == \
        list(range(1, n + 1))
    # an index that does not exist: refused, nothing sent (the next reply comes first)
    log = []
    assert g.command(R.MAV_CMD_REQUEST_MESSAGE, R.MAVLINK_MSG_ID_AVAILABLE_MODES, n + 1,
                     log=log) == R.MAV_RESULT_DENIED
    assert g.command(R.MAV_CMD_REQUEST_MESSAGE, R.MAVLINK_MSG_ID_CURRENT_MODE,
                     log=log) == R.MAV_RESULT_ACCEPTED
    cur = next((m for m in log if m.get_type() == "CURRENT_MODE"), None) or \
        g.wait("CURRENT_MODE", log=log)
    assert not [m for m in log if m.get_type() == "AVAILABLE_MODES"]
    assert (cur.standard_mode, cur.custom_mode) == (0, by_name["AUTO.LOITER"].custom_mode)
    log = []
    assert g.command(R.MAV_CMD_REQUEST_MESSAGE, R.MAVLINK_MSG_ID_AVAILABLE_MODES_MONITOR,
                     log=log) == R.MAV_RESULT_ACCEPTED
    mon = next((m for m in log if m.get_type() == "AVAILABLE_MODES_MONITOR"), None) or \
        g.wait("AVAILABLE_MODES_MONITOR")
    assert mon.seq == standard_modes.MONITOR_SEQ
    # DO_SET_STANDARD_MODE: POSITION_HOLD (on the ground: entered, nothing to do)
    assert g.command(R.MAV_CMD_DO_SET_STANDARD_MODE, R.MAV_STANDARD_MODE_POSITION_HOLD) == \
        R.MAV_RESULT_ACCEPTED
    posctl = by_name["POSCTL"].custom_mode
    g.wait("HEARTBEAT", lambda m: m.custom_mode == posctl)
    cur = g.wait("CURRENT_MODE")
    assert (cur.standard_mode, cur.custom_mode, cur.intended_custom_mode) == \
        (R.MAV_STANDARD_MODE_POSITION_HOLD, posctl, posctl)
    # unknown, or not this vehicle's: FAILED, the mode unchanged
    for bad in (R.MAV_STANDARD_MODE_ORBIT, R.MAV_STANDARD_MODE_TAKEOFF, 99, 0):
        assert g.command(R.MAV_CMD_DO_SET_STANDARD_MODE, bad) == R.MAV_RESULT_FAILED, bad
    hb = g.wait("HEARTBEAT")
    assert hb.custom_mode == posctl and mavutil.mode_string_v10(hb) == "POSHOLD"
    cur = g.wait("CURRENT_MODE")
    assert (cur.custom_mode, cur.intended_custom_mode) == (posctl, posctl)
    assert any(m.get_type() == "STATUSTEXT" and m.text == "standard mode 99 not available"
               for m in g.history)
    # a mode it has but cannot enter now (RTL on the ground): TEMPORARILY_REJECTED, unchanged
    assert g.command(R.MAV_CMD_DO_SET_STANDARD_MODE, R.MAV_STANDARD_MODE_SAFE_RECOVERY) == \
        R.MAV_RESULT_TEMPORARILY_REJECTED
    cur = g.wait("CURRENT_MODE")
    assert (cur.custom_mode, cur.intended_custom_mode) == (posctl, by_name["AUTO.RTL"].custom_mode)
    # both DO_SET_MODE encodings still switch: ArduCopter's GUIDED, PX4's AUTO/LOITER
    flags = R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert g.command(R.MAV_CMD_DO_SET_MODE, flags, 4, 0) == R.MAV_RESULT_ACCEPTED
    g.wait("HEARTBEAT", lambda m: mavutil.mode_string_v10(m) == "GUIDED")
    assert g.command(R.MAV_CMD_DO_SET_MODE, flags, 4, 3) == R.MAV_RESULT_ACCEPTED
    g.wait("HEARTBEAT", lambda m: mavutil.mode_string_v10(m) == "LOITER")


# -- DroneKit ------------------------------------------------------------------------------------

class Events:
    """DroneKit attribute and message listeners turned into waits on events (no polling)."""

    def __init__(self, v) -> None:
        self.v = v
        self.cond = threading.Condition()
        self.next_seen: list[int] = []
        self.texts: list[str] = []
        self.modes: list[str] = []
        v.add_attribute_listener("armed", self._poke)
        v.add_attribute_listener("mode", self._on_mode)
        v.add_message_listener("MISSION_CURRENT", self._on_current)
        v.add_message_listener("STATUSTEXT", self._on_text)
        v.add_message_listener("GLOBAL_POSITION_INT", self._poke)

    def _poke(self, *_a) -> None:
        with self.cond:
            self.cond.notify_all()

    def _on_mode(self, _v, _name, mode) -> None:
        if mode is not None and (not self.modes or self.modes[-1] != mode.name):
            self.modes.append(mode.name)
        self._poke()

    def _on_current(self, v, _name, _m) -> None:
        nxt = v.commands.next  # what a DroneKit script reads
        if not self.next_seen or self.next_seen[-1] != nxt:
            self.next_seen.append(nxt)
        self._poke()

    def _on_text(self, _v, _name, m) -> None:
        self.texts.append(m.text)
        self._poke()

    def wait(self, pred, what: str, timeout_s: float) -> None:
        with self.cond:
            if not self.cond.wait_for(pred, timeout_s):
                raise TimeoutError(f"DroneKit: {what} not seen in {timeout_s:g} s "
                                   f"(modes {self.modes}, next {self.next_seen}, "
                                   f"texts {self.texts[-5:]})")


def _dronekit_mission(port: int) -> dict:
    from dronekit import Command, VehicleMode, connect

    v = connect(f"udpin:127.0.0.1:{port}", wait_ready=True, timeout=120,
                heartbeat_timeout=60)
    try:
        ev = Events(v)
        out: dict = {"first_mode": v.mode.name, "gps_fix": v.gps_0.fix_type}
        frame = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
        alt = 8.0
        cmds = v.commands
        cmds.download()
        cmds.wait_ready(timeout=60)
        cmds.clear()  # the mission example's shape: clear, add, upload

        def wp(cmd, n, e, z):
            lat, lon, _ = ned_to_geodetic((n, e, -z), *HOME)
            return Command(0, 0, 0, frame, cmd, 0, 0, 0, 0, 0, 0, lat, lon, z)

        W = mavlink.MAV_CMD_NAV_WAYPOINT
        plan = [wp(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, alt), wp(W, 10, 0, alt),
                wp(W, 10, 10, alt), wp(W, 0, 10, alt), wp(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0)]
        for c in plan:
            cmds.add(c)
        cmds.upload(timeout=60)
        cmds.download()  # read back as DroneKit's users check it
        cmds.wait_ready(timeout=60)
        out["count"] = cmds.count
        out["back"] = [c.command for c in cmds]
        out["home"] = (v.home_location.lat, v.home_location.lon) if v.home_location else None
        v.wait_for_armable(timeout=60)  # DroneKit's rule: a fix, EKF_STATUS_REPORT good
        v.mode = VehicleMode("GUIDED")
        ev.wait(lambda: v.mode.name == "GUIDED", "GUIDED", 30)
        v.armed = True
        ev.wait(lambda: v.armed, "armed", 30)
        cmds.next = 0  # as the example resets it before AUTO
        v.mode = VehicleMode("AUTO")
        ev.wait(lambda: v.mode.name == "AUTO", "AUTO", 30)
        ev.wait(lambda: v.location.global_relative_frame.alt > alt - 2, "the climb", 120)
        ev.wait(lambda: cmds.next >= cmds.count, "commands.next at the last item", 240)
        ev.wait(lambda: "mission complete, landed" in ev.texts and not v.armed,
                "the landing", 180)
        out["alt_end"] = v.location.global_relative_frame.alt
        out["next_seen"] = ev.next_seen
        out["modes"] = ev.modes
        out["texts"] = ev.texts
    finally:
        v.close()
    return out


@pytest.mark.interop
def test_dronekit_connects_uploads_its_mission_flies_it_in_auto_and_sees_the_landing(vehicle):  # noqa: F811
    pytest.importorskip("dronekit")
    port = _free_udp_port()
    _, ap = vehicle(port)
    out = _dronekit_mission(port)
    assert out["first_mode"] == "LOITER" and out["gps_fix"] >= 3
    assert out["count"] == 5 and out["back"] == [mavlink.MAV_CMD_NAV_TAKEOFF] + \
        [mavlink.MAV_CMD_NAV_WAYPOINT] * 3 + [mavlink.MAV_CMD_NAV_LAND]
    # DroneKit sets home_location from HOME_POSITION (1e-7 deg) and from item 0 of the mission
    # it downloads, which MISSION_ITEM carries in float32 degrees (ArduPilot's too): 2.3e-6 deg,
    # 0.2 m, off at this longitude, whichever came last (it failed 3 runs in 10 at 1e-6)
    assert out["home"] == pytest.approx(HOME[:2], abs=5e-6)
    # commands.next walked the mission in order, to its last item
    seen = [n for n in out["next_seen"] if n > 0]
    assert seen == sorted(seen) and seen[-1] == 5 and {1, 2, 3, 4, 5} <= set(seen)
    assert out["modes"][:2] == ["GUIDED", "AUTO"]  # the changes, as DroneKit reported them
    assert abs(out["alt_end"]) < 0.5
    assert not any("CRASH" in line for line in ap.lines)


# -- MAVProxy: modes by name ---------------------------------------------------------------------

@pytest.mark.interop
def test_mavproxy_switches_modes_by_name_and_names_them(vehicle, tmp_path):  # noqa: F811
    pytest.importorskip("MAVProxy")
    port = _free_udp_port()
    mp = MavProxy(f"udpin:127.0.0.1:{port}", cwd=tmp_path)
    try:
        vehicle(port)
        mp.expect(r"online system 1", timeout_s=60)
        mp.expect(r"Mode LOITER", timeout_s=30)  # the mode it is in, by name
        for name in ("GUIDED", "POSHOLD", "LOITER"):
            mp.send(f"mode {name}")
            mp.expect(r"DO_SET_MODE: ACCEPTED")
            mp.expect(rf"Mode {name}\b", timeout_s=30)
        mp.send("mode RTL")  # on the ground: the vehicle says no, and why
        mp.expect(r"DO_SET_MODE: (DENIED|FAILED)")
        mp.send("mode STABILIZE")  # a mode ArduCopter has and this vehicle does not fly
        mp.expect(r"DO_SET_MODE: (DENIED|FAILED)")
        assert not any("Mode(" in line for line in mp.lines), mp.tail()
        mp.send("exit")
    finally:
        with contextlib.suppress(Exception):
            mp.stop()
