"""The mission's side effects each cycle: DO_SET_HOME applied, the rally points handed to
guidance, the geofence checked and its breach acted on (the commander decides, as for every
failsafe).

One call per control cycle from the vehicle's loop (:func:`mission_cycle`), after guidance.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.fence_rally import FenceConfig, breaches

if TYPE_CHECKING:
    from autopilot.guidance import GuidanceStatus
    from autopilot.vehicle.loop import Vehicle


def mission_cycle(vehicle: Vehicle, status: GuidanceStatus, pos_ned_m) -> None:
    """This cycle's DO_SET_HOME, rally points and geofence."""
    v = vehicle
    if status.set_home is not None:
        lat, lon, alt = status.set_home
        # the mission's home (seq 0 of a download, RTL's target in guidance) moves; the
        # navigation origin (NED positions) stays, as ArduPilot's EKF origin does
        v.missions.set_home(lat, lon, alt)
        v.statustext(f"home set to {lat:.7f}, {lon:.7f}, {alt:.1f} m",
                     mavlink.MAV_SEVERITY_INFO)
    if v.guidance.rally is not v.missions.rally_ned:
        v.guidance.set_rally(v.missions.rally_ned)  # kept as given: compared by identity
    cfg = FenceConfig.from_params(v.store)
    d = v.commander.fence_breach(breaches(pos_ned_m, cfg, v.missions.fence), cfg.action)
    if d.nav is not None:
        v._navigate(d.nav)
    v.tell(d)
