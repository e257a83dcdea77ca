"""``heli-gcs``: the ground-station command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _demo(args: argparse.Namespace) -> int:
    from gcs_tools import demo_hop

    summary = demo_hop.run(duration_s=args.duration)
    return 0 if summary["landed"] else 1


def _scenario(args: argparse.Namespace) -> int:
    import json

    from gcs_tools import scenario

    if args.action == "list":
        for name in scenario.shipped_names():
            print(f"{name:14s} {scenario.load(name).description}")
        return 0
    if args.transport != "inproc":
        print("heli-gcs: the mavlink transport arrives with the vehicle process; use "
              "--transport inproc", file=sys.stderr)
        return 2
    scn = scenario.load(args.name)

    def progress(t, total):
        print(f"\r  {scn.name}: t = {t:6.1f} / {total:.0f} s", end="", file=sys.stderr,
              flush=True)

    m = scenario.run_inproc(scn, controller=args.controller, seed=args.seed,
                            progress=None if args.quiet else progress)
    if not args.quiet:
        print(file=sys.stderr)
    text = json.dumps(m, indent=2)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")
    return 0 if m["passed"] else 1


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="heli-gcs", description="Ground station for the R-50 "
                                 "fault-tolerant SITL autopilot.")
    ap.add_argument("--connect", default="udpin:0.0.0.0:14550", metavar="URL",
                    help="MAVLink connection (pymavlink URL; default udpin:0.0.0.0:14550)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="start the plant and fly the demo (lockstep, headless)")
    d.add_argument("--duration", type=float, default=80.0, help="simulated seconds at most")
    d.set_defaults(func=_demo)
    sc = sub.add_parser("scenario", help="fly a shipped scenario (or a scenario file) and print "
                        "its metrics")
    sc.add_argument("action", choices=("run", "list"))
    sc.add_argument("name", nargs="?", default="nominal",
                    help="scenario name (see 'scenario list') or a .json file")
    sc.add_argument("--controller", choices=("fta-mpc", "mpc", "baseline", "oracle"),
                    help="override the scenario's controller")
    sc.add_argument("--transport", choices=("inproc", "mavlink"), default="inproc",
                    help="inproc: plant library and flight core in one process (fast)")
    sc.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    sc.add_argument("--json", metavar="FILE", help="also write the metrics to FILE")
    sc.add_argument("--quiet", action="store_true", help="no progress line")
    sc.set_defaults(func=_scenario)
    from gcs_tools import gcs_cli

    gcs_cli.register(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
