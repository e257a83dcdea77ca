"""The detection campaign: precision, recall, false alarms per flight hour, detection delays
and identification times of the fault decision, over a seeded set of flights.

    python tests/bench/bench_detection.py [--size test|quick|short|full] [--seed 13]
        [--nominal-s S] [--faults-per-kind N] [--calm-only | --windy-only]
        [--mavlink N] [--transport inproc|mavlink] [--backend local|ray] [--workers 2]
        [--json F] [--core JSON]

The campaign (gcs_tools.report.detection): nominal double circles over the speed and wind grid
(0.25-3 m/s; calm, or 0-5 m/s of wind from any direction with up to 1 m/s of turbulence) until
``--nominal-s`` simulated seconds of them, and ``--faults-per-kind`` model faults of each kind
(Xu, Ac, Alon, col) between half and the whole of the dissertation's magnitude at random onset
times, half of them in wind; shuffled into chains of 1-4 missions flown by one flight core (the
estimator carried over, as between a vehicle's missions). The chains fly in process on the
report's campaign runner (a local process pool of ``--workers``, or Ray); ``--mavlink N`` also
flies N single missions (drawn the same way, fresh estimator) through heli-sitl and
heli-autopilot, one at a time; ``--transport mavlink`` flies the campaign's chains themselves
through heli-sitl and heli-autopilot, each chain one launch (the autopilot's estimator carried
over between its missions, the plant's wind set and the last fault cleared between them). Each
crashed fault mission is then flown again, alone, by the
oracle (``det.oracle_check``; ``--no-oracle`` skips it): a crash the oracle shares is the
physical limit, and a crashed flight's identification is counted apart, never as a success.

Sizes (nominal simulated seconds, fault missions per kind): test (0, 0; with --nominal-s for a
hand-sized run), quick (600, 1), short (1800, 3), full (7200, 8: the issue's two hours of
nominal flight and 32 faults). ``heli-gcs report`` flies the same campaign as its "Fault
detection campaign" section (quick with --quick). A benchmark: it prints, it asserts nothing.

Measured, short, seed 13, 26 missions, 0.98 flight hours (170-220 CPU s on one worker): on
c343781 precision and recall 100 %, 0 false reports, delays median / max 0.8 / 1.3 s, Xu
within 10 % in 10 s 1/3 (c10's calm Xu after a windy mission 18 s, c06's in turbulence
crashed), two crashes (c08's Xu 2.86 at 2.80 m/s calm crashes the oracle too); with the held
wind's rollback averaged, the jump's variance floor and the gusty-air hold from 0.6 ft/s at
0.15: the same precision, recall, false reports and delays, Xu 3/3 (c10 1 s, c06 9 s), one
crash (c08).

Full, seed 13, 81 missions, 3.14 flight hours (1.98 nominal), one worker, 679 CPU s, on e57d992
(rescored by the crash-aware scorer, the oracle check flown after): recall 100 % (32/32),
precision 87 % (40/46: calm 100 %, windy 77 %), 6 false reports, all windy: 5 in c12's nominal
mission after a calm Xu fault mission (none when it is flown on a fresh core, none with
CoreConfig.arm_reanchor), one Xu during c24's Alon fault; 0 sensor reports; delays median/max
0.8/2.8 s; within 10 % in 10 s Ac 8/8, Zcol and Ncol 8/8 (max 7 s), Xu 4/5 of the survived
(c33's calm Xu 2.15 never), Alon 2/8; 3 crashes, all windy Xu faults: the oracle crashes c15's
and c29's too, survives c34's (Xu 1.78 at 1.63 m/s in 1 m/s of wind: a shortfall).

Full, seed 13, on 36ad814 with CoreConfig.arm_reanchor on (now the default), one worker, 626
CPU s in the flights: recall 100 % (32/32), precision 98 % (40/41: calm 100 %, windy 95 %),
0 false reports in the nominal missions; the one false is c34's Zcol at 97 s in its crashed
windy Xu mission (fresh core). Delays 0.8/3.9 s (c05's windy col 0.51: 3.94 s, 1.62 on e57d992).
The chains whose missions arm with a fault in force (c01-c04, c11, c12, c16, c19, c22, c24,
c26, c28-c30, c34) flown again with it off: the same reports in every mission but c12's windy
nominal one (off: false Xu, Zcol, Xu at 24, 49, 83 s; on: none); c19's windy col identified
in 4.3 s for 5.4. So off, on this commit: precision 91 % (40/44). c24's false Xu during its
Alon fault (on e57d992, at 120 s) is gone on this commit (the flight differs since c64ab03's
guidance on the filtered position); on e57d992 it was the north-east wind held from the Alon
report on (wind_hold_while_active): Xu crept from -0.05 to +0.17 in 21 s, its correlation with
Alon 0.00; with the hold released after 5 s, none. 4 crashes, 2 of them the oracle's too
(c15, c29); c06's calm Xu 1.55 at 2.53 m/s and c34's the oracle survives.

Full, seed 13, ``--transport mavlink`` on 3801a90 (the 34 chains through heli-sitl and
heli-autopilot in lockstep, two at a time, 718 s wall, 11,515 simulated s): recall 100 %
(32/32), precision 100 % (40/40), every fault named right, 0 false fault and 0 sensor reports
in 3.20 flight hours (2.01 nominal); delays median / max 0.6 / 2.4 s; within 10 % in 10 s Ac
8/8, Zcol and Ncol 7/8 (c05's windy col 0.51: 25 s), Xu 4/6 of the survived (c12's calm Xu
1.88 after 20 s, c33's calm Xu 2.15 never, as in process on e57d992), Alon 2/8; 2 crashes, both
windy Xu faults the oracle crashes too (c15, c29). The missions' rms path errors 0.05-0.19 m,
as in process.

Full, seed 13, with CoreConfig.arm_wind_zero (2ba527d: the wind starts from zero at arming),
in process, two workers, 349 s wall, 630 CPU s: precision and recall 100 % (40/40, 32/32),
every fault named right, 0 false fault and 0 sensor reports, delays median / max 0.8 / 3.0 s;
within 10 % in 10 s Xu 6/6 of the survived (c33's calm Xu 2.15 after a windy mission: 1 s;
c12's 1 s), Ac, Zcol and Ncol 8/8, Alon 2/8; 2 crashes, both the oracle's too (c15, c29).
Over MAVLink on fd04ef2 (the mission's clock from the start's ACK, each fault from the onset
the plant reported; 640 s wall): the same precision, recall and 0 false reports in 3.20 flight
hours (2.01 nominal), delays 0.7 / 2.7 s, within 10 % in 10 s Xu 6/6, Ac, Zcol and Ncol 8/8
(c05's windy col 0.51: 1 s), Alon 2/8; the same 2 crashes, the oracle's too. (Before fd04ef2
the mission's clock was read after the start's call returned, late by a loaded ground
station's lag: the onsets fell earlier in the mission, and c06's calm Xu 1.55 at 2.53 m/s, at
the edge the oracle itself crashes 1.5 s earlier, crashed in 4 of 7 runs.)
"""

from __future__ import annotations

import autopilot  # noqa: F401  (first: one BLAS thread before numpy loads)

# isort: split
import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from gcs_tools.report import detection as det


def git_state() -> str:
    import subprocess

    repo = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(repo), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "-uno"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
    return head + ("+dirty" if dirty else "")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", choices=sorted(det.SIZES), default="short")
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--nominal-s", type=float, help="override the size's nominal seconds")
    ap.add_argument("--faults-per-kind", type=int, help="override the size's fault count")
    ap.add_argument("--max-chain", type=int, default=4, help="missions per chain at most")
    wind = ap.add_mutually_exclusive_group()
    wind.add_argument("--calm-only", action="store_true", help="drop the windy missions")
    wind.add_argument("--windy-only", action="store_true", help="drop the calm missions")
    ap.add_argument("--kinds", nargs="+", choices=det.KINDS, help="fault kinds kept")
    ap.add_argument("--mavlink", type=int, default=0, help="also fly N missions over MAVLink")
    ap.add_argument("--transport", choices=sorted(det.RUNNERS), default="inproc",
                    help="fly the chains in process or through heli-sitl and heli-autopilot")
    ap.add_argument("--backend", choices=("local", "ray"), default="local")
    ap.add_argument("--address", help="Ray cluster address (default: a local Ray)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path, help="write the score and every mission here")
    ap.add_argument("--core", type=json.loads, default={}, metavar="JSON",
                    help="CoreConfig overrides for every chain (in process), e.g. "
                         "'{\"jump_hypotheses\": [\"col\"]}': an A/B of a tuning")
    ap.add_argument("--no-oracle", action="store_true",
                    help="do not fly the crashed fault missions again with the oracle")
    ap.add_argument("--partial", type=Path,
                    help="append each mission's result here (JSON lines) as its chain ends")
    ap.add_argument("--score", type=Path, nargs="+", metavar="FILE",
                    help="fly nothing: score the missions in these --json or --partial files")
    args = ap.parse_args(argv)
    if args.score:
        results = []
        for f in args.score:
            text = f.read_text()
            rows = (json.loads(text)["missions"] if text.lstrip().startswith("{\n")
                    else [json.loads(line) for line in text.splitlines() if line.strip()])
            results += det.from_json(rows)
        print_results(results)
        return 0

    nominal_s, per_kind = det.SIZES[args.size]
    if args.nominal_s is not None:
        nominal_s = args.nominal_s
    if args.faults_per_kind is not None:
        per_kind = args.faults_per_kind
    rng = np.random.default_rng(args.seed)
    chains = det.plan(rng, nominal_s, per_kind, args.max_chain)
    chains = [c for c in (filter_chain(c, args) for c in chains) if c.missions]
    if args.core:
        if not isinstance(args.core, dict):
            ap.error("--core: a JSON object of CoreConfig fields")
        chains = [det.Chain(c.name, c.missions, c.seed, tuple(args.core.items()))
                  for c in chains]
    n_m = sum(len(c.missions) for c in chains)
    print(f"detection campaign: size {args.size}, seed {args.seed}, {len(chains)} chains, "
          f"{n_m} missions {'in process' if args.transport == 'inproc' else 'over MAVLink'}"
          f", {args.mavlink} more over MAVLink; commit {git_state()}; "
          f"load {os.getloadavg()[0]:.1f}", file=sys.stderr, flush=True)
    wall0 = time.monotonic()
    cpu0 = time.process_time()
    count = [0]

    def done(chain: list[det.MissionResult]) -> None:
        count[0] += 1
        if args.partial is not None:
            with args.partial.open("a") as f:
                for row in det.to_json(chain):
                    f.write(json.dumps(row, default=str) + "\n")
        print(f"  {count[0]}/{len(chains)} chains flown, wall {time.monotonic() - wall0:.0f} s",
              file=sys.stderr, flush=True)

    results = det.fly(chains, args.backend, args.workers, args.address, done, args.transport)
    if not args.no_oracle:
        det.oracle_check(results, chains)  # the crashed fault missions, flown by the oracle
    m_rng = np.random.default_rng([args.seed, 1])
    for i in range(args.mavlink):
        spec = mavlink_spec(m_rng, i, args)
        r = det.run_mavlink_mission(spec, int(m_rng.integers(2 ** 31)), name=f"m{i + 1:02d}")
        print(f"  mavlink {i + 1}/{args.mavlink}: {r.outcome}, reports {r.reports}",
              file=sys.stderr, flush=True)
        results.append(r)
    wall = time.monotonic() - wall0
    sc = print_results(results)
    cpu = sum(r.cpu_s for r in results)
    flown = sum(r.flown_s for r in results)
    print(f"\nflown {flown:.0f} simulated s in {wall:.0f} wall s ({cpu:.0f} CPU s in the "
          f"flights, {time.process_time() - cpu0:.0f} here); load {os.getloadavg()[0]:.1f}")
    if args.json is not None:
        args.json.write_text(json.dumps({"commit": git_state(), "args": vars(args) | {
            "json": str(args.json)}, "score": sc, "missions": det.to_json(results)},
            indent=2, default=str) + "\n")
    return 0


def print_results(results: list[det.MissionResult]) -> dict:
    sc = det.score(results)
    print("\n".join(det.mission_table(results)))
    print()
    print("\n".join(det.summary_md(sc)))
    return sc


def filter_chain(c: det.Chain, args) -> det.Chain:
    keep = [m for m in c.missions
            if not (args.calm_only and m.windy) and not (args.windy_only and not m.windy)
            and (args.kinds is None or m.fault_kind is None or m.fault_kind in args.kinds)]
    return det.Chain(c.name, tuple(keep), c.seed, c.core)


def mavlink_spec(rng: np.random.Generator, i: int, args) -> det.MissionSpec:
    """The i-th MAVLink mission: the fault kinds in turn (every fifth nominal), calm and windy
    alternating."""
    speed = round(float(rng.uniform(*det.SPEEDS)), 2)
    wind = () if i % 2 == 0 or args.calm_only else (det.draw_wind(rng) or (
        ("speed_mps", 3.0), ("from_deg", 270.0), ("turb_mps", 0.5)))
    if args.windy_only and not wind:
        wind = (("speed_mps", 3.0), ("from_deg", 270.0), ("turb_mps", 0.5))
    kinds = list(args.kinds or det.KINDS)
    if i % 5 == 4:
        return det.MissionSpec(speed, wind)
    kind = kinds[i % len(kinds)]
    value, onset = det.draw_fault(rng, kind, det.mission_length_s(det.MissionSpec(speed)))
    return det.MissionSpec(speed, wind, kind, value, onset)


if __name__ == "__main__":
    sys.exit(main())
