"""The vehicle side of the MAVLink mission protocol, as a pure state machine.

:class:`MissionServer` turns one received message into the messages to send back, each with the
link to send it on; it never touches a socket or a clock (the caller passes the time in, from a
monotonic clock or the simulation's). The vehicle wrapper feeds it every message (``handle``),
calls ``tick`` every cycle for the re-requests and timeouts, and sends what both return.

    MISSION_COUNT          upload: MISSION_REQUEST_INT seq 0, 1, ... one at a time, each answered
                           by MISSION_ITEM_INT (or legacy MISSION_ITEM); after the last one the
                           whole mission is checked and MISSION_ACK says the verdict
    MISSION_REQUEST_LIST   download: MISSION_COUNT; then MISSION_REQUEST_INT -> MISSION_ITEM_INT,
                           MISSION_REQUEST -> MISSION_ITEM; the GCS's MISSION_ACK ends it
    MISSION_CLEAR_ALL      items = [home], MISSION_ACK ACCEPTED
    MISSION_SET_CURRENT    MISSION_CURRENT (bad seq: STATUSTEXT, no change)

Reference: https://mavlink.io/en/services/mission.html and ArduPilot's
libraries/GCS_MAVLink/MissionItemProtocol.cpp. Where the two differ we follow ArduPilot and say so
where it happens (comments tagged "ArduPilot:"). The main ones:

- Item 0 is home (ArduPilot; PX4's seq 0 is the first real item). An upload's seq 0 is accepted
  whatever it holds (MAVProxy sends its idea of home there) and is not checked as a waypoint;
  the vehicle keeps its own home there, so a download's seq 0 is always the vehicle's home
  (ArduPilot's AP_Mission reads index 0 from the AHRS home). An empty mission downloads as
  count 1 (just home), as ArduPilot's does.
- PX4-style uploads (MAVSDK, QGroundControl for a non-ArduPilot autopilot): their seq 0 is the
  first real item. Seq 0 is taken as home only when it looks like one -- NAV_WAYPOINT in
  MAV_FRAME_GLOBAL(_INT), as MAVProxy, Mission Planner and QGC-for-ArduPilot send it -- or is
  no command we know (garbage is dropped as ArduPilot drops it). Any other known command at
  seq 0 (MAVSDK's first NAV_WAYPOINT in GLOBAL_RELATIVE_ALT_INT, QGC's NAV_TAKEOFF) makes the
  upload PX4-style: seq 0 is checked like every item and the vehicle puts its home in front
  (internally seq 0 is always home). The mission remembers the convention it came in, and
  speaks it on the wire: a download returns it as uploaded (no home, seq from 0, as PX4
  answers), and MISSION_CURRENT, MISSION_ITEM_REACHED, MISSION_SET_CURRENT and
  DO_SET_MISSION_CURRENT use its numbering (:meth:`MissionServer.to_wire`,
  :meth:`MissionServer.from_wire`), which is what MAVSDK's mission progress counts in, and
  so does a DO_JUMP's target (param1). The
  convention is persisted with the mission (:mod:`autopilot.mission_store`), so the mission
  downloaded after a restart is the one accepted, item for item, in either numbering. (A
  PX4-style first item that is a NAV_WAYPOINT in the AMSL frame is read as home: the one
  ambiguous case, which neither MAVSDK nor QGC sends.)
- Fields the vehicle does not read (a DO_ command's position, NAV_LAND's abort altitude, ...)
  may hold NaN, as MAVSDK sends them (DO_CHANGE_SPEED z, NAV_LAND param1): stored as 0, since
  PX4 and ArduPilot ignore them too. Fields it reads are still checked.
- Only one upload at a time: a MISSION_COUNT from the same (sysid, compid) restarts it, from
  anyone else gets MISSION_ACK DENIED and the upload in progress carries on. While an upload is
  in progress, downloads are refused with DENIED and MISSION_CLEAR_ALL with ERROR (ArduPilot).
- A MISSION_ITEM(_INT) repeating a seq already received (the GCS did not see our next request) is
  ignored and the expected seq re-requested; a seq beyond the one requested gets MISSION_ACK
  INVALID_SEQUENCE and aborts the upload. (ArduPilot answers any wrong seq with INVALID_SEQUENCE
  and keeps waiting; the spec and PX4 abort. We re-request what we can and abort what we must.)
- A missing item is re-requested every ``timeout_s``, ``retries`` times; then the upload is
  aborted with MISSION_ACK OPERATION_CANCELLED (ArduPilot's timeout ack) to the uploader.
- The uploader may cancel with a MISSION_ACK carrying an error (spec; ArduPilot ignores it and
  times out). The upload ends silently, the old mission stays.
- Download is stateless (ArduPilot): any request for a seq we hold is answered, also repeated
  ones; a seq beyond the mission gets MISSION_COUNT (the actual size, as ArduPilot's
  GCS_MAVLink does) and MISSION_ACK INVALID_SEQUENCE.
- FENCE and RALLY (:mod:`autopilot.fence_rally`) use the same protocol with their
  mission_type, as ArduPilot's MissionItemProtocol_Fence / _Rally do: seq from 0 (no home), each
  item checked as it arrives, the whole list when complete (a polygon's vertices), persisted
  beside the mission (``<mission file>`` with ``.fence`` / ``.rally`` before its suffix), every
  ACK carrying the type. One upload at a time, whatever its type. MISSION_CLEAR_ALL clears the
  type it names; MAV_MISSION_TYPE_ALL clears all three.
- A refusal is the MISSION_ACK code (UNSUPPORTED, INVALID_PARAMn, ...) and a STATUSTEXT naming
  the item's seq and command and why ("seq 3 DO_SET_SERVO: not supported by this vehicle").

A new mission replaces the old one only when complete and accepted: every item passes
``validate`` (seq 0 excepted), :meth:`autopilot.mission.Mission.from_items` builds it, and it is
written to the file. Any failure leaves the old mission, in memory and on disk.

Persistence: ``path`` holds the accepted mission as QGC WPL 110 (:mod:`autopilot.mission_store`),
rewritten atomically on every accepted upload or clear, loaded at construction. A file that does
not load (damaged, truncated, or a mission ``Mission.from_items`` refuses with this home) is
reported in ``load_warnings`` and moved to ``<path>.corrupt``; a damaged one is replaced by the
last good copy ``<path>.bak`` if that reads back (:class:`MissionStore`), else the vehicle starts
empty.

Messages not addressed to us (target_system neither ours nor 0, target_component neither ours
nor 0 = MAV_COMP_ID_ALL) and messages of other protocols give []. Malformed values (NaN, absurd
counts, negative or non-integer seq, fields missing on a message built by hand) never raise:
they are refused with the MAV_MISSION_RESULT that fits, or ignored when there is nobody to answer.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.fence_rally import (
    Fence,
    rally_points_ned,
    validate_fence_item,
    validate_rally_item,
)
from autopilot.lib.geodesy import deg_to_e7
from autopilot.lib.mavlink.service import Microservice, Peer, finite, int_field, source
from autopilot.mission import (
    AMSL_FRAMES,
    CMD_CHANGE_SPEED,
    CMD_CONDITION_DELAY,
    CMD_CONDITION_YAW,
    CMD_JUMP,
    CMD_LAND,
    CMD_LOITER_TIME,
    CMD_LOITER_TURNS,
    CMD_LOITER_UNLIM,
    CMD_NAV_DELAY,
    CMD_ROI,
    CMD_ROI_LOCATION,
    CMD_ROI_NONE,
    CMD_RTL,
    CMD_SET_HOME,
    CMD_TAKEOFF,
    CMD_WAYPOINT,
    FRAME_GLOBAL,
    SUPPORTED_COMMANDS,
    Mission,
    MissionItem,
    validate_item,
)
from autopilot.mission_store import MissionStore

MISSION = mavlink2.MAV_MISSION_TYPE_MISSION
FENCE = mavlink2.MAV_MISSION_TYPE_FENCE
RALLY = mavlink2.MAV_MISSION_TYPE_RALLY
ALL = mavlink2.MAV_MISSION_TYPE_ALL  # MISSION_CLEAR_ALL only

ACCEPTED = mavlink2.MAV_MISSION_ACCEPTED
ERROR = mavlink2.MAV_MISSION_ERROR
UNSUPPORTED = mavlink2.MAV_MISSION_UNSUPPORTED
NO_SPACE = mavlink2.MAV_MISSION_NO_SPACE
INVALID = mavlink2.MAV_MISSION_INVALID
INVALID_SEQUENCE = mavlink2.MAV_MISSION_INVALID_SEQUENCE
DENIED = mavlink2.MAV_MISSION_DENIED
CANCELLED = mavlink2.MAV_MISSION_OPERATION_CANCELLED

UINT16_MAX = 65535  # MISSION_COUNT.count and every seq are uint16
_SEVERITY = {"warning": mavlink2.MAV_SEVERITY_WARNING, "info": mavlink2.MAV_SEVERITY_INFO}

Reply = tuple[Any, Any]  # (pymavlink message, link to send it on)
Validator = Callable[[MissionItem, float, float], tuple[bool, int, str]]


@dataclass
class _Upload:
    """An upload in progress: who sends it, what has arrived, when we last asked."""

    peer: Peer
    link: Any
    count: int
    received: list[MissionItem]  # seq 0 .. len - 1; the next one expected is len(received)
    requested_at_s: float  # when the request for the expected item was last sent
    retries_left: int
    px4_style: bool = False  # seq 0 is the first real item (decided when it arrives)
    mtype: int = MISSION  # MAV_MISSION_TYPE: MISSION, FENCE or RALLY
    int_requests: bool = False  # asked with MISSION_REQUEST_INT (legacy_requests refused)

    @property
    def expected(self) -> int:
        return len(self.received)


def home_item(lat: float, lon: float, alt: float) -> MissionItem:
    """Seq 0 as ArduPilot sends it: NAV_WAYPOINT, frame GLOBAL, z = home altitude AMSL."""
    return MissionItem(0, FRAME_GLOBAL, CMD_WAYPOINT, x=deg_to_e7(lat), y=deg_to_e7(lon),
                       z=float(alt))


def looks_like_home(item: MissionItem) -> bool:
    """Whether an uploaded seq 0 is ArduPilot's home slot rather than PX4's first real item:
    NAV_WAYPOINT in the AMSL frame (MAVProxy, Mission Planner, QGC-for-ArduPilot), or no
    command we know (taken as sent and dropped, as ArduPilot does)."""
    if item.command not in SUPPORTED_COMMANDS:
        return True
    return item.command == CMD_WAYPOINT and item.frame in AMSL_FRAMES


# Fields this vehicle does not read, per command (MAVLink's reserved / optional ones): MAVSDK
# sends NaN in several (NAV_LAND param1 abort altitude, DO_CHANGE_SPEED z, ...); PX4 and
# ArduPilot ignore them, so do we.
_UNUSED = {
    CMD_TAKEOFF: ("param1", "param2", "param3"),  # pitch, empty, empty
    CMD_WAYPOINT: ("param3",),  # pass radius
    CMD_LAND: ("param1", "param2", "param3"),  # abort altitude, precision land, empty
    CMD_RTL: ("param1", "param2", "param3", "param4", "z"),
    CMD_CHANGE_SPEED: ("param3", "param4", "z"),  # throttle, relative flag, no position
    CMD_LOITER_UNLIM: ("param1", "param2", "param3", "param4"),  # empty, empty, radius, yaw
    CMD_LOITER_TURNS: ("param2", "param4"),  # heading required, xtrack location
    CMD_LOITER_TIME: ("param2", "param3", "param4"),  # heading required, radius, xtrack
    CMD_NAV_DELAY: ("param2", "param3", "param4", "z"),  # hour, minute, second (time of day)
    CMD_CONDITION_DELAY: ("param2", "param3", "param4", "z"),
    CMD_CONDITION_YAW: ("z",),
    CMD_JUMP: ("param3", "param4", "z"),
    CMD_SET_HOME: ("param2", "param3", "param4"),  # empty, empty, yaw
    CMD_ROI_LOCATION: ("param1", "param2", "param3", "param4"),  # gimbal id, empty...
    CMD_ROI_NONE: ("param1", "param2", "param3", "param4", "z"),
    CMD_ROI: ("param2", "param3", "param4"),  # MAV_ROI mode in param1
}
SEQUENCE_TYPES = (MISSION, FENCE, RALLY)
TYPE_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally"}


def _unused_fields_cleared(item: MissionItem) -> MissionItem:
    """The item with non-finite values in fields the vehicle ignores stored as 0."""
    bad: dict[str, Any] = {f: 0.0 for f in _UNUSED.get(item.command, ())
                           if not math.isfinite(getattr(item, f))}
    return replace(item, **bad) if bad else item


class MissionServer(Microservice):
    """The mission protocol for one vehicle component (sysid, compid of ``mav``).

    ``mav`` is a pymavlink ``MAVLink`` object (``ardupilotmega.MAVLink(None, sysid, compid)``),
    used to build messages and to know who we are. ``path`` is the mission file (None: not
    persisted). ``home`` is (lat deg, lon deg, alt m AMSL). ``max_items`` counts seq 0.
    ``validate(item, home_lat, home_lon) -> (ok, MAV_MISSION_RESULT, reason)`` checks each
    uploaded item but seq 0.

    ``on_change(items)`` is called after a new mission is accepted or the mission cleared (not for
    the one loaded at construction); ``on_set_current(seq)`` after the current item changes by
    MISSION_SET_CURRENT or :meth:`set_current`. An exception from a callback propagates to the
    caller of ``handle``/``set_current`` (after the change is held and saved).
    """

    HANDLERS = {
        "MISSION_COUNT": "_on_count",
        "MISSION_ITEM_INT": "_on_item",
        "MISSION_ITEM": "_on_item",
        "MISSION_REQUEST_LIST": "_on_request_list",
        "MISSION_REQUEST_INT": "_on_request",
        "MISSION_REQUEST": "_on_request",
        "MISSION_ACK": "_on_ack",
        "MISSION_CLEAR_ALL": "_on_clear_all",
        "MISSION_SET_CURRENT": "_on_set_current",
    }

    def __init__(self, mav: Any, path: Path | str | None,
                 home: tuple[float, float, float], *, max_items: int = 700,
                 timeout_s: float = 1.5, retries: int = 5, validate: Validator = validate_item,
                 legacy_requests: bool = False):
        if not 1 <= max_items <= UINT16_MAX:
            raise ValueError(f"max_items={max_items}: must be in [1, {UINT16_MAX}]")
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"timeout_s={timeout_s}: must be a positive number")
        if retries < 0:
            raise ValueError(f"retries={retries}: must be >= 0")
        super().__init__(mav, mav.srcSystem, mav.srcComponent)
        self.max_items = max_items
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.validate = validate
        # ask for upload items with MISSION_REQUEST (answered with MISSION_ITEM_INT or
        # MISSION_ITEM), as ArduPilot does (MissionItemProtocol::queued_request_send), for an
        # ArduPilot identity: DroneKit answers nothing else; else MISSION_REQUEST_INT (PX4)
        self.legacy_requests = legacy_requests
        self.home: tuple[float, float, float] = tuple(float(v) for v in home)  # type: ignore
        self.origin = self.home  # the NED origin fence and rally are built in (set_home: kept)
        self.store = MissionStore(path)
        self.stores = {FENCE: MissionStore(_beside(path, "fence")),
                       RALLY: MissionStore(_beside(path, "rally"))}
        self._lists: dict[int, list[MissionItem]] = {FENCE: [], RALLY: []}
        self.fence = Fence()  # the accepted fence, built (NED from home)
        self.rally_ned: tuple = ()  # the accepted rally points, NED from home
        self.on_change: Callable[[list[MissionItem]], None] | None = None
        self.on_set_current: Callable[[int], None] | None = None
        self.current = 0  # 0: not started (home); the vehicle moves it as the mission runs
        self._items: list[MissionItem] = [self._home_item()]
        self._px4_style = False  # the accepted mission came PX4-style (no home on the wire)
        self._upload: _Upload | None = None
        self._last_done: tuple[Peer, int, Any] | None = None  # (uploader, last seq, its ACK)
        self.load_warnings: list[str] = []
        self._load()

    # -- state -----------------------------------------------------------------------------

    @property
    def items(self) -> list[MissionItem]:
        """The accepted mission, seq 0 = the vehicle's home; [home] when empty (a copy)."""
        return list(self._items)

    def list_of(self, mission_type: int) -> list[MissionItem]:
        """The accepted items of a type (MISSION: with home at seq 0), a copy."""
        return list(self._items if mission_type == MISSION else self._lists[mission_type])

    @property
    def mission(self) -> Mission:
        """The accepted mission, built for guidance."""
        return Mission.from_items(self._items, *self.home)

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    @property
    def px4_style(self) -> bool:
        """The accepted mission was uploaded PX4-style: on the wire its seq 0 is the first real
        item, internally (``items``) it is seq 1 behind the vehicle's home."""
        return self._px4_style

    def to_wire(self, seq: int) -> int:
        """An internal seq (home = 0) as the mission's uploader numbers it."""
        return max(0, seq - 1) if self._px4_style else seq

    def from_wire(self, seq: int) -> int:
        """A seq as the mission's uploader numbers it, as an internal seq (home = 0)."""
        return seq + 1 if self._px4_style else seq

    def set_home(self, lat: float, lon: float, alt: float) -> None:
        """The vehicle's home moved: seq 0 follows it (the file keeps the home of the upload)."""
        self.home = (float(lat), float(lon), float(alt))
        self._items[0] = self._home_item()

    def set_current(self, seq: int) -> bool:
        """Make seq the current item; False (nothing changes) unless 0 <= seq < len(items).

        Seq 0 is home, never flown: asked for, it restarts the mission at its first item with
        the jump counts cleared, as ArduPilot's AP_Mission::set_current_cmd does ("index zero:
        the user wants to completely restart the mission"; DroneKit's mission example sets
        ``commands.next = 0`` so).
        """
        if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq < len(self._items) \
                or len(self._items) < 2:
            return False
        self.current = max(seq, 1)
        if self.on_set_current is not None:
            self.on_set_current(seq)
        return True

    def current_message(self, mission_state: int = 0) -> Any:
        """MISSION_CURRENT as the vehicle streams it (total excludes home, as ArduPilot's; for a
        PX4-style mission that is the uploaded count, and seq is in its numbering)."""
        total = len(self._items) - 1
        if total == 0:
            mission_state = mavlink2.MISSION_STATE_NO_MISSION
        return self.mav.mission_current_encode(self.to_wire(self.current), total, mission_state)

    # -- entry points ----------------------------------------------------------------------

    def handle(self, msg: Any, link: Any, now_s: float) -> list[Reply]:
        """The replies to one received message, each with the link to send it on."""
        return super().handle(msg, link, now_s)

    def tick(self, now_s: float) -> list[Reply]:
        """Re-request a missing item after ``timeout_s``; after ``retries`` re-requests, cancel."""
        up = self._upload
        if up is None or not finite(now_s) or not now_s - up.requested_at_s >= self.timeout_s:
            return []
        if up.retries_left > 0:
            up.retries_left -= 1
            return self._request_next(up, now_s)
        self._upload = None
        # ArduPilot: MISSION_ACK OPERATION_CANCELLED to the uploader when it goes silent.
        why = f"Mission upload timed out at item {up.expected} of {up.count}"
        return [(self._ack(up.peer, CANCELLED, up.mtype), up.link),
                *self._text(why, up.link)]

    # -- upload ----------------------------------------------------------------------------

    def _on_count(self, msg: Any, link: Any, now_s: float) -> list[Reply]:
        peer = source(msg)
        if peer is None:
            return []
        mtype = int_field(msg, "mission_type")
        if mtype is None or mtype not in SEQUENCE_TYPES:
            return [(self._ack(peer, UNSUPPORTED, mtype), link)]
        up = self._upload
        if up is not None and up.peer != peer:
            # ArduPilot: someone else is uploading; refuse without disturbing them.
            return [(self._ack(peer, DENIED, mtype), link),
                    *self._text("Mission upload in progress from another GCS", link)]
        self._upload = None  # the same GCS starting over (or nobody uploading)
        self._last_done = None
        count = int_field(msg, "count")
        if count is None or count < 0:
            return [(self._ack(peer, ERROR, mtype), link)]
        if count > self.max_items:
            return [(self._ack(peer, NO_SPACE, mtype), link),
                    *self._text(f"Only {self.max_items} {TYPE_NAMES[mtype]} items are "
                                "supported", link)]
        if count == 0:  # count 0: clear
            if mtype != MISSION:
                return self._accept_list(mtype, [], peer, link)
            return self._accept([self._home_item()], peer, link)
        self._upload = _Upload(peer, link, count, [], now_s, self.retries, mtype=mtype)
        return self._request_next(self._upload, now_s)

    def _on_item(self, msg: Any, link: Any, now_s: float) -> list[Reply]:
        peer = source(msg)
        if peer is None:
            return []
        mtype = int_field(msg, "mission_type")
        if mtype is None or mtype not in SEQUENCE_TYPES:
            return [(self._ack(peer, UNSUPPORTED, mtype), link)]
        up = self._upload
        done = self._last_done
        if up is None and done is not None and done[:2] == (peer, int_field(msg, "seq")) \
                and done[2].mission_type == mtype:
            # The uploader repeats its last item: our ACK was lost. Say it again (spec; PX4).
            return [(done[2], link)]
        if up is None:
            # ArduPilot: an item when no upload is in progress is an error. (Its guided-mode
            # "fly to here" items, current = 2, are not supported by this vehicle.)
            return [(self._ack(peer, ERROR, mtype), link)]
        if up.peer != peer:
            return [(self._ack(peer, DENIED, mtype), link)]  # ArduPilot: not the uploader
        if up.mtype != mtype:  # an item of another type than the one being uploaded
            return [(self._ack(peer, ERROR, mtype), link)]
        seq = int_field(msg, "seq")
        if seq is None or seq < 0 or seq > up.expected:
            self._upload = None
            shown = getattr(msg, "seq", None)
            return [(self._ack(peer, INVALID_SEQUENCE, mtype), link),
                    *self._text(f"Mission upload: got item {shown!r}, expected {up.expected}",
                                link)]
        if seq < up.expected:
            # A repeat: the GCS missed our last request. Ask again for the one we need.
            up.link = link
            return self._request_next(up, now_s)
        try:
            item = _unused_fields_cleared(MissionItem.from_msg(msg))
        except (TypeError, ValueError, OverflowError, AttributeError):
            self._upload = None
            return [(self._ack(peer, ERROR, mtype), link)]
        if seq == 0 and mtype == MISSION:
            up.px4_style = not looks_like_home(item)
        # seq 0 as home is taken as sent and replaced by ours (ArduPilot); a PX4-style seq 0
        # is a real item, checked like the rest; fence and rally have no home
        if seq > 0 or up.px4_style or mtype != MISSION:
            checked = item  # a PX4-numbered jump target counts from 0: checked as held (+1)
            if up.px4_style and item.command == CMD_JUMP:
                checked = replace(item, param1=item.param1 + 1)
            ok, code, reason = self._check(checked, mtype)
            if not ok:
                self._upload = None
                return [(self._ack(peer, code, mtype), link), *self._text(reason, link)]
        up.received.append(item)
        up.link = link
        up.retries_left = self.retries
        if up.expected < up.count:
            return self._request_next(up, now_s)
        self._upload = None
        if mtype != MISSION:
            replies = self._accept_list(mtype, up.received, peer, link)
            self._last_done = (peer, seq, replies[0][0])
            return replies
        if up.px4_style:  # our home in front: the uploaded items move one seq up
            items = [self._home_item(), *(_shifted(it, +1) for it in up.received)]
        else:
            items = [self._home_item(), *up.received[1:]]
        replies = self._accept(items, peer, link, px4_style=up.px4_style)
        self._last_done = (peer, seq, replies[0][0])
        return replies

    def _check(self, item: MissionItem, mtype: int = MISSION) -> tuple[bool, int, str]:
        validate = {FENCE: validate_fence_item, RALLY: validate_rally_item}.get(
            mtype, self.validate)
        try:
            ok, code, reason = validate(item, self.home[0], self.home[1])
        except (TypeError, ValueError, OverflowError, ArithmeticError) as exc:
            return False, INVALID, f"seq {item.seq}: {exc}"
        if not ok and (isinstance(code, bool) or not isinstance(code, int)
                       or code == ACCEPTED or not 0 <= code <= 255):
            code = INVALID  # a validator that refuses must say how; never ack "accepted"
        return bool(ok), int(code), str(reason)

    def _accept(self, items: list[MissionItem], peer: Peer, link: Any,
                px4_style: bool = False) -> list[Reply]:
        """Check the complete mission, persist it, make it current; the ACK saying so."""
        try:
            Mission.from_items(items, *self.home)
        except (ValueError, TypeError, ArithmeticError) as exc:
            return [(self._ack(peer, INVALID, MISSION), link), *self._text(str(exc), link)]
        try:
            self.store.save(items, px4_numbering=px4_style and len(items) > 1)
        except (OSError, ValueError) as exc:  # the old mission stays, in memory and on disk
            return [(self._ack(peer, ERROR, MISSION), link),
                    *self._text(f"Mission not saved: {exc}", link)]
        self._items = list(items)
        self._px4_style = px4_style and len(items) > 1
        self.current = 0
        replies = [(self._ack(peer, ACCEPTED, MISSION), link)]
        if self.on_change is not None:
            self.on_change(self.items)
        return replies

    def _built(self, mtype: int, items: list[MissionItem]) -> tuple[Fence | None, tuple]:
        """The fence or the rally points of a list; ValueError if it does not make one."""
        if mtype == FENCE:
            return Fence.from_items(items, self.origin[0], self.origin[1]), ()
        return None, rally_points_ned(items, *self.origin)

    def _accept_list(self, mtype: int, items: list[MissionItem], peer: Peer,
                     link: Any) -> list[Reply]:
        """Check a complete FENCE or RALLY list, persist it, hold it; the ACK saying so."""
        try:
            fence, rally = self._built(mtype, items)
        except (ValueError, TypeError, ArithmeticError) as exc:
            return [(self._ack(peer, INVALID, mtype), link), *self._text(str(exc), link)]
        try:
            self.stores[mtype].save(items)
        except (OSError, ValueError) as exc:
            return [(self._ack(peer, ERROR, mtype), link),
                    *self._text(f"{TYPE_NAMES[mtype].capitalize()} not saved: {exc}", link)]
        self._hold(mtype, items, fence, rally)
        return [(self._ack(peer, ACCEPTED, mtype), link),
                *self._text(f"{TYPE_NAMES[mtype]}: {len(items)} items", link, "info")]

    def _hold(self, mtype: int, items: list[MissionItem], fence: Fence | None,
              rally: tuple) -> None:
        self._lists[mtype] = list(items)
        if mtype == FENCE:
            assert fence is not None
            self.fence = fence
        else:
            self.rally_ned = rally

    # -- download --------------------------------------------------------------------------

    def _on_request_list(self, msg: Any, link: Any, now_s: float) -> list[Reply]:
        peer = source(msg)
        if peer is None:
            return []
        mtype = int_field(msg, "mission_type")
        if mtype is None or mtype not in SEQUENCE_TYPES:
            return [(self._ack(peer, UNSUPPORTED, mtype), link)]
        if self._upload is not None:
            return [(self._ack(peer, DENIED, mtype), link)]  # ArduPilot: busy receiving
        return [(self.mav.mission_count_encode(peer[0], peer[1], self._wire_count(mtype),
                                               mtype), link)]

    def _on_request(self, msg: Any, link: Any, now_s: float) -> list[Reply]:
        peer = source(msg)
        if peer is None:
            return []
        mtype = int_field(msg, "mission_type")
        if mtype is None or mtype not in SEQUENCE_TYPES:
            return [(self._ack(peer, UNSUPPORTED, mtype), link)]
        if self._upload is not None:
            return [(self._ack(peer, DENIED, mtype), link)]  # ArduPilot: busy receiving
        seq = int_field(msg, "seq")
        n = self._wire_count(mtype)
        if seq is None or not 0 <= seq < n:
            # ArduPilot's GCS_MAVLink tells the GCS the real size first.
            count = self.mav.mission_count_encode(peer[0], peer[1], n, mtype)
            return [(count, link), (self._ack(peer, INVALID_SEQUENCE, mtype), link)]
        if mtype == MISSION:
            it = _shifted(self._items[self.from_wire(seq)], self.to_wire(1) - 1)
        else:
            it = self._lists[mtype][seq]
        if msg.get_type() == "MISSION_REQUEST":
            # ArduPilot answers the legacy request with the legacy item (lat/lon as floats).
            reply = self.mav.mission_item_encode(
                peer[0], peer[1], seq, it.frame, it.command, it.current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.z,
                mtype)
        else:
            reply = it.to_msg(peer[0], peer[1], mtype)
        return [(reply, link)]

    def _on_ack(self, msg: Any, link: Any, now_s: float) -> list[Reply]:
        """The GCS's ACK ends a download (nothing to do: downloads hold no state). From the
        uploader with an error, it cancels the upload (spec; ArduPilot would wait for the
        timeout)."""
        up = self._upload
        result = int_field(msg, "type")
        if (up is not None and source(msg) == up.peer and result is not None
                and result != ACCEPTED and int_field(msg, "mission_type") == up.mtype):
            if result == UNSUPPORTED and self.legacy_requests and not up.int_requests:
                # MAVSDK refuses MISSION_REQUEST so, "to tell the autopilot to use int"
                # (mavlink_mission_transfer_client.cpp): ask again with MISSION_REQUEST_INT
                up.int_requests = True
                return self._request_next(up, now_s)
            self._upload = None
        return []

    # -- clear, set current ----------------------------------------------------------------

    def _on_clear_all(self, msg: Any, link: Any, now_s: float) -> list[Reply]:
        peer = source(msg)
        if peer is None:
            return []
        mtype = int_field(msg, "mission_type")
        if mtype is None or mtype not in (*SEQUENCE_TYPES, ALL):
            return [(self._ack(peer, UNSUPPORTED, mtype), link)]
        if self._upload is not None:
            return [(self._ack(peer, ERROR, mtype), link)]  # ArduPilot: not while receiving
        self._last_done = None
        if mtype in (FENCE, RALLY):
            return self._accept_list(mtype, [], peer, link)[:1]
        replies = self._accept([self._home_item()], peer, link)
        if mtype == ALL:  # the ack names what was asked for; the fence and rally go too
            result = replies[0][0].type
            for t in (FENCE, RALLY):
                if result == ACCEPTED:
                    result = self._accept_list(t, [], peer, link)[0][0].type
            replies[0] = (self._ack(peer, result, ALL), link)
        return replies

    def _on_set_current(self, msg: Any, link: Any, now_s: float) -> list[Reply]:
        seq = int_field(msg, "seq")
        if seq is None or not self.set_current(self.from_wire(seq)):
            lo, hi = self.to_wire(1), self.to_wire(len(self._items) - 1)
            why = (f"Mission seq {getattr(msg, 'seq', None)!r} refused: valid {lo} to "
                   f"{hi}" if len(self._items) > 1
                   else "No mission: cannot set the current item")
            return self._text(why, link)
        return [(self.current_message(), link)]

    # -- helpers ---------------------------------------------------------------------------

    def _home_item(self) -> MissionItem:
        return home_item(*self.home)

    def _wire_count(self, mtype: int = MISSION) -> int:
        """MISSION_COUNT of a download: with home (ArduPilot) or as uploaded (PX4-style); a
        fence or rally list as it is."""
        if mtype != MISSION:
            return len(self._lists[mtype])
        return len(self._items) - 1 if self._px4_style else len(self._items)

    def _request_next(self, up: _Upload, now_s: float) -> list[Reply]:
        # A clock that is not a number must not wedge the upload: the next tick re-requests.
        up.requested_at_s = now_s if finite(now_s) else -math.inf
        encode = (self.mav.mission_request_encode
                  if self.legacy_requests and not up.int_requests
                  else self.mav.mission_request_int_encode)
        req = encode(up.peer[0], up.peer[1], up.expected, up.mtype)
        return [(req, up.link)]

    def _ack(self, peer: Peer, result: int, mission_type: int | None) -> Any:
        if mission_type is None or not 0 <= mission_type <= 255:
            mission_type = MISSION
        return self.mav.mission_ack_encode(peer[0], peer[1], result, mission_type)

    def _text(self, text: str, link: Any, severity: str = "warning") -> list[Reply]:
        return [(m, link) for m in self.statustext(text, _SEVERITY[severity])]

    def _load(self) -> None:
        for mtype, store in self.stores.items():
            got, warns = store.load()
            self.load_warnings += warns
            if not got:
                continue
            try:
                fence, rally = self._built(mtype, got)
            except (ValueError, TypeError, ArithmeticError) as exc:
                self.load_warnings += store.set_aside(f"{TYPE_NAMES[mtype]} refused: {exc}")
                continue
            self._hold(mtype, got, fence, rally)
        items, warnings = self.store.load()
        self.load_warnings += warnings
        if items is None:
            return
        if not items:
            return  # a header and no items: empty
        items = [self._home_item(), *items[1:]]
        try:
            Mission.from_items(items, *self.home)
        except (ValueError, TypeError, ArithmeticError) as exc:
            self.load_warnings += self.store.set_aside(f"mission refused: {exc}")
            return
        self._items = items
        self._px4_style = self.store.px4_numbering and len(items) > 1


def _shifted(it: MissionItem, by: int) -> MissionItem:
    """An item moved ``by`` seqs (a PX4-numbered item to the internal numbering, +1, or back,
    -1), a DO_JUMP's target with it: PX4's numbering is the uploader's for the target too."""
    if not by:
        return it
    if it.command == CMD_JUMP:
        return replace(it, seq=it.seq + by, param1=it.param1 + by)
    return replace(it, seq=it.seq + by)


def _beside(path: Path | str | None, kind: str) -> Path | None:
    """The fence or rally file beside the mission file: m.waypoints -> m.fence.waypoints."""
    if path is None:
        return None
    p = Path(path)
    return p.with_name(f"{p.stem}.{kind}{p.suffix}")


__all__ = [
    "MissionServer",
    "home_item",
]
