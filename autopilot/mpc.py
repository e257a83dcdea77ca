"""Adaptive linear MPC for the R-50 on OSQP (Castillo 2008, eq. 45), model pushed in place.

The controller tracks body-frame setpoints of ``y = C x = [u, v, w, r]`` (ft/s, ft/s, ft/s, rad/s)
with the four normalised inputs ``[d_lat, d_lon, d_ped, d_col]`` in [-1, 1]. Every cycle the
adaptive loop may hand it a new parameter estimate (:meth:`AdaptiveMPC.update_model`); the new
discrete model, terminal cost and steady-state target map are pushed into the *existing* OSQP
problem (``prob.update(Px=..., Ax=...)``). Setup is never called again in the loop.

Model and discretisation
------------------------
``x' = A(theta) x + B(theta) u`` from :func:`lib.model.system_matrices`, discretised by an exact
zero-order hold: ``expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]``. Prediction model::

    x_{k+1} = Ad x_k + Bd u_k + d                                   (d: disturbance estimate)

Offset-free tracking: steady-state target **and** state-disturbance estimate
---------------------------------------------------------------------------
Both mechanisms are used (``disturbance_gain=0`` switches the estimate off):

* ``d`` (13,) is a filtered one-step prediction error of the current model,
  ``d <- d + L (x_k - Ad x_{k-1} - Bd u_{k-1} - d)`` with scalar gain ``L = disturbance_gain``
  (the state is measured in full, so an *output* disturbance would be identically zero; the
  prediction error is its state-space equivalent). With the right model ``d`` stays 0.
* The target ``(x_ss, u_ss)`` solves, for the current model and ``d``, the 17 x 17 system::

      [ I - Ad   -Bd ] [x_ss]   [d]
      [   C       0  ] [u_ss] = [r]

  in the least-squares (pseudo-inverse) sense; on the R-50 hover model it is square and
  non-singular (cond ~ 300), so the solution is exact. The pseudo-inverse is part of the model data
  recomputed on :meth:`~AdaptiveMPC.update_model`. The target is not clipped: a setpoint whose
  ``u_ss`` is outside [-1, 1] is unreachable and the MPC settles at the best bounded compromise.

Every cost term is in deviations from this target, so at a closed-loop steady state the only
equilibrium of the (unconstrained) controller is ``y = r``.

The QP
------
Horizons: prediction ``Hp = N``, control ``Hu = M <= N`` (inputs are held after ``M - 1``),
output window start ``Hw >= 1``. With ``j(k) = min(k, M - 1)``, ``u_{-1} = u_prev``::

    min   sum_{k=Hw}^{N-1} |x_k - x_ss|^2_Qx  +  |[x_N - x_ss; u_{M-1} - u_ss]|^2_Pf
        + sum_{j=0}^{M-1} |u_j - u_{j-1}|^2_R
    s.t.  x_0 = x
          x_{k+1} = Ad x_k + Bd u_{j(k)} + d          k = 0 .. N-1
          -1 <= u_j <= 1                               j = 0 .. M-1
          -du_max <= u_j - u_{j-1} <= du_max           j = 0 .. M-1  (rows always present;
                                                                      +-inf when du_max is None)

``Qx = C^T Q C + eps_x I`` (``Q = diag(q_weights)``; since ``C x_ss = r``, the first sum is
eq. 45's output error ``|y_k - r|^2_Q`` plus a small regulariser ``eps_x`` on the unmeasured
states), ``R = diag(r_weights)`` weighs the moves (eq. 45's delta-u term) and ``Pf`` (17 x 17) is
the stabilising solution of the discrete algebraic Riccati equation of the *current* model
augmented with the previous input, ``xi = [x; u_prev]``, input ``du``::

    Aa = [[Ad, Bd], [0, I]],  Ba = [[Bd], [I]],  Qa = blockdiag(Qx, eps_u I),  Ra = R

so ``|xi_N|^2_Pf`` is the infinite-horizon cost-to-go of the same stage cost under the LQR tail
(with ``Hu = Hp`` the unconstrained MPC equals that LQR). The hover model is open-loop unstable
and an ``Xu = +3`` fault adds a real mode near +3 rad/s: the terminal cost is what keeps a 0.5 s
horizon stabilising.

Decision vector and OSQP form
-----------------------------
``z = [x_0, x_1, ..., x_N, u_0, ..., u_{M-1}]``, ``n = 13 (N + 1) + 4 M``; named slices
:meth:`AdaptiveMPC.x_slice` / :meth:`AdaptiveMPC.u_slice`. OSQP solves
``min 1/2 z^T P z + q^T z  s.t.  l <= A z <= u`` with ``P`` = the Hessian of half the cost above
(upper triangle) and ``q`` its linear part::

    P:  Qx on x_k (k = Hw..N-1, diagonal),  Pf on (x_N, u_{M-1}) (dense),
        D^T blockdiag(R) D on the u's (block tridiagonal, diagonal blocks)
    q:  -Qx x_ss on x_k,  -Pf [x_ss; u_ss] on (x_N, u_{M-1}),  -R u_prev on u_0
    A rows:  [13 (N+1) dynamics/initial equalities | 4M input bounds | 4M rate bounds]
        dynamics row k+1:  I on x_{k+1},  -Ad on x_k,  -Bd on u_{j(k)};  l = u = d
        initial row 0:     I on x_0;  l = u = x

Sparsity patterns are fixed at setup and independent of the values: ``Ad``, ``Bd`` and ``Pf``
blocks are structurally dense, the weight blocks structurally diagonal, so a new model (or new
weights) is a new ``Px``/``Ax`` data vector in the same order (:class:`_Pattern`).

Bounded effort and fall-back
----------------------------
Every solve has ``max_iter`` and ``time_limit_s``. Statuses ``solved`` and ``solved inaccurate``
are accepted (the latter meets 10x the tolerances; the first move is clipped to the input and rate
bounds anyway, and a late-but-nearly-optimal move beats a stale plan); pass
``accept_inaccurate=False`` to treat it as a failure. Any other status (max iterations, time
limit, infeasible, non-finite solution) applies the previous plan shifted by one more step (held at
its end; when there is no plan yet, the terminal cost's LQR law :meth:`AdaptiveMPC.lqr_move`,
which stabilises the current model) and counts a consecutive failure; after
``max_failures`` consecutive failures the result carries ``handover=True`` so the vehicle can hand
over to the baseline controller (:mod:`autopilot.baseline`). A success resets the count.

Solver settings and cost
------------------------
OSQP runs with warm starting, no polishing, ``check_termination=5``, ``eps_abs = eps_rel = 1e-3``
and **no Ruiz scaling** (``scaling=0``): with scaling on, every ``Px``/``Ax`` update re-scales the
problem and the warm start stops matching (pushing identical matrices every cycle raised the mean
iteration count from 13 to 79). With a new model every cycle the Riccati solve dominates
``update_model`` + ``solve``, and the bare OSQP solve is a fraction of either
(``python3 tests/bench/bench_mpc.py`` measures them side by side). On matrices this small a
multithreaded BLAS is several times slower under load, hence ``OPENBLAS_NUM_THREADS=1``
(set in autopilot/__init__.py).

Known limit: a tight input-rate bound (``du_max`` <= 0.03 per step) with Hp = 25 can diverge on
the unstable hover model, because the Riccati tail ignores the rate bound; ``hp=50`` holds
``du_max=0.02`` (tests/test_mpc.py).

Default weights (inputs normalised, velocities in ft/s, yaw rate in rad/s)
-------------------------------------------------------------------------
``q_weights = (1, 1, 1, 20)`` on ``(u, v, w, r)``: 1 ft/s of velocity error costs as much as
0.22 rad/s (13 deg/s) of yaw-rate error. ``r_weights = (20, 20, 20, 20)`` on the per-step moves:
a move of 0.1 (5 % of the range) in one 20 ms step costs as much as 0.45 ft/s of error for one
step. ``eps_x = 1e-3`` (regulariser on all states, deviations from target), ``eps_u = 1e-6``.
With these the hover model tracks 10 ft/s u, 5 ft/s v, -3 ft/s w and 0.3 rad/s r steps inside
[-1, 1] (tests/test_mpc.py).
"""

from __future__ import annotations

import dataclasses
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.linalg as sla
import scipy.sparse as sp

from autopilot.lib.model import ESTIMABLE, NU, NX, R50Params, S, system_matrices

NY = 4
#: Tracked outputs y = C x: u, v, w (ft/s), r (rad/s).
OUTPUT_STATES: tuple[int, ...] = (S.u, S.v, S.w, S.r)

DEFAULT_Q: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 20.0)
DEFAULT_R: tuple[float, float, float, float] = (20.0, 20.0, 20.0, 20.0)

_ACCEPTED = {osqp.SolverStatus.OSQP_SOLVED}
_INACCURATE = osqp.SolverStatus.OSQP_SOLVED_INACCURATE


def output_matrix() -> np.ndarray:
    """C (4 x 13) selecting y = [u, v, w, r]."""
    C = np.zeros((NY, NX))
    for i, s in enumerate(OUTPUT_STATES):
        C[i, s] = 1.0
    return C


def discretise(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]."""
    nx, nu = B.shape
    M = np.zeros((nx + nu, nx + nu))
    M[:nx, :nx] = A
    M[:nx, nx:] = B
    E = sla.expm(M * dt)
    return E[:nx, :nx], E[:nx, nx:]


def dare_doubling(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    tol: float = 1e-13,
    max_iter: int = 60,
) -> np.ndarray | None:
    """Stabilising DARE solution by the structured doubling algorithm (None if not converged).

    Faster than :func:`scipy.linalg.solve_discrete_are` at this size (tests/bench/bench_mpc.py
    times both) and equal to it to round-off (tests/test_mpc.py); an option, the default is
    SciPy's solver.
    """
    n = A.shape[0]
    eye = np.eye(n)
    G = B @ np.linalg.solve(R, B.T)
    H = Q.copy()
    Ak = A.copy()
    for _ in range(max_iter):
        W = eye + G @ H
        WA = np.linalg.solve(W, Ak)
        G_new = G + Ak @ np.linalg.solve(W, G) @ Ak.T
        H_new = H + Ak.T @ H @ WA
        Ak = Ak @ WA
        if not np.all(np.isfinite(H_new)):
            return None
        done = np.linalg.norm(H_new - H, 1) <= tol * max(1.0, float(np.linalg.norm(H_new, 1)))
        G, H = G_new, H_new
        if done:
            return 0.5 * (H + H.T)
    return None


@dataclass(frozen=True)
class MPCResult:
    """One control cycle's outcome (the baseline controller returns it too).

    u: (4,) the move to apply, [d_lat d_lon d_ped d_col], clipped to [-1, 1] (and to the rate
       bound when set).
    status: the solver's status string ("solved", "solved inaccurate", "maximum iterations
       reached", "run time limit reached", ...; "baseline" for the baseline controller).
    iterations: ADMM iterations of this solve.
    solve_time_s: wall time of the whole solve() call (vector update + OSQP solve), s.
    from_fallback: True when u comes from the shifted previous plan (solve not accepted).
    handover: True once ``consecutive_failures >= max_failures``.
    consecutive_failures: consecutive solves not accepted, including this one.
    """

    u: np.ndarray
    status: str
    iterations: int
    solve_time_s: float
    from_fallback: bool
    handover: bool
    consecutive_failures: int


@dataclass(frozen=True)
class ModelData:
    """Everything derived from one parameter estimate (and the weights)."""

    key: tuple
    Ad: np.ndarray  # (13, 13)
    Bd: np.ndarray  # (13, 4)
    Pf: np.ndarray  # (17, 17) terminal cost on [x_N; u_{M-1}] (augmented DARE)
    target_map: np.ndarray  # (17, 17) pinv of [[I - Ad, -Bd], [C, 0]]
    Qx: np.ndarray  # (13, 13) stage weight used in the DARE
    Ra: np.ndarray  # (4, 4) move weight used in the DARE
    K: np.ndarray  # (4, 17) LQR gain of the augmented DARE: du = -K [x - x_ss; u_prev - u_ss]

    def target(self, d: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = self.target_map @ np.concatenate([d, r])
        return s[:NX], s[NX:]

    def dare_residual(self) -> float:
        """Relative residual of the DARE that Pf solves (about 1e-12 when solved)."""
        Aa, Ba, Qa = _augmented(self.Ad, self.Bd, self.Qx, self.Pf.shape[0] - NX)
        P, R = self.Pf, self.Ra
        BtPA = Ba.T @ P @ Aa
        res = Aa.T @ P @ Aa - P - BtPA.T @ np.linalg.solve(R + Ba.T @ P @ Ba, BtPA) + Qa
        return float(np.linalg.norm(res) / max(1.0, float(np.linalg.norm(P))))


EPS_U = 1e-6


def _augmented(Ad, Bd, Qx, nu):
    nx = Ad.shape[0]
    Aa = np.block([[Ad, Bd], [np.zeros((nu, nx)), np.eye(nu)]])
    Ba = np.vstack([Bd, np.eye(nu)])
    Qa = sla.block_diag(Qx, EPS_U * np.eye(nu))
    return Aa, Ba, Qa


class _Pattern:
    """A CSC matrix whose sparsity pattern is fixed by named blocks, not by their values.

    ``add(kind, mask, placements)`` registers the entries ``mask`` (bool, m x n) of a block placed
    at each (row, col) offset; ``data(values)`` turns ``{kind: (m, n) array}`` into the CSC data
    vector in the fixed order (entries that coincide are summed), so a matrix with new values is
    pushed with ``prob.update(Px=...)`` / ``Ax=``. ``upper=True`` keeps the upper triangle (OSQP's
    P).
    """

    def __init__(self, shape: tuple[int, int], upper: bool = False):
        self.shape = shape
        self.upper = upper
        self._kinds: list[tuple[str, np.ndarray, int]] = []  # (kind, mask, n placements)
        self._rows: list[np.ndarray] = []
        self._cols: list[np.ndarray] = []

    def add(self, kind: str, mask: np.ndarray, placements: Sequence[tuple[int, int]]) -> None:
        if not placements:
            return
        mask = np.asarray(mask, dtype=bool)
        mr, mc = np.nonzero(mask)
        offs = np.asarray(placements, dtype=np.int64)
        self._kinds.append((kind, mask, len(placements)))
        self._rows.append((offs[:, :1] + mr[None, :]).ravel())
        self._cols.append((offs[:, 1:] + mc[None, :]).ravel())

    def finalize(self) -> sp.csc_matrix:
        rows = np.concatenate(self._rows)
        cols = np.concatenate(self._cols)
        self._keep = rows <= cols if self.upper else np.ones(rows.size, dtype=bool)
        m, n = self.shape
        key = cols[self._keep] * m + rows[self._keep]
        uniq, self._inverse = np.unique(key, return_inverse=True)
        self.nnz = uniq.size
        indices = (uniq % m).astype(np.int64)
        counts = np.bincount(uniq // m, minlength=n)
        indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self._indices, self._indptr = indices, indptr
        return self.matrix(np.ones(self.nnz))

    def matrix(self, data: np.ndarray) -> sp.csc_matrix:
        M = sp.csc_matrix((data, self._indices.copy(), self._indptr.copy()), shape=self.shape)
        M.has_sorted_indices = True
        return M

    def data(self, values: dict[str, np.ndarray]) -> np.ndarray:
        parts = [np.tile(np.asarray(values[k])[mask], reps) for k, mask, reps in self._kinds]
        vals = np.concatenate(parts)[self._keep]
        return np.bincount(self._inverse, weights=vals, minlength=self.nnz)


_PARAM_FIELDS = tuple(f.name for f in dataclasses.fields(R50Params))


def _params_key(p: R50Params) -> tuple[float, ...]:
    """The derivatives as a flat tuple (dataclasses.astuple deep-copies, far slower)."""
    return tuple(getattr(p, n) for n in _PARAM_FIELDS)


class AdaptiveMPC:
    """Linear MPC on OSQP whose model is replaced in place every cycle (see the module docstring).

    Args:
        params: the initial model (belief), e.g. ``autopilot.lib.model.load("hover")``.
        dt: control period, s (50 Hz default).
        hp, hu, hw: prediction horizon, control horizon (None: = hp), output-window start.
        q_weights: output error weights on (u, v, w, r).
        r_weights: move weights on (d_lat, d_lon, d_ped, d_col) per step.
        du_max: input-rate bound per step (scalar or (4,)); None: unbounded.
        max_iter, time_limit_s: OSQP effort caps of every solve.
        max_failures: consecutive non-accepted solves after which results say ``handover``.
        disturbance_gain: gain of the one-step prediction-error disturbance estimate (0: off).
        eps_x: regulariser on all 13 states in the stage cost and DARE.
        riccati: "scipy" (scipy.linalg.solve_discrete_are) or "doubling" (faster, same answer).
        accept_inaccurate: accept OSQP's "solved inaccurate" as a success.
        eps_abs, eps_rel: OSQP tolerances.
    """

    def __init__(
        self,
        params: R50Params,
        dt: float = 0.02,
        hp: int = 25,
        hu: int | None = None,
        hw: int = 1,
        q_weights: Sequence[float] = DEFAULT_Q,
        r_weights: Sequence[float] = DEFAULT_R,
        du_max: float | Sequence[float] | None = None,
        max_iter: int = 400,
        time_limit_s: float = 0.010,
        max_failures: int = 5,
        disturbance_gain: float = 0.2,
        eps_x: float = 1e-3,
        riccati: str = "scipy",
        accept_inaccurate: bool = True,
        eps_abs: float = 1e-3,
        eps_rel: float = 1e-3,
        model_cache_size: int = 8,
    ):
        if dt <= 0:
            raise ValueError(f"dt must be positive, got {dt}")
        if riccati not in ("scipy", "doubling"):
            raise ValueError(f"riccati must be 'scipy' or 'doubling', got {riccati!r}")
        if max_failures < 1:
            raise ValueError(f"max_failures must be >= 1, got {max_failures}")
        if not 0.0 <= disturbance_gain <= 1.0:
            raise ValueError(f"disturbance_gain must be in [0, 1], got {disturbance_gain}")
        self.dt = float(dt)
        self.max_failures = int(max_failures)
        self.disturbance_gain = float(disturbance_gain)
        self.eps_x = float(eps_x)
        self.riccati = riccati
        self.accept_inaccurate = bool(accept_inaccurate)
        self.C = output_matrix()
        self._settings = dict(
            max_iter=int(max_iter),
            time_limit=float(time_limit_s),
            eps_abs=float(eps_abs),
            eps_rel=float(eps_rel),
            warm_starting=True,
            polishing=False,
            verbose=False,
            check_termination=5,
            adaptive_rho_interval=25,
            # No Ruiz scaling: with it, every Px/Ax update re-scales the problem and the warm
            # start no longer matches (pushing *identical* matrices every cycle took the mean
            # iteration count from 13 to 79 and 17 % of solves past 200 iterations); without it,
            # model updates cost the warm start nothing (tests/bench/bench_mpc.py).
            scaling=0,
        )
        self._cache: OrderedDict[tuple, ModelData] = OrderedDict()
        self._cache_size = int(model_cache_size)
        self._set_horizons(hp, hu, hw)
        self._set_weights(q_weights, r_weights)
        self._set_rate(du_max)
        self.params = params
        self.model = self._model_data(params)
        self.reset()
        self._setup()

    # ------------------------------------------------------------------ configuration
    def _set_horizons(self, hp: int, hu: int | None, hw: int) -> None:
        hu = hp if hu is None else hu
        if not (hp >= 1 and 1 <= hu <= hp and 1 <= hw <= hp):
            raise ValueError(f"need hp >= 1, 1 <= hu <= hp, 1 <= hw <= hp; got {hp}, {hu}, {hw}")
        self.hp, self.hu, self.hw = int(hp), int(hu), int(hw)

    def _set_weights(self, q_weights: Sequence[float] | np.ndarray,
                     r_weights: Sequence[float] | np.ndarray) -> None:
        q = np.asarray(q_weights, dtype=float)
        r = np.asarray(r_weights, dtype=float)
        if q.shape != (NY,) or r.shape != (NU,) or np.any(q < 0) or np.any(r <= 0):
            raise ValueError("q_weights: 4 values >= 0; r_weights: 4 values > 0")
        self.q_weights, self.r_weights = q, r
        self.Qx = self.C.T @ np.diag(q) @ self.C + self.eps_x * np.eye(NX)
        self.R = np.diag(r)

    def _set_rate(self, du_max: float | Sequence[float] | None) -> None:
        if du_max is None:
            self.du_max = None
            return
        du = np.broadcast_to(np.asarray(du_max, dtype=float), (NU,)).copy()
        if np.any(du <= 0):
            raise ValueError(f"du_max must be positive, got {du_max}")
        self.du_max = du

    # ------------------------------------------------------------------ decision vector
    @property
    def n_z(self) -> int:
        return NX * (self.hp + 1) + NU * self.hu

    def x_slice(self, k: int) -> slice:
        """Slice of x_k (k = 0..Hp) in the decision vector."""
        return slice(NX * k, NX * (k + 1))

    def u_slice(self, j: int) -> slice:
        """Slice of u_j (j = 0..Hu-1) in the decision vector."""
        o = NX * (self.hp + 1) + NU * j
        return slice(o, o + NU)

    @property
    def _u_all(self) -> slice:
        return slice(NX * (self.hp + 1), self.n_z)

    # ------------------------------------------------------------------ model data
    def _model_data(self, params: R50Params) -> ModelData:
        key = _params_key(params)
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        A, B = system_matrices(params)
        Ad, Bd = discretise(A, B, self.dt)
        Aa, Ba, Qa = _augmented(Ad, Bd, self.Qx, NU)
        Pf = None
        if self.riccati == "doubling":
            Pf = dare_doubling(Aa, Ba, Qa, self.R)
        if Pf is None:
            Pf = sla.solve_discrete_are(Aa, Ba, Qa, self.R)
            Pf = 0.5 * (Pf + Pf.T)
        T = np.block([[np.eye(NX) - Ad, -Bd], [self.C, np.zeros((NY, NU))]])
        K = np.linalg.solve(self.R + Ba.T @ Pf @ Ba, Ba.T @ Pf @ Aa)
        data = ModelData(key, Ad, Bd, Pf, np.linalg.pinv(T), self.Qx.copy(), self.R.copy(), K)
        self._cache[key] = data
        while len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return data

    # ------------------------------------------------------------------ QP structure
    def _build_patterns(self) -> None:
        N, M, hw = self.hp, self.hu, self.hw
        nz = self.n_z
        ux = NX * (N + 1)  # offset of u_0
        dense_x = np.ones((NX, NX), dtype=bool)
        dense_xu = np.ones((NX, NU), dtype=bool)
        diag_x = np.eye(NX, dtype=bool)
        diag_u = np.eye(NU, dtype=bool)

        # Hessian (upper triangle): stage, terminal, moves.
        Pp = _Pattern((nz, nz), upper=True)
        Pp.add("Qx", diag_x, [(NX * k, NX * k) for k in range(hw, N)])
        xN, uL = NX * N, ux + NU * (M - 1)
        Pp.add("Pxx", dense_x, [(xN, xN)])
        Pp.add("Pxu", dense_xu, [(xN, uL)])
        Pp.add("Pux", dense_xu.T, [(uL, xN)])
        Pp.add("Puu", np.ones((NU, NU), dtype=bool), [(uL, uL)])
        # D^T blockdiag(R) D: R on each u_j from du_j, R on u_{j-1} and -R off-diagonal from
        # du_j (j >= 1).
        Pp.add("R", diag_u, [(ux + NU * j, ux + NU * j) for j in range(M)])
        Pp.add("R", diag_u, [(ux + NU * (j - 1), ux + NU * (j - 1)) for j in range(1, M)])
        Pp.add("-R", diag_u, [(ux + NU * j, ux + NU * (j - 1)) for j in range(1, M)])
        Pp.add("-R", diag_u, [(ux + NU * (j - 1), ux + NU * j) for j in range(1, M)])

        # Constraints: equalities (initial + dynamics), input bounds, rate bounds.
        n_eq = NX * (N + 1)
        m = n_eq + 2 * NU * M
        Ap = _Pattern((m, nz))
        Ap.add("I", diag_x, [(NX * k, NX * k) for k in range(N + 1)])
        Ap.add("-Ad", dense_x, [(NX * (k + 1), NX * k) for k in range(N)])
        Ap.add("-Bd", dense_xu, [(NX * (k + 1), ux + NU * min(k, M - 1)) for k in range(N)])
        Ap.add("Iu", diag_u, [(n_eq + NU * j, ux + NU * j) for j in range(M)])
        r0 = n_eq + NU * M
        Ap.add("Iu", diag_u, [(r0 + NU * j, ux + NU * j) for j in range(M)])
        Ap.add("-Iu", diag_u, [(r0 + NU * j, ux + NU * (j - 1)) for j in range(1, M)])
        Pp.finalize()
        Ap.finalize()
        self._Ppat, self._Apat = Pp, Ap
        self._n_eq, self._m = n_eq, m
        self._rows_box = slice(n_eq, n_eq + NU * M)
        self._rows_rate = slice(r0, m)

    def _P_values(self, md: ModelData) -> np.ndarray:
        Pf = md.Pf
        return self._Ppat.data({
            "Qx": self.Qx, "Pxx": Pf[:NX, :NX], "Pxu": Pf[:NX, NX:], "Pux": Pf[NX:, :NX],
            "Puu": Pf[NX:, NX:], "R": self.R, "-R": -self.R,
        })

    def _A_values(self, md: ModelData) -> np.ndarray:
        return self._Apat.data({
            "I": np.eye(NX), "-Ad": -md.Ad, "-Bd": -md.Bd, "Iu": np.eye(NU), "-Iu": -np.eye(NU),
        })

    def _setup(self) -> None:
        """Build the fixed-pattern QP and set OSQP up (construction and :meth:`retune` only)."""
        self._build_patterns()
        P = self._Ppat.matrix(self._P_values(self.model))
        A = self._Apat.matrix(self._A_values(self.model))
        q, lo, hi = self._vectors(np.zeros(NX), np.zeros(NU), np.zeros(NY))
        self.prob = osqp.OSQP()
        self.prob.setup(P, q, A, lo, hi, **self._settings)
        self._plan: np.ndarray | None = None  # the last accepted input plan (hu, NU)
        self._plan_age = 0

    def _vectors(self, x: np.ndarray, u_prev: np.ndarray, r: np.ndarray):
        md = self.model
        x_ss, u_ss = md.target(self.d_hat, r)
        self.x_ss, self.u_ss = x_ss, u_ss
        q = np.zeros(self.n_z)
        qx = -self.Qx @ x_ss
        for k in range(self.hw, self.hp):
            q[self.x_slice(k)] = qx
        ref = np.concatenate([x_ss, u_ss])
        qf = -md.Pf @ ref
        q[self.x_slice(self.hp)] += qf[:NX]
        q[self.u_slice(self.hu - 1)] += qf[NX:]
        q[self.u_slice(0)] += -self.R @ u_prev

        lo = np.empty(self._m)
        hi = np.empty(self._m)
        lo[:NX] = hi[:NX] = x
        lo[NX:self._n_eq] = hi[NX:self._n_eq] = np.tile(self.d_hat, self.hp)
        lo[self._rows_box], hi[self._rows_box] = -1.0, 1.0
        du = np.full(NU, np.inf) if self.du_max is None else self.du_max
        rate_lo = np.tile(-du, self.hu)
        rate_hi = np.tile(du, self.hu)
        rate_lo[:NU] += u_prev
        rate_hi[:NU] += u_prev
        lo[self._rows_rate], hi[self._rows_rate] = rate_lo, rate_hi
        return q, lo, hi

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Forget the disturbance estimate, plan and failure count (e.g. after a handover)."""
        self.d_hat = np.zeros(NX)
        self._x_last: np.ndarray | None = None
        self._plan = None
        self._plan_age = 0
        self.consecutive_failures = 0
        self.x_ss, self.u_ss = np.zeros(NX), np.zeros(NU)

    def update_model(self, params: R50Params) -> bool:
        """Push the model of ``params`` into the existing OSQP problem (no setup).

        Rebuilds Ad, Bd (ZOH), the Riccati terminal cost and the target map (cached by the
        parameter tuple) and updates ``Px``/``Ax`` in place. Returns False (and does nothing)
        when the parameters are those already in use.
        """
        if _params_key(params) == self.model.key:
            return False
        self.params = params
        self.model = self._model_data(params)
        self.prob.update(Px=self._P_values(self.model), Ax=self._A_values(self.model))
        return True

    def update_theta(self, theta: Sequence[float] | np.ndarray,
                     names: Sequence[str] = ESTIMABLE) -> bool:
        """:meth:`update_model` from an estimate vector of the named parameters."""
        return self.update_model(self.params.with_theta(names, theta))

    def retune(
        self,
        q_weights: Sequence[float] | None = None,
        r_weights: Sequence[float] | None = None,
        hp: int | None = None,
        hu: int | None = None,
        hw: int | None = None,
        du_max: float | Sequence[float] | None | str = "keep",
        max_iter: int | None = None,
        time_limit_s: float | None = None,
    ) -> None:
        """Change weights, horizons, rate bound or effort caps in flight.

        Weights are pushed in place (same pattern); a horizon change rebuilds the QP and sets
        OSQP up again (rare). ``du_max="keep"`` leaves the rate bound, None removes it. The
        disturbance estimate and failure count survive; the fall-back plan survives unless the
        horizons change.
        """
        if max_iter is not None:
            self._settings["max_iter"] = int(max_iter)
        if time_limit_s is not None:
            self._settings["time_limit"] = float(time_limit_s)
        if max_iter is not None or time_limit_s is not None:
            self.prob.update_settings(
                max_iter=self._settings["max_iter"], time_limit=self._settings["time_limit"]
            )
        if isinstance(du_max, str):
            if du_max != "keep":
                raise ValueError(f"du_max: a bound, None or 'keep', not {du_max!r}")
        else:
            self._set_rate(du_max)
        weights_changed = q_weights is not None or r_weights is not None
        if weights_changed:
            self._set_weights(
                self.q_weights if q_weights is None else q_weights,
                self.r_weights if r_weights is None else r_weights,
            )
            self._cache.clear()
            self.model = self._model_data(self.params)
        new_hp = self.hp if hp is None else int(hp)
        if hu is not None:
            new_hu = int(hu)
        elif self.hu == self.hp:
            new_hu = new_hp  # hu followed hp: keep following it
        else:
            new_hu = min(self.hu, new_hp)
        new_h = (new_hp, new_hu, self.hw if hw is None else int(hw))
        if new_h != (self.hp, self.hu, self.hw):
            self._set_horizons(*new_h)
            self._setup()
        elif weights_changed:
            self.prob.update(Px=self._P_values(self.model))

    def solve(self, x: np.ndarray, u_prev: np.ndarray, setpoint: np.ndarray) -> MPCResult:
        """One control cycle: state ``x`` (13,), applied input ``u_prev`` (4,), ``setpoint``
        ``[u_fps, v_fps, w_fps, r_radps]`` -> :class:`MPCResult`."""
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=float).reshape(NX)
        u_prev = np.clip(np.asarray(u_prev, dtype=float).reshape(NU), -1.0, 1.0)
        r = np.asarray(setpoint, dtype=float).reshape(NY)
        md = self.model
        if self._x_last is not None and self.disturbance_gain > 0.0:
            innov = x - md.Ad @ self._x_last - md.Bd @ u_prev
            self.d_hat = self.d_hat + self.disturbance_gain * (innov - self.d_hat)
        self._x_last = x.copy()

        q, lo, hi = self._vectors(x, u_prev, r)
        self.prob.update(q=q, l=lo, u=hi)
        res = self.prob.solve(raise_error=False)
        self.last_info = res.info  # OSQP's info of the last solve (solve_time, update_time, ...)
        status_val = res.info.status_val
        ok = status_val in _ACCEPTED or (self.accept_inaccurate and status_val == _INACCURATE)
        z = np.array(res.x, copy=True) if ok else None
        if z is not None and not np.all(np.isfinite(z)):
            ok = False
        if ok:
            assert z is not None  # accepted: the solution, finite
            self._plan = z[self._u_all].reshape(self.hu, NU)
            self._plan_age = 0
            self.consecutive_failures = 0
            u = self._plan[0]
        else:
            self.consecutive_failures += 1
            if self._plan is None:
                u = self.lqr_move(x, u_prev)
            else:
                self._plan_age += 1
                u = self._plan[min(self._plan_age, self.hu - 1)]
        u = np.clip(u, -1.0, 1.0)
        if self.du_max is not None:
            u = np.clip(u, u_prev - self.du_max, u_prev + self.du_max)
        return MPCResult(
            u=u.copy(),
            status=str(res.info.status),
            iterations=int(res.info.iter),
            solve_time_s=time.perf_counter() - t0,
            from_fallback=not ok,
            handover=self.consecutive_failures >= self.max_failures,
            consecutive_failures=self.consecutive_failures,
        )

    def lqr_move(self, x: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The terminal-cost LQR law ``u = u_prev - K [x - x_ss; u_prev - u_ss]`` (unclipped).

        The fall-back when no plan exists yet (first cycle, after a horizon retune): it is the
        unconstrained optimum of the same cost when Hu = Hp, and it stabilises the current model.
        Uses the target of the last :meth:`solve`.
        """
        md = self.model
        xi = np.concatenate([x - self.x_ss, u_prev - self.u_ss])
        return u_prev - md.K @ xi

    @property
    def solver(self) -> osqp.OSQP:
        """The OSQP problem object (the same object across model updates)."""
        return self.prob
