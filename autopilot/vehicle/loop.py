"""The vehicle: the autopilot process, its flight core, guidance and mission behind MAVLink.

:class:`Vehicle` is one object made of parts, one module each (as ArduCopter splits its Copter
class over GCS_Mavlink.cpp, land_detector.cpp, events.cpp, AP_Arming):

- this module: building the cores from the parameters, the select loop, the control cycle,
  housekeeping (heartbeats, link checks, lockstep re-sends);
- :mod:`~autopilot.vehicle.plant`: the plant link, lockstep and real time, restarts;
- :mod:`~autopilot.vehicle.links`: the GCS links, sending, STATUSTEXT;
- :mod:`~autopilot.vehicle.commands`: routing and the GCS's messages, the command handlers;
- :mod:`~autopilot.vehicle.telemetry`: HEARTBEAT, AUTOPILOT_VERSION, the streams;
- :mod:`~autopilot.vehicle.actions`: the commander's decisions carried out;
- :mod:`~autopilot.vehicle.commander`: arming, modes, the land detector, the failsafes: pure;
- :mod:`~autopilot.vehicle.home`: home learnt from the plant's fixes, DO_SET_HOME, persisted;
- :mod:`~autopilot.vehicle.failure_inject`: MAV_CMD_INJECT_FAILURE relayed to the plant.

It owns the sockets, the clocks, the files; the cores (FlightCore, Guidance, Commander,
MissionServer, ParamProtocol) get data and return data. Telemetry rates are in simulation time;
link liveness (heartbeats, failsafe timeouts) in wall time.

One cycle (``_cycle``, on each measurement in lockstep): the land detector; guidance's setpoint
and mission progress (MISSION_ITEM_REACHED); FlightCore.step (estimate, fault monitor, MPC);
the command (zero disarmed; a mission complete and landed disarms) to the plant at once; then,
while the plant works, the fault, sensor and handover reports, the estimator's health and the
telemetry due.
"""

from __future__ import annotations

import functools
import math
import socket
import sys
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import ap_params
from autopilot.core import CoreConfig, FlightCore
from autopilot.guidance import Guidance, GuidanceConfig
from autopilot.lib import model
from autopilot.lib.geodesy import DEFAULT_HOME
from autopilot.lib.mavlink import plant_link
from autopilot.lib.mavlink.params import ParamProtocol
from autopilot.lib.mavlink.signing import Signing
from autopilot.lib.mavlink.udp import Address, MavUdp
from autopilot.lib.params import ParamStore
from autopilot.lib.rerun_log import FlightLog
from autopilot.messages import Setpoint
from autopilot.mission_protocol import MissionServer
from autopilot.nav_check import SENSOR_FIXED, SUSPECTS
from autopilot.vehicle.actions import ActionsMixin
from autopilot.vehicle.commander import (
    Commander,
    CommanderConfig,
    in_ground_effect,
    near_ground,
)
from autopilot.vehicle.commands import CommandsMixin
from autopilot.vehicle.failure_inject import FailureInjectMixin
from autopilot.vehicle.fence import mission_cycle
from autopilot.vehicle.home import HOME_SAMPLES, HomeMixin
from autopilot.vehicle.links import COMPID, GcsLink, LinksMixin, parse_url
from autopilot.vehicle.plant import LOCKSTEP_RESEND_S, CommandLatency, PlantLinkMixin
from autopilot.vehicle.rt_trace import RtTrace
from autopilot.vehicle.storage import BackgroundWriter, DeferredMissionStore
from autopilot.vehicle.telemetry import TelemetryMixin

HOME_DEFAULT = DEFAULT_HOME  # the guess until home is learnt from the plant (vehicle.home)
# the loop's wall-clock checks (heartbeats, link and failsafe timeouts, lockstep re-sends) run at
# most this often, not on every datagram: their timeouts are 0.25 s and more
HOUSEKEEPING_S = 0.01
# a missing upload item re-requested this often (wall time), the upload given up after
# MISSION_GIVE_UP_S without one (ArduPilot: 1 s and 8 s; PX4: 0.25 s and 5 s): survives 20 % loss
MISSION_TIMEOUT_S = 0.5
MISSION_GIVE_UP_S = 8.0
IDLE_SPEEDUP_MAX = 1000.0
# real time: a ground station's message waits for the next cycle when less than this share of
# the control period is left before it (handled after that cycle's command is out), unless it
# has waited GCS_WAIT_MAX_S already (autopilot.vehicle.rt_trace; ArduPilot's scheduler runs
# its GCS tasks in the loop's spare time the same way)
GCS_RESERVE = 0.4
GCS_WAIT_MAX_S = 0.1
# the controller's model update (FlightCore.step's defer_model, then FlightCore.update_model;
# an "anytime" part: the model in force stays valid) is made after the command is out, so it
# never delays a command: the cycle's solve uses the model made from the last cycle's estimate.
# Lockstep and in process (gcs_tools.scenario) do the same, every cycle, so that what is tested
# there is the timing that flies in real time; in lockstep it also takes the update off the
# path the plant waits on (the plant integrates the step meanwhile). In real time the update
# waits for a later cycle when the next deadline is near (less than this much wall time left
# of the period), at most MODEL_DEFER_MAX cycles in a row. An update measured 0.45 ms median,
# 1.7 ms at most on a quiet machine, 3-5 ms under a load of 10; at --speed 8 the period is
# 2.5 ms and a cycle leaves about 1.4 ms of it: an update then delays the next cycle's start by
# a millisecond or two, far from the two periods that make an overrun; one demanded while the
# next state is already due would add itself to a late cycle
MODEL_RESERVE_S = 0.5e-3
MODEL_DEFER_MAX = 10


def idle_due(origin: tuple[float, int], target_us: int, speedup: float, now: float
             ) -> tuple[float, tuple[float, int]]:
    """Lockstep paced while disarmed (``--idle-speedup``): the wall time at which the step to
    target_us may be asked for, simulation time running at most ``speedup`` times the wall clock
    from origin (wall s, simulation us); and the origin to keep. A pace fallen behind by more
    than a step (the simulation was slower, or it just disarmed) starts again from now."""
    due = origin[0] + (target_us - origin[1]) * 1e-6 / speedup
    if due < now - 0.05:
        origin = (now, target_us)
        due = now
    return due, origin


class Vehicle(HomeMixin, FailureInjectMixin, ActionsMixin, CommandsMixin, TelemetryMixin,
              PlantLinkMixin, LinksMixin):
    """The autopilot process (module docstring); ``run`` is its loop."""

    def __init__(
        self,
        store: ParamStore,
        plant: Address = ("127.0.0.1", plant_link.DEFAULT_PORT),
        gcs_urls: tuple[str, ...] = ("udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540"),
        lockstep: bool = True,
        mission_path: Path | None = None,
        home: tuple[float, float, float] = HOME_DEFAULT,
        log: Callable[[str], None] | None = None,
        rerun: FlightLog | None = None,
        signing: Signing | None = None,
        mission_timeout_s: float = MISSION_TIMEOUT_S,
        idle_speedup: float | None = None,
    ) -> None:
        if not (math.isfinite(mission_timeout_s) and 0.01 <= mission_timeout_s <= 5.0):
            raise ValueError(f"mission timeout {mission_timeout_s!r} s: must be 0.01 to 5")
        if idle_speedup is not None and not (math.isfinite(idle_speedup)
                                             and 0 < idle_speedup <= IDLE_SPEEDUP_MAX):
            raise ValueError(f"idle speed-up {idle_speedup!r}: must be above 0, at most "
                             f"{IDLE_SPEEDUP_MAX:g}")
        if idle_speedup is not None and not lockstep:
            raise ValueError("idle speed-up: lockstep only (in real time the plant is paced)")
        # lockstep, disarmed (home learnt): simulation time at most this many times the wall
        # clock (None: flat out), as ArduPilot's SITL paces lockstep to SIM_SPEEDUP; a vehicle
        # on the ground waiting for its ground station then leaves the CPU to other work
        self.idle_speedup = idle_speedup
        self._pace_origin: tuple[float, int] | None = None
        self._paced: tuple[float, int] | None = None  # (wall s due, target us) held back
        self.store = store
        self.log = log or (lambda s: print(s, file=sys.stderr, flush=True))
        self.rerun = rerun or FlightLog()  # the flight view (lib.rerun_log); off by default
        # home: the persisted one, else the argument, until the plant's fixes say (vehicle.home)
        self._init_home(home)
        self.rerun.home(*self.home)
        self.lockstep = lockstep
        self.sysid = int(store["MAV_SYS_ID"])
        self.rate_hz = int(store["CTRL_RATE_HZ"])
        self.dt_us = int(round(1e6 / self.rate_hz))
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
        # a missing upload item re-requested every mission_timeout_s, given up after 8 s
        self.missions = MissionServer(self.mav, mission_path, self.home,
                                      timeout_s=mission_timeout_s,
                                      retries=math.ceil(MISSION_GIVE_UP_S / mission_timeout_s),
                                      legacy_requests=True)  # as ArduPilot (modes.AUTOPILOT)
        self.missions.on_change = self._on_mission_change
        # real time: the files written off the loop (autopilot.vehicle.storage)
        self._writer: BackgroundWriter | None = None
        if not lockstep:
            self._writer = BackgroundWriter()
            old = self.missions.store
            self.missions.store = DeferredMissionStore(old.path, self._writer)
            self.missions.store.px4_numbering = old.px4_numbering
            for k, st in self.missions.stores.items():
                self.missions.stores[k] = DeferredMissionStore(st.path, self._writer)
        self.missions.on_set_current = self._on_set_current
        for w in getattr(self.missions, "load_warnings", []):
            self.log(f"heli-autopilot: mission file: {w}")
        for w in getattr(store, "load_warnings", []):
            self.log(f"heli-autopilot: parameter file: {w}")
        self.commander = Commander(self._commander_config())
        self._build_core()
        store.subscribe(self._on_param)
        self.meas = None
        self.vel_ned = np.zeros(3)
        self.t_us = None  # simulation time of the last measurement
        self.last_plant_rx = -math.inf
        self.u = np.zeros(4)
        self.pending_target_us: int | None = None
        self.last_send_wall = -math.inf
        self.overruns = 0
        self.overrun_events = 0  # times cycles were missed (overruns counts the cycles)
        self.rejected_states = 0  # HIL_STATE_QUATERNION with an impossible time (_on_state)
        self.cycles = 0
        self.latency = CommandLatency()
        # real time: where the wall time between cycles goes (the overruns' causes)
        self.rt: RtTrace | None = None if lockstep else RtTrace()
        # real time: ground-station work waiting for the period's spare time (_gcs_work)
        self._gcs_backlog: deque[tuple[float, Callable[[], None], str]] = deque()
        self.core_cpu_s = 0.0  # CPU time spent in FlightCore.step (the exit summary's split)
        self._stop = False
        self._next_hb = 0.0
        self._stream_next: dict[str, int] = {}
        self._telemetry_due = 0
        self._stream_ivs: list[tuple[str, int]] | None = None  # telemetry: on, with intervals
        self._fence_config = None  # vehicle.fence: FENCE_ parameters, None until read
        self._applied: list[tuple[float, np.ndarray]] = []  # real time: the plant's echoes
        self._nav = None  # the last NavHealth (sensor consistency)
        self._status = None
        self._last_sp = None
        self._last_est = None
        self._intervals: dict[str, int] = {}  # SET_MESSAGE_INTERVAL overrides, us (-1 = off)
        self._next_cycle_us: int | None = None  # real time: simulation time of the next cycle
        self._handover_reported = False
        self._pending_failures = []  # MAV_CMD_INJECT_FAILURE waiting for the plant's answer

    # -- building --------------------------------------------------------------------------
    def _core_config(self) -> CoreConfig:
        st = self.store
        names = tuple(n for n, k in ap_params.THETA_KEYS.items() if st[f"EST_{k}_EN"])
        return CoreConfig(
            controller=ap_params.CTRL_TYPES[int(st["CTRL_TYPE"])],
            rate_hz=self.rate_hz, theta_names=names, hp=int(st["MPC_HP"]),
            q_weights=tuple(st[f"MPC_Q_{c}"] for c in "UVWR"),
            r_weights=tuple(st[f"MPC_R_{c}"] for c in ("LAT", "LON", "PED", "COL")),
            max_iter=int(st["MPC_MAX_ITER"]), disturbance_gain_xy=st["MPC_DIST_GAIN_XY"],
            time_limit_s=(st["MPC_TLIM_MS"] * 1e-3) if st["MPC_TLIM_MS"] > 0 else 1e10,
            fault_k_sigma=st["EST_FLT_K"], fault_hold_s=st["EST_FLT_T"],
            inflate_on_fault=st["EST_INFLATE"], probe=bool(st["EST_PROBE_EN"]),
            probe_amp=st["EST_PROBE_AMP"],
            q_theta={n: st[f"EST_{ap_params.THETA_KEYS[n]}_Q"] for n in names},
            wind_states=bool(st["EST_WIND_EN"]),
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
            cmd_jerk_mps3=st["WPNAV_JERK"], corner_accel_mps2=st["WPNAV_ACCEL_C"],
        )

    def _commander_config(self) -> CommanderConfig:
        return CommanderConfig.from_params(self.store, self.dt_us * 1e-6)

    def _build_core(self) -> None:
        self.core = FlightCore(self._nominal(), self._core_config())
        self.commander.reset_ekf_monitor()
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
            elif name == "MPC_DIST_GAIN_XY":  # (FlightCore takes it up the next cycle)
                cfg.disturbance_gain_xy = float(value)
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
        elif name.startswith("MAV_RATE_"):
            self._rates_changed()
        elif name.startswith("FENCE_"):
            self._fence_config = None  # read again at the next cycle (vehicle.fence)
        elif name.startswith("FS_"):
            self.commander.reconfigure(self._commander_config())
            if name == "FS_EKF_TIME":
                self.commander.reset_ekf_monitor()

    # -- the control cycle -----------------------------------------------------------------
    def _cycle(self) -> None:
        meas = self.meas
        assert meas is not None and self.t_us is not None
        rt = self.rt
        if rt is not None:
            w_c0 = time.perf_counter()
        t = meas.t_s
        g_pos, g_vel, g_euler = self.core.navigation(meas)  # filtered, a faulty reading fixed
        # the altitude and the vertical speed the land detector and the ground checks read:
        # the navigation solution's, as guidance's (a drifting height reading, dropped by the
        # sensor check, read raw kept the land detector from ever seeing the ground: fault
        # sensor-drift-d rolled over touching down)
        alt = -float(g_pos[2])
        self._detect_landed(alt, float(g_vel[2]))
        sp, status = self.guidance.update(t, g_pos, g_vel, g_euler, self.landed)
        self._status = status
        mission_cycle(self, status, g_pos)  # DO_SET_HOME, rally points, geofence (issue 17)
        if rt is not None:
            w_g = time.perf_counter()
        reached = list(status.reached)
        if reached and status.mission_state == "complete" and self._mission_loaded:
            # DO_ items after the last navigation item (MAVSDK appends a DO_CHANGE_SPEED to a
            # waypoint whose speed changes) are done when the mission is: reported reached,
            # as PX4 reports every item, so that MAVSDK's "finished" (last item reached) holds
            reached += range(reached[-1] + 1, len(self.missions.items))
        for seq in reached:
            self.to_gcs(self.mav.mission_item_reached_encode(self.missions.to_wire(seq)))
        low = near_ground(alt, status.phase)
        if not self.armed:
            sp = Setpoint(t, 0.0, 0.0, 0.0, 0.0)
        self._last_sp = sp
        # taking off or touching down (the land detector confirms 0.5 s after the touchdown):
        # the ground's effect and its jolt must not reach the parameter estimates
        touching = in_ground_effect(alt, status.phase)
        applied = None
        if not self.lockstep and self.store["EST_APPLIED"]:  # what the plant held (echoes)
            applied = sorted((a for a in self._applied if a[0] <= t + 1e-9), key=lambda a: a[0])
            self._applied = [a for a in self._applied if a[0] > t + 1e-9]
        if rt is not None:
            w_step = time.perf_counter()
        cpu0 = time.thread_time()
        updates0 = self.core.stats.model_updates
        lead = 0.0 if self.lockstep else self.latency.lead_s()
        out = self.core.step(meas, sp, landed=self.commander.resting, excite=not low,
                             freeze_theta=touching, applied=applied, lead_s=lead,
                             defer_model=True)  # the model's update: after the command
        step_cpu = time.thread_time() - cpu0
        self.core_cpu_s += step_cpu
        # the command goes out first: everything after it (reports, telemetry, the flight
        # view) runs while the plant integrates the step (lockstep) or holds the new command
        # (real time), no longer between the measurement and the output
        self.u = out.command.u if self.armed else np.zeros(4)
        done = self.commander.mission_progress(status.mission_state == "complete")
        self._output()
        if rt is not None:
            w_out = time.perf_counter()
        self.tell(done)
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
        if nav is not None and nav.identified:
            self.statustext(f"EKF: sensor fault {nav.sensor} ({nav.mode}): "
                            f"{'corrected' if nav.sensor in SENSOR_FIXED else 'dropped'}",
                            mavlink.MAV_SEVERITY_CRITICAL)
        if self.core.handed_over and not self._handover_reported:
            self._handover_reported = True
            self.statustext("MPC failing: baseline controller took over",
                            mavlink.MAV_SEVERITY_CRITICAL)
        if not touching:
            self._ekf_health(out.estimate)
        self.cycles += 1
        self._telemetry()
        self._home_news_out()
        if rt is None:  # lockstep: every cycle, while the plant integrates the step
            cpu0 = time.thread_time()
            self.core.update_model(out.estimate)
            self.core_cpu_s += time.thread_time() - cpu0
        if rt is not None:
            w_post = time.perf_counter()
            # the model update, an "anytime" part (the model in force stays valid), once the
            # command is out and the reports sent, if the period has room for it (else a later
            # cycle's, at most MODEL_DEFER_MAX later)
            if not rt.defer_model(w_post, self.dt_us, MODEL_RESERVE_S, MODEL_DEFER_MAX):
                self.core.update_model(out.estimate)
            w_end = time.perf_counter()
            rt.last_cycle = {"rx": w_c0 - (rt.cycle_wall or w_c0), "guid": w_g - w_c0,
                             "pre": w_step - w_g, "step": w_out - w_step, "post": w_post - w_out,
                             "model": w_end - w_post, "step cpu": step_cpu, "model updated":
                             float(self.core.stats.model_updates - updates0),
                             "solve": out.mpc.solve_time_s if out.mpc is not None else 0.0}
            mpc = self.core.mpc
            rt.last_note = "" if self.core.stats.model_updates == updates0 else (
                f"; the model update's CPU ms: {getattr(mpc.model, 'riccati', '?')} " + ", ".join(
                    f"{k} {v * 1e3:.2f}" for k, v in getattr(mpc, "update_cost_s", {}).items()))
            for k in ("rx", "guid", "pre", "step", "post", "model"):
                rt.add(k, rt.last_cycle[k])

    def _output(self) -> None:
        """This cycle's command to the plant: lockstep, held until the next cycle's time;
        real time, at once (and the next cycle's time set)."""
        assert self.t_us is not None
        if self.lockstep:
            target = self.t_us + self.dt_us
            # paced once home is learnt (the first second's fixes run flat out: every start
            # waits on them) until armed
            if self.idle_speedup is not None and not self.armed and self.home_learnt:
                now = time.monotonic()
                due, self._pace_origin = idle_due(self._pace_origin or (now, self.t_us),
                                                  target, self.idle_speedup, now)
                if due > now:
                    self._paced = (due, target)  # sent by the loop when due (run)
                    return
            else:
                self._pace_origin = None
            self._send_controls(target)
        else:
            self._send_controls(0)
            self._next_cycle_us = self.t_us + self.dt_us

    # -- housekeeping ---------------------------------------------------------------------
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
        self.tell(self.commander.plant_link(now, self.last_plant_rx, self.meas is not None))
        if self.lockstep and self.pending_target_us is not None and self._paced is None and \
                now - self.last_send_wall > LOCKSTEP_RESEND_S:
            self._send_controls(self.pending_target_us)  # the reply (or our message) was lost
        self._gcs_failsafe_check(now)
        self._failure_timeouts(now)
        if self._writer is not None:
            for e in self._writer.errors():
                self.statustext(e, mavlink.MAV_SEVERITY_ERROR)

    def prearm(self) -> str:
        """The commander's pre-arm checks (autopilot.vehicle.actions), and home learnt."""
        why = super().prearm()
        if not why and not self.home_learnt:
            return f"PreArm: home not learnt yet ({self._home_n} of {HOME_SAMPLES} fixes)"
        return why

    def arm(self, on: bool, force: bool = False) -> tuple[bool, str]:
        """Arming (autopilot.vehicle.actions), home first moved to the vehicle if it stands
        elsewhere (autopilot.vehicle.home), as ArduPilot and PX4 set home at arming."""
        if on and not self.armed and (force or not self.prearm()):
            self._home_at_arming()
        return super().arm(on, force)

    # -- loop ------------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop = True

    def run(self, max_wall_s: float | None = None) -> None:
        import select

        deadline = None if max_wall_s is None else time.monotonic() + max_wall_s
        socks: dict[socket.socket, GcsLink | None] = {self.plant.sock: None}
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
        rlist = list(socks)
        next_housekeeping = 0.0
        rt = self.rt
        while not self._stop and (deadline is None or time.monotonic() < deadline):
            now = time.monotonic()
            if now >= next_housekeeping:  # wall-clock checks, every HOUSEKEEPING_S at most
                next_housekeeping = now + HOUSEKEEPING_S
                self._housekeeping()
                if rt is not None:
                    rt.add("house", time.perf_counter() - now)
            if rt is not None:
                w0 = time.perf_counter()
            for out, link in self.missions.tick(self._now_s()):
                for g in self.gcs:
                    if id(g) == link:
                        dest = g.dest or g.link.last_peer
                        if dest is not None:
                            g.link.send(out, dest)
            if rt is not None:
                rt.add("missions", time.perf_counter() - w0)
            wait_s = 0.05
            if self._paced is not None:  # lockstep paced while disarmed: the next step's time
                if self.armed or now >= self._paced[0]:
                    self._send_controls(self._paced[1])
                    self._paced = None
                else:
                    wait_s = min(wait_s, self._paced[0] - now)
            if rt is not None:
                rt.idle_begin()
                r, _, _ = select.select(rlist, [], [], wait_s)
                rx_wall = rt.idle_end()
            else:
                r, _, _ = select.select(rlist, [], [], wait_s)
            for s in r:
                gcs = socks[s]  # None: the plant
                link = self.plant if gcs is None else gcs.link
                # lockstep: one datagram per select (a step is one; no recvfrom to find the
                # queue empty); real time: all that queued, for the newest state below
                batch = link.recv_next(None) if self.lockstep else link.recv()
                # real time: of the states that queued up meanwhile, only the newest runs a
                # cycle (an older one would only make the command later still)
                newest = -1
                if gcs is None and not self.lockstep:
                    for i, (msg, _) in enumerate(batch):
                        if msg.get_type() == "HIL_STATE_QUATERNION":
                            newest = i
                for i, (msg, addr) in enumerate(batch):
                    if gcs is None:
                        if (addr[0], addr[1]) != self._plant_peer:
                            self._foreign_plant_msg(addr)
                            continue
                        if self.lockstep:
                            self._from_plant(msg)
                        else:
                            self._from_plant_rt(msg, stale=i < newest)
                    elif rt is not None:  # in the period's spare time (_gcs_work)
                        self._gcs_backlog.append((
                            rx_wall, functools.partial(self._from_gcs, msg, gcs, addr),
                            msg.get_type()))
                    else:
                        self._from_gcs(msg, gcs, addr)
            if rt is not None and self._gcs_backlog:
                self._gcs_work(rt)
        self.log(f"heli-autopilot: flight core {self.core_cpu_s:.3f} s CPU in {self.cycles} "
                 f"cycles, process {time.process_time():.3f} s CPU")
        if self._writer is not None:
            self._writer.close()
        if self.rt is not None:
            self.rt.close()
        for g in self.gcs:
            g.link.close()
        self.plant.close()

    def _gcs_work(self, rt: RtTrace) -> None:
        """Real time: the ground stations' work waiting (their messages, in arrival order,
        and the replies queued by ``_gcs_later``), done while the period has more than
        GCS_RESERVE of itself left before the next cycle, or once a piece has waited
        GCS_WAIT_MAX_S; the rest after the next cycle's command. Before the plant's speed is
        known, all at once."""
        backlog = self._gcs_backlog
        while backlog:
            now = time.perf_counter()
            since, job, what = backlog[0]
            left = rt.budget_s(rt.cycle_wall or now, self.dt_us, now)
            period = self.dt_us * 1e-6 / (rt.speed() or 1.0)
            # (a cycle overdue by a whole period: the plant is not streaming, nothing to wait for)
            if left is not None and now - since < GCS_WAIT_MAX_S and \
                    -period < left < GCS_RESERVE * period:
                return
            backlog.popleft()
            job()
            rt.add("gcs", time.perf_counter() - now, what)

    def _gcs_later(self, jobs: list[tuple[Callable[[], None], str]]) -> None:
        """Real time: work a ground station's message asked for (a parameter list's values),
        done next, before any later message, in the period's spare time (``_gcs_work``);
        lockstep: at once."""
        if self.rt is None:
            for job, _ in jobs:
                job()
            return
        now = time.perf_counter()
        self._gcs_backlog.extendleft((now, job, what) for job, what in reversed(jobs))

    def _now_s(self) -> float:
        return time.monotonic()
