"""Real ground stations against the vehicle: MAVProxy and MAVSDK, unchanged, from PyPI.

Each test starts heli-sitl + heli-autopilot (both lockstep: a flight takes seconds of wall time)
with the autopilot's ``--gcs udpout:127.0.0.1:PORT`` pointing at the port the client listens on,
as a vehicle in the field sends to 14550. Waits are on events (lines, messages), each bounded by
a timeout; every process is stopped at teardown, pass or fail.

The vehicle claims MAV_AUTOPILOT_ARDUPILOTMEGA with ArduCopter's mode numbers (the README's
Identity; DroneKit and MAVProxy by mode name are in tests/test_identity.py).

- MAVProxy (ArduPilot-style: home at seq 0, ArduCopter mode numbers for a helicopter), driven
  through a pipe on its stdin exactly as typed at its prompt: ``wp load``, ``arm throttle``,
  ``mode AUTO``; completion read from its console output.
- MAVSDK (the native binding, 4.x; for an ArduPilot helicopter its ArduPilot copter mode mapping:
  start_mission is DO_SET_MODE AUTO = 3; its Mission plugin still uploads PX4-style, no home at
  seq 0, which the vehicle detects; NaN in unused command parameters; no takeoff item).

Below them, the vehicle behaviours those clients rely on, checked message by message.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.geodesy import ned_to_geodetic
from autopilot.lib.mavlink.modes import custom_mode
from autopilot.lib.mavlink.modes import encode as px4_custom_mode
from autopilot.lib.mavlink.modes import vehicle_mode as decode_mode
from autopilot.mission import MissionItem
from gcs_tools import mission_files
from gcs_tools.procs import IDLE_PACE, Proc

HOME = (28.0587, -82.4139, 10.0)
ARM_TIMEOUT_S = 60.0


def _free_udp_port() -> int:
    """A port free now: the client binds it right after (the OS does not hand it out again at
    once; a test that lost the race fails on its first wait, loudly)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def vehicle(tmp_path):
    """Factory: heli-sitl + heli-autopilot (lockstep), the autopilot sending to udp PORT."""
    stack = contextlib.ExitStack()

    def start(gcs_port: int) -> tuple[Proc, Proc]:
        sitl = Proc([sys.executable, "-m", "sitl.cli", "--lockstep", "--rerun", "off",
                     "--port", "0",
                     "--params", str(tmp_path / "sitl.parm")])
        stack.callback(sitl.stop)
        m = sitl.wait_for_line(re.compile(r"listening on [\d.]+:(\d+)"))
        ap = Proc([sys.executable, "-m", "autopilot.cli", "--lockstep", *IDLE_PACE,
                   "--rerun", "off", "--plant", f"127.0.0.1:{m.group(1)}",
                   "--gcs", f"udpout:127.0.0.1:{gcs_port}",
                   "--params", str(tmp_path / "ap.parm"),
                   "--mission-file", str(tmp_path / "mission.waypoints")])
        stack.callback(ap.stop)
        ap.wait_for_line(re.compile("ready"))
        return sitl, ap

    with stack:
        yield start


# -- MAVProxy ----------------------------------------------------------------------------------

class MavProxy:
    """mavproxy.py with its prompt on a pipe: commands in, console lines out (kept, queued)."""

    def __init__(self, master: str, cwd, tlog: Path | None = None) -> None:
        # --no-state keeps MAVProxy's logs and state off the disk; with tlog, its telemetry
        # log goes there (MAVProxy's own --logfile)
        state = ["--no-state"] if tlog is None else [f"--logfile={tlog}"]
        argv = [sys.executable, "-u", "-m", "MAVProxy.mavproxy", f"--master={master}",
                *state, "--default-modules=wp,param,arm,mode,misc,cmdlong"]
        self.popen = subprocess.Popen(argv, cwd=cwd, stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      text=True, bufsize=1, start_new_session=True)
        self.lines: list[str] = []
        self._q: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            line = line.rstrip()
            self.lines.append(line)
            self._q.put(line)
        self._q.put(None)

    def send(self, command: str) -> None:
        assert self.popen.stdin is not None
        self.popen.stdin.write(command + "\n")
        self.popen.stdin.flush()

    def expect(self, pattern: str, timeout_s: float = 30.0) -> re.Match:
        """The first line from now on matching ``pattern``; TimeoutError with the tail."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self._q.get(timeout=left)
            except queue.Empty:
                break
            if line is None:
                raise RuntimeError(f"MAVProxy exited ({self.popen.wait()}): {self.tail()}")
            if m := rx.search(line):
                return m
        raise TimeoutError(f"MAVProxy: no line matching {pattern!r} in {timeout_s:g} s: "
                           f"{self.tail()}")

    def tail(self, n: int = 40) -> str:
        return " | ".join(line for line in self.lines[-n:] if line.strip())

    def stop(self) -> None:
        if self.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.popen.pid, signal.SIGTERM)
            try:
                self.popen.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait()


def test_mavproxy_loads_the_double_circle_arms_and_flies_it_in_auto(vehicle, tmp_path):
    pytest.importorskip("MAVProxy")
    port = _free_udp_port()
    tlog = tmp_path / "mav.tlog"
    mp = MavProxy(f"udpin:127.0.0.1:{port}", cwd=tmp_path, tlog=tlog)
    try:
        vehicle(port)
        mp.expect(r"online system 1", timeout_s=60)
        path = mission_files.shipped("double_circle.waypoints")
        n_items = len(mission_files.load_mission(path))
        mp.send(f"wp load {path}")
        mp.expect(r"MISSION_ACK: TYPE_MISSION: ACCEPTED")
        mp.send("wp list")  # downloaded back: home + the same items, as ArduPilot answers
        mp.expect(rf"Requesting {n_items} waypoints")
        # arm as an operator would: again while the vehicle says it is not ready yet
        deadline = time.monotonic() + ARM_TIMEOUT_S
        while True:
            mp.send("arm throttle")
            m = mp.expect(r"COMPONENT_ARM_DISARM: (\w+)")
            if m.group(1) == "ACCEPTED":
                break
            assert time.monotonic() < deadline, f"never armed: {mp.tail()}"
            mp.expect(r"PreArm|AP:", timeout_s=5)  # the vehicle's reason, then try again
        mp.send("mode AUTO")  # ArduCopter's AUTO = 3 for a helicopter
        mp.expect(r"DO_SET_MODE: ACCEPTED")
        mp.expect(rf"waypoint {n_items - 1}\b", timeout_s=240)  # MAVProxy's MISSION_CURRENT
        # the vehicle says so once (STATUSTEXT, as ArduPilot), then disarms: MAVProxy prints
        # DISARMED from the heartbeats. On a loaded machine MAVProxy, starved, lost the one
        # datagram (2 of 4 clean-clone CI runs: "waypoint 51 | ... | DISARMED", no text); the
        # landing is then read from what MAVProxy recorded (below)
        done = mp.expect(r"AP: mission complete, landed|DISARMED", timeout_s=120)
        assert not any("CRASH" in line for line in mp.lines), mp.tail()
        mp.send("exit")
    finally:
        mp.stop()
    if "AP:" not in done.group(0):
        from pymavlink import mavutil

        log = mavutil.mavlink_connection(str(tlog))
        landed = [m.landed_state for m in iter(lambda: log.recv_match(
            type="EXTENDED_SYS_STATE"), None) if m.get_srcSystem() == 1]
        assert landed and landed[-1] == 1, landed[-5:]  # MAV_LANDED_STATE_ON_GROUND
    # the flight MAVProxy recorded opens in the flight view with a live flight's entities
    from test_view import TELEMETRY_PATHS, read_paths

    from gcs_tools import view

    s = view.replay(tlog, tmp_path / "mav.rrd")
    assert s.vehicle == (1, 1) and s.mission_items == n_items and s.span_s > 60
    rows, texts, _ = read_paths(tmp_path / "mav.rrd")
    missing = [p for p in TELEMETRY_PATHS if p not in rows]
    assert not missing, missing
    # (the last seconds can still be in MAVProxy's log queue when it is stopped)
    # (the view names an ArduPilot vehicle's modes as pymavlink does: AUTO)
    assert "mode AUTO, armed" in texts["/events"] and "armed" in texts["/events"]


# -- MAVSDK ------------------------------------------------------------------------------------

def _square(side_m: float, alt_m: float) -> list[tuple[float, float]]:
    """Lat/lon of a square's corners from home, ending back over home."""
    pts = [(side_m, 0.0), (side_m, side_m), (0.0, side_m), (0.0, 0.0)]
    out = []
    for n, e in pts:
        lat, lon, _ = ned_to_geodetic((n, e, -alt_m), *HOME)
        out.append((lat, lon))
    return out


async def _mavsdk_flight(port: int, timeout_s: float) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.telemetry import LandedState

    async def first(gen, pred, what: str, within_s: float = timeout_s):
        async def run():
            async for v in gen:
                if pred(v):
                    return v
        try:
            return await asyncio.wait_for(run(), within_s)
        except TimeoutError:
            raise TimeoutError(f"MAVSDK: {what} not seen in {within_s:g} s") from None

    out: dict = {}
    alt = 12.0
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        drone = await sdk.first_autopilot(timeout_s=30.0)
        assert drone is not None, "MAVSDK found no autopilot"
        tel, act, mis = TelemetryAsync(drone), ActionAsync(drone), MissionAsync(drone)
        await first(tel.subscribe_health(), lambda h: h.is_armable and h.is_global_position_ok
                    and h.is_home_position_ok, "health: armable with a position and home",
                    ARM_TIMEOUT_S)
        NONE, LAND = MissionItem.VehicleAction.NONE, MissionItem.VehicleAction.LAND
        corners = _square(12.0, alt)
        plan = MissionPlan([
            MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=alt,
                        speed_m_s=2.0, is_fly_through=True,
                        vehicle_action=LAND if k == len(corners) - 1 else NONE)
            for k, (lat, lon) in enumerate(corners)])
        await mis.upload_mission(plan)
        back = await mis.download_mission()
        out["uploaded"] = [(i.latitude_deg, i.longitude_deg, i.relative_altitude_m)
                           for i in plan.mission_items]
        out["downloaded"] = [(i.latitude_deg, i.longitude_deg, i.relative_altitude_m)
                             for i in back.mission_items]
        in_air: list[bool] = []
        flight_modes: list[str] = []

        async def watch_in_air():
            async for v in tel.subscribe_in_air():
                in_air.append(v)

        async def watch_modes():  # MAVSDK's names, from its ArduPilot copter mapping
            async for fm in tel.subscribe_flight_mode():
                if not flight_modes or flight_modes[-1] != fm.name:
                    flight_modes.append(fm.name)

        watcher = asyncio.ensure_future(watch_in_air())
        mode_watcher = asyncio.ensure_future(watch_modes())
        try:
            await act.arm()
            await mis.start_mission()  # ArduPilot: DO_SET_MODE AUTO (3); no takeoff item
            p = await first(mis.subscribe_mission_progress(),
                            lambda p: p.total > 0 and p.current == p.total, "mission finished")
            out["progress"] = (p.current, p.total)
            out["finished"] = await mis.is_mission_finished()
            await first(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND,
                        "landed", 120.0)
            await first(tel.subscribe_armed(), lambda a: not a, "disarmed", 30.0)
        finally:
            watcher.cancel()
            mode_watcher.cancel()
        out["in_air"] = in_air
        out["flight_modes"] = flight_modes
    return out


def test_mavsdk_uploads_a_px4_style_mission_arms_starts_and_sees_it_finish(vehicle):
    pytest.importorskip("mavsdk.asyncio")
    port = _free_udp_port()
    _, ap = vehicle(port)
    out = asyncio.run(asyncio.wait_for(_mavsdk_flight(port, 180.0), 300.0))
    # the download is the upload (PX4-style: no home in front), to float32 precision
    assert len(out["downloaded"]) == len(out["uploaded"])
    for got, want in zip(out["downloaded"], out["uploaded"], strict=True):
        assert got == pytest.approx(want, abs=1e-6)
    assert out["progress"] == (4, 4) and out["finished"]
    assert True in out["in_air"]  # it took off by itself (no takeoff item, as PX4 does)
    # MAVSDK named the mode the mission flew in (ArduCopter's AUTO) from HEARTBEAT
    assert "MISSION" in out["flight_modes"] and "UNKNOWN" not in out["flight_modes"], \
        out["flight_modes"]
    assert not any("CRASH" in line for line in ap.lines)


# -- what those clients rely on, message by message ---------------------------------------------

def test_do_set_mode_px4_main_and_sub_mode_and_arducopter_numbers():
    assert decode_mode(4, 4) == "AUTO.MISSION"  # MAVSDK start_mission: param2 4, param3 4
    assert decode_mode(4, 3) == "AUTO.LOITER"  # MAVSDK hold
    assert decode_mode(4, 5) == "AUTO.RTL" and decode_mode(4, 6) == "AUTO.LAND"
    assert decode_mode(4, 2) == "AUTO.TAKEOFF"
    assert decode_mode(4, 0) == "GUIDED"  # ArduCopter GUIDED (param3 0, MAVProxy)
    assert decode_mode(4, math.nan) == "GUIDED"
    assert decode_mode(3) == "AUTO.MISSION" and decode_mode(3, 0) == "AUTO.MISSION"  # AUTO
    assert decode_mode(px4_custom_mode("AUTO.RTL")) == "AUTO.RTL"  # SET_MODE, whole


def _command_nan(s, command: int, *params: float) -> int:
    """COMMAND_LONG as MAVSDK sends it: the parameters it does not set are NaN."""
    p = list(params) + [math.nan] * (7 - len(params))
    return s.gcs.command_long(command, *p)


def test_unused_command_params_may_be_nan_and_sys_status_reports_prearm(stack):
    s = stack()
    assert _command_nan(s, mavlink.MAV_CMD_REQUEST_MESSAGE,
                        mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == mavlink.MAV_RESULT_ACCEPTED
    assert _command_nan(s, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                        mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 100_000) == \
        mavlink.MAV_RESULT_ACCEPTED
    prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    st = s.gcs.wait_message("SYS_STATUS", lambda m: m.onboard_control_sensors_health & prearm,
                            timeout_s=30, component=1)
    assert st.onboard_control_sensors_present & prearm
    assert _command_nan(s, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == \
        mavlink.MAV_RESULT_ACCEPTED
    # PX4's DO_SET_MODE: main mode AUTO, sub mode LOITER (param3)
    assert _command_nan(s, mavlink.MAV_CMD_DO_SET_MODE, 1.0, 4.0, 3.0) == \
        mavlink.MAV_RESULT_ACCEPTED
    s.gcs.wait_message("HEARTBEAT", lambda m: m.custom_mode == custom_mode("AUTO.LOITER"),
                       timeout_s=5, component=1)
    assert _command_nan(s, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0) == \
        mavlink.MAV_RESULT_ACCEPTED  # forced (param2), the rest NaN


def _px4_items(alt_m: float) -> list[MissionItem]:
    """A PX4-style mission as MAVSDK sends it: seq 0 is the first waypoint (relative frame),
    DO_CHANGE_SPEED with z NaN after it, a NAV_LAND with param1 NaN; no home, no takeoff."""
    frame = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    (a, b, c, d) = _square(10.0, alt_m)
    wp = mavlink.MAV_CMD_NAV_WAYPOINT

    def at(seq, cmd, ll, **kw):
        return MissionItem(seq, frame, cmd, x=round(ll[0] * 1e7), y=round(ll[1] * 1e7),
                           z=alt_m, param4=math.nan, **kw)

    return [at(0, wp, a, current=1),
            MissionItem(1, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED,
                        param1=1.0, param2=2.0, param3=-1.0, z=math.nan),
            at(2, wp, b), at(3, wp, c),
            at(4, mavlink.MAV_CMD_NAV_LAND, d, param1=math.nan)]


def test_px4_style_mission_numbering_implicit_takeoff_and_landing(stack):
    s = stack()
    items = _px4_items(8.0)
    s.gcs.mission.upload(items)
    back = s.gcs.mission.download()  # as uploaded: no home in front, NaNs unused stored as 0
    assert [(i.seq, i.command, i.x, i.y, i.z) for i in back[:1] + back[2:]] == \
        [(i.seq, i.command, i.x, i.y, i.z) for i in items[:1] + items[2:]]
    assert back[1].z == 0.0 and back[4].param1 == 0.0
    cur = s.gcs.wait_message("MISSION_CURRENT", timeout_s=10, component=1)
    assert cur.total == len(items) and cur.seq == 0
    s.gcs.action.arm()
    s.gcs.mission.start()  # on the ground, no takeoff item: it climbs first (PX4)
    s.gcs.wait_message("EXTENDED_SYS_STATE",
                       lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_TAKEOFF,
                       timeout_s=30, component=1)
    s.gcs.wait_message("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 7000, timeout_s=60,
                       component=1)
    s.gcs.wait_message("STATUSTEXT", lambda m: "mission complete, landed" in m.text,
                       timeout_s=180)
    reached = s.gcs.last("MISSION_ITEM_REACHED", component=1)
    assert reached.seq == len(items) - 1  # in the uploader's numbering (MAVSDK: finished)
    assert not any("CRASH" in t for _, _, _, t in s.gcs.statustexts)


def test_disarmed_on_the_ground_altitude_noise_is_not_a_lift_off(tmp_path):
    """Sitting disarmed, 0.5 m of altitude noise keeps "landed" (arming stays possible); armed,
    0.5 m held for 0.3 s is a lift-off; disarmed, a clear height (an airborne start) is one."""

    from autopilot import ap_params
    from autopilot.lib.params import ParamStore
    from autopilot.vehicle import Vehicle

    v = Vehicle(ParamStore(ap_params.TABLE, tmp_path / "ap.parm"), gcs_urls=(),
                mission_path=None)
    try:
        v._detect_landed(0.5, 0.0)
        assert v.landed
        v.armed = True
        v._detect_landed(0.5, 0.0)
        assert v.landed  # armed, one noisy sample above 0.3 m is not a lift-off ...
        for _ in range(20):  # ... 0.4 s of them is
            v._detect_landed(0.5, 0.0)
        assert not v.landed
        v.armed, v.landed = False, True
        v._detect_landed(5.0, 0.0)
        assert not v.landed
    finally:
        v.plant.close()


# -- the pure cores: mission server and guidance -------------------------------------------------

def _server(tmp_path):
    from autopilot.mission_protocol import MissionServer

    return MissionServer(mavlink.MAVLink(None, 1, 1), tmp_path / "m.waypoints", HOME)


def _upload(server, items) -> list:
    """Answer the server's requests as a GCS (255, 190) would; the replies to the last item."""
    mav = mavlink.MAVLink(None, 255, 190)

    def wire(msg):
        return mav.parse_char(msg.pack(mav))

    replies = server.handle(wire(mav.mission_count_encode(1, 1, len(items), 0)), "L", 0.0)
    while (reqs := [r for r, _ in replies if r.get_type() == "MISSION_REQUEST_INT"]):
        it = replace_seq(items[reqs[0].seq], reqs[0].seq)
        replies = server.handle(wire(it.to_msg(1, 1)), "L", 0.0)
    return [r for r, _ in replies]


def test_mission_server_px4_style_upload_keeps_its_numbering_on_the_wire(tmp_path):
    from autopilot.mission_protocol import home_item

    server = _server(tmp_path)
    items = _px4_items(8.0)
    replies = _upload(server, items)
    assert [r.type for r in replies if r.get_type() == "MISSION_ACK"] == [0]
    assert server.px4_style
    assert server.items[0] == home_item(*HOME) and len(server.items) == len(items) + 1
    assert [(i.seq, i.command) for i in server.items[1:]] == \
        [(i.seq + 1, i.command) for i in items]
    assert server.items[2].z == 0.0 and server.items[5].param1 == 0.0  # NaN, unused: 0
    assert server.to_wire(5) == 4 and server.from_wire(0) == 1
    mav = mavlink.MAVLink(None, 255, 190)
    (count, _), = server.handle(mav.parse_char(
        mav.mission_request_list_encode(1, 1, 0).pack(mav)), "L", 0.0)
    assert count.count == len(items)
    (first, _), = server.handle(mav.parse_char(
        mav.mission_request_int_encode(1, 1, 0, 0).pack(mav)), "L", 0.0)
    assert (first.seq, first.command, first.x) == (0, items[0].command, items[0].x)
    (cur, _), = server.handle(mav.parse_char(
        mav.mission_set_current_encode(1, 1, 0).pack(mav)), "L", 0.0)
    assert cur.seq == 0 and server.current == 1  # wire 0 = the first real item
    # an ArduPilot-style upload afterwards is ArduPilot-style again
    replies = _upload(server, [home_item(*HOME), *items[:1]])
    assert not server.px4_style and len(server.items) == 2


def test_mission_server_nan_in_a_used_field_is_still_refused(tmp_path):
    from dataclasses import replace

    server = _server(tmp_path)
    items = _px4_items(8.0)
    items[2] = replace(items[2], z=math.nan)  # a waypoint's altitude
    replies = _upload(server, items)
    assert [r.type for r in replies if r.get_type() == "MISSION_ACK"] == \
        [mavlink.MAV_MISSION_INVALID_PARAM7]
    assert len(server.items) == 1


def test_guidance_implicit_takeoff_climbs_first_then_flies_the_waypoint(tmp_path):
    import numpy as np

    from autopilot.guidance import Guidance

    server = _server(tmp_path)
    _upload(server, _px4_items(6.0))  # no takeoff item
    g = Guidance(server.mission)
    zero = np.zeros(3)
    g.update(0.0, zero, zero, zero, True)
    assert not g.start()[0]  # ArduPilot's rule stays the default
    assert g.start(auto_takeoff=True) == (True, "")
    sp, st = g.update(0.1, zero, zero, zero, True)
    assert st.phase == "takeoff" and st.vel_cmd_ned_mps[2] < 0.0  # climbing
    assert np.allclose(st.vel_cmd_ned_mps[:2], 0.0)  # straight up, where it is
    at_alt = np.array([0.0, 0.0, -6.0])
    sp, st = g.update(20.0, at_alt, zero, zero, False)
    assert st.phase == "waypoint" and st.seq == 1 and not st.reached
    assert np.linalg.norm(st.vel_cmd_ned_mps[:2]) > 0.0  # off towards the first waypoint


def replace_seq(item, seq):
    from dataclasses import replace

    return replace(item, seq=seq)
