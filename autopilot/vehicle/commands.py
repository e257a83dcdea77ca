"""The GCS's messages: routing, the microservices, and the command handlers.

Routing, as a MAVLink router does: what a GCS addresses to the plant's component (or to every
component) goes to the plant, unchanged; what is addressed to us goes to the parameter protocol
(PARAM_*), the mission server (MISSION_*), the command handlers (COMMAND_LONG, COMMAND_INT),
TIMESYNC and SET_MODE. A GCS HEARTBEAT feeds the GCS-loss failsafe (autopilot.vehicle.commander).

Commands are acknowledged, every one (COMMAND_ACK; a refusal's reason also as a STATUSTEXT).
Only the parameters a command uses must be numbers: MAVSDK sends the others as NaN (PX4 ignores
them), so one NaN must not spoil a REQUEST_MESSAGE or a DO_SET_MODE. DO_SET_MODE takes PX4's
encoding and ArduCopter's mode numbers (autopilot.lib.mavlink.modes); MISSION_START loads the
uploaded mission and starts it when armed (on the ground, a mission without a takeoff item climbs
to its first waypoint's altitude first, as PX4); ARM_DISARM with param2 = 21196 forces.
"""

from __future__ import annotations

import functools
import math
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.mavlink import modes
from autopilot.lib.mavlink.plant_link import PLANT_COMPID
from autopilot.lib.mavlink.udp import Address
from autopilot.vehicle import standard_modes
from autopilot.vehicle.commander import FORCE_MAGIC
from autopilot.vehicle.links import COMPID, GcsLink
from autopilot.vehicle.state import VehicleState


class CommandsMixin(VehicleState):
    def _from_gcs(self, msg, g: GcsLink, addr: Address) -> None:
        g.link.last_peer = addr
        t = msg.get_type()
        tsys = getattr(msg, "target_system", None)
        tcomp = getattr(msg, "target_component", None)
        if t == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS:
                g.last_heartbeat = time.monotonic()
            return
        # route to the plant what is addressed to it (or to every component)
        if tsys in (0, self.sysid) and tcomp in (0, PLANT_COMPID) and t != "HEARTBEAT":
            self.plant.send_raw(msg.get_msgbuf(), self.plant_addr)
            if tcomp == PLANT_COMPID:
                return
        if tsys not in (None, 0, self.sysid) or tcomp not in (None, 0, COMPID):
            return
        if t.startswith("PARAM_"):
            replies = self.params.handle(msg)
            if len(replies) > 1:  # a list (a hundred values): real time, spread over cycles
                self._gcs_later([(functools.partial(g.link.send, r, addr), "PARAM_VALUE")
                                 for r in replies])
            else:
                for reply in replies:
                    g.link.send(reply, addr)
        elif t.startswith("MISSION_"):
            for reply, _ in self.missions.handle(msg, id(g), self._now_s()):
                g.link.send(reply, addr)
        elif t in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(msg, g, addr)
        elif t == "TIMESYNC" and msg.tc1 == 0:
            now_ns = (self.t_us or 0) * 1000
            g.link.send(self.mav.timesync_encode(now_ns, msg.ts1), addr)
        elif t == "SET_MODE":
            name = modes.vehicle_mode(msg.custom_mode)
            standard_modes.note_intended(self, name)
            if name is not None:
                ok, why = self.set_mode(name)
                if not ok:
                    self.statustext(why, mavlink.MAV_SEVERITY_WARNING)

    def _command(self, msg, link: GcsLink, addr: Address) -> None:
        is_int = msg.get_type() == "COMMAND_INT"
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        p5, p6, p7 = (msg.x, msg.y, msg.z) if is_int else (msg.param5, msg.param6, msg.param7)
        cmd = msg.command
        R = mavlink
        result: int | None = R.MAV_RESULT_UNSUPPORTED
        why = ""
        # Only the parameters a command uses must be numbers: MAVSDK sends the others as NaN
        # (PX4 ignores them), so one NaN must not spoil a REQUEST_MESSAGE or a DO_SET_MODE.
        finite0 = math.isfinite(p[0])
        finite = finite0 and math.isfinite(p[1])
        try:
            if cmd == R.MAV_CMD_COMPONENT_ARM_DISARM:
                if p[0] not in (0.0, 1.0):
                    result, why = R.MAV_RESULT_DENIED, f"arm: param1 {p[0]} not 0 or 1"
                else:
                    ok, why = self.arm(p[0] == 1.0, force=p[1] == FORCE_MAGIC)
                    result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_NAV_TAKEOFF:
                if not math.isfinite(p7):
                    result, why = R.MAV_RESULT_DENIED, "takeoff: altitude not finite"
                else:
                    ok, why = self.takeoff(float(p7))
                    result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_MISSION_START:
                ok, why = self.start_mission()
                result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_DO_SET_MODE:
                name = modes.vehicle_mode(int(p[1]), p[2]) if finite else None
                standard_modes.note_intended(self, name)
                if not (int(p[0]) & R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) or name is None:
                    result, why = R.MAV_RESULT_DENIED, f"mode {p[0]:g}/{p[1]:g} not supported"
                else:
                    ok, why = self.set_mode(name)
                    result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_DO_SET_STANDARD_MODE:
                result, why = standard_modes.set_standard_mode(self, p[0])
            elif cmd == R.MAV_CMD_NAV_LAND:
                ok, why = self.set_mode("AUTO.LAND")
                result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                ok, why = self.set_mode("AUTO.RTL")
                result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_DO_SET_MISSION_CURRENT:
                ok = finite0 and self.missions.set_current(self.missions.from_wire(int(p[0])))
                why = "" if ok else f"no mission item {p[0]:g}"
                result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_DO_CHANGE_SPEED:
                kinds = {0: "horizontal", 1: "horizontal", 2: "climb", 3: "descent"}
                ok = finite and int(p[0]) in kinds and p[1] > 0 and \
                    self.guidance.set_speed(float(p[1]), kinds[int(p[0])])
                why = "" if ok else f"speed {p[1]:g} refused"
                result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_SET_MESSAGE_INTERVAL:
                ok, why = self._set_interval(int(p[0]) if finite0 else -1, p[1])
                result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_REQUEST_MESSAGE:
                ok, why = self._request_message(int(p[0]) if finite0 else -1, link, addr, p[1])
                result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
            elif cmd == R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                link.link.send(self.autopilot_version(), addr)
                result = R.MAV_RESULT_ACCEPTED
            elif cmd == R.MAV_CMD_INJECT_FAILURE:  # answered once the plant has (None: later)
                result, why = self._inject_failure(p, msg, link, addr)
            elif cmd == R.MAV_CMD_DO_SET_HOME:
                result, why = self._do_set_home(p, p5, p6, p7, is_int)
        except (ValueError, OverflowError) as e:  # a malformed command never takes us down
            result, why = R.MAV_RESULT_DENIED, str(e)
        if result is None:
            return
        link.link.send(self.mav.command_ack_encode(cmd, result, 0, 0, msg.get_srcSystem(),
                                                   msg.get_srcComponent()), addr)
        if why and result != R.MAV_RESULT_ACCEPTED:
            self.statustext(why, mavlink.MAV_SEVERITY_WARNING)

    def _request_message(self, msg_id: int, link: GcsLink, addr: Address,
                         param2: float = 0.0) -> tuple[bool, str]:
        if msg_id == standard_modes.AVAILABLE_MODES_ID:
            return standard_modes.send_available(self, param2, link, addr)
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            link.link.send(self.autopilot_version(), addr)
            return True, ""
        if msg_id == mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN and self.meas is not None:
            link.link.send(self.gps_global_origin_msg(), addr)
            return True, ""
        stream = self.MSG_IDS.get(msg_id)
        if stream is None or self.meas is None:
            return False, f"message {msg_id} not available"
        self._send_stream(stream)
        return True, ""
