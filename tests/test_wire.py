"""The fast MAVLink 2 codec (autopilot.lib.mavlink.wire) against pymavlink, message by message.

Given every message type of the dialect with random field values, When it is packed by
``wire.pack`` and by ``msg.pack``, Then the bytes are the same, signed or not, and the sequence
number and signing timestamp move alike; When a datagram of such frames is decoded by
``wire.decode_datagram`` and by pymavlink's parser, Then the message objects are equal field
for field (header, buffers, CRC included); and anything but clean unsigned MAVLink 2 frames is
left to pymavlink (None).
"""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.mavlink import wire
from autopilot.lib.mavlink.udp import MavUdp

TYPES = sorted(mavlink.mavlink_map.values(), key=lambda c: c.id)


def _random_message(cls, rng: np.random.Generator):
    """An instance of cls with random values of each field's type."""
    lay = wire.layout(cls)
    # random bytes in the payload, decoded by struct: every field gets a value of its type
    raw = bytearray(rng.integers(0, 256, cls.unpacker.size, dtype=np.uint8).tobytes())
    t = list(cls.unpacker.unpack(bytes(raw)))
    for i, v in enumerate(t):
        if isinstance(v, float) and not np.isfinite(v):
            t[i] = float(rng.normal())
        if isinstance(v, bytes):
            n = int(rng.integers(0, len(v) + 1))
            t[i] = bytes(rng.integers(97, 123, n, dtype=np.uint8))
    kwargs = {}
    for name, i, n, _text in lay.fields:
        kwargs[name] = list(t[i:i + n]) if n else t[i]
    if rng.random() < 0.3:  # trailing zeros: the payload is truncated on the wire
        for name in reversed(cls.ordered_fieldnames):
            if isinstance(kwargs[name], list):
                kwargs[name] = [0 * x for x in kwargs[name]]
            else:
                kwargs[name] = kwargs[name][:0] if isinstance(kwargs[name], bytes) else \
                    0 * kwargs[name]
            if rng.random() < 0.5:
                break
    return cls(**kwargs)


def _mav(sign: bool) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=7, srcComponent=42)
    if sign:
        mav.signing.secret_key = bytes(range(32))
        mav.signing.link_id = 3
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = 123456789
    return mav


def _slow_parse(data: bytes):
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    return p.parse_buffer(data) or []


def _same(a, b) -> None:
    da, db = dict(vars(a)), dict(vars(b))
    ha, hb = da.pop("_header"), db.pop("_header")
    assert vars(ha) == vars(hb)
    assert da == db
    assert type(a) is type(b)


@pytest.mark.parametrize("sign", [False, True])
def test_pack_is_pymavlink_byte_for_byte_for_every_message(sign):
    rng = np.random.default_rng(1)
    fast, slow = _mav(sign), _mav(sign)
    for cls in TYPES:
        for _ in range(3):
            msg = _random_message(cls, rng)
            fast.seq = slow.seq = int(rng.integers(0, 256))
            expect = msg.pack(slow)
            assert wire.pack(fast, msg) == expect, cls.msgname
            assert fast.signing.timestamp == slow.signing.timestamp


def test_decode_is_pymavlink_field_for_field_for_every_message():
    rng = np.random.default_rng(2)
    mav = _mav(False)
    for cls in TYPES:
        frames = []
        for _ in range(3):
            mav.seq = int(rng.integers(0, 256))
            frames.append(_random_message(cls, rng).pack(mav))
        for data in (frames[0], b"".join(frames)):
            got = wire.decode_datagram(data)
            want = _slow_parse(data)
            assert got is not None and len(got) == len(want) >= 1, cls.msgname
            for a, b in zip(got, want, strict=True):
                _same(a, b)


def test_anything_but_clean_unsigned_v2_frames_is_left_to_pymavlink():
    mav = _mav(False)
    good = mav.heartbeat_encode(1, 2, 3, 4, 5).pack(mav)
    bad_crc = good[:-1] + bytes([good[-1] ^ 0xFF])
    signed = _mav(True)
    v1 = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    v1_frame = v1.heartbeat_encode(1, 2, 3, 4, 5).pack(v1, force_mavlink1=True)
    unknown = bytearray(good)
    unknown[7:10] = (54321).to_bytes(3, "little")
    for data in (b"", b"\xfd", good[:-3], bad_crc, good + b"\x00", good + good[:5],
                 signed.heartbeat_encode(1, 2, 3, 4, 5).pack(signed), v1_frame,
                 bytes(unknown), b"garbage" * 4):
        assert wire.decode_datagram(data) is None, data


def test_the_link_counts_and_parses_as_before():
    """MavUdp takes the fast path for clean datagrams, pymavlink's for the rest, and counts
    drops per datagram either way."""
    link = MavUdp(None, 1, 1)
    try:
        mav = _mav(False)
        good = mav.attitude_encode(1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(mav)
        (m,) = link._parse(good)
        assert m.get_type() == "ATTITUDE" and m.roll == pytest.approx(0.1)
        assert link.stats.dropped == 0 and link.stats.rx_messages == 1
        msgs = link._parse(good + b"\x01\x02")  # a good frame and garbage: slow path
        assert [x.get_type() for x in msgs] == ["ATTITUDE"]
        assert link.stats.dropped == 1
    finally:
        link.close()


def test_a_class_of_another_dialect_packs_but_never_becomes_what_is_decoded():
    # a message built with pymavlink's common dialect (mission files) or its development one
    # (the standard modes) is sent through its layout; decoding still gives the ardupilotmega
    # classes pymavlink's own parser gives, whatever was sent first in the process
    from pymavlink.dialects.v20 import common

    wire.layout(common.MAVLink_mission_item_int_message)
    mav = _mav(False)
    frame_ = mavlink.MAVLink_mission_item_int_message(
        1, 1, 0, 6, 16, 0, 1, 0, 0, 0, 0, 1, 2, 3.0, 0).pack(mav)
    (got,) = wire.decode_datagram(frame_)
    assert type(got) is mavlink.MAVLink_mission_item_int_message
