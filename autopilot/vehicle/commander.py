"""The commander: arming and its pre-arm checks, the flight modes, the land detector and the
failsafes, as a pure state machine (PX4's commander and its failsafe; ArduCopter's AP_Arming,
land_detector.cpp and events.cpp).

No sockets, no clocks, no MAVLink objects: time and state come in as arguments, decisions go
out as a :class:`Decision` -- accepted or refused and why, the STATUSTEXTs to send (in order),
and what guidance must do (:class:`NavAction`). The vehicle (:mod:`autopilot.vehicle.actions`)
feeds it and carries its decisions out; tests/test_commander.py drives it step by step.

Two clocks, as the vehicle has them: the land detector counts control cycles (``cycle_s`` of
simulation time per :meth:`Commander.detect_landed`), the link failsafes compare wall-clock
times they are given (heartbeats and plant messages are wall-clock events); the GCS failsafe's
hold before returning home is in simulation time.

Arming (``arm``, ``disarm``). Refused unless the pre-arm checks pass (``prearm``, ArduPilot-style
"PreArm: ..." reasons, in this order: a navigation solution from the plant, on the ground, an
estimate, a consistent estimator), unless forced. Disarming in the air is refused unless forced
(MAV_CMD_COMPONENT_ARM_DISARM param2 = 21196, as ArduPilot and PX4). Arming in AUTO.MISSION
starts the mission (PX4: takes off by itself).

Modes (``request_mode``, then ``enter_mode``): RTL and LAND are refused on the ground; LOITER,
POSCTL and GUIDED hold the position in the air; AUTO.MISSION loads the mission when none is
loaded (or the last one is complete) and starts it when armed; AUTO.TAKEOFF is a takeoff to
WPNAV_RTL_ALT.

Land detector (``detect_landed``, once a control cycle). Landed -> flying: above the lift-off
height for 0.3 s, or above three times it at once; the lift-off height is 0.3 m armed and 1 m
disarmed (ArduCopter and PX4 hold "landed" while disarmed: 0.3 m alone is crossed by the
plant's altitude noise every few seconds on the ground). Flying -> landed: below 0.15 m and
slower than 0.2 m/s vertically for 0.5 s. A mission complete and landed disarms.
Before that, ground contact (PX4's first stage, "ground_contact", before "maybe_landed"):
landing, below 0.5 m, a descent flown, and then for 0.2 s the vertical speed under half the
descent guidance asks for (at most 0.2 m/s). The estimator then holds the states as on the
ground (``resting``): the ground has stopped the descent the model still predicts. Without it,
over MAVLink, the filter's model of a faulted helicopter (Xu 3.0) ran its velocity estimate
away from the measured zero while the land detector waited for a quiet altitude, the
controller put the cyclics at their stops on the ground, and one flight in three rolled over.
Taking off, once the climb has begun the states are not held again until the vehicle settles
back as a landing would, or is disarmed (``resting``).

Failsafes. GCS link (``gcs_link``; FS_GCS_ENABLE, armed and flying, and only once a ground
station has been heard: flying from a script is allowed): no GCS heartbeat for FS_GCS_TIMEOUT
holds the position (AUTO.LOITER); still lost FS_GCS_HOLD later (and still loitering), returns to
launch; a heartbeat again ends the failsafe (the mode stays). Plant link (``plant_link``): no
message for FS_PLANT_TIMEOUT is reported (and refuses arming) until the plant is heard again.
Estimator (``ekf_health``, flying): the windowed mean NIS inconsistent (autopilot.fault_monitor,
over FS_EKF_TIME) and above FS_EKF_NIS is reported (SYS_STATUS AHRS unhealthy, arming refused).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum, IntEnum
from typing import Any, Protocol

from autopilot.fault_monitor import NisMonitor

# The land detector (module docstring)
ON_GROUND_ALT_M = 0.15  # below this ...
ON_GROUND_VZ_MPS = 0.2  # ... and slower than this vertically ...
LANDED_CONFIRM_S = 0.5  # ... for this long: landed
LIFT_OFF_ARMED_M = 0.3  # landed, armed: above this ...
LIFT_OFF_DISARMED_M = 1.0  # ... (disarmed: 10 sigma of the plant's default altitude noise) ...
LIFT_OFF_CONFIRM_S = 0.3  # ... for this long, ...
LIFT_OFF_CLEAR = 3.0  # ... or above this many times it at once: flying
GROUND_CONTACT_ALT_M = 0.5  # landing, below this ...
GROUND_CONTACT_SPEED_FRAC = 0.5  # ... slower than this fraction of the descent asked for ...
GROUND_CONTACT_S = 0.2  # ... for this long: ground contact
# The landing's "slower than": than ON_GROUND_VZ_MPS plus this many standard deviations of
# the vertical speed's correction (a frozen w rebuilt from the height fixes reads 0.1-0.4 m/s
# of noise at rest, and a landing with it was never confirmed: the mission never ended); 0
# with sound readings. Not the ground contact's (resting the states early, a frozen u slid
# 0.35 m sideways touching down)
VZ_SD_K = 3.0

# Near the ground the flight core is told so (pure functions of the navigation altitude and
# guidance's phase, the vehicle's loop and the in-process flights alike)
NEAR_GROUND_M = 3.0  # below this, or landing, idle or done: no probing signal
GROUND_EFFECT_M = 1.0  # below this touching down: the parameters are held
NEAR_GROUND_PHASES = ("land", "land_approach", "idle", "done")
# Not the take-off's first metre: held there, the detection campaign's false reports went (short,
# seed 13: precision 83 % -> 100 %), but fault case 1 (Xu 3.0 at 5 s) lost the few hundredths
# of Xu the take-off had taught and its report came 5.6 s after the onset instead of 2.3, the
# estimate 12 % low at 60 s (at a steady airspeed Xu trades with the along-track wind)
GROUND_EFFECT_PHASES = ("land", "land_approach")


def near_ground(alt_m: float, phase: str) -> bool:
    """No probing signal (persistent excitation) this close to the ground, nor while landing."""
    return alt_m < NEAR_GROUND_M or phase in NEAR_GROUND_PHASES


def in_ground_effect(alt_m: float, phase: str) -> bool:
    """Touching down below GROUND_EFFECT_M: the flight core estimates the states but holds the
    parameters (its freeze_theta). The ground effect, the skids' contact and the touchdown's
    jolt are not in the model, and the land detector confirms a landing only 0.5 s after the
    touchdown."""
    return alt_m < GROUND_EFFECT_M and phase in GROUND_EFFECT_PHASES


# FENCE_ACTION -> the mode a breach switches to (ArduCopter's: 3 SmartRTL-or-RTL and 5
# SmartRTL-or-land are RTL here, 4 brake-or-land is a hold); 0 reports only
FENCE_MODES = {1: "AUTO.RTL", 2: "AUTO.LAND", 3: "AUTO.RTL", 4: "AUTO.LOITER", 5: "AUTO.RTL"}
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: arm or disarm whatever the checks
NIS_DOF = 8  # the estimator's measurement dimension (autopilot.estimation)


class Severity(IntEnum):
    """A STATUSTEXT's severity, with MAV_SEVERITY's values."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class LandedState(IntEnum):
    """EXTENDED_SYS_STATE.landed_state, with MAV_LANDED_STATE's values."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class NavAction(Enum):
    """What guidance must do for a decision (the vehicle does it)."""

    HOLD = "hold"  # hold the current position
    RTL = "rtl"  # return to launch
    LAND = "land"  # land here
    MISSION = "mission"  # load the mission if none is loaded or it is complete; start if armed
    TAKEOFF = "takeoff"  # take off to WPNAV_RTL_ALT (a mode request for AUTO.TAKEOFF)


@dataclass(frozen=True)
class Notice:
    """A STATUSTEXT to send."""

    text: str
    severity: Severity = Severity.INFO


@dataclass(frozen=True)
class Decision:
    """What the commander decided: accepted (``ok``) or refused and why; the notices to send in
    order; what guidance must do first (None: nothing)."""

    ok: bool = True
    why: str = ""
    notices: tuple[Notice, ...] = ()
    nav: NavAction | None = None

    @property
    def texts(self) -> list[str]:
        return [n.text for n in self.notices]


NOTHING = Decision()


def refused(why: str) -> Decision:
    return Decision(False, why)


class _Params(Protocol):  # a ParamStore, or a dict of the FS_ parameters
    def __getitem__(self, name: str, /) -> Any: ...


@dataclass(frozen=True)
class CommanderConfig:
    """The commander's thresholds: the FS_ parameters (autopilot.ap_params) and the cycle."""

    cycle_s: float = 0.02  # one control cycle (the land detector's step)
    gcs_enable: bool = True  # FS_GCS_ENABLE
    gcs_timeout_s: float = 5.0  # FS_GCS_TIMEOUT
    gcs_hold_s: float = 10.0  # FS_GCS_HOLD
    plant_timeout_s: float = 2.0  # FS_PLANT_TIMEOUT
    ekf_nis: float = 60.0  # FS_EKF_NIS
    ekf_window_s: float = 2.0  # FS_EKF_TIME

    @staticmethod
    def from_params(p: _Params, cycle_s: float) -> CommanderConfig:
        return CommanderConfig(cycle_s=cycle_s, gcs_enable=bool(p["FS_GCS_ENABLE"]),
                               gcs_timeout_s=p["FS_GCS_TIMEOUT"], gcs_hold_s=p["FS_GCS_HOLD"],
                               plant_timeout_s=p["FS_PLANT_TIMEOUT"], ekf_nis=p["FS_EKF_NIS"],
                               ekf_window_s=p["FS_EKF_TIME"])


@dataclass(frozen=True)
class Readiness:
    """What the pre-arm checks need to know that the commander does not track itself."""

    navigation: bool  # a navigation solution (a measurement) has come from the plant
    estimator: bool  # the last estimate exists and is finite


class LandDetector:
    """Landed or flying, from the altitude and the vertical speed, once a control cycle."""

    def __init__(self, cycle_s: float) -> None:
        self.cycle_s = cycle_s
        self.landed = True
        self.state = LandedState.ON_GROUND
        self.landed_for = 0.0  # flying: time on the ground so far
        self.above_for = 0.0  # landed: time above the lift-off height so far
        self.climbing = False  # this cycle's vertical speed says it is rising
        self.contact_for = 0.0  # landing: time the descent has stood still so far
        self.descended = False  # landing: the descent asked for has been flown
        self.ground_contact = False
        self.lifting = False  # armed on the ground, a climb begun: until it settles back
        self.settle_for = 0.0  # lifting: time back on the ground, low and slow, so far

    def update(self, alt_m: float, vz_mps: float, armed: bool, phase: str,
               descent_mps: float = 0.0, vz_sd_mps: float = 0.0) -> LandedState:
        """One cycle: alt_m above home, vz_mps down; ``phase`` is guidance's (the last one),
        ``descent_mps`` the vertical speed it asked for (down; the last cycle's setpoint);
        ``vz_sd_mps`` what a corrected velocity reading adds to vz_mps's uncertainty
        (FlightCore.vertical_speed_sd; VZ_SD_K)."""
        allow = VZ_SD_K * vz_sd_mps
        on_ground_now = alt_m < ON_GROUND_ALT_M and abs(vz_mps) < ON_GROUND_VZ_MPS + allow
        landing = not self.landed and phase in ("land", "land_approach")
        slow = min(ON_GROUND_VZ_MPS, GROUND_CONTACT_SPEED_FRAC * descent_mps)
        # a descent that stops, not one yet to begin (a LAND from a hover below 0.5 m: held at
        # rest there, the controller would drive the collective down and drop it)
        self.descended = landing and (self.descended or vz_mps > max(slow, 0.05))
        if self.descended and alt_m < GROUND_CONTACT_ALT_M and abs(vz_mps) < slow:
            self.contact_for += self.cycle_s
        else:
            self.contact_for = 0.0
        self.ground_contact = self.contact_for >= GROUND_CONTACT_S - 1e-9
        lift_off_m = LIFT_OFF_ARMED_M if armed else LIFT_OFF_DISARMED_M
        self.climbing = vz_mps < -ON_GROUND_VZ_MPS
        if not self.landed or not armed:
            self.lifting = False
        elif self.climbing:
            self.lifting, self.settle_for = True, 0.0
        elif self.lifting:  # an aborted take-off rests again once settled as a landing is
            self.settle_for = self.settle_for + self.cycle_s if on_ground_now else 0.0
            self.lifting = self.settle_for < LANDED_CONFIRM_S - 1e-9
        if self.landed:
            # above it for 0.3 s (a single noisy sample at 3 sigma is not a lift-off: armed on
            # the ground it refused a disarm "in the air" now and then), or clearly above it
            self.above_for = self.above_for + self.cycle_s if alt_m > lift_off_m else 0.0
            if self.above_for >= LIFT_OFF_CONFIRM_S or alt_m > LIFT_OFF_CLEAR * lift_off_m:
                self.landed = False
                self.landed_for = 0.0
                self.above_for = 0.0
        elif on_ground_now:
            self.landed_for += self.cycle_s
            if self.landed_for >= LANDED_CONFIRM_S:
                self.landed = True
        else:
            self.landed_for = 0.0
        if self.landed:
            self.state = LandedState.ON_GROUND
        elif phase == "takeoff":
            self.state = LandedState.TAKEOFF
        elif phase in ("land", "land_approach"):
            self.state = LandedState.LANDING
        else:
            self.state = LandedState.IN_AIR
        return self.state

    @property
    def resting(self) -> bool:
        """Landed and not rising: the states are known to be zero (the estimator may hold
        them). A lift-off is confirmed LIFT_OFF_CONFIRM_S after the climb begins; the states
        are not held meanwhile (held, the controller saw w = 0 while the helicopter rose at
        4 m/s, and drove the collective to its stop); nor once the climb has begun, until it
        settles back as a landing would (the rise's first 0.3 m at 0.25 m/s, read with 0.05 m/s
        of noise, came under "rising" now and then: each time the estimator's states went back
        to zero, the collective jumped and the wind estimate took 3 ft/s). Ground contact,
        before the landing is confirmed, rests too (module docstring)."""
        return (self.landed and not self.climbing and not self.lifting) or self.ground_contact


class Commander:
    """Arming, modes, the land detector and the failsafes of one vehicle (module docstring).

    State: ``armed``, ``mode``, ``landed`` (and ``landed_state``), ``plant_lost``,
    ``gcs_failsafe``, ``ekf_bad_since`` (simulation time the estimator went bad, or None).
    """

    def __init__(self, config: CommanderConfig | None = None) -> None:
        self.config = config or CommanderConfig()
        self.armed = False
        self.mode = "AUTO.LOITER"
        self.land = LandDetector(self.config.cycle_s)
        self.plant_lost = False
        self.gcs_failsafe = False
        self.gcs_failsafe_since = 0.0  # simulation time the GCS failsafe began
        self.ekf_bad_since: float | None = None
        self.fence_breached: tuple[str, ...] = ()  # the fences breached last cycle
        self.reset_ekf_monitor()

    @property
    def landed(self) -> bool:
        return self.land.landed

    @landed.setter
    def landed(self, value: bool) -> None:
        self.land.landed = value

    @property
    def resting(self) -> bool:
        return self.land.resting

    @property
    def landed_state(self) -> LandedState:
        return self.land.state

    def reconfigure(self, config: CommanderConfig) -> None:
        """New thresholds (a FS_ parameter changed). A new NIS window (FS_EKF_TIME) takes
        :meth:`reset_ekf_monitor`."""
        self.config = config
        self.land.cycle_s = config.cycle_s

    def reset_ekf_monitor(self) -> None:
        """A fresh NIS window (a new estimator); whether the estimator is bad is kept."""
        self.ekf_monitor = NisMonitor(dof=NIS_DOF, window_s=self.config.ekf_window_s)

    # -- arming --------------------------------------------------------------------------
    def prearm(self, ready: Readiness) -> str:
        """'' when arming is allowed, else the reason (ArduPilot-style 'PreArm: ...')."""
        if not ready.navigation or self.plant_lost:
            return "PreArm: no navigation solution from the plant"
        if not self.landed:
            return "PreArm: not on the ground"
        if not ready.estimator:
            return "PreArm: estimator not ready"
        if self.ekf_bad_since is not None:
            return "PreArm: estimator inconsistent (NIS)"
        return ""

    def arm(self, ready: Readiness, force: bool = False) -> Decision:
        """Arm, if the pre-arm checks pass (or ``force``). Arming in AUTO.MISSION asks for the
        mission to start (NavAction.MISSION: the vehicle says "mission not started" if not)."""
        if self.armed:
            return NOTHING
        why = "" if force else self.prearm(ready)
        if why:
            return refused(why)
        self.armed = True
        return Decision(notices=(Notice("armed"),),
                        nav=NavAction.MISSION if self.mode == "AUTO.MISSION" else None)

    def disarm(self, force: bool = False) -> Decision:
        """Disarm, on the ground (or ``force``: in the air too)."""
        if not self.armed:
            return NOTHING
        if not self.landed and not force:
            return refused(f"in the air (force with param2 = {FORCE_MAGIC})")
        self.armed = False
        return Decision(notices=(Notice("disarmed"),))

    # -- modes ---------------------------------------------------------------------------
    def request_mode(self, name: str) -> Decision:
        """Whether mode ``name`` can be entered, and what guidance must do for it. The vehicle
        does that, and then (if it worked) calls :meth:`enter_mode`; for NavAction.TAKEOFF it
        takes off instead (:meth:`takeoff_check`, :meth:`took_off`)."""
        if name == "AUTO.MISSION":
            return Decision(nav=NavAction.MISSION)
        if name in ("AUTO.LOITER", "POSCTL", "GUIDED"):  # GUIDED: ArduCopter's, holds here
            return NOTHING if self.landed else Decision(nav=NavAction.HOLD)
        if name in ("AUTO.RTL", "AUTO.LAND"):
            if self.landed:
                return refused("on the ground")
            return Decision(nav=NavAction.RTL if name == "AUTO.RTL" else NavAction.LAND)
        if name == "AUTO.TAKEOFF":
            return Decision(nav=NavAction.TAKEOFF)
        return NOTHING

    def enter_mode(self, name: str, announce: bool = True) -> Decision:
        """The mode is now ``name`` (announced with "mode NAME" when it changed)."""
        if name == self.mode:
            return NOTHING
        self.mode = name
        return Decision(notices=(Notice(f"mode {name}"),) if announce else ())

    def set_mode(self, name: str) -> Decision:
        """request_mode then enter_mode, for the modes whose guidance cannot fail (HOLD, RTL,
        LAND, or nothing): the guidance action and the notices in one decision."""
        req = self.request_mode(name)
        if not req.ok or req.nav in (NavAction.MISSION, NavAction.TAKEOFF):
            return req
        return Decision(notices=self.enter_mode(name).notices, nav=req.nav)

    def takeoff_check(self, alt_m: float) -> Decision:
        """Whether a takeoff to alt_m (m above home) may start now."""
        if not self.armed:
            return refused("not armed")
        if not self.landed:
            return refused("already flying")
        if not (0.5 <= alt_m <= 500):
            return refused(f"takeoff altitude {alt_m} m out of [0.5, 500]")
        return NOTHING

    def took_off(self, alt_m: float) -> Decision:
        """Guidance started the takeoff: the mode is AUTO.TAKEOFF."""
        self.mode = "AUTO.TAKEOFF"
        return Decision(notices=(Notice(f"takeoff to {alt_m:g} m"),))

    # -- the land detector ---------------------------------------------------------------
    def detect_landed(self, alt_m: float, vz_mps: float, phase: str,
                      descent_mps: float = 0.0, vz_sd_mps: float = 0.0) -> LandedState:
        """One control cycle of the land detector (module docstring)."""
        return self.land.update(alt_m, vz_mps, self.armed, phase, descent_mps, vz_sd_mps)

    def mission_progress(self, mission_complete: bool) -> Decision:
        """After a cycle: a mission complete and landed disarms."""
        if not (self.armed and self.landed and mission_complete):
            return NOTHING
        d = self.disarm()
        return Decision(notices=(*d.notices, Notice("mission complete, landed")))

    # -- restarts ------------------------------------------------------------------------
    def in_air_restart(self, alt_m: float) -> Decision:
        """This process started while the plant was already flying: armed at once (disarming
        would drop the helicopter), holding the position (AUTO.LOITER)."""
        self.land.landed = False
        self.land.landed_for = 0.0
        self.armed = True
        self.mode = "AUTO.LOITER"
        return Decision(notices=(Notice(f"in-air restart at {alt_m:.1f} m: armed, holding "
                                        "position", Severity.CRITICAL),), nav=NavAction.HOLD)

    def plant_restarted(self) -> None:
        """The plant restarted its simulation (its time went back): on the ground, disarmed."""
        self.armed = False
        self.land.landed = True

    # -- failsafes -----------------------------------------------------------------------
    def gcs_link(self, now_s: float, last_heartbeat_s: float, t_s: float | None) -> Decision:
        """The GCS-loss failsafe, at wall time now_s, the last GCS heartbeat at
        last_heartbeat_s (wall, -inf: never), t_s the simulation time (None: no state yet)."""
        cfg = self.config
        if not cfg.gcs_enable or not self.armed or self.landed:
            return NOTHING
        if last_heartbeat_s == -math.inf:
            return NOTHING  # never had a GCS: flying from a script is allowed
        lost = now_s - last_heartbeat_s > cfg.gcs_timeout_s
        if lost and not self.gcs_failsafe:
            self.gcs_failsafe = True
            self.gcs_failsafe_since = t_s if t_s is not None else 0.0
            self.mode = "AUTO.LOITER"
            return Decision(notices=(Notice("GCS link lost: holding", Severity.CRITICAL),),
                            nav=NavAction.HOLD)
        if lost and self.gcs_failsafe and self.mode == "AUTO.LOITER" and t_s is not None and \
                t_s - self.gcs_failsafe_since >= cfg.gcs_hold_s:
            d = self.set_mode("AUTO.RTL")
            return Decision(notices=(*d.notices, Notice("GCS link lost: returning to launch",
                                                        Severity.CRITICAL)), nav=d.nav)
        if not lost and self.gcs_failsafe:
            self.gcs_failsafe = False
            return Decision(notices=(Notice("GCS link back", Severity.NOTICE),))
        return NOTHING

    def fence_breach(self, breaches: tuple[str, ...], action: int) -> Decision:
        """The geofence (autopilot.fence_rally), once a cycle: the fences the vehicle is outside
        of now. A new breach, armed and flying, is announced and acts (FENCE_ACTION: 0 report,
        1/3/5 RTL, 2 land, 4 hold), unless the vehicle is already landing or returning;
        back inside, the breach clears (and may trigger again)."""
        was = self.fence_breached
        # on the ground nothing is held: a vehicle that takes off outside the fence breaches it
        self.fence_breached = breaches if self.armed and not self.landed else ()
        if not breaches:
            return Decision(notices=(Notice("fence breach cleared", Severity.NOTICE),)) \
                if was else NOTHING
        new = tuple(b for b in breaches if b not in was)
        if not new or not self.fence_breached:
            return NOTHING
        notice = Notice(f"fence breach: {', '.join(new)}", Severity.CRITICAL)
        mode = FENCE_MODES.get(action)
        if mode is None or self.mode in ("AUTO.RTL", "AUTO.LAND") or self.mode == mode:
            return Decision(notices=(notice,))
        d = self.set_mode(mode)
        return Decision(notices=(notice, *d.notices), nav=d.nav)

    def plant_link(self, now_s: float, last_rx_s: float, navigation: bool) -> Decision:
        """The plant-link check at wall time now_s, the plant last heard at last_rx_s (wall);
        ``navigation``: a state has come from it (before that, nothing is lost)."""
        if navigation and not self.plant_lost and now_s - last_rx_s > self.config.plant_timeout_s:
            self.plant_lost = True
            return Decision(notices=(Notice("plant link lost", Severity.CRITICAL),))
        return NOTHING

    def plant_heard(self) -> Decision:
        """A message came from the plant."""
        if not self.plant_lost:
            return NOTHING
        self.plant_lost = False
        return Decision(notices=(Notice("plant link back", Severity.NOTICE),))

    def ekf_health(self, t_s: float, nis: float) -> Decision:
        """The estimator's consistency after a cycle's update (its time and NIS): judged only
        while flying (resting, the states are held and nothing is learnt)."""
        if self.landed:
            self.ekf_bad_since = None
            return NOTHING
        h = self.ekf_monitor.update(t_s, nis)
        bad = h.inconsistent and h.mean_nis > self.config.ekf_nis
        if bad and self.ekf_bad_since is None:
            self.ekf_bad_since = t_s
            return Decision(notices=(Notice(f"EKF: innovations inconsistent (mean NIS "
                                            f"{h.mean_nis:.0f})", Severity.CRITICAL),))
        if not bad and self.ekf_bad_since is not None:
            self.ekf_bad_since = None
            return Decision(notices=(Notice("EKF: consistent again", Severity.NOTICE),))
        return NOTHING
