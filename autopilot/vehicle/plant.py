"""The plant link: the plant's state in, our command out, in lockstep or in real time.

The plant at HOST:PORT (default 127.0.0.1:4560): we are its peer, and only it may speak on this
link (a forged state could fake a restart): anything from another address is counted and
dropped. Everything the plant sends but its measurements (and, in real time, its echoes of the
inputs it held) goes to every GCS link.

Clock. Lockstep: the plant is the clock; each measurement at t runs one cycle, whose command
holds until t + 1/CTRL_RATE_HZ (HIL_ACTUATOR_CONTROLS.time_usec, lockstep flag). A lost reply is
recovered by re-sending the same command (after LOCKSTEP_RESEND_S of wall time). Real time: a
cycle runs on the first measurement at or after the next cycle time (``_from_plant_rt``), uses
the latest measurement and counts deadline overruns.

Restarts. The plant's time going back is a restarted plant: a fresh estimator, disarmed, on the
ground. A plant already far into its simulation and in the air when this process hears it first
is an in-air restart of the autopilot (autopilot.vehicle.actions). A state from an impossible
time (beyond MAX_PLANT_TIME_US, or MAX_PLANT_JUMP_US past the last one) is refused.
"""

from __future__ import annotations

import math
import struct
import time
from collections import deque

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.frames import euler_angles, ned_to_body
from autopilot.lib.geodesy import e7_to_deg, geodetic_to_ned
from autopilot.lib.mavlink import wire
from autopilot.lib.mavlink.plant_link import APPLIED_FLAG, LOCKSTEP_FLAG
from autopilot.lib.mavlink.udp import Address
from autopilot.messages import Measurement
from autopilot.vehicle.state import VehicleState

_HAC = wire.layout(mavlink.MAVLink_hil_actuator_controls_message)
_ZEROS12 = (0.0,) * 12
LOCKSTEP_RESEND_S = 0.25
# A plant already this far into its simulation and this high when the autopilot starts is a
# restart in the air (a fresh plant with an airborne initial condition starts at t = 0)
IN_AIR_RESTART_MIN_US = 1_000_000
IN_AIR_RESTART_ALT_M = 1.0
MAX_PLANT_TIME_US = 2**53  # simulation time beyond this (285 years) is garbage
MAX_PLANT_JUMP_US = 60_000_000  # a measurement this far past the last one is garbage


class CommandLatency:
    """How long after its measurement a command takes effect at the plant (real time).

    The plant reports, with each state at T, the inputs it held over the interval that ended
    there (APPLIED_FLAG): the first report carrying a command shows it was held from the
    previous report's time on, so its delay is that time minus the time of the measurement it
    was computed from (computing time, the link, and the plant's sensor period, in simulation
    time). ``lead_s`` is the mean of the last WINDOW delays: FlightCore.step's lead_s.
    """

    WINDOW = 10
    MAX_PENDING = 8

    def __init__(self) -> None:
        self._pending: deque[tuple[int, tuple[float, ...]]] = deque()
        self._last_until_us: int | None = None
        self._last_sent: tuple[float, ...] | None = None
        self.delays_s: deque[float] = deque(maxlen=self.WINDOW)

    _F4 = struct.Struct("<4f")

    @staticmethod
    def _key(u) -> tuple[float, ...]:
        """u as the wire carries it (float32), as plain floats."""
        vals = [float(v) for v in u]
        try:  # struct rounds to float32 as numpy does, without its per-value call overhead
            return CommandLatency._F4.unpack(CommandLatency._F4.pack(*vals))
        except (OverflowError, struct.error):  # beyond float32 (-> inf), or not 4 values
            return tuple(float(np.float32(v)) for v in vals)

    def sent(self, t_meas_us: int, u) -> None:
        """The command computed from the measurement at t_meas_us has gone out."""
        key = self._key(u)
        if key != self._last_sent:  # a repeated command cannot be told from the last one
            self._pending.append((t_meas_us, key))
            if len(self._pending) > self.MAX_PENDING:
                self._pending.popleft()
        self._last_sent = key

    def echoed(self, until_us: int, u) -> None:
        """The plant held u over the interval that ended at until_us."""
        key = self._key(u)
        start = self._last_until_us
        self._last_until_us = until_us
        for i, (t_meas, k) in enumerate(self._pending):
            if k == key:
                for _ in range(i + 1):  # this one and any older one are settled
                    self._pending.popleft()
                if start is not None and start >= t_meas:
                    self.delays_s.append((start - t_meas) * 1e-6)
                return

    def lead_s(self) -> float:
        return sum(self.delays_s) / len(self.delays_s) if self.delays_s else 0.0


class PlantLinkMixin(VehicleState):
    def _from_plant(self, msg) -> None:
        self.last_plant_rx = time.monotonic()
        self.tell(self.commander.plant_heard())
        t = msg.get_type()
        if t == "HIL_STATE_QUATERNION":
            self._on_state(msg)
        elif t == "HIL_ACTUATOR_CONTROLS" and msg.flags & APPLIED_FLAG:
            # real time: the inputs the plant held until time_usec (for the filter); four
            # plain floats checked in Python (numpy's call overhead would be most of it)
            held = [float(v) for v in msg.controls[:4]]
            if len(held) == 4 and all(math.isfinite(v) for v in held):
                self.latency.echoed(int(msg.time_usec), held)
                if len(self._applied) < 64:
                    self._applied.append((int(msg.time_usec) * 1e-6, np.array(held)))
        elif t == "COMMAND_ACK" and self._plant_command_ack(msg):
            pass  # the plant's answer to a command we forwarded, relayed to its sender
        else:
            self.to_gcs_raw(msg.get_msgbuf())

    def _on_state(self, m, run_cycle: bool = True) -> None:
        euler = euler_angles(m.attitude_quaternion)
        vn, ve, vd = m.vx * 0.01, m.vy * 0.01, m.vz * 0.01  # cm/s -> m/s
        vel_body = ned_to_body(*euler, vn, ve, vd)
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
        restarted = self.t_us is not None and t_us < self.t_us
        if restarted:
            self.statustext(f"plant time went back ({self.t_us} -> {t_us} us): restarted; "
                            "estimator reset", mavlink.MAV_SEVERITY_WARNING)
            self._build_core()
            self.commander.plant_restarted()
            self._stream_next.clear()
            self._rates_changed()
            self._next_cycle_us = None
            if self.rt is not None:
                self.rt.reset_speed()
        elif self.t_us is not None and t_us == self.t_us and self.meas is not None:
            return  # a duplicate (our retry crossed its answer)
        first = self.t_us is None
        # home from the plant's fixes (autopilot.vehicle.home), then the fix decoded against it
        lat, lon, alt = e7_to_deg(m.lat), e7_to_deg(m.lon), m.alt * 1e-3
        self._home_from_fix(lat, lon, alt, restart=first or restarted)
        pos = geodetic_to_ned(lat, lon, alt, *self.home)
        self.t_us = t_us
        self.vel_ned = np.array((vn, ve, vd))
        self.meas = Measurement.from_si(t_us * 1e-6, vel_body, [m.rollspeed, m.pitchspeed,
                                                               m.yawspeed], euler, pos)
        if first and t_us >= IN_AIR_RESTART_MIN_US and -pos[2] > IN_AIR_RESTART_ALT_M:
            self._in_air_restart()
        if run_cycle:
            self._cycle()

    def _foreign_plant_msg(self, addr: Address) -> None:
        self.foreign_plant_msgs += 1
        if self.foreign_plant_msgs in (1, 10, 100) or self.foreign_plant_msgs % 1000 == 0:
            self.statustext(f"plant link: ignored {self.foreign_plant_msgs} from "
                            f"{addr[0]}:{addr[1]}", mavlink.MAV_SEVERITY_WARNING)

    def _from_plant_rt(self, msg, stale: bool = False) -> None:
        """Real time: the plant streams its state (SIM_SENS_HZ); a cycle runs on the first
        measurement at or after the next cycle time, in simulation time, and its command goes
        out at once, so the input the filter assumes held from the measurement on is applied
        within the cycle's computing time. A measurement a whole period past the cycle time
        means cycles were missed: those are the deadline overruns. ``stale``: a newer state
        is already waiting; this one is taken in (time, measurement) but runs no cycle."""
        if msg.get_type() != "HIL_STATE_QUATERNION":
            self._from_plant(msg)
            return
        self.last_plant_rx = time.monotonic()
        nxt = self._next_cycle_us
        t_us, last = int(msg.time_usec), self.t_us
        if (stale or (nxt is not None and t_us < nxt)) and last is not None and \
                last < t_us <= last + MAX_PLANT_JUMP_US and self.meas is not None:
            # a state that runs no cycle (a newer one is waiting, or the next cycle is not
            # due), neither a restart nor garbage: not decoded (the cycle's state will be)
            return
        self._on_state(msg, run_cycle=False)
        if self.t_us is None or stale:
            return
        if nxt is not None and self.t_us < nxt:
            return
        rt = self.rt
        now = time.perf_counter() if rt is None else rt.rx_wall  # when it was read
        if nxt is not None and self.t_us >= nxt + self.dt_us:
            missed = (self.t_us - nxt) // self.dt_us
            self.overruns += missed
            self.overrun_events += 1
            why = "" if rt is None else rt.explain(now, self.dt_us, self.t_us)
            if self.overrun_events <= 10 or self.overrun_events % 100 == 0:  # where, on stderr
                self.log(f"heli-autopilot: overrun at t={self.t_us * 1e-6:.2f} s: {missed} "
                         f"cycle(s) missed ({self.overruns} so far, armed {self.armed}, "
                         f"mode {self.mode}): {why}")
        if rt is not None:
            rt.cycle_begins(now, self.t_us)
        self._cycle()  # its command goes out as soon as it is computed (Vehicle._output)

    def _send_controls(self, target_us: int) -> None:
        mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
        flags = LOCKSTEP_FLAG if self.lockstep else 0
        # packed straight from the fields (wire order: time_usec, flags, controls[16], mode)
        u = self.u.tolist() if isinstance(self.u, np.ndarray) else [float(v) for v in self.u]
        payload = _HAC.struct.pack(target_us, flags, *u, *_ZEROS12, mode)
        self.plant.send_raw(self.plant.pack_payload(_HAC, payload), self.plant_addr)
        if not self.lockstep and self.t_us is not None:
            self.latency.sent(self.t_us, self.u)
        self.pending_target_us = target_us
        self.last_send_wall = time.monotonic()
