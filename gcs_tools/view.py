"""A MAVLink telemetry log (.tlog) replayed into the flight view: ``heli-gcs view FILE.tlog``.

A .tlog is what MAVProxy, QGroundControl and ``heli-gcs record`` write: each record a 64-bit
big-endian timestamp (microseconds) and one MAVLink frame, read here with pymavlink's own
``mavlogfile``. The replay logs what the telemetry carries onto the entity paths a live flight
uses (autopilot.lib.rerun_log), with the same layout, so a flight recorded by any ground station
opens in the same view:

    ATTITUDE + LOCAL_POSITION_NED     /world/estimate/vehicle, /world/estimate/path,
      (or GLOBAL_POSITION_INT)        /timeseries/u v w (body, ft/s) and r (rad/s)
    SIM_STATE (the simulator's truth: /world/truth/vehicle, /world/truth/path,
      this project's plant, ArduPilot /timeseries/u v w r _truth
      SITL)
    HOME_POSITION                     /world/home
    MISSION_ITEM_INT (an upload or    /world/mission (waypoints and path), and the 3-D eye
      a download in the log)          framing it
    NAMED_VALUE_FLOAT  <KEY>_EST/_SD  /estimates/<name>, _hi, _lo (+-2 sigma)
                       WIND_*_EST     /wind/north east down
                       EKF_NIS        /ekf/nis
    STATUSTEXT, HEARTBEAT (mode)      /events

The timeline is ``sim_time`` from the messages' time_boot_ms (the vehicle's clock: for this
project's vehicle, simulation time), so a replay lines up with the live recording of the same
flight. The vehicle is the first system whose HEARTBEAT is not a ground station's; other systems'
messages are left out (mission items sent to it are kept, and SIM_STATE from any component of
its system).

Bad input: a file that is not a tlog (no MAVLink frame in it) is refused with :class:`TlogError`
and nothing is written; a tlog whose last record is cut short (a ground station killed while
writing) is replayed up to its last whole message, and the summary says so.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.ap_params import THETA_KEYS
from autopilot.lib import rerun_log
from autopilot.lib.frames import body_to_ned
from autopilot.lib.geodesy import geodetic_to_ned
from autopilot.lib.mavlink import modes
from autopilot.lib.units import M_TO_FT
from autopilot.mission import Mission, MissionItem
from autopilot.mission_protocol import home_item, looks_like_home
from gcs_tools.plant_link import sim_state_geodetic

PARAM_OF_KEY = {key: name for name, key in THETA_KEYS.items()}
WIND_KEYS = {"WIND_N_EST": "north", "WIND_E_EST": "east", "WIND_D_EST": "down"}
NOT_A_VEHICLE = (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)


class TlogError(ValueError):
    """The file cannot be replayed (missing, or not a MAVLink telemetry log)."""


@dataclass
class ReplaySummary:
    messages: int  # MAVLink messages read
    vehicle: tuple[int, int] | None  # (system id, component id) replayed
    span_s: float  # of the vehicle's clock, first to last message
    truncated: bool  # the last record was cut short
    mission_items: int
    out: Path

    def text(self) -> str:
        who = (f"system {self.vehicle[0]} component {self.vehicle[1]}" if self.vehicle
               else "no vehicle heartbeat")
        cut = "; the last record is cut short (replayed up to it)" if self.truncated else ""
        return (f"{self.messages} messages, {who}, {self.span_s:.1f} s of flight, "
                f"{self.mission_items} mission items{cut} -> {self.out}")


def read_tlog(path: str | Path) -> tuple[Iterator, mavutil.mavlogfile]:
    """The messages of a tlog (pymavlink's reader, robust parsing: bad bytes are skipped) and
    the reader. TlogError when the file is missing or holds no MAVLink frame at all."""
    path = Path(path)
    if not path.is_file():
        raise TlogError(f"{path}: no such file")
    with path.open("rb") as f:
        head = f.read(8 + 280)  # the first record: a timestamp and at most one whole frame
    if walk_records(head)[0] == 0 and not walk_records(head)[1]:
        raise TlogError(f"{path}: not a MAVLink telemetry log (it does not begin with a "
                        "timestamped MAVLink frame)")
    log = mavutil.mavlogfile(str(path), robust_parsing=True)

    def messages() -> Iterator:
        while True:
            m = log.recv_msg()
            if m is None:
                return
            if m.get_type() != "BAD_DATA":
                yield m

    it = messages()
    try:
        first = next(it)
    except StopIteration:
        log.close()
        raise TlogError(f"{path}: not a MAVLink telemetry log (no MAVLink message in it)") \
            from None

    def chained() -> Iterator:
        yield first
        yield from it

    return chained(), log


def vehicle_of(m) -> tuple[int, int] | None:
    """(system, component) of a vehicle's HEARTBEAT (not a ground station's, not an onboard
    computer's, not an invalid autopilot's), else None."""
    if m.get_type() != "HEARTBEAT" or m.type in NOT_A_VEHICLE \
            or m.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
        return None
    return (m.get_srcSystem(), m.get_srcComponent())


class _Replay:
    """The state of one replay: what the vehicle last said, and the mission being assembled."""

    def __init__(self, flog: rerun_log.FlightLog) -> None:
        self.flog = flog
        self.vehicle: tuple[int, int] | None = None
        self.t_s = 0.0
        self.t_first: float | None = None
        self.euler = np.zeros(3)
        self.rates = np.zeros(3)
        self.home: tuple[float, float, float] | None = None
        self.local_seen = False
        self.est: dict[str, float] = {}
        self.mission_count: int | None = None
        self.items: dict[int, MissionItem] = {}
        self.mission_items = 0

    # -- which messages are the vehicle's --------------------------------------------------
    def _is_vehicle(self, m) -> bool:
        return (m.get_srcSystem(), m.get_srcComponent()) == self.vehicle

    def _clock(self, m) -> None:
        t = getattr(m, "time_boot_ms", None)
        if t is not None:
            self.t_s = t * 1e-3
            if self.t_first is None:
                self.t_first = self.t_s

    # -- one message -----------------------------------------------------------------------
    def message(self, m) -> None:
        kind = m.get_type()
        if kind in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM"):
            self._mission(m)  # either direction: an upload to the vehicle, or a download
            return
        if kind == "SIM_STATE":  # the simulator's truth: the plant's component, or ArduPilot's
            if self.vehicle is not None and m.get_srcSystem() == self.vehicle[0]:
                self._on_sim_state(m)
            return
        if not self._is_vehicle(m):
            return
        self._clock(m)
        handler = getattr(self, f"_on_{kind.lower()}", None)
        if handler is not None:
            handler(m)

    def _on_heartbeat(self, m) -> None:
        if m.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            name = mavutil.mode_string_v10(m)
        else:
            name = modes.decode(m.custom_mode)
        self.flog.flight_mode(name, bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED))

    def _on_attitude(self, m) -> None:
        self.euler = np.array([m.roll, m.pitch, m.yaw])
        self.rates = np.array([m.rollspeed, m.pitchspeed, m.yawspeed])

    def _pose(self, pos_ned_m, vel_ned_mps) -> None:
        vb = body_to_ned(*self.euler).T @ np.asarray(vel_ned_mps, dtype=float) * M_TO_FT
        self.flog.pose("estimate", self.t_s, pos_ned_m, self.euler)
        self.flog.scalars("velocities", [f"/timeseries/{a}" for a in rerun_log.AXES],
                          self.t_s, [vb[0], vb[1], vb[2], self.rates[2]])

    def _on_sim_state(self, m) -> None:
        if self.home is None:
            return
        euler = (m.roll, m.pitch, m.yaw)
        pos = geodetic_to_ned(*sim_state_geodetic(m), *self.home)
        vb = body_to_ned(*euler).T @ np.array([m.vn, m.ve, m.vd]) * M_TO_FT
        self.flog.pose("truth", self.t_s, pos, euler, color=rerun_log.TRUTH_COLOR)
        self.flog.scalars("truth", [f"/timeseries/{a}_truth" for a in rerun_log.AXES],
                          self.t_s, [vb[0], vb[1], vb[2], m.zgyro])

    def _on_local_position_ned(self, m) -> None:
        self.local_seen = True
        self._pose((m.x, m.y, m.z), (m.vx, m.vy, m.vz))

    def _on_global_position_int(self, m) -> None:
        if self.local_seen:
            return
        if self.home is None:  # no HOME_POSITION yet: the first fix is home, as PX4 takes it
            self._set_home(m.lat * 1e-7, m.lon * 1e-7, (m.alt - m.relative_alt) * 1e-3)
        assert self.home is not None
        pos = geodetic_to_ned(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, *self.home)
        self._pose(pos, (m.vx * 0.01, m.vy * 0.01, m.vz * 0.01))

    def _set_home(self, lat: float, lon: float, alt: float) -> None:
        self.home = (lat, lon, alt)
        self.flog.home(lat, lon, alt)
        self._try_mission()

    def _on_home_position(self, m) -> None:
        if self.home is None:
            self._set_home(m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)

    def _on_named_value_float(self, m) -> None:
        name = m.name if isinstance(m.name, str) else m.name.decode(errors="replace")
        name = name.rstrip("\x00")
        v = float(m.value)
        if name == "EKF_NIS":
            if v >= 0:
                self.flog.scalars("nis", ["/ekf/nis"], self.t_s, [v])
        elif name in WIND_KEYS:
            self.flog.scalars(name, [f"/wind/{WIND_KEYS[name]}"], self.t_s, [v])
        elif name.endswith(("_EST", "_SD")):
            key, _, what = name.rpartition("_")
            param = PARAM_OF_KEY.get(key)
            if param is None:
                return
            self.est[f"{param}_{what}"] = v
            if what == "SD" and f"{param}_EST" in self.est:
                mean = self.est[f"{param}_EST"]
                self.flog.scalars(f"est-{param}", [f"/estimates/{param}{s}" for s in
                                                   ("", "_hi", "_lo")], self.t_s,
                                  [mean, mean + 2 * v, mean - 2 * v])

    def _on_statustext(self, m) -> None:
        text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
        self.flog.event(text.rstrip("\x00"), m.severity, self.t_s)

    # -- the mission -----------------------------------------------------------------------
    def _mission(self, m) -> None:
        if getattr(m, "mission_type", mavlink.MAV_MISSION_TYPE_MISSION) != \
                mavlink.MAV_MISSION_TYPE_MISSION:
            return
        if m.get_type() == "MISSION_COUNT":
            self.mission_count, self.items = int(m.count), {}
            return
        item = MissionItem.from_msg(m)
        self.items[item.seq] = item
        self._try_mission()

    def _try_mission(self) -> None:
        n = self.mission_count
        if n is None or n == 0 or self.home is None or sorted(self.items) != list(range(n)):
            return
        items = [self.items[i] for i in range(n)]
        if not looks_like_home(items[0]):  # PX4-style: the vehicle's home goes in front
            items = [home_item(*self.home)] + [replace(it, seq=it.seq + 1) for it in items]
        try:
            mission = Mission.from_items(items, *self.home)
        except ValueError:
            return  # a mission the vehicle would have refused: nothing to draw
        self.mission_items = n
        self.mission_count = None
        self.flog.mission(mission)


def replay(tlog: str | Path, out: str | Path) -> ReplaySummary:
    """Replay ``tlog`` into the recording ``out`` (.rrd). TlogError when it cannot be read; then
    nothing is written."""
    msgs, log = read_tlog(tlog)
    vehicle = next((v for v in map(vehicle_of, msgs) if v is not None), None)
    log.close()
    msgs, log = read_tlog(tlog)  # again from the start, now that the vehicle is known
    out = Path(out)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.part")
    flog = rerun_log.FlightLog(rerun_log.RerunMode("save", str(tmp)), role="autopilot",
                               log=lambda s: None)
    if not flog.enabled:
        log.close()
        raise TlogError(f"cannot write {out}: rerun could not open it")
    r = _Replay(flog)
    r.vehicle = vehicle
    n = 0
    try:
        for m in msgs:
            n += 1
            r.message(m)
        truncated = walk_records(Path(tlog).read_bytes())[1]
    finally:
        log.close()
        flog.close(timeout_s=30.0)
    os.replace(tmp, out)
    span = 0.0 if r.t_first is None else max(0.0, r.t_s - r.t_first)
    return ReplaySummary(n, r.vehicle, span, truncated, r.mission_items, out)


def walk_records(data: bytes) -> tuple[int, bool]:
    """(whole records from the start, whether the walk stopped inside a cut-short last record)
    by the frames' headers: a record is 8 bytes of timestamp and a frame, MAVLink 1 (0xFE,
    length: 6 + length + 2 bytes) or MAVLink 2 (0xFD, length, flags: 10 + length + 2, + 13
    signed). The walk stops at the first byte that does not start a frame (the reader skips
    such bytes; a file is judged a tlog by its first record)."""
    i, n, count = 0, len(data), 0
    while i + 8 < n:
        j = i + 8
        magic = data[j]
        if magic == 0xFE and j + 1 < n:
            size = 8 + data[j + 1]
        elif magic == 0xFD and j + 2 < n:
            size = 12 + data[j + 1] + (13 if data[j + 2] & 1 else 0)
        else:
            return count, False
        if j + size > n:
            return count, True
        i = j + size
        count += 1
    return count, 0 < n - i
