"""The small base every MAVLink microservice here stands on (parameters, missions).

A microservice is a pure handler: :meth:`Microservice.handle` takes one received message (and
whatever context the service needs, e.g. the link it came on and the time) and returns what to
send back; it never touches a socket or a clock. The base holds what the services had as copies:
who we are (the sysid and compid a message must address, 0 = broadcast), the table from message
type to handler, the dispatch that ignores what is not ours, the reading of fields and headers of
messages that may have been built by hand (fuzzing, a broken peer), and STATUSTEXT.

A subclass lists its handlers in ``HANDLERS`` (message type -> method name); the method gets the
message and the context given to ``handle``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar

from autopilot.lib.mavlink.statustext import split_statustext

Peer = tuple[int, int]  # (sysid, compid) of the other end


def int_field(msg: Any, name: str) -> int | None:
    """An integer field as sent, None if missing or not an int (a message built by hand)."""
    value = getattr(msg, name, None)
    if isinstance(value, bool) or not isinstance(value, int):
        return None
    return value


def finite(x: Any) -> bool:
    """x is a real, finite number (not a bool)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def source(msg: Any) -> Peer | None:
    """(sysid, compid) of the sender, None if the message has no usable header."""
    try:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
    except (AttributeError, TypeError):
        return None
    for v in (sysid, compid):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 255:
            return None
    return sysid, compid


class Microservice:
    """Dispatch for one component's microservice.

    ``mav`` is a pymavlink ``MAVLink`` object (``ardupilotmega.MAVLink(None, sysid, compid)``)
    used only to build messages; ``sysid`` and ``compid`` are who we are on the wire (what a
    message must address, or 0 for all).
    """

    HANDLERS: ClassVar[dict[str, str]] = {}

    def __init__(self, mav: Any, sysid: int, compid: int) -> None:
        self.mav = mav
        self.sysid = sysid
        self.compid = compid
        self._handlers: dict[str, Callable[..., list[Any]]] = {
            mtype: getattr(self, name) for mtype, name in self.HANDLERS.items()}

    def handle(self, msg: Any, *context: Any) -> list[Any]:
        """What to send in answer to msg; [] for anything not ours or not of this service.

        Never raises for a malformed message (an exception from a callback of the service's
        owner does propagate)."""
        get_type = getattr(msg, "get_type", None)
        if not callable(get_type):
            return []
        handler = self._handlers.get(get_type())
        if handler is None or not self.addressed_to_us(msg):
            return []
        return handler(msg, *context)

    def addressed_to_us(self, msg: Any) -> bool:
        system = int_field(msg, "target_system")
        component = int_field(msg, "target_component")
        return system in (0, self.sysid) and component in (0, self.compid)

    @staticmethod
    def broadcast(msg: Any) -> bool:
        """Addressed to every component (target_component 0)."""
        return int_field(msg, "target_component") == 0

    def statustext(self, text: str, severity: int) -> list[Any]:
        """STATUSTEXT messages carrying text (cut into 50-character lines)."""
        return [self.mav.statustext_encode(severity, line.encode("ascii"))
                for line in split_statustext(text)]
