"""Sensor faults told apart from helicopter faults: the kinematic consistency check
(autopilot.nav_check) on synthetic data, then in flight (in process and through the processes)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from autopilot.lib.frames import body_to_ned
from autopilot.nav_check import CHANNELS, NavCheck
from gcs_tools import scenario

DT = 0.02


def _flight(rng: np.random.Generator, seconds: float, fault=None):
    """A helicopter on a turning, climbing path (exact kinematics) read by noisy sensors
    (the plant's default noise). fault(t, y) may alter the readings
    [u v w p q r phi th psi N E D]."""
    pos = np.zeros(3)
    psi = 3.0  # near the wrap at +-pi: the heading crosses it
    nc = NavCheck()
    out = []
    sig = np.array([0.05] * 3 + [0.005] * 3 + [0.002, 0.002, 0.005] + [0.05, 0.05, 0.1])
    for k in range(int(seconds / DT)):
        t = k * DT
        vb = np.array([2.0 + math.sin(0.3 * t), 0.3 * math.cos(0.5 * t), -0.5])
        # the plant's kinematics: phi' = p, theta' = q (Mettler's linearisation), and
        # psi' = (q sin phi + r cos phi) / cos theta
        phi, th = 0.2 * math.sin(0.5 * t), 0.03 * math.cos(0.1 * t)
        pqr = np.array([0.1 * math.cos(0.5 * t), -0.003 * math.sin(0.1 * t), 0.2])
        psi_dot = (pqr[1] * math.sin(phi) + pqr[2] * math.cos(phi)) / math.cos(th)
        y = np.concatenate([vb, pqr, [phi, th, psi], pos]) + sig * rng.standard_normal(12)
        if fault is not None:
            y = fault(t, y)
        y[8] = (y[8] + math.pi) % (2 * math.pi) - math.pi
        out.append(nc.update(t, y[0:3], y[3:6], y[6:9], y[9:12]))
        # exact kinematics to the next sample (fine sub-steps)
        for _ in range(20):
            pos = pos + DT / 20 * (body_to_ned(phi, th, psi) @ vb)
            psi += DT / 20 * psi_dot
    return out


def test_consistent_sensors_are_not_flagged_and_the_heading_wraps():
    hs = _flight(np.random.default_rng(1), 120.0)
    assert not any(h.inconsistent for h in hs)
    means = np.array([h.mean_nis for h in hs if math.isfinite(h.mean_nis)])
    assert 4.0 < means.mean() < 8.0  # chi-square, 6 dof (a little under: noise margin)


@pytest.mark.parametrize("channel,mode,value,worst", [
    (0, "bias", 1.5, {"N", "E"}),  # u reading +1.5 m/s
    (0, "bias", 0.5, {"N", "E"}),
    (9, "freeze", 0.0, {"N"}),  # north position stuck while moving
    (11, "drift", 1.0, {"D"}),  # down position drifting 1 m/s
    (6, "freeze", 0.0, {"PHI"}),  # roll reading stuck while it changes
])
def test_sensor_faults_are_flagged_within_two_seconds(channel, mode, value, worst):
    frozen = {}

    def fault(t, y):
        if t < 10.0:
            return y
        y = y.copy()
        if mode == "bias":
            y[channel] += value
        elif mode == "drift":
            y[channel] += value * (t - 10.0)
        else:
            y[channel] = frozen.setdefault(channel, y[channel])
        return y

    hs = _flight(np.random.default_rng(2), 30.0, fault)
    assert not any(h.inconsistent for h in hs if h.t_s < 10.0)
    first = next(h for h in hs if h.inconsistent)
    assert 10.0 <= first.t_s <= 12.0, first
    assert first.changed and first.worst in worst, first
    assert first.worst in CHANNELS


def test_non_finite_readings_are_skipped():
    nc = NavCheck()
    nan3 = [math.nan] * 3
    for k in range(100):
        h = nc.update(k * DT, [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0])
        bad = nc.update(k * DT + 0.01, nan3, [0, 0, 0], [0, 0, 0], [0, 0, 0])
        assert math.isnan(bad.nis) and not bad.inconsistent
    assert not h.inconsistent and math.isfinite(h.mean_nis)


@pytest.mark.timeout(300)
def test_a_velocity_bias_is_a_sensor_fault_not_an_xu_fault():
    """In flight: the u reading's 1.5 m/s bias is flagged and no parameter fault is reported;
    without the check, the same flight reports a (false) Xu fault."""
    scn = dataclasses.replace(scenario.load("sensor-bias-u"), duration_s=60.0)
    m = scenario.run_inproc(scn)
    assert m["passed"], m["failures"]
    assert not m["crashed"]
    assert 0.0 <= m["sensor_fault_detected_s"] <= 2.0
    assert m["faults_reported"] == []
    assert abs(m["params"]["Xu"]["final"] - m["params"]["Xu"]["truth"]) < 0.1

    blind = dataclasses.replace(scn, core={**scn.core, "nav_check": False})
    b = scenario.run_inproc(blind)
    assert b["sensor_fault_first_s"] is None
    assert "Xu" in b["faults_reported"], b["faults_reported"]


@pytest.mark.timeout(300)
def test_a_frozen_position_reading_is_flagged():
    m = scenario.run_inproc(scenario.load("sensor-freeze-n"))
    assert m["passed"], m["failures"]
    assert 0.0 <= m["sensor_fault_detected_s"] <= 2.0


@pytest.mark.timeout(300)
def test_a_velocity_bias_injected_over_mavlink_is_reported_as_a_sensor_fault():
    """The same through heli-sitl and heli-autopilot: the bias set by PARAM_SET (FLT_SU_*)
    through the routing; the vehicle says so by STATUSTEXT and reports no parameter fault."""
    scn = dataclasses.replace(scenario.load("sensor-bias-u"), duration_s=50.0)
    m = scenario.run_mavlink(scn)
    assert not m["crashed"], m["crash_reason"]
    assert m["sensor_fault_detected_s"] is not None
    assert 0.0 <= m["sensor_fault_detected_s"] <= 2.0, m["sensor_fault_detected_s"]
    assert m["faults_reported"] == [], m["faults_reported"]
