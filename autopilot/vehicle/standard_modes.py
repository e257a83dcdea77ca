"""The standard modes microservice (MAVLink's RFC 0016): AVAILABLE_MODES, CURRENT_MODE,
AVAILABLE_MODES_MONITOR and MAV_CMD_DO_SET_STANDARD_MODE, so a ground station that knows
nothing of this autopilot can list, name and switch its modes.

A pure table (:data:`MODES`: the vehicle's modes, each with its MAV_STANDARD_MODE, the
HEARTBEAT custom_mode it is reported with, and its properties) and thin handlers that send
what the table says.

- AVAILABLE_MODES is asked for with MAV_CMD_REQUEST_MESSAGE (param1 435): param2 = 0 sends
  every mode, 1..N the mode with that index (QGroundControl's StandardModes.cc asks index 1,
  then each next one until mode_index == number_modes); any other index is refused (DENIED) and
  nothing is sent. ``mode_name`` is the vehicle's own name (AUTO.LOITER ...), ``custom_mode``
  what HEARTBEAT says in that mode (ArduCopter's number, autopilot.lib.mavlink.modes).
- MAV_CMD_DO_SET_STANDARD_MODE (param1 a MAV_STANDARD_MODE): a standard mode the vehicle does
  not have is MAV_RESULT_FAILED, the mode unchanged (the spec; PX4's commander answers the same);
  one it has but cannot enter now (RTL on the ground) TEMPORARILY_REJECTED, as PX4.
- CURRENT_MODE: the standard mode, the custom mode, and the custom mode last asked for.
- AVAILABLE_MODES_MONITOR: the set of modes never changes, so its sequence number is constant.

AUTO.TAKEOFF (a takeoff by MAV_CMD_NAV_TAKEOFF) has no entry of its own: it is reported as
GUIDED (custom mode 4), as ArduCopter's guided takeoff, and two entries may not share a custom
mode (QGC keys the modes by it); MAV_STANDARD_MODE_TAKEOFF is therefore FAILED, and a takeoff is
MAV_CMD_NAV_TAKEOFF, as QGC sends it to an ArduPilot vehicle.

pymavlink 2.4.50 defines AVAILABLE_MODES, CURRENT_MODE and AVAILABLE_MODES_MONITOR in its
``development`` dialect (which includes common), not in common.xml or ``ardupilotmega`` (only
MAV_STANDARD_MODE and MAV_CMD_DO_SET_STANDARD_MODE are in common there); the messages are built
from that dialect and packed like any other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20 import development as dev

from autopilot.lib.mavlink import modes

AVAILABLE_MODES_ID = dev.MAVLINK_MSG_ID_AVAILABLE_MODES  # 435
CURRENT_MODE_ID = dev.MAVLINK_MSG_ID_CURRENT_MODE  # 436
AVAILABLE_MODES_MONITOR_ID = dev.MAVLINK_MSG_ID_AVAILABLE_MODES_MONITOR  # 437
MONITOR_SEQ = 0  # the set of available modes: fixed for the life of the process


@dataclass(frozen=True)
class StandardMode:
    name: str  # the vehicle's mode (autopilot.lib.mavlink.modes.VEHICLE_MODES)
    standard_mode: int  # MAV_STANDARD_MODE (0: a custom mode only)
    properties: int = 0  # MAV_MODE_PROPERTY flags

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode in this mode."""
        return modes.custom_mode(self.name)


S = mavlink
MODES: tuple[StandardMode, ...] = (  # index 1..N in this order
    StandardMode("AUTO.LOITER", S.MAV_STANDARD_MODE_NON_STANDARD),  # hold, on its own
    StandardMode("POSCTL", S.MAV_STANDARD_MODE_POSITION_HOLD),  # PX4's POSCTL is POSITION_HOLD
    StandardMode("GUIDED", S.MAV_STANDARD_MODE_NON_STANDARD),
    StandardMode("AUTO.MISSION", S.MAV_STANDARD_MODE_MISSION),
    StandardMode("AUTO.RTL", S.MAV_STANDARD_MODE_SAFE_RECOVERY),  # the spec: "RTL"
    StandardMode("AUTO.LAND", S.MAV_STANDARD_MODE_LAND),
)


def by_index(index: int) -> StandardMode | None:
    """The mode with AVAILABLE_MODES.mode_index ``index`` (1-based), or None."""
    return MODES[index - 1] if 1 <= index <= len(MODES) else None


def by_standard(standard_mode: float) -> StandardMode | None:
    """The vehicle's mode for a MAV_STANDARD_MODE number (DO_SET_STANDARD_MODE param1), or
    None if it has none (NON_STANDARD, unknown, not a whole number)."""
    if not math.isfinite(standard_mode) or standard_mode != int(standard_mode) or \
            int(standard_mode) == S.MAV_STANDARD_MODE_NON_STANDARD:
        return None
    for m in MODES:
        if m.standard_mode == int(standard_mode):
            return m
    return None


def of_mode(name: str) -> StandardMode:
    """The entry a vehicle mode is reported as (AUTO.TAKEOFF: GUIDED's, the same custom mode)."""
    cm = modes.custom_mode(name)
    return next(m for m in MODES if m.custom_mode == cm)


def available_modes(index: int) -> dev.MAVLink_available_modes_message:
    m = MODES[index - 1]
    return dev.MAVLink_available_modes_message(len(MODES), index, m.standard_mode,
                                               m.custom_mode, m.properties, m.name.encode())


def current_mode(name: str, intended: str | None) -> dev.MAVLink_current_mode_message:
    m = of_mode(name)
    want = modes.custom_mode(intended) if intended is not None else m.custom_mode
    return dev.MAVLink_current_mode_message(m.standard_mode, m.custom_mode, want)


def monitor() -> dev.MAVLink_available_modes_monitor_message:
    return dev.MAVLink_available_modes_monitor_message(MONITOR_SEQ)


# -- the handlers (the vehicle: autopilot.vehicle.Vehicle) ------------------------------------

def send_available(vehicle: Any, param2: float, link: Any, addr: Any) -> tuple[bool, str]:
    """REQUEST_MESSAGE(AVAILABLE_MODES, param2): every mode (0, or NaN as MAVSDK leaves an
    unused parameter), one (1..N); a refusal, nothing sent, for any other index."""
    index = 0 if not math.isfinite(param2) else param2
    if index != int(index) or not 0 <= index <= len(MODES):
        return False, f"no mode index {param2:g} (1..{len(MODES)}, 0 for all)"
    for i in range(1, len(MODES) + 1) if index == 0 else (int(index),):
        link.link.send(available_modes(i), addr)
    return True, ""


def note_intended(vehicle: Any, name: str | None) -> None:
    """A mode was asked for (CURRENT_MODE.intended_custom_mode), entered or not."""
    if name is not None:
        vehicle._intended_mode = name


def set_standard_mode(vehicle: Any, param1: float) -> tuple[int, str]:
    """MAV_CMD_DO_SET_STANDARD_MODE: (MAV_RESULT, the reason of a refusal)."""
    m = by_standard(param1)
    if m is None:
        return S.MAV_RESULT_FAILED, f"standard mode {param1:g} not available"
    note_intended(vehicle, m.name)
    ok, why = vehicle.set_mode(m.name)
    return (S.MAV_RESULT_ACCEPTED, "") if ok else (S.MAV_RESULT_TEMPORARILY_REJECTED, why)
