"""The joint filter's wind states: the model's aerodynamics act on the air-relative velocity, as
the plant's do, so a wind is estimated as a wind and not read as changed derivatives (false
faults); and the windy scenarios, flown in process.

The filter tests fly the exact zero-order-hold discretisation of the linear model with the wind
as an input (x' = A (x - E C w) + B u, the plant's form), held by an LQR designed on the nominal
model, with seeded noise.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.linalg import expm, solve_continuous_are

from autopilot.core import FlightCore
from autopilot.estimation import DEFAULT_MEAS_SIGMA, DEFAULT_WIND_NOISE, MEAS_INDEX, JointEKF
from autopilot.lib import model
from autopilot.lib.frames import body_to_ned
from autopilot.lib.model import ESTIMABLE, NU, NX, VEL, S
from autopilot.lib.units import M_TO_FT
from autopilot.messages import Measurement, Setpoint
from gcs_tools import scenario

DT = 0.02
P_HOVER = model.load("hover")
WEST_3 = np.array([0.0, 3.0, 0.0]) * M_TO_FT  # 3 m/s from the west: the air moves east


def fly_in_wind(filt, rng, *, T, wind_ned_fps, psi_rate=0.0, probe=0.05):
    """Hover for T s in a steady NED wind (ft/s), the heading turning at psi_rate (rad/s);
    returns the filter's estimates (one per step)."""
    A, B = model.system_matrices(P_HOVER)
    Bext = np.hstack([B, -A[:, VEL]])  # the wind in body axes is an input
    M = np.zeros((NX + NU + 3, NX + NU + 3))
    M[:NX, :NX], M[:NX, NX:] = A, Bext
    E = expm(M * DT)
    Ad, Bd = E[:NX, :NX], E[:NX, NX:]
    Qw = np.diag([1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 1, 1.0])
    K = np.linalg.solve(10.0 * np.eye(NU), B.T @ solve_continuous_are(A, B, Qw, 10 * np.eye(NU)))
    x, psi, out = np.zeros(NX), 0.0, []
    for k in range(int(round(T / DT))):
        t = k * DT
        u = -K @ x + probe * np.sin(2 * np.pi * np.array([0.37, 0.29, 0.41, 0.23]) * t)
        wb = body_to_ned(x[S.phi], x[S.theta], psi).T @ wind_ned_fps
        x = Ad @ x + Bd @ np.concatenate([u, wb])
        psi += psi_rate * DT
        y = x[MEAS_INDEX] + DEFAULT_MEAS_SIGMA * rng.standard_normal(8)
        meas = Measurement(t + DT, y[:3], y[3:6], np.array([y[6], y[7], psi]), np.zeros(3))
        out.append(filt.step(u, DT, meas))
    return out


def test_wind_jacobian_matches_finite_differences():
    ekf = JointEKF(P_HOVER, ESTIMABLE, wind=True)
    rng = np.random.default_rng(3)
    xa = np.concatenate([0.3 * rng.standard_normal(NX), ekf.theta, [3.0, -4.0, 1.0]])
    u, euler = 0.2 * rng.standard_normal(NU), np.array([0.1, -0.2, 1.0])
    J = ekf.jacobian(xa, u, euler)
    num = np.column_stack([(ekf.f(xa + d, u, euler) - ekf.f(xa - d, u, euler)) / 2e-6
                           for d in 1e-6 * np.eye(ekf.n)])
    np.testing.assert_allclose(J, num, atol=1e-7)
    # the air-relative velocity is what the aerodynamics see: a wind equal to the ground
    # velocity (in body axes) is still air
    x = np.zeros(NX)
    x[VEL] = body_to_ned(*euler).T @ xa[-3:]
    still = np.concatenate([x, ekf.theta, xa[-3:]])
    np.testing.assert_allclose(ekf.f(still, np.zeros(NU), euler)[:NX], 0.0, atol=1e-12)


@pytest.mark.parametrize("psi_rate", [0.0, 0.2])
def test_a_steady_wind_is_estimated_as_wind_and_the_parameters_stay_nominal(psi_rate):
    """3 m/s from the west, hovering (at a held heading, or turning): the wind states find it
    within 0.3 m/s and every parameter stays within 3 sigma of nominal, where the filter
    without wind states moves them far away (what the fault monitor would report)."""
    nominal = P_HOVER.theta(ESTIMABLE)
    with_wind = fly_in_wind(JointEKF(P_HOVER, ESTIMABLE, wind=True), np.random.default_rng(1),
                            T=30.0, wind_ned_fps=WEST_3, psi_rate=psi_rate)
    est = with_wind[-1]
    np.testing.assert_allclose(est.wind_ned_mps, [0.0, 3.0, 0.0], atol=0.3)
    assert np.all(est.wind_std_mps < 0.5)
    for e in with_wind[500:]:  # after the first 10 s
        assert np.all(np.abs(e.theta - nominal) < 3.0 * e.theta_std), (e.t_s, e.theta)
    without = fly_in_wind(JointEKF(P_HOVER, ESTIMABLE), np.random.default_rng(1), T=30.0,
                          wind_ned_fps=WEST_3, psi_rate=psi_rate)[-1]
    assert without.wind_ned_fps is None
    assert np.max(np.abs(without.theta - nominal) / without.theta_std) > 10.0


def test_the_wind_belief_survives_the_filters_belief_handling():
    ekf = JointEKF(P_HOVER, ("Xu", "Ac"), wind=True, wind0=WEST_3)
    assert ekf.x.shape == (NX + 2 + 3,) and ekf.estimate().P.shape == (NX + 2, NX + 2)
    w0, Pw0 = ekf.wind_belief()
    theta, P_tt = ekf.theta_belief()
    ekf.set_theta_belief(theta + 0.1, P_tt)
    ekf.hold_states(1.0)
    ekf.inflate_theta("Xu", 10.0)
    ekf.know_theta(theta)
    w, Pw = ekf.wind_belief()
    np.testing.assert_array_equal(w, w0)
    np.testing.assert_array_equal(Pw, Pw0)
    np.linalg.cholesky(ekf.P)
    est = ekf.estimate()
    np.testing.assert_allclose(est.wind_ned_mps, [0.0, 3.0, 0.0])
    with pytest.raises(ValueError, match="wind=True"):
        JointEKF(P_HOVER, ("Xu",), wind0=WEST_3)
    with pytest.raises(ValueError, match="no wind states"):
        JointEKF(P_HOVER, ("Xu",)).set_wind_noise(1.0)
    with pytest.raises(ValueError, match=r"q_wind must have shape \(3,\)"):
        ekf.set_wind_noise([1.0, 2.0])


def test_a_suspected_parameter_is_opened_and_only_the_wind_that_could_explain_it_held():
    """FlightCore: a parameter outside the monitor's band is opened at once (its variance
    inflated, before the monitor's hold has raised it), and the wind axes that could explain
    it stop their random walk: the vertical wind for the collective, the horizontal wind for
    Xu."""
    for name, frac, held in (("Zcol", 0.5, [False, False, True]),
                             ("Xu", None, [True, True, False])):
        core = FlightCore(P_HOVER)
        zero = np.zeros(3)
        for k in range(1, 6):  # hovering at rest, airborne
            core.step(Measurement(k * DT, zero, zero, zero, np.array([0.0, 0.0, -10.0])),
                      Setpoint(k * DT, 0.0, 0.0, 0.0, 0.0))
        ekf = core.ekf
        np.testing.assert_allclose(ekf.wind_noise(), DEFAULT_WIND_NOISE)
        i = ekf.idx[name]
        ekf.core.x[i] = P_HOVER.Zcol * frac if frac else 1.0  # far outside the band
        var = ekf.P[i, i]
        out = core.step(Measurement(6 * DT, zero, zero, zero, np.array([0.0, 0.0, -10.0])),
                        Setpoint(6 * DT, 0.0, 0.0, 0.0, 0.0))
        assert out.fault_events == () and not core.monitor.active  # not raised yet
        assert ekf.P[i, i] > 20.0 * var, (name, ekf.P[i, i], var)
        np.testing.assert_array_equal(ekf.wind_noise() == 0.0, held)
        assert out.probing


# --------------------------------------------------------------------------------------------
# The windy scenarios, in process


def test_no_false_fault_in_wind_nominal_double_circle():
    """The double circle in 5 m/s of wind from the south-west with 1 m/s of turbulence: no
    fault is reported and the parameters end near nominal (without the wind states the filter
    reports all five)."""
    m = scenario.run_inproc(scenario.load("nominal-wind"))
    assert m["completed"] and not m["crashed"], m
    assert m["faults_reported"] == [] and m["fault_detected_s"] is None, m["faults_reported"]
    for name, p in m["params"].items():
        tol = 0.02 if name == "Xu" else 0.1 * abs(p["truth"])  # Xu's nominal is near zero
        assert p["abs_err"] < tol, (name, p)
    assert m["passed"], m["failures"]


def test_an_xu_fault_in_wind_is_detected_and_identified():
    """Xu steps to 1.0 in a 2 m/s head wind: the fault is reported (Xu alone) and identified,
    and the mission goes on (checked for 40 s past the fault; without the wind states the
    filter reports all five parameters and the helicopter crashes)."""
    scn = scenario.load("fault-case-xu-wind")
    scn = dataclasses.replace(scn, duration_s=45.0)
    m = scenario.run_inproc(scn)
    assert not m["crashed"], m["crash_reason"]
    assert m["faults_reported"] == ["Xu"], m["faults_reported"]
    assert m["fault_detected_s"] is not None and 0.0 < m["fault_detected_s"] < 5.0
    xu = m["params"]["Xu"]
    assert xu["abs_err"] < 0.15 * abs(xu["truth"]), xu


def test_fault_case_1_in_a_cross_wind_is_survived_where_the_oracle_survives():
    """Xu -> 3.0 in 3 m/s from the west with 0.5 m/s of turbulence: the gusts along the body's
    x axis drive the unstable surge mode at once. The oracle holds it; fta-mpc holds it too
    because the filter opens Xu (and holds the horizontal wind) as soon as Xu leaves the
    monitor's band, not after the monitor's hold (then it crashed at 7.4 s, the Xu estimate
    at 1.1 while the pitch swung past 60 deg). The scenario's 25 s past the onset (over the
    whole mission the oracle crashes too, at 240 s)."""
    scn = dataclasses.replace(scenario.load("fault-case-1-wind"), duration_s=30.0)
    for ctrl in ("oracle", "fta-mpc"):
        m = scenario.run_inproc(scn, controller=ctrl)
        assert not m["crashed"], (ctrl, m["crash_reason"], m["sim_s"])
        assert m["max_path_error_m"] < 3.0, (ctrl, m["max_path_error_m"])
    assert m["faults_reported"][:1] == ["Xu"], m["faults_reported"]
    assert m["fault_detected_s"] is not None and 0.0 < m["fault_detected_s"] < 2.0
    xu = m["params"]["Xu"]  # in turbulence Xu wanders about 10 % (3.19 at 30 s)
    assert xu["abs_err"] < 0.15 * abs(xu["truth"]), xu


def test_the_wind_estimate_is_logged_beside_the_plants_wind(tmp_path):
    """The flight view: /wind/{north,east,down} (estimate, +-2 sigma) from the autopilot and
    /wind/*_truth from the plant, at 10 Hz of simulation time."""
    import collections
    import warnings

    import rerun.chunk as rc

    from autopilot.lib import rerun_log

    rows: list = []
    scenario.run_inproc(dataclasses.replace(scenario.load("nominal-wind"), duration_s=4.0),
                        record=rows)
    path = tmp_path / "wind.rrd"
    log = rerun_log.FlightLog(rerun_log.parse_mode(f"save={path}"), role="autopilot")
    for t, truth, out in rows:
        log.truth(truth)
        log.cycle(Measurement(t, truth.x[:3], truth.x[3:6], truth.euler_rad, truth.pos_ned_m),
                  out.setpoint, out)
    log.close()
    assert log.failures == 0
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="RRD file has no footer")
        reader = rc.RrdReader(path)
    count: collections.Counter = collections.Counter()
    for ch in reader.stream():
        if not ch.is_static:
            count[ch.entity_path] += ch.num_rows
    for a in rerun_log.WIND_AXES:
        for suffix in ("", "_hi", "_lo", "_truth"):
            assert abs(count[f"/wind/{a}{suffix}"] - 4.0 * rerun_log.WIND_HZ) <= 2, (a, suffix)


@pytest.mark.inproc
def test_the_gust_measure_can_leave_the_wind_estimates_convergence_after_take_off_out():
    """The free wind estimate's gustiness (FlightCore.gustiness) in the first 8 s of
    nominal-wind (5 m/s of wind, 1 m/s of turbulence): by default its convergence after
    take-off counts (about 4 ft/s, far above any turbulence); with
    CoreConfig.gust_converging_ratio the changes over which the wind's variance fell by more
    than that are left out, and what remains is the air's (below 1 ft/s)."""
    def gust_after(over: dict) -> float:
        scn = scenario.load("nominal-wind")
        scn.core.update(over)
        cores: list[FlightCore] = []
        scenario.run_inproc(scn, on_core=cores.append,
                            stop=lambda t, *_: "t" if t >= 8.0 else None)
        return cores[0].gustiness()

    assert gust_after({}) > 2.0
    assert 0.1 < gust_after({"gust_converging_ratio": 4.0}) < 1.0
