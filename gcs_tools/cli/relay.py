"""``heli-gcs relay``: a lossy UDP relay between two MAVLink peers (gcs_tools.relay).

    relay --listen PORT --to HOST:PORT [--loss P] [--dup P] [--reorder P] [--delay-ms MS]
          [--jitter-ms MS] [--seed N] [--stats FILE] [--duration S]
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

from gcs_tools.relay import Address, LinkImpairment, Relay, write_stats


def _hostport(text: str) -> Address:
    host, _, port = text.rpartition(":")
    if not port.isdigit():
        raise ValueError(f"{text!r}: expected HOST:PORT")
    return host or "127.0.0.1", int(port)


def cmd_relay(args) -> int:
    """heli-gcs relay: run until SIGTERM / SIGINT (or --duration); counts on exit."""
    try:
        imp = LinkImpairment(args.loss, args.dup, args.reorder, args.delay_ms, args.jitter_ms)
        target = _hostport(args.to)
        relay = Relay((args.bind, args.listen), target, imp, seed=args.seed)
    except (ValueError, OSError) as e:
        print(f"heli-gcs relay: {e}", file=sys.stderr, flush=True)
        return 2
    stats_path = Path(args.stats) if args.stats else None

    def report() -> None:
        print(f"heli-gcs relay: {relay.summary()}", file=sys.stderr, flush=True)
        if stats_path is not None:
            write_stats(stats_path, relay.stats())

    def on_stop(signum, frame):  # noqa: ARG001
        relay.stop()

    def on_usr1(signum, frame):  # noqa: ARG001
        report()

    signal.signal(signal.SIGTERM, on_stop)
    signal.signal(signal.SIGINT, on_stop)
    signal.signal(signal.SIGUSR1, on_usr1)
    host, port = relay.address
    print(f"heli-gcs relay: listening on {host}:{port} -> {target[0]}:{target[1]}, loss "
          f"{imp.loss:g}, dup {imp.dup:g}, reorder {imp.reorder:g}, delay {imp.delay_ms:g} ms "
          f"(+{imp.jitter_ms:g}), seed {args.seed}", file=sys.stderr, flush=True)
    try:
        relay.run(max_wall_s=args.duration)
    finally:
        report()
        relay.close()
    return 0


def register(subparsers) -> None:
    """Add the ``relay`` subcommand to heli-gcs's subparsers."""
    p = subparsers.add_parser(
        "relay", help="a lossy UDP relay (loss, duplication, reordering, delay) between two "
                      "MAVLink peers, for testing links")
    p.add_argument("--listen", type=int, required=True, metavar="PORT",
                   help="UDP port to listen on (0: the OS picks; printed)")
    p.add_argument("--bind", default="127.0.0.1", metavar="ADDR",
                   help="address to listen on (default 127.0.0.1)")
    p.add_argument("--to", required=True, metavar="HOST:PORT", help="where to forward")
    p.add_argument("--loss", type=float, default=0.0, help="drop probability per datagram, "
                   "each way (default 0)")
    p.add_argument("--dup", type=float, default=0.0, help="duplication probability (default 0)")
    p.add_argument("--reorder", type=float, default=0.0,
                   help="probability that a datagram is overtaken by the next (default 0)")
    p.add_argument("--delay-ms", type=float, default=0.0, help="added delay (default 0)")
    p.add_argument("--jitter-ms", type=float, default=0.0,
                   help="uniform extra delay in [0, J] ms (default 0)")
    p.add_argument("--seed", type=int, default=0, help="seed of the decisions (default 0)")
    p.add_argument("--stats", metavar="FILE", default=None,
                   help="write the counts as JSON to FILE on exit and on SIGUSR1")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="exit after S wall seconds (default: until stopped)")
    p.set_defaults(func=cmd_relay)
