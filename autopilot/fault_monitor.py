"""Fault detection on the joint filter's output: parameter changes and estimator consistency.

Pure cores (no clocks: time is the estimate's ``t_s``).

:class:`FaultMonitor` -- a model parameter has changed (Castillo's fault detection by parameter
estimation), and which one. With d = theta - nominal over the monitored parameters and P their
joint covariance (the filter's), each fault hypothesis h is a direction g_h in parameter space:
one parameter alone, or the collective's loss of effectiveness ("col": Zcol and Ncol scaled
together). The generalised likelihood ratio of h, given the hypotheses already in force (the
columns of G),

    lambda_h = min_c |d - G c|^2_W - min_c' |d - [G g_h] c'|^2_W,   W = P^-1

is chi-square with one degree of freedom while h has not happened; h is significant when
lambda_h > k_sigma^2 and its fitted size exceeds its floor (one parameter: max(min_abs_i,
min_rel |n_i|) in its units; col: min_rel of the nominal effectiveness). The floor keeps a
converged filter with a tiny sigma from flagging a change nobody cares about. With a diagonal P
and one hypothesis this is the k-sigma test |theta_i - n_i| > k_sigma sigma_i.

The hypothesis raised is the one that explains most: among the significant candidates only the
best (largest lambda) can be raised, once it has been significant continuously for ``hold_s``;
the parameters it names each get a :class:`~autopilot.messages.FaultReport` (active=True). A
parameter dragged along the correlation by another's change (Alon while Ac steps: d along the
column of P of Ac) is explained by it (its lambda is about zero). Once a hypothesis is in force
its size is free and the others are judged on what it leaves; a further hypothesis, while one
is in force or within ``hold_more_s`` of the last raise or clear, needs ``hold_more_s`` (the
transient of a fault, and of the filter opening its covariance, moves the other estimates for a
few seconds, and they come back). A hypothesis in force whose lambda,
given the others, stays below the threshold for ``clear_s`` clears (active=False). ``update``
returns only these events; ``active`` holds the faulted parameters; ``rearm`` (a new flight)
restarts the timers and keeps the faults in force.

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

import numpy as np
from scipy.special import gammaincinv

from autopilot.messages import FaultReport, StateEstimate

# A fault hypothesis: a name and the direction in parameter space its change takes, by
# parameter (a unit change of the hypothesis moves each named parameter by the given amount).
Hypothesis = tuple[str, dict[str, float]]


def hypotheses(nominal: Mapping[str, float]) -> list[Hypothesis]:
    """The fault hypotheses for these parameters: each parameter alone, and the collective's
    loss of effectiveness ("col": Zcol and Ncol scaled together, a unit change being a change
    of their whole nominal values) when both are monitored."""
    out: list[Hypothesis] = [(n, {n: 1.0}) for n in nominal]
    if "Zcol" in nominal and "Ncol" in nominal:
        out.append(("col", {"Zcol": nominal["Zcol"], "Ncol": nominal["Ncol"]}))
    return out


class FaultMonitor:
    """Parameter-change detection: which fault hypothesis explains the parameters' departure
    from nominal, tested with their joint covariance, with floors and raise/clear persistence."""

    def __init__(
        self,
        nominal: Mapping[str, float],
        k_sigma: float = 3.0,
        hold_s: float = 1.0,
        clear_s: float = 2.0,
        min_abs: float | Mapping[str, float] = 0.0,
        min_rel: float = 0.1,
        joint: bool = True,
        hold_more_s: float = 3.0,
    ) -> None:
        """nominal: parameter name -> nominal value (the model's units); min_abs: one floor for
        all, or one per name (names not given: 0); min_rel: fraction of |nominal|; joint: the
        hypotheses tested with the joint covariance (False: each parameter alone against
        k_sigma times its own standard deviation, the hypotheses' cross-talk ignored);
        hold_more_s: the hold of a further hypothesis while another is in force or cleared
        less than that long ago (a fault's transient drags the correlated estimates)."""
        if k_sigma <= 0.0 or min(hold_s, clear_s, min_rel, hold_more_s) < 0.0:
            raise ValueError(f"FaultMonitor: k_sigma={k_sigma} must be > 0; hold_s={hold_s}, "
                             f"clear_s={clear_s}, min_rel={min_rel}, hold_more_s={hold_more_s} "
                             "must be >= 0")
        self.hold_more_s = float(hold_more_s)
        self.nominal = {k: float(v) for k, v in nominal.items()}
        self.k_sigma = float(k_sigma)
        self.hold_s = float(hold_s)
        self.clear_s = float(clear_s)
        if isinstance(min_abs, Mapping):
            self.min_abs = {k: float(min_abs.get(k, 0.0)) for k in self.nominal}
        else:
            self.min_abs = dict.fromkeys(self.nominal, float(min_abs))
        self.min_rel = float(min_rel)
        self.joint = bool(joint)
        self.hypotheses = hypotheses(self.nominal)
        self.reset()

    def reset(self) -> None:
        self._since: dict[str, float] = {}  # hypothesis -> time its (dis)agreement began
        self._raised: dict[str, list[str]] = {}  # hypothesis in force -> parameters it raised
        self._active: dict[str, FaultReport] = {}
        self._last_change = -math.inf  # a hypothesis was last raised or cleared

    def rearm(self) -> None:
        """A fresh arming: the pending timers restart; the faults in force stay."""
        self._since = {}
        self._last_change = -math.inf

    @property
    def active(self) -> dict[str, FaultReport]:
        """The faults in force: parameter name -> the report that raised it."""
        return dict(self._active)

    @property
    def active_hypotheses(self) -> tuple[str, ...]:
        return tuple(self._raised)

    def threshold(self, name: str, sigma: float) -> float:
        """The deviation from nominal above which ``name`` alone counts as changed."""
        n = self.nominal[name]
        return max(self.k_sigma * sigma, self.min_abs[name], self.min_rel * abs(n))

    def _floor(self, hyp: Hypothesis) -> float:
        """The smallest change of a hypothesis worth a report, in its own units."""
        _, direction = hyp
        if len(direction) == 1:
            (n, scale), = direction.items()
            return self.threshold(n, 0.0) / abs(scale)
        return self.min_rel

    def update(self, est: StateEstimate) -> list[FaultReport]:
        """Feed one estimate; the faults raised or cleared by it (usually none).

        Parameters not in ``nominal`` are ignored; a non-finite estimate or covariance carries
        no information and leaves the timers as they are.
        """
        t = float(est.t_s)
        names = [n for n in est.theta_names if n in self.nominal]
        idx = [est.theta_names.index(n) for n in names]
        theta = np.asarray(est.theta, dtype=float)[idx]
        nx = len(est.x)
        P = np.asarray(est.P, dtype=float)[np.ix_([nx + i for i in idx], [nx + i for i in idx])]
        ok = np.isfinite(theta) & np.isfinite(np.diag(P))
        if not ok.all():
            names = [n for n, g in zip(names, ok, strict=True) if g]
            theta, P = theta[ok], P[np.ix_(ok, ok)]
        if not names:
            return []
        d = theta - np.array([self.nominal[n] for n in names])
        sigma = np.sqrt(np.maximum(np.diag(P), 0.0))
        if not self.joint:
            P = np.diag(np.diag(P))
        W = _inverse(P)
        col = {n: i for i, n in enumerate(names)}
        hyps = [h for h in self.hypotheses if all(n in col for n in h[1])]
        H = {h[0]: _direction(h, col, len(names)) for h in hyps}
        thr = self.k_sigma ** 2
        events: list[FaultReport] = []
        # clear: a hypothesis in force no longer needed to explain the departure
        for name in list(self._raised):
            if name not in H:
                continue
            others = [H[a] for a in self._raised if a != name and a in H]
            lam, delta = _glr(d, W, others, H[name])
            hyp = next(h for h in hyps if h[0] == name)
            off = lam > thr and abs(delta) > self._floor(hyp)
            if off:
                self._since.pop(name, None)
                continue
            start = self._since.setdefault(name, t)
            if t - start < self.clear_s:
                continue
            del self._since[name]
            self._last_change = t
            for p in self._raised.pop(name):
                i = col.get(p)
                value = float(theta[i]) if i is not None else math.nan
                s = float(sigma[i]) if i is not None else math.nan
                events.append(FaultReport(t_s=t, param=p, estimate=value, sigma=s,
                                          nominal=self.nominal[p], active=False))
                self._active.pop(p, None)
        # raise: the candidate that explains most of what the faults in force leave
        while True:
            base = [H[a] for a in self._raised if a in H]
            red = _fit(d, W, base)  # what the faults in force explain: the same for every
            scored = []
            for hyp in hyps:
                name = hyp[0]
                if name in self._raised:
                    continue
                if any(p in self._active for p in hyp[1]):
                    self._since.pop(name, None)  # its parameters are explained already
                    continue
                lam, delta = (0.0, 0.0) if red is None else _glr(d, W, base, H[name], red)
                if lam > thr and abs(delta) > self._floor(hyp):
                    self._since.setdefault(name, t)
                    scored.append((lam, name, hyp))
                else:
                    self._since.pop(name, None)
            if not scored:
                break
            lam, name, hyp = max(scored, key=lambda s: s[0])
            busy = bool(self._raised) or t - self._last_change < self.hold_more_s
            # persistent: something about these parameters has been significant that long
            # (Zcol alone first, then the collective as the better explanation: one fault)
            since = min(self._since[h[0]] for _, _, h in scored if set(h[1]) & set(hyp[1]))
            if t - since < (self.hold_more_s if busy else self.hold_s):
                break  # the best explanation is not yet persistent: wait for it
            del self._since[name]
            self._last_change = t
            # the parameters this hypothesis moves (for "col", those of the collective)
            params = [p for p in hyp[1] if p in col]
            self._raised[name] = params
            for p in params:
                i = col[p]
                report = FaultReport(t_s=t, param=p, estimate=float(theta[i]),
                                     sigma=float(sigma[i]), nominal=self.nominal[p],
                                     active=True)
                self._active[p] = report
                events.append(report)
        return events


def _inverse(P: np.ndarray) -> np.ndarray:
    """P^-1 for a covariance that may be near singular (a parameter known exactly)."""
    scale = np.sqrt(np.maximum(np.diag(P), 1e-300))
    C = P / np.outer(scale, scale)  # the correlation matrix: well scaled
    Ci = np.linalg.pinv(C + 1e-9 * np.eye(len(C)), hermitian=True)
    return Ci / np.outer(scale, scale)


def _direction(hyp: Hypothesis, col: Mapping[str, int], n: int) -> np.ndarray:
    v = np.zeros(n)
    for p, a in hyp[1].items():
        v[col[p]] = a
    return v


def _glr(d: np.ndarray, W: np.ndarray, base: list[np.ndarray],
         h: np.ndarray, red: float | None = None) -> tuple[float, float]:
    """The generalised likelihood ratio (2 log) of adding the change direction h to those in
    base to explain the deviation d whose information matrix is W, and h's fitted size.

    With the columns of G = [base, h], the weighted least-squares fit of d is
    G (G' W G)^-1 G' W d; the statistic is the drop of the residual's d' W d when h joins,
    chi-square with one degree of freedom when h has not changed."""
    if not base:  # the common case, one column: the same fit in scalars (no solve, no stack)
        Wh = W @ h
        a = float(h @ Wh)
        if a == 0.0 or not math.isfinite(a):
            return 0.0, 0.0
        b1 = float(d @ Wh)
        coef1 = b1 / a
        return max(b1 * coef1, 0.0), coef1
    G = np.column_stack([*base, h])
    A = G.T @ W @ G
    b = G.T @ W @ d
    try:
        coef = np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        return 0.0, 0.0
    full = float(b @ coef)
    if red is None:
        red = _fit(d, W, base)
        if red is None:
            return 0.0, 0.0
    return max(full - red, 0.0), float(coef[-1])


def _fit(d: np.ndarray, W: np.ndarray, base: list[np.ndarray]) -> float | None:
    """d' W G0 (G0' W G0)^-1 G0' W d for the columns G0 of base: what they explain of d (0
    with none; None when their fit is singular)."""
    if not base:
        return 0.0
    G0 = np.column_stack(base)
    try:
        c0 = np.linalg.solve(G0.T @ W @ G0, G0.T @ W @ d)
    except np.linalg.LinAlgError:
        return None
    return float((G0.T @ W @ d) @ c0)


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
    """chi2.ppf, memoised: the windowed monitors ask for the same few bounds every cycle.

    As scipy.stats.chi2 computes it (2 gammaincinv(dof / 2, q), the same float), from
    scipy.special: importing scipy.stats costs each started process about 0.6 s of CPU."""
    return float(2.0 * gammaincinv(dof / 2, q))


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
