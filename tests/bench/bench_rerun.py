"""What the flight view costs the autopilot: cycle time with Rerun logging (saved to a temp file)
against no logging, in the same run (prints numbers; asserts nothing; target ratio <= 1.10).

    python tests/bench/bench_rerun.py [--seconds S] [--scenario NAME]

The cycle is the flight core's work per control period (guidance + joint EKF + fault monitor +
MPC), flown in process on the plant library at the default 50 Hz, exactly as the autopilot
calls it; "on" adds FlightLog.cycle (and the mode check) as Vehicle._cycle does.
Also timed: the plant's per-step logging (FlightLog.truth, with --plant-log), and the CPU time
of each run: wall-time ratios swing by +-30 % on a loaded shared machine, CPU time does not, so
the headline is the logging's CPU (the calls on the cycle's thread plus what rerun's own encoder
and writer threads burn, i.e. the process's other threads, on minus off) per cycle against the
cycle's own CPU.
"""

from __future__ import annotations

import autopilot  # noqa: F401  (first: one BLAS thread before numpy loads)

# isort: split
import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from autopilot.core import CoreConfig, FlightCore
from autopilot.guidance import Guidance
from autopilot.lib import model
from autopilot.lib.rerun_log import FlightLog, RerunMode
from autopilot.messages import Measurement
from gcs_tools import scenario as sc
from sitl.plant import NavSensor, Plant, PlantConfig


def fly(scn, seconds: float, ap_log: FlightLog | None, plant_log: FlightLog | None) -> dict:
    nominal = model.load(scn.model)
    sched = sc._schedule(scn)
    s_rng, w_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(scn.seed).spawn(2))
    plant = Plant(nominal, PlantConfig(home_lat_deg=sc.HOME[0], home_lon_deg=sc.HOME[1],
                                       home_alt_m=sc.HOME[2]), sc._initial(scn), sched,
                  rng=w_rng)
    noise = dict(sc.DEFAULT_NOISE)
    noise.update(scn.noise)
    sensor = NavSensor([noise[k] for k in sc.DEFAULT_NOISE], sched, s_rng)
    core = FlightCore(nominal, CoreConfig(controller=scn.controller, rate_hz=scn.rate_hz,
                                          **scn.core))
    mission = sc.build_mission(scn)
    guidance = Guidance(mission)
    guidance.start()
    if ap_log is not None:
        ap_log.home(*sc.HOME)
        ap_log.mission(mission)
    dt_us = int(round(1e6 / scn.rate_hz))
    cyc, logc, plantc = [], [], []
    core_cpu = log_cpu = 0.0  # CPU time of this thread: the cycle's and the logging calls
    cpu0, th0 = time.process_time(), time.thread_time()
    while plant.s.t_us < seconds * 1e6:
        truth = plant.truth()
        if plant_log is not None:
            a = time.perf_counter()
            plant_log.truth(truth)
            plant_log.faults(truth.t_us, plant.faults)
            plantc.append(time.perf_counter() - a)
        nav = sensor.measure(truth)
        meas = Measurement.from_si(truth.t_s, nav.vel_body_mps, nav.rates_radps, nav.euler_rad,
                                   nav.pos_ned_m)
        c0 = time.thread_time()
        t0 = time.perf_counter()
        sp, status = guidance.update(truth.t_s, nav.pos_ned_m, nav.vel_ned_mps, nav.euler_rad,
                                     truth.on_ground)
        out = core.step(meas, sp, landed=truth.on_ground, excite=-nav.pos_ned_m[2] > 3.0)
        t1, c1 = time.perf_counter(), time.thread_time()
        if ap_log is not None:
            ap_log.cycle(meas, sp, out)
            ap_log.flight_mode("AUTO.MISSION", True)
        t2, c2 = time.perf_counter(), time.thread_time()
        core_cpu += c1 - c0
        log_cpu += c2 - c1
        cyc.append(t2 - t0)
        logc.append(t2 - t1)
        plant.set_command(out.command.u, True)
        plant.advance(dt_us)
    for log in (ap_log, plant_log):
        if log is not None:
            log.close()  # its flush is part of the cost
    cpu, main = time.process_time() - cpu0, time.thread_time() - th0
    return {"cycle": np.asarray(cyc), "log": np.asarray(logc), "plant": np.asarray(plantc),
            "cpu": cpu, "main_cpu": main, "core_cpu": core_cpu, "log_cpu": log_cpu,
            "n": len(cyc)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated seconds per run")
    ap.add_argument("--rounds", type=int, default=3,
                    help="off/on pairs, interleaved (a shared machine's load hits both alike)")
    ap.add_argument("--scenario", default="nominal")
    ap.add_argument("--plant-log", action="store_true",
                    help="also run the plant's logging in this process (in a flight it runs in "
                         "heli-sitl, another process; here its rerun threads compete with the "
                         "cycle for the same cores)")
    args = ap.parse_args()
    scn = sc.load(args.scenario)
    quiet = lambda s: None  # noqa: E731
    fly(scn, 2.0, None, None)  # warm-up (imports, first solves)
    offs, ons, size = [], [], 0
    with tempfile.TemporaryDirectory() as d:
        for k in range(args.rounds):
            offs.append(fly(scn, args.seconds, None, None))
            ap_file, pl_file = Path(d) / f"ap{k}.rrd", Path(d) / f"plant{k}.rrd"
            ons.append(fly(scn, args.seconds,
                           FlightLog(RerunMode("save", str(ap_file)), f"b{k}", "autopilot", quiet),
                           FlightLog(RerunMode("save", str(pl_file)), f"b{k}", "sitl", quiet)
                           if args.plant_log else None))
            size = ap_file.stat().st_size + (pl_file.stat().st_size if args.plant_log else 0)
    ratios = [b["cycle"].mean() / a["cycle"].mean() for a, b in zip(offs, ons, strict=True)]
    med_ratios = [np.median(b["cycle"]) / np.median(a["cycle"])
                  for a, b in zip(offs, ons, strict=True)]
    cpu_ratios = [b["cpu"] / a["cpu"] for a, b in zip(offs, ons, strict=True)]
    off = {"cycle": np.concatenate([r["cycle"] for r in offs])}
    on = {k: np.concatenate([r[k] for r in ons]) for k in ("cycle", "log", "plant")}
    on["n"] = len(on["cycle"])
    m_off, m_on = off["cycle"].mean() * 1e3, on["cycle"].mean() * 1e3
    print(f"{args.scenario}: {on['n']} cycles at {scn.rate_hz:g} Hz per mode ({args.rounds} "
          f"rounds of {args.seconds:g} s simulated, off and on interleaved)")
    print(f"  autopilot cycle, mean ms      off {m_off:7.3f}   on {m_on:7.3f}   "
          f"ratio {m_on / m_off:5.3f} (per round: {', '.join(f'{r:.3f}' for r in ratios)})")
    print(f"  autopilot cycle, median ms    off {np.median(off['cycle']) * 1e3:7.3f}   "
          f"on {np.median(on['cycle']) * 1e3:7.3f}   ratio of medians per round: "
          f"{', '.join(f'{r:.3f}' for r in med_ratios)}")
    lg = on["log"] * 1e3
    print(f"  logging alone, ms per cycle   mean {lg.mean():.3f}  median {np.median(lg):.3f}  "
          f"p99 {np.percentile(lg, 99):.3f}  max {lg.max():.3f}  "
          f"-> {lg.mean() / m_off * 100:.1f} % of the cycle")
    if args.plant_log:
        pl = on["plant"] * 1e3
        print(f"  plant logging, ms per step    mean {pl.mean():.3f}  "
              f"p99 {np.percentile(pl, 99):.3f}")
    print(f"  process CPU (all threads)     ratio on/off per round: "
          f"{', '.join(f'{r:.3f}' for r in cpu_ratios)} (rerun's threads included; plant logging "
          f"{'in this process too' if args.plant_log else 'off: it runs in heli-sitl'})")
    # CPU time, not wall time: what the load of a shared machine does not change. The main
    # thread's logging calls plus what rerun's own threads burn, against the cycle's CPU.
    per_cycle = [(b["log_cpu"] + (b["cpu"] - b["main_cpu"]) - (a["cpu"] - a["main_cpu"]))
                 / b["n"] for a, b in zip(offs, ons, strict=True)]
    cyc_cpu = [a["core_cpu"] / a["n"] for a in offs]
    shares = [p / c for p, c in zip(per_cycle, cyc_cpu, strict=True)]
    print(f"  logging CPU (calls + rerun's threads) per cycle, ms: "
          f"{', '.join(f'{p * 1e3:.3f}' for p in per_cycle)}; as a share of the "
          f"cycle's CPU (guidance + core, logging off): median {np.median(shares) * 100:.1f} % "
          f"(per round: {', '.join(f'{x * 100:.1f}' for x in shares)})")
    print(f"  recorded {size / 1e6:.2f} MB per round ({size / args.seconds / 1e3:.0f} kB per "
          f"simulated s, before launch's merge compacts it)")


if __name__ == "__main__":
    main()
