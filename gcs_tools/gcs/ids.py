"""Who is who on the link: our ids, the vehicle's components, the default URL."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.mavlink import plant_link

GCS_SYSID = 255
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
PLANT_COMPID = plant_link.PLANT_COMPID  # 25, reached through the autopilot's routing
DEFAULT_URL = "udpin:0.0.0.0:14550"
