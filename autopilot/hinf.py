"""The dissertation's comparison controller: H-infinity loop shaping (McFarlane and Glover).

Castillo (2008, chapter 6) compares the MPC against "an H-infinity loop-shaping controller,
previously developed" (his reference [68], Castillo-Effen et al., IROS 2007: a decentralised
PID robustified by loop shaping). Neither text prints the weights, so the design below follows
the standard procedure (McFarlane and Glover 1992; Skogestad and Postlethwaite, *Multivariable
Feedback Control*, 2nd ed., section 9.4) on the same plant, inputs and tracked outputs as the MPC
and the LQI: the autopilot's nominal hover model, ``y = C x = [u, v, w, r]``, inputs
``[d_lat, d_lon, d_ped, d_col]`` in [-1, 1]. Designed once, at construction, from the nominal
model; it never adapts.

1. Shaping. ``Gs = W2 G W1`` with

   - ``W2 = diag(w2)``, constant: the outputs weighed as the MPC weighs them (its ``Q`` is
     ``diag(1, 1, 1, 20)``, so ``w2 = (1, 1, 1, sqrt 20)``): the yaw rate's rad/s against the
     velocities' ft/s.
   - ``W1 = P diag(W1_i)`` with ``P`` the signed pairing of each output with the input that
     moves it most at the crossover (u: d_lon, v: d_lat, w: d_col, r: d_ped; the sign makes
     each paired loop's gain positive), and per channel the decentralised PI of reference [68]
     with a roll-off::

         W1_i(s) = k_i (s + a_i) / s  *  (s / b_i + 1) / (s / c_i + 1),    c_i < b_i

     integral action below ``a_i = crossover_i * integral_ratio``, a lag from ``c_i`` to
     ``b_i`` (``crossover_i * lag``) that lowers the gain above the crossover by ``c_i / b_i``,
     and ``k_i`` chosen so that the paired loop ``|W2_i G_ii W1_i|`` is 1 at ``crossover_i``.
     ``W1`` is biproper (its high-frequency gain is invertible) and minimum phase: what the
     anti-windup below needs.

2. Robust stabilisation of the normalised coprime factors of ``Gs = (A, B, C, 0)``: the two
   algebraic Riccati equations (``scipy.linalg.solve_continuous_are``)::

       A^T X + X A - X B B^T X + C^T C = 0            (control)
       A Z + Z A^T - Z C^T C Z + B B^T = 0            (filter)

   ``gamma_min = sqrt(1 + rho(X Z))``, the largest achievable stability margin
   ``epsilon_max = 1 / gamma_min``; with ``gamma = gamma_rel * gamma_min`` (1.1: slightly
   suboptimal, as the procedure recommends) the central controller, for positive feedback
   ``u_s = K_inf y_s`` (Skogestad and Postlethwaite eq. 9.66-9.67 with D = 0)::

       L    = (1 - gamma^2) I + X Z
       A_K  = A - B B^T X + gamma^2 L^-T Z C^T C,   B_K = gamma^2 L^-T Z C^T
       C_K  = B^T X,                                 D_K = 0

   The controller ``K = W1 K_inf W2`` stabilises every plant whose normalised coprime factors
   are within ``1 / gamma`` of ``Gs``'s (in the H-infinity norm).

3. Discrete time at the autopilot's rate: ``K_inf`` by Tustin's rule
   (:func:`tustin`, scipy.signal.cont2discrete's "bilinear": the frequency response kept to
   well above the crossover at 50 Hz, the command reacting to this cycle's measurement as the
   MPC's does),
   ``W1`` by the exact zero-order hold (its input, the K_inf output, is held over the period).

4. The law. The reference enters through the constant ``K_inf(0)``, not through ``K_inf``'s
   dynamics (the implementation Skogestad and Postlethwaite recommend, their Fig. 9.21, after
   Hyde 1991): no proportional kick from a setpoint step, and ``W1``'s integrators still make
   the steady-state error zero (they hold only when ``u_s = K_inf(0) W2 (y - r) = 0``)::

       u_s = C_Kd xk + D_Kd W2 C x - K_inf(0) W2 r,      xk <- A_Kd xk + B_Kd W2 C x
       u   = sat(C_W xw + D_W u_s),                       sat = clip to [-1, 1]

   (``reference="error"`` drives ``K_inf`` with ``W2 (C x - r)`` instead, the one-degree-of-
   freedom form: it overshoots a 10 ft/s step in u by about 70 %.)

   Anti-windup: ``W1`` is run in its self-conditioned (Hanus) form, the one the procedure
   prescribes for the weight that holds the integrators (Skogestad and Postlethwaite 9.4.3)::

       xw <- (A_W - B_W D_W^-1 C_W) xw + B_W D_W^-1 sat(u)

   which is ``W1`` itself while the command is inside the bounds, and otherwise keeps ``W1``'s
   states consistent with the command actually given, so the integrators do not wind up.
   ``K_inf`` runs on. :meth:`HinfController.reset` can preset ``W1``'s steady state so that the
   first command reproduces the last one (bumpless switch).

Default weights and why: crossovers (4, 4, 6, 8) rad/s on (u, v, w, r), the velocity loops as
fast as the MPC's (a 10 ft/s step in u reaches 90 % in 0.96 s, the MPC's in 0.84 s, on the
discrete nominal plant) and the heave and yaw loops faster, as fast as the design allows while
``gamma_min`` stays under 4 (epsilon_max 0.27; the procedure's rule of thumb: above 4 the
weights are at odds with robust stability); ``integral_ratio`` 0.3; the lag from 3 to 15 times
the crossover (high-frequency gain / 5); ``w2`` (1, 1, 1, sqrt 20); gamma 1.1 gamma_min.
Lower crossovers stabilise smaller Xu faults (the nominal loop's linear limit: Xu 0.5 at
crossovers (1, 1, 1.5, 2), 1.6 at the default): :func:`xu_limit`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from autopilot.lib.model import INPUT_NAMES, NU, NX, R50Params, system_matrices
from autopilot.mpc import NY, MPCResult, discretise, output_matrix

#: Each tracked output's input (an index into INPUT_NAMES): u by d_lon, v by d_lat, w by d_col,
#: r by d_ped (the input that moves it most near the crossover)
PAIRING: tuple[int, ...] = (1, 0, 3, 2)
DEFAULT_CROSSOVER: tuple[float, ...] = (4.0, 4.0, 6.0, 8.0)  # rad/s, on u, v, w, r
DEFAULT_W2: tuple[float, ...] = (1.0, 1.0, 1.0, math.sqrt(20.0))
#: How the setpoint enters: through K_inf(0) ("prefilter", the default) or as the error
#: K_inf acts on ("error", one degree of freedom)
REFERENCES = ("prefilter", "error")


@dataclass(frozen=True)
class LoopShape:
    """The weights: ``W2 = diag(w2)``; ``W1 = P diag(k_i (s + a_i)/s (s/b_i + 1)/(s/c_i + 1))``
    with ``a_i = integral_ratio * crossover_i``, ``c_i, b_i = lag * crossover_i`` and ``k_i``
    putting the paired loop's crossover at ``crossover_i``; ``gamma = gamma_rel gamma_min``."""

    crossover_radps: tuple[float, ...] = DEFAULT_CROSSOVER
    integral_ratio: float = 0.3
    lag: tuple[float, float] = (3.0, 15.0)
    w2: tuple[float, ...] = DEFAULT_W2
    pairing: tuple[int, ...] = PAIRING
    gamma_rel: float = 1.1

    def __post_init__(self) -> None:
        if len(self.crossover_radps) != NY or min(self.crossover_radps) <= 0.0:
            raise ValueError(f"crossover_radps: {NY} positive values, got {self.crossover_radps}")
        if len(self.w2) != NY or min(self.w2) <= 0.0:
            raise ValueError(f"w2: {NY} positive values, got {self.w2}")
        if sorted(self.pairing) != list(range(NU)):
            raise ValueError(f"pairing: a permutation of 0..{NU - 1}, got {self.pairing}")
        if not 0.0 < self.lag[0] < self.lag[1]:
            raise ValueError(f"lag: (c, b) with 0 < c < b, got {self.lag}")
        if self.integral_ratio <= 0.0:
            raise ValueError(f"integral_ratio: positive, got {self.integral_ratio}")
        if self.gamma_rel <= 1.0:
            raise ValueError(f"gamma_rel: above 1 (gamma_min is the optimum's limit), "
                             f"got {self.gamma_rel}")

    def scaled(self, k: float) -> LoopShape:
        """The same shape with every crossover times k (k > 0)."""
        if not k > 0.0:
            raise ValueError(f"crossover scale: positive, got {k}")
        return dataclasses.replace(self, crossover_radps=tuple(k * w
                                                               for w in self.crossover_radps))

    def describe(self) -> str:
        """The weights in words (the report states them)."""
        pair = ", ".join(f"{y}: {INPUT_NAMES[j]}" for y, j in zip("uvwr", self.pairing,
                                                                  strict=True))
        return (f"W2 = diag({', '.join(f'{w:.3g}' for w in self.w2)}); W1 = per channel "
                f"k (s + a)/s (s/b + 1)/(s/c + 1), paired {pair}, crossovers "
                f"{', '.join(f'{w:g}' for w in self.crossover_radps)} rad/s on u, v, w, r, "
                f"a = {self.integral_ratio:g} x, c = {self.lag[0]:g} x, b = {self.lag[1]:g} x "
                f"the crossover; gamma = {self.gamma_rel:g} gamma_min")


@dataclass(frozen=True)
class StateSpace:
    """x' = A x + B u (x+ in discrete time), y = C x + D u."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    def freq(self, w_radps: float) -> np.ndarray:
        """The continuous-time frequency response at w."""
        n = self.A.shape[0]
        return self.C @ np.linalg.solve(1j * w_radps * np.eye(n) - self.A, self.B) + self.D


def _pi_lag(k: float, a: float, b: float, c: float) -> StateSpace:
    """k (s + a)/s (s/b + 1)/(s/c + 1): states [integral of the input, lag state]."""
    g = c / b  # the lag's high-frequency gain
    A = np.array([[0.0, 0.0], [k * a, -c]])
    B = np.array([[1.0], [k]])
    C = np.array([[g * k * a, g * (b - c)]])
    D = np.array([[g * k]])
    return StateSpace(A, B, C, D)


def pre_weight(A: np.ndarray, B: np.ndarray, C: np.ndarray, shape: LoopShape) -> StateSpace:
    """W1 (4 x 4, 8 states) for the plant (A, B, C): the signed pairing and per channel PI and
    lag, each gain putting its paired loop's crossover where the shape says."""
    blocks, signs = [], []
    W2 = np.diag(shape.w2)
    for i, (wc, j) in enumerate(zip(shape.crossover_radps, shape.pairing, strict=True)):
        gij = (W2 @ C @ np.linalg.solve(1j * wc * np.eye(A.shape[0]) - A, B))[i, j]
        unit = _pi_lag(1.0, shape.integral_ratio * wc, shape.lag[1] * wc, shape.lag[0] * wc)
        k = 1.0 / (abs(gij) * abs(unit.freq(wc)[0, 0]))
        signs.append(1.0 if gij.real >= 0.0 else -1.0)
        blocks.append(_pi_lag(k, shape.integral_ratio * wc, shape.lag[1] * wc,
                              shape.lag[0] * wc))
    P = np.zeros((NU, NY))  # shaped channel i drives plant input pairing[i]
    for i, j in enumerate(shape.pairing):
        P[j, i] = signs[i]
    return StateSpace(sla.block_diag(*[s.A for s in blocks]),
                      sla.block_diag(*[s.B for s in blocks]),
                      P @ sla.block_diag(*[s.C for s in blocks]),
                      P @ sla.block_diag(*[s.D for s in blocks]))


def tustin(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray,
           dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) discretised by Tustin's rule over dt: scipy.signal.cont2discrete's
    "bilinear" (its generalised bilinear transform at alpha 1/2, the same LAPACK solves), here
    so that the autopilot does not import scipy.signal (with scipy.stats and scipy.interpolate
    behind it, most of a started process's import time). tests/test_startup.py pins it to scipy's.
    """
    n = A.shape[0]
    ima = np.eye(n) - 0.5 * dt * A
    Ad = sla.solve(ima, np.eye(n) + 0.5 * dt * A)
    Bd = sla.solve(ima, dt * B)
    Cd = sla.solve(ima.T, C.T).T
    Dd = D + 0.5 * (C @ Bd)
    return Ad, Bd, Cd, Dd


def series(g: StateSpace, w1: StateSpace, w2: np.ndarray) -> StateSpace:
    """W2 G W1 for a strictly proper G: states [plant; W1]."""
    n, nw = g.A.shape[0], w1.A.shape[0]
    A = np.block([[g.A, g.B @ w1.C], [np.zeros((nw, n)), w1.A]])
    B = np.vstack([g.B @ w1.D, w1.B])
    C = np.hstack([w2 @ g.C, np.zeros((w2.shape[0], nw))])
    return StateSpace(A, B, C, np.zeros((C.shape[0], B.shape[1])))


@dataclass(frozen=True)
class NCFDesign:
    """The robust stabiliser of a shaped plant's normalised coprime factors."""

    gamma_min: float
    gamma: float
    K: StateSpace  # continuous time, positive feedback u_s = K y_s
    X: np.ndarray
    Z: np.ndarray
    riccati_residual: float  # the larger relative residual of the two equations

    @property
    def epsilon_max(self) -> float:
        return 1.0 / self.gamma_min

    @property
    def epsilon(self) -> float:
        return 1.0 / self.gamma


def ncf_synthesis(gs: StateSpace, gamma_rel: float = 1.1) -> NCFDesign:
    """McFarlane-Glover robust stabilisation of gs = (A, B, C, 0): the central controller at
    gamma = gamma_rel * gamma_min (the formulas in the module's docstring)."""
    A, B, C = gs.A, gs.B, gs.C
    if np.any(gs.D):
        raise ValueError("ncf_synthesis: the shaped plant must be strictly proper (D = 0)")
    n = A.shape[0]
    X = sla.solve_continuous_are(A, B, C.T @ C, np.eye(B.shape[1]))
    Z = sla.solve_continuous_are(A.T, C.T, B @ B.T, np.eye(C.shape[0]))
    res_x = A.T @ X + X @ A - X @ B @ B.T @ X + C.T @ C
    res_z = A @ Z + Z @ A.T - Z @ C.T @ C @ Z + B @ B.T
    resid = max(np.abs(res_x).max() / max(1.0, np.abs(X).max() * np.abs(A).max()),
                np.abs(res_z).max() / max(1.0, np.abs(Z).max() * np.abs(A).max()))
    gamma_min = math.sqrt(1.0 + float(np.max(np.abs(np.linalg.eigvals(X @ Z)))))
    gamma = gamma_rel * gamma_min
    L = (1.0 - gamma ** 2) * np.eye(n) + X @ Z
    Bk = gamma ** 2 * np.linalg.solve(L.T, Z @ C.T)
    Ak = A - B @ B.T @ X + Bk @ C
    Ck = B.T @ X
    K = StateSpace(Ak, Bk, Ck, np.zeros((B.shape[1], C.shape[0])))
    return NCFDesign(gamma_min, gamma, K, X, Z, float(resid))


class HinfController:
    """H-infinity loop-shaping controller on the nominal model; ``solve(x, u_prev, setpoint) ->
    MPCResult`` like the MPC and the LQI (:class:`autopilot.baseline.BaselineController`).

    Args:
        params: the nominal model the controller is designed on (never updated).
        dt: control period, s.
        shape: the loop-shaping weights (:class:`LoopShape`).
        reference: "prefilter" or "error" (:data:`REFERENCES`, the module's docstring, step 4).

    Attributes:
        design: the :class:`NCFDesign` (gamma_min, gamma, epsilon_max, the continuous K_inf).
        w1, k_inf: the discrete W1 (zero-order hold) and K_inf (Tustin).
        xw, xk: their states.
    """

    def __init__(self, params: R50Params, dt: float = 0.02, shape: LoopShape | None = None,
                 reference: str = "prefilter"):
        if reference not in REFERENCES:
            raise ValueError(f"reference {reference!r}: choose from {REFERENCES}")
        if not dt > 0.0:
            raise ValueError(f"dt: a positive period in s, got {dt}")
        self.dt = float(dt)
        self.reference = reference
        self.params = params
        self.shape = shape = shape or LoopShape()
        A, B = system_matrices(params)
        C = output_matrix()
        self.C = C
        self.W2 = np.diag(np.asarray(shape.w2, dtype=float))
        self.plant = StateSpace(A, B, C, np.zeros((NY, NU)))
        self.w1_c = pre_weight(A, B, C, shape)
        self.shaped = series(self.plant, self.w1_c, self.W2)
        self.design = ncf_synthesis(self.shaped, shape.gamma_rel)
        k = self.design.K
        Akd, Bkd, Ckd, Dkd = tustin(k.A, k.B, k.C, k.D, self.dt)
        self.k_inf = StateSpace(Akd, Bkd, Ckd, Dkd)
        self._kdc = Ckd @ np.linalg.solve(np.eye(Akd.shape[0]) - Akd, Bkd) + Dkd
        Awd, Bwd = discretise(self.w1_c.A, self.w1_c.B, self.dt)
        self.w1 = StateSpace(Awd, Bwd, self.w1_c.C, self.w1_c.D)
        # the self-conditioned (Hanus) W1: driven by the command actually given
        Dinv = np.linalg.inv(self.w1.D)
        self._hanus_A = Awd - Bwd @ Dinv @ self.w1.C
        self._hanus_B = Bwd @ Dinv
        # W1's steady states (its integrators' directions): reset() presets them
        self._w1_rest = sla.null_space(Awd - np.eye(Awd.shape[0]))
        self.reset()

    # -- the design's figures ------------------------------------------------------------
    @property
    def gamma_min(self) -> float:
        return self.design.gamma_min

    @property
    def epsilon_max(self) -> float:
        """The largest stability margin any controller achieves for this shaped plant."""
        return self.design.epsilon_max

    @property
    def epsilon(self) -> float:
        """The margin this controller guarantees (1 / gamma)."""
        return self.design.epsilon

    def closed_loop(self, plant_params: R50Params | None = None) -> np.ndarray:
        """The transition matrix of [plant x; W1 xw; K_inf xk] in discrete time, unsaturated,
        with the exact-ZOH plant of plant_params (default: the nominal model)."""
        Ad, Bd = discretise(*system_matrices(plant_params or self.params), self.dt)
        w1, k = self.w1, self.k_inf
        nw, nk = w1.A.shape[0], k.A.shape[0]
        # e = W2 C x; u_s = Ck xk + Dk e; u = Cw xw + Dw u_s
        Ke = k.D @ self.W2 @ self.C  # u_s's gain on x
        Ux = w1.D @ Ke
        Uw = w1.C
        Uk = w1.D @ k.C
        return np.block([
            [Ad + Bd @ Ux, Bd @ Uw, Bd @ Uk],
            [w1.B @ Ke, w1.A, w1.B @ k.C],
            [k.B @ self.W2 @ self.C, np.zeros((nk, nw)), k.A],
        ])

    def closed_loop_spectral_radius(self, plant_params: R50Params | None = None) -> float:
        """Largest |eigenvalue| of the discrete unsaturated closed loop (< 1: stable)."""
        return float(np.abs(np.linalg.eigvals(self.closed_loop(plant_params))).max())

    # -- the law -------------------------------------------------------------------------
    def reset(
        self,
        x: np.ndarray | None = None,
        u_prev: np.ndarray | None = None,
        setpoint: np.ndarray | None = None,
    ) -> None:
        """Zero the controller's states; given x, u_prev and setpoint, preset W1 at a steady
        state (its integrators) so that the first command reproduces u_prev (bumpless)."""
        self.xw = np.zeros(self.w1.A.shape[0])
        self.xk = np.zeros(self.k_inf.A.shape[0])
        if x is not None and u_prev is not None and setpoint is not None:
            u_s, _ = self._k_inf_out(np.asarray(x, float), np.asarray(setpoint, float))
            need = np.asarray(u_prev, float) - self.w1.D @ u_s
            N = self._w1_rest
            alpha = np.linalg.lstsq(self.w1.C @ N, need, rcond=None)[0]
            self.xw = N @ alpha

    def _k_inf_out(self, x: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u_s, K_inf's input) at the present K_inf state, for the reference mode."""
        k = self.k_inf
        if self.reference == "error":
            e = self.W2 @ (self.C @ x - r)
            return k.C @ self.xk + k.D @ e, e
        e = self.W2 @ (self.C @ x)
        return k.C @ self.xk + k.D @ e - self._kdc @ (self.W2 @ r), e

    def solve(self, x: np.ndarray, u_prev: np.ndarray, setpoint: np.ndarray) -> MPCResult:
        """One cycle of the loop-shaping law. ``u_prev`` is accepted for signature
        compatibility (the self-conditioned W1 uses the command it gives itself)."""
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=float).reshape(NX)
        r = np.asarray(setpoint, dtype=float).reshape(NY)
        k, w1 = self.k_inf, self.w1
        u_s, e = self._k_inf_out(x, r)
        self.xk = k.A @ self.xk + k.B @ e
        u_raw = w1.C @ self.xw + w1.D @ u_s
        u = np.clip(u_raw, -1.0, 1.0)
        self.xw = self._hanus_A @ self.xw + self._hanus_B @ u
        return MPCResult(
            u=u,
            status="hinf",
            iterations=0,
            solve_time_s=time.perf_counter() - t0,
            from_fallback=False,
            handover=False,
            consecutive_failures=0,
        )


def xu_limit(ctrl: HinfController, hi: float = 5.0, tol: float = 0.01) -> float | None:
    """The Xu (1/s) above which ``ctrl``'s unsaturated discrete closed loop with the nominal
    plant but that Xu is unstable (spectral radius 1), by bisection between the nominal Xu and
    ``hi``; None if still stable at ``hi``, the nominal Xu if unstable there already. The
    linear answer to "the largest Xu fault it holds", without the mission and the bounds."""
    p = ctrl.params
    lo = p.Xu
    if ctrl.closed_loop_spectral_radius(p) >= 1.0:
        return lo
    if ctrl.closed_loop_spectral_radius(p.replace(Xu=hi)) < 1.0:
        return None
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if ctrl.closed_loop_spectral_radius(p.replace(Xu=mid)) < 1.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


__all__ = ["HinfController", "LoopShape", "NCFDesign", "StateSpace", "ncf_synthesis",
           "pre_weight", "series", "xu_limit", "PAIRING", "DEFAULT_CROSSOVER", "DEFAULT_W2",
           "REFERENCES"]
