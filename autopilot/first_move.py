"""The first move's gate of :class:`autopilot.mpc.AdaptiveMPC`: which model updates are worth
making.

A model update (a new parameter estimate) costs a discretisation, a Riccati solve, the
condensation and OSQP's refactorisation; what the vehicle feels of it is only the first move.
:meth:`FirstMoveGate.first_move_change` predicts how far a rebuild from an estimate ``theta``
would move the unconstrained first move ``u_0 = G(theta) w`` at the data ``w`` of the last solve,
to first order, ``|(theta - theta_0) dG/dtheta w|_inf``, and the flight core skips an update
below ``CoreConfig.adapt_move_tol``. The sensitivities ``dG/dtheta`` are taken by forward
differences of models built beside the current one, then kept up to date by a secant (Broyden)
correction from each rebuilt model's actual gain, so they are exact along the way the estimate
has moved; a change beyond ``SENS_RADIUS`` of a parameter's size is not predicted (``inf``).

:class:`FirstMoveGate` is a mixin: AdaptiveMPC inherits it, and it reads the controller's
current model data (``model``: H, F, Pf), parameters, horizon and data vector ``_w``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from autopilot.lib.model import ESTIMABLE, NU, R50Params

if TYPE_CHECKING:
    from autopilot.mpc import ModelData

_PARAM_FIELDS = tuple(f.name for f in dataclasses.fields(R50Params))

#: first_move_change: its derivatives by forward differences of this relative step (of at least
#: SENS_STEP_FLOOR in the parameter's units) ...
SENS_STEP = 1e-3
SENS_STEP_FLOOR = 1e-2
#: ... a change of more than this fraction of a parameter's size (its magnitude, at least
#: _sens_scale's) is not predicted (taken 0.5 of Xu away, at Xu 2.5, the sensitivities predicted
#: fault case 1's updates at Xu 3 0.5-1.8 x, 5th-95th percentile; at Xu 3, 0.96-1.05 x)
SENS_RADIUS = 0.1
#: ... and taken again once the model has moved this far (between, secant corrections keep them)
SENS_REFRESH = 0.5
#: estimable parameters that are rates on A's diagonal (their size: _sens_scale)
RATE_PARAMS = frozenset({"Xu"})

class FirstMoveGate:
    """first_move_gain, first_move_change and their sensitivities (see the module docstring),
    for :class:`autopilot.mpc.AdaptiveMPC`, whose attributes below they read."""

    model: ModelData
    params: R50Params
    hp: int
    dt: float
    _w: np.ndarray
    _first_cols: np.ndarray
    _nominal_theta: dict[str, float]
    _gate_base: tuple | None
    _sens: dict | None
    sensitivity_builds: int

    def _build(self, params: R50Params, P0: np.ndarray | None, key: tuple | None = None,
               keep_terminal: bool = False, pf_key: tuple | None = None) -> ModelData:
        raise NotImplementedError  # AdaptiveMPC's

    def first_move_gain(self, md: ModelData | None = None) -> np.ndarray:
        """The unconstrained first move's gain (4, 34): ``u_0 = G w``, ``w = [x; d; r; u_prev]``
        (``G = -(H^{-1} F)`` of the first block; ``H`` is symmetric, so its first rows are
        ``H^{-1}``'s first columns transposed), of a model's QP (default: the current one)."""
        md = self.model if md is None else md
        return -(np.linalg.solve(md.H, self._first_cols).T @ md.F)

    def _sensitivity(self, names: tuple[str, ...]) -> np.ndarray:
        """dG/dtheta_i of the current model by forward differences (n, 4 * 34). Each difference
        is a model built beside the current one (its DARE warm from the current Pf), kept out of
        the cache."""
        base = self.model
        theta0 = np.array([getattr(self.params, n) for n in names])
        G0 = self.first_move_gain(base)
        S = np.empty((len(names), NU * self._w.shape[0]))
        for i, n in enumerate(names):
            h = SENS_STEP * max(abs(theta0[i]), SENS_STEP_FLOOR)
            md = self._build(self.params.replace(**{n: float(theta0[i] + h)}), base.Pf)
            S[i] = ((self.first_move_gain(md) - G0) / h).ravel()
        self.sensitivity_builds += 1
        return S

    def first_move_change(self, theta: Sequence[float] | np.ndarray,
                          names: Sequence[str] = ESTIMABLE) -> float:
        """How far the first move would move, ``max |u_0(theta) - u_0(current)|``, if the model
        were rebuilt from the estimate ``theta`` of the named parameters, predicted to first
        order at the data ``w`` of the last :meth:`solve` (zero before the first) from the
        sensitivities of :meth:`first_move_gain`: taken by differences when first asked (and
        again after a retune, or once the model has moved ``SENS_REFRESH`` of a parameter's
        size from where they were taken), and kept up to date in between by a secant (Broyden)
        correction from each rebuilt model's actual gain, so that they are exact along the way
        the estimate has moved. ``inf`` when ``theta`` is more than ``SENS_RADIUS`` of a
        parameter's size from the current model: a first-order prediction is not trusted that
        far, and such a change is worth a rebuild anyway."""
        names = tuple(names)
        theta = np.asarray(theta, dtype=float)
        base = self._gate_base
        if base is None or base[0] is not self.model or base[1] != names:
            cur = np.array([getattr(self.params, n) for n in names])
            size = np.maximum(np.abs(cur), self._sens_scale(names))
            base = self._gate_base = (self.model, names, cur, size, SENS_RADIUS * size,
                                      self._rest_key(names))
        cur, size, radius, rest = base[2:]
        if np.any(np.abs(theta - cur) > radius):
            return math.inf
        st = self._sens
        if (st is None or st["names"] != names or st["rest"] != rest
                or np.any(np.abs(cur - st["theta_fd"]) > SENS_REFRESH * size)):
            st = self._sens = {"names": names, "rest": rest, "S": self._sensitivity(names),
                               "theta_fd": cur, "theta_G": cur,
                               "G": self.first_move_gain().ravel()}
        elif np.any(cur != st["theta_G"]):  # rebuilt since: the secant correction
            G = self.first_move_gain().ravel()
            z = (cur - st["theta_G"]) / size
            r = G - st["G"] - (cur - st["theta_G"]) @ st["S"]
            st["S"] += np.outer(z / (size * float(z @ z)), r)
            st["G"], st["theta_G"] = G, cur
        dG = ((theta - cur) @ st["S"]).reshape(NU, -1)
        return float(np.abs(dG @ self._w).max())

    def _rest_key(self, names: tuple[str, ...]) -> tuple:
        """The current model's other parameters (a change of those is no secant of names')."""
        return tuple(getattr(self.params, f) for f in _PARAM_FIELDS if f not in names)

    def _sens_scale(self, names: tuple[str, ...]) -> np.ndarray:
        """A parameter's size for the sensitivities' radii: at least its nominal magnitude; a
        rate on A's diagonal (Xu, 1/s) acts over the horizon as ``exp(Xu t)``, so its size is at
        least one over the horizon's length (2 /s at Hp 25)."""
        horizon = 1.0 / (self.hp * self.dt)
        return np.array([max(abs(self._nominal_theta.get(n, 0.0)),
                             horizon if n in RATE_PARAMS else 0.0) or 1.0 for n in names])
