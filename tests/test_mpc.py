"""AdaptiveMPC: tracking, Riccati terminal cost, in-place model updates, faults, bounded effort.

Closed loops run on the exact-ZOH discretisation of the linear model (the tiny simulator below,
independent of the controller's own discretisation), with the real OSQP.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from autopilot.lib.model import NU, NX, S, load, system_matrices
from autopilot.mpc import AdaptiveMPC, MPCResult, dare_doubling

DT = 0.02
Y_IDX = [S.u, S.v, S.w, S.r]
STEPS = {
    "u 10 ft/s": np.array([10.0, 0.0, 0.0, 0.0]),
    "v 5 ft/s": np.array([0.0, 5.0, 0.0, 0.0]),
    "w -3 ft/s": np.array([0.0, 0.0, -3.0, 0.0]),
    "r 0.3 rad/s": np.array([0.0, 0.0, 0.0, 0.3]),
}


class ZohPlant:
    """x_{k+1} = Ad x_k + Bd u_k, exact zero-order hold of the continuous model."""

    def __init__(self, params, dt=DT):
        A, B = system_matrices(params)
        M = np.zeros((NX + NU, NX + NU))
        M[:NX, :NX], M[:NX, NX:] = A, B
        E = sla.expm(M * dt)
        self.Ad, self.Bd = E[:NX, :NX], E[:NX, NX:]

    def step(self, x, u):
        return self.Ad @ x + self.Bd @ u


def fly(ctrl, plant, x0, setpoint, n):
    """Closed loop for n cycles: returns outputs (n, 4), inputs (n, 4), results."""
    x, u = np.array(x0, float), np.zeros(NU)
    ys, us, results = [], [], []
    for _ in range(n):
        res = ctrl.solve(x, u, setpoint)
        u = res.u
        x = plant.step(x, u)
        ys.append(x[Y_IDX])
        us.append(u)
        results.append(res)
    return np.array(ys), np.array(us), results


@pytest.fixture(scope="module")
def hover():
    return load("hover")


@pytest.mark.parametrize("name", list(STEPS))
def test_tracks_body_velocity_and_yaw_rate_steps_offset_free(hover, name):
    # Given the nominal hover model as plant and belief, at rest
    r = STEPS[name]
    ctrl = AdaptiveMPC(hover, time_limit_s=1.0)  # no wall-clock dependence in the test
    # When a step setpoint is flown for 8 s
    ys, us, results = fly(ctrl, ZohPlant(hover), np.zeros(NX), r, 400)
    # Then the inputs never leave [-1, 1], every solve was accepted, and the error vanishes
    err = np.abs(ys[-50:] - r).max()
    print(f"{name}: final |e| over last 1 s {err:.2e}, max|u| {np.abs(us).max():.3f}, "
          f"max iters {max(x.iterations for x in results)}")
    assert np.all(np.abs(us) <= 1.0)
    assert not any(x.from_fallback for x in results)
    assert err < 1e-3 * max(1.0, np.abs(r).max())
    # and the transient is a step response, not a wobble: within 20 % of the step after 2 s
    assert np.abs(ys[100:] - r).max() < 0.2 * np.abs(r).max()


@pytest.mark.parametrize("fault", [{}, {"Xu": 3.0}, {"Xu": 0.3}, {"Ac": 5.0}])
def test_terminal_cost_solves_the_dare_of_the_current_model(hover, fault):
    # Given a controller whose model is (possibly) faulted
    ctrl = AdaptiveMPC(hover)
    ctrl.update_model(hover.replace(**fault))
    md = ctrl.model
    # Then its terminal cost satisfies the augmented DARE and is symmetric positive definite
    print(f"{fault}: DARE residual {md.dare_residual():.1e}")
    assert md.dare_residual() < 1e-9
    np.testing.assert_allclose(md.Pf, md.Pf.T, atol=1e-9)
    assert np.linalg.eigvalsh(md.Pf).min() > 0
    # and the doubling solver gives SciPy's answer
    fast = AdaptiveMPC(hover.replace(**fault), riccati="doubling").model.Pf
    np.testing.assert_allclose(fast, md.Pf, rtol=1e-7, atol=1e-9 * np.abs(md.Pf).max())


def test_dare_doubling_matches_scipy_on_a_random_stabilisable_system():
    rng = np.random.default_rng(7)
    A = rng.normal(size=(6, 6)) * 0.5
    B = rng.normal(size=(6, 2))
    Q, R = np.eye(6), np.eye(2)
    np.testing.assert_allclose(dare_doubling(A, B, Q, R), sla.solve_discrete_are(A, B, Q, R),
                               rtol=1e-8)


def test_qp_matrices_match_a_dense_construction_and_keep_their_pattern(hover):
    # Given controllers on two models, one with a derivative set to exactly zero
    a = AdaptiveMPC(hover, hp=6, hu=4, hw=2)
    b = AdaptiveMPC(hover.replace(Xu=0.0, Ac=0.0, Alon=0.0), hp=6, hu=4, hw=2)
    # Then the sparsity patterns are identical (values never shape the structure)
    for pa, pb in ((a._Apat, b._Apat), (a._Ppat, b._Ppat)):
        np.testing.assert_array_equal(pa._indices, pb._indices)
        np.testing.assert_array_equal(pa._indptr, pb._indptr)
    # and the constraint matrix is the documented one
    md = a.model
    A = a._Apat.matrix(a._A_values(md)).toarray()
    ref = np.zeros_like(A)
    for k in range(a.hp + 1):
        ref[a.x_slice(k), a.x_slice(k)] = np.eye(NX)
    for k in range(a.hp):
        rows = a.x_slice(k + 1)
        ref[rows, a.x_slice(k)] = -md.Ad
        ref[rows, a.u_slice(min(k, a.hu - 1))] = -md.Bd
    n_eq = NX * (a.hp + 1)
    for j in range(a.hu):
        ref[n_eq + NU * j: n_eq + NU * (j + 1), a.u_slice(j)] = np.eye(NU)
        r0 = n_eq + NU * a.hu + NU * j
        ref[r0: r0 + NU, a.u_slice(j)] = np.eye(NU)
        if j:
            ref[r0: r0 + NU, a.u_slice(j - 1)] = -np.eye(NU)
    np.testing.assert_allclose(A, ref, atol=1e-14)
    # and the Hessian's upper triangle is the documented one
    P = a._Ppat.matrix(a._P_values(md)).toarray()
    H = np.zeros_like(P)
    for k in range(a.hw, a.hp):
        H[a.x_slice(k), a.x_slice(k)] = a.Qx
    idx = np.r_[a.x_slice(a.hp), a.u_slice(a.hu - 1)]
    H[np.ix_(idx, idx)] += md.Pf
    D = np.eye(NU * a.hu) - np.kron(np.eye(a.hu, k=-1), np.eye(NU))
    uu = slice(NX * (a.hp + 1), a.n_z)
    H[uu, uu] += D.T @ np.kron(np.eye(a.hu), a.R) @ D
    np.testing.assert_allclose(P, np.triu(H), atol=1e-12)


def test_update_model_pushes_in_place_and_matches_a_fresh_controller(hover):
    # Given a controller that has been solving on the nominal model
    kw = dict(disturbance_gain=0.0, eps_abs=1e-7, eps_rel=1e-7, max_iter=20000, time_limit_s=1.0)
    ctrl = AdaptiveMPC(hover, **kw)
    x = np.zeros(NX)
    x[S.u] = 2.0
    ctrl.solve(x, np.zeros(NU), np.array([3.0, 0.0, 0.0, 0.0]))
    prob = ctrl.solver

    def no_setup(*args, **kwargs):
        raise AssertionError("setup called again")

    prob.setup = no_setup
    # When a faulted model is pushed
    faulted = hover.replace(Xu=3.0)
    assert ctrl.update_model(faulted) is True
    got = ctrl.solve(x, np.zeros(NU), np.zeros(4))
    # Then it is the same OSQP object, and the solution equals a fresh controller's on that model
    assert ctrl.solver is prob
    want = AdaptiveMPC(faulted, **kw).solve(x, np.zeros(NU), np.zeros(4))
    print(f"in place {got.u}, fresh {want.u}, iters {got.iterations} vs {want.iterations}")
    assert got.status == want.status == "solved"
    np.testing.assert_allclose(got.u, want.u, atol=1e-5)
    # and pushing the same parameters again is skipped
    assert ctrl.update_model(faulted) is False
    assert ctrl.update_theta(faulted.theta()) is False
    assert ctrl.update_theta(hover.theta()) is True


@pytest.mark.parametrize("how", ["constructed", "pushed"])
def test_oracle_mpc_recovers_xu_fault_of_3_at_low_speed(hover, how):
    # Given the Xu = +3 fault (a real mode near +3 rad/s) at 1 ft/s, and the MPC knowing it
    faulted = hover.replace(Xu=3.0)
    if how == "constructed":
        ctrl = AdaptiveMPC(faulted, time_limit_s=1.0)
    else:
        ctrl = AdaptiveMPC(hover, time_limit_s=1.0)
        ctrl.solve(np.zeros(NX), np.zeros(NU), np.zeros(4))
        ctrl.update_model(faulted)
    x0 = np.zeros(NX)
    x0[S.u] = 1.0
    # When it holds hover for 12 s
    ys, us, results = fly(ctrl, ZohPlant(faulted), x0, np.zeros(4), 600)
    # Then the faulted plant is stabilised with bounded inputs
    print(f"Xu=3 ({how}): max|u| {np.abs(ys[:, 0]).max():.2f} ft/s, final |y| "
          f"{np.abs(ys[-1]).max():.1e}, fallbacks {sum(r.from_fallback for r in results)}")
    assert np.all(np.abs(us) <= 1.0)
    assert np.abs(ys[:, 0]).max() < 3.0
    assert np.abs(ys[-50:]).max() < 1e-2


def test_nominal_mpc_survives_xu_of_plus_0_3_passively(hover):
    # Given a non-adaptive MPC on the nominal model and a plant with Xu = +0.3, at 1 ft/s
    ctrl = AdaptiveMPC(hover, time_limit_s=1.0)
    plant = ZohPlant(hover.replace(Xu=0.3))
    x0 = np.zeros(NX)
    x0[S.u] = 1.0
    # When it hovers, then steps to 5 ft/s
    ys, us, _ = fly(ctrl, plant, x0, np.zeros(4), 400)
    r = np.array([5.0, 0.0, 0.0, 0.0])
    ys2, us2, _ = fly(ctrl, plant, np.zeros(NX), r, 500)
    # Then it stabilises and (through the disturbance estimate) still tracks without offset
    print(f"Xu=0.3 passive: hover final |y| {np.abs(ys[-1]).max():.1e}, 5 ft/s step final |e| "
          f"{np.abs(ys2[-1] - r).max():.1e}")
    assert np.abs(ys[-50:]).max() < 1e-2
    assert np.abs(ys2[-50:] - r).max() < 1e-2
    assert np.all(np.abs(np.r_[us, us2]) <= 1.0)


def test_failed_solves_use_the_shifted_plan_then_ask_for_handover(hover):
    # Given a controller with a good plan
    ctrl = AdaptiveMPC(hover, max_failures=3, time_limit_s=1.0)
    x = np.zeros(NX)
    r = np.array([5.0, 0.0, 0.0, 0.0])
    ok = ctrl.solve(x, np.zeros(NU), r)
    assert ok.status == "solved" and not ok.from_fallback
    plan = ctrl._plan.copy()
    # When the effort caps make every solve fail
    ctrl.retune(max_iter=1, time_limit_s=1e-7)
    results = [ctrl.solve(x, plan[k], r + 1.0) for k in range(4)]
    # Then each cycle applies the next move of the old plan, counts, and asks for handover at 3
    for k, res in enumerate(results):
        assert res.status not in ("solved", "solved inaccurate")
        assert res.from_fallback
        np.testing.assert_allclose(res.u, np.clip(plan[k + 1], -1.0, 1.0))
        assert res.consecutive_failures == k + 1
    assert [res.handover for res in results] == [False, False, True, True]
    # and a successful solve clears it
    ctrl.retune(max_iter=4000, time_limit_s=1.0)
    back = ctrl.solve(x, plan[4], r)
    assert not back.from_fallback and not back.handover and back.consecutive_failures == 0


def test_failure_without_a_plan_falls_back_to_the_terminal_lqr_law(hover):
    # Given a fresh controller that cannot solve
    ctrl = AdaptiveMPC(hover, max_iter=1, time_limit_s=1e-7, max_failures=1)
    x = np.zeros(NX)
    x[S.u] = 1.0
    res = ctrl.solve(x, np.zeros(NU), np.zeros(4))
    # Then it still commands the (clipped) LQR move, and asks for handover at once
    assert isinstance(res, MPCResult)
    assert res.from_fallback and res.handover
    np.testing.assert_allclose(res.u, np.clip(ctrl.lqr_move(x, np.zeros(NU)), -1, 1))
    assert np.abs(res.u).max() > 0


@pytest.mark.parametrize(("du", "hp"), [(0.05, 25), (0.02, 50)])
def test_input_rate_bounds_are_respected(hover, du, hp):
    # Given a rate bound per step (0.05: full range in 0.4 s; 0.02: in 1 s, which needs a
    # 1 s horizon: at Hp = 25 the LQR tail of the terminal cost ignores the rate bound and the
    # loop diverges)
    ctrl = AdaptiveMPC(hover, du_max=du, hp=hp, time_limit_s=1.0)
    # When a 10 ft/s step is flown
    ys, us, results = fly(ctrl, ZohPlant(hover), np.zeros(NX), STEPS["u 10 ft/s"], 500)
    # Then no move exceeds the bound (from rest too) and it still gets there
    moves = np.abs(np.diff(np.vstack([np.zeros(NU), us]), axis=0))
    err = abs(ys[-1, 0] - 10.0)
    print(f"rate-bounded {du} Hp={hp}: max move {moves.max():.4f}, final |e| {err:.1e}")
    assert moves.max() <= du + 1e-9
    assert np.all(np.abs(us) <= 1.0)
    assert abs(ys[-1, 0] - 10.0) < 0.05


def test_retune_in_flight(hover):
    # Given a controller in flight
    ctrl = AdaptiveMPC(hover, time_limit_s=1.0)
    plant = ZohPlant(hover)
    r = np.array([0.0, 5.0, 0.0, 0.0])
    ys, _, _ = fly(ctrl, plant, np.zeros(NX), r, 50)
    prob = ctrl.solver
    # When weights change, they are pushed into the same problem
    ctrl.retune(q_weights=(2.0, 2.0, 2.0, 40.0), r_weights=(10.0, 10.0, 10.0, 10.0))
    assert ctrl.solver is prob
    assert ctrl.model.dare_residual() < 1e-9
    # and a horizon change sets a new problem up; either way it keeps tracking
    ctrl.retune(hp=15, hu=5, du_max=0.05)
    assert ctrl.solver is not prob and (ctrl.hp, ctrl.hu) == (15, 5)
    x = np.zeros(NX)
    ys, us, results = fly(ctrl, plant, x, r, 300)
    assert np.abs(ys[-1] - r).max() < 1e-2
    assert not any(res.from_fallback for res in results[1:])


def test_rejects_bad_configuration(hover):
    with pytest.raises(ValueError):
        AdaptiveMPC(hover, hp=10, hu=11)
    with pytest.raises(ValueError):
        AdaptiveMPC(hover, r_weights=(1.0, 0.0, 1.0, 1.0))
    with pytest.raises(ValueError):
        AdaptiveMPC(hover, riccati="newton")
