"""Small numeric tests on the cycle's hot path, cheaper than numpy's general forms."""

from __future__ import annotations

import warnings

import numpy as np

# inf times 0 raises numpy's "invalid value" flag, the very case all_finite answers: no warning
# for it (the filter is consulted only when a warning is issued, not per call)
warnings.filterwarnings("ignore", "invalid value encountered in dot", RuntimeWarning,
                        module=__name__)

_ZEROS: dict[int, np.ndarray] = {}  # zero vectors by length (read only)


def all_finite(a: np.ndarray) -> bool:
    """np.isfinite(a).all() of a 1-D float array as one BLAS dot: a . 0 is 0 when every element
    is finite, NaN when one is not (NaN and inf times 0 are NaN); isfinite's array and its
    reduction cost two numpy calls more."""
    n = a.shape[0]
    z = _ZEROS.get(n)
    if z is None:
        z = _ZEROS[n] = np.zeros(n)
    return bool(a.dot(z) == 0.0)
