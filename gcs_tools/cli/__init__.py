"""``heli-gcs``: the ground-station command line, one module per command group.

==============  =================================================================================
module          commands
==============  =================================================================================
``demo``        demo [--hop]: start the plant and the autopilot, fly the double circle, shut down
``scenario``    scenario run NAME | list: fly a scenario, print its metrics
``report``      report --out DIR: the dissertation's experiments beside its numbers
``bench``       bench: the project's speed, each number beside its floor
``view``        view FILE: a .tlog replayed into the flight view (or an .rrd opened)
``watch``       status, watch, record FILE: what the vehicle reports
``param``       param get | set | show | list | save | load: parameters on any component
``mission``     mission upload | download | clear: the mission (.waypoints, .plan)
``fault``       fault NAME VALUE | --list | --clear NAME: plant faults (FLT_ parameters)
``flight``      arm [--disarm], takeoff ALT, start, fly FILE
``relay``       relay: a lossy UDP relay between two MAVLink peers
``common``      what the vehicle commands share: the connection, errors as exit statuses,
                --signing-key / --sysid / --wait
==============  =================================================================================

The vehicle commands (status ... record) run over :class:`gcs_tools.gcs.GroundStation` and
return 0 ok, 1 the vehicle refused or did not answer (a one-line reason on stderr), 2 a usage
problem, 130 interrupted. ``--connect URL`` (a pymavlink URL, default udpin:0.0.0.0:14550)
comes before the command.
"""

from __future__ import annotations

import argparse
import sys

from gcs_tools.cli import (
    bench,
    demo,
    fault,
    flight,
    mission,
    param,
    relay,
    report,
    scenario,
    view,
    watch,
)


def register_vehicle_commands(subparsers) -> None:
    """Add status, param, mission, fault, arm, takeoff, start, fly, watch, record and relay to
    an argparse subparsers object; each sets func(args) -> exit status (args.connect: URL)."""
    watch.register_status(subparsers)
    param.register(subparsers)
    mission.register(subparsers)
    fault.register(subparsers)
    flight.register(subparsers)
    watch.register(subparsers)
    relay.register(subparsers)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="heli-gcs", description="Ground station for the R-50 "
                                 "fault-tolerant SITL autopilot.")
    ap.add_argument("--connect", default="udpin:0.0.0.0:14550", metavar="URL",
                    help="MAVLink connection (pymavlink URL; default udpin:0.0.0.0:14550)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    for group in (demo, scenario, report, bench, view):
        group.register(sub)
    register_vehicle_commands(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
