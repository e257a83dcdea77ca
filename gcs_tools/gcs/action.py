"""``gs.action``: arm, disarm, take off, land, return to launch, modes, speed (MAVSDK's Action).

Each is one COMMAND_LONG through :meth:`GroundStation.command` (retries, an increasing
confirmation; :class:`CommandFailed` with the vehicle's STATUSTEXT reason unless ACCEPTED).
Modes are named as the vehicle names them (AUTO.MISSION, AUTO.LOITER, GUIDED ...), or by
PX4's or ArduCopter's names ('mission', 'hold', 'AUTO', 'LOITER'), and sent as ArduPilot clients
send them to an ArduPilot vehicle: ArduCopter's mode number (autopilot.lib.mavlink.modes).
Starting the mission is ``gs.mission.start``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.mavlink import modes

if TYPE_CHECKING:
    from gcs_tools.gcs.core import GroundStation

FORCE_DISARM_MAGIC = 21196


class Action:
    """The vehicle's commands (``gs.action``)."""

    def __init__(self, gs: GroundStation) -> None:
        self._gs = gs

    def arm(self) -> None:
        self._gs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def disarm(self, force: bool = False) -> None:
        """Disarm; force=True also in the air (param2 = 21196, as ArduPilot and PX4 take it)."""
        self._gs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                         FORCE_DISARM_MAGIC if force else 0)

    def takeoff(self, alt_m: float) -> None:
        """MAV_CMD_NAV_TAKEOFF to alt_m above home (param7, ArduCopter's convention); yaw and
        position NaN = keep / here."""
        nan = math.nan
        self._gs.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, float(alt_m))

    def land(self) -> None:
        nan = math.nan
        self._gs.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan)

    def return_to_launch(self) -> None:
        self._gs.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    def set_mode(self, name: str) -> None:
        """MAV_CMD_DO_SET_MODE as MAVSDK and pymavlink send it to an ArduPilot vehicle:
        param1 base mode (CUSTOM_MODE_ENABLED, plus SAFETY_ARMED when armed), param2
        ArduCopter's mode number, param3 0 (AUTO.TAKEOFF, which has no number of its own:
        PX4's main and sub mode); ValueError, nothing sent, for a mode the vehicle does not
        fly."""
        custom, sub = modes.request_params(modes.resolve(name))
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self._gs.telemetry.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        self._gs.command(mavlink.MAV_CMD_DO_SET_MODE, base, custom, sub)

    def set_current_speed(self, mps: float) -> None:
        """MAV_CMD_DO_CHANGE_SPEED: ground speed (type 1), throttle unchanged (-1)."""
        self._gs.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, float(mps), -1)
