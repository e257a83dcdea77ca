"""Per-step CPU cost of the R-50 joint filters at 50 Hz (prints numbers; asserts nothing).

    python tests/bench/bench_estimation.py [--steps N]

CPU time (time.process_time) of predict, update and estimate, per step. The filters being
compared run interleaved, one step each in turn on the same inputs, so a change of the machine's
load during the run falls on all of them alike: JointEKF with its default discrete propagation,
JointEKF with RK4 and two substeps (its propagation before the discrete one), and JointUKF.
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

VARIANTS = (
    ("JointEKF", "discrete", lambda p, names: JointEKF(p, names)),
    ("JointEKF", "rk4 x2", lambda p, names: JointEKF(p, names, method="rk4", steps=2)),
    ("JointUKF", "rk4 x2", lambda p, names: JointUKF(p, names)),
)


def bench(names, n, rng, ukf_every: int) -> dict[str, dict[str, np.ndarray]]:
    """CPU seconds of predict, update and estimate per step, per variant (interleaved)."""
    p = model.load("hover")
    filters = {(c, m): make(p, names) for c, m, make in VARIANTS}
    us = rng.uniform(-0.1, 0.1, (n, NU))
    ys = rng.normal(0.0, 0.1, (n, 8))
    out = {k: {w: [] for w in ("predict", "update", "estimate")} for k in filters}
    pt = time.process_time
    for k in range(n):
        for key, f in filters.items():
            if key[0] == "JointUKF" and k % ukf_every:
                continue  # the UKF is ten times dearer: a sample of its steps
            t0 = pt()
            f.predict(us[k], DT)
            t1 = pt()
            f.update(ys[k])
            t2 = pt()
            f.estimate()
            t3 = pt()
            acc = out[key]
            acc["predict"].append(t1 - t0)
            acc["update"].append(t2 - t1)
            acc["estimate"].append(t3 - t2)
    return {k: {w: np.array(v) for w, v in d.items()} for k, d in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"{'filter':9s} {'method':9s} {'theta':26s} {'n':>3s} {'step mean us':>13s} "
          f"{'step p99 us':>12s} {'predict':>8s} {'update':>7s} {'estimate':>9s}")
    for names in (("Xu",), ESTIMABLE):
        res = bench(names, args.steps, rng, ukf_every=10)
        for (cls, method), r in res.items():
            step = r["predict"] + r["update"] + r["estimate"]
            print(f"{cls:9s} {method:9s} {','.join(names):26s} {13 + len(names):3d} "
                  f"{1e6 * step.mean():13.1f} {1e6 * np.percentile(step, 99):12.1f} "
                  f"{1e6 * r['predict'].mean():8.1f} {1e6 * r['update'].mean():7.1f} "
                  f"{1e6 * r['estimate'].mean():9.1f}")
    print("(CPU microseconds per 20 ms step; predict, update, estimate: means. The clock's "
          "resolution makes single-step figures coarse: the means are the figures to quote.)")


if __name__ == "__main__":
    main()
