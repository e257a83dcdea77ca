"""The classical comparison controller: discrete LQR with integral action (LQI) on y = [u v w r].

Castillo (2008) compares the adaptive MPC against an H-infinity loop-shaping controller; that one
is :mod:`autopilot.hinf` (``CTRL_TYPE`` 3). This LQI, designed once on the *nominal* model, is the
controller the vehicle hands over to when :class:`autopilot.mpc.AdaptiveMPC` reports
``handover=True`` (it feeds back the whole state, as the MPC does), and a second comparison in the
report. It never adapts.

Design (once, in ``__init__``): exact-ZOH discretisation ``Ad, Bd`` of the nominal model, the
integrator ``z_{k+1} = z_k + dt (C x_k - r)`` and the augmented system::

    [x; z]_{k+1} = [[Ad, 0], [dt C, I]] [x; z]_k + [[Bd], [0]] u_k

with ``Q = blockdiag(C^T diag(q_weights) C + eps_x I, diag(qi_weights))``, ``R = diag(r_weights)``
(on the input itself, not on its moves); ``scipy.linalg.solve_discrete_are`` gives
``K = [Kx Kz]``. The law, with the nominal steady-state target ``(x_ss, u_ss)`` of the setpoint as a
feedforward (the integrator then only removes the model error)::

    u_k = sat( u_ss - Kx (x_k - x_ss) - Kz z_k ),     sat = clip to [-1, 1]

Anti-windup by conditional integration: the integrator is frozen in any cycle where the command
saturates. :meth:`BaselineController.reset` can preset the integrator for a bumpless handover.

Default weights: outputs (1, 1, 1, 20) as the MPC; integral (0.3, 0.3, 0.3, 6); inputs
(20, 20, 20, 20).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import scipy.linalg as sla

from autopilot.lib.model import NU, NX, R50Params, system_matrices
from autopilot.mpc import NY, MPCResult, discretise, output_matrix


class BaselineController:
    """LQI on the nominal model; ``solve(x, u_prev, setpoint) -> MPCResult`` like the MPC.

    Args:
        params: the nominal model the gains are designed on (never updated).
        dt: control period, s.
        q_weights: weights on the output errors (u, v, w, r).
        qi_weights: weights on the integrated output errors.
        r_weights: weights on the inputs (d_lat, d_lon, d_ped, d_col).
        eps_x: regulariser on all 13 states.
    """

    def __init__(
        self,
        params: R50Params,
        dt: float = 0.02,
        q_weights: Sequence[float] = (1.0, 1.0, 1.0, 20.0),
        qi_weights: Sequence[float] = (0.3, 0.3, 0.3, 6.0),
        r_weights: Sequence[float] = (20.0, 20.0, 20.0, 20.0),
        eps_x: float = 1e-3,
    ):
        self.dt = float(dt)
        self.params = params
        C = output_matrix()
        A, B = system_matrices(params)
        Ad, Bd = discretise(A, B, self.dt)
        Ai = np.block([[Ad, np.zeros((NX, NY))], [self.dt * C, np.eye(NY)]])
        Bi = np.vstack([Bd, np.zeros((NY, NU))])
        Q = sla.block_diag(
            C.T @ np.diag(np.asarray(q_weights, float)) @ C + eps_x * np.eye(NX),
            np.diag(np.asarray(qi_weights, float)),
        )
        R = np.diag(np.asarray(r_weights, float))
        P = sla.solve_discrete_are(Ai, Bi, Q, R)
        K = np.linalg.solve(R + Bi.T @ P @ Bi, Bi.T @ P @ Ai)
        self.Ad, self.Bd, self.C = Ad, Bd, C
        self.Ai, self.Bi, self.P = Ai, Bi, P
        self.Kx, self.Kz = K[:, :NX], K[:, NX:]
        T = np.block([[np.eye(NX) - Ad, -Bd], [C, np.zeros((NY, NU))]])
        self._target_map = np.linalg.pinv(T)[:, NX:]  # (17, 4): [x_ss; u_ss] = map @ r
        self.reset()

    def closed_loop_spectral_radius(self) -> float:
        """Largest |eigenvalue| of the designed (unsaturated) augmented closed loop."""
        K = np.hstack([self.Kx, self.Kz])
        return float(np.abs(np.linalg.eigvals(self.Ai - self.Bi @ K)).max())

    def target(self, setpoint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = self._target_map @ np.asarray(setpoint, float).reshape(NY)
        return s[:NX], s[NX:]

    def reset(
        self,
        x: np.ndarray | None = None,
        u_prev: np.ndarray | None = None,
        setpoint: np.ndarray | None = None,
    ) -> None:
        """Zero the integrator; given x, u_prev and setpoint, preset it so that the first command
        reproduces u_prev as closely as the integrator can (bumpless handover)."""
        self.z = np.zeros(NY)
        if x is not None and u_prev is not None and setpoint is not None:
            x_ss, u_ss = self.target(setpoint)
            need = u_ss - self.Kx @ (np.asarray(x, float) - x_ss) - np.asarray(u_prev, float)
            self.z = np.linalg.lstsq(self.Kz, need, rcond=None)[0]

    def solve(self, x: np.ndarray, u_prev: np.ndarray, setpoint: np.ndarray) -> MPCResult:
        """One cycle of the LQI law. ``u_prev`` is accepted for signature compatibility."""
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=float).reshape(NX)
        r = np.asarray(setpoint, dtype=float).reshape(NY)
        x_ss, u_ss = self.target(r)
        u_raw = u_ss - self.Kx @ (x - x_ss) - self.Kz @ self.z
        u = np.clip(u_raw, -1.0, 1.0)
        if np.array_equal(u, u_raw):  # conditional integration (anti-windup)
            self.z = self.z + self.dt * (self.C @ x - r)
        return MPCResult(
            u=u,
            status="baseline",
            iterations=0,
            solve_time_s=time.perf_counter() - t0,
            from_fallback=False,
            handover=False,
            consecutive_failures=0,
        )
