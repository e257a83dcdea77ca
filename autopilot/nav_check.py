"""Sensor-fault detection: are the navigation channels kinematically consistent?

A pure core (time comes with the measurement). The joint filter cannot tell a biased velocity
sensor from a changed drag derivative: both make the measured u disagree with the model, and
the filter absorbs a 1.5 m/s bias on u into Xu (a false "FAULT Xu"). Kinematics can tell them
apart, because they do not depend on the model at all: whatever the aerodynamics, the position
is the integral of the velocity and the attitude the integral of the body rates. A fault of the
helicopter leaves the sensors consistent with each other; a fault of one sensor does not.

So six scalar Kalman filters, one per channel of s = [N, E, D, phi, theta, psi]:

    predict   s += dt * (rate(k-1) + rate(k)) / 2     rate = R(euler) v_body   (N, E, D)
                                                       rate = euler_rates(pqr)  (angles)
              P += (sigma_rate dt)^2 + q_walk dt
    update    y = z - s (angles wrapped),  S = P + sigma_z^2,  NIS_i = y^2 / S

with the inputs and the measurements both taken from the navigation solution. Consistent
sensors make the total NIS chi-square with 6 degrees of freedom; its mean over a window is
tested against the chi-square bound (autopilot.fault_monitor.NisMonitor) and a floor (a
mis-set noise figure must not read as a fault). A bias or drift on a velocity or rate channel,
or a freeze or bias on a position or attitude channel while the vehicle moves, shows as a
steady innovation on the channel it integrates into: the report names that channel's pair.

The noise figures are the plant's defaults (sitl.sim_params.DEFAULT_NOISE), inflated by
``margin`` for what the trapezoid misses within a step.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from autopilot.fault_monitor import NisMonitor
from autopilot.lib.frames import body_to_ned, wrap_pi

CHANNELS = ("N", "E", "D", "PHI", "THE", "PSI")
# Which sensors a steady innovation on a channel accuses: the integrated rate or the measurement.
SUSPECTS = {"N": "velocity or north position", "E": "velocity or east position",
            "D": "velocity or down position", "PHI": "rates or roll", "THE": "rates or pitch",
            "PSI": "rates or heading"}
# The plant's default noise, SI (sitl.sim_params.DEFAULT_NOISE)
RATE_SIGMA = np.array([0.05, 0.05, 0.05, 0.005, 0.005, 0.005])  # of v_ned (m/s), euler rates
MEAS_SIGMA = np.array([0.05, 0.05, 0.1, 0.002, 0.002, 0.005])  # of N E D (m), phi theta psi
# What the trapezoid and the quantisation of the MAVLink fields miss, per second (m^2, rad^2)
Q_WALK = np.array([1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-6])


@dataclass(frozen=True)
class NavHealth:
    t_s: float
    nis: float  # total NIS of this update (6 dof); nan on the first sample
    mean_nis: float  # over the window (nan until enough samples)
    bound: float  # what the mean must exceed to flag (chi-square bound or the floor)
    inconsistent: bool
    changed: bool  # the flag changed with this update
    worst: str  # the channel with the largest mean normalised innovation in the window


def euler_rates(phi: float, theta: float, pqr) -> np.ndarray:
    """d/dt [phi theta psi] from body rates, as the plant's model has them: Mettler's model
    linearises phi' = p and theta' = q about hover (they are states of the 13-state model);
    the heading follows psi' = (q sin phi + r cos phi) / cos theta (Castillo eq. 43-44). A real
    airframe's check would use the full Euler kinematics for all three."""
    p, q, r = pqr
    ct = max(math.cos(theta), 1e-3)
    return np.array([p, q, (q * math.sin(phi) + r * math.cos(phi)) / ct])


class NavCheck:
    """Velocity against position, rates against attitude: six scalar Kalman filters and the
    windowed mean of their total NIS."""

    def __init__(self, rate_sigma=RATE_SIGMA, meas_sigma=MEAS_SIGMA, margin: float = 2.0,
                 q_walk=Q_WALK, window_s: float = 1.0, threshold: float = 0.9999,
                 floor: float = 15.0) -> None:
        """margin: factor on the rate noise; q_walk: random-walk variance per second per
        channel (units^2 / s); window_s, threshold: the NIS test (NisMonitor); floor: the mean
        NIS (6 dof: about 6 when consistent) never flags below it."""
        self.q_rate = (margin * np.asarray(rate_sigma, dtype=float)) ** 2
        self.r = np.asarray(meas_sigma, dtype=float) ** 2
        self.q_walk = np.asarray(q_walk, dtype=float)
        self.floor = float(floor)
        self.monitor = NisMonitor(dof=len(CHANNELS), window_s=window_s, threshold=threshold)
        self.reset()

    def reset(self) -> None:
        self.s: np.ndarray | None = None
        self.P = self.r.copy()
        self.t_s: float | None = None
        self.rate_prev = np.zeros(len(CHANNELS))
        self.monitor.reset()
        self._per_channel: deque[tuple[float, np.ndarray]] = deque()
        self.inconsistent = False

    def update(self, t_s: float, vel_body_mps, rates_radps, euler_rad, pos_ned_m) -> NavHealth:
        """One navigation sample (SI). Non-finite samples are skipped (they say nothing)."""
        euler = np.asarray(euler_rad, dtype=float)
        z = np.concatenate([np.asarray(pos_ned_m, dtype=float), euler])
        vb = np.asarray(vel_body_mps, dtype=float)
        pqr = np.asarray(rates_radps, dtype=float)
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(vb)) and np.all(np.isfinite(pqr))):
            return self._health(t_s, math.nan, False)
        rate = np.concatenate([body_to_ned(*euler) @ vb, euler_rates(euler[0], euler[1], pqr)])
        if self.s is None or self.t_s is None or t_s <= self.t_s:
            self.s, self.P = z.copy(), self.r.copy()  # (re)start on the first sample
            self.t_s, self.rate_prev = t_s, rate
            return self._health(t_s, math.nan, False)
        dt = min(t_s - self.t_s, 1.0)
        self.t_s = t_s
        s = self.s + dt * 0.5 * (self.rate_prev + rate)
        self.rate_prev = rate
        P = self.P + self.q_rate * dt * dt + self.q_walk * dt
        y = z - s
        for i in (3, 4, 5):
            y[i] = wrap_pi(y[i])
        S = P + self.r
        K = P / S
        self.s = s + K * y
        for i in (3, 4, 5):
            self.s[i] = wrap_pi(self.s[i])
        self.P = (1.0 - K) * P
        nis_i = y * y / S
        return self._health(t_s, float(nis_i.sum()), True, nis_i)

    def _health(self, t_s: float, nis: float, fused: bool,
                nis_i: np.ndarray | None = None) -> NavHealth:
        mon = self.monitor
        h = mon.update(t_s, nis)
        if nis_i is not None:
            self._per_channel.append((t_s, nis_i))
        while self._per_channel and self._per_channel[0][0] <= t_s - mon.window_s:
            self._per_channel.popleft()
        before = self.inconsistent
        bound = max(h.bound, self.floor) if math.isfinite(h.bound) else math.nan
        if math.isfinite(h.mean_nis):
            self.inconsistent = h.mean_nis > bound
        worst = ""
        if self._per_channel:
            mean_i = np.mean([v for _, v in self._per_channel], axis=0)
            worst = CHANNELS[int(np.argmax(mean_i))]
        return NavHealth(float(t_s), nis, h.mean_nis, bound, self.inconsistent,
                         self.inconsistent != before, worst)
