"""The commander's decisions carried out (autopilot.vehicle.commander decides; this does):
arming, the modes and a takeoff with guidance and the mission, the land detector fed each cycle,
the GCS-loss failsafe, the in-air restart.

The order of effects is the commander's: what guidance must do first, then the notices
(STATUSTEXT) in order, then what failed doing it ("mission not started: ...").

Interoperability with MAVSDK, as PX4 behaves (ArduPilot-style clients are unaffected): a
mission without a takeoff item started on the ground climbs to its first waypoint's altitude
first; arming in AUTO.MISSION starts the mission.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.geodesy import deg_to_e7
from autopilot.lib.units import FT_TO_M
from autopilot.messages import StateEstimate
from autopilot.mission import Mission, MissionItem
from autopilot.vehicle.commander import NavAction, Readiness
from autopilot.vehicle.state import VehicleState


class ActionsMixin(VehicleState):
    # -- arming ----------------------------------------------------------------------------
    def _readiness(self) -> Readiness:
        est = self._last_est
        return Readiness(navigation=self.meas is not None,
                         estimator=est is not None and bool(np.all(np.isfinite(est.x))))

    def prearm(self) -> str:
        """'' when arming is allowed, else the reason (ArduPilot-style 'PreArm: ...')."""
        return self.commander.prearm(self._readiness())

    def arm(self, on: bool, force: bool = False) -> tuple[bool, str]:
        if not on:
            d = self.commander.disarm(force)
            self.tell(d)
            return d.ok, d.why
        was = self.armed
        d = self.commander.arm(self._readiness(), force)
        if not d.ok:
            return False, d.why
        if self.armed and not was:
            self.core.arm()  # a fresh arming: the MPC gets its chance again, the belief re-opened
        self.tell(d)
        if d.nav is not None:
            ok, why = self._navigate(d.nav)
            if not ok:
                self.statustext(f"mission not started: {why}", mavlink.MAV_SEVERITY_WARNING)
        return True, ""

    # -- modes -----------------------------------------------------------------------------
    def set_mode(self, name: str) -> tuple[bool, str]:
        req = self.commander.request_mode(name)
        if not req.ok:
            return False, req.why
        if req.nav is NavAction.TAKEOFF:
            return self.takeoff(self.store["WPNAV_RTL_ALT"])
        ok, why = self._navigate(req.nav)
        if not ok:
            return False, why
        self.tell(self.commander.enter_mode(name))
        return True, ""

    def _navigate(self, nav: NavAction | None) -> tuple[bool, str]:
        """What guidance must do for a decision (NavAction.TAKEOFF is :meth:`takeoff`)."""
        if nav is NavAction.HOLD:
            self.guidance.hold(self.meas.pos_ned_m if self.meas else None)
        elif nav is NavAction.RTL:
            self.guidance.rtl()
        elif nav is NavAction.LAND:
            self.guidance.land()
        elif nav is NavAction.MISSION:
            if not self._mission_loaded or self.guidance.mission_state == "complete":
                ok, why = self._load_mission()
                if not ok:
                    return False, why
            if self.armed:
                ok, why = self.guidance.start(auto_takeoff=True)  # PX4: takes off by itself
                if not ok:
                    return False, why
        return True, ""

    def start_mission(self) -> tuple[bool, str]:
        """MAV_CMD_MISSION_START: the uploaded mission (re)loaded, started when armed; the
        mode is AUTO.MISSION (not announced)."""
        ok, why = self._load_mission()
        if ok and self.armed:
            ok, why = self.guidance.start(auto_takeoff=True)
        if ok:
            self.tell(self.commander.enter_mode("AUTO.MISSION", announce=False))
        return ok, why

    def takeoff(self, alt_m: float) -> tuple[bool, str]:
        d = self.commander.takeoff_check(alt_m)
        if not d.ok:
            return False, d.why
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
            self.tell(self.commander.took_off(alt_m))
        return ok, why

    # -- the mission -----------------------------------------------------------------------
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

    # -- each cycle: the land detector, the estimator's health ------------------------------
    def _detect_landed(self, alt: float, vz: float) -> None:
        """The land detector's cycle; guidance's phase and descent are the last cycle's."""
        phase = self._status.phase if self._status is not None else "idle"
        sp = self._last_sp
        self.commander.detect_landed(alt, vz, phase,
                                     0.0 if sp is None else sp.w_fps * FT_TO_M,
                                     self.core.vertical_speed_sd())

    def _ekf_health(self, est: StateEstimate) -> None:
        self.tell(self.commander.ekf_health(est.t_s, est.nis))

    # -- failsafes and restarts ------------------------------------------------------------
    def _gcs_failsafe_check(self, now: float) -> None:
        last = max((g.last_heartbeat for g in self.gcs), default=-math.inf)
        d = self.commander.gcs_link(now, last, self.meas.t_s if self.meas else None)
        self._navigate(d.nav)
        self.tell(d)

    def _in_air_restart(self) -> None:
        """This process started while the plant was already flying (the autopilot crashed or
        was restarted in the air): disarming would drop the helicopter, so the vehicle arms
        itself at once and holds its position (AUTO.LOITER) with a fresh estimator; the
        ground station decides what next (MISSION_START resumes the persisted mission, RTL,
        LAND), and without one the GCS failsafe brings it home."""
        alt = -self.meas.pos_ned_m[2] if self.meas else float("nan")
        d = self.commander.in_air_restart(alt)
        self.core.handed_over = False
        self._navigate(d.nav)
        self.tell(d)
