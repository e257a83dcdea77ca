"""The mission's side effects each cycle: DO_SET_HOME applied, the rally points handed to
guidance, the geofence checked and its breach acted on (the commander decides, as for every
failsafe).

One call per control cycle from the vehicle's loop (:func:`mission_cycle`), after guidance.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.fence_rally import FenceConfig, breaches
from autopilot.lib.geodesy import geodetic_to_ned

if TYPE_CHECKING:
    from autopilot.guidance import GuidanceStatus
    from autopilot.vehicle.loop import Vehicle


def apply_home(v: Vehicle, lat: float, lon: float, alt: float) -> None:
    """The mission's DO_SET_HOME, applied: the mission's home (seq 0 of a download) moves and
    guidance returns there; the navigation origin (the NED frame, ``vehicle.home``) stays, as
    ArduPilot's EKF origin stays when its home moves. (Where the vehicle learns and sets home
    itself, this is its one call to make instead, and guidance is told the home it then has.)"""
    v.missions.set_home(lat, lon, alt)
    v.guidance.set_home_ned(geodetic_to_ned(lat, lon, alt, *v.home))
    v.statustext(f"home set to {lat:.7f}, {lon:.7f}, {alt:.1f} m", mavlink.MAV_SEVERITY_INFO)


def mission_cycle(vehicle: Vehicle, status: GuidanceStatus, pos_ned_m) -> None:
    """This cycle's DO_SET_HOME, rally points and geofence."""
    v = vehicle
    if status.set_home is not None:
        apply_home(v, *status.set_home)
    if v.guidance.rally is not v.missions.rally_ned:
        v.guidance.set_rally(v.missions.rally_ned)  # kept as given: compared by identity
    cfg = v._fence_config  # the FENCE_ parameters, read again when one changes (Vehicle)
    if cfg is None:
        cfg = v._fence_config = FenceConfig.from_params(v.store)
    d = v.commander.fence_breach(breaches(pos_ned_m, cfg, v.missions.fence), cfg.action)
    if d.nav is not None:
        v._navigate(d.nav)
    v.tell(d)
