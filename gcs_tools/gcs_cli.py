"""``heli-gcs`` subcommands over :class:`gcs_tools.gcs.GroundStation`.

gcs_tools.cli owns the parser; it calls :func:`register` with its subparsers object. Every
command takes the argparse namespace (``args.connect`` is the pymavlink URL) and returns the
exit status: 0 ok, 1 the vehicle refused or did not answer (a one-line reason on stderr), 2 a
usage problem (bad file, unknown name), 130 interrupted.

    status                                    one line: mode, armed, position, battery, wp, est
    param get NAME | set NAME VALUE | show NAME | list | save FILE | load FILE
          [--component N]                     (component default: 25 for SIM_/FLT_, else 1)
    mission upload FILE | download FILE | clear
    fault NAME VALUE [--at S] [--ramp S] | --list | --clear NAME
    arm [--disarm [--force]] | takeoff ALT | start
    fly FILE [--timeout S]                    upload, arm, start, wait until landed
    watch                                     live status line until Ctrl-C
    record FILE [--duration S]                .tlog of everything received

Every command but record also takes --wait S (how long to wait for the vehicle's HEARTBEAT,
default 10) and --sysid N (talk to system N at once, without a HEARTBEAT: e.g. the plant
reached directly with --connect udpout:127.0.0.1:4560, which sends none to a GCS).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from autopilot.lib.params import fmt_value
from gcs_tools import gcs
from gcs_tools.gcs import GcsError, GroundStation

VEHICLE_WAIT_S = 10.0


def _err(text: str) -> None:
    print(f"heli-gcs: {text}", file=sys.stderr, flush=True)


def _progress(label: str) -> Callable[[int, int], None]:
    def show(done: int, total: int) -> None:
        end = "\n" if done >= total else ""
        print(f"\r  {label}: {done}/{total}", end=end, file=sys.stderr, flush=True)
    return show


@contextlib.contextmanager
def _station(args: argparse.Namespace) -> Iterator[GroundStation]:
    """A GroundStation on args.connect targeting the vehicle (its HEARTBEAT), or system
    args.sysid without waiting when given (e.g. the plant reached directly)."""
    gs = GroundStation(args.connect, signing_key=_signing_key(args))
    try:
        sysid = getattr(args, "sysid", None)
        if sysid is not None:
            gs.target_system = sysid
        else:
            wait_s = getattr(args, "wait", None) or VEHICLE_WAIT_S
            print(f"heli-gcs: waiting for a vehicle on {args.connect} ...", file=sys.stderr,
                  flush=True)
            gs.wait_vehicle(wait_s)
        yield gs
    finally:
        gs.close()


def _run(body: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """Errors as one line and an exit status (see the module docstring)."""
    def run(args: argparse.Namespace) -> int:
        try:
            return body(args)
        except KeyboardInterrupt:
            print(file=sys.stderr)
            return 130
        except (GcsError, KeyError) as exc:
            _err(str(exc).strip("'\""))
            return 1
        except (ValueError, OSError) as exc:
            _err(str(exc))
            return 2
    run.__name__ = body.__name__
    run.__doc__ = body.__doc__
    return run


# -- status, watch, record ---------------------------------------------------------------------

@_run
def cmd_status(args: argparse.Namespace) -> int:
    with _station(args) as gs:
        # one round of the slow streams (MAV_RATE_EXTRA, 1 Hz) so the line is filled in
        with contextlib.suppress(gcs.LinkTimeout):
            gs.wait_message("MISSION_CURRENT", timeout_s=1.5)
        print(gs.status_line())
    return 0


@_run
def cmd_watch(args: argparse.Namespace) -> int:
    with _station(args) as gs:
        try:
            while True:
                with contextlib.suppress(gcs.LinkTimeout):
                    gs.wait_message("HEARTBEAT", timeout_s=1.0)
                print(f"\r{gs.status_line():<150}", end="", flush=True)
        except KeyboardInterrupt:
            print()
    return 0


@_run
def cmd_record(args: argparse.Namespace) -> int:
    gs = GroundStation(args.connect)
    try:
        rec = gs.record(args.file)
        start = time.monotonic()
        try:
            with rec:
                while args.duration is None or time.monotonic() - start < args.duration:
                    with contextlib.suppress(gcs.LinkTimeout):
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


# -- parameters ------------------------------------------------------------------------------

def _component(args: argparse.Namespace, name: str | None = None) -> int:
    if args.component is not None:
        return args.component
    return gcs.default_component(name) if name else gcs.AUTOPILOT_COMPID


@_run
def cmd_param(args: argparse.Namespace) -> int:
    action = args.action
    if action in ("get", "set", "show") and not args.name:
        raise ValueError(f"param {action} needs a NAME")
    if action in ("save", "load") and not args.name:
        raise ValueError(f"param {action} needs a FILE")
    if action == "show":
        print(_show(args.name, args.component))
        return 0
    if action == "set" and args.value is None:
        raise ValueError("param set needs NAME VALUE")
    with _station(args) as gs:
        if action == "get":
            comp = _component(args, args.name)
            print(f"{args.name.upper():<16} {fmt_value(gs.param_get(args.name, comp))}")
        elif action == "set":
            comp = _component(args, args.name)
            held = gs.param_set(args.name, float(args.value), comp)
            print(f"{args.name.upper():<16} {fmt_value(held)}")
        elif action == "list":
            comp = _component(args)
            values = gs.param_list(comp, progress=_progress(f"component {comp}"))
            pattern = (args.name or "").upper()
            for name, v in values.items():
                if pattern in name:
                    print(f"{name:<16} {fmt_value(v)}")
        elif action == "save":
            comp = _component(args)
            n = gs.param_save(args.name, comp)
            print(f"{n} parameters of component {comp} saved to {args.name}")
        elif action == "load":
            comp = _component(args)
            done, problems = gs.param_load(args.name, comp)
            for p in problems:
                _err(p)
            print(f"{done} parameters set on component {comp} from {args.name}")
            return 1 if problems else 0
    return 0


def _show(name: str, component: int | None) -> str:
    found = gcs.find_param_def(name, component)
    if found is None:
        raise KeyError(f"{name.upper()}: not in the parameter tables "
                       f"(components {', '.join(map(str, gcs.param_tables()))})")
    comp, pdef = found
    return f"[component {comp}] {pdef.describe()}"


# -- missions -------------------------------------------------------------------------------

@_run
def cmd_mission(args: argparse.Namespace) -> int:
    if args.action in ("upload", "download") and not args.file:
        raise ValueError(f"mission {args.action} needs a FILE")
    if args.action == "upload":
        from gcs_tools.mission_files import load_mission

        items = load_mission(args.file)  # parse before connecting: a bad file fails fast
    with _station(args) as gs:
        if args.action == "upload":
            gs.mission_upload(items, progress=_progress("upload"))
            print(f"{len(items)} items uploaded from {args.file}")
        elif args.action == "download":
            items = gs.mission_download_file(args.file, progress=_progress("download"))
            print(f"{len(items)} items written to {args.file}")
        else:
            gs.mission_clear()
            print("mission cleared")
    return 0


# -- faults ---------------------------------------------------------------------------------

def _fault_listing() -> str:
    lines = ["name   kind      what"]
    for key, spec in gcs.FAULTS.items():
        lines.append(f"{key:<6} {spec.kind:<9} {spec.description}")
    lines.append("")
    lines.append("fault NAME VALUE [--at S] [--ramp S]   e.g.  fault xu -0.5 --ramp 2, "
                 "fault dcol loe:0.4 --at 30, fault sphi bias:0.05")
    return "\n".join(lines)


@_run
def cmd_fault(args: argparse.Namespace) -> int:
    if args.list:
        print(_fault_listing())
        return 0
    if args.clear:
        assignments = gcs.fault_clear_params(args.clear)
    else:
        if args.name is None or args.value is None:
            raise ValueError("fault needs NAME VALUE (or --list, --clear NAME)")
        spec = gcs.fault_spec(args.name)
        # model faults take a number; actuator and sensor faults MODE[:VALUE] (parsed there)
        value: float | str = float(args.value) if spec.kind == "model" else args.value
        assignments = gcs.fault_params(args.name, value, args.at, args.ramp)
    with _station(args) as gs:
        for pname, v in assignments:
            gs.param_set(pname, v, gcs.PLANT_COMPID)
            print(f"{pname:<16} {fmt_value(v)}")
    return 0


# -- flying ---------------------------------------------------------------------------------

@_run
def cmd_arm(args: argparse.Namespace) -> int:
    with _station(args) as gs:
        if args.disarm:
            gs.disarm(force=args.force)
            print("disarmed")
        else:
            gs.arm()
            print("armed")
    return 0


@_run
def cmd_takeoff(args: argparse.Namespace) -> int:
    with _station(args) as gs:
        gs.takeoff(args.alt)
        print(f"taking off to {fmt_value(args.alt)} m")
    return 0


@_run
def cmd_start(args: argparse.Namespace) -> int:
    with _station(args) as gs:
        gs.mission_start()
        print("mission started")
    return 0


@_run
def cmd_fly(args: argparse.Namespace) -> int:
    from gcs_tools.mission_files import load_mission

    items = load_mission(args.file)
    with _station(args) as gs:
        gs.mission_upload(items, progress=_progress("upload"))
        gs.arm()
        gs.mission_start()
        print(f"flying {args.file} ({len(items)} items)", file=sys.stderr, flush=True)

        def progress(seq: int, dist_m: float | None) -> None:
            dist = "" if dist_m is None else f", {dist_m:6.1f} m to go"
            vt = gs.vehicle_time_s()
            t = "" if vt is None else f"  t {vt:7.1f} s"
            print(f"\r  wp {seq}/{len(items) - 1}{dist}  {gs.mode:<13}{t}   ", end="",
                  file=sys.stderr, flush=True)

        try:
            gs.wait_mission_complete(args.timeout, progress=progress,
                                     last_seq=len(items) - 1)
        finally:
            print(file=sys.stderr)
        print("mission complete, landed")
    return 0


# -- the hook ---------------------------------------------------------------------------------

def _signing_key(args: argparse.Namespace) -> bytes | None:
    """--signing-key FILE, else $HELI_SIGNING_KEY, else None (ValueError if unusable)."""
    from autopilot.lib.mavlink.signing import load_signing_key

    found = load_signing_key(getattr(args, "signing_key", None))
    return None if found is None else found[0]


def _target_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                   help="sign what we send (MAVLink 2): FILE's first line is 64 hex digits or "
                        "a passphrase (key = its SHA-256); default $HELI_SIGNING_KEY")
    p.add_argument("--sysid", type=int, default=None, metavar="N",
                   help="talk to system N without waiting for its HEARTBEAT (e.g. the plant "
                   "reached directly with --connect udpout:127.0.0.1:4560)")
    p.add_argument("--wait", type=float, default=None, metavar="S",
                   help=f"seconds to wait for the vehicle's HEARTBEAT (default "
                   f"{VEHICLE_WAIT_S:g})")


def register(subparsers) -> None:
    """Add status, param, mission, fault, arm, takeoff, start, fly, watch, record to an
    argparse subparsers object; each sets func(args) -> exit status (args.connect: URL)."""
    p = subparsers.add_parser("status", help="one status line: mode, armed, position, battery, "
                              "mission item, the autopilot's estimates")
    _target_flags(p)
    p.set_defaults(func=cmd_status)

    p = subparsers.add_parser("param", help="parameters on any component (autopilot 1, plant 25)")
    p.add_argument("action", choices=("get", "set", "list", "show", "load", "save"))
    p.add_argument("name", nargs="?", help="NAME (get, set, show), FILE (load, save), or a "
                   "substring filter (list)")
    p.add_argument("value", nargs="?", help="VALUE (set)")
    p.add_argument("--component", type=int, default=None, metavar="N",
                   help="component id (default: 25 for SIM_/FLT_ names, else 1; list, save, "
                   "load: 1)")
    _target_flags(p)
    p.set_defaults(func=cmd_param)

    p = subparsers.add_parser("mission", help="upload, download or clear the mission "
                              "(.waypoints or .plan)")
    p.add_argument("action", choices=("upload", "download", "clear"))
    p.add_argument("file", nargs="?", help="mission file (.waypoints, .plan)")
    _target_flags(p)
    p.set_defaults(func=cmd_mission)

    p = subparsers.add_parser("fault", help="inject or clear a plant fault (FLT_ parameters)")
    p.add_argument("name", nargs="?", help="fault name (see --list)")
    p.add_argument("value", nargs="?", help="faulted value (model faults) or MODE[:VALUE] "
                   "(actuator: lock, hardover[:pos], float, loe:factor; sensor: bias:x, "
                   "drift:x_per_s, freeze)")
    p.add_argument("--at", type=float, default=None, metavar="S",
                   help="onset in simulation seconds (default: now)")
    p.add_argument("--ramp", type=float, default=0.0, metavar="S",
                   help="model faults: ramp from nominal over S seconds (default: a step)")
    p.add_argument("--list", action="store_true", help="list the faults and exit")
    p.add_argument("--clear", metavar="NAME", help="clear a fault")
    _target_flags(p)
    p.set_defaults(func=cmd_fault)

    p = subparsers.add_parser("arm", help="arm the vehicle (--disarm to disarm)")
    p.add_argument("--disarm", action="store_true", help="disarm instead")
    p.add_argument("--force", action="store_true", help="with --disarm: also in the air")
    _target_flags(p)
    p.set_defaults(func=cmd_arm)

    p = subparsers.add_parser("takeoff", help="take off to ALT metres above home")
    p.add_argument("alt", type=float, metavar="ALT")
    _target_flags(p)
    p.set_defaults(func=cmd_takeoff)

    p = subparsers.add_parser("start", help="start the mission (MAV_CMD_MISSION_START)")
    _target_flags(p)
    p.set_defaults(func=cmd_start)

    p = subparsers.add_parser("fly", help="upload a mission, arm, start, wait until landed")
    p.add_argument("file", metavar="FILE", help="mission file (.waypoints, .plan)")
    p.add_argument("--timeout", type=float, default=900.0, metavar="S",
                   help="simulation seconds the mission may take (default 900)")
    _target_flags(p)
    p.set_defaults(func=cmd_fly)

    p = subparsers.add_parser("watch", help="live status line until Ctrl-C")
    _target_flags(p)
    p.set_defaults(func=cmd_watch)

    p = subparsers.add_parser("record", help="record every received message to a .tlog")
    p.add_argument("file", metavar="FILE", type=Path)
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S wall seconds (default: until Ctrl-C)")
    p.set_defaults(func=cmd_record)

    from gcs_tools import relay

    relay.register(subparsers)
