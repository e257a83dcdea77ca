"""``heli-gcs mission``: the mission on the vehicle.

    mission upload FILE | download FILE | clear     (.waypoints or .plan)
"""

from __future__ import annotations

import argparse

from gcs_tools.cli.common import progress_bar, run, station, target_flags


@run
def cmd_mission(args: argparse.Namespace) -> int:
    if args.action in ("upload", "download") and not args.file:
        raise ValueError(f"mission {args.action} needs a FILE")
    if args.action == "upload":
        from gcs_tools.mission_files import load_mission

        items = load_mission(args.file)  # parse before connecting: a bad file fails fast
    with station(args) as gs:
        if args.action == "upload":
            gs.mission.upload_file(args.file, progress=progress_bar("upload"))  # + fence, rally
            print(f"{len(items)} items uploaded from {args.file}")
        elif args.action == "download":
            items = gs.mission.download_file(args.file, progress=progress_bar("download"))
            print(f"{len(items)} items written to {args.file}")
        else:
            gs.mission.clear()
            print("mission cleared")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("mission", help="upload, download or clear the mission "
                              "(.waypoints or .plan)")
    p.add_argument("action", choices=("upload", "download", "clear"))
    p.add_argument("file", nargs="?", help="mission file (.waypoints, .plan)")
    target_flags(p)
    p.set_defaults(func=cmd_mission)
