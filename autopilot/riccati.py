"""Riccati solvers of the MPC's terminal cost: warm Newton-Kleinman, structured doubling, SciPy.

:func:`solve_dare` tries them in that order (autopilot.mpc's docstring, "The terminal cost");
each is pinned to :func:`scipy.linalg.solve_discrete_are` in tests/test_mpc.py.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

RICCATI = ("newton", "doubling", "scipy")

#: dare_newton stops once a step changes P by at most this (relative, max-norm): the error left
#: is of the order of its square (measured on the R-50's adaptation steps: 1e-7 to 1e-5 of |P|,
#: tests/test_mpc.py), far below what moves the QP's solution at OSQP's 1e-3 tolerances
NEWTON_TOL = 3e-3
#: ... and solve_dare accepts a fast answer whose relative DARE residual is below this (Newton
#: iterates on until it is; the error is then at most about 70 times it)
MAX_RESIDUAL = 2e-6


def stein_doubling(A: np.ndarray, W: np.ndarray, tol: float = 1e-16,
                   max_doublings: int = 40, unchecked: int = 6) -> np.ndarray | None:
    """X = A^T X A + W by Smith's doubling, X = sum_j (A^T)^j W A^j (None unless A is Schur
    stable enough for the sum to converge within ``max_doublings``).

    After k doublings the sum has 2^k terms and the rest is of the order of
    ``|A^(2^k)|^2 |X|``; it stops when that is below ``tol``. The first ``unchecked`` doublings
    skip the test (64 terms cannot be enough for a closed loop of spectral radius near 1, nor
    overflow for a diverging one).
    """
    X = W.copy()
    Ak = A
    for i in range(max_doublings):
        X += Ak.T @ (X @ Ak)
        Ak = Ak @ Ak
        if i < unchecked:
            continue
        s = float(np.abs(Ak).sum())
        if s * s < tol:
            return X
        if not s < 1e6:  # diverging (or not finite)
            return None
    return None


def dare_newton(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    P0: np.ndarray,
    tol: float = NEWTON_TOL,
    max_iter: int = 12,
    max_residual: float | None = None,
) -> np.ndarray | None:
    """Stabilising DARE solution by Newton-Kleinman (Hewer) iterations from ``P0``.

    Each step takes the gain of the current iterate, ``K = (R + B^T P B)^{-1} B^T P A``, and
    solves the Stein equation of its closed loop, ``P+ = Acl^T P+ Acl + Q + K^T R K``
    (:func:`stein_doubling`): ``P+`` is the exact infinite-horizon cost of the stabilising gain
    ``K``, so every iterate is a terminal cost that bounds the optimal one from above
    (``P+ >= P*``) and stabilises. Convergence is quadratic: a step that changes P by a relative
    ``delta`` (max-norm) leaves an error of order ``delta^2``, so it stops at ``delta <= tol``
    (NEWTON_TOL: one or two steps for the adaptation's steps) and, when ``max_residual`` is
    given, the relative DARE residual (:func:`dare_residual`) is at most that (a parameter that
    moves only a small block of P, such as Ncol, converges with a larger constant).
    None when the gain of ``P0`` does not stabilise ``A`` (the Stein sum diverges) or the
    iterations do not converge: the caller falls back to a solver from scratch.
    """
    P = P0
    for _ in range(max_iter):
        BtP = B.T @ P
        K = np.linalg.solve(R + BtP @ B, BtP @ A)
        Pn = stein_doubling(A - B @ K, Q + K.T @ R @ K)
        if Pn is None:
            return None
        Pn = 0.5 * (Pn + Pn.T)
        scale = float(np.abs(Pn).max())
        done = float(np.abs(Pn - P).max()) <= tol * scale
        P = Pn
        if done and (max_residual is None or dare_residual(A, B, Q, R, P) <= max_residual):
            return P
    return None


def dare_doubling(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    tol: float = 1e-13,
    max_iter: int = 60,
) -> np.ndarray | None:
    """Stabilising DARE solution by the structured doubling algorithm (None if not converged).

    From scratch (no initial guess); several times faster than
    :func:`scipy.linalg.solve_discrete_are` at this size and equal to it to round-off
    (tests/test_mpc.py).
    """
    n = A.shape[0]
    eye = np.eye(n)
    G = B @ np.linalg.solve(R, B.T)
    H = Q.copy()
    Ak = A.copy()
    for _ in range(max_iter):
        W = eye + G @ H
        WAG = np.linalg.solve(W, np.hstack([Ak, G]))
        WA, WG = WAG[:, :n], WAG[:, n:]
        G_new = G + Ak @ WG @ Ak.T
        H_new = H + Ak.T @ H @ WA
        Ak = Ak @ WA
        if not np.all(np.isfinite(H_new)):
            return None
        done = np.linalg.norm(H_new - H, 1) <= tol * max(1.0, float(np.linalg.norm(H_new, 1)))
        G, H = G_new, H_new
        if done:
            return 0.5 * (H + H.T)
    return None


def dare_residual(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
                  P: np.ndarray) -> float:
    """Relative residual ``|A^T P A - P - A^T P B (R + B^T P B)^{-1} B^T P A + Q| / max(1, |P|)``
    (Frobenius; about 1e-12 when solved)."""
    BtPA = B.T @ P @ A
    res = A.T @ P @ A - P - BtPA.T @ np.linalg.solve(R + B.T @ P @ B, BtPA) + Q
    return float(np.linalg.norm(res) / max(1.0, float(np.linalg.norm(P))))


def solve_dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
               P0: np.ndarray | None = None, method: str = "newton",
               max_residual: float = MAX_RESIDUAL) -> tuple[np.ndarray, str]:
    """The stabilising DARE solution and the solver that produced it.

    ``method="newton"``: :func:`dare_newton` from ``P0`` (the previous model's solution), else
    :func:`dare_doubling`; ``"doubling"``: :func:`dare_doubling`; ``"scipy"``:
    :func:`scipy.linalg.solve_discrete_are`. A fast solver that does not converge, or whose
    answer leaves a relative residual above ``max_residual``, falls through to the next one;
    SciPy's QZ-based solver is the last resort. Returns ``(P, "newton" | "doubling" |
    "scipy")``.
    """
    if method not in RICCATI:
        raise ValueError(f"method must be one of {RICCATI}, got {method!r}")
    if method == "newton" and P0 is not None:
        P = dare_newton(A, B, Q, R, P0, max_residual=max_residual)
        if P is not None:
            return P, "newton"
    if method in ("newton", "doubling"):
        P = dare_doubling(A, B, Q, R)
        if P is not None and dare_residual(A, B, Q, R, P) <= max_residual:
            return P, "doubling"
    P = sla.solve_discrete_are(A, B, Q, R)
    return 0.5 * (P + P.T), "scipy"
