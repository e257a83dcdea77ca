"""The plant's parameter table: SIM_ (simulation) and FLT_ (fault injection).

Every parameter is declared once, here, with its type, units, range, default and description.
Translating values into plant objects (PlantConfig, WindConfig, noise, FaultSchedule) is done by
the functions at the bottom, which the MAVLink wrapper calls when a value changes.
"""

from __future__ import annotations

import math

from autopilot.lib.geodesy import DEFAULT_HOME
from autopilot.lib.params import ParamDef, ParamStore, ParamTable
from sitl.faults import (
    ACTUATOR_CHANNELS,
    SENSOR_CHANNELS,
    SENSOR_UNITS,
    ActuatorFault,
    ActuatorMode,
    FaultSchedule,
    ModelFault,
    SensorFault,
    SensorMode,
)
from sitl.plant import PlantConfig
from sitl.wind import WindConfig

# Default navigation noise (1-sigma, SI) per SENSOR_CHANNELS entry: a good GNSS/INS solution.
DEFAULT_NOISE = {
    "U": 0.05, "V": 0.05, "W": 0.05,
    "P": 0.005, "Q": 0.005, "R": 0.005,
    "PHI": 0.002, "THE": 0.002, "PSI": 0.005,
    "N": 0.05, "E": 0.05, "D": 0.1,
}

PHYSICS_RATES = (100, 200, 250, 400, 500, 1000, 2000, 2500, 4000, 5000, 10000)

MODEL_FAULT_PARAMS = {  # FLT_ prefix -> (model fault name, units, value range, description)
    "XU": ("Xu", "1/s", (-10.0, 10.0), "speed damping Xu"),
    "AC": ("Ac", "", (-20.0, 20.0), "Bell-mixer gain Ac"),
    "ALON": ("Alon", "rad", (-2.0, 2.0), "longitudinal cyclic gain Alon"),
    "COL": ("col", "", (0.0, 2.0), "collective effectiveness factor on Zcol and Ncol"),
}


def _defs() -> list[ParamDef]:
    d = [
        ParamDef("SIM_RATE_HZ", "int", 1000, 100, 10000, "Hz",
                 "physics rate (a whole number of microseconds per step)",
                 choices={r: f"{r} Hz" for r in PHYSICS_RATES}),
        ParamDef("SIM_SPEEDUP", "float", 1.0, 0.01, 1000.0, "",
                 "real-time mode: simulated seconds per wall second"),
        ParamDef("SIM_SENS_HZ", "int", 100, 1, 1000, "Hz",
                 "real-time mode: rate of the navigation solution (lockstep: one per step)"),
        ParamDef("SIM_TRUTH_HZ", "int", 10, 0, 1000, "Hz",
                 "rate of SIM_STATE ground truth in simulation time; 0 = off"),
        ParamDef("SIM_SEED", "int", 0, 0, 2**24, "",
                 "seed of the noise and turbulence generators", reboot_required=True),
        ParamDef("SIM_HOME_LAT", "float", DEFAULT_HOME[0], -90.0, 90.0, "deg", "home latitude",
                 reboot_required=True),
        ParamDef("SIM_HOME_LON", "float", DEFAULT_HOME[1], -180.0, 180.0, "deg", "home longitude",
                 reboot_required=True),
        ParamDef("SIM_HOME_ALT", "float", DEFAULT_HOME[2], -500.0, 9000.0, "m",
                 "ground altitude at home, AMSL", reboot_required=True),
        ParamDef("SIM_CRASH_VZ", "float", 1.5, 0.1, 20.0, "m/s",
                 "touching down faster than this is a crash"),
        ParamDef("SIM_CRASH_ANG", "float", 60.0, 5.0, 90.0, "deg",
                 "roll or pitch beyond this is a crash (the linear model has left its range)"),
        ParamDef("SIM_ACT_RATE", "float", 0.0, 0.0, 1000.0, "1/s",
                 "actuator slew limit in normalised units per second; 0 = none"),
        ParamDef("SIM_WIND_SPD", "float", 0.0, 0.0, 30.0, "m/s", "steady wind speed"),
        ParamDef("SIM_WIND_DIR", "float", 0.0, 0.0, 360.0, "deg",
                 "direction the steady wind blows from"),
        ParamDef("SIM_WIND_TURB", "float", 0.0, 0.0, 10.0, "m/s",
                 "Dryden-type turbulence intensity per axis; 0 = off"),
        ParamDef("SIM_WIND_TLEN", "float", 50.0, 1.0, 2000.0, "m", "turbulence length scale"),
        ParamDef("SIM_IC_ALT", "float", 0.0, 0.0, 1000.0, "m",
                 "initial height above home; 0 = resting on the ground", reboot_required=True),
    ]
    for ch, unit in (("U", "m/s"), ("V", "m/s"), ("W", "m/s")):
        d.append(ParamDef(f"SIM_IC_{ch}", "float", 0.0, -30.0, 30.0, unit,
                          f"initial body velocity {ch.lower()} (airborne start)",
                          reboot_required=True))
    for ch in ("P", "Q", "R"):
        d.append(ParamDef(f"SIM_IC_{ch}", "float", 0.0, -10.0, 10.0, "rad/s",
                          f"initial body rate {ch.lower()} (airborne start)",
                          reboot_required=True))
    d.append(ParamDef("SIM_IC_RFB", "float", 0.0, -10.0, 10.0, "",
                      "initial yaw-damper state rfb (airborne start)", reboot_required=True))
    d.append(ParamDef("SIM_IC_TRIM", "int", 0, 0, 1, "",
                      "airborne start: 1 = in the model's steady state for the initial u, v, w "
                      "and r (hold the trim inputs, autopilot.lib.model.trim, to stay in it)",
                      choices={0: "off", 1: "on"}, reboot_required=True))
    d.append(ParamDef("SIM_IC_PSI", "float", 0.0, -180.0, 360.0, "deg", "initial heading",
                      reboot_required=True))
    for ch, unit in zip(SENSOR_CHANNELS, SENSOR_UNITS, strict=True):
        d.append(ParamDef(f"SIM_NSE_{ch}", "float", DEFAULT_NOISE[ch], 0.0, 100.0, unit,
                          f"navigation noise std dev on {ch.lower()}"))

    for key, (_, unit, (lo, hi), what) in MODEL_FAULT_PARAMS.items():
        d += [
            ParamDef(f"FLT_{key}_EN", "int", 0, 0, 1, "", f"fault on {what}: 1 = inject",
                     choices={0: "off", 1: "on"}),
            ParamDef(f"FLT_{key}_VAL", "float", 1.0 if key == "COL" else 0.0, lo, hi, unit,
                     f"faulted value of {what}"),
            ParamDef(f"FLT_{key}_T", "float", -1.0, -1.0, 1e6, "s",
                     f"{what}: simulation time of onset; -1 = when enabled"),
            ParamDef(f"FLT_{key}_RAMP", "float", 0.0, 0.0, 1e4, "s",
                     f"{what}: ramp duration from nominal; 0 = step"),
        ]
    amodes = {m.value: m.name.lower() for m in ActuatorMode}
    for ch in ACTUATOR_CHANNELS:
        d += [
            ParamDef(f"FLT_{ch}_MODE", "int", 0, 0, max(amodes), "",
                     f"{ch.lower()} actuator fault: 0 none 1 lock 2 hard-over 3 float 4 LOE",
                     choices=amodes),
            ParamDef(f"FLT_{ch}_VAL", "float", 1.0, -1.0, 1.0, "",
                     f"{ch.lower()} fault value: hard-over position, or LOE factor"),
            ParamDef(f"FLT_{ch}_T", "float", -1.0, -1.0, 1e6, "s",
                     f"{ch.lower()} fault onset time; -1 = when set"),
        ]
    smodes = {m.value: m.name.lower() for m in SensorMode}
    for ch, unit in zip(SENSOR_CHANNELS, SENSOR_UNITS, strict=True):
        d += [
            ParamDef(f"FLT_S{ch}_MODE", "int", 0, 0, max(smodes), "",
                     f"sensor fault on {ch.lower()}: 0 none 1 bias 2 drift 3 freeze",
                     choices=smodes),
            ParamDef(f"FLT_S{ch}_VAL", "float", 0.0, -1000.0, 1000.0, unit,
                     f"sensor {ch.lower()} bias ({unit}) or drift rate ({unit}/s)"),
            ParamDef(f"FLT_S{ch}_T", "float", -1.0, -1.0, 1e6, "s",
                     f"sensor {ch.lower()} fault onset time; -1 = when set"),
        ]
    return d


TABLE = ParamTable(_defs())


# -- values -> plant objects -------------------------------------------------------------------

def plant_config(store: ParamStore) -> PlantConfig:
    return PlantConfig(
        rate_hz=int(store["SIM_RATE_HZ"]),
        crash_vz_mps=store["SIM_CRASH_VZ"],
        crash_angle_rad=math.radians(store["SIM_CRASH_ANG"]),
        act_rate_per_s=store["SIM_ACT_RATE"],
        home_lat_deg=store["SIM_HOME_LAT"],
        home_lon_deg=store["SIM_HOME_LON"],
        home_alt_m=store["SIM_HOME_ALT"],
    )


def wind_config(store: ParamStore) -> WindConfig:
    return WindConfig(
        speed_mps=store["SIM_WIND_SPD"], from_deg=store["SIM_WIND_DIR"],
        turb_mps=store["SIM_WIND_TURB"], length_m=store["SIM_WIND_TLEN"],
    )


def noise_std(store: ParamStore) -> list[float]:
    return [store[f"SIM_NSE_{ch}"] for ch in SENSOR_CHANNELS]


def fault_group(name: str) -> str | None:
    """The FLT_ group a parameter belongs to ("XU", "DLAT", "SU", ...), or None."""
    if not name.startswith("FLT_"):
        return None
    return name[4:].rsplit("_", 1)[0]


def apply_fault_group(schedule: FaultSchedule, store: ParamStore, group: str,
                      now_us: int) -> str:
    """Rebuild one fault of the schedule from its FLT_ parameters; returns a description.

    A fault whose onset time is -1 starts now (when its parameters are set).
    """
    def onset(key: str) -> int:
        t = store[f"FLT_{key}_T"]
        return now_us if t < 0 else int(round(t * 1e6))

    if group in MODEL_FAULT_PARAMS:
        mname = MODEL_FAULT_PARAMS[group][0]
        if not store[f"FLT_{group}_EN"]:
            schedule.set_model_fault(None, name=mname)
            return f"fault {mname} cleared"
        mf = ModelFault(mname, store[f"FLT_{group}_VAL"], onset(group),
                        int(round(store[f"FLT_{group}_RAMP"] * 1e6)))
        schedule.set_model_fault(mf)
        return f"fault {mname} -> {mf.value:g} at {mf.start_us * 1e-6:.3f} s"
    if group in ACTUATOR_CHANNELS:
        ch = ACTUATOR_CHANNELS.index(group)
        amode = ActuatorMode(int(store[f"FLT_{group}_MODE"]))
        af = ActuatorFault(ch, amode, store[f"FLT_{group}_VAL"], onset(group))
        schedule.set_actuator_fault(af)
        return f"actuator {group} {amode.name.lower()} at {af.start_us * 1e-6:.3f} s"
    if group.startswith("S") and group[1:] in SENSOR_CHANNELS:
        ch = SENSOR_CHANNELS.index(group[1:])
        smode = SensorMode(int(store[f"FLT_{group}_MODE"]))
        sf = SensorFault(ch, smode, store[f"FLT_{group}_VAL"], onset(group))
        schedule.set_sensor_fault(sf)
        return f"sensor {group[1:]} {smode.name.lower()} at {sf.start_us * 1e-6:.3f} s"
    raise ValueError(f"unknown fault group {group!r}")


def fault_schedule(store: ParamStore, now_us: int = 0) -> FaultSchedule:
    """The whole schedule from the stored FLT_ values (at start-up)."""
    sched = FaultSchedule()
    groups = list(MODEL_FAULT_PARAMS) + list(ACTUATOR_CHANNELS) + [f"S{c}" for c in
                                                                    SENSOR_CHANNELS]
    for g in groups:
        apply_fault_group(sched, store, g, now_us)
    return sched
