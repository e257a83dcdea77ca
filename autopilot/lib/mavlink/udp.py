"""A MAVLink 2 endpoint on one UDP socket, datagram by datagram.

pymavlink's parser is a byte-stream parser; over UDP every datagram must stand alone, so the
parser is reset after each one (a truncated frame must not swallow the start of the next
datagram). Garbage, bad CRCs, unknown message ids and truncated frames are counted and dropped.
Used by the plant and the autopilot; sockets live here and nowhere in the pure cores.

MAVLink 2 message signing (:mod:`autopilot.lib.mavlink.signing`): a link with ``signing`` set
verifies every message it receives and drops (and counts, ``stats.rx_refused``) the ones that are
neither correctly signed nor of a type allowed unsigned; what its MAVLink object packs goes out
signed.
"""

from __future__ import annotations

import select
import socket
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.mavlink import wire
from autopilot.lib.mavlink.signing import Address, Signing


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
        self._send_flags = 0  # MSG_DONTWAIT once the socket blocks on receive

    def block_on_receive(self, timeout_s: float) -> bool:
        """Wait for a datagram in the receive itself, for at most timeout_s (SO_RCVTIMEO),
        instead of select() then recvfrom(): :meth:`recv_next` is then one system call per
        datagram in (a lockstep server on its one socket: one recvfrom and one sendto a step).
        Sends stay non-blocking (MSG_DONTWAIT). False (nothing changed) where the system does
        not take the option; then ``recv_next`` selects first."""
        sec = int(timeout_s)
        try:
            tv = struct.pack("@ll", sec, int((timeout_s - sec) * 1e6))  # struct timeval
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, tv)
            self.sock.setblocking(True)
        except (OSError, struct.error, AttributeError):
            return False
        self._send_flags = getattr(socket, "MSG_DONTWAIT", 0)
        return True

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
            try:  # (a socket that blocks on receive is drained without waiting)
                data, addr = self.sock.recvfrom(65535, self._send_flags)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionError:  # ICMP port unreachable from an earlier send: ignore
                continue
            out.extend((msg, addr) for msg in self._accept(data, addr))

    def recv_next(self, timeout_s: float | None = 0.2
                  ) -> list[tuple[mavlink.MAVLink_message, Address]]:
        """The messages of the next datagram, with its sender, after at most the blocking
        timeout (:meth:`block_on_receive`; else timeout_s, by select; None: no wait, the
        caller's select said one is there); [] if none came or it held nothing this link
        accepts. Queued datagrams are read by the next calls."""
        if not self._send_flags and timeout_s is not None and not self.wait(timeout_s):
            return []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError, TimeoutError):
                return []
            except ConnectionError:  # ICMP port unreachable from an earlier send: ignore
                continue
            break
        return [(m, addr) for m in self._accept(data, addr)]

    def _accept(self, data: bytes, addr: Address) -> list[mavlink.MAVLink_message]:
        """One datagram's messages this link accepts; their sender becomes the peer."""
        self.stats.rx_datagrams += 1
        msgs = self._parse(data)
        if self.signing is not None:
            # only an authenticated sender may steer where a udpin link answers
            msgs = [m for m in msgs if self.signing.accept(m, addr)]
            self.stats.rx_refused = self.signing.refused_total
        if msgs:  # garbage does not steer where a udpin link answers either
            self.last_peer = addr
        return msgs

    def _parse(self, data: bytes) -> list[mavlink.MAVLink_message]:
        fast = wire.decode_datagram(data)  # clean unsigned MAVLink 2 frames (the usual case)
        if fast is not None:
            self.stats.rx_messages += len(fast)
            return fast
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

    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        """The frame of msg from this endpoint (signed if it signs); advances the sequence."""
        mav = self.mav
        if mav.signing.sign_outgoing:
            Signing.stamp(mav)
        buf = wire.pack(mav, msg)
        mav.seq = (mav.seq + 1) % 256
        return buf

    def pack_payload(self, lay: wire.Layout, payload: bytes) -> bytes:
        """The frame of an already packed payload of a type (``wire.layout``), as ``pack``:
        the hot messages skip building a pymavlink message object."""
        mav = self.mav
        if mav.signing.sign_outgoing:
            Signing.stamp(mav)
        buf = wire.frame(mav, lay, payload)
        mav.seq = (mav.seq + 1) % 256
        return buf

    def send(self, msg: mavlink.MAVLink_message, addr: Address) -> None:
        self.send_raw(self.pack(msg), addr)

    def send_raw(self, buf: bytes, addr: Address) -> None:
        """Forward an already packed frame unchanged (routing)."""
        try:
            self.sock.sendto(buf, self._send_flags, addr)
            self.stats.tx_messages += 1
        except OSError:
            self.stats.tx_errors += 1
