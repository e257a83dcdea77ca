"""``heli-autopilot``: the autopilot process."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from autopilot import ap_params
from autopilot.lib import proc_hints, rerun_log
from autopilot.lib.mavlink.plant_link import DEFAULT_PORT
from autopilot.lib.params import ParamStore

# real time: the scheduling asked for (lib.proc_hints; granted to a privileged process only):
# SCHED_FIFO at this priority (below the plant, the clock), else this nice value
RT_FIFO = 10
RT_NICE = -10


def _hostport(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not port.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r}: expected HOST:PORT")
    return host or "127.0.0.1", int(port)


def _mission_timeout(text: str) -> float:
    try:
        s = float(text)
    except ValueError:
        s = float("nan")
    if not 0.01 <= s <= 5.0:  # (NaN fails too)
        raise argparse.ArgumentTypeError(f"{text!r}: expected seconds, 0.01 to 5")
    return s


def _idle_speedup(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        x = float("nan")
    if not 0 < x <= 1000:  # (NaN fails too)
        raise argparse.ArgumentTypeError(f"{text!r}: expected a factor above 0, at most 1000")
    return x


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="heli-autopilot",
        description="Fault-tolerant adaptive MPC autopilot (joint EKF + MPC, Castillo 2008) "
                    "for the R-50 helicopter: a MAVLink 2 vehicle (sysid MAV_SYS_ID, compid 1, "
                    "MAV_TYPE_HELICOPTER) flying the heli-sitl plant.")
    ap.add_argument("--plant", type=_hostport, default=("127.0.0.1", DEFAULT_PORT),
                    metavar="HOST:PORT",
                    help=f"the plant's address (default 127.0.0.1:{DEFAULT_PORT})")
    ap.add_argument("--gcs", action="append", metavar="URL",
                    help="a ground-station / API link as pymavlink writes it: udpout:HOST:PORT "
                         "(we send there) or udpin:HOST:PORT (we listen); repeatable; default "
                         "udpout:127.0.0.1:14550 and udpout:127.0.0.1:14540")
    ap.add_argument("--lockstep", action="store_true",
                    help="run one cycle per plant step (the plant is the clock); default: real "
                         "time at CTRL_RATE_HZ")
    ap.add_argument("--rate", type=int, default=None, metavar="HZ",
                    help="control rate (overrides CTRL_RATE_HZ for this run)")
    ap.add_argument("--params", type=Path, default=Path("heli-autopilot.parm"), metavar="FILE",
                    help="parameter file (MAVProxy .parm; default ./heli-autopilot.parm)")
    ap.add_argument("--mission-file", type=Path, default=None, metavar="FILE",
                    help="where the accepted mission persists (QGC WPL; default beside the "
                         "parameter file, <params>.mission.waypoints)")
    ap.add_argument("--duration", type=float, default=None, metavar="S",
                    help="exit after this many wall-clock seconds")
    ap.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                    help="MAVLink 2 signing on the GCS links: FILE's first line is the key as "
                         "64 hex digits, or a passphrase whose SHA-256 is the key (MAVProxy's "
                         "'signing setup'); default $HELI_SIGNING_KEY (the same text), else "
                         "no signing. When on, unsigned or wrongly signed commands, parameter "
                         "sets and mission uploads are refused and counted; we sign all we send")
    ap.add_argument("--signing-strict", action="store_true",
                    help="with signing: refuse every unsigned message but RADIO_STATUS/RADIO "
                         "(ArduPilot's rule); default: read-only requests (HEARTBEAT, parameter "
                         "and mission reads, TIMESYNC) pass unsigned")
    ap.add_argument("--mission-timeout", type=_mission_timeout, default=None, metavar="S",
                    help="re-request a missing mission item after S seconds of wall time "
                         "(0.01 to 5; default 0.5, autopilot.vehicle.loop.MISSION_TIMEOUT_S); "
                         "an upload is given up after 8 s without one")
    ap.add_argument("--idle-speedup", type=_idle_speedup, default=None, metavar="X",
                    help="with --lockstep: while disarmed, run the simulation at most X times "
                         "the wall clock (as ArduPilot's SITL paces lockstep to SIM_SPEEDUP), so "
                         "a vehicle waiting on the ground for its ground station leaves the CPU "
                         "to other work; default: flat out, armed or not")
    rerun_log.add_arguments(ap)
    return ap


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    # started by a launcher: stop when it is gone. First, before a start-up that can take
    # seconds: a launcher killed meanwhile is a SIGTERM now (its default ends us; the handler
    # installed below stops the loop)
    proc_hints.exit_with_parent()
    if args.idle_speedup is not None and not args.lockstep:
        parser.error("--idle-speedup: lockstep only (--lockstep)")
    store = ParamStore(ap_params.TABLE, args.params)
    if args.rate is not None:
        res = store.override("CTRL_RATE_HZ", args.rate)
        if not res.ok:
            print(f"heli-autopilot: {res.reason}", file=sys.stderr)
            return 2
    from autopilot.lib.mavlink.signing import ALWAYS_UNSIGNED, READ_ONLY, Signing, load_signing_key
    from autopilot.vehicle import Vehicle

    signing = None
    try:
        found = load_signing_key(args.signing_key)
    except ValueError as e:
        print(f"heli-autopilot: {e}", file=sys.stderr)
        return 2
    if found is not None:
        allowed = ALWAYS_UNSIGNED if args.signing_strict else ALWAYS_UNSIGNED | READ_ONLY
        signing = Signing(found[0], accept_unsigned=allowed)
        print(f"heli-autopilot: MAVLink 2 signing on the GCS links (key from {found[1]}; "
              f"unsigned allowed: {', '.join(sorted(allowed))})", file=sys.stderr, flush=True)

    mission_file = args.mission_file or args.params.with_suffix(".mission.waypoints")
    gcs = tuple(args.gcs or ("udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540"))
    rerun = rerun_log.open_log(args.rerun, args.rerun_id, args.params, "autopilot")
    try:
        v = Vehicle(store, plant=args.plant, gcs_urls=gcs, lockstep=args.lockstep,
                    mission_path=mission_file, rerun=rerun, signing=signing,
                    idle_speedup=args.idle_speedup,
                    **({} if args.mission_timeout is None
                       else {"mission_timeout_s": args.mission_timeout}))
    except (OSError, ValueError) as e:
        print(f"heli-autopilot: {e}", file=sys.stderr)
        rerun.close()
        return 1

    def _stop(signum, frame):  # noqa: ARG001
        v.stop()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    if not args.lockstep:  # a deadline every period: ask to be scheduled before other work
        print(f"heli-autopilot: {proc_hints.realtime_priority(RT_FIFO, RT_NICE)[1]}",
              file=sys.stderr, flush=True)
    proc_hints.settle_gc()  # start-up's objects out of the collector's way (lib.proc_hints)
    v.run(max_wall_s=args.duration)
    rerun.close()
    if v.rt is not None:  # real time: what the overruns were (autopilot.vehicle.rt_trace)
        print(f"heli-autopilot: overrun causes: {v.rt.summary()}; model updates deferred "
              f"{v.rt.deferred}", file=sys.stderr)
    print(f"heli-autopilot: stopped after {v.cycles} cycles, {v.overruns} overruns"
          + (f"; rerun: {rerun.failures} failed calls" if rerun.failures else "")
          + (f"; {signing.summary()}" if signing is not None else ""),
          file=sys.stderr)
    return rerun.finish(0)


if __name__ == "__main__":
    sys.exit(main())
