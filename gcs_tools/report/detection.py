"""The detection campaign: how far the fault decision can be trusted, measured over a seeded
set of flights (precision, recall, false alarms per flight hour, detection delays,
identification times, the per-mission table).

A campaign is a list of :class:`Chain` flights drawn by :func:`plan` from one numpy Generator:

- nominal missions over the speed and wind grid (the double circle at 0.25-3 m/s; calm air, or
  a steady wind of 0-5 m/s from any direction with turbulence up to 1 m/s), each a take-off,
  the two loops and a landing, until ``nominal_s`` simulated seconds of them are drawn;
- fault missions: each kind (Xu, Ac, Alon, the collective's effectiveness ``col``) stepped at
  a random time of the mission to a value between half and the whole of its reference
  magnitude (:data:`MAGNITUDE`: the dissertation's fault cases 1, 3 and 4; for Alon, which has
  none, a change of its whole nominal value), in calm air and in wind.

The missions are shuffled and cut into chains of 1-4: the missions of a chain are flown one
after the other by one :class:`~autopilot.core.FlightCore` (a fresh plant each, its faults
gone, the estimator carried over as the vehicle carries it between missions), the first of each
chain, and the one after a crash (the simulation restarted), with a fresh estimator.
:func:`run_chain` flies one chain in process (the plant library and the flight core, lockstep,
simulation time); the chains run on the report's campaign
runner (:mod:`gcs_tools.report.flights.backends`: a local process pool or Ray).
:func:`run_mavlink_chain` flies a chain through heli-sitl and heli-autopilot instead (one launch,
the autopilot's estimator carried over; the plant's wind set and the last fault cleared between
missions), :func:`run_mavlink_mission` one mission with a fresh estimator.

Scoring (:func:`score`), per mission, from the reports the core raised (``FaultReport`` with
active=True) and the sensor check's flags (``NavHealth`` turning inconsistent):

- a fault report is *true* when a model fault is in force (at or after its onset) and the
  report names one of its parameters (:data:`FAULTED`; ``col``: Zcol or Ncol); every other
  fault report is *false* (nominal missions, before the onset, another parameter);
- precision = true reports / all fault reports; a fault mission is *named right* when it has a
  true report and no false one;
- recall = fault missions with a true report / fault missions; the delay is the first true
  report's time after the onset;
- false alarms per flight hour: false fault reports, and sensor reports (no sensor fault is
  injected, so every one is false), over the missions' flown time; also over the nominal
  missions alone;
- identification: per faulted parameter, the time after the onset from which the estimate
  stays within 10 % of the truth to the end of the mission (None: not there at the end). A
  crashed mission's identification is no success (its trace ends at the crash, often within
  10 % "from the onset"): it is counted apart, as crashed, and :func:`oracle_check` flies each
  crashed fault mission again with the oracle (the MPC told the true faulted model): a fault
  the oracle does not survive either is beyond the physical limit.

Everything is split calm / windy, since wind is a disturbance the estimator must not read as a
fault.
"""

from __future__ import annotations

import contextlib
import math
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.core import CoreConfig, FlightCore
from autopilot.guidance import Guidance
from autopilot.lib import model
from autopilot.lib.geodesy import geodetic_to_ned
from autopilot.lib.units import FT_TO_M
from autopilot.messages import Measurement
from autopilot.mission import Mission, _point_to_polyline, path_error_m
from autopilot.vehicle.commander import LandDetector, in_ground_effect, near_ground
from gcs_tools import scenario
from gcs_tools.plant_link import sim_state_geodetic
from gcs_tools.report.flights.backends import LocalBackend, RayBackend
from gcs_tools.report.flights.watch import FAULTED
from gcs_tools.scenario import detect_landed

KINDS = ("Xu", "Ac", "Alon", "col")
# Reference fault per kind: (nominal, faulted value at the full magnitude). Xu, Ac and col are
# the dissertation's fault cases 1, 3 and 4 (Xu -0.05 -> 3.0, Ac 0.644 -> 5.0, the collective's
# effectiveness 1 -> 0.05); Alon has no fault case: a change of its whole nominal value (0.1 rad),
# either way. A drawn fault is nominal + s (full - nominal), s uniform in [0.5, 1].
MAGNITUDE = {"Xu": (-0.0505, 3.0), "Ac": (0.644, 5.0), "Alon": (0.1, 0.2), "col": (1.0, 0.05)}
SPEEDS = (0.25, 3.0)  # mission speed range, m/s
WIND_MAX = {"speed_mps": 5.0, "turb_mps": 1.0}
P_CALM = 1.0 / 3.0  # chance a mission is flown in calm air
CONVERGE_TOL = scenario.CONVERGE_TOL
TRACE_EVERY = 5  # cycles between the kept estimates (10 Hz) for the identification times
SIZES = {  # name -> (nominal_s, fault missions per kind): "full" is the issue's campaign
    "test": (0.0, 0),
    "quick": (600.0, 1),
    "short": (1800.0, 3),
    "full": (7200.0, 8),
}


@dataclass(frozen=True)
class MissionSpec:
    """One mission: the double circle at a speed, a wind, and at most one model fault."""

    speed_mps: float
    wind: tuple[tuple[str, float], ...] = ()  # scenario wind keys; () calm
    fault_kind: str | None = None  # Xu | Ac | Alon | col
    fault_value: float | None = None
    onset_s: float | None = None  # after the mission start
    radius_m: float = 10.0
    # a sensor fault (reading, mode, value, onset s; the plant's sensor fault keys), not drawn
    # by the campaign's plans: a fault still there in the next mission is its own spec's
    sensor_fault: tuple[str, str, float, float] | None = None

    @property
    def windy(self) -> bool:
        w = dict(self.wind)
        return w.get("speed_mps", 0.0) > 0.0 or w.get("turb_mps", 0.0) > 0.0

    def label(self) -> str:
        w = dict(self.wind)
        wind = (f"{w.get('speed_mps', 0):.1f}@{w.get('from_deg', 0):.0f}/"
                f"{w.get('turb_mps', 0):.1f}" if self.windy else "calm")
        fault = (f"{self.fault_kind}={self.fault_value:.3g}@{self.onset_s:.0f}s"
                 if self.fault_kind else "-")
        if self.sensor_fault is not None:
            sen, mode, value, at = self.sensor_fault
            fault += f" {sen} {mode} {value:g}@{at:.0f}s"
        return f"{self.speed_mps:4.2f} m/s {wind:<13} {fault}"

    def as_scenario(self, name: str, seed: int) -> scenario.Scenario:
        faults: list[dict] = [] if self.fault_kind is None else [
            {"param": self.fault_kind, "value": float(self.fault_value or 0.0),
             "at_s": float(self.onset_s or 0.0)}]
        if self.sensor_fault is not None:
            sen, mode, value, at = self.sensor_fault
            faults.append({"sensor": sen, "mode": mode, "value": float(value),
                           "at_s": float(at)})
        return scenario.Scenario(
            name=name, mission={"name": "double_circle", "speed_mps": self.speed_mps,
                                "radius_m": self.radius_m},
            faults=faults, wind=dict(self.wind), duration_s=mission_timeout_s(self),
            seed=seed)


@dataclass(frozen=True)
class Chain:
    """Missions flown one after the other by one flight core (the estimator carried over)."""

    name: str
    missions: tuple[MissionSpec, ...]
    seed: int
    core: tuple[tuple[str, Any], ...] = ()  # CoreConfig overrides


@dataclass
class MissionResult:
    chain: str
    index: int  # in the chain: 0 = fresh estimator
    spec: MissionSpec
    transport: str = "inproc"
    outcome: str = ""  # completed | crashed | timed out
    flown_s: float = 0.0  # mission start to its end
    airborne_s: float = 0.0
    reports: list[tuple[float, str]] = field(default_factory=list)  # (t after start, param)
    clears: list[tuple[float, str]] = field(default_factory=list)
    sensor_reports: list[float] = field(default_factory=list)
    converged_s: dict[str, float | None] = field(default_factory=dict)  # faulted parameters
    rms_path_error_m: float | None = None
    # the estimator's wind (NED, m/s), its mean over the middle third of the mission (in
    # flight: on the ground the wind is not observed, and its estimate wanders)
    wind_est_mps: list[float] | None = None
    cpu_s: float = 0.0
    oracle: str = ""  # a crashed fault mission flown by the oracle: completed | crashed | ...
    # over MAVLink: how long after its planned onset the plant started the fault, by its
    # report (0.0 on time; None: in process, or not heard); the onsets below are the real ones
    onset_late_s: float | None = None

    @property
    def onset_s(self) -> float | None:
        """The model fault's onset (s after the mission's start) as it happened."""
        on = self.spec.onset_s
        return None if on is None else on + (self.onset_late_s or 0.0)


def mission_timeout_s(spec: MissionSpec) -> float:
    """Simulated time allowed: the double circle's length at its speed, take-off and landing,
    with a margin (a mission still flying then is recorded as timed out)."""
    return 1.5 * (4 * math.pi * spec.radius_m / spec.speed_mps) + 90.0


def mission_length_s(spec: MissionSpec) -> float:
    return 4 * math.pi * spec.radius_m / spec.speed_mps + 40.0


# -- the plan ------------------------------------------------------------------------------------

def draw_wind(rng: np.random.Generator) -> tuple[tuple[str, float], ...]:
    if rng.random() < P_CALM:
        return ()
    return (("speed_mps", round(float(rng.uniform(0.0, WIND_MAX["speed_mps"])), 2)),
            ("from_deg", round(float(rng.uniform(0.0, 360.0)), 1)),
            ("turb_mps", round(float(rng.uniform(0.0, WIND_MAX["turb_mps"])), 2)))


def draw_fault(rng: np.random.Generator, kind: str, length_s: float) -> tuple[float, float]:
    """(faulted value, onset after the mission start): between half and the whole magnitude,
    at any time from just after the take-off to the last fifth of the mission."""
    nom, full = MAGNITUDE[kind]
    s = float(rng.uniform(0.5, 1.0))
    delta = (full - nom) * s
    if kind == "Alon" and rng.random() < 0.5:
        delta = -delta
    onset = float(rng.uniform(5.0, 0.8 * length_s))
    return round(nom + delta, 4), round(onset, 1)


def plan(rng: np.random.Generator, nominal_s: float, faults_per_kind: int,
         max_chain: int = 4, radius_m: float = 10.0) -> list[Chain]:
    """The campaign: nominal missions until nominal_s simulated seconds of them, and
    faults_per_kind fault missions of each kind (half of them in wind), shuffled and cut into
    chains of 1..max_chain missions."""
    if nominal_s < 0 or faults_per_kind < 0 or max_chain < 1:
        raise ValueError(f"plan: nominal_s={nominal_s}, faults_per_kind={faults_per_kind} "
                         f"must be >= 0, max_chain={max_chain} >= 1")
    missions: list[MissionSpec] = []
    total = 0.0
    while total < nominal_s:
        spec = MissionSpec(round(float(rng.uniform(*SPEEDS)), 2), draw_wind(rng),
                           radius_m=radius_m)
        missions.append(spec)
        total += mission_length_s(spec)
    for kind in KINDS:
        for i in range(faults_per_kind):
            speed = round(float(rng.uniform(*SPEEDS)), 2)
            wind = draw_wind(rng) if i % 2 else ()
            if i % 2 and not wind:
                wind = draw_wind(rng) or (("speed_mps", 3.0), ("from_deg", 270.0),
                                          ("turb_mps", 0.5))
            probe = MissionSpec(speed, wind, radius_m=radius_m)
            value, onset = draw_fault(rng, kind, mission_length_s(probe))
            missions.append(MissionSpec(speed, wind, kind, value, onset, radius_m))
    order = rng.permutation(len(missions))
    chains: list[Chain] = []
    i = 0
    while i < len(order):
        n = int(rng.integers(1, max_chain + 1))
        ms = tuple(missions[j] for j in order[i:i + n])
        chains.append(Chain(f"c{len(chains) + 1:02d}", ms, int(rng.integers(2 ** 31))))
        i += n
    return chains


# -- flying --------------------------------------------------------------------------------------

def run_chain(chain: Chain, on_mission: Callable[[FlightCore, MissionResult], None] | None = None
              ) -> list[MissionResult]:
    """Fly a chain in process: one flight core for all its missions, a fresh plant each.
    on_mission(core, result) is called after each mission (what the core believes then)."""
    nominal = model.load("hover")
    core = FlightCore(nominal, CoreConfig(**dict(chain.core)))
    seeds = np.random.SeedSequence(chain.seed).spawn(len(chain.missions))
    t_offset = 0.0
    out = []
    for i, (spec, ss) in enumerate(zip(chain.missions, seeds, strict=True)):
        if out and out[-1].outcome == "crashed":  # the simulation restarted: a fresh core
            core = FlightCore(nominal, CoreConfig(**dict(chain.core)))
            t_offset = 0.0
        rec = MissionResult(chain.name, i, spec)
        cpu0 = time.process_time()
        t_offset = _fly_mission(core, nominal, spec, ss, t_offset, rec)
        rec.cpu_s = time.process_time() - cpu0
        out.append(rec)
        if on_mission is not None:
            on_mission(core, rec)
    return out


def _fly_mission(core: FlightCore, nominal, spec: MissionSpec, ss: np.random.SeedSequence,
                 t_offset: float, rec: MissionResult, oracle: tuple[float, Any] | None = None
                 ) -> float:
    """One mission on the given core, its clock starting at t_offset; the next one's offset.
    oracle: (onset, the true faulted model) told to an oracle core at the onset."""
    from sitl.plant import NavSensor, Plant, PlantConfig
    from sitl.sim_params import DEFAULT_NOISE

    scn = spec.as_scenario(rec.chain, 0)
    sched = scenario._schedule(scn)
    s_rng, w_rng = (np.random.default_rng(s) for s in ss.spawn(2))
    home = scenario.HOME
    plant = Plant(nominal, PlantConfig(home_lat_deg=home[0], home_lon_deg=home[1],
                                       home_alt_m=home[2]), scenario._initial(scn), sched,
                  wind=scn.wind_config, rng=w_rng)
    sensor = NavSensor(list(DEFAULT_NOISE.values()), sched, s_rng)
    mission = scenario.build_mission(scn)
    assert mission is not None
    guidance = Guidance(mission)
    ok, why = guidance.start()
    if not ok:
        raise ValueError(f"{rec.chain}: mission does not start: {why}")
    arm = getattr(core, "arm", None)  # a fresh arming: what the vehicle does at arming
    if callable(arm):
        arm()
    core.handed_over = False
    poly = mission.path_ned_m()
    rate = core.config.rate_hz
    dt_us = int(round(1e6 / rate))
    t_end_us = int(scn.duration_s * 1e6)
    faulted = FAULTED.get(spec.fault_kind or "", ())
    names = core.config.theta_names
    idx = [names.index(n) for n in faulted if n in names]
    trace_t: list[float] = []
    trace_th: list[np.ndarray] = []
    trace_w: list[tuple[float, np.ndarray]] = []
    pe2 = 0.0
    n_pe = 0
    landed_for = 0.0
    rec.outcome = "timed out"
    cycle = 0
    t = 0.0
    land = LandDetector(1.0 / rate)  # as the vehicle knows it (scenario.run_inproc's)
    phase, descent = "idle", 0.0
    while plant.s.t_us < t_end_us:
        truth = plant.truth()
        t = truth.t_s
        if truth.crashed:
            rec.outcome = "crashed"
            break
        if oracle is not None and t >= oracle[0]:
            core.set_oracle(oracle[1])
            oracle = None
        nav = sensor.measure(truth)
        tt = t + t_offset
        meas = Measurement.from_si(tt, nav.vel_body_mps, nav.rates_radps, nav.euler_rad,
                                   nav.pos_ned_m)
        pos, vel, euler = core.navigation(meas)  # filtered, a faulty reading corrected
        landed, resting = detect_landed(land, truth, pos, vel, True, phase, descent,
                                        core.vertical_speed_sd())
        sp, status = guidance.update(tt, pos, vel, euler, landed)
        phase, descent = status.phase, sp.w_fps * FT_TO_M
        d = float(_point_to_polyline(truth.pos_ned_m[None, :], poly)[0])
        pe2 += d * d
        n_pe += 1
        if status.mission_state == "complete":
            landed_for += 1.0 / rate
            if landed_for >= 1.0:
                rec.outcome = "completed"
                break
        low = near_ground(-pos[2], status.phase)  # (as the vehicle reads it)
        touching = in_ground_effect(-pos[2], status.phase)
        # the controller's model after the command, as the vehicle and run_inproc do it
        o = core.step(meas, sp, landed=resting, excite=not low,
                      freeze_theta=touching, defer_model=True)
        core.update_model(o.estimate)
        for ev in o.fault_events:
            (rec.reports if ev.active else rec.clears).append((round(t, 2), ev.param))
        if o.nav is not None and o.nav.changed and o.nav.inconsistent:
            rec.sensor_reports.append(round(t, 2))
        if not truth.on_ground:
            rec.airborne_s += 1.0 / rate
        if cycle % TRACE_EVERY == 0:
            if idx:
                trace_t.append(t)
                trace_th.append(o.estimate.theta[idx])
            if o.estimate.wind_ned_fps is not None:
                trace_w.append((t, o.estimate.wind_ned_fps * FT_TO_M))
        cycle += 1
        plant.set_command(o.command.u, True)
        plant.advance(dt_us)
    rec.flown_s = t
    rec.rms_path_error_m = math.sqrt(pe2 / n_pe) if n_pe else None
    rec.wind_est_mps = _middle_mean(trace_w, t)
    if idx and trace_t:
        truth_p = sched.true_params(nominal, int(1e12))
        th = np.array(trace_th)
        ta = np.array(trace_t)
        for k, n in enumerate(n for n in faulted if n in names):
            rec.converged_s[n] = scenario._converged_s(ta, th[:, k], getattr(truth_p, n),
                                                       spec.onset_s or 0.0)
    # the next mission's clock goes on from here (a few seconds on the ground in between)
    return t_offset + t + 5.0


MAVLINK_TYPES = ["SIM_STATE", "NAMED_VALUE_FLOAT", "STATUSTEXT", "MISSION_ITEM_REACHED",
                 "MISSION_CURRENT", "EXTENDED_SYS_STATE", "ATTITUDE", "SYS_STATUS"]


def run_mavlink_mission(spec: MissionSpec, seed: int, name: str = "m",
                        workdir: Path | None = None) -> MissionResult:
    """One mission through heli-sitl and heli-autopilot (lockstep, loopback UDP), a fresh
    estimator; the reports are the autopilot's FAULT and "EKF: sensors disagree" STATUSTEXTs,
    the estimates its NAMED_VALUE_FLOAT stream (10 Hz)."""
    return run_mavlink_chain(Chain(name, (spec,), seed), workdir)[0]


def run_mavlink_chain(chain: Chain, workdir: Path | None = None) -> list[MissionResult]:
    """Fly a chain through heli-sitl and heli-autopilot (lockstep, loopback UDP): one launch for
    all its missions, so the autopilot's estimator is carried over from one mission to the next
    as the vehicle carries it (:func:`run_chain`'s flight core, over MAVLink). Before each
    mission the plant's wind is set (SIM_WIND_*) and the last mission's fault cleared; after a
    crash the simulation is restarted (the autopilot rebuilds its estimator: a fresh one, as in
    process), after a time-out the vehicle is landed (NAV_LAND), else restarted too."""
    import tempfile

    from gcs_tools.procs import IDLE_PACE, launch

    if chain.core:
        raise ValueError(f"{chain.name}: CoreConfig overrides {dict(chain.core)} are for the "
                         "flights in process (over MAVLink the autopilot flies its defaults)")
    work = Path(workdir or tempfile.mkdtemp(prefix="heli-detect-"))
    first = chain.missions[0].as_scenario(chain.name, chain.seed)
    (work / "heli-sitl.parm").write_text("".join(
        f"{k} {v}\n" for k, v in scenario._sitl_params(first, chain.seed).items()))
    (work / "heli-autopilot.parm").write_text("MAV_RATE_EST 10\n")
    out: list[MissionResult] = []
    with launch(work, autopilot_args=IDLE_PACE) as gs, \
            gs.subscribe(MAVLINK_TYPES) as w:  # (as scenario.run_mavlink)
        for i, spec in enumerate(chain.missions):
            rec = MissionResult(chain.name, i, spec, transport="mavlink")
            cpu0 = time.process_time()
            _mavlink_mission(gs, w, spec, spec.as_scenario(chain.name, chain.seed), rec,
                             set_wind=i > 0)
            rec.cpu_s = time.process_time() - cpu0
            out.append(rec)
            if i + 1 < len(chain.missions):
                _between_missions(gs, w, spec, rec)
    return out


def _mavlink_mission(gs, w, spec: MissionSpec, scn: scenario.Scenario, rec: MissionResult,
                     set_wind: bool) -> None:
    from gcs_tools import mission_files
    from gcs_tools.gcs import PLANT_COMPID

    if set_wind:  # (the first mission's is in the plant's parameter file)
        wind = dict(spec.wind)
        for key in ("speed_mps", "from_deg", "turb_mps"):
            gs.param.set(scenario.WIND_FIELDS[key], float(wind.get(key, 0.0)),
                          component=PLANT_COMPID)
    items = mission_files.double_circle(*scenario.HOME, speed_mps=spec.speed_mps,
                                        radius_m=spec.radius_m)
    gs.mission.upload(items)
    while w.get(0.0) is not None:  # what came before this mission is not its
        pass
    gs.action.arm()
    # the mission's clock: the vehicle's as the start's ACK arrived (as scenario.run_mavlink;
    # read after the call returned, a loaded ground station's lag, a second or two of the
    # lockstep simulation, moved every onset earlier in the mission)
    _, t0 = scenario.acked_clock(gs, 300, gs.mission.start)  # MAV_CMD_MISSION_START
    if spec.fault_kind is not None:
        gs.faults.inject(scenario._FAULT_NAMES[spec.fault_kind], spec.fault_value,
                         at_s=t0 + (spec.onset_s or 0.0))
    c = scenario._collect(w, gs, scn, items, t0, None)
    rec.onset_late_s = scenario._onset(c, "fault", spec.onset_s)[1]
    rec.outcome = "crashed" if c["crashed"] else "completed" if c["completed"] else "timed out"
    rec.flown_s = c["t_end"] - t0
    for vt, comp, text in c["texts"]:
        if comp != 1:
            continue
        if text.startswith("FAULT "):
            rec.reports.append((round(vt - t0, 2), text[6:].split(":")[0]))
        elif text.startswith("fault ") and text.endswith(" cleared"):
            rec.clears.append((round(vt - t0, 2), text.split()[1]))
        elif text.startswith("EKF: sensors disagree"):
            rec.sensor_reports.append(round(vt - t0, 2))
    rec.airborne_s = rec.flown_s  # not measured over MAVLink: the mission's time
    if c["truth"]:  # SIM_STATE: the true position, against the mission's path
        mission = Mission.from_items(items, *scenario.HOME)
        pos = np.array([geodetic_to_ned(*sim_state_geodetic(m), *scenario.HOME)
                        for _, m in c["truth"]])
        rec.rms_path_error_m = float(np.sqrt(np.mean(path_error_m(pos, mission) ** 2)))
    wind = [c["est"].get(f"WIND_{a}_EST", []) for a in "NED"]  # (m/s)
    if all(wind) and len({len(x) for x in wind}) == 1:
        rec.wind_est_mps = _middle_mean([(a[0] - t0, np.array([a[1], b[1], d[1]]))
                                         for a, b, d in zip(*wind, strict=True)], rec.flown_s)
    nominal = model.load("hover")
    truth_p = scenario._schedule(scn).true_params(nominal, int(1e12))
    keys = {"Xu": "XU", "Zcol": "ZCOL", "Ncol": "NCOL", "Ac": "AC", "Alon": "ALON"}
    for n in FAULTED.get(spec.fault_kind or "", ()):
        series = c["est"].get(f"{keys[n]}_EST", [])
        if series:
            ts = np.array([a for a, _ in series]) - t0
            vs = np.array([b for _, b in series])
            rec.converged_s[n] = scenario._converged_s(ts, vs, getattr(truth_p, n),
                                                       rec.onset_s or 0.0)
        else:
            rec.converged_s[n] = None


def _middle_mean(trace: list[tuple[float, np.ndarray]], end_s: float) -> list[float] | None:
    """The mean of a trace's vectors over the middle third of [0, end_s] (None: none there)."""
    mid = [v for t, v in trace if end_s / 3.0 <= t <= 2.0 * end_s / 3.0]
    return [round(float(x), 3) for x in np.mean(mid, axis=0)] if mid else None


def _between_missions(gs, w, spec: MissionSpec, rec: MissionResult) -> None:
    """After a mission of a chain: its fault cleared; a crashed (or not landed) vehicle's
    simulation restarted, a landed one disarmed."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from gcs_tools.gcs import PLANT_COMPID, GcsError
    from gcs_tools.procs import AHRS_HEALTHY

    if spec.fault_kind is not None:
        gs.faults.clear(scenario._FAULT_NAMES[spec.fault_kind])
    if rec.outcome == "timed out":
        with contextlib.suppress(GcsError):
            gs.action.land()
        if not _wait(w, lambda m: m.get_type() == "EXTENDED_SYS_STATE" and
                     m.get_srcComponent() == 1 and
                     m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND, 120.0):
            rec.outcome = "crashed"  # not down: restarted as a crash is
    if rec.outcome == "crashed":
        gs.command(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1, component=PLANT_COMPID)
        if not _wait(w, lambda m: m.get_type() == "STATUSTEXT" and m.get_srcComponent() == 1
                     and "plant time went back" in m.text, 30.0):
            raise GcsError(f"{rec.chain}: the autopilot did not report the simulation's "
                           "restart")
        if not _wait(w, lambda m: m.get_type() == "SYS_STATUS" and m.get_srcComponent() == 1
                     and m.onboard_control_sensors_health & AHRS_HEALTHY, 30.0):
            raise GcsError(f"{rec.chain}: the estimator did not become healthy again")
    elif gs.telemetry.armed:  # landed: the vehicle disarms itself; make sure
        with contextlib.suppress(GcsError):
            gs.action.disarm()


def _wait(w, pred, wall_timeout_s: float) -> bool:
    """Whether a message satisfying pred arrives within wall_timeout_s (wall seconds: the
    vehicle's clock runs as fast as the lockstep allows)."""
    deadline = time.monotonic() + wall_timeout_s
    while (left := deadline - time.monotonic()) > 0:
        m = w.get(min(0.5, left))
        if m is not None and pred(m):
            return True
    return False


# how a chain is flown: in process (the plant library and the flight core) or through the
# three processes over MAVLink
RUNNERS: dict[str, Callable[[Chain], list[MissionResult]]] = {
    "inproc": run_chain, "mavlink": run_mavlink_chain}


class _ChainLocal(LocalBackend):
    def __init__(self, workers: int, runner: Callable[[Chain], list[MissionResult]]) -> None:
        super().__init__(workers)
        self._runner = runner

    def submit(self, job):
        if self.pool is None:
            from concurrent.futures import Future

            f: Future = Future()
            f.set_result(self._runner(job))
            return f
        return self.pool.submit(self._runner, job)


class _ChainRay(RayBackend):
    def __init__(self, address: str | None, workers: int,
                 runner: Callable[[Chain], list[MissionResult]]) -> None:
        super().__init__(address, workers)
        self._fn = self.ray.remote(num_cpus=1)(runner)


def fly(chains: Sequence[Chain], backend: str = "local", workers: int = 2,
        address: str | None = None, done: Callable[[list[MissionResult]], None] | None = None,
        transport: str = "inproc") -> list[MissionResult]:
    """Fly the chains on the campaign runner; the results in plan order. done(results of one
    chain) is called as each chain comes back (a long campaign can keep them as it goes).
    transport: "inproc" (:func:`run_chain`) or "mavlink" (:func:`run_mavlink_chain`: each chain
    through its own heli-sitl and heli-autopilot)."""
    runner = RUNNERS.get(transport)
    if runner is None:
        raise ValueError(f"transport must be one of {sorted(RUNNERS)}, got {transport!r}")
    if backend == "local":
        be: Any = _ChainLocal(workers, runner)
    elif backend == "ray":
        be = _ChainRay(address, workers, runner)
    else:
        raise ValueError(f"backend must be 'local' or 'ray', got {backend!r}")
    res: list[list[MissionResult]] = [[] for _ in chains]
    try:
        if getattr(be, "pool", True) is None:  # one worker, in this process: one at a time,
            for i, c in enumerate(chains):  # each chain's results handed on as it ends
                res[i] = runner(c)
                if done is not None:
                    done(res[i])
            return [m for chain in res for m in chain]
        left = {be.submit(c): i for i, c in enumerate(chains)}
        while left:
            for h in be.wait(list(left)):
                i = left.pop(h)
                res[i] = be.result(h)
                if done is not None:
                    done(res[i])
    finally:
        be.close()
    return [m for chain in res for m in chain]


def from_json(rows: Sequence[dict[str, Any]]) -> list[MissionResult]:
    """MissionResults back from :func:`to_json`'s rows."""
    out = []
    for r in rows:
        spec = dict(r["spec"])
        spec["wind"] = tuple(tuple(w) for w in spec["wind"])
        out.append(MissionResult(**{**r, "spec": MissionSpec(**spec),
                                    "reports": [tuple(x) for x in r["reports"]],
                                    "clears": [tuple(x) for x in r["clears"]]}))
    return out


# -- scoring -------------------------------------------------------------------------------------

def is_true(spec: MissionSpec, t_s: float, param: str, onset_s: float | None = None) -> bool:
    """A fault report is true when a model fault is in force and it names a faulted parameter
    (onset_s: when it began, if not at the spec's onset)."""
    on = spec.onset_s if onset_s is None else onset_s
    return (spec.fault_kind is not None and on is not None and t_s >= on
            and param in FAULTED[spec.fault_kind])


def _stats(xs: list[float]) -> dict[str, float | None]:
    return {"n": len(xs), "median": statistics.median(xs) if xs else None,
            "max": max(xs) if xs else None}


def score(results: Sequence[MissionResult]) -> dict[str, Any]:
    """The campaign's numbers (see the module docstring); all, calm and windy."""
    out: dict[str, Any] = {"all": _score(results),
                           "calm": _score([r for r in results if not r.spec.windy]),
                           "windy": _score([r for r in results if r.spec.windy])}
    for tr in sorted({r.transport for r in results}):
        if tr != "inproc" or len({r.transport for r in results}) > 1:
            out[tr] = _score([r for r in results if r.transport == tr])
    return out


def _score(results: Sequence[MissionResult]) -> dict[str, Any]:
    n_true = n_false = 0
    false_nominal = 0
    sensor = sensor_nominal = 0
    flown = flown_nominal = 0.0
    faulted = detected = named_right = 0
    delays: list[float] = []
    ident: dict[str, list[float]] = {}
    never: dict[str, int] = {}
    within_10: dict[str, int] = {}
    crashed_id: dict[str, int] = {}  # faulted parameters of crashed missions
    per_kind: dict[str, dict[str, int]] = {}
    for r in results:
        spec = r.spec
        truths = [is_true(spec, t, p, r.onset_s) for t, p in r.reports]
        nt = sum(truths)
        nf = len(truths) - nt
        n_true += nt
        n_false += nf
        sensor += len(r.sensor_reports)
        flown += r.flown_s
        if spec.fault_kind is None:
            false_nominal += nf
            sensor_nominal += len(r.sensor_reports)
            flown_nominal += r.flown_s
            continue
        faulted += 1
        k = per_kind.setdefault(spec.fault_kind, {"missions": 0, "detected": 0,
                                                  "named_right": 0})
        k["missions"] += 1
        first = [t for (t, _), ok in zip(r.reports, truths, strict=True) if ok]
        if first:
            detected += 1
            k["detected"] += 1
            delays.append(first[0] - (r.onset_s or 0.0))
            if nf == 0:
                named_right += 1
                k["named_right"] += 1
        if r.outcome == "crashed":  # identified until the crash is no identification
            for n in r.converged_s:
                crashed_id[n] = crashed_id.get(n, 0) + 1
            k["crashed"] = k.get("crashed", 0) + 1
            if r.oracle == "crashed":
                k["oracle_crashed"] = k.get("oracle_crashed", 0) + 1
            continue
        for n, c in r.converged_s.items():
            if c is None:
                never[n] = never.get(n, 0) + 1
            else:
                ident.setdefault(n, []).append(c)
                if c <= 10.0:
                    within_10[n] = within_10.get(n, 0) + 1
    hours = flown / 3600.0
    hours_nom = flown_nominal / 3600.0
    total = n_true + n_false

    def rate(n: int, h: float) -> float | None:
        return n / h if h > 0 else None

    return {
        "missions": len(results), "fault_missions": faulted,
        "flown_h": hours, "nominal_h": hours_nom,
        "fault_reports": total, "true_reports": n_true, "false_reports": n_false,
        "precision": n_true / total if total else None,
        "named_right": named_right, "named_right_frac": named_right / faulted if faulted else None,
        "recall": detected / faulted if faulted else None, "detected": detected,
        "false_per_h": rate(n_false, hours),
        "false_nominal": false_nominal, "false_nominal_per_h": rate(false_nominal, hours_nom),
        "sensor_reports": sensor, "sensor_per_h": rate(sensor, hours),
        "sensor_nominal": sensor_nominal, "sensor_nominal_per_h": rate(sensor_nominal, hours_nom),
        "delay_s": _stats(delays),
        "identification_s": {n: {**_stats(ident.get(n, [])), "within_10s": within_10.get(n, 0),
                                 "never": never.get(n, 0), "crashed": crashed_id.get(n, 0)}
                             for n in sorted(set(ident) | set(never) | set(crashed_id))},
        "per_kind": per_kind,
        "crashed": sum(r.outcome == "crashed" for r in results),
        "crashed_fault": sum(r.outcome == "crashed" and r.spec.fault_kind is not None
                             for r in results),
        "oracle_crashed": sum(r.outcome == "crashed" and r.oracle == "crashed"
                              for r in results),
        "oracle_flown": sum(r.outcome == "crashed" and bool(r.oracle) for r in results),
        "timed_out": sum(r.outcome == "timed out" for r in results),
    }


# -- output --------------------------------------------------------------------------------------

def _f(x: float | None, fmt: str = ".2f", none: str = "-") -> str:
    return none if x is None else format(x, fmt)


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def summary_rows(sc: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    return [(k, v) for k, v in sc.items() if v["missions"]]


def summary_md(sc: dict[str, Any]) -> list[str]:
    """The campaign's numbers as a Markdown table (one column per slice: all, calm, windy)."""
    rows = summary_rows(sc)
    head = "| | " + " | ".join(k for k, _ in rows) + " |"
    lines = [head, "|---|" + "---|" * len(rows)]

    def line(label: str, fn: Callable[[dict], str]) -> None:
        lines.append(f"| {label} | " + " | ".join(fn(v) for _, v in rows) + " |")

    line("missions (with a model fault)", lambda v: f"{v['missions']} ({v['fault_missions']})")
    line("flight hours (nominal missions)", lambda v: f"{v['flown_h']:.2f} ({v['nominal_h']:.2f})")
    line("precision (true / all fault reports)",
         lambda v: f"{_pct(v['precision'])} ({v['true_reports']}/{v['fault_reports']})")
    line("faults named right (only the faulted parameter)",
         lambda v: f"{_pct(v['named_right_frac'])} ({v['named_right']}/{v['fault_missions']})")
    line("recall", lambda v: f"{_pct(v['recall'])} ({v['detected']}/{v['fault_missions']})")
    line("false fault reports per flight hour (count)",
         lambda v: f"{_f(v['false_per_h'], '.1f')} ({v['false_reports']})")
    line("... in nominal missions, per hour (count)",
         lambda v: f"{_f(v['false_nominal_per_h'], '.1f')} ({v['false_nominal']})")
    line("sensor reports per flight hour (count; none injected)",
         lambda v: f"{_f(v['sensor_per_h'], '.1f')} ({v['sensor_reports']})")
    line("detection delay, median / max (s)",
         lambda v: f"{_f(v['delay_s']['median'], '.1f')} / {_f(v['delay_s']['max'], '.1f')}")
    names = sorted({n for _, v in rows for n in v["identification_s"]})
    for n in names:
        def ident(v: dict, n: str = n) -> str:
            d = v["identification_s"].get(n)
            if not d:
                return "-"
            tot = d["n"] + d["never"]
            crashed = f" (+{d['crashed']} crashed)" if d.get("crashed") else ""
            return (f"{d['within_10s']}/{tot} in 10 s{crashed}; median "
                    f"{_f(d['median'], '.0f')}, max {_f(d['max'], '.0f')}")
        line(f"{n} within 10 % (s after the onset; flights that survived)", ident)
    line("crashed / timed out", lambda v: f"{v['crashed']} / {v['timed_out']}")

    def oracle(v: dict) -> str:
        if not v.get("crashed_fault"):
            return "-"
        if not v.get("oracle_flown"):
            return f"{v['crashed_fault']} (oracle not flown)"
        return (f"{v['crashed_fault']}: oracle crashes {v['oracle_crashed']}/"
                f"{v['oracle_flown']}")
    line("crashed fault missions: the oracle crashes too (the physical limit)", oracle)
    return lines


def mission_table(results: Sequence[MissionResult]) -> list[str]:
    lines = [f"{'chain':<6}{'#':>2} {'tr':<3} {'speed, wind, fault':<44} {'outcome':<10} "
             f"{'s':>5} {'rms':>5}  reports (t after start; * false)"]
    for r in results:
        rep = [f"{p}@{t:.1f}{'' if is_true(r.spec, t, p) else '*'}" for t, p in r.reports]
        if r.sensor_reports:
            rep.append("sensor@" + ",".join(f"{t:.0f}" for t in r.sensor_reports) + "*")
        conv = " ".join(f"{n}:{_f(c, '.0f', 'never')}s" for n, c in r.converged_s.items())
        lines.append(f"{r.chain:<6}{r.index:>2} {r.transport[:3]:<3} {r.spec.label():<44} "
                     f"{r.outcome:<10} {r.flown_s:5.0f} {_f(r.rms_path_error_m):>5}  "
                     f"{' '.join(rep) or '-'}" + (f"  [id {conv}]" if conv else "")
                     + (f"  [oracle {r.oracle}]" if r.oracle else ""))
    return lines


def oracle_check(results: Sequence[MissionResult], chains: Sequence[Chain]) -> None:
    """Each crashed fault mission flown again, alone, by the oracle (the MPC told the true
    faulted model from the onset; the same plant seed): its outcome goes to ``oracle``. A
    fault the oracle does not survive is beyond what any controller could be asked. (A mission
    flown over MAVLink is flown again in process: the same mission, wind and fault, at the
    onset the plant reported, with the plant library's noise.)"""
    by_name = {c.name: c for c in chains}
    for r in results:
        if r.outcome != "crashed" or r.spec.fault_kind is None:
            continue
        chain = by_name[r.chain]
        ss = np.random.SeedSequence(chain.seed).spawn(len(chain.missions))[r.index]
        core = FlightCore(model.load("hover"), CoreConfig(**{**dict(chain.core),
                                                            "controller": "oracle"}))
        onset = r.onset_s or 0.0  # (over MAVLink: when the plant started it)
        spec = replace(r.spec, onset_s=onset)
        sched = scenario._schedule(spec.as_scenario(r.chain, 0))
        rec = MissionResult(r.chain, r.index, spec)
        _fly_mission(core, core.nominal, spec, ss, 0.0, rec,
                     oracle=(onset, sched.true_params(core.nominal, int(1e12))))
        r.oracle = rec.outcome


def to_json(results: Sequence[MissionResult]) -> list[dict[str, Any]]:
    return [asdict(r) for r in results]


# -- the report's part ---------------------------------------------------------------------------

TITLE = "Fault detection campaign"


def run(out_dir: Path, quick: bool = False, workers: int = 2, progress=None,
        backend: str = "local", address: str | None = None, seed: int = 13):
    """The report's section: the campaign ("quick" size with --quick, else "full"), flown on
    the backend; its numbers and every mission also in out_dir/detection.json."""
    import json

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    size = "quick" if quick else "full"
    nominal_s, per_kind = SIZES[size]
    chains = plan(np.random.default_rng(seed), nominal_s, per_kind)
    wall0 = time.monotonic()
    count = [0]

    def done(_: list[MissionResult]) -> None:
        count[0] += 1
        if progress is not None:
            progress("detection", min(count[0] / len(chains), 0.99))

    results = fly(chains, backend, workers, address, done)
    oracle_check(results, chains)
    sec = section(results, size, seed, backend, time.monotonic() - wall0)
    (out_dir / "detection.json").write_text(json.dumps(
        {"size": size, "seed": seed, "score": sec.numbers["score"],
         "missions": to_json(results)}, indent=2, default=str) + "\n")
    if progress is not None:
        progress("detection", 1.0)
    return sec


def section(results: Sequence[MissionResult], size: str, seed: int, backend: str,
            wall_s: float):
    """The section's Markdown and numbers from a campaign's results."""
    from gcs_tools.report import Section

    chains = len({r.chain for r in results})
    sc = score(results)
    md = [f"A seeded campaign (size {size!r}, seed {seed}; {chains} chains of "
          f"{len(results)} missions, {backend} backend, {wall_s:.0f} s): nominal double "
          "circles at 0.25-3 m/s in calm air and in wind (0-5 m/s from any direction, "
          "turbulence up to 1 m/s), and model faults of each kind (Xu, Ac, Alon, col) between "
          "half and the whole of the dissertation's magnitude at random onsets, flown in "
          "chains by one flight core (the estimator carried over between missions, as the "
          "vehicle carries it). A fault report is true when it names a faulted parameter "
          "while its fault is in force; no sensor fault is injected, so every sensor report "
          "is false (`python3 tests/bench/bench_detection.py --size full` flies the same).", "",
          *summary_md(sc), "",
          "Per mission (t after the mission's start; * a false report; id: the faulted "
          "parameters' time to within 10 % of the truth):", "", "```",
          *mission_table(results), "```"]
    return Section(TITLE, "\n".join(md), {"size": size, "seed": seed, "score": sc},
                   ["detection.json"])
