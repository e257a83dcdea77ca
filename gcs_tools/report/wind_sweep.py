"""Fault margins in wind: does fta-mpc survive every fault the oracle survives?

The oracle (the MPC told the true faulted model at the fault) marks the physical limit: a fault
it cannot fly through no controller is asked to. The sweep flies the fault cases over a grid of
mission speeds, winds (steady speed, the direction it blows from, turbulence) and seeds, with
the margins' machinery (:mod:`gcs_tools.report.flights.margins`): per cell (case, speed, wind,
seed) the oracle's largest survived fault, by bisection on the fault's size, then fta-mpc's
search *capped* at it (:attr:`~gcs_tools.report.flights.margins.Bisection.capped`): fta-mpc
flies the oracle's margin first; if it survives, the cell is met; if not, the cell is a
**shortfall** (a fault the oracle survives and fta-mpc does not) and its search goes on below
to find how far short. The score is the number of shortfall cells: the goal is 0.

Survival is the margins' (:func:`~gcs_tools.report.flights.watch.survived`): the mission
completed within 5 m of the path, runs failed early only when they crash or leave that
corridor; the quick size stops 20 s after the fault (no crash, within the corridor then).

Every flight uses the vehicle's filter (``wind_states`` on; the calm fault-case scenarios fly
the dissertation's filter without wind states). The heading is held north all mission (the
double circle's waypoints keep it), so a wind from 0 deg is a head wind on the body's u axis,
which Xu acts on, 90 deg blows on the right side, 180 deg on the tail; the circle's first leg
heads west, so every direction of flight meets every wind once a loop.

Sizes (:data:`SIZES`): ``quick`` (the report's --quick, in the test suite: case 1 at 3 m/s in
3 m/s of wind from the nose, the oracle at Xu 1 only, 20 s after the fault: two flights),
``medium`` (case 1 at 1 and 3 m/s, calm and 3 m/s from four directions with 0.5 m/s of
turbulence and 5 m/s from the nose with 1 m/s, whole missions) and ``full`` (the report's: cases
1-4 at 0.5, 1.5 and 3 m/s, calm and 2.5 and 5 m/s from four directions with 0.5 and 1 m/s of
turbulence, seeds 1 and 2). ``python3 tests/bench/bench_wind_sweep.py --size medium`` flies one
outside the report.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcs_tools.report.flights.backends import make_backend
from gcs_tools.report.flights.cases import CASES, FULL_STEPS
from gcs_tools.report.flights.margins import Bisection, CampaignResult, campaign, oracle_ceiling
from gcs_tools.report.flights.tables import cache_note, margin_cell, margin_row, write_csv

TITLE = "Fault margins in wind: fta-mpc against the oracle"
CORE = (("wind_states", True),)  # the vehicle's filter, for every flight of the sweep
DIRECTIONS = (0.0, 90.0, 180.0, 270.0)  # deg the wind blows from (the nose points north)
Wind = tuple[tuple[str, float], ...]


def wind(speed_mps: float, from_deg: float = 0.0, turb_mps: float = 0.0) -> Wind:
    """A Job's wind (scenario wind keys); () for calm air."""
    if speed_mps == 0.0 and turb_mps == 0.0:
        return ()
    return (("speed_mps", float(speed_mps)), ("from_deg", float(from_deg)),
            ("turb_mps", float(turb_mps)))


def wind_label(w: Wind) -> str:
    d = dict(w)
    if not d:
        return "calm"
    return f"{d.get('speed_mps', 0):g} m/s from {d.get('from_deg', 0):g} deg, " \
        f"turb {d.get('turb_mps', 0):g}"


@dataclass(frozen=True)
class Size:
    """A sweep's grid: the cells are cases x speeds x winds x seeds."""

    cases: tuple[int, ...]
    speeds: tuple[float, ...]
    winds: tuple[Wind, ...]
    seeds: tuple[int | None, ...] = (None,)  # None: the scenario's own
    steps: int = FULL_STEPS  # halvings per search (the case's tol ends it first)
    window_s: float | None = None  # None: whole missions; else stop this long after the fault
    extreme: tuple[tuple[int, float], ...] = ()  # per case, the oracle's first probe instead
    # of the case's extreme (with steps 0: the only one)

    @property
    def cells(self) -> int:
        return len(self.cases) * len(self.speeds) * len(self.winds) * len(self.seeds)


SIZES: dict[str, Size] = {
    "quick": Size((1,), (3.0,), (wind(3.0, 0.0, 0.5),), steps=0, window_s=20.0,
                  extreme=((1, 1.0),)),
    "medium": Size((1,), (1.0, 3.0), ((),) + tuple(wind(3.0, d, 0.5) for d in DIRECTIONS)
                   + (wind(5.0, 0.0, 1.0),)),
    "full": Size((1, 2, 3, 4), (0.5, 1.5, 3.0),
                 ((),) + tuple(wind(s, d, t) for s, t in ((2.5, 0.5), (5.0, 1.0))
                               for d in DIRECTIONS), seeds=(1, 2)),
}


def plan(size: Size) -> list[Bisection]:
    """Per cell the oracle's search and fta-mpc's capped at it; fastest (cheapest) first."""
    bis = []
    ext = dict(size.extreme)
    for s in sorted(size.speeds, reverse=True):
        for k in size.cases:
            c = CASES[k]
            for w in size.winds:
                for seed in size.seeds:
                    for ctrl in ("oracle", "fta-mpc"):
                        bis.append(Bisection(
                            k, ctrl, s, c["ok"], ext.get(k, c["bad"]), size.steps,
                            size.window_s, tol=c["tol"], log=c["log"], wind=w, core=CORE,
                            seed=seed, capped=ctrl == "fta-mpc"))
    return bis


def fly(bis: list[Bisection], backend: str = "local", workers: int = 2,
        address: str | None = None, done: Callable[[], None] | None = None,
        budget_s: float | None = None, cache_dir: Path | None = None) -> CampaignResult:
    """The searches on the named backend (the report's campaign runner)."""
    be = make_backend(backend, workers, address)
    try:
        return campaign(bis, be, ceiling=oracle_ceiling(bis), done=done, budget_s=budget_s,
                        cache_dir=cache_dir)
    finally:
        be.close()


# -- the score -----------------------------------------------------------------------------------

def shortfall(oracle: Bisection, fta: Bisection) -> bool:
    """fta-mpc failed a fault no larger than one the oracle survived (in the same cell)."""
    return oracle.verified and fta.bad_verified and fta.x(fta.bad) <= fta.x(oracle.ok) + 1e-12


def _failed_outcome(b: Bisection) -> str:
    """How its first failed probe ended."""
    return next((o for (_, ok), o in zip(b.probes, b.outcomes, strict=True) if not ok), "")


def score(bis: Sequence[Bisection], unfinished: Sequence[Bisection] = ()) -> dict[str, Any]:
    """Per cell the two searches' rows and whether it is a shortfall; the counts."""
    left = {id(b) for b in unfinished}
    by_cell: dict[tuple, dict[str, Bisection]] = {}
    for b in bis:
        by_cell.setdefault(b.cell, {})[b.controller] = b
    cells = []
    for (case, speed, w, _core, seed), pair in by_cell.items():
        o, f = pair["oracle"], pair["fta-mpc"]
        short = shortfall(o, f)
        cells.append({
            "case": case, "speed_mps": speed, "wind": dict(w), "wind_label": wind_label(w),
            "seed": seed, "oracle": margin_row(o, id(o) not in left),
            "fta-mpc": margin_row(f, id(f) not in left),
            "oracle_survives_none": not o.verified, "shortfall": short,
            "fta_failed_at": f.bad if short else None,
            "fta_failed_how": _failed_outcome(f) if short else None,
            "finished": id(o) not in left and id(f) not in left})
    return {"cells": cells, "n_cells": len(cells),
            "shortfalls": sum(c["shortfall"] for c in cells),
            "oracle_survives_none": sum(c["oracle_survives_none"] for c in cells),
            "unfinished": sum(not c["finished"] for c in cells),
            "flights": sum(len(b.probes) for b in bis)}


def shortfall_lines(sc: dict[str, Any]) -> list[str]:
    """One line per shortfall cell: the fault, the speed, the wind, the seed, how it failed."""
    out = []
    for c in sc["cells"]:
        if c["shortfall"]:
            k = CASES[c["case"]]
            out.append(f"case {c['case']} ({k['param']}) at {c['speed_mps']:g} m/s, "
                       f"{c['wind_label']}, seed {c['seed'] if c['seed'] is not None else 'own'}:"
                       f" the oracle survives {c['oracle']['margin']:.3g}, fta-mpc fails "
                       f"{c['fta_failed_at']:.3g} ({c['fta_failed_how']})")
    return out


# -- the section ---------------------------------------------------------------------------------

def table_md(sc: dict[str, Any]) -> list[str]:
    md = ["| case | speed (m/s) | wind | seed | oracle | fta-mpc (capped at the oracle's) | "
          "shortfall |", "|---|---|---|---|---|---|---|"]
    for c in sc["cells"]:
        f = c["fta-mpc"]
        if f["probes"] == "[]":
            fta = "(not flown)"
        elif f["verified"] and not f["bad_verified"]:
            fta = f"{f['margin']:.3g} (met)"  # survived the oracle's margin, its search's cap
        else:
            fta = margin_cell(f)
        mark = "**yes**" if c["shortfall"] else ("-" if c["oracle_survives_none"] else "no")
        md.append(f"| {c['case']}: {CASES[c['case']]['label']} | {c['speed_mps']:g} | "
                  f"{c['wind_label']} | {c['seed'] if c['seed'] is not None else 'own'} | "
                  f"{margin_cell(c['oracle'])} | {fta} | {mark} |")
    return md


def method_md(size_name: str, size: Size) -> str:
    crit = ("whole missions: completed, within 5 m of the path" if size.window_s is None
            else f"stopped {size.window_s:g} s after the fault: no crash, within 5 m of the "
            "path (weaker than the whole mission)")
    return (f"Size {size_name!r}: {size.cells} cells (fault cases "
            f"{', '.join(map(str, size.cases))}; mission speeds "
            f"{', '.join(f'{s:g}' for s in size.speeds)} m/s; winds: "
            f"{'; '.join(wind_label(w) for w in size.winds)}; seeds "
            f"{', '.join('own' if s is None else str(s) for s in size.seeds)}). Per cell the "
            "oracle's largest fault survived, by bisection on the fault's size (the margins' "
            "ranges and tolerances), then fta-mpc flown at that fault first: a **shortfall** is "
            "a cell where fta-mpc fails a fault the oracle survives (its search then goes on "
            f"below to find how far short). Survival: {crit}. Every flight uses the vehicle's "
            "filter (wind states on). The heading is held north: wind from 0 deg is a head wind "
            "on the body's u axis (what Xu acts on), 90 deg on the right side, 180 deg on the "
            "tail. Cells: the largest value survived, then the smallest failed; >= when the "
            "extreme survived, (met) when fta-mpc survived the oracle's margin; * when no "
            "probe survived; ? when unfinished.")


def fig_sweep(path: Path, sc: dict[str, Any]) -> None:
    """Per case, the cells as a grid (rows: winds, columns: speeds and seeds): green met, red a
    shortfall, grey nothing the oracle survives; each labelled oracle / fta-mpc margins."""
    from gcs_tools.report.flights.figures import _plt

    plt = _plt()
    cases = sorted({c["case"] for c in sc["cells"]})
    fig, axs = plt.subplots(1, len(cases), figsize=(4.5 * len(cases) + 2, 5), squeeze=False)
    for ax, case in zip(axs[0], cases, strict=True):
        cells = [c for c in sc["cells"] if c["case"] == case]
        winds = list(dict.fromkeys(c["wind_label"] for c in cells))
        cols = list(dict.fromkeys((c["speed_mps"], c["seed"]) for c in cells))
        for c in cells:
            x, y = cols.index((c["speed_mps"], c["seed"])), winds.index(c["wind_label"])
            color = "#d62728" if c["shortfall"] else (
                "#bbbbbb" if c["oracle_survives_none"] else "#2ca02c")
            ax.add_patch(plt.Rectangle((x - 0.5, y - 0.5), 1, 1, color=color, alpha=0.6))
            ax.text(x, y, f"{c['oracle']['margin']:.3g}\n{c['fta-mpc']['margin']:.3g}",
                    ha="center", va="center", fontsize=7)
        ax.set_xlim(-0.5, len(cols) - 0.5)
        ax.set_ylim(-0.5, len(winds) - 0.5)
        ax.set_xticks(range(len(cols)))
        ax.set_xticklabels([f"{s:g} m/s" + ("" if sd is None else f"\nseed {sd}")
                            for s, sd in cols], fontsize=7)
        ax.set_yticks(range(len(winds)))
        ax.set_yticklabels(winds, fontsize=7)
        ax.set_title(f"case {case}: {CASES[case]['label']}\n(oracle / fta-mpc margin)",
                     fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def section(sc: dict[str, Any], size_name: str, backend: str, workers: int, wall_s: float,
            out_dir: Path, cached: int = 0):
    """The section's Markdown and numbers from a sweep's score; writes its CSV and figure."""
    from gcs_tools.report import Section

    size = SIZES[size_name]
    rows = [{"case": c["case"], "speed_mps": c["speed_mps"], "wind": json.dumps(c["wind"]),
             "seed": c["seed"], "oracle_margin": c["oracle"]["margin"],
             "oracle_probes": c["oracle"]["probes"], "fta_margin": c["fta-mpc"]["margin"],
             "fta_probes": c["fta-mpc"]["probes"], "shortfall": c["shortfall"],
             "finished": c["finished"]} for c in sc["cells"]]
    write_csv(out_dir / "wind_sweep.csv", rows)
    fig_sweep(out_dir / "wind_sweep.png", sc)
    short = shortfall_lines(sc)
    md = [method_md(size_name, size), "",
          f"**Shortfalls (cells where the oracle survives and fta-mpc does not): "
          f"{sc['shortfalls']} of {sc['n_cells']}** (goal: 0; {sc['oracle_survives_none']} "
          f"cells where the oracle survives no probe; {sc['unfinished']} unfinished; "
          f"{sc['flights']} flights on the {backend} backend, {workers} workers, "
          f"{wall_s:.0f} s{cache_note(cached)}).", "", *table_md(sc), ""]
    if short:
        md += ["The shortfalls:", "", *[f"- {s}" for s in short], ""]
    md += ["![wind sweep](wind_sweep.png)", ""]
    numbers = {"size": size_name, **{k: v for k, v in sc.items() if k != "cells"},
               "cells": sc["cells"], "wall_s": wall_s, "jobs_cached": cached}
    return Section(TITLE, "\n".join(md), numbers, ["wind_sweep.csv", "wind_sweep.png"])


def run(out_dir: Path, quick: bool = False, workers: int = 2, progress=None,
        backend: str = "local", address: str | None = None, budget_s: float | None = None,
        size: str | None = None, cache_dir: Path | None = None):
    """The report's section: the sweep (size "quick" with --quick, else "full"), flown on the
    backend; its numbers also in out_dir/wind_sweep.json."""
    name = size or ("quick" if quick else "full")
    if name not in SIZES:
        raise ValueError(f"wind sweep size must be one of {sorted(SIZES)}, got {name!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    bis = plan(SIZES[name])
    total = max(1, sum(min(b.steps, 3) + 1 for b in bis))
    count = [0]

    def done() -> None:
        count[0] += 1
        if progress is not None:
            progress("wind sweep", min(count[0] / total, 0.99))

    wall0 = time.monotonic()
    cres = fly(bis, backend, workers, address, done, budget_s, cache_dir)
    wall = time.monotonic() - wall0
    sc = score(cres.bisections, cres.unfinished)
    sec = section(sc, name, backend, workers, wall, out_dir, cres.jobs_cached)
    (out_dir / "wind_sweep.json").write_text(json.dumps(sec.numbers, indent=2, default=_json)
                                             + "\n")
    sec.files.append("wind_sweep.json")
    if progress is not None:
        progress("wind sweep", 1.0)
    return sec


def _json(o: Any) -> Any:
    return None if isinstance(o, float) and math.isnan(o) else str(o)
