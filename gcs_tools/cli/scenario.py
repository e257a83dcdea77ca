"""``heli-gcs scenario run | list``: fly a shipped scenario (or a file), print its metrics."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from gcs_tools.cli.common import rerun_option


def parse_wind(text: str) -> dict[str, float]:
    """``SPEED[,FROM_DEG[,TURB]]`` (m/s, degrees from north, m/s) as a scenario wind field."""
    parts = text.split(",")
    if not 1 <= len(parts) <= 3:
        raise ValueError(f"--wind {text!r}: give SPEED[,FROM_DEG[,TURB]], e.g. 3,270,0.5")
    try:
        values = [float(v) for v in parts]
    except ValueError:
        raise ValueError(f"--wind {text!r}: not numbers; give SPEED[,FROM_DEG[,TURB]], "
                         "e.g. 3,270,0.5") from None
    return dict(zip(("speed_mps", "from_deg", "turb_mps"), values, strict=False))


def cmd_scenario(args: argparse.Namespace) -> int:
    from gcs_tools import scenario

    if args.action == "list":
        for name in scenario.shipped_names():
            print(f"{name:14s} {scenario.load(name).description}")
        return 0
    try:
        scn = scenario.load(args.name)
        if args.wind is not None:
            scn = dataclasses.replace(scn, wind=parse_wind(args.wind))
    except (ValueError, FileNotFoundError) as e:
        print(f"heli-gcs: {e}", file=sys.stderr)
        return 2

    def progress(t, total):
        print(f"\r  {scn.name}: t = {t:6.1f} / {total:.0f} s", end="", file=sys.stderr,
              flush=True)

    if args.vehicles != 1:
        if args.transport != "mavlink" or args.rerun not in ("off", "auto"):
            print("heli-gcs: --vehicles needs --transport mavlink, without --rerun",
                  file=sys.stderr)
            return 2
        try:
            m = scenario.run_fleet(scn, args.vehicles, controller=args.controller,
                                   seed=args.seed)
        except ValueError as e:
            print(f"heli-gcs: {e}", file=sys.stderr)
            return 2
        text = json.dumps(m, indent=2)
        print(text)
        if args.json:
            Path(args.json).write_text(text + "\n")
        return 0 if m["passed"] else 1
    run = scenario.run_inproc if args.transport == "inproc" else scenario.run_mavlink
    kw = {}
    if args.transport == "mavlink":
        kw["rerun"] = args.rerun
    elif args.rerun not in ("off", "auto"):
        print("heli-gcs: --rerun needs --transport mavlink", file=sys.stderr)
        return 2
    try:
        m = run(scn, controller=args.controller, seed=args.seed,
                progress=None if args.quiet else progress, **kw)
    except ValueError as e:
        print(f"heli-gcs: {e}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(file=sys.stderr)
    if "flight_view" in m:
        print(f"flight view saved: open it with  rerun {m['flight_view']}", file=sys.stderr)
    text = json.dumps(m, indent=2)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")
    return 0 if m["passed"] else 1


def register(subparsers) -> None:
    sc = subparsers.add_parser("scenario", help="fly a shipped scenario (or a scenario file) "
                               "and print its metrics")
    sc.add_argument("action", choices=("run", "list"))
    sc.add_argument("name", nargs="?", default="nominal",
                    help="scenario name (see 'scenario list') or a .json file")
    sc.add_argument("--controller", choices=("fta-mpc", "mpc", "baseline", "hinf", "oracle"),
                    help="override the scenario's controller")
    sc.add_argument("--transport", choices=("inproc", "mavlink"), default="mavlink",
                    help="mavlink (default): heli-sitl and heli-autopilot processes flown from "
                         "this ground station; inproc: plant library and flight core in one "
                         "process (fastest; the only one with the oracle controller)")
    sc.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    sc.add_argument("--json", metavar="FILE", help="also write the metrics to FILE")
    sc.add_argument("--wind", metavar="SPD[,DIR[,TURB]]", default=None,
                    help="fly in this wind instead of the scenario's: steady speed m/s, the "
                         "direction it blows from (degrees from north), turbulence m/s")
    sc.add_argument("--quiet", action="store_true", help="no progress line")
    sc.add_argument("--vehicles", type=int, default=1, metavar="N",
                    help="fly it on N vehicles at once (system ids 1..N, one ground station, "
                         "vehicle K seeded SEED + K - 1; over MAVLink): the metrics per vehicle")
    rerun_option(sc, default="auto")
    sc.set_defaults(func=cmd_scenario)
