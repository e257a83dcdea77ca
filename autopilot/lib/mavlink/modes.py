"""Flight modes on the wire: HEARTBEAT.custom_mode and DO_SET_MODE, both sides of the link.

The vehicle reports its mode in PX4's layout (main mode << 16 | AUTO sub-mode << 24), which
MAVSDK decodes for any autopilot that is not ArduPilot. A mode change may arrive in that layout
(MAVSDK, our ground station) or as ArduCopter's mode number (MAVProxy's ``mode AUTO`` for a
helicopter): :func:`vehicle_mode` reads both. The ground station encodes with :func:`encode` and
names what it hears with :func:`decode`.
"""

from __future__ import annotations

import math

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

# The modes this vehicle flies, by name -> (main, sub).
VEHICLE_MODES: dict[str, tuple[int, int]] = {
    name: PX4_MODES[name]
    for name in ("AUTO.MISSION", "AUTO.LOITER", "AUTO.RTL", "AUTO.LAND", "AUTO.TAKEOFF", "POSCTL")
}
# ArduCopter's mode numbers (AUTO 3, GUIDED 4, LOITER 5, RTL 6, LAND 9, POSHOLD 16, BRAKE 17),
# as MAVProxy and DroneKit send them to a helicopter, mapped onto the vehicle's modes.
ARDUCOPTER_MODES = {3: "AUTO.MISSION", 5: "AUTO.LOITER", 6: "AUTO.RTL", 9: "AUTO.LAND",
                    16: "POSCTL", 4: "AUTO.LOITER", 17: "AUTO.LOITER"}


def numbers(name: str) -> tuple[int, int]:
    """(main_mode, sub_mode) of any PX4 mode name (case-insensitive, aliases such as HOLD and
    RETURN too); ValueError if unknown."""
    key = name.strip().upper()
    key = ALIASES.get(key, key)
    if key not in PX4_MODES:
        raise ValueError(f"unknown mode {name!r}; known: {', '.join(sorted(PX4_MODES))}")
    return PX4_MODES[key]


def encode(name: str) -> int:
    """HEARTBEAT.custom_mode of a mode: main_mode << 16 | sub_mode << 24 (PX4's layout)."""
    main, sub = numbers(name)
    return main << 16 | sub << 24


def decode(custom_mode: int) -> str:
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


def vehicle_mode(custom_mode: int, sub_mode: float = 0.0) -> str | None:
    """The vehicle's mode for a DO_SET_MODE custom_mode: PX4 encoding, or ArduCopter's numbers;
    None if it is not one the vehicle flies.

    ``sub_mode`` is DO_SET_MODE's param3: PX4 (and MAVSDK for any non-ArduPilot autopilot) puts
    the main mode in param2 and the AUTO sub-mode there; ArduPilot leaves it 0.
    """
    cm = int(custom_mode)
    if cm == PX4_AUTO and math.isfinite(sub_mode) and 0 < sub_mode < 256:
        cm = (PX4_AUTO << 16) | (int(sub_mode) << 24)
    if cm >= 1 << 16:
        main, sub = (cm >> 16) & 0xFF, (cm >> 24) & 0xFF
        for name, (m, s) in VEHICLE_MODES.items():
            if m == main and (s == sub or (m == PX4_POSCTL)):
                return name
        if main == PX4_AUTO and sub == PX4_AUTO_SUB_MODES["READY"]:  # as loiter
            return "AUTO.LOITER"
        return None
    return ARDUCOPTER_MODES.get(cm)
