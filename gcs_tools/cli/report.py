"""``heli-gcs report``: the dissertation's experiments regenerated beside its numbers."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def cmd_report(args: argparse.Namespace) -> int:
    from gcs_tools import report

    last = [""]

    def progress(what: str, frac: float) -> None:
        bar = "#" * int(round(30 * frac))
        line = f"\r  {what[:40]:40s} [{bar:30s}] {100 * frac:5.1f} %"
        if line != last[0]:
            last[0] = line
            print(line, end="", file=sys.stderr, flush=True)

    try:
        path = report.build(args.out, quick=args.quick, workers=args.workers,
                            progress=progress, backend=args.backend, address=args.ray_address,
                            budget_s=None if args.budget_min is None else 60.0 * args.budget_min,
                            cache_dir=args.cache)
    except report.CacheMismatch as e:
        print(f"heli-gcs report: {e}", file=sys.stderr)
        return 2
    print(file=sys.stderr)
    print(f"report written: {path}")
    return 0


def register(subparsers) -> None:
    rp = subparsers.add_parser("report", help="regenerate the dissertation's experiments "
                               "beside its numbers: Markdown + PNG figures + CSV/JSON")
    rp.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    rp.add_argument("--quick", action="store_true",
                    help="a reduced version (a few minutes; what the tests run)")
    rp.add_argument("--workers", type=int, default=2,
                    help="processes for the independent runs (default 2)")
    rp.add_argument("--backend", choices=("local", "ray"), default="local",
                    help="local: a process pool of --workers (default); ray: the same jobs on "
                         "Ray (pip install 'heli-ftampc[ray]'), identical results")
    rp.add_argument("--ray-address", default=None, metavar="ADDR",
                    help="with --backend ray: a cluster to join ('auto', 'ray://HOST:10001'); "
                         "default: a local Ray of --workers CPUs")
    rp.add_argument("--budget-min", type=float, default=None, metavar="MIN",
                    help="start no margin probe MIN minutes after the report began "
                         "(unfinished searches are reported as such; with --cache, this "
                         "run's minutes); default: no limit")
    rp.add_argument("--cache", type=Path, default=None, metavar="DIR",
                    help="keep every margin-search and wind-sweep run in DIR and take them "
                         "from there when run again with it: a stopped report resumed (the "
                         "same commit only, no uncommitted changes; the duration is every "
                         "run's)")
    rp.set_defaults(func=cmd_report)
