"""The plant process: the Plant library behind a MAVLink 2 UDP socket (default 127.0.0.1:4560).

Messages (the numbers both sides share: autopilot.lib.mavlink.plant_link; sitl/README.md):

- in:  HIL_ACTUATOR_CONTROLS: controls[0..3] = d_lat, d_lon, d_ped, d_col in [-1, 1] (clamped;
       non-finite commands rejected and counted); mode & MAV_MODE_FLAG_SAFETY_ARMED = armed
       (disarmed: no inputs, and in the air no lift); flags bit 0 = lockstep.
       HEARTBEAT, the parameter protocol (SIM_, FLT_), COMMAND_LONG (PREFLIGHT_REBOOT_SHUTDOWN
       param1 = 1 restarts the simulation) and COMMAND_LONG/INT MAV_CMD_INJECT_FAILURE (PX4's
       failure units and types onto the FLT_ faults: sitl.failure_inject).
- out: HIL_STATE_QUATERNION, the noisy navigation solution stamped with simulation time_usec;
       SIM_STATE, ground truth, at SIM_TRUTH_HZ of simulation time; HEARTBEAT at 1 Hz (wall),
       MAV_TYPE_GENERIC / MAV_AUTOPILOT_INVALID, system_status FLIGHT_TERMINATION once crashed;
       STATUSTEXT for crashes, faults and refusals; NAMED_VALUE_INT SIM_CRASH (0/1) and
       SIM_DROP (datagrams dropped) with each SIM_STATE.

Lockstep (the plant is the clock): the plant announces the state at t to its peer and waits. A
HIL_ACTUATOR_CONTROLS with the lockstep flag and time_usec = T > t means "hold these inputs from
t to T": the plant integrates [t, T] at its physics rate and sends the state at T. The autopilot
so owns its control period (T - t) and the plant needs no matching setting. A message with
T == t (a retry after a lost reply) is answered with the state at t again; T < t (stale or
reordered) likewise, so the peer can resynchronise; T - t over MAX_LOCKSTEP_STEP_US is refused.
While nothing arrives the plant re-sends its state once a second so a restarted peer picks up.

Real time: the plant integrates against the wall clock times SIM_SPEEDUP and sends the
navigation solution at SIM_SENS_HZ; actuator messages update the inputs whenever they arrive.
Before each state it sends the inputs it held over the interval that ends there: a
HIL_ACTUATOR_CONTROLS back to its peer with flags bit 1 (APPLIED_FLAG), time_usec = the state's
time, controls = the command as received (before actuator faults, which stay the plant's
secret). A command lost or late by more than a sensor period is so no longer a silent error in
the autopilot's filter, which would otherwise read the mismatch as a parameter change.

The peer (where measurements go) is whoever last sent HIL_ACTUATOR_CONTROLS, or a HEARTBEAT
from anything that is not a ground station. Replies to parameter and command messages go to
their sender.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib import model, proc_hints
from autopilot.lib.frames import body_to_ned_vec, ned_to_body, quaternion_from_euler
from autopilot.lib.geodesy import lat_lon_e7
from autopilot.lib.mavlink import wire
from autopilot.lib.mavlink.params import ParamProtocol
from autopilot.lib.mavlink.plant_link import (
    APPLIED_FLAG,
    DEFAULT_PORT,
    LOCKSTEP_FLAG,
    MAX_LOCKSTEP_STEP_US,
    PLANT_COMPID,
    PLANT_SYSID,
)
from autopilot.lib.mavlink.statustext import split_statustext
from autopilot.lib.mavlink.udp import Address, MavUdp
from autopilot.lib.model import RATES, VEL, S
from autopilot.lib.params import ParamStore
from autopilot.lib.rerun_log import FlightLog
from autopilot.lib.units import FT_TO_M, M_TO_FT
from sitl import failure_inject, sim_params
from sitl.plant import InitialCondition, NavSensor, Plant, Truth
from sitl.wind import Wind

IDLE_RESEND_S = 1.0
LOCKSTEP_WAIT_S = 0.2  # lockstep: the longest wait for a datagram before the housekeeping


def _clip_int(x: float, lo: int, hi: int) -> int:
    if not math.isfinite(x):
        return 0
    return int(max(lo, min(hi, round(x))))


# the messages sent every step, packed straight from their fields (autopilot.lib.mavlink.wire)
_HSQ = wire.layout(mavlink.MAVLink_hil_state_quaternion_message)
_HAC = wire.layout(mavlink.MAVLink_hil_actuator_controls_message)
_ZEROS12 = (0.0,) * 12


def initial_condition(store: ParamStore, condition: model.Condition) -> InitialCondition:
    alt = store["SIM_IC_ALT"]
    psi = math.radians(store["SIM_IC_PSI"])
    if alt <= 0.0:
        return InitialCondition(psi_rad=psi)
    uvw = [store[f"SIM_IC_{c}"] * M_TO_FT for c in "UVW"]
    pqr = [store[f"SIM_IC_{c}"] for c in "PQR"]
    if store["SIM_IC_TRIM"]:
        return InitialCondition.trimmed(model.load(condition), alt, uvw, pqr[2], psi)
    ic = InitialCondition.airborne(alt, uvw, pqr, psi)
    x = list(ic.x)
    x[model.S.rfb] = store["SIM_IC_RFB"]
    return dataclasses.replace(ic, x=tuple(x))


class PlantServer:
    """One plant, one socket; ``run()`` serves until ``stop()`` (or a signal)."""

    def __init__(
        self,
        store: ParamStore,
        condition: model.Condition = "hover",
        bind: Address = ("127.0.0.1", DEFAULT_PORT),
        lockstep: bool = True,
        log: Callable[[str], None] | None = None,
        rerun: FlightLog | None = None,
        sysid: int = PLANT_SYSID,
    ) -> None:
        if not 1 <= int(sysid) <= 254:
            raise ValueError(f"system id {sysid} out of range (1..254)")
        self.sysid = int(sysid)  # the vehicle's: one plant per vehicle, sharing its system id
        self.store = store
        self.rerun = rerun or FlightLog()  # the flight view (lib.rerun_log); off by default
        self.condition = condition
        self.lockstep = lockstep
        self.log = log or (lambda s: print(s, file=sys.stderr, flush=True))
        self.link = MavUdp(bind, self.sysid, PLANT_COMPID)
        if lockstep:  # one recvfrom a step, no select before it (MavUdp.recv_next)
            self.link.block_on_receive(LOCKSTEP_WAIT_S)
        self.mav = self.link.mav
        self.params = ParamProtocol(store, self.mav, self.sysid, PLANT_COMPID)
        self.peer: Address | None = None
        self.rejected_stale = 0
        self._stop = False
        self._announced = False
        self._next_hb = 0.0
        self._last_rx = time.monotonic()
        self._reported_drops = 0
        self._load_reported = False
        self._build_plant()
        store.subscribe(self._on_param)
        # real time: the clock may run in SCHED_FIFO (sitl.cli); if it cannot keep up, it must
        # not hold a CPU against everything else (lib.proc_hints.FifoGuard)
        self._fifo_guard = proc_hints.FifoGuard()
        # real time: states sent a whole sensor period late, and what the process did before
        self.late_states = 0
        self.slipped_s = 0.0  # wall time the simulation paused for them
        self._clock = proc_hints.SchedClock()
        self._step_mark = (time.perf_counter(), 0.0, 0.0, 0.0)
        self._step_s = 0.0
        self._handled: dict[str, float] = {}
        if bind[0] not in ("127.0.0.1", "localhost"):
            self.log(f"heli-sitl: plant link bound to {bind[0]}:{bind[1]}, not loopback only")
        for w in getattr(store, "load_warnings", []):
            self.log(f"heli-sitl: parameter file: {w}")

    # -- building ------------------------------------------------------------------------
    def _build_plant(self) -> None:
        st = self.store
        seeds = np.random.SeedSequence(int(st["SIM_SEED"])).spawn(2)
        sensor_rng, wind_rng = (np.random.default_rng(s) for s in seeds)
        faults = sim_params.fault_schedule(st, 0)
        self.plant = Plant(
            params=model.load(self.condition),
            config=sim_params.plant_config(st),
            initial=initial_condition(st, self.condition),
            faults=faults,
            wind=sim_params.wind_config(st),
            rng=wind_rng,
        )
        self.sensor = NavSensor(sim_params.noise_std(st), faults, sensor_rng)
        self._crash_reported = False
        self._next_truth_us = 0
        self._rt_anchor: tuple[float, int] | None = None

    def _on_param(self, name: str, value) -> None:
        p = self.plant
        defn = self.store.table[name]
        if name.startswith("SIM_NSE_"):
            self.sensor.noise_std = np.asarray(sim_params.noise_std(self.store))
        elif name.startswith("SIM_WIND_"):
            p.wind = Wind(sim_params.wind_config(self.store), p.wind.rng)
        elif name in ("SIM_RATE_HZ", "SIM_CRASH_VZ", "SIM_CRASH_ANG", "SIM_ACT_RATE"):
            new = sim_params.plant_config(self.store)
            p.config = dataclasses.replace(
                p.config, rate_hz=new.rate_hz, crash_vz_mps=new.crash_vz_mps,
                crash_angle_rad=new.crash_angle_rad, act_rate_per_s=new.act_rate_per_s)
        elif name == "SIM_SPEEDUP":
            self._rt_anchor = None
        elif name.startswith("FLT_"):
            group = sim_params.fault_group(name)
            if group is not None:
                text = sim_params.apply_fault_group(p.faults, self.store, group, p.s.t_us)
                self.statustext(f"SIM: {text}", mavlink.MAV_SEVERITY_WARNING)
        if defn.reboot_required:
            self.statustext(f"SIM: {name} takes effect after a restart",
                            mavlink.MAV_SEVERITY_INFO)

    # -- sending -------------------------------------------------------------------------
    def _send(self, msg, addr: Address | None = None) -> None:
        addr = addr or self.peer
        if addr is not None:
            self.link.send(msg, addr)

    def statustext(self, text: str, severity: int, addr: Address | None = None) -> None:
        self.log(f"heli-sitl: {text}")
        self.rerun.event(text, severity, self.plant.s.t_us * 1e-6)
        for chunk in split_statustext(text):
            self._send(self.mav.statustext_encode(severity, chunk.encode()), addr)

    def heartbeat(self, addr: Address | None = None) -> None:
        status = (mavlink.MAV_STATE_FLIGHT_TERMINATION if self.plant.s.crashed
                  else mavlink.MAV_STATE_ACTIVE)
        self._send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_GENERIC,
                                             mavlink.MAV_AUTOPILOT_INVALID, 0, 0, status), addr)

    def send_state(self) -> None:
        """The navigation solution at the current time, plus truth when it is due."""
        truth = self.plant.truth()
        if self.rerun.enabled:
            self.rerun.truth(truth)
            self.rerun.faults(truth.t_us, self.plant.faults)
        nav = self.sensor.measure(truth)
        if not self.lockstep and self.peer is not None:
            held = self.plant.u_cmd if self.plant.armed else (0.0,) * 4  # disarmed: none
            armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.plant.armed else 0
            self._send_payload(_HAC, _HAC.struct.pack(truth.t_us, APPLIED_FLAG, *held,
                                                      *_ZEROS12, armed))
        if self.peer is not None:
            # in plain floats: numpy's per-call overhead on these 3-vectors was most of the
            # cost of a state (the same arithmetic: body_to_ned, m/s -> cm/s, g -> mg)
            euler = nav.euler_rad.tolist()
            lat, lon, alt = self.plant.geodetic(nav.pos_ned_m.tolist())
            vn, ve, vd = (v * 100.0 for v in body_to_ned_vec(*euler,
                                                           *nav.vel_body_mps.tolist()))
            ax, ay, az = (a / 9.80665 * 1000.0 for a in nav.accel_body_mps2.tolist())
            # airspeed: the body velocity less the wind in body axes
            x = truth.x
            wind = ned_to_body(float(x[S.phi]), float(x[S.theta]), truth.psi_rad,
                               *truth.wind_ned_mps.tolist())
            u, v, w = (float(c) * FT_TO_M for c in x[VEL])
            tas = _clip_int(math.hypot(u - wind[0], v - wind[1], w - wind[2]) * 100.0,
                            0, 65535)
            self._send_payload(_HSQ, _HSQ.struct.pack(
                truth.t_us, *quaternion_from_euler(*euler), *nav.rates_radps.tolist(),
                *lat_lon_e7(lat, lon), _clip_int(alt * 1000.0, -2**31, 2**31 - 1),
                _clip_int(vn, -32768, 32767), _clip_int(ve, -32768, 32767),
                _clip_int(vd, -32768, 32767), tas, tas, _clip_int(ax, -32768, 32767),
                _clip_int(ay, -32768, 32767), _clip_int(az, -32768, 32767)))
        if truth.crashed and not self._crash_reported:
            self._crash_reported = True
            self.statustext(f"SIM: CRASH at t={truth.t_s:.2f} s: {truth.crash_reason}",
                            mavlink.MAV_SEVERITY_CRITICAL)
        hz = int(self.store["SIM_TRUTH_HZ"])
        if hz > 0 and truth.t_us >= self._next_truth_us:
            self.send_truth(truth)
            period = 1_000_000 // hz
            self._next_truth_us = (truth.t_us // period + 1) * period

    def _send_payload(self, lay: wire.Layout, payload: bytes) -> None:
        """A hot message to the peer from its packed payload (no pymavlink object built)."""
        if self.peer is not None:
            self.link.send_raw(self.link.pack_payload(lay, payload), self.peer)

    def send_truth(self, truth: Truth) -> None:
        lat, lon, alt = self.plant.geodetic(truth.pos_ned_m)
        phi, th, psi = truth.euler_rad
        acc = truth.xdot[VEL] * FT_TO_M
        msg = self.mav.sim_state_encode(
            *quaternion_from_euler(phi, th, psi), phi, th, psi, *acc,
            *truth.x[RATES], lat, lon, alt, 0.0, 0.0, *truth.vel_ned_mps,
            *lat_lon_e7(lat, lon),
        )
        self._send(msg)
        boot_ms = truth.t_us // 1000 % 2**32
        self._send(self.mav.named_value_int_encode(boot_ms, b"SIM_CRASH", int(truth.crashed)))
        self._send(self.mav.named_value_int_encode(boot_ms, b"SIM_DROP",
                                                   self.link.stats.dropped))

    # -- receiving -----------------------------------------------------------------------
    def handle(self, msg, addr: Address) -> None:
        t = msg.get_type()
        if t == "HIL_ACTUATOR_CONTROLS":
            if all(math.isfinite(c) for c in msg.controls[:4]):  # a rejected one steers nothing
                self._set_peer(addr)
            self._on_actuators(msg)
        elif t == "HEARTBEAT":
            if msg.type != mavlink.MAV_TYPE_GCS:
                self._set_peer(addr)
        elif t.startswith("PARAM_"):
            for reply in self.params.handle(msg):
                self.link.send(reply, addr)
        elif t in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(msg, addr)

    def _set_peer(self, addr: Address) -> None:
        if addr != self.peer:
            self.peer = addr
            self.log(f"heli-sitl: peer {addr[0]}:{addr[1]}")
            self.heartbeat()
            warns = getattr(self.store, "load_warnings", [])
            if warns and not self._load_reported:  # once, to the first peer (stderr has all)
                self._load_reported = True
                self.statustext(f"SIM: parameter file damaged, {len(warns)} problems: "
                                f"{warns[-1]}", mavlink.MAV_SEVERITY_WARNING)
            self.send_state()

    def _on_actuators(self, msg) -> None:
        armed = bool(msg.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if not self.plant.set_command(list(msg.controls[:4]), armed):
            if self.plant.rejected_commands in (1, 10, 100, 1000) or \
                    self.plant.rejected_commands % 10000 == 0:
                self.statustext(f"SIM: rejected non-finite actuator command "
                                f"({self.plant.rejected_commands} so far)",
                                mavlink.MAV_SEVERITY_WARNING)
            if self.lockstep and msg.flags & LOCKSTEP_FLAG:
                self.send_state()  # the step is not taken, but the peer hears where we are
            return
        if not (self.lockstep and msg.flags & LOCKSTEP_FLAG):
            return
        now = self.plant.s.t_us
        dt = int(msg.time_usec) - now
        if dt > MAX_LOCKSTEP_STEP_US:
            self.statustext(f"SIM: lockstep step of {dt} us refused (max "
                            f"{MAX_LOCKSTEP_STEP_US})", mavlink.MAV_SEVERITY_WARNING)
        elif dt > 0:
            self.plant.advance(dt)
        elif dt < 0:
            self.rejected_stale += 1
        self.send_state()

    def _on_command(self, msg, addr: Address) -> None:
        if msg.target_system not in (0, self.sysid) or \
                msg.target_component not in (0, PLANT_COMPID):
            return
        result = mavlink.MAV_RESULT_UNSUPPORTED
        if msg.command == mavlink.MAV_CMD_INJECT_FAILURE:
            result = self._inject_failure(msg, addr)
        elif msg.command == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and \
                msg.get_type() == "COMMAND_LONG":
            if msg.param1 == 1:  # exactly 1: NaN, inf or 1.5 are refused, never int()ed
                self._build_plant()
                self.statustext("SIM: simulation restarted at t=0", mavlink.MAV_SEVERITY_INFO)
                result = mavlink.MAV_RESULT_ACCEPTED
            else:
                result = mavlink.MAV_RESULT_DENIED
        self.link.send(self.mav.command_ack_encode(msg.command, result, 0, 0,
                                                   msg.get_srcSystem(),
                                                   msg.get_srcComponent()), addr)
        if result == mavlink.MAV_RESULT_ACCEPTED and \
                msg.command == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            self.send_state()

    def _inject_failure(self, msg, addr: Address) -> int:
        """MAV_CMD_INJECT_FAILURE (sitl.failure_inject): the FLT_ parameters set as a PARAM_SET
        would set them (so the schedule is rebuilt by _on_param), all or none; the result, with
        a STATUSTEXT to the sender saying what was done or why not."""
        inj = failure_inject.resolve(msg.param1, msg.param2, msg.param3)
        result = inj.result
        text = inj.text
        before = [(name, self.store[name]) for name, _ in inj.assignments]
        for name, value in inj.assignments:
            res = self.store.set(name, value)
            if not res.ok:  # not saved (the file): put back what was set, report FAILED
                for n, v in reversed(before):
                    self.store.set(n, v)
                result, text = mavlink.MAV_RESULT_FAILED, f"{text}: {res.reason}"
                break
        sev = (mavlink.MAV_SEVERITY_WARNING if result == mavlink.MAV_RESULT_ACCEPTED
               else mavlink.MAV_SEVERITY_ERROR)
        self.statustext(f"SIM: {text}", sev, addr)
        return result

    # -- loop ----------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop = True

    def _housekeeping(self) -> None:
        now = time.monotonic()
        if now >= self._next_hb:
            self._next_hb = now + 1.0
            self.heartbeat()
            drops = self.link.stats.dropped
            if drops != self._reported_drops:
                s = self.link.stats
                self.log(f"heli-sitl: dropped {drops} datagrams so far ({s.rx_bad} bad, "
                         f"{s.rx_truncated} truncated)")
                self._reported_drops = drops
            if self.lockstep and self.peer and now - self._last_rx > IDLE_RESEND_S:
                self.send_state()
            demoted = self._fifo_guard.check(now, time.process_time())
            if demoted is not None:
                self.log(f"heli-sitl: {demoted}")

    def announce(self) -> None:
        """Say the address bound ("listening on HOST:PORT", what launchers wait for), once."""
        if self._announced:
            return
        self._announced = True
        mode = "lockstep" if self.lockstep else f"real time x{self.store['SIM_SPEEDUP']:g}"
        self.log(f"heli-sitl: {self.condition} model, {mode}, listening on "
                 f"{self.link.address[0]}:{self.link.address[1]}")

    def run(self, max_wall_s: float | None = None) -> None:
        deadline = None if max_wall_s is None else time.monotonic() + max_wall_s
        self.announce()
        while not self._stop and (deadline is None or time.monotonic() < deadline):
            self._housekeeping()
            if self.lockstep:  # one datagram at a time: each step is one
                msgs = self.link.recv_next(LOCKSTEP_WAIT_S)
            else:
                msgs = self.link.recv(timeout_s=self._realtime_step())
            if msgs:
                self._last_rx = time.monotonic()
            if self.lockstep:
                for msg, addr in msgs:
                    self.handle(msg, addr)
            else:  # timed (_late)
                for msg, addr in msgs:
                    w = time.perf_counter()
                    self.handle(msg, addr)
                    t = msg.get_type()
                    self._handled[t] = self._handled.get(t, 0.0) + time.perf_counter() - w
        self.link.close()
        self._clock.close()

    def _late(self, late_s: float, speed: float, period_us: int) -> None:
        """Real time: a state sent late_s after its time (wall): counted, and the first ones
        told on stderr with what this process did meanwhile (the autopilot counts the
        overrun it causes as one of its own: autopilot.vehicle.rt_trace's "plant late")."""
        self.late_states += 1
        if self.late_states <= 10 or self.late_states % 100 == 0:
            w, delay, gc_s, steal = self._step_mark
            what = max(self._handled, key=lambda k: self._handled[k], default="nothing")
            self.log(f"heli-sitl: state at t={self._next_sens_us * 1e-6:.3f} s sent "
                     f"{late_s * 1e3:.2f} ms late (sensor period {period_us / speed * 1e-3:.2f}"
                     f" ms wall; {self.late_states} so far); since the last step "
                     f"{(time.perf_counter() - w) * 1e3:.2f} ms: run queue "
                     f"{(self._clock.run_delay_s() - delay) * 1e3:.2f}, host steal "
                     f"{(self._clock.steal_s() - steal) * 1e3:.0f}, gc "
                     f"{(self._clock.gc_s - gc_s) * 1e3:.2f}, messages "
                     f"{sum(self._handled.values()) * 1e3:.2f} (most {what}), the last step "
                     f"{self._step_s * 1e3:.2f}")

    def _realtime_step(self) -> float:
        """Advance to the wall clock; send the state when due; return the wait until next."""
        speed = float(self.store["SIM_SPEEDUP"])
        now = time.monotonic()
        if self._rt_anchor is None:
            self._rt_anchor = (now, self.plant.s.t_us)
            self._next_sens_us = self.plant.s.t_us
        w0, s0 = self._rt_anchor
        target = s0 + int((now - w0) * speed * 1e6)
        period = 1_000_000 // int(self.store["SIM_SENS_HZ"])
        if self._next_sens_us <= target - period and self.peer is not None:
            # a state a whole sensor period late (this process stalled: the CPU taken, the host
            # stealing it): the simulated world pauses with it, as a simulator that cannot keep
            # real time slows down (Gazebo's real-time factor), rather than replaying the stall
            # in a burst the autopilot would read as its own missed cycles
            late_s = now - w0 - (self._next_sens_us - s0) / (speed * 1e6)
            self._late(late_s, speed, period)
            self.slipped_s += late_s
            self._rt_anchor = w0, s0 = (now, self._next_sens_us)
            target = self._next_sens_us
        w0_step = time.perf_counter()
        while self._next_sens_us <= target:
            self.plant.advance(self._next_sens_us - self.plant.s.t_us)
            self.send_state()
            self._next_sens_us += period
        w1_step = time.perf_counter()
        if w1_step - w0_step > 1e-5:  # a step taken: what follows is timed from here
            self._step_s = w1_step - w0_step
            self._step_mark = (w1_step, self._clock.run_delay_s(), self._clock.gc_s,
                               self._clock.steal_s())
            self._handled.clear()
        wait_sim_us = self._next_sens_us - s0
        return max(0.0, min(0.2, w0 + wait_sim_us / (speed * 1e6) - time.monotonic()))

