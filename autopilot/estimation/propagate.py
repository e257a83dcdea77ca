"""The joint filter's discrete prediction written out for the joint model's structure: the
same propagation as :meth:`HybridEKF._discrete_step` (its reference, kept and pinned to this
by tests/test_estimation.py), with the products that the structure makes trivial left out.

The augmented Jacobian is F = [[A, C], [0, 0]] with A = A(theta) (13, 13) and C = [G W]
(13, k + nw) its parameter and wind columns, and f = [fx; 0]. The reference's exponentials of
Z = [[F h, f h], [0, 0]] are kept (:class:`autopilot.estimation.filters._Expm`; the parameter
Ac moves A by a few percent of a step's transition every cycle, so a cache by theta would
have to be rebuilt every cycle); the rest is written by blocks. The change of F along the
step (dF, the parameter columns' dA_i dx) is nonzero only in G's columns of the first 13 rows,
and the rows of the transition below them are the identity's (theta' = 0, w' = 0), so the
reference's Dyson term and its half-step transition reduce to 13-row blocks:

    Phi           = Phi0 + (h/6) (4 E(h/2) dG(h/2) + dG(h))          (in G's columns)
    2 Phi(h, h/2) = 2 Phi0_h + (h/2) (E(h/2) dG(h/2) + dG(h))         (in G's columns)

E(h/2) the state block of Phi0_h = e^(F h/2) and dG(s)[:, i] = dA_i dx(s) along the mean's
move dx(s): the reference's products with those zero rows and columns, without them (the same
sums, so the same numbers up to round-off). Qd and P are then the reference's,
P = Phi (P + Qs) Phi^T + Qs + (2 Phi_h) Qs (2 Phi_h)^T, Qs = Q h/6, as one congruence
[Phi, 2 Phi_h] blockdiag(P + Qs, Qs) [Phi, 2 Phi_h]^T.
"""

from __future__ import annotations

import numpy as np

from autopilot.estimation.filters import _Expm
from autopilot.lib.model import NU, NX, VEL

Vector = np.ndarray
Matrix = np.ndarray


class JointPropagator:
    """The discrete prediction of a :class:`autopilot.estimation.joint._JointModel` (see the
    module docstring): ``__call__(x, P, u, h, Q) -> (x, P, F)``, F the Jacobian at the step's
    start (a buffer of this object, rewritten by the next call), as the reference leaves it in
    ``HybridEKF.F``. The model's linearisation is done here in the same products
    (:meth:`_JointModel.linearize`'s), into buffers and views made once: every numpy call on
    these small arrays costs about a microsecond whatever its size, so the step is written to
    make few of them."""

    def __init__(self, model) -> None:
        self.model = m = model
        self.n, self.k = n, k = m.n, m.k
        self._ex = ex = _Expm(n + 1)
        # [Phi, 2 Phi(h, h/2)] side by side and blockdiag(P + Qs, Qs): the two congruences of
        # P = Phi (P + Qs) Phi^T + (2 Phi_h) Qs (2 Phi_h)^T + Qs in two products
        self._L = np.zeros((n, 2 * n))
        self.Phi, self.U = self._L[:, :n], self._L[:, n:]
        self.Phi[NX:, NX:] = np.eye(n - NX)
        self.U[NX:, NX:] = 2.0 * np.eye(n - NX)
        self._M = np.zeros((2 * n, 2 * n))
        self._M_P, self._M_Q = self._M[:n, :n], self._M[n:, n:]
        self._dx = np.empty((NX, 2))  # the mean's move to h/2 and h (the states' rows)
        self._LM = np.empty((n, 2 * n))  # L M, the congruence's first product
        # the linearisation: [A B] of theta on top of the stacked [dA_i dB_i] (the model's
        # _stack), times [x_air; u]: f's states and the parameter columns G in one product
        self._AB_flat = m._AB.reshape(-1)
        self._F = np.zeros((n, n))
        self._F_A, self._F_G = self._F[:NX, :NX], self._F[:NX, NX:NX + k]
        self._F_W = self._F[:NX, NX + k:]
        self._Zn_top = ex.Zn[:NX]
        self._zc_x = ex.zc[:NX]
        self._F_top = self._F[:NX]
        self._Phi_x, self._U_x = self.Phi[:NX], self.U[:NX]
        self._Phi_G, self._U_G = self.Phi[:NX, NX:NX + k], self.U[:NX, NX:NX + k]
        self._h: float | None = None  # the step of the Simpson weights below
        self._wts = np.empty((2, 4))

    def _weights(self, h: float) -> np.ndarray:
        """dx (13, 2) @ this = [4h/6 dx(h/2), h/2 dx(h/2), h/6 dx(h), h/2 dx(h)]: the Dyson
        terms' weights, so that one product gives the four scaled columns (Phi's correction
        (h/6) (4 E(h/2) dG(h/2) + dG(h)), U's (h/2) (E(h/2) dG(h/2) + dG(h)))."""
        if h != self._h:
            self._wts[...] = [[4.0 * h / 6.0, 0.5 * h, 0.0, 0.0], [0.0, 0.0, h / 6.0, 0.5 * h]]
            self._h = h
        return self._wts

    def __call__(self, x: Vector, P: Matrix, u, h: float, Q: Matrix):
        m, k, n = self.model, self.k, self.n
        # -- the linearisation at (x, u): _JointModel.linearize's products, into our buffers
        np.dot(x[NX:NX + k], m._dAB_flat, out=self._AB_flat)  # [A B] = AB0 + sum theta_i dAB_i
        m._AB += m.AB0
        m._key = None  # (the model's cached [A B] is ours now: its key no longer holds)
        xu = m._xu
        xu[:NX] = x[:NX]
        F = self._F
        if m.wind:
            xu[NX:] = u[:NU]
            C = u[NU:].reshape(3, 3)
            xu[VEL] -= C @ x[NX + k:]  # the air-relative velocity
            np.matmul(m._AB_vel, C, out=self._F_W)
            np.negative(self._F_W, out=self._F_W)
        else:
            xu[NX:] = u
        fg = np.dot(m._stack, xu, out=m._fg)
        self._F_A[...] = m._AB_A
        self._F_G[...] = m._fg_G
        # -- Z = [[F h, f h], [0, 0]] (its lower rows stay zero) and its exponentials
        ex = self._ex
        np.multiply(self._F_top, h, out=self._Zn_top)
        np.multiply(m._fg_x, h, out=self._zc_x)
        E, Eh = ex()
        dx = self._dx
        dx[:, 0] = Eh[:NX, n]
        dx[:, 1] = E[:NX, n]
        # the Dyson terms, weighted: dG4[:, i, :] = dA_i [4h/6 dx(h/2), h/2 dx(h/2), h/6 dx(h),
        # h/2 dx(h)] (13, k, 4), from the stacked dA_i (row r k + i)
        dG4 = (m._dA_rk @ (dx @ self._weights(h))).reshape(NX, k, 4)
        EdG = (Eh[:NX, :NX] @ dG4[:, :, :2].reshape(NX, 2 * k)).reshape(NX, k, 2)
        EdG += dG4[:, :, 2:]
        self._Phi_x[...] = E[:NX, :n]
        self._Phi_G += EdG[:, :, 0]
        np.multiply(Eh[:NX, :n], 2.0, out=self._U_x)
        self._U_G += EdG[:, :, 1]
        Qs = np.multiply(Q, h / 6.0, out=self._M_Q)
        np.add(P, Qs, out=self._M_P)
        L = self._L
        Pn = np.matmul(L, self._M, out=self._LM) @ L.T  # (a new array: it becomes the prior)
        Pn += Qs
        del fg
        return x + E[:n, n], Pn, F
