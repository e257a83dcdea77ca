"""``heli-gcs param``: parameters on any component (autopilot 1, plant 25).

    param get NAME | set NAME VALUE | show NAME | list [FILTER] | save FILE | load FILE
          [--component N]                     (component default: 25 for SIM_/FLT_, else 1)
"""

from __future__ import annotations

import argparse

from autopilot.lib.params import fmt_value
from gcs_tools import gcs
from gcs_tools.cli.common import err, progress_bar, run, station, target_flags


def _component(args: argparse.Namespace, name: str | None = None) -> int:
    if args.component is not None:
        return args.component
    return gcs.default_component(name) if name else gcs.AUTOPILOT_COMPID


@run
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
    with station(args) as gs:
        if action == "get":
            comp = _component(args, args.name)
            print(f"{args.name.upper():<16} {fmt_value(gs.param.get(args.name, comp))}")
        elif action == "set":
            comp = _component(args, args.name)
            held = gs.param.set(args.name, float(args.value), comp)
            print(f"{args.name.upper():<16} {fmt_value(held)}")
        elif action == "list":
            comp = _component(args)
            values = gs.param.get_all(comp, progress=progress_bar(f"component {comp}"))
            pattern = (args.name or "").upper()
            for name, v in values.items():
                if pattern in name:
                    print(f"{name:<16} {fmt_value(v)}")
        elif action == "save":
            comp = _component(args)
            n = gs.param.save(args.name, comp)
            print(f"{n} parameters of component {comp} saved to {args.name}")
        elif action == "load":
            comp = _component(args)
            done, problems = gs.param.load(args.name, comp)
            for p in problems:
                err(p)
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


def register(subparsers) -> None:
    p = subparsers.add_parser("param", help="parameters on any component (autopilot 1, plant 25)")
    p.add_argument("action", choices=("get", "set", "list", "show", "load", "save"))
    p.add_argument("name", nargs="?", help="NAME (get, set, show), FILE (load, save), or a "
                   "substring filter (list)")
    p.add_argument("value", nargs="?", help="VALUE (set)")
    p.add_argument("--component", type=int, default=None, metavar="N",
                   help="component id (default: 25 for SIM_/FLT_ names, else 1; list, save, "
                   "load: 1)")
    target_flags(p)
    p.set_defaults(func=cmd_param)
