"""Fault cases 1-4 flown by every controller: rms path error and fta-mpc / oracle ratio.

    python tests/bench/bench_fault_cases.py [--workers 2] [--cases ...]

In-process scenarios (plant library + flight core), independent runs on a local process pool.
Prints a table; asserts nothing. Also prints the cost and the use of the probing signal: rms
path error and parameter convergence of fta-mpc with and without it.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

from gcs_tools import scenario

CONTROLLERS = ("fta-mpc", "mpc", "oracle", "baseline")


def _run(job):
    name, ctrl, probe = job
    scn = scenario.load(name)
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
    a = ap.parse_args()
    jobs = [(c, k, None) for c in a.cases for k in CONTROLLERS]
    probe_cases = ("nominal", "fault-case-1", "fault-case-3")
    jobs += [(c, "fta-mpc", False) for c in probe_cases]
    with ProcessPoolExecutor(a.workers) as pool:
        res = dict(pool.map(_run, jobs))
    print(f"{'case':14s}" + "".join(f"{k:>14s}" for k in CONTROLLERS) + "   fta/oracle")
    for c in a.cases:
        row = [res[(c, k, None)] for k in CONTROLLERS]
        f, o = row[0], row[2]
        ratio = (f"{f['rms_path_error_m'] / o['rms_path_error_m']:10.2f}"
                 if f["completed"] and o["completed"] else "       n/a")
        print(f"{c:14s}" + "".join(f"{fmt(m):>14s}" for m in row) + "  " + ratio)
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
