"""The wind sweep: the cells (fault case, mission speed, wind, seed) where the oracle survives a
fault and fta-mpc does not, and what happens in one of them.

    python tests/bench/bench_wind_sweep.py [--size quick|medium|full] [--backend local|ray]
        [--workers 2] [--ray-address ADDR] [--cache DIR] [--json F] [--trace N]
        [--speeds S ...] [--cases K ...]

The sweep (gcs_tools.report.wind_sweep): per cell the oracle's largest survived fault by
bisection, then fta-mpc flown at it (and below it when it fails), on the report's campaign
runner. Prints the table, the shortfall cells and the CPU time of this process and its workers.
--speeds, --cases: the size's grid cut to these (with --cache, the part of a stopped sweep that
was flown). --trace N: fly the N-th shortfall's failing fta-mpc flight again (in this process)
and print its estimates over time (the faulted parameter, its standard deviation, the wind, the
path error, the monitor's reports). ``heli-gcs report`` shows the same sweep as its "Fault
margins in wind" section (quick with --quick, else full). A benchmark: it prints, it asserts
nothing.

Measured, medium, on 17a1899 (one worker, 65 flights, 211 CPU s): 4 shortfalls of 12 cells (case
1; the oracle's margin / fta-mpc's failure): 3 m/s from 270 deg at 3 m/s, Xu 2 / 2 (crashed at
56.9 s, estimates within 2 %: with CoreConfig probe off it completes); at 1 m/s from 180 deg,
1.5 / 1.5 (6.3 s: the u innovation test is gated off in wind, Xu opened by the band 0.1 s after
the step); from 270 deg, 3 / 3 (145 s, in the landing); 5 m/s from 0 deg, 1 / 1 (6.3 s, Xu
right 0.15 s after the step: at the oracle's own edge, it fails 1.5). With the test's CFAR bound
on and its gates off (innovation_reference 250, innovation_max_*_fps inf; off by default, see
there) the 1 m/s cells' shortfalls go from 3 to 2 (180 deg met).
"""

from __future__ import annotations

import autopilot  # noqa: F401  (first: one BLAS thread before numpy loads)

# isort: split
import argparse
import dataclasses
import json
import os
import resource
import time
from pathlib import Path

import numpy as np

from autopilot.mission import _point_to_polyline
from gcs_tools import scenario
from gcs_tools.report import wind_sweep as ws
from gcs_tools.report.flights.cases import CASES, MARGIN_MAX_PATH_M
from gcs_tools.report.flights.jobs import make_scenario
from gcs_tools.report.flights.margins import Bisection
from gcs_tools.report.flights.watch import FAULTED, SurvivalWatch


def cpu_s() -> float:
    """User + system CPU of this process and its finished children (the pool's workers)."""
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def trace(cell: dict, every_s: float = 1.0) -> list[str]:
    """The cell's failing fta-mpc flight, flown again: its estimates over time."""
    b = Bisection(cell["case"], "fta-mpc", cell["speed_mps"], 0.0, 1.0, 0,
                  cell["fta-mpc"]["window_s"], wind=tuple(cell["wind"].items()),
                  core=ws.CORE, seed=cell["seed"])
    job = b.job(cell["fta_failed_at"])
    scn = make_scenario(job)
    names = FAULTED[scn.faults[0]["param"]]
    rec: list = []
    stop = SurvivalWatch(scn, "fta-mpc", MARGIN_MAX_PATH_M) if job.watch else None
    m = scenario.run_inproc(scn, controller="fta-mpc", seed=job.seed, record=rec, stop=stop)
    out = [f"{job}", f"outcome: crashed={m['crashed']} completed={m['completed']} "
           f"sim_s={m['sim_s']:.1f} ({m.get('crash_reason') or ''}) stopped={m.get('stopped')} "
           f"reports={m['faults_reported']}",
           "t (s) | " + " | ".join(f"{n} est +- sd (truth)" for n in names)
           + " | wind est N E (truth) m/s | u v (ft/s) | path err (m) | probing | faults"]
    poly = scenario.build_mission(scn).path_ned_m()
    active: set[str] = set()
    next_t = 0.0
    for t, truth, o in rec:
        for ev in o.fault_events:
            (active.add if ev.active else active.discard)(ev.param)
        if t + 1e-9 < next_t:
            continue
        next_t = t + every_s
        est = o.estimate
        cols = []
        for n in names:
            i = est.theta_names.index(n)
            cols.append(f"{est.theta[i]:7.3f} +- {est.theta_std[i]:6.3f} "
                        f"({getattr(truth.params, n):6.3f})")
        w = est.wind_ned_mps
        wt = truth.wind_ned_mps
        wtxt = "-" if w is None else f"{w[0]:5.2f} {w[1]:5.2f} ({wt[0]:5.2f} {wt[1]:5.2f})"
        x = np.asarray(truth.x)
        pe = float(_point_to_polyline(truth.pos_ned_m[None, :], poly)[0])
        out.append(f"{t:6.1f} | " + " | ".join(cols) + f" | {wtxt} | {x[0]:6.2f} {x[1]:6.2f}"
                   f" | {pe:5.2f} | {'y' if o.probing else 'n'} | {','.join(sorted(active))}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", choices=sorted(ws.SIZES), default="medium")
    ap.add_argument("--backend", choices=("local", "ray"), default="local")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--ray-address", default=None)
    ap.add_argument("--cache", type=Path, default=None, help="keep each flight's result here "
                    "(a stopped sweep resumed)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--trace", type=int, default=None, metavar="N",
                    help="fly the N-th shortfall's failing fta-mpc flight again and print its "
                         "estimates over time")
    ap.add_argument("--speeds", type=float, nargs="+", default=None)
    ap.add_argument("--cases", type=int, nargs="+", default=None)
    a = ap.parse_args(argv)
    if a.cache is not None:
        a.cache.mkdir(parents=True, exist_ok=True)
    size = ws.SIZES[a.size]
    size = dataclasses.replace(size, speeds=tuple(a.speeds or size.speeds),
                               cases=tuple(a.cases or size.cases))
    print(f"wind sweep, size {a.size}: {size.cells} cells; {a.backend} backend, "
          f"{a.workers} workers; pid {os.getpid()}", flush=True)
    c0, w0 = cpu_s(), time.monotonic()
    n = [0]

    def done() -> None:
        n[0] += 1
        print(f"  {n[0]} flights, {time.monotonic() - w0:.0f} s", flush=True)

    cres = ws.fly(ws.plan(size), a.backend, a.workers, a.ray_address, done,
                  cache_dir=a.cache)
    sc = ws.score(cres.bisections, cres.unfinished)
    print("\n".join(ws.table_md(sc)))
    print(f"shortfalls: {sc['shortfalls']} of {sc['n_cells']} cells "
          f"({sc['oracle_survives_none']} where the oracle survives no probe); "
          f"{sc['flights']} flights; CPU {cpu_s() - c0:.0f} s (user+sys, with the workers), "
          f"wall {time.monotonic() - w0:.0f} s")
    for line in ws.shortfall_lines(sc):
        print("  " + line)
    if a.json:
        a.json.write_text(json.dumps(sc, indent=1, default=str) + "\n")
    shorts = [c for c in sc["cells"] if c["shortfall"]]
    if a.trace is not None and shorts:
        cell = shorts[min(a.trace, len(shorts) - 1)]
        print(f"\nestimates over time, {CASES[cell['case']]['label']}:")
        print("\n".join(trace(cell)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
