"""Fault detection on the joint filter's output: parameter changes and estimator consistency.

Pure cores (no clocks: time is the estimate's ``t_s``).

:class:`FaultMonitor` -- a model parameter has changed (Castillo's fault detection by parameter
estimation). For each monitored parameter i with nominal value n_i, estimate theta_i and standard
deviation sigma_i, the deviation is significant when

    |theta_i - n_i| > max(k_sigma sigma_i, min_abs_i, min_rel |n_i|)

The floor max(min_abs, min_rel |n|) keeps a converged filter with a tiny sigma from flagging a
change nobody cares about. Significant continuously for ``hold_s`` raises a
:class:`~autopilot.messages.FaultReport` (active=True); not significant continuously for
``clear_s`` clears it (active=False). ``update`` returns only these events; ``active`` holds the
faults in force.

:class:`NisMonitor` -- the filter is inconsistent. For a consistent filter the normalised
innovation squared NIS_k = y_k^T S_k^-1 y_k is chi-square with ``dof`` degrees of freedom and
independent over time, so the sum of the N values in a window is chi-square with N dof degrees:
the windowed mean exceeds chi2.ppf(threshold, N dof) / N with probability 1 - threshold. Above it
the estimator is flagged inconsistent (a sensor fault, an unmodelled change, divergence).
"""

from __future__ import annotations

import functools
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

from scipy.stats import chi2

from autopilot.messages import FaultReport, StateEstimate


class FaultMonitor:
    """Parameter-change detection with k-sigma test, floors, and raise/clear persistence."""

    def __init__(
        self,
        nominal: Mapping[str, float],
        k_sigma: float = 3.0,
        hold_s: float = 1.0,
        clear_s: float = 2.0,
        min_abs: float | Mapping[str, float] = 0.0,
        min_rel: float = 0.1,
    ) -> None:
        """nominal: parameter name -> nominal value (the model's units); min_abs: one floor for
        all, or one per name (names not given: 0); min_rel: fraction of |nominal|."""
        if k_sigma <= 0.0 or hold_s < 0.0 or clear_s < 0.0 or min_rel < 0.0:
            raise ValueError(f"FaultMonitor: k_sigma={k_sigma} must be > 0; hold_s={hold_s}, "
                             f"clear_s={clear_s}, min_rel={min_rel} must be >= 0")
        self.nominal = {k: float(v) for k, v in nominal.items()}
        self.k_sigma = float(k_sigma)
        self.hold_s = float(hold_s)
        self.clear_s = float(clear_s)
        if isinstance(min_abs, Mapping):
            self.min_abs = {k: float(min_abs.get(k, 0.0)) for k in self.nominal}
        else:
            self.min_abs = dict.fromkeys(self.nominal, float(min_abs))
        self.min_rel = float(min_rel)
        self.reset()

    def reset(self) -> None:
        self._since: dict[str, float] = {}  # name -> time the current (dis)agreement began
        self._active: dict[str, FaultReport] = {}

    @property
    def active(self) -> dict[str, FaultReport]:
        """The faults in force: name -> the report that raised it."""
        return dict(self._active)

    def threshold(self, name: str, sigma: float) -> float:
        """The deviation from nominal above which ``name`` counts as changed."""
        n = self.nominal[name]
        return max(self.k_sigma * sigma, self.min_abs[name], self.min_rel * abs(n))

    def update(self, est: StateEstimate) -> list[FaultReport]:
        """Feed one estimate; the faults raised or cleared by it (usually none).

        Parameters not in ``nominal`` are ignored; a non-finite estimate or sigma carries no
        information and leaves the timers as they are.
        """
        events: list[FaultReport] = []
        t = float(est.t_s)
        std = est.theta_std
        for i, name in enumerate(est.theta_names):
            if name not in self.nominal:
                continue
            value, sigma = float(est.theta[i]), float(std[i])
            if not (math.isfinite(value) and math.isfinite(sigma)):
                continue
            nom = self.nominal[name]
            off = abs(value - nom) > self.threshold(name, sigma)
            raised = name in self._active
            if off == raised:  # agrees with the current state: no change pending
                self._since.pop(name, None)
                continue
            start = self._since.setdefault(name, t)
            if t - start < (self.hold_s if off else self.clear_s):
                continue
            del self._since[name]
            report = FaultReport(t_s=t, param=name, estimate=value, sigma=sigma, nominal=nom,
                                 active=off)
            if off:
                self._active[name] = report
            else:
                del self._active[name]
            events.append(report)
        return events


@dataclass(frozen=True)
class NisHealth:
    """The consistency check after one update."""

    t_s: float
    mean_nis: float  # over the window (nan until min_samples)
    bound: float  # chi2.ppf(threshold, n dof) / n (nan until min_samples)
    n: int  # samples in the window
    inconsistent: bool
    changed: bool  # the flag changed with this update


@functools.lru_cache(maxsize=4096)
def _chi2_ppf(q: float, dof: int) -> float:
    """chi2.ppf, memoised: the windowed monitors ask for the same few bounds every cycle."""
    return float(chi2.ppf(q, dof))


class NisMonitor:
    """Windowed mean NIS against its chi-square bound: "estimator inconsistent"."""

    def __init__(self, dof: int, window_s: float = 2.0, threshold: float = 0.999,
                 min_samples: int = 10) -> None:
        """dof: measurement dimension; window_s: window length, s; threshold: confidence of the
        chi-square bound, in (0, 1) (false-alarm probability per check = 1 - threshold)."""
        if dof < 1 or window_s <= 0.0 or not 0.0 < threshold < 1.0 or min_samples < 1:
            raise ValueError(f"NisMonitor: dof={dof} >= 1, window_s={window_s} > 0, "
                             f"0 < threshold={threshold} < 1, min_samples={min_samples} >= 1")
        self.dof = int(dof)
        self.window_s = float(window_s)
        self.threshold = float(threshold)
        self.min_samples = int(min_samples)
        self.reset()

    def reset(self) -> None:
        self._window: deque[tuple[float, float]] = deque()
        self.inconsistent = False

    def bound(self, n: int) -> float:
        """The mean NIS of n consistent samples stays below this with probability threshold."""
        return _chi2_ppf(self.threshold, n * self.dof) / n

    def update(self, t_s: float, nis: float) -> NisHealth:
        """Add one NIS sample (NaN: no measurement update, skipped; +inf counts, as divergence)."""
        if not math.isnan(nis):
            self._window.append((float(t_s), float(nis)))
        while self._window and self._window[0][0] <= t_s - self.window_s:
            self._window.popleft()
        n = len(self._window)
        before = self.inconsistent
        if n < self.min_samples:
            mean, bound = math.nan, math.nan
        else:
            mean = math.fsum(v for _, v in self._window) / n  # fsum: no drift, inf-safe
            bound = self.bound(n)
            self.inconsistent = mean > bound
        return NisHealth(float(t_s), mean, bound, n, self.inconsistent,
                         self.inconsistent != before)

    def update_estimate(self, est: StateEstimate) -> NisHealth:
        """The same, from the filter's StateEstimate (its t_s and nis)."""
        return self.update(est.t_s, est.nis)
