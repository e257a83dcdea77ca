"""MAVLink 2 message signing: verify what arrives, sign what leaves (:class:`Signing`).

A link with ``signing`` set (:class:`autopilot.lib.mavlink.udp.MavUdp`) verifies every message
it receives and drops (and counts, ``stats.rx_refused``) the ones that are neither correctly
signed nor of a type allowed unsigned; what its MAVLink object packs goes out signed. The key
comes from a file or ``$HELI_SIGNING_KEY`` (:func:`load_signing_key`).
"""

from __future__ import annotations

import hashlib
import os
import time
from collections import Counter
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

Address = tuple[str, int]

SIGNING_ENV = "HELI_SIGNING_KEY"
SIGNING_EPOCH_S = 1420070400  # 2015-01-01 00:00:00 UTC: signing timestamps count from here
# ArduPilot's GCS_MAVLINK::accept_unsigned_callback (and MAVProxy's signing module) let these
# through unsigned: they come from radios that cannot sign.
ALWAYS_UNSIGNED = frozenset({"RADIO_STATUS", "RADIO"})
# Read-only requests: they change nothing on the vehicle. ArduPilot refuses them unsigned too
# (strict); the issue asks that reading may stay open, so by default they pass unsigned.
# MISSION_ACK is not among them: it can cancel an upload in progress.
READ_ONLY = frozenset({"HEARTBEAT", "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST",
                       "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST",
                       "TIMESYNC", "SYSTEM_TIME"})


def signing_time_now() -> int:
    """The current signing timestamp: 10 us units since 2015-01-01 UTC."""
    return int((max(time.time(), SIGNING_EPOCH_S) - SIGNING_EPOCH_S) * 1e5)


def signing_key_from_text(text: str) -> bytes:
    """The 32-byte key of a key text: 64 hex digits are the key itself; anything else is a
    passphrase whose SHA-256 is the key (MAVProxy's ``signing setup PASSPHRASE``)."""
    t = text.strip()
    if not t:
        raise ValueError("empty signing key")
    if len(t) == 64:
        try:
            return bytes.fromhex(t)
        except ValueError:
            pass
    return hashlib.sha256(t.encode()).digest()


def load_signing_key(path: str | Path | None = None,
                     environ: dict | None = None) -> tuple[bytes, str] | None:
    """(key, where it came from) from a key file (passphrase or 64 hex digits, first line),
    else from $HELI_SIGNING_KEY (the same text), else None. ValueError if empty or
    unreadable."""
    env = os.environ if environ is None else environ
    if path is not None:
        try:
            text = Path(path).read_text()
        except OSError as e:
            raise ValueError(f"signing key file {path}: {e}") from None
        lines = text.splitlines()
        return signing_key_from_text(lines[0] if lines else ""), f"file {path}"
    if env.get(SIGNING_ENV):
        return signing_key_from_text(env[SIGNING_ENV]), f"${SIGNING_ENV}"
    return None


class Signing:
    """MAVLink 2 signing on one endpoint: verify what arrives, sign what leaves.

    Verification follows the MAVLink C library (mavlink_signature_check, which ArduPilot runs):
    the signature (first 48 bits of SHA-256(key + frame without the signature)) is checked
    first, then the timestamp, per stream (link id, sysid, compid): a new stream is accepted if
    its timestamp is at most one minute behind ours, a known one only with a newer timestamp
    than its last (no replays); at most 16 streams. pymavlink's own check records a stream's
    timestamp before it checks the signature, so a frame signed with a wrong key and a future
    timestamp would lock the right key out: that is why the check is done here. Our outgoing
    timestamp never falls behind the wall clock or the newest one accepted.

    A message failing the check, or unsigned, is accepted only if its type is in
    ``accept_unsigned`` (ArduPilot: RADIO_STATUS, RADIO; here by default also the read-only
    requests, :data:`READ_ONLY`); else it is refused and counted by reason and type.
    """

    MAX_STREAMS = 16

    def __init__(self, key: bytes, link_id: int = 0,
                 accept_unsigned: frozenset[str] = ALWAYS_UNSIGNED | READ_ONLY) -> None:
        if len(key) != 32:
            raise ValueError(f"a signing key has 32 bytes, not {len(key)}")
        self.key = bytes(key)
        self.link_id = int(link_id) & 0xFF
        self.accept_unsigned = frozenset(accept_unsigned)
        self.timestamp = signing_time_now()
        self.streams: dict[tuple[int, int, int], int] = {}
        self.accepted_signed = 0
        self.accepted_unsigned = 0
        self.refused_by_reason: Counter[str] = Counter()
        self.refused_by_type: Counter[str] = Counter()
        self.last_refused: tuple[str, int, int, str, Address | None] | None = None
        self._reported = 0
        self._next_report_s = 0.0

    @property
    def refused_total(self) -> int:
        return sum(self.refused_by_reason.values())

    def check(self, msg: mavlink.MAVLink_message) -> str:
        """'ok', or why not: 'unsigned', 'bad_signature', 'replay', 'old_timestamp',
        'too_many_streams'."""
        buf = bytes(msg.get_msgbuf())
        if len(buf) < 12 + mavlink.MAVLINK_SIGNATURE_BLOCK_LEN or buf[0] != 0xFD or \
                not buf[2] & mavlink.MAVLINK_IFLAG_SIGNED:
            return "unsigned"
        if hashlib.sha256(self.key + buf[:-6]).digest()[:6] != buf[-6:]:
            return "bad_signature"
        link_id = buf[-13]
        ts = int.from_bytes(buf[-12:-6], "little")
        stream = (link_id, msg.get_srcSystem(), msg.get_srcComponent())
        last = self.streams.get(stream)
        if last is not None:
            if ts <= last:
                return "replay"
        else:
            if len(self.streams) >= self.MAX_STREAMS:
                return "too_many_streams"
            if ts + 6000 * 1000 < max(self.timestamp, signing_time_now()):
                return "old_timestamp"
        self.streams[stream] = ts
        self.timestamp = max(self.timestamp, ts)
        return "ok"

    def accept(self, msg: mavlink.MAVLink_message, addr: Address | None = None) -> bool:
        """True to process the message; False: refused (counted)."""
        status = self.check(msg)
        if status == "ok":
            self.accepted_signed += 1
            return True
        t = msg.get_type()
        if t in self.accept_unsigned:
            self.accepted_unsigned += 1
            return True
        self.refused_by_reason[status] += 1
        self.refused_by_type[t] += 1
        self.last_refused = (t, msg.get_srcSystem(), msg.get_srcComponent(), status, addr)
        return False

    def attach(self, mav: mavlink.MAVLink) -> None:
        """Sign everything this MAVLink object packs from now on."""
        mav.signing.secret_key = self.key
        mav.signing.link_id = self.link_id
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = max(mav.signing.timestamp, self.timestamp)
        mav.signing.heli = self  # for stamp(): the newest timestamp accepted

    @staticmethod
    def stamp(mav: mavlink.MAVLink) -> None:
        """Before packing: the timestamp at least the wall clock and the newest accepted
        (pymavlink only adds one per frame)."""
        own = getattr(mav.signing, "heli", None)
        newest = own.timestamp if own is not None else 0
        mav.signing.timestamp = max(mav.signing.timestamp, newest, signing_time_now())

    def summary(self) -> str:
        reasons = ", ".join(f"{n} {r}" for r, n in self.refused_by_reason.most_common())
        types = ", ".join(f"{t} x{n}" for t, n in self.refused_by_type.most_common(4))
        text = f"signing: {self.refused_total} messages refused"
        if self.refused_total:
            text += f" ({reasons}: {types})"
        return text + f"; {self.accepted_signed} signed accepted, {self.accepted_unsigned} " \
                      "unsigned allowed"

    def report_text(self, now_s: float, every_s: float = 10.0) -> str | None:
        """A STATUSTEXT line when refusals grew, at most every every_s seconds."""
        n = self.refused_total
        if n == self._reported or now_s < self._next_report_s or self.last_refused is None:
            return None
        self._reported, self._next_report_s = n, now_s + every_s
        t, sysid, compid, why, _ = self.last_refused
        return f"signing: {n} refused (last {t} from {sysid}/{compid}: {why.replace('_', ' ')})"
