"""The ground station's Python API: a MAVLink client of the vehicle (autopilot and plant).

Shaped as MAVSDK shapes its clients (``drone.action``, ``drone.mission_raw``,
``drone.telemetry``, ``drone.param``, ``drone.failure``): one :class:`GroundStation` holds the
connection (sysid 255, compid 190, MAVLink 2, ardupilotmega dialect) and one namespace per
microservice::

    from gcs_tools.gcs import GroundStation

    with GroundStation.connect("udpin:0.0.0.0:14550") as gs:   # waits for a HEARTBEAT
        gs.mission.upload_file("gcs_tools/missions/double_circle.plan")
        gs.action.arm()
        gs.mission.start()
        gs.faults.inject("xu", 3.0, at_s=gs.telemetry.vehicle_time_s() + 5)
        gs.mission.wait_complete(timeout_s=900)
        print(gs.telemetry.status_line())

==================  =========================================================================
module              what
==================  =========================================================================
``core``            :class:`GroundStation`: the link, the I/O thread, HEARTBEATs (1 Hz),
                    waiting for messages (``wait_vehicle``, ``wait_message``, ``subscribe``,
                    ``last``), COMMAND_LONG with retries (``command_long``, ``command``),
                    signing
``action``          ``gs.action``: arm, disarm, takeoff, land, return_to_launch, set_mode
                    (PX4-style custom modes as MAVSDK sends them), set_current_speed
``mission``         ``gs.mission``: upload, download, clear, set_current, start, upload_file,
                    download_file (.waypoints / .plan), wait_complete
``param``           ``gs.param``: get, set (a refusal raises with the vehicle's STATUSTEXT
                    reason), get_all (by index, missing indices re-requested, like MAVProxy),
                    save / load (.parm), show (descriptions from the parameter tables)
``telemetry``       ``gs.telemetry``: armed, flight_mode, vehicle_time_s, estimates_text,
                    status_line, record (a .tlog)
``faults``          ``gs.faults``: inject, clear (the plant's FLT_ parameters); the table
                    :data:`FAULTS` and :func:`fault_params`
``errors``          GcsError, LinkTimeout, ParamRefused, CommandFailed, MissionError
``ids``             our ids and the vehicle's components (autopilot 1, plant 25)
==================  =========================================================================

Clocks: every wait uses ``time.monotonic``; nothing sleeps waiting for an event. Long waits
(``gs.mission.wait_complete``) measure their timeout in the vehicle's time, so a lockstep
flight that runs faster or slower than real time is timed by simulation seconds.
"""

from gcs_tools.gcs.action import FORCE_DISARM_MAGIC, Action
from gcs_tools.gcs.core import HEARTBEAT_PERIOD_S, GroundStation
from gcs_tools.gcs.errors import (
    CommandFailed,
    GcsError,
    LinkTimeout,
    MissionError,
    ParamRefused,
    enum_name,
)
from gcs_tools.gcs.faults import (
    FAULTS,
    Faults,
    FaultSpec,
    fault_clear_params,
    fault_params,
    fault_spec,
)
from gcs_tools.gcs.ids import AUTOPILOT_COMPID, DEFAULT_URL, GCS_COMPID, GCS_SYSID, PLANT_COMPID
from gcs_tools.gcs.mission import MISSION_RETRIES, MISSION_TIMEOUT_S, Mission
from gcs_tools.gcs.param import (
    PARAM_RETRIES,
    Param,
    default_component,
    find_param_def,
    param_tables,
    read_parm,
)
from gcs_tools.gcs.telemetry import Recording, Telemetry

__all__ = [
    "AUTOPILOT_COMPID", "DEFAULT_URL", "FAULTS", "FORCE_DISARM_MAGIC", "GCS_COMPID", "GCS_SYSID",
    "HEARTBEAT_PERIOD_S", "MISSION_RETRIES", "MISSION_TIMEOUT_S", "PARAM_RETRIES",
    "PLANT_COMPID", "Action", "CommandFailed", "FaultSpec", "Faults", "GcsError",
    "GroundStation", "LinkTimeout", "Mission", "MissionError", "Param", "ParamRefused",
    "Recording", "Telemetry", "default_component", "enum_name", "fault_clear_params",
    "fault_params", "fault_spec", "find_param_def", "param_tables", "read_parm",
]
