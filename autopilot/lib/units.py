"""Unit conversion between the model's identified units (ft) and MAVLink's SI (m).

The only place the project converts feet and metres. Derivatives with a length dimension in
their numerator or denominator scale; rate derivatives such as Xu (1/s), Lb (1/s^2), Nr (1/s) and
dimensionless gains such as Ac do not.
"""

from __future__ import annotations

import numpy as np

FT_TO_M = 0.3048  # exact, by definition of the international foot
M_TO_FT = 1.0 / FT_TO_M


def ft_to_m(x):
    """Lengths, velocities or accelerations in ft (ft/s, ft/s^2) to m (m/s, m/s^2)."""
    return np.asarray(x) * FT_TO_M if isinstance(x, (list, tuple, np.ndarray)) else x * FT_TO_M


def m_to_ft(x):
    """Lengths, velocities or accelerations in m (m/s, m/s^2) to ft (ft/s, ft/s^2)."""
    return np.asarray(x) * M_TO_FT if isinstance(x, (list, tuple, np.ndarray)) else x * M_TO_FT
