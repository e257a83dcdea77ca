"""Generic hybrid (continuous-discrete) filters that read like the textbook (Gelb 1974; Simon
2006, ch. 13-14), model-agnostic:

- :class:`HybridEKF`: the mean and the covariance are integrated *together* between
  measurements (Castillo 2008, eq. 40-41),

      x' = f(x, u)                       (n,)
      P' = F P + P F^T + Q               (n, n),   F = df/dx at the current mean,

  with fourth-order Runge-Kutta (or Euler) over N substeps, or ("discrete") through the
  transition matrix of F over the step, P <- Phi P Phi^T + Qd, the mean by its zero-order
  hold (:meth:`HybridEKF._discrete_step`); then a discrete Joseph-form update.
- :class:`HybridUKF`: every sigma point is integrated through the same ODE x' = f(x, u)
  (eq. 40), the prior is their weighted mean and covariance (eq. 42), on filterpy's
  ``UnscentedKalmanFilter`` with ``MerweScaledSigmaPoints``.

Both take f(x, u) -> xdot and a continuous process-noise spectral density Q, so a second study
(the falling body of Athans et al. 1968) can run both filters on the same f.

The R-50 joint filter (:mod:`autopilot.estimation.joint`) is built on these.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal

import numpy as np
from scipy.linalg import lapack

Method = Literal["discrete", "rk4", "euler"]
Vector = np.ndarray
Matrix = np.ndarray

# ---------------------------------------------------------------------------------------------
# Input normalisation: every array enters through one of these and a wrong shape names itself.


def _vector(name: str, v, n: int) -> Vector:
    a = np.asarray(v, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    return a


def _matrix(name: str, M, shape: tuple[int, int]) -> Matrix:
    a = np.asarray(M, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return a


def _cov(name: str, M, n: int) -> Matrix:
    """A covariance: (n, n), or (n,) taken as its diagonal, or a scalar times the identity."""
    a = np.asarray(M, dtype=float)
    if a.ndim == 0:
        return float(a) * np.eye(n)
    if a.ndim == 1:
        return np.diag(_vector(name, a, n))
    return _matrix(name, a, (n, n)).copy()


def symmetrize(P: Matrix) -> Matrix:
    """0.5 (P + P^T)."""
    return 0.5 * (P + P.T)


def ensure_pd(P: Matrix, rel_floor: float = 1e-12, abs_floor: float = 1e-15) -> Matrix:
    """P symmetric and positive definite: unchanged when Cholesky succeeds, else eigenvalues
    floored at max(abs_floor, rel_floor * largest eigenvalue)."""
    P = symmetrize(P)
    try:
        np.linalg.cholesky(P)
        return P
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(P)
        floor = max(abs_floor, rel_floor * float(np.max(np.abs(w))))
        return symmetrize((V * np.maximum(w, floor)) @ V.T)


def _ensure_pd_inplace(P: Matrix) -> Matrix:
    """:func:`ensure_pd` at a fraction of its cost: symmetrised, tested by one LAPACK Cholesky
    (potrf, without numpy's exception machinery), repaired by :func:`ensure_pd` (eigenvalue
    floor) only when that fails."""
    P = P + P.T  # exactly symmetric (a + b == b + a)
    P *= 0.5
    if _potrf(P, lower=1, clean=0)[1] == 0:
        return P
    return ensure_pd(P)


_potrf = lapack.dpotrf
_posv = lapack.dposv

# Taylor coefficients 1/j! of e^Z, j = 3a + b (a, b = 0, 1, 2), laid out for the
# Paterson-Stockmeyer evaluation p(Z) = B0 + Z^3 (B1 + Z^3 B2), B_a = sum_b C[a, b] Z^b.
_PS_C = np.array([[1.0 / math.factorial(3 * a + b) for b in range(3)] for a in range(3)])
_PS_J = np.array([[3 * a + b for b in range(3)] for a in range(3)], dtype=float)
_PS_COEF: dict[int, Matrix] = {}  # C[a, b] / 2^(s (3a + b)), by the number of squarings s
# Scaling: Z / 2^s with ||Z^3||_F^(1/3) / 2^s <= _EXPM_RHO, so the first term left out of the
# degree-8 series, ||(Z / 2^s)^9|| / 9! <= 0.7^9 / 9! ~ 1e-7 (||Z^9|| <= ||Z^3||^3; much less in
# practice: the R-50's Jacobian over 20 ms has ||Z^3||_F^(1/3) ~ 1.0-1.3, ||Z^9||^(1/9) ~ 0.6-0.8).
_EXPM_RHO = 0.7


class _Expm:
    """e^Z and e^(Z/2) of a small square Z, by scaling and squaring of the degree-8 Taylor
    polynomial (Paterson-Stockmeyer: four products, then s >= 1 squarings; e^(Z/2) is the last
    square root met on the way). The caller writes Z into :attr:`Z`; every buffer is reused,
    the two results too (read them before the next call)."""

    def __init__(self, m: int):
        self.W = np.zeros((3, m, m))  # I, Z, Z^2
        self.W[0] = np.eye(m)
        self.Z = self.W[1]
        self.Zn, self.zc = self.Z[: m - 1, : m - 1], self.Z[: m - 1, m - 1]  # F h and f h
        self._Z2 = self.W[2]
        self._Wf = self.W.reshape(3, m * m)
        self._Bf = np.empty((3, m * m))
        self._B = self._Bf.reshape(3, m, m)
        self._Z3 = np.empty((m, m))
        self._T = np.empty((m, m))
        self._E = (np.empty((m, m)), np.empty((m, m)))  # the results, ping-pong

    def __call__(self) -> tuple[Matrix, Matrix]:
        Z, Z2, Z3, T, B = self.Z, self._Z2, self._Z3, self._T, self._B
        np.matmul(Z, Z, out=Z2)
        np.matmul(Z2, Z, out=Z3)
        r = math.sqrt(float(np.vdot(Z3, Z3))) ** (1.0 / 3.0)
        s = 1 if r <= 2.0 * _EXPM_RHO else math.ceil(math.log2(r / _EXPM_RHO))
        C = _PS_COEF.get(s)
        if C is None:
            C = _PS_COEF[s] = _PS_C * (0.5**s) ** _PS_J
        np.matmul(C, self._Wf, out=self._Bf)
        np.matmul(Z3, B[2], out=T)
        T += B[1]
        b0, b1 = self._E
        E = np.matmul(Z3, T, out=b0)
        E += B[0]
        Eh = E
        for _ in range(s):  # (into the other buffer: Eh, the last square root, is kept)
            Eh, E = E, np.matmul(E, E, out=b1 if E is b0 else b0)
        return E, Eh


# ---------------------------------------------------------------------------------------------
# Generic hybrid EKF


class HybridEKF:
    """Continuous-discrete extended Kalman filter (model-agnostic).

    Model: x' = f(x, u) + w(t), E[w w^T] = Q delta(t);  z_k = h(x_k) + v_k, E[v v^T] = R.

    Attributes (n states, m measurements of the last update):
        x (n,), P (n, n)            current mean and covariance
        Q (n, n)                    continuous process-noise spectral density (mutable in place)
        F (n, n)                    Jacobian df/dx at the last evaluated mean
        x_prior, P_prior            after the last predict
        x_post, P_post              after the last update
        y (m,), S (m, m), K (n, m)  innovation, its covariance, the gain of the last update
        H (m, n), R (m, m)          of the last update
        nis                         y^T S^-1 y of the last update (chi-square with m dof)

    ``method`` (and ``steps`` substeps): "rk4" or "euler" integrate the mean and covariance ODEs
    together; "discrete" propagates them with the transition matrix of the Jacobian
    (:meth:`_discrete_step`). ``dF(x, dX, u) -> (m, n, n)``, optional: F(x + dX[j], u) - F(x, u)
    for the rows of dX, the change of the Jacobian along the step that the discrete method
    needs (default: from F; a model whose F is affine in x gives it in one product);
    ``fF(x, u) -> (f, F)``, optional: both at once, for the discrete method;
    ``propagate(x, P, u, h, Q) -> (x, P, F) | None``, optional: the discrete method's step
    done faster for the model's structure (autopilot.estimation.propagate), None where it
    declines (then :meth:`_discrete_step`, its reference, runs).
    """

    def __init__(
        self,
        f: Callable[[Vector, Vector], Vector],
        F: Callable[[Vector, Vector], Matrix],
        Q,
        x0,
        P0,
        *,
        steps: int = 1,
        method: Method = "rk4",
        dF: Callable[[Vector, Matrix, Vector], np.ndarray] | None = None,
        fF: Callable[[Vector, Vector], tuple[Vector, Matrix]] | None = None,
        propagate: Callable[..., tuple[Vector, Matrix, Matrix] | None] | None = None,
    ):
        self.f = f
        self.jacobian = F
        self.jacobian_change = dF
        self.linearize = fF
        self.propagate = propagate
        x0 = np.asarray(x0, dtype=float)
        if x0.ndim != 1:
            raise ValueError(f"x0 must be a vector (n,), got shape {x0.shape}")
        self.dim_x = n = x0.shape[0]
        self.x = x0.copy()
        self.P = _cov("P0", P0, n)
        self.Q = _cov("Q", Q, n)
        self.steps, self.method = steps, method
        self._I = np.eye(n)
        self.F = np.zeros((n, n))
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        self.x_post, self.P_post = self.x.copy(), self.P.copy()
        self.y = np.zeros(0)
        self.S = np.zeros((0, 0))
        self.K = np.zeros((n, 0))
        self.H = np.zeros((0, n))
        self.R = np.zeros((0, 0))
        self.nis = float("nan")
        self.rejected = False
        self._expm: _Expm | None = None  # the discrete method's buffers, made on first use
        self._H_sel: dict[bytes, Matrix] = {}  # update_selected's H, by selection
        self._sel_idx: np.ndarray | None = None  # the last selection and its H
        self._sel_H = np.zeros((0, n))

    def _deriv(self, x: Vector, P: Matrix, u) -> tuple[Vector, Matrix]:
        """(x', P') = (f(x, u), F P + P F^T + Q)."""
        F = self.jacobian(x, u)
        FP = F @ P
        self.F = F
        return self.f(x, u), FP + FP.T + self.Q

    def predict(self, u, dt: float, steps: int | None = None, method: Method | None = None):
        """Propagate x and P over dt in ``steps`` substeps: RK4 (or Euler) on the two ODEs
        together, or ``"discrete"`` (:meth:`_discrete_step`).

        u: the input held over [t, t + dt] (anything f and F accept; None for none).
        """
        steps = self.steps if steps is None else steps
        method = self.method if method is None else method
        if steps < 1 or dt <= 0:
            raise ValueError(f"predict needs dt > 0 and steps >= 1, got dt={dt}, steps={steps}")
        h = dt / steps
        x, P = self.x, self.P
        if method == "discrete":
            fast = self.propagate
            for _ in range(steps):
                r = None if fast is None else fast(x, P, u, h, self.Q)
                if r is None:
                    x, P = self._discrete_step(x, P, u, h)
                else:
                    x, P, self.F = r
            self.x, self.P = x, _ensure_pd_inplace(P)
            self.x_prior, self.P_prior = x.copy(), self.P.copy()
            return
        if method == "rk4":
            for _ in range(steps):
                k1x, k1P = self._deriv(x, P, u)
                k2x, k2P = self._deriv(x + 0.5 * h * k1x, P + 0.5 * h * k1P, u)
                k3x, k3P = self._deriv(x + 0.5 * h * k2x, P + 0.5 * h * k2P, u)
                k4x, k4P = self._deriv(x + h * k3x, P + h * k3P, u)
                x = x + (h / 6.0) * (k1x + 2.0 * (k2x + k3x) + k4x)
                P = P + (h / 6.0) * (k1P + 2.0 * (k2P + k3P) + k4P)
        elif method == "euler":
            for _ in range(steps):
                kx, kP = self._deriv(x, P, u)
                x = x + h * kx
                P = P + h * kP
        else:
            raise ValueError(f"method must be 'discrete', 'rk4' or 'euler', got {method!r}")
        self.x, self.P = x, ensure_pd(P)
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()

    def _discrete_step(self, x: Vector, P: Matrix, u, h: float) -> tuple[Vector, Matrix]:
        """One step of the discrete propagation over h: the transition matrix of the Jacobian
        instead of the two ODEs integrated.

        The mean, with F0 = df/dx and f0 = f at the step's start (x, u):

            [[Phi0, g], [0, 1]] = exp([[F0 h, f0 h], [0, 0]]),   x(h) = x + g

        (g = phi1(F0 h) f0 h, phi1(Z) = (e^Z - I) / Z), and x(h/2) from exp of half that. This
        is the exact zero-order hold when f is affine in the states for fixed parameters and the
        parameters do not move (the joint model, f = [A(theta) x + B(theta) u; 0]: theta, and
        with it the Jacobian's parameter columns, stays out of its linearisation about x); for
        another f it is the local linearisation (second order).

        The covariance: P(h) = Phi P Phi^T + Qd with Phi the transition of the Jacobian F(t)
        along the mean. F moves during the step (the joint model's parameter columns G = dA x +
        dB u move with x), so Phi is Phi0 plus the first-order (Dyson) term in dF(s) = F(x(s)) -
        F0, by Simpson on s = 0, h/2, h:

            Phi ~ Phi0 + (h/6) (4 Phi0_h dF(h/2) Phi0_h + dF(h) Phi0),   Phi0_h = e^(F0 h/2)

        which is exact for the joint model's structure (dF is nonzero only in columns whose rows
        of F are zero, so every higher term vanishes) but for the quadrature. Qd = int_0^h
        Phi(h, s) Q Phi(h, s)^T ds by Simpson, Qd ~ h/6 (Phi Q Phi^T + 4 Phi_h Q Phi_h^T + Q),
        Phi_h = Phi(h, h/2) corrected the same way (trapezoid). The exponentials are
        :class:`_Expm` (degree-8 Taylor, scaling and squaring); the dimension comes from f.
        """
        n = self.dim_x
        ex = self._expm
        if ex is None:
            ex = self._expm = _Expm(n + 1)
            self._dX = np.empty((2, n))
        Zn = ex.Zn  # of Z = [[F0 h, f0 h], [0, 0]], whose last row stays zero
        if self.linearize is None:
            f0, F0 = self.f(x, u), self.jacobian(x, u)
        else:
            f0, F0 = self.linearize(x, u)
        self.F = F0
        np.multiply(F0, h, out=Zn)
        np.multiply(f0, h, out=ex.zc)
        E, Eh = ex()
        Phi0, Phih0 = E[:n, :n], Eh[:n, :n]
        dX = self._dX  # the mean's moves to h/2 and h
        dX[0] = Eh[:n, n]
        dX[1] = E[:n, n]
        if self.jacobian_change is None:
            F0 = F0.copy()  # F may hand back one buffer
            Dm, De = self.jacobian(x + dX[0], u) - F0, self.jacobian(x + dX[1], u) - F0
            self.F = F0
        else:
            Dm, De = self.jacobian_change(x, dX, u)
        # Phi = Phi0 + (h/6) (4 Phi0_h Dm + De Phi0_h) Phi0_h   (Phi0 = Phi0_h^2)
        # 2 Phi(h, h/2) = 2 Phi0_h + (h/2) (Phi0_h Dm + De Phi0_h)
        U = Phih0 @ Dm
        V = De @ Phih0
        W = U * 4.0
        W += V
        Phi = W @ Phih0
        Phi *= h / 6.0
        Phi += Phi0
        U += V
        U *= 0.5 * h
        U += Phih0
        U += Phih0  # 2 Phi(h, h/2)
        Qs = self.Q * (h / 6.0)
        P = Phi @ (P + Qs) @ Phi.T
        P += Qs
        P += U @ Qs @ U.T
        return x + dX[1], P

    def update(self, z, h: Callable[[Vector], Vector] | None, H, R, gate: float | None = None):
        """Discrete update with measurement z (m,).

        h: x -> predicted z (m,), or None for the linear h(x) = H x.
        H: (m, n) Jacobian dh/dx, or a callable x -> (m, n).
        R: (m, m) measurement-noise covariance (or (m,) diagonal).
        gate: innovation gate; when NIS exceeds it the measurement is rejected (x and P are
        left as predicted, ``rejected`` is set), as PX4's EKF2 gates its aiding sources.
        """
        z = np.asarray(z, dtype=float)
        if z.ndim != 1:
            raise ValueError(f"z must be a vector (m,), got shape {z.shape}")
        m, n = z.shape[0], self.dim_x
        x, P = self.x, self.P
        H = _matrix("H", H(x) if callable(H) else H, (m, n))
        R = _cov("R", R, m)
        zhat = H @ x if h is None else _vector("h(x)", h(x), m)
        y = z - zhat
        PHt = P @ H.T
        S = H @ PHt + R
        # One solve gives both K^T = S^-1 H P and S^-1 y (S is symmetric, so K = P H^T S^-1).
        sol = np.linalg.solve(S, np.column_stack((PHt.T, y)))
        K = sol[:, :n].T
        self.nis = float(y @ sol[:, n])
        self.rejected = gate is not None and not self.nis <= gate
        if self.rejected:
            self.y, self.S, self.H, self.R = y, S, H, R
            return y
        self.x = x + K @ y
        # Joseph form: (I-KH) P (I-KH)^T + K R K^T stays symmetric PSD for any K, even a
        # slightly suboptimal one from round-off, where P - K H P does not.
        IKH = self._I - K @ H
        self.P = ensure_pd(IKH @ P @ IKH.T + K @ R @ K.T)
        self.y, self.S, self.K, self.H, self.R = y, S, K, H, R
        self.x_post, self.P_post = self.x.copy(), self.P.copy()
        return y

    def update_selected(self, z, idx: np.ndarray, R, gate: float | None = None):
        """The update for a measurement of some of the states, z = x[idx] + v (H the selection
        matrix of rows idx): the same update as :meth:`update` with h=None and that H, written
        with slices (H P H^T = P[idx][:, idx], P H^T = P[:, idx], (I - K H) P = P - K P[idx]);
        one LAPACK Cholesky solve (posv) of S gives the gain and the NIS.

        idx: (m,) integer indices of the measured states; R: (m, m) (or (m,) diagonal)."""
        z = np.asarray(z, dtype=float)
        m, n = idx.shape[0], self.dim_x
        if z.shape != (m,):
            raise ValueError(f"z must have shape ({m},), got {z.shape}")
        if not (isinstance(R, np.ndarray) and R.shape == (m, m)):
            R = _cov("R", R, m)
        x, P = self.x, self.P
        y = z - x.take(idx)
        rhs = np.empty((n + 1, m))  # [P H^T; y^T]: posv solves S X = rhs^T
        C = P.take(idx, axis=1, out=rhs[:n])  # P H^T
        rhs[n] = y
        S = C.take(idx, axis=0)
        S += R
        if idx is self._sel_idx:
            H = self._sel_H
        else:
            key = idx.tobytes()
            if key not in self._H_sel:
                Hk = np.zeros((m, n))
                Hk[np.arange(m), idx] = 1.0
                self._H_sel[key] = Hk
            H = self._H_sel[key]
            self._sel_idx, self._sel_H = idx, H
        _, sol, info = _posv(S, rhs.T, lower=1)
        if info != 0:  # S not positive definite (P or R broken): the general solve decides
            return self.update(z, None, H, R, gate)
        solT = sol.T  # (n + 1, m): [K; (S^-1 y)^T]
        K = solT[:n]
        self.nis = float(y.dot(solT[n]))  # (y @ v's dot, without matmul's dispatch)
        self.rejected = gate is not None and not self.nis <= gate
        if self.rejected:
            self.y, self.S, self.H, self.R = y, S, H, R
            return y
        self.x = x + K @ y
        # Joseph form (I - K H) P (I - K H)^T + K R K^T = T + (K R - T H^T) K^T,
        # T = (I - K H) P = P - K C^T
        T = P - K @ C.T
        KR = K @ R
        KR -= T.take(idx, axis=1)
        T += KR @ K.T
        self.P = _ensure_pd_inplace(T)
        self.y, self.S, self.K, self.H, self.R = y, S, K, H, R
        self.x_post, self.P_post = self.x.copy(), self.P.copy()
        return y


# ---------------------------------------------------------------------------------------------
# Generic hybrid UKF


def integrate(f: Callable[[Vector, Vector], Vector], x: Vector, u, dt: float, steps: int,
              method: Method = "rk4") -> Vector:
    """x(t + dt) of x' = f(x, u) with u held, by RK4 (or Euler) in ``steps`` substeps."""
    h = dt / steps
    if method == "rk4":
        for _ in range(steps):
            k1 = f(x, u)
            k2 = f(x + 0.5 * h * k1, u)
            k3 = f(x + 0.5 * h * k2, u)
            k4 = f(x + h * k3, u)
            x = x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
    elif method == "euler":
        for _ in range(steps):
            x = x + h * f(x, u)
    else:
        raise ValueError(f"method must be 'rk4' or 'euler', got {method!r}")
    return x


class HybridUKF:
    """Continuous-discrete unscented Kalman filter on filterpy (model-agnostic).

    Every sigma point is integrated through x' = f(x, u) over dt (RK4 or Euler substeps), the
    prior is their weighted mean and covariance plus the discrete process noise Q dt (the first
    order discretisation of the spectral density Q: exact to O(dt^2), as the Euler step of the
    EKF's P' = ... + Q). Same attributes as :class:`HybridEKF` where they make sense (x, P, Q,
    x_prior, P_prior, x_post, P_post, y, S, K, nis); ``ukf`` is the filterpy object.

    ``f_rows(X, u) -> (m, n)``, optional: f of every row of X at once, so the sigma points are
    integrated together (the same steps, equal up to round-off; a fraction of the cost).

    Sigma points: MerweScaledSigmaPoints(alpha=1, beta=2, kappa=0) by default, so that every
    covariance weight is non-negative and the predicted P is positive semidefinite by
    construction (the popular alpha = 1e-3 puts a weight of about -1e6 on the centre point).
    filterpy's Cholesky needs a symmetric positive-definite P: it is symmetrised (and floored if
    needed) after every predict and update, and ``update`` redraws the sigma points from the
    current x and P (which may have been clipped or inflated since predict).
    """

    def __init__(
        self,
        f: Callable[[Vector, Vector], Vector],
        Q,
        x0,
        P0,
        *,
        steps: int = 1,
        method: Method = "rk4",
        alpha: float = 1.0,
        beta: float = 2.0,
        kappa: float = 0.0,
        f_rows: Callable[[Matrix, Vector], Matrix] | None = None,
    ):
        self.f = f
        # optional: f of every row of an (m, n) array at once (the sigma points propagated
        # together, the same RK4 or Euler steps; equal to f row by row up to round-off)
        self.f_rows = f_rows
        x0 = np.asarray(x0, dtype=float)
        if x0.ndim != 1:
            raise ValueError(f"x0 must be a vector (n,), got shape {x0.shape}")
        self.dim_x = n = x0.shape[0]
        self.Q = _cov("Q", Q, n)
        self.steps, self.method = steps, method
        # imported here: filterpy (and the scipy.stats it loads) costs each started process
        # about 0.6 s of CPU, and only the UKF (the report's studies) needs it
        from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

        self.points = MerweScaledSigmaPoints(n, alpha=alpha, beta=beta, kappa=kappa)
        # dim_z is only filterpy's initial buffer size: update() rebuilds it from h.
        self.ukf = UnscentedKalmanFilter(
            dim_x=n, dim_z=1, dt=1.0, hx=lambda x: x[:1], fx=self._fx, points=self.points
        )
        self.ukf.x = x0.copy()
        self.ukf.P = ensure_pd(_cov("P0", P0, n))
        self.ukf.x_prior, self.ukf.P_prior = self.x.copy(), self.P.copy()
        self.ukf.x_post, self.ukf.P_post = self.x.copy(), self.P.copy()
        self.nis = float("nan")

    # x and P live in the filterpy object.
    @property
    def x(self) -> Vector:
        return self.ukf.x

    @x.setter
    def x(self, value) -> None:
        self.ukf.x = _vector("x", value, self.dim_x).copy()

    @property
    def P(self) -> Matrix:
        return self.ukf.P

    @P.setter
    def P(self, value) -> None:
        self.ukf.P = ensure_pd(_matrix("P", value, (self.dim_x, self.dim_x)))

    x_prior = property(lambda self: self.ukf.x_prior)
    P_prior = property(lambda self: self.ukf.P_prior)
    x_post = property(lambda self: self.ukf.x_post)
    P_post = property(lambda self: self.ukf.P_post)
    y = property(lambda self: self.ukf.y)
    S = property(lambda self: self.ukf.S)
    K = property(lambda self: self.ukf.K)

    def _fx(self, x: Vector, dt: float, u=None, steps: int = 1, method: Method = "rk4"):
        return integrate(self.f, x, u, dt, steps, method)

    def predict(self, u, dt: float, steps: int | None = None, method: Method | None = None):
        """Propagate the sigma points through the ODE over dt; prior = UT + Q dt."""
        steps = self.steps if steps is None else steps
        method = self.method if method is None else method
        if steps < 1 or dt <= 0:
            raise ValueError(f"predict needs dt > 0 and steps >= 1, got dt={dt}, steps={steps}")
        if method not in ("rk4", "euler"):
            raise ValueError(f"method must be 'rk4' or 'euler', got {method!r}")
        k = self.ukf
        k.Q = self.Q * dt
        if self.f_rows is None:
            k.predict(dt=dt, u=u, steps=steps, method=method)
        else:  # filterpy's predict with the sigma points integrated together
            from filterpy.kalman import unscented_transform

            sig = integrate(self.f_rows, self.points.sigma_points(k.x, k.P), u, dt, steps,
                            method)
            k.sigmas_f = sig
            k.x, k.P = unscented_transform(sig, k.Wm, k.Wc, k.Q, k.x_mean, k.residual_x)
            k.sigmas_f = self.points.sigma_points(k.x, k.P)
            k.x_prior = k.x.copy()
        k.P = ensure_pd(k.P)
        k.P_prior = k.P.copy()

    def update(self, z, h: Callable[[Vector], Vector], R):
        """Unscented update with z (m,), h: x -> (m,), R (m, m) (or (m,) diagonal)."""
        z = np.asarray(z, dtype=float)
        if z.ndim != 1:
            raise ValueError(f"z must be a vector (m,), got shape {z.shape}")
        m = z.shape[0]
        R = _cov("R", R, m)
        k = self.ukf
        # filterpy's update uses the sigma points it drew after predict; redraw them from the
        # current (symmetrised, possibly clipped or inflated) x and P so they match.
        k.sigmas_f = self.points.sigma_points(k.x, k.P)
        k._dim_z = m
        k.update(z, R=R, hx=lambda s: _vector("h(x)", h(s), m))
        k.P = ensure_pd(k.P)
        k.P_post = k.P.copy()
        self.nis = float(k.y @ np.linalg.solve(k.S, k.y))
        return k.y
