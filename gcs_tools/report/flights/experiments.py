"""The experiments: what a run flies (:func:`plan`), and each experiment's share of the section
from its flights (:class:`Part`: the numbers for report.json, the Markdown, the files written):
the nominal double circle (figures 52-56), the stability tests (6.2, figures 57-59), passive
robustness (Xu = +0.3, figures 60-64), fault cases 1-4 (6.4, figures 65-89) and the fault
margins against mission speed."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.core import CoreConfig
from autopilot.hinf import HinfController, LoopShape, xu_limit
from autopilot.lib import model
from autopilot.mpc import AdaptiveMPC, discretise
from gcs_tools import scenario
from gcs_tools.report.flights import figures, tables
from gcs_tools.report.flights.cases import (
    CASES,
    CONTROLLERS,
    FULL_STEPS,
    HINF_SLOW_SCALE,
    NOMINAL_CONTROLLERS,
    PASSIVE_CONTROLLERS,
    QUICK_WINDOW_S,
    SCENARIO_SPEED,
    SPEEDS_FULL,
    XU_SWEEP_CONTROLLERS,
    XU_SWEEP_FULL,
    XU_SWEEP_QUICK,
    case_of,
)
from gcs_tools.report.flights.jobs import Job, mission_path
from gcs_tools.report.flights.margins import Bisection, CampaignResult
from gcs_tools.report.flights.watch import survived

# the H-infinity design's crossovers scaled by these for the table of its linear Xu limit
HINF_BANDWIDTH_SCALES = (0.15, 0.25, 0.5, 0.75, 1.0)

# -- what a run flies ----------------------------------------------------------------------------


def plan(quick: bool, speeds: tuple[float, ...] = SPEEDS_FULL) -> dict[str, Any]:
    """What a run flies (the job lists and the bisections)."""
    nominal = [Job("nominal", c, trace=True) for c in NOMINAL_CONTROLLERS]
    stability = [Job(f"stability-{i}", "fta-mpc", trace=True) for i in (1, 2, 3)]
    window = QUICK_WINDOW_S if quick else None
    passive = [Job("passive-xu", c, trace=True, window_s=window) for c in PASSIVE_CONTROLLERS]
    # 6.3's sweep: each run ended once it has failed (a crash, or 5 m off the path)
    sweep = [Job("passive-xu", c, fault_value=v, window_s=window, watch=True)
             for v in (XU_SWEEP_QUICK if quick else XU_SWEEP_FULL) for c in XU_SWEEP_CONTROLLERS]
    slow_core = (("hinf_bandwidth", HINF_SLOW_SCALE),)
    sweep += [Job("passive-xu", "hinf", window_s=window, watch=True, core=slow_core)]
    if not quick:
        sweep += [Job("nominal", "hinf", core=slow_core)]
    cases = (3,) if quick else (1, 2, 3, 4)
    ctrls = ("fta-mpc", "mpc") if quick else CONTROLLERS
    faults = [Job(CASES[k]["scenario"], c, trace=True) for k in cases for c in ctrls]
    if quick:  # windowed survival (40 s after the fault), no ceiling: a CI-sized search
        bis = [Bisection(1, c, 0.5, CASES[1]["ok"], CASES[1]["bad"], 2, 40.0)
               for c in ("fta-mpc", "mpc")]
    else:  # fastest (cheapest) first; the oracle's search before the others' it seeds; at
        # the scenarios' own speed the dissertation's value first (its fault-case flight)
        bis = [Bisection(k, c, s, CASES[k]["ok"], CASES[k]["bad"], FULL_STEPS, None,
                         tol=CASES[k]["tol"], log=CASES[k]["log"],
                         guesses=[CASES[k]["diss"]] if s == SCENARIO_SPEED else [])
               for s in sorted(speeds, reverse=True) for c in CONTROLLERS[::-1]
               for k in CASES]
    return {"nominal": nominal, "stability": stability, "passive": passive, "sweep": sweep,
            "faults": faults,
            "cases": cases, "controllers": ctrls, "bisections": bis,
            "speeds": sorted({b.speed_mps for b in bis})}


def fixed_flights(p: dict[str, Any]) -> list[Job]:
    """The plan's flights other than the margin searches, in the order their results come (the
    fault cases last: the campaign reuses them as margin probes by their place at the end)."""
    return p["nominal"] + p["stability"] + p["passive"] + p.get("sweep", []) + p["faults"]


@dataclass
class Flown:
    """The fixed flights' results, by experiment."""

    nominal: dict[str, dict]  # controller -> metrics
    stability: dict[str, dict]  # scenario -> metrics
    passive: dict[str, dict]  # controller -> metrics
    faults: dict[int, dict[str, dict]]  # case -> controller -> metrics
    sweep: dict[float, dict[str, dict]] = field(default_factory=dict)  # Xu -> controller -> m
    slow: dict[str, dict] = field(default_factory=dict)  # the slow hinf: scenario -> metrics


def sort_results(p: dict[str, Any], results: list[dict[str, Any]]) -> Flown:
    """The results of fixed_flights(p), in that order, by experiment."""
    it = iter(results)
    nom = {j.controller: next(it) for j in p["nominal"]}
    stab = {j.scenario: next(it) for j in p["stability"]}
    pas = {j.controller: next(it) for j in p["passive"]}
    sweep: dict[float, dict[str, dict]] = {}
    slow: dict[str, dict] = {}
    for j in p.get("sweep", []):
        if j.core:  # the slower H-infinity design
            slow[j.scenario] = next(it)
            continue
        assert j.fault_value is not None
        sweep.setdefault(j.fault_value, {})[j.controller] = next(it)
    fc: dict[int, dict[str, dict]] = {}
    for j in p["faults"]:
        fc.setdefault(case_of(j.scenario), {})[j.controller] = next(it)
    return Flown(nom, stab, pas, fc, sweep, slow)


# -- each experiment's share of the section ------------------------------------------------------

@dataclass
class Part:
    """One experiment's share of the section."""

    numbers: dict[str, Any]  # into flights.json and report.json
    md: list[str]  # Markdown lines
    files: list[str]  # written, relative to out_dir


def _path_rows(runs: dict[str, dict]) -> list[dict]:
    return [{"controller": c, "completed": m["completed"], "crashed": m["crashed"],
             "sim_s": m["sim_s"], "rms_path_error_m": m["rms_path_error_m"],
             "max_path_error_m": m["max_path_error_m"]} for c, m in runs.items()]


def nominal(out_dir: Path, nom: dict[str, dict], design: dict[str, Any]) -> Part:
    poly = mission_path("nominal")
    files = []
    for fn, f in (("flights_nominal_3d.png", lambda q: figures.fig_3d(q, poly, nom, "nominal")),
                  ("flights_nominal_uvwr.png", lambda q: figures.fig_uvwr(q, nom, "nominal")),
                  ("flights_nominal_xyzpsi.png",
                   lambda q: figures.fig_xyzpsi(q, poly, nom, "nominal"))):
        f(out_dir / fn)
        files.append(fn)
    rows = _path_rows(nom)
    tables.write_csv(out_dir / "flights_nominal.csv", rows)
    files.append("flights_nominal.csv")
    return Part({"nominal": rows, "hinf_design": design}, tables.nominal_md(rows, nom, design),
                files)


def settle_time(t: np.ndarray, norm: np.ndarray, level: float = 0.5) -> float | None:
    """The time from which the output norm stays at or below level (None: above it at the end)."""
    below = np.nonzero(norm > level)[0]
    return float(t[below[-1] + 1]) if below.size and below[-1] + 1 < len(norm) \
        else (0.0 if not below.size else None)


def stability(out_dir: Path, stab: dict[str, dict]) -> Part:
    figures.fig_stability(out_dir / "flights_stability.png", stab)
    rows = []
    for name, m in stab.items():
        tr = m["trace"]
        nrm = np.linalg.norm(tr["y"], axis=1)
        rows.append({"scenario": name, "initial_norm": float(nrm[0]),
                     "final_output_error": m["final_output_error"],
                     "settle_0p5_s": settle_time(tr["t"], nrm), "crashed": m["crashed"]})
    tables.write_csv(out_dir / "flights_stability.csv", rows)
    return Part({"stability": rows}, tables.stability_md(rows),
                ["flights_stability.png", "flights_stability.csv"])


def passive(out_dir: Path, pas: dict[str, dict], nom: dict[str, dict], quick: bool) -> Part:
    figures.fig_3d(out_dir / "flights_passive_3d.png", mission_path("nominal"), pas,
                   "passive robustness: Xu = +0.3")
    rows = _path_rows(pas)
    tables.write_csv(out_dir / "flights_passive.csv", rows)
    return Part({"passive": rows}, tables.passive_md(quick, pas, nom),
                ["flights_passive_3d.png", "flights_passive.csv"])


def xu_sweep(out_dir: Path, sweep: dict[float, dict[str, dict]], pas: dict[str, dict],
             quick: bool, design: dict[str, Any], slow: dict[str, dict]) -> Part:
    """Dissertation 6.3's claim, swept: the largest Xu each of the MPC and the H-infinity
    controller holds (passive robustness's Xu = +0.3 flight as the first value), and the
    H-infinity design's linear limit against its bandwidth."""
    runs = {0.3: {c: pas[c] for c in XU_SWEEP_CONTROLLERS if c in pas}}
    runs.update(sweep)
    rows = []
    for xu in sorted(runs):
        for c, m in runs[xu].items():
            rows.append({"xu": xu, "controller": c, "survived": survived(m),
                         "crashed": m["crashed"], "completed": m["completed"],
                         "sim_s": m["sim_s"], "rms_path_error_m": m["rms_path_error_m"],
                         "max_path_error_m": m["max_path_error_m"],
                         "stopped": m.get("stopped")})
    tables.write_csv(out_dir / "flights_xu_sweep.csv", rows)
    figures.fig_xu_sweep(out_dir / "flights_xu_sweep.png", rows)
    slow_rows = {n: {"scenario": n, "survived": survived(m), "crashed": m["crashed"],
                     "completed": m["completed"], "sim_s": m["sim_s"],
                     "rms_path_error_m": m["rms_path_error_m"],
                     "max_path_error_m": m["max_path_error_m"], "stopped": m.get("stopped")}
                 for n, m in slow.items()}
    return Part({"xu_sweep": rows, "hinf_slow": {"scale": HINF_SLOW_SCALE, **slow_rows}},
                tables.xu_sweep_md(quick, rows, design, slow_rows),
                ["flights_xu_sweep.csv", "flights_xu_sweep.png"])


def step_t90(ctrl: Any, params: model.R50Params, step_fps: float = 10.0,
             seconds: float = 4.0) -> float | None:
    """When a u step reaches 90 % under ``ctrl`` (anything with ``solve(x, u_prev, setpoint)``)
    on the exact-ZOH linear model (None: not within ``seconds``)."""
    Ad, Bd = discretise(*model.system_matrices(params), ctrl.dt)
    x, u = np.zeros(model.NX), np.zeros(model.NU)
    sp = np.array([step_fps, 0.0, 0.0, 0.0])
    for k in range(int(round(seconds / ctrl.dt))):
        u = ctrl.solve(x, u, sp).u
        x = Ad @ x + Bd @ u
        if x[model.S.u] >= 0.9 * step_fps:
            return (k + 1) * ctrl.dt
    return None


def hinf_design(scales: tuple[float, ...] = HINF_BANDWIDTH_SCALES) -> dict[str, Any]:
    """The H-infinity controller as the vehicle flies it (its weights, gamma and epsilon, the
    Xu its nominal linear loop holds) and the same design at lower crossovers: a few ms each."""
    nominal = model.load("hover")
    shape = LoopShape()
    ctrl = HinfController(nominal, dt=CoreConfig().dt, shape=shape)
    limits = []
    for k in scales:
        sh = shape.scaled(k)
        c = ctrl if k == 1.0 else HinfController(nominal, dt=ctrl.dt, shape=sh)
        limits.append({"scale": k, "crossover_radps": list(sh.crossover_radps),
                       "gamma_min": c.gamma_min, "epsilon_max": c.epsilon_max,
                       "xu_limit": xu_limit(c)})
    mpc = AdaptiveMPC(nominal, dt=ctrl.dt)
    return {"weights": shape.describe(), "gamma_min": ctrl.gamma_min,
            "t90_u_step_s": {"hinf": step_t90(ctrl, nominal), "mpc": step_t90(mpc, nominal)},
            "gamma": ctrl.design.gamma, "epsilon_max": ctrl.epsilon_max,
            "epsilon": ctrl.epsilon, "rate_hz": 1.0 / ctrl.dt,
            "spectral_radius": ctrl.closed_loop_spectral_radius(),
            "xu_limit": xu_limit(ctrl), "bandwidth": limits}


def fault_case_figures(out_dir: Path, case: int, scn: scenario.Scenario,
                       runs: dict[str, dict]) -> list[str]:
    """The case's 3D paths and responses, and the fta-mpc estimate; the files written."""
    pre = f"flights_case{case}"
    poly = mission_path(scn.name)
    f0 = scn.faults[0]
    figures.fig_3d(out_dir / f"{pre}_3d.png", poly, runs, f"fault case {case}")
    figures.fig_xyzpsi(out_dir / f"{pre}_response.png", poly, runs, f"fault case {case}",
                       u_too=True)
    files = [f"{pre}_3d.png", f"{pre}_response.png"]
    if "fta-mpc" in runs:
        figures.fig_theta(out_dir / f"{pre}_theta.png", case, runs["fta-mpc"], f0["at_s"],
                          f0["value"])
        files.append(f"{pre}_theta.png")
    return files


def fault_cases(out_dir: Path, fc: dict[int, dict[str, dict]]) -> Part:
    rows, lines, files = [], [], []
    for case, runs in fc.items():
        scn = scenario.load(CASES[case]["scenario"])
        f0 = scn.faults[0]
        for c, m in runs.items():
            conv = {n: m["params"][n]["converged_s"] for n in CASES[case]["show"]
                    if n in m["params"]}
            rows.append({"case": case, "controller": c, "completed": m["completed"],
                         "crashed": m["crashed"], "sim_s": m["sim_s"],
                         "rms_path_error_m": m["rms_path_error_m"],
                         "fault_detected_s": m["fault_detected_s"],
                         "converged_s": json.dumps(conv), "fault_value": f0["value"],
                         "dissertation_largest": CASES[case]["diss"]})
            lines.append(tables.fault_case_row(case, c, m, conv))
        files += fault_case_figures(out_dir, case, scn, runs)
    tables.write_csv(out_dir / "flights_fault_cases.csv", rows)
    files.append("flights_fault_cases.csv")
    return Part({"fault_cases": rows}, tables.fault_cases_md(lines, fc), files)


def margins(out_dir: Path, cres: CampaignResult, speeds, quick: bool) -> Part:
    bis = cres.bisections
    unfinished = {id(b) for b in cres.unfinished}
    mrows = [tables.margin_row(b, id(b) not in unfinished) for b in bis]
    tables.write_csv(out_dir / "flights_margins.csv", mrows)
    figures.fig_margins(out_dir / "flights_margins.png", mrows, speeds)
    return Part({"margins": mrows, "margin_validation": cres.validation},
                tables.margins_md(quick, bis, mrows, speeds, cres.validation, cres.unfinished),
                ["flights_margins.csv", "flights_margins.png"])
