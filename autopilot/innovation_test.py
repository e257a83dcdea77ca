"""A fast test on one channel's innovations: has its mean stepped?

The joint filter's normalised innovation on one measured channel, e_k = y_k / sqrt(S_k), is white
with zero mean and unit variance while the filter's model is right. A step of a parameter that
drives that channel (Xu drives u' = Xu u + ...) gives it a mean at once, long before the
parameter's random walk has taken the step up (the fault monitor's band on the parameter). The
test is the signed sum over the last N updates,

    z = (e_{k-N+1} + ... + e_k) / sqrt(N),

standard normal under the model; |z| > threshold is a step. Signed, so a one-sided drift adds
up and white noise cancels; over a short window, so the verdict comes a few updates after the
step (with the unstable Xu pole of about +2.8 rad/s at 1 m/s, every 0.1 s counts: see
``CoreConfig.innovation_window``).

Pure: fed the innovation and its variance each update (``update``), it returns whether it fires;
after a fire the window starts empty (one fire per step). No clock, no filter: the caller
decides what a fire does (``FlightCore`` opens Xu).
"""

from __future__ import annotations

import math
from collections import deque


class InnovationStepTest:
    """Signed window sum of a channel's normalised innovations against a threshold.

    Parameters
    ----------
    window : int
        N, the number of updates summed (at least 1).
    threshold : float
        The bound on |z| (positive): z is standard normal when the filter is right, so the
        false-fire rate per update is about 2 (1 - Phi(threshold)) for a fresh window.

    Attributes
    ----------
    z : float
        The last window's statistic (0.0 until the window is full).
    """

    def __init__(self, window: int, threshold: float) -> None:
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"window: an integer number of updates >= 1, got {window!r}")
        if not (isinstance(threshold, (int, float)) and math.isfinite(threshold)
                and threshold > 0.0):
            raise ValueError(f"threshold: a finite positive bound on |z|, got {threshold!r}")
        self.window = window
        self.threshold = float(threshold)
        self._e: deque[float] = deque(maxlen=window)
        self._scale = 1.0 / math.sqrt(window)
        self.z = 0.0

    def update(self, y: float, s: float) -> bool:
        """One update's innovation ``y`` and its variance ``s`` (> 0, the filter's S entry).
        True when the window's |z| exceeds the threshold; the window is then emptied. A
        non-finite value, or a variance that is not positive, is refused (ValueError) and
        changes nothing."""
        if not (math.isfinite(y) and math.isfinite(s) and s > 0.0):
            raise ValueError(f"innovation {y!r} with variance {s!r}: finite, variance > 0")
        self._e.append(y / math.sqrt(s))
        if len(self._e) < self.window:
            self.z = 0.0
            return False
        self.z = math.fsum(self._e) * self._scale
        if abs(self.z) > self.threshold:
            self._e.clear()  # (z keeps the value that fired)
            return True
        return False

    def reset(self) -> None:
        """Forget the window (after a fire, or when the innovations stop meaning the model:
        on the ground, the parameters held)."""
        self._e.clear()
        self.z = 0.0
