"""A command that takes effect late (real time: computing and link delay) and its compensation.

In real time a command computed from the measurement at t reaches the plant some time d later
and is held from then; the plant reports what it held (the filter predicts with that), and
``FlightCore.step(lead_s=d)`` plans from the state predicted to t + d (``predict_ahead``).
Given the double circle flown in process with every command applied d late, When the core is
told the delay, Then it follows the path clearly better than when it is told nothing.
The vehicle measures d from the plant's reports of what it held (``CommandLatency``).
"""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest
from scipy.linalg import expm

from autopilot.core import CoreConfig, FlightCore, predict_ahead
from autopilot.guidance import Guidance
from autopilot.lib import model
from autopilot.messages import Measurement
from autopilot.mission import _point_to_polyline
from autopilot.vehicle.plant import CommandLatency
from gcs_tools import scenario
from sitl.plant import NavSensor, Plant, PlantConfig
from sitl.sim_params import DEFAULT_NOISE


def test_predict_ahead_is_the_exact_solution_of_the_linear_model():
    p = model.load("hover")
    A, B = model.system_matrices(p)
    rng = np.random.default_rng(4)
    x, u = rng.normal(size=model.NX) * 0.1, rng.normal(size=model.NU) * 0.05
    for dt in (0.004, 0.01, 0.02, 0.05):
        aug = np.zeros((model.NX + model.NU, model.NX + model.NU))
        aug[:model.NX, :model.NX], aug[:model.NX, model.NX:] = A, B
        E = expm(aug * dt)
        exact = E[:model.NX, :model.NX] @ x + E[:model.NX, model.NX:] @ u
        np.testing.assert_allclose(predict_ahead(x, u, A, B, dt), exact, rtol=0, atol=1e-5)


def test_command_latency_is_read_from_the_plants_reports_of_what_it_held():
    lat = CommandLatency()
    u1, u2 = np.array([0.1, 0.2, 0.3, 0.4]), np.array([0.2, 0.2, 0.3, 0.4])
    lat.echoed(1_000_000, np.zeros(4))
    lat.sent(1_000_000, u1)  # computed from the state at 1.00 s
    lat.echoed(1_010_000, np.zeros(4))  # too late for the interval ending at 1.01 s
    lat.echoed(1_020_000, u1)  # held from 1.01 s on: 10 ms late
    assert lat.lead_s() == pytest.approx(0.010)
    lat.sent(1_020_000, u2)
    lat.echoed(1_030_000, u2)  # in time for the next interval: no delay
    assert lat.lead_s() == pytest.approx(0.005)
    lat.sent(1_040_000, u2)  # the same command again tells nothing
    lat.echoed(1_050_000, u2)
    assert list(lat.delays_s) == pytest.approx([0.010, 0.0])


def _fly_delayed(delay_s: float, lead: bool, duration_s: float = 45.0) -> dict:
    """The nominal double circle in process, every command held from delay_s after the
    measurement it was computed from (the one before held until then), the filter told what
    was held (as the vehicle tells it from the plant's reports)."""
    scn = scenario.load("nominal")
    nominal = model.load(scn.model)
    s_rng, w_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(scn.seed).spawn(2))
    plant = Plant(nominal, PlantConfig(home_lat_deg=scenario.HOME[0],
                                       home_lon_deg=scenario.HOME[1],
                                       home_alt_m=scenario.HOME[2]), rng=w_rng)
    noise = dict(DEFAULT_NOISE)
    noise.update(scn.noise)
    sensor = NavSensor([noise[k] for k in DEFAULT_NOISE], plant.faults, s_rng)
    core = FlightCore(nominal, CoreConfig(rate_hz=scn.rate_hz, **scn.core))
    mission = scenario.build_mission(scn)
    assert mission is not None
    guidance = Guidance(mission)
    assert guidance.start()[0]
    poly = mission.path_ned_m()
    dt_us = int(round(1e6 / scn.rate_hz))
    d_us = int(round(delay_s * 1e6))
    held = np.zeros(4)
    queue: deque[tuple[int, np.ndarray]] = deque()  # (when it takes effect, command)
    pieces: list[tuple[float, np.ndarray]] = []  # what was held since the last cycle
    errors = []
    while plant.s.t_us < duration_s * 1e6:
        truth = plant.truth()
        if truth.crashed:
            break
        t = truth.t_s
        nav = sensor.measure(truth)
        meas = Measurement.from_si(t, nav.vel_body_mps, nav.rates_radps, nav.euler_rad,
                                   nav.pos_ned_m)
        sp, status = guidance.update(t, nav.pos_ned_m, nav.vel_ned_mps, nav.euler_rad,
                                     truth.on_ground)
        errors.append(float(_point_to_polyline(truth.pos_ned_m[None, :], poly)[0]))
        near = nav.pos_ned_m[2] > -3.0 or status.phase in ("land", "land_approach", "idle")
        out = core.step(meas, sp, landed=truth.on_ground, excite=not near,
                        applied=pieces or None, lead_s=delay_s if lead else 0.0)
        pieces = []
        queue.append((truth.t_us + d_us, out.command.u))
        t_end = truth.t_us + dt_us
        while plant.s.t_us < t_end:  # the plant holds each command from when it arrives
            nxt = min(queue[0][0], t_end) if queue else t_end
            if nxt > plant.s.t_us:
                plant.advance(nxt - plant.s.t_us)
                pieces.append((plant.s.t_us * 1e-6, held))
            if queue and queue[0][0] <= plant.s.t_us:
                held = queue.popleft()[1]
                plant.set_command(held, True)
    pe = np.array(errors)
    return {"crashed": plant.s.crashed, "rms_m": float(np.sqrt(np.mean(pe ** 2))),
            "max_m": float(pe.max())}


def test_a_late_command_is_planned_for_the_time_it_takes_effect():
    """Every command held from 60 ms after its measurement (three control periods), the double
    circle's first 30 s: predicted across the delay, the path is followed about twice as
    closely as when the core plans from the measurement's time (measured: rms 0.147 -> 0.062 m,
    max 0.36 -> 0.16 m; at 40 ms the smoothed guidance leaves little to gain: 0.061 -> 0.058)."""
    late = _fly_delayed(0.060, lead=False, duration_s=30.0)
    compensated = _fly_delayed(0.060, lead=True, duration_s=30.0)
    assert not compensated["crashed"]
    assert late["crashed"] or compensated["max_m"] < 0.7 * late["max_m"]
    assert late["crashed"] or compensated["rms_m"] < 0.8 * late["rms_m"]
