"""HinfController: the dissertation's H-infinity loop-shaping comparison controller.

The design (two Riccati equations, the stability margin, the discrete closed loop), the law in
process (FlightCore and the sitl plant: steps tracked without offset, inputs bounded, the
anti-windup), and CTRL_TYPE 3 over MAVLink.
"""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.core import CoreConfig, FlightCore
from autopilot.hinf import HinfController, LoopShape, ncf_synthesis, xu_limit
from autopilot.lib.model import NU, NX, S, load, system_matrices
from autopilot.messages import Measurement, Setpoint
from autopilot.mpc import MPCResult, discretise
from gcs_tools import scenario
from sitl.faults import FaultSchedule
from sitl.plant import InitialCondition, NavSensor, Plant, PlantConfig
from sitl.sim_params import DEFAULT_NOISE

DT = 0.02


@pytest.fixture(scope="module")
def hover():
    return load("hover")


@pytest.fixture(scope="module")
def ctrl(hover):
    return HinfController(hover, dt=DT)


def test_design_has_a_positive_margin_and_solves_both_riccati_equations(ctrl):
    # Given the loop-shaping design on the nominal hover model
    d = ctrl.design
    print(f"hinf: gamma_min {d.gamma_min:.3f}, epsilon_max {d.epsilon_max:.3f}, "
          f"gamma {d.gamma:.3f}, Riccati residual {d.riccati_residual:.1e}")
    # Then the margin is positive (and the weights sensible: gamma_min under 4), gamma is just
    # above gamma_min, and X, Z are the stabilising solutions of their equations
    assert 0.25 < ctrl.epsilon_max < 1.0
    assert ctrl.epsilon == pytest.approx(ctrl.epsilon_max / ctrl.shape.gamma_rel)
    assert d.riccati_residual < 1e-9
    gs = ctrl.shaped
    for M in (gs.A - gs.B @ gs.B.T @ d.X, gs.A - d.Z @ gs.C.T @ gs.C):
        assert np.linalg.eigvals(M).real.max() < 0.0
    # gamma_min's definition: 1 + the largest eigenvalue of X Z
    assert d.gamma_min ** 2 == pytest.approx(1.0 + np.linalg.eigvals(d.X @ d.Z).real.max())


def test_continuous_closed_loop_with_the_shaped_plant_is_stable(ctrl):
    # positive feedback u_s = K y_s around the shaped plant
    gs, k = ctrl.shaped, ctrl.design.K
    A = np.block([[gs.A, gs.B @ k.C], [k.B @ gs.C, k.A]])
    assert np.linalg.eigvals(A).real.max() < 0.0


def test_discrete_closed_loop_with_the_nominal_plant_is_stable(ctrl):
    # Given the controller discretised at the autopilot's rate and the exact-ZOH nominal plant
    eig = np.abs(np.linalg.eigvals(ctrl.closed_loop()))
    print(f"hinf: nominal discrete closed loop, spectral radius {eig.max():.4f}")
    # Then every eigenvalue is inside the unit circle
    assert eig.max() < 1.0
    assert ctrl.closed_loop().shape == (NX + 8 + ctrl.k_inf.A.shape[0],) * 2


def test_the_margin_is_a_margin_a_larger_xu_eventually_destabilises(ctrl, hover):
    # The nominal design holds the dissertation's Xu = +0.3 in the linear loop, and a limit
    # exists: a large enough Xu fault makes the loop unstable
    assert ctrl.closed_loop_spectral_radius(hover.replace(Xu=0.3)) < 1.0
    lim = xu_limit(ctrl)
    print(f"hinf: linear closed loop stable up to Xu = {lim}")
    assert lim is not None and 0.3 < lim < 5.0
    assert ctrl.closed_loop_spectral_radius(hover.replace(Xu=lim + 0.1)) > 1.0
    # and a lower bandwidth holds a smaller Xu
    slow = HinfController(hover, DT, LoopShape(crossover_radps=(1.0, 1.0, 1.5, 2.0)))
    slow_lim = xu_limit(slow)
    assert slow_lim is not None and slow_lim < lim


def test_ncf_synthesis_refuses_a_plant_with_feedthrough(ctrl):
    gs = ctrl.shaped
    bad = type(gs)(gs.A, gs.B, gs.C, np.ones_like(gs.D))
    with pytest.raises(ValueError, match="strictly proper"):
        ncf_synthesis(bad)


@pytest.mark.parametrize("kw", [{"crossover_radps": (1.0, 1.0, 1.0)}, {"lag": (5.0, 2.0)},
                                {"gamma_rel": 1.0}, {"pairing": (0, 0, 1, 2)},
                                {"w2": (1.0, 1.0, 1.0, -1.0)}])
def test_bad_weights_are_refused(kw):
    with pytest.raises(ValueError):
        LoopShape(**kw)


def test_scaled_shape_scales_the_crossovers_and_refuses_a_non_positive_scale():
    s = LoopShape()
    assert s.scaled(0.5).crossover_radps == tuple(0.5 * w for w in s.crossover_radps)
    with pytest.raises(ValueError, match="positive"):
        s.scaled(0.0)


def test_bad_reference_mode_is_refused(hover):
    with pytest.raises(ValueError, match="reference"):
        HinfController(hover, reference="feedforward")


def test_answers_like_the_mpc_and_is_zero_at_trim(hover):
    c = HinfController(hover, dt=DT)
    res = c.solve(np.zeros(NX), np.zeros(NU), np.zeros(4))
    assert isinstance(res, MPCResult)
    assert res.status == "hinf" and not res.handover and not res.from_fallback
    np.testing.assert_allclose(res.u, 0.0, atol=1e-12)


def test_bumpless_reset_reproduces_the_previous_command(hover):
    rng = np.random.default_rng(5)
    c = HinfController(hover, dt=DT)
    x = np.zeros(NX)
    x[S.u], x[S.v] = 4.0, -1.0
    u_prev = rng.uniform(-0.2, 0.2, NU)
    r = np.array([5.0, 0.0, 0.0, 0.0])
    c.reset(x, u_prev, r)
    np.testing.assert_allclose(c.solve(x, u_prev, r).u, u_prev, atol=1e-9)


def test_anti_windup_keeps_the_integrators_at_the_bound(hover):
    # Given a setpoint the inputs cannot hold (40 ft/s), flown on the linear plant for 4 s
    Ad, Bd = discretise(*system_matrices(hover), DT)
    c = HinfController(hover, dt=DT)
    x, u = np.zeros(NX), np.zeros(NU)
    us = []
    for _ in range(200):
        u = c.solve(x, u, np.array([40.0, 0.0, 0.0, 0.0])).u
        x = Ad @ x + Bd @ u
        us.append(u)
    us_a = np.array(us)
    # Then the inputs saturate, and W1's output (before the clip) stays near the bound: the
    # self-conditioned W1 tracks the command given, it does not integrate the error on
    assert np.abs(us_a).max() == 1.0
    assert np.all(np.abs(us_a) <= 1.0)
    assert np.abs(c.w1.C @ c.xw).max() < 1.5


# -- in process: FlightCore and the sitl plant ------------------------------------------------

def fly_step(hover, setpoint: Setpoint, seconds: float, seed: int = 7):
    """Hover at 50 m, then hold one setpoint with CTRL_TYPE hinf: the true (u, v, w, r) and the
    commands, every cycle."""
    s_rng, w_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    sched = FaultSchedule()
    plant = Plant(hover, PlantConfig(), InitialCondition(alt_m=50.0), sched, rng=w_rng)
    sensor = NavSensor([DEFAULT_NOISE[k] for k in DEFAULT_NOISE], sched, s_rng)
    core = FlightCore(hover, CoreConfig(controller="hinf", probe=False))
    dt_us = int(round(1e6 * core.config.dt))
    ys, us = [], []
    for _ in range(int(round(seconds / core.config.dt))):
        truth = plant.truth()
        assert not truth.crashed, truth.crash_reason
        nav = sensor.measure(truth)
        meas = Measurement.from_si(truth.t_s, nav.vel_body_mps, nav.rates_radps, nav.euler_rad,
                                   nav.pos_ned_m)
        out = core.step(meas, setpoint)
        assert out.controller == "hinf" and out.mpc is not None and out.mpc.status == "hinf"
        plant.set_command(out.command.u, True)
        plant.advance(dt_us)
        ys.append(truth.x[[S.u, S.v, S.w, S.r]])
        us.append(out.command.u)
    return np.array(ys), np.array(us)


@pytest.mark.parametrize("axis,value,tol", [(0, 6.0, 0.1), (3, 0.3, 0.005)])
def test_tracks_a_step_in_u_and_in_r_without_steady_state_error(hover, axis, value, tol):
    # Given the helicopter hovering with CTRL_TYPE hinf, noisy sensors, the joint EKF in front
    sp = np.zeros(4)
    sp[axis] = value
    ys, us = fly_step(hover, Setpoint(0.0, *sp), 25.0)
    # Then after 25 s the true output sits on the setpoint (the mean of the last 5 s, the
    # sensor noise averaged out) and the other outputs near zero
    tail = ys[-250:].mean(axis=0)
    print(f"hinf step {'uvwr'[axis]} = {value}: last 5 s mean {np.round(tail, 4)}, "
          f"|u| max {np.abs(us).max():.2f}")
    assert abs(tail[axis] - value) < tol
    others = np.delete(tail, axis)
    assert np.all(np.abs(others[:3 if axis == 3 else 2]) < 0.2)
    # and it got there: within 10 % of the step after 5 s
    assert abs(ys[250, axis] - value) < 0.1 * value
    assert np.all(np.abs(us) <= 1.0)


def test_core_switches_to_hinf_and_back_without_a_bump(hover):
    # A switch of CTRL_TYPE in flight: the first hinf command reproduces the last MPC one
    s_rng, w_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(3).spawn(2))
    sched = FaultSchedule()
    plant = Plant(hover, PlantConfig(), InitialCondition(alt_m=50.0), sched, rng=w_rng)
    sensor = NavSensor([DEFAULT_NOISE[k] for k in DEFAULT_NOISE], sched, s_rng)
    core = FlightCore(hover, CoreConfig(controller="mpc", probe=False))
    sp = Setpoint(0.0, 3.0, 0.0, 0.0, 0.0)
    cmds, used = [], []
    for k in range(300):
        if k == 150:
            core.config.controller = "hinf"
        truth = plant.truth()
        nav = sensor.measure(truth)
        out = core.step(Measurement.from_si(truth.t_s, nav.vel_body_mps, nav.rates_radps,
                                            nav.euler_rad, nav.pos_ned_m), sp)
        plant.set_command(out.command.u, True)
        plant.advance(int(round(1e6 * core.config.dt)))
        cmds.append(out.command.u)
        used.append(out.controller)
    assert used[149] == "mpc" and used[150] == "hinf"
    assert np.abs(cmds[150] - cmds[149]).max() < 0.02
    assert not plant.truth().crashed


# -- over MAVLink: CTRL_TYPE 3 ---------------------------------------------------------------

SHORT_CIRCLE = {"name": "double_circle", "radius_m": 4.0, "alt_lo": 5.0, "alt_hi": 8.0,
                "speed_mps": 2.0, "step_deg": 45.0}


def test_a_short_mission_over_mavlink_with_ctrl_type_3_completes():
    # Given the processes (heli-sitl, heli-autopilot with CTRL_TYPE 3) and a short double circle
    scn = scenario.Scenario(name="hinf-short", controller="hinf", mission=SHORT_CIRCLE,
                            duration_s=120.0, criteria={"completed": True, "crashed": False})
    m = scenario.run_mavlink(scn)
    print(f"hinf over MAVLink: completed {m['completed']}, sim {m['sim_s']:.0f} s, rms path "
          f"{m['rms_path_error_m']:.3f} m, max {m['max_path_error_m']:.3f} m")
    # Then it flies the mission and lands
    assert m["transport"] == "mavlink" and m["controller"] == "hinf"
    assert m["completed"] and not m["crashed"], m
    assert m["max_path_error_m"] < 3.0
    assert m["passed"], m["failures"]
