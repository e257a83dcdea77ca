"""Sensor faults on every reading, in flight: named right, how fast, flown through.

    python tests/bench/bench_sensor_faults.py [--workers 2] [--seeds 3] [--at 20]
        [--only U,R,...] [--modes bias,drift,freeze] [--json FILE]

Each of the twelve readings the autopilot gets (u v w, p q r, phi theta psi, N E D) in each of
the plant's modes (bias, drift, freeze), injected into the double circle at 2 m/s
(sensor-bias-u's flight) at --at seconds, flown in process (plant library + flight core) on a
local process pool, one flight per seed. The sizes are the ones a ground station's failure
injection uses (gcs_tools' MAV_CMD_INJECT_FAILURE table) or, for the velocities, the
scenario's. Prints per case the reading named and how, the detection delay, the mission's end,
its max path error and the parameter faults reported (all false: no model fault is
injected); then the share that meets the fault-detection goal (named right, detected within
1 s, completed within 3 m of the path, no parameter fault). A drift's row also gives its
floor (autopilot.nav_kinematics.drift_floor_s): the earliest an ideal test, told the onset
and the shape, reaches the drift test's bound on average with the plant's noise; where it is
above 1 s no test at that bound meets the 1 s goal for that drift's size, and the summary
says which. Asserts nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from concurrent.futures import ProcessPoolExecutor

from autopilot.nav_check import DRIFT_BOUND, SENSORS
from autopilot.nav_kinematics import drift_floor_s
from gcs_tools import scenario

# (reading, mode) -> size: velocities m/s (drift m/s per s), rates rad/s, angles rad, positions m
SIZES = {
    "bias": {"U": 1.5, "V": 1.5, "W": 1.0, "P": 0.1, "Q": 0.1, "R": 0.1, "PHI": 0.1,
             "THE": 0.1, "PSI": 0.35, "N": 5.0, "E": 5.0, "D": 3.0},
    "drift": {"U": 0.3, "V": 0.3, "W": 0.3, "P": 0.01, "Q": 0.01, "R": 0.01, "PHI": 0.02,
              "THE": 0.02, "PSI": 0.05, "N": 1.0, "E": 1.0, "D": 1.0},
    "freeze": {k: 0.0 for k in ("U", "V", "W", "P", "Q", "R", "PHI", "THE", "PSI", "N", "E",
                                "D")},
}


def _run(job: tuple[str, str, float, float, int]) -> dict:
    sensor, mode, value, at_s, seed = job
    scn = dataclasses.replace(scenario.load("sensor-bias-u"), name=f"{sensor}-{mode}",
                              faults=[{"sensor": sensor, "mode": mode, "value": value,
                                       "at_s": at_s}], criteria={})
    m = scenario.run_inproc(scn, seed=seed)
    named = m["sensor_fault"]
    ok = (named == [sensor, mode] and m["sensor_fault_detected_s"] is not None
          and m["sensor_fault_detected_s"] <= 1.0 and m["completed"]
          and (m["max_path_error_m"] or 0.0) < 3.0 and not m["faults_reported"])
    return {"sensor": sensor, "mode": mode, "value": value, "seed": seed, "named": named,
            "detected_s": m["sensor_fault_detected_s"], "completed": m["completed"],
            "crashed": m["crashed"], "max_path_error_m": m["max_path_error_m"],
            "faults_reported": m["faults_reported"], "meets_goal": ok,
            "floor_s": (drift_floor_s(SENSORS.index(sensor), value, DRIFT_BOUND)
                        if mode == "drift" else None)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seeds", default="3", help="comma-separated plant seeds")
    ap.add_argument("--at", type=float, default=20.0, help="the onset, s into the mission")
    ap.add_argument("--only", default="", help="comma-separated readings (default all)")
    ap.add_argument("--modes", default="bias,drift,freeze")
    ap.add_argument("--json", help="write the rows to this file")
    a = ap.parse_args(argv)
    only = [s.strip().upper() for s in a.only.split(",") if s.strip()]
    modes = [s.strip().lower() for s in a.modes.split(",") if s.strip()]
    for mode in modes:
        if mode not in SIZES:
            ap.error(f"--modes: {mode!r} is not one of {', '.join(SIZES)}")
    for s in only:
        if s not in SIZES["bias"]:
            ap.error(f"--only: {s!r} is not one of {', '.join(SIZES['bias'])}")
    seeds = [int(s) for s in a.seeds.split(",")]
    jobs = [(s, mode, SIZES[mode][s], a.at, seed) for mode in modes for s in SIZES[mode]
            if not only or s in only for seed in seeds]
    print(f"{'reading':8} {'mode':6} {'size':>6} {'seed':>4}  {'named':12} {'found s':>7} "
          f"{'floor':>5} {'end':10} {'max m':>6}  parameter faults")
    rows = []
    with ProcessPoolExecutor(a.workers) as pool:
        for r in pool.map(_run, jobs):
            rows.append(r)
            end = "crashed" if r["crashed"] else "completed" if r["completed"] else "not done"
            named = " ".join(r["named"]) if r["named"] else "-"
            found = "-" if r["detected_s"] is None else f"{r['detected_s']:.2f}"
            pe = r["max_path_error_m"]
            floor = "" if r["floor_s"] is None else f"{r['floor_s']:.2f}"
            print(f"{r['sensor']:8} {r['mode']:6} {r['value']:6g} {r['seed']:4d}  {named:12} "
                  f"{found:>7} {floor:>5} {end:10} {pe if pe is None else round(pe, 2)!s:>6}  "
                  f"{', '.join(r['faults_reported']) or '-'}{'' if r['meets_goal'] else '  *'}",
                  flush=True)
    met = sum(r["meets_goal"] for r in rows)
    print(f"\nmeet the goal (named right, found within 1 s, completed within 3 m, no parameter "
          f"fault; * when not): {met} of {len(rows)}")
    over = sorted({(r["sensor"], r["floor_s"]) for r in rows
                   if r["floor_s"] is not None and r["floor_s"] > 1.0})
    if over:
        print("drifts whose floor is over 1 s (no test at the drift test's bound, "
              f"{DRIFT_BOUND:g}, flags them within 1 s on average at this size): "
              + ", ".join(f"{k} {f:.2f} s" for k, f in over))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
