"""Command smoothness and path error on the nominal double circle, calm and windy.

Per flight: the rms change per control cycle of each command (d_lat, d_lon, d_ped, d_col,
fractions of the [-1, 1] travel) while airborne on the mission, the same in the steady climb
(3.5-8 s) and in cruise, the rms noise of the u setpoint in the climb (ft/s, about its 0.5 s
moving average), the rms and max path error (m), and whether the mission completed.

    PYTHONPATH=. python3 tests/bench/bench_smoothness.py [--speeds 0.5 2 3] [--json FILE]
        [--core JSON] [--noise JSON] [--duration S] [--sources]

--noise: navigation noise overrides (SIM_NSE_ keys, SI: {"U": 0, ...}) to find where the chatter
comes from (one channel's noise at a time); --core: CoreConfig overrides (the smooth setting:
'{"disturbance_gain_xy": 0.05}', MPC_DIST_GAIN_XY); --duration: a shorter flight (the climb is
3.5-8 s, cruise from 20 s). --sources flies the first speed calm once per suspect instead: as
configured, each group of navigation noise off (velocities, rates, attitude, position), all of
it off, and the MPC's disturbance estimate on the horizontal velocities off
(CoreConfig.disturbance_gain_xy 0); what a row's steps lose is that source's share. (Without
any noise the steps left in cruise are the answer to the double circle's corners: 15 degrees
at every waypoint, stepping the velocity command by 2 v sin(7.5 deg) when flown as kinks;
blended and jerk-limited (autopilot.scurve) the cyclics' went 0.012/0.013 -> 0.002/0.001 at
2 m/s.)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np

from gcs_tools import scenario

WIND = {"speed_mps": 3.0, "from_deg": 270.0, "turb_mps": 0.5}

_GROUPS = {"velocity": ("U", "V", "W"), "rates": ("P", "Q", "R"), "attitude": ("PHI", "THE", "PSI"),
           "position": ("N", "E", "D")}
#: --sources: (label, navigation noise overrides, CoreConfig overrides)
SOURCES: tuple[tuple[str, dict, dict], ...] = (
    ("as configured", {}, {}),
    *((f"no {g} noise", dict.fromkeys(chs, 0.0), {}) for g, chs in _GROUPS.items()),
    ("no noise at all", {ch: 0.0 for chs in _GROUPS.values() for ch in chs}, {}),
    ("no disturbance est. u v", {}, {"disturbance_gain_xy": 0.0}),
)


def _rms_step(u: np.ndarray) -> list[float]:
    return [float(x) for x in np.sqrt(np.mean(np.diff(u, axis=0) ** 2, axis=0))]


def _noise(x: np.ndarray, n: int = 25) -> float:
    if len(x) < n:
        return float("nan")
    smooth = np.convolve(x, np.ones(n) / n, mode="same")
    core = slice(n, len(x) - n)
    return float(np.sqrt(np.mean((x - smooth)[core] ** 2)))


def fly(speed: float, wind: bool, core: dict | None = None, name: str = "nominal",
        faults: list | None = None, noise: dict | None = None,
        duration_s: float | None = None) -> dict:
    scn = scenario.load(name)
    mission = {**scn.mission, "speed_mps": speed}
    dur = duration_s or (200.0 if speed >= 1.5 else 400.0)
    scn = dataclasses.replace(scn, mission=mission, duration_s=dur,
                              wind=WIND if wind else {}, core={**scn.core, **(core or {})},
                              noise={**scn.noise, **(noise or {})})
    if faults is not None:
        scn = dataclasses.replace(scn, faults=faults)
    rec: list = []
    c0 = time.process_time()
    m = scenario.run_inproc(scn, record=rec)
    cpu = time.process_time() - c0
    t = np.array([r[0] for r in rec])
    u = np.array([r[2].command.u for r in rec])
    usp = np.array([r[2].setpoint.u_fps for r in rec])
    utrue = np.array([r[1].x[0] for r in rec])
    alt = np.array([-r[1].pos_ned_m[2] for r in rec])
    air = alt > 0.5
    climb = (t >= 3.5) & (t <= 8.0)
    cruise = air & (t > 20.0) & (alt > 9.0)
    probing = np.array([r[2].probing for r in rec])
    return {
        "speed": speed, "wind": wind, "completed": m["completed"],
        "rms_path_m": m["rms_path_error_m"], "max_path_m": m["max_path_error_m"],
        "step_air": _rms_step(u[air]), "step_climb": _rms_step(u[climb]),
        "step_cruise": _rms_step(u[cruise]),
        "usp_noise_climb": _noise(usp[climb]), "u_noise_climb": _noise(utrue[climb]),
        "probing_frac": float(probing[air].mean()), "sensor_first_s": m["sensor_fault_first_s"],
        "faults": m["faults_reported"], "cpu_s": cpu,
    }


def fmt(r: dict) -> str:
    f = lambda xs: "/".join(f"{x:.3f}" for x in xs)  # noqa: E731
    return (f"v={r['speed']:.1f} wind={'y' if r['wind'] else 'n'} done={r['completed']!s:5} "
            f"path rms {r['rms_path_m']:.2f} max {r['max_path_m']:.2f} | "
            f"step air {f(r['step_air'])}"
            f" climb {f(r['step_climb'])} cruise {f(r['step_cruise'])} | u_sp noise "
            f"{r['usp_noise_climb']:.3f} (u {r['u_noise_climb']:.3f}) probe {r['probing_frac']:.2f}"
            f" sensor {r['sensor_first_s']} faults {r['faults']} cpu {r['cpu_s']:.0f}s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", type=float, nargs="+", default=[0.5, 2.0, 3.0])
    ap.add_argument("--calm-only", action="store_true")
    ap.add_argument("--core", type=json.loads, default=None, help="CoreConfig overrides, JSON")
    ap.add_argument("--noise", type=json.loads, default=None,
                    help="navigation noise overrides (SIM_NSE_ keys, SI), JSON")
    ap.add_argument("--duration", type=float, default=None, help="simulated s (a segment)")
    ap.add_argument("--sources", action="store_true",
                    help="where the chatter comes from: one flight per suspect source")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    out = []
    if a.sources:
        for label, noise, core in SOURCES:
            r = fly(a.speeds[0], False, {**(a.core or {}), **core},
                    noise={**(a.noise or {}), **noise}, duration_s=a.duration)
            r["source"] = label
            print(f"{label:24s} {fmt(r)}", flush=True)
            out.append(r)
    for speed in [] if a.sources else a.speeds:
        for wind in (False,) if a.calm_only else (False, True):
            r = fly(speed, wind, a.core, noise=a.noise, duration_s=a.duration)
            print(fmt(r), flush=True)
            out.append(r)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
