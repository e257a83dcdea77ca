"""Fault injection: what the plant's truth, actuators and sensors do wrong, and from when.

Pure: a schedule of faults, evaluated at a simulation time. The MAVLink wrapper builds it from the
FLT_ parameters (sitl.sim_params); scenarios and tests build it directly.

- Model faults change a derivative of the truth model: Xu, Ac, Alon step (or ramp) to a value;
  "col" scales Zcol and Ncol together (collective loss of effectiveness).
- Actuator faults per channel (d_lat, d_lon, d_ped, d_col): lock in place, hard-over, float
  (the actuator stops driving and its input goes to trim, 0), loss of effectiveness.
- Sensor faults per navigation channel: bias, drift (bias growing linearly), freeze.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from autopilot.lib.model import R50Params

MODEL_FAULTS: tuple[str, ...] = ("Xu", "Ac", "Alon", "col")
ACTUATOR_CHANNELS: tuple[str, ...] = ("DLAT", "DLON", "DPED", "DCOL")
SENSOR_CHANNELS: tuple[str, ...] = (
    "U", "V", "W", "P", "Q", "R", "PHI", "THE", "PSI", "N", "E", "D",
)
SENSOR_UNITS: tuple[str, ...] = ("m/s",) * 3 + ("rad/s",) * 3 + ("rad",) * 3 + ("m",) * 3

# Ramps are applied in steps of this much simulation time, so a ramp re-discretises the model
# 100 times a second rather than at every physics step.
RAMP_QUANTUM_US = 10_000


class ActuatorMode(enum.IntEnum):
    NONE = 0
    LOCK = 1  # stuck at the value it had when the fault struck
    HARDOVER = 2  # driven to VAL (default full deflection, +1)
    FLOAT = 3  # no longer driven: the input goes to trim (0)
    LOE = 4  # loss of effectiveness: input scaled by VAL in [0, 1]


class SensorMode(enum.IntEnum):
    NONE = 0
    BIAS = 1  # adds VAL
    DRIFT = 2  # adds VAL per second since the onset
    FREEZE = 3  # holds the value it had at the onset


@dataclass(frozen=True)
class ModelFault:
    name: str  # one of MODEL_FAULTS
    value: float  # target value of the derivative ("col": factor on Zcol and Ncol)
    start_us: int
    ramp_us: int = 0  # 0: a step; otherwise a linear ramp from nominal over this long


@dataclass(frozen=True)
class ActuatorFault:
    channel: int  # index into ACTUATOR_CHANNELS / autopilot.lib.model.INPUT_NAMES
    mode: ActuatorMode
    value: float
    start_us: int


@dataclass(frozen=True)
class SensorFault:
    channel: int  # index into SENSOR_CHANNELS
    mode: SensorMode
    value: float
    start_us: int


class FaultSchedule:
    """The faults in force, and the memory the stateful ones (lock, freeze) need."""

    def __init__(self) -> None:
        self.model: dict[str, ModelFault] = {}
        self.actuator: dict[int, ActuatorFault] = {}
        self.sensor: dict[int, SensorFault] = {}
        self._locked: dict[int, float] = {}
        self._frozen: dict[int, float] = {}
        self._cache: tuple[int, R50Params, R50Params] | None = None

    # -- building -------------------------------------------------------------------------
    def set_model_fault(self, fault: ModelFault | None, name: str | None = None) -> None:
        """Install (or, with None, clear) the model fault of one parameter."""
        key = fault.name if fault else name
        if key not in MODEL_FAULTS:
            raise ValueError(f"unknown model fault {key!r}: choose from {MODEL_FAULTS}")
        if fault is None:
            self.model.pop(key, None)
        else:
            self.model[key] = fault
        self._cache = None

    def set_actuator_fault(self, fault: ActuatorFault | None, channel: int | None = None) -> None:
        ch = fault.channel if fault else channel
        if ch is None or not 0 <= ch < len(ACTUATOR_CHANNELS):
            raise ValueError(f"actuator channel {ch} out of range")
        self._locked.pop(ch, None)
        if fault is None or fault.mode == ActuatorMode.NONE:
            self.actuator.pop(ch, None)
        else:
            self.actuator[ch] = fault

    def set_sensor_fault(self, fault: SensorFault | None, channel: int | None = None) -> None:
        ch = fault.channel if fault else channel
        if ch is None or not 0 <= ch < len(SENSOR_CHANNELS):
            raise ValueError(f"sensor channel {ch} out of range")
        self._frozen.pop(ch, None)
        if fault is None or fault.mode == SensorMode.NONE:
            self.sensor.pop(ch, None)
        else:
            self.sensor[ch] = fault

    # -- truth model ---------------------------------------------------------------------
    def true_params(self, nominal: R50Params, t_us: int) -> R50Params:
        """The derivatives of the truth model at time t (the nominal object when unfaulted)."""
        if not self.model:
            return nominal
        changes: dict[str, float] = {}
        for f in self.model.values():
            if t_us < f.start_us:
                continue
            frac = 1.0
            if f.ramp_us > 0:
                elapsed = (t_us - f.start_us) // RAMP_QUANTUM_US * RAMP_QUANTUM_US
                frac = min(1.0, elapsed / f.ramp_us)
            if f.name == "col":
                k = 1.0 + (f.value - 1.0) * frac
                changes["Zcol"] = nominal.Zcol * k
                changes["Ncol"] = nominal.Ncol * k
            else:
                nom = getattr(nominal, f.name)
                changes[f.name] = nom + (f.value - nom) * frac
        if not changes:
            return nominal
        key = hash(tuple(sorted(changes.items())))
        if self._cache and self._cache[0] == key and self._cache[1] is nominal:
            return self._cache[2]
        p = nominal.replace(**changes)
        self._cache = (key, nominal, p)
        return p

    def next_boundary_us(self, t_us: int) -> int | None:
        """The next time after t at which the truth model or the actuators change, if any."""
        times = []
        for f in self.model.values():
            if f.start_us > t_us:
                times.append(f.start_us)
            elif f.ramp_us > 0 and t_us < f.start_us + f.ramp_us:
                k = (t_us - f.start_us) // RAMP_QUANTUM_US + 1
                times.append(f.start_us + k * RAMP_QUANTUM_US)
        times += [f.start_us for f in self.actuator.values() if f.start_us > t_us]
        return min(times) if times else None

    # -- actuators -----------------------------------------------------------------------
    def actuators(self, u_cmd: np.ndarray, u_prev: np.ndarray, t_us: int) -> np.ndarray:
        """The inputs the rotor actually receives, given the commanded ones (already clamped)."""
        if not self.actuator:
            return u_cmd
        u = u_cmd.copy()
        for ch, f in self.actuator.items():
            if t_us < f.start_us:
                continue
            if f.mode == ActuatorMode.LOCK:
                u[ch] = self._locked.setdefault(ch, float(u_prev[ch]))
            elif f.mode == ActuatorMode.HARDOVER:
                u[ch] = f.value
            elif f.mode == ActuatorMode.FLOAT:
                u[ch] = 0.0
            elif f.mode == ActuatorMode.LOE:
                u[ch] = u_cmd[ch] * f.value
        return np.clip(u, -1.0, 1.0)

    # -- sensors -------------------------------------------------------------------------
    def sensors(self, y: np.ndarray, t_us: int) -> np.ndarray:
        """The navigation channels (SENSOR_CHANNELS order, SI) as the faulty sensors read them."""
        if not self.sensor:
            return y
        y = y.copy()
        for ch, f in self.sensor.items():
            if t_us < f.start_us:
                continue
            if f.mode == SensorMode.BIAS:
                y[ch] += f.value
            elif f.mode == SensorMode.DRIFT:
                y[ch] += f.value * (t_us - f.start_us) * 1e-6
            elif f.mode == SensorMode.FREEZE:
                y[ch] = self._frozen.setdefault(ch, float(y[ch]))
        return y

    def active(self, t_us: int) -> list[str]:
        """Human-readable list of the faults in force at t."""
        out = [f"{f.name}->{f.value:g}" for f in self.model.values() if t_us >= f.start_us]
        out += [f"{ACTUATOR_CHANNELS[c]}:{f.mode.name}" for c, f in self.actuator.items()
                if t_us >= f.start_us]
        out += [f"S{SENSOR_CHANNELS[c]}:{f.mode.name}" for c, f in self.sensor.items()
                if t_us >= f.start_us]
        return out
