"""Small typed messages between the autopilot's pipeline steps.

    Measurement -> JointEKF -> StateEstimate -> FaultMonitor -> FaultReport
    Mission + Guidance -> Setpoint -> AdaptiveMPC (model from theta) -> ActuatorCommand

Inside the autopilot the helicopter's states are in the model's identified units (ft/s, rad/s,
rad: see lib.model); positions are metres, NED, relative to home. Every field says its unit. The
vehicle wrapper converts from MAVLink's SI once, with autopilot.lib.units.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from autopilot.lib.units import M_TO_FT


@dataclass(frozen=True)
class Measurement:
    """The navigation solution at one instant (noisy; what the plant's sensors report)."""

    t_s: float  # simulation time, s
    vel_body_fps: np.ndarray  # (3,) u v w, ft/s, body FRD
    rates_radps: np.ndarray  # (3,) p q r, rad/s, body FRD
    euler_rad: np.ndarray  # (3,) phi theta psi, rad
    pos_ned_m: np.ndarray  # (3,) north east down, m, from home

    @staticmethod
    def from_si(t_s: float, vel_body_mps, rates_radps, euler_rad, pos_ned_m) -> Measurement:
        """From the navigation solution as MAVLink carries it (SI): the one conversion."""
        return Measurement(t_s, np.asarray(vel_body_mps, dtype=float) * M_TO_FT,
                           np.asarray(rates_radps, dtype=float),
                           np.asarray(euler_rad, dtype=float), np.asarray(pos_ned_m, dtype=float))

    @property
    def y(self) -> np.ndarray:
        """The estimator's measurement vector [u v w p q r phi theta] (model units)."""
        return np.concatenate([self.vel_body_fps, self.rates_radps, self.euler_rad[:2]])


@dataclass(frozen=True)
class StateEstimate:
    """The joint filter's belief: the 13 model states, the estimated parameters, covariance."""

    t_s: float
    x: np.ndarray  # (13,) model states, autopilot.lib.model.STATE_NAMES order, model units
    theta: np.ndarray  # (k,) estimated parameters, in theta_names order
    theta_names: tuple[str, ...]
    P: np.ndarray  # (13 + k, 13 + k) covariance of [x; theta]
    nis: float = float("nan")  # normalised innovation squared of the last update
    innovation: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @cached_property
    def theta_std(self) -> np.ndarray:
        """Standard deviations of the parameter estimates (computed once, read only: the fault
        monitor, the flight core and the telemetry all read it every cycle)."""
        n = self.x.shape[0]
        sd = np.sqrt(np.maximum(self.P.diagonal()[n:], 0.0))
        sd.flags.writeable = False
        return sd


@dataclass(frozen=True)
class Setpoint:
    """What the MPC tracks: body-frame velocities and yaw rate (model units)."""

    t_s: float
    u_fps: float
    v_fps: float
    w_fps: float
    r_radps: float

    @property
    def vector(self) -> np.ndarray:
        return np.array([self.u_fps, self.v_fps, self.w_fps, self.r_radps])


@dataclass(frozen=True)
class ActuatorCommand:
    """Normalised inputs [d_lat d_lon d_ped d_col], each in [-1, 1]."""

    t_s: float
    u: np.ndarray  # (4,)
    source: str = "mpc"  # which controller produced it: mpc, baseline, hold


@dataclass(frozen=True)
class FaultReport:
    """A parameter estimate that has left its nominal value (or returned to it)."""

    t_s: float
    param: str
    estimate: float
    sigma: float
    nominal: float
    active: bool  # True when the fault is raised, False when it clears
