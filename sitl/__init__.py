"""The simulator: the R-50 plant with its faults, wind and sensors, its parameters, its
MAVLink server and ``heli-sitl``. It stands on :mod:`autopilot.lib` and nothing else of the
autopilot."""

import autopilot  # noqa: F401  (first: one BLAS thread before numpy loads)
