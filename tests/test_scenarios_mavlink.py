"""Scenario files through the three processes (--transport mavlink, the default): the same files
and the same metrics as in process."""

from __future__ import annotations

import pytest

from gcs_tools import scenario


def test_nominal_over_mavlink_completes_close_to_the_path():
    m = scenario.run_mavlink(scenario.load("nominal"))
    assert m["transport"] == "mavlink"
    assert m["completed"] and not m["crashed"], m
    assert m["max_path_error_m"] < 1.5
    assert set(m["params"]) == {"Xu", "Zcol", "Ncol", "Ac", "Alon"}
    assert m["passed"], m["failures"]


def test_stability_case_over_mavlink_settles():
    m = scenario.run_mavlink(scenario.load("stability-3"))
    assert not m["crashed"] and m["final_output_error"] < 0.5, m


def test_standard_mpc_over_mavlink_crashes_the_bell_mixer_case():
    m = scenario.run_mavlink(scenario.load("fault-case-3"), controller="mpc")
    assert m["crashed"] and "CRASH" in m["crash_reason"], m
    assert m["fault_detected_s"] is not None  # the monitor saw it; the MPC did not adapt


def test_oracle_is_in_process_only():
    with pytest.raises(ValueError, match="in process only"):
        scenario.run_mavlink(scenario.load("fault-case-3"), controller="oracle")
