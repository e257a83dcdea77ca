"""Plant benchmark: cost per simulated second and the lockstep exchange rate, each beside its
floor measured in the same run. Prints numbers; asserts nothing.

    python tests/bench/bench_sitl.py [--seconds 20] [--exchanges 2000]

- library: Plant.advance in 20 ms steps at SIM_RATE_HZ = 1000 (wall ms per simulated s), beside
  the floor of the same number of bare 13x13 matrix-vector products a naive per-step loop needs.
- lockstep: HIL_ACTUATOR_CONTROLS -> HIL_STATE_QUATERNION exchanges per second with a real
  heli-sitl process, beside a bare pymavlink ping-pong between two processes over loopback that
  exchanges the same two messages and does nothing else.
"""

from __future__ import annotations

import autopilot  # noqa: F401  (first: one BLAS thread before numpy loads)

# isort: split
import argparse
import statistics
import time

import numpy as np

from gcs_tools.bench import pingpong_rate
from gcs_tools.plant_link import PlantLink
from gcs_tools.procs import start_sitl
from sitl.plant import InitialCondition, Plant


def bench_library(seconds: float) -> tuple[float, float]:
    plant = Plant(initial=InitialCondition.airborne(500.0, (2.0, 0.0, 0.0)))
    n = int(seconds * 50)
    t0 = time.perf_counter()
    for _ in range(n):
        plant.set_command([0.01, 0.02, 0.0, 0.0], True)
        plant.advance(20_000)
    lib = (time.perf_counter() - t0) / seconds
    A = np.eye(13) * 0.99
    x = np.ones(13)
    t0 = time.perf_counter()
    for _ in range(int(seconds * 1000)):
        x = A @ x
    floor = (time.perf_counter() - t0) / seconds
    return lib, floor


def bench_lockstep(n: int) -> float:
    proc, port = start_sitl("--lockstep", params=None)
    try:
        with PlantLink(port) as link:
            link.hello()
            t0 = time.perf_counter()
            for _ in range(n):
                link.step([0.0, 0.0, 0.0, 0.1], 20_000)
            return n / (time.perf_counter() - t0)
    finally:
        proc.stop()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--exchanges", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    lib, floor, ls, pp = [], [], [], []
    for _ in range(a.repeat):
        x, y = bench_library(a.seconds)
        lib.append(x)
        floor.append(y)
        pp.append(pingpong_rate(a.exchanges))
        ls.append(bench_lockstep(a.exchanges))
    med = statistics.median
    print(f"plant library   {med(lib) * 1e3:8.2f} ms per simulated s (real-time factor "
          f"{1 / med(lib):7.0f})")
    print(f"  floor         {med(floor) * 1e3:8.2f} ms per simulated s (1000 bare 13x13 "
          f"mat-vecs); ratio {med(lib) / med(floor):5.2f}")
    print(f"lockstep        {med(ls):8.0f} exchanges/s  (= {med(ls) / 50:5.1f} x real time "
          f"at 50 Hz)")
    print(f"  floor         {med(pp):8.0f} exchanges/s  (bare pymavlink ping-pong); "
          f"ratio {med(pp) / med(ls):5.2f}")


if __name__ == "__main__":
    main()
