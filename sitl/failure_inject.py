"""MAV_CMD_INJECT_FAILURE, as PX4 defines it, onto the plant's own faults (its FLT_ parameters).

Pure: :func:`resolve` turns (FAILURE_UNIT, FAILURE_TYPE, instance) into the FLT_ assignments
that inject (or, FAILURE_TYPE_OK, clear) the fault, or into a refusal with its MAV_RESULT and
reason. The plant (sitl.server) sets those parameters exactly as a PARAM_SET would, so the
FLT_ route and this one are one mechanism: a parameter read shows what was injected.

PX4's conventions (its FailureInjector in the commander, MAVSDK's failure plugin): param1 the
unit, param2 the type, param3 the instance, where 0 means every instance of the unit and N the
N-th (1-based). The mapping, one row per unit (:data:`UNITS`; the README shows it as a table):

=============  ===================  =====================================================
unit           instance             types the plant can model (else UNSUPPORTED)
=============  ===================  =====================================================
SYSTEM_SERVO   1..4 = d_lat, d_lon, STUCK: lock in place; OFF: float (not driven, input
               d_ped, d_col; 0 all  to trim); WRONG: hard-over (+1); SLOW: loss of
                                    effectiveness (half)
SYSTEM_MOTOR   1 (the main rotor)   SLOW: collective loss of effectiveness (Zcol and Ncol
                                    halved); OFF, STUCK, WRONG: no model of a rotor that
                                    stops giving lift or is held at a speed
SENSOR_GYRO    1 (the one gyro)     STUCK: freeze p, q, r; WRONG: bias of 0.1 rad/s on each
SENSOR_MAG     1                    STUCK: freeze the heading; WRONG: bias of 0.35 rad
SENSOR_BARO    1                    STUCK: freeze the height (d); WRONG: 3 m bias on d
SENSOR_GPS     1                    STUCK: freeze north and east; WRONG: 5 m bias on each
=============  ===================  =====================================================

Every other FAILURE_UNIT (accel, optical flow, VIO, distance sensor, airspeed, battery,
avoidance, RC, MAVLink signal) exists but has no equivalent in the plant: UNSUPPORTED, as PX4
answers a failure it does not implement; so are the types not listed (GARBAGE, DELAYED,
INTERMITTENT, and OFF for a sensor: the navigation solution has no drop-out model). A unit or
type that is not in MAVLink's enums, an instance the unit does not have, or a non-integer value
is DENIED. FAILURE_TYPE_OK clears every fault of the unit's channels (the instance's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.faults import ACTUATOR_CHANNELS, ActuatorMode, SensorMode

U = mavlink
OK, OFF, STUCK, GARBAGE, WRONG, SLOW = (U.FAILURE_TYPE_OK, U.FAILURE_TYPE_OFF,
                                        U.FAILURE_TYPE_STUCK, U.FAILURE_TYPE_GARBAGE,
                                        U.FAILURE_TYPE_WRONG, U.FAILURE_TYPE_SLOW)
# the enums as MAVLink defines them (without their ENUM_END)
UNIT_NAMES: dict[int, str] = {k: v.name.removeprefix("FAILURE_UNIT_").lower()
                              for k, v in U.enums["FAILURE_UNIT"].items()
                              if not v.name.endswith("ENUM_END")}
TYPE_NAMES: dict[int, str] = {k: v.name.removeprefix("FAILURE_TYPE_").lower()
                              for k, v in U.enums["FAILURE_TYPE"].items()
                              if not v.name.endswith("ENUM_END")}


@dataclass(frozen=True)
class UnitMap:
    """One FAILURE_UNIT: its instances (each a tuple of FLT_ groups) and, per FAILURE_TYPE,
    the (mode, value) its groups are set to. Model faults (group "COL") take the value as
    FLT_<g>_VAL with _EN = 1."""

    instances: tuple[tuple[str, ...], ...]
    types: dict[int, tuple[int, float]]


_A = ActuatorMode
_S = SensorMode
UNITS: dict[int, UnitMap] = {
    U.FAILURE_UNIT_SYSTEM_SERVO: UnitMap(
        tuple((ch,) for ch in ACTUATOR_CHANNELS),
        {STUCK: (_A.LOCK, 1.0), OFF: (_A.FLOAT, 1.0), WRONG: (_A.HARDOVER, 1.0),
         SLOW: (_A.LOE, 0.5)}),
    U.FAILURE_UNIT_SYSTEM_MOTOR: UnitMap((("COL",),), {SLOW: (1, 0.5)}),
    U.FAILURE_UNIT_SENSOR_GYRO: UnitMap((("SP", "SQ", "SR"),),
                                        {STUCK: (_S.FREEZE, 0.0), WRONG: (_S.BIAS, 0.1)}),
    U.FAILURE_UNIT_SENSOR_MAG: UnitMap((("SPSI",),),
                                       {STUCK: (_S.FREEZE, 0.0), WRONG: (_S.BIAS, 0.35)}),
    U.FAILURE_UNIT_SENSOR_BARO: UnitMap((("SD",),),
                                        {STUCK: (_S.FREEZE, 0.0), WRONG: (_S.BIAS, 3.0)}),
    U.FAILURE_UNIT_SENSOR_GPS: UnitMap((("SN", "SE"),),
                                       {STUCK: (_S.FREEZE, 0.0), WRONG: (_S.BIAS, 5.0)}),
}


@dataclass(frozen=True)
class Injection:
    """What resolve decided: ``result`` (MAV_RESULT), ``assignments`` (FLT_ name, value) in the
    order to set (the mode or enable last, so the fault is built from the final values), and
    ``text`` (the STATUSTEXT: what was done, or why not)."""

    result: int
    assignments: tuple[tuple[str, float], ...]
    text: str


def _whole(x: float) -> int | None:
    """A float that is a whole number, as int; None for NaN, inf or 1.5 (never int()ed)."""
    if not math.isfinite(x) or x != round(x):
        return None
    return int(x)


def describe(unit: int, ftype: int, instance: int) -> str:
    return (f"{UNIT_NAMES.get(unit, unit)} {TYPE_NAMES.get(ftype, ftype)}"
            + (f" #{instance}" if instance else ""))


def resolve(param1: float, param2: float, param3: float) -> Injection:
    """MAV_CMD_INJECT_FAILURE's parameters -> the FLT_ assignments, or a refusal."""
    unit, ftype, inst = _whole(param1), _whole(param2), _whole(param3)
    denied = U.MAV_RESULT_DENIED
    if unit is None or unit not in UNIT_NAMES:
        return Injection(denied, (), f"failure injection: unit {param1:g} does not exist "
                                     "(FAILURE_UNIT)")
    if ftype is None or ftype not in TYPE_NAMES:
        return Injection(denied, (), f"failure injection: type {param2:g} does not exist "
                                     "(FAILURE_TYPE)")
    if inst is None or inst < 0:
        return Injection(denied, (), f"failure injection: instance {param3:g} is not 0 (all) "
                                     "or 1, 2, ...")
    what = describe(unit, ftype, inst)
    umap = UNITS.get(unit)
    if umap is None:
        return Injection(U.MAV_RESULT_UNSUPPORTED, (),
                         f"failure injection: {what}: the plant has no equivalent")
    if inst > len(umap.instances):
        return Injection(denied, (), f"failure injection: {what}: {UNIT_NAMES[unit]} has "
                                     f"{len(umap.instances)} instance(s)")
    groups = [g for i, grp in enumerate(umap.instances) if inst in (0, i + 1) for g in grp]
    out: list[tuple[str, float]] = []
    if ftype == OK:
        for g in groups:
            out.append((f"FLT_{g}_EN", 0) if g == "COL" else (f"FLT_{g}_MODE", 0))
        return Injection(U.MAV_RESULT_ACCEPTED, tuple(out),
                         f"failure injection: {what}: cleared ({', '.join(groups)})")
    if ftype not in umap.types:
        return Injection(U.MAV_RESULT_UNSUPPORTED, (),
                         f"failure injection: {what}: no such failure in the plant's model")
    mode, value = umap.types[ftype]
    for g in groups:
        if g == "COL":
            out += [(f"FLT_{g}_VAL", value), (f"FLT_{g}_T", -1.0), (f"FLT_{g}_RAMP", 0.0),
                    (f"FLT_{g}_EN", 1)]
        else:
            out += [(f"FLT_{g}_VAL", value), (f"FLT_{g}_T", -1.0), (f"FLT_{g}_MODE", int(mode))]
    return Injection(U.MAV_RESULT_ACCEPTED, tuple(out),
                     f"failure injection: {what}: " + ", ".join(
                         f"{n}={v:g}" for n, v in out if n.endswith(("_MODE", "_EN", "_VAL"))))
