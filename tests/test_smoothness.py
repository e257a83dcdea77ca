"""Smooth commands (issue 13): every command's rms change per cycle under 0.01 of its travel in
the nominal flight, with the path followed as before; the pieces: guidance's blended corners
and jerk-limited command (autopilot.scurve, WPNAV_JERK, WPNAV_ACCEL_C) and the gain of the
MPC's disturbance estimate on the horizontal velocities (CoreConfig.disturbance_gain_xy,
MPC_DIST_GAIN_XY) in nominal flight.

tests/bench/bench_smoothness.py measures whole flights at every nominal speed, calm and windy,
and (--sources) where the chatter comes from; this keeps the short version: the shipped
nominal flight whole, and its steady climb, where the commands move only by what the
navigation noise makes them, at the smooth gain and at the old one.
"""

from __future__ import annotations

import dataclasses
import math
import socket

import numpy as np
import pytest

from autopilot import ap_params
from autopilot.core_config import SMOOTH_DISTURBANCE_GAIN_XY
from autopilot.lib.model import S
from autopilot.lib.params import ParamStore
from autopilot.mpc import DEFAULT_DISTURBANCE_GAIN
from autopilot.vehicle import Vehicle
from gcs_tools import scenario

SMOOTH_GAIN = SMOOTH_DISTURBANCE_GAIN_XY  # the smooth setting (opt-in) in nominal flight
CLIMB = (3.5, 8.0)  # s: the nominal mission's steady climb (bench_smoothness's window)


def _climb(gain: float) -> tuple[np.ndarray, float]:
    """The nominal double circle at 2 m/s, flown for 10 s in process: the rms change per cycle
    of each command in the climb (fractions of the [-1, 1] travel), and the rms path error."""
    scn = scenario.load("nominal")
    assert scn.mission["speed_mps"] == 2.0
    scn = dataclasses.replace(scn, duration_s=10.0,
                              core={**scn.core, "disturbance_gain_xy": gain})
    rec: list = []
    m = scenario.run_inproc(scn, record=rec)
    t = np.array([r[0] for r in rec])
    u = np.array([r[2].command.u for r in rec])
    climb = (t >= CLIMB[0]) & (t <= CLIMB[1])
    assert climb.sum() > 200
    return np.sqrt(np.mean(np.diff(u[climb], axis=0) ** 2, axis=0)), m["rms_path_error_m"]


@pytest.mark.inproc
@pytest.mark.timeout(900)
def test_every_command_moves_under_a_hundredth_of_its_travel_per_cycle_in_the_nominal_flight():
    """The shipped nominal flight (the double circle at 2 m/s) with the smooth gain
    (MPC_DIST_GAIN_XY 0.02), airborne: the rms change per 20 ms cycle of d_lat, d_lon, d_ped
    and d_col each under 0.01 of the [-1, 1] travel (0.019/0.022/0.006/0.010 with the corners
    flown as kinks at the default gain; 0.015/0.018/0.005/0.009 blended at the default gain),
    the path followed as well as then (rms 0.04 m, max 0.14 m; 0.05 / 0.13 now)."""
    scn = scenario.load("nominal")
    scn = dataclasses.replace(scn, core={**scn.core, "disturbance_gain_xy": SMOOTH_GAIN})
    rec: list = []
    m = scenario.run_inproc(scn, record=rec)
    assert m["passed"], m["failures"]
    assert m["faults_reported"] == [] and m["sensor_fault_first_s"] is None
    u = np.array([r[2].command.u for r in rec if -r[1].pos_ned_m[2] > 0.5])
    assert len(u) > 4000
    steps = np.sqrt(np.mean(np.diff(u, axis=0) ** 2, axis=0))
    assert np.all(steps < 0.01), steps
    assert m["rms_path_error_m"] <= 0.06 and m["max_path_error_m"] <= 0.2, m


@pytest.mark.inproc
def test_the_smooth_gain_is_smoother_than_the_old_one_in_the_climb():
    smooth, path_smooth = _climb(SMOOTH_GAIN)
    old, path_old = _climb(DEFAULT_DISTURBANCE_GAIN)
    # the smooth gain: every command moves less than 0.01 of its travel per cycle, rms ...
    assert np.all(smooth < 0.01), smooth
    # ... where at the old gain the cyclics move a quarter as much again (the velocity noise
    # through the disturbance estimate)
    assert np.all(old[:2] > 1.25 * smooth[:2]), (old, smooth)
    # and the path is followed as well (the climb's lateral error is the navigation noise's)
    assert path_smooth <= 1.05 * path_old, (path_smooth, path_old)


def _vehicle(store: ParamStore, port: int) -> Vehicle:
    return Vehicle(store, plant=("127.0.0.1", port), gcs_urls=(f"udpout:127.0.0.1:{port}",),
                   lockstep=True, mission_path=None, home=(28.0587, -82.4139, 10.0),
                   log=lambda s: None)


def _close(v: Vehicle) -> None:
    for g in v.gcs:
        g.link.close()
    v.plant.close()


@pytest.mark.inproc
def test_mpc_dist_gain_xy_reaches_the_controller_in_flight_and_a_bad_value_changes_nothing():
    wire = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a plant and a GCS that never talk
    wire.bind(("127.0.0.1", 0))
    port = wire.getsockname()[1]
    store = ParamStore(ap_params.TABLE, None)
    assert store["MPC_DIST_GAIN_XY"] == DEFAULT_DISTURBANCE_GAIN  # the default
    other = SMOOTH_GAIN
    smooth = np.full(13, DEFAULT_DISTURBANCE_GAIN)
    smooth[[S.u, S.v]] = other  # the horizontal velocities' rows, the others as they were
    vehicles = [_vehicle(store, port)]
    try:
        v = vehicles[0]
        assert v.core.mpc.disturbance_gain == DEFAULT_DISTURBANCE_GAIN
        prob = v.core.mpc.solver
        assert store.set("MPC_DIST_GAIN_XY", other).ok
        assert v.core.config.disturbance_gain_xy == other
        # the core's next cycle flies it in nominal flight, the default while a fault is
        # suspected or in force
        np.testing.assert_array_equal(v.core._disturbance_gain(fault=False), smooth)
        assert v.core._disturbance_gain(fault=True) == DEFAULT_DISTURBANCE_GAIN
        assert v.core.mpc.solver is prob  # in flight: the same problem
        assert not store.set("MPC_DIST_GAIN_XY", 1.5).ok  # out of range: refused
        np.testing.assert_array_equal(v.core._disturbance_gain(fault=False), smooth)
        # a vehicle built with the parameter set starts with it
        vehicles.append(_vehicle(store, port))
        np.testing.assert_array_equal(vehicles[1].core.mpc.disturbance_gain, smooth)
        # the jerk-limited navigation's parameters reach guidance the same way
        assert v.guidance.config.cmd_jerk_mps3 == store["WPNAV_JERK"] == 2.0
        assert store.set("WPNAV_JERK", 5.0).ok and store.set("WPNAV_ACCEL_C", 2.0).ok
        assert v.guidance.config.cmd_jerk_mps3 == 5.0
        assert v.guidance.config.corner_accel_mps2 == 2.0
        assert not store.set("WPNAV_JERK", -1.0).ok and v.guidance.config.cmd_jerk_mps3 == 5.0
    finally:
        for v in vehicles:
            _close(v)
        wire.close()


@pytest.mark.inproc
def test_the_smooth_gain_gives_way_while_a_fault_is_suspected():
    """Fault case 1 in 3 m/s of wind (Xu -> 3 at 5 s, found in about a second): the horizontal
    disturbance estimate is what holds the path until Xu is identified. With the smooth gain
    held through the fault the vehicle left the path by 4.1 m (the criterion is 3 m); the
    core flies the default gain while the fault is suspected or in force, and the path is held
    as at the default."""
    scn = scenario.load("fault-case-1-wind")
    scn = dataclasses.replace(scn, core={**scn.core, "disturbance_gain_xy": SMOOTH_GAIN})
    gains: list = []
    m = scenario.run_inproc(scn, on_core=lambda core: gains.append(core))
    assert m["passed"], m["failures"]
    assert m["faults_reported"] == ["Xu"] and m["max_path_error_m"] < 0.5
    # (and the core is back on the default gain: the fault is in force at the end)
    assert gains[0].mpc.disturbance_gain == DEFAULT_DISTURBANCE_GAIN


@pytest.mark.inproc
def test_a_scenarios_guidance_field_reaches_the_flight_and_a_bad_one_is_refused():
    """The scenario's guidance overrides (GuidanceConfig fields) are what run_inproc's guidance
    flies: the nominal flight's first 25 s (the climb and the circle's start at 2 m/s) without
    navigation noise, its corners flown as kinks and the command's jerk unlimited
    (corner_blend_m 0, WPNAV_JERK 0), moves the cyclics several times as much per cycle as at
    the default (the 15 degree kinks' steps); an unknown field or a bad value is refused when
    the scenario is read."""
    quiet = dict.fromkeys(("U", "V", "W", "P", "Q", "R", "PHI", "THE", "PSI", "N", "E", "D"),
                          0.0)

    def cyclic_steps(guidance: dict) -> np.ndarray:
        scn = dataclasses.replace(scenario.load("nominal"), duration_s=25.0, guidance=guidance,
                                  noise=quiet)
        rec: list = []
        scenario.run_inproc(scn, record=rec)
        u = np.array([r[2].command.u for r in rec if r[0] > 12.0])  # on the circle
        return np.sqrt(np.mean(np.diff(u, axis=0) ** 2, axis=0))[:2]

    kinks, smooth = cyclic_steps({"corner_blend_m": 0.0, "cmd_jerk_mps3": 0.0}), cyclic_steps({})
    assert np.all(kinks > 3.0 * smooth), (kinks, smooth)
    base = scenario.load("nominal")
    d = {f: getattr(base, f) for f in base.__dataclass_fields__}
    for bad in ({"cmd_jerk": 2.0}, {"cmd_jerk_mps3": -1.0}, {"cmd_jerk_mps3": math.nan},
                {"cmd_jerk_mps3": "2"}, {"yaw_mode": "north"}, [("cmd_jerk_mps3", 2.0)]):
        with pytest.raises(ValueError, match="guidance"):
            scenario.Scenario.from_dict({**d, "guidance": bad})
