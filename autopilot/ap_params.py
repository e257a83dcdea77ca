"""The autopilot's parameter table: MDL_, EST_, MPC_, CTRL_, WPNAV_, FS_, FENCE_, MAV_.

Declared once here (type, units, range, default, description); the vehicle applies changes live
(MPC_ and EST_ take effect in flight without a restart) except where ``reboot_required``.
"""

from __future__ import annotations

from autopilot import fence_rally
from autopilot.core_config import CORE_THETA_NOISE
from autopilot.estimation import DEFAULT_THETA_NOISE
from autopilot.lib import model
from autopilot.lib.params import ParamDef, ParamTable
from autopilot.mpc import DEFAULT_DISTURBANCE_GAIN, DEFAULT_Q, DEFAULT_R

CTRL_TYPES = {0: "fta-mpc", 1: "mpc", 2: "baseline", 3: "hinf"}
THETA_KEYS = {"Xu": "XU", "Zcol": "ZCOL", "Ncol": "NCOL", "Ac": "AC", "Alon": "ALON"}
MDL_RANGES = {"Xu": (-10.0, 10.0), "Zcol": (-200.0, 0.0), "Ncol": (-20.0, 20.0),
              "Ac": (-20.0, 20.0), "Alon": (-2.0, 2.0)}
MDL_UNITS = {"Xu": "1/s", "Zcol": "ft/s/s", "Ncol": "rad/s/s", "Ac": "", "Alon": "rad"}


def _defs() -> list[ParamDef]:
    hover = model.load("hover")
    d: list[ParamDef] = []
    for name, key in THETA_KEYS.items():
        lo, hi = MDL_RANGES[name]
        d.append(ParamDef(f"MDL_{key}", "float", getattr(hover, name), lo, hi, MDL_UNITS[name],
                          f"nominal {name} of the autopilot's model (its prior belief)",
                          reboot_required=True))
    for name, key in THETA_KEYS.items():
        d.append(ParamDef(f"EST_{key}_EN", "int", 1, 0, 1, "",
                          f"estimate {name} in the joint EKF", choices={0: "off", 1: "on"},
                          reboot_required=True))
        q = CORE_THETA_NOISE.get(name, DEFAULT_THETA_NOISE[name])
        d.append(ParamDef(f"EST_{key}_Q", "float", q, 0.0, 100.0, "",
                          f"random-walk noise (spectral density) of {name}: its tuning knob"))
    d += [
        ParamDef("EST_PROBE_EN", "int", 1, 0, 1, "",
                 "persistent excitation: probing signal while a fault is suspected or a "
                 "parameter uncertain", choices={0: "off", 1: "on"}),
        ParamDef("EST_PROBE_AMP", "float", 0.05, 0.0, 0.2, "",
                 "probing amplitude per input (normalised)"),
        ParamDef("EST_FLT_K", "float", 3.0, 0.5, 20.0, "sigma",
                 "fault monitor: deviation from nominal, in standard deviations"),
        ParamDef("EST_FLT_T", "float", 0.5, 0.0, 30.0, "s",
                 "fault monitor: how long the deviation must last"),
        ParamDef("EST_INFLATE", "float", 50.0, 1.0, 1e4, "",
                 "factor on a parameter's variance when its fault is raised"),
        ParamDef("EST_WIND_EN", "int", 1, 0, 1, "",
                 "estimate the NED wind in the joint EKF (the aerodynamics act on the "
                 "air-relative velocity); 0 = no wind states, as the dissertation's filter "
                 "(a wind is then read as changed derivatives)", choices={0: "off", 1: "on"},
                 reboot_required=True),
        ParamDef("EST_APPLIED", "int", 1, 0, 1, "",
                 "real time: the filter predicts with the inputs the plant reports it held "
                 "(a late or lost command included); 0 = assume each command applied at "
                 "once", choices={0: "assume", 1: "as reported"}),
    ]
    d += [
        ParamDef("MPC_HP", "int", 25, 5, 200, "steps", "prediction horizon"),
        ParamDef("MPC_MAX_ITER", "int", 400, 10, 10000, "", "OSQP iteration cap per solve"),
        ParamDef("MPC_TLIM_MS", "float", 0.0, 0.0, 1000.0, "ms",
                 "OSQP wall-clock time cap per solve; 0 = none (lockstep runs stay "
                 "reproducible)"),
        ParamDef("MPC_DIST_GAIN_XY", "float", DEFAULT_DISTURBANCE_GAIN, 0.0, 1.0, "",
                 "gain per cycle of the offset-free disturbance estimate on the horizontal "
                 "velocities; lower = smoother cyclics (less of the velocity noise) but a "
                 "slower answer to a model error"),
    ]
    for out, w in zip(("U", "V", "W", "R"), DEFAULT_Q, strict=True):
        d.append(ParamDef(f"MPC_Q_{out}", "float", float(w), 0.0, 1e6, "",
                          f"output weight on {out.lower()} tracking error"))
    for inp, w in zip(("LAT", "LON", "PED", "COL"), DEFAULT_R, strict=True):
        d.append(ParamDef(f"MPC_R_{inp}", "float", float(w), 1e-6, 1e6, "",
                          f"move weight on d_{inp.lower()} changes"))
    d += [
        ParamDef("CTRL_RATE_HZ", "int", 50, 10, 400, "Hz", "control rate",
                 reboot_required=True),
        ParamDef("CTRL_TYPE", "int", 0, 0, 3, "",
                 "controller: 0 fta-mpc, 1 mpc, 2 baseline, 3 hinf",
                 choices=CTRL_TYPES),
        ParamDef("WPNAV_SPEED", "float", 2.0, 0.1, 10.0, "m/s", "horizontal cruise speed"),
        ParamDef("WPNAV_SPEED_UP", "float", 1.0, 0.1, 5.0, "m/s", "climb speed"),
        ParamDef("WPNAV_SPEED_DN", "float", 1.0, 0.1, 5.0, "m/s", "descent speed"),
        ParamDef("WPNAV_RADIUS", "float", 1.0, 0.1, 50.0, "m", "waypoint acceptance radius"),
        ParamDef("WPNAV_ACCEL", "float", 0.5, 0.05, 5.0, "m/s/s",
                 "horizontal acceleration before stops"),
        ParamDef("WPNAV_JERK", "float", 2.0, 0.0, 20.0, "m/s/s/s",
                 "jerk limit of the velocity command (ArduPilot's S-curves, PX4's "
                 "MPC_JERK_AUTO); 0 = only its acceleration limited"),
        ParamDef("WPNAV_ACCEL_C", "float", 1.0, 0.0, 5.0, "m/s/s",
                 "acceleration through a blended corner: its speed is at most "
                 "sqrt(WPNAV_ACCEL_C x the arc's radius); 0 = no limit"),
        ParamDef("WPNAV_LAND_SPD", "float", 0.5, 0.1, 3.0, "m/s", "landing speed"),
        ParamDef("WPNAV_RTL_ALT", "float", 10.0, 2.0, 200.0, "m",
                 "minimum height for return to launch"),
        ParamDef("FS_GCS_ENABLE", "int", 1, 0, 1, "",
                 "GCS-link failsafe: hold, then return and land", choices={0: "off", 1: "on"}),
        ParamDef("FS_GCS_TIMEOUT", "float", 5.0, 1.0, 120.0, "s",
                 "GCS heartbeat silence (wall clock) before the failsafe"),
        ParamDef("FS_GCS_HOLD", "float", 10.0, 0.0, 300.0, "s",
                 "hold this long (simulation time) before returning"),
        ParamDef("FS_PLANT_TIMEOUT", "float", 2.0, 0.2, 60.0, "s",
                 "plant silence (wall clock) before reporting the plant link lost"),
        ParamDef("FS_EKF_NIS", "float", 60.0, 5.0, 1e6, "",
                 "estimator divergence: mean NIS above this ..."),
        ParamDef("FS_EKF_TIME", "float", 2.0, 0.1, 60.0, "s", "... for this long"),
        ParamDef("FENCE_ENABLE", "int", 0, 0, 1, "",
                 "geofence (ArduPilot's FENCE_): breaches trigger FENCE_ACTION while flying",
                 choices={0: "off", 1: "on"}),
        ParamDef("FENCE_TYPE", "int", 7, 0, 7, "",
                 "fences enforced, a bitmask: 1 FENCE_ALT_MAX, 2 FENCE_RADIUS round home, 4 "
                 "the uploaded zones (MAV_MISSION_TYPE_FENCE)"),
        ParamDef("FENCE_ACTION", "int", 1, 0, 5, "", "what a fence breach does",
                 choices=fence_rally.ACTION_NAMES),
        ParamDef("FENCE_ALT_MAX", "float", 100.0, 1.0, 1000.0, "m",
                 "fence: maximum height above home"),
        ParamDef("FENCE_RADIUS", "float", 300.0, 5.0, 10000.0, "m",
                 "fence: maximum distance from home"),
        ParamDef("MAV_SYS_ID", "int", 1, 1, 254, "", "MAVLink system id",
                 reboot_required=True),
        ParamDef("MAV_RATE_ATT", "float", 10.0, 0.0, 100.0, "Hz",
                 "ATTITUDE stream rate (simulation time); 0 = off"),
        ParamDef("MAV_RATE_POS", "float", 5.0, 0.0, 100.0, "Hz",
                 "LOCAL/GLOBAL_POSITION stream rate"),
        ParamDef("MAV_RATE_EST", "float", 2.0, 0.0, 50.0, "Hz",
                 "parameter-estimate (NAMED_VALUE_FLOAT) stream rate"),
        ParamDef("MAV_RATE_EXTRA", "float", 1.0, 0.0, 50.0, "Hz",
                 "SYS_STATUS, EXTENDED_SYS_STATE, MISSION_CURRENT, NAV_CONTROLLER_OUTPUT, "
                 "HOME_POSITION rate"),
        ParamDef("SYS_FAILURE_EN", "int", 1, 0, 1, "",
                 "MAV_CMD_INJECT_FAILURE (PX4's name; 1 here: the plant is simulated)",
                 choices={0: "refused", 1: "accepted"}),
    ]
    return d


TABLE = ParamTable(_defs())
