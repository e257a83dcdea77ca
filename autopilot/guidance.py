"""Guidance: the mission (inertial, NED metres) into body-frame velocity and yaw-rate setpoints.

Pure core: ``Guidance.update(t_s, pos_ned_m, vel_ned_mps, euler_rad, landed)`` returns the
:class:`~autopilot.messages.Setpoint` the MPC tracks (ft/s, rad/s) and a :class:`GuidanceStatus`
(for MISSION_CURRENT, MISSION_ITEM_REACHED, NAV_CONTROLLER_OUTPUT and the logs). No clock: time is
the ``t_s`` argument, used only for hold timers.

The velocity command is built in NED (m/s), limited, then rotated into the body with the current
attitude, Castillo's eq. 43 (T_i^b = ``body_to_ned(phi, theta, psi).T``), and converted to the
model's ft/s with :mod:`autopilot.lib.units`.

State machine (``phase``)::

    idle --start()--> takeoff --> waypoint (hold) --> ... --> land --landed--> done
                               \\-> rtl_climb -> rtl_return -> land (an RTL item or rtl())
    any airborne phase --hold()--> loiter --start()--> back to the current item
    any airborne phase --rtl()--> rtl_climb ...; --land()--> land (where it is)

- takeoff: a vertical climb where the vehicle is to the item's altitude (ArduCopter ignores the
  takeoff item's latitude and longitude too); done within ``takeoff_tol_m``. Started on the
  ground at a waypoint with ``start(auto_takeoff=True)`` (PX4's navigator does this for a
  mission without a takeoff item, as MAVSDK uploads them), guidance first climbs the same way to
  that waypoint's altitude (at least ``min_takeoff_alt_m``, PX4's MIS_TAKEOFF_ALT), reported as
  phase "takeoff" but no item, then flies the waypoint.
- waypoint: path following along the leg from the previous target to this one: along-track speed
  plus a cross-track correction towards the line with gain v / ``lookahead_m`` (an L1-style
  look-ahead: at a cross-track error of one look-ahead the command points 45 degrees into the
  line). A waypoint is passed, without stopping, within its acceptance radius or once the
  along-track progress passes it; the vehicle slows (sqrt profile at ``accel_mps2``) only before a
  stop: the final waypoint, one with a hold time, one followed by land or takeoff, or a corner
  sharper than ``corner_stop_deg`` (and partially for corners between ``corner_free_deg`` and
  that); a stop counts as reached within the radius once the command is below
  ``stop_speed_mps``. Out of a stop the along-track speed ramps up from ``stop_speed_mps`` at
  ``accel_mps2`` (a profile in distance, so the core stays stateless in time). A densely sampled
  circle is therefore flown at cruise speed.
- land: fly to above the landing point (if it has one), then descend at ``land_speed_mps``
  (``land_speed_low_mps`` below ``land_low_alt_m``) until the estimator says landed.
- rtl: climb to max(current height, ``rtl_alt_m``), fly to above home, land.
- loiter: hold the position where it began.
- the mission's loiters (:mod:`autopilot.mission`): NAV_LOITER_UNLIM and NAV_LOITER_TIME fly to
  their location and stop there as a waypoint with a hold does (for ever, or for the time);
  NAV_DELAY holds where it is for its time; NAV_LOITER_TURNS (phase "circle" once on it) flies
  to the nearest point of its circle, then a circle of setpoints (:mod:`autopilot.loiter`:
  the tangent at the circle's speed, a radial correction, the height held) until it has swept
  its turns, and goes on from there.
- DO_JUMP: the mission is walked by :meth:`autopilot.mission.Mission.next_nav` with the jump
  counts, so after a jump the current item (MISSION_CURRENT) is the jump's target. A waypoint
  before a jump is a stop (the next leg is not known ahead).
- DO_ and CONDITION_ items: queued when the mission reaches them and run in order while the
  next navigation item flies; CONDITION_DELAY and CONDITION_YAW hold back the ones after them
  (the delay; until the heading is within 2 degrees). DO_SET_HOME is reported once in
  :attr:`GuidanceStatus.set_home` (lat, lon, alt AMSL) for the vehicle to apply; the vehicle
  says where home is then (:meth:`Guidance.set_home_ned`) and RTL goes there.
- RTL goes to the nearest of home and the rally points (:meth:`Guidance.set_rally`), at the
  return height, and lands there.

Speed limits: horizontal <= the cruise speed (``cruise_speed_mps``, DO_CHANGE_SPEED,
:meth:`Guidance.set_speed`), climb <= ``climb_speed_mps``, descent <= ``descent_speed_mps``. The
path-following command is scaled as a whole (its direction kept) to meet them.

Corners and command rate (:mod:`autopilot.scurve`, jerk-limited waypoint navigation as
ArduPilot's S-curves and PX4's jerk-limited auto trajectory): a waypoint passed without
stopping is flown as the arc tangent to both legs at up to ``corner_blend_m`` (and half of
either leg) from it, at most sqrt(``corner_accel_mps2`` * its radius) fast (WPNAV_ACCEL_C),
its centripetal acceleration fed forward for ``corner_lead_s`` (the MPC holds its setpoint over
its horizon and so lags a turning one); the double circle, a waypoint every 15 degrees, is a
circle again. The velocity command's acceleration is then limited to ``cmd_accel_mps2`` and
its jerk to ``cmd_jerk_mps3`` (WPNAV_JERK; 0: the acceleration alone, as a vector slew). The
double circle's 15 degree kinks stepped the command by 2 v sin(7.5 deg) at every waypoint:
ramped at 1 m/s^2 without a jerk limit, the cyclics moved 0.012-0.013 of their travel per
cycle at 2 m/s with no sensor noise at all; blended, 0.001-0.002. A position hold's horizontal
command near hover (under ``stop_speed_mps``: the takeoff's climb, a hold, the landing's
descent) is the position error's correction, not a path: it is only slewed at
``cmd_accel_mps2``, as ArduPilot's position controller adds its correction to the shaped
target unshaped (jerk-limited, that correction's noise was filtered out of the u excitation
the estimator has near hover, and fault case 1's Xu, stepping in the climb, was reported
2.7 s later).

Heading: this helicopter flies the mission with body velocities at a constant heading -- the
heading it had when the mission started -- like the dissertation's double circle, flown with u and
v while psi is held. An item's yaw (param4, finite) replaces the held heading from that item on.
``yaw_mode="path"`` instead points the nose along the horizontal path velocity. A region of
interest (DO_SET_ROI_LOCATION) points the nose at it every cycle; CONDITION_YAW sets a heading
(absolute or relative, a direction, a rate limit), which replaces the ROI, as an item's yaw
does. The yaw-rate setpoint is a saturated proportional law on the wrapped heading error:
r = clip(yaw_gain * wrap(psi_ref - psi), -yaw_rate_max, yaw_rate_max).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from autopilot import loiter, scurve
from autopilot.lib.frames import ned_to_body
from autopilot.lib.geodesy import ned_to_geodetic
from autopilot.lib.units import M_TO_FT
from autopilot.messages import Setpoint
from autopilot.mission import (
    SPEED_CLIMB,
    SPEED_DESCENT,
    SPEED_HORIZONTAL,
    STOP_KINDS,
    Action,
    ConditionDelay,
    ConditionYaw,
    Mission,
    SetHome,
    SetRoi,
    SpeedChange,
    Waypoint,
)
from autopilot.scurve import sqrt_controller

MissionState = Literal["idle", "active", "paused", "complete"]


def _dot3(a: list[float], x: float, y: float, z: float) -> float:
    """a @ (x, y, z) in plain floats (the three products summed in order, as BLAS's dot of
    3-vectors does: the same float)."""
    return a[0] * x + a[1] * y + a[2] * z


@dataclass(frozen=True)
class GuidanceConfig:
    """Tuning (the WPNAV_ parameters), SI units."""

    cruise_speed_mps: float = 2.0  # WPNAV_SPEED: horizontal speed limit
    climb_speed_mps: float = 1.0  # WPNAV_SPEED_UP
    descent_speed_mps: float = 1.0  # WPNAV_SPEED_DN
    max_speed_mps: float = 10.0  # set_speed / DO_CHANGE_SPEED refuse more
    accept_radius_m: float = 1.0  # WPNAV_RADIUS: default acceptance radius
    accel_mps2: float = 0.5  # WPNAV_ACCEL: horizontal deceleration before a stop
    accel_z_mps2: float = 0.5  # vertical deceleration before a stop
    pos_gain: float = 1.0  # 1/s: position-hold and final-approach gain
    lookahead_m: float = 3.0  # cross-track gain = max(v, min_xtrack_speed) / lookahead
    min_xtrack_speed_mps: float = 0.5
    corner_free_deg: float = 30.0  # turns up to this are flown at full speed
    corner_stop_deg: float = 90.0  # turns from this on stop at the waypoint
    stop_speed_mps: float = 0.3  # a leg from standstill starts at this; a stop is reached below
    takeoff_tol_m: float = 0.2  # takeoff complete within this of the altitude
    min_takeoff_alt_m: float = 2.5  # implicit takeoff's lowest altitude (PX4 MIS_TAKEOFF_ALT)
    land_speed_mps: float = 0.5  # LAND_SPEED_HIGH
    land_speed_low_mps: float = 0.3  # LAND_SPEED below land_low_alt_m
    land_low_alt_m: float = 2.0
    rtl_alt_m: float = 10.0  # RTL_ALT: minimum return height above home
    yaw_gain: float = 1.0  # 1/s
    yaw_rate_max_radps: float = 0.5
    yaw_mode: Literal["hold", "path"] = "hold"
    cmd_accel_mps2: float = 1.0  # the velocity command changes no faster (0: unlimited)
    cmd_jerk_mps3: float = 2.0  # WPNAV_JERK: ... nor its acceleration (0: only cmd_accel)
    corner_accel_mps2: float = 1.0  # WPNAV_ACCEL_C: the speed through a blended corner's arc
    corner_blend_m: float = 5.0  # a corner passed is blended from this far (0: not blended)
    corner_lead_s: float = 0.3  # the arc's centripetal acceleration fed forward times this


@dataclass(frozen=True)
class GuidanceStatus:
    """What guidance is doing, for telemetry (MISSION_CURRENT, MISSION_ITEM_REACHED, ...)."""

    t_s: float
    seq: int  # current mission item (MISSION_CURRENT.seq); 0 without a mission
    phase: str  # idle takeoff waypoint hold loiter circle delay land_approach land rtl_climb
    # rtl_return done
    mission_state: MissionState  # MISSION_CURRENT.mission_state: not started/active/paused/done
    target_ned_m: np.ndarray  # (3,) current target position, m, NED from home
    wp_dist_m: float  # distance to the target, m (3-D)
    xtrack_m: float  # distance from the leg being followed, m (0 when not following a leg)
    reached: tuple[int, ...] = ()  # seqs reached during this update (MISSION_ITEM_REACHED)
    vel_cmd_ned_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))  # before rotation
    yaw_target_rad: float = 0.0
    set_home: tuple[float, float, float] | None = None  # DO_SET_HOME: (lat, lon, alt AMSL)


class Guidance:
    """Mission sequencing and path following for the R-50 (see the module docstring)."""

    def __init__(self, mission: Mission | None = None, config: GuidanceConfig | None = None):
        self.config = config or GuidanceConfig()
        self.set_mission(mission)

    # -- commands --------------------------------------------------------------------------------
    def set_mission(self, mission: Mission | None) -> None:
        """Replace the mission; guidance goes idle (or loiters, if airborne) at its first item."""
        cfg = self.config
        self.mission = mission
        self.cruise_mps = cfg.cruise_speed_mps
        self.climb_mps = cfg.climb_speed_mps
        self.descent_mps = cfg.descent_speed_mps
        self._i = 0  # index into mission.waypoints
        self._jumps: dict[int, int] = {}  # DO_JUMP seq -> times it jumped
        self._actions: list[Action] = []  # DO_ / CONDITION_ items waiting to run
        self._gate: float | None = None  # the running CONDITION_DELAY's end
        self._yaw_wait = False  # a CONDITION_YAW holds the actions back until reached
        self._roi: np.ndarray | None = None  # DO_SET_ROI_LOCATION, NED
        self._yaw_dir = 0  # CONDITION_YAW's direction (0: the shorter way)
        self._yaw_rate: float | None = None  # CONDITION_YAW's rate limit
        self._home_ned = np.zeros(3)  # RTL's home (DO_SET_HOME moves it)
        self._set_home: tuple[float, float, float] | None = None  # to report this update
        self._rally: tuple[np.ndarray, ...] = getattr(self, "_rally", ())
        self._rtl_to = np.zeros(3)  # where this RTL goes (home or a rally point)
        self._circle_angle = 0.0  # loiter_turns: the bearing last update, swept so far
        self._circle_swept = 0.0
        self._circling = False
        self._psi = self._t = 0.0
        self._goto(1)
        self._mission_state: MissionState = "idle"
        self._mode = "idle"  # idle auto loiter rtl land done
        self._sub = ""  # the step of a multi-step phase
        self._origin: np.ndarray | None = None  # start of the current leg (None: where it is)
        self._origin_speed = 0.0  # m/s along the leg at its start (the acceleration ramp)
        self._v_at = 0.0  # the last along-track speed command
        self._vel = np.zeros(3)
        self._target: np.ndarray | None = None  # the resolved target of the current item
        self._hold_until: float | None = None
        self._loiter_pos: np.ndarray | None = None
        self._yaw_ref: float | None = None
        self._landed = True
        self._need_activate = False
        self._implicit_takeoff = False  # climb first (start(auto_takeoff=True) on the ground)
        self._takeoff_to: np.ndarray | None = None  # where that climb goes
        self._reached: list[int] = []
        self._xtrack = 0.0
        self._land_xy = np.zeros(2)
        self._approach_from = self._approach_to = np.zeros(3)
        self._rtl_down = 0.0
        self._rtl_climb_at = self._rtl_from = np.zeros(3)
        self._v_cmd: np.ndarray | None = None  # the last velocity command (NED) and its time
        self._t_cmd = 0.0
        self._shaper = scurve.JerkShaper()  # (cmd_jerk_mps3)
        self._xy_hold = False
        self._blend_in: scurve.Blend | None = None  # the corner the leg starts in (blended)
        self._blend_out: tuple[tuple, scurve.Blend | None] | None = None  # (leg key, its end's)
        # _pass_speed's answer: it depends on the mission, the leg and the speed limit only
        self._pass_cache: tuple[GuidanceConfig, tuple, float] | None = None

    def start(self, auto_takeoff: bool = False) -> tuple[bool, str]:
        """Fly the mission (AUTO / MISSION_START) from the current item; resume if paused.

        A complete mission restarts from its first item. On the ground the current item must be a
        takeoff -- or, with ``auto_takeoff``, a waypoint, which guidance climbs to first (PX4).
        """
        m = self.mission
        if m is None or not m.waypoints:
            return False, "no mission"
        if self._mission_state == "complete":  # from the start, the jump counts too (AP_Mission)
            self._jumps = {}
            if not self._goto(1):
                return False, "no mission"
        kind = m.waypoints[self._i].kind
        self._implicit_takeoff = self._landed and auto_takeoff and kind == "waypoint"
        self._takeoff_to = None
        if self._landed and kind != "takeoff" and not self._implicit_takeoff:
            return False, f"on the ground: item {m.waypoints[self._i].seq} is not a takeoff"
        if self._mission_state == "idle" or self._mode in ("idle", "done"):
            self._yaw_ref = None  # the heading is captured at the next update
        self._mode = "auto"
        self._mission_state = "active"
        self._origin = None
        self._need_activate = True
        return True, ""

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item (MISSION_SET_CURRENT); False if there is no such item.

        Seq 0 (home) means the first item, the jump counts cleared (a restart, as AP_Mission).
        A DO_ item runs, then its following navigation item becomes current. Flying the
        mission, the vehicle turns towards it at once (the leg starts where it is); otherwise
        it is where start() begins.
        """
        m = self.mission
        if m is None or not 0 <= seq < len(m.items):
            return False
        if seq == 0:
            self._jumps = {}
        if not self._goto(max(seq, 1)):
            return False
        if self._mission_state == "complete":
            self._mission_state = "idle"
        if self._mode == "auto":
            self._origin = None
            self._need_activate = True
        return True

    def hold(self, pos_ned_m=None) -> None:
        """Loiter at ``pos_ned_m`` (default: where the vehicle is at the next update)."""
        self._mode = "loiter"
        self._loiter_pos = None if pos_ned_m is None else np.asarray(pos_ned_m, dtype=float)
        if self._mission_state == "active":
            self._mission_state = "paused"

    def rtl(self) -> bool:
        """Return to launch and land. False (ignored) on the ground."""
        if self._landed:
            return False
        self._mode = "rtl"
        self._sub = ""
        if self._mission_state == "active":
            self._mission_state = "paused"
        return True

    def land(self) -> bool:
        """Land where the vehicle is. False (ignored) on the ground."""
        if self._landed:
            return False
        self._mode = "land"
        self._sub = ""
        self._target = None
        if self._mission_state == "active":
            self._mission_state = "paused"
        return True

    def set_speed(self, speed_mps: float, kind: str = SPEED_HORIZONTAL) -> bool:
        """Change the horizontal cruise (or climb / descent) speed limit; False if out of range."""
        if not (math.isfinite(speed_mps) and 0.0 < speed_mps <= self.config.max_speed_mps):
            return False
        if kind == SPEED_HORIZONTAL:
            self.cruise_mps = float(speed_mps)
        elif kind == SPEED_CLIMB:
            self.climb_mps = float(speed_mps)
        elif kind == SPEED_DESCENT:
            self.descent_mps = float(speed_mps)
        else:
            return False
        return True

    def set_rally(self, points_ned_m) -> None:
        """The rally points RTL may go to (NED metres, (3,) each; () for none)."""
        pts = tuple(points_ned_m)
        self._rally = pts if all(isinstance(p, np.ndarray) for p in pts) else tuple(
            np.asarray(p, dtype=float) for p in pts)

    @property
    def rally(self) -> tuple[np.ndarray, ...]:
        return self._rally

    def _goto(self, seq: int) -> bool:
        """Make the navigation item reached walking from seq current, with the actions met on
        the way queued and the jumps counted; False (nothing changes) if the walk ends."""
        m = self.mission
        if m is None:
            return False
        j, actions, jumps = m.next_nav(seq, self._jumps)
        if j is None:
            return False
        self._i, self._jumps = j, jumps
        self._actions, self._gate, self._yaw_wait = list(actions), None, False
        return True

    @property
    def mission_state(self) -> MissionState:
        return self._mission_state

    @property
    def current_seq(self) -> int:
        m = self.mission
        if m is None or not m.waypoints:
            return 0
        return m.waypoints[min(self._i, len(m.waypoints) - 1)].seq

    # -- the loop --------------------------------------------------------------------------------
    def update(self, t_s: float, pos_ned_m, vel_ned_mps, euler_rad,
               landed: bool) -> tuple[Setpoint, GuidanceStatus]:
        """One guidance step: the setpoint for the MPC and the status.

        pos_ned_m (3,) m from home; vel_ned_mps (3,) m/s (the speed a leg starts from when it
        begins where the vehicle is); euler_rad (3,) phi theta psi; landed from the
        estimator / land detector.
        """
        pos = np.asarray(pos_ned_m, dtype=float)
        euler = np.asarray(euler_rad, dtype=float)
        psi = float(euler[2])
        self._landed = bool(landed)
        self._vel = np.asarray(vel_ned_mps, dtype=float)
        self._reached = []
        self._xtrack = 0.0
        self._xy_hold = False  # this cycle's horizontal command is a position hold's
        self._set_home = None
        self._psi, self._t = psi, t_s
        if self._yaw_ref is None:
            self._yaw_ref = psi

        if self._mode == "idle" and not landed:
            self._mode = "loiter"  # airborne without a job: hold where it is
            self._loiter_pos = None
        if self._mode == "auto":
            v = self._auto(t_s, pos, landed)
        elif self._mode == "loiter":
            if self._loiter_pos is None:
                self._loiter_pos = pos.copy()
            self._target = self._loiter_pos
            v = self._hold_at(pos, self._loiter_pos)
        elif self._mode == "rtl":
            v = self._rtl(pos, landed, None)
        elif self._mode == "land":
            v = self._land(pos, landed, None, None)
        else:
            v = np.zeros(3)

        if self._mode in ("idle", "done"):
            v = np.zeros(3)
            self._v_cmd, self._t_cmd = v, t_s
            self._shaper.reset(v, t_s)
            self._yaw_ref = psi
            r = 0.0
            target = pos.copy() if self._target is None else self._target
        else:
            v = self._slew(t_s, self._limited(v))
            roi = None if self._roi is None else loiter.roi_heading(pos, self._roi)
            ff = 0.0  # the ROI's bearing turns as the vehicle moves: fed forward
            if roi is not None and self._roi is not None:
                self._yaw_ref = roi
                ff = loiter.bearing_rate(pos, self._roi, v)
            elif self.config.yaw_mode == "path" and math.hypot(v[0], v[1]) > 0.5 \
                    and self._roi is None:
                self._yaw_ref = math.atan2(v[1], v[0])
            err = loiter.yaw_error(self._yaw_ref, psi, self._yaw_dir)
            lim = self.config.yaw_rate_max_radps
            if self._yaw_rate is not None:
                lim = min(lim, self._yaw_rate)
            r = min(max(self.config.yaw_gain * err + ff, -lim), lim)
            target = pos.copy() if self._target is None else self._target

        # eq. 43: inertial to body (ned_to_body: body_to_ned(euler).T @ v in plain floats)
        u_fps, v_fps, w_fps = (c * M_TO_FT for c in ned_to_body(*euler.tolist(), *v.tolist()))
        sp = Setpoint(t_s, u_fps, v_fps, w_fps, float(r))
        target = np.array(target, dtype=float)
        status = GuidanceStatus(
            t_s=t_s, seq=self.current_seq, phase=self.phase,
            mission_state=self._mission_state, target_ned_m=target,
            wp_dist_m=math.hypot(*(target - pos).tolist()), xtrack_m=self._xtrack,
            reached=tuple(self._reached), vel_cmd_ned_mps=v.copy(),
            yaw_target_rad=float(self._yaw_ref), set_home=self._set_home,
        )
        return sp, status

    def _limited(self, v: np.ndarray) -> np.ndarray:
        return scurve.limit_velocity(v, self.cruise_mps, self.climb_mps, self.descent_mps)

    def _slew(self, t_s: float, v: np.ndarray) -> np.ndarray:
        """The velocity command moved from the last one by at most cmd_accel_mps2 * dt: a
        leg's corner (15 degrees at each waypoint of the double circle: a 0.5 m/s step at
        2 m/s) and the path corrections reach the MPC as ramps, not steps. The first command,
        or one after a gap of more than 0.2 s, is not limited."""
        a = self.config.cmd_accel_mps2
        prev, dt = self._v_cmd, t_s - self._t_cmd
        if a > 0.0 and self.config.cmd_jerk_mps3 > 0.0:
            # (the shaped command within the speed limits too: an along-track ramp's end is a
            # step of its acceleration, which the jerk limit would carry over the limit)
            # (a position hold's horizontal command near hover is feedback, a correction of
            # centimetres per second: its change limited, not its jerk, JerkShaper.step's
            # free_xy; a hold entered at speed brakes jerk-limited)
            slow = self.config.stop_speed_mps
            sv = self._shaper.v
            free = self._xy_hold and math.hypot(v[0], v[1]) <= slow and (
                sv is None or math.hypot(sv[0], sv[1]) <= slow)
            v = self._limited(self._shaper.step(t_s, v, a, self.config.cmd_jerk_mps3,
                                                free_xy=free))
            self._shaper.v = v.copy()
        elif a > 0.0 and prev is not None and 0.0 < dt <= 0.2:
            dv = v - prev
            n = math.hypot(*dv.tolist())  # (plain floats: a 3-vector's norm)
            if n > a * dt:
                v = prev + dv * (a * dt / n)
        elif prev is not None and dt == 0.0:
            v = prev.copy()
        self._v_cmd, self._t_cmd = v, t_s
        return v

    @property
    def phase(self) -> str:
        if self._mode == "auto" and self._implicit_takeoff:
            return "takeoff"
        if self._mode == "auto" and self.mission is not None:
            wp = self.mission.waypoints[self._i]
            if wp.kind == "waypoint":
                return "hold" if self._hold_until is not None else "waypoint"
            if wp.kind in STOP_KINDS:
                return "loiter" if self._hold_until is not None else "waypoint"
            if wp.kind == "loiter_turns":
                return "circle" if self._circling else "waypoint"
            if wp.kind in ("rtl", "land") and self._sub:
                return self._sub
            return wp.kind
        if self._mode in ("rtl", "land"):
            return self._sub or self._mode
        return self._mode

    # -- AUTO ------------------------------------------------------------------------------------
    # What AUTO always has once an item is entered (_activate): a mission, the item's target and
    # the leg's origin. These say so to the type checker (and fail loudly if it ever were not).
    def _mission(self) -> Mission:
        assert self.mission is not None, "AUTO without a mission"
        return self.mission

    def _waypoints(self) -> tuple[Waypoint, ...]:
        return self._mission().waypoints

    def _current_target(self) -> np.ndarray:
        assert self._target is not None, "an item without a target"
        return self._target

    def _leg_origin(self) -> np.ndarray:
        assert self._origin is not None, "a leg without an origin"
        return self._origin

    def _activate(self, pos: np.ndarray) -> None:
        """Enter waypoint self._i: its DO_ items, its yaw, its target."""
        wp = self._waypoints()[self._i]
        if wp.yaw_rad is not None:
            self._fixed_yaw(wp.yaw_rad)
        tgt = np.array(wp.pos_ned_m, dtype=float)
        if wp.here:
            tgt[:2] = pos[:2]
        if wp.alt_here:
            tgt[2] = pos[2]
        self._circling = False
        if wp.kind == "loiter_turns":  # the circle's centre: first to its nearest point
            self._circle_center = tgt.copy()
            tgt[:2] = loiter.circle_entry(tgt[:2], wp.radius_m, pos[:2])
        if self._origin is None:
            self._origin = pos.copy()
            self._origin_speed = float(np.linalg.norm(self._vel))
        self._target = tgt
        self._hold_until = None
        self._sub = ""
        self._need_activate = False
        self._run_actions(self._t, pos)  # the DO_ items before it, in this same cycle

    def _advance(self, pos: np.ndarray, report: bool = True) -> None:
        """Item done: report it, go to the next one (the leg starts at the old target).

        After the last item the mission is complete: done if it ended on the ground, else
        loitering at the last target (as ArduCopter does).
        """
        wps = self._waypoints()
        wp = wps[self._i]
        if report:
            self._reached.append(wp.seq)
        j, actions, jumps = self._mission().next_nav(wp.seq + 1, self._jumps)
        self._jumps = jumps
        # AP_Mission: a new navigation item drops the DO_ items still waiting on a condition
        self._actions, self._gate, self._yaw_wait = list(actions), None, False
        if j is None:
            self._mission_state = "complete"
            if wp.kind in ("land", "rtl"):
                self._mode = "done"
            else:
                self._mode = "loiter"
                self._loiter_pos = self._current_target().copy()
            return
        self._origin = self._current_target().copy() if wp.kind != "loiter_turns" else pos.copy()
        self._origin_speed = self._v_at if wp.kind == "waypoint" and self._hold_until is None \
            and self._mission().flows_on(self._i) else 0.0
        # the corner just entered goes on into the next leg (its second half)
        bo = self._blend_out[1] if self._blend_out is not None else None
        self._blend_in = bo if self._origin_speed > 0.0 and bo is not None \
            and bo.corner == tuple(self._origin.tolist()) else None
        self._i = j
        self._activate(pos)

    def _auto(self, t_s: float, pos: np.ndarray, landed: bool) -> np.ndarray:
        if self._need_activate:
            self._activate(pos)
        self._run_actions(t_s, pos)
        if self._implicit_takeoff:  # PX4: climb where it is to the waypoint's altitude first
            if self._takeoff_to is None:
                origin = self._leg_origin()
                down = min(self._current_target()[2], -self.config.min_takeoff_alt_m)
                self._takeoff_to = np.array([origin[0], origin[1], down])
            if -pos[2] < -self._takeoff_to[2] - self.config.takeoff_tol_m:
                return self._climb(pos, self._takeoff_to)
            self._implicit_takeoff = False  # at altitude: the leg starts here, from a stop
            self._origin = pos.copy()
            self._origin_speed = 0.0
        # several items may complete in one step (a takeoff already at altitude, ...)
        wps = self._waypoints()
        for _ in range(len(wps) + 1):
            if self._mode != "auto":
                return np.zeros(3)
            wp = wps[self._i]
            before = self._i
            if wp.kind == "takeoff":
                v = self._takeoff(pos, wp)
            elif wp.kind == "waypoint" or wp.kind in STOP_KINDS:
                v = self._waypoint(t_s, pos, wp)
            elif wp.kind == "delay":
                v = self._delay(t_s, pos, wp)
            elif wp.kind == "loiter_turns":
                v = self._circle(pos, wp)
            elif wp.kind == "land":
                v = self._land(pos, landed, wp, self._target)
            else:
                v = self._rtl(pos, landed, wp)
            if self._i == before and self._mode == "auto":
                return v
        return np.zeros(3)

    def _takeoff(self, pos: np.ndarray, wp: Waypoint) -> np.ndarray:
        cfg = self.config
        tgt = self._current_target()
        if -pos[2] >= -tgt[2] - cfg.takeoff_tol_m:
            self._advance(pos)
            return np.zeros(3)
        return self._climb(pos, tgt)

    def _climb(self, pos: np.ndarray, tgt: np.ndarray) -> np.ndarray:
        """Vertical climb to tgt holding its north and east, ramped up from the leg's origin."""
        cfg = self.config
        v = self._hold_at(pos, tgt)
        climbed = max(self._leg_origin()[2] - pos[2], 0.0)
        ramp = math.sqrt(cfg.stop_speed_mps**2 + 2.0 * cfg.accel_z_mps2 * climbed)
        v[2] = -min(sqrt_controller(pos[2] - tgt[2], cfg.pos_gain, cfg.accel_z_mps2),
                    self.climb_mps, ramp)
        return v

    def _waypoint(self, t_s: float, pos: np.ndarray, wp: Waypoint) -> np.ndarray:
        tgt = self._current_target()
        if self._hold_until is not None:  # arrived, holding
            if t_s >= self._hold_until:
                self._advance(pos, report=False)  # reported on arrival
                return np.zeros(3)
            return self._hold_at(pos, tgt)
        radius = wp.accept_radius_m or self.config.accept_radius_m
        origin = self._leg_origin()
        v_end = self._pass_speed(self._i, origin)
        stop = v_end <= 0.0
        v, passed = self._follow(pos, origin, tgt, v_end, self._origin_speed,
                                 self._blend_in, self._leg_blend(origin, tgt, stop))
        arrived = math.hypot(*(tgt - pos).tolist()) <= radius and (
            not stop or self._v_at <= self.config.stop_speed_mps)
        if arrived or (passed and not stop):
            if wp.hold_s > 0.0:
                self._reached.append(wp.seq)
                self._hold_until = t_s + wp.hold_s
                return self._hold_at(pos, tgt)
            self._advance(pos)
            return np.zeros(3)
        return v

    # -- path following ----------------------------------------------------------------------------
    def _leg_blend(self, a: np.ndarray, b: np.ndarray, stop: bool) -> scurve.Blend | None:
        """The blend of the corner this leg ends in (None: it stops there, or is not blended);
        computed once per leg."""
        key = (self._i, stop, *a.tolist(), *b.tolist())
        if self._blend_out is not None and self._blend_out[0] == key:
            return self._blend_out[1]
        bl = None
        if not stop and self.config.corner_blend_m > 0.0:
            wps = self._waypoints()
            if self._i + 1 < len(wps) and wps[self._i + 1].kind == "waypoint" \
                    and not wps[self._i + 1].here:
                bl = scurve.corner_blend(a, b, wps[self._i + 1].pos_ned_m,
                                         self.config.corner_blend_m)
        self._blend_out = (key, bl)
        return bl

    def _pass_speed(self, i: int, origin: np.ndarray) -> float:
        """Speed allowed at waypoint i, looking ahead at the stops and corners after it (a
        function of the mission, the leg and the speed limit: computed once per leg)."""
        key = (i, self.cruise_mps, *origin.tolist(), *self._current_target().tolist())
        c = self._pass_cache
        if c is not None and c[0] is self.config and c[1] == key:  # (the config is replaced
            return c[2]  # whole when a WPNAV_ parameter changes)
        v = scurve.pass_speed(self._mission(), i, self._current_target() - origin,
                              self.cruise_mps, self.config)
        self._pass_cache = (self.config, key, v)
        return v

    def _follow(self, pos: np.ndarray, a: np.ndarray, b: np.ndarray, v_end: float,
                v_start: float = 0.0, blend_in: scurve.Blend | None = None,
                blend_out: scurve.Blend | None = None) -> tuple[np.ndarray, bool]:
        """Command along the leg a -> b, leaving a at v_start, passing b at v_end (0: stop at b).

        The along-track speed is the least of: the path speed at the limits, the deceleration
        profile into b, and the acceleration ramp out of a (from max(v_start, stop_speed_mps) at
        ``accel_mps2``), so a stop-and-go corner does not step the command.

        Within a blended corner's reach of a (blend_in, the corner at a) or of b (blend_out)
        the reference is the corner's arc (:func:`autopilot.scurve.blend_reference`): the
        speed along its tangent, the correction towards its nearest point.

        Returns (NED velocity, whether the along-track progress has passed b).
        """
        cfg = self.config
        # the leg's geometry and the command in plain floats (3-vectors: numpy's per-call
        # cost is most of the work)
        ax, ay, az = a.tolist()
        sx, sy, sz = b[0] - ax, b[1] - ay, b[2] - az
        length = math.sqrt(sx * sx + sy * sy + sz * sz)
        if length < 1e-6:
            return self._hold_at(pos, b), True
        tx, ty, tz = sx / length, sy / length, sz / length
        px, py, pz = pos.tolist()
        s = (px - ax) * tx + (py - ay) * ty + (pz - az) * tz
        c = min(max(s, 0.0), length)
        ex, ey, ez = ax + c * tx - px, ay + c * ty - py, az + c * tz - pz
        self._xtrack = math.sqrt(ex * ex + ey * ey + ez * ez)
        remaining = length - s
        # the path speed that puts the horizontal (or vertical) component at its limit
        th = math.hypot(tx, ty)
        vz_lim = self.climb_mps if tz < 0.0 else self.descent_mps
        v_path = min(self.cruise_mps / th if th > 1e-9 else math.inf,
                     vz_lim / abs(tz) if abs(tz) > 1e-9 else math.inf)
        if v_end <= 0.0:
            k = cfg.pos_gain
            acc = cfg.accel_mps2 if th >= abs(tz) else cfg.accel_z_mps2
            v_at = min(v_path, sqrt_controller(remaining, k, acc))
        else:
            v_at = min(v_path, math.sqrt(v_end**2 + 2.0 * cfg.accel_mps2 * max(remaining, 0.0)))
        v0 = max(v_start, cfg.stop_speed_mps)
        v_at = min(v_at, math.sqrt(v0 * v0 + 2.0 * cfg.accel_mps2 * max(s, 0.0)))
        self._v_at = v_at
        bl = None
        if blend_out is not None and s > length - blend_out.d_m:
            bl = blend_out
        elif blend_in is not None and s < blend_in.d_m and blend_in.corner == (ax, ay, az) \
                and _dot3(blend_in.t_out.tolist(), tx, ty, tz) > 1.0 - 1e-9:
            bl = blend_in
        ref = None if bl is None else scurve.blend_reference_f(bl, px, py, pz)
        lx = ly = lz = 0.0
        if ref is not None and bl is not None:
            (qx, qy, qz), (tx, ty, tz) = ref
            ex, ey, ez = qx - px, qy - py, qz - pz  # q - pos
            self._xtrack = math.sqrt(ex * ex + ey * ey + ez * ez)
            # the turn's lead: the centripetal acceleration times corner_lead_s, towards the
            # centre (the MPC holds its setpoint over the horizon and lags a turning one)
            k = cfg.corner_lead_s * v_at * v_at / (bl.radius_m * bl.radius_m)
            ox, oy, oz = bl.center.tolist()
            lx, ly, lz = k * (ox - qx), k * (oy - qy), k * (oz - qz)  # k (center - q)
        k_xt = max(abs(v_at), cfg.min_xtrack_speed_mps) / cfg.lookahead_m
        cx, cy, cz = k_xt * ex, k_xt * ey, k_xt * ez
        nc = math.sqrt(cx * cx + cy * cy + cz * cz)
        if nc > self.cruise_mps:
            f = self.cruise_mps / nc
            cx, cy, cz = cx * f, cy * f, cz * f
        return np.array([v_at * tx + cx + lx, v_at * ty + cy + ly, v_at * tz + cz + lz]), \
            s >= length

    def _hold_at(self, pos: np.ndarray, tgt: np.ndarray) -> np.ndarray:
        """Position hold: sqrt controller on the horizontal and the vertical errors."""
        cfg = self.config
        self._xy_hold = True
        err = tgt - pos
        eh = math.hypot(err[0], err[1])
        v = np.zeros(3)
        if eh > 1e-9:
            v[:2] = err[:2] / eh * sqrt_controller(eh, cfg.pos_gain, cfg.accel_mps2)
        v[2] = sqrt_controller(err[2], cfg.pos_gain, cfg.accel_z_mps2)
        return v

    # -- land and RTL ------------------------------------------------------------------------------
    def _land(self, pos: np.ndarray, landed: bool, wp: Waypoint | None,
              tgt: np.ndarray | None) -> np.ndarray:
        """Fly to above the landing point at the current height, then descend until landed."""
        cfg = self.config
        if not self._sub:
            if tgt is None:
                tgt = np.array([pos[0], pos[1], 0.0])
            self._land_xy = tgt[:2].copy()
            far = math.hypot(*(tgt[:2] - pos[:2])) > cfg.accept_radius_m
            self._sub = "land_approach" if far else "land"
            self._approach_from = pos.copy()
            self._approach_to = np.array([tgt[0], tgt[1], pos[2]])
        if self._sub == "land_approach":
            self._target = self._approach_to
            v, _ = self._follow(pos, self._approach_from, self._approach_to, 0.0)
            if math.hypot(*(self._approach_to[:2] - pos[:2])) <= cfg.accept_radius_m:
                self._sub = "land"
            else:
                return v
        self._target = np.array([self._land_xy[0], self._land_xy[1], 0.0])
        if landed:
            self._sub = ""
            if wp is not None:
                self._advance(pos)  # the mission goes on (or is complete, and done)
            else:
                self._mode = "done"  # a commanded land or RTL: the mission stays paused
            return np.zeros(3)
        v = self._hold_at(pos, np.array([self._land_xy[0], self._land_xy[1], pos[2]]))
        height = -pos[2]
        v[2] = cfg.land_speed_mps if height > cfg.land_low_alt_m else cfg.land_speed_low_mps
        return v

    def _rtl(self, pos: np.ndarray, landed: bool, wp: Waypoint | None) -> np.ndarray:
        """Climb to max(height, rtl_alt_m), fly to above home, land."""
        cfg = self.config
        if not self._sub:
            self._rtl_to = self._rtl_point(pos)
            self._rtl_down = min(pos[2], -cfg.rtl_alt_m)
            self._rtl_climb_at = np.array([pos[0], pos[1], self._rtl_down])
            self._sub = "rtl_climb"
        if self._sub == "rtl_climb":
            self._target = self._rtl_climb_at
            if pos[2] <= self._rtl_down + cfg.takeoff_tol_m:
                self._sub = "rtl_return"
                self._rtl_from = np.array([pos[0], pos[1], self._rtl_down])
            else:
                v = self._hold_at(pos, self._rtl_climb_at)
                v[2] = -min(sqrt_controller(pos[2] - self._rtl_down, cfg.pos_gain,
                                            cfg.accel_z_mps2), self.climb_mps)
                return v
        if self._sub == "rtl_return":
            to = self._rtl_to
            home_above = np.array([to[0], to[1], self._rtl_down])
            self._target = home_above
            if math.hypot(pos[0] - to[0], pos[1] - to[1]) > cfg.accept_radius_m:
                v, _ = self._follow(pos, self._rtl_from, home_above, 0.0)
                return v
            self._sub = ""  # landing at home: _land keeps its own sub-step ("land") from here
        return self._land(pos, landed, wp, np.array([self._rtl_to[0], self._rtl_to[1], 0.0]))

    def _rtl_point(self, pos: np.ndarray) -> np.ndarray:
        """The nearest (horizontally) of home and the rally points (ArduPilot's RTL with
        RALLY_INCL_HOME)."""
        best = self._home_ned
        for p in self._rally:
            if math.hypot(*(p[:2] - pos[:2])) < math.hypot(*(best[:2] - pos[:2])):
                best = p
        return best.copy()

    # -- the mission's loiters, DO_ and CONDITION_ items ---------------------------------------
    def _delay(self, t_s: float, pos: np.ndarray, wp: Waypoint) -> np.ndarray:
        """NAV_DELAY: hold where the item began for its time."""
        tgt = self._current_target()
        if self._hold_until is None:
            self._hold_until = t_s + wp.hold_s
        if t_s >= self._hold_until:
            self._advance(pos)
            return np.zeros(3)
        return self._hold_at(pos, tgt)

    def _circle(self, pos: np.ndarray, wp: Waypoint) -> np.ndarray:
        """NAV_LOITER_TURNS: to the circle's nearest point (a stop), then round it."""
        cfg = self.config
        center = self._circle_center
        if not self._circling:
            tgt = self._current_target()
            v, _ = self._follow(pos, self._leg_origin(), tgt, 0.0, self._origin_speed)
            if np.linalg.norm(tgt - pos) > cfg.accept_radius_m:
                return v
            self._circling = True
            self._circle_angle = loiter.circle_angle(center[:2], pos[:2])
            self._circle_swept = 0.0
        angle = loiter.circle_angle(center[:2], pos[:2])
        self._circle_swept += loiter.swept(self._circle_angle, angle, wp.ccw)
        self._circle_angle = angle
        if self._circle_swept >= 2.0 * math.pi * wp.turns:
            self._target = pos.copy()  # the next leg starts where the circle ends
            self._advance(pos)
            return np.zeros(3)
        speed = loiter.circle_speed(wp.radius_m, self.cruise_mps, cfg.accel_mps2)
        self._target = center
        return loiter.circle_command(center, wp.radius_m, wp.ccw, speed, pos, cfg.pos_gain)

    def _fixed_yaw(self, yaw_rad: float, direction: int = 0,
                   rate: float | None = None) -> None:
        """A heading target (an item's yaw, CONDITION_YAW): the ROI is over."""
        self._roi = None
        self._yaw_ref, self._yaw_dir, self._yaw_rate = yaw_rad, direction, rate

    def _run_actions(self, t_s: float, pos: np.ndarray) -> None:
        """Run the queued DO_ items in order until one waits (a CONDITION_ item not done)."""
        while self._actions:
            a = self._actions[0]
            if isinstance(a, ConditionDelay):
                if self._gate is None:
                    self._gate = t_s + a.delay_s
                if t_s < self._gate:
                    return
                self._gate = None
            elif isinstance(a, ConditionYaw):
                if not self._yaw_wait:
                    ref = self._yaw_ref if self._yaw_ref is not None else self._psi
                    yaw, d = loiter.fixed_yaw_target(a.angle_rad, a.relative, a.direction, ref)
                    self._fixed_yaw(yaw, d, a.rate_radps)
                    self._yaw_wait = True
                if abs(loiter.yaw_error(self._yaw_ref or 0.0, self._psi, 0)) \
                        > loiter.YAW_REACHED_RAD:
                    return
                self._yaw_wait = False
                self._yaw_dir = 0
            elif isinstance(a, SpeedChange):
                self.set_speed(a.speed_mps, a.kind)
            elif isinstance(a, SetRoi):
                self._roi = None if a.pos_ned_m is None else np.array(a.pos_ned_m)
                self._yaw_dir, self._yaw_rate = 0, None
            elif isinstance(a, SetHome):
                self._do_set_home(a, pos)
            self._actions.pop(0)

    def _do_set_home(self, a: SetHome, pos: np.ndarray) -> None:
        """DO_SET_HOME is the vehicle's to apply (it owns home): reported in the status; the
        vehicle says where home is then with :meth:`set_home_ned`."""
        m = self._mission()
        if a.lat_lon_alt is None:
            lat, lon, alt = ned_to_geodetic(pos, m.home_lat_deg, m.home_lon_deg, m.home_alt_m)
        else:
            lat, lon, alt = a.lat_lon_alt
        self._set_home = (float(lat), float(lon), float(alt))

    def set_home_ned(self, pos_ned_m) -> None:
        """Where home is in this frame (NED metres), as the vehicle holds it: RTL goes there."""
        self._home_ned = np.asarray(pos_ned_m, dtype=float).copy()
