"""The R-50 joint filter: the model states and a chosen set of parameters in one filter.

:class:`JointEKF` and :class:`JointUKF` run on the augmented state

      xa = [x; theta],  x the 13 model states (lib.model.STATE_NAMES), theta a chosen subset of
      autopilot.lib.model.ESTIMABLE, each parameter a random walk theta' = w_theta,

      f(xa, u) = [A(theta) x + B(theta) u; 0]
      F(xa, u) = [[A(theta), G(x, u)], [0, 0]],   G[:, i] = dA_i x + dB_i u   (A, B affine in theta)
      y = H xa + v,  y = [u v w p q r phi theta],  H a constant (8, 13 + k) selection matrix.
      (``measured=`` selects a subset of y, e.g. the dissertation's chapter-3 u v w p q r.)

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
from collections.abc import Mapping, Sequence

import numpy as np

from autopilot.estimation.filters import (
    HybridEKF,
    HybridUKF,
    Matrix,
    Method,
    Vector,
    _cov,
    _ensure_pd_inplace,
    _matrix,
    _vector,
)
from autopilot.estimation.propagate import JointPropagator
from autopilot.lib import model
from autopilot.lib.model import ESTIMABLE, NU, NX, VEL, R50Params, S
from autopilot.lib.units import M_TO_FT
from autopilot.messages import Measurement, StateEstimate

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
# ... and for a vehicle found airborne (its state unknown: JointEKF.open_states): velocities to
# 10 ft/s, rates and the yaw damper's state to 1 rad/s, flapping to 0.1 rad, attitude to 0.3
# rad (sd). At rest's P0 the unmeasured yaw damper is known to 0.01 rad/s, and the r it drives
# (Nrfb -33 /s) can only be explained by the parameters
AIRBORNE_STATE_P0 = np.array(
    # u      v      w      p    q    r    a     b     c     d     rfb  phi  theta
    [100.0, 100.0, 100.0, 1.0, 1.0, 1.0, 0.01, 0.01, 0.01, 0.01, 1.0, 0.1, 0.1]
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
        """[u; C.ravel()] with C = T_i^b(phi, theta, psi), the NED-to-body rotation (Castillo's
        eq. 43, frames.body_to_ned's transpose: its expressions, row by row, in one array)."""
        phi, th, psi = (euler.tolist() if isinstance(euler, np.ndarray)
                        else [float(a) for a in euler])
        cf, sf = math.cos(phi), math.sin(phi)
        ct, st = math.cos(th), math.sin(th)
        cp, sp = math.cos(psi), math.sin(psi)
        return np.array([*(u.tolist() if isinstance(u, np.ndarray) else [float(a) for a in u]),
                         ct * cp, ct * sp, -st,
                         sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct,
                         cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct])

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

    def f_rows(self, X: Matrix, u: Vector) -> Matrix:
        """f of every row of X (m, n) at once (the UKF's sigma points)."""
        k = self.k
        xu = np.empty((X.shape[0], NX + NU))
        xu[:, :NX] = X[:, :NX]
        xu[:, NX:] = u[:NU]
        if self.wind:
            xu[:, VEL] -= X[:, NX + k:] @ u[NU:].reshape(3, 3).T
        out = np.zeros_like(X)
        out[:, :NX] = xu @ self.AB0.T
        for i in range(k):
            out[:, :NX] += X[:, NX + i:NX + i + 1] * (xu @ self.dAB[i].T)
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
        measured: Sequence[str] | None = None,
    ):
        names = tuple(theta_names)
        # the measured subset of y = [u v w p q r phi theta] (default all of it): y keeps its
        # 8 entries, the update uses these, R is theirs
        if measured is None:
            self.measured, self._ysel, self._meas_idx = MEAS_STATES, None, MEAS_INDEX
        else:
            ms = tuple(measured)
            if not ms or len(set(ms)) != len(ms) or any(m not in MEAS_STATES for m in ms):
                raise ValueError(f"measured {ms}: a non-empty subset of {MEAS_STATES}, once each")
            self.measured = ms
            self._ysel = np.array([MEAS_STATES.index(m) for m in ms])
            self._meas_idx = MEAS_INDEX[self._ysel]
        self._nz = len(self.measured)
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
        # param_column_sensitivity's buffers and their parameters' dA_vel, by names
        self._dG: dict[tuple[str, ...], tuple[np.ndarray, np.ndarray]] = {}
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
        self.R = _cov("R", (DEFAULT_MEAS_SIGMA**2 if self._ysel is None
                            else DEFAULT_MEAS_SIGMA[self._ysel]**2) if R is None else R,
                      self._nz)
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

    def param_column_sensitivity(self, names: Sequence[str] | None = None) -> np.ndarray:
        """dG (r, 13, n): how the Jacobian's columns of the parameters ``names`` (default all,
        r of them) G[:, i] = dA_i x_air + dB_i u change with the augmented state,
        G_i(xa + d) - G_i(xa) = dG[i] @ d: x_air = x - E C w (C from the last measured
        attitude), so dA_i on the states and -dA_i E C on the wind, zero on the parameters.
        A buffer kept per ``names`` and rewritten by the next call: copy it to keep it."""
        m = self.model
        key = tuple(self.theta_names if names is None else names)
        cached = self._dG.get(key)
        if cached is None:
            rows = [self.theta_names.index(nm) for nm in key]
            buf = np.zeros((len(rows), NX, self.n))
            buf[:, :, :NX] = m.dA[rows]
            cached = self._dG[key] = (buf, m.dA_vel[rows])
        buf, dA_vel = cached
        if self.wind:
            C = m.wind_input(np.zeros(NU), self.euler)[NU:].reshape(3, 3)
            np.negative(dA_vel @ C, out=buf[:, :, self._w])
        return buf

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
        if all(map(math.isfinite, e.tolist())):  # (three floats: no array temporaries)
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
        innov = self._core_update(y if self._ysel is None else y[self._ysel], gate)
        self._clip()
        # the attitude for the next predictions: the measured one (a bare y has no heading:
        # the last one is kept)
        if isinstance(meas, Measurement):
            self.set_attitude(meas.euler_rad)
        elif self._ysel is None:
            self.set_attitude([y[6], y[7], self.euler[2]])
        else:  # the attitude measured where it is, estimated where not
            x = self.core.x
            self.set_attitude([y[6] if "phi" in self.measured else x[S.phi],
                               y[7] if "theta" in self.measured else x[S.theta],
                               self.euler[2]])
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
            # (the update's innovation is a new array each time, never written: not copied)
            innovation=np.zeros(0) if y is None else np.asarray(y, dtype=float).reshape(-1),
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
        """R: (8, 8), or (8,) variances of [u v w p q r phi theta] (of the ``measured``
        subset, when one was given)."""
        self.R = _cov("R", R, self._nz)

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

    def apply_jump(self, direction, size: float, var: float) -> None:
        """A jump of the truth found after the fact (autopilot.jump_glr): the filter's error
        it left is ``size`` times ``direction`` (n,) with ``var`` the size's variance; the
        mean moves by it and the covariance grows by var direction direction' (Willsky and
        Jones' correction), then the bounds are enforced."""
        e = _vector("direction", direction, self.n)
        if not (math.isfinite(size) and math.isfinite(var) and var >= 0.0):
            raise ValueError(f"apply_jump: size={size} and var={var} >= 0 must be finite")
        core = self.core
        core.x = core.x + size * e
        core.P = _ensure_pd_inplace(core.P + var * np.outer(e, e))
        self._clip()

    def constrain_theta(self, coef: Mapping[str, float], value: float = 0.0,
                        var: float = 0.0) -> float:
        """Fuse the linear pseudo-measurement sum_i coef_i theta_i = value with variance
        ``var`` (0: a perfect one, the estimate projected onto the constraint with the
        covariance as the metric, Simon & Chia 2002): one scalar update of the whole augmented
        state, so the states and the wind correlated with the parameters move with them.
        The hook a fault hypothesis that ties parameters together uses (the collective's loss
        of effectiveness scales Zcol and Ncol alike: Zcol / Zcol_0 - Ncol / Ncol_0 = 0).
        Returns the constraint's residual before the update."""
        if var < 0 or not np.isfinite(var) or not np.isfinite(value):
            raise ValueError(f"constrain_theta: var={var} must be >= 0, value={value} finite")
        c = np.zeros(self.n)
        for nm, a in coef.items():
            if nm not in self.idx:
                raise ValueError(f"{nm!r} is not estimated here: {self.theta_names}")
            c[self.idx[nm]] = float(a)
        core = self.core
        x, P = core.x, core.P
        Pc = P @ c
        s = float(c @ Pc) + var
        r = float(value - c @ x)
        if not s > 0.0:
            return r
        K = Pc / s
        core.x = x + K * r
        # (I - K c^T) P (I - K c^T)^T + var K K^T = P - s K K^T = P - K (P c)^T: the Joseph
        # form and the short one agree for the optimal gain; symmetrised and checked
        core.P = _ensure_pd_inplace(P - np.outer(K, Pc))
        self._clip()
        return r

    # the belief, as a flight core handles it (FlightCore: touchdown, ground, sensor faults)
    @property
    def rejected(self) -> bool:
        """Whether the innovation gate refused the last update's measurement (EKF only)."""
        return bool(getattr(self.core, "rejected", False))

    def restore_prior(self) -> None:
        """Back to this cycle's prior: the mean and covariance as the last predict left them,
        before the update fused since (the caller changes the prior, e.g. opens a parameter,
        and fuses the same measurement again with :meth:`update`)."""
        core = self.core
        core.x, core.P = np.array(core.x_prior), np.array(core.P_prior)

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

    def open_states(self, P0_x=AIRBORNE_STATE_P0) -> None:
        """The states unknown (a vehicle found airborne): their covariance P0_x ((13,) or
        (13, 13)), uncorrelated with the parameters and the wind, whose belief is kept; the
        mean is left as it is (the next update sets what the sensors measure)."""
        self._state_cov(_cov("P0_x", P0_x, NX))

    def _state_cov(self, P_xx) -> None:
        """The states' covariance P_xx (13, 13), uncorrelated with the parameters and the
        wind, whose belief is kept."""
        core = self.core
        P = core.P.copy()
        P[:NX, :] = 0.0
        P[:, :NX] = 0.0
        P[:NX, :NX] = P_xx
        core.P = P

    def hold_states(self, t_s: float) -> None:
        """The states known: zero (at rest), with their covariance at construction,
        uncorrelated with the parameters and the wind, whose belief is kept; the filter's time
        is t_s."""
        self.core.x[:NX] = 0.0
        self._state_cov(self._P0[:NX, :NX])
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
        measured    the states of y = [u v w p q r phi theta] the update uses (default all;
                    e.g. the dissertation's chapter 3 set, u v w p q r); y keeps its 8 entries,
                    the others ignored, and R is the subset's
        fast        the discrete prediction by :class:`JointPropagator` (default True: the
                    same propagation with its parameter-only blocks cached, pinned to the
                    reference :meth:`HybridEKF._discrete_step` in tests/test_estimation.py)

    Loop: ``step(u, dt, meas) -> StateEstimate`` (= predict then update, fused for a
    Measurement with ``fast``: :meth:`step`); the core
    :class:`HybridEKF` is ``self.core`` (x, P, F, K, y, S, nis, prior and posterior). The update
    is :meth:`HybridEKF.update_selected` (y measures 8 of the states).
    """

    DEFAULT_METHOD: Method = "discrete"
    METHODS: tuple[Method, ...] = ("discrete", "rk4", "euler")

    def __init__(self, *args, fast: bool = True, **kw):
        self._fast = fast
        super().__init__(*args, **kw)

    def _make_core(self, xa0, P0, Q):
        self.propagator = JointPropagator(self.model) if self._fast else None
        return HybridEKF(self.model.f, self.model.F, Q, xa0, P0, steps=self.steps,
                         method=self.method, dF=self.model.dF, fF=self.model.linearize,
                         propagate=self.propagator)

    def _core_update(self, y, gate=None):
        # h is linear, a selection of the states: the update by slices
        return self.core.update_selected(y, self._meas_idx, self.R, gate)

    def step(self, u, dt: float, meas: Measurement | Sequence[float] | np.ndarray | None,
             gate: float | None = None) -> StateEstimate:
        """predict(u, dt), then update(meas): the flight core's call, fused when the fast
        discrete propagation runs one step and a Measurement follows. The same arithmetic as
        predict then update, without their layers, and with one positive-definiteness test a
        cycle instead of two: the prior goes into the update as propagated (not symmetrised,
        not tested), and the posterior is symmetrised and tested (Cholesky, repaired if it
        fails) as the update always does; a prior the gate refuses is symmetrised and tested
        as predict does. The results agree with predict-then-update to round-off
        (tests/test_estimation.py pins it); they differ only when the prior itself is not
        positive definite, which predict would have repaired before the update and this
        repairs after it."""
        prop = self.propagator
        if prop is None or self.steps != 1 or not isinstance(meas, Measurement) or not dt > 0:
            return super().step(u, dt, meas, gate)
        core = self.core
        x, P, core.F = prop(core.x, core.P, self._input(u), dt, core.Q)
        self.t = meas.t_s
        core.x_prior, core.P_prior = x, P
        core.x, core.P = x, P
        y = _vector("y", meas.y, NZ)
        core.update_selected(y if self._ysel is None else y[self._ysel], self._meas_idx,
                             self.R, gate)
        if core.rejected:  # P as predicted: symmetrised and tested as predict does
            core.P = _ensure_pd_inplace(P)
            core.x_prior, core.P_prior = x.copy(), core.P.copy()
        self._clip()
        self.set_attitude(meas.euler_rad)
        return self.estimate()


class JointUKF(_JointFilter):
    """Joint hybrid UKF twin of :class:`JointEKF` (same construction and step API, wind states
    included: the sigma points go through the same f), with
    sigma-point options alpha, beta, kappa; the core is a :class:`HybridUKF` whose discrete
    process noise is Q dt. ``together=True`` integrates the sigma points as one array (the same
    RK4 steps, equal to round-off, several times cheaper; default False: one by one)."""

    def __init__(self, *args, alpha: float = 1.0, beta: float = 2.0, kappa: float = 0.0,
                 together: bool = False, **kw):
        self._ukf_opts = dict(alpha=alpha, beta=beta, kappa=kappa)
        self._together = together
        super().__init__(*args, **kw)

    def _make_core(self, xa0, P0, Q):
        return HybridUKF(self.model.f, Q, xa0, P0, steps=self.steps, method=self.method,
                         f_rows=self.model.f_rows if self._together else None,
                         **self._ukf_opts)

    def _core_update(self, y, gate=None):
        if gate is not None:
            raise ValueError("JointUKF: innovation gating is not implemented")
        if self._ysel is None:
            return self.core.update(y, self.model.h, self.R)
        idx = self._meas_idx
        return self.core.update(y, lambda xa: xa[idx], self.R)
