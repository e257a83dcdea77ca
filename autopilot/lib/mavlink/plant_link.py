"""The plant link's contract: who the simulator is on the wire and what the flags mean.

Autopilot -> plant: HIL_ACTUATOR_CONTROLS (controls[0..3] = d_lat, d_lon, d_ped, d_col in
[-1, 1]; mode has MAV_MODE_FLAG_SAFETY_ARMED when armed; flags :data:`LOCKSTEP_FLAG` in lockstep,
time_usec then the time to hold the inputs until). Plant -> autopilot: HIL_STATE_QUATERNION (the
noisy navigation solution) stamped with simulation time, and in real time HIL_ACTUATOR_CONTROLS
back with :data:`APPLIED_FLAG`: the inputs it actually held until time_usec. Both sides import
these numbers from here, so neither needs the other's code.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

PLANT_SYSID = 1
PLANT_COMPID = mavlink.MAV_COMP_ID_USER1  # 25: the simulator's component
DEFAULT_PORT = 4560  # the PX4 simulator convention
MAX_LOCKSTEP_STEP_US = 1_000_000  # one lockstep request integrates at most this far
LOCKSTEP_FLAG = 1  # autopilot -> plant: hold these inputs until time_usec, then answer
APPLIED_FLAG = 2  # plant -> autopilot, real time: the inputs held until time_usec
