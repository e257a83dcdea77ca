"""Flight modes on the wire: the identity HEARTBEAT claims, its custom_mode, and DO_SET_MODE.

Identity. HEARTBEAT says MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_HELICOPTER, and custom_mode is
ArduCopter's mode number (:data:`ARDUCOPTER_NUMBER`): AUTO 3, GUIDED 4, LOITER 5, RTL 6, LAND 9,
POSHOLD 16. Every client decodes that: pymavlink's ``mode_string_v10`` (so MAVProxy and
DroneKit) reads custom_mode by MAV_TYPE unless the autopilot is PX4, and for a helicopter by
ArduCopter's table; MAVSDK uses its ArduPilot copter mapping for an ArduPilot helicopter (and
decodes anything not ArduPilot as PX4); QGroundControl picks its ArduCopter plugin. The reasons,
and what those clients then assume, are in the README (Identity).

The vehicle's own mode names (AUTO.MISSION, AUTO.LOITER, ... as its STATUSTEXTs and heli-gcs
name them) stay PX4-style; :data:`VEHICLE_MODES` lists them. AUTO.TAKEOFF (a takeoff by
MAV_CMD_NAV_TAKEOFF, and the hold after it) is reported as GUIDED, as ArduCopter reports a
guided takeoff.

A mode change may arrive as ArduCopter's number (MAVProxy, DroneKit, MAVSDK and QGC for an
ArduPilot vehicle) or in PX4's layout, main mode << 16 | AUTO sub-mode << 24, or main and sub
in DO_SET_MODE's param2 and param3 (MAVSDK for a non-ArduPilot autopilot, the project's ground
station before this identity): :func:`vehicle_mode` reads both. The ground station names what it
hears with :func:`decode` and asks for a mode with :func:`request_params`.
"""

from __future__ import annotations

import math

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

AUTOPILOT = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA  # what HEARTBEAT.autopilot claims
VEHICLE_TYPE = mavlink.MAV_TYPE_HELICOPTER

PX4_MAIN_MODES = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6,
                  "STABILIZED": 7}
PX4_AUTO_SUB_MODES = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}
PX4_POSCTL, PX4_AUTO = PX4_MAIN_MODES["POSCTL"], PX4_MAIN_MODES["AUTO"]

# Every PX4 mode by name -> (main_mode, sub_mode); AUTO.<SUB> and the bare sub-mode names both.
PX4_MODES: dict[str, tuple[int, int]] = {name: (main, 0) for name, main in PX4_MAIN_MODES.items()}
PX4_MODES.update({f"AUTO.{sub}": (PX4_AUTO, n) for sub, n in PX4_AUTO_SUB_MODES.items()})
PX4_MODES.update({sub: (PX4_AUTO, n) for sub, n in PX4_AUTO_SUB_MODES.items()})
ALIASES = {"HOLD": "LOITER", "RETURN": "RTL", "POSITION": "POSCTL", "ALTITUDE": "ALTCTL",
           "STABILIZE": "STABILIZED"}

# The modes this vehicle flies, by its own name -> PX4's (main, sub). GUIDED is ArduCopter's
# (holds where it is, takes off on NAV_TAKEOFF); PX4 has none, so it has no PX4 numbers.
VEHICLE_MODES: dict[str, tuple[int, int] | None] = {
    **{name: PX4_MODES[name]
       for name in ("AUTO.MISSION", "AUTO.LOITER", "AUTO.RTL", "AUTO.LAND", "AUTO.TAKEOFF",
                    "POSCTL")},
    "GUIDED": None,
}
# HEARTBEAT.custom_mode of each vehicle mode: ArduCopter's number (pymavlink's mode_mapping_acm)
ARDUCOPTER_NUMBER = {"AUTO.MISSION": 3, "GUIDED": 4, "AUTO.TAKEOFF": 4, "AUTO.LOITER": 5,
                     "AUTO.RTL": 6, "AUTO.LAND": 9, "POSCTL": 16}
# ArduCopter's numbers a client may send -> the vehicle's mode (BRAKE 17 stops and holds)
ARDUCOPTER_MODES = {3: "AUTO.MISSION", 4: "GUIDED", 5: "AUTO.LOITER", 6: "AUTO.RTL",
                    9: "AUTO.LAND", 16: "POSCTL", 17: "AUTO.LOITER"}


def custom_mode(name: str) -> int:
    """HEARTBEAT.custom_mode of the vehicle's mode ``name`` (ArduCopter's number)."""
    return ARDUCOPTER_NUMBER[name]


def arducopter_name(name: str) -> str:
    """The name ArduPilot clients show for the vehicle's mode ``name`` ('AUTO', 'GUIDED')."""
    return mavutil.mode_string_acm(custom_mode(name))


def numbers(name: str) -> tuple[int, int]:
    """(main_mode, sub_mode) of any PX4 mode name (case-insensitive, aliases such as HOLD and
    RETURN too); ValueError if unknown."""
    key = name.strip().upper()
    key = ALIASES.get(key, key)
    if key not in PX4_MODES:
        raise ValueError(f"unknown mode {name!r}; known: {', '.join(sorted(PX4_MODES))}")
    return PX4_MODES[key]


def encode(name: str) -> int:
    """PX4's custom_mode of a PX4 mode name: main_mode << 16 | sub_mode << 24."""
    main, sub = numbers(name)
    return main << 16 | sub << 24


def decode_px4(custom_mode: int) -> str:
    """The mode name of a PX4-style custom_mode ('AUTO.MISSION', 'POSCTL'); 'MODE(n)' else."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    for name, m in PX4_MAIN_MODES.items():
        if m == main:
            if main != PX4_AUTO:
                return name
            for sname, s in PX4_AUTO_SUB_MODES.items():
                if s == sub:
                    return f"AUTO.{sname}"
            return "AUTO"
    return f"MODE({custom_mode})"


def decode(custom_mode: int, autopilot: int | None = None) -> str:
    """The vehicle's name of a HEARTBEAT's mode: ArduCopter's number for an ArduPilot
    autopilot ('AUTO.MISSION' for 3, 'GUIDED' for 4; an ArduCopter mode the vehicle does not
    fly by ArduCopter's name, 'Mode(n)' if none), PX4's layout for any other (or None)."""
    if autopilot != mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return decode_px4(custom_mode)
    name = ARDUCOPTER_MODES.get(custom_mode)
    if name is not None and ARDUCOPTER_NUMBER[name] == custom_mode:
        return name
    return mavutil.mode_string_acm(custom_mode)


def resolve(name: str) -> str:
    """The vehicle's mode for a name a user types: the vehicle's own ('AUTO.LOITER'), PX4's
    and its aliases ('mission', 'hold', 'posctl'), or ArduCopter's ('AUTO', 'LOITER',
    'GUIDED', 'POSHOLD'); ValueError naming the known ones if it is none of them."""
    key = name.strip().upper()
    if key in VEHICLE_MODES:
        return key
    acm = mavutil.mode_mapping_byname(VEHICLE_TYPE)
    if key in acm and acm[key] in ARDUCOPTER_MODES:
        return ARDUCOPTER_MODES[acm[key]]
    try:
        main, sub = numbers(key)
    except ValueError:
        pass
    else:
        for vname, px4 in VEHICLE_MODES.items():
            if px4 == (main, sub):
                return vname
    known = sorted(VEHICLE_MODES) + sorted(arducopter_name(n) for n in ARDUCOPTER_NUMBER)
    raise ValueError(f"unknown mode {name!r}; this vehicle flies {', '.join(dict.fromkeys(known))}")


def request_params(name: str) -> tuple[int, int]:
    """DO_SET_MODE's (param2, param3) for the vehicle's mode ``name``, as ArduPilot clients send
    it: ArduCopter's number and 0 -- except AUTO.TAKEOFF, which shares GUIDED's number: PX4's
    main and sub mode (AUTO, TAKEOFF), which the vehicle reads too."""
    if name == "AUTO.TAKEOFF":
        return VEHICLE_MODES[name] or (0, 0)
    return custom_mode(name), 0


def vehicle_mode(custom_mode: int, sub_mode: float = 0.0) -> str | None:
    """The vehicle's mode for a DO_SET_MODE / SET_MODE custom_mode: ArduCopter's numbers, or
    PX4's encoding; None if it is not one the vehicle flies.

    ``sub_mode`` is DO_SET_MODE's param3: PX4 (and MAVSDK for any non-ArduPilot autopilot) puts
    the main mode in param2 and the AUTO sub-mode there; ArduPilot leaves it 0, so a main mode
    AUTO (4) with param3 0 is ArduCopter's GUIDED.
    """
    cm = int(custom_mode)
    if cm == PX4_AUTO and math.isfinite(sub_mode) and 0 < sub_mode < 256:
        cm = (PX4_AUTO << 16) | (int(sub_mode) << 24)
    if cm >= 1 << 16:
        main, sub = (cm >> 16) & 0xFF, (cm >> 24) & 0xFF
        for name, px4 in VEHICLE_MODES.items():
            if px4 is not None and px4[0] == main and (px4[1] == sub or main == PX4_POSCTL):
                return name
        if main == PX4_AUTO and sub == PX4_AUTO_SUB_MODES["READY"]:  # as loiter
            return "AUTO.LOITER"
        return None
    return ARDUCOPTER_MODES.get(cm)
