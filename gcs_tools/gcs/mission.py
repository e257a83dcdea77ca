"""``gs.mission``: the mission microservice, client side (MAVSDK's MissionRaw).

MISSION_ITEM_INT, per https://mavlink.io/en/services/mission.html: upload, download, clear,
set the current item, start, from and to .waypoints / .plan files (gcs_tools.mission_files),
and wait until the mission is flown and the vehicle has landed.

Timing. The spec (and QGC) wait 1500 ms per step and retry 5 times: at 20 % loss each way a
step then fails once in 450, a 52-item mission one time in 9. Like the implementations that
survive lossy links -- ArduPilot re-requests a missing item every 1 s and gives up after 8 s
without one, PX4 every 0.25 s for 5 s, MAVProxy re-requests missing items every 2 s until
complete -- a step is repeated every 0.5 s and given up after 8 s of silence.

:meth:`Mission.wait_complete` measures its timeout in the vehicle's time (SYSTEM_TIME /
ATTITUDE time_boot_ms, HIL_STATE_QUATERNION time_usec), so a lockstep flight that runs faster
or slower than real time is timed by simulation seconds; a wall-clock guard only catches a
dead link (the vehicle's clock standing still).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mission import MissionItem
from gcs_tools.gcs.errors import CommandFailed, LinkTimeout, MissionError

if TYPE_CHECKING:
    from gcs_tools.gcs.core import GroundStation

MISSION_TIMEOUT_S = 0.5
MISSION_RETRIES = 16
_MTYPE = mavlink.MAV_MISSION_TYPE_MISSION


def _with_seq(it: MissionItem, seq: int) -> MissionItem:
    return it if it.seq == seq else replace(it, seq=seq)


class Mission:
    """The mission on the vehicle (``gs.mission``). ``count`` is the number of items last
    uploaded or downloaded (None before either)."""

    def __init__(self, gs: GroundStation) -> None:
        self._gs = gs
        self.count: int | None = None

    def upload(self, items: list[MissionItem], timeout_s: float = MISSION_TIMEOUT_S,
               retries: int = MISSION_RETRIES,
               progress: Callable[[int, int], None] | None = None,
               mission_type: int = _MTYPE) -> None:
        """Upload a mission (MISSION_COUNT, answer each request, finish on MISSION_ACK).

        No answer to MISSION_COUNT: it is re-sent. A silence after the last item: the last
        item is re-sent (the vehicle answers a duplicate with its ACK again). A silence in
        between: wait (the vehicle re-requests), counting retries. Raises MissionError with
        the MAV_MISSION_RESULT name (and the vehicle's STATUSTEXT) when refused.
        ``mission_type``: MAV_MISSION_TYPE_MISSION, _FENCE or _RALLY (the same protocol).
        """
        gs = self._gs
        items = [_with_seq(it, i) for i, it in enumerate(items)]
        n = len(items)
        src = gs._from(gs.target_component)
        started = time.monotonic()

        def wanted(m) -> bool:
            return src(m) and getattr(m, "mission_type", mission_type) == mission_type

        with gs._expect(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                        wanted) as w:
            gs.send("mission_count", gs.target_system, gs.target_component, n, mission_type, 0)
            requested: set[int] = set()
            last_sent: tuple[str, int] | None = None
            tries = 0
            while True:
                m = w.get(timeout_s)
                if m is None:
                    tries += 1
                    if tries > retries:
                        raise MissionError(f"mission upload: no answer after {tries} "
                                           f"timeouts ({len(requested)} of {n} items sent)")
                    if not requested:
                        gs.resends["MISSION_COUNT"] += 1
                        gs.send("mission_count", gs.target_system, gs.target_component,
                                n, mission_type, 0)
                    elif last_sent is not None and last_sent[1] == n - 1:
                        gs.resends["MISSION_ITEM_INT"] += 1
                        self._send_item(items[n - 1], last_sent[0], mission_type)
                    continue
                tries = 0
                t = m.get_type()
                if t == "MISSION_ACK":
                    if m.type == mavlink.MAV_MISSION_ACCEPTED:
                        if len(requested) < n:
                            raise MissionError(f"mission upload: accepted after only "
                                               f"{len(requested)} of {n} items")
                        if mission_type == _MTYPE:
                            self.count = n
                        return
                    raise MissionError("mission upload refused", m.type,
                                       " ".join(gs.statustexts_since(started)))
                if not 0 <= m.seq < n:
                    continue  # a request for an item that does not exist: ignore, it times out
                if m.seq in requested:
                    gs.resends["MISSION_ITEM_INT"] += 1  # asked again: ours was lost
                self._send_item(items[m.seq], t, mission_type)
                last_sent = (t, m.seq)
                if m.seq not in requested:
                    requested.add(m.seq)
                    if progress is not None:
                        progress(len(requested), n)

    def _send_item(self, it: MissionItem, request_type: str, mission_type: int) -> None:
        gs = self._gs
        hb = gs.last("HEARTBEAT")
        ardupilot = hb is not None and hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        # ArduPilot asks with MISSION_REQUEST and takes MISSION_ITEM_INT (as MAVSDK answers it)
        if request_type == "MISSION_REQUEST" and not ardupilot:  # the float variant
            gs.send("mission_item", gs.target_system, gs.target_component, it.seq,
                    it.frame, it.command, it.current, it.autocontinue, it.param1,
                    it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.z, mission_type)
        else:
            gs.send("mission_item_int", gs.target_system, gs.target_component, it.seq,
                    it.frame, it.command, it.current, it.autocontinue, it.param1,
                    it.param2, it.param3, it.param4, it.x, it.y, it.z, mission_type)

    def download(self, timeout_s: float = MISSION_TIMEOUT_S, retries: int = MISSION_RETRIES,
                 progress: Callable[[int, int], None] | None = None,
                 mission_type: int = _MTYPE) -> list[MissionItem]:
        """Download the mission: MISSION_REQUEST_LIST, MISSION_REQUEST_INT per item (re-sent
        on timeout), MISSION_ACK at the end."""
        gs = self._gs
        tsys, tcomp = gs.target_system, gs.target_component
        src = gs._from(tcomp)
        def wanted(m) -> bool:
            return src(m) and getattr(m, "mission_type", mission_type) == mission_type

        with gs._expect(["MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"],
                        wanted) as w:
            count = None
            refused = 0
            for attempt in range(retries + 1):
                if attempt:
                    gs.resends["MISSION_REQUEST_LIST"] += 1
                gs.send("mission_request_list", tsys, tcomp, mission_type)
                deadline = time.monotonic() + timeout_s
                while (m := w.get(deadline - time.monotonic())) is not None:
                    if m.get_type() == "MISSION_COUNT":
                        count = int(m.count)
                        break
                    if m.get_type() == "MISSION_ACK" and m.type != mavlink.MAV_MISSION_ACCEPTED:
                        # MISSION_ACK names no request: one error can be a late answer to the
                        # upload before (a duplicated or reordered item on a lossy link). A
                        # vehicle that refuses the download refuses the request sent again too.
                        refused += 1
                        if refused >= 2:
                            raise MissionError("mission download refused", m.type)
                        break  # ask again at once
                if count is not None:
                    break
            if count is None:
                raise MissionError(f"mission download: no MISSION_COUNT after {retries + 1} "
                                   "requests")
            items: list[MissionItem] = []
            for seq in range(count):
                item = None
                for attempt in range(retries + 1):
                    if attempt:
                        gs.resends["MISSION_REQUEST_INT"] += 1
                    gs.send("mission_request_int", tsys, tcomp, seq, mission_type)
                    deadline = time.monotonic() + timeout_s
                    while (m := w.get(deadline - time.monotonic())) is not None:
                        if m.get_type().startswith("MISSION_ITEM") and m.seq == seq:
                            item = MissionItem.from_msg(m)
                            break
                    if item is not None:
                        break
                if item is None:
                    raise MissionError(f"mission download: item {seq} of {count} never came")
                items.append(item)
                if progress is not None:
                    progress(seq + 1, count)
            gs.send("mission_ack", tsys, tcomp, mavlink.MAV_MISSION_ACCEPTED, mission_type, 0)
        if mission_type == _MTYPE:
            self.count = count
        return items

    def clear(self, timeout_s: float = MISSION_TIMEOUT_S, retries: int = MISSION_RETRIES,
              mission_type: int = _MTYPE) -> None:
        """MISSION_CLEAR_ALL, re-sent until MISSION_ACK; MissionError if refused."""
        gs = self._gs
        src = gs._from(gs.target_component)
        with gs._expect(["MISSION_ACK"], src) as w:
            for _ in range(retries + 1):
                gs.send("mission_clear_all", gs.target_system, gs.target_component, mission_type)
                m = w.get(timeout_s)
                if m is None:
                    continue
                if m.type != mavlink.MAV_MISSION_ACCEPTED:
                    raise MissionError("mission clear refused", m.type)
                if mission_type == _MTYPE:
                    self.count = 0
                return
        raise MissionError(f"mission clear: no MISSION_ACK after {retries + 1} tries")

    def set_current(self, seq: int, timeout_s: float = MISSION_TIMEOUT_S,
                    retries: int = 3) -> None:
        """Make seq the current item: MAV_CMD_DO_SET_MISSION_CURRENT, or (if the vehicle does
        not support the command) MISSION_SET_CURRENT confirmed by MISSION_CURRENT."""
        gs = self._gs
        try:
            result = gs.command_long(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, seq,
                                     retries=1, timeout_s=timeout_s)
        except LinkTimeout:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        if result == mavlink.MAV_RESULT_ACCEPTED:
            return
        if result != mavlink.MAV_RESULT_UNSUPPORTED:
            raise CommandFailed(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, result)
        src = gs._from(gs.target_component)
        with gs._expect(["MISSION_CURRENT"], lambda m: src(m) and m.seq == seq) as w:
            for _ in range(retries + 1):
                gs.send("mission_set_current", gs.target_system, gs.target_component, seq)
                if w.get(timeout_s) is not None:
                    return
        raise MissionError(f"mission set current {seq}: not confirmed")

    def start(self, first: int = 0, last: int = 0) -> None:
        """MAV_CMD_MISSION_START (param1 first item, param2 last; 0, 0 = the whole mission)."""
        self._gs.command(mavlink.MAV_CMD_MISSION_START, first, last)

    def upload_file(self, path: str | Path, **kw) -> list[MissionItem]:
        """Upload a .waypoints or .plan file (gcs_tools.mission_files); returns its mission
        items. A .plan's geofence and rally points, if it has any, are uploaded first (mission
        types FENCE and RALLY), as QGroundControl uploads a plan."""
        from gcs_tools.mission_files import PLAN_SUFFIX, load_mission, load_plan

        if Path(path).suffix == PLAN_SUFFIX:
            items, fence, rally = load_plan(path)
            for mtype, extra in ((mavlink.MAV_MISSION_TYPE_FENCE, fence),
                                 (mavlink.MAV_MISSION_TYPE_RALLY, rally)):
                if extra:
                    self.upload(extra, mission_type=mtype, **kw)
        else:
            items = load_mission(path)
        self.upload(items, **kw)
        return items

    def download_file(self, path: str | Path, **kw) -> list[MissionItem]:
        """Download the mission and save it as .waypoints or .plan (by the suffix); a .plan
        gets the geofence and the rally points too. Returns the mission items."""
        from gcs_tools.mission_files import PLAN_SUFFIX, save_mission

        items = self.download(**kw)
        if Path(path).suffix == PLAN_SUFFIX:
            fence = self.download(mission_type=mavlink.MAV_MISSION_TYPE_FENCE, **kw)
            rally = self.download(mission_type=mavlink.MAV_MISSION_TYPE_RALLY, **kw)
            save_mission(path, items, fence, rally)
        else:
            save_mission(path, items)
        return items

    def wait_complete(self, timeout_s: float = 600.0,
                      progress: Callable[[int, float | None], None] | None = None,
                      last_seq: int | None = None, stall_s: float = 15.0) -> None:
        """Until MISSION_ITEM_REACHED of the last item (or MISSION_CURRENT's mission_state
        COMPLETE, so a mission that ended before the call is seen too) and EXTENDED_SYS_STATE
        landed_state ON_GROUND after it.

        timeout_s is vehicle (simulation) time once the vehicle reports its clock, wall time
        until then; LinkTimeout if the vehicle's clock (or, without one, every message from
        it) stands still for stall_s wall seconds. ``progress(seq, distance_m)`` is called on
        each MISSION_CURRENT (distance from NAV_CONTROLLER_OUTPUT.wp_dist, None if unknown).
        ``last_seq`` defaults to the last uploaded or downloaded mission's, else
        MISSION_CURRENT.total - 1.
        """
        gs = self._gs
        clock = gs.telemetry.vehicle_time_s
        reached_last = False
        src = gs._from(gs.target_component)
        wall_start = time.monotonic()
        sim_start = clock()
        last_progress = (time.monotonic(), clock())
        types = ["MISSION_ITEM_REACHED", "EXTENDED_SYS_STATE", "MISSION_CURRENT", "HEARTBEAT",
                 "SYSTEM_TIME", "ATTITUDE"]
        if last_seq is None and self.count:
            last_seq = self.count - 1
        with gs._expect(types, src) as w:
            while True:
                m = w.get(0.2)
                now = time.monotonic()
                vt = clock()
                if vt is not None and sim_start is None:
                    sim_start = vt
                if vt != last_progress[1] or (vt is None and m is not None):
                    last_progress = (now, vt)
                elif now - last_progress[0] > stall_s:
                    raise LinkTimeout(f"mission: the vehicle has been silent (or its clock "
                                      f"stopped) for {stall_s:g} s")
                elapsed = (vt - sim_start) if (vt is not None and sim_start is not None) \
                    else now - wall_start
                if elapsed > timeout_s:
                    raise LinkTimeout(f"mission not complete after {timeout_s:g} s "
                                      f"({'simulation' if vt is not None else 'wall'} time)")
                if m is None:
                    continue
                t = m.get_type()
                if t == "MISSION_CURRENT":
                    if last_seq is None and getattr(m, "total", 0) not in (0, 65535):
                        last_seq = int(m.total) - 1
                    # a mission that ended before this call: its MISSION_ITEM_REACHED is gone,
                    # but MISSION_CURRENT (MAVLink 2's mission_state, as ArduPilot 4.4+ and
                    # PX4 fill it) still says COMPLETE until a new mission or a restart
                    if getattr(m, "mission_state", 0) == mavlink.MISSION_STATE_COMPLETE:
                        reached_last = True
                    if progress is not None:
                        nav = gs.last("NAV_CONTROLLER_OUTPUT")
                        progress(int(m.seq), None if nav is None else float(nav.wp_dist))
                elif t == "MISSION_ITEM_REACHED":
                    if last_seq is not None and m.seq >= last_seq:
                        reached_last = True
                elif t == "EXTENDED_SYS_STATE":
                    if reached_last and m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
                        return
                elif t == "HEARTBEAT" and \
                        m.system_status == mavlink.MAV_STATE_FLIGHT_TERMINATION:
                    raise MissionError("mission aborted: vehicle in FLIGHT_TERMINATION: "
                                       + " ".join(gs.statustexts_since(wall_start)))
