"""MAV_CMD_INJECT_FAILURE, as PX4 takes it: the vehicle accepts it and the plant applies it.

MAVSDK's failure plugin (and PX4-style test scripts) send MAV_CMD_INJECT_FAILURE to the
autopilot's component: param1 FAILURE_UNIT, param2 FAILURE_TYPE, param3 instance (0 = all).
The plant owns the truth and the faults, so the vehicle does not decide what a unit means: it
forwards the command to the plant's component, which maps it onto its FLT_ faults
(sitl.failure_inject, where the mapping table is) and answers. The vehicle's COMMAND_ACK to
the sender waits for the plant's (ACCEPTED only once the plant has the fault; UNSUPPORTED,
DENIED, FAILED as the plant says, with the plant's STATUSTEXT saying why); no answer from the
plant within PLANT_ACK_TIMEOUT_S of wall time is FAILED.

SYS_FAILURE_EN (PX4's parameter and name) gates it: 0 refuses every injection (DENIED, nothing
sent to the plant). Its default here is 1, not PX4's 0: the vehicle only ever flies a simulated
plant, whose FLT_ parameters inject faults without any gate; the parameter exists so that a
script written for PX4 (which sets it to 1 first) and MAVSDK (which reads it from a PX4) work
unchanged.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.mavlink.plant_link import PLANT_COMPID
from autopilot.lib.mavlink.udp import Address
from autopilot.vehicle.links import COMPID, GcsLink
from autopilot.vehicle.state import VehicleState

PLANT_ACK_TIMEOUT_S = 1.0  # wall time: the plant answers a command at once, lockstep or not
MAX_PENDING = 16


@dataclass
class PendingInjection:
    link: GcsLink
    addr: Address
    src_system: int
    src_component: int
    deadline: float  # time.monotonic()


class FailureInjectMixin(VehicleState):
    _pending_failures: list[PendingInjection]

    def _inject_failure(self, p: list[float], msg, link: GcsLink, addr: Address
                        ) -> tuple[int | None, str]:
        """The command from a GCS: (MAV_RESULT, why) now, or (None, '') when the answer waits
        for the plant's (the ACK then goes out from :meth:`_plant_command_ack`)."""
        if not self.store["SYS_FAILURE_EN"]:
            return mavlink.MAV_RESULT_DENIED, "failure injection disabled (SYS_FAILURE_EN = 0)"
        pending = self._pending_failures
        if len(pending) >= MAX_PENDING:
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "failure injection: busy"
        # param1..3 as sent (NaN or 1.5 included): the plant judges them, nothing is int()ed
        self.plant.send(self.mav.command_long_encode(
            self.sysid, PLANT_COMPID, mavlink.MAV_CMD_INJECT_FAILURE, 0,
            float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, 0.0, 0.0), self.plant_addr)
        pending.append(PendingInjection(link, addr, msg.get_srcSystem(), msg.get_srcComponent(),
                                        time.monotonic() + PLANT_ACK_TIMEOUT_S))
        return None, ""

    def _plant_command_ack(self, msg) -> bool:
        """A COMMAND_ACK from the plant: the answer to one of our forwarded injections (then
        relayed to its sender, and True), or something else (False: routed as usual)."""
        if (msg.command != mavlink.MAV_CMD_INJECT_FAILURE or not self._pending_failures
                or msg.target_system != self.sysid or msg.target_component != COMPID):
            return False
        p = self._pending_failures.pop(0)  # the plant answers in order
        self._ack_injection(p, int(msg.result))
        return True

    def _failure_timeouts(self, now: float) -> None:
        while self._pending_failures and self._pending_failures[0].deadline <= now:
            p = self._pending_failures.pop(0)
            self._ack_injection(p, mavlink.MAV_RESULT_FAILED)
            self.statustext("failure injection: the plant did not answer",
                            mavlink.MAV_SEVERITY_WARNING)

    def _ack_injection(self, p: PendingInjection, result: int) -> None:
        p.link.link.send(self.mav.command_ack_encode(mavlink.MAV_CMD_INJECT_FAILURE, result, 0,
                                                     0, p.src_system, p.src_component), p.addr)
