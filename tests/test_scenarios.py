"""The dissertation's flights, in process (plant library + flight core), in simulation time.

Each test flies a shipped scenario file exactly as `heli-gcs scenario run NAME` does.
"""

from __future__ import annotations

import pytest

from gcs_tools import scenario


def run(name: str, controller: str | None = None) -> dict:
    scn = scenario.load(name)
    m = scenario.run_inproc(scn, controller=controller)
    if not any("sensor" in f for f in scn.faults):  # the sensor check never cries wolf
        assert m["sensor_fault_first_s"] is None, m["sensor_fault_first_s"]
    return m


def test_nominal_double_circle_is_flown_close_to_the_path():
    m = run("nominal")
    assert m["completed"] and not m["crashed"], m
    assert m["max_path_error_m"] < 1.0 and m["rms_path_error_m"] < 0.3
    assert m["fault_detected_s"] is None


@pytest.mark.parametrize("name", ["stability-1", "stability-2", "stability-3"])
def test_stability_cases_bring_the_outputs_to_zero(name):
    m = run(name)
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


def test_bell_mixer_fault_is_survived_and_ac_identified():
    m = run("fault-case-3")
    assert m["completed"] and not m["crashed"], m
    ac = m["params"]["Ac"]
    assert ac["truth"] == 5.0 and ac["converged_s"] is not None and ac["converged_s"] <= 10, ac
    assert ac["abs_err"] < 0.5
    assert m["passed"], m["failures"]


def test_collective_loss_of_effectiveness_is_survived_and_identified():
    m = run("fault-case-4")
    assert m["completed"] and not m["crashed"], m
    for n in ("Zcol", "Ncol"):
        p = m["params"][n]
        assert p["converged_s"] is not None, (n, p)  # converged before the mission ended
        assert p["abs_err"] < 0.1 * abs(p["truth"]), (n, p)


def test_standard_mpc_crashes_where_the_adaptive_one_survives():
    # the dissertation's point: the same MPC on the nominal model loses the Bell-mixer case
    m = run("fault-case-3", controller="mpc")
    assert m["crashed"] and not m["completed"], m


def test_oracle_knows_the_faulted_model_from_the_fault_instant():
    scn = scenario.load("fault-case-3")
    scn.duration_s = 40.0  # 20 s past the fault: the standard MPC is down by 22 s
    m = scenario.run_inproc(scn, controller="oracle")
    assert not m["crashed"], m["crash_reason"]
    assert m["params"]["Ac"]["final"] == pytest.approx(5.0, abs=1e-6)  # told, not found
    assert m["model_updates"] >= 1
