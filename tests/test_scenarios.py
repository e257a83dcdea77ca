"""The dissertation's flights, in process (plant library + flight core), in simulation time.

Each test flies a shipped scenario file exactly as `heli-gcs scenario run NAME` does. The report's
quick run (tests/conftest.py's ``quick_flights``) flies some of the same scenarios as shipped
(nominal, stability 1-3, fault case 3 with fta-mpc and with the standard MPC): their tests
check that run's flights (``flown``) instead of flying each again, and so share its xdist group.
"""

from __future__ import annotations

import pytest

from gcs_tools import scenario


def shared(test):
    """A user of the report's quick flights: on its worker, with its timeout (its first user
    waits for the whole quick run)."""
    return pytest.mark.timeout(1200)(pytest.mark.xdist_group("report-flights")(test))


def _check(scn: scenario.Scenario, m: dict) -> dict:
    if not any("sensor" in f for f in scn.faults):  # the sensor check never cries wolf
        assert m["sensor_fault_first_s"] is None, m["sensor_fault_first_s"]
    return m


def run(name: str, controller: str | None = None) -> dict:
    scn = scenario.load(name)
    return _check(scn, scenario.run_inproc(scn, controller=controller))


def flown(quick_flights, name: str, controller: str | None = None) -> dict:
    """The metrics of run(name, controller), from the report's quick run, which flew that very
    flight (the shipped scenario, its seed, no override: checked here)."""
    _, _, got = quick_flights
    scn = scenario.load(name)
    ctrl = controller or scn.controller
    if name == "nominal":
        m = got.nominal[ctrl]
    elif name.startswith("stability-"):
        m = got.stability[name]
    else:
        m = got.faults[int(name.rsplit("-", 1)[1])][ctrl]
    job = m["job"]
    assert (job["scenario"], job["controller"]) == (name, ctrl), job
    assert all(job[k] is None for k in ("speed_mps", "fault_value", "window_s", "duration_s",
                                        "seed")) and not job["watch"], job
    assert m["duration_s"] == scn.duration_s and m["controller"] == ctrl, m["duration_s"]
    return _check(scn, m)


@shared
def test_nominal_double_circle_is_flown_close_to_the_path(quick_flights):
    m = flown(quick_flights, "nominal")
    assert m["completed"] and not m["crashed"], m
    assert m["max_path_error_m"] < 1.0 and m["rms_path_error_m"] < 0.3
    assert m["fault_detected_s"] is None


@shared
@pytest.mark.parametrize("name", ["stability-1", "stability-2", "stability-3"])
def test_stability_cases_bring_the_outputs_to_zero(quick_flights, name):
    m = flown(quick_flights, name)
    assert not m["crashed"], m["crash_reason"]
    assert m["final_output_error"] < 0.5, m
    assert m["passed"], m["failures"]


def test_passive_robustness_standard_mpc_survives_xu_0_3():
    m = run("passive-xu")
    assert m["controller"] == "mpc"
    assert m["completed"] and not m["crashed"], m
    assert m["passed"], m["failures"]


@pytest.mark.parametrize("name,param", [("fault-case-1", "Xu"), ("fault-case-2", "Xu")])
def test_xu_faults_are_survived_and_identified_within_10_s(name, param):
    m = run(name)
    assert m["completed"] and not m["crashed"], m
    p = m["params"][param]
    assert p["converged_s"] is not None and p["converged_s"] <= 10.0, p
    assert p["abs_err"] < 0.1 * abs(p["truth"])
    assert m["fault_detected_s"] is not None and m["fault_detected_s"] < 10.0
    assert m["passed"], m["failures"]


@pytest.mark.parametrize("confirm_s", [0.3, 0.7])
def test_fault_case_1s_xu_is_within_10_percent_in_10_s_whatever_the_jumps_confirmation(confirm_s):
    """Fault case 1's Xu (3.0 at 5 s, in the vertical climb at nearly zero airspeed) is found
    by the jump detector, whose size estimate there is far off at first (5.7 at the first
    crossing) and wanders as it is confirmed. Its confirmation time shorter or longer than the
    default 0.5 s (CoreConfig.jump_confirm_s), the estimate is still within 10 % in 10 s: the
    jump's size variance has a floor relative to its size (jump_var_rel), so the filter moves
    off a wrong size at once. (Before the floor: 11.8 s at 0.3, 11.6 s at 0.7.)"""
    scn = scenario.load("fault-case-1")
    scn.core["jump_confirm_s"] = {"Xu": confirm_s}
    m = _check(scn, scenario.run_inproc(scn))
    assert m["completed"] and not m["crashed"], m
    p = m["params"]["Xu"]
    assert p["converged_s"] is not None and p["converged_s"] <= 10.0, p
    assert m["fault_detected_s"] is not None and m["fault_detected_s"] < 3.0, m
    assert m["faults_reported"] == ["Xu"]


@shared
def test_bell_mixer_fault_is_survived_and_ac_identified(quick_flights):
    m = flown(quick_flights, "fault-case-3")
    assert m["completed"] and not m["crashed"], m
    ac = m["params"]["Ac"]
    assert ac["truth"] == 5.0 and ac["converged_s"] is not None and ac["converged_s"] <= 10, ac
    assert ac["abs_err"] < 0.5
    assert m["passed"], m["failures"]


def test_collective_loss_of_effectiveness_is_survived_and_identified_within_10_s():
    # the jump of the collective found from the heave and yaw innovations (autopilot.jump_glr):
    # without it Zcol and Ncol reached 10 % of the truth 114 and 135 s after the onset
    m = run("fault-case-4")
    assert m["completed"] and not m["crashed"], m
    assert m["faults_reported"] == ["Zcol", "Ncol"], m["faults_reported"]
    assert m["fault_detected_s"] is not None and 0.0 < m["fault_detected_s"] <= 3.0, m
    for n in ("Zcol", "Ncol"):
        p = m["params"][n]
        assert p["converged_s"] is not None and p["converged_s"] <= 10.0, (n, p)
        assert p["abs_err"] < 0.1 * abs(p["truth"]), (n, p)
    assert m["rms_path_error_m"] <= 0.1998, m["rms_path_error_m"]  # no worse than before


def test_a_collective_loss_in_wind_is_identified_within_10_s():
    # half the collective lost in 3 m/s of cross wind with 0.5 m/s of turbulence: the jump
    # separates the loss from the wind, and the wind is then not held (held, the gusts were
    # read as changes of the loss: a second jump, Zcol 28 % off at 80 s)
    m = run("fault-case-4-wind")
    assert not m["crashed"], m["crash_reason"]
    assert m["faults_reported"] == ["Zcol", "Ncol"], m["faults_reported"]
    assert m["fault_detected_s"] is not None and 0.0 < m["fault_detected_s"] <= 3.0, m
    for n in ("Zcol", "Ncol"):
        p = m["params"][n]
        assert p["converged_s"] is not None and p["converged_s"] <= 10.0, (n, p)
    assert m["passed"], m["failures"]


@shared
def test_standard_mpc_crashes_where_the_adaptive_one_survives(quick_flights):
    # the dissertation's point: the same MPC on the nominal model loses the Bell-mixer case
    m = flown(quick_flights, "fault-case-3", controller="mpc")
    assert m["crashed"] and not m["completed"], m


def test_oracle_knows_the_faulted_model_from_the_fault_instant():
    scn = scenario.load("fault-case-3")
    scn.duration_s = 40.0  # 20 s past the fault: the standard MPC is down by 22 s
    m = scenario.run_inproc(scn, controller="oracle")
    assert not m["crashed"], m["crash_reason"]
    assert m["params"]["Ac"]["final"] == pytest.approx(5.0, abs=1e-6)  # told, not found
    assert m["model_updates"] >= 1


def test_a_faulted_helicopter_touches_down_with_the_cyclics_off_their_stops():
    # Fault case 1 at 2 m/s: the filter's model has Xu 3.0, unstable in u. Between the
    # touchdown and the land detector's confirmation (0.5 s at least of a quiet altitude), the
    # ground holds still what that model predicts moving: the filter, its parameters held, ran
    # its u estimate to 3.4 ft/s against the measured zero (and its wind to 60-80 ft/s) and the
    # MPC put the cyclics at their stops on the ground (seed 1: 64 of the 66 cycles from the
    # touchdown to the end; over MAVLink one flight in three rolled over there). Ground
    # contact (autopilot.vehicle.commander) now rests the estimator 0.2 s after the descent
    # stops: from then on no cycle at a stop (seed 1: 3 cycles at the impact, 0.06-0.10 s
    # after the touchdown; seed 2: none).
    scn = scenario.load("fault-case-1")
    scn.mission["speed_mps"] = 2.0
    scn.faults[0]["at_s"] = 6.0
    scn.duration_s = 200
    rec: list = []
    m = scenario.run_inproc(scn, seed=1, record=rec, land_detector=True)
    assert m["completed"] and not m["crashed"], m
    t_down = next(t for t, truth, _ in rec if t > 20.0 and truth.on_ground)
    after = [(t, out.command.u) for t, _, out in rec if t >= t_down]
    assert len(after) >= 25  # the land detector's half second at least
    at_stops = [round(t - t_down, 2) for t, u in after if max(abs(u[0]), abs(u[1])) > 0.99]
    assert all(dt < 0.2 for dt in at_stops), f"a cyclic at its stop {at_stops} s after it"
    assert len(at_stops) <= 5, f"{len(at_stops)} of {len(after)} cycles at a stop"
