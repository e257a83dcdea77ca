"""``heli-sitl``: the plant process."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from autopilot.lib import proc_hints, rerun_log
from autopilot.lib.mavlink.plant_link import DEFAULT_PORT
from autopilot.lib.params import ParamStore
from sitl import sim_params
from sitl.server import PlantServer

# real time: the scheduling asked for (lib.proc_hints; granted to a privileged process only):
# SCHED_FIFO at this priority (the plant, the clock, above the autopilot), else this nice value
RT_FIFO = 20
RT_NICE = -10


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="heli-sitl",
        description="Yamaha R-50 plant (Mettler's identified model, Castillo 2008) served over "
                    "MAVLink 2 / UDP. Receives HIL_ACTUATOR_CONTROLS, sends HIL_STATE_QUATERNION "
                    "(noisy navigation solution) and SIM_STATE (truth). Parameters SIM_ and FLT_ "
                    "over the MAVLink parameter protocol, persisted in the parameter file.",
    )
    ap.add_argument("--model", choices=("hover", "cruise"), default="hover",
                    help="flight condition of the linear model (default hover)")
    ap.add_argument("--lockstep", action="store_true",
                    help="lockstep: the plant is the clock and steps only when the autopilot "
                         "asks (HIL_ACTUATOR_CONTROLS with flags bit 0 and time_usec = the time "
                         "to step to); default is real time")
    ap.add_argument("--speed", type=float, default=None, metavar="X",
                    help="real-time speed factor, simulated seconds per wall second "
                         "(overrides SIM_SPEEDUP for this run)")
    ap.add_argument("--bind", default="127.0.0.1", metavar="ADDR",
                    help="address to bind (default 127.0.0.1: loopback only)")
    ap.add_argument("--port", type=int, default=DEFAULT_PORT,
                    help=f"UDP port (default {DEFAULT_PORT}, the PX4 simulator convention)")
    ap.add_argument("--sysid", type=int, default=1, metavar="N",
                    help="MAVLink system id, the vehicle's (default 1; several vehicles: "
                         "one plant each, with its autopilot's MAV_SYS_ID)")
    ap.add_argument("--seed", type=int, default=None,
                    help="seed of the noise and turbulence (overrides SIM_SEED for this run)")
    ap.add_argument("--params", type=Path, default=Path("heli-sitl.parm"), metavar="FILE",
                    help="parameter file, loaded at start and rewritten on every PARAM_SET "
                         "(MAVProxy .parm format; default ./heli-sitl.parm)")
    ap.add_argument("--duration", type=float, default=None, metavar="S",
                    help="exit after this many wall-clock seconds (default: run until stopped)")
    ap.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                    help="MAVLink 2 signing on the plant link (optional; the autopilot must "
                         "use the same key): FILE's first line is 64 hex digits or a "
                         "passphrase (key = its SHA-256). Unsigned or wrongly signed messages "
                         "but read-only requests are refused and counted; all we send is signed")
    rerun_log.add_arguments(ap)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # started by a launcher: stop when it is gone. First, before a start-up that can take
    # seconds: a launcher killed meanwhile is a SIGTERM now (its default ends us; the handler
    # installed below stops the loop)
    proc_hints.exit_with_parent()
    if not 1 <= args.sysid <= 254:
        print(f"heli-sitl: --sysid {args.sysid} out of range (1..254)", file=sys.stderr)
        return 2
    store = ParamStore(sim_params.TABLE, args.params)
    for name, value in (("SIM_SPEEDUP", args.speed), ("SIM_SEED", args.seed)):
        if value is not None:
            res = store.override(name, value)
            if not res.ok:
                print(f"heli-sitl: {res.reason}", file=sys.stderr)
                return 2
    try:
        server = PlantServer(store, condition=args.model, bind=(args.bind, args.port),
                             lockstep=args.lockstep, sysid=args.sysid)
    except OSError as e:
        print(f"heli-sitl: cannot bind {args.bind}:{args.port}: {e}", file=sys.stderr)
        return 1
    # the address first, then the flight view: a launcher can start the autopilot meanwhile
    # (rerun-sdk 0.46's connect_grpc waits 5 s for a viewer that is not there; the autopilot's
    # own wait then overlaps this one, and what it sends waits in the socket until we serve)
    server.announce()
    rerun = rerun_log.open_log(args.rerun, args.rerun_id, args.params, "sitl")
    server.rerun = rerun

    signing = None
    if args.signing_key is not None:
        from autopilot.lib.mavlink.signing import Signing, load_signing_key

        try:
            loaded = load_signing_key(args.signing_key)
        except ValueError as e:
            print(f"heli-sitl: {e}", file=sys.stderr)
            rerun.close()
            return 2
        assert loaded is not None  # a path given: a key or ValueError, never None
        key, where = loaded
        signing = Signing(key)
        signing.attach(server.mav)
        server.link.signing = signing
        print(f"heli-sitl: MAVLink 2 signing on (key from {where})", file=sys.stderr, flush=True)

    def _stop(signum, frame):  # noqa: ARG001
        server.stop()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    if not args.lockstep:  # the clock of a real-time flight: ask to be scheduled first
        print(f"heli-sitl: {proc_hints.realtime_priority(RT_FIFO, RT_NICE)[1]}",
              file=sys.stderr, flush=True)
    proc_hints.settle_gc()  # start-up's objects out of the collector's way (lib.proc_hints)
    server.run(max_wall_s=args.duration)
    rerun.close()
    s = server.link.stats
    if not args.lockstep:
        print(f"heli-sitl: {server.late_states} states sent a sensor period late or more; the "
              f"simulation paused {server.slipped_s * 1e3:.1f} ms for them", file=sys.stderr)
    print(f"heli-sitl: stopped at t={server.plant.s.t_us * 1e-6:.3f} s; received "
          f"{s.rx_messages} messages, dropped {s.dropped} datagrams ({s.rx_bad} bad, "
          f"{s.rx_truncated} truncated), rejected {server.plant.rejected_commands} commands"
          + (f"; rerun: {rerun.failures} failed calls" if rerun.failures else "")
          + (f"; {signing.summary()}" if signing is not None else ""),
          file=sys.stderr)
    return rerun.finish(0)


if __name__ == "__main__":
    sys.exit(main())
