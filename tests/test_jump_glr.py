"""The parameter-jump likelihood ratio (autopilot.jump_glr) on a filter small enough to check by
hand: x' = theta u, theta a slow random walk, x measured; and on the joint EKF's collective."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.jump_glr import JumpGLR, directions_for

DT = 0.02
SIGMA = 0.05  # measurement noise of x
Q_THETA = 1e-6  # theta's random walk: far too slow to follow a jump unaided


def _fly(jump_at: float | None, jump: float, t_end: float, seed: int, threshold: float = 30.0,
         amp: float = 1.0, confirm_s: dict[str, float] | None = None,
         leads: list | None = None):
    """A Kalman filter on [x, theta] (x' = theta u, u a known sine of amplitude ``amp``) with
    the bank watching it; the truth's theta steps from 1 by ``jump`` at ``jump_at``. Returns
    the jumps found and the filter's theta (with each jump applied as the flight core applies
    it); ``leads`` gets (t, the bank's leading hypothesis) every step."""
    rng = np.random.default_rng(seed)
    bank = JumpGLR(2, np.array([0]), {"theta": np.array([0.0, 1.0])}, {"theta": 0.1},
                   threshold=threshold, window_s=3.0, spacing_s=0.25, confirm_s=confirm_s)
    x_true, th_true = 0.0, 1.0
    xh = np.array([0.0, 1.0])
    P = np.diag([0.01, 0.01])
    Q = np.diag([1e-4, Q_THETA])
    found = []
    t = 0.0
    while t < t_end - 1e-9:
        u = amp * np.sin(2 * np.pi * 0.5 * t)
        if jump_at is not None and t >= jump_at and not found and th_true == 1.0:
            th_true = 1.0 + jump
        x_true += th_true * u * DT + rng.normal(0.0, 1e-3)
        t += DT
        F = np.array([[0.0, u], [0.0, 0.0]])
        Phi = np.eye(2) + F * DT  # exact: F is nilpotent
        xh = Phi @ xh
        P = Phi @ P @ Phi.T + Q * DT
        z = x_true + rng.normal(0.0, SIGMA)
        y = np.array([z - xh[0]])
        S = P[:1, :1] + SIGMA ** 2
        K = P[:, :1] / S[0, 0]
        xh = xh + (K @ y)
        P = P - K @ P[:1, :]
        j = bank.update(t, F, DT, K, S, y)
        if leads is not None:
            leads.append((t, bank.leading))
        if j is not None:
            xh = xh + j.shift
            P = P + j.var * np.outer(j.direction, j.direction)
            found.append(j)
    return found, xh[1], th_true


@pytest.mark.parametrize("jump", [-0.95, -0.5, 2.0])
def test_a_jump_is_found_within_a_second_and_its_size_estimated(jump):
    found, theta, truth = _fly(10.0, jump, 20.0, seed=3)
    assert found, "no jump found"
    j = found[0]
    assert j.name == "theta" and 10.0 <= j.t_s <= 11.0, j
    assert 9.5 <= j.onset_s <= 10.0 + 1e-9, j.onset_s  # the onset tried nearest before it
    assert j.nu == pytest.approx(jump, rel=0.1), j.nu
    assert theta == pytest.approx(truth, rel=0.05)  # applied: the filter is there at once


def test_on_little_information_a_confirmed_jump_has_the_right_size():
    # Given a fifth of the excitation (an Xu fault at nearly zero airspeed), When the bank
    # reports at the first crossing of its threshold, Then the size is the one the noise
    # favoured (up to 40 % off); confirmed for 0.5 s it is within 10 %, 0.5 s later
    first, confirmed = [], []
    for seed in range(8):
        found, _, _ = _fly(10.0, 2.0, 16.0, seed=seed, amp=0.2)
        late, _, _ = _fly(10.0, 2.0, 16.0, seed=seed, amp=0.2, confirm_s={"theta": 0.5})
        assert found and late, seed
        first.append(found[0].nu)
        confirmed.append(late[0].nu)
        assert 0.5 - 1e-6 <= late[0].t_s - found[0].t_s <= 0.6  # (0.5 after its last start)
        assert late[0].since_s == pytest.approx(late[0].t_s - 0.5, abs=1e-6)
        assert late[0].since_s >= found[0].t_s - 1e-6
    assert max(abs(v - 2.0) for v in first) > 0.5, first
    assert max(abs(v - 2.0) for v in confirmed) < 0.2, confirmed


def test_no_jump_in_noise_alone():
    for seed in range(3):
        found, theta, _ = _fly(None, 0.0, 120.0, seed=seed)
        assert not found, found
        assert theta == pytest.approx(1.0, abs=0.05)


def test_below_its_floor_a_significant_change_is_no_jump():
    # a 5 % step is seen (lambda far above the threshold) but is below the 0.1 floor
    found, _, _ = _fly(10.0, 0.05, 20.0, seed=1)
    assert not found


def test_below_the_threshold_the_leading_hypothesis_and_its_lambda_are_known():
    # Given a jump the bank may not report (threshold out of reach), Then after the step its
    # hypothesis leads with a lambda far above noise's (what the flight core probes on), and
    # in noise alone the lead stays small
    leads: list = []
    found, _, _ = _fly(10.0, -0.5, 12.0, seed=3, threshold=1e9, leads=leads)
    assert not found
    before = [lead[1] for t, lead in leads if t < 10.0 and lead is not None]
    after = [lead for t, lead in leads if 11.0 <= t and lead is not None]
    assert max(before) < 15.0
    assert after and all(name == "theta" for name, _ in after)
    assert min(lam for _, lam in after) > 100.0


def test_bad_configuration_is_refused():
    g = {"theta": np.array([0.0, 1.0])}
    with pytest.raises(ValueError, match="no floor"):
        JumpGLR(2, np.array([0]), g, {})
    with pytest.raises(ValueError, match="threshold"):
        JumpGLR(2, np.array([0]), g, {"theta": 0.1}, threshold=0.0)
    with pytest.raises(ValueError, match="rows"):
        JumpGLR(3, np.array([0]), g, {"theta": 0.1})
    with pytest.raises(ValueError, match="confirm_s"):
        JumpGLR(2, np.array([0]), g, {"theta": 0.1}, confirm_s={"theta": -1.0})
    with pytest.raises(ValueError, match="confirm_s"):
        JumpGLR(2, np.array([0]), g, {"theta": 0.1}, confirm_s={"phi": 0.5})
    with pytest.raises(ValueError, match="air"):
        JumpGLR(2, np.array([0]), g, {"theta": 0.1}, air=([1], {"phi": 1.0}))
    with pytest.raises(ValueError, match="air"):
        JumpGLR(2, np.array([0]), g, {"theta": 0.1}, air=([1], {"theta": 0.0}))


def _wind_jacobian(theta: float, x: float, w: np.ndarray) -> np.ndarray:
    """F of x' = theta (x - w_1) on [x, theta, w (3,)]: the parameter acts on the airspeed."""
    F = np.zeros((5, 5))
    F[0, 0], F[0, 1], F[0, 2] = theta, x - w[0], -theta
    return F


def test_a_parameter_on_the_airspeed_is_tried_where_its_jump_puts_the_filter():
    # x' = theta (x - w_1): the filter's Jacobian is taken at its mean, and a held hypothesis's
    # signature propagates with F taken where its jump puts the filter, mean + nu e (nu its
    # size so far under its prior): the filter's wind that took up the jump must not flip the
    # airspeed's sign
    g = {"theta": np.array([0.0, 1.0, 0.0, 0.0, 0.0])}
    kw = dict(window_s=1.0, spacing_s=1.0)  # one slot, started at the first step
    sd = 2.0
    held = JumpGLR(5, np.array([0]), g, {"theta": 0.1}, air=([1], {"theta": sd}), **kw)
    ref = JumpGLR(5, np.array([0]), g, {"theta": 0.1}, **kw)
    plain = JumpGLR(5, np.array([0]), g, {"theta": 0.1}, **kw)
    dG = np.zeros((1, 1, 5))
    dG[0, 0, 0], dG[0, 0, 2] = 1.0, -1.0  # d(x - w_1)/d(x, w_1)
    rng = np.random.default_rng(5)
    for k in range(40):
        x = 0.05 + 0.01 * k
        w = np.array([-0.1 + 0.02 * k, 0.0, 0.0])  # the wind estimate runs past the airspeed
        K = rng.normal(0.0, 0.1, (5, 1))
        S, y = np.array([[0.01]]), rng.normal(0.0, 0.3, 1) + 0.2
        nu = float(held.a[0] / (held.b[0] + sd ** -2.0))
        e = held.E[:, 0]
        at_jump = _wind_jacobian(-0.5, x + nu * e[0], w + nu * e[2:])
        held.update(k * DT, _wind_jacobian(-0.5, x, w), DT, K, S, y, dG=dG)
        ref.update(k * DT, at_jump, DT, K, S, y)
        plain.update(k * DT, _wind_jacobian(-0.5, x, w), DT, K, S, y)
    assert held.born[0] == 0.0 and np.isnan(held.born[1:]).all()
    np.testing.assert_allclose(held.E, ref.E, rtol=1e-3, atol=1e-6)
    # without dG it is the plain bank's: the signature taken at the mean differs
    assert np.abs(plain.E - ref.E).max() > 100 * np.abs(held.E - ref.E).max()


def test_directions_of_the_monitor_hypotheses():
    d = directions_for([("Zcol", {"Zcol": 1.0}), ("col", {"Zcol": -45.8, "Ncol": 3.0}),
                        ("Xu", {"Xu": 1.0})], {"Zcol": 14, "Ncol": 15}, 21)
    assert set(d) == {"Zcol", "col"}  # Xu is not in the filter
    assert d["col"][14] == -45.8 and d["col"][15] == 3.0 and np.count_nonzero(d["col"]) == 2
