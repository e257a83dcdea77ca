"""``heli-gcs demo``: start the plant and the autopilot, fly the double circle, shut down."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gcs_tools.cli.common import rerun_option


def cmd_demo(args: argparse.Namespace) -> int:
    if args.hop:
        from gcs_tools import demo_hop

        return 0 if demo_hop.run()["landed"] else 1
    from gcs_tools import demo

    try:
        if args.vehicles != 1:
            if args.fault:
                raise ValueError("--fault is for one vehicle (with --vehicles N use "
                                 "heli-gcs fault --sysid K on the one to fail)")
            summary = demo.run_fleet(args.vehicles, speed_mps=args.speed,
                                     lockstep=not args.realtime, workdir=args.workdir)
            return 0 if summary["completed"] else 1
        summary = demo.run(speed_mps=args.speed, fault=args.fault,
                           lockstep=not args.realtime, workdir=args.workdir, rerun=args.rerun)
    except KeyboardInterrupt:
        print("heli-gcs demo: interrupted; processes stopped", file=sys.stderr)
        return 130
    except ValueError as e:
        print(f"heli-gcs demo: {e}", file=sys.stderr)
        return 2
    return 0 if summary["completed"] else 1


def register(subparsers) -> None:
    d = subparsers.add_parser("demo", help="start the plant and the autopilot, fly the double "
                              "circle, shut down (lockstep, headless)")
    d.add_argument("--speed", type=float, default=2.0, help="mission speed, m/s (default 2)")
    d.add_argument("--fault", metavar="NAME=VALUE[@S]",
                   help="inject a plant fault S seconds after the mission starts, e.g. "
                        "xu=3.0@5 (fault case 1; fly it at --speed 0.5)")
    d.add_argument("--realtime", action="store_true", help="real time instead of lockstep")
    d.add_argument("--vehicles", type=int, default=1, metavar="N",
                   help="fly N vehicles at once, system ids 1..N, each plant+autopilot pair on "
                        "its own ports, all reporting to one ground station (default 1; "
                        "--fault and the flight view are for one vehicle)")
    d.add_argument("--lockstep", action="store_true",
                   help="lockstep (the plant is the clock; the default already: accepted for "
                        "clarity, --realtime overrides it)")
    rerun_option(d, default="auto")
    d.add_argument("--workdir", type=Path, default=None,
                   help="where the processes keep their parameter and mission files "
                        "(default: a new temporary directory)")
    d.add_argument("--hop", action="store_true",
                   help="the plant alone against a scripted collective (no autopilot)")
    d.set_defaults(func=cmd_demo)
