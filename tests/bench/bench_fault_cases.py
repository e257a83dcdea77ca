"""Fault cases 1-4 flown by every controller: rms path error and fta-mpc / oracle ratio.

    python tests/bench/bench_fault_cases.py [--workers 2] [--cases ...] [--controllers ...]
        [--core JSON] [--no-probe-rows] [--wind 3,270,0.5]

In-process scenarios (plant library + flight core), independent runs on a local process pool.
Prints a table; asserts nothing. Also prints the cost and the use of the probing signal: rms
path error and parameter convergence of fta-mpc with and without it (--no-probe-rows: not).
--core: CoreConfig overrides on top of each scenario's (a tuning flown before it becomes the
default); --controllers: a subset of the table's columns; --wind: every case in that wind.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from concurrent.futures import ProcessPoolExecutor

from gcs_tools import scenario
from gcs_tools.cli.scenario import parse_wind

CONTROLLERS = ("fta-mpc", "mpc", "oracle", "baseline")


WIND: dict = {}  # --wind, set in the workers by _init


def _init(wind: dict) -> None:
    WIND.update(wind)


def _run(job):
    name, ctrl, probe, core = job
    scn = scenario.load(name)
    scn.core = {**scn.core, **json.loads(core)}
    if WIND:
        scn = dataclasses.replace(scn, wind=dict(WIND))
    if probe is not None:
        scn.core = {**scn.core, "probe": probe}
    m = scenario.run_inproc(scn, controller=ctrl)
    return job, m


def fmt(m) -> str:
    if m["crashed"]:
        return f"CRASH@{m['sim_s']:5.0f}s"
    if not m["completed"]:
        return "incomplete"
    return f"{m['rms_path_error_m']:8.3f} m"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cases", nargs="*", default=[f"fault-case-{i}" for i in range(1, 5)])
    ap.add_argument("--controllers", nargs="*", default=list(CONTROLLERS),
                    choices=CONTROLLERS)
    ap.add_argument("--core", default="{}", help="CoreConfig overrides, JSON")
    ap.add_argument("--no-probe-rows", action="store_true")
    ap.add_argument("--wind", default=None, help="SPD[,FROM_DEG[,TURB]] for every case")
    a = ap.parse_args()
    wind = parse_wind(a.wind) if a.wind else {}
    ctrls = a.controllers
    core = json.dumps(json.loads(a.core), sort_keys=True)
    jobs = [(c, k, None, core) for c in a.cases for k in ctrls]
    probe_cases = () if a.no_probe_rows else ("nominal", "fault-case-1", "fault-case-3")
    jobs += [(c, "fta-mpc", False, core) for c in probe_cases]
    with ProcessPoolExecutor(a.workers, initializer=_init, initargs=(wind,)) as pool:
        res = dict(pool.map(_run, jobs))
    if wind:
        print(f"in wind {wind}")
    print(f"{'case':14s}" + "".join(f"{k:>14s}" for k in ctrls) + "   fta/oracle")
    for c in a.cases:
        row = {k: res[(c, k, None, core)] for k in ctrls}
        f, o = row.get("fta-mpc"), row.get("oracle")
        ratio = (f"{f['rms_path_error_m'] / o['rms_path_error_m']:10.2f}"
                 if f and o and f["completed"] and o["completed"] else "       n/a")
        print(f"{c:14s}" + "".join(f"{fmt(m):>14s}" for m in row.values()) + "  " + ratio)
        if f is not None:
            conv = {n: p["converged_s"] for n, p in f["params"].items()
                    if p.get("converged_s") is not None}
            print(f"{'':14s}fta-mpc: max path {f['max_path_error_m']:.3f} m, detected "
                  f"{f['fault_detected_s']}, reported {f['faults_reported']}, converged_s "
                  f"{conv}")
    if probe_cases:
        print("probing (persistent excitation), fta-mpc with / without:")
    for c in probe_cases:
        on = res.get((c, "fta-mpc", None, core)) or _run((c, "fta-mpc", None, core))[1]
        off = res[(c, "fta-mpc", False, core)]
        conv = {n: (on["params"][n]["converged_s"], off["params"][n]["converged_s"])
                for n in ("Xu", "Ac") if n in on["params"]}
        print(f"  {c:14s} rms path error {fmt(on)} / {fmt(off)}; converged_s (with, "
              f"without) {conv}")


if __name__ == "__main__":
    main()
