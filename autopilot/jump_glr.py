"""A jump of the joint filter's parameters, found from the innovations it leaves (Willsky and
Jones' generalised likelihood ratio for an abrupt change, on the joint EKF).

Pure core: it takes the filter's own matrices after each update and returns data.

The joint filter carries each parameter as a slow random walk (so that turbulence and noise do
not move it), so a sudden large change -- the collective losing 95 % of its effectiveness -- is
first explained by everything faster (the wind, the states' process noise) and the parameter
creeps after it for minutes. The innovations say at once what happened. If the true parameters
jumped by nu g at step k0 (g a fault hypothesis's direction, as
:func:`autopilot.fault_monitor.hypotheses` gives it: one parameter, or Zcol and Ncol scaled
together), the filter's error gains the deterministic part nu e_k, with

    e_k0|k0 = [0; g; 0],   e_k|k-1 = Phi_k-1 e_k-1|k-1,   e_k|k = (I - K_k H) e_k|k-1

(the filter's own transition and gains: the part of the jump it has followed so far, through
the parameter, the wind and the states, is taken out), and its innovations gain nu rho_k,
rho_k = H e_k|k-1. Over the steps since k0, with a = sum rho' S^-1 y and b = sum rho' S^-1 rho,
the maximum-likelihood size is nu = a / b and

    lambda = a^2 / b

is chi-square with one degree of freedom when nothing jumped. The onset is not known: a
signature is started every ``spacing_s`` for each hypothesis, and the last ``window_s`` of them
are kept (the bank). The largest lambda whose size exceeds its floor, among the onsets at
least ``min_age_s`` old, is the candidate; above
``threshold`` it is returned as a :class:`Jump` whose ``shift`` (nu e_k|k) is the error it
leaves in the filter now, and ``var`` (1 / b) the variance of nu: the caller adds nu e to the
mean and e e' / b to the covariance (the correction of Willsky and Jones), which moves the
parameters, the wind and the states to where the jump puts them, and leaves the filter's own
fault monitor to decide what is reported.

A parameter acting on the airspeed (Xu: u' = Xu (u - w) + ...) has a signature that depends on
the states and the wind at which F is taken. The filter's wind states take up the first of a
jump's effect (in the vertical climb, at nearly zero airspeed, u diverges and the wind estimate
runs past it), so at the filter's mean the airspeed's sign, and the fitted size's, can be the
wrong one. With ``air``, those hypotheses' signatures are propagated with F's parameter columns
taken where the jump puts the filter, mean + nu e, nu each slot's size so far under a prior
(a / (b + 1 / sd^2): a fresh slot's a / b is noise). What the filter's wind took up of the jump
is then given back; a wind the filter is still learning (a take-off into a steady wind) is not
the jump's, and stays (taken at the wind of the onset instead, such a take-off read as an Xu
jump: a false FAULT Xu 2 s after a take-off into 2 m/s of wind, in the detection campaign).

Phi is the transition of the filter's Jacobian F over the step, exp(F dt) by a fourth-order
Taylor series applied to the signatures (the filter's step is 20 ms; its own transition adds a
correction for the Jacobian moving along the step, which a signature does not need).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dposv as _posv

_TINY = 1e-300  # b of a slot with no information yet (so that lambda = a^2 / b is 0)


@dataclass(frozen=True)
class Jump:
    """A parameter jump found: hypothesis ``name`` of size ``nu`` (its direction's units),
    ``lam`` its likelihood ratio, since ``onset_s``; the filter's error it leaves now is
    ``shift`` (n,), nu's variance ``var``."""

    t_s: float
    name: str
    nu: float
    lam: float
    onset_s: float
    shift: np.ndarray
    direction: np.ndarray  # e_k|k (n,): shift = nu direction
    var: float
    since_s: float = math.nan  # it has been the significant best since (JumpGLR's confirm_s)


class JumpGLR:
    """The bank of jump signatures of one joint filter: hypotheses x onsets."""

    def __init__(self, n: int, meas_index: np.ndarray,
                 directions: Mapping[str, np.ndarray], floors: Mapping[str, float],
                 threshold: float = 30.0, window_s: float = 3.0, spacing_s: float = 0.25,
                 refractory_s: float = 2.0, min_age_s: float = 0.5,
                 act: Sequence[str] | None = None,
                 confirm_s: Mapping[str, float] | None = None,
                 air: tuple[Sequence[int], Mapping[str, float]] | None = None) -> None:
        """n: the augmented state's size; meas_index: the measured states (H selects them);
        directions: hypothesis name -> its direction (n,) in the augmented state (zero but for
        the parameters' rows); floors: name -> the smallest |nu| worth a jump; threshold: on
        lambda (chi-square, one dof); window_s / spacing_s: how far back onsets are tried, and
        how far apart; refractory_s: after a jump, none for that long (the filter settles);
        min_age_s: an onset is judged once it is that old (an onset tried just after the
        true one fits the state error already built up with too large a jump, and on a few
        samples can pass the threshold before the right one does); act: the hypotheses a jump
        is reported for (default all); the others only compete: a jump is reported when its
        lambda is also the largest of every hypothesis's (a gust, a wind state's jump, that
        explains the innovations as well is not a loss of the collective); confirm_s: name ->
        how long a hypothesis must stay the significant best before its jump is reported (0 for
        names not given), its size then taken from the best onset at that time: the first
        crossing of the threshold picks, among the onsets and cycles tested, the one the noise
        favoured most, and on little information (an Xu fault at nearly zero airspeed) its size
        is far too large (fault case 1: 5.7 for a jump of 3.0 at the first crossing, 2.5 half a
        second later); air: (the augmented state's rows of the parameters acting on
        the airspeed, {hypothesis: the sd of its size's prior}): the hypotheses whose
        signatures are taken where their jump puts the filter (with dG given to
        :meth:`update`; see the module's docstring)."""
        if not directions:
            raise ValueError("JumpGLR: no hypothesis")
        if threshold <= 0.0 or window_s <= 0.0 or spacing_s <= 0.0 or refractory_s < 0.0:
            raise ValueError(f"JumpGLR: threshold={threshold}, window_s={window_s}, "
                             f"spacing_s={spacing_s} must be > 0, refractory_s={refractory_s} "
                             ">= 0")
        confirm = dict(confirm_s or {})
        if any(not (math.isfinite(v) and v >= 0.0) for v in confirm.values()):
            raise ValueError(f"JumpGLR: confirm_s {confirm} must be finite and >= 0")
        missing = set(directions) - set(floors)
        if missing:
            raise ValueError(f"JumpGLR: no floor for {sorted(missing)}")
        self.n = int(n)
        self.meas_index = np.asarray(meas_index)
        self.names = tuple(directions)
        G = np.column_stack([np.asarray(directions[h], dtype=float) for h in self.names])
        if G.shape[0] != n:
            raise ValueError(f"JumpGLR: directions have {G.shape[0]} rows, the state {n}")
        self.G = G
        self.floor = np.array([float(floors[h]) for h in self.names])
        self.slots = max(1, int(math.ceil(window_s / spacing_s - 1e-9)))
        acts = set(self.names if act is None else act)
        if not acts <= set(self.names):
            raise ValueError(f"JumpGLR: act {sorted(acts - set(self.names))} not a hypothesis")
        self.act = np.array([h in acts for h in self.names])
        unknown = set(confirm) - set(self.names)
        if unknown:
            raise ValueError(f"JumpGLR: confirm_s {sorted(unknown)} not a hypothesis")
        self.confirm_s = {h: float(confirm.get(h, 0.0)) for h in self.names}
        self._act_slots = np.repeat(self.act, self.slots)  # per slot (hypothesis-major)
        self._other_slots = ~self._act_slots
        self._floor_slots = np.repeat(self.floor, self.slots)
        self.threshold = float(threshold)
        self.window_s = float(window_s)
        self.spacing_s = float(spacing_s)
        self.refractory_s = float(refractory_s)
        self.min_age_s = float(min_age_s)
        self._theta_rows: np.ndarray | None = None
        self._held = np.zeros(len(self.names) * self.slots, dtype=bool)
        self._held_slice: slice | None = None  # _held's slots when they are one block
        self._nu_prec = np.zeros(len(self.names) * self.slots)  # 1 / sd^2 of nu's prior
        if air is not None:
            rows, held = air
            unknown = set(held) - set(self.names)
            if unknown or any(not (math.isfinite(v) and v > 0.0) for v in held.values()):
                raise ValueError(f"JumpGLR: air {dict(held)}: hypotheses with a prior sd > 0 "
                                 f"({sorted(unknown)} not a hypothesis)")
            self._theta_rows = np.asarray(rows, dtype=int)
            self._held = np.repeat(np.array([h in held for h in self.names]), self.slots)
            idx = np.flatnonzero(self._held)
            if idx.size and idx[-1] - idx[0] + 1 == idx.size:  # one block of slots
                self._held_slice = slice(int(idx[0]), int(idx[-1]) + 1)
            self._nu_prec = np.repeat(np.array([held[h] ** -2.0 if h in held else 0.0
                                                for h in self.names]), self.slots)
        self._Fh = np.empty((self.n, self.n))
        self._taylor = (np.empty((self.n, self.n)), np.empty((self.n, self.n)))
        self._taylor_diag = tuple(b.reshape(-1)[:: self.n + 1] for b in self._taylor)
        # update's right-hand sides [y R] (measured, slots + 1), Fortran-ordered for posv
        self._rhs = np.empty((len(self.meas_index), len(self.names) * self.slots + 1),
                             order="F")
        self.reset()

    def reset(self) -> None:
        """Forget every signature (the filter's belief was replaced: the landing, a frozen
        parameter belief, a jump applied)."""
        nh = len(self.names)
        c = nh * self.slots
        self.E = np.zeros((self.n, c))  # the signatures e_k|k, hypothesis-major
        self.a = np.zeros(c)
        self.b = np.full(c, _TINY)  # (an empty or fresh slot: lambda = nu = 0)
        self.born = np.full(c, math.nan)  # onset time of each slot (nan: empty)
        self._held_full = False  # every air slot has had its onset (none is empty)
        self._next = 0  # the slot the next onset takes (per hypothesis, round robin)
        self._next_t = -math.inf
        self._quiet_until = -math.inf
        self._best_since: tuple[str, float] | None = None  # (hypothesis, since) confirming
        # the reportable hypothesis that explains the innovations best at the last update and
        # its lambda (below the threshold too; None: none beats the competitors), a suspicion
        # the caller can act on (FlightCore probes the collective on it)
        self.leading: tuple[str, float] | None = None

    def statistics(self) -> dict[str, tuple[float, float, float]]:
        """Each hypothesis's best slot: (lambda, nu, onset time) (for logs and tests)."""
        out = {}
        lam, nu = self._lam_nu()
        for i, h in enumerate(self.names):
            sl = slice(i * self.slots, (i + 1) * self.slots)
            j = int(np.argmax(lam[sl]))
            out[h] = (float(lam[sl][j]), float(nu[sl][j]), float(self.born[sl][j]))
        return out

    def _lam_nu(self) -> tuple[np.ndarray, np.ndarray]:
        nu = self.a / self.b
        return self.a * nu, nu

    def update(self, t_s: float, F: np.ndarray, dt: float, K: np.ndarray | None,
               S: np.ndarray | None, y: np.ndarray | None,
               dG: np.ndarray | None = None) -> Jump | None:
        """One filter step (predict over dt with Jacobian F, then the update with gain K,
        innovation covariance S and innovation y; K None: no measurement fused); the jump
        found, if any. Call it after the filter's update, before anything else changes it.
        dG (r, m, n): how F's columns of the ``air`` parameters (r of them, its first m rows)
        change with the augmented state where F was taken, G_i(xa + d) - G_i(xa) = dG[i] @ d
        (F is affine in the states and the wind), for the ``air`` hypotheses' slots (None: F
        as it is for every slot)."""
        # e_k|k-1 = exp(F dt) e_k-1|k-1, exp by Taylor to fourth order (Horner: three n x n
        # products, then one with the signatures), in buffers made once:
        # I + Fh (I + Fh/2 (I + Fh/3 (I + Fh/4)))
        Fh = np.multiply(F, dt, out=self._Fh)
        A, B = self._taylor
        dA, dB = self._taylor_diag  # (their diagonals, as views)
        np.multiply(Fh, 0.25, out=A)
        dA += 1.0
        np.matmul(Fh, A, out=B)
        B /= 3.0
        dB += 1.0
        np.matmul(Fh, B, out=A)
        A /= 2.0
        dA += 1.0
        np.matmul(Fh, A, out=B)
        dB += 1.0
        Ep = B @ self.E
        held: np.ndarray | slice | None = None
        if dG is not None and self._theta_rows is not None:
            if self._held_full:  # every air slot has its onset: their block, as a view
                held = self._held_slice
            else:
                mask = self._held & ~np.isnan(self.born)
                held = mask if mask.any() else None
                if held is not None and self._held_slice is not None and mask.sum() == (
                        self._held_slice.stop - self._held_slice.start):
                    self._held_full = True
        if held is not None:
            assert dG is not None and self._theta_rows is not None
            # their F is taken where the jump puts the filter (truth = mean + nu e), nu the
            # slot's size so far under its prior (a / (b + 1 / sd^2): a fresh slot's a / b is
            # noise): F + dF, dF e = v the parameter columns' change; exp of it to second order
            # in dt, dF's products with F and with itself vanishing but F dF (dF's rows are
            # the model's m, and F's parameter rows are zero)
            Eh = self.E[:, held]
            nu = self.a[held] / (self.b[held] + self._nu_prec[held])
            r, m, _ = dG.shape
            Eh_nu = Eh * nu
            if r == 1:  # one air parameter (Xu): the sum below has one term
                v = (dG[0] @ Eh_nu) * Eh[self._theta_rows[0]]  # dF e (m, slots)
            else:
                dGd = (dG.reshape(r * m, self.n) @ Eh_nu).reshape(r, m, -1)  # (r, m, slots)
                v = (dGd * Eh[self._theta_rows][:, None, :]).sum(axis=0)
            # dt (v + (dt / 2) F[:, :m] v), v padded with zero rows below m
            T = (0.5 * dt) * (F[:, :m] @ v)
            T[:m] += v
            T *= dt
            Ep[:, held] += T
        if K is not None and S is not None and y is not None:
            R = Ep.take(self.meas_index, axis=0)  # rho = H e_k|k-1 (take: Ep[meas_index])
            # [y R] in a Fortran-ordered buffer made once, which posv then solves in place
            # (its own copy of a C-ordered rhs is what it would solve: the same numbers)
            rhs = self._rhs
            rhs[:, 0] = y
            rhs[:, 1:] = R
            _, sol, info = _posv(S, rhs, lower=1, overwrite_b=1)  # S is symmetric pos. def.
            if info != 0:
                rhs[:, 0] = y  # (posv may have overwritten it)
                rhs[:, 1:] = R
                sol = np.linalg.solve(S, rhs)
            self.a += R.T @ sol[:, 0]
            self.b += np.einsum("ij,ij->j", R, sol[:, 1:])
            Ep -= K @ R  # (I - K H) e
        self.E = Ep
        # a new onset every spacing_s: each hypothesis's oldest slot starts again from g
        if t_s >= self._next_t:
            self._next_t = t_s + self.spacing_s - 1e-9
            cols = np.arange(len(self.names)) * self.slots + self._next
            self.E[:, cols] = self.G
            self.a[cols] = 0.0
            self.b[cols] = _TINY
            self.born[cols] = t_s
            self._next = (self._next + 1) % self.slots
        self.leading = None
        if t_s < self._quiet_until:
            return None
        lam, nu = self._lam_nu()
        old = self.born <= t_s - self.min_age_s  # (nan: an empty slot, never)
        cand = old & self._act_slots
        cand &= np.abs(nu) > self._floor_slots
        lam_c = lam * cand
        j = int(lam_c.argmax())
        best = float(lam_c[j])
        beaten = float((lam * (old & self._other_slots)).max()) >= best
        if best > 0.0 and not beaten:
            self.leading = (self.names[j // self.slots], best)
        if not best > self.threshold or beaten:
            self._best_since = None  # none, or another explanation fits as well
            return None
        name = self.names[j // self.slots]
        if self._best_since is None or self._best_since[0] != name:
            self._best_since = (name, float(t_s))
        if t_s - self._best_since[1] < self.confirm_s[name] - 1e-9:
            return None  # not yet confirmed
        e = self.E[:, j].copy()
        v = float(nu[j])
        jump = Jump(t_s=float(t_s), name=name, nu=v, lam=float(lam[j]),
                    onset_s=float(self.born[j]), shift=v * e, direction=e,
                    var=1.0 / float(self.b[j]), since_s=self._best_since[1])
        # the caller corrects the filter by it: every signature is then out of date
        self.reset()
        self._quiet_until = t_s + self.refractory_s
        return jump


def directions_for(hyps: Sequence[tuple[str, Mapping[str, float]]], rows: Mapping[str, int],
                   n: int) -> dict[str, np.ndarray]:
    """The augmented-state directions (n,) of fault hypotheses ((name, {param: amount}), as
    :func:`autopilot.fault_monitor.hypotheses` gives them) whose parameters are all at ``rows``."""
    out = {}
    for name, d in hyps:
        if all(p in rows for p in d):
            g = np.zeros(n)
            for p, amount in d.items():
                g[rows[p]] = float(amount)
            out[name] = g
    return out
