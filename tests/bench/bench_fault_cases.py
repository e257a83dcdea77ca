"""Fault cases 1-4 flown by every controller: rms path error and fta-mpc / oracle ratio.

    OPENBLAS_NUM_THREADS=1 python tests/bench/bench_fault_cases.py [--workers 2] [--cases ...]

In-process scenarios (plant library + flight core), independent runs on a local process pool.
Prints a table; asserts nothing. Also prints the cost of the probing signal: the rms path
error of fta-mpc with and without it on the nominal double circle.
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from gcs_tools import scenario  # noqa: E402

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
    jobs += [("nominal", "fta-mpc", True), ("nominal", "fta-mpc", False)]
    with ProcessPoolExecutor(a.workers) as pool:
        res = dict(pool.map(_run, jobs))
    print(f"{'case':14s}" + "".join(f"{k:>14s}" for k in CONTROLLERS) + "   fta/oracle")
    for c in a.cases:
        row = [res[(c, k, None)] for k in CONTROLLERS]
        f, o = row[0], row[2]
        ratio = (f"{f['rms_path_error_m'] / o['rms_path_error_m']:10.2f}"
                 if f["completed"] and o["completed"] else "       n/a")
        print(f"{c:14s}" + "".join(f"{fmt(m):>14s}" for m in row) + "  " + ratio)
    on, off = res[("nominal", "fta-mpc", True)], res[("nominal", "fta-mpc", False)]
    print(f"probing cost on the nominal double circle: rms path error "
          f"{on['rms_path_error_m']:.3f} m with, {off['rms_path_error_m']:.3f} m without")


if __name__ == "__main__":
    main()
