"""A MAVLink 2 endpoint on one UDP socket, datagram by datagram.

pymavlink's parser is a byte-stream parser; over UDP every datagram must stand alone, so the
parser is reset after each one (a truncated frame must not swallow the start of the next
datagram). Garbage, bad CRCs, unknown message ids and truncated frames are counted and dropped.
Used by the plant and the autopilot; sockets live here and nowhere in the pure cores.

MAVLink 2 message signing (:class:`Signing`): a link with ``signing`` set verifies every message
it receives and drops (and counts, ``stats.rx_refused``) the ones that are neither correctly
signed nor of a type allowed unsigned; what its MAVLink object packs goes out signed.
"""

from __future__ import annotations

import hashlib
import os
import select
import socket
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

Address = tuple[str, int]


@dataclass
class LinkStats:
    rx_datagrams: int = 0
    rx_messages: int = 0
    rx_bad: int = 0  # garbage, bad CRC, unknown message id, malformed
    rx_truncated: int = 0  # a datagram ending inside a frame
    tx_messages: int = 0
    tx_errors: int = 0
    rx_refused: int = 0  # signing on: unsigned or wrongly signed, not allowed unsigned

    @property
    def dropped(self) -> int:
        return self.rx_bad + self.rx_truncated


class MavUdp:
    """Bind (or not) a UDP socket; receive parsed messages with their sender; send to any peer."""

    def __init__(self, bind: Address | None, src_system: int, src_component: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        if bind is not None:
            self.sock.bind(bind)
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.stats = LinkStats()
        self.last_peer: Address | None = None  # who sent the last datagram (udpin replies)
        self.signing: Signing | None = None  # set: incoming verified (see Signing)

    @property
    def address(self) -> Address:
        return self.sock.getsockname()

    def close(self) -> None:
        self.sock.close()

    def wait(self, timeout_s: float) -> bool:
        """Block until a datagram is waiting or the timeout passes; True if one is waiting."""
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        return bool(r)

    def recv(self, timeout_s: float = 0.0) -> list[tuple[mavlink.MAVLink_message, Address]]:
        """Every message waiting (after at most timeout_s for the first), with its sender."""
        out: list[tuple[mavlink.MAVLink_message, Address]] = []
        if timeout_s > 0.0 and not self.wait(timeout_s):
            return out
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionError:  # ICMP port unreachable from an earlier send: ignore
                continue
            self.stats.rx_datagrams += 1
            msgs = self._parse(data)
            if self.signing is not None:
                # only an authenticated sender may steer where a udpin link answers
                msgs = [m for m in msgs if self.signing.accept(m, addr)]
                self.stats.rx_refused = self.signing.refused_total
                if not msgs:
                    continue
            if not msgs:  # garbage does not steer where a udpin link answers either
                continue
            self.last_peer = addr
            for msg in msgs:
                out.append((msg, addr))

    def _parse(self, data: bytes) -> list[mavlink.MAVLink_message]:
        p = self.parser
        try:
            msgs = p.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a datagram must never take the process down
            msgs = [None]
        good = []
        bad = not data  # an empty datagram is garbage too
        for m in msgs:
            # an unknown message id (pymavlink's MAVLink_unknown) has no CRC extra to check it
            if m is None or m.get_type() == "BAD_DATA" or isinstance(m, mavlink.MAVLink_unknown):
                bad = True
            else:
                good.append(m)
        # counted per datagram (SIM_DROP, SYS_STATUS say datagrams): bad, else truncated
        if bad:
            self.stats.rx_bad += 1
        elif p.buf_len() > 0:
            self.stats.rx_truncated += 1
        # start the next datagram from a clean parser
        p.buf = bytearray()
        p.buf_index = 0
        p.expected_length = mavlink.HEADER_LEN_V1 + 2
        p.have_prefix_error = False
        self.stats.rx_messages += len(good)
        return good

    def send(self, msg: mavlink.MAVLink_message, addr: Address) -> None:
        if self.mav.signing.sign_outgoing:
            Signing.stamp(self.mav)
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        try:
            self.sock.sendto(buf, addr)
            self.stats.tx_messages += 1
        except OSError:
            self.stats.tx_errors += 1

    def send_raw(self, buf: bytes, addr: Address) -> None:
        """Forward an already packed frame unchanged (routing)."""
        try:
            self.sock.sendto(buf, addr)
            self.stats.tx_messages += 1
        except OSError:
            self.stats.tx_errors += 1


# -- MAVLink 2 signing ------------------------------------------------------------------------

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
