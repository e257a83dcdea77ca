"""``heli-gcs view FILE``: open a flight in the flight view (a .tlog replayed, or an .rrd)."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path


def cmd_view(args: argparse.Namespace) -> int:
    from autopilot.lib import rerun_log
    from gcs_tools import view

    path = Path(args.file)
    if path.suffix == ".rrd":
        rrd = path
        if not rrd.is_file():
            print(f"heli-gcs view: {rrd}: no such file", file=sys.stderr)
            return 2
    else:
        rrd = args.out or path.with_suffix(".rrd")
        try:
            summary = view.replay(path, rrd)
        except view.TlogError as e:
            print(f"heli-gcs view: {e}", file=sys.stderr)
            return 2
        print(f"replayed {path}: {summary.text()}")
        if summary.truncated:  # as log viewers do: what is whole is shown, and said so
            print(f"heli-gcs view: warning: {path} ends inside a record (cut short while it "
                  "was written?); replayed up to its last whole message", file=sys.stderr)
    if args.no_viewer or not rerun_log.has_display():
        print(f"open it with  rerun {rrd}")
        return 0
    return subprocess.call([sys.executable, "-m", "rerun", str(rrd)])


def register(subparsers) -> None:
    vp = subparsers.add_parser(
        "view", help="open a flight in the flight view: a .tlog (MAVProxy's, QGC's, heli-gcs "
        "record's) replayed into the live layout, or an .rrd")
    vp.add_argument("file", metavar="FILE", help="a .tlog (any name but .rrd) or an .rrd")
    vp.add_argument("--out", type=Path, default=None, metavar="FILE.rrd",
                    help="where the replay is written (default: FILE with .rrd)")
    vp.add_argument("--no-viewer", action="store_true",
                    help="write the recording and do not start the viewer (the default when "
                         "there is no display)")
    vp.set_defaults(func=cmd_view)
