"""Lockstep speed with several vehicles against one ground station: 1, 2, 3, 4 vehicles (system
ids 1..N, gcs_tools.procs.launch_fleet), each flying the double circle at once, in lockstep.
Prints numbers; asserts nothing.

    python tests/bench/bench_fleet.py [--vehicles 1 2 3 4] [--speed 2]

Per N: the simulated seconds flown by all vehicles together per wall second (aggregate), per
vehicle, and the aggregate's ratio to the single vehicle's in the same run (the floor: each pair
is a lockstep ping-pong of three processes, so on a machine of C cores the aggregate can grow to
about C / (CPU a pair uses per wall second) times the single vehicle's and no further); the
CPU seconds (user + sys of all the children) per simulated second.
"""

from __future__ import annotations

import autopilot  # noqa: F401  (first: one BLAS thread before numpy loads)

# isort: split
import argparse
import concurrent.futures
import os
import resource
import tempfile
import time
from pathlib import Path

from gcs_tools import mission_files
from gcs_tools.procs import launch_fleet


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def fly(n: int, speed_mps: float) -> dict[str, float]:
    items = mission_files.double_circle(*mission_files.DEFAULT_HOME, speed_mps=speed_mps)
    with tempfile.TemporaryDirectory() as work, launch_fleet(Path(work), n) as fleet:
        for v in fleet.vehicles.values():
            v.mission.upload(items)
            v.action.arm()
        t_sim0 = {s: v.telemetry.vehicle_time_s() or 0.0 for s, v in fleet.vehicles.items()}
        wall0, cpu0 = time.monotonic(), _children_cpu_s()
        with concurrent.futures.ThreadPoolExecutor(n) as pool:
            waits = []
            for v in fleet.vehicles.values():
                v.mission.start()
                waits.append(pool.submit(v.mission.wait_complete, timeout_s=3000,
                                         last_seq=len(items) - 1))
            for w in waits:
                w.result()
        wall = time.monotonic() - wall0
        sim = sum((v.telemetry.vehicle_time_s() or 0.0) - t_sim0[s]
                  for s, v in fleet.vehicles.items())
    cpu = _children_cpu_s() - cpu0  # the processes are reaped when the fleet stops
    return {"vehicles": n, "wall_s": wall, "sim_s": sim, "aggregate": sim / wall,
            "per_vehicle": sim / wall / n, "cpu_per_sim_s": cpu / sim}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--speed", type=float, default=2.0, help="mission speed, m/s")
    args = ap.parse_args()
    print(f"{os.cpu_count()} cores; double circle at {args.speed:g} m/s, lockstep")
    print(f"{'N':>3} {'wall s':>8} {'sim s':>8} {'aggregate':>10} {'per vehicle':>12} "
          f"{'x single':>9} {'CPU s/sim s':>12}")
    base = None
    for n in args.vehicles:
        r = fly(n, args.speed)
        if n == 1:
            base = r["aggregate"]
        ratio = r["aggregate"] / base if base else float("nan")
        print(f"{n:3d} {r['wall_s']:8.1f} {r['sim_s']:8.1f} {r['aggregate']:10.2f} "
              f"{r['per_vehicle']:12.2f} {ratio:9.2f} {r['cpu_per_sim_s']:12.3f}", flush=True)


if __name__ == "__main__":
    main()
