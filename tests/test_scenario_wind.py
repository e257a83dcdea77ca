"""The scenario files' wind field: checked when read, flown in process, set on the plant over
MAVLink (the SIM_WIND_ parameters), and refused with a clear error when it is out of range."""

import dataclasses
import math

import numpy as np
import pytest

from gcs_tools import scenario
from gcs_tools.cli.scenario import parse_wind
from sitl.wind import WindConfig

WEST_3 = {"speed_mps": 3.0, "from_deg": 270.0, "turb_mps": 0.5}


def test_a_wind_field_becomes_the_plants_wind_config():
    scn = scenario.Scenario.from_dict({"name": "w", "wind": WEST_3})
    assert scn.wind_config == WindConfig(speed_mps=3.0, from_deg=270.0, turb_mps=0.5)
    assert scenario.load("nominal").wind_config == WindConfig()  # no field: calm air


@pytest.mark.parametrize("wind, words", [
    ({"speed_mps": 31.0}, "outside [0, 30]"),
    ({"from_deg": -1}, "outside [0, 360]"),
    ({"turb_mps": 11}, "outside [0, 10]"),
    ({"length_m": 0.5}, "outside [1, 2000]"),
    ({"speed_mps": "3"}, "finite number"),
    ({"speed_mps": float("inf")}, "finite number"),
    ({"speed_mps": True}, "finite number"),
    ({"speed": 3}, "unknown wind keys ['speed']"),
    ([3, 270], "must be an object"),
])
def test_a_bad_wind_field_is_refused_naming_what_is_wrong(wind, words):
    with pytest.raises(ValueError) as e:
        scenario.Scenario.from_dict({"name": "bad", "wind": wind})
    assert words in str(e.value) and "'bad'" in str(e.value)


def test_the_wind_reaches_the_plant_over_mavlink_as_its_sim_wind_parameters():
    scn = scenario.Scenario.from_dict({"name": "w", "wind": WEST_3})
    p = scenario._sitl_params(scn, seed=4)
    assert (p["SIM_WIND_SPD"], p["SIM_WIND_DIR"], p["SIM_WIND_TURB"]) == (3.0, 270.0, 0.5)
    assert not any(k.startswith("SIM_WIND") for k in scenario._sitl_params(
        scenario.load("nominal"), seed=4))


def test_the_wind_is_flown_in_process():
    scn = dataclasses.replace(scenario.load("nominal"), duration_s=1.0,
                              wind={"speed_mps": 3.0, "from_deg": 270.0})
    rows: list = []
    scenario.run_inproc(scn, record=rows)
    # from the west: the air moves east at 3 m/s
    np.testing.assert_allclose(rows[-1][1].wind_ned_mps, [0.0, 3.0, 0.0], atol=1e-9)


def test_the_cli_wind_option_reads_speed_direction_turbulence():
    assert parse_wind("3") == {"speed_mps": 3.0}
    assert parse_wind("3,270,0.5") == WEST_3
    for bad in ("", "3,270,0.5,1", "3,west"):
        with pytest.raises(ValueError, match="SPEED"):
            parse_wind(bad)


def test_an_xu_fault_in_gusts_names_xu_alone_for_the_whole_mission():
    """fault-case-xu-wind whole: the Xu fault holds the horizontal wind while it is in force,
    and a 0.85 m/s gust 60 s later moved the collective 12 % off; raised as a second fault, its
    own vertical wind hold then took the next vertical gust for a 47 % loss (Zcol and Ncol
    reported, ending 71 % and 112 % off). A further fault while one is in force needs
    FaultMonitor.min_rel_more (25 %): only Xu is reported, and the mission completes."""
    m = scenario.run_inproc(scenario.load("fault-case-xu-wind"))
    assert m["completed"] and not m["crashed"], m["crash_reason"]
    assert m["faults_reported"] == ["Xu"], m["faults_reported"]
    for name in ("Zcol", "Ncol"):
        p = m["params"][name]
        assert p["abs_err"] < 0.2 * abs(p["truth"]), (name, p)
    assert m["passed"], m["failures"]


def test_fault_case_1_fast_in_a_gusty_side_wind_is_survived_where_the_oracle_survives():
    """The wind sweep's shortfall (tests/bench/bench_wind_sweep.py --size medium): Xu -> 2.0 at
    3 m/s in 3 m/s of wind from the right with 0.5 m/s of turbulence. The oracle flies it; with
    the horizontal wind held hard for the whole fault fta-mpc's Xu wandered 1.8-2.3 with the
    gusts and it crashed at 45 s. In gusty air the held wind follows slowly
    (CoreConfig.wind_gust_fps, wind_hold_gust_scale): the mission completes near the path."""
    scn = scenario.load("fault-case-1")
    scn.mission = {**scn.mission, "speed_mps": 3.0}
    scn.faults = [{**scn.faults[0], "value": 2.0}]
    scn.wind = {"speed_mps": 3.0, "from_deg": 90.0, "turb_mps": 0.5}
    scn.duration_s = 150.0
    scn.criteria = {"completed": True, "crashed": False, "max_path_error_m": 3.0,
                    "faults_reported": ["Xu"]}
    m = scenario.run_inproc(scn)
    assert m["completed"] and not m["crashed"], (m["crash_reason"], m["sim_s"])
    assert m["passed"], m["failures"]
    xu = m["params"]["Xu"]
    assert xu["abs_err"] < 0.15 * abs(xu["truth"]), xu


def test_fault_case_1_slow_in_a_tail_wind_is_survived_where_the_oracle_survives():
    """The wind sweep's shortfall (tests/bench/bench_wind_sweep.py --size medium): Xu -> 1.5 in
    the climb at 1 m/s in 3 m/s of wind from behind with 0.5 m/s of turbulence. The oracle flies
    it; the fault's push is Xu times the airspeed, 9 ft/s of it here, at once. With the u
    innovation test shut off in any wind (and in gusty air) the parameter was opened by the
    monitor's band 0.1 s after the step and fta-mpc crashed 1.3 s after it (the defaults);
    with the test's bound scaled by the gusts' spread instead (CoreConfig.innovation_reference,
    CFAR, off by default: see there) and the gates off, it opens Xu within a few updates and
    the mission completes."""
    scn = scenario.load("fault-case-1")
    scn.mission = {**scn.mission, "speed_mps": 1.0}
    scn.faults = [{**scn.faults[0], "value": 1.5}]
    scn.wind = {"speed_mps": 3.0, "from_deg": 180.0, "turb_mps": 0.5}
    scn.duration_s = 200.0
    scn.core = {**scn.core, "innovation_reference": 250.0,
                "innovation_max_gust_fps": math.inf, "innovation_max_wind_fps": math.inf}
    scn.criteria = {"completed": True, "crashed": False, "max_path_error_m": 3.0,
                    "faults_reported": ["Xu"]}
    m = scenario.run_inproc(scn)
    assert m["completed"] and not m["crashed"], (m["crash_reason"], m["sim_s"])
    assert m["passed"], m["failures"]
