"""Scenario files through the three processes (--transport mavlink, the default): the same files
and the same metrics as in process."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_tools import mission_files, scenario


def _double_circle_flown_to_the_end_and_landed(gs) -> None:
    """The vehicle after the nominal scenario's flight, the double circle at 2 m/s (what
    tests/test_vehicle.py checked of its own flight of the same mission)."""
    items = mission_files.double_circle(*scenario.HOME, speed_mps=2.0)
    back = gs.mission.download()  # the mission read back is the one sent (0 is home)
    assert [(i.command, i.x, i.y) for i in back[1:]] == [(i.command, i.x, i.y)
                                                        for i in items[1:]]
    assert gs.last("MISSION_ITEM_REACHED", component=1).seq == len(items) - 1
    ext = gs.last("EXTENDED_SYS_STATE", component=1)
    assert ext.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    assert not any("CRASH" in t for _, _, _, t in gs.statustexts)
    pos = gs.last("GLOBAL_POSITION_INT", component=1)
    assert abs(pos.relative_alt) < 300  # mm: on the ground at home
    # disarmed itself after landing (heartbeats come once a wall-clock second)
    gs.wait_message("HEARTBEAT", lambda m: not m.base_mode & 128, timeout_s=5, component=1)
    # waited for again once it has ended (its MISSION_ITEM_REACHED long gone): done at once
    gs.mission.wait_complete(timeout_s=5)


def test_nominal_over_mavlink_completes_close_to_the_path():
    # the double circle through the real processes, flown once for both the scenario's
    # metrics and the vehicle's state after it (tests/test_vehicle.py flew it a second time)
    scn = scenario.load("nominal")
    assert scn.mission == {"name": "double_circle", "speed_mps": 2.0}
    m = scenario.run_mavlink(scn, after=_double_circle_flown_to_the_end_and_landed)
    assert m["transport"] == "mavlink"
    assert m["completed"] and not m["crashed"], m
    # the truth from SIM_STATE's lat_int / lon_int: the float fields alone are 0.75 m steps
    # of east here, and read from them this flight's rms was 0.19 m (0.047 m; 0.046 in
    # process, tests/test_scenarios.py)
    assert m["rms_path_error_m"] < 0.1 and m["max_path_error_m"] < 0.3, m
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
