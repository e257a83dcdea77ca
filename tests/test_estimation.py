"""Hybrid EKF/UKF cores and the R-50 joint filter: defining equations, cross-checks, tracking.

The truth in the closed-loop tests is the exact zero-order-hold discretisation of the linear
model (expm), stabilised by an LQR designed on the nominal model (the autopilot is not under test
here), with Van Loan discrete process noise and Gaussian measurement noise; every random number
comes from a seeded numpy Generator.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm, solve_continuous_are
from scipy.stats import chi2

from autopilot.estimation import (
    DEFAULT_MEAS_SIGMA,
    DEFAULT_STATE_NOISE,
    MEAS_INDEX,
    HybridEKF,
    HybridUKF,
    JointEKF,
    JointUKF,
    _ensure_pd_inplace,
    _Expm,
)
from autopilot.lib import model
from autopilot.lib.model import ESTIMABLE, NU, NX
from autopilot.messages import Measurement, StateEstimate

DT = 0.02  # 50 Hz, the autopilot's rate
P_HOVER = model.load("hover")


# --------------------------------------------------------------------------------------------
# Harness: exact discretisation, an LQR to hold hover, a probing signal


def zoh(A, B, dt):
    """Exact zero-order-hold (Ad, Bd)."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * dt)
    return E[:n, :n], E[:n, n:]


def van_loan(A, Qc, dt):
    """(Phi, Qd): Phi = e^{A dt}, Qd = int_0^dt e^{A s} Qc e^{A^T s} ds."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, Qc, A.T
    E = expm(M * dt)
    Phi = E[n:, n:].T
    return Phi, Phi @ E[:n, n:]


def lqr_hover():
    A, B = model.system_matrices(P_HOVER)
    Qw = np.diag([1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 1, 1.0])
    Rw = 10.0 * np.eye(NU)
    return np.linalg.solve(Rw, B.T @ solve_continuous_are(A, B, Qw, Rw))


def probe_direction(K):
    """Input direction that moves the trim forward speed by 1 ft/s (with the LQR K)."""
    A, B = model.system_matrices(P_HOVER)
    M = np.zeros((NX + NU, NX + NU))
    M[:NX, :NX], M[:NX, NX:] = A, B
    for j, i in enumerate((model.S.u, model.S.v, model.S.w, model.S.r)):
        M[NX + j, i] = 1.0
    rhs = np.zeros(NX + NU)
    rhs[NX] = 1.0
    s = np.linalg.solve(M, rhs)
    return s[NX:] + K @ s[:NX]


def fly(filt, rng, *, T, fault=None, t_fault=0.0, probe_ft_s=0.0, f_probe=0.25,
        u_frozen=None, q_truth=DEFAULT_STATE_NOISE):
    """Fly the truth for T s at 50 Hz with filt in the loop; returns t, theta history, NIS,
    inputs, and the filter's last estimate.

    fault: dict of parameter changes applied at t_fault. probe_ft_s: amplitude of the probing
    signal, an input sinusoid along the direction that swings u by about that much (ft/s).
    u_frozen: constant input, no feedback (the truth then runs open loop).
    """
    A0, B0 = model.system_matrices(P_HOVER)
    Ad0, Bd0 = zoh(A0, B0, DT)
    Adf, Bdf = zoh(*model.system_matrices(P_HOVER.replace(**(fault or {}))), DT)
    _, Qd = van_loan(A0, np.diag(q_truth), DT)
    Lq = np.linalg.cholesky(Qd + 1e-18 * np.eye(NX))
    K = lqr_hover()
    d = probe_direction(K)
    x = np.zeros(NX)
    n = int(round(T / DT))
    ts, th, nis, us = np.zeros(n), [], np.zeros(n), np.zeros((n, NU))
    est = None
    for k in range(n):
        t = k * DT
        if u_frozen is not None:
            u = np.asarray(u_frozen, dtype=float)
        else:
            u = -K @ x + probe_ft_s * np.sin(2 * np.pi * f_probe * t) * d
        Ad, Bd = (Adf, Bdf) if (fault and t >= t_fault) else (Ad0, Bd0)
        x = Ad @ x + Bd @ u + Lq @ rng.standard_normal(NX)
        y = x[MEAS_INDEX] + DEFAULT_MEAS_SIGMA * rng.standard_normal(8)
        est = filt.step(u, DT, y)
        ts[k], nis[k], us[k] = t + DT, est.nis, u
        th.append(est.theta)
    return ts, np.array(th), nis, us, est


# --------------------------------------------------------------------------------------------
# Defining equations


def test_analytic_jacobian_matches_finite_differences():
    rng = np.random.default_rng(1)
    ekf = JointEKF(P_HOVER, ESTIMABLE)
    xa = np.concatenate([rng.normal(0, 1, NX), P_HOVER.theta(ESTIMABLE) + rng.normal(0, 0.1, 5)])
    u = rng.uniform(-0.5, 0.5, NU)
    F = ekf.jacobian(xa, u)
    eps = 1e-6
    Ffd = np.column_stack([
        (ekf.f(xa + eps * e, u) - ekf.f(xa - eps * e, u)) / (2 * eps) for e in np.eye(xa.size)
    ])
    np.testing.assert_allclose(F, Ffd, rtol=1e-7, atol=1e-7)
    # the theta columns are nonzero here (the check is not vacuous)
    assert np.all(np.abs(F[:NX, NX:]).sum(axis=0) > 0)
    assert np.all(F[NX:] == 0.0)


@pytest.mark.parametrize("method, order", [("rk4", 4), ("euler", 1)])
def test_linear_predict_converges_to_exact_discretisation(method, order):
    rng = np.random.default_rng(2)
    n, m, dt = 4, 2, 0.5
    A = rng.normal(0, 1, (n, n)) - 1.5 * np.eye(n)
    B = rng.normal(0, 1, (n, m))
    L = rng.normal(0, 0.5, (n, n))
    Qc = L @ L.T
    x0 = rng.normal(0, 1, n)
    L0 = rng.normal(0, 1, (n, n))
    P0 = L0 @ L0.T + np.eye(n)
    u = rng.normal(0, 1, m)
    Ad, Bd = zoh(A, B, dt)
    Phi, Qd = van_loan(A, Qc, dt)
    x_exact, P_exact = Ad @ x0 + Bd @ u, Phi @ P0 @ Phi.T + Qd
    errs = []
    for steps in (8, 16, 32, 64):
        ekf = HybridEKF(lambda x, u: A @ x + B @ u, lambda x, u: A, Qc, x0, P0)
        ekf.predict(u, dt, steps=steps, method=method)
        errs.append(max(np.abs(ekf.x - x_exact).max(), np.abs(ekf.P - P_exact).max()))
        np.testing.assert_array_equal(ekf.x_prior, ekf.x)
    errs = np.array(errs)
    ratios = errs[:-1] / errs[1:]
    # halving the step divides the error by about 2^order
    assert np.all(ratios > 0.7 * 2**order), (errs, ratios)
    if method == "rk4":
        assert errs[-1] < 1e-7, errs


def test_discrete_predict_on_a_linear_model_is_exact_zoh_and_fourth_order_in_qd():
    """Constant F: the discrete mean is the exact zero-order hold in one step, and the
    covariance's only error is Simpson's rule on Qd (fourth order: halving h divides it by
    about 16)."""
    rng = np.random.default_rng(2)
    n, m, dt = 4, 2, 0.5
    A = rng.normal(0, 1, (n, n)) - 1.5 * np.eye(n)
    B = rng.normal(0, 1, (n, m))
    L = rng.normal(0, 0.5, (n, n))
    Qc = L @ L.T
    x0 = rng.normal(0, 1, n)
    L0 = rng.normal(0, 1, (n, n))
    P0 = L0 @ L0.T + np.eye(n)
    u = rng.normal(0, 1, m)
    Ad, Bd = zoh(A, B, dt)
    Phi, Qd = van_loan(A, Qc, dt)
    x_exact, P_exact = Ad @ x0 + Bd @ u, Phi @ P0 @ Phi.T + Qd
    errs = []
    for steps in (1, 2, 4, 8):
        ekf = HybridEKF(lambda x, u: A @ x + B @ u, lambda x, u: A, Qc, x0, P0)
        ekf.predict(u, dt, steps=steps, method="discrete")
        assert np.abs(ekf.x - x_exact).max() < 1e-10
        errs.append(np.abs(ekf.P - P_exact).max())
        # without process noise the covariance is exact too: Phi P0 Phi^T
        ekf0 = HybridEKF(lambda x, u: A @ x + B @ u, lambda x, u: A, 0.0, x0, P0)
        ekf0.predict(u, dt, steps=steps, method="discrete")
        np.testing.assert_allclose(ekf0.P, Phi @ P0 @ Phi.T, rtol=1e-8, atol=1e-12)
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all(ratios > 0.7 * 16), (errs, ratios)


def _moving_joint_case(seed=3):
    """The joint model (all five parameters) off equilibrium in every state, with an input and
    a full covariance: the parameter columns of F move fast during the step."""
    rng = np.random.default_rng(seed)
    x0 = rng.normal(0, 0.5, NX)
    theta0 = P_HOVER.theta(ESTIMABLE) * (1 + 0.05 * rng.standard_normal(5))
    Lp = 0.05 * rng.standard_normal((18, 18))
    P0 = JointEKF(P_HOVER, ESTIMABLE)._P0
    P0 = P0 + Lp @ Lp.T * np.diag(P0).max() * 1e-2
    u = rng.uniform(-0.2, 0.2, NU)
    return x0, theta0, P0, u


# The pin: the discrete propagation against RK4 with many substeps (the continuous-discrete
# filter's exact prediction), in correlation units (P_ij / sqrt(P_ii P_jj)) and standard
# deviations. Measured: mean 1e-12 sd; covariance 6e-5 (3e-5 without process noise), where
# RK4 with the two substeps it used to take is 7e-4.
DISCRETE_P_TOL = 2e-4
DISCRETE_X_TOL = 1e-9


@pytest.mark.parametrize("zero_q", [False, True])
def test_discrete_predict_matches_fine_rk4_on_a_moving_joint_state(zero_q):
    x0, theta0, P0, u = _moving_joint_case()
    out = {}
    for method, steps in (("discrete", 1), ("rk4", 400), ("rk4", 2)):
        ekf = JointEKF(P_HOVER, ESTIMABLE, theta0=theta0, x0=x0, method=method, steps=steps)
        ekf.reset(P0=P0)
        if zero_q:
            ekf.core.Q[:] = 0.0
        ekf.predict(u, DT)
        out[method, steps] = ekf.x.copy(), ekf.P.copy()
    x_ref, P_ref = out["rk4", 400]
    sd = np.sqrt(np.diag(P_ref))
    corr_err = {k: np.max(np.abs(P - P_ref) / np.outer(sd, sd)) for k, (_, P) in out.items()}
    x, _ = out["discrete", 1]
    assert np.max(np.abs(x - x_ref) / sd) < DISCRETE_X_TOL
    assert corr_err["discrete", 1] < DISCRETE_P_TOL, corr_err
    # closer than the filter's former RK4 with two substeps (not a vacuous tolerance)
    assert corr_err["discrete", 1] < 0.5 * corr_err["rk4", 2], corr_err
    np.linalg.cholesky(out["discrete", 1][1])


def test_discrete_filter_matches_fine_rk4_over_a_flight():
    """The whole filter (predict and update, 20 s, Xu and Ac faults, probing): the estimates
    and the final covariance of the discrete filter and of RK4 with 10 substeps. Measured:
    theta within 2e-4 of its standard deviation, P within 7e-5 (correlation units); the
    Jacobian frozen at the step's midpoint (no Dyson term) misses by 1e-2 and 5e-3."""
    runs = {}
    for method, steps in (("discrete", 1), ("rk4", 10)):
        ekf = JointEKF(P_HOVER, ESTIMABLE, method=method, steps=steps)
        _, th, nis, _, est = fly(ekf, np.random.default_rng(6), T=20.0,
                                 fault={"Xu": 1.0, "Ac": 2.0}, t_fault=5.0, probe_ft_s=1.0)
        runs[method] = th, nis, est
    th_d, nis_d, est_d = runs["discrete"]
    th_r, nis_r, est_r = runs["rk4"]
    assert abs(th_r[-1, 0] - 1.0) < 0.2  # the run did track the fault (Xu -> 1.0)
    sd = np.sqrt(np.diag(est_r.P))
    assert np.max(np.abs(th_d - th_r) / est_r.theta_std) < 2e-3
    assert np.max(np.abs(est_d.x - est_r.x) / sd[:NX]) < 2e-3
    assert np.max(np.abs(est_d.P - est_r.P) / np.outer(sd, sd)) < 1e-3
    np.testing.assert_allclose(nis_d, nis_r, rtol=1e-3)


def test_expm_matches_scipy_over_step_sizes():
    """The scaling-and-squaring exponential and its half step, on the joint model's augmented
    [[F h, f h], [0, 0]], from a tenth of a step to 50 steps (more squarings)."""
    x0, theta0, _, u = _moving_joint_case()
    ekf = JointEKF(P_HOVER, ESTIMABLE, theta0=theta0, x0=x0)
    F = ekf.jacobian(ekf.x, u)
    f = ekf.f(ekf.x, u)
    n = F.shape[0]
    ex = _Expm(n + 1)
    for h in (0.002, DT, 0.1, 1.0):
        ex.Z[:n, :n] = F * h
        ex.Z[:n, n] = f * h
        E, Eh = ex()
        for got, want in ((E, expm(ex.Z)), (Eh, expm(0.5 * ex.Z))):
            assert np.max(np.abs(got - want)) < 1e-9 * np.max(np.abs(want)), h
        assert np.all(ex.Z[n] == 0.0)


def test_update_by_slices_equals_the_general_update():
    rng = np.random.default_rng(11)
    n = 18
    L = rng.normal(0, 1, (n, n))
    P0 = L @ L.T / n + 1e-3 * np.eye(n)
    x0 = rng.normal(0, 1, n)
    R = np.diag(10.0 ** rng.uniform(-5, -1, 8))
    H = np.zeros((8, n))
    H[np.arange(8), MEAS_INDEX] = 1.0
    for gate in (None, 1e6, 1e-3):
        z = x0[MEAS_INDEX] + rng.normal(0, 0.1, 8)
        a = HybridEKF(lambda x, u: x, lambda x, u: np.eye(n), 0.0, x0, P0)
        b = HybridEKF(lambda x, u: x, lambda x, u: np.eye(n), 0.0, x0, P0)
        ya = a.update(z, None, H, R, gate)
        yb = b.update_selected(z, MEAS_INDEX, R, gate)
        np.testing.assert_array_equal(ya, yb)
        assert a.rejected == b.rejected == (gate == 1e-3)
        assert np.isclose(a.nis, b.nis, rtol=1e-10)
        np.testing.assert_allclose(b.x, a.x, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(b.P, a.P, rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(b.S, a.S, rtol=1e-12)
        np.testing.assert_array_equal(b.H, H)
        assert np.array_equal(b.P, b.P.T)
    with pytest.raises(ValueError, match=r"z must have shape \(8,\)"):
        b.update_selected(np.zeros(6), MEAS_INDEX, R)


def test_pd_repair_in_place_keeps_a_pd_matrix_and_floors_a_broken_one():
    rng = np.random.default_rng(12)
    L = rng.normal(0, 1, (6, 6))
    P = L @ L.T + np.eye(6)
    P[0, 1] += 1e-15  # a round-off asymmetry
    out = _ensure_pd_inplace(P.copy())
    np.testing.assert_array_equal(out, 0.5 * (P + P.T))
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    bad = (V * np.r_[-1e-9, w[1:]]) @ V.T  # one slightly negative eigenvalue
    out = _ensure_pd_inplace(bad)
    assert np.array_equal(out, out.T)
    np.linalg.cholesky(out)
    assert np.linalg.eigvalsh(out).min() > 0


def test_known_parameters_keep_P_positive_definite_for_a_long_run():
    """know_theta: variance 1e-12 and no random walk, so the parameter block only shrinks,
    the hardest case for the covariance's conditioning; P stays symmetric and PD."""
    ekf = JointEKF(P_HOVER, ESTIMABLE)
    ekf.know_theta(P_HOVER.theta(ESTIMABLE))
    rng = np.random.default_rng(13)
    for _ in range(500):
        est = ekf.step(rng.uniform(-0.1, 0.1, NU), DT, rng.normal(0, 0.05, 8))
        assert np.array_equal(est.P, est.P.T)
        np.linalg.cholesky(est.P)


def test_method_option():
    assert JointEKF(P_HOVER).method == "discrete" and JointEKF(P_HOVER).steps == 1
    assert JointEKF(P_HOVER, method="rk4").steps == 2
    assert JointUKF(P_HOVER).method == "rk4"
    with pytest.raises(ValueError, match="method"):
        JointEKF(P_HOVER, method="bogus")
    with pytest.raises(ValueError, match="method"):
        JointUKF(P_HOVER, method="discrete")
    with pytest.raises(ValueError, match="steps"):
        JointEKF(P_HOVER, steps=0)
    # the model's one-product hooks give what F gives
    x0, theta0, P0, u = _moving_joint_case()
    a = JointEKF(P_HOVER, ESTIMABLE, theta0=theta0, x0=x0)
    b = JointEKF(P_HOVER, ESTIMABLE, theta0=theta0, x0=x0)
    b.core.jacobian_change = b.core.linearize = None  # the generic path: f and F only
    for e in (a, b):
        e.reset(P0=P0)
        e.predict(u, DT)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-10, atol=1e-16)


def test_ekf_and_ukf_agree_after_one_prediction():
    rng = np.random.default_rng(3)
    names = ESTIMABLE
    x0 = rng.normal(0, 0.5, NX)
    theta0 = P_HOVER.theta(names) * (1 + 0.05 * rng.standard_normal(5))
    kw = dict(theta0=theta0, x0=x0)
    ekf = JointEKF(P_HOVER, names, **kw)
    ukf = JointUKF(P_HOVER, names, **kw)
    Lp = 0.05 * rng.standard_normal((18, 18))
    P0 = ekf.P + Lp @ Lp.T * np.diag(ekf.P).max() * 1e-2
    ekf.reset(P0=P0)
    ukf.reset(P0=P0)
    np.testing.assert_array_equal(ekf.P, ukf.P)
    u = rng.uniform(-0.2, 0.2, NU)
    ekf.predict(u, DT)
    ukf.predict(u, DT)
    scale = np.sqrt(np.diag(ekf.P))
    # means agree to a small fraction of a standard deviation (the gap is the UKF's second-order
    # term: f is bilinear in (x, theta), so its mean picks up dA_i P[x, theta_i] dt)
    assert np.max(np.abs(ekf.x - ukf.x) / scale) < 5e-3
    # covariances agree once normalised by the standard deviations (correlation scale); the
    # remaining gap is the UKF's Q dt against the EKF's integrated Q, O(|F| dt) of Q dt
    Pn_e = ekf.P / np.outer(scale, scale)
    Pn_u = ukf.P / np.outer(scale, scale)
    assert np.max(np.abs(Pn_e - Pn_u)) < 2e-2
    # without process noise the two agree far more tightly
    ekf.reset(P0=P0)
    ukf.reset(P0=P0)
    ekf.core.Q[:] = 0.0
    ukf.core.Q[:] = 0.0
    ekf.predict(u, DT)
    ukf.predict(u, DT)
    assert np.max(np.abs(ekf.P - ukf.P) / np.outer(scale, scale)) < 1e-3


def test_joseph_update_keeps_P_symmetric_positive_definite():
    rng = np.random.default_rng(4)
    n = 6
    ekf = HybridEKF(lambda x, u: -x, lambda x, u: -np.eye(n), 1e-3 * np.eye(n),
                    np.zeros(n), np.diag(10.0 ** rng.uniform(-4, 4, n)))
    for _ in range(500):
        m = int(rng.integers(1, 4))
        H = rng.normal(0, 1, (m, n)) * 10.0 ** rng.uniform(-3, 3, (m, 1))
        R = np.diag(10.0 ** rng.uniform(-8, 0, m))
        z = rng.normal(0, 1, m)
        ekf.update(z, None, H, R)
        assert np.array_equal(ekf.P, ekf.P.T)
        np.linalg.cholesky(ekf.P)  # raises if not positive definite
        assert np.isfinite(ekf.nis) and ekf.nis >= 0
        if rng.random() < 0.2:
            ekf.predict(None, 0.1)
    # and on a well-conditioned update the Joseph form equals the textbook (I - KH) P
    P = ekf.P.copy()
    H = rng.normal(0, 1, (2, n))
    R = np.eye(2)
    ekf.update(np.zeros(2), None, H, R)
    K = P @ H.T @ np.linalg.solve(H @ P @ H.T + R, np.eye(2))
    np.testing.assert_allclose(ekf.P, (np.eye(n) - K @ H) @ P, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(ekf.K, K, rtol=1e-8, atol=1e-12)


def test_nis_averages_the_measurement_dimension_on_a_consistent_run():
    """Truth noise = filter noise, parameters constant: NIS ~ chi-square with 8 dof."""
    rng = np.random.default_rng(5)
    ekf = JointEKF(P_HOVER, ("Xu",), q_theta={"Xu": 1e-8}, P0_theta={"Xu": 1e-8},
                   P0_x=np.full(NX, 1e-8))
    _, _, nis, _, _ = fly(ekf, rng, T=40.0, probe_ft_s=1.0)
    nis = nis[250:]  # after the initial transient
    lo, hi = chi2.ppf([0.001, 0.999], df=8 * nis.size) / nis.size
    # loose band: twice the 99.8 % interval of the mean of independent chi-square(8) samples
    assert 8 - 2 * (8 - lo) < nis.mean() < 8 + 2 * (hi - 8), nis.mean()


# --------------------------------------------------------------------------------------------
# The joint filter on the R-50


def test_joint_ekf_tracks_an_xu_step_with_probing():
    """Xu -0.0505 -> 1.0 at t = 2 s, hover, probing of 1 ft/s: 80 % within 3 s, then within 0.1."""
    rng = np.random.default_rng(6)
    ekf = JointEKF(P_HOVER, ("Xu",))
    ts, th, _, us, est = fly(ekf, rng, T=14.0, fault={"Xu": 1.0}, t_fault=2.0, probe_ft_s=1.0)
    xu = th[:, 0]
    assert np.max(np.abs(us)) < 0.25  # the probing is small
    assert np.all(np.abs(xu[ts < 2.0] + 0.0505) < 0.4)  # initial transient only, no false step
    reached = ts[(ts > 2.0) & (xu > -0.0505 + 0.8 * 1.0505)]
    assert reached.size and reached[0] - 2.0 < 3.0, reached[:1]
    assert abs(xu[ts > 7.0].mean() - 1.0) < 0.1
    assert np.all(np.abs(xu[ts > 7.0] - 1.0) < 0.5)
    assert isinstance(est, StateEstimate) and est.theta_names == ("Xu",)
    assert est.theta_std[0] < 0.2


def test_joint_ekf_without_probing_does_not_find_xu_in_hover():
    """The identifiability note: held at hover without probing, u hardly moves and Xu with it."""
    rng = np.random.default_rng(6)
    ekf = JointEKF(P_HOVER, ("Xu",))
    ts, th, _, _, _ = fly(ekf, rng, T=10.0, fault={"Xu": 1.0}, t_fault=2.0, probe_ft_s=0.0)
    assert th[ts > 5.0, 0].mean() < 0.8


def test_joint_ukf_tracks_an_xu_step_with_probing():
    rng = np.random.default_rng(6)
    ukf = JointUKF(P_HOVER, ("Xu",))
    ts, th, nis, _, est = fly(ukf, rng, T=10.0, fault={"Xu": 1.0}, t_fault=2.0, probe_ft_s=1.0)
    assert abs(th[ts > 7.0, 0].mean() - 1.0) < 0.15
    assert np.isfinite(nis).all()
    np.linalg.cholesky(est.P)


def test_estimate_is_kept_inside_bounds():
    rng = np.random.default_rng(7)
    ekf = JointEKF(P_HOVER, ("Xu",), bounds={"Xu": (-1.0, 0.5)})
    ts, th, _, _, est = fly(ekf, rng, T=8.0, fault={"Xu": 1.0}, t_fault=1.0, probe_ft_s=1.0)
    assert th.max() <= 0.5 and th.min() >= -1.0
    assert np.any(th[:, 0] == 0.5)  # it did hit the bound (the truth is outside)
    np.linalg.cholesky(est.P)
    # default bounds hold too on absurd data (every channel reading 30 ft/s or rad for 1 s)
    ekf = JointEKF(P_HOVER, ESTIMABLE)
    for _ in range(50):
        ekf.step(np.full(NU, 0.5), DT, np.full(8, 30.0))
        assert np.all((ekf.theta >= ekf.lo) & (ekf.theta <= ekf.hi))
    assert np.any(ekf.theta == ekf.lo) or np.any(ekf.theta == ekf.hi)
    assert np.all(np.isfinite(ekf.P))
    np.linalg.cholesky(ekf.P)


def test_frozen_input_does_not_make_zcol_ncol_wander():
    """No excitation (constant inputs, open loop, 15 s): Zcol and Ncol stay within 5 % with
    the default tuning, and wander several times more with 1000x their process noise."""
    names = ESTIMABLE
    nominal = P_HOVER.theta(names)
    iz, inc = names.index("Zcol"), names.index("Ncol")
    u0 = [0.02, 0.02, 0.02, 0.05]
    dev = {}
    for scale in (1.0, 1e3):
        ekf = JointEKF(P_HOVER, names)
        q = ekf.theta_noise()
        ekf.set_theta_noise(Zcol=q["Zcol"] * scale, Ncol=q["Ncol"] * scale)
        _, th, _, _, _ = fly(ekf, np.random.default_rng(8), T=15.0, u_frozen=u0)
        rel = np.abs(th / nominal - 1.0).max(axis=0)
        dev[scale] = rel[[iz, inc]]
    assert np.all(dev[1.0] < 0.05), dev
    assert np.all(dev[1e3] > 2 * dev[1.0]), dev


# --------------------------------------------------------------------------------------------
# API: tuning in flight, inflation, reset, measurement types, shape errors


def test_tuning_changes_in_flight_and_inflation_keeps_correlations():
    ekf = JointEKF(P_HOVER, ("Xu", "Ac"))
    core = ekf.core
    ekf.set_theta_noise(Xu=0.5)
    ekf.set_theta_noise({"Ac": 0.2})
    assert ekf.core is core and ekf.theta_noise() == {"Xu": 0.5, "Ac": 0.2}
    ekf.set_measurement_noise(np.full(8, 0.5))
    ekf.set_state_noise(0.02)
    rng = np.random.default_rng(9)
    fly(ekf, rng, T=1.0, probe_ft_s=1.0)
    P = ekf.P.copy()
    i = ekf.idx["Xu"]
    ekf.inflate_theta("Xu", 100.0)
    assert np.isclose(ekf.P[i, i], 100.0 * P[i, i])
    corr = lambda M: M / np.sqrt(np.outer(np.diag(M), np.diag(M)))  # noqa: E731
    np.testing.assert_allclose(corr(ekf.P), corr(P), atol=1e-12)
    np.linalg.cholesky(ekf.P)
    ukf = JointUKF(P_HOVER, ("Xu",))
    ukf.inflate_theta(["Xu"], 4.0)
    assert np.isclose(ukf.P[NX, NX], 4.0 * ekf._P0[NX, NX])
    ekf.reset()
    np.testing.assert_array_equal(ekf.P, ekf._P0)
    assert ekf.theta_noise()["Xu"] == 0.5  # tuning survives a reset


def test_a_linear_constraint_on_the_parameters_is_fused_as_a_pseudo_measurement():
    """constrain_theta: c . theta = value with variance var is the Kalman update of that
    scalar measurement (the same numbers as HybridEKF.update with H = c), and a near-perfect
    one leaves the estimate on the constraint with no variance along c (the collective's loss
    of effectiveness: Zcol / Zcol_0 = Ncol / Ncol_0)."""
    rng = np.random.default_rng(4)
    ekf = JointEKF(P_HOVER, ("Xu", "Zcol", "Ncol"), wind=True)
    fly(ekf, rng, T=1.0, probe_ft_s=1.0)
    ekf.core.x[ekf.idx["Zcol"]] = -20.0  # a departure from nominal that breaks the ratio
    ekf.inflate_theta(["Zcol", "Ncol"], 30.0)
    x0, P0 = ekf.x.copy(), ekf.P.copy()
    z0, n0 = P_HOVER.Zcol, P_HOVER.Ncol
    coef = {"Zcol": 1.0 / z0, "Ncol": -1.0 / n0}
    c = np.zeros(ekf.n)
    c[ekf.idx["Zcol"]], c[ekf.idx["Ncol"]] = coef["Zcol"], coef["Ncol"]
    ref = HybridEKF(lambda x, u: x, lambda x, u: np.zeros((ekf.n, ekf.n)), np.zeros(ekf.n),
                    x0, P0)
    ref.update(np.array([0.0]), None, c[None, :], np.array([[1e-4]]))
    r = ekf.constrain_theta(coef, 0.0, 1e-4)
    assert r == pytest.approx(-(c @ x0))
    np.testing.assert_allclose(ekf.x, ref.x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(ekf.P, ref.P, rtol=1e-7, atol=1e-10)
    ekf.constrain_theta(coef, 0.0, 1e-12)
    th = ekf.theta
    assert th[1] / z0 == pytest.approx(th[2] / n0, abs=1e-5)
    assert c @ ekf.P @ c < 1e-9
    np.linalg.cholesky(ekf.P)
    with pytest.raises(ValueError, match="not estimated"):
        ekf.constrain_theta({"Ac": 1.0})
    with pytest.raises(ValueError, match="var=-1"):
        ekf.constrain_theta(coef, 0.0, -1.0)


def test_step_accepts_a_measurement_and_returns_state_estimate():
    ekf = JointEKF(P_HOVER, ("Xu", "Zcol"))
    meas = Measurement(t_s=0.02, vel_body_fps=np.zeros(3), rates_radps=np.zeros(3),
                       euler_rad=np.zeros(3), pos_ned_m=np.zeros(3))
    est = ekf.step(np.zeros(NU), DT, meas)
    assert est.t_s == 0.02 and est.x.shape == (NX,) and est.P.shape == (15, 15)
    assert est.innovation.shape == (8,) and np.isfinite(est.nis)
    ukf = JointUKF(P_HOVER, ("Xu", "Zcol"))
    est_u = ukf.step(np.zeros(NU), DT, meas)
    np.testing.assert_allclose(est_u.x, est.x, atol=1e-6)
    assert ekf.step(np.zeros(NU), DT, None).t_s == pytest.approx(0.04)


def test_shape_errors_name_the_matrix():
    n = 3
    with pytest.raises(ValueError, match=r"Q must have shape \(3, 3\), got \(2, 2\)"):
        HybridEKF(lambda x, u: x, lambda x, u: np.eye(n), np.eye(2), np.zeros(n), np.eye(n))
    with pytest.raises(ValueError, match="P0"):
        HybridUKF(lambda x, u: x, np.eye(n), np.zeros(n), np.eye(4))
    ekf = HybridEKF(lambda x, u: x, lambda x, u: np.eye(n), np.eye(n), np.zeros(n), np.eye(n))
    with pytest.raises(ValueError, match=r"H must have shape \(2, 3\)"):
        ekf.update(np.zeros(2), None, np.eye(3), np.eye(2))
    with pytest.raises(ValueError, match=r"R must have shape \(2, 2\)"):
        ekf.update(np.zeros(2), None, np.eye(2, 3), np.eye(3))
    j = JointEKF(P_HOVER, ("Xu",))
    with pytest.raises(ValueError, match=r"y must have shape \(8,\)"):
        j.update(np.zeros(6))
    with pytest.raises(ValueError, match=r"u must have shape \(4,\)"):
        j.predict(np.zeros(3), DT)
    with pytest.raises(ValueError, match="R"):
        JointUKF(P_HOVER, ("Xu",), R=np.eye(6))
    with pytest.raises(ValueError, match="theta_names"):
        JointEKF(P_HOVER, ("Xu", "Zw"))


def test_fast_joint_propagation_is_the_reference_discrete_step():
    """JointPropagator (the default) against HybridEKF._discrete_step (fast=False), wind
    states on, over 300 predict-update cycles of random inputs and readings that keep the
    parameters moving (Ac moves A every cycle): the same propagation by blocks, so equal up to
    round-off. Measured: mean 2e-12 of its standard deviation, covariance 1e-15 (correlation
    units); the tolerances leave room for the round-off to accumulate."""
    rng = np.random.default_rng(3)
    fast, ref = (JointEKF(P_HOVER, ESTIMABLE, wind=True, fast=f) for f in (True, False))
    assert fast.propagator is not None and ref.propagator is None
    x0 = rng.normal(0.0, 0.3, NX)
    for e in (fast, ref):
        e.core.x[:NX] = x0
        e.set_attitude([0.05, -0.03, 1.0])
    worst_x = worst_p = 0.0
    for _ in range(300):
        u = rng.uniform(-0.2, 0.2, NU)
        for e in (fast, ref):
            e.predict(u, DT)
        sd = np.sqrt(np.diag(ref.P))
        worst_x = max(worst_x, float(np.max(np.abs(fast.x - ref.x) / sd)))
        worst_p = max(worst_p, float(np.max(np.abs(fast.P - ref.P) / np.outer(sd, sd))))
        np.testing.assert_allclose(fast.core.F, ref.core.F, rtol=1e-9, atol=1e-12)  # at the start
        y = ref.x[MEAS_INDEX] + rng.normal(0.0, 0.01, 8)
        for e in (fast, ref):
            e.update(y)
    assert worst_x < 1e-9 and worst_p < 1e-10, (worst_x, worst_p)
    np.linalg.cholesky(fast.P)


def test_the_wind_input_is_the_rotation_of_body_to_ned():
    """_JointModel.wind_input ([u; C.ravel()], C written out) against frames.body_to_ned's
    transpose, bit for bit."""
    from autopilot.estimation.joint import _JointModel
    from autopilot.lib.frames import body_to_ned

    rng = np.random.default_rng(12)
    for _ in range(500):
        u, e = rng.normal(size=NU), rng.uniform(-3.5, 3.5, 3)
        np.testing.assert_array_equal(_JointModel.wind_input(u, e),
                                      np.concatenate([u, body_to_ned(*e).T.ravel()]))


def test_the_fused_step_is_predict_then_update_of_the_reference():
    """JointEKF.step's fused path (the flight core's call: the fast propagation, one
    positive-definiteness test a cycle, the wrappers' checks in plain floats) against
    predict then update of the reference propagation (HybridEKF._discrete_step,
    fast=False), wind states on, over 300 cycles of random inputs, attitudes and readings
    that keep the parameters moving, with the flight core's other calls mixed in (an
    inflation, a tighter gate that refuses some readings). Measured: mean within 5e-13 of its
    standard deviation, covariance within 1e-14 (correlation units)."""
    rng = np.random.default_rng(14)
    fused = JointEKF(P_HOVER, ESTIMABLE, wind=True)
    ref = JointEKF(P_HOVER, ESTIMABLE, wind=True, fast=False)
    x0 = rng.normal(0.0, 0.3, NX)
    for e in (fused, ref):
        e.core.x[:NX] = x0
    worst_x = worst_p = 0.0
    rejected = gated = 0
    for k in range(300):
        u = rng.uniform(-0.2, 0.2, NU)
        y = ref.x[MEAS_INDEX] + rng.normal(0.0, 0.01, 8)
        y[:3] += 0.3 * np.sin(0.05 * k)  # a moving reading: the parameters keep moving
        euler = np.array([y[6], y[7], rng.uniform(-np.pi, np.pi)])
        meas = Measurement(0.02 * (k + 1), y[:3].copy(), y[3:6].copy(), euler, np.zeros(3))
        gate = (1.0, 1e4)[k % 2] if k % 7 == 3 else None  # some refused, some not
        if k == 100:
            for e in (fused, ref):
                e.inflate_theta(["Xu", "Ac"], 50.0)
        est = fused.step(u, DT, meas, gate=gate)
        ref.predict(u, DT)
        ref.update(meas, gate)
        assert fused.rejected == ref.rejected
        rejected += ref.rejected
        gated += gate is not None
        sd = np.sqrt(np.diag(ref.P))
        worst_x = max(worst_x, float(np.max(np.abs(fused.x - ref.x) / sd)))
        worst_p = max(worst_p, float(np.max(np.abs(fused.P - ref.P) / np.outer(sd, sd))))
        np.testing.assert_allclose(fused.core.F, ref.core.F, rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(fused.euler, ref.euler)
        assert est.t_s == ref.t and np.isclose(est.nis, ref.nis, rtol=1e-9)
    assert 0 < rejected < gated  # the gate's refusal was taken, and not always
    assert worst_x < 1e-9 and worst_p < 1e-10, (worst_x, worst_p)
    np.testing.assert_array_equal(fused.P, fused.P.T)
    np.linalg.cholesky(fused.P)


def test_restore_prior_takes_the_filter_back_before_its_update():
    """JointEKF.restore_prior (the flight core's re-update when the innovation test opens Xu):
    after a fused step the filter is back at that step's prior; the same reading fused again
    gives the step's posterior (to round-off), and with Xu's prior variance raised first it
    moves Xu further than the step did (the cross-covariance the predict built scales with
    it), its states' estimate the same to within their spread."""
    rng = np.random.default_rng(15)
    ekf = JointEKF(P_HOVER, ESTIMABLE, wind=True)
    ekf.core.x[:NX] = rng.normal(0.0, 0.3, NX)
    for k in range(50):
        u = rng.uniform(-0.2, 0.2, NU)
        y = ekf.x[MEAS_INDEX] + rng.normal(0.0, 0.01, 8)
        meas = Measurement(0.02 * (k + 1), y[:3].copy(), y[3:6].copy(),
                           np.array([y[6], y[7], 0.3]), np.zeros(3))
        ekf.step(u, DT, meas)
    y = ekf.x[MEAS_INDEX].copy()
    y[0] += 0.5  # a u reading off the model: what an Xu step leaves
    meas = Measurement(0.02 * 51, y[:3].copy(), y[3:6].copy(), np.array([y[6], y[7], 0.3]),
                       np.zeros(3))
    ekf.step(rng.uniform(-0.2, 0.2, NU), DT, meas)
    x_post, P_post = ekf.x.copy(), ekf.P.copy()
    x_prior, P_prior = ekf.core.x_prior.copy(), ekf.core.P_prior.copy()
    ekf.restore_prior()
    np.testing.assert_array_equal(ekf.x, x_prior)
    np.testing.assert_array_equal(ekf.P, P_prior)
    ekf.update(meas)
    np.testing.assert_allclose(ekf.x, x_post, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ekf.P, P_post, rtol=0, atol=1e-12)
    k_xu = ekf.idx["Xu"]
    ekf.restore_prior()
    ekf.inflate_theta("Xu", 100.0)
    ekf.update(meas)
    assert abs(ekf.x[k_xu] - x_prior[k_xu]) > 5.0 * abs(x_post[k_xu] - x_prior[k_xu])
    sd = np.sqrt(np.diag(P_post))[:NX]
    assert np.all(np.abs(ekf.x[:NX] - x_post[:NX]) < 3.0 * sd + 1e-9)
