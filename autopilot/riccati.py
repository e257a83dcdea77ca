"""Riccati solvers of the MPC's terminal cost: warm Newton-Kleinman, structured doubling, SciPy.

:func:`solve_dare` tries them in that order (autopilot.mpc's docstring, "The terminal cost");
each is pinned to :func:`scipy.linalg.solve_discrete_are` in tests/test_mpc.py.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

RICCATI = ("newton", "doubling", "scipy")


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
    tol: float = 2e-5,
    max_iter: int = 12,
) -> np.ndarray | None:
    """Stabilising DARE solution by Newton-Kleinman (Hewer) iterations from ``P0``.

    Each step takes the gain of the current iterate, ``K = (R + B^T P B)^{-1} B^T P A``, and
    solves the Stein equation of its closed loop, ``P+ = Acl^T P+ Acl + Q + K^T R K``
    (:func:`stein_doubling`). Convergence is quadratic: a step that changes P by a relative
    ``delta`` (max-norm) leaves an error of order ``delta^2``, so it stops at ``delta <= tol``.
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
        if done:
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
               max_residual: float = 1e-8) -> tuple[np.ndarray, str]:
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
        P = dare_newton(A, B, Q, R, P0)
        if P is not None and dare_residual(A, B, Q, R, P) <= max_residual:
            return P, "newton"
    if method in ("newton", "doubling"):
        P = dare_doubling(A, B, Q, R)
        if P is not None and dare_residual(A, B, Q, R, P) <= max_residual:
            return P, "doubling"
    P = sla.solve_discrete_are(A, B, Q, R)
    return 0.5 * (P + P.T), "scipy"
