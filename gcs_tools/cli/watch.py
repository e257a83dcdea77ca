"""``heli-gcs status | watch | record``: what the vehicle reports.

    status                                    one line: mode, armed, position, battery, wp, est
    watch                                     live status line until Ctrl-C
    record FILE [--duration S]                .tlog of everything received
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path

from gcs_tools.cli.common import run, station, target_flags
from gcs_tools.gcs import GroundStation, LinkTimeout


@run
def cmd_status(args: argparse.Namespace) -> int:
    with station(args) as gs:
        # one round of the slow streams (MAV_RATE_EXTRA, 1 Hz) so the line is filled in
        with contextlib.suppress(LinkTimeout):
            gs.wait_message("MISSION_CURRENT", timeout_s=1.5)
        print(gs.telemetry.status_line())
    return 0


@run
def cmd_watch(args: argparse.Namespace) -> int:
    with station(args) as gs:
        try:
            while True:
                with contextlib.suppress(LinkTimeout):
                    gs.wait_message("HEARTBEAT", timeout_s=1.0)
                print(f"\r{gs.telemetry.status_line():<150}", end="", flush=True)
        except KeyboardInterrupt:
            print()
    return 0


@run
def cmd_record(args: argparse.Namespace) -> int:
    gs = GroundStation(args.connect)
    try:
        rec = gs.telemetry.record(args.file)
        start = time.monotonic()
        try:
            with rec:
                while args.duration is None or time.monotonic() - start < args.duration:
                    with contextlib.suppress(LinkTimeout):
                        gs.wait_message("HEARTBEAT", timeout_s=min(
                            1.0, max(0.05, (args.duration or 1e9) - (time.monotonic() - start))))
                    print(f"\r  recording {args.file}: {rec.count} messages, "
                          f"{time.monotonic() - start:5.0f} s", end="", file=sys.stderr,
                          flush=True)
        except KeyboardInterrupt:
            pass
        print(file=sys.stderr)
        print(f"{rec.count} messages written to {args.file}")
    finally:
        gs.close()
    return 0


def register_status(subparsers) -> None:
    p = subparsers.add_parser("status", help="one status line: mode, armed, position, battery, "
                              "mission item, the autopilot's estimates")
    target_flags(p)
    p.set_defaults(func=cmd_status)


def register(subparsers) -> None:
    """watch and record (status comes first in the listing: :func:`register_status`)."""
    p = subparsers.add_parser("watch", help="live status line until Ctrl-C")
    target_flags(p)
    p.set_defaults(func=cmd_watch)

    p = subparsers.add_parser("record", help="record every received message to a .tlog")
    p.add_argument("file", metavar="FILE", type=Path)
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S wall seconds (default: until Ctrl-C)")
    p.set_defaults(func=cmd_record)
