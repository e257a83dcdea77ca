"""The GCS links: their URLs, sending to every ground station, STATUSTEXT.

GCS/API endpoints, pymavlink-style URLs: ``udpout:HOST:PORT`` (we send to a ground station
listening there, the default 127.0.0.1:14550 and :14540, and answer from the same socket) or
``udpin:HOST:PORT`` (we listen; we answer the last sender). Several at once. Everything we send
goes out with one sequence counter (the plant link's ``mav``), signed when signing is on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.mavlink.statustext import split_statustext
from autopilot.lib.mavlink.udp import Address, MavUdp
from autopilot.vehicle.commander import Decision
from autopilot.vehicle.state import VehicleState

COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1  # ours, on every link


@dataclass
class GcsLink:
    link: MavUdp
    dest: Address | None  # None: udpin, answer the last sender
    name: str
    last_heartbeat: float = -math.inf  # wall clock of the last GCS heartbeat


def parse_url(url: str) -> tuple[str, Address]:
    kind, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if kind not in ("udpout", "udpin", "udp") or not port.isdigit():
        raise ValueError(f"link {url!r}: expected udpout:HOST:PORT or udpin:HOST:PORT")
    return ("udpin" if kind in ("udpin", "udp") else "udpout"), (host or "127.0.0.1", int(port))


class LinksMixin(VehicleState):
    """Sending to the ground stations."""

    def to_gcs(self, msg) -> None:
        """msg to every ground station: packed once (one sequence number), sent to each."""
        buf = None
        for g in self.gcs:
            dest = g.dest or g.link.last_peer
            if dest is not None:
                if buf is None:  # the links share one MAVLink object (sequence, signing)
                    buf = g.link.pack(msg)
                g.link.send_raw(buf, dest)

    def to_gcs_raw(self, buf: bytes) -> None:
        for g in self.gcs:
            dest = g.dest or g.link.last_peer
            if dest is not None:
                g.link.send_raw(buf, dest)

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        severity = int(severity)
        self.log(f"heli-autopilot: {text}")
        self.rerun.event(text, severity)
        for chunk in split_statustext(text):
            self.to_gcs(self.mav.statustext_encode(severity, chunk.encode()))

    def tell(self, decision: Decision) -> None:
        """Send a commander decision's notices, in order."""
        for n in decision.notices:
            self.statustext(n.text, n.severity)
