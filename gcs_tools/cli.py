"""``heli-gcs``: the ground-station command line."""

from __future__ import annotations

import argparse
import sys


def _demo(args: argparse.Namespace) -> int:
    from gcs_tools import demo_hop

    summary = demo_hop.run(duration_s=args.duration)
    return 0 if summary["landed"] else 1


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="heli-gcs", description="Ground station for the R-50 "
                                 "fault-tolerant SITL autopilot.")
    ap.add_argument("--connect", default="udpin:0.0.0.0:14550", metavar="URL",
                    help="MAVLink connection (pymavlink URL; default udpin:0.0.0.0:14550)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="start the plant and fly the demo (lockstep, headless)")
    d.add_argument("--duration", type=float, default=80.0, help="simulated seconds at most")
    d.set_defaults(func=_demo)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
