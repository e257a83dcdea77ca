"""A lossy UDP relay: loss, duplication, reordering and delay between two MAVLink peers.

``heli-gcs relay --listen PORT --to HOST:PORT --loss 0.2 --dup 0.01 --reorder 0.05
--delay-ms 5 --seed N`` listens on 127.0.0.1:PORT (0: the OS picks, printed as
"listening on HOST:PORT") and forwards every datagram it receives there to HOST:PORT, and
every answer back to whoever sent from that client address: put it between a ground station
and the autopilot (the autopilot's ``--gcs udpout:127.0.0.1:RELAY``, the relay ``--to`` the
ground station) or between the autopilot and the plant (``--plant 127.0.0.1:RELAY``, the relay
``--to`` the plant). Each client address gets its own upstream socket (a NAT), so several
clients can share one relay and the target answers each one.

Two layers:

- :class:`Channel`, the pure decision core of one direction: a seeded ``numpy.random.Generator``
  decides per datagram, with a fixed number of draws per datagram (so the n-th datagram's fate
  depends only on the seed and n): drop with probability ``loss``; otherwise deliver after
  ``delay_ms`` (plus uniform ``jitter_ms``), a second copy with probability ``dup``, and with
  probability ``reorder`` hold it back until the next datagram of that direction has gone out
  (at most ``hold_ms``), so the two arrive swapped. No sockets and no clock: the caller passes
  the time in and takes out what is due.
- :class:`Relay`, the thin UDP wrapper: one listening socket, one upstream socket per client,
  a Channel each way (seeds spawned from one ``SeedSequence``), ``select`` until the next datagram
  or the next delivery is due.

Counts (forwarded, dropped, duplicated, reordered, per direction) are printed on exit and on
SIGUSR1, and written as JSON to ``--stats FILE`` (atomically) at the same moments.
"""

from __future__ import annotations

import heapq
import json
import os
import select
import socket
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

Address = tuple[str, int]


@dataclass(frozen=True)
class LinkImpairment:
    """What happens to the datagrams of one direction (probabilities per datagram)."""

    loss: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    hold_ms: float = 50.0  # longest a reordered datagram waits for one to overtake it

    def __post_init__(self) -> None:
        for name in ("loss", "dup", "reorder"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name}={v}: a probability in [0, 1]")
        for name in ("delay_ms", "jitter_ms", "hold_ms"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name}={getattr(self, name)}: must be >= 0")


@dataclass
class ChannelStats:
    received: int = 0
    forwarded: int = 0  # datagrams delivered (a duplicate counts twice)
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0


@dataclass(order=True)
class _Pending:
    due_s: float
    order: int
    data: bytes = field(compare=False)
    dest: object = field(compare=False)


class Channel:
    """One direction's decisions and queue (pure: time in, datagrams out)."""

    def __init__(self, impairment: LinkImpairment, rng: np.random.Generator) -> None:
        self.cfg = impairment
        self.rng = rng
        self.stats = ChannelStats()
        self._queue: list[_Pending] = []
        # held back, waiting for the next datagram to overtake them: (entry, natural due time)
        self._held: list[tuple[_Pending, float]] = []
        self._order = 0

    def _delay_s(self, jitter_u: float) -> float:
        return (self.cfg.delay_ms + self.cfg.jitter_ms * jitter_u) * 1e-3

    def push(self, data: bytes, dest, now_s: float) -> None:
        """A datagram for dest arrived at now_s: decide its fate and queue what is delivered."""
        c = self.cfg
        u_loss, u_dup, u_reorder, u_jit, u_jit2 = self.rng.random(5)  # always five draws
        self.stats.received += 1
        if u_loss < c.loss:
            self.stats.dropped += 1
            return
        due = now_s + self._delay_s(u_jit)
        # those held back go out right after this one: overtaken
        for h, natural in self._held:
            h.due_s = max(due, natural) + 1e-6
            heapq.heappush(self._queue, h)
        self._held.clear()
        p = self._entry(due, data, dest)
        if u_reorder < c.reorder:
            self.stats.reordered += 1
            natural = p.due_s
            p.due_s = max(natural, now_s + c.hold_ms * 1e-3)  # then out if nothing overtook it
            self._held.append((p, natural))
        else:
            heapq.heappush(self._queue, p)
        if u_dup < c.dup:
            self.stats.duplicated += 1
            heapq.heappush(self._queue, self._entry(due + self._delay_s(u_jit2) + 1e-6,
                                                    data, dest))

    def _entry(self, due: float, data: bytes, dest) -> _Pending:
        self._order += 1
        return _Pending(due, self._order, data, dest)

    def next_due_s(self) -> float | None:
        times = [p.due_s for p, _ in self._held]
        if self._queue:
            times.append(self._queue[0].due_s)
        return min(times) if times else None

    def due(self, now_s: float) -> list[tuple[bytes, object]]:
        """Every datagram whose delivery time has come, in delivery order."""
        still = []
        for h, natural in self._held:  # nobody overtook it in time: out late, in order
            (heapq.heappush(self._queue, h) if h.due_s <= now_s else still.append((h, natural)))
        self._held = still
        out = []
        while self._queue and self._queue[0].due_s <= now_s:
            p = heapq.heappop(self._queue)
            out.append((p.data, p.dest))
            self.stats.forwarded += 1
        return out


class Relay:
    """Forward datagrams both ways between a listening port and a target, impaired."""

    def __init__(self, listen: Address, target: Address, up: LinkImpairment,
                 down: LinkImpairment | None = None, seed: int | None = 0) -> None:
        ss = np.random.SeedSequence(seed)
        up_ss, down_ss = ss.spawn(2)
        self.up = Channel(up, np.random.default_rng(up_ss))  # client -> target
        self.down = Channel(down or up, np.random.default_rng(down_ss))  # target -> client
        self.target = target
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(listen)
        self.sock.setblocking(False)
        self._upstream: dict[Address, socket.socket] = {}  # client -> its socket to target
        self._client_of: dict[socket.socket, Address] = {}
        self._stop = False
        self.seed = seed

    @property
    def address(self) -> Address:
        return self.sock.getsockname()

    def stop(self) -> None:
        self._stop = True

    def _upstream_for(self, client: Address) -> socket.socket:
        s = self._upstream.get(client)
        if s is None:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.bind((self.address[0], 0))
            s.setblocking(False)
            self._upstream[client] = s
            self._client_of[s] = client
        return s

    def stats(self) -> dict:
        return {"listen": list(self.address), "target": list(self.target), "seed": self.seed,
                "up": asdict(self.up.stats), "down": asdict(self.down.stats),
                "clients": len(self._upstream)}

    def summary(self) -> str:
        def one(name: str, s: ChannelStats) -> str:
            return (f"{name}: {s.received} in, {s.forwarded} forwarded, {s.dropped} dropped, "
                    f"{s.duplicated} duplicated, {s.reordered} reordered")
        return f"{one('up', self.up.stats)}; {one('down', self.down.stats)}"

    @staticmethod
    def _drain(sock: socket.socket) -> list[tuple[bytes, Address]]:
        out = []
        while True:
            try:
                out.append(sock.recvfrom(65535))
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionError:  # ICMP unreachable from an earlier send
                continue

    def _flush(self, now: float) -> None:
        for data, sock in self.up.due(now):
            try:
                sock.sendto(data, self.target)
            except OSError:
                pass
        for data, client in self.down.due(now):
            try:
                self.sock.sendto(data, client)
            except OSError:
                pass

    def run(self, max_wall_s: float | None = None) -> None:
        deadline = None if max_wall_s is None else time.monotonic() + max_wall_s
        while not self._stop and (deadline is None or time.monotonic() < deadline):
            now = time.monotonic()
            nxt = [t for t in (self.up.next_due_s(), self.down.next_due_s()) if t is not None]
            wait = min([0.2] + [max(0.0, t - now) for t in nxt])
            try:
                r, _, _ = select.select([self.sock, *self._client_of], [], [], wait)
            except InterruptedError:
                r = []
            now = time.monotonic()
            for s in r:
                if s is self.sock:
                    for data, client in self._drain(s):
                        self.up.push(data, self._upstream_for(client), now)
                else:
                    client = self._client_of[s]
                    for data, _ in self._drain(s):
                        self.down.push(data, client, now)
            self._flush(time.monotonic())

    def close(self) -> None:
        for s in [self.sock, *self._client_of]:
            s.close()


def write_stats(path: Path, stats: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(stats, indent=1) + "\n")
    os.replace(tmp, path)
