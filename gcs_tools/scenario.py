"""Scenarios: a mission, an initial condition, a fault schedule, a controller and pass criteria,
shipped as JSON files in gcs_tools/scenarios/, and the runner that flies them.

``run_inproc`` flies a scenario with the plant library and the flight core in one process, in
lockstep, in simulation time: the fault cases run in seconds. The MAVLink transport (three
processes) reuses the same files and the same metrics.

Scenario file fields:

    name, description
    controller          fta-mpc | mpc | baseline | hinf | oracle
    model               hover | cruise
    mission             null, or {"name": "double_circle", "speed_mps": 0.5, ...} (the keyword
                        arguments of gcs_tools.mission_files.double_circle)
    initial             {"alt_m": 0} resting on the ground (default), or airborne:
                        {"alt_m": 50, "uvw_fps": [6, -1, -1], "pqr_radps": [-1, -1, -1],
                         "rfb": -1}
    faults              [{"param": "Xu", "value": 3.0, "at_s": 5.0, "ramp_s": 0}, ...]
                        (param: Xu, Ac, Alon or col; at_s from the mission start, t = 0)
    noise               optional SIM_NSE_ overrides, SI: {"U": 0.05, ...}
    wind                optional steady wind and turbulence (the plant's SIM_WIND_*):
                        {"speed_mps": 3, "from_deg": 270, "turb_mps": 0.5, "length_m": 50}
                        (from_deg: the direction it blows from, degrees from north; each key
                        optional, defaults calm; out of range or not a number: refused)
    guidance            optional autopilot.guidance.GuidanceConfig overrides (the WPNAV_
                        parameters' fields), SI: {"cmd_jerk_mps3": 0} (the command's jerk
                        unlimited); an unknown field or a value not a finite number >= 0
                        (yaw_mode: "hold" or "path"): refused
    duration_s          simulated time at most
    seed                noise seed
    criteria            what a pass needs: {"completed": true, "crashed": false,
                        "max_path_error_m": 5, "final_output_error_max": 0.5,
                        "converged_s_max": {"Xu": 10}, "faults_reported": [],
                        "wind_rms_error_mps_max": 0.5, "sensor_detected_s_max": 1,
                        "sensor_fault": ["U", "bias"]}  (the reading found faulty, and how)

Metrics (keys other tools read): scenario, controller, completed, crashed, sim_s, wall_s,
rms_path_error_m, max_path_error_m, final_output_error, fault_detected_s, faults_reported,
params (per estimated parameter: truth, final, abs_err, converged_s), fault_late_s and
sensor_fault_late_s (over MAVLink: how late the plant started the faults, by its own reports;
the delays count from that onset), wind_rms_error_mps and
wind_final_mps (the filter's wind estimate against the plant's wind, in process; None without
wind states), plus passed and failures.
"""

from __future__ import annotations

import concurrent.futures
import json
import math
import re
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.core import CoreConfig, FlightCore
from autopilot.guidance import Guidance, GuidanceConfig
from autopilot.lib import model
from autopilot.lib.frames import body_to_ned, body_to_ned_vec
from autopilot.lib.geodesy import DEFAULT_HOME, geodetic_to_ned
from autopilot.lib.model import R50Params, S
from autopilot.lib.units import FT_TO_M, M_TO_FT
from autopilot.messages import Measurement, Setpoint
from autopilot.mission import Mission, _point_to_polyline, path_error_m
from autopilot.vehicle.commander import LandDetector, in_ground_effect, near_ground
from gcs_tools import mission_files
from gcs_tools.plant_link import sim_state_geodetic
from gcs_tools.procs import IDLE_PACE, launch, resolve_rerun
from sitl.faults import SENSOR_CHANNELS, FaultSchedule, ModelFault, SensorFault, SensorMode
from sitl.plant import InitialCondition, NavSensor, Plant, PlantConfig
from sitl.sim_params import DEFAULT_NOISE
from sitl.sim_params import TABLE as SIM_TABLE
from sitl.wind import WindConfig

HOME = DEFAULT_HOME
CONVERGE_TOL = 0.10  # "converged": within 10 % of the truth and staying there


@dataclass
class Scenario:
    name: str
    description: str = ""
    controller: str = "fta-mpc"
    model: str = "hover"
    mission: dict | None = None
    initial: dict = field(default_factory=dict)
    faults: list[dict] = field(default_factory=list)
    noise: dict = field(default_factory=dict)
    duration_s: float = 400.0
    seed: int = 1
    criteria: dict = field(default_factory=dict)
    rate_hz: float = 50.0
    core: dict = field(default_factory=dict)  # CoreConfig overrides (probe, theta_names, ...)
    wind: dict = field(default_factory=dict)  # WIND_FIELDS keys; {} is calm air
    guidance: dict = field(default_factory=dict)  # GuidanceConfig overrides (cmd_jerk_mps3, ...)

    def __post_init__(self) -> None:
        self.wind_config  # noqa: B018 -- a bad wind field is refused when the file is read
        self.guidance_config  # noqa: B018 -- and a bad guidance field

    @property
    def wind_config(self) -> WindConfig:
        return wind_config(self.wind, f"scenario {self.name!r}")

    @property
    def guidance_config(self) -> GuidanceConfig:
        if not isinstance(self.guidance, dict):
            raise ValueError(f"scenario {self.name!r}: guidance must be a mapping, "
                             f"not {type(self.guidance).__name__}")
        known = GuidanceConfig.__dataclass_fields__
        for k, v in self.guidance.items():
            if k not in known:
                raise ValueError(f"scenario {self.name!r}: guidance: unknown field {k!r}")
            ok = v in ("hold", "path") if k == "yaw_mode" else (
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                and v >= 0.0)
            if not ok:
                raise ValueError(f"scenario {self.name!r}: guidance: {k} = {v!r} is not "
                                 + ('"hold" or "path"' if k == "yaw_mode"
                                    else "a finite number >= 0"))
        return GuidanceConfig(**self.guidance)

    @staticmethod
    def from_dict(d: dict) -> Scenario:
        known = Scenario.__dataclass_fields__.keys()
        unknown = set(d) - set(known)
        if unknown:
            raise ValueError(f"scenario {d.get('name')!r}: unknown fields {sorted(unknown)}")
        return Scenario(**d)


# Scenario wind keys -> the plant parameter whose range and meaning they take.
WIND_FIELDS = {"speed_mps": "SIM_WIND_SPD", "from_deg": "SIM_WIND_DIR",
               "turb_mps": "SIM_WIND_TURB", "length_m": "SIM_WIND_TLEN"}


def wind_config(wind: object, where: str = "wind") -> WindConfig:
    """A scenario's ``wind`` field as the plant's WindConfig, checked against the ranges of the
    plant's SIM_WIND_ parameters (ValueError naming the key and the range otherwise)."""
    if not isinstance(wind, dict):
        raise ValueError(f"{where}: wind must be an object with keys {sorted(WIND_FIELDS)}, "
                         f"got {type(wind).__name__}")
    unknown = set(wind) - set(WIND_FIELDS)
    if unknown:
        raise ValueError(f"{where}: unknown wind keys {sorted(unknown)}; known: "
                         f"{sorted(WIND_FIELDS)}")
    values: dict[str, float] = {}
    for key, value in wind.items():
        pdef = SIM_TABLE[WIND_FIELDS[key]]
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(
                value):
            raise ValueError(f"{where}: wind {key} must be a finite number, got {value!r}")
        if not pdef.min <= value <= pdef.max:
            raise ValueError(f"{where}: wind {key} = {value} is outside {pdef.range_text()}")
        values[key] = float(value)
    return WindConfig(**values)


def shipped_names() -> list[str]:
    root = resources.files("gcs_tools").joinpath("scenarios")
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".json"))


def load(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name, or a scenario file by path."""
    p = Path(name_or_path)
    if p.suffix == ".json" and p.exists():
        text = p.read_text()
    else:
        res = resources.files("gcs_tools").joinpath("scenarios", f"{name_or_path}.json")
        if not res.is_file():
            raise FileNotFoundError(f"no scenario {name_or_path!r}; shipped: "
                                    f"{', '.join(shipped_names())}")
        text = res.read_text()
    return Scenario.from_dict(json.loads(text))


def _initial(scn: Scenario) -> InitialCondition:
    ic = scn.initial
    alt = float(ic.get("alt_m", 0.0))
    if alt <= 0.0:
        return InitialCondition(psi_rad=math.radians(ic.get("psi_deg", 0.0)))
    x = np.zeros(model.NX)
    x[S.u:S.w + 1] = ic.get("uvw_fps", [0, 0, 0])
    x[S.p:S.r + 1] = ic.get("pqr_radps", [0, 0, 0])
    x[S.rfb] = ic.get("rfb", 0.0)
    return InitialCondition(alt_m=alt, psi_rad=math.radians(ic.get("psi_deg", 0.0)),
                            x=tuple(x))


def _schedule(scn: Scenario) -> FaultSchedule:
    sched = FaultSchedule()
    for f in scn.faults:
        if "sensor" in f:  # {"sensor": "U", "mode": "bias"|"drift"|"freeze", "value", "at_s"}
            sched.set_sensor_fault(SensorFault(
                SENSOR_CHANNELS.index(f["sensor"].upper()), SensorMode[f["mode"].upper()],
                float(f.get("value", 0.0)), int(round(f["at_s"] * 1e6))))
            continue
        sched.set_model_fault(ModelFault(f["param"], float(f["value"]),
                                         int(round(f["at_s"] * 1e6)),
                                         int(round(f.get("ramp_s", 0.0) * 1e6))))
    return sched


def _sensor_fault_t(scn: Scenario) -> float | None:
    return min((f["at_s"] for f in scn.faults if "sensor" in f), default=None)


def build_mission(scn: Scenario) -> Mission | None:
    if not scn.mission:
        return None
    spec = dict(scn.mission)
    name = spec.pop("name")
    if name != "double_circle":
        raise ValueError(f"unknown mission {name!r}")
    items = mission_files.double_circle(*HOME, **spec)
    return Mission.from_items(items, *HOME)


@dataclass
class _Trace:
    t: list[float] = field(default_factory=list)
    theta: list[np.ndarray] = field(default_factory=list)
    path_err: list[float] = field(default_factory=list)
    wind_err: list[float] = field(default_factory=list)  # |estimated - true wind|, airborne
    wind_last: tuple[np.ndarray, np.ndarray] | None = None  # (estimate, truth), m/s
    path_pos: list[np.ndarray] = field(default_factory=list)  # truth positions, path_err's


def path_errors(points: Sequence[np.ndarray], poly: np.ndarray, chunk: int = 512) -> list[float]:
    """The distance of each (3,) point to the polyline (M, 3): mission._point_to_polyline's
    numbers, taken a chunk of points at a time (a flight's worth in a few calls instead of one
    call per cycle)."""
    out: list[float] = []
    for i in range(0, len(points), chunk):
        out.extend(_point_to_polyline(np.array(points[i:i + chunk]), poly).tolist())
    return out


def plant_and_sensor(scn: Scenario, seed: int | None = None
                     ) -> tuple[R50Params, Plant, NavSensor]:
    """The scenario's nominal model, its plant (home, initial state, faults, wind) and its
    navigation sensor (noise, sensor faults), seeded from seed (default the scenario's): what
    run_inproc flies, for a caller that steps the flight core itself."""
    seed = scn.seed if seed is None else seed
    nominal = model.load(scn.model)
    sched = _schedule(scn)
    s_rng, w_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    plant = Plant(nominal, PlantConfig(home_lat_deg=HOME[0], home_lon_deg=HOME[1],
                                       home_alt_m=HOME[2]), _initial(scn), sched,
                  wind=scn.wind_config, rng=w_rng)
    noise = dict(DEFAULT_NOISE)
    noise.update(scn.noise)
    return nominal, plant, NavSensor([noise[k] for k in DEFAULT_NOISE], sched, s_rng)


def detect_landed(land: LandDetector | None, truth, pos_ned_m: np.ndarray,
                  vel_ned_mps: np.ndarray, armed: bool, phase: str,
                  descent_mps: float, vz_sd_mps: float = 0.0) -> tuple[bool, bool]:
    """(landed, resting) this cycle, as the vehicle's land detector reads what guidance steers
    by (FlightCore.navigation: a faulty reading corrected or dropped; vz_sd_mps what the
    correction adds to the vertical speed's uncertainty, FlightCore.vertical_speed_sd), with
    guidance's last phase and descent; with no detector, the plant's contact switch (both)."""
    if land is None:
        return truth.on_ground, truth.on_ground
    land.update(-float(pos_ned_m[2]), float(vel_ned_mps[2]), armed, phase, descent_mps,
                vz_sd_mps)
    return land.landed, land.resting


def run_inproc(scn: Scenario, controller: str | None = None, seed: int | None = None,
               progress: Callable[[float, float], None] | None = None,
               record: list | None = None,
               on_core: Callable[[FlightCore], None] | None = None,
               stop: Callable[[float, Any, Any, float | None], str | None] | None = None,
               land_detector: bool = True,
               ) -> dict[str, Any]:
    """Fly a scenario in one process; return its metrics (and append per-cycle rows to record).

    on_core(core) is called once the flight core is built (the benchmark times its steps).
    stop(t, truth, out, path_error_m) is called every cycle after the core's step; a string it
    returns ends the flight there and is the metrics' ``stopped`` (None when it ran out).
    land_detector: landed or flying as the vehicle knows it, from its land detector on the
    navigation solution's altitude and vertical speed (:func:`detect_landed`;
    autopilot.vehicle.commander.LandDetector: the take-off, ground contact, the landing's
    confirmation), as the vehicle flies; False: the
    plant's contact switch, which the vehicle does not have. With the switch these flights
    never lived through the touchdown before the detector confirms, where over MAVLink a
    faulted helicopter rolled over, nor through the take-off's states held at zero now and
    then mid-climb."""
    wall0 = time.monotonic()
    ctrl = controller or scn.controller
    seed = scn.seed if seed is None else seed
    nominal, plant, sensor = plant_and_sensor(scn, seed)
    sched = plant.faults
    cfg = CoreConfig(controller=ctrl, rate_hz=scn.rate_hz, **scn.core)
    core = FlightCore(nominal, cfg)
    if on_core is not None:
        on_core(core)
    mission = build_mission(scn)
    guidance = Guidance(mission, scn.guidance_config) if mission is not None else None
    if guidance is not None:
        ok, why = guidance.start()
        if not ok:
            raise ValueError(f"scenario {scn.name}: mission does not start: {why}")
    dt_us = int(round(1e6 / scn.rate_hz))
    fault_t = min((f["at_s"] for f in scn.faults if "sensor" not in f), default=None)
    oracle_set = False
    trace = _Trace()
    completed = False
    armed = True
    landed_for = 0.0
    t_end_us = int(scn.duration_s * 1e6)
    poly = mission.path_ned_m() if mission is not None else None  # path_error_m's polyline
    stopped = None
    land = LandDetector(1.0 / scn.rate_hz) if land_detector else None
    phase, descent = "idle", 0.0  # guidance's phase and descent, the last cycle's (as the vehicle)
    while plant.s.t_us < t_end_us:
        truth = plant.truth()
        t = truth.t_s
        if truth.crashed:
            break
        nav = sensor.measure(truth)
        meas = Measurement.from_si(t, nav.vel_body_mps, nav.rates_radps, nav.euler_rad,
                                   nav.pos_ned_m)
        if ctrl == "oracle" and fault_t is not None and not oracle_set and t >= fault_t:
            core.set_oracle(sched.true_params(nominal, truth.t_us))
            oracle_set = True
        if guidance is not None:
            pos, vel, g_euler = core.navigation(meas)  # filtered, a faulty reading corrected
            landed, resting = detect_landed(land, truth, pos, vel, armed, phase, descent,
                                            core.vertical_speed_sd())
            sp, status = guidance.update(t, pos, vel, g_euler, landed)
            phase, descent = status.phase, sp.w_fps * FT_TO_M
            if stop is None:  # the path errors are taken together after the flight
                trace.path_pos.append(truth.pos_ned_m)
            else:  # the caller reads them as the flight goes
                trace.path_err.append(float(_point_to_polyline(truth.pos_ned_m[None, :],
                                                               poly)[0]))
            if status.mission_state == "complete":
                landed_for += 1.0 / scn.rate_hz
                if landed_for >= 1.0:
                    completed = True
                    armed = False
                    break
        else:
            landed, resting = detect_landed(
                land, truth, nav.pos_ned_m,
                body_to_ned_vec(*nav.euler_rad.tolist(), *nav.vel_body_mps.tolist()), armed,
                phase, descent)
            sp = Setpoint(t, 0.0, 0.0, 0.0, 0.0)
        down = pos[2] if guidance is not None else nav.pos_ned_m[2]  # (as the vehicle reads it)
        low = near_ground(-down, status.phase if guidance is not None else "")
        touching = guidance is not None and in_ground_effect(-down, status.phase)
        # the controller's model updated after the command, as the vehicle does it (its loop:
        # the cycle's solve uses the model made from the last cycle's estimate)
        out = core.step(meas, sp, landed=resting, excite=not low,
                        freeze_theta=touching, defer_model=True)
        core.update_model(out.estimate)
        if stop is not None:
            stopped = stop(t, truth, out, trace.path_err[-1] if guidance is not None else None)
            if stopped is not None:
                trace.t.append(t)
                trace.theta.append(out.estimate.theta)
                break
        w_est = out.estimate.wind_ned_mps
        if w_est is not None and not truth.on_ground:
            dw = w_est - truth.wind_ned_mps  # (its norm as np.linalg.norm computes it)
            trace.wind_err.append(math.sqrt(float(dw.dot(dw))))
            trace.wind_last = (w_est, truth.wind_ned_mps)
        plant.set_command(out.command.u, armed)
        plant.advance(dt_us)
        trace.t.append(t)
        trace.theta.append(out.estimate.theta)
        if record is not None:
            record.append((t, truth, out))
        if progress is not None and len(trace.t) % 250 == 0:
            progress(t, scn.duration_s)
    truth = plant.truth()
    if poly is not None and trace.path_pos:
        trace.path_err = path_errors(trace.path_pos, poly)
    if guidance is None:
        completed = not truth.crashed
    m = _metrics(scn, ctrl, core, truth, trace, completed, fault_t, nominal, sched,
                 time.monotonic() - wall0)
    m["stopped"] = stopped
    return m


def _converged_s(t: np.ndarray, est: np.ndarray, truth: float, t0: float) -> float | None:
    ok = np.abs(est - truth) <= CONVERGE_TOL * max(abs(truth), 1e-9)
    after = t >= t0
    if not after.any() or not ok[after][-1]:
        return None
    bad = np.nonzero(after & ~ok)[0]
    first_ok = t0 if not bad.size else t[bad[-1] + 1] if bad[-1] + 1 < len(t) else None
    return None if first_ok is None else float(first_ok - t0)


def _metrics(scn, ctrl, core: FlightCore, truth, trace: _Trace, completed, fault_t, nominal,
             sched, wall_s) -> dict[str, Any]:
    t = np.array(trace.t)
    theta = np.array(trace.theta) if trace.theta else np.zeros((0, len(core.config.theta_names)))
    final_truth = sched.true_params(nominal, truth.t_us)
    params = {}
    for i, n in enumerate(core.config.theta_names):
        tv = getattr(final_truth, n)
        fin = float(theta[-1, i]) if len(theta) else float("nan")
        params[n] = {
            "truth": tv, "final": fin, "abs_err": abs(fin - tv),
            "converged_s": _converged_s(t, theta[:, i], tv, fault_t or 0.0) if len(t) else None,
        }
    pe = np.array(trace.path_err)
    y = truth.x[[S.u, S.v, S.w, S.p, S.q, S.r]]
    m = {
        "scenario": scn.name,
        "controller": ctrl,
        "completed": bool(completed and not truth.crashed),
        "crashed": bool(truth.crashed),
        "crash_reason": truth.crash_reason,
        "sim_s": truth.t_s,
        "wall_s": wall_s,
        "rms_path_error_m": float(np.sqrt(np.mean(pe ** 2))) if pe.size else None,
        "max_path_error_m": float(pe.max()) if pe.size else None,
        "final_output_error": float(np.linalg.norm(y)),
        "fault_detected_s": (None if core.first_fault_s is None or fault_t is None
                             else core.first_fault_s - fault_t),
        "faults_reported": list(dict.fromkeys(core.faults_raised)),
        "sensor_fault_detected_s": _since(core.first_sensor_fault_s, _sensor_fault_t(scn)),
        "sensor_fault_first_s": core.first_sensor_fault_s,
        "sensor_fault": None if core.sensor_fault is None else list(core.sensor_fault[:2]),
        "params": params,
        # the joint EKF's wind estimate against the plant's wind (steady plus gusts), airborne;
        # None when the filter has no wind states (CoreConfig.wind_states off)
        "wind_rms_error_mps": (float(np.sqrt(np.mean(np.square(trace.wind_err))))
                               if trace.wind_err else None),
        "wind_final_mps": (None if trace.wind_last is None else
                           {"estimate": [round(float(v), 3) for v in trace.wind_last[0]],
                            "truth": [round(float(v), 3) for v in trace.wind_last[1]]}),
        "model_updates": core.stats.model_updates,
        "mpc_fallbacks": core.stats.mpc_fallbacks,
        "handovers": core.stats.handovers,
        "gated": core.stats.gated,
    }
    m["failures"] = check(scn, m)
    m["passed"] = not m["failures"]
    return m


def _since(t: float | None, onset: float | None) -> float | None:
    """Detection delay: t - onset; None if nothing was detected or nothing was injected;
    negative: a detection before the fault (a false alarm)."""
    return None if t is None or onset is None else t - onset


def check(scn: Scenario, m: dict) -> list[str]:
    """The scenario's criteria that the metrics miss (empty: passed)."""
    c = scn.criteria
    out = []
    if "completed" in c and m["completed"] != c["completed"]:
        out.append(f"completed={m['completed']} (wanted {c['completed']})")
    if "crashed" in c and m["crashed"] != c["crashed"]:
        out.append(f"crashed={m['crashed']} ({m['crash_reason']})")
    if "max_path_error_m" in c and m["max_path_error_m"] is not None and \
            m["max_path_error_m"] > c["max_path_error_m"]:
        out.append(f"max_path_error_m={m['max_path_error_m']:.2f} > {c['max_path_error_m']}")
    if "final_output_error_max" in c and m["final_output_error"] > c["final_output_error_max"]:
        out.append(f"final_output_error={m['final_output_error']:.3f} > "
                   f"{c['final_output_error_max']}")
    if _sensor_fault_t(scn) is None and m.get("sensor_fault_first_s") is not None:
        out.append(f"sensors flagged inconsistent at {m['sensor_fault_first_s']:.2f} s with no "
                   "sensor fault injected (a false alarm)")
    if "sensor_detected_s_max" in c:
        d = m.get("sensor_fault_detected_s")
        if d is None or not 0.0 <= d <= c["sensor_detected_s_max"]:
            out.append(f"sensor_fault_detected_s={d} (wanted 0 .. {c['sensor_detected_s_max']})")
    if "sensor_fault" in c and m.get("sensor_fault") != list(c["sensor_fault"]):
        out.append(f"sensor_fault={m.get('sensor_fault')} (wanted {c['sensor_fault']})")
    if "faults_reported" in c and sorted(m.get("faults_reported", [])) != \
            sorted(c["faults_reported"]):
        out.append(f"faults_reported={m.get('faults_reported')} (wanted {c['faults_reported']})")
    if "wind_rms_error_mps_max" in c:
        we = m.get("wind_rms_error_mps")
        if we is None or we > c["wind_rms_error_mps_max"]:
            out.append(f"wind_rms_error_mps={we} (wanted <= {c['wind_rms_error_mps_max']})")
    for name, lim in c.get("converged_s_max", {}).items():
        conv = m["params"].get(name, {}).get("converged_s")
        if conv is None or conv > lim:
            out.append(f"{name} converged_s={conv} (wanted <= {lim})")
    return out


# -- the MAVLink transport: the same scenario through the three processes ----------------------

MAVLINK_CTRL = {"fta-mpc": 0, "mpc": 1, "baseline": 2, "hinf": 3}
_FAULT_NAMES = {"Xu": "xu", "Ac": "ac", "Alon": "alon", "col": "col"}


def _sitl_params(scn: Scenario, seed: int) -> dict[str, float]:
    p: dict[str, float] = {"SIM_SEED": seed, "SIM_TRUTH_HZ": 25}
    for k, v in scn.noise.items():
        p[f"SIM_NSE_{k}"] = v
    for key, value in scn.wind.items():
        p[WIND_FIELDS[key]] = value
    ic = scn.initial
    if ic.get("alt_m", 0.0) > 0.0:
        p["SIM_IC_ALT"] = ic["alt_m"]
        for c, v in zip("UVW", ic.get("uvw_fps", [0, 0, 0]), strict=True):
            p[f"SIM_IC_{c}"] = v * FT_TO_M
        for c, v in zip("PQR", ic.get("pqr_radps", [0, 0, 0]), strict=True):
            p[f"SIM_IC_{c}"] = v
        p["SIM_IC_RFB"] = ic.get("rfb", 0.0)
    if "psi_deg" in ic:
        p["SIM_IC_PSI"] = ic["psi_deg"]
    return p


def run_mavlink(scn: Scenario, controller: str | None = None, seed: int | None = None,
                progress: Callable[[float, float], None] | None = None,
                workdir: Path | None = None, rerun: str = "off",
                after: Callable[[Any], None] | None = None) -> dict[str, Any]:
    """Fly a scenario through heli-sitl and heli-autopilot (lockstep) from a ground station.

    rerun: the flight view (gcs_tools.procs.launch); 'auto' = a viewer with a display, else
    <workdir>/flight.rrd (its path in the result's 'flight_view'). after: called with the
    ground station once the flight is over, before the processes stop (a caller's own checks
    of the vehicle, e.g. a test's).

    The metrics are those of run_inproc; the truth comes from the plant's SIM_STATE (routed by
    the autopilot), the estimates from the autopilot's NAMED_VALUE_FLOAT stream. The oracle
    needs the truth inside the autopilot: in-process only.
    """
    ctrl = _mavlink_controller(scn, controller)
    seed = scn.seed if seed is None else seed
    work = Path(workdir or tempfile.mkdtemp(prefix=f"heli-{scn.name}-"))
    _write_params(scn, ctrl, seed, work)
    rerun = resolve_rerun(rerun, work)
    wall0 = time.monotonic()
    # paced on the ground (IDLE_PACE, as the fleet's and the test stacks' vehicles): disarmed
    # and flat out, the two processes took the CPU the ground station needed for the upload
    # and the arming, the longer the more loaded the machine (a 52 s mission over MAVLink: 61
    # s of the children's CPU and 72 s wall in the loaded test suite, 10 and 9 alone)
    with launch(work, sitl_args=("--model", scn.model), rerun=rerun,
                autopilot_args=IDLE_PACE) as gs:
        out = _fly_one(gs, scn, ctrl, progress)
        if after is not None:
            after(gs)
    out["wall_s"] = time.monotonic() - wall0
    if rerun.startswith("save="):
        out["flight_view"] = rerun[5:]
    return out


def run_fleet(scn: Scenario, n: int, controller: str | None = None, seed: int | None = None,
              workdir: Path | None = None) -> dict[str, Any]:
    """The scenario on N vehicles at once (system ids 1..N, one ground station; vehicle K's
    plant seeded seed + K - 1, so each flies its own noise and turbulence): the metrics of
    run_mavlink per vehicle (``vehicles``: system id -> metrics), ``passed`` when all pass."""
    from gcs_tools.procs import MAX_VEHICLES, launch_fleet

    if not isinstance(n, int) or not 1 <= n <= MAX_VEHICLES:
        raise ValueError(f"vehicles: {n!r} out of range (1..{MAX_VEHICLES})")
    ctrl = _mavlink_controller(scn, controller)
    seed = scn.seed if seed is None else seed
    work = Path(workdir or tempfile.mkdtemp(prefix=f"heli-{scn.name}-fleet-"))
    for k in range(1, n + 1):
        _write_params(scn, ctrl, seed + k - 1, work / f"vehicle-{k}")
    wall0 = time.monotonic()
    # paced on the ground (IDLE_PACE), flat out once armed: N idle vehicles flat out flood the
    # one ground station, and on a loaded machine the arming's COMMAND_ACK, queued behind their
    # telemetry, missed all four tries (3 s each, wall clock)
    with launch_fleet(work, n, sitl_args=("--model", scn.model),
                      autopilot_args=IDLE_PACE) as fleet, \
            concurrent.futures.ThreadPoolExecutor(n) as pool:
        jobs = {k: pool.submit(_fly_one, v, scn, ctrl, None)
                for k, v in fleet.vehicles.items()}
        per = {k: j.result() for k, j in jobs.items()}
    return {"scenario": scn.name, "vehicles": per, "passed": all(m["passed"] for m in
                                                                 per.values()),
            "wall_s": time.monotonic() - wall0}


def _mavlink_controller(scn: Scenario, controller: str | None) -> str:
    ctrl = controller or scn.controller
    if ctrl not in MAVLINK_CTRL:
        raise ValueError(f"controller {ctrl!r} runs in process only (--transport inproc)")
    return ctrl


def _write_params(scn: Scenario, ctrl: str, seed: int, work: Path) -> None:
    """The plant's and the autopilot's parameter files for this scenario in work/."""
    work.mkdir(parents=True, exist_ok=True)
    (work / "heli-sitl.parm").write_text("".join(f"{k} {v}\n" for k, v in
                                                 _sitl_params(scn, seed).items()))
    ap = {"CTRL_TYPE": MAVLINK_CTRL[ctrl], "MAV_RATE_EST": 10,
          "CTRL_RATE_HZ": int(scn.rate_hz)}
    if "probe" in scn.core:
        ap["EST_PROBE_EN"] = int(bool(scn.core["probe"]))
    if "wind_states" in scn.core:
        ap["EST_WIND_EN"] = int(bool(scn.core["wind_states"]))
    (work / "heli-autopilot.parm").write_text("".join(f"{k} {v}\n" for k, v in ap.items()))


def acked_clock(gs, cmd: int, send: Callable[[], Any]) -> tuple[Any, float]:
    """send() a command the vehicle gs targets acknowledges with COMMAND_ACK of cmd; its result
    and the vehicle's clock (s) when that ACK arrived, taken on the link's I/O thread (when a
    loaded caller wakes up after it, the lockstep simulation has run on), else the clock as
    last reported."""
    sysid = gs.target_system
    acked: list[float] = []

    def pred(m) -> bool:  # on the I/O thread: the clock as of this ACK's arrival
        if m.get_srcSystem() == sysid and m.command == cmd and not acked:
            acked.append(gs.telemetry.vehicle_time_s() or 0.0)
        return False

    with gs.subscribe(["COMMAND_ACK"], pred):
        res = send()
    return res, acked[0] if acked else gs.telemetry.vehicle_time_s() or 0.0


def _fly_one(gs, scn: Scenario, ctrl: str, progress) -> dict[str, Any]:
    """The scenario flown on the vehicle gs targets: mission, arming, faults, the flight's
    messages from that system only, its metrics.

    Times are the vehicle's (simulation time), never the ground station's: t0 is the vehicle's
    clock when the start's COMMAND_ACK arrived (taken on the link's I/O thread, not when a
    loaded caller woke up), and each fault is measured from the onset the plant reports (its
    "SIM: fault ... at T s" STATUSTEXT): T, or the vehicle's time when that report arrived if
    the PARAM_SETs reached the plant after T (in lockstep the simulation runs on while a loaded
    ground station lags; the plant then starts the fault on receipt). ``fault_late_s`` says by
    how much the latest fault landed after its nominal onset (0.0: on time).
    """
    mission = build_mission(scn)
    nominal = model.load(scn.model)
    names = tuple(scn.core.get("theta_names", model.ESTIMABLE))
    types = ["SIM_STATE", "NAMED_VALUE_FLOAT", "STATUSTEXT", "MISSION_ITEM_REACHED",
             "MISSION_CURRENT", "EXTENDED_SYS_STATE", "ATTITUDE"]
    sysid = gs.target_system
    with gs.subscribe(types, lambda m: m.get_srcSystem() == sysid) as w:
        if mission is not None:
            items = mission_files.double_circle(*HOME, **{
                k: v for k, v in scn.mission.items() if k != "name"})
            gs.mission.upload(items)
            gs.action.arm()
            _, t0 = acked_clock(gs, 300, gs.mission.start)  # MAV_CMD_MISSION_START
        else:
            items = None
            res, t0 = acked_clock(gs, 400, lambda: gs.command_long(400, 1, 21196))
            if res != 0:  # (airborne: a forced arm)
                raise RuntimeError(f"scenario {scn.name}: arming refused ({res})")
        for f in scn.faults:
            if "sensor" in f:
                mode = f["mode"].lower()
                gs.faults.inject(f"s{f['sensor'].lower()}",
                         mode if mode == "freeze" else f"{mode}:{f.get('value', 0.0)}",
                         at_s=t0 + f["at_s"])
                continue
            gs.faults.inject(_FAULT_NAMES[f["param"]], f["value"], at_s=t0 + f["at_s"],
                     ramp_s=f.get("ramp_s", 0.0))
        m = _collect(w, gs, scn, items, t0, progress)
    return _mavlink_metrics(scn, ctrl, m, mission, nominal, names)


# the plant's report of a fault it scheduled (sitl.sim_params.apply_fault_group, sent as
# "SIM: <text>"): the kind, and the onset in simulation seconds (mode "none": a clearing)
_ONSET_RE = re.compile(
    r"^SIM: (fault|sensor|actuator) \S+ (?!none )(?:.* )?at (-?\d+(?:\.\d+)?) s$")


def plant_onset(text: str, vt: float) -> tuple[str, float] | None:
    """(kind, effective onset s) from the plant's fault report received at vehicle time vt:
    the onset it names, or vt if that is already past (the plant starts a fault whose onset
    it received late at once); None for any other text. kind: fault | sensor | actuator."""
    m = _ONSET_RE.match(text)
    if m is None:
        return None
    return m.group(1), max(float(m.group(2)), vt)


def _collect(w, gs, scn: Scenario, items, t0: float, progress) -> dict:
    last_seq = len(items) - 1 if items else None
    truth, est, texts = [], {}, []
    onsets: dict[str, list[float]] = {}
    reached_last = landed = crashed = False
    vt = t0
    stall = time.monotonic()
    while vt < t0 + scn.duration_s:
        msg = w.get(0.5)
        if msg is None:
            if time.monotonic() - stall > 30.0:
                raise RuntimeError(f"scenario {scn.name}: the vehicle's clock stopped at {vt}")
            continue
        stall = time.monotonic()
        t = msg.get_type()
        comp = msg.get_srcComponent()
        if t == "ATTITUDE":  # the vehicle's time in the queue's order (not the link's latest:
            vt = max(vt, msg.time_boot_ms * 1e-3)  # a loaded reader lags behind the I/O thread)
        if t == "SIM_STATE":
            truth.append((vt, msg))
        elif t == "NAMED_VALUE_FLOAT" and comp == 1:
            est.setdefault(msg.name, []).append((msg.time_boot_ms * 1e-3, msg.value))
        elif t == "STATUSTEXT":
            texts.append((vt, comp, msg.text))
            if (on := plant_onset(msg.text, vt)) is not None:
                onsets.setdefault(on[0], []).append(on[1])
            if "CRASH" in msg.text:
                crashed = True
                break
        elif t == "MISSION_ITEM_REACHED" and comp == 1 and msg.seq == last_seq:
            reached_last = True
        elif t == "MISSION_CURRENT" and comp == 1 and last_seq and msg.seq == last_seq:
            # the last item (the landing) current: MISSION_ITEM_REACHED is sent once, and a
            # datagram lost on a loaded loopback left a flown mission "not completed" (as QGC
            # follows progress, by the streamed MISSION_CURRENT too); landed while the last
            # item is current is the end
            reached_last = True
        elif t == "EXTENDED_SYS_STATE" and comp == 1 and reached_last:
            landed = msg.landed_state == 1
            if landed:
                break
        if progress is not None and t == "ATTITUDE" and msg.time_boot_ms % 5000 < 100:
            progress(vt - t0, scn.duration_s)
    return {"truth": truth, "est": est, "texts": texts, "crashed": crashed,
            "completed": (landed if items else not crashed), "t0": t0, "t_end": vt,
            "onsets": onsets}


def _onset(c: dict, kind: str, nominal: float | None) -> tuple[float | None, float | None]:
    """(onset s from t0, lateness s) of the first fault of a kind: as the plant reported it,
    else the nominal one (lateness None: the plant's report was not heard)."""
    if nominal is None:
        return None, None
    heard = c["onsets"].get(kind)
    if not heard:
        return nominal, None
    on = min(heard) - c["t0"]
    return on, max(0.0, on - nominal)


def _mavlink_metrics(scn, ctrl, c, mission, nominal, names) -> dict[str, Any]:
    t0 = c["t0"]
    fault_t, late = _onset(c, "fault", min((f["at_s"] for f in scn.faults if "sensor" not in f),
                                           default=None))
    sensor_t, sensor_late = _onset(c, "sensor", _sensor_fault_t(scn))
    sched = _schedule(scn)
    final_truth = sched.true_params(nominal, int(1e12))
    pe = []
    y = np.zeros(6)
    for _, s in c["truth"]:
        pos = geodetic_to_ned(*sim_state_geodetic(s), *HOME)
        if mission is not None:
            pe.append(float(path_error_m(pos, mission)))
        v_b = body_to_ned(s.roll, s.pitch, s.yaw).T @ np.array([s.vn, s.ve, s.vd])
        y = np.concatenate([v_b * M_TO_FT, [s.xgyro, s.ygyro, s.zgyro]])
    params = {}
    for n in names:
        key = {"Xu": "XU", "Zcol": "ZCOL", "Ncol": "NCOL", "Ac": "AC", "Alon": "ALON"}[n]
        series = c["est"].get(f"{key}_EST", [])
        tv = getattr(final_truth, n)
        if series:
            ts = np.array([a for a, _ in series]) - t0
            vs = np.array([b for _, b in series])
            fin = float(vs[-1])
            conv = _converged_s(ts, vs, tv, fault_t or 0.0)
        else:
            fin, conv = float("nan"), None
        params[n] = {"truth": tv, "final": fin, "abs_err": abs(fin - tv), "converged_s": conv}
    detected = [vt for vt, comp, text in c["texts"] if comp == 1 and text.startswith("FAULT")]
    raised = [text[6:].split(":")[0] for _, comp, text in c["texts"]
              if comp == 1 and text.startswith("FAULT ")]
    sensor = [vt for vt, comp, text in c["texts"]
              if comp == 1 and text.startswith("EKF: sensors disagree")]
    named = [text.split()[3:5] for _, comp, text in c["texts"]
             if comp == 1 and text.startswith("EKF: sensor fault ")]  # "... U (bias): ..."
    pe_a = np.array(pe)
    crash = [text for _, _, text in c["texts"] if "CRASH" in text]
    m = {
        "scenario": scn.name, "controller": ctrl, "transport": "mavlink",
        "completed": bool(c["completed"] and not c["crashed"]), "crashed": bool(c["crashed"]),
        "crash_reason": crash[0] if crash else "",
        "sim_s": c["t_end"] - t0,
        "rms_path_error_m": float(np.sqrt(np.mean(pe_a ** 2))) if pe_a.size else None,
        "max_path_error_m": float(pe_a.max()) if pe_a.size else None,
        "final_output_error": float(np.linalg.norm(y)),
        "fault_detected_s": (detected[0] - t0 - fault_t if detected and fault_t is not None
                             else None),
        "faults_reported": list(dict.fromkeys(raised)),
        "sensor_fault_detected_s": _since(sensor[0] - t0 if sensor else None, sensor_t),
        "sensor_fault_first_s": sensor[0] - t0 if sensor else None,
        "sensor_fault": [named[0][0], named[0][1].strip("():")] if named else None,
        "params": params,
        # how late the plant started the faults (from its own reports; None: none heard)
        "fault_late_s": late, "sensor_fault_late_s": sensor_late,
    }
    m["failures"] = check(scn, m)
    m["passed"] = not m["failures"]
    return m
