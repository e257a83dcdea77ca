"""``heli-gcs``: the ground-station command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _demo(args: argparse.Namespace) -> int:
    if args.hop:
        from gcs_tools import demo_hop

        return 0 if demo_hop.run()["landed"] else 1
    from gcs_tools import demo

    try:
        summary = demo.run(speed_mps=args.speed, fault=args.fault,
                           lockstep=not args.realtime, workdir=args.workdir, rerun=args.rerun)
    except KeyboardInterrupt:
        print("heli-gcs demo: interrupted; processes stopped", file=sys.stderr)
        return 130
    except ValueError as e:
        print(f"heli-gcs demo: {e}", file=sys.stderr)
        return 2
    return 0 if summary["completed"] else 1


def _scenario(args: argparse.Namespace) -> int:
    import json

    from gcs_tools import scenario

    if args.action == "list":
        for name in scenario.shipped_names():
            print(f"{name:14s} {scenario.load(name).description}")
        return 0
    scn = scenario.load(args.name)

    def progress(t, total):
        print(f"\r  {scn.name}: t = {t:6.1f} / {total:.0f} s", end="", file=sys.stderr,
              flush=True)

    run = scenario.run_inproc if args.transport == "inproc" else scenario.run_mavlink
    kw = {}
    if args.transport == "mavlink":
        kw["rerun"] = args.rerun
    elif args.rerun not in ("off", "auto"):
        print("heli-gcs: --rerun needs --transport mavlink", file=sys.stderr)
        return 2
    try:
        m = run(scn, controller=args.controller, seed=args.seed,
                progress=None if args.quiet else progress, **kw)
    except ValueError as e:
        print(f"heli-gcs: {e}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(file=sys.stderr)
    if "flight_view" in m:
        print(f"flight view saved: open it with  rerun {m['flight_view']}", file=sys.stderr)
    text = json.dumps(m, indent=2)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")
    return 0 if m["passed"] else 1


def _report(args: argparse.Namespace) -> int:
    from gcs_tools import report

    last = [""]

    def progress(what: str, frac: float) -> None:
        bar = "#" * int(round(30 * frac))
        line = f"\r  {what[:40]:40s} [{bar:30s}] {100 * frac:5.1f} %"
        if line != last[0]:
            last[0] = line
            print(line, end="", file=sys.stderr, flush=True)

    path = report.build(args.out, quick=args.quick, workers=args.workers, progress=progress,
                        backend=args.backend, address=args.ray_address,
                        budget_s=None if args.budget_min is None else 60.0 * args.budget_min)
    print(file=sys.stderr)
    print(f"report written: {path}")
    return 0


def _bench(args: argparse.Namespace) -> int:
    from gcs_tools import bench

    history = args.history
    if history is None and bench.DEFAULT_HISTORY.parent.is_dir():  # a checkout
        history = bench.DEFAULT_HISTORY
    if args.no_history:
        history = None
    sections = tuple(args.only) if args.only else bench.SECTIONS
    return bench.main(args.quick, args.json, history, note=args.note, sections=sections)


def _rerun_mode(text: str) -> str:
    from autopilot.lib.rerun_log import parse_mode

    if text == "auto":
        return text
    try:
        return str(parse_mode(text))
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


_AUTO_HELP = "spawn with a display, otherwise save=<work dir>/flight.rrd"


def _rerun_option(p: argparse.ArgumentParser, default: str = "off") -> None:
    p.add_argument("--rerun", type=_rerun_mode, default=default, metavar="MODE",
                   help="flight view: both processes log to one Rerun recording (a shared "
                        "recording id): spawn (a viewer), connect[=URL] (a running viewer), "
                        "save=FILE.rrd (one file, merged from both processes) or off "
                        f"(default {_AUTO_HELP if default == 'auto' else default})")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="heli-gcs", description="Ground station for the R-50 "
                                 "fault-tolerant SITL autopilot.")
    ap.add_argument("--connect", default="udpin:0.0.0.0:14550", metavar="URL",
                    help="MAVLink connection (pymavlink URL; default udpin:0.0.0.0:14550)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="start the plant and the autopilot, fly the double circle, "
                       "shut down (lockstep, headless)")
    d.add_argument("--speed", type=float, default=2.0, help="mission speed, m/s (default 2)")
    d.add_argument("--fault", metavar="NAME=VALUE[@S]",
                   help="inject a plant fault S seconds after the mission starts, e.g. "
                        "xu=3.0@5 (fault case 1; fly it at --speed 0.5)")
    d.add_argument("--realtime", action="store_true", help="real time instead of lockstep")
    d.add_argument("--lockstep", action="store_true",
                   help="lockstep (the plant is the clock; the default already: accepted for "
                        "clarity, --realtime overrides it)")
    _rerun_option(d, default="auto")
    d.add_argument("--workdir", type=Path, default=None,
                   help="where the processes keep their parameter and mission files "
                        "(default: a new temporary directory)")
    d.add_argument("--hop", action="store_true",
                   help="the plant alone against a scripted collective (no autopilot)")
    d.set_defaults(func=_demo)
    sc = sub.add_parser("scenario", help="fly a shipped scenario (or a scenario file) and print "
                        "its metrics")
    sc.add_argument("action", choices=("run", "list"))
    sc.add_argument("name", nargs="?", default="nominal",
                    help="scenario name (see 'scenario list') or a .json file")
    sc.add_argument("--controller", choices=("fta-mpc", "mpc", "baseline", "oracle"),
                    help="override the scenario's controller")
    sc.add_argument("--transport", choices=("inproc", "mavlink"), default="mavlink",
                    help="mavlink (default): heli-sitl and heli-autopilot processes flown from "
                         "this ground station; inproc: plant library and flight core in one "
                         "process (fastest; the only one with the oracle controller)")
    sc.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    sc.add_argument("--json", metavar="FILE", help="also write the metrics to FILE")
    sc.add_argument("--quiet", action="store_true", help="no progress line")
    _rerun_option(sc, default="auto")
    sc.set_defaults(func=_scenario)
    rp = sub.add_parser("report", help="regenerate the dissertation's experiments beside its "
                        "numbers: Markdown + PNG figures + CSV/JSON")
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
                    help="start no margin probe after MIN minutes (unfinished searches are "
                         "reported as such); default: no limit")
    rp.set_defaults(func=_report)
    bp = sub.add_parser("bench", help="measure the project's speed, each number beside its "
                        "floor in the same run; print a table, write JSON, append to history")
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
    bp.set_defaults(func=_bench)
    from gcs_tools import gcs_cli

    gcs_cli.register(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
