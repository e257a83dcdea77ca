"""``gs.faults``: the plant's faults behind one call (its FLT_ parameters; MAVSDK's Failure).

:data:`FAULTS` is the table of injectable faults, built from the plant's own definitions
(sitl.faults, sitl.sim_params): model faults (a parameter step or ramp), actuator faults
(lock, hardover, float, loss of effectiveness) and sensor faults (bias, drift, freeze).
:func:`fault_params` turns one into the FLT_ assignments to send, in order; ``gs.faults``
sends them to the plant (compid 25) through ``gs.param``; ``gs.faults.inject_failure`` sends
MAV_CMD_INJECT_FAILURE (PX4's failure units and types) to the vehicle instead.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.params import fmt_value
from gcs_tools.gcs.ids import AUTOPILOT_COMPID, PLANT_COMPID
from sitl.faults import ACTUATOR_CHANNELS, SENSOR_CHANNELS, SENSOR_UNITS, ActuatorMode, SensorMode
from sitl.sim_params import MODEL_FAULT_PARAMS

if TYPE_CHECKING:
    from gcs_tools.gcs.core import GroundStation


@dataclass(frozen=True)
class FaultSpec:
    """One injectable fault. kind: 'model' (a parameter step or ramp), 'actuator', 'sensor'.

    ``group`` is the FLT_ group (FLT_<group>_...); ``modes`` the named modes (actuator and
    sensor faults) with their FLT_<group>_MODE values.
    """

    name: str
    kind: str
    group: str
    description: str
    modes: dict[str, int]
    units: str = ""


def _fault_table() -> dict[str, FaultSpec]:
    out: dict[str, FaultSpec] = {}
    for group, (_, units, (lo, hi), what) in MODEL_FAULT_PARAMS.items():
        out[group.lower()] = FaultSpec(
            group.lower(), "model", group,
            f"{what}: VALUE is the faulted value in [{fmt_value(lo)}, {fmt_value(hi)}]"
            + (f" {units}" if units else "") + "; --ramp from nominal", {}, units)
    amodes = {m.name.lower(): int(m) for m in ActuatorMode if m != ActuatorMode.NONE}
    for ch in ACTUATOR_CHANNELS:
        out[ch.lower()] = FaultSpec(
            ch.lower(), "actuator", ch,
            f"{ch.lower()} actuator: MODE[:VALUE], lock | hardover[:pos] | float | loe:factor",
            amodes)
    smodes = {m.name.lower(): int(m) for m in SensorMode if m != SensorMode.NONE}
    for ch, units in zip(SENSOR_CHANNELS, SENSOR_UNITS, strict=True):
        out[f"s{ch.lower()}"] = FaultSpec(
            f"s{ch.lower()}", "sensor", f"S{ch}",
            f"sensor {ch.lower()}: bias:{units} | drift:{units}/s | freeze", smodes, units)
    return out


FAULTS: dict[str, FaultSpec] = _fault_table()


def fault_params(name: str, value: float | str, at_s: float | None = None,
                 ramp_s: float = 0.0) -> list[tuple[str, float]]:
    """The FLT_ parameter assignments (in the order to send) that inject a fault.

    - model faults (xu, ac, alon, col): value is the faulted value; sets _VAL, _T, _RAMP, then
      _EN = 1 (the enable last, so the plant builds the fault from the final values);
    - actuator faults (dlat, dlon, dped, dcol): value is 'lock', 'hardover[:POS]', 'float' or
      'loe:FACTOR' (or a number: the mode value); sets _VAL, _T, then _MODE last;
    - sensor faults (su ... sd): value is 'bias:X', 'drift:X' or 'freeze'; sets _VAL, _T, _MODE.

    ``at_s`` is the onset in simulation seconds (None: now, -1 on the wire).
    """
    spec = fault_spec(name)
    onset = -1.0 if at_s is None else float(at_s)
    g = spec.group
    if spec.kind == "model":
        return [(f"FLT_{g}_VAL", float(value)), (f"FLT_{g}_T", onset),
                (f"FLT_{g}_RAMP", float(ramp_s)), (f"FLT_{g}_EN", 1)]
    if ramp_s:
        raise ValueError(f"{spec.name}: --ramp applies to model faults only")
    mode, mval = _parse_mode(spec, value)
    return [(f"FLT_{g}_VAL", mval), (f"FLT_{g}_T", onset), (f"FLT_{g}_MODE", mode)]


def fault_clear_params(name: str) -> list[tuple[str, float]]:
    """The assignments that clear a fault (_EN = 0, or _MODE = 0)."""
    spec = fault_spec(name)
    key = "EN" if spec.kind == "model" else "MODE"
    return [(f"FLT_{spec.group}_{key}", 0)]


def fault_spec(name: str) -> FaultSpec:
    """The FAULTS entry of a name ('xu', 'DCOL', 'flt_spsi'); ValueError if unknown."""
    key = name.strip().lower()
    if key.startswith("flt_"):
        key = key[4:]
    if key not in FAULTS:
        raise ValueError(f"unknown fault {name!r}; known: {', '.join(FAULTS)}")
    return FAULTS[key]


def _parse_mode(spec: FaultSpec, value: float | str) -> tuple[int, float]:
    """(mode number, FLT_<g>_VAL) from 'hardover:0.5', 'lock', 'bias:0.2' or a mode number."""
    defaults = {"hardover": 1.0, "loe": 0.5}  # full deflection; half effectiveness
    if isinstance(value, (int, float)):
        mode_number = int(value)
        if mode_number not in spec.modes.values():
            raise ValueError(f"{spec.name}: mode {value} is not one of {spec.modes}")
        return mode_number, 1.0 if spec.kind == "actuator" else 0.0
    text = str(value).strip().lower()
    mode_text, _, val_text = text.partition(":")
    if mode_text not in spec.modes:
        try:
            return _parse_mode(spec, int(mode_text))
        except ValueError:
            raise ValueError(f"{spec.name}: mode {mode_text!r}; expected one of "
                             f"{', '.join(spec.modes)}") from None
    if val_text:
        mval = float(val_text)
    elif mode_text in ("bias", "drift"):
        raise ValueError(f"{spec.name}: {mode_text} needs a value, e.g. {mode_text}:0.1")
    else:
        mval = defaults.get(mode_text, 1.0 if spec.kind == "actuator" else 0.0)
    return spec.modes[mode_text], mval


class Faults:
    """Fault injection in the plant (``gs.faults``)."""

    def __init__(self, gs: GroundStation) -> None:
        self._gs = gs

    def inject(self, name: str, value: float | str, at_s: float | None = None,
               ramp_s: float = 0.0) -> list[tuple[str, float]]:
        """Inject a fault in the plant (see :func:`fault_params`); returns what was set."""
        return self._send(fault_params(name, value, at_s, ramp_s))

    def clear(self, name: str) -> list[tuple[str, float]]:
        """Clear a fault (see :func:`fault_clear_params`); returns what was set."""
        return self._send(fault_clear_params(name))

    def inject_failure(self, unit: int | str, ftype: int | str, instance: int = 0) -> None:
        """MAV_CMD_INJECT_FAILURE to the vehicle, as MAVSDK's failure plugin sends it: unit
        and type by MAVLink number or name ("servo" / "SYSTEM_SERVO", "stuck"); instance 0 =
        all. The plant maps it onto its FLT_ faults (sitl.failure_inject); CommandFailed
        (UNSUPPORTED, DENIED) with the plant's reason unless ACCEPTED."""
        self._gs.command(mavlink.MAV_CMD_INJECT_FAILURE, float(_enum_value("FAILURE_UNIT", unit)),
                         float(_enum_value("FAILURE_TYPE", ftype)), float(instance),
                         component=AUTOPILOT_COMPID)

    def _send(self, assignments: list[tuple[str, float]]) -> list[tuple[str, float]]:
        for pname, v in assignments:
            self._gs.param.set(pname, v, PLANT_COMPID)
        return assignments


def _enum_value(enum: str, value: int | str) -> int:
    """A FAILURE_UNIT / FAILURE_TYPE by number or name (with or without the enum prefix, and
    for units without SENSOR_ / SYSTEM_); ValueError naming the choices if unknown."""
    entries = {k: v.name for k, v in mavlink.enums[enum].items() if not v.name.endswith("END")}
    if isinstance(value, int):
        return value
    key = value.strip().upper().removeprefix(enum + "_")
    for k, name in entries.items():
        short = name.removeprefix(enum + "_")
        if key in (short, short.removeprefix("SENSOR_"), short.removeprefix("SYSTEM_")):
            return k
    choices = ", ".join(n.removeprefix(enum + "_").lower() for n in entries.values())
    raise ValueError(f"unknown {enum.lower()} {value!r}; known: {choices}")
