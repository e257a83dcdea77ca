"""What the vehicle commands share: the connection, the error handling, the common flags.

Every vehicle command takes the argparse namespace (``args.connect`` is the pymavlink URL)
and returns the exit status: 0 ok, 1 the vehicle refused or did not answer (a one-line reason
on stderr), 2 a usage problem (bad file, unknown name), 130 interrupted.

Every command but record also takes --wait S (how long to wait for the vehicle's HEARTBEAT,
default 10) and --sysid N (talk to system N at once, without a HEARTBEAT: e.g. the plant
reached directly with --connect udpout:127.0.0.1:4560, which sends none to a GCS).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

from gcs_tools.gcs import GcsError, GroundStation

VEHICLE_WAIT_S = 10.0


def err(text: str) -> None:
    print(f"heli-gcs: {text}", file=sys.stderr, flush=True)


def progress_bar(label: str) -> Callable[[int, int], None]:
    """A progress(done, total) callback printing '  label: done/total' on stderr."""
    def show(done: int, total: int) -> None:
        end = "\n" if done >= total else ""
        print(f"\r  {label}: {done}/{total}", end=end, file=sys.stderr, flush=True)
    return show


def signing_key(args: argparse.Namespace) -> bytes | None:
    """--signing-key FILE, else $HELI_SIGNING_KEY, else None (ValueError if unusable)."""
    from autopilot.lib.mavlink.signing import load_signing_key

    found = load_signing_key(getattr(args, "signing_key", None))
    return None if found is None else found[0]


@contextlib.contextmanager
def station(args: argparse.Namespace) -> Iterator[GroundStation]:
    """A GroundStation on args.connect targeting the vehicle (its HEARTBEAT), or system
    args.sysid without waiting when given (e.g. the plant reached directly)."""
    gs = GroundStation(args.connect, signing_key=signing_key(args))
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


def run(body: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """Errors as one line and an exit status (see the module docstring)."""
    def wrapped(args: argparse.Namespace) -> int:
        try:
            return body(args)
        except KeyboardInterrupt:
            print(file=sys.stderr)
            return 130
        except (GcsError, KeyError) as exc:
            err(str(exc).strip("'\""))
            return 1
        except (ValueError, OSError) as exc:
            err(str(exc))
            return 2
    wrapped.__name__ = body.__name__
    wrapped.__doc__ = body.__doc__
    return wrapped


def target_flags(p: argparse.ArgumentParser) -> None:
    """--signing-key, --sysid, --wait: how a vehicle command reaches its vehicle."""
    p.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                   help="sign what we send (MAVLink 2): FILE's first line is 64 hex digits or "
                        "a passphrase (key = its SHA-256); default $HELI_SIGNING_KEY")
    p.add_argument("--sysid", type=int, default=None, metavar="N",
                   help="talk to system N without waiting for its HEARTBEAT (e.g. the plant "
                   "reached directly with --connect udpout:127.0.0.1:4560)")
    p.add_argument("--wait", type=float, default=None, metavar="S",
                   help=f"seconds to wait for the vehicle's HEARTBEAT (default "
                   f"{VEHICLE_WAIT_S:g})")


# -- --rerun (demo, scenario) -------------------------------------------------------------------

def _rerun_mode(text: str) -> str:
    from autopilot.lib.rerun_log import parse_mode

    if text == "auto":
        return text
    try:
        return str(parse_mode(text))
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


_AUTO_HELP = "spawn with a display, otherwise save=<work dir>/flight.rrd"


def rerun_option(p: argparse.ArgumentParser, default: str = "off") -> None:
    p.add_argument("--rerun", type=_rerun_mode, default=default, metavar="MODE",
                   help="flight view: both processes log to one Rerun recording (a shared "
                        "recording id): spawn (a viewer), connect[=URL] (a running viewer), "
                        "save=FILE.rrd (one file, merged from both processes) or off "
                        f"(default {_AUTO_HELP if default == 'auto' else default})")
