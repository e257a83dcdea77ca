"""Home, learnt from the plant the way ArduPilot and PX4 learn it, and kept across restarts.

The vehicle's NED frame is home: every position the plant sends (HIL_STATE_QUATERNION's
latitude, longitude, altitude) is decoded against it, mission items are flown relative to it,
RTL returns to it, and HOME_POSITION and GPS_GLOBAL_ORIGIN report it (the two are one point
here: ArduPilot's EKF origin is its first fix and its home that fix until arming moves it; the
vehicle keeps them together so that no position is ever decoded against a point it does not
report).

Learning (``_home_from_fix``, on each plant state before it is decoded):

- The first good fix on the ground is home (ArduPilot's first EKF fix, PX4's first global
  position while landed); the next fixes, while disarmed and on the ground, refine it as their
  mean (HOME_SAMPLES of them, so the navigation noise does not become home's error).
- Arming on the ground farther than HOME_MOVED_M from home moves home there (ArduPilot and PX4
  set home at arming); nearer, the learnt mean stays. A home set by DO_SET_HOME is kept at
  arming (ArduPilot's "home locked").
- A plant restart (its time going back) starts learning again: its home may be anywhere.
- A first fix more than IN_AIR_ALT_M above the home the vehicle knows (within
  mission.MAX_RANGE_M of it) is in the air, not home, and that home is kept: an in-air restart
  of the autopilot (autopilot.vehicle.plant), or a plant started airborne (SIM_IC_ALT).
- Home is persisted beside the parameter file (``<params>.home``) whenever it is learnt, set or
  moved; without one the vehicle's ``home`` argument (the default) is the guess, and a guess
  farther than mission.MAX_RANGE_M from the first fix is not this plant's home: that fix is
  taken as home. (So a plant whose home moved up by more than IN_AIR_ALT_M at the same place
  reads as airborne until the ``.home`` file is removed or DO_SET_HOME sets it.)

Until the first fix the vehicle's home is that guess (the persisted home, else the default).

MAV_CMD_DO_SET_HOME (COMMAND_LONG or COMMAND_INT): param1 = 1 uses the current position, 0 the
given latitude, longitude (degrees; COMMAND_INT: degrees * 1e7) and altitude (m AMSL), as
ArduPilot takes it; :meth:`HomeMixin.set_home` is the call the mission's DO_SET_HOME uses. The
frame moves with home, so home moves only while the vehicle rests on the ground (in the air
DENIED: guidance and the sensor check hold positions in the old frame); farther than
mission.MAX_RANGE_M from the vehicle is refused (the flat-earth conversion).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.atomic import atomic_write
from autopilot.lib.geodesy import geodetic_to_ned, lat_lon_e7, ned_to_geodetic
from autopilot.mission import MAX_RANGE_M
from autopilot.vehicle.state import VehicleState

HOME_SAMPLES = 50  # fixes averaged into the learnt home (1 s at 50 Hz)
HOME_MOVED_M = 5.0  # arming farther than this from home moves home to the vehicle
IN_AIR_ALT_M = 1.0  # a first fix this high above the home known is in the air (not home)


def read_home_file(path: Path | None) -> tuple[float, float, float] | None:
    """The persisted home, or None (no file, or one that does not hold a valid home)."""
    if path is None:
        return None
    try:
        d = json.loads(path.read_text())
        home = (float(d["lat"]), float(d["lon"]), float(d["alt"]))
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return home if valid_home(*home) else None


def valid_home(lat: float, lon: float, alt: float) -> bool:
    # NaN fails every comparison, an infinity its range: no isfinite needed (every cycle)
    return -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and -500.0 <= alt <= 9000.0


class HomeMixin(VehicleState):
    home_path: Path | None
    home_source: str  # "guess" (no fix yet), "fix" (learnt), "kept", "arming", "set"
    _home_n: int  # fixes averaged into home so far (learning while < HOME_SAMPLES)
    _home_news: bool  # HOME_POSITION, GPS_GLOBAL_ORIGIN and a STATUSTEXT are due

    @property
    def home_learnt(self) -> bool:
        """Home is known (learnt, kept, or set): until then the vehicle does not arm and its
        AHRS is reported unhealthy (the positions' reference is still settling)."""
        return self._home_n >= HOME_SAMPLES

    def _init_home(self, guess: tuple[float, float, float]) -> None:
        store_path = getattr(self.store, "path", None)
        self.home_path = None if store_path is None else Path(store_path).with_suffix(".home")
        persisted = read_home_file(self.home_path)
        self.home = persisted or tuple(float(v) for v in guess)  # type: ignore[assignment]
        self.home_source = "guess"
        self._home_n = 0
        self._home_news = False

    # -- learning -------------------------------------------------------------------------
    def _home_from_fix(self, lat: float, lon: float, alt: float, restart: bool) -> None:
        """A plant state's position (degrees, m AMSL) before it is decoded. ``restart``: the
        first state of this process or of a restarted plant."""
        if not valid_home(lat, lon, alt):
            return
        if restart:
            ne = geodetic_to_ned(lat, lon, alt, *self.home)
            if math.hypot(ne[0], ne[1]) <= MAX_RANGE_M and -ne[2] > IN_AIR_ALT_M:
                # in the air above the home we know (an in-air restart of this process, or a
                # plant started airborne): this fix is not home
                self.home_source = "kept"
                self._home_n = HOME_SAMPLES
                return
            self._home_n = 0
            self.home_source = "fix"
        if self.home_source != "fix" or self._home_n >= HOME_SAMPLES or self.armed:
            return
        n = self._home_n + 1
        if n == 1:
            new = (lat, lon, alt)
        else:  # the running mean (within metres of each other: no wrap-around to mind)
            h = self.home
            new = (h[0] + (lat - h[0]) / n, h[1] + (lon - h[1]) / n, h[2] + (alt - h[2]) / n)
        self._home_n = n
        self._move_home(new, announce=n in (1, HOME_SAMPLES), persist=n in (1, HOME_SAMPLES))

    def _home_at_arming(self) -> None:
        """About to arm on the ground: home moves to the vehicle if it is farther than
        HOME_MOVED_M (unless DO_SET_HOME set it); learning ends."""
        self._home_n = HOME_SAMPLES
        if self.meas is None or self.home_source == "set" or not self.landed:
            return
        pos = self.meas.pos_ned_m
        if math.hypot(pos[0], pos[1]) > HOME_MOVED_M or abs(pos[2]) > HOME_MOVED_M:
            self.home_source = "arming"
            self._move_home(ned_to_geodetic(pos, *self.home), announce=True, persist=True)
            self._home_news_out()
        else:
            self._persist_home()

    # -- DO_SET_HOME ----------------------------------------------------------------------
    def set_home(self, lat: float, lon: float, alt: float) -> tuple[bool, str]:
        """Home to (lat deg, lon deg, alt m AMSL), as MAV_CMD_DO_SET_HOME with param1 = 0:
        (ok, why not). Only on the ground, within MAX_RANGE_M of the vehicle."""
        if not valid_home(lat, lon, alt):
            return False, f"home {lat:g}, {lon:g}, {alt:g} m: not a valid position"
        if not self.landed:
            return False, "home is set on the ground only (in flight the frame would move)"
        if self.meas is not None:
            here = ned_to_geodetic(self.meas.pos_ned_m, *self.home)
            ne = geodetic_to_ned(lat, lon, alt, *here)
            if math.hypot(ne[0], ne[1]) > MAX_RANGE_M:
                return False, (f"home {math.hypot(ne[0], ne[1]):.0f} m from the vehicle, "
                               f"beyond {MAX_RANGE_M:.0f} m")
        self.home_source = "set"
        self._home_n = HOME_SAMPLES
        self._move_home((lat, lon, alt), announce=True, persist=True)
        self._home_news_out()
        return True, ""

    def set_home_here(self) -> tuple[bool, str]:
        """MAV_CMD_DO_SET_HOME with param1 = 1: home where the vehicle is."""
        if self.meas is None:
            return False, "home: no position yet"
        return self.set_home(*ned_to_geodetic(self.meas.pos_ned_m, *self.home))

    def _do_set_home(self, p: list[float], p5: float, p6: float, p7: float,
                     is_int: bool) -> tuple[int, str]:
        """The command's answer (MAV_RESULT, why)."""
        if p[0] == 1.0:
            ok, why = self.set_home_here()
        elif p[0] == 0.0:
            lat, lon = (p5 * 1e-7, p6 * 1e-7) if is_int else (p5, p6)
            ok, why = self.set_home(float(lat), float(lon), float(p7))
        else:  # ArduPilot and the spec: values other than 0 and 1 are invalid
            return mavlink.MAV_RESULT_DENIED, f"set home: param1 {p[0]:g} not 0 or 1"
        return (mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED), why

    # -- the change -----------------------------------------------------------------------
    def _move_home(self, home, announce: bool, persist: bool) -> None:
        self.home = (float(home[0]), float(home[1]), float(home[2]))
        self.missions.set_home(*self.home)
        if announce:
            self.rerun.home(*self.home)
        if self._mission_loaded and not self.armed:  # flown from the new home
            self._load_mission()
        if persist:
            self._persist_home()
        self._home_news = self._home_news or announce

    def _home_news_out(self) -> None:
        """Tell the ground stations about a new home, if there is news: after the cycle's
        command has gone out (a cycle calls this last), or at once for a command."""
        if not self._home_news:
            return
        self._home_news = False
        self._send_home()
        self.statustext(f"home {self.home[0]:.7f}, {self.home[1]:.7f}, {self.home[2]:.1f} m "
                        f"({self.home_source}{'' if self.home_learnt else ', learning'})",
                        mavlink.MAV_SEVERITY_INFO)

    def _persist_home(self) -> None:
        if self.home_path is None:
            return
        lat, lon, alt = self.home
        data = json.dumps({"lat": lat, "lon": lon, "alt": alt,
                           "source": self.home_source}).encode()
        if self._writer is not None:  # real time: off the loop (autopilot.vehicle.storage)
            self._writer.write(self.home_path, data, "home")
            return
        try:
            atomic_write(self.home_path, data)
        except OSError as e:
            self.log(f"heli-autopilot: home not saved: {e}")

    def _send_home(self) -> None:
        """HOME_POSITION and GPS_GLOBAL_ORIGIN to every GCS (ArduPilot sends both when they
        change; QGC and MAVSDK read HOME_POSITION)."""
        self.to_gcs(self.home_position_msg())
        self.to_gcs(self.gps_global_origin_msg())

    def home_position_msg(self):
        lat, lon, alt = self.home
        t_us = self.t_us or 0
        return self.mav.home_position_encode(*lat_lon_e7(lat, lon), int(round(alt * 1000)),
                                             0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0,
                                             0.0, t_us)

    def gps_global_origin_msg(self):
        lat, lon, alt = self.home
        return self.mav.gps_global_origin_encode(*lat_lon_e7(lat, lon), int(round(alt * 1000)),
                                                 self.t_us or 0)
