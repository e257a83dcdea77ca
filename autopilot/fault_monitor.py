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

The statistics are computed in plain floats (five parameters: numpy's per-call overhead was
most of the monitor's time, a quarter of the flight core's): W once per update by Cholesky, the
faults in force fitted once, each candidate's ratio from the Schur complement of their normal
matrix (:class:`_Fit`). :func:`glr_reference` is the same statistic by the first formulas
(pseudo-inverse and stacked solves); a test pins the two together.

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
        min_rel_more: float = 0.25,
    ) -> None:
        """nominal: parameter name -> nominal value (the model's units); min_abs: one floor for
        all, or one per name (names not given: 0); min_rel: fraction of |nominal|; joint: the
        hypotheses tested with the joint covariance (False: each parameter alone against
        k_sigma times its own standard deviation, the hypotheses' cross-talk ignored);
        hold_more_s: the hold of a further hypothesis while another is in force or cleared
        less than that long ago (a fault's transient drags the correlated estimates);
        min_rel_more: min_rel for a further hypothesis while another is in force (see
        ``threshold``)."""
        if k_sigma <= 0.0 or min(hold_s, clear_s, min_rel, hold_more_s, min_rel_more) < 0.0:
            raise ValueError(f"FaultMonitor: k_sigma={k_sigma} must be > 0; hold_s={hold_s}, "
                             f"clear_s={clear_s}, min_rel={min_rel}, hold_more_s={hold_more_s}, "
                             f"min_rel_more={min_rel_more} must be >= 0")
        self.min_rel_more = float(min_rel_more)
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
        # per theta_names: the monitored names, their indices and the covariance block;
        # per monitored names: the hypotheses over them (the work that changes with neither)
        self._views: dict[tuple[tuple[str, ...], int], tuple] = {}
        self._hyps: dict[tuple[str, ...], list[_Hyp]] = {}
        self.reset()

    def reset(self) -> None:
        self._since: dict[str, float] = {}  # hypothesis -> time its (dis)agreement began
        # hypothesis -> (since, until): other evidence (evidence()) its timer starts from
        self._evidence: dict[str, tuple[float, float]] = {}
        self._raised: dict[str, list[str]] = {}  # hypothesis in force -> parameters it raised
        self._active: dict[str, FaultReport] = {}
        self._last_change = -math.inf  # a hypothesis was last raised or cleared

    def rearm(self) -> None:
        """A fresh arming: the pending timers restart; the faults in force stay."""
        self._since = {}
        self._evidence = {}
        self._last_change = -math.inf

    def drop_pending(self) -> None:
        """What the parameters showed is explained otherwise (a sensor fault, their belief
        rolled back): the timers of the hypotheses not in force restart."""
        self._since = {k: v for k, v in self._since.items() if k in self._raised}
        self._evidence = {}

    @property
    def active(self) -> dict[str, FaultReport]:
        """The faults in force: parameter name -> the report that raised it."""
        return dict(self._active)

    @property
    def active_hypotheses(self) -> tuple[str, ...]:
        return tuple(self._raised)

    @property
    def pending(self) -> tuple[str, ...]:
        """The hypotheses significant at the last update and not in force (their hold
        running)."""
        return tuple(n for n in self._since if n not in self._raised)

    def threshold(self, name: str, sigma: float) -> float:
        """The deviation from nominal above which ``name`` alone counts as changed: k_sigma of
        its standard deviation, min_abs, and min_rel of its nominal value, or min_rel_more of
        it while a fault is in force. A fault in force holds the wind that could explain it
        (autopilot.core), and in turbulence the gusts the held wind no longer follows move the
        other estimates: fault-case-xu-wind's collective went 12 % off during a 0.85 m/s gust
        60 s into its Xu fault, was raised, and its own vertical wind hold then took the next
        vertical gust for a 47 % loss. A second fault of the sizes the monitor is for (half the
        dissertation's: the collective losing half its effectiveness, Alon 50 % off, Ac x4)
        clears min_rel_more with room to spare."""
        n = self.nominal[name]
        rel = self.min_rel_more if self._raised else self.min_rel
        return max(self.k_sigma * sigma, self.min_abs[name], rel * abs(n))

    def floor(self, hyp: Hypothesis, more: bool = False) -> float:
        """The smallest change of a hypothesis worth a report, in its own units (``more``:
        while another fault is in force, the floor min_rel_more gives)."""
        _, direction = hyp
        rel = self.min_rel_more if more else self.min_rel
        if len(direction) == 1:
            (n, scale), = direction.items()
            return max(self.min_abs[n], rel * abs(self.nominal[n])) / abs(scale)
        return rel

    def evidence(self, name: str, since_s: float, t_s: float | None = None) -> None:
        """Other evidence (autopilot.jump_glr: a jump the innovations have shown for a while),
        given at ``t_s`` (default since_s), says hypothesis ``name`` has held since
        ``since_s``: its hold counts from then whenever an ``update`` in the next hold_s
        finds it significant. Kept that long, not only for the next update: a jump is applied
        with its size's variance floored (CoreConfig.jump_var_rel), which leaves the jump alone
        just under the monitor's k_sigma, so the first update's verdict is a knife edge (fault
        case 1's Xu at jump_confirm_s 0.3 was reported 2.3 or 4.0 s after its onset as the
        controller's model came one cycle earlier or later). Names that are no hypothesis, or
        are in force, are ignored."""
        if name in self._raised or all(h[0] != name for h in self.hypotheses):
            return
        since = float(since_s)
        old = self._evidence.get(name)
        until = (since if t_s is None else float(t_s)) + self.hold_s
        self._evidence[name] = (since, until) if old is None else (
            min(old[0], since), max(old[1], until))
        self._since[name] = min(self._since.get(name, since), since)

    def update(self, est: StateEstimate, defer: bool = False) -> list[FaultReport]:
        """Feed one estimate; the faults raised or cleared by it (usually none).

        Parameters not in ``nominal`` are ignored; a non-finite estimate or covariance carries
        no information and leaves the timers as they are. ``defer``: another decision is
        pending that may explain the parameters' departure (the sensor check's: a biased
        reading moves the estimates as a changed derivative would), so nothing is raised by
        this update; the timers run and clears happen as usual, and a raise that is due goes
        out with the first update not deferred (or never, if the other decision took the
        departure away: :meth:`drop_pending`).
        """
        t = float(est.t_s)
        b = self._belief(est)
        if b is None:
            return []
        hyps = b.hyps
        by_name = {h.name: h for h in hyps}
        thr = self.k_sigma ** 2
        if self._evidence:
            self._evidence = {k: v for k, v in self._evidence.items()
                              if v[1] >= t and k not in self._raised}
        events: list[FaultReport] = []
        # clear: a hypothesis in force no longer needed to explain the departure
        for name in list(self._raised):
            hyp = by_name.get(name)
            if hyp is None:
                continue
            fit = b.fit([by_name[a].direction for a in self._raised
                         if a != name and a in by_name])
            lam, delta = (0.0, 0.0) if fit is None else fit.glr(hyp.direction)
            if lam > thr and abs(delta) > hyp.floor:
                self._since.pop(name, None)
                continue
            start = self._since.setdefault(name, t)
            if t - start < self.clear_s:
                continue
            del self._since[name]
            self._last_change = t
            for p in self._raised.pop(name):
                i = b.col.get(p)
                value = b.theta[i] if i is not None else math.nan
                s = b.sigma[i] if i is not None else math.nan
                events.append(FaultReport(t_s=t, param=p, estimate=value, sigma=s,
                                          nominal=self.nominal[p], active=False))
                self._active.pop(p, None)
        # raise: the candidate that explains most of what the faults in force leave
        while True:
            # what the faults in force explain: the same for every candidate, fitted once
            fit = b.fit([by_name[a].direction for a in self._raised if a in by_name])
            scored = []
            for hyp in hyps:
                name = hyp.name
                if name in self._raised:
                    continue
                if self._active and any(p in self._active for p in hyp.params):
                    self._since.pop(name, None)  # its parameters are explained already
                    continue
                lam, delta = (0.0, 0.0) if fit is None else fit.glr(hyp.direction)
                if lam > thr and abs(delta) > (hyp.floor_more if self._raised else hyp.floor):
                    start = self._since.setdefault(name, t)
                    ev = self._evidence.get(name)
                    if ev is not None and ev[0] < start:
                        self._since[name] = ev[0]
                    scored.append((lam, hyp))
                else:
                    self._since.pop(name, None)
            if not scored:
                break
            lam, hyp = max(scored, key=lambda s: s[0])
            busy = bool(self._raised) or t - self._last_change < self.hold_more_s
            # persistent: something about these parameters has been significant that long
            # (Zcol alone first, then the collective as the better explanation: one fault)
            since = min(self._since[h.name] for _, h in scored if h.pset & hyp.pset)
            if t - since < (self.hold_more_s if busy else self.hold_s) or defer:
                break  # the best explanation is not yet persistent (or must wait): wait
            del self._since[hyp.name]
            self._last_change = t
            # the parameters this hypothesis moves (for "col", those of the collective)
            self._raised[hyp.name] = list(hyp.params)
            for p in hyp.params:
                i = b.col[p]
                report = FaultReport(t_s=t, param=p, estimate=b.theta[i], sigma=b.sigma[i],
                                     nominal=self.nominal[p], active=True)
                self._active[p] = report
                events.append(report)
        return events

    def statistics(self, est: StateEstimate) -> dict[str, tuple[float, float]]:
        """Each hypothesis's (likelihood ratio, fitted size) for this estimate, as ``update``
        judges it: one in force given the others in force, the rest given all in force (for
        logs and plots; the monitor's state is not changed)."""
        b = self._belief(est)
        if b is None:
            return {}
        by_name = {h.name: h for h in b.hyps}
        out: dict[str, tuple[float, float]] = {}
        for h in b.hyps:
            base = [by_name[a].direction for a in self._raised if a != h.name and a in by_name]
            fit = b.fit(base)
            out[h.name] = (0.0, 0.0) if fit is None else fit.glr(h.direction)
        return out

    # -- the fast path: one estimate's monitored part in floats ---------------------------
    def _belief(self, est: StateEstimate) -> _Belief | None:
        """The monitored parameters of one estimate (the finite ones), their deviation from
        nominal, W = P^-1 and the hypotheses over them; None when none is left."""
        key = (est.theta_names, len(est.x))
        view = self._views.get(key)
        if view is None:
            view = self._views[key] = self._view(*key)
        names, idx, block = view
        theta_all = est.theta.tolist()
        theta = [float(theta_all[i]) for i in idx]
        P = est.P[block].tolist()
        ok = [math.isfinite(theta[i]) and math.isfinite(P[i][i]) for i in range(len(idx))]
        if not all(ok):
            keep = [i for i, g in enumerate(ok) if g]
            names = tuple(names[i] for i in keep)
            theta = [theta[i] for i in keep]
            P = [[P[i][j] for j in keep] for i in keep]
        if not names:
            return None
        hyps = self._hyps.get(names)
        if hyps is None:
            hyps = self._hyps[names] = self._hyps_over(names)
        return _Belief(names, theta, [self.nominal[n] for n in names], P, self.joint, hyps)

    def _view(self, theta_names: tuple[str, ...], nx: int
              ) -> tuple[tuple[str, ...], list[int], tuple]:
        names = tuple(n for n in theta_names if n in self.nominal)
        idx = [theta_names.index(n) for n in names]
        rows = [nx + i for i in idx]
        if rows and rows == list(range(rows[0], rows[0] + len(rows))):
            block: tuple = (slice(rows[0], rows[-1] + 1),) * 2
        else:
            block = np.ix_(rows, rows)
        return names, idx, block

    def _hyps_over(self, names: tuple[str, ...]) -> list[_Hyp]:
        """The hypotheses whose parameters are all among ``names``, as sparse directions over
        their columns, with their floors."""
        col = {n: i for i, n in enumerate(names)}
        return [_Hyp(h[0], tuple((col[p], float(a)) for p, a in h[1].items()),
                     self.floor(h), tuple(h[1]), frozenset(h[1]), self.floor(h, more=True))
                for h in self.hypotheses if all(n in col for n in h[1])]


# A change direction over the monitored parameters' columns, sparse: ((column, amount), ...).
Direction = tuple[tuple[int, float], ...]


@dataclass(frozen=True)
class _Hyp:
    name: str
    direction: Direction
    floor: float  # the smallest change worth a report, in the hypothesis's units
    params: tuple[str, ...]  # the parameters it moves (raised together)
    pset: frozenset[str]
    floor_more: float  # ... while another hypothesis is in force (min_rel_more)


_COLS: dict[tuple[str, ...], dict[str, int]] = {}  # _Belief.col by its names


class _Belief:
    """One estimate's monitored parameters in plain floats (a handful of them: numpy's call
    overhead would be most of the work): the deviation d from nominal, W = P^-1 and z = W d;
    :meth:`fit` the faults in force, once per update. W is the reference's (:func:`_inverse`:
    the correlation matrix plus 1e-9 I, inverted) computed as (P + 1e-9 diag P)^-1, the same
    matrix, by Cholesky; a P that is not positive definite goes to the reference."""

    __slots__ = ("col", "d", "hyps", "sigma", "theta", "W", "z")

    def __init__(self, names: tuple[str, ...], theta: list[float], nominal: list[float],
                 P: list[list[float]], joint: bool, hyps: list[_Hyp]) -> None:
        n = len(names)
        col = _COLS.get(names)
        if col is None:
            col = _COLS[names] = {p: i for i, p in enumerate(names)}
        self.col = col  # (shared by the beliefs over these names: read only)
        self.theta = theta
        self.hyps = hyps
        self.d = d = [a - b for a, b in zip(theta, nominal, strict=True)]
        diag = [P[i][i] for i in range(n)]
        self.sigma = [math.sqrt(v) if v > 0.0 else 0.0 for v in diag]
        if joint:
            A = [row[:] for row in P]
        else:
            A = [[0.0] * n for _ in range(n)]
        for i in range(n):
            A[i][i] = diag[i] * (1.0 + 1e-9)
        W = _chol_inverse(A) if min(diag) > 1e-300 else None
        if W is None:  # not positive definite, or a parameter known exactly: the reference's
            # W (a known parameter's row is inf: its hypothesis gets no statistic, and the
            # others, whose inner products here never touch that row, are judged without it)
            Pa = np.array(P) if joint else np.diag(diag)
            with np.errstate(over="ignore", invalid="ignore"):
                W = _inverse(Pa).tolist()
        self.W = W
        z = []
        for Wi in W:  # z_i = sum_j W_ij d_j, in order
            acc = 0.0
            for w, dj in zip(Wi, d, strict=True):
                acc += w * dj
            z.append(acc)
        self.z = z

    def inner(self, u: Direction, v: Direction) -> float:
        """u' W v."""
        W = self.W
        acc = 0.0
        for i, a in u:
            Wi = W[i]
            for j, c in v:
                acc += a * Wi[j] * c
        return acc

    def fit(self, base: list[Direction]) -> _Fit | None:
        """The weighted least-squares fit of d by the columns of base (None: singular)."""
        return _Fit(self, base) if not base else _Fit.of(self, base)


class _Fit:
    """What the directions of a base explain of d, and the likelihood ratio of a further
    direction given them, by the Schur complement of the base's normal matrix: with
    M = G0' W G0, c = G0' W d, m = G0' W h, the drop of the residual when h joins is
    s^2 / q with s = h' W d - m' M^-1 c and q = h' W h - m' M^-1 m (h's fitted size s / q):
    the same as the reference's solve of [G0 h]' W [G0 h] (:func:`_glr`), in floats."""

    __slots__ = ("b", "base", "Mi", "Mic")

    def __init__(self, b: _Belief, base: list[Direction], Mi: list[list[float]] | None = None,
                 Mic: list[float] | None = None) -> None:
        self.b = b
        self.base = base
        self.Mi = Mi or []
        self.Mic = Mic or []

    @staticmethod
    def of(b: _Belief, base: list[Direction]) -> _Fit | None:
        M = [[b.inner(u, v) for v in base] for u in base]
        Mi = _small_inverse(M)
        if Mi is None:
            return None
        c = [_dot_z(b.z, u) for u in base]
        Mic = [sum(r[j] * c[j] for j in range(len(c))) for r in Mi]
        if not all(math.isfinite(x) for x in Mic):
            return None
        return _Fit(b, base, Mi, Mic)

    def glr(self, h: Direction) -> tuple[float, float]:
        """(2 log likelihood ratio, fitted size) of adding h to the base."""
        b = self.b
        a = b.inner(h, h)
        if a == 0.0 or not math.isfinite(a):
            return 0.0, 0.0
        s = _dot_z(b.z, h)
        q = a
        if self.base:
            m = [b.inner(u, h) for u in self.base]
            Mi, Mic = self.Mi, self.Mic
            for i, mi in enumerate(m):
                s -= mi * Mic[i]
                row = Mi[i]
                for j, mj in enumerate(m):
                    q -= mi * row[j] * mj
            if not q > 1e-12 * a:  # h (numerically) among the base: nothing more to explain
                return 0.0, 0.0
        delta = s / q
        return max(s * delta, 0.0), delta


def _dot_z(z: list[float], u: Direction) -> float:
    acc = 0.0
    for i, a in u:
        acc += a * z[i]
    return acc


def _chol_inverse(A: list[list[float]]) -> list[list[float]] | None:
    """A^-1 of a small symmetric positive definite matrix by Cholesky (A = L L',
    A^-1 = L^-T L^-1), in floats; None when A is not positive definite."""
    n = len(A)
    L = [[0.0] * n for _ in range(n)]
    rd = [0.0] * n  # 1 / L_jj
    for j in range(n):
        Lj = L[j]
        s = A[j][j]
        for k in range(j):
            s -= Lj[k] * Lj[k]
        if not s > 0.0:
            return None
        r = 1.0 / math.sqrt(s)
        Lj[j] = 1.0 / r
        rd[j] = r
        for i in range(j + 1, n):
            Li = L[i]
            s = A[i][j]
            for k in range(j):
                s -= Li[k] * Lj[k]
            Li[j] = s * r
    Y = [[0.0] * n for _ in range(n)]  # L^-1, lower triangular
    for i in range(n):
        Li, Yi = L[i], Y[i]
        Yi[i] = rd[i]
        for j in range(i):
            s = 0.0
            for k in range(j, i):
                s += Li[k] * Y[k][j]
            Yi[j] = -s * rd[i]
    out = [[0.0] * n for _ in range(n)]
    for i in range(n):
        oi = out[i]
        for j in range(i, n):
            s = 0.0
            for k in range(j, n):
                Yk = Y[k]
                s += Yk[i] * Yk[j]
            oi[j] = s
            out[j][i] = s
    return out


def _small_inverse(M: list[list[float]]) -> list[list[float]] | None:
    """M^-1 of a k x k matrix (k: the faults in force, one or two), closed form for one and
    two, Gauss-Jordan with partial pivoting beyond (None: singular or not finite)."""
    k = len(M)
    if k == 1:
        m = M[0][0]
        return [[1.0 / m]] if m != 0.0 and math.isfinite(m) else None
    if k == 2:
        (p, q), (r, s) = M
        det = p * s - q * r
        if det == 0.0 or not math.isfinite(det):
            return None
        return [[s / det, -q / det], [-r / det, p / det]]
    A = [[*row, *(1.0 if i == j else 0.0 for j in range(k))] for i, row in enumerate(M)]
    for c in range(k):
        piv = max(range(c, k), key=lambda r: abs(A[r][c]))
        if A[piv][c] == 0.0 or not math.isfinite(A[piv][c]):
            return None
        A[c], A[piv] = A[piv], A[c]
        pc = A[c]
        inv = 1.0 / pc[c]
        pc[:] = [x * inv for x in pc]
        for r in range(k):
            if r != c and A[r][c] != 0.0:
                f = A[r][c]
                A[r] = [x - f * y for x, y in zip(A[r], pc, strict=True)]
    return [row[k:] for row in A]


# -- the reference: the same statistics with numpy, as the decision was first written ---------

def glr_reference(d: np.ndarray, P: np.ndarray, base: list[np.ndarray], h: np.ndarray,
                  joint: bool = True) -> tuple[float, float]:
    """The likelihood ratio of direction h given the directions in base, and h's fitted size,
    for the deviation d with covariance P, by the reference formulas (pseudo-inverse and
    solves): the fast path (``FaultMonitor.update``) is pinned to this by a test."""
    Pj = np.asarray(P, dtype=float)
    W = _inverse(Pj if joint else np.diag(np.diag(Pj)))
    return _glr(np.asarray(d, dtype=float), W, list(base), np.asarray(h, dtype=float))


def _inverse(P: np.ndarray) -> np.ndarray:
    """P^-1 for a covariance that may be near singular (a parameter known exactly)."""
    scale = np.sqrt(np.maximum(np.diag(P), 1e-300))
    C = P / np.outer(scale, scale)  # the correlation matrix: well scaled
    Ci = np.linalg.pinv(C + 1e-9 * np.eye(len(C)), hermitian=True)
    return Ci / np.outer(scale, scale)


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
        self._times: deque[float] = deque()  # the window's samples: their times ...
        self._values: deque[float] = deque()  # ... and NIS values (fsum takes these whole)
        self.inconsistent = False

    def bound(self, n: int) -> float:
        """The mean NIS of n consistent samples stays below this with probability threshold."""
        return _chi2_ppf(self.threshold, n * self.dof) / n

    def update(self, t_s: float, nis: float) -> NisHealth:
        """Add one NIS sample (NaN: no measurement update, skipped; +inf counts, as divergence)."""
        if not math.isnan(nis):
            self._times.append(float(t_s))
            self._values.append(float(nis))
        while self._times and self._times[0] <= t_s - self.window_s:
            self._times.popleft()
            self._values.popleft()
        n = len(self._values)
        before = self.inconsistent
        if n < self.min_samples:
            mean, bound = math.nan, math.nan
        else:
            mean = math.fsum(self._values) / n  # fsum: no drift, inf-safe
            bound = self.bound(n)
            self.inconsistent = mean > bound
        return NisHealth(float(t_s), mean, bound, n, self.inconsistent,
                         self.inconsistent != before)

    def update_estimate(self, est: StateEstimate) -> NisHealth:
        """The same, from the filter's StateEstimate (its t_s and nis)."""
        return self.update(est.t_s, est.nis)
