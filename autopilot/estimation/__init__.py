"""State and parameter estimation: hybrid (continuous-discrete) EKF and UKF; the R-50 joint filter.

Two layers:

* :mod:`autopilot.estimation.filters`: generic, model-agnostic cores that read like the textbook,
  :class:`HybridEKF` and :class:`HybridUKF`, both on f(x, u) -> xdot with a continuous
  process-noise density (so the falling-body study runs them on its own f).
* :mod:`autopilot.estimation.joint`: :class:`JointEKF` and :class:`JointUKF`, the R-50 joint
  filter on the augmented state [x; theta] (and the NED wind with ``wind=True``), its default
  tuning and why, its bounds.

Everything a caller needs is importable from here.
"""

from __future__ import annotations

from autopilot.estimation.filters import (
    HybridEKF,
    HybridUKF,
    _ensure_pd_inplace,
    _Expm,
    ensure_pd,
    integrate,
    symmetrize,
)
from autopilot.estimation.joint import (
    DEFAULT_BOUNDS,
    DEFAULT_MEAS_SIGMA,
    DEFAULT_STATE_NOISE,
    DEFAULT_STATE_P0,
    DEFAULT_THETA_NOISE,
    DEFAULT_THETA_P0,
    DEFAULT_WIND_NOISE,
    DEFAULT_WIND_P0,
    MEAS_INDEX,
    MEAS_STATES,
    NW,
    NZ,
    WIND_NAMES,
    JointEKF,
    JointUKF,
)

__all__ = [
    "DEFAULT_BOUNDS", "DEFAULT_MEAS_SIGMA", "DEFAULT_STATE_NOISE", "DEFAULT_STATE_P0",
    "DEFAULT_THETA_NOISE", "DEFAULT_THETA_P0", "DEFAULT_WIND_NOISE", "DEFAULT_WIND_P0",
    "MEAS_INDEX", "MEAS_STATES", "NW", "NZ", "WIND_NAMES", "HybridEKF", "HybridUKF", "JointEKF",
    "JointUKF", "_Expm", "_ensure_pd_inplace", "ensure_pd", "integrate", "symmetrize",
]
