"""Jobs: one flight each, and :func:`run_job`, which flies one.

A :class:`Job` is a scenario shipped in gcs_tools/scenarios, a controller and overrides of the
mission speed, the fault, the duration, the wind and the flight core's settings.
:func:`run_job` flies it with ``scenario.run_inproc`` seeded from the scenario's seed (or the
job's), so the same job always gives the same result, wherever it runs (the backends pickle
it, and ``run_job`` by its module path).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from autopilot.lib.model import VEL_RATES
from gcs_tools import scenario
from gcs_tools.report.flights.cases import MARGIN_MAX_PATH_M
from gcs_tools.report.flights.watch import SurvivalWatch

TRACE_EVERY = 5  # keep every 5th cycle of a trace (10 Hz)


@dataclass(frozen=True)
class Job:
    """One flight: a shipped scenario, a controller, and overrides."""

    scenario: str
    controller: str
    speed_mps: float | None = None  # mission speed override
    fault_value: float | None = None  # the scenario's (first) fault, with this value
    window_s: float | None = None  # stop this long after the fault (None: the scenario's)
    duration_s: float | None = None
    trace: bool = False
    seed: int | None = None  # None: the scenario's seed
    watch: bool = False  # a margin run: end it as soon as its outcome is certain (SurvivalWatch)
    wind: tuple[tuple[str, float], ...] = ()  # the scenario's wind replaced (its keys); () keeps it
    core: tuple[tuple[str, Any], ...] = ()  # CoreConfig overrides on top of the scenario's


def make_scenario(job: Job) -> scenario.Scenario:
    scn = scenario.load(job.scenario)
    if job.speed_mps is not None and scn.mission:
        base = float(scn.mission.get("speed_mps", job.speed_mps))
        scn.mission = {**scn.mission, "speed_mps": float(job.speed_mps)}
        # a slower mission takes longer: leave it the same margin over its length
        scn.duration_s *= max(1.0, base / float(job.speed_mps))
    if job.fault_value is not None:
        scn.faults = [{**scn.faults[0], "value": float(job.fault_value)}] + scn.faults[1:]
    if job.duration_s is not None:
        scn.duration_s = float(job.duration_s)
    if job.wind:
        scn.wind = dict(job.wind)
        scenario.wind_config(scn.wind, f"job {job.scenario!r}")  # refused here if out of range
    if job.core:
        scn.core = {**scn.core, **dict(job.core)}
    if job.window_s is not None and scn.faults:
        scn.duration_s = min(scn.duration_s, scn.faults[0]["at_s"] + job.window_s)
    return scn


def run_job(job: Job) -> dict[str, Any]:
    """Fly one job; its metrics, plus a compact 10 Hz trace if job.trace."""
    scn = make_scenario(job)
    rec: list | None = [] if job.trace else None
    stop = SurvivalWatch(scn, job.controller, MARGIN_MAX_PATH_M) if job.watch else None
    m = scenario.run_inproc(scn, controller=job.controller, seed=job.seed, record=rec,
                            stop=stop)
    m["job"] = asdict(job)
    m["duration_s"] = scn.duration_s
    if rec:
        rows = rec[::TRACE_EVERY]
        out0 = rows[0][2]
        m["trace"] = {
            "t": np.array([r[0] for r in rows]),
            "pos": np.array([r[1].pos_ned_m for r in rows]),
            "psi": np.array([r[1].psi_rad for r in rows]),
            "y": np.array([np.asarray(r[1].x)[VEL_RATES] for r in rows]),  # ft/s, rad/s
            "sp": np.array([[r[2].setpoint.u_fps, r[2].setpoint.v_fps, r[2].setpoint.w_fps,
                             r[2].setpoint.r_radps] for r in rows]),
            "theta": np.array([r[2].estimate.theta for r in rows]),
            "theta_std": np.array([r[2].estimate.theta_std for r in rows]),
            "theta_names": tuple(out0.estimate.theta_names),
            "cmd": np.array([r[2].command.u for r in rows]),
        }
    return m


def mission_path(scn_name: str, speed: float | None = None) -> np.ndarray:
    """The (N, 3) NED path of a scenario's mission."""
    scn = make_scenario(Job(scn_name, "fta-mpc", speed_mps=speed))
    return scenario.build_mission(scn).path_ned_m()
