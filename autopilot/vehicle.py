"""The autopilot process: the flight core, guidance and mission behind MAVLink links.

The thin I/O wrapper around the pure cores (FlightCore, Guidance, MissionServer, ParamProtocol):
it owns the sockets, the clocks, the files; the cores get data and return data.

Links (ARCHITECTURE.md):

- GCS/API endpoints, pymavlink-style URLs: ``udpout:HOST:PORT`` (we send to a ground station
  listening there, the default 127.0.0.1:14550 and :14540, and answer from the same socket) or
  ``udpin:HOST:PORT`` (we listen; we answer the last sender). Several at once.
- The plant at HOST:PORT (default 127.0.0.1:4560): we are its peer.

Routing, as a MAVLink router does: what a GCS addresses to the plant's component (or to every
component) goes to the plant, unchanged; everything the plant sends but its measurements goes
to every GCS link.

Clock. Lockstep: the plant is the clock; each measurement at t runs one cycle, whose command
holds until t + 1/CTRL_RATE_HZ (HIL_ACTUATOR_CONTROLS.time_usec, lockstep flag). A lost reply is
recovered by re-sending the same command. Real time: the loop runs at CTRL_RATE_HZ against the
monotonic clock, uses the latest measurement and counts deadline overruns.
Telemetry rates are in simulation time; link liveness (heartbeats, failsafe timeouts) in wall time.

Modes, HEARTBEAT.custom_mode in PX4's encoding (main_mode << 16 | sub_mode << 24), which MAVSDK
uses for a generic autopilot; DO_SET_MODE also accepts ArduCopter's mode numbers (MAVProxy, which
maps a helicopter's modes with ArduCopter's table): AUTO 3, LOITER 5, RTL 6, LAND 9, POSHOLD 16.
DO_SET_MODE as PX4 reads it -- param2 = main mode, param3 = sub mode, which MAVSDK sends for any
non-ArduPilot autopilot (start_mission is AUTO/MISSION = 4/4) -- is recognised by a non-zero
param3 with main mode AUTO; param3 = 0 keeps ArduCopter's numbers (pymavlink's set_mode_apm,
MAVProxy), so PX4's main-only modes (POSCTL = 3 would read as ArduCopter AUTO) are not offered.

Interoperability with MAVSDK, as PX4 behaves (ArduPilot-style clients are unaffected):
a mission without a takeoff item started on the ground climbs to its first waypoint's altitude
first; PX4-style missions (no home at seq 0) keep their own numbering on the wire
(:mod:`autopilot.mission_protocol`); SYS_STATUS carries MAV_SYS_STATUS_PREARM_CHECK (healthy
when arming is allowed, as ArduPilot reports it; MAVSDK's health.is_armable reads it); command
parameters a command does not use may be NaN (MAVSDK sends them so) and are ignored.
"""

from __future__ import annotations

import math
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import ap_params
from autopilot.core import CoreConfig, FlightCore
from autopilot.fault_monitor import NisMonitor
from autopilot.guidance import Guidance, GuidanceConfig
from autopilot.lib import model
from autopilot.lib.frames import body_to_ned, euler_from_quaternion
from autopilot.lib.geodesy import deg_to_e7, e7_to_deg, geodetic_to_ned, lat_lon_e7, ned_to_geodetic
from autopilot.lib.mavlink import modes
from autopilot.lib.mavlink.params import PARAM_CAPABILITIES, ParamProtocol
from autopilot.lib.mavlink.plant_link import APPLIED_FLAG, LOCKSTEP_FLAG, PLANT_COMPID
from autopilot.lib.mavlink.signing import Signing
from autopilot.lib.mavlink.statustext import split_statustext
from autopilot.lib.mavlink.udp import Address, MavUdp
from autopilot.lib.params import ParamStore
from autopilot.lib.rerun_log import FlightLog
from autopilot.messages import Measurement, Setpoint
from autopilot.mission import Mission, MissionItem
from autopilot.nav_check import SUSPECTS

COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1
HOME_DEFAULT = (28.0587, -82.4139, 10.0)
LOCKSTEP_RESEND_S = 0.25
# A plant already this far into its simulation and this high when the autopilot starts is a
# restart in the air (a fresh plant with an airborne initial condition starts at t = 0)
IN_AIR_RESTART_MIN_US = 1_000_000
IN_AIR_RESTART_ALT_M = 1.0
MAX_PLANT_TIME_US = 2**53  # simulation time beyond this (285 years) is garbage
MAX_PLANT_JUMP_US = 60_000_000  # a measurement this far past the last one is garbage

@dataclass
class GcsLink:
    link: MavUdp
    dest: Address | None  # None: udpin, answer the last sender
    name: str
    last_heartbeat: float = -math.inf  # wall clock of the last GCS heartbeat


def parse_url(url: str) -> tuple[str, Address]:
    kind, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if kind not in ("udpout", "udpin", "udp") or not port.isdigit():
        raise ValueError(f"link {url!r}: expected udpout:HOST:PORT or udpin:HOST:PORT")
    return ("udpin" if kind in ("udpin", "udp") else "udpout"), (host or "127.0.0.1", int(port))


class Vehicle:
    def __init__(
        self,
        store: ParamStore,
        plant: Address = ("127.0.0.1", 4560),
        gcs_urls: tuple[str, ...] = ("udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540"),
        lockstep: bool = True,
        mission_path: Path | None = None,
        home: tuple[float, float, float] = HOME_DEFAULT,
        log: Callable[[str], None] | None = None,
        rerun: FlightLog | None = None,
        signing: Signing | None = None,
    ) -> None:
        self.store = store
        self.log = log or (lambda s: print(s, file=sys.stderr, flush=True))
        self.rerun = rerun or FlightLog()  # the flight view (lib.rerun_log); off by default
        self.rerun.home(*home)
        self.lockstep = lockstep
        self.sysid = int(store["MAV_SYS_ID"])
        self.rate_hz = int(store["CTRL_RATE_HZ"])
        self.dt_us = int(round(1e6 / self.rate_hz))
        self.home = home
        self.plant_addr = plant
        # only the plant may speak on the plant link (a forged state could fake a restart)
        self._plant_peer = (socket.gethostbyname(plant[0]), int(plant[1]))
        self.foreign_plant_msgs = 0
        local = "127.0.0.1" if self._plant_peer[0].startswith("127.") else "0.0.0.0"
        self.plant = MavUdp((local, 0), self.sysid, COMPID)
        self.mav = self.plant.mav
        self.gcs: list[GcsLink] = []
        for url in gcs_urls:
            kind, addr = parse_url(url)
            if kind == "udpin":
                self.gcs.append(GcsLink(MavUdp(addr, self.sysid, COMPID), None, url))
            else:
                self.gcs.append(GcsLink(MavUdp(None, self.sysid, COMPID), addr, url))
        for g in self.gcs:  # one sequence counter for everything we originate
            g.link.mav = self.mav
        # MAVLink 2 signing on the GCS links: everything we send is signed, what arrives
        # unsigned or wrongly signed is dropped unless allowed (lib.mavlink.signing); the
        # refusals are counted (NAMED_VALUE_INT SIGN_REJ at 1 Hz, STATUSTEXT, exit summary)
        self.signing = signing
        if signing is not None:
            signing.attach(self.mav)
            for g in self.gcs:
                g.link.signing = signing
        self.params = ParamProtocol(store, self.mav, self.sysid, COMPID)
        from autopilot.mission_protocol import MissionServer

        # a missing upload item re-requested every 0.5 s, the upload given up after 8 s
        # without one (ArduPilot: 1 s and 8 s; PX4: 0.25 s and 5 s): survives 20 % loss
        self.missions = MissionServer(self.mav, mission_path, home, timeout_s=0.5, retries=16)
        self.missions.on_change = self._on_mission_change
        self.missions.on_set_current = self._on_set_current
        for w in getattr(self.missions, "load_warnings", []):
            self.log(f"heli-autopilot: mission file: {w}")
        for w in getattr(store, "load_warnings", []):
            self.log(f"heli-autopilot: parameter file: {w}")
        self._build_core()
        store.subscribe(self._on_param)
        self.armed = False
        self.mode = "AUTO.LOITER"
        self.landed = True
        self.landed_state = mavlink.MAV_LANDED_STATE_ON_GROUND
        self.meas: Measurement | None = None
        self.vel_ned = np.zeros(3)
        self.t_us: int | None = None  # simulation time of the last measurement
        self.last_plant_rx = -math.inf
        self.plant_lost = False
        self.u = np.zeros(4)
        self.pending_target_us: int | None = None
        self.last_send_wall = -math.inf
        self.overruns = 0
        self.rejected_states = 0  # HIL_STATE_QUATERNION with an impossible time (_on_state)
        self.cycles = 0
        self._stop = False
        self._next_hb = 0.0
        self._stream_next: dict[str, int] = {}
        self._landed_for = 0.0
        self._gcs_failsafe = False
        self._ekf_bad_since: float | None = None
        self._above_for = 0.0  # land detector: time above the lift-off height while landed
        self._applied: list[tuple[float, np.ndarray]] = []  # real time: the plant's echoes
        self._nav = None  # the last NavHealth (sensor consistency)
        self._status = None
        self._last_est = None
        self._intervals: dict[str, int] = {}  # SET_MESSAGE_INTERVAL overrides, us (-1 = off)
        self._next_cycle_us: int | None = None  # real time: simulation time of the next cycle
        self._handover_reported = False

    # -- building --------------------------------------------------------------------------
    def _core_config(self) -> CoreConfig:
        st = self.store
        names = tuple(n for n, k in ap_params.THETA_KEYS.items() if st[f"EST_{k}_EN"])
        return CoreConfig(
            controller=ap_params.CTRL_TYPES[int(st["CTRL_TYPE"])],
            rate_hz=self.rate_hz, theta_names=names, hp=int(st["MPC_HP"]),
            q_weights=tuple(st[f"MPC_Q_{c}"] for c in "UVWR"),
            r_weights=tuple(st[f"MPC_R_{c}"] for c in ("LAT", "LON", "PED", "COL")),
            max_iter=int(st["MPC_MAX_ITER"]),
            time_limit_s=(st["MPC_TLIM_MS"] * 1e-3) if st["MPC_TLIM_MS"] > 0 else 1e10,
            fault_k_sigma=st["EST_FLT_K"], fault_hold_s=st["EST_FLT_T"],
            inflate_on_fault=st["EST_INFLATE"], probe=bool(st["EST_PROBE_EN"]),
            probe_amp=st["EST_PROBE_AMP"],
            q_theta={n: st[f"EST_{ap_params.THETA_KEYS[n]}_Q"] for n in names},
        )

    def _nominal(self):
        st = self.store
        p = model.load("hover")
        return p.replace(**{n: st[f"MDL_{k}"] for n, k in ap_params.THETA_KEYS.items()})

    def _guidance_config(self) -> GuidanceConfig:
        st = self.store
        return GuidanceConfig(
            cruise_speed_mps=st["WPNAV_SPEED"], climb_speed_mps=st["WPNAV_SPEED_UP"],
            descent_speed_mps=st["WPNAV_SPEED_DN"], accept_radius_m=st["WPNAV_RADIUS"],
            accel_mps2=st["WPNAV_ACCEL"], land_speed_mps=st["WPNAV_LAND_SPD"],
            rtl_alt_m=st["WPNAV_RTL_ALT"],
        )

    def _build_core(self) -> None:
        self.core = FlightCore(self._nominal(), self._core_config())
        self.nis_monitor = NisMonitor(dof=8, window_s=self.store["FS_EKF_TIME"])
        self.guidance = Guidance(None, self._guidance_config())
        self._mission_loaded = False

    def _on_param(self, name: str, value) -> None:
        cfg = self.core.config
        st = self.store
        if name.startswith("MPC_"):
            if name == "MPC_HP":
                cfg.hp = int(value)
                self.core.mpc.retune(hp=int(value))
            elif name.startswith("MPC_Q_"):
                cfg.q_weights = tuple(st[f"MPC_Q_{c}"] for c in "UVWR")
                self.core.mpc.retune(q_weights=cfg.q_weights)
            elif name.startswith("MPC_R_"):
                cfg.r_weights = tuple(st[f"MPC_R_{c}"] for c in ("LAT", "LON", "PED", "COL"))
                self.core.mpc.retune(r_weights=cfg.r_weights)
            elif name == "MPC_MAX_ITER":
                self.core.mpc.retune(max_iter=int(value))
            elif name == "MPC_TLIM_MS":
                self.core.mpc.retune(time_limit_s=value * 1e-3 if value > 0 else 1e10)
        elif name.startswith("EST_") and name.endswith("_Q"):
            pname = next(n for n, k in ap_params.THETA_KEYS.items() if f"EST_{k}_Q" == name)
            if pname in cfg.theta_names:
                self.core.ekf.set_theta_noise({pname: float(value)})
        elif name == "EST_PROBE_EN":
            cfg.probe = bool(value)
        elif name == "EST_PROBE_AMP":
            cfg.probe_amp = float(value)
        elif name == "EST_FLT_K":
            self.core.monitor.k_sigma = float(value)
        elif name == "EST_FLT_T":
            self.core.monitor.hold_s = float(value)
        elif name == "EST_INFLATE":
            cfg.inflate_on_fault = float(value)
        elif name == "CTRL_TYPE":
            cfg.controller = ap_params.CTRL_TYPES[int(value)]
            self.statustext(f"controller: {cfg.controller}", mavlink.MAV_SEVERITY_NOTICE)
        elif name.startswith("WPNAV_"):
            self.guidance.config = self._guidance_config()
        elif name == "FS_EKF_TIME":
            self.nis_monitor = NisMonitor(dof=8, window_s=float(value))

    # -- sending ---------------------------------------------------------------------------
    def to_gcs(self, msg) -> None:
        for g in self.gcs:
            dest = g.dest or g.link.last_peer
            if dest is not None:
                g.link.send(msg, dest)

    def to_gcs_raw(self, buf: bytes) -> None:
        for g in self.gcs:
            dest = g.dest or g.link.last_peer
            if dest is not None:
                g.link.send_raw(buf, dest)

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        self.log(f"heli-autopilot: {text}")
        self.rerun.event(text, severity)
        for chunk in split_statustext(text):
            self.to_gcs(self.mav.statustext_encode(severity, chunk.encode()))

    @property
    def time_boot_ms(self) -> int:
        return 0 if self.t_us is None else (self.t_us // 1000) % 2**32

    def heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode.startswith("AUTO"):
            base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.plant_lost or self.core.handed_over:
            status = mavlink.MAV_STATE_CRITICAL
        elif self.armed:
            status = mavlink.MAV_STATE_ACTIVE
        else:
            status = mavlink.MAV_STATE_STANDBY
        self.to_gcs(self.mav.heartbeat_encode(mavlink.MAV_TYPE_HELICOPTER,
                                              mavlink.MAV_AUTOPILOT_GENERIC, base,
                                              modes.encode(self.mode), status))

    def autopilot_version(self):
        caps = (PARAM_CAPABILITIES | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
        return self.mav.autopilot_version_encode(caps, 1 << 24, 0, 0, 0, [0] * 8, [0] * 8,
                                                 [0] * 8, 0, 0, 0, [0] * 18)

    # -- telemetry -------------------------------------------------------------------------
    STREAMS = {  # name -> rate parameter
        "ATTITUDE": "MAV_RATE_ATT",
        "LOCAL_POSITION_NED": "MAV_RATE_POS",
        "GLOBAL_POSITION_INT": "MAV_RATE_POS",
        "ESTIMATES": "MAV_RATE_EST",
        "SYS_STATUS": "MAV_RATE_EXTRA",
        "EXTENDED_SYS_STATE": "MAV_RATE_EXTRA",
        "MISSION_CURRENT": "MAV_RATE_EXTRA",
        "NAV_CONTROLLER_OUTPUT": "MAV_RATE_EXTRA",
        "HOME_POSITION": "MAV_RATE_EXTRA",
        "SYSTEM_TIME": "MAV_RATE_EXTRA",
    }
    MSG_IDS = {
        mavlink.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT",
        mavlink.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS",
        mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: "EXTENDED_SYS_STATE",
        mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: "MISSION_CURRENT",
        mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: "NAV_CONTROLLER_OUTPUT",
        mavlink.MAVLINK_MSG_ID_HOME_POSITION: "HOME_POSITION",
        mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: "SYSTEM_TIME",
        mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: "ESTIMATES",
    }

    def _interval_us(self, stream: str) -> int | None:
        override = self._intervals.get(stream)
        if override is not None:
            return override if override > 0 else None
        hz = float(self.store[self.STREAMS[stream]])
        return None if hz <= 0 else int(1e6 / hz)

    def _telemetry(self) -> None:
        if self.t_us is None:
            return
        for stream in self.STREAMS:
            iv = self._interval_us(stream)
            if iv is None:
                continue
            due = self._stream_next.get(stream, 0)
            if self.t_us >= due:
                self._stream_next[stream] = (self.t_us // iv + 1) * iv
                self._send_stream(stream)

    def _send_stream(self, stream: str) -> None:
        m = self.meas
        if m is None:
            return
        mav = self.mav
        ms = self.time_boot_ms
        if stream == "ATTITUDE":
            self.to_gcs(mav.attitude_encode(ms, *m.euler_rad, *m.rates_radps))
        elif stream == "LOCAL_POSITION_NED":
            self.to_gcs(mav.local_position_ned_encode(ms, *m.pos_ned_m, *self.vel_ned))
        elif stream == "GLOBAL_POSITION_INT":
            lat, lon, alt = ned_to_geodetic(m.pos_ned_m, *self.home)
            hdg = int(round(math.degrees(m.euler_rad[2]) % 360 * 100)) % 36000
            self.to_gcs(mav.global_position_int_encode(
                ms, *lat_lon_e7(lat, lon), int(round(alt * 1000)),
                int(round(-m.pos_ned_m[2] * 1000)), *(int(round(v * 100)) for v in self.vel_ned),
                hdg))
        elif stream == "HOME_POSITION":
            lat, lon, alt = self.home
            self.to_gcs(mav.home_position_encode(*lat_lon_e7(lat, lon),
                                                 int(alt * 1000), 0, 0, 0, [1, 0, 0, 0],
                                                 0, 0, 0))
        elif stream == "SYS_STATUS":
            sensors = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
                       | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_AHRS)
            health = sensors
            if self.plant_lost:
                health = 0
            elif self._ekf_bad_since is not None or (self._nav is not None
                                                     and self._nav.inconsistent):
                health &= ~mavlink.MAV_SYS_STATUS_AHRS
            # ArduPilot's pre-arm bit: present and enabled always, healthy when arming would be
            # allowed now (MAVSDK's health.is_armable and QGC's "ready to arm" read it)
            prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            if self.armed or not self.prearm():
                health |= prearm
            sensors |= prearm
            # datagrams dropped on every link (garbage, bad CRC, unknown id, truncated):
            # errors_comm counts them, drop_rate_comm is their share of all received in c%
            links = [g.link.stats for g in self.gcs] + [self.plant.stats]
            drops, rx = sum(k.dropped for k in links), sum(k.rx_datagrams for k in links)
            rate = min(10000, drops * 10000 // rx) if rx else 0
            self.to_gcs(mav.sys_status_encode(sensors, sensors, health, 0, 0, -1, -1,
                                              rate, min(65535, drops), 0, 0, 0, 0))
        elif stream == "EXTENDED_SYS_STATE":
            self.to_gcs(mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED,
                                                      self.landed_state))
        elif stream == "MISSION_CURRENT":
            self._send_mission_current()
        elif stream == "NAV_CONTROLLER_OUTPUT" and self._status is not None:
            s = self._status
            tgt = s.target_ned_m - m.pos_ned_m
            bearing = int(round(math.degrees(math.atan2(tgt[1], tgt[0]))))
            self.to_gcs(mav.nav_controller_output_encode(
                math.degrees(m.euler_rad[0]), math.degrees(m.euler_rad[1]), bearing, bearing,
                min(65535, int(round(s.wp_dist_m))), float(tgt[2]), 0.0, float(s.xtrack_m)))
        elif stream == "SYSTEM_TIME":
            self.to_gcs(mav.system_time_encode(int(time.time() * 1e6), ms))
        elif stream == "ESTIMATES":
            est = self._last_est
            if est is None:
                return
            for n, v, sd in zip(est.theta_names, est.theta, est.theta_std, strict=True):
                key = ap_params.THETA_KEYS[n]
                self.to_gcs(mav.named_value_float_encode(ms, f"{key}_EST".encode(), float(v)))
                self.to_gcs(mav.named_value_float_encode(ms, f"{key}_SD".encode(), float(sd)))
            nis = est.nis if math.isfinite(est.nis) else -1.0
            self.to_gcs(mav.named_value_float_encode(ms, b"EKF_NIS", float(nis)))
            nav = self._nav
            if nav is not None:
                mean = nav.mean_nis if math.isfinite(nav.mean_nis) else -1.0
                self.to_gcs(mav.named_value_float_encode(ms, b"NAV_NIS", float(mean)))

    def _send_mission_current(self) -> None:
        total = max(0, len(self.missions.items) - 1)
        seq = self._status.seq if self._status is not None else self.missions.current
        state = {"idle": mavlink.MISSION_STATE_NOT_STARTED,
                 "active": mavlink.MISSION_STATE_ACTIVE,
                 "paused": mavlink.MISSION_STATE_PAUSED,
                 "complete": mavlink.MISSION_STATE_COMPLETE}
        ms = state.get(self.guidance.mission_state, mavlink.MISSION_STATE_UNKNOWN)
        if total == 0:
            ms = mavlink.MISSION_STATE_NO_MISSION
        self.to_gcs(self.mav.mission_current_encode(self.missions.to_wire(seq), total, ms,
                                                    1 if self.mode == "AUTO.MISSION" else 0))

    # -- missions and modes ----------------------------------------------------------------
    def _on_mission_change(self, items: list[MissionItem]) -> None:
        self._mission_loaded = False
        self.statustext(f"mission: {max(0, len(items) - 1)} items", mavlink.MAV_SEVERITY_INFO)
        if self.rerun.enabled:
            try:
                self.rerun.mission(Mission.from_items(items, *self.home))
            except ValueError:
                pass

    def _on_set_current(self, seq: int) -> None:
        if self._mission_loaded:
            self.guidance.set_current(seq)

    def _load_mission(self) -> tuple[bool, str]:
        try:
            mission = Mission.from_items(self.missions.items, *self.home)
        except ValueError as e:
            return False, str(e)
        if not mission.waypoints:
            return False, "no mission"
        self.guidance.set_mission(mission)
        if self.missions.current > 0:
            self.guidance.set_current(self.missions.current)
        self._mission_loaded = True
        return True, ""

    def set_mode(self, name: str) -> tuple[bool, str]:
        if name == "AUTO.MISSION":
            if not self._mission_loaded or self.guidance.mission_state == "complete":
                ok, why = self._load_mission()
                if not ok:
                    return False, why
            if self.armed:
                ok, why = self.guidance.start(auto_takeoff=True)  # PX4: takes off by itself
                if not ok:
                    return False, why
        elif name in ("AUTO.LOITER", "POSCTL"):
            if not self.landed:
                self.guidance.hold(self.meas.pos_ned_m if self.meas else None)
        elif name == "AUTO.RTL":
            if self.landed:
                return False, "on the ground"
            self.guidance.rtl()
        elif name == "AUTO.LAND":
            if self.landed:
                return False, "on the ground"
            self.guidance.land()
        elif name == "AUTO.TAKEOFF":
            return self.takeoff(self.store["WPNAV_RTL_ALT"])
        if name != self.mode:
            self.mode = name
            self.statustext(f"mode {name}", mavlink.MAV_SEVERITY_INFO)
        return True, ""

    def takeoff(self, alt_m: float) -> tuple[bool, str]:
        if not self.armed:
            return False, "not armed"
        if not self.landed:
            return False, "already flying"
        if not (0.5 <= alt_m <= 500):
            return False, f"takeoff altitude {alt_m} m out of [0.5, 500]"
        lat, lon, alt0 = self.home
        items = [MissionItem(0, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT,
                             x=deg_to_e7(lat), y=deg_to_e7(lon), z=alt0),
                 MissionItem(1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                             mavlink.MAV_CMD_NAV_TAKEOFF, param4=float("nan"),
                             x=deg_to_e7(lat), y=deg_to_e7(lon), z=float(alt_m))]
        self.guidance.set_mission(Mission.from_items(items, *self.home))
        self._mission_loaded = False  # a MISSION_START loads the real one
        ok, why = self.guidance.start()
        if ok:
            self.mode = "AUTO.TAKEOFF"
            self.statustext(f"takeoff to {alt_m:g} m", mavlink.MAV_SEVERITY_INFO)
        return ok, why

    def _in_air_restart(self) -> None:
        """This process started while the plant was already flying (the autopilot crashed or
        was restarted in the air): disarming would drop the helicopter, so the vehicle arms
        itself at once and holds its position (AUTO.LOITER) with a fresh estimator; the
        ground station decides what next (MISSION_START resumes the persisted mission, RTL,
        LAND), and without one the GCS failsafe brings it home."""
        self.landed = False
        self._landed_for = 0.0
        self.armed = True
        self.core.handed_over = False
        self.guidance.hold(self.meas.pos_ned_m if self.meas else None)
        self.mode = "AUTO.LOITER"
        alt = -self.meas.pos_ned_m[2] if self.meas else float("nan")
        self.statustext(f"in-air restart at {alt:.1f} m: armed, holding position",
                        mavlink.MAV_SEVERITY_CRITICAL)

    def prearm(self) -> str:
        """'' when arming is allowed, else the reason (ArduPilot-style 'PreArm: ...')."""
        if self.meas is None or self.plant_lost:
            return "PreArm: no navigation solution from the plant"
        if not self.landed:
            return "PreArm: not on the ground"
        est = self._last_est
        if est is None or not np.all(np.isfinite(est.x)):
            return "PreArm: estimator not ready"
        if self._ekf_bad_since is not None:
            return "PreArm: estimator inconsistent (NIS)"
        return ""

    def arm(self, on: bool, force: bool = False) -> tuple[bool, str]:
        if on:
            if self.armed:
                return True, ""
            why = "" if force else self.prearm()
            if why:
                return False, why
            self.armed = True
            self.core.handed_over = False
            self.statustext("armed", mavlink.MAV_SEVERITY_INFO)
            if self.mode == "AUTO.MISSION":
                ok, why = self.set_mode("AUTO.MISSION")
                if not ok:
                    self.statustext(f"mission not started: {why}", mavlink.MAV_SEVERITY_WARNING)
            return True, ""
        if not self.armed:
            return True, ""
        if not self.landed and not force:
            return False, "in the air (force with param2 = 21196)"
        self.armed = False
        self.statustext("disarmed", mavlink.MAV_SEVERITY_INFO)
        return True, ""

    # -- commands --------------------------------------------------------------------------
    def _command(self, msg, link: GcsLink, addr: Address) -> None:
        is_int = msg.get_type() == "COMMAND_INT"
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        p5, p6, p7 = (msg.x, msg.y, msg.z) if is_int else (msg.param5, msg.param6, msg.param7)
        cmd = msg.command
        R = mavlink
        result, why = R.MAV_RESULT_UNSUPPORTED, ""
        # Only the parameters a command uses must be numbers: MAVSDK sends the others as NaN
        # (PX4 ignores them), so one NaN must not spoil a REQUEST_MESSAGE or a DO_SET_MODE.
        finite0 = math.isfinite(p[0])
        finite = finite0 and math.isfinite(p[1])
        try:
            if cmd == R.MAV_CMD_COMPONENT_ARM_DISARM:
                if p[0] not in (0.0, 1.0):
                    result, why = R.MAV_RESULT_DENIED, f"arm: param1 {p[0]} not 0 or 1"
                else:
                    ok, why = self.arm(p[0] == 1.0, force=p[1] == 21196)
                    result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_NAV_TAKEOFF:
                if not math.isfinite(p7):
                    result, why = R.MAV_RESULT_DENIED, "takeoff: altitude not finite"
                else:
                    ok, why = self.takeoff(float(p7))
                    result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_MISSION_START:
                ok, why = self._load_mission()
                if ok and self.armed:
                    ok, why = self.guidance.start(auto_takeoff=True)
                if ok:
                    self.mode = "AUTO.MISSION"
                result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_DO_SET_MODE:
                name = modes.vehicle_mode(int(p[1]), p[2]) if finite else None
                if not (int(p[0]) & R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) or name is None:
                    result, why = R.MAV_RESULT_DENIED, f"mode {p[0]:g}/{p[1]:g} not supported"
                else:
                    ok, why = self.set_mode(name)
                    result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_NAV_LAND:
                ok, why = self.set_mode("AUTO.LAND")
                result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                ok, why = self.set_mode("AUTO.RTL")
                result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_DO_SET_MISSION_CURRENT:
                ok = finite0 and self.missions.set_current(self.missions.from_wire(int(p[0])))
                why = "" if ok else f"no mission item {p[0]:g}"
                result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_DO_CHANGE_SPEED:
                kinds = {0: "horizontal", 1: "horizontal", 2: "climb", 3: "descent"}
                ok = finite and int(p[0]) in kinds and p[1] > 0 and \
                    self.guidance.set_speed(float(p[1]), kinds[int(p[0])])
                why = "" if ok else f"speed {p[1]:g} refused"
                result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_SET_MESSAGE_INTERVAL:
                ok, why = self._set_interval(int(p[0]) if finite0 else -1, p[1])
                result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_REQUEST_MESSAGE:
                ok, why = self._request_message(int(p[0]) if finite0 else -1, link, addr)
                result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                link.link.send(self.autopilot_version(), addr)
                result = R.MAV_RESULT_ACCEPTED
        except (ValueError, OverflowError) as e:  # a malformed command never takes us down
            result, why = R.MAV_RESULT_DENIED, str(e)
        link.link.send(self.mav.command_ack_encode(cmd, result, 0, 0, msg.get_srcSystem(),
                                                   msg.get_srcComponent()), addr)
        if why and result != R.MAV_RESULT_ACCEPTED:
            self.statustext(why, mavlink.MAV_SEVERITY_WARNING)

    def _set_interval(self, msg_id: int, interval_us: float) -> tuple[bool, str]:
        stream = self.MSG_IDS.get(msg_id)
        if stream is None:
            return False, f"message {msg_id} cannot be streamed"
        if interval_us == 0:  # default rate
            self._intervals.pop(stream, None)
        elif interval_us < 0:  # disable
            self._intervals[stream] = -1
        else:
            self._intervals[stream] = max(1000, int(interval_us))
        self._stream_next.pop(stream, None)
        return True, ""

    def _request_message(self, msg_id: int, link: GcsLink, addr: Address) -> tuple[bool, str]:
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            link.link.send(self.autopilot_version(), addr)
            return True, ""
        stream = self.MSG_IDS.get(msg_id)
        if stream is None or self.meas is None:
            return False, f"message {msg_id} not available"
        self._send_stream(stream)
        return True, ""

    # -- receiving -------------------------------------------------------------------------
    def _from_gcs(self, msg, g: GcsLink, addr: Address) -> None:
        g.link.last_peer = addr
        t = msg.get_type()
        tsys = getattr(msg, "target_system", None)
        tcomp = getattr(msg, "target_component", None)
        if t == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS:
                g.last_heartbeat = time.monotonic()
            return
        # route to the plant what is addressed to it (or to every component)
        if tsys in (0, self.sysid) and tcomp in (0, PLANT_COMPID) and t != "HEARTBEAT":
            self.plant.send_raw(msg.get_msgbuf(), self.plant_addr)
            if tcomp == PLANT_COMPID:
                return
        if tsys not in (None, 0, self.sysid) or tcomp not in (None, 0, COMPID):
            return
        if t.startswith("PARAM_"):
            for reply in self.params.handle(msg):
                g.link.send(reply, addr)
        elif t.startswith("MISSION_"):
            for reply, _ in self.missions.handle(msg, id(g), self._now_s()):
                g.link.send(reply, addr)
        elif t in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(msg, g, addr)
        elif t == "TIMESYNC" and msg.tc1 == 0:
            now_ns = (self.t_us or 0) * 1000
            g.link.send(self.mav.timesync_encode(now_ns, msg.ts1), addr)
        elif t == "SET_MODE":
            name = modes.vehicle_mode(msg.custom_mode)
            if name is not None:
                ok, why = self.set_mode(name)
                if not ok:
                    self.statustext(why, mavlink.MAV_SEVERITY_WARNING)

    def _now_s(self) -> float:
        return time.monotonic()

    def _from_plant(self, msg) -> None:
        self.last_plant_rx = time.monotonic()
        if self.plant_lost:
            self.plant_lost = False
            self.statustext("plant link back", mavlink.MAV_SEVERITY_NOTICE)
        t = msg.get_type()
        if t == "HIL_STATE_QUATERNION":
            self._on_state(msg)
        elif t == "HIL_ACTUATOR_CONTROLS" and msg.flags & APPLIED_FLAG:
            # real time: the inputs the plant held until time_usec (for the filter)
            u = np.array(msg.controls[:4], dtype=float)
            if np.all(np.isfinite(u)) and len(self._applied) < 64:
                self._applied.append((int(msg.time_usec) * 1e-6, u))
        else:
            self.to_gcs_raw(msg.get_msgbuf())

    def _on_state(self, m, run_cycle: bool = True) -> None:
        euler = euler_from_quaternion(m.attitude_quaternion)
        vel_ned = np.array([m.vx, m.vy, m.vz]) / 100.0
        pos = geodetic_to_ned(e7_to_deg(m.lat), e7_to_deg(m.lon), m.alt * 1e-3, *self.home)
        vel_body = body_to_ned(*euler).T @ vel_ned
        t_us = int(m.time_usec)
        if t_us > MAX_PLANT_TIME_US or (self.t_us is not None
                                        and t_us - self.t_us > MAX_PLANT_JUMP_US):
            # no plant jumps so far ahead (lockstep steps <= 1 s; real time catches up in
            # SIM_SENS_HZ steps); predicting over it would overflow the estimator
            self.rejected_states += 1
            if self.rejected_states in (1, 10, 100, 1000) or self.rejected_states % 10000 == 0:
                self.statustext(f"plant state at t={t_us} us refused: too far ahead "
                                f"({self.rejected_states} so far)", mavlink.MAV_SEVERITY_WARNING)
            return
        if self.t_us is not None and t_us < self.t_us:
            self.statustext(f"plant time went back ({self.t_us} -> {t_us} us): restarted; "
                            "estimator reset", mavlink.MAV_SEVERITY_WARNING)
            self._build_core()
            self.armed = False
            self.landed = True
            self._stream_next.clear()
            self._next_cycle_us = None
        elif self.t_us is not None and t_us == self.t_us and self.meas is not None:
            return  # a duplicate (our retry crossed its answer)
        first = self.t_us is None
        self.t_us = t_us
        self.vel_ned = vel_ned
        self.meas = Measurement.from_si(t_us * 1e-6, vel_body, [m.rollspeed, m.pitchspeed,
                                                               m.yawspeed], euler, pos)
        if first and t_us >= IN_AIR_RESTART_MIN_US and -pos[2] > IN_AIR_RESTART_ALT_M:
            self._in_air_restart()
        if run_cycle:
            self._cycle()

    # -- the control cycle -----------------------------------------------------------------
    def _cycle(self) -> None:
        meas = self.meas
        assert meas is not None and self.t_us is not None
        t = meas.t_s
        pos = meas.pos_ned_m
        alt = -pos[2]
        self._detect_landed(alt)
        sp, status = self.guidance.update(t, pos, self.vel_ned, meas.euler_rad, self.landed)
        self._status = status
        reached = list(status.reached)
        if reached and status.mission_state == "complete" and self._mission_loaded:
            # DO_ items after the last navigation item (MAVSDK appends a DO_CHANGE_SPEED to a
            # waypoint whose speed changes) are done when the mission is: reported reached,
            # as PX4 reports every item, so that MAVSDK's "finished" (last item reached) holds
            reached += range(reached[-1] + 1, len(self.missions.items))
        for seq in reached:
            self.to_gcs(self.mav.mission_item_reached_encode(self.missions.to_wire(seq)))
        near_ground = alt < 3.0 or status.phase in ("land", "land_approach", "idle", "done")
        if not self.armed:
            sp = Setpoint(t, 0.0, 0.0, 0.0, 0.0)
        # touching down: the land detector confirms 0.5 s later; the touchdown's jolt must
        # not reach the parameter estimates meanwhile
        touching = alt < 1.0 and status.phase in ("land", "land_approach")
        applied = None
        if not self.lockstep and self.store["EST_APPLIED"]:  # what the plant held (echoes)
            applied = sorted((a for a in self._applied if a[0] <= t + 1e-9), key=lambda a: a[0])
            self._applied = [a for a in self._applied if a[0] > t + 1e-9]
        out = self.core.step(meas, sp, landed=self.landed, excite=not near_ground,
                             freeze_theta=touching, applied=applied)
        self._last_est = out.estimate
        self.rerun.cycle(meas, sp, out)
        self.rerun.flight_mode(self.mode, self.armed)
        for ev in out.fault_events:
            if ev.active:
                self.statustext(f"FAULT {ev.param}: {ev.estimate:.3g} (nominal {ev.nominal:.3g},"
                                f" sigma {ev.sigma:.2g})", mavlink.MAV_SEVERITY_CRITICAL)
            else:
                self.statustext(f"fault {ev.param} cleared", mavlink.MAV_SEVERITY_NOTICE)
        nav = out.nav
        self._nav = nav
        if nav is not None and nav.changed:
            if nav.inconsistent:
                self.statustext(f"EKF: sensors disagree ({SUSPECTS.get(nav.worst, nav.worst)}"
                                f", mean NIS {nav.mean_nis:.0f}): sensor fault, parameters held",
                                mavlink.MAV_SEVERITY_CRITICAL)
            else:
                self.statustext("EKF: sensors consistent again", mavlink.MAV_SEVERITY_NOTICE)
        if self.core.handed_over and not self._handover_reported:
            self._handover_reported = True
            self.statustext("MPC failing: baseline controller took over",
                            mavlink.MAV_SEVERITY_CRITICAL)
        if not touching:
            self._ekf_health(out.estimate)
        self.u = out.command.u if self.armed else np.zeros(4)
        if self.armed and self.landed and status.mission_state == "complete":
            self.arm(False)
            self.statustext("mission complete, landed", mavlink.MAV_SEVERITY_INFO)
        self.cycles += 1
        self._telemetry()
        if self.lockstep:
            self._send_controls(self.t_us + self.dt_us)

    def _detect_landed(self, alt: float) -> None:
        vz = self.vel_ned[2]
        on_ground_now = alt < 0.15 and abs(vz) < 0.2
        # Disarmed, only a clear lift-off counts (1 m, 10 sigma of the plant's default altitude
        # noise): ArduCopter and PX4 hold "landed" while disarmed; 0.3 m alone is crossed by the
        # noise every few seconds on the ground, which refused arming ("not on the ground") to
        # MAVSDK and MAVProxy at random. An airborne initial condition is still seen at once.
        lift_off_m = 0.3 if self.armed else 1.0
        if self.landed:
            # above it for 0.3 s (a single noisy sample at 3 sigma is not a lift-off: armed on
            # the ground it refused a disarm "in the air" now and then), or clearly above it
            self._above_for = self._above_for + self.dt_us * 1e-6 if alt > lift_off_m else 0.0
            if self._above_for >= 0.3 or alt > 3.0 * lift_off_m:
                self.landed = False
                self._landed_for = 0.0
                self._above_for = 0.0
        elif on_ground_now:
            self._landed_for += self.dt_us * 1e-6
            if self._landed_for >= 0.5:
                self.landed = True
        else:
            self._landed_for = 0.0
        phase = self._status.phase if self._status is not None else "idle"
        if self.landed:
            self.landed_state = mavlink.MAV_LANDED_STATE_ON_GROUND
        elif phase == "takeoff":
            self.landed_state = mavlink.MAV_LANDED_STATE_TAKEOFF
        elif phase in ("land", "land_approach"):
            self.landed_state = mavlink.MAV_LANDED_STATE_LANDING
        else:
            self.landed_state = mavlink.MAV_LANDED_STATE_IN_AIR

    def _ekf_health(self, est) -> None:
        if self.landed:
            self._ekf_bad_since = None
            return
        h = self.nis_monitor.update(est.t_s, est.nis)
        bad = h.inconsistent and h.mean_nis > self.store["FS_EKF_NIS"]
        if bad and self._ekf_bad_since is None:
            self._ekf_bad_since = est.t_s
            self.statustext(f"EKF: innovations inconsistent (mean NIS {h.mean_nis:.0f})",
                            mavlink.MAV_SEVERITY_CRITICAL)
        elif not bad and self._ekf_bad_since is not None:
            self._ekf_bad_since = None
            self.statustext("EKF: consistent again", mavlink.MAV_SEVERITY_NOTICE)

    def _send_controls(self, target_us: int) -> None:
        controls = [float(v) for v in self.u] + [0.0] * 12
        mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
        flags = LOCKSTEP_FLAG if self.lockstep else 0
        self.plant.send(self.mav.hil_actuator_controls_encode(target_us, controls, mode, flags),
                        self.plant_addr)
        self.pending_target_us = target_us
        self.last_send_wall = time.monotonic()

    # -- failsafes and housekeeping --------------------------------------------------------
    def _housekeeping(self) -> None:
        now = time.monotonic()
        if now >= self._next_hb:
            self._next_hb = now + 1.0
            self.heartbeat()
            self._signing_report(now)
            self.plant.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_HELICOPTER,
                                                      mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 0),
                            self.plant_addr)
            if self.meas is None:
                return
        if self.meas is not None and not self.plant_lost and \
                now - self.last_plant_rx > self.store["FS_PLANT_TIMEOUT"]:
            self.plant_lost = True
            self.statustext("plant link lost", mavlink.MAV_SEVERITY_CRITICAL)
        if self.lockstep and self.pending_target_us is not None and \
                now - self.last_send_wall > LOCKSTEP_RESEND_S:
            self._send_controls(self.pending_target_us)  # the reply (or our message) was lost
        self._gcs_failsafe_check(now)

    def _signing_report(self, now: float) -> None:
        if self.signing is None:
            return
        self.to_gcs(self.mav.named_value_int_encode(self.time_boot_ms, b"SIGN_REJ",
                                                    self.signing.refused_total))
        text = self.signing.report_text(now)
        if text is not None:
            self.statustext(text, mavlink.MAV_SEVERITY_WARNING)

    def _gcs_failsafe_check(self, now: float) -> None:
        if not self.store["FS_GCS_ENABLE"] or not self.armed or self.landed:
            return
        last = max((g.last_heartbeat for g in self.gcs), default=-math.inf)
        if last == -math.inf:
            return  # never had a GCS: flying from a script is allowed
        lost = now - last > self.store["FS_GCS_TIMEOUT"]
        if lost and not self._gcs_failsafe:
            self._gcs_failsafe = True
            self._gcs_fs_start = self.meas.t_s if self.meas else 0.0
            self.guidance.hold(self.meas.pos_ned_m if self.meas else None)
            self.mode = "AUTO.LOITER"
            self.statustext("GCS link lost: holding", mavlink.MAV_SEVERITY_CRITICAL)
        elif lost and self._gcs_failsafe and self.mode == "AUTO.LOITER" and self.meas and \
                self.meas.t_s - self._gcs_fs_start >= self.store["FS_GCS_HOLD"]:
            self.set_mode("AUTO.RTL")
            self.statustext("GCS link lost: returning to launch", mavlink.MAV_SEVERITY_CRITICAL)
        elif not lost and self._gcs_failsafe:
            self._gcs_failsafe = False
            self.statustext("GCS link back", mavlink.MAV_SEVERITY_NOTICE)

    # -- loop ------------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop = True

    def run(self, max_wall_s: float | None = None) -> None:
        import select

        deadline = None if max_wall_s is None else time.monotonic() + max_wall_s
        socks = {self.plant.sock: None}
        for g in self.gcs:
            socks[g.link.sock] = g
        self.log(f"heli-autopilot: sysid {self.sysid}, plant {self.plant_addr[0]}:"
                 f"{self.plant_addr[1]} (from port {self.plant.address[1]}), "
                 f"{'lockstep' if self.lockstep else 'real time'} at "
                 f"{self.rate_hz} Hz, links "
                 + ", ".join(f"{g.name} ({g.link.address[0]}:{g.link.address[1]})"
                             for g in self.gcs) + "; ready")
        for what, warns in (("parameter file", getattr(self.store, "load_warnings", [])),
                            ("mission file", getattr(self.missions, "load_warnings", []))):
            if warns:  # told to the ground station too (the details are on stderr)
                self.statustext(f"{what} damaged, {len(warns)} problems: {warns[-1]}",
                                mavlink.MAV_SEVERITY_WARNING)
        while not self._stop and (deadline is None or time.monotonic() < deadline):
            self._housekeeping()
            for out, link in self.missions.tick(self._now_s()):
                for g in self.gcs:
                    if id(g) == link:
                        dest = g.dest or g.link.last_peer
                        if dest is not None:
                            g.link.send(out, dest)
            r, _, _ = select.select(list(socks), [], [], 0.05)
            for s in r:
                g = socks[s]
                link = self.plant if g is None else g.link
                for msg, addr in link.recv():
                    if g is None:
                        if (addr[0], addr[1]) != self._plant_peer:
                            self._foreign_plant_msg(addr)
                            continue
                        self._from_plant_rt(msg) if not self.lockstep else self._from_plant(msg)
                    else:
                        self._from_gcs(msg, g, addr)
        for g in self.gcs:
            g.link.close()
        self.plant.close()

    def _foreign_plant_msg(self, addr: Address) -> None:
        self.foreign_plant_msgs += 1
        if self.foreign_plant_msgs in (1, 10, 100) or self.foreign_plant_msgs % 1000 == 0:
            self.statustext(f"plant link: ignored {self.foreign_plant_msgs} from "
                            f"{addr[0]}:{addr[1]}", mavlink.MAV_SEVERITY_WARNING)

    def _from_plant_rt(self, msg) -> None:
        """Real time: the plant streams its state (SIM_SENS_HZ); a cycle runs on the first
        measurement at or after the next cycle time, in simulation time, and its command goes
        out at once, so the input the filter assumes held from the measurement on is applied
        within the cycle's computing time. A measurement a whole period past the cycle time
        means cycles were missed: those are the deadline overruns."""
        if msg.get_type() != "HIL_STATE_QUATERNION":
            self._from_plant(msg)
            return
        self.last_plant_rx = time.monotonic()
        self._on_state(msg, run_cycle=False)
        if self.t_us is None:
            return
        nxt = self._next_cycle_us
        if nxt is not None and self.t_us < nxt:
            return
        if nxt is not None and self.t_us >= nxt + self.dt_us:
            self.overruns += (self.t_us - nxt) // self.dt_us
        self._cycle()
        self._send_controls(0)
        self._next_cycle_us = self.t_us + self.dt_us
