"""Adaptive linear MPC for the R-50 on OSQP (Castillo 2008, eq. 45), model pushed in place.

The controller tracks body-frame setpoints of ``y = C x = [u, v, w, r]`` (ft/s, ft/s, ft/s, rad/s)
with the four normalised inputs ``[d_lat, d_lon, d_ped, d_col]`` in [-1, 1]. Every cycle the
adaptive loop may hand it a new parameter estimate (:meth:`AdaptiveMPC.update_model`); the new
discrete model, terminal cost and steady-state target map are condensed into a QP in the inputs
alone and pushed into the *existing* OSQP problem (``prob.update(Px=...)``). Setup is never called
again in the loop.

Model and discretisation
------------------------
``x' = A(theta) x + B(theta) u`` from :func:`lib.model.system_matrices`, discretised by an exact
zero-order hold: ``expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]``. Prediction model::

    x_{k+1} = Ad x_k + Bd u_k + d                                   (d: disturbance estimate)

Offset-free tracking: steady-state target **and** state-disturbance estimate
---------------------------------------------------------------------------
Both mechanisms are used (``disturbance_gain=0`` switches the estimate off):

* ``d`` (13,) is a filtered one-step prediction error of the current model,
  ``d <- d + L (x_k - Ad x_{k-1} - Bd u_{k-1} - d)`` with gain ``L = disturbance_gain`` (one
  for every row, or one per state row)
  (the state is measured in full, so an *output* disturbance would be identically zero; the
  prediction error is its state-space equivalent). With the right model ``d`` stays 0. The
  gain is the estimate's bandwidth, and what it lets through of the estimated state's noise: the
  one-step prediction error of a filtered velocity is its step-to-step change, and ``d`` on a
  velocity row is an acceleration held over the whole horizon, so the target and the first move
  follow that noise at about ``L`` times its size every cycle. On the R-50 this is most of the
  commands' cycle-to-cycle chatter (``python3 tests/bench/bench_smoothness.py --sources``); a
  lower gain smooths them, but answers a model error more slowly, and the command noise it
  removes is also what excited the parameters before a fault was suspected. The flight core
  can lower it on the horizontal velocities' rows only, in nominal flight only
  (:func:`disturbance_gains`, ``CoreConfig.disturbance_gain_xy``, ``MPC_DIST_GAIN_XY``): the
  cyclics' chatter comes from those rows, the vertical row's gain is what a loss of collective
  effectiveness is found by, and a fault's model error is rejected at the default.
* The target ``(x_ss, u_ss)`` solves, for the current model and ``d``, the 17 x 17 system::

      [ I - Ad   -Bd ] [x_ss]   [d]
      [   C       0  ] [u_ss] = [r]

  by an LU solve (``T^{-1}``, the pseudo-inverse should it be singular); on the R-50 hover model it
  is square and non-singular (cond ~ 300), so the solution is exact. ``T^{-1}`` is part of the
  model data recomputed on :meth:`~AdaptiveMPC.update_model` and folded into ``F`` below. The
  target is not clipped: a setpoint whose ``u_ss`` is outside [-1, 1] is unreachable and the MPC
  settles at the best bounded compromise.

Every cost term is in deviations from this target, so at a closed-loop steady state the only
equilibrium of the (unconstrained) controller is ``y = r``.

The QP
------
Horizons: prediction ``Hp = N``, output window start ``Hw >= 1``, and the free inputs: by default
one per step up to ``DEFAULT_HU_MAX = 25`` steps (``Hu = min(Hp, 25)``, every step free at the
default Hp = 25); ``hu = M`` holds the input after step ``M - 1`` (the classical control
horizon) and ``blocks = (L_0, L_1, ...)`` holds input ``v_b`` for ``L_b`` steps (move blocking;
the last block runs to the end of the horizon). With ``u_j = v_{b(j)}`` and ``u_{-1} = u_prev``::

    min   sum_{k=Hw}^{N-1} |x_k - x_ss|^2_Qx  +  |[x_N - x_ss; u_{N-1} - u_ss]|^2_Pf
        + sum_{j=0}^{N-1} c_j |u_j - u_{j-1}|^2_R
    s.t.  x_0 = x
          x_{k+1} = Ad x_k + Bd u_k + d          k = 0 .. N-1
          -1 <= v_b <= 1                          every block
          -du_max <= v_b - v_{b-1} <= du_max      every block (v_{-1} = u_prev; rows always
                                                  present, +-inf when du_max is None)

(inside a block the moves are zero, so the move cost and the rate bound act at block starts;
there the weight's factor is ``c = 2 / (L_{b-1} + L_b)`` with ``L_{-1} = 1``, :func:`move_scale`:
the per-step move cost charges a change spread as a ramp over ``m`` steps ``|du|^2 R / m``, and a
blocked plan, which can only jump between held inputs, is charged the same for the jump across
the steps between the blocks' centres; every step free, ``c = 1``. Unscaled, a long block's
moves cost as much as one step's and the plan is slow to move: at MPC_R 200 the nominal mission's
rms path error was 23 % above the unblocked one's, scaled it is 0.5 % below).
``Qx = C^T Q C + eps_x I`` (``Q = diag(q_weights)``; since ``C x_ss = r``, the first sum is
eq. 45's output error ``|y_k - r|^2_Q`` plus a small regulariser ``eps_x`` on the unmeasured
states), ``R = diag(r_weights)`` weighs the moves (eq. 45's delta-u term) and ``Pf`` (17 x 17) is
the stabilising solution of the discrete algebraic Riccati equation of the *current* model
augmented with the previous input, ``xi = [x; u_prev]``, input ``du``::

    Aa = [[Ad, Bd], [0, I]],  Ba = [[Bd], [I]],  Qa = blockdiag(Qx, eps_u I),  Ra = R

so ``|xi_N|^2_Pf`` is the infinite-horizon cost-to-go of the same stage cost under the LQR tail
(with every step free the unconstrained MPC equals that LQR, :meth:`AdaptiveMPC.lqr_move`). The
hover model is open-loop unstable and an ``Xu = +3`` fault adds a real mode near +3 rad/s: the
terminal cost is what keeps a 0.5 s horizon stabilising.

Condensed form: the states eliminated
-------------------------------------
The dynamics are solved forward, ``x_k = Phi_k x + Psi_k d + S_k v`` with ``Phi_k = Ad^k``,
``Psi_k = sum_{i<k} Ad^i`` and ``S_k`` the response to the free inputs ``v`` (4 per block). Half
the cost is then ``1/2 v^T H v + v^T F w + const`` with the data vector ``w = [x; d; r; u_prev]``
(34)::

    H = sum_k S_k^T Qx S_k + St^T Pf St + D^T blockdiag(c_b R) D   St = [S_N; E_last]
    F = sum_k S_k^T Qx [Phi_k, Psi_k - X_d, -X_r, 0] + St^T Pf G_N - c_0 D^T R_b [0 0 0 E_0]

where ``[x_ss; u_ss] = T^{-1} [d; r]`` (``X_d``, ``X_r`` its state rows), ``D`` the block-difference
matrix, ``R_b = blockdiag(R)`` and ``E_last``, ``E_0`` select the last and first block. ``H``
and ``F`` depend on the model and the weights only: they are rebuilt on
:meth:`~AdaptiveMPC.update_model` (:func:`autopilot.condense.condense`: one input per step by a
backward recursion of the cost-to-go weights, ``O(N)`` small products instead of the sums of
``S_k^T Qx S_k``; then ``E^T H E``, ``E^T F`` for the blocks, ``u = E v``), and a cycle costs one
matrix-vector product ``q = F w``.

OSQP form: ``min 1/2 v^T P v + q^T v  s.t.  l <= A v <= u`` with ``P = H`` (its upper triangle,
structurally dense), ``q = F w``, and the constant ``A = [I; D]`` (input bounds, then move
bounds). A new model is a new ``Px`` vector in the same order (``prob.update(Px=...)``, no setup);
``l``, ``u`` change only through ``u_prev`` in the first move row when a rate bound is set.
:meth:`AdaptiveMPC.qp` returns the QP of the last solve as OSQP got it.

The terminal cost: a warm Riccati solve
---------------------------------------
A model update moves the DARE's solution a little, so it is found by Newton-Kleinman (Hewer)
iterations from the previous model's ``Pf`` (:func:`dare_newton`: the gain of the current
iterate, then the Stein equation of its closed loop by Smith's doubling); convergence is
quadratic: one to three steps, to riccati.NEWTON_TOL and MAX_RESIDUAL (2e-4 of SciPy's; each
iterate is the cost of a stabilising gain, a stabilising terminal cost). When the old gain does
not stabilise the new model (a large jump such as Ac -> 5) the Stein sum diverges and the
structured doubling algorithm solves from scratch (:func:`dare_doubling`; the solvers live in
:mod:`autopilot.riccati`); an answer from either
that does not converge, or leaves a relative DARE residual above that, falls through to
:func:`scipy.linalg.solve_discrete_are` (:func:`solve_dare`; ``ModelData.riccati`` says which
one answered). ``riccati="doubling"`` or ``"scipy"`` start further down that chain. With
``terminal_radius`` a model that close to the one the DARE was solved for keeps that ``Pf``.

Which updates are worth making
------------------------------
:meth:`AdaptiveMPC.first_move_change` predicts how far a rebuild would move the first move;
the flight core skips an update below ``CoreConfig.adapt_move_tol`` (:mod:`autopilot.first_move`).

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
and no Ruiz scaling (``scaling=0``: a scaled problem is re-scaled on every ``Px`` update and the
warm start stops matching it). The condensed QP has ``4 Hu`` variables and ``8 Hu`` constraint
rows (100 and 200 at Hp = 25) against ``13 (Hp + 1) + 4 Hu`` variables with the states kept, and
a cycle builds one vector. A model update costs the discretisation (one 17 x 17 exponential,
the estimator's scaling and squaring: scipy's ``expm`` to 2e-10, at half its cost), the
warm Riccati solve, the LU solve of the target system, the condensation (a batched power and a
backward recursion over the horizon) and OSQP's refactorisation of the new ``P``; ``python3
tests/bench/bench_mpc.py`` times them. Move blocking (``blocks=``) shrinks the QP several-fold and
every per-update cost with it, and changes the closed loop a little (the held tail plans
differently). ``blocks="auto"`` (:func:`auto_blocks`: held 1, 1, 1, 2, 2, 3, 4 steps, then the
rest of the horizon; 32 variables at Hp = 25; ``CoreConfig.blocks="auto"`` in the flight core)
solves about 3x cheaper than every step free and refactors OSQP's P about 4x cheaper; it is
the flight core's default (CoreConfig.blocks has the fault cases flown both ways), while this
class's stays every step free (the unconstrained MPC is then the terminal LQR).
On matrices this small a multithreaded BLAS is several times slower under load, hence
``OPENBLAS_NUM_THREADS=1`` (set in autopilot/__init__.py).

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
from typing import Any

import numpy as np
import osqp
import scipy.linalg as sla
import scipy.sparse as sp

from autopilot.condense import (
    GATHER_MAX_BLOCKS,
    NWM,
    GatherCondensation,
    block_expansion,
    block_sum,
    condense,
    mirror_index,
)
from autopilot.estimation.filters import _Expm
from autopilot.first_move import _PARAM_FIELDS, FirstMoveGate
from autopilot.lib.fastnum import all_finite
from autopilot.lib.model import ESTIMABLE, NU, NX, R50Params, S, system_matrices
from autopilot.riccati import (  # noqa: F401  (re-exported: the solvers' old home)
    RICCATI,
    dare_doubling,
    dare_newton,
    dare_residual,
    solve_dare,
    stein_doubling,
)

NY = 4
#: Tracked outputs y = C x: u, v, w (ft/s), r (rad/s).
OUTPUT_STATES: tuple[int, ...] = (S.u, S.v, S.w, S.r)

DEFAULT_Q: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 20.0)
DEFAULT_R: tuple[float, float, float, float] = (20.0, 20.0, 20.0, 20.0)
#: the offset-free disturbance estimate's gain per cycle (module docstring)
DEFAULT_DISTURBANCE_GAIN = 0.2


#: Default control horizon: every step free up to this many, held after (longer horizons keep
#: the condensed QP at 4 * DEFAULT_HU_MAX variables; its cost grows with their cube).
DEFAULT_HU_MAX = 25

#: ``blocks="auto"``: free inputs held for these many steps first (those that fit the horizon),
#: the last one to the end of the horizon: 8 free inputs, 32 QP variables, at Hp = 25.
AUTO_BLOCK_HEAD: tuple[int, ...] = (1, 1, 1, 2, 2, 3, 4)


def move_scale(blocks: Sequence[int]) -> np.ndarray:
    """The move weight's factor at each block start, ``c_b = 2 / (L_{b-1} + L_b)`` (``L_{-1} = 1``,
    the applied input): a jump between two held inputs costs what the per-step move cost charges
    the same change spread over the steps between the blocks' centres (a ramp of ``m`` steps costs
    ``|du|^2 R / m``). All ones with every step free."""
    L = np.asarray(blocks, dtype=float)
    return 2.0 / (np.concatenate([[1.0], L[:-1]]) + L)


def auto_blocks(hp: int) -> tuple[int, ...]:
    """The move blocking of ``blocks="auto"`` for a horizon of ``hp`` steps (see
    AUTO_BLOCK_HEAD): the head's blocks that end before the horizon does, then the rest."""
    out: list[int] = []
    used = 0
    for length in AUTO_BLOCK_HEAD:
        if used + length >= hp:
            break
        out.append(length)
        used += length
    return (*out, hp - used)


_ACCEPTED = {osqp.SolverStatus.OSQP_SOLVED}
_INACCURATE = osqp.SolverStatus.OSQP_SOLVED_INACCURATE

NA = NX + NU  # augmented state [x; u_prev]
NW = NX + NX + NY + NU  # the data vector w = [x; d; r; u_prev] the linear cost is a map of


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
    """Everything derived from one parameter estimate (for the current weights and horizons)."""

    key: tuple
    Ad: np.ndarray  # (13, 13)
    Bd: np.ndarray  # (13, 4)
    Pf: np.ndarray  # (17, 17) terminal cost on [x_N; u_{N-1}] (augmented DARE)
    target_map: np.ndarray  # (17, 17) inverse of [[I - Ad, -Bd], [C, 0]]
    Qx: np.ndarray  # (13, 13) stage weight used in the DARE
    Ra: np.ndarray  # (4, 4) move weight used in the DARE
    K: np.ndarray  # (4, 17) LQR gain of the augmented DARE: du = -K [x - x_ss; u_prev - u_ss]
    H: np.ndarray  # (nv, nv) the condensed QP's Hessian (OSQP's P)
    F: np.ndarray  # (nv, 34) its linear term: q = F [x; d; r; u_prev]
    Px: np.ndarray  # H's upper triangle as OSQP's P data vector
    riccati: str  # the solver that produced Pf: "newton", "doubling" or "scipy"
    # CPU s of building it, by part: discretise, riccati, target, condense
    cost_s: dict[str, float] = dataclasses.field(default_factory=dict, compare=False)
    pf_key: tuple = ()  # the parameters whose DARE Pf solves (key, unless it was kept)

    def target(self, d: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = self.target_map @ np.concatenate([d, r])
        return s[:NX], s[NX:]

    def dare_residual(self) -> float:
        """Relative residual of the DARE that Pf solves (about 1e-12 when solved)."""
        Aa, Ba = _augmented(self.Ad, self.Bd)
        return dare_residual(Aa, Ba, _augmented_q(self.Qx), self.Ra, self.Pf)


EPS_U = 1e-6


def _augmented(Ad: np.ndarray, Bd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Aa = [[Ad, Bd], [0, I]], Ba = [[Bd], [I]] of the state augmented with the last input."""
    Aa = np.zeros((NA, NA))
    Aa[:NX, :NX] = Ad
    Aa[:NX, NX:] = Bd
    Aa[NX:, NX:] = np.eye(NU)
    Ba = np.zeros((NA, NU))
    Ba[:NX] = Bd
    Ba[NX:] = np.eye(NU)
    return Aa, Ba


def _augmented_q(Qx: np.ndarray) -> np.ndarray:
    Qa = np.zeros((NA, NA))
    Qa[:NX, :NX] = Qx
    Qa[NX:, NX:] = EPS_U * np.eye(NU)
    return Qa


def _gain(g: float | Sequence[float] | np.ndarray) -> float | np.ndarray:
    """A disturbance gain, validated: a number in [0, 1], or 13 of them (one per state row)."""
    try:
        a = np.asarray(g, dtype=float)
        ok = a.shape in ((), (NX,)) and bool(np.all((a >= 0.0) & (a <= 1.0)))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"disturbance_gain must be a number in [0, 1] or {NX} of them, got {g!r}")
    return float(a) if a.shape == () else a.copy()


def disturbance_gains(xy: float, rest: float = DEFAULT_DISTURBANCE_GAIN) -> float | np.ndarray:
    """The disturbance gain with ``xy`` on the horizontal velocities' rows (u, v) and ``rest``
    on the others (a plain number when they are equal)."""
    if xy == rest:
        return _gain(rest)
    g = np.full(NX, float(rest))
    g[[S.u, S.v]] = xy
    return _gain(g)


def _params_key(p: R50Params) -> tuple[float, ...]:
    """The derivatives as a flat tuple (dataclasses.astuple deep-copies, far slower)."""
    return tuple(getattr(p, n) for n in _PARAM_FIELDS)


class AdaptiveMPC(FirstMoveGate):
    """Linear MPC on OSQP whose model is replaced in place (see the module docstring).

    Args:
        params: the initial model (belief), e.g. ``autopilot.lib.model.load("hover")``.
        dt: control period, s (50 Hz default).
        hp: prediction horizon (steps).
        hu: control horizon: the number of free inputs, each held one step and the last to the
            end of the horizon (None: ``min(hp, DEFAULT_HU_MAX)``, every step free up to 25).
        hw: output-window start.
        blocks: explicit move blocking, the number of steps each free input is held (the last
            one is held to the end of the horizon); overrides ``hu``. ``"auto"``:
            :func:`auto_blocks` of the horizon (recomputed when a retune changes it).
        q_weights: output error weights on (u, v, w, r).
        r_weights: move weights on (d_lat, d_lon, d_ped, d_col) per step.
        du_max: input-rate bound per step (scalar or (4,)); None: unbounded.
        max_iter, time_limit_s: OSQP effort caps of every solve.
        max_failures: consecutive non-accepted solves after which results say ``handover``.
        disturbance_gain: gain of the one-step prediction-error disturbance estimate (0: off),
            one for every row or 13, one per state row (:func:`disturbance_gains`).
        eps_x: regulariser on all 13 states in the stage cost and DARE.
        riccati: "newton" (warm-started Newton-Kleinman, the default), "doubling" (from scratch)
            or "scipy" (scipy.linalg.solve_discrete_are); the fast ones fall back to SciPy.
        accept_inaccurate: accept OSQP's "solved inaccurate" as a success.
        eps_abs, eps_rel: OSQP tolerances.
        model_cache_size: models kept (by parameter tuple) so a return to one costs nothing.
        terminal_radius: keep the terminal cost while every estimable parameter stays within
            this fraction of its size of the model it was solved for (0: solve on every update).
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
        disturbance_gain: float | Sequence[float] | np.ndarray = DEFAULT_DISTURBANCE_GAIN,
        eps_x: float = 1e-3,
        riccati: str = "newton",
        accept_inaccurate: bool = True,
        eps_abs: float = 1e-3,
        eps_rel: float = 1e-3,
        model_cache_size: int = 8,
        blocks: Sequence[int] | str | None = None,
        terminal_radius: float = 0.0,
    ):
        if dt <= 0:
            raise ValueError(f"dt must be positive, got {dt}")
        if riccati not in RICCATI:
            raise ValueError(f"riccati must be one of {RICCATI}, got {riccati!r}")
        if max_failures < 1:
            raise ValueError(f"max_failures must be >= 1, got {max_failures}")
        self.dt = float(dt)
        self.max_failures = int(max_failures)
        self.disturbance_gain = _gain(disturbance_gain)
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
            scaling=0,
        )
        self._cache: OrderedDict[tuple, ModelData] = OrderedDict()
        self._cache_size = int(model_cache_size)
        self._expm = _Expm(NX + NU)  # the model update's ZOH (see _build)
        self.update_cost_s: dict[str, float] = {}  # (update_model)
        self._blocks_mode = "default"
        self._blocks_arg: tuple[int, ...] | None = (None if blocks is None or isinstance(
            blocks, str) else tuple(blocks))
        self._set_horizons(*self._horizons(hp, hu, hw, blocks))
        self._set_weights(q_weights, r_weights)
        self._set_rate(du_max)
        self.params = params
        self._nominal_theta = {n: float(getattr(params, n)) for n in ESTIMABLE}
        if not terminal_radius >= 0.0:
            raise ValueError(f"terminal_radius must be >= 0, got {terminal_radius}")
        #: a model within this fraction of each estimable parameter's size (_sens_scale's) of
        #: the one whose DARE the terminal cost solves keeps that terminal cost (0: always solved)
        self.terminal_radius = float(terminal_radius)
        self._terminal_free = np.array([f in ESTIMABLE for f in _PARAM_FIELDS], dtype=float)
        #: the first-move sensitivities (first_move_change)
        self._sens: dict | None = None
        self.sensitivity_builds = 0
        self._w = np.zeros(NW)  # [x; d; r; u_prev], the data the linear cost is a map of
        self._v: np.ndarray | None = None  # the last accepted free inputs (hu, NU)
        self.reset()
        self._setup()

    # ------------------------------------------------------------------ configuration
    def _horizons(self, hp: int, hu: int | None, hw: int,
                  blocks: Sequence[int] | str | None) -> tuple[int, int, tuple[int, ...], str]:
        """Validate (nothing changes on an error): (hp, hw, blocks, how the blocks were given)."""
        hp, hw = int(hp), int(hw)
        if not (hp >= 1 and 1 <= hw <= hp):
            raise ValueError(f"need hp >= 1, 1 <= hw <= hp; got hp={hp}, hw={hw}")
        if isinstance(blocks, str):
            if blocks != "auto" or hu is not None:
                raise ValueError(f"blocks: lengths or 'auto' (without hu), not {blocks!r}")
            return hp, hw, auto_blocks(hp), "auto"
        if blocks is not None:
            b = tuple(int(x) for x in blocks)
            if not b or min(b) < 1 or sum(b) > hp or (hu is not None and int(hu) != len(b)):
                raise ValueError(f"blocks: positive lengths summing to at most hp={hp} "
                                 f"(and len(blocks) = hu when both are given); got {blocks}")
            b = b[:-1] + (hp - sum(b[:-1]),)
            return hp, hw, b, "explicit"
        mode = "default" if hu is None else "hu"
        hu = min(hp, DEFAULT_HU_MAX) if hu is None else int(hu)
        if not 1 <= hu <= hp:
            raise ValueError(f"need 1 <= hu <= hp; got hp={hp}, hu={hu}")
        return hp, hw, (1,) * (hu - 1) + (hp - hu + 1,), mode

    def _set_horizons(self, hp: int, hw: int, blocks: tuple[int, ...], mode: str) -> None:
        self.hp, self.hw, self.blocks, self._blocks_mode = hp, hw, blocks, mode
        self.hu = len(blocks)
        #: block of each prediction step (its input is v[block])
        self._step_block = np.repeat(np.arange(self.hu), blocks)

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
        """Decision variables: the free inputs, 4 per block."""
        return NU * self.hu

    def u_slice(self, j: int) -> slice:
        """Slice of the input of block j (j = 0..hu-1) in the decision vector."""
        return slice(NU * j, NU * (j + 1))

    @property
    def _plan(self) -> np.ndarray | None:
        """The last accepted plan, one input per prediction step (hp, 4)."""
        return None if self._v is None else self._v[self._step_block]

    # ------------------------------------------------------------------ QP structure
    def _build_structure(self) -> None:
        """The fixed parts of the QP (horizons, weights) and the condensation's index arrays."""
        N, nb = self.hp, self.hu
        nv = NU * nb
        self._sens = None  # (first_move_change's, of the old QP)
        est = tuple(f for f in _PARAM_FIELDS if f in ESTIMABLE)
        size = dict(zip(est, self._sens_scale(est), strict=True))
        self._terminal_size = np.array([size.get(f, 0.0) for f in _PARAM_FIELDS])
        self._gate_base: tuple | None = None  # (first_move_change's, of the model in use)
        self._first_cols = np.eye(nv)[:, :NU]
        # moves: D v = [v_0; v_1 - v_0; ...]; cost sum_b c_b |(D v - [u_prev; 0])_b|^2_R
        D = np.eye(nv) - np.eye(nv, k=-NU)
        self._D = D
        self.move_weight_scale = c = move_scale(self.blocks)  # per block start
        Rb = np.kron(np.diag(c), self.R)
        self._H_moves = D.T @ Rb @ D
        F_moves = np.zeros((nv, NW))
        F_moves[:NU, NX + NX + NY:] = -c[0] * self.R  # from c_0 |v_0 - u_prev|^2_R
        self._F_moves = F_moves
        # the condensation (autopilot.condense): one input per step, then summed over the blocks
        self._E = block_expansion(self.blocks) if nb < N else None
        self._gather = (GatherCondensation(N, self.hw, self.blocks, self.Qx)
                        if nb <= GATHER_MAX_BLOCKS and nb < N else None)
        self._mirror = mirror_index(N)
        # OSQP's P: the dense upper triangle, column by column
        rows, cols = np.triu_indices(nv)
        order = np.lexsort((rows, cols))
        self._triu = (rows[order] * nv + cols[order]).astype(np.intp)  # flat, into H
        counts = np.bincount(cols[order], minlength=nv)
        self._P_indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self._P_indices = rows[order].astype(np.int64)
        # constraints: [I; D] v in [l, u]: inputs in [-1, 1], moves in [-du, du]
        self._A = sp.csc_matrix(np.vstack([np.eye(nv), D]))
        self._l = np.concatenate([-np.ones(nv), np.full(nv, -np.inf)])
        self._u = np.concatenate([np.ones(nv), np.full(nv, np.inf)])
        self._rate_rows(np.zeros(NU))

    def _rate_rows(self, u_prev: np.ndarray) -> None:
        """The move bounds of l, u (the first relative to the applied input)."""
        nv = self.n_z
        if self.du_max is None:
            self._l[nv:] = -np.inf
            self._u[nv:] = np.inf
            return
        du = np.tile(self.du_max, self.hu)
        self._l[nv:] = -du
        self._u[nv:] = du
        self._l[nv:nv + NU] += u_prev
        self._u[nv:nv + NU] += u_prev

    def P_matrix(self, md: ModelData | None = None) -> sp.csc_matrix:
        """OSQP's P (upper triangle, CSC) of a model's QP (default: the current one)."""
        md = self.model if md is None else md
        nv = self.n_z
        return sp.csc_matrix((md.Px.copy(), self._P_indices.copy(), self._P_indptr.copy()),
                             shape=(nv, nv))

    def qp(self) -> dict[str, np.ndarray | sp.csc_matrix]:
        """The QP of the last :meth:`solve` as OSQP was given it: P, q, A, l, u."""
        return {"P": self.P_matrix(), "q": self._q.copy(), "A": self._A.copy(),
                "l": self._l.copy(), "u": self._u.copy()}

    # ------------------------------------------------------------------ model data
    def _model_data(self, params: R50Params, key: tuple[float, ...] | None = None) -> ModelData:
        key = _params_key(params) if key is None else key
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        prev = getattr(self, "model", None)
        if prev is not None and prev.Qx is not self.Qx:
            prev = None
        keep = prev is not None and self.terminal_radius > 0.0 and bool(np.all(
            np.abs(np.subtract(key, prev.pf_key)) <= self.terminal_radius * np.maximum(
                np.abs(prev.pf_key), self._terminal_size) * self._terminal_free))
        data = self._build(params, None if prev is None else prev.Pf, key, keep,
                           None if prev is None else prev.pf_key)
        self._cache[key] = data
        while len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return data

    def _build(self, params: R50Params, P0: np.ndarray | None, key: tuple | None = None,
               keep_terminal: bool = False, pf_key: tuple | None = None) -> ModelData:
        """The model data of ``params`` (the DARE warm-started from ``P0`` when given;
        ``keep_terminal``: ``P0``, the DARE solution of ``pf_key``'s model, kept as it is)."""
        clock = time.process_time
        t0 = clock()
        A, B = system_matrices(params)
        # the ZOH of discretise, by the estimator's scaling-and-squaring exponential (degree-8
        # Taylor: within 1e-9 of scipy's expm, tests/test_mpc.py) in buffers made once: on
        # every model update scipy's expm (its norm estimates and Pade choice on a 17 x 17)
        # cost 0.13-0.19 ms of the update's 0.6-0.9 (the bench's median, in flight)
        ex = self._expm
        np.multiply(A, self.dt, out=ex.Z[:NX, :NX])
        np.multiply(B, self.dt, out=ex.Z[:NX, NX:])
        E = ex()[0]
        Ad, Bd = E[:NX, :NX].copy(), E[:NX, NX:].copy()
        Aa, Ba = _augmented(Ad, Bd)
        t1 = clock()
        key = _params_key(params) if key is None else key
        if keep_terminal and P0 is not None and pf_key is not None:
            Pf, how = P0, "kept"
        else:
            Pf, how = solve_dare(Aa, Ba, self._Qa, self.R, P0, self.riccati)
            pf_key = key
        BtP = Ba.T @ Pf
        K = np.linalg.solve(self.R + BtP @ Ba, BtP @ Aa)
        t2 = clock()
        T = np.zeros((NA, NA))
        T[:NX, :NX] = np.eye(NX) - Ad
        T[:NX, NX:] = -Bd
        T[NX:, :NX] = self.C
        try:
            Tinv = np.linalg.solve(T, np.eye(NA))
        except np.linalg.LinAlgError:  # no unique target: least squares
            Tinv = np.linalg.pinv(T)
        t3 = clock()
        H, F = self._condense(Ad, Bd, Pf, Tinv)
        Px = H.ravel().take(self._triu)
        cost = {"discretise": t1 - t0, "riccati": t2 - t1, "target": t3 - t2,
                "condense": clock() - t3}
        return ModelData(key, Ad, Bd, Pf, Tinv, self.Qx, self.R, K, H, F, Px, how, cost, pf_key)

    def _condense(self, Ad: np.ndarray, Bd: np.ndarray, Pf: np.ndarray,
                  Tinv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The states eliminated: Hessian H (nv, nv) and linear map F (nv, 34) of the cost."""
        if self._gather is not None:  # a few blocks: the gather is cheaper
            H, Fm = self._gather(Ad, Bd, Pf, Tinv)
        else:
            H, Fm = condense(Ad, Bd, Pf, Tinv, self.Qx, self.hp, self.hw, self._mirror)
            if self._E is not None:
                H, Fm = block_sum(H, Fm, self._E)
        F = self._F_moves.copy()
        F[:, :NWM] = Fm
        H += self._H_moves
        return H, F

    def _setup(self) -> None:
        """Build the QP of the current horizons and set OSQP up (construction, :meth:`retune`)."""
        self._Qa = _augmented_q(self.Qx)
        self._cache.clear()
        self._build_structure()
        self.model = self._model_data(self.params)
        self._q = self.model.F @ self._w
        self.prob = osqp.OSQP()
        self.prob.setup(self.P_matrix(), self._q, self._A, self._l, self._u, **self._settings)
        self._v = None  # no plan of these horizons yet
        self._plan_age = 0

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Forget the disturbance estimate, plan and failure count (e.g. after a handover)."""
        self.d_hat = np.zeros(NX)
        self._r = np.zeros(NY)
        self._x_last: np.ndarray | None = None
        self._v = None  # the last accepted free inputs (hu, NU)
        self._plan_age = 0
        self.consecutive_failures = 0

    @property
    def x_ss(self) -> np.ndarray:
        """State target of the last :meth:`solve` (current model, disturbance and setpoint)."""
        return self.model.target(self.d_hat, self._r)[0]

    @property
    def u_ss(self) -> np.ndarray:
        """Input target of the last :meth:`solve`."""
        return self.model.target(self.d_hat, self._r)[1]

    def update_model(self, params: R50Params) -> bool:
        """Push the model of ``params`` into the existing OSQP problem (no setup).

        Rebuilds Ad, Bd (ZOH), the Riccati terminal cost (warm-started from the current one),
        the target map and the condensed Hessian (cached by the parameter tuple) and updates
        ``Px`` in place. Returns False (and does nothing) when the parameters are those already
        in use.
        """
        key = _params_key(params)
        if key == self.model.key:
            return False
        self.params, cached = params, key in self._cache
        self.model = self._model_data(params, key)
        t0 = time.process_time()
        self.prob.update(Px=self.model.Px)
        # CPU s of this update by part (the bench's): the model data's (none from the cache)
        # and OSQP's refactorisation of the new P
        self.update_cost_s = {**({} if cached else self.model.cost_s),
                              "osqp": time.process_time() - t0}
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
        blocks: Sequence[int] | str | None = None,
        disturbance_gain: float | Sequence[float] | np.ndarray | None = None,
    ) -> None:
        """Change weights, horizons, move blocking, rate bound, effort caps or the disturbance
        estimate's gain in flight.

        Every change but the gain's rebuilds the model data; weights and the rate bound are
        pushed into the same problem, a horizon or blocking change sets OSQP up again (rare).
        ``du_max="keep"`` leaves the rate bound, None removes it. The disturbance estimate and
        failure count survive (a new gain filters the estimate on from where it is); the
        fall-back plan survives unless the horizons change. A bad value raises ValueError and
        changes nothing.
        """
        if isinstance(du_max, str) and du_max != "keep":
            raise ValueError(f"du_max: a bound, None or 'keep', not {du_max!r}")
        new_gain = self.disturbance_gain if disturbance_gain is None else _gain(disturbance_gain)
        new_hp = self.hp if hp is None else int(hp)
        new_hw = self.hw if hw is None else int(hw)
        if blocks is None and hu is None:
            if self._blocks_mode == "hu":
                hu = new_hp if self.hu == self.hp else min(self.hu, new_hp)
            elif self._blocks_mode == "explicit":
                blocks = self.blocks if new_hp == self.hp else self._blocks_arg
            elif self._blocks_mode == "auto":
                blocks = "auto"
        horizons = self._horizons(new_hp, hu, new_hw, blocks)
        old_q, old_r, old_du = self.q_weights, self.r_weights, self.du_max
        if q_weights is not None or r_weights is not None:
            self._set_weights(old_q if q_weights is None else q_weights,
                              old_r if r_weights is None else r_weights)
        if not isinstance(du_max, str):
            try:
                self._set_rate(du_max)
            except ValueError:
                self._set_weights(old_q, old_r)
                raise
        if max_iter is not None:
            self._settings["max_iter"] = int(max_iter)
        if time_limit_s is not None:
            self._settings["time_limit"] = float(time_limit_s)
        if max_iter is not None or time_limit_s is not None:
            self.prob.update_settings(
                max_iter=self._settings["max_iter"], time_limit=self._settings["time_limit"]
            )
        if blocks is not None and not isinstance(blocks, str):
            self._blocks_arg = tuple(blocks)
        self.disturbance_gain = new_gain
        weights_changed = q_weights is not None or r_weights is not None
        if horizons[:3] != (self.hp, self.hw, self.blocks):
            self._set_horizons(*horizons)
            self._setup()
        elif weights_changed or self.du_max is not old_du:
            self._setup_in_place()

    def _setup_in_place(self) -> None:
        """New weights or rate bound, same sizes: the model data rebuilt, pushed in place."""
        self._Qa = _augmented_q(self.Qx)
        self._cache.clear()
        self._build_structure()
        self.model = self._model_data(self.params)
        self.prob.update(Px=self.model.Px, l=self._l, u=self._u)

    def solve(self, x: np.ndarray, u_prev: np.ndarray, setpoint: np.ndarray) -> MPCResult:
        """One control cycle: state ``x`` (13,), applied input ``u_prev`` (4,), ``setpoint``
        ``[u_fps, v_fps, w_fps, r_radps]`` -> :class:`MPCResult`."""
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=float).reshape(NX)
        # clipped to [-1, 1] (a new array; NaN stays NaN)
        u_prev = np.maximum(np.asarray(u_prev, dtype=float).reshape(NU), -1.0)
        np.minimum(u_prev, 1.0, out=u_prev)
        md = self.model
        g = self.disturbance_gain
        if self._x_last is not None and (g > 0.0 if isinstance(g, float) else g.any()):
            innov = x - md.Ad @ self._x_last - md.Bd @ u_prev
            self.d_hat = self.d_hat + g * (innov - self.d_hat)
        self._x_last = x.copy()
        w = self._w
        w[:NX] = x
        w[NX:2 * NX] = self.d_hat
        w[2 * NX:2 * NX + NY] = setpoint
        w[2 * NX + NY:] = u_prev
        self._r = w[2 * NX:2 * NX + NY].copy()
        self._q = q = np.matmul(md.F, w, out=self._q)  # (no allocation)
        if self.du_max is None:
            ext = getattr(self.prob, "_solver", None)  # (see _osqp_solve)
            if ext is None:
                self.prob.update(q=q)
            else:  # OSQP.update's bookkeeping (derivative caches) is for what we never use
                ext.update_data_vec(q=q, l=None, u=None)
        else:
            self._rate_rows(u_prev)
            self.prob.update(q=q, l=self._l, u=self._u)
        info, sol = self._osqp_solve()
        self.last_info = info  # OSQP's info (solve_time, update_time, ...)
        status_val = info.status_val
        ok = status_val in _ACCEPTED or (self.accept_inaccurate and status_val == _INACCURATE)
        z = sol.x if ok else None
        if z is not None and not all_finite(z):
            ok = False
        if ok:
            assert z is not None  # accepted: the solution, finite
            self._v = v = z.reshape(self.hu, NU).copy()
            self._plan_age = 0
            self.consecutive_failures = 0
            u = v[0]
        else:
            self.consecutive_failures += 1
            if self._v is None:
                u = self.lqr_move(x, u_prev)
            else:
                self._plan_age += 1
                u = self._v[self._step_block[min(self._plan_age, self.hp - 1)]]
        u = np.maximum(u, -1.0)  # clipped as u_prev above (a new array, not a view of the plan)
        np.minimum(u, 1.0, out=u)
        if self.du_max is not None:
            u = np.minimum(np.maximum(u, u_prev - self.du_max), u_prev + self.du_max)
        return MPCResult(
            u=u,
            status=str(info.status),
            iterations=int(info.iter),
            solve_time_s=time.perf_counter() - t0,
            from_fallback=not ok,
            handover=self.consecutive_failures >= self.max_failures,
            consecutive_failures=self.consecutive_failures,
        )

    def _osqp_solve(self) -> tuple[Any, Any]:
        """OSQP's solve: (info, solution), solution.x and .y the primal and dual solutions
        (copies), info the solver's own (read it before the next solve). osqp 1.x's
        ``OSQP.solve`` builds a SimpleNamespace of every info field and of the solution on
        each call (about 8 us of CPU, a sixth of the solve at Hp 25) around its extension
        object's solve; this calls the extension object (``OSQP._solver``) and reads what
        the cycle uses, with the public solve where that object is not there."""
        ext = getattr(self.prob, "_solver", None)
        if ext is None:
            res = self.prob.solve(raise_error=False)
            return res.info, res
        ext.solve()
        return ext.info, ext.solution

    def lqr_move(self, x: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The terminal-cost LQR law ``u = u_prev - K [x - x_ss; u_prev - u_ss]`` (unclipped).

        The fall-back when no plan exists yet (first cycle, after a horizon retune): it is the
        unconstrained optimum of the same cost when every step is free, and it stabilises the
        current model. Uses the target of the last :meth:`solve`.
        """
        md = self.model
        x_ss, u_ss = md.target(self.d_hat, self._r)
        xi = np.concatenate([x - x_ss, u_prev - u_ss])
        return u_prev - md.K @ xi

    @property
    def solver(self) -> osqp.OSQP:
        """The OSQP problem object (the same object across model updates)."""
        return self.prob
