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
from autopilot.lib.model import NX

Vector = np.ndarray
Matrix = np.ndarray


class JointPropagator:
    """The discrete prediction of a :class:`autopilot.estimation.joint._JointModel` (see the
    module docstring): ``__call__(x, P, u, h, Q) -> (x, P, F)``, F the Jacobian at the step's
    start (the model's buffer), as the reference leaves it in ``HybridEKF.F``."""

    def __init__(self, model) -> None:
        self.model = m = model
        self.n, self.k = n, _ = m.n, m.k
        self._ex = _Expm(n + 1)
        # [Phi, 2 Phi(h, h/2)] side by side and blockdiag(P + Qs, Qs): the two congruences of
        # P = Phi (P + Qs) Phi^T + (2 Phi_h) Qs (2 Phi_h)^T + Qs in two products
        self._L = np.zeros((n, 2 * n))
        self.Phi, self.U = self._L[:, :n], self._L[:, n:]
        self.Phi[NX:, NX:] = np.eye(n - NX)
        self.U[NX:, NX:] = 2.0 * np.eye(n - NX)
        self._M = np.zeros((2 * n, 2 * n))
        self._M_P, self._M_Q = self._M[:n, :n], self._M[n:, n:]
        self._dx = np.empty((NX, 2))  # the mean's move to h/2 and h (the states' rows)

    def __call__(self, x: Vector, P: Matrix, u, h: float, Q: Matrix):
        m, k, n = self.model, self.k, self.n
        f, F = m.linearize(x, u)  # the model's buffers: f = [fx; 0], F = [[A, C], [0, 0]]
        ex = self._ex
        np.multiply(F, h, out=ex.Zn)
        np.multiply(f, h, out=ex.zc)
        E, Eh = ex()
        dx = self._dx
        dx[:, 0] = Eh[:NX, n]
        dx[:, 1] = E[:NX, n]
        # dG(h/2), dG(h): (13, k) each, from the stacked dA_i (row r k + i)
        dG = (m._dA_rk @ dx).reshape(NX, k, 2)
        dGm, dGe = dG[:, :, 0], dG[:, :, 1]
        EdGm = Eh[:NX, :NX] @ dGm
        Phi, U = self.Phi, self.U
        Phi[:NX] = E[:NX, :n]
        Phi[:NX, NX:NX + k] += (h / 6.0) * (4.0 * EdGm + dGe)
        np.multiply(Eh[:NX, :n], 2.0, out=U[:NX])
        U[:NX, NX:NX + k] += (0.5 * h) * (EdGm + dGe)
        Qs = np.multiply(Q, h / 6.0, out=self._M_Q)
        np.add(P, Qs, out=self._M_P)
        L = self._L
        Pn = L @ self._M @ L.T
        Pn += Qs
        return x + E[:n, n], Pn, F
