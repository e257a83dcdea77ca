"""Bad input on every MAVLink endpoint of both processes (issue 7).

Given the plant (heli-sitl's PlantServer) and the vehicle (heli-autopilot's Vehicle), fed
random bytes, truncated frames, frames with bad CRCs or unknown message ids, and well-framed
messages of any type with NaN, infinite or out-of-range fields, wrong targets and oversized
parameter names, Then nothing raises, nothing changes that the message was not entitled to
change (parameters, plant time and inputs, arming, mode, mission, stream rates), every command
addressed to the vehicle is acknowledged, every reply encodes, and the drop counters count each
datagram that was not made entirely of valid frames.

In process: hypothesis drives the parsers (``MavUdp``, the receiving end of both processes'
sockets) and the handlers (``PlantServer.handle``, ``Vehicle._from_gcs``, ``Vehicle._from_plant``)
for a fixed, derandomized budget. End to end: a fixed, seeded corpus of garbage is blasted over
real UDP at both real processes, which then still answer, fly and report what they dropped.
"""

from __future__ import annotations

import functools
import math
import socket
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import ap_params
from autopilot.lib.mavlink.plant_link import LOCKSTEP_FLAG, MAX_LOCKSTEP_STEP_US, PLANT_COMPID
from autopilot.lib.mavlink.udp import MavUdp
from autopilot.lib.params import NAME_MAX_LEN, ParamStore
from autopilot.vehicle import Vehicle
from sitl import sim_params
from sitl.server import PlantServer

GCS_SYS, GCS_COMP = 255, 190
FUZZ = settings(max_examples=300, deadline=None, derandomize=True, database=None,
                phases=[Phase.explicit, Phase.generate],
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
HOME = (28.0587, -82.4139, 10.0)

# -- building frames ---------------------------------------------------------------------------

_INT_RANGES = {
    "int8_t": (-2**7, 2**7 - 1), "uint8_t": (0, 2**8 - 1),
    "int16_t": (-2**15, 2**15 - 1), "uint16_t": (0, 2**16 - 1),
    "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1),
    "int64_t": (-2**63, 2**63 - 1), "uint64_t": (0, 2**64 - 1),
}
_SPECIAL_FLOATS = [math.nan, math.inf, -math.inf, 0.0, 1.0, -1.0, 21196.0, 3.4e38, -3.4e38,
                   1e-45, 0.5, 2.0, 4.0, 246.0]
FLOATS = st.one_of(st.sampled_from(_SPECIAL_FLOATS),
                   st.floats(width=32, allow_nan=True, allow_infinity=True))
TARGETS = st.one_of(st.sampled_from([0, 1, 1, 1, PLANT_COMPID, 2, 255]), st.integers(0, 255))
COMMANDS = st.one_of(
    st.sampled_from([
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_NAV_TAKEOFF,
        mavlink.MAV_CMD_MISSION_START, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_NAV_LAND,
        mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT,
        mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
        mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
        mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN]),
    st.integers(0, 65535))
PARAM_NAMES = sorted({*sim_params.TABLE.names(), *ap_params.TABLE.names()})
PARAM_IDS = st.one_of(
    st.sampled_from(PARAM_NAMES).map(str.encode),
    st.sampled_from(PARAM_NAMES).map(lambda n: n.lower().encode()),
    st.sampled_from(PARAM_NAMES).map(lambda n: (n + "_OVERSIZED_NAME").encode()),  # 17+
    st.sampled_from(PARAM_NAMES).map(lambda n: n.encode() + b"\x00garbage"),
    st.binary(max_size=20),
    st.text(max_size=20).map(lambda s: s.encode("utf-8", "replace")),
)


def _field_strategy(cls, name: str, ftype: str, length: int):
    if name in ("target_system", "target_component"):
        return TARGETS
    if name == "command" and ftype == "uint16_t":
        return COMMANDS
    if name == "param_id":
        return PARAM_IDS
    if ftype == "char":
        return st.binary(max_size=length)
    if ftype in ("float", "double"):
        one = FLOATS
    else:
        lo, hi = _INT_RANGES[ftype]
        one = st.one_of(st.sampled_from([0, 1, 2, lo, hi]), st.integers(lo, hi))
    if length:
        return st.lists(one, min_size=length, max_size=length)
    return one


@functools.cache
def message_of(cls):
    """Any instance of a pymavlink message class: every field drawn from its whole range."""
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    fields = [_field_strategy(cls, n, types[n], lengths[n]) for n in cls.fieldnames]
    return st.tuples(*fields).map(lambda args: cls(*args))


def _cls(name: str):
    return getattr(mavlink, f"MAVLink_{name.lower()}_message")


PLANT_TYPES = ("HIL_ACTUATOR_CONTROLS", "HEARTBEAT", "PARAM_SET", "PARAM_REQUEST_READ",
               "PARAM_REQUEST_LIST", "COMMAND_LONG", "COMMAND_INT")
GCS_TYPES = ("COMMAND_LONG", "COMMAND_INT", "PARAM_SET", "PARAM_REQUEST_READ",
             "PARAM_REQUEST_LIST", "HEARTBEAT", "MISSION_COUNT", "MISSION_ITEM_INT",
             "MISSION_ITEM", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_REQUEST_LIST",
             "MISSION_ACK", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "SET_MODE", "TIMESYNC")
FROM_PLANT_TYPES = ("HIL_STATE_QUATERNION", "STATUSTEXT", "NAMED_VALUE_INT", "HEARTBEAT",
                    "SIM_STATE", "COMMAND_ACK", "PARAM_VALUE")
ALL_CLASSES = sorted(set(mavlink.mavlink_map.values()), key=lambda c: c.__name__)


@functools.cache
def messages(types: tuple[str, ...]):
    """Messages of the types an endpoint handles (mostly), or of any type."""
    handled = st.sampled_from(types).flatmap(lambda n: message_of(_cls(n)))
    return st.one_of(handled, handled, handled, st.sampled_from(ALL_CLASSES).flatmap(message_of))


SENDERS = st.tuples(st.sampled_from([GCS_SYS, 1, 0, 7]), st.sampled_from([GCS_COMP, 1, 0, 25]))


def pack(msg, sender=(GCS_SYS, GCS_COMP)) -> bytes:
    return msg.pack(mavlink.MAVLink(None, *sender))


def _good_frame(msg_sender):
    msg, sender = msg_sender
    try:
        return pack(msg, sender)
    except (struct.error, TypeError, ValueError, OverflowError):
        return None


@functools.cache
def frames(types: tuple[str, ...] = GCS_TYPES):
    return st.tuples(messages(types), SENDERS).map(_good_frame).filter(lambda b: b is not None)


FRAMES = frames(PLANT_TYPES + GCS_TYPES)


@st.composite
def garbage(draw, types: tuple[str, ...] = GCS_TYPES) -> bytes:
    """A datagram that is not a concatenation of valid frames."""
    kind = draw(st.sampled_from(["random", "truncated", "crc", "unknown", "prefix", "tail",
                                 "empty", "v1unknown"]))
    if kind == "random":
        return draw(st.binary(min_size=1, max_size=300))
    if kind == "empty":
        return b""
    frame = bytearray(draw(frames(types)))
    if kind == "truncated":
        return bytes(frame[:draw(st.integers(1, len(frame) - 1))])
    if kind == "crc":
        i = draw(st.integers(1, len(frame) - 1))
        frame[i] ^= draw(st.integers(1, 255))
        return bytes(frame)
    if kind == "unknown":  # a message id nobody defines, in a well-formed v2 frame
        frame[7:10] = draw(st.sampled_from([0xFFFFF, 0x7FFF00, 60000, 12345])).to_bytes(3, "little")
        return bytes(frame)
    if kind == "v1unknown":  # MAVLink 1 frame, id 254 undefined: no CRC extra to check
        payload = draw(st.binary(max_size=20))
        return bytes([0xFE, len(payload), 0, GCS_SYS, GCS_COMP, 254]) + payload + b"\x00\x00"
    if kind == "prefix":
        return draw(st.binary(min_size=1, max_size=8)).replace(b"\xfd", b"\x00").replace(
            b"\xfe", b"\x00") + bytes(frame)
    return bytes(frame) + draw(st.binary(min_size=1, max_size=8))


# -- the parser --------------------------------------------------------------------------------


_V1_UNKNOWN = bytes([0xFE, 3, 0, GCS_SYS, GCS_COMP, 254, 1, 2, 3, 0, 0])


@FUZZ
@given(st.lists(st.one_of(garbage(), FRAMES), min_size=1, max_size=3))
# found by this test: an unknown id in a MAVLink 1 frame came out as a message (pymavlink's
# MAVLink_unknown: no CRC extra to check it with), not counted; an empty datagram not counted;
# a datagram with several bad stretches counted several times (SIM_DROP counts datagrams)
@example([_V1_UNKNOWN])
@example([b""])
@example([b"\x01\xfd\x02\x03\xfe\x04" * 20])
def test_the_parser_never_raises_and_counts_every_datagram_with_garbage(datagrams):
    link = MavUdp(None, 1, 1)
    try:
        for data in datagrams:
            before = link.stats.dropped
            good = link._parse(data)
            whole = bool(good) and b"".join(m.get_msgbuf() for m in good) == data
            assert link.stats.dropped - before == (0 if whole else 1), data
            for m in good:
                assert not m.get_type().startswith(("UNKNOWN", "BAD_DATA"))
    finally:
        link.close()


# -- the plant ---------------------------------------------------------------------------------


class Sink:
    """A UDP socket nobody reads: where the objects under test send their replies."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = self.sock.getsockname()

    def close(self):
        self.sock.close()


@pytest.fixture(scope="module")
def plant():
    sink = Sink()
    srv = PlantServer(ParamStore(sim_params.TABLE, None), bind=("127.0.0.1", 0),
                      log=lambda s: None)
    sent: list = []
    real_send = srv.link.send

    def send(msg, addr):
        msg.pack(mavlink.MAVLink(None, 1, PLANT_COMPID))  # every reply must encode
        sent.append(msg)
        real_send(msg, sink.addr)

    srv.link.send = send
    srv.sent = sent
    yield srv
    srv.link.close()
    sink.close()


def _addressed(msg, sysid: int, compid: int) -> bool:
    return getattr(msg, "target_system", 0) in (0, sysid) and \
        getattr(msg, "target_component", 0) in (0, compid)


def _valid_set(store: ParamStore, msg, sysid: int, compid: int) -> tuple[str, float] | None:
    """(name, value as held) if msg is a PARAM_SET the store should obey."""
    if msg.get_type() != "PARAM_SET" or not _addressed(msg, sysid, compid):
        return None
    name = msg.param_id
    if isinstance(name, bytes):
        name = name.split(b"\x00")[0].decode("ascii", "replace")
    name = name.split("\x00")[0].strip()
    if not name or len(name) > NAME_MAX_LEN or name not in store.table:
        return None
    value, _ = store.table[name].validate(msg.param_value)
    return None if value is None else (store.table[name].name, value)


def _reboot(param1: float) -> bytes:
    return pack(mavlink.MAVLink_command_long_message(
        1, PLANT_COMPID, mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, param1, 0, 0, 0, 0, 0, 0))


@FUZZ
@given(st.lists(st.one_of(garbage(PLANT_TYPES), frames(PLANT_TYPES)), min_size=1, max_size=3))
# found by the command grid below: a reboot with param1 NaN or inf raised out of the handler
# (int(nan)), which would have ended heli-sitl; 1.5 restarted the simulation (int(1.5) == 1)
@example([_reboot(math.nan)])
@example([_reboot(math.inf)])
@example([_reboot(1.5)])
def test_the_plant_survives_any_datagram_and_changes_only_what_it_must(plant, datagrams):
    srv = plant
    for i, data in enumerate(datagrams):
        addr = ("127.0.0.1", 9 + i % 2)  # two senders: who the plant answers is state too
        params = dict(srv.store.items())
        t_us, u, armed = srv.plant.s.t_us, srv.plant.u_cmd.copy(), srv.plant.armed
        peer = srv.peer
        dropped = srv.link.stats.dropped
        srv.sent.clear()
        msgs = srv.link._parse(data)
        for msg in msgs:
            srv.handle(msg, addr)
        if not msgs:
            assert srv.link.stats.dropped == dropped + 1
        reboot = any(m.get_type() == "COMMAND_LONG" and _addressed(m, 1, PLANT_COMPID)
                     and m.command == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
                     and m.param1 == 1 for m in msgs)
        sets = [s for m in msgs if (s := _valid_set(srv.store, m, 1, PLANT_COMPID))]
        now = dict(srv.store.items())
        changed = {k for k in now if not (now[k] == params[k] or
                                          (now[k] != now[k] and params[k] != params[k]))}
        assert changed <= {n for n, _ in sets}, (changed, msgs)
        actuators = [m for m in msgs if m.get_type() == "HIL_ACTUATOR_CONTROLS"
                     and all(math.isfinite(c) for c in m.controls[:4])]
        if not actuators and not reboot:
            assert srv.plant.s.t_us == t_us
            assert srv.plant.armed == armed
            np.testing.assert_array_equal(srv.plant.u_cmd, u)
        steps = [m for m in actuators if m.flags & LOCKSTEP_FLAG]
        if srv.plant.s.t_us != t_us and not reboot:
            assert steps and max(int(m.time_usec) for m in steps) <= t_us + \
                MAX_LOCKSTEP_STEP_US * len(steps)
        assert np.all(np.isfinite(srv.plant.u_cmd))
        if srv.peer != peer:  # only a command it obeys or a vehicle's heartbeat
            assert actuators or any(m.get_type() == "HEARTBEAT" and
                                    m.type != mavlink.MAV_TYPE_GCS for m in msgs), msgs
        for m in msgs:
            if m.get_type() == "COMMAND_LONG" and _addressed(m, 1, PLANT_COMPID):
                assert any(r.get_type() == "COMMAND_ACK" and r.command == m.command
                           for r in srv.sent)


# -- the vehicle -------------------------------------------------------------------------------


def _rest_state(t_us: int):
    """HIL_STATE_QUATERNION of the helicopter resting at home, as the plant sends it."""
    lat, lon, alt = HOME
    return mavlink.MAVLink_hil_state_quaternion_message(
        t_us, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(lat * 1e7), int(lon * 1e7),
        int(alt * 1000), 0, 0, 0, 0, 0, 0, 0, -1000)


@pytest.fixture(scope="module")
def vehicle():
    """A Vehicle on loopback (udpin GCS link on port 0), which has heard the plant once; every
    reply it sends (to the GCS, to the plant) is encoded and captured, and goes to a sink."""
    sink = Sink()
    v = Vehicle(ParamStore(ap_params.TABLE, None), plant=sink.addr,
                gcs_urls=("udpin:127.0.0.1:0",), mission_path=None, home=HOME,
                log=lambda s: None)
    sent: list = []  # (where, message or raw frame)
    g = v.gcs[0]
    real_send, real_plant_send, real_raw = g.link.send, v.plant.send, v.plant.send_raw

    def send(msg, addr):
        msg.pack(mavlink.MAVLink(None, 1, 1))  # every reply must encode
        sent.append(("gcs", msg))
        real_send(msg, sink.addr)

    def plant_send(msg, addr):
        msg.pack(mavlink.MAVLink(None, 1, 1))
        sent.append(("plant", msg))
        real_plant_send(msg, sink.addr)

    def plant_raw(buf, addr):
        sent.append(("route", buf))
        real_raw(buf, sink.addr)

    g.link.send, v.plant.send, v.plant.send_raw = send, plant_send, plant_raw
    for k in range(3):
        v._from_plant(_rest_state(20_000 * k))
    assert v.meas is not None
    v.sent = sent
    yield v
    for g in v.gcs:
        g.link.close()
    v.plant.close()
    sink.close()


def _snapshot(v: Vehicle) -> dict:
    return {"armed": v.armed, "mode": v.mode, "params": dict(v.store.items()),
            "mission": v.missions.items, "current": v.missions.current,
            "intervals": dict(v._intervals), "peer": v.gcs[0].link.last_peer}


def _same(a, b) -> bool:
    return a == b or (a != a and b != b)  # nan == nan here


def _check_vehicle_message(v: Vehicle, msg, before: dict) -> None:
    """The vehicle's answer to one message from a GCS obeys the invariants (module docstring)."""
    after = _snapshot(v)
    t = msg.get_type()
    replies = [m for where, m in v.sent if where == "gcs"]
    acks = [m for m in replies if m.get_type() == "COMMAND_ACK"]
    accepted = any(a.result == mavlink.MAV_RESULT_ACCEPTED for a in acks)
    tsys = getattr(msg, "target_system", None)
    tcomp = getattr(msg, "target_component", None)
    ours = tsys in (None, 0, 1) and tcomp in (None, 0, 1)
    if not ours:
        assert not replies, (msg, replies)
        assert after["params"] == before["params"] and after["mission"] == before["mission"]
    if t in ("COMMAND_LONG", "COMMAND_INT") and ours:
        assert [a.command for a in acks] == [msg.command], (msg, acks)  # always acknowledged
    if after["armed"] != before["armed"]:
        assert t in ("COMMAND_LONG", "COMMAND_INT") and ours and accepted, msg
        assert msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    if after["mode"] != before["mode"]:
        assert (t in ("COMMAND_LONG", "COMMAND_INT") and accepted) or \
            (t == "SET_MODE" and tsys in (0, 1)), msg
    if after["intervals"] != before["intervals"]:
        assert t in ("COMMAND_LONG", "COMMAND_INT") and accepted, msg
    changed = {k for k, x in after["params"].items() if not _same(x, before["params"][k])}
    valid = _valid_set(v.store, msg, 1, 1)
    assert changed <= ({valid[0]} if valid else set()), (changed, msg)
    if valid:
        assert after["params"][valid[0]] == valid[1]
    if after["mission"] != before["mission"]:
        assert any(m.get_type() == "MISSION_ACK" and m.type == mavlink.MAV_MISSION_ACCEPTED
                   for m in replies), msg
    for where, out in v.sent:
        if where == "plant" and out.get_type() == "HIL_ACTUATOR_CONTROLS":
            assert all(math.isfinite(c) for c in out.controls), out


@FUZZ
@given(st.lists(st.one_of(garbage(GCS_TYPES), frames(GCS_TYPES)), min_size=1, max_size=3))
def test_the_vehicle_survives_any_datagram_from_a_gcs(vehicle, datagrams):
    v = vehicle
    g = v.gcs[0]
    addr = ("127.0.0.1", 9)
    for data in datagrams:
        dropped = g.link.stats.dropped
        msgs = g.link._parse(data)
        if not msgs:
            assert g.link.stats.dropped == dropped + 1
        for msg in msgs:
            before = _snapshot(v)
            v.sent.clear()
            v._from_gcs(msg, g, addr)
            _check_vehicle_message(v, msg, before)


def test_the_vehicle_refuses_plant_states_from_an_impossible_time(vehicle):
    """Found by fuzzing the plant link: a HIL_STATE_QUATERNION stamped 2**64 - 1 us made the
    vehicle's next HIL_ACTUATOR_CONTROLS unencodable (struct.error out of the handler: the
    process would have ended) and the estimator predict over 584 000 years (inf, then NaN)."""
    v = vehicle
    t0, refused = v.t_us, v.rejected_states
    for t in (2**64 - 1, 2**53 + 1, t0 + 3_600_000_000):
        v.sent.clear()
        for msg in v.plant._parse(pack(_rest_state(t), (1, PLANT_COMPID))):
            v._from_plant(msg)
        assert v.t_us == t0 and not [m for w, m in v.sent if w == "plant"]
    assert v.rejected_states == refused + 3
    v._from_plant(_rest_state(t0 + 20_000))  # the real plant's next state is flown on
    assert v.t_us == t0 + 20_000 and np.all(np.isfinite(v._last_est.x))


SPECIALS = [math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e-45, -1.0, 0.0, 1.0, 1.5]
GRID_COMMANDS = [400, 22, 300, 176, 21, 20, 224, 178, 511, 512, 520, 246, 0, 65535]


def _grid():
    """COMMAND_LONG and COMMAND_INT, every command either process knows (and two it does
    not), one special value in one parameter at a time, to the vehicle and to the plant."""
    for cmd in GRID_COMMANDS:
        for pos in range(7):
            for val in SPECIALS:
                p = [0.0] * 7
                p[pos] = val
                for comp in (1, PLANT_COMPID):
                    yield mavlink.MAVLink_command_long_message(1, comp, cmd, 0, *p)
                    if pos in (4, 5):  # COMMAND_INT x, y are int32
                        xy = [0, 0]
                        xy[pos - 4] = 2**31 - 1 if val > 0 else -2**31
                        yield mavlink.MAVLink_command_int_message(1, comp, 0, cmd, 0, 0,
                                                                  *p[:4], *xy, 0.0)
                    else:
                        yield mavlink.MAVLink_command_int_message(1, comp, 0, cmd, 0, 0,
                                                                  *p[:4], 0, 0, p[6])


def test_every_command_with_every_special_value_is_acknowledged_and_harmless(vehicle, plant):
    v, srv = vehicle, plant
    g = v.gcs[0]
    v.arm(False, force=True)
    for msg in _grid():
        data = pack(msg)
        for m in g.link._parse(data):
            before = _snapshot(v)
            v.sent.clear()
            v._from_gcs(m, g, ("127.0.0.1", 9))
            _check_vehicle_message(v, m, before)
            if m.target_component == PLANT_COMPID:
                assert [w for w, _ in v.sent] == ["route"]  # routed to the plant, unchanged
        for m in srv.link._parse(data):
            t_us = srv.plant.s.t_us
            srv.sent.clear()
            srv.handle(m, ("127.0.0.1", 9))
            if m.target_component == PLANT_COMPID and m.get_type() == "COMMAND_LONG":
                (ack,) = [r for r in srv.sent if r.get_type() == "COMMAND_ACK"]
                restart = m.command == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and \
                    m.param1 == 1
                assert ack.result == (mavlink.MAV_RESULT_ACCEPTED if restart else
                                      mavlink.MAV_RESULT_DENIED
                                      if m.command == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
                                      else mavlink.MAV_RESULT_UNSUPPORTED)
            if not (m.get_type() == "COMMAND_LONG" and m.target_component == PLANT_COMPID
                    and m.command == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
                    and m.param1 == 1):
                assert srv.plant.s.t_us == t_us


# -- end to end: garbage over real UDP at both real processes -----------------------------------


def _corpus(rng: np.random.Generator) -> tuple[list[bytes], list[bytes]]:
    """(garbage, bad_values): datagrams with no valid frame in them (each one must be counted
    as dropped), and well-framed messages with NaN / infinite / out-of-range fields, wrong
    targets, oversized names (each one must be refused or ignored, never obeyed)."""
    gcs = mavlink.MAVLink(None, GCS_SYS, GCS_COMP)
    nan, inf = math.nan, math.inf
    bad_values = [
        mavlink.MAVLink_command_long_message(1, 1, 400, 0, nan, 0, 0, 0, 0, 0, 0),  # arm NaN
        mavlink.MAVLink_command_long_message(1, 1, 400, 0, inf, 21196, 0, 0, 0, 0, 0),
        mavlink.MAVLink_command_long_message(1, 1, 22, 0, 0, 0, 0, 0, 0, 0, inf),  # takeoff
        mavlink.MAVLink_command_long_message(1, 1, 176, 0, nan, nan, nan, 0, 0, 0, 0),
        mavlink.MAVLink_command_long_message(1, 1, 511, 0, 30, nan, 0, 0, 0, 0, 0),
        mavlink.MAVLink_command_long_message(1, 1, 178, 0, 1, inf, 0, 0, 0, 0, 0),
        mavlink.MAVLink_command_int_message(1, 1, 0, 224, 0, 0, nan, 0, 0, 0, 2**31 - 1, 0, 0),
        mavlink.MAVLink_command_long_message(1, PLANT_COMPID, 246, 0, nan, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_command_long_message(1, PLANT_COMPID, 246, 0, inf, 0, 0, 0, 0, 0, 0),
        # wrong target system / component: would arm, restart or set if obeyed
        mavlink.MAVLink_command_long_message(2, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0),
        mavlink.MAVLink_command_long_message(1, 7, 400, 0, 1, 21196, 0, 0, 0, 0, 0),
        mavlink.MAVLink_command_long_message(3, PLANT_COMPID, 246, 0, 1, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_param_set_message(2, 1, b"WPNAV_SPEED", 7.5, 9),
        mavlink.MAVLink_param_set_message(1, 7, b"WPNAV_SPEED", 7.5, 9),
        mavlink.MAVLink_param_set_message(2, PLANT_COMPID, b"SIM_WIND_SPD", 7.5, 9),
        # values a parameter cannot hold
        mavlink.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", nan, 9),
        mavlink.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", inf, 9),
        mavlink.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", -3.4e38, 9),
        mavlink.MAVLink_param_set_message(1, 1, b"CTRL_TYPE", 1.5, 6),
        mavlink.MAVLink_param_set_message(1, PLANT_COMPID, b"SIM_WIND_SPD", nan, 9),
        mavlink.MAVLink_param_set_message(1, PLANT_COMPID, b"FLT_DLAT_MODE", 99, 6),
        # 17+ character names (the wire carries 16: these arrive as 16 unknown ones)
        mavlink.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED_TOO_LONG_NAME", 1.0, 9),
        mavlink.MAVLink_param_set_message(1, 0, b"XXXXXXXXXXXXXXXXXXXXXXXXXXXXXXXX", 1.0, 9),
        mavlink.MAVLink_param_request_read_message(1, 1, b"\xff" * 16, -1),
        mavlink.MAVLink_param_request_read_message(1, 1, b"", 32767),
        # mission items out of any upload, with NaN
        mavlink.MAVLink_mission_item_int_message(1, 1, 1, 3, 16, 0, 1, nan, nan, nan, nan,
                                                 2**31 - 1, -2**31, nan, 0),
        mavlink.MAVLink_mission_set_current_message(1, 1, 65535),
        mavlink.MAVLink_mission_request_int_message(1, 1, 65535, 0),
        # actuators the plant must refuse (and not take their sender for its peer)
        mavlink.MAVLink_hil_actuator_controls_message(2**64 - 1, [nan] * 16, 128, 1),
        mavlink.MAVLink_hil_actuator_controls_message(0, [inf, -inf, 0, 0] + [0] * 12, 128, 1),
        mavlink.MAVLink_set_mode_message(2, 1, 3),  # wrong system
    ]
    frames_ = [m.pack(gcs) for m in bad_values]
    garbage_ = [rng.bytes(int(n)) for n in rng.integers(1, 280, 40)]
    garbage_ = [g.replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x00") or b"\x00"
                for g in garbage_[:20]] + garbage_[20:]  # half without any frame start
    for f in frames_:
        cut = bytearray(f)
        garbage_.append(bytes(cut[:int(rng.integers(1, len(cut)))]))  # truncated
        i = int(rng.integers(1, len(cut)))
        cut[i] ^= int(rng.integers(1, 256))
        garbage_.append(bytes(cut))  # a bad CRC (or a bad header: garbage either way)
        unknown = bytearray(f)
        unknown[7:10] = int(rng.integers(60000, 2**24)).to_bytes(3, "little")
        garbage_.append(bytes(unknown))  # an id nobody defines
    garbage_ += [bytes([0xFE, 4, 0, GCS_SYS, GCS_COMP, 254]) + rng.bytes(6), b""]
    return garbage_, frames_


def test_garbage_over_udp_at_both_processes_is_counted_and_changes_nothing(stack):
    s = stack()
    gcs = s.gcs
    (ap_addr,) = gcs.conn.clients  # the autopilot's GCS link (its udpout socket)
    plant_addr = ("127.0.0.1", s.sitl_port)
    watched = {1: ["WPNAV_SPEED", "CTRL_TYPE", "FS_PLANT_TIMEOUT"],
               PLANT_COMPID: ["SIM_WIND_SPD", "FLT_DLAT_MODE", "SIM_SEED"]}
    before = {(c, n): gcs.param.get(n, component=c) for c, ns in watched.items() for n in ns}
    mission = gcs.mission.download()
    garbage_, bad = _corpus(np.random.default_rng(20260315))
    # wrong-target and bad-value messages are well formed: not drops. The rest is.
    expected = {ap_addr: 0, plant_addr: 0}
    blaster = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        batch = 24
        items = [(d, True) for d in garbage_] + [(d, False) for d in bad]
        order = np.random.default_rng(1).permutation(len(items))
        for start in range(0, len(items), batch):
            for k in order[start:start + batch]:
                data, is_garbage = items[k]
                for addr in (ap_addr, plant_addr):
                    blaster.sendto(data, addr)
                    expected[addr] += is_garbage
            # a round trip to each process after each batch: the batch has been read (one
            # socket, in order) and nothing overflowed a receive buffer
            assert s.autopilot.popen.poll() is None and s.sitl.popen.poll() is None
            gcs.param.get("WPNAV_SPEED")
            gcs.param.get("SIM_SEED", component=PLANT_COMPID)
    finally:
        blaster.close()
    # both alive, nothing they hold changed
    assert s.autopilot.popen.poll() is None and s.sitl.popen.poll() is None
    after = {(c, n): gcs.param.get(n, component=c) for c, ns in watched.items() for n in ns}
    assert after == before
    assert gcs.mission.download() == mission
    assert not gcs.telemetry.armed
    # and they say what they dropped: the plant's SIM_DROP (routed by the autopilot) and the
    # autopilot's SYS_STATUS errors_comm count exactly the garbage datagrams
    gcs.wait_message("NAMED_VALUE_INT", lambda m: m.name == "SIM_DROP"
                     and m.value == expected[plant_addr], timeout_s=10, component=PLANT_COMPID)
    st_ = gcs.wait_message("SYS_STATUS", lambda m: m.errors_comm == expected[ap_addr],
                           timeout_s=10, component=1)
    assert 0 < st_.drop_rate_comm < 10000
    # and a normal flight still works: up to 3 m, and down again
    gcs.action.arm()
    gcs.action.takeoff(3.0)
    gcs.wait_message("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 2500, timeout_s=60)
    gcs.action.land()
    gcs.wait_message("EXTENDED_SYS_STATE",
                     lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND,
                     timeout_s=120)
    assert not any("CRASH" in text for _, _, _, text in gcs.statustexts)
