"""Telemetry: HEARTBEAT, AUTOPILOT_VERSION, and the streams at their rates.

HEARTBEAT claims MAV_AUTOPILOT_ARDUPILOTMEGA with ArduCopter's mode number in custom_mode
(autopilot.lib.mavlink.modes; why, in the README's Identity). What ArduPilot clients then
expect is streamed too: GPS_RAW_INT (DroneKit's ``wait_ready`` waits for it: the plant's
navigation solution as a 3D fix), EKF_STATUS_REPORT (DroneKit's ``ekf_ok`` / ``is_armable``,
MAVProxy's EKF status: the estimator's health), BATTERY_STATUS (QGC's ArduPilot plugin
re-requests every stream rate on each message after 10 s without one; the R-50 is
petrol-engined, so every value says "not measured"), and the standard modes' CURRENT_MODE
(autopilot.vehicle.standard_modes). AVAILABLE_MODES_MONITOR is off unless asked for (its set of
modes never changes).

Stream rates are the MAV_RATE_* parameters (Hz, 0 off), overridden per message by
MAV_CMD_SET_MESSAGE_INTERVAL (0: back to the default, < 0: off) and one-off by
MAV_CMD_REQUEST_MESSAGE. Rates are in simulation time (a stream is due at whole multiples of
its interval); HEARTBEAT is at 1 Hz of wall time (link liveness).

SYS_STATUS carries MAV_SYS_STATUS_PREARM_CHECK (healthy when arming is allowed, as ArduPilot
reports it; MAVSDK's health.is_armable reads it), the AHRS bit unhealthy while the estimator or
the sensors are inconsistent (everything unhealthy while the plant link is lost), and the
datagrams dropped on every link (errors_comm, drop_rate_comm).
"""

from __future__ import annotations

import math
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import ap_params
from autopilot.lib.geodesy import lat_lon_e7, ned_to_geodetic
from autopilot.lib.mavlink import modes
from autopilot.lib.mavlink.params import PARAM_CAPABILITIES
from autopilot.vehicle import standard_modes
from autopilot.vehicle.state import VehicleState

# real time: the streams due at a cycle (at 1 Hz a dozen fall due together) go out while this
# much of the period is left, the rest at the next cycle (one at least per cycle)
TELEMETRY_RESERVE_S = 0.5e-3


class TelemetryMixin(VehicleState):
    STREAMS: dict[str, str | None] = {  # name -> rate parameter (None: off unless asked)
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
        "GPS_RAW_INT": "MAV_RATE_POS",
        "EKF_STATUS_REPORT": "MAV_RATE_EXTRA",
        "BATTERY_STATUS": "MAV_RATE_EXTRA",
        "CURRENT_MODE": "MAV_RATE_EXTRA",
        "AVAILABLE_MODES_MONITOR": None,  # off unless asked for (the modes never change)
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
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: "GPS_RAW_INT",
        mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: "EKF_STATUS_REPORT",
        mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: "BATTERY_STATUS",
        standard_modes.CURRENT_MODE_ID: "CURRENT_MODE",
        standard_modes.AVAILABLE_MODES_MONITOR_ID: "AVAILABLE_MODES_MONITOR",
    }
    _intended_mode: str | None = None  # the mode last asked for (CURRENT_MODE)

    @property
    def time_boot_ms(self) -> int:
        return 0 if self.t_us is None else (self.t_us // 1000) % 2**32

    def heartbeat(self) -> None:
        # base_mode as ArduCopter's send_heartbeat: STABILIZE always, GUIDED in the modes that
        # steer to a position (every one here but LAND), AUTO_ENABLED never
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode != "AUTO.LAND":
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.plant_lost or self.core.handed_over:
            status = mavlink.MAV_STATE_CRITICAL
        elif self.armed:
            status = mavlink.MAV_STATE_ACTIVE
        else:
            status = mavlink.MAV_STATE_STANDBY
        self.to_gcs(self.mav.heartbeat_encode(modes.VEHICLE_TYPE, modes.AUTOPILOT, base,
                                              modes.custom_mode(self.mode), status))

    def autopilot_version(self):
        caps = (PARAM_CAPABILITIES | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE  # QGC then plans them
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
        return self.mav.autopilot_version_encode(caps, 1 << 24, 0, 0, 0, [0] * 8, [0] * 8,
                                                 [0] * 8, 0, 0, 0, [0] * 18)

    def _interval_us(self, stream: str) -> int | None:
        override = self._intervals.get(stream)
        if override is not None:
            return override if override > 0 else None
        rate_param = self.STREAMS[stream]
        if rate_param is None:
            return None
        hz = float(self.store[rate_param])
        return None if hz <= 0 else int(1e6 / hz)

    def _telemetry(self) -> None:
        """The streams due at this measurement's time. Between due times (most cycles) one
        comparison: ``_telemetry_due`` is the earliest due time of a stream that is on, reset
        to 0 whenever a rate or the clock changes (``_rates_changed``)."""
        t = self.t_us
        if t is None or t < self._telemetry_due:
            return
        ivs = self._stream_ivs  # the intervals, read again after _rates_changed
        if ivs is None:
            ivs = self._stream_ivs = [(s, iv) for s in self.STREAMS
                                      if (iv := self._interval_us(s)) is not None]
        nxt = None
        rt = self.rt
        sent = 0
        for stream, iv in ivs:
            due = self._stream_next.get(stream, 0)
            if t >= due and (rt is None or sent == 0 or not rt.short_of(
                    time.perf_counter(), self.dt_us, TELEMETRY_RESERVE_S)):
                due = self._stream_next[stream] = (t // iv + 1) * iv
                self._send_stream(stream)
                sent += 1
            nxt = due if nxt is None or due < nxt else nxt
        self._telemetry_due = 2**63 if nxt is None else nxt

    def _rates_changed(self) -> None:
        """A stream rate, an interval override or the clock changed: look at every stream at
        the next cycle."""
        self._telemetry_due = 0
        self._stream_ivs = None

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
        elif stream == "HOME_POSITION":  # home as learnt (autopilot.vehicle.home)
            self.to_gcs(self.home_position_msg())
        elif stream == "SYS_STATUS":
            sensors = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
                       | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_AHRS)
            health = sensors
            if self.plant_lost:
                health = 0
            elif self.commander.ekf_bad_since is not None or not self.home_learnt or (
                    self._nav is not None and self._nav.inconsistent):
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
        elif stream in ("GPS_RAW_INT", "EKF_STATUS_REPORT", "BATTERY_STATUS"):
            self._send_ardupilot_expected(stream)
        elif stream == "CURRENT_MODE":
            self.to_gcs(standard_modes.current_mode(self.mode, self._intended_mode))
        elif stream == "AVAILABLE_MODES_MONITOR":
            self.to_gcs(standard_modes.monitor())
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
            wind = est.wind_ned_mps
            if wind is not None:  # the filter's wind estimate, NED m/s
                for key, v in zip(("WIND_N_EST", "WIND_E_EST", "WIND_D_EST"), wind,
                                  strict=True):
                    self.to_gcs(mav.named_value_float_encode(ms, key.encode(), float(v)))
            nis = est.nis if math.isfinite(est.nis) else -1.0
            self.to_gcs(mav.named_value_float_encode(ms, b"EKF_NIS", float(nis)))
            nav = self._nav
            if nav is not None:
                mean = nav.mean_nis if math.isfinite(nav.mean_nis) else -1.0
                self.to_gcs(mav.named_value_float_encode(ms, b"NAV_NIS", float(mean)))

    def _send_ardupilot_expected(self, stream: str) -> None:
        """The messages ArduPilot clients wait for (module docstring)."""
        m = self.meas
        if m is None:
            return
        mav = self.mav
        if stream == "GPS_RAW_INT":
            lat, lon, alt = ned_to_geodetic(m.pos_ned_m, *self.home)
            vn, ve = float(self.vel_ned[0]), float(self.vel_ned[1])
            cog = int(round(math.degrees(math.atan2(ve, vn)) % 360 * 100)) % 36000
            # eph/epv and the satellites are not modelled: UINT16_MAX / 255, "unknown"
            self.to_gcs(mav.gps_raw_int_encode(
                self.t_us or 0, mavlink.GPS_FIX_TYPE_3D_FIX, *lat_lon_e7(lat, lon),
                int(round(alt * 1000)), 65535, 65535, int(round(math.hypot(vn, ve) * 100)),
                cog, 255))
        elif stream == "EKF_STATUS_REPORT":
            est = self._last_est
            bad = est is None or self.commander.ekf_bad_since is not None or \
                (self._nav is not None and self._nav.inconsistent)
            ok_flags = (mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ
                        | mavlink.EKF_VELOCITY_VERT | mavlink.EKF_POS_HORIZ_REL
                        | mavlink.EKF_POS_HORIZ_ABS | mavlink.EKF_POS_VERT_ABS
                        | mavlink.EKF_PRED_POS_HORIZ_REL | mavlink.EKF_PRED_POS_HORIZ_ABS)
            # the variances are ArduPilot's test ratios (< 0.5 good, > 1 failing): 0 when the
            # filter is consistent, 1 when it is not (the fault monitor judges, not a ratio)
            v = 1.0 if bad else 0.0
            self.to_gcs(mav.ekf_status_report_encode(
                mavlink.EKF_UNINITIALIZED if bad else ok_flags, v, v, v, 0.0, 0.0))
        elif stream == "BATTERY_STATUS":
            self.to_gcs(mav.battery_status_encode(
                0, mavlink.MAV_BATTERY_FUNCTION_UNKNOWN, mavlink.MAV_BATTERY_TYPE_UNKNOWN,
                32767, [65535] * 10, -1, -1, -1, -1))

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
        self._rates_changed()
        return True, ""

    def _signing_report(self, now: float) -> None:
        if self.signing is None:
            return
        self.to_gcs(self.mav.named_value_int_encode(self.time_boot_ms, b"SIGN_REJ",
                                                    self.signing.refused_total))
        text = self.signing.report_text(now)
        if text is not None:
            self.statustext(text, mavlink.MAV_SEVERITY_WARNING)
