"""The Yamaha R-50 linear model: the one place that knows its structure.

Mettler's identified 13-state model (CMU-RI-TR-00-03) as flown by Castillo (USF 2008):

    x = [u v w | p q r | a b | c d | rfb | phi theta]      ft/s, rad/s, rad
    u = [d_lat d_lon d_ped d_col]                         normalised, [-1, 1]
    x' = A(theta) x + B(theta) u

The numbers live in ``data/r50.csv`` (with their provenance); this module reads them into a frozen
:class:`R50Params` and builds ``A`` and ``B``. Both the plant (the truth, with faults) and the
autopilot (its belief, from parameter estimates) build their matrices here.

The estimable parameters (Xu, Zcol, Ncol, Ac, Alon) each enter exactly one entry of A or B
linearly, so A and B are affine in theta and their derivatives with respect to theta are constant
matrices (:func:`parameter_jacobians`).

Units stay the model's identified ones (ft, s, rad); :mod:`.units` converts to SI at the edge.
"""

from __future__ import annotations

import csv
import dataclasses
import enum
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import Literal

import numpy as np

Condition = Literal["hover", "cruise"]



class StateIndex(enum.IntEnum):
    """Index of every state by its name, so code says ``x[S.u]`` rather than ``x[0]``."""

    u = 0  # body velocity, ft/s
    v = 1
    w = 2
    p = 3  # body rates, rad/s
    q = 4
    r = 5
    a = 6  # main-rotor flapping (longitudinal, lateral), rad
    b = 7
    c = 8  # stabilizer-bar flapping (longitudinal, lateral), rad
    d = 9
    rfb = 10  # yaw-damper (rate feedback) state
    phi = 11  # roll, pitch, rad
    theta = 12


class InputIndex(enum.IntEnum):
    """Index of every input: lateral and longitudinal cyclic, pedal, collective, all in [-1, 1]."""

    d_lat = 0
    d_lon = 1
    d_ped = 2
    d_col = 3


S = StateIndex
U = InputIndex
STATE_NAMES: tuple[str, ...] = tuple(s.name for s in StateIndex)
INPUT_NAMES: tuple[str, ...] = tuple(i.name for i in InputIndex)
ESTIMABLE: tuple[str, ...] = ("Xu", "Zcol", "Ncol", "Ac", "Alon")

NX = len(STATE_NAMES)
NU = len(INPUT_NAMES)

# Named slices of the state vector, so code says x[VEL] rather than x[0:3].
VEL = slice(int(S.u), int(S.w) + 1)  # u v w, ft/s
RATES = slice(int(S.p), int(S.r) + 1)  # p q r, rad/s
VEL_RATES = slice(int(S.u), int(S.r) + 1)  # u v w p q r
FLAP = slice(int(S.a), int(S.b) + 1)  # a b, rad
BAR = slice(int(S.c), int(S.d) + 1)  # c d, rad
ATT = slice(int(S.phi), int(S.theta) + 1)  # phi theta, rad
YAW_RATE = slice(int(S.r), int(S.r) + 1)  # r alone, as a 1-vector


@dataclass(frozen=True)
class R50Params:
    """Stability and control derivatives of one flight condition, in the model's units."""

    Xu: float
    Xa: float
    Yv: float
    Yb: float
    Yped: float
    Za: float
    Zb: float
    Zw: float
    Zr: float
    Zcol: float
    Lu: float
    Lv: float
    Lb: float
    Lw: float
    Mu: float
    Mv: float
    Ma: float
    Mw: float
    Mcol: float
    Nv: float
    Np: float
    Nw: float
    Nr: float
    Nrfb: float
    Nped: float
    Ncol: float
    tf: float
    Ab: float
    Ac: float
    Alat: float
    Alon: float
    Ba: float
    Bd: float
    Blat: float
    Blon: float
    ts: float
    Clon: float
    Dlat: float
    Kr: float
    Krfb: float
    g: float

    def replace(self, **changes: float) -> R50Params:
        """A copy with some derivatives changed (a fault, or an estimate)."""
        return dataclasses.replace(self, **changes)

    def theta(self, names: Sequence[str] = ESTIMABLE) -> np.ndarray:
        """The values of the named estimable parameters, as a vector."""
        return np.array([getattr(self, n) for n in names], dtype=float)

    def with_theta(self, names: Sequence[str],
                   values: Sequence[float] | np.ndarray) -> R50Params:
        """A copy with the named parameters set from a vector (the estimator's belief)."""
        if len(names) != len(values):
            raise ValueError(f"theta: {len(names)} names but {len(values)} values")
        changes = {n: float(v) for n, v in zip(names, values, strict=True)}
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class ParamRow:
    """One row of the data file: a value per condition and where it came from."""

    name: str
    hover: float
    cruise: float
    unit: str
    prov_hover: str
    prov_cruise: str
    note: str


@cache
def table() -> tuple[ParamRow, ...]:
    """The data file, row by row (read once)."""
    text = resources.files("autopilot.lib").joinpath("data/r50.csv").read_text()
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    rows = []
    for rec in csv.DictReader(lines):
        rows.append(
            ParamRow(
                name=rec["param"],
                hover=float(rec["hover"]),
                cruise=float(rec["cruise"]),
                unit=rec["unit"],
                prov_hover=rec["prov_hover"],
                prov_cruise=rec["prov_cruise"],
                note=rec["note"],
            )
        )
    return tuple(rows)


@cache
def load(condition: Condition = "hover") -> R50Params:
    """The nominal derivatives of a flight condition ("hover" or "cruise")."""
    if condition not in ("hover", "cruise"):
        raise ValueError(f"unknown flight condition {condition!r}: expected 'hover' or 'cruise'")
    values = {row.name: getattr(row, condition) for row in table()}
    fields = {f.name for f in dataclasses.fields(R50Params)}
    missing, extra = fields - values.keys(), values.keys() - fields
    if missing or extra:
        raise ValueError(f"r50.csv does not match the model: missing {sorted(missing)}, "
                         f"unknown {sorted(extra)}")
    return R50Params(**values)


def system_matrices(p: R50Params) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time A (13x13) and B (13x4) of the model with derivatives ``p``."""
    A = np.zeros((NX, NX))
    B = np.zeros((NX, NU))
    u, v, w, P, q, r, a, b, c, d, rfb, phi, th = range(NX)
    lat, lon, ped, col = range(NU)

    # Fuselage translational dynamics
    A[u, u], A[u, th], A[u, a] = p.Xu, -p.g, p.Xa
    A[v, v], A[v, phi], A[v, b] = p.Yv, p.g, p.Yb
    B[v, ped] = p.Yped
    A[w, a], A[w, b], A[w, w], A[w, r] = p.Za, p.Zb, p.Zw, p.Zr
    B[w, col] = p.Zcol
    # Fuselage rotational dynamics
    A[P, u], A[P, v], A[P, b], A[P, w] = p.Lu, p.Lv, p.Lb, p.Lw
    A[q, u], A[q, v], A[q, a], A[q, w] = p.Mu, p.Mv, p.Ma, p.Mw
    B[q, col] = p.Mcol
    A[r, v], A[r, P], A[r, w], A[r, r], A[r, rfb] = p.Nv, p.Np, p.Nw, p.Nr, p.Nrfb
    B[r, ped], B[r, col] = p.Nped, p.Ncol
    # Main-rotor flapping: tf a' = -tf q - a + Ab b + Ac c + Alat d_lat + Alon d_lon
    A[a, q], A[a, a], A[a, b], A[a, c] = -1.0, -1.0 / p.tf, p.Ab / p.tf, p.Ac / p.tf
    B[a, lat], B[a, lon] = p.Alat / p.tf, p.Alon / p.tf
    #                      tf b' = -tf p - b + Ba a + Bd d + Blat d_lat + Blon d_lon
    A[b, P], A[b, b], A[b, a], A[b, d] = -1.0, -1.0 / p.tf, p.Ba / p.tf, p.Bd / p.tf
    B[b, lat], B[b, lon] = p.Blat / p.tf, p.Blon / p.tf
    # Stabilizer bar: ts c' = -ts q - c + Clon d_lon ; ts d' = -ts p - d + Dlat d_lat
    A[c, q], A[c, c] = -1.0, -1.0 / p.ts
    B[c, lon] = p.Clon / p.ts
    A[d, P], A[d, d] = -1.0, -1.0 / p.ts
    B[d, lat] = p.Dlat / p.ts
    # Yaw damper and attitude (small-angle)
    A[rfb, r], A[rfb, rfb] = p.Kr, p.Krfb
    A[phi, P] = 1.0
    A[th, q] = 1.0
    return A, B


def parameter_jacobians(
    p: R50Params, names: Sequence[str] = ESTIMABLE
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(dA/dtheta_i, dB/dtheta_i) for each named estimable parameter.

    A and B are affine in the estimable parameters, so these are constant matrices (they depend
    on p only through tf, which is not estimable). The joint filter's Jacobian with respect to
    theta_i is dA_i x + dB_i u.
    """
    out = []
    for n in names:
        dA, dB = np.zeros((NX, NX)), np.zeros((NX, NU))
        if n == "Xu":
            dA[S.u, S.u] = 1.0
        elif n == "Zcol":
            dB[S.w, U.d_col] = 1.0
        elif n == "Ncol":
            dB[S.r, U.d_col] = 1.0
        elif n == "Ac":
            dA[S.a, S.c] = 1.0 / p.tf
        elif n == "Alon":
            dB[S.a, U.d_lon] = 1.0 / p.tf
        else:
            raise ValueError(f"{n!r} is not estimable: choose from {ESTIMABLE}")
        out.append((dA, dB))
    return out


def nominal(condition: Condition = "hover") -> tuple[np.ndarray, np.ndarray]:
    """A and B of the nominal model of a flight condition."""
    return system_matrices(load(condition))


def provenance(condition: Condition = "hover") -> Mapping[str, str]:
    """Provenance code (D, D*, S, R, P, physics) of every derivative for a condition."""
    return {row.name: getattr(row, f"prov_{condition}") for row in table()}


TRACKED_OUTPUTS: tuple[int, ...] = (S.u, S.v, S.w, S.r)


def trim(p: R50Params, u_fps: float = 0.0, v_fps: float = 0.0, w_fps: float = 0.0,
         r_radps: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The steady state (x_ss, u_ss) with body velocities (u, v, w) and yaw rate r.

    Solves A x + B u = 0, C x = [u v w r] (17 equations, 17 unknowns): the trim the plant can
    start from and the steady-state target an offset-free controller aims at.
    """
    A, B = system_matrices(p)
    C = np.zeros((len(TRACKED_OUTPUTS), NX))
    C[range(len(TRACKED_OUTPUTS)), TRACKED_OUTPUTS] = 1.0
    K = np.block([[A, B], [C, np.zeros((C.shape[0], NU))]])
    rhs = np.concatenate([np.zeros(NX), [u_fps, v_fps, w_fps, r_radps]])
    z = np.linalg.solve(K, rhs)
    return z[:NX], z[NX:]
