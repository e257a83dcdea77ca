"""Benchmark of the adaptive MPC cycle: update_model + solve, and the bare OSQP solve.

    python tests/bench/bench_mpc.py [--cycles 1500] [--hp 25]

Closed loop on the exact-ZOH nominal hover model: a 10 ft/s forward step, a 5 ft/s sideways step,
then hover. Every cycle the controller gets a new parameter estimate (Xu, Zcol drifting slowly, as
a joint filter's would), so update_model recomputes Ad, Bd, the Riccati terminal cost (each
``riccati`` option), the target map and the condensed Hessian and pushes Px into the existing
OSQP problem (a KKT refactorisation) before solving. Also measured: the same loop with unchanged
parameters (update_model is a cache hit), and both with the flight core's default move blocking
(``blocks="auto"``, ``mpc.auto_blocks``: 8 free inputs at Hp 25).
Prints CPU-time medians and 99th percentiles in ms; timings are informational (no pass/fail).
"""

from __future__ import annotations

import autopilot  # noqa: F401  (first: one BLAS thread before numpy loads)

# isort: split
import argparse
import os
import time

import numpy as np

from autopilot.lib.model import NU, NX, S, load, system_matrices
from autopilot.mpc import AdaptiveMPC, auto_blocks, discretise


def run(riccati: str, adapt: bool, cycles: int, hp: int,
        blocks: tuple[int, ...] | str | None = None) -> dict[str, np.ndarray]:
    p = load("hover")
    ctrl = AdaptiveMPC(p, hp=hp, riccati=riccati, blocks=blocks)
    Ad, Bd = discretise(*system_matrices(p), ctrl.dt)
    x, u = np.zeros(NX), np.zeros(NU)
    t_update, t_cycle, t_osqp, t_osqp_upd, iters, fallbacks = [], [], [], [], [], 0
    for k in range(cycles):
        phase = k * 3 // cycles
        r = [np.array([10.0, 0, 0, 0]), np.array([10.0, 5.0, 0, 0]), np.zeros(4)][phase]
        drift = 0.01 * k
        est = p.replace(Xu=p.Xu + 0.02 * np.sin(drift), Zcol=p.Zcol * (1 + 0.01 * np.cos(drift)))
        t0 = time.process_time()
        if adapt:
            ctrl.update_model(est)
        t1 = time.process_time()
        res = ctrl.solve(x, u, r)
        t2 = time.process_time()
        u = res.u
        x = Ad @ x + Bd @ u
        t_update.append(t1 - t0)
        t_cycle.append(t2 - t0)
        t_osqp.append(ctrl.last_info.solve_time)
        t_osqp_upd.append(ctrl.last_info.update_time)
        iters.append(res.iterations)
        fallbacks += res.from_fallback
    return {
        "update_model": np.array(t_update),
        "update_model+solve": np.array(t_cycle),
        "bare OSQP solve": np.array(t_osqp),
        "OSQP update (refactor)": np.array(t_osqp_upd),
        "iterations": np.array(iters, float),
        "fallbacks": np.array([fallbacks], float),
        "final_u_err": np.array([abs(x[S.u])]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=1500)
    ap.add_argument("--hp", type=int, default=25)
    args = ap.parse_args()
    print(f"Hp={args.hp}, {args.cycles} cycles at 50 Hz, {os.cpu_count()} CPUs, load "
          f"{os.getloadavg()[0]:.1f}, OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}")
    runs: list[tuple[str, bool, tuple[int, ...] | str | None]] = [
        (r, a, None) for r in ("newton", "doubling", "scipy") for a in (True, False)]
    # the flight core's default move blocking (mpc.auto_blocks), every step free above
    runs += [("newton", True, "auto"), ("newton", False, "auto")]
    for riccati, adapt, blocks in runs:
        out = run(riccati, adapt, args.cycles, args.hp, blocks)
        label = (f"riccati={riccati:8s} model {'new every cycle' if adapt else 'unchanged'}"
                 + (f", move blocking {auto_blocks(args.hp)}" if blocks == "auto" else ""))
        print(label)
        for name in ("update_model", "update_model+solve", "bare OSQP solve"):
            v = out[name] * 1e3
            med, p99 = np.median(v), np.percentile(v, 99)
            print(f"    {name:22s} median {med:6.3f} ms   p99 {p99:6.3f} ms   "
                  f"max {v.max():6.2f} ms")
        it = out["iterations"]
        print(f"    {'iterations':22s} median {np.median(it):6.0f}      p99 "
              f"{np.percentile(it, 99):6.0f}      max {it.max():6.0f}   "
              f"fallbacks {int(out['fallbacks'][0])}")

if __name__ == "__main__":
    main()
