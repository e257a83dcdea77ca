"""Per-step cost of the R-50 joint filters at 50 Hz (prints numbers; asserts nothing).

    python tests/bench/bench_estimation.py [--steps N]
"""

from __future__ import annotations

import autopilot  # noqa: F401  (first: one BLAS thread before numpy loads)

# isort: split
import argparse
import time

import numpy as np

from autopilot.estimation import JointEKF, JointUKF
from autopilot.lib import model
from autopilot.lib.model import ESTIMABLE, NU

DT = 0.02


def bench(cls, names, n, rng) -> tuple[float, float, float]:
    """Median and 99th-percentile wall time of predict+update, and of predict alone, in ms."""
    f = cls(model.load("hover"), names)
    us = rng.uniform(-0.1, 0.1, (n, NU))
    ys = rng.normal(0.0, 0.1, (n, 8))
    step, pred = np.zeros(n), np.zeros(n)
    for k in range(n):
        t0 = time.perf_counter()
        f.predict(us[k], DT)
        t1 = time.perf_counter()
        f.update(ys[k])
        t2 = time.perf_counter()
        step[k], pred[k] = t2 - t0, t1 - t0
    return 1e3 * np.median(step), 1e3 * np.percentile(step, 99), 1e3 * np.median(pred)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"{'filter':10s} {'theta':28s} {'n':>3s} {'median ms':>10s} {'p99 ms':>8s} "
          f"{'predict ms':>11s}")
    for cls, n in ((JointEKF, args.steps), (JointUKF, max(args.steps // 10, 50))):
        for names in (("Xu",), ESTIMABLE):
            med, p99, pr = bench(cls, names, n, rng)
            print(f"{cls.__name__:10s} {','.join(names):28s} {13 + len(names):3d} "
                  f"{med:10.3f} {p99:8.3f} {pr:11.3f}")
    print("(RK4, 2 substeps per 20 ms step; the budget at 50 Hz is 20 ms, the target < 1 ms)")


if __name__ == "__main__":
    main()
