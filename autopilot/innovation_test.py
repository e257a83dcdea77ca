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

In turbulence the innovations are not white: a gust is a run of same-signed innovations the
filter's slow wind follows late, so z spreads wider than a standard normal and a fixed bound
fires on gusts. With ``reference`` > 0 the bound is scaled as a CFAR detector's (constant false
alarm rate, as radar normalises by the clutter of the cells around): by the rms of z over the
recent updates, ``threshold * max(1, rms)``, the mean of z^2 a first-order average over
``reference`` updates, taken before each update is judged (so a step is judged against the air
before it). White innovations keep rms near 1 and the fixed bound; a step of an Xu fault in a
wind, u' = Xu (u - wind) with the wind's airspeed, stands far above the gusts' spread.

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
    reference : float
        The CFAR reference's length in updates (0: off, the fixed bound): the mean of z^2 is
        averaged with weight 1 / reference per full window, and the bound scaled by its root
        when above 1.

    Attributes
    ----------
    z : float
        The last window's statistic (0.0 until the window is full).
    scale : float
        The bound's CFAR scale in force, max(1, rms of z over the reference) (1.0 when off).
    """

    def __init__(self, window: int, threshold: float, reference: float = 0.0) -> None:
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"window: an integer number of updates >= 1, got {window!r}")
        if not (isinstance(threshold, (int, float)) and math.isfinite(threshold)
                and threshold > 0.0):
            raise ValueError(f"threshold: a finite positive bound on |z|, got {threshold!r}")
        if not (isinstance(reference, (int, float)) and not isinstance(reference, bool)
                and math.isfinite(reference) and reference >= 0.0):
            raise ValueError(f"reference: a finite number of updates >= 0 (0: off), got "
                             f"{reference!r}")
        self.reference = float(reference)
        self._ms = 1.0  # the reference's mean of z^2 (white: 1)
        self.scale = 1.0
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
        self.z = z = math.fsum(self._e) * self._scale
        if self.reference > 0.0:
            self.scale = math.sqrt(max(1.0, self._ms))
        if abs(z) > self.threshold * self.scale:
            self._e.clear()  # (z keeps the value that fired)
            return True
        if self.reference > 0.0:  # (after the judgement: a step is judged against before it)
            self._ms += (z * z - self._ms) / max(1.0, self.reference)
        return False

    def reset(self) -> None:
        """Forget the window (after a fire, or when the innovations stop meaning the model:
        on the ground, the parameters held); the CFAR reference is kept (it measures the air,
        not the window)."""
        self._e.clear()
        self.z = 0.0
