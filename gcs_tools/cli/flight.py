"""``heli-gcs arm | takeoff | start | fly``: flying the vehicle.

    arm [--disarm [--force]] | takeoff ALT | start
    fly FILE [--timeout S]                    upload, arm, start, wait until landed
"""

from __future__ import annotations

import argparse
import sys

from autopilot.lib.params import fmt_value
from gcs_tools.cli.common import progress_bar, run, station, target_flags


@run
def cmd_arm(args: argparse.Namespace) -> int:
    with station(args) as gs:
        if args.disarm:
            gs.action.disarm(force=args.force)
            print("disarmed")
        else:
            gs.action.arm()
            print("armed")
    return 0


@run
def cmd_takeoff(args: argparse.Namespace) -> int:
    with station(args) as gs:
        gs.action.takeoff(args.alt)
        print(f"taking off to {fmt_value(args.alt)} m")
    return 0


@run
def cmd_start(args: argparse.Namespace) -> int:
    with station(args) as gs:
        gs.mission.start()
        print("mission started")
    return 0


@run
def cmd_fly(args: argparse.Namespace) -> int:
    from gcs_tools.mission_files import load_mission

    items = load_mission(args.file)
    with station(args) as gs:
        gs.mission.upload_file(args.file, progress=progress_bar("upload"))  # + fence, rally
        gs.action.arm()
        gs.mission.start()
        print(f"flying {args.file} ({len(items)} items)", file=sys.stderr, flush=True)

        def progress(seq: int, dist_m: float | None) -> None:
            dist = "" if dist_m is None else f", {dist_m:6.1f} m to go"
            vt = gs.telemetry.vehicle_time_s()
            t = "" if vt is None else f"  t {vt:7.1f} s"
            print(f"\r  wp {seq}/{len(items) - 1}{dist}  {gs.telemetry.flight_mode:<13}{t}   ",
                  end="", file=sys.stderr, flush=True)

        try:
            gs.mission.wait_complete(args.timeout, progress=progress, last_seq=len(items) - 1)
        finally:
            print(file=sys.stderr)
        print("mission complete, landed")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("arm", help="arm the vehicle (--disarm to disarm)")
    p.add_argument("--disarm", action="store_true", help="disarm instead")
    p.add_argument("--force", action="store_true", help="with --disarm: also in the air")
    target_flags(p)
    p.set_defaults(func=cmd_arm)

    p = subparsers.add_parser("takeoff", help="take off to ALT metres above home")
    p.add_argument("alt", type=float, metavar="ALT")
    target_flags(p)
    p.set_defaults(func=cmd_takeoff)

    p = subparsers.add_parser("start", help="start the mission (MAV_CMD_MISSION_START)")
    target_flags(p)
    p.set_defaults(func=cmd_start)

    p = subparsers.add_parser("fly", help="upload a mission, arm, start, wait until landed")
    p.add_argument("file", metavar="FILE", help="mission file (.waypoints, .plan)")
    p.add_argument("--timeout", type=float, default=900.0, metavar="S",
                   help="simulation seconds the mission may take (default 900)")
    target_flags(p)
    p.set_defaults(func=cmd_fly)
