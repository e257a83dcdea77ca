"""Wind: a steady wind plus Dryden-type turbulence, in the NED frame (m/s).

The turbulence is the first-order (exponentially correlated) form of the Dryden spectrum on each
axis: a Gauss-Markov process with intensity sigma and correlation time L / V, where L is the
turbulence length scale and V the airspeed (held at least V_MIN so hover stays well defined).
Discretised exactly: w[k+1] = a w[k] + sigma sqrt(1 - a^2) n[k], a = exp(-V h / L), n ~ N(0, 1)
from the plant's seeded Generator, so a seed gives the same gusts every run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

V_MIN_MPS = 1.0
_ONE = (1.0,)


@dataclass(frozen=True)
class WindConfig:
    speed_mps: float = 0.0  # steady wind speed
    from_deg: float = 0.0  # direction the wind blows FROM, degrees from north (as ArduPilot)
    turb_mps: float = 0.0  # turbulence intensity (standard deviation) per axis
    length_m: float = 50.0  # turbulence length scale

    @property
    def enabled(self) -> bool:
        return self.speed_mps > 0.0 or self.turb_mps > 0.0


class Wind:
    """Steady wind and turbulence; ``sample(n, h_s, airspeed)`` gives n successive NED vectors."""

    def __init__(self, config: WindConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng
        self.gust_ned = np.zeros(3)
        d = math.radians(config.from_deg)
        # blowing FROM direction d means the air moves towards d + 180 deg
        self.steady_ned = -config.speed_mps * np.array([math.cos(d), math.sin(d), 0.0])

    def sample(self, n: int, h_s: float, airspeed_mps: float) -> np.ndarray:
        """(n, 3) wind velocities in NED, m/s, one per physics step of h_s seconds."""
        c = self.config
        if c.turb_mps <= 0.0 or n <= 0:
            return np.broadcast_to(self.steady_ned, (max(n, 0), 3))
        a = math.exp(-max(airspeed_mps, V_MIN_MPS) * h_s / c.length_m)
        drive = c.turb_mps * math.sqrt(1.0 - a * a) * self.rng.standard_normal((n, 3))
        # the recursion g <- a g + drive[k] per step, run by lfilter (the same operations in
        # the same order, so the same numbers: tests/test_plant.py pins it to the loop);
        # imported here, on the first gust: scipy.signal costs each plant process about 1 s
        # of CPU to import, and calm air needs none of it
        from scipy.signal import lfilter

        out, _ = lfilter(_ONE, (1.0, -a), drive, axis=0, zi=(a * self.gust_ned)[None, :])
        self.gust_ned = out[-1].copy()
        return out + self.steady_ned
