"""``heli-gcs fault``: inject or clear a plant fault (its FLT_ parameters).

    fault NAME VALUE [--at S] [--ramp S] | --list | --clear NAME
"""

from __future__ import annotations

import argparse

from autopilot.lib.params import fmt_value
from gcs_tools import gcs
from gcs_tools.cli.common import run, station, target_flags


def _fault_listing() -> str:
    lines = ["name   kind      what"]
    for key, spec in gcs.FAULTS.items():
        lines.append(f"{key:<6} {spec.kind:<9} {spec.description}")
    lines.append("")
    lines.append("fault NAME VALUE [--at S] [--ramp S]   e.g.  fault xu -0.5 --ramp 2, "
                 "fault dcol loe:0.4 --at 30, fault sphi bias:0.05")
    return "\n".join(lines)


@run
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
    with station(args) as gs:
        # one parameter at a time, each printed once the plant holds it
        for pname, v in assignments:
            gs.param.set(pname, v, gcs.PLANT_COMPID)
            print(f"{pname:<16} {fmt_value(v)}")
    return 0


def register(subparsers) -> None:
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
    target_flags(p)
    p.set_defaults(func=cmd_fault)
