"""The R-50 model module: pinned against the reference table, eigenvalues, controllability."""

import numpy as np
import pytest

from autopilot.lib import model
from autopilot.lib.model import ESTIMABLE, NU, NX, S, U
from autopilot.lib.units import FT_TO_M, M_TO_FT, ft_to_m, m_to_ft

# Golden values: the hover model's derivatives, typed here independently of
# autopilot/lib/data/r50.csv (which gives each one's provenance), and the cruise facts.
HOVER_TABLE = {
    "Xu": -0.0505, "Xa": -32.2, "Yv": -0.154, "Yb": 32.2, "Yped": 0.0, "Za": -9.75,
    "Zb": -131.0, "Zw": -0.614, "Zr": 0.93, "Zcol": -45.8, "Lu": -0.144, "Lv": 0.143,
    "Lb": 166.0, "Lw": 0.0, "Mu": -0.0561, "Mv": -0.0585, "Ma": 82.6, "Mw": 0.0, "Mcol": 0.0,
    "Nv": 0.0301, "Np": -3.53, "Nw": 0.0857, "Nr": -4.13, "Nrfb": -33.1, "Nped": 33.1,
    "Ncol": 3.0, "tf": 0.0463, "Ab": -0.189, "Ac": 0.644, "Alat": 0.0313, "Alon": 0.1,
    "Ba": 0.368, "Bd": 0.71, "Blat": 0.14, "Blon": 0.0138, "ts": 0.342, "Clon": 0.259,
    "Dlat": 0.273, "Kr": 2.16, "Krfb": -8.26, "g": 32.174,
}


def test_hover_values_match_the_reference_table():
    p = model.load("hover")
    for name, value in HOVER_TABLE.items():
        assert getattr(p, name) == pytest.approx(value), name


def test_cruise_differs_only_where_the_sources_say():
    h, c = model.load("hover"), model.load("cruise")
    assert (c.Xu, c.tf, c.ts) == (-0.122, 0.0346, 0.259)
    different = {n for n in HOVER_TABLE if getattr(h, n) != getattr(c, n)}
    assert different == {"Xu", "tf", "ts"}
    prov = model.provenance("cruise")
    assert prov["Xu"] == "D" and prov["tf"] == "S" and prov["Lb"] == "P"


def test_every_row_keeps_its_provenance():
    codes = {"D", "D*", "S", "R", "P", "physics"}
    for row in model.table():
        assert row.prov_hover in codes and row.prov_cruise in codes, row.name
    assert model.provenance("hover")["Ac"] == "D*"


def test_matrix_entries_follow_the_structure():
    p = model.load("hover")
    A, B = model.system_matrices(p)
    assert A.shape == (NX, NX) and B.shape == (NX, NU)
    assert A[S.u, S.u] == p.Xu and A[S.u, S.theta] == -p.g and A[S.u, S.a] == p.Xa
    assert A[S.a, S.c] == pytest.approx(p.Ac / p.tf)
    assert A[S.b, S.p] == -1.0  # Mettler's -tf p in b', not the dissertation's misprint -tf a
    assert A[S.b, S.a] == pytest.approx(p.Ba / p.tf)
    assert B[S.r, U.d_ped] == p.Nped and B[S.r, U.d_col] == p.Ncol
    assert B[S.w, U.d_col] == p.Zcol and B[S.a, U.d_lon] == pytest.approx(p.Alon / p.tf)
    assert B[S.c, U.d_lon] == pytest.approx(p.Clon / p.ts)
    assert A[S.phi, S.p] == 1.0 and A[S.theta, S.q] == 1.0


def test_hover_has_one_unstable_oscillatory_pair_near_0_31():
    A, _ = model.nominal("hover")
    ev = np.linalg.eigvals(A)
    unstable = ev[ev.real > 0]
    assert len(unstable) == 2
    assert unstable.real == pytest.approx([0.31, 0.31], abs=0.02)
    assert np.sort(np.abs(unstable.imag)) == pytest.approx([0.09, 0.09], abs=0.02)


@pytest.mark.parametrize("condition", ["hover", "cruise"])
def test_pbh_controllable_at_every_eigenvalue(condition):
    A, B = model.nominal(condition)
    for lam in np.linalg.eigvals(A):
        assert np.linalg.matrix_rank(np.hstack([A - lam * np.eye(NX), B])) == NX


def test_parameter_jacobians_match_finite_differences():
    p = model.load("hover")
    A0, B0 = model.system_matrices(p)
    for name, (dA, dB) in zip(ESTIMABLE, model.parameter_jacobians(p), strict=True):
        h = 1e-3
        A1, B1 = model.system_matrices(p.replace(**{name: getattr(p, name) + h}))
        np.testing.assert_allclose((A1 - A0) / h, dA, atol=1e-6, err_msg=name)
        np.testing.assert_allclose((B1 - B0) / h, dB, atol=1e-6, err_msg=name)


def test_theta_round_trip_and_errors():
    p = model.load("hover")
    th = p.theta(("Xu", "Ac"))
    assert th.tolist() == [-0.0505, 0.644]
    q = p.with_theta(("Xu", "Ac"), [3.0, 5.0])
    assert (q.Xu, q.Ac, q.Zcol) == (3.0, 5.0, p.Zcol)
    with pytest.raises(ValueError, match="not estimable"):
        model.parameter_jacobians(p, ["Lb"])
    with pytest.raises(ValueError, match="condition"):
        model.load("forward")


def test_unit_conversion_is_the_international_foot():
    assert FT_TO_M == 0.3048
    assert ft_to_m(10.0) == pytest.approx(3.048)
    assert m_to_ft(3.048) == pytest.approx(10.0)
    assert M_TO_FT * FT_TO_M == pytest.approx(1.0)
    np.testing.assert_allclose(ft_to_m([1.0, 2.0]), [0.3048, 0.6096])
