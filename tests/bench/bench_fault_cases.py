"""Fault cases 1-4 flown by every controller: rms path error and fta-mpc / oracle ratio.

    python tests/bench/bench_fault_cases.py [--workers 2] [--cases ...] [--wind 3,270,0.5]

In-process scenarios (plant library + flight core), independent runs on a local process pool.
Prints a table (and fta-mpc's time to 10 % of the truth of each faulted parameter); asserts
nothing. Also prints the cost and the use of the probing signal: rms path error and parameter
convergence of fta-mpc with and without it. ``--wind`` flies every case in that wind instead.
"""

from __future__ import annotations

import argparse
import dataclasses
from concurrent.futures import ProcessPoolExecutor

from gcs_tools import scenario
from gcs_tools.cli.scenario import parse_wind

CONTROLLERS = ("fta-mpc", "mpc", "oracle", "baseline")
FAULTED = {"fault-case-1": ("Xu",), "fault-case-2": ("Xu",), "fault-case-3": ("Ac",),
           "fault-case-4": ("Zcol", "Ncol"), "fault-case-1-wind": ("Xu",)}


WIND: dict = {}  # --wind, set in the workers by _init


def _init(wind: dict) -> None:
    WIND.update(wind)


def _run(job):
    name, ctrl, probe = job
    scn = scenario.load(name)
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
    ap.add_argument("--wind", default=None, help="SPD[,FROM_DEG[,TURB]] for every case")
    a = ap.parse_args()
    wind = parse_wind(a.wind) if a.wind else {}
    jobs = [(c, k, None) for c in a.cases for k in CONTROLLERS]
    probe_cases = ("nominal", "fault-case-1", "fault-case-3")
    jobs += [(c, "fta-mpc", False) for c in probe_cases]
    with ProcessPoolExecutor(a.workers, initializer=_init, initargs=(wind,)) as pool:
        res = dict(pool.map(_run, jobs))
    if wind:
        print(f"in wind {wind}")
    print(f"{'case':14s}" + "".join(f"{k:>14s}" for k in CONTROLLERS)
          + "   fta/oracle  fta-mpc to 10 % (s)")
    for c in a.cases:
        row = [res[(c, k, None)] for k in CONTROLLERS]
        f, o = row[0], row[2]
        ratio = (f"{f['rms_path_error_m'] / o['rms_path_error_m']:10.2f}"
                 if f["completed"] and o["completed"] else "       n/a")
        faulted = [n for n in FAULTED.get(c, ()) if n in f["params"]]
        conv = ", ".join(f"{n} {f['params'][n]['converged_s']}" for n in faulted)
        print(f"{c:14s}" + "".join(f"{fmt(m):>14s}" for m in row) + "  " + ratio + "  " + conv)
    print("probing (persistent excitation), fta-mpc with / without:")
    for c in probe_cases:
        on = res.get((c, "fta-mpc", None)) or _run((c, "fta-mpc", None))[1]
        off = res[(c, "fta-mpc", False)]
        conv = {n: (on["params"][n]["converged_s"], off["params"][n]["converged_s"])
                for n in ("Xu", "Ac") if n in on["params"]}
        print(f"  {c:14s} rms path error {fmt(on)} / {fmt(off)}; converged_s (with, "
              f"without) {conv}")


if __name__ == "__main__":
    main()
