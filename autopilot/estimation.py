"""State and parameter estimation: hybrid (continuous-discrete) EKF and UKF; the R-50 joint filter.

Two layers:

* Generic, model-agnostic cores that read like the textbook (Gelb 1974; Simon 2006, ch. 13-14):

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

* :class:`JointEKF` and :class:`JointUKF`: the R-50 joint filter on the augmented state

      xa = [x; theta],  x the 13 model states (lib.model.STATE_NAMES), theta a chosen subset of
      autopilot.lib.model.ESTIMABLE, each parameter a random walk theta' = w_theta,

      f(xa, u) = [A(theta) x + B(theta) u; 0]
      F(xa, u) = [[A(theta), G(x, u)], [0, 0]],   G[:, i] = dA_i x + dB_i u   (A, B affine in theta)
      y = H xa + v,  y = [u v w p q r phi theta],  H a constant (8, 13 + k) selection matrix.

  JointEKF propagates by the discrete method: f is affine in x for a fixed theta and theta does
  not move between measurements, so the mean's zero-order hold is exact and the transition matrix
  follows the parameter columns G as x moves during the step (exactly but for Simpson's rule).
  It agrees with RK4 of many substeps to about 1e-4 of the correlations and 1e-12 standard
  deviations of the mean (tests/test_estimation.py pins it), closer than RK4 with the two
  substeps the filter took before, for a fraction of the cost. The update uses that H selects:
  H P H^T = P[idx][:, idx], P H^T = P[:, idx], one Cholesky solve of S.

  With ``wind=True`` (the flight core's default) the augmented state ends with the wind:

      xa = [x; theta; w],  w = [w_n w_e w_d] the NED wind (ft/s), each a random walk w' = w_w,

      f = [A(theta) (x - E C w) + B(theta) u; 0; 0],   E = [I3; 0] (13, 3),
      F = [[A(theta), G, -A(theta) E C], [0, 0, 0], [0, 0, 0]],
      G[:, i] = dA_i (x - E C w) + dB_i u,

  the plant's form: u v w are the velocity over the ground (what the navigation solution
  measures), the aerodynamic derivatives act on the velocity relative to the air, and
  C = T_i^b(phi, theta, psi) rotates the wind into body axes with the measured attitude (the
  last Measurement's, held over the prediction like the input). Without the wind states a wind
  can only be explained by changed derivatives: a steady 3 m/s wind moves Xu, Zcol, Ncol, Ac
  and Alon far enough for the fault monitor to report them.

  Observability: the wind is seen through the moments and forces it makes on the airframe
  (Lu, Lv, Mu, Mv in p' and q', Xu, Yv, Zw in u' v' w', Nv, Nw in r'), a fixed pattern per
  axis unlike any parameter's, which multiplies a state or an input: a constant offset of that
  pattern is wind, a change proportional to the collective is Zcol and Ncol. Heading changes
  (the pattern turning with the body) and manoeuvres separate them further; in a hover at a
  held heading the steady wind is still found, from the trim it needs.

Default tuning (all in the model's units: ft, s, rad; Q entries are spectral densities, unit^2/s)
----------------------------------------------------------------------------------------------
Measurement noise R = diag(sigma^2), the plant's default navigation noise (SIM_NSE_U ... THE,
"a good GNSS/INS solution"), converted to model units:

    u v w    sigma = 0.164 ft/s  (0.05 m/s)
    p q r    sigma = 0.005 rad/s (0.3 deg/s)
    phi th   sigma = 0.002 rad   (0.11 deg)

Set R from the plant's SIM_NSE_ parameters when they are changed (``set_measurement_noise``). The
dissertation's R = diag(100, 100, 100, 3e-2, 3e-2, 3e-2) (chapter 3, eq. 39) is a far noisier
plant; it works too, the parameters just converge more slowly.

State process noise (the model is linear and identified; this covers gusts and the nonlinearity
the linear model leaves out): u v w 0.01 (ft/s)^2/s, p q r 1e-4 (rad/s)^2/s, flapping a b c d
and rfb 1e-6, phi theta 1e-7. Small, so that the residuals are explained by theta, not by x:
the velocity noise is what Xu competes with (u' = Xu u - g theta + Xa a + w_u).

Parameter process noise (the tuning knob, the "fictitious" noise of a random walk), per
parameter and *relative to the change it must follow*: q_i = s_i^2 / T with T = 30 s, s_i the
change the parameter must be able to follow unaided (its standard deviation grows by s_i in 30 s
when the data say nothing):

    Xu    s = 1.0   (faults of +1 ... +3)            q = 0.03     [1/s]^2/s
    Ac    s = 1.0   (the mixer fault 0.644 -> 5)     q = 0.03     [-]^2/s
    Alon  s = 0.03  (30 % of nominal 0.1)            q = 3e-5     [rad]^2/s
    Zcol  s = 0.87  (about 2 % of nominal -45.8)     q = 0.025    [ft/s^2]^2/s
    Ncol  s = 0.055 (about 2 % of nominal 3.0)       q = 1e-4     [rad/s^2]^2/s

Why (measured in tests/test_estimation.py and tests/bench/bench_estimation.py, 50 Hz, hover, an LQR
holding the helicopter):

* Xu is seen only through u' = Xu u, i.e. when u moves. Held at hover with no probing (u within
  about 0.1 ft/s) it is found late or not at all: of four seeded 25 s runs, two at about 10 s,
  two never. With a small probing signal on the inputs (|du| < 0.2, u swinging about 1 ft/s) a
  step -0.0505 -> 1.0 reaches 80 % in 1.4-1.7 s and then sits within about 0.1 rms of the truth.
  Larger q is faster but noisier (q = 0.1: 1.2-1.4 s, 0.10-0.15 rms; q = 0.01: 1.6-2.1 s,
  0.05-0.07 rms); 0.03 is the compromise.
* Ac multiplies the stabilizer-bar state c, which moves little without cyclic activity: it is
  barely moved without probing, whatever q is. Its q follows the size of its fault.
* Zcol and Ncol multiply the collective, nearly constant at hover: their columns of F are then
  constant and nearly collinear with the state noise, and a large q lets them drift with the
  noise. With the inputs frozen for 15 s (open loop, all five estimated) the default keeps both
  within 1-4 % of nominal; q 1000 times larger lets them wander 11-19 %, 10^4 times 30-43 %
  (and the wrong sign is then one bad manoeuvre away). They are followed when the collective moves;
  a fault monitor that sees a loss of effectiveness opens them up (:meth:`JointEKF.inflate_theta`
  or :meth:`JointEKF.set_theta_noise`). All the tuning can be changed in flight.

Wind process noise (``q_wind``, ft/s, north east down): 1.0, 1.0, 0.5 (ft/s)^2/s, sized for
turbulence of up to 1 m/s per axis with a correlation time of 15-50 s (the plant's Dryden
length of 50 m at 1-3 m/s): a Gauss-Markov process's increments have the spectral density
2 sigma^2 / tau, 0.4-1.4 (ft/s)^2/s. Initial standard deviation 5 m/s horizontal, 1 m/s down
(``P0_wind``), from zero (``wind0``). The estimate is ``StateEstimate.wind_ned_fps`` (and
``wind_ned_mps``) with its covariance ``wind_P``; ``StateEstimate.P`` stays that of [x; theta].

Parameter bounds (physical, clipped after every update; ``bounds=``):

    Xu   [-5, 5]    Zcol [-100, 0] (up collective always climbs)
    Ncol [0, 10]    (the torque reaction keeps its sign)   Ac [-10, 10]   Alon [-1, 1]

Clipping projects the estimate onto the violated bounds with the covariance as the metric
(Simon & Chia 2002: the minimum-variance estimate under the active constraints), so the states
correlated with a clipped parameter move consistently with it; P is left as it was (the
truncated distribution has a smaller covariance, so this is conservative, and it keeps the
parameter free to leave the bound when the data say so).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Literal

import numpy as np
from scipy.linalg import lapack

from autopilot.lib import model
from autopilot.lib.frames import body_to_ned
from autopilot.lib.model import ESTIMABLE, NU, NX, VEL, R50Params, S
from autopilot.lib.units import M_TO_FT
from autopilot.messages import Measurement, StateEstimate

Method = Literal["discrete", "rk4", "euler"]
Vector = np.ndarray
Matrix = np.ndarray

# Measured states, in Measurement.y order: [u v w p q r phi theta].
MEAS_STATES: tuple[str, ...] = ("u", "v", "w", "p", "q", "r", "phi", "theta")
MEAS_INDEX = np.array([getattr(S, n) for n in MEAS_STATES])
NZ = len(MEAS_STATES)

# The plant's default navigation noise (sitl SIM_NSE_U.. SIM_NSE_THE: 0.05 m/s, 0.005 rad/s,
# 0.002 rad), in model units.
DEFAULT_MEAS_SIGMA = np.array([0.05 * M_TO_FT] * 3 + [0.005] * 3 + [0.002] * 2)
DEFAULT_STATE_NOISE = np.array(
    # u     v     w     p     q     r     a     b     c     d     rfb   phi   theta
    [0.01, 0.01, 0.01, 1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-7, 1e-7]
)
DEFAULT_STATE_P0 = np.array(
    [1.0, 1.0, 1.0, 0.01, 0.01, 0.01, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4]
)
DEFAULT_THETA_NOISE: dict[str, float] = {
    "Xu": 0.03, "Zcol": 0.025, "Ncol": 1e-4, "Ac": 0.03, "Alon": 3e-5,
}
DEFAULT_THETA_P0: dict[str, float] = {  # initial standard deviation squared
    "Xu": 0.1**2, "Zcol": 1.0**2, "Ncol": 0.1**2, "Ac": 0.1**2, "Alon": 0.01**2,
}
# Wind states (NED, ft/s): random walks. Spectral density sized for turbulence of up to 1 m/s
# (3.3 ft/s) per axis with a correlation time of 15-50 s (the Dryden length 50 m at 1-3 m/s):
# the Gauss-Markov process's increments have the density 2 sigma^2 / tau, 0.4-1.4 (ft/s)^2/s.
NW = 3
WIND_NAMES: tuple[str, ...] = ("wind_n", "wind_e", "wind_d")
DEFAULT_WIND_NOISE = np.array([1.0, 1.0, 0.5])
DEFAULT_WIND_P0 = np.array([(5.0 * M_TO_FT) ** 2] * 2 + [(1.0 * M_TO_FT) ** 2])
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "Xu": (-5.0, 5.0), "Zcol": (-100.0, 0.0), "Ncol": (0.0, 10.0), "Ac": (-10.0, 10.0),
    "Alon": (-1.0, 1.0),
}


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
    square root met on the way). The caller writes Z into :attr:`Z`; every buffer is reused."""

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
        E = np.matmul(Z3, T)
        E += B[0]
        Eh = E
        for _ in range(s):
            Eh, E = E, E @ E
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
    ``fF(x, u) -> (f, F)``, optional: both at once, for the discrete method.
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
    ):
        self.f = f
        self.jacobian = F
        self.jacobian_change = dF
        self.linearize = fF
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
            for _ in range(steps):
                x, P = self._discrete_step(x, P, u, h)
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
        self.nis = float(y @ solT[n])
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
    ):
        self.f = f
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
        k.predict(dt=dt, u=u, steps=steps, method=method)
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


# ---------------------------------------------------------------------------------------------
# The R-50 joint filters


class _JointModel:
    """f, F, H of the augmented R-50 model [x; theta] (or [x; theta; w]) for a chosen set of
    parameter names.

    A(theta) = A0 + sum_i theta_i dA_i (exact: A and B are affine in theta), with A0, B0 the
    matrices at theta = 0 and dA_i, dB_i stacked so f and F cost a few small matmuls. [A B] is
    kept for the last theta (it changes only with theta, once per step at most), and F is
    filled into one buffer: its A block when theta changed, its parameter columns always.

    With ``wind`` the augmented state ends with the NED wind w (3,), ft/s, and the
    aerodynamics act on the velocity relative to the air, as in the plant:

        x' = A(theta) (x - E C w) + B(theta) u,   E = [I3; 0] (13, 3),  C = T_i^b (3, 3),

    C the inertial-to-body rotation of the measured attitude, carried in the input: the model's
    input is then ``ue = [u (4,); C.ravel() (9,)]`` (:meth:`wind_input`), held over the
    prediction like u. Then F = [[A, G, -A E C], [0, 0, 0], [0, 0, 0]] with
    G[:, i] = dA_i (x - E C w) + dB_i u: with x_air = x - E C w every product is the windless
    one on [x_air; u].
    """

    def __init__(self, params: R50Params, names: tuple[str, ...], wind: bool = False):
        k = len(names)
        self.k = k
        self.nw = NW if wind else 0
        self.n = NX + k + self.nw
        self.wind = wind
        A0, B0 = model.system_matrices(params.with_theta(names, np.zeros(k)))
        jac = model.parameter_jacobians(params, names)
        self.A0, self.B0 = A0, B0
        self.dA = np.array([dA for dA, _ in jac]).reshape(k, NX, NX)  # (k, 13, 13)
        self.dB = np.array([dB for _, dB in jac]).reshape(k, NX, NU)  # (k, 13, 4)
        self.dA_flat = self.dA.reshape(k, NX * NX)
        self.dB_flat = self.dB.reshape(k, NX * NU)
        self.dA_vel = self.dA[:, :, VEL]  # (k, 13, 3): the parameters' action on the air velocity
        self.nu = NU + (9 if wind else 0)  # the input f and F take
        # [A0 B0] and [dA_i dB_i] side by side: [A B] = AB0 + sum_i theta_i dAB_i, and
        # G[:, i] = dA_i x_air + dB_i u = dAB_i [x_air; u]
        self.AB0 = np.hstack([A0, B0])  # (13, 17)
        self.dAB = np.concatenate([self.dA, self.dB], axis=2)  # (k, 13, 17)
        self._dAB_flat = self.dAB.reshape(k, NX * (NX + NU))
        self.H = np.zeros((NZ, self.n))
        self.H[np.arange(NZ), MEAS_INDEX] = 1.0
        self._key: bytes | None = None  # theta of the cached [A B]
        # [A B] on top of the [dA_i dB_i] rows stacked by row then parameter: one product with
        # [x_air; u] gives f's states and the parameter columns G (linearize)
        self._stack = np.empty((NX * (1 + k), NX + NU))
        self._stack[NX:] = self.dAB.transpose(1, 0, 2).reshape(NX * k, NX + NU)
        self._AB = self._stack[:NX]
        self._fg = np.empty(NX * (1 + k))
        self._f = np.zeros(self.n)
        self._xu = np.empty(NX + NU)
        self._F = np.zeros((self.n, self.n))
        self._F_key: bytes | None = None  # theta of the A block in _F
        # views of the buffers, made once
        self._xu_x, self._xu_u = self._xu[:NX], self._xu[NX:]
        self._xu_vel = self._xu[VEL]
        self._f_x, self._fg_x = self._f[:NX], self._fg[:NX]
        self._fg_G = self._fg[NX:].reshape(NX, k)
        self._F_A, self._F_G = self._F[:NX, :NX], self._F[:NX, NX:NX + k]
        self._F_W = self._F[:NX, NX + k:]
        self._AB_A = self._AB[:, :NX]
        self._AB_vel = self._AB[:, VEL]
        self._dA_rk = self._stack[NX:, :NX]

    @staticmethod
    def wind_input(u: Vector, euler: Vector) -> Vector:
        """[u; C.ravel()] with C = T_i^b(phi, theta, psi), the NED-to-body rotation."""
        return np.concatenate([u, body_to_ned(*euler).T.ravel()])

    def _ab(self, theta: Vector) -> Matrix:
        """[A(theta) B(theta)] (13, 17), cached for the last theta (read only)."""
        key = theta.tobytes()
        if key != self._key:
            np.dot(theta, self._dAB_flat, out=self._AB.reshape(-1))
            self._AB += self.AB0
            self._key = key
        return self._AB

    def AB(self, theta: Vector) -> tuple[Matrix, Matrix]:
        """A(theta) (13, 13), B(theta) (13, 4)."""
        AB = self._ab(np.asarray(theta, dtype=float))
        return AB[:, :NX].copy(), AB[:, NX:].copy()

    def _load(self, xa: Vector, u: Vector) -> Matrix | None:
        """[A B] of xa's theta cached, and [x_air; u] in the product buffer; C (with wind)."""
        k = self.k
        self._ab(xa[NX:NX + k])
        self._xu_x[...] = xa[:NX]
        if not self.wind:
            self._xu_u[...] = u
            return None
        self._xu_u[...] = u[:NU]
        C = u[NU:].reshape(3, 3)
        self._xu_vel -= C @ xa[NX + k:]
        return C

    def f(self, xa: Vector, u: Vector) -> Vector:
        """[A(theta) (x - E C w) + B(theta) u; 0] (n,)."""
        self._load(xa, u)
        out = np.zeros(self.n)
        np.dot(self._AB, self._xu, out=out[:NX])
        return out

    def F(self, xa: Vector, u: Vector) -> Matrix:
        """df/dxa (n, n): [[A(theta), G, -A E C], 0], G[:, i] = dA_i (x - E C w) + dB_i u. The
        model's buffer, rewritten by the next call: copy it to keep it."""
        C = self._load(xa, u)
        if self._F_key != self._key:
            self._F_A[...] = self._AB_A
            self._F_key = self._key
        self._F_G[...] = (self._stack[NX:] @ self._xu).reshape(NX, self.k)
        if C is not None:
            np.negative(self._AB_vel @ C, out=self._F_W)
        return self._F

    def linearize(self, xa: Vector, u: Vector) -> tuple[Vector, Matrix]:
        """(f, F) at (xa, u) from one product: the model's buffers, rewritten by the next call."""
        C = self._load(xa, u)
        if self._F_key != self._key:
            self._F_A[...] = self._AB_A
            self._F_key = self._key
        np.dot(self._stack, self._xu, out=self._fg)
        self._f_x[...] = self._fg_x
        self._F_G[...] = self._fg_G
        if C is not None:
            np.negative(self._AB_vel @ C, out=self._F_W)
        return self._f, self._F

    def dF(self, xa: Vector, dXa: Matrix, u: Vector) -> np.ndarray:
        """F(xa + dXa[j], u) - F(xa, u) (m, n, n): F is affine in x and w, so the change is the
        parameter columns' dA_i dx_air_j alone (one product for every j; theta's rows of dXa
        must be zero, as they are along the mean, where theta' = 0)."""
        m = dXa.shape[0]
        k = self.k
        out = np.zeros((m, self.n, self.n))
        dx = dXa[:, :NX]
        if self.wind:
            C = u[NU:].reshape(3, 3)
            dx = dx.copy()
            dx[:, VEL] -= dXa[:, NX + k:] @ C.T
        G = self._dA_rk @ dx.T  # (13 k, m): dA_i dx_j, row r k + i
        out[:, :NX, NX:NX + k] = G.reshape(NX, k, m).transpose(2, 0, 1)
        return out

    def h(self, xa: Vector) -> Vector:
        return xa[MEAS_INDEX]


class _JointFilter:
    """What JointEKF and JointUKF share: construction, tuning, bounds, the step API."""

    DEFAULT_METHOD: Method = "rk4"
    METHODS: tuple[Method, ...] = ("rk4", "euler")

    def __init__(
        self,
        params: R50Params | None = None,
        theta_names: Sequence[str] = ("Xu",),
        *,
        theta0: Sequence[float] | None = None,
        x0=None,
        P0_x=None,
        P0_theta: Mapping[str, float] | None = None,
        q_x=None,
        q_theta: Mapping[str, float] | None = None,
        R=None,
        bounds: Mapping[str, tuple[float, float]] | None = None,
        steps: int | None = None,
        method: Method | None = None,
        t0: float = 0.0,
        wind: bool = False,
        wind0=None,
        P0_wind=None,
        q_wind=None,
    ):
        names = tuple(theta_names)
        bad = [n for n in names if n not in ESTIMABLE]
        if bad or len(set(names)) != len(names):
            raise ValueError(f"theta_names {names}: each must be one of {ESTIMABLE}, once")
        self.params = model.load("hover") if params is None else params
        self.theta_names = names
        self.model = m = _JointModel(self.params, names, wind=wind)
        self.k, self.n, self.nw = m.k, m.n, m.nw
        self.wind = wind
        self._th = slice(NX, NX + m.k)  # theta's rows in the augmented state
        self._w = slice(NX + m.k, m.n)  # the wind's (empty without wind)
        self.euler = np.zeros(3)  # the attitude the wind is rotated with (the last measured)
        self.idx = {nm: NX + i for i, nm in enumerate(names)}
        self.theta_nominal = self.params.theta(names)
        b = dict(DEFAULT_BOUNDS)
        b.update(bounds or {})
        self.lo = np.array([b[nm][0] for nm in names])
        self.hi = np.array([b[nm][1] for nm in names])
        if np.any(self.lo >= self.hi):
            raise ValueError(f"bounds: lo must be < hi for {names}, got lo={self.lo}, hi={self.hi}")
        method = self.DEFAULT_METHOD if method is None else method
        if method not in self.METHODS:
            raise ValueError(f"method must be one of {self.METHODS}, got {method!r}")
        steps = (1 if method == "discrete" else 2) if steps is None else steps
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        self.steps, self.method = steps, method
        self.R = _cov("R", DEFAULT_MEAS_SIGMA**2 if R is None else R, NZ)
        qx = DEFAULT_STATE_NOISE if q_x is None else q_x
        qx = np.full(NX, float(qx)) if np.ndim(qx) == 0 else _vector("q_x", qx, NX)
        qt = dict(DEFAULT_THETA_NOISE)
        qt.update(q_theta or {})
        if not wind and (wind0 is not None or P0_wind is not None or q_wind is not None):
            raise ValueError("wind0, P0_wind and q_wind need wind=True")
        qw = DEFAULT_WIND_NOISE if q_wind is None else q_wind
        qw = np.full(NW, float(qw)) if np.ndim(qw) == 0 else _vector("q_wind", qw, NW)
        self._Q0 = np.diag(np.concatenate([qx, [qt[nm] for nm in names],
                                           qw if wind else []]))
        p0x = DEFAULT_STATE_P0 if P0_x is None else P0_x
        p0t = dict(DEFAULT_THETA_P0)
        p0t.update(P0_theta or {})
        P0 = np.zeros((self.n, self.n))
        P0[:NX, :NX] = _cov("P0_x", p0x, NX)
        P0[self._th, self._th] = np.diag([p0t[nm] for nm in names])
        if wind:
            P0[self._w, self._w] = _cov("P0_wind", DEFAULT_WIND_P0 if P0_wind is None
                                        else P0_wind, NW)
        self._P0 = P0
        self._x0 = np.zeros(NX) if x0 is None else _vector("x0", x0, NX).copy()
        self._theta0 = (self.theta_nominal.copy() if theta0 is None
                        else _vector("theta0", theta0, self.k).copy())
        self._wind0 = (np.zeros(self.nw) if wind0 is None
                       else _vector("wind0", wind0, NW).copy())
        self.t = t0
        self._t0 = t0
        self.core = self._make_core(
            np.concatenate([self._x0, self._theta0, self._wind0]), self._P0.copy(),
            self._Q0.copy()
        )

    # subclasses: the filter core and how it updates
    def _make_core(self, xa0: Vector, P0: Matrix, Q: Matrix):
        raise NotImplementedError

    def _core_update(self, y: Vector, gate: float | None = None) -> Vector:
        raise NotImplementedError

    # state access
    @property
    def x(self) -> Vector:
        """The augmented mean [x; theta] (13 + k,), or [x; theta; w] (13 + k + 3,) with wind."""
        return self.core.x

    @property
    def P(self) -> Matrix:
        """The augmented covariance (n, n), n = 13 + k (+ 3 with wind)."""
        return self.core.P

    @property
    def theta(self) -> Vector:
        return self.core.x[self._th].copy()

    def wind_belief(self) -> tuple[Vector, Matrix] | None:
        """The wind estimate: (NED wind (3,) ft/s, its covariance (3, 3)), copies; None without
        wind states."""
        if not self.wind:
            return None
        return self.core.x[self._w].copy(), self.core.P[self._w, self._w].copy()

    @property
    def Q(self) -> Matrix:
        """Process-noise spectral density (n, n), the core's own (edit via setters)."""
        return self.core.Q

    @property
    def nis(self) -> float:
        return self.core.nis

    def _input(self, u, euler=None) -> Vector:
        """The model's input: u (4,), with wind [u; C.ravel()] (C from ``euler``, default the
        last measured attitude)."""
        u = _vector("u", u, NU)
        if not self.wind:
            return u
        eul = self.euler if euler is None else _vector("euler", euler, 3)
        return self.model.wind_input(u, eul)

    def f(self, xa, u, euler=None) -> Vector:
        """The augmented dynamics f(xa, u) (with wind: at the attitude ``euler``, default the
        last measured)."""
        return self.model.f(_vector("xa", xa, self.n), self._input(u, euler))

    def jacobian(self, xa, u, euler=None) -> Matrix:
        """The analytic Jacobian df/dxa (a new array)."""
        return self.model.F(_vector("xa", xa, self.n), self._input(u, euler)).copy()

    # the loop
    def set_attitude(self, euler) -> None:
        """The attitude [phi theta psi] (rad) the wind is rotated into body axes with over the
        next predictions; a Measurement given to update sets it (non-finite: kept)."""
        e = _vector("euler", euler, 3)
        if np.all(np.isfinite(e)):
            self.euler = e.copy()

    def predict(self, u, dt: float) -> None:
        """Propagate over dt with the input u (4,) held (the command sent at the interval's
        start); with wind, the wind is rotated with the attitude last measured."""
        self.core.predict(self._input(u), dt, self.steps, self.method)
        self.t += dt

    def update(self, meas: Measurement | Sequence[float] | np.ndarray,
               gate: float | None = None) -> Vector:
        """Fuse one measurement (a Measurement, or y = [u v w p q r phi theta]); returns the
        innovation y - H x. With ``gate`` (EKF only) a measurement whose NIS exceeds it is
        rejected (:attr:`rejected`)."""
        if isinstance(meas, Measurement):
            self.t = meas.t_s
        y = _vector("y", meas.y if isinstance(meas, Measurement) else meas, NZ)
        innov = self._core_update(y, gate)
        self._clip()
        # the attitude for the next predictions: the measured one (a bare y has no heading:
        # the last one is kept)
        if isinstance(meas, Measurement):
            self.set_attitude(meas.euler_rad)
        else:
            self.set_attitude([y[6], y[7], self.euler[2]])
        return innov

    def step(self, u, dt: float, meas: Measurement | Sequence[float] | np.ndarray | None,
             gate: float | None = None) -> StateEstimate:
        """predict(u, dt), then update(meas) unless meas is None; the new estimate."""
        self.predict(u, dt)
        if meas is not None:
            self.update(meas, gate)
        return self.estimate()

    def estimate(self) -> StateEstimate:
        x = self.core.x.copy()  # x and theta: views of one copy
        y = self.core.y
        P = self.core.P
        nxt = NX + self.k
        return StateEstimate(
            t_s=self.t, x=x[:NX], theta=x[self._th], theta_names=self.theta_names,
            P=P[:nxt, :nxt].copy(), nis=self.core.nis,
            innovation=np.zeros(0) if y is None else np.array(y, dtype=float).reshape(-1),
            wind_ned_fps=x[self._w] if self.wind else None,
            wind_P=P[self._w, self._w].copy() if self.wind else None,
        )

    # bounds
    def _clip(self) -> None:
        x, P = self.core.x, self.core.P
        th = x[self._th]
        # the common case (inside every bound) in plain floats: no array temporaries
        for v, a, b in zip(th.tolist(), self.lo.tolist(), self.hi.tolist(), strict=True):
            if v < a or v > b:
                break
        else:
            return
        viol = (th < self.lo) | (th > self.hi)
        target = np.clip(th, self.lo, self.hi)
        rows = NX + np.flatnonzero(viol)
        # P-weighted projection onto theta_j = bound_j for the violated j (Simon & Chia 2002).
        d = x[rows] - target[viol]
        Pd = P[:, rows]
        xnew = x - Pd @ np.linalg.solve(P[np.ix_(rows, rows)], d)
        # exact on the bound after round-off
        xnew[self._th] = np.clip(xnew[self._th], self.lo, self.hi)
        self.core.x = xnew
        if isinstance(self.core, HybridUKF):
            self.core.ukf.x_post = xnew.copy()
        else:
            self.core.x_post = xnew.copy()

    # tuning, all changeable in flight
    def set_theta_noise(self, q: Mapping[str, float] | None = None, **kw: float) -> None:
        """Parameter process noise (spectral density, unit^2/s) by name, e.g. Xu=0.1."""
        q = {**(q or {}), **kw}
        for nm, val in q.items():
            if nm not in self.idx:
                raise ValueError(f"{nm!r} is not estimated here: {self.theta_names}")
            if val < 0:
                raise ValueError(f"theta noise for {nm} must be >= 0, got {val}")
            i = self.idx[nm]
            self.core.Q[i, i] = float(val)

    def theta_noise(self) -> dict[str, float]:
        return {nm: float(self.core.Q[i, i]) for nm, i in self.idx.items()}

    def set_state_noise(self, q) -> None:
        """State process noise spectral density: (13,) per state, or a scalar for all."""
        qx = np.full(NX, float(q)) if np.ndim(q) == 0 else _vector("q_x", q, NX)
        Q = self.core.Q
        Q[:NX, :NX] = np.diag(qx)

    def set_wind_noise(self, q) -> None:
        """Wind process noise spectral density ((ft/s)^2/s): (3,) north, east, down, or a
        scalar for all."""
        if not self.wind:
            raise ValueError("no wind states (wind=False)")
        qw = np.full(NW, float(q)) if np.ndim(q) == 0 else _vector("q_wind", q, NW)
        if np.any(qw < 0):
            raise ValueError(f"wind noise must be >= 0, got {qw}")
        self.core.Q[self._w, self._w] = np.diag(qw)

    def wind_noise(self) -> Vector:
        """The wind's process noise spectral density (3,), north east down ((ft/s)^2/s)."""
        if not self.wind:
            raise ValueError("no wind states (wind=False)")
        return np.diag(self.core.Q)[self._w].copy()

    def set_measurement_noise(self, R) -> None:
        """R: (8, 8), or (8,) variances of [u v w p q r phi theta]."""
        self.R = _cov("R", R, NZ)

    def set_bounds(self, bounds: Mapping[str, tuple[float, float]]) -> None:
        for nm, (lo, hi) in bounds.items():
            if nm not in self.idx or lo >= hi:
                raise ValueError(f"bounds {nm}: ({lo}, {hi}) for one of {self.theta_names}")
            j = self.idx[nm] - NX
            self.lo[j], self.hi[j] = lo, hi
        self._clip()

    def inflate_theta(self, names: Sequence[str] | str, factor: float) -> None:
        """Multiply the variance of the named parameters by ``factor`` (their cross-covariances
        by sqrt(factor), so the correlations and positive definiteness are kept): P <- D P D,
        D = diag(1 ... sqrt(factor) ...). The hook a fault monitor uses to let an estimate move."""
        if isinstance(names, str):
            names = (names,)
        if factor <= 0:
            raise ValueError(f"inflate factor must be > 0, got {factor}")
        dvec = np.ones(self.n)
        for nm in names:
            if nm not in self.idx:
                raise ValueError(f"{nm!r} is not estimated here: {self.theta_names}")
            dvec[self.idx[nm]] = np.sqrt(factor)
        self.core.P = self.core.P * np.outer(dvec, dvec)

    # the belief, as a flight core handles it (FlightCore: touchdown, ground, sensor faults)
    @property
    def rejected(self) -> bool:
        """Whether the innovation gate refused the last update's measurement (EKF only)."""
        return bool(getattr(self.core, "rejected", False))

    def theta_belief(self) -> tuple[Vector, Matrix]:
        """The parameter belief: (theta (k,), its covariance (k, k)), copies."""
        th = self._th
        return self.core.x[th].copy(), self.core.P[th, th].copy()

    def set_theta_belief(self, theta, P_tt) -> None:
        """Replace the parameter belief (an earlier one from :meth:`theta_belief`: freeze, hold,
        roll back), uncorrelated with the states (a block-diagonal of two PD blocks: still
        PD). The states' (and the wind's) belief is kept."""
        core, th = self.core, self._th
        core.x[th] = theta
        P = core.P.copy()
        P[th, :] = 0.0
        P[:, th] = 0.0
        P[th, th] = P_tt
        core.P = P

    def set_wind_belief(self, wind, P_ww) -> None:
        """Replace the wind belief (an earlier one from :meth:`wind_belief`: hold, roll back),
        uncorrelated with the states and the parameters, whose belief is kept."""
        if not self.wind:
            raise ValueError("no wind states (wind=False)")
        core, w = self.core, self._w
        core.x[w] = _vector("wind", wind, NW)
        P = core.P.copy()
        P[w, :] = 0.0
        P[:, w] = 0.0
        P[w, w] = _matrix("P_ww", P_ww, (NW, NW))
        core.P = P

    def hold_states(self, t_s: float) -> None:
        """The states known: zero (at rest), with their covariance at construction,
        uncorrelated with the parameters and the wind, whose belief is kept; the filter's time
        is t_s."""
        core = self.core
        core.x[:NX] = 0.0
        P = core.P.copy()
        P[:NX, :] = 0.0
        P[:, :NX] = 0.0
        P[:NX, :NX] = self._P0[:NX, :NX]
        core.P = P
        self.t = t_s

    def know_theta(self, theta, var: float = 1e-12) -> None:
        """The parameters known from now on: theta with variance ``var``, uncorrelated with the
        states and the wind (whose belief is kept), and no random walk (q_theta = 0)."""
        th = self._th
        P = self.core.P.copy()
        P[th, :] = 0.0
        P[:, th] = 0.0
        P[th, th] = np.eye(self.k) * var
        self.reset(x0=self.core.x[:NX].copy(), theta0=theta, P0=P, t0=self.t,
                   wind0=self.core.x[self._w].copy() if self.wind else None)
        self.set_theta_noise({n: 0.0 for n in self.theta_names})

    def reset(self, x0=None, theta0=None, P0=None, t0: float | None = None,
              wind0=None) -> None:
        """Back to an initial belief (defaults: those given at construction); tuning is kept."""
        x = self._x0 if x0 is None else _vector("x0", x0, NX)
        th = self._theta0 if theta0 is None else _vector("theta0", theta0, self.k)
        if wind0 is not None and not self.wind:
            raise ValueError("wind0 needs wind=True")
        w = self._wind0 if wind0 is None else _vector("wind0", wind0, NW)
        self.core.x = np.concatenate([x, th, w])
        self.core.P = self._P0.copy() if P0 is None else _cov("P0", P0, self.n)
        self.core.nis = float("nan")
        self.t = self._t0 if t0 is None else t0


class JointEKF(_JointFilter):
    """Joint (state + parameter) hybrid EKF for the R-50.

    Construction (all optional; defaults and their rationale in the module docstring):
        params      R50Params, the nominal model (default autopilot.lib.model.load('hover'))
        theta_names subset of ESTIMABLE, estimated as random walks (default ('Xu',))
        theta0      (k,) initial estimate (default: the nominal values in params)
        x0 (13,), P0_x (13,) or (13, 13), P0_theta dict name -> variance
        q_x (13,) state process-noise spectral density; q_theta dict name -> spectral density
        R (8, 8) or (8,) measurement noise of y = [u v w p q r phi theta]
        bounds dict name -> (lo, hi)
        method      "discrete" (default): the covariance through the transition matrix of the
                    Jacobian over the step, the mean by the exact zero-order hold
                    (:meth:`HybridEKF._discrete_step`); "rk4" or "euler": the mean and
                    covariance ODEs integrated together
        steps       substeps per predict (default 1 for "discrete", 2 for "rk4"/"euler")
        wind        estimate the NED wind (three more states; default False), with wind0 (3,)
                    ft/s, P0_wind (3,) or (3, 3), q_wind (3,) or a scalar

    Loop: ``step(u, dt, meas) -> StateEstimate`` (= predict then update); the core
    :class:`HybridEKF` is ``self.core`` (x, P, F, K, y, S, nis, prior and posterior). The update
    is :meth:`HybridEKF.update_selected` (y measures 8 of the states).
    """

    DEFAULT_METHOD: Method = "discrete"
    METHODS: tuple[Method, ...] = ("discrete", "rk4", "euler")

    def _make_core(self, xa0, P0, Q):
        return HybridEKF(self.model.f, self.model.F, Q, xa0, P0, steps=self.steps,
                         method=self.method, dF=self.model.dF, fF=self.model.linearize)

    def _core_update(self, y, gate=None):
        # h is linear, a selection of the states: the update by slices
        return self.core.update_selected(y, MEAS_INDEX, self.R, gate)


class JointUKF(_JointFilter):
    """Joint hybrid UKF twin of :class:`JointEKF` (same construction and step API, wind states
    included: the sigma points go through the same f), with
    sigma-point options alpha, beta, kappa; the core is a :class:`HybridUKF` whose discrete
    process noise is Q dt."""

    def __init__(self, *args, alpha: float = 1.0, beta: float = 2.0, kappa: float = 0.0, **kw):
        self._ukf_opts = dict(alpha=alpha, beta=beta, kappa=kappa)
        super().__init__(*args, **kw)

    def _make_core(self, xa0, P0, Q):
        return HybridUKF(self.model.f, Q, xa0, P0, steps=self.steps, method=self.method,
                         **self._ukf_opts)

    def _core_update(self, y, gate=None):
        if gate is not None:
            raise ValueError("JointUKF: innovation gating is not implemented")
        return self.core.update(y, self.model.h, self.R)
