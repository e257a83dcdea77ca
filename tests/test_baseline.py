"""BaselineController: the LQI comparison/handover controller on the nominal model."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from autopilot.baseline import BaselineController
from autopilot.lib.model import NU, NX, S, load, system_matrices
from autopilot.mpc import MPCResult

DT = 0.02
Y_IDX = [S.u, S.v, S.w, S.r]
STEPS = {
    "u 10 ft/s": np.array([10.0, 0.0, 0.0, 0.0]),
    "v 5 ft/s": np.array([0.0, 5.0, 0.0, 0.0]),
    "w -3 ft/s": np.array([0.0, 0.0, -3.0, 0.0]),
    "r 0.3 rad/s": np.array([0.0, 0.0, 0.0, 0.3]),
}


def zoh(params, dt=DT):
    A, B = system_matrices(params)
    M = np.zeros((NX + NU, NX + NU))
    M[:NX, :NX], M[:NX, NX:] = A, B
    E = sla.expm(M * dt)
    return E[:NX, :NX], E[:NX, NX:]


def fly(ctrl, plant_params, x0, setpoint, n):
    Ad, Bd = zoh(plant_params)
    x, u = np.array(x0, float), np.zeros(NU)
    ys, us = [], []
    for _ in range(n):
        res = ctrl.solve(x, u, setpoint)
        u = res.u
        x = Ad @ x + Bd @ u
        ys.append(x[Y_IDX])
        us.append(u)
    return np.array(ys), np.array(us)


@pytest.fixture(scope="module")
def hover():
    return load("hover")


def test_design_is_stabilising_and_returns_mpc_compatible_results(hover):
    # Given the LQI designed on the nominal hover model
    ctrl = BaselineController(hover)
    # Then its unsaturated closed loop is stable and it answers like the MPC
    assert ctrl.closed_loop_spectral_radius() < 1.0
    res = ctrl.solve(np.zeros(NX), np.zeros(NU), np.zeros(4))
    assert isinstance(res, MPCResult)
    assert res.status == "baseline" and not res.handover and not res.from_fallback
    np.testing.assert_allclose(res.u, 0.0, atol=1e-12)


@pytest.mark.parametrize("plant_fault", [{}, {"Xu": 0.3}])
@pytest.mark.parametrize("name", list(STEPS))
def test_tracks_steps_offset_free_with_bounded_inputs(hover, name, plant_fault):
    # Given the baseline on the nominal model and a nominal or Xu = +0.3 plant
    r = STEPS[name]
    ctrl = BaselineController(hover)
    # When a step is flown for 16 s
    ys, us = fly(ctrl, hover.replace(**plant_fault), np.zeros(NX), r, 800)
    # Then the integrator removes the offset, inputs stay in [-1, 1] and the overshoot is modest
    err = np.abs(ys[-50:] - r).max()
    over = np.max(ys @ np.sign(r)) / np.abs(r).max() - 1.0
    print(f"baseline {name} {plant_fault}: final |e| {err:.1e}, overshoot {100 * over:.0f} %")
    assert np.all(np.abs(us) <= 1.0)
    assert err < 1e-2 * np.abs(r).max()
    assert over < (0.25 if not plant_fault else 0.5)  # 34 % on the 10 ft/s step at Xu=+0.3


def test_anti_windup_freezes_the_integrator_while_saturated(hover):
    # Given a setpoint the inputs cannot hold (40 ft/s) flown for 2 s
    ctrl = BaselineController(hover)
    ys, us = fly(ctrl, hover, np.zeros(NX), np.array([40.0, 0.0, 0.0, 0.0]), 100)
    # Then the inputs saturate but the integrator stays far smaller than the accumulated error
    assert np.abs(us).max() == 1.0
    accumulated = DT * np.abs(ys[:, 0] - 40.0).sum()
    assert np.abs(ctrl.z[0]) < 0.5 * accumulated


def test_bumpless_reset_reproduces_the_previous_command(hover):
    # Given a handover from another controller mid-flight
    rng = np.random.default_rng(3)
    ctrl = BaselineController(hover)
    x = np.zeros(NX)
    x[S.u], x[S.v] = 4.0, -1.0
    u_prev = rng.uniform(-0.1, 0.1, NU)
    r = np.array([5.0, 0.0, 0.0, 0.0])
    # When the integrator is preset from the current state and command
    ctrl.reset(x, u_prev, r)
    res = ctrl.solve(x, u_prev, r)
    # Then the first baseline command equals the last one (the 4 integrators span the 4 inputs)
    np.testing.assert_allclose(res.u, u_prev, atol=1e-9)
