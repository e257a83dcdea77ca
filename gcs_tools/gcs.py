"""The ground station's Python API: a MAVLink client of the vehicle (autopilot and plant).

:class:`GroundStation` wraps one pymavlink connection (sysid 255, compid 190, MAVLink 2,
ardupilotmega dialect) and speaks the client side of the standard microservices:

- heartbeat: the vehicle is the first HEARTBEAT whose type is not GCS and whose autopilot is
  not INVALID (:meth:`GroundStation.wait_vehicle`); we send our own GCS HEARTBEAT at 1 Hz;
- parameters on any component (the autopilot is compid 1, the plant compid 25, reached
  through the autopilot's routing): get, set (retries; a refusal raises with the vehicle's
  STATUSTEXT reason), list (by index, missing indices re-requested, like MAVProxy), files in
  the MAVProxy .parm format, descriptions from the parameter tables;
- missions (MISSION_ITEM_INT, per https://mavlink.io/en/services/mission.html): upload,
  download, clear, set current, from and to .waypoints / .plan files;
- commands (COMMAND_LONG with retries and an increasing confirmation): arm, takeoff, modes
  (PX4-style custom modes as MAVSDK sends them), mission start, land, RTL, speed;
- faults: the plant's FLT_ parameters behind one call (:data:`FAULTS`);
- a .tlog recorder (pymavlink's format: 8-byte big-endian microseconds, then the packet).

Threading: one background I/O thread owns receiving. It parses every datagram, updates the
telemetry cache (the last message of each type per (sysid, compid)), writes the .tlog, hands
messages to the waiters that asked for them, and sends our HEARTBEAT once a second (monotonic
clock). Every send from any thread goes through one lock, so the pymavlink connection is never
entered by two senders at once; only the I/O thread ever calls its receive side. A waiter
subscribes *before* it sends its request, so no answer can slip past between the two.

Clocks: every wait uses ``time.monotonic``; nothing sleeps waiting for an event. Long waits
(:meth:`GroundStation.wait_mission_complete`) measure their timeout in the vehicle's time
(SYSTEM_TIME / ATTITUDE time_boot_ms, HIL_STATE_QUATERNION time_usec), so a lockstep flight
that runs faster or slower than real time is timed by simulation seconds; a wall-clock guard
only catches a dead link (the vehicle's clock standing still).
"""

from __future__ import annotations

import contextlib
import math
import queue
import struct
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.geodesy import e7_to_deg
from autopilot.lib.mavlink import modes, plant_link
from autopilot.lib.params import ParamDef, ParamTable, fmt_value
from autopilot.mission import MissionItem
from sitl.faults import ACTUATOR_CHANNELS, SENSOR_CHANNELS, SENSOR_UNITS, ActuatorMode, SensorMode
from sitl.sim_params import MODEL_FAULT_PARAMS
from sitl.sim_params import TABLE as SIM_TABLE

GCS_SYSID = 255
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
PLANT_COMPID = plant_link.PLANT_COMPID  # 25
DEFAULT_URL = "udpin:0.0.0.0:14550"
HEARTBEAT_PERIOD_S = 1.0
FORCE_DISARM_MAGIC = 21196

# Mission protocol timing. The spec (and QGC) wait 1500 ms per step and retry 5 times: at 20 %
# loss each way a step then fails once in 450, a 52-item mission one time in 9. Like the
# implementations that survive lossy links -- ArduPilot re-requests a missing item every 1 s and
# gives up after 8 s without one, PX4 every 0.25 s for 5 s, MAVProxy re-requests missing items
# every 2 s until complete -- a step is repeated every 0.5 s and given up after 8 s of silence.
MISSION_TIMEOUT_S = 0.5
MISSION_RETRIES = 16
# Parameter get/set: re-sent every timeout_s (1 s) up to 10 times (MAVProxy: 3 times at 1 s,
# which fails one set in 20 at 20 % loss each way; here one in 80000).
PARAM_RETRIES = 10


class GcsError(RuntimeError):
    """A request the vehicle refused or did not answer; the message says why."""


class LinkTimeout(GcsError, TimeoutError):
    """Nothing (or not the expected answer) arrived in time."""


class ParamRefused(GcsError):
    """PARAM_SET refused: ``reason`` is the vehicle's STATUSTEXT (or a description)."""

    def __init__(self, name: str, value: float, held: float | None, reason: str) -> None:
        self.name, self.value, self.held, self.reason = name, value, held, reason
        held_text = "" if held is None else f" (still {fmt_value(held)})"
        super().__init__(f"{name} = {fmt_value(value)} refused{held_text}: {reason}")


class CommandFailed(GcsError):
    def __init__(self, command: int, result: int, reason: str = "") -> None:
        self.command, self.result, self.reason = command, result, reason
        text = f"{enum_name('MAV_CMD', command)}: {enum_name('MAV_RESULT', result)}"
        super().__init__(f"{text}: {reason}" if reason else text)


class MissionError(GcsError):
    def __init__(self, what: str, result: int | None = None, reason: str = "") -> None:
        self.result = result
        text = what if result is None else f"{what}: {enum_name('MAV_MISSION_RESULT', result)}"
        super().__init__(f"{text}: {reason}" if reason else text)


def enum_name(enum: str, value: int) -> str:
    """'MAV_RESULT_DENIED' for enum_name('MAV_RESULT', 2); the number if unknown."""
    entry = mavlink.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else f"{enum} {value}"


# -- flight modes: PX4 custom modes, as MAVSDK sends them to a generic autopilot ----------------

MODES = modes.PX4_MODES
mode_numbers = modes.numbers
encode_custom_mode = modes.encode
decode_custom_mode = modes.decode


# -- faults: the plant's FLT_ parameters --------------------------------------------------------

@dataclass(frozen=True)
class FaultSpec:
    """One injectable fault. kind: 'model' (a parameter step or ramp), 'actuator', 'sensor'.

    ``group`` is the FLT_ group (FLT_<group>_...); ``modes`` the named modes (actuator and
    sensor faults) with their FLT_<group>_MODE values.
    """

    name: str
    kind: str
    group: str
    description: str
    modes: dict[str, int]
    units: str = ""


def _fault_table() -> dict[str, FaultSpec]:
    out: dict[str, FaultSpec] = {}
    for group, (_, units, (lo, hi), what) in MODEL_FAULT_PARAMS.items():
        out[group.lower()] = FaultSpec(
            group.lower(), "model", group,
            f"{what}: VALUE is the faulted value in [{fmt_value(lo)}, {fmt_value(hi)}]"
            + (f" {units}" if units else "") + "; --ramp from nominal", {}, units)
    amodes = {m.name.lower(): int(m) for m in ActuatorMode if m != ActuatorMode.NONE}
    for ch in ACTUATOR_CHANNELS:
        out[ch.lower()] = FaultSpec(
            ch.lower(), "actuator", ch,
            f"{ch.lower()} actuator: MODE[:VALUE], lock | hardover[:pos] | float | loe:factor",
            amodes)
    smodes = {m.name.lower(): int(m) for m in SensorMode if m != SensorMode.NONE}
    for ch, units in zip(SENSOR_CHANNELS, SENSOR_UNITS, strict=True):
        out[f"s{ch.lower()}"] = FaultSpec(
            f"s{ch.lower()}", "sensor", f"S{ch}",
            f"sensor {ch.lower()}: bias:{units} | drift:{units}/s | freeze", smodes, units)
    return out


FAULTS: dict[str, FaultSpec] = _fault_table()


def fault_params(name: str, value: float | str, at_s: float | None = None,
                 ramp_s: float = 0.0) -> list[tuple[str, float]]:
    """The FLT_ parameter assignments (in the order to send) that inject a fault.

    - model faults (xu, ac, alon, col): value is the faulted value; sets _VAL, _T, _RAMP, then
      _EN = 1 (the enable last, so the plant builds the fault from the final values);
    - actuator faults (dlat, dlon, dped, dcol): value is 'lock', 'hardover[:POS]', 'float' or
      'loe:FACTOR' (or a number: the mode value); sets _VAL, _T, then _MODE last;
    - sensor faults (su ... sd): value is 'bias:X', 'drift:X' or 'freeze'; sets _VAL, _T, _MODE.

    ``at_s`` is the onset in simulation seconds (None: now, -1 on the wire).
    """
    spec = fault_spec(name)
    onset = -1.0 if at_s is None else float(at_s)
    g = spec.group
    if spec.kind == "model":
        return [(f"FLT_{g}_VAL", float(value)), (f"FLT_{g}_T", onset),
                (f"FLT_{g}_RAMP", float(ramp_s)), (f"FLT_{g}_EN", 1)]
    if ramp_s:
        raise ValueError(f"{spec.name}: --ramp applies to model faults only")
    mode, mval = _parse_mode(spec, value)
    return [(f"FLT_{g}_VAL", mval), (f"FLT_{g}_T", onset), (f"FLT_{g}_MODE", mode)]


def fault_clear_params(name: str) -> list[tuple[str, float]]:
    """The assignments that clear a fault (_EN = 0, or _MODE = 0)."""
    spec = fault_spec(name)
    key = "EN" if spec.kind == "model" else "MODE"
    return [(f"FLT_{spec.group}_{key}", 0)]


def fault_spec(name: str) -> FaultSpec:
    """The FAULTS entry of a name ('xu', 'DCOL', 'flt_spsi'); ValueError if unknown."""
    key = name.strip().lower()
    if key.startswith("flt_"):
        key = key[4:]
    if key not in FAULTS:
        raise ValueError(f"unknown fault {name!r}; known: {', '.join(FAULTS)}")
    return FAULTS[key]


def _parse_mode(spec: FaultSpec, value: float | str) -> tuple[int, float]:
    """(mode number, FLT_<g>_VAL) from 'hardover:0.5', 'lock', 'bias:0.2' or a mode number."""
    defaults = {"hardover": 1.0, "loe": 0.5}  # full deflection; half effectiveness
    if isinstance(value, (int, float)):
        mode_number = int(value)
        if mode_number not in spec.modes.values():
            raise ValueError(f"{spec.name}: mode {value} is not one of {spec.modes}")
        return mode_number, 1.0 if spec.kind == "actuator" else 0.0
    text = str(value).strip().lower()
    mode_text, _, val_text = text.partition(":")
    if mode_text not in spec.modes:
        try:
            return _parse_mode(spec, int(mode_text))
        except ValueError:
            raise ValueError(f"{spec.name}: mode {mode_text!r}; expected one of "
                             f"{', '.join(spec.modes)}") from None
    if val_text:
        mval = float(val_text)
    elif mode_text in ("bias", "drift"):
        raise ValueError(f"{spec.name}: {mode_text} needs a value, e.g. {mode_text}:0.1")
    else:
        mval = defaults.get(mode_text, 1.0 if spec.kind == "actuator" else 0.0)
    return spec.modes[mode_text], mval


# -- parameter tables (descriptions for param show) --------------------------------------------

def param_tables() -> dict[int, ParamTable]:
    """compid -> the parameter table of that component (the ones importable here)."""
    tables: dict[int, ParamTable] = {PLANT_COMPID: SIM_TABLE}
    try:
        from autopilot.ap_params import TABLE as AP_TABLE
    except Exception:  # not written yet, or broken: the descriptions are optional
        pass
    else:
        tables[AUTOPILOT_COMPID] = AP_TABLE
    return tables


def find_param_def(name: str, component: int | None = None) -> tuple[int, ParamDef] | None:
    """(compid, definition) of a parameter, looked up in that component's table (or any)."""
    tables = param_tables()
    order = [component] if component in tables else []
    order += [c for c in tables if c not in order]
    for comp in order:
        d = tables[comp].get(name)
        if d is not None:
            return comp, d
    return None


def default_component(name: str) -> int:
    """The component that owns a parameter by its prefix: SIM_/FLT_ the plant, else 1."""
    return PLANT_COMPID if name.upper().startswith(("SIM_", "FLT_")) else AUTOPILOT_COMPID


def _f32(x: float) -> float:
    try:
        return struct.unpack("<f", struct.pack("<f", float(x)))[0]
    except OverflowError:
        return math.copysign(math.inf, x)


def _same_value(sent: float, echoed: float) -> bool:
    a, b = _f32(sent), _f32(echoed)
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b or abs(a - b) <= 1e-6 * max(1.0, abs(a))


# -- the client ---------------------------------------------------------------------------------

class _Waiter:
    """Messages of some types (and a predicate) arriving after the waiter was registered."""

    def __init__(self, types: Iterable[str], predicate: Callable[[Any], bool] | None) -> None:
        self.types = frozenset(types)
        self.predicate = predicate
        self.q: queue.Queue = queue.Queue()

    def offer(self, msg) -> None:
        if msg.get_type() in self.types and (self.predicate is None or self.predicate(msg)):
            self.q.put(msg)

    def get(self, timeout_s: float):
        """The next message, or None after timeout_s (monotonic)."""
        try:
            return self.q.get(timeout=max(0.0, timeout_s))
        except queue.Empty:
            return None


class Recording:
    """A .tlog being written (see :meth:`GroundStation.record`); a context manager."""

    def __init__(self, gcs: GroundStation, path: Path) -> None:
        self.gcs, self.path = gcs, path
        self.count = 0

    def stop(self) -> None:
        self.gcs._stop_recording(self)

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


class GroundStation:
    """A MAVLink ground station on one connection (see the module docstring).

    ``GroundStation(url)`` opens the connection and starts the I/O thread (heartbeats go out
    from then on); :meth:`wait_vehicle` finds the autopilot. ``target_system`` and
    ``target_component`` may also be set directly (e.g. to talk to the plant alone).
    """

    def __init__(self, url: str = DEFAULT_URL, target_system: int = 1,
                 target_component: int = AUTOPILOT_COMPID, heartbeat: bool = True,
                 timeout_s: float = 1.0, signing_key: bytes | None = None) -> None:
        self.url = url
        self.timeout_s = timeout_s
        self.target_system = target_system
        self.target_component = target_component
        self.conn = mavutil.mavlink_connection(url, source_system=GCS_SYSID,
                                               source_component=GCS_COMPID,
                                               dialect="ardupilotmega", autoreconnect=True)
        # MAVLink 2 from the first packet (pymavlink would start in 1 and switch on receipt;
        # PARAM_ERROR and the mission_type extensions need 2).
        self.conn.mav = mavlink.MAVLink(self.conn, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.conn.mav.robust_parsing = True
        self.conn.WIRE_PROTOCOL_VERSION = "2.0"
        self.conn.first_byte = False
        if signing_key is not None:
            # MAVLink 2 signing (load_signing_key makes the 32-byte key): all we
            # send is signed; what arrives unsigned is accepted, as MAVProxy's allow_unsigned
            # default does (the plant's messages reach us routed, unsigned)
            self.conn.setup_signing(bytes(signing_key), sign_outgoing=True,
                                    allow_unsigned_callback=lambda mav, msg_id: True)
        self._send_lock = threading.Lock()
        self._state_lock = threading.Lock()
        self._waiters: list[_Waiter] = []
        self.messages: dict[tuple[int, int], dict[str, Any]] = {}
        self.statustexts: deque[tuple[float, int, int, str]] = deque(maxlen=500)
        self.last_rx_s: dict[tuple[int, int], float] = {}
        self._vehicle_time: tuple[float, float] | None = None  # (vehicle s, monotonic s)
        self._recording: tuple[Recording, Any] | None = None
        self._heartbeat = heartbeat
        self._next_hb = 0.0
        self._stop = threading.Event()
        self.mission_count: int | None = None
        self.named_values: dict[tuple[int, str], float] = {}  # (compid, name) -> last value
        self.resends: Counter[str] = Counter()  # requests sent again (no answer in time), by type
        self._thread = threading.Thread(target=self._io_loop, name="gcs-io", daemon=True)
        self._thread.start()

    @classmethod
    def connect(cls, url: str = DEFAULT_URL, timeout_s: float = 10.0, **kw) -> GroundStation:
        """Open url and wait for the vehicle's HEARTBEAT; close again if none comes."""
        gs = cls(url, **kw)
        try:
            gs.wait_vehicle(timeout_s)
        except BaseException:
            gs.close()
            raise
        return gs

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(2.0)
        if self._recording is not None:
            self._recording[0].stop()
        with self._send_lock:
            self.conn.close()

    def __enter__(self) -> GroundStation:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- I/O ------------------------------------------------------------------------------
    def send(self, name: str, *args) -> None:
        """conn.mav.<name>_send(*args) under the send lock."""
        with self._send_lock:
            getattr(self.conn.mav, f"{name}_send")(*args)

    def _send_heartbeat(self) -> None:
        self.send("heartbeat", mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                  mavlink.MAV_STATE_ACTIVE)

    def _io_loop(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            if self._heartbeat and now >= self._next_hb:
                self._next_hb = now + HEARTBEAT_PERIOD_S
                with contextlib.suppress(OSError):
                    self._send_heartbeat()
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.1)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                self._stop.wait(0.1)  # a closed or failing socket: do not spin
                continue
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            self._on_message(msg)

    def _on_message(self, msg) -> None:
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        t = msg.get_type()
        now = time.monotonic()
        with self._state_lock:
            self.messages.setdefault(key, {})[t] = msg
            self.last_rx_s[key] = now
            if t == "STATUSTEXT":
                self.statustexts.append((now, key[0], key[1], msg.text))
            elif t == "NAMED_VALUE_FLOAT":
                self.named_values[(key[1], msg.name)] = float(msg.value)
            if key[0] == self.target_system:
                vt = _vehicle_time_s(msg)
                if vt is not None:
                    self._vehicle_time = (vt, now)
            rec = self._recording
            waiters = list(self._waiters)
        if rec is not None:
            recording, f = rec
            usec = int(time.time() * 1e6) & ~3  # the tlog stamp is wall time (pymavlink's)
            f.write(struct.pack(">Q", usec) + msg.get_msgbuf())
            recording.count += 1
        for w in waiters:
            w.offer(msg)

    @contextlib.contextmanager
    def _expect(self, types: Iterable[str], predicate: Callable[[Any], bool] | None = None
                ) -> Iterator[_Waiter]:
        """Register a waiter for messages arriving from now on (register, then send)."""
        w = _Waiter(types, predicate)
        with self._state_lock:
            self._waiters.append(w)
        try:
            yield w
        finally:
            with self._state_lock:
                self._waiters.remove(w)

    def subscribe(self, types: Iterable[str], predicate: Callable[[Any], bool] | None = None):
        """A context manager yielding a waiter that queues every message of the types
        arriving from now on (``w.get(timeout_s)`` -> message or None)."""
        return self._expect(types, predicate)

    def _from(self, component: int | None = None) -> Callable[[Any], bool]:
        def pred(m) -> bool:
            return m.get_srcSystem() == self.target_system and (
                component is None or m.get_srcComponent() == component)
        return pred

    # -- telemetry ------------------------------------------------------------------------
    def last(self, mtype: str, component: int | None = None, system: int | None = None):
        """The last message of a type from (system, component) (defaults: the target)."""
        key = (self.target_system if system is None else system,
               self.target_component if component is None else component)
        with self._state_lock:
            return self.messages.get(key, {}).get(mtype)

    def wait_message(self, mtype: str | Iterable[str],
                     condition: Callable[[Any], bool] | None = None,
                     timeout_s: float = 5.0, component: int | None = None):
        """The next message of the type(s) (from the target system, and component if given)
        satisfying condition; LinkTimeout after timeout_s (monotonic)."""
        types = [mtype] if isinstance(mtype, str) else list(mtype)
        src = self._from(component)

        def pred(m):
            return src(m) and (condition is None or condition(m))

        deadline = time.monotonic() + timeout_s
        with self._expect(types, pred) as w:
            m = w.get(deadline - time.monotonic())
        if m is None:
            raise LinkTimeout(f"no {'/'.join(types)} within {timeout_s:g} s")
        return m

    def wait_vehicle(self, timeout_s: float = 10.0):
        """Wait for an autopilot's HEARTBEAT (type != GCS, autopilot != INVALID); target it."""
        def is_vehicle(m) -> bool:
            return m.type != mavlink.MAV_TYPE_GCS and m.autopilot != mavlink.MAV_AUTOPILOT_INVALID

        with self._state_lock:
            for (sysid, compid), msgs in self.messages.items():
                hb = msgs.get("HEARTBEAT")
                if hb is not None and is_vehicle(hb):
                    self.target_system, self.target_component = sysid, compid
                    return hb
        deadline = time.monotonic() + timeout_s
        with self._expect(["HEARTBEAT"], is_vehicle) as w:
            hb = w.get(deadline - time.monotonic())
        if hb is None:
            raise LinkTimeout(f"no vehicle HEARTBEAT on {self.url} within {timeout_s:g} s")
        self.target_system, self.target_component = hb.get_srcSystem(), hb.get_srcComponent()
        return hb

    def statustexts_since(self, t_monotonic: float, component: int | None = None) -> list[str]:
        with self._state_lock:
            return [text for t, s, c, text in self.statustexts
                    if t >= t_monotonic and s == self.target_system
                    and (component is None or c == component)]

    def vehicle_time_s(self) -> float | None:
        """The vehicle's clock (s) as last reported (SYSTEM_TIME, ATTITUDE, ...), or None."""
        with self._state_lock:
            return None if self._vehicle_time is None else self._vehicle_time[0]

    @property
    def mode(self) -> str:
        hb = self.last("HEARTBEAT")
        return "?" if hb is None else decode_custom_mode(hb.custom_mode)

    @property
    def armed(self) -> bool:
        hb = self.last("HEARTBEAT")
        return bool(hb is not None and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    # -- parameters -----------------------------------------------------------------------
    def param_get(self, name: str, component: int = AUTOPILOT_COMPID,
                  retries: int = PARAM_RETRIES,
                  timeout_s: float | None = None) -> float:
        """PARAM_REQUEST_READ by name; the value (float cast). KeyError if it does not exist."""
        timeout_s = timeout_s or self.timeout_s
        name = name.upper()
        src = self._from(component)
        with self._expect(["PARAM_VALUE", "PARAM_ERROR"],
                          lambda m: src(m) and m.param_id == name) as w:
            for attempt in range(retries + 1):
                if attempt:
                    self.resends["PARAM_REQUEST_READ"] += 1
                self.send("param_request_read", self.target_system, component,
                          name.encode(), -1)
                m = w.get(timeout_s)
                if m is None:
                    continue
                if m.get_type() == "PARAM_ERROR":
                    raise KeyError(f"{name}: {enum_name('MAV_PARAM_ERROR', m.error)} "
                                   f"on component {component}")
                return float(m.param_value)
        raise LinkTimeout(f"{name}: no PARAM_VALUE from component {component} "
                          f"after {retries + 1} requests")

    def param_set(self, name: str, value: float, component: int = AUTOPILOT_COMPID,
                  retries: int = PARAM_RETRIES, timeout_s: float | None = None) -> float:
        """PARAM_SET and wait for the PARAM_VALUE echo; returns the value now held.

        Re-sent on timeout (up to retries times). Raises :class:`ParamRefused` (with the
        vehicle's STATUSTEXT reason) when PARAM_ERROR arrives or the echoed value differs.
        """
        timeout_s = timeout_s or self.timeout_s
        name = name.upper()
        value = float(value)
        src = self._from(component)
        ptype = mavlink.MAV_PARAM_TYPE_REAL32
        found = find_param_def(name, component)
        if found is not None and found[1].kind == "int":
            ptype = mavlink.MAV_PARAM_TYPE_INT32  # the value still travels as a float cast
        started = time.monotonic()
        with self._expect(["PARAM_VALUE", "PARAM_ERROR", "STATUSTEXT"], src) as w:
            for attempt in range(retries + 1):
                if attempt:
                    self.resends["PARAM_SET"] += 1
                self.send("param_set", self.target_system, component, name.encode(), value,
                          ptype)
                deadline = time.monotonic() + timeout_s
                held = None
                while (m := w.get(deadline - time.monotonic())) is not None:
                    t = m.get_type()
                    if t == "STATUSTEXT" or m.param_id != name:
                        continue
                    if t == "PARAM_ERROR":
                        raise ParamRefused(name, value, held,
                                           self._refusal_reason(w, started, component, name,
                                                                enum_name("MAV_PARAM_ERROR",
                                                                          m.error)))
                    held = float(m.param_value)
                    if _same_value(value, held):
                        return held
                    raise ParamRefused(name, value, held,
                                       self._refusal_reason(w, started, component, name,
                                                            "value not taken"))
        raise LinkTimeout(f"{name}: no PARAM_VALUE from component {component} after "
                          f"{retries + 1} PARAM_SET")

    def _refusal_reason(self, w: _Waiter, started: float, component: int, name: str,
                        fallback: str, wait_s: float = 0.5) -> str:
        """The STATUSTEXT explaining a refusal (it follows PARAM_VALUE / PARAM_ERROR)."""
        def mentions(text: str) -> bool:
            return name in text.upper()

        deadline = time.monotonic() + wait_s
        while True:
            texts = [t for t in self.statustexts_since(started, component) if mentions(t)]
            if texts:
                return " ".join(texts)
            m = w.get(deadline - time.monotonic())
            if m is None:
                return fallback
            if m.get_type() == "STATUSTEXT" and mentions(m.text):
                return m.text

    def param_list(self, component: int = AUTOPILOT_COMPID, timeout_s: float = 10.0,
                   progress: Callable[[int, int], None] | None = None) -> dict[str, float]:
        """Every parameter of a component, in index order (MAVProxy's fetch): the list is
        requested, indices that did not arrive are re-requested by index until complete."""
        src = self._from(component)
        got: dict[int, tuple[str, float]] = {}
        count: int | None = None
        gap_s = max(0.3, self.timeout_s)
        deadline = time.monotonic() + timeout_s
        with self._expect(["PARAM_VALUE"], src) as w:
            self.send("param_request_list", self.target_system, component)
            last_rx = time.monotonic()
            while count is None or len(got) < count:
                now = time.monotonic()
                if now > deadline:
                    have = "nothing" if count is None else f"{len(got)} of {count}"
                    raise LinkTimeout(f"param list of component {component}: {have} "
                                      f"after {timeout_s:g} s")
                m = w.get(min(deadline - now, 0.1))
                if m is not None:
                    last_rx = time.monotonic()
                    if m.param_count > 0 and 0 <= m.param_index < m.param_count:
                        count = m.param_count
                        if m.param_index not in got and progress is not None:
                            progress(len(got) + 1, count)
                        got[m.param_index] = (m.param_id, float(m.param_value))
                    continue
                if time.monotonic() - last_rx < gap_s:
                    continue
                last_rx = time.monotonic()
                if count is None:
                    self.send("param_request_list", self.target_system, component)
                    continue
                missing = [i for i in range(count) if i not in got]
                for i in missing[:32]:  # a burst at a time, like MAVProxy
                    self.send("param_request_read", self.target_system, component, b"", i)
        return {got[i][0]: got[i][1] for i in sorted(got)}

    def param_save(self, path: str | Path, component: int = AUTOPILOT_COMPID) -> int:
        """Fetch every parameter and write them as a MAVProxy .parm file; returns the count."""
        values = self.param_list(component)
        lines = [f"# parameters of system {self.target_system} component {component}\n"]
        lines += [f"{name:<16} {_parm_value(v)}\n" for name, v in values.items()]
        Path(path).write_text("".join(lines))
        return len(values)

    def param_load(self, path: str | Path, component: int = AUTOPILOT_COMPID,
                   ) -> tuple[int, list[str]]:
        """Set every parameter of a .parm file whose value differs from the vehicle's.

        Returns (number set, problems): refused values and unknown names are reported, the
        rest still set. The file is parsed as lib.params reads it (NAME VALUE, NAME,VALUE or
        QGC's 5 columns; # comments).
        """
        entries = read_parm(path)
        current = self.param_list(component)
        done, problems = 0, []
        for name, value in entries:
            if name not in current:
                problems.append(f"{name}: unknown on component {component}")
                continue
            if _same_value(value, current[name]):
                continue
            try:
                self.param_set(name, value, component)
                done += 1
            except GcsError as exc:
                problems.append(str(exc))
        return done, problems

    def param_show(self, name: str, component: int | None = None, fetch: bool = False,
                   echo: bool = True) -> str:
        """Print (echo) and return the description line of a parameter: value, range, units,
        meaning, from the component's table (sitl.sim_params / autopilot.ap_params). The value
        shown is the default, or the vehicle's current one with fetch=True."""
        found = find_param_def(name, component)
        if found is None:
            known = ", ".join(f"{c}" for c in param_tables())
            line = f"{name.upper()}: no description (tables known for components {known})"
        else:
            comp, pdef = found
            value = self.param_get(pdef.name, comp) if fetch else None
            line = f"[component {comp}] {pdef.describe(value)}"
        if echo:
            print(line)
        return line

    # -- commands -------------------------------------------------------------------------
    def command_long(self, command: int, *params: float, component: int | None = None,
                     retries: int = 3, timeout_s: float | None = None) -> int:
        """COMMAND_LONG and wait for its COMMAND_ACK; the MAV_RESULT.

        Re-sent with confirmation + 1 when no ACK arrives; IN_PROGRESS keeps waiting for the
        final result. LinkTimeout after retries + 1 sends.
        """
        timeout_s = timeout_s or self.timeout_s
        component = self.target_component if component is None else component
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        if len(p) != 7:
            raise ValueError(f"COMMAND_LONG takes at most 7 params, got {len(params)}")
        src = self._from(component)
        with self._expect(["COMMAND_ACK"], lambda m: src(m) and m.command == command) as w:
            for confirmation in range(retries + 1):
                if confirmation:
                    self.resends["COMMAND_LONG"] += 1
                self.send("command_long", self.target_system, component, command,
                          confirmation, *p)
                deadline = time.monotonic() + timeout_s
                while (m := w.get(deadline - time.monotonic())) is not None:
                    if m.result == mavlink.MAV_RESULT_IN_PROGRESS:
                        deadline = time.monotonic() + max(timeout_s, 5.0)
                        continue
                    return int(m.result)
        raise LinkTimeout(f"{enum_name('MAV_CMD', command)}: no COMMAND_ACK from component "
                          f"{component} after {retries + 1} tries")

    def command(self, command: int, *params: float, component: int | None = None,
                **kw) -> None:
        """command_long that raises CommandFailed (with the STATUSTEXT reason) unless
        ACCEPTED."""
        started = time.monotonic()
        result = self.command_long(command, *params, component=component, **kw)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            reason = " ".join(self.statustexts_since(started))
            raise CommandFailed(command, result, reason)

    def arm(self) -> None:
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def disarm(self, force: bool = False) -> None:
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                     FORCE_DISARM_MAGIC if force else 0)

    def takeoff(self, alt_m: float) -> None:
        """MAV_CMD_NAV_TAKEOFF to alt_m above home (param7, ArduCopter's convention); yaw and
        position NaN = keep / here."""
        nan = math.nan
        self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, float(alt_m))

    def mission_start(self, first: int = 0, last: int = 0) -> None:
        """MAV_CMD_MISSION_START (param1 first item, param2 last; 0, 0 = the whole mission)."""
        self.command(mavlink.MAV_CMD_MISSION_START, first, last)

    def set_mode(self, name: str) -> None:
        """MAV_CMD_DO_SET_MODE as MAVSDK sends it: param1 base mode (CUSTOM_MODE_ENABLED, plus
        SAFETY_ARMED when armed), param2 PX4 main mode, param3 sub mode."""
        main, sub = mode_numbers(name)
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        self.command(mavlink.MAV_CMD_DO_SET_MODE, base, main, sub)

    def land(self) -> None:
        nan = math.nan
        self.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan)

    def rtl(self) -> None:
        self.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    def set_speed(self, mps: float) -> None:
        """MAV_CMD_DO_CHANGE_SPEED: ground speed (type 1), throttle unchanged (-1)."""
        self.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, float(mps), -1)

    # -- missions -------------------------------------------------------------------------
    def mission_upload(self, items: list[MissionItem], timeout_s: float = MISSION_TIMEOUT_S,
                       retries: int = MISSION_RETRIES,
                       progress: Callable[[int, int], None] | None = None) -> None:
        """Upload a mission (MISSION_COUNT, answer each request, finish on MISSION_ACK).

        No answer to MISSION_COUNT: it is re-sent. A silence after the last item: the last
        item is re-sent (the vehicle answers a duplicate with its ACK again). A silence in
        between: wait (the vehicle re-requests), counting retries. Raises MissionError with
        the MAV_MISSION_RESULT name when refused.
        """
        items = [_with_seq(it, i) for i, it in enumerate(items)]
        n = len(items)
        mtype = mavlink.MAV_MISSION_TYPE_MISSION
        src = self._from(self.target_component)
        started = time.monotonic()

        def wanted(m) -> bool:
            return src(m) and getattr(m, "mission_type", mtype) == mtype

        with self._expect(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                          wanted) as w:
            self.send("mission_count", self.target_system, self.target_component, n, mtype, 0)
            requested: set[int] = set()
            last_sent: tuple[str, int] | None = None
            tries = 0
            while True:
                m = w.get(timeout_s)
                if m is None:
                    tries += 1
                    if tries > retries:
                        raise MissionError(f"mission upload: no answer after {tries} "
                                           f"timeouts ({len(requested)} of {n} items sent)")
                    if not requested:
                        self.resends["MISSION_COUNT"] += 1
                        self.send("mission_count", self.target_system, self.target_component,
                                  n, mtype, 0)
                    elif last_sent is not None and last_sent[1] == n - 1:
                        self.resends["MISSION_ITEM_INT"] += 1
                        self._send_item(items[n - 1], last_sent[0])
                    continue
                tries = 0
                t = m.get_type()
                if t == "MISSION_ACK":
                    if m.type == mavlink.MAV_MISSION_ACCEPTED:
                        if len(requested) < n:
                            raise MissionError(f"mission upload: accepted after only "
                                               f"{len(requested)} of {n} items")
                        self.mission_count = n
                        return
                    raise MissionError("mission upload refused", m.type,
                                       " ".join(self.statustexts_since(started)))
                if not 0 <= m.seq < n:
                    continue  # a request for an item that does not exist: ignore, it times out
                if m.seq in requested:
                    self.resends["MISSION_ITEM_INT"] += 1  # asked again: ours was lost
                self._send_item(items[m.seq], t)
                last_sent = (t, m.seq)
                if m.seq not in requested:
                    requested.add(m.seq)
                    if progress is not None:
                        progress(len(requested), n)

    def _send_item(self, it: MissionItem, request_type: str) -> None:
        if request_type == "MISSION_REQUEST":  # the (deprecated) float variant was asked for
            self.send("mission_item", self.target_system, self.target_component, it.seq,
                      it.frame, it.command, it.current, it.autocontinue, it.param1,
                      it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.z,
                      mavlink.MAV_MISSION_TYPE_MISSION)
        else:
            self.send("mission_item_int", self.target_system, self.target_component, it.seq,
                      it.frame, it.command, it.current, it.autocontinue, it.param1,
                      it.param2, it.param3, it.param4, it.x, it.y, it.z,
                      mavlink.MAV_MISSION_TYPE_MISSION)

    def mission_download(self, timeout_s: float = MISSION_TIMEOUT_S,
                         retries: int = MISSION_RETRIES,
                         progress: Callable[[int, int], None] | None = None,
                         ) -> list[MissionItem]:
        """Download the mission: MISSION_REQUEST_LIST, MISSION_REQUEST_INT per item (re-sent
        on timeout), MISSION_ACK at the end."""
        mtype = mavlink.MAV_MISSION_TYPE_MISSION
        tsys, tcomp = self.target_system, self.target_component
        src = self._from(tcomp)
        with self._expect(["MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"],
                          lambda m: src(m) and getattr(m, "mission_type", mtype) == mtype) as w:
            count = None
            for attempt in range(retries + 1):
                if attempt:
                    self.resends["MISSION_REQUEST_LIST"] += 1
                self.send("mission_request_list", tsys, tcomp, mtype)
                deadline = time.monotonic() + timeout_s
                while (m := w.get(deadline - time.monotonic())) is not None:
                    if m.get_type() == "MISSION_COUNT":
                        count = int(m.count)
                        break
                    if m.get_type() == "MISSION_ACK" and m.type != mavlink.MAV_MISSION_ACCEPTED:
                        raise MissionError("mission download refused", m.type)
                if count is not None:
                    break
            if count is None:
                raise MissionError(f"mission download: no MISSION_COUNT after {retries + 1} "
                                   "requests")
            items: list[MissionItem] = []
            for seq in range(count):
                item = None
                for attempt in range(retries + 1):
                    if attempt:
                        self.resends["MISSION_REQUEST_INT"] += 1
                    self.send("mission_request_int", tsys, tcomp, seq, mtype)
                    deadline = time.monotonic() + timeout_s
                    while (m := w.get(deadline - time.monotonic())) is not None:
                        if m.get_type().startswith("MISSION_ITEM") and m.seq == seq:
                            item = MissionItem.from_msg(m)
                            break
                    if item is not None:
                        break
                if item is None:
                    raise MissionError(f"mission download: item {seq} of {count} never came")
                items.append(item)
                if progress is not None:
                    progress(seq + 1, count)
            self.send("mission_ack", tsys, tcomp, mavlink.MAV_MISSION_ACCEPTED, mtype, 0)
        self.mission_count = count
        return items

    def mission_clear(self, timeout_s: float = MISSION_TIMEOUT_S,
                      retries: int = MISSION_RETRIES) -> None:
        """MISSION_CLEAR_ALL, re-sent until MISSION_ACK; MissionError if refused."""
        mtype = mavlink.MAV_MISSION_TYPE_MISSION
        src = self._from(self.target_component)
        with self._expect(["MISSION_ACK"], src) as w:
            for _ in range(retries + 1):
                self.send("mission_clear_all", self.target_system, self.target_component, mtype)
                m = w.get(timeout_s)
                if m is None:
                    continue
                if m.type != mavlink.MAV_MISSION_ACCEPTED:
                    raise MissionError("mission clear refused", m.type)
                self.mission_count = 0
                return
        raise MissionError(f"mission clear: no MISSION_ACK after {retries + 1} tries")

    def mission_set_current(self, seq: int, timeout_s: float = MISSION_TIMEOUT_S,
                            retries: int = 3) -> None:
        """Make seq the current item: MAV_CMD_DO_SET_MISSION_CURRENT, or (if the vehicle does
        not support the command) MISSION_SET_CURRENT confirmed by MISSION_CURRENT."""
        try:
            result = self.command_long(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, seq,
                                       retries=1, timeout_s=timeout_s)
        except LinkTimeout:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        if result == mavlink.MAV_RESULT_ACCEPTED:
            return
        if result != mavlink.MAV_RESULT_UNSUPPORTED:
            raise CommandFailed(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, result)
        src = self._from(self.target_component)
        with self._expect(["MISSION_CURRENT"], lambda m: src(m) and m.seq == seq) as w:
            for _ in range(retries + 1):
                self.send("mission_set_current", self.target_system, self.target_component,
                          seq)
                if w.get(timeout_s) is not None:
                    return
        raise MissionError(f"mission set current {seq}: not confirmed")

    def mission_upload_file(self, path: str | Path, **kw) -> list[MissionItem]:
        """Upload a .waypoints or .plan file (gcs_tools.mission_files); returns its items."""
        from gcs_tools.mission_files import load_mission

        items = load_mission(path)
        self.mission_upload(items, **kw)
        return items

    def mission_download_file(self, path: str | Path, **kw) -> list[MissionItem]:
        """Download the mission and save it as .waypoints or .plan (by the suffix)."""
        from gcs_tools.mission_files import save_mission

        items = self.mission_download(**kw)
        save_mission(path, items)
        return items

    def wait_mission_complete(self, timeout_s: float = 600.0,
                              progress: Callable[[int, float | None], None] | None = None,
                              last_seq: int | None = None, stall_s: float = 15.0) -> None:
        """Until MISSION_ITEM_REACHED of the last item and EXTENDED_SYS_STATE landed_state
        ON_GROUND after it.

        timeout_s is vehicle (simulation) time once the vehicle reports its clock, wall time
        until then; LinkTimeout if the vehicle's clock (or, without one, every message from
        it) stands still for stall_s wall seconds. ``progress(seq, distance_m)`` is called on
        each MISSION_CURRENT (distance from NAV_CONTROLLER_OUTPUT.wp_dist, None if unknown).
        ``last_seq`` defaults to the last uploaded or downloaded mission's, else
        MISSION_CURRENT.total - 1.
        """
        reached_last = False
        src = self._from(self.target_component)
        wall_start = time.monotonic()
        sim_start = self.vehicle_time_s()
        last_progress = (time.monotonic(), self.vehicle_time_s())
        types = ["MISSION_ITEM_REACHED", "EXTENDED_SYS_STATE", "MISSION_CURRENT", "HEARTBEAT",
                 "SYSTEM_TIME", "ATTITUDE"]
        if last_seq is None and self.mission_count:
            last_seq = self.mission_count - 1
        with self._expect(types, src) as w:
            while True:
                m = w.get(0.2)
                now = time.monotonic()
                vt = self.vehicle_time_s()
                if vt is not None and sim_start is None:
                    sim_start = vt
                if vt != last_progress[1] or (vt is None and m is not None):
                    last_progress = (now, vt)
                elif now - last_progress[0] > stall_s:
                    raise LinkTimeout(f"mission: the vehicle has been silent (or its clock "
                                      f"stopped) for {stall_s:g} s")
                elapsed = (vt - sim_start) if (vt is not None and sim_start is not None) \
                    else now - wall_start
                if elapsed > timeout_s:
                    raise LinkTimeout(f"mission not complete after {timeout_s:g} s "
                                      f"({'simulation' if vt is not None else 'wall'} time)")
                if m is None:
                    continue
                t = m.get_type()
                if t == "MISSION_CURRENT":
                    if last_seq is None and getattr(m, "total", 0) not in (0, 65535):
                        last_seq = int(m.total) - 1
                    if progress is not None:
                        nav = self.last("NAV_CONTROLLER_OUTPUT")
                        progress(int(m.seq), None if nav is None else float(nav.wp_dist))
                elif t == "MISSION_ITEM_REACHED":
                    if last_seq is not None and m.seq >= last_seq:
                        reached_last = True
                elif t == "EXTENDED_SYS_STATE":
                    if reached_last and m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
                        return
                elif t == "HEARTBEAT" and \
                        m.system_status == mavlink.MAV_STATE_FLIGHT_TERMINATION:
                    raise MissionError("mission aborted: vehicle in FLIGHT_TERMINATION: "
                                       + " ".join(self.statustexts_since(wall_start)))

    # -- faults (on the plant) --------------------------------------------------------------
    def fault(self, name: str, value: float | str, at_s: float | None = None,
              ramp_s: float = 0.0) -> list[tuple[str, float]]:
        """Inject a fault in the plant (see :func:`fault_params`); returns what was set."""
        assignments = fault_params(name, value, at_s, ramp_s)
        for pname, v in assignments:
            self.param_set(pname, v, PLANT_COMPID)
        return assignments

    def fault_clear(self, name: str) -> list[tuple[str, float]]:
        assignments = fault_clear_params(name)
        for pname, v in assignments:
            self.param_set(pname, v, PLANT_COMPID)
        return assignments

    # -- recording --------------------------------------------------------------------------
    def record(self, path: str | Path) -> Recording:
        """Write every message received from now on to a .tlog (pymavlink's format, as
        mavutil's setup_logfile writes it) until the Recording is stopped or closed."""
        path = Path(path)
        f = open(path, "wb")  # closed by Recording.stop
        rec = Recording(self, path)
        with self._state_lock:
            if self._recording is not None:
                f.close()
                raise GcsError(f"already recording to {self._recording[0].path}")
            self._recording = (rec, f)
        return rec

    def _stop_recording(self, rec: Recording) -> None:
        with self._state_lock:
            if self._recording is None or self._recording[0] is not rec:
                return
            _, f = self._recording
            self._recording = None
        f.close()

    # -- status line ------------------------------------------------------------------------
    def status_line(self) -> str:
        """mode, armed, position, battery, mission seq, the autopilot's estimates."""
        hb = self.last("HEARTBEAT")
        if hb is None:
            return "no vehicle heartbeat"
        parts = [f"{self.mode:<13}", "ARMED   " if self.armed else "disarmed"]
        gp = self.last("GLOBAL_POSITION_INT")
        if gp is not None:
            parts.append(f"lat {e7_to_deg(gp.lat):.7f} lon {e7_to_deg(gp.lon):.7f} "
                         f"alt {gp.relative_alt * 1e-3:6.1f} m")
        else:
            parts.append("pos n/a")
        ss = self.last("SYS_STATUS")
        if ss is not None and ss.battery_remaining >= 0:
            parts.append(f"batt {ss.battery_remaining}%")
        else:
            parts.append("batt n/a")
        mc = self.last("MISSION_CURRENT")
        total = getattr(mc, "total", 0) if mc is not None else 0
        seq_text = "n/a" if mc is None else (f"{mc.seq}/{total}" if total not in (0, 65535)
                                             else f"{mc.seq}")
        parts.append(f"wp {seq_text}")
        est_text = self.estimates_text()
        parts.append(f"est {est_text}" if est_text else "est n/a")
        vt = self.vehicle_time_s()
        if vt is not None:
            parts.append(f"t {vt:7.1f} s")
        return "  ".join(parts)

    def estimates_text(self) -> str:
        """The autopilot's NAMED_VALUE_FLOAT values (parameter estimates), 'NAME=v ...'."""
        with self._state_lock:
            named = {name: v for (comp, name), v in self.named_values.items()
                     if comp == self.target_component}
        return " ".join(f"{k}={fmt_value(round(v, 4))}" for k, v in sorted(named.items()))


def _vehicle_time_s(msg) -> float | None:
    t = msg.get_type()
    if t in ("SYSTEM_TIME", "ATTITUDE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"):
        return msg.time_boot_ms * 1e-3
    if t == "HIL_STATE_QUATERNION":
        return msg.time_usec * 1e-6
    return None


def _with_seq(it: MissionItem, seq: int) -> MissionItem:
    if it.seq == seq:
        return it
    from dataclasses import replace

    return replace(it, seq=seq)


def _parm_value(v: float) -> str:
    return str(int(v)) if float(v).is_integer() and abs(v) < 2**24 else repr(float(v))


def read_parm(path: str | Path) -> list[tuple[str, float]]:
    """(NAME, value) entries of a .parm file (MAVProxy NAME VALUE, Mission Planner NAME,VALUE,
    QGC SYSID COMPID NAME VALUE TYPE; # comments). ValueError naming the line otherwise."""
    import re

    out = []
    for lineno, line in enumerate(Path(path).read_text().splitlines(), start=1):
        body = line.split("#", 1)[0].strip()
        if not body:
            continue
        fields = [f for f in re.split(r"[\s,]+", body) if f]
        if len(fields) == 5 and fields[0].isdigit() and fields[1].isdigit():
            fields = fields[2:4]
        if len(fields) != 2:
            raise ValueError(f"{path}:{lineno}: expected 'NAME VALUE', got {body!r}")
        try:
            out.append((fields[0].upper(), float(fields[1])))
        except ValueError:
            raise ValueError(f"{path}:{lineno}: {fields[1]!r} is not a number") from None
    return out


__all__ = [
    "FAULTS", "MODES", "CommandFailed", "FaultSpec", "GcsError", "GroundStation",
    "LinkTimeout", "MissionError", "ParamRefused", "Recording", "decode_custom_mode",
    "encode_custom_mode", "fault_clear_params", "fault_params", "fault_spec", "mode_numbers",
    "read_parm",
]
