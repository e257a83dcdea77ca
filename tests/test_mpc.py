"""AdaptiveMPC: tracking, Riccati terminal cost, in-place model updates, faults, bounded effort.

Closed loops run on the exact-ZOH discretisation of the linear model (the tiny simulator below,
independent of the controller's own discretisation), with the real OSQP.
"""

from __future__ import annotations

import numpy as np
import osqp
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from autopilot import condense, first_move, mpc, riccati
from autopilot.lib.model import NU, NX, S, load, system_matrices
from autopilot.mpc import DEFAULT_Q, AdaptiveMPC, MPCResult, dare_doubling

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
    assert md.dare_residual() < riccati.MAX_RESIDUAL
    np.testing.assert_allclose(md.Pf, md.Pf.T, atol=1e-9)
    assert np.linalg.eigvalsh(md.Pf).min() > 0
    # and the doubling solver gives SciPy's answer, the warm Newton path within its tolerance
    fast = AdaptiveMPC(hover.replace(**fault), riccati="doubling").model.Pf
    want = AdaptiveMPC(hover.replace(**fault), riccati="scipy").model.Pf
    np.testing.assert_allclose(fast, want, rtol=1e-7, atol=1e-9 * np.abs(want).max())
    assert np.abs(md.Pf - want).max() <= NEWTON_REL_ERR * np.abs(want).max()


@pytest.mark.parametrize("fault", [{}, {"Xu": 3.0}, {"Ac": 5.0}, {"Zcol": -22.9, "Ncol": 1.5},
                                   {"Xu": -0.0305}])
def test_the_model_updates_zoh_is_scipys_discretisation(hover, fault):
    # the controller's Ad, Bd (the estimator's exponential, in buffers) against discretise's
    # (scipy's expm), on the first model and after an update
    ctrl = AdaptiveMPC(hover)
    for p in (hover, hover.replace(**fault)):
        ctrl.update_model(p)
        Ad, Bd = mpc.discretise(*system_matrices(p), ctrl.dt)
        for got, want in ((ctrl.model.Ad, Ad), (ctrl.model.Bd, Bd)):
            assert np.max(np.abs(got - want)) < 1e-9 * np.max(np.abs(want)), fault


def test_dare_doubling_matches_scipy_on_a_random_stabilisable_system():
    rng = np.random.default_rng(7)
    A = rng.normal(size=(6, 6)) * 0.5
    B = rng.normal(size=(6, 2))
    Q, R = np.eye(6), np.eye(2)
    np.testing.assert_allclose(dare_doubling(A, B, Q, R), sla.solve_discrete_are(A, B, Q, R),
                               rtol=1e-8)


def augmented_dare(params, ctrl):
    """The augmented DARE data (Aa, Ba, Qa, R) of a model, as the controller builds it."""
    A, B = system_matrices(params)
    Ad, Bd = mpc.discretise(A, B, ctrl.dt)
    Aa, Ba = mpc._augmented(Ad, Bd)
    return Aa, Ba, mpc._augmented_q(ctrl.Qx), ctrl.R


# Faults from the nominal model, and the small steps the adaptation makes (about ADAPT_FLOOR)
RICCATI_CASES = [
    {"Xu": 0.3}, {"Xu": 1.0}, {"Xu": 3.0}, {"Ac": 5.0}, {"Zcol": -22.9}, {"Ncol": 1.5},
    {"Zcol": -22.9, "Ncol": 1.5}, {"Xu": 3.0, "Ac": 5.0, "Zcol": -22.9, "Ncol": 1.5},
    {"Xu": -0.0305}, {"Zcol": -46.8}, {"Ncol": 3.06}, {"Ac": 0.664}, {"Alon": 0.102},
]


#: The warm Newton path's stated accuracy against SciPy's DARE (max-norm, relative to |P|): it
#: stops once a step moves P by at most riccati.NEWTON_TOL, leaving about that squared (1e-10 to
#: 1.1e-4 measured on these cases and the adaptation's steps from faulted models)
NEWTON_REL_ERR = 2e-4


@pytest.mark.parametrize("change", RICCATI_CASES)
def test_fast_riccati_matches_scipy_on_perturbed_and_faulted_models(hover, change):
    # Given the nominal model's terminal cost and a changed model (a fault, or a small step)
    ctrl = AdaptiveMPC(hover)
    P0 = ctrl.model.Pf
    data = augmented_dare(hover.replace(**change), ctrl)
    want = sla.solve_discrete_are(*data)
    # When its DARE is solved by the fast path, warm-started from the old solution
    got, how = mpc.solve_dare(*data, P0=P0)
    newton = mpc.dare_newton(*data, P0)
    # Then it equals SciPy's within the stated tolerance (whichever fast solver answered)
    err = np.abs(got - want).max() / np.abs(want).max()
    print(f"{change}: {how}, relative error {err:.1e}, Newton "
          f"{'diverged' if newton is None else 'converged'}")
    assert how in ("newton", "doubling")
    assert err < NEWTON_REL_ERR
    # and Newton itself, where the old gain stabilises the new model, converged to it: run to a
    # tight tolerance to SciPy's to 1e-8, and at the default its answer is the cost of a
    # stabilising gain, so it bounds the optimal cost from above (P - P* >= 0)
    if newton is not None:
        tight = mpc.dare_newton(*data, P0, tol=1e-7)
        assert np.linalg.norm(tight - want) / np.linalg.norm(want) < 1e-8
        assert np.linalg.eigvalsh(newton - want).min() >= -1e-9 * np.abs(want).max()
    # and only the Ac = 5 jumps needed more than Newton from the old solution
    assert (how == "newton") == (change.get("Ac") != 5.0)


# The adaptation's steps (about ADAPT_FLOOR, and the Ac steps fault case 1 makes) from faulted
# models: the warm path within its tolerance of SciPy's
@pytest.mark.parametrize("base", [{}, {"Xu": 3.0}, {"Zcol": -45.8 * 0.05, "Ncol": 0.15}])
def test_warm_newton_is_within_its_tolerance_on_adaptation_steps(hover, base):
    ctrl = AdaptiveMPC(hover)
    b = hover.replace(**base)
    P0 = sla.solve_discrete_are(*augmented_dare(b, ctrl))
    for step in ({"Ac": 0.036}, {"Ac": 0.1}, {"Xu": 0.02}, {"Xu": 0.2}, {"Zcol": 1.0},
                 {"Ncol": 0.06}, {"Alon": 0.002}, {"Alon": 0.01}, {"Xu": 0.5, "Ac": 0.1}):
        data = augmented_dare(b.replace(**{k: getattr(b, k) + v for k, v in step.items()}),
                              ctrl)
        want = sla.solve_discrete_are(*data)
        got, how = mpc.solve_dare(*data, P0=P0)
        assert how == "newton", step
        assert np.abs(got - want).max() <= NEWTON_REL_ERR * np.abs(want).max(), step


def test_riccati_falls_back_when_the_fast_solvers_fail(hover, monkeypatch):
    # Given a jump (nominal -> Ac = 5) that the nominal gain does not stabilise
    ctrl = AdaptiveMPC(hover)
    data = augmented_dare(hover.replace(Ac=5.0), ctrl)
    want = sla.solve_discrete_are(*data)
    assert mpc.dare_newton(*data, ctrl.model.Pf) is None  # the Stein sum diverges
    # When it is solved: the doubling answers
    P, how = mpc.solve_dare(*data, P0=ctrl.model.Pf)
    assert how == "doubling"
    np.testing.assert_allclose(P, want, rtol=1e-7, atol=1e-9 * np.abs(want).max())
    # and when the doubling fails too (patched not to converge), SciPy's QZ does
    monkeypatch.setattr(riccati, "dare_doubling", lambda *a, **k: None)
    P, how = mpc.solve_dare(*data, P0=ctrl.model.Pf)
    assert how == "scipy"
    np.testing.assert_allclose(P, want, rtol=1e-10, atol=1e-12 * np.abs(want).max())
    # and so does the controller: the faulted model's terminal cost comes from SciPy
    assert ctrl.update_model(hover.replace(Ac=5.0))
    assert ctrl.model.riccati == "scipy" and ctrl.model.dare_residual() < 1e-9
    # and a fast answer with a large residual is not accepted: the doubling's is checked, and
    # Newton iterates on until its own residual is below the bound (here: never)
    monkeypatch.setattr(riccati, "dare_doubling", lambda *a, **k: want * 1.01)
    P, how = mpc.solve_dare(*data, P0=None)
    assert how == "scipy"
    assert riccati.dare_newton(*data, want, max_residual=0.0) is None


def test_model_updates_in_flight_use_the_warm_newton_path(hover):
    # Given a controller adapting in small steps (as the core's gate makes them)
    ctrl = AdaptiveMPC(hover)
    used = []
    for k in range(1, 8):
        ctrl.update_model(hover.replace(Xu=hover.Xu + 0.02 * k, Zcol=hover.Zcol * (1 - 0.02 * k)))
        used.append(ctrl.model.riccati)
        # Then every terminal cost solves its DARE
        assert ctrl.model.dare_residual() < riccati.MAX_RESIDUAL
    assert used == ["newton"] * 7


def sparse_reference_qp(ctrl, x, u_prev, r):
    """The QP with the states kept (the formulation before condensing), built densely from the
    controller's model data: z = [x_0..x_N, u_0..u_{N-1}], one input per step, the move blocks as
    equalities (the move into block b weighted by 2 / (L_{b-1} + L_b)). Solved by OSQP to 1e-10
    with polishing; returns the inputs (N, 4)."""
    md, N, hw = ctrl.model, ctrl.hp, ctrl.hw
    x_ss, u_ss = md.target(ctrl.d_hat, r)
    nz = NX * (N + 1) + NU * N

    def xs(k):
        return slice(NX * k, NX * (k + 1))

    def us(j):
        return slice(NX * (N + 1) + NU * j, NX * (N + 1) + NU * (j + 1))

    P, q = np.zeros((nz, nz)), np.zeros(nz)
    for k in range(hw, N):
        P[xs(k), xs(k)] += ctrl.Qx
        q[xs(k)] -= ctrl.Qx @ x_ss
    idx = np.r_[np.arange(nz)[xs(N)], np.arange(nz)[us(N - 1)]]
    P[np.ix_(idx, idx)] += md.Pf
    q[idx] -= md.Pf @ np.r_[x_ss, u_ss]
    # the move cost at each block start, its weight scaled by 2 / (L_{b-1} + L_b) (L_{-1} = 1);
    # inside a block the move is zero (the equality rows below), so its weight does not matter
    L = (1,) + ctrl.blocks
    c = {int(s0): 2.0 / (L[b] + L[b + 1])
         for b, s0 in enumerate(np.cumsum((0,) + ctrl.blocks[:-1]))}
    for j in range(N):
        Rj = ctrl.R * c.get(j, 1.0)
        P[us(j), us(j)] += Rj
        if j:
            P[us(j - 1), us(j - 1)] += Rj
            P[us(j), us(j - 1)] -= Rj
            P[us(j - 1), us(j)] -= Rj
    q[us(0)] -= c[0] * ctrl.R @ u_prev
    rows, lo, hi = [], [], []

    def row(block, l_, u_):
        rows.append(block)
        lo.append(l_)
        hi.append(u_)

    e0 = np.zeros((NX, nz))
    e0[:, xs(0)] = np.eye(NX)
    row(e0, x, x)
    for k in range(N):
        e = np.zeros((NX, nz))
        e[:, xs(k + 1)], e[:, xs(k)], e[:, us(k)] = np.eye(NX), -md.Ad, -md.Bd
        row(e, ctrl.d_hat, ctrl.d_hat)
    starts = set(np.cumsum((0,) + ctrl.blocks[:-1]).tolist())
    du = np.full(NU, np.inf) if ctrl.du_max is None else ctrl.du_max
    for j in range(N):
        e = np.zeros((NU, nz))
        e[:, us(j)] = np.eye(NU)
        row(e.copy(), -np.ones(NU), np.ones(NU))
        if j:
            e[:, us(j - 1)] = -np.eye(NU)
        if j in starts:
            row(e, -du + (u_prev if j == 0 else 0.0), du + (u_prev if j == 0 else 0.0))
        else:  # inside a block: the input is held
            row(e, np.zeros(NU), np.zeros(NU))
    A = np.vstack(rows)
    lo, hi = np.concatenate(lo), np.concatenate(hi)
    Pu = np.triu(P) + np.triu(P, 1).T
    prob = osqp.OSQP()
    prob.setup(sp.csc_matrix(np.triu(P)), q, sp.csc_matrix(A), lo, hi, eps_abs=1e-7,
               eps_rel=1e-7, max_iter=50000, verbose=False)
    res = prob.solve(raise_error=False)
    assert res.info.status in ("solved", "solved inaccurate")
    # from the active set of that solution, active-set steps on the exact KKT system until it
    # is feasible and every multiplier has the sign of its bound
    eq = lo == hi
    side = np.where(res.y < 0, -1, 1) * (eq | (np.abs(res.y) > 1e-6))  # -1 lower, +1 upper
    for _ in range(50):
        act = side != 0
        b_act = np.where(side < 0, lo, hi)[act]
        Aa = A[act]
        kkt = np.block([[Pu, Aa.T], [Aa, np.zeros((Aa.shape[0], Aa.shape[0]))]])
        sol = np.linalg.lstsq(kkt, np.r_[-q, b_act], rcond=None)[0]
        z, lam = sol[:nz], np.zeros(A.shape[0])
        lam[act] = sol[nz:]
        Az = A @ z
        wrong = ~eq & (side * lam < -1e-9)
        low, high = Az < lo - 1e-9, Az > hi + 1e-9
        if not (wrong.any() or low.any() or high.any()):
            break
        side[wrong] = 0
        side[low], side[high] = -1, 1
    else:
        raise AssertionError("reference active set did not settle")
    return z[NX * (N + 1):].reshape(N, NU)


def dense_condensation(ctrl):
    """H and F of the controller's QP from the prediction matrices written out (the textbook
    condensation): x_k = Phi_k x + Psi_k d + S_k v, summed term by term."""
    md, N, hw, nv = ctrl.model, ctrl.hp, ctrl.hw, ctrl.n_z
    Ad, Bd, Tinv = md.Ad, md.Bd, md.target_map
    step_block = np.repeat(np.arange(ctrl.hu), ctrl.blocks)
    # x_k = G_k w + S_k v, w = [x; d; r; u_prev]; the target [x_ss; u_ss] = Tinv [d; r]
    nw = 2 * NX + 4 + NU
    G, S = np.zeros((NX, nw)), np.zeros((NX, nv))
    G[:, :NX] = np.eye(NX)
    tgt = np.zeros((NX + NU, nw))
    tgt[:, NX:2 * NX + 4] = Tinv
    H, F = np.zeros((nv, nv)), np.zeros((nv, nw))
    for k in range(N + 1):
        if hw <= k < N:
            ex = G - tgt[:NX]  # x_k - x_ss = ex w + S v
            H += S.T @ ctrl.Qx @ S
            F += S.T @ ctrl.Qx @ ex
        if k == N:
            E_last = np.zeros((NU, nv))
            E_last[:, ctrl.u_slice(ctrl.hu - 1)] = np.eye(NU)
            St = np.vstack([S, E_last])
            et = np.vstack([G - tgt[:NX], -tgt[NX:]])
            H += St.T @ md.Pf @ St
            F += St.T @ md.Pf @ et
            break
        Gn = Ad @ G
        Gn[:, NX:2 * NX] += np.eye(NX)  # + d
        S = Ad @ S
        S[:, ctrl.u_slice(step_block[k])] += Bd
        G = Gn
    return H + ctrl._H_moves, F + ctrl._F_moves


@pytest.mark.parametrize("fault", [{}, {"Xu": 3.0}, {"Zcol": -22.9, "Ncol": 1.5}])
@pytest.mark.parametrize("shape", [dict(), dict(hp=1), dict(hp=9, hw=3), dict(hp=10, hu=4),
                                   dict(hp=10, blocks=(2, 1, 3)), dict(hp=25, blocks="auto"),
                                   dict(hp=40), dict(hp=30, hw=2, blocks=(1,) * 14 + (16,))])
def test_condensation_by_recursion_equals_the_prediction_matrices_written_out(hover, fault,
                                                                             shape):
    # Given a controller of some horizon and blocking on a possibly faulted model (few blocks
    # condensed by the gather, many by the backward recursion and E^T H E)
    ctrl = AdaptiveMPC(hover.replace(**fault), **shape)
    # When its condensed Hessian and linear map are compared with the sums of the prediction
    # matrices written out
    H, F = dense_condensation(ctrl)
    # Then they agree to round-off
    scale = max(np.abs(H).max(), np.abs(F).max())
    assert np.abs(ctrl.model.H - H).max() < 1e-12 * scale
    assert np.abs(ctrl.model.F - F).max() < 1e-12 * scale
    # and so do the two ways of condensing, wherever the controller uses one
    md = ctrl.model
    Hr, Fr = condense.condense(md.Ad, md.Bd, md.Pf, md.target_map, ctrl.Qx, ctrl.hp, ctrl.hw)
    if ctrl.hu < ctrl.hp:
        Hr, Fr = condense.block_sum(Hr, Fr, condense.block_expansion(ctrl.blocks))
    Hg, Fg = condense.GatherCondensation(ctrl.hp, ctrl.hw, ctrl.blocks, ctrl.Qx)(
        md.Ad, md.Bd, md.Pf, md.target_map)
    assert np.abs(Hr - Hg).max() < 1e-12 * scale and np.abs(Fr - Fg).max() < 1e-12 * scale


TIGHT = dict(eps_abs=1e-10, eps_rel=1e-10, max_iter=200000, time_limit_s=10.0,
             disturbance_gain=0.0)


@pytest.mark.parametrize("fault", [{}, {"Xu": 3.0}, {"Ac": 5.0}, {"Zcol": -22.9, "Ncol": 1.5}])
@pytest.mark.parametrize("shape", [dict(hp=8), dict(hp=8, hu=5), dict(hp=9, hw=3, du_max=0.1),
                                   dict(hp=10, blocks=(2, 1, 3)), dict(hp=25, blocks="auto")])
def test_condensed_qp_solution_equals_the_sparse_formulations(hover, fault, shape):
    # Given a controller (move blocked, or every step free) on a possibly faulted model, a
    # disturbance estimate and random states, inputs and setpoints, some pushing the inputs
    # onto their bounds
    rng = np.random.default_rng(11)
    ctrl = AdaptiveMPC(hover.replace(**fault), **shape, **TIGHT)
    worst, active = 0.0, 0
    for _ in range(3):
        ctrl.d_hat = rng.normal(size=NX) * 0.02
        x = rng.normal(size=NX) * 0.3
        u_prev = rng.uniform(-0.5, 0.5, NU)
        r = rng.normal(size=4) * np.array([4.0, 4.0, 2.0, 0.2])
        res = ctrl.solve(x, u_prev, r)
        assert res.status == "solved"
        # When the same data is solved in the formulation with the states kept
        want = sparse_reference_qp(ctrl, x, u_prev, r)
        # Then every planned input agrees (to the solvers' tolerance)
        worst = max(worst, float(np.abs(ctrl._plan - want).max()))
        active += int(np.sum(np.abs(want) > 1 - 1e-6))
    print(f"{fault} {shape}: max |du| {worst:.1e}, active bounds {active}")
    assert worst < 1e-6


def test_unblocked_unconstrained_mpc_is_the_terminal_lqr(hover):
    # Given every step free (Hu = Hp) and a small deviation, no bound active
    ctrl = AdaptiveMPC(hover.replace(Xu=1.0), **TIGHT)
    x = np.zeros(NX)
    x[S.u], x[S.v] = 0.2, -0.1
    u_prev = np.array([0.01, -0.02, 0.0, 0.01])
    res = ctrl.solve(x, u_prev, np.array([0.5, 0.0, 0.0, 0.0]))
    # Then the first move is the Riccati tail's LQR move (up to the eps_u on u_prev it adds)
    lqr = ctrl.lqr_move(x, u_prev)
    print(f"MPC {res.u}, LQR {lqr}")
    assert np.abs(res.u).max() < 0.5
    np.testing.assert_allclose(res.u, lqr, atol=1e-5)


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


def test_auto_blocks_cover_every_horizon_and_follow_a_retune(hover):
    # Given the automatic move blocking
    assert mpc.auto_blocks(25) == (1, 1, 1, 2, 2, 3, 4, 11)
    for hp in range(1, 201):
        b = mpc.auto_blocks(hp)
        # Then every horizon is covered by positive blocks, the head's first
        assert sum(b) == hp and min(b) >= 1
        assert b[:-1] == mpc.AUTO_BLOCK_HEAD[:len(b) - 1]
    ctrl = AdaptiveMPC(hover, blocks="auto")
    assert (ctrl.blocks, ctrl.n_z) == (mpc.auto_blocks(25), 32)
    # and a horizon retune (MPC_HP) re-blocks the new horizon, down to the parameter's minimum
    for hp in (10, 5, 60):
        ctrl.retune(hp=hp)
        assert ctrl.blocks == mpc.auto_blocks(hp)
    with pytest.raises(ValueError):
        AdaptiveMPC(hover, blocks="geometric")
    with pytest.raises(ValueError):
        AdaptiveMPC(hover, blocks="auto", hu=5)


@pytest.mark.parametrize("fault", [{}, {"Xu": 3.0}])
@pytest.mark.parametrize("name", ["v 5 ft/s", "w -3 ft/s", "r 0.3 rad/s"])
def test_auto_blocked_closed_loop_follows_the_unblocked_one(hover, fault, name):
    # Given the same model as plant and belief, every step free or auto-blocked
    p = hover.replace(**fault)
    r = STEPS[name]
    full = AdaptiveMPC(p, time_limit_s=1.0)
    blocked = AdaptiveMPC(p, time_limit_s=1.0, blocks="auto")
    # When a step setpoint is flown for 6 s by each
    y_full, _, _ = fly(full, ZohPlant(p), np.zeros(NX), r, 300)
    y_blk, u_blk, res = fly(blocked, ZohPlant(p), np.zeros(NX), r, 300)
    # Then the blocked loop's outputs stay within 5 % of the step of the unblocked loop's (the
    # held tail plans the transient a little differently: 2.4 % measured on the v step), and it
    # settles on the setpoint as well, every solve accepted
    assert np.abs(y_blk - y_full).max() <= 0.05 * np.abs(r).max()
    assert np.abs(y_blk[-1] - r).max() < 1e-3
    assert np.abs(u_blk).max() <= 1.0 + 1e-9
    assert not any(x.from_fallback for x in res)


def test_rejects_bad_configuration(hover):
    with pytest.raises(ValueError):
        AdaptiveMPC(hover, hp=10, hu=11)
    with pytest.raises(ValueError):
        AdaptiveMPC(hover, r_weights=(1.0, 0.0, 1.0, 1.0))
    with pytest.raises(ValueError):
        AdaptiveMPC(hover, riccati="qz")
    with pytest.raises(ValueError):
        AdaptiveMPC(hover, hp=10, blocks=(4, 4, 4))  # longer than the horizon
    with pytest.raises(ValueError):
        AdaptiveMPC(hover, hp=10, blocks=(2, 0, 3))
    ctrl = AdaptiveMPC(hover)
    with pytest.raises(ValueError):
        ctrl.retune(hp=5, blocks=(3, 3))
    with pytest.raises(ValueError):
        ctrl.retune(q_weights=(2.0, 2.0, 2.0, 2.0), du_max=-1.0)
    assert (ctrl.hp, ctrl.blocks) == (25, (1,) * 25)  # nothing changed
    np.testing.assert_array_equal(ctrl.q_weights, DEFAULT_Q)


# -- the first move's gate (AdaptiveMPC.first_move_change, CoreConfig.adapt_move_tol) ---------

def _first_move(ctrl, md):
    return ctrl.first_move_gain(md) @ ctrl._w


@pytest.mark.parametrize("blocks", [None, "auto"])
@pytest.mark.parametrize("base", [{}, {"Xu": 3.0}])
def test_first_move_change_predicts_the_rebuilt_models_first_move(hover, base, blocks):
    # Given a controller flying a setpoint on a (faulted) model, so that its data w is not zero
    p = hover.replace(**base)
    ctrl = AdaptiveMPC(p, blocks=blocks, time_limit_s=1.0)
    fly(ctrl, ZohPlant(p), np.zeros(NX), np.array([3.0, 1.0, -0.5, 0.1]), 20)
    names = ("Xu", "Zcol", "Ncol", "Ac", "Alon")
    theta = np.array([getattr(p, n) for n in names])
    u0 = _first_move(ctrl, ctrl.model)
    # When the change of the unconstrained first move is predicted for the adaptation's steps
    for step in ([0.02, 0, 0, 0, 0], [0, 1.0, 0, 0, 0], [0, 0, 0.06, 0, 0],
                 [0, 0, 0, 0.036, 0], [0, 0, 0, 0, 0.002], [0.02, 1.0, 0.06, 0.036, 0.002]):
        new = theta + np.array(step)
        pred = ctrl.first_move_change(new, names)
        # Then it is within 10 % of the change a model rebuilt from new would make
        actual = np.abs(_first_move(ctrl, ctrl._build(p.with_theta(names, new), None)) - u0).max()
        print(f"{step}: predicted {pred:.2e}, actual {actual:.2e}")
        assert abs(pred - actual) <= 0.1 * actual + 1e-7
    # and the sensitivities were taken once, at the model in use
    assert ctrl.sensitivity_builds == 1
    # and a step beyond their radius is not predicted (inf: the model must be rebuilt)
    far = theta * (1 + 2 * first_move.SENS_RADIUS) + 0.1
    assert ctrl.first_move_change(far, names) == np.inf


def test_first_move_sensitivities_follow_the_model(hover):
    # Given the sensitivities taken at the nominal model, the controller flying a setpoint
    ctrl = AdaptiveMPC(hover, blocks="auto")
    fly(ctrl, ZohPlant(hover), np.zeros(NX), np.array([3.0, 1.0, -0.5, 0.1]), 20)
    names = mpc.ESTIMABLE
    ctrl.first_move_change(hover.theta(), names)
    assert ctrl.sensitivity_builds == 1
    # When the model wanders as an estimate does (Ac and Alon up to 40 % off, Xu drifting),
    # each rebuilt model correcting them by its actual gain (no new differences taken)
    rng = np.random.default_rng(3)
    th = hover.theta()
    for k in range(30):
        th = th + np.array([0.01, 0.3, 0.02, 0.03, 0.002]) * rng.standard_normal(5)
        th = np.clip(th, hover.theta() - [0.2, 5, 0.3, 0.25, 0.04],
                     hover.theta() + [0.2, 5, 0.3, 0.25, 0.04])
        ctrl.update_theta(th)
        step = np.array([0.02, 1.0, 0.06, 0.036, 0.002]) * rng.choice([-1, 1], 5)
        pred = ctrl.first_move_change(th + step, names)
        # Then each prediction is within 15 % of what rebuilding would change
        u0 = _first_move(ctrl, ctrl.model)
        new = ctrl._build(ctrl.params.with_theta(names, th + step), None)
        actual = np.abs(_first_move(ctrl, new) - u0).max()
        assert abs(pred - actual) <= 0.15 * actual + 1e-7, (k, pred, actual)
    assert ctrl.sensitivity_builds == 1
    # and once the model has moved beyond SENS_REFRESH of a parameter's size (Xu 3.0), they are
    # taken again, at the new model; and after a retune (a new QP) as well
    far = hover.replace(Xu=3.0)
    ctrl.update_model(far)
    ctrl.first_move_change(far.theta(), names)
    assert ctrl.sensitivity_builds == 2
    ctrl.retune(r_weights=(30.0, 30.0, 30.0, 30.0))
    ctrl.first_move_change(far.theta(), names)
    assert ctrl.sensitivity_builds == 3


def test_a_kept_terminal_cost_stays_close_and_stabilising_within_its_radius(hover):
    # Given a controller that keeps its terminal cost while the model stays within 10 % of each
    # parameter's size of the one whose DARE it solves
    ctrl = AdaptiveMPC(hover, blocks="auto", terminal_radius=0.1)
    r = 0.1
    size = {"Xu": 1.0 / (ctrl.hp * ctrl.dt), "Zcol": abs(hover.Zcol), "Ncol": abs(hover.Ncol),
            "Ac": abs(hover.Ac), "Alon": abs(hover.Alon)}
    for name in mpc.ESTIMABLE:
        # When one parameter moves to just inside the radius, the terminal cost is kept
        p = hover.replace(**{name: getattr(hover, name) + 0.95 * r * size[name]})
        assert ctrl.update_model(p)
        assert ctrl.model.riccati == "kept", name
        Aa, Ba, Qa, R = augmented_dare(p, ctrl)
        want = sla.solve_discrete_are(Aa, Ba, Qa, R)
        # Then it is within 10 % of the new model's DARE solution, and its LQR gain still
        # stabilises the new model
        err = np.abs(ctrl.model.Pf - want).max() / np.abs(want).max()
        rho = np.abs(np.linalg.eigvals(Aa - Ba @ ctrl.model.K)).max()
        print(f"{name}: kept Pf {err:.1e} off, closed loop spectral radius {rho:.4f}")
        assert err < 0.1 and rho < 1.0
        ctrl.update_model(hover)  # back (from the cache)
    # and a move beyond the radius solves the DARE again (warm)
    assert ctrl.update_model(hover.replace(Ac=hover.Ac * 1.2))
    assert ctrl.model.riccati == "newton" and ctrl.model.dare_residual() < riccati.MAX_RESIDUAL
    with pytest.raises(ValueError):
        AdaptiveMPC(hover, terminal_radius=-0.1)


# -- the disturbance estimate's gain (CoreConfig.disturbance_gain_xy, MPC_DIST_GAIN_XY) -------

def _noisy_loop(ctrl, plant, setpoint, n, rng, sigma=0.035, rho=0.92):
    """Closed loop whose controller sees the state with a filtered estimate's velocity error
    (AR(1) on u, v, w: std ``sigma`` ft/s, lag-one correlation ``rho``, as the joint filter's
    in the nominal climb). Returns the true outputs (n, 4) and the inputs (n, 4)."""
    x, u = np.zeros(NX), np.zeros(NU)
    e = np.zeros(3)
    ys, us = [], []
    for _ in range(n):
        e = rho * e + sigma * np.sqrt(1.0 - rho ** 2) * rng.standard_normal(3)
        seen = x.copy()
        seen[[S.u, S.v, S.w]] += e
        u = ctrl.solve(seen, u, setpoint).u
        x = plant.step(x, u)
        ys.append(x[Y_IDX])
        us.append(u)
    return np.array(ys), np.array(us)


@pytest.mark.parametrize("low", ["every row", "horizontal rows"])
def test_a_lower_disturbance_gain_passes_less_velocity_noise_into_the_commands(hover, low):
    # Given the same noisy state estimate (seeded) and a v setpoint on the hover model
    r = np.array([0.0, 3.0, 0.0, 0.0])
    gains = {"every row": 0.05, "horizontal rows": mpc.disturbance_gains(0.05)}
    steps = {}
    for name, gain in (("default", mpc.DEFAULT_DISTURBANCE_GAIN), ("low", gains[low])):
        ctrl = AdaptiveMPC(hover, blocks="auto", disturbance_gain=gain)
        _, us = _noisy_loop(ctrl, ZohPlant(hover), r, 400, np.random.default_rng(7))
        steps[name] = np.sqrt(np.mean(np.diff(us[100:], axis=0) ** 2, axis=0))
    # Then the cyclics' cycle-to-cycle change is less than half at the lower gain: the one-step
    # prediction error of a noisy velocity is its step-to-step change, passed at the gain
    assert np.all(steps["low"][:2] < 0.5 * steps["default"][:2]), steps
    assert np.all(steps["low"] < 0.8 * steps["default"]), steps  # the others no more either
    assert steps["default"][:2].min() > 0.01  # (at the default the noise moves them that much)


def test_disturbance_gains_lower_only_the_horizontal_velocities_rows():
    g = mpc.disturbance_gains(0.05)
    assert isinstance(g, np.ndarray) and g.shape == (NX,)
    assert g[S.u] == g[S.v] == 0.05
    assert np.all(np.delete(g, [S.u, S.v]) == mpc.DEFAULT_DISTURBANCE_GAIN)
    # the default on every row is the plain number the controller always had
    assert mpc.disturbance_gains(mpc.DEFAULT_DISTURBANCE_GAIN) == mpc.DEFAULT_DISTURBANCE_GAIN
    with pytest.raises(ValueError, match="disturbance_gain"):
        mpc.disturbance_gains(-0.5)


@pytest.mark.parametrize("gain", [0.2, 0.05, "xy 0.05"])
def test_offset_free_at_any_disturbance_gain_on_a_wrong_model(hover, gain):
    # Given a controller on the nominal model flying a plant whose Xu and Zcol are off
    g = mpc.disturbance_gains(0.05) if gain == "xy 0.05" else gain
    ctrl = AdaptiveMPC(hover, blocks="auto", disturbance_gain=g)
    plant = ZohPlant(hover.replace(Xu=hover.Xu - 0.5, Zcol=0.8 * hover.Zcol))
    r = np.array([4.0, 0.0, -1.0, 0.0])
    ys, _, _ = fly(ctrl, plant, np.zeros(NX), r, 1500)
    # Then it still settles on the setpoint: a lower gain is slower, not biased
    assert np.abs(ys[-1] - r).max() < 1e-2, ys[-1]


def test_disturbance_gain_retunes_in_flight_and_bad_values_change_nothing(hover):
    ctrl = AdaptiveMPC(hover, blocks="auto")
    assert ctrl.disturbance_gain == mpc.DEFAULT_DISTURBANCE_GAIN
    plant = ZohPlant(hover.replace(Xu=hover.Xu - 0.5))
    fly(ctrl, plant, np.zeros(NX), np.array([3.0, 0.0, 0.0, 0.0]), 100)
    prob, d = ctrl.solver, ctrl.d_hat.copy()
    # When the gain changes in flight, the problem and the estimate so far are kept
    ctrl.retune(disturbance_gain=0.05)
    assert ctrl.disturbance_gain == 0.05 and ctrl.solver is prob
    np.testing.assert_array_equal(ctrl.d_hat, d)
    # and a bad gain is refused with a clear error, nothing changed (nor the weights with it)
    for bad in (-0.1, 1.5, float("nan"), "fast", (0.1, 0.1), np.full(NX, 2.0)):
        with pytest.raises(ValueError, match="disturbance_gain"):
            ctrl.retune(r_weights=(40.0,) * 4, disturbance_gain=bad)
        with pytest.raises(ValueError, match="disturbance_gain"):
            AdaptiveMPC(hover, disturbance_gain=bad)
    assert ctrl.disturbance_gain == 0.05
    np.testing.assert_array_equal(ctrl.r_weights, mpc.DEFAULT_R)
    # one gain per state row: the rows filter at their own gains
    g = np.linspace(0.0, 0.6, NX)
    ctrl.retune(disturbance_gain=g)
    d0, x_last = ctrl.d_hat.copy(), ctrl._x_last.copy()
    x, u = x_last + 0.01, np.full(NU, 0.02)
    ctrl.solve(x, u, np.zeros(4))
    innov = x - ctrl.model.Ad @ x_last - ctrl.model.Bd @ u
    np.testing.assert_allclose(ctrl.d_hat, d0 + g * (innov - d0), rtol=0, atol=1e-15)
