"""``heli-gcs bench``: the project's speed, each number beside its floor in the same run."""

from __future__ import annotations

import argparse
from pathlib import Path


def cmd_bench(args: argparse.Namespace) -> int:
    from gcs_tools import bench

    history = args.history
    if history is None and bench.DEFAULT_HISTORY.parent.is_dir():  # a checkout
        history = bench.DEFAULT_HISTORY
    if args.no_history:
        history = None
    sections = tuple(args.only) if args.only else bench.SECTIONS
    return bench.main(args.quick, args.json, history, note=args.note, sections=sections)


def register(subparsers) -> None:
    bp = subparsers.add_parser("bench", help="measure the project's speed, each number beside "
                               "its floor in the same run; print a table, write JSON, append "
                               "to history")
    bp.add_argument("--quick", action="store_true",
                    help="short segments instead of whole missions (about a minute; what the "
                         "test runs); the full run takes about 15 minutes")
    bp.add_argument("--json", type=Path, metavar="FILE", help="write the results to FILE")
    bp.add_argument("--history", type=Path, default=None, metavar="FILE",
                    help="append this run to FILE (JSON lines; default the checkout's "
                         "tests/bench/history.jsonl)")
    bp.add_argument("--no-history", action="store_true", help="append to no history file")
    bp.add_argument("--note", default="", help="a note stored with the history entry")
    bp.add_argument("--only", nargs="+", metavar="SECTION",
                    choices=("lockstep", "cycle", "realtime", "scenarios", "campaign", "growth"),
                    help="measure only these sections")
    bp.set_defaults(func=cmd_bench)
