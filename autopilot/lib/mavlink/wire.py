"""MAVLink 2 frames packed and unpacked without pymavlink's generic per-frame machinery.

pymavlink's parser walks a datagram through a byte-by-byte state machine and builds every
message through generic code (about 50 us a frame in CPython), and its packer builds a header
object and a CRC object per frame (about 14 us). A lockstep exchange moves a few frames each way
per control period, so that cost is most of what the links add around the flight core. This
module does the same work with precomputed per-type layouts:

- :func:`frame`: header + payload (trailing zeros stripped, as MAVLink 2 allows) + CRC (X.25
  with the message's CRC extra) + the signature when the MAVLink object signs, byte for byte
  what ``msg.pack(mav)`` gives (the same sequence number, system and component, signing link id
  and timestamp, which it then advances as pymavlink does).
- :func:`pack`: a pymavlink message object's frame (its fields read by the type's layout).
- :func:`decode_datagram`: the messages of a datagram that is nothing but well-formed,
  unsigned MAVLink 2 frames of known types with good CRCs, as pymavlink message objects equal
  to the ones its parser makes; None for anything else (a signed frame, MAVLink 1, garbage, a
  bad CRC, a truncated frame), which the caller then hands to pymavlink's parser, so every odd
  case behaves exactly as before.

``tests/test_wire.py`` pins both directions to pymavlink for every message of the dialect.
"""

from __future__ import annotations

import hashlib
import operator
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

_mcrf4xx: Callable[[bytes], int] | None
try:  # pymavlink's own CRC accelerator (a dependency of pymavlink)
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx
except ImportError:  # pragma: no cover - pymavlink's pure Python CRC instead
    _mcrf4xx = None

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SIGN = struct.Struct("<BQ")
_V2 = 0xFD
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED


def crc_x25(data: bytes) -> int:
    """MAVLink's checksum (CRC-16/MCRF4XX, X.25) of data."""
    if _mcrf4xx is not None:
        return _mcrf4xx(bytes(data))
    return mavlink.x25crc(bytearray(data)).crc  # pragma: no cover


class Layout:
    """One message type's wire layout: how its fields go in and out of the payload."""

    __slots__ = ("cls", "msgid", "crc_extra", "struct", "size", "wire", "fields", "template",
                 "name", "crc_tail", "scalars", "scalar_at", "others")

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.msgid = int(cls.id)
        self.name = cls.msgname
        self.crc_extra = int(cls.crc_extra)
        self.struct = cls.unpacker
        self.size = cls.unpacker.size
        lengths = list(cls.lengths)  # per ordered (wire) field
        probe = cls.unpacker.unpack(bytes(self.size))
        # pack: (name, array length or 0 for a single value) in wire order
        self.wire: list[tuple[str, int]] = []
        tips = []
        tip = 0
        for name, n in zip(cls.ordered_fieldnames, lengths, strict=True):
            text = isinstance(probe[tip], bytes)
            self.wire.append((name, 0 if (n == 1 or text) else n))
            tips.append(tip)
            tip += 1 if text else n
        # unpack: (name, tuple index, array length or 0, is text) in declaration order
        self.fields: list[tuple[str, int, int, int]] = []
        for name, order in zip(cls.fieldnames, cls.orders, strict=True):
            n, t = lengths[order], tips[order]
            text = isinstance(probe[t], bytes)
            self.fields.append((name, t, 0 if (n == 1 or text) else n, int(text)))
        # a text field is kept twice by pymavlink: _NAME_raw (bytes, what is packed) and NAME
        # (the text before the first NUL, decoded); which ones, its constructor tells
        kwargs = {name: (list(probe[t:t + n]) if n else probe[t])
                  for name, t, n, _ in self.fields}
        keeps = vars(cls(**kwargs))
        self.fields = [(name, t, n, 2 if text and f"_{name}_raw" in keeps else int(text))
                       for name, t, n, text in self.fields]
        self.wire = [(f"_{name}_raw" if f"_{name}_raw" in keeps else name, n)
                     for name, n in self.wire]
        # decoding: the single numbers in one step (names, and a getter of their tuple
        # indices), then the arrays and texts one by one
        self.crc_tail = bytes((self.crc_extra,))
        single = [(name, t) for name, t, n, text in self.fields if not n and not text]
        self.scalars = tuple(name for name, _ in single)
        at = [t for _, t in single]
        self.scalar_at: Callable[[tuple], tuple] | None = None
        if len(at) == 1:  # (itemgetter of one index gives the value, not a tuple)
            self.scalar_at = lambda values, i=at[0]: (values[i],)
        elif at:
            self.scalar_at = operator.itemgetter(*at)
        self.others = [f for f in self.fields if f[2] or f[3]]
        self.template: dict[str, Any] = {
            "_fieldnames": cls.fieldnames, "_type": cls.msgname, "_signed": False,
            "_link_id": None, "_instances": None, "_instance_field": cls.instance_field,
            "_instance_offset": cls.instance_offset,
        }

    def payload(self, msg) -> bytes:
        values: list[Any] = []
        for name, n in self.wire:
            v = getattr(msg, name)
            if n:
                values.extend(v[:n])
            else:
                values.append(v)
        return self.struct.pack(*values)

    def message(self, buf: bytearray, start: int, end: int, mlen: int, header: tuple):
        """The pymavlink message of the frame buf[start:end] (CRC already checked)."""
        if mlen < self.size:  # trailing zeros stripped (MAVLink 2): put back
            t = self.struct.unpack(bytes(buf[start + 10: start + 10 + mlen])
                                   + bytes(self.size - mlen))
        else:
            t = self.struct.unpack_from(buf, start + 10)
        cls = self.cls
        m = cls.__new__(cls)
        d = m.__dict__
        d.update(self.template)
        if self.scalar_at is not None:
            d.update(zip(self.scalars, self.scalar_at(t), strict=True))
        for name, i, n, text in self.others:
            if n:
                d[name] = list(t[i:i + n])
            elif text:
                raw = t[i].rstrip(b"\x00")
                if text == 2:
                    d[f"_{name}_raw"] = raw
                    raw = raw.split(b"\x00", 1)[0].decode("ascii", errors="replace")
                d[name] = raw
        msgbuf = buf[start:end]
        d["_msgbuf"] = msgbuf
        d["_payload"] = msgbuf[6:-2]  # as pymavlink slices it
        d["_crc"] = _CRC.unpack_from(buf, end - 2)[0]
        d["_header"] = mavlink.MAVLink_header(self.msgid, 0, header[3], mlen, header[4],
                                              header[5], header[6])
        return m


_LAYOUTS: dict[int, Layout] = {}
_BY_CLASS: dict[Any, Layout] = {}


def layout(cls: Any) -> Layout:
    """The layout of a pymavlink message class, built on first use."""
    lay = _BY_CLASS.get(cls)
    if lay is None:
        lay = Layout(cls)
        _BY_CLASS[cls] = lay
        # what is decoded is the dialect's own class, as pymavlink's parser gives it: a class
        # of another dialect (common's, development's) packs by its layout but never becomes
        # the decoder's (it made decode return common's MISSION_ITEM_INT after a mission file
        # was sent; a development-only message must stay unknown here, as to pymavlink)
        if mavlink.mavlink_map.get(lay.msgid) is cls:
            _LAYOUTS[lay.msgid] = lay
    return lay


def layout_by_id(msgid: int) -> Layout | None:
    """The layout of a message id of the dialect; None if the dialect has no such message."""
    lay = _LAYOUTS.get(msgid)
    if lay is None:
        cls = mavlink.mavlink_map.get(msgid)
        if cls is None:
            return None
        lay = layout(cls)
    return lay


def frame(mav: mavlink.MAVLink, lay: Layout, payload: bytes) -> bytes:
    """The MAVLink 2 frame of a packed payload from ``mav`` (its seq, system, component;
    signed when it signs). Does not advance ``mav.seq`` (the sender does, once it is sent)."""
    plen = len(payload)
    while plen > 1 and payload[plen - 1] == 0:
        plen -= 1
    signing = mav.signing
    signed = signing.sign_outgoing
    msgid = lay.msgid
    head = _HEADER.pack(_V2, plen, _SIGNED if signed else 0, 0, mav.seq, mav.srcSystem,
                        mav.srcComponent, msgid & 0xFFFF, msgid >> 16)
    body = head + payload[:plen]
    out = body + _CRC.pack(crc_x25(body[1:] + lay.crc_tail))
    if signed:  # pymavlink's sign_packet: link id, 48-bit timestamp, SHA-256 over all that
        out += _SIGN.pack(signing.link_id, signing.timestamp)[:7]
        out += hashlib.sha256(signing.secret_key + out).digest()[:6]
        signing.timestamp += 1
    return out


def pack(mav: mavlink.MAVLink, msg) -> bytes:
    """``msg.pack(mav)``, faster: the same bytes (falls back to pymavlink for anything odd)."""
    lay = _BY_CLASS.get(type(msg)) or layout(type(msg))
    try:
        payload = lay.payload(msg)
    except (struct.error, TypeError, IndexError, AttributeError):
        return msg.pack(mav)  # pymavlink's own error (or its own way with it)
    buf = frame(mav, lay, payload)
    msg._msgbuf = buf
    return buf


def decode_datagram(data: bytes) -> list | None:
    """The messages of a datagram of well-formed, unsigned MAVLink 2 frames of known types with
    good CRCs; None when it is anything else (the caller parses it the slow way)."""
    n = len(data)
    if n < 12 or data[0] != _V2:
        return None
    buf = bytearray(data)
    out = []
    pos = 0
    while pos < n:
        if n - pos < 12 or buf[pos] != _V2:
            return None
        mlen = buf[pos + 1]
        end = pos + 12 + mlen
        if end > n or buf[pos + 2] != 0:  # truncated; signed or unknown incompat flags
            return None
        header = _HEADER.unpack_from(buf, pos)
        msgid = header[7] | (header[8] << 16)
        lay = _LAYOUTS.get(msgid) or layout_by_id(msgid)
        if lay is None:
            return None
        crc = crc_x25(bytes(buf[pos + 1: end - 2]) + lay.crc_tail)
        if crc != _CRC.unpack_from(buf, end - 2)[0]:
            return None
        out.append(lay.message(buf, pos, end, mlen, header))
        pos = end
    return out
