"""The ground station's API (gcs_tools.gcs) against a real plant process, and its pure helpers.

The plant (heli-sitl --lockstep, compid 25) speaks the parameter protocol and COMMAND_LONG; a
GroundStation connects to it directly (udpout), as it would through the autopilot's routing.
Mission, arm and takeoff need the autopilot process and are tested with it.
"""

from __future__ import annotations

import argparse
import contextlib
import math

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.mavlink import modes
from autopilot.lib.params import ParamStore
from gcs_tools import gcs
from gcs_tools.cli import fault as fault_cli
from gcs_tools.cli import register_vehicle_commands
from gcs_tools.gcs import PLANT_COMPID, GroundStation, ParamRefused
from gcs_tools.procs import start_sitl
from sitl import sim_params


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    """(port, GroundStation targeting the plant); the process and link always stopped."""
    folder = tmp_path_factory.mktemp("gcs")
    with contextlib.ExitStack() as stack:
        proc, port = start_sitl("--lockstep", params=folder / "sitl.parm")
        stack.callback(proc.stop)
        gs = GroundStation(f"udpout:127.0.0.1:{port}", target_system=1,
                           target_component=PLANT_COMPID)
        stack.callback(gs.close)
        yield port, gs


# -- pure helpers ------------------------------------------------------------------------------

def test_mode_encoding_matches_px4_layout():
    # Given PX4's custom_mode layout (main << 16 | sub << 24), as MAVSDK sends it
    assert modes.encode("MANUAL") == 1 << 16
    assert modes.encode("POSCTL") == 3 << 16
    assert modes.encode("AUTO.MISSION") == 4 << 16 | 4 << 24
    assert modes.encode("mission") == modes.encode("AUTO.MISSION")
    assert modes.encode("hold") == 4 << 16 | 3 << 24  # MAVSDK's Hold = AUTO.LOITER
    assert modes.numbers("RTL") == (4, 5)
    assert modes.numbers("LAND") == (4, 6)
    assert modes.numbers("OFFBOARD") == (6, 0)
    # Then every name decodes back to its canonical name
    for name in modes.PX4_MODES:
        decoded = modes.decode(modes.encode(name))
        assert modes.numbers(decoded) == modes.numbers(name)
    with pytest.raises(ValueError, match="unknown mode"):
        modes.numbers("SPORT")


def test_fault_table_covers_every_flt_group():
    groups = {sim_params.fault_group(d.name) for d in sim_params.TABLE if d.name.startswith("FLT_")}
    assert groups == {spec.group for spec in gcs.FAULTS.values()}
    names = set(sim_params.TABLE.names())
    for key, spec in gcs.FAULTS.items():
        example = {"model": 0.5, "actuator": "lock", "sensor": "bias:0.1"}[spec.kind]
        for pname, _ in gcs.fault_params(key, example):
            assert pname in names, pname
        for pname, _ in gcs.fault_clear_params(key):
            assert pname in names, pname


def test_fault_params_order_and_values():
    assert gcs.fault_params("xu", -0.3, at_s=12, ramp_s=4) == [
        ("FLT_XU_VAL", -0.3), ("FLT_XU_T", 12.0), ("FLT_XU_RAMP", 4.0), ("FLT_XU_EN", 1)]
    assert gcs.fault_params("DCOL", "loe:0.4") == [
        ("FLT_DCOL_VAL", 0.4), ("FLT_DCOL_T", -1.0), ("FLT_DCOL_MODE", 4)]
    assert gcs.fault_params("spsi", "drift:0.01", at_s=5)[-1] == ("FLT_SPSI_MODE", 2)
    with pytest.raises(ValueError, match="needs a value"):
        gcs.fault_params("su", "bias")
    with pytest.raises(ValueError, match="unknown fault"):
        gcs.fault_params("rotor", 1)
    with pytest.raises(ValueError, match="model faults only"):
        gcs.fault_params("dlat", "lock", ramp_s=2)


def test_register_adds_the_subcommands():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", default=gcs.DEFAULT_URL)
    register_vehicle_commands(ap.add_subparsers(dest="cmd", required=True))
    for argv in (["status"], ["param", "get", "SIM_SEED"], ["mission", "upload", "x.plan"],
                 ["fault", "--list"], ["fault", "xu", "-0.5", "--at", "3", "--ramp", "2"],
                 ["arm"], ["takeoff", "5"], ["start"], ["fly", "m.waypoints"], ["watch"],
                 ["record", "out.tlog", "--duration", "2"]):
        args = ap.parse_args(argv)
        assert callable(args.func), argv


def test_fault_list_prints_every_fault(capsys):
    args = argparse.Namespace(connect="udpin:127.0.0.1:0", list=True, clear=None, name=None,
                              value=None, at=None, ramp=0.0)
    assert fault_cli.cmd_fault(args) == 0
    out = capsys.readouterr().out
    for key in gcs.FAULTS:
        assert key in out


# -- against the plant -------------------------------------------------------------------------

def test_param_get_and_set(plant):
    _, gs = plant
    assert gs.param.get("SIM_WIND_TLEN", PLANT_COMPID) == pytest.approx(50.0)
    held = gs.param.set("SIM_WIND_SPD", 3.5, PLANT_COMPID)
    assert held == pytest.approx(3.5)
    assert gs.param.get("sim_wind_spd", PLANT_COMPID) == pytest.approx(3.5)
    assert gs.param.set("SIM_WIND_SPD", 0, PLANT_COMPID) == 0.0
    with pytest.raises(KeyError, match="DOES_NOT_EXIST"):
        gs.param.get("SIM_NOPE", PLANT_COMPID)


def test_param_set_refused_raises_with_the_reason(plant):
    _, gs = plant
    with pytest.raises(ParamRefused) as err:
        gs.param.set("FLT_XU_VAL", 50.0, PLANT_COMPID)
    assert "out of range" in err.value.reason
    assert err.value.held == pytest.approx(0.0)
    with pytest.raises(ParamRefused, match="not one of"):
        gs.param.set("SIM_RATE_HZ", 333, PLANT_COMPID)
    with pytest.raises(ParamRefused, match="unknown parameter"):
        gs.param.set("SIM_NOPE", 1.0, PLANT_COMPID)


def test_param_list_is_complete(plant):
    _, gs = plant
    values = gs.param.get_all(PLANT_COMPID)
    assert len(values) == len(sim_params.TABLE)
    assert list(values) == sim_params.TABLE.names()


def test_param_save_load_round_trip(plant, tmp_path):
    _, gs = plant
    gs.param.set("SIM_WIND_TLEN", 120.0, PLANT_COMPID)
    path = tmp_path / "plant.parm"
    assert gs.param.save(path, PLANT_COMPID) == len(sim_params.TABLE)
    # The file is one the plant's own ParamStore reads without a warning
    store = ParamStore(sim_params.TABLE)
    assert store.load_file(path) == []
    assert store["SIM_WIND_TLEN"] == pytest.approx(120.0)
    assert store["SIM_RATE_HZ"] == 1000
    # Change the vehicle, load the file back: the saved value returns
    gs.param.set("SIM_WIND_TLEN", 80.0, PLANT_COMPID)
    done, problems = gs.param.load(path, PLANT_COMPID)
    assert (done, problems) == (1, [])
    assert gs.param.get("SIM_WIND_TLEN", PLANT_COMPID) == pytest.approx(120.0)
    gs.param.set("SIM_WIND_TLEN", 50.0, PLANT_COMPID)


def test_param_show_describes_from_the_table(plant, capsys):
    _, gs = plant
    gs.param.set("SIM_WIND_SPD", 2.5, PLANT_COMPID)
    text = gs.param.show("SIM_WIND_SPD", fetch=True)
    assert capsys.readouterr().out.strip() == text
    assert "= 2.5 [0, 30] m/s" in text and "steady wind speed" in text
    assert "no description" in gs.param.show("NOPE_PARAM", echo=False)
    gs.param.set("SIM_WIND_SPD", 0, PLANT_COMPID)


def test_fault_sets_the_flt_parameters(plant):
    _, gs = plant
    gs.faults.inject("xu", -0.4, at_s=3.0, ramp_s=2.0)
    assert gs.param.get("FLT_XU_VAL", PLANT_COMPID) == pytest.approx(-0.4)
    assert gs.param.get("FLT_XU_T", PLANT_COMPID) == pytest.approx(3.0)
    assert gs.param.get("FLT_XU_RAMP", PLANT_COMPID) == pytest.approx(2.0)
    assert gs.param.get("FLT_XU_EN", PLANT_COMPID) == 1
    gs.faults.inject("dcol", "hardover:-0.5")
    assert gs.param.get("FLT_DCOL_MODE", PLANT_COMPID) == 2
    assert gs.param.get("FLT_DCOL_VAL", PLANT_COMPID) == pytest.approx(-0.5)
    assert gs.param.get("FLT_DCOL_T", PLANT_COMPID) == -1
    gs.faults.inject("sphi", "freeze", at_s=1.5)
    assert gs.param.get("FLT_SPHI_MODE", PLANT_COMPID) == 3
    assert gs.param.get("FLT_SPHI_T", PLANT_COMPID) == pytest.approx(1.5)
    for name in ("xu", "dcol", "sphi"):
        gs.faults.clear(name)
    assert gs.param.get("FLT_XU_EN", PLANT_COMPID) == 0
    assert gs.param.get("FLT_DCOL_MODE", PLANT_COMPID) == 0
    assert gs.param.get("FLT_SPHI_MODE", PLANT_COMPID) == 0


def test_command_long_results(plant):
    _, gs = plant
    reboot = mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
    assert gs.command_long(reboot, 1, component=PLANT_COMPID) == mavlink.MAV_RESULT_ACCEPTED
    assert gs.command_long(reboot, 2, component=PLANT_COMPID) == mavlink.MAV_RESULT_DENIED
    arm = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    assert gs.command_long(arm, 1, component=PLANT_COMPID) == mavlink.MAV_RESULT_UNSUPPORTED
    with pytest.raises(gcs.CommandFailed, match="UNSUPPORTED"):
        gs.command(arm, 1, component=PLANT_COMPID)


def test_tlog_recorder_reads_back(plant, tmp_path):
    _, gs = plant
    path = tmp_path / "flight.tlog"
    with gs.telemetry.record(path) as rec:
        gs.param.get_all(PLANT_COMPID)
    assert rec.count >= len(sim_params.TABLE)
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    try:
        names = set()
        while (m := log.recv_match(type="PARAM_VALUE")) is not None:
            names.add(m.param_id)
            assert m.get_srcComponent() == PLANT_COMPID
            assert math.isfinite(m._timestamp)
    finally:
        log.close()
    assert names == set(sim_params.TABLE.names())


def test_param_cli_against_the_plant(plant, capsys):
    port, _ = plant
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect")
    register_vehicle_commands(ap.add_subparsers(dest="cmd", required=True))
    url = f"udpout:127.0.0.1:{port}"
    args = ap.parse_args(["--connect", url, "param", "get", "SIM_CRASH_VZ", "--sysid", "1"])
    assert args.func(args) == 0
    assert "SIM_CRASH_VZ" in capsys.readouterr().out
    args = ap.parse_args(["--connect", url, "param", "set", "FLT_AC_VAL", "99", "--sysid", "1"])
    assert args.func(args) == 1
    assert "out of range" in capsys.readouterr().err
    args = ap.parse_args(["--connect", url, "fault", "alon", "0.2", "--at", "7", "--sysid", "1"])
    assert args.func(args) == 0
    assert "FLT_ALON_EN" in capsys.readouterr().out
    _, gs = plant
    assert gs.param.get("FLT_ALON_T", PLANT_COMPID) == pytest.approx(7.0)
    args = ap.parse_args(["--connect", url, "fault", "--clear", "alon", "--sysid", "1"])
    assert args.func(args) == 0
    assert gs.param.get("FLT_ALON_EN", PLANT_COMPID) == 0
