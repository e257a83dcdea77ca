"""The autopilot process: the flight core, guidance and mission behind MAVLink links.

The thin I/O wrapper around the pure cores (FlightCore, Guidance, Commander, MissionServer,
ParamProtocol): it owns the sockets, the clocks, the files; the cores get data and return data.
Start reading at :mod:`autopilot.vehicle.loop` (the Vehicle, its loop and its cycle); the
parts, one concern each:

=========================  =====================================================================
``loop``                   Vehicle: building the cores, the select loop, the cycle, housekeeping
``plant``                  the plant link: lockstep and real time, restarts, impossible times
``links``                  GcsLink, parse_url; sending to every GCS, STATUSTEXT
``commands``               routing, PARAM_/MISSION_/COMMAND_*/TIMESYNC/SET_MODE, the commands
``telemetry``              HEARTBEAT, AUTOPILOT_VERSION, the streams and their intervals
``actions``                the commander's decisions carried out with guidance and the mission
``commander``              pure: arming and pre-arm checks, modes, land detector, failsafes
``state``                  what the vehicle holds, declared once
=========================  =====================================================================

Links:

- GCS/API endpoints, pymavlink-style URLs: ``udpout:HOST:PORT`` (we send to a ground station
  listening there, the default 127.0.0.1:14550 and :14540, and answer from the same socket) or
  ``udpin:HOST:PORT`` (we listen; we answer the last sender). Several at once.
- The plant at HOST:PORT (default 127.0.0.1:4560): we are its peer.

Routing, as a MAVLink router does: what a GCS addresses to the plant's component (or to every
component) goes to the plant, unchanged; everything the plant sends but its measurements goes
to every GCS link.

Clock. Lockstep: the plant is the clock; each measurement at t runs one cycle, whose command
holds until t + 1/CTRL_RATE_HZ (HIL_ACTUATOR_CONTROLS.time_usec, lockstep flag). A lost reply is
recovered by re-sending the same command. Real time: the loop runs at CTRL_RATE_HZ against the
monotonic clock, uses the latest measurement and counts deadline overruns.
Telemetry rates are in simulation time; link liveness (heartbeats, failsafe timeouts) in wall time.

Modes: HEARTBEAT claims MAV_AUTOPILOT_ARDUPILOTMEGA with ArduCopter's mode number in
custom_mode (autopilot.lib.mavlink.modes); DO_SET_MODE takes those numbers and PX4's layout
(param2 = main mode, param3 = sub mode, as MAVSDK sends it to a non-ArduPilot autopilot,
recognised by a non-zero param3 with main mode AUTO). The standard modes microservice is in
autopilot.vehicle.standard_modes.

Interoperability with MAVSDK, as PX4 behaves (ArduPilot-style clients are unaffected):
a mission without a takeoff item started on the ground climbs to its first waypoint's altitude
first; PX4-style missions (no home at seq 0) keep their own numbering on the wire
(:mod:`autopilot.mission_protocol`); SYS_STATUS carries MAV_SYS_STATUS_PREARM_CHECK (healthy
when arming is allowed, as ArduPilot reports it; MAVSDK's health.is_armable reads it); command
parameters a command does not use may be NaN (MAVSDK sends them so) and are ignored.
"""

from autopilot.vehicle.commander import Commander, CommanderConfig, Decision, NavAction, Notice
from autopilot.vehicle.links import COMPID, GcsLink, parse_url
from autopilot.vehicle.loop import HOME_DEFAULT, Vehicle
from autopilot.vehicle.plant import (
    IN_AIR_RESTART_ALT_M,
    IN_AIR_RESTART_MIN_US,
    LOCKSTEP_RESEND_S,
    MAX_PLANT_JUMP_US,
    MAX_PLANT_TIME_US,
)

__all__ = [
    "COMPID", "HOME_DEFAULT", "IN_AIR_RESTART_ALT_M", "IN_AIR_RESTART_MIN_US",
    "LOCKSTEP_RESEND_S", "MAX_PLANT_JUMP_US", "MAX_PLANT_TIME_US", "Commander",
    "CommanderConfig", "Decision", "GcsLink", "NavAction", "Notice", "Vehicle", "parse_url",
]
