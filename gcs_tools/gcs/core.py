"""The connection core: one pymavlink link, its I/O thread, waiting for messages, commands.

:class:`GroundStation` owns the link (sysid 255, compid 190, MAVLink 2, ardupilotmega
dialect, optionally signed) and carries the namespaces of the API as attributes
(``gs.action``, ``gs.mission``, ``gs.param``, ``gs.telemetry``, ``gs.faults``), the way
MAVSDK's ``System`` carries ``drone.action``, ``drone.mission_raw``, ``drone.param``.

Threading: one background I/O thread owns receiving. It parses every datagram, updates the
telemetry cache (the last message of each type per (sysid, compid)), writes the .tlog, hands
messages to the waiters that asked for them, and sends our HEARTBEAT once a second (monotonic
clock). Every send from any thread goes through one lock, so the pymavlink connection is never
entered by two senders at once; only the I/O thread ever calls its receive side. A waiter
subscribes *before* it sends its request, so no answer can slip past between the two.

The vehicle is the first HEARTBEAT whose type is not GCS and whose autopilot is not INVALID
(:meth:`GroundStation.wait_vehicle`). Commands are COMMAND_LONG with retries and an increasing
confirmation (:meth:`GroundStation.command_long`).

A namespace is a small class holding the GroundStation; it speaks its microservice through
``send``, ``_expect`` (register a waiter, then send) and ``_from`` (a source predicate), which
are the package's internal interface to the link.
"""

from __future__ import annotations

import contextlib
import copy
import queue
import socket
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator
from typing import TYPE_CHECKING, Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.mavlink import wire
from gcs_tools.gcs.action import Action
from gcs_tools.gcs.errors import CommandFailed, GcsError, LinkTimeout, enum_name
from gcs_tools.gcs.faults import Faults
from gcs_tools.gcs.ids import AUTOPILOT_COMPID, DEFAULT_URL, GCS_COMPID, GCS_SYSID
from gcs_tools.gcs.mission import Mission
from gcs_tools.gcs.param import Param
from gcs_tools.gcs.telemetry import Telemetry

if TYPE_CHECKING:
    from gcs_tools.gcs.telemetry import Recording

HEARTBEAT_PERIOD_S = 1.0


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


def _vehicle_time_s(msg) -> float | None:
    t = msg.get_type()
    if t in ("SYSTEM_TIME", "ATTITUDE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"):
        return msg.time_boot_ms * 1e-3
    if t == "HIL_STATE_QUATERNION":
        return msg.time_usec * 1e-6
    return None


class GroundStation:
    """A MAVLink ground station on one connection (see the module docstring).

    ``GroundStation(url)`` opens the connection and starts the I/O thread (heartbeats go out
    from then on); :meth:`wait_vehicle` finds the autopilot. ``target_system`` and
    ``target_component`` may also be set directly (e.g. to talk to the plant alone).
    """

    action: Action
    mission: Mission
    param: Param
    telemetry: Telemetry
    faults: Faults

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
        port = getattr(self.conn, "port", None)  # a UDP link: room for a fleet's bursts in
        if isinstance(port, socket.socket) and port.type == socket.SOCK_DGRAM:  # lockstep
            port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)  # while we are busy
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
        # each system's clock as last reported: sysid -> (vehicle s, monotonic s); telemetry
        self._clocks: dict[int, tuple[float, float]] = {}
        self._recording: Recording | None = None
        self._heartbeat = heartbeat
        self._next_hb = 0.0
        self._stop = threading.Event()
        self._named: dict[tuple[int, int, str], float] = {}  # (sysid, compid, name) -> value
        self._view_of: GroundStation | None = None  # vehicle(): the station owning the link
        self.resends: Counter[str] = Counter()  # requests sent again (no answer in time), by type
        self._bind_apis()
        self._thread = threading.Thread(target=self._io_loop, name="gcs-io", daemon=True)
        self._thread.start()

    def _bind_apis(self) -> None:
        self.action = Action(self)
        self.mission = Mission(self)
        self.param = Param(self)
        self.telemetry = Telemetry(self)
        self.faults = Faults(self)

    def vehicle(self, sysid: int, component: int = AUTOPILOT_COMPID) -> GroundStation:
        """A ground station for one vehicle of several on this link, by system id: the same
        connection, I/O thread and message cache, its own target (and so its own action,
        mission, param, telemetry and faults). Several vehicles reporting to one ground-station
        port is how MAVProxy and QGroundControl see a multi-vehicle SITL; what we send reaches
        every vehicle on the port (pymavlink's udpin sends to each client) and each acts only
        on what is addressed to its system id. Closing the view leaves the link open."""
        if not 1 <= int(sysid) <= 254:
            raise ValueError(f"system id {sysid} out of range (1..254)")
        view = copy.copy(self)
        view.target_system, view.target_component = int(sysid), int(component)
        view._view_of = self._view_of or self
        view._bind_apis()
        return view

    @property
    def vehicle_clock(self) -> tuple[float, float] | None:
        """The target's clock as last reported: (vehicle s, monotonic s), or None."""
        return self._clocks.get(self.target_system)

    @property
    def named_values(self) -> dict[tuple[int, str], float]:
        """The target system's NAMED_VALUE_FLOATs: (compid, name) -> last value."""
        with self._state_lock:
            return {(c, n): v for (sy, c, n), v in self._named.items()
                    if sy == self.target_system}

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
        if self._view_of is not None:  # a vehicle() view: the link is its owner's
            return
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(2.0)
        if self._recording is not None:
            self._recording.stop()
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
                msgs = self._receive(0.1)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                self._stop.wait(0.1)  # a closed or failing socket: do not spin
                continue
            for msg in msgs:
                if msg.get_type() != "BAD_DATA":
                    self._on_message(msg)

    def _receive(self, timeout_s: float) -> list:
        """The messages of the next datagram (after at most timeout_s); [] if none came.

        A UDP link without signing reads whole datagrams and decodes the clean ones with the
        autopilot's precomputed layouts (autopilot.lib.mavlink.wire: the same message objects
        as pymavlink's parser, at a fraction of its per-frame cost; the ground station sees
        every message the vehicle sends); anything else (garbage, a bad CRC, MAVLink 1, a
        signed frame) goes through pymavlink's parser as before. Other links (TCP, serial) and
        signed ones: pymavlink's recv_match."""
        conn = self.conn
        if not isinstance(conn, mavutil.mavudp) or conn.mav.signing.secret_key is not None:
            msg = conn.recv_match(blocking=True, timeout=timeout_s)
            return [] if msg is None else [msg]
        if not conn.select(timeout_s):  # (what pymavlink buffered is never a whole frame)
            return []
        data = conn.recv()
        if not data:
            return []
        msgs = wire.decode_datagram(data) if conn.mav.buf_len() == 0 else None
        if msgs is None:  # the slow way (or the rest of a stream pymavlink has begun)
            msgs = conn.mav.parse_buffer(data) or []
        for m in msgs:
            conn.post_message(m)
        return msgs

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
                self._named[(key[0], key[1], msg.name)] = float(msg.value)
            vt = _vehicle_time_s(msg)
            if vt is not None:
                self._clocks[key[0]] = (vt, now)
            rec = self._recording
            waiters = list(self._waiters)
        if rec is not None:
            rec.write(msg)
        for w in waiters:
            w.offer(msg)

    # -- the .tlog tap (telemetry.record makes the Recording) -------------------------------
    def _start_recording(self, rec: Recording) -> None:
        with self._state_lock:
            if self._recording is not None:
                raise GcsError(f"already recording to {self._recording.path}")
            self._recording = rec

    def _stop_recording(self, rec: Recording) -> bool:
        """Detach rec if it is the one being written; True if it was."""
        with self._state_lock:
            if self._recording is not rec:
                return False
            self._recording = None
        return True

    # -- waiting for messages -------------------------------------------------------------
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
        """The target's STATUSTEXT texts received since a monotonic time (of one component)."""
        with self._state_lock:
            return [text for t, s, c, text in self.statustexts
                    if t >= t_monotonic and s == self.target_system
                    and (component is None or c == component)]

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
