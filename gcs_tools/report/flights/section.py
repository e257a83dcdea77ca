"""The section: :func:`run` plans the flights, flies them (or reads them back from a raw file),
and writes each experiment's share of the section, then flights.json."""

from __future__ import annotations

import json
import pickle
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from gcs_tools.report import Progress, Section
from gcs_tools.report.flights import experiments, tables
from gcs_tools.report.flights.backends import make_backend
from gcs_tools.report.flights.cases import TITLE
from gcs_tools.report.flights.experiments import Flown, Part, fixed_flights, plan, sort_results
from gcs_tools.report.flights.margins import (
    CampaignResult,
    campaign,
    early_validation,
    fault_case_flight,
    max_probes,
    offset,
    oracle_ceiling,
    refine_to_line,
)


def run(out_dir: Path, quick: bool = False, workers: int = 2, progress=None,
        backend: str = "local", address: str | None = None,
        budget_s: float | None = None, raw: Path | None = None,
        cache_dir: Path | None = None) -> Section:
    """The section. backend: "local" (a process pool of `workers`) or "ray" (`address`: None
    starts a local Ray, else the cluster's); budget_s: no new margin probe after this long.

    Every run's results are kept in out_dir/flights_raw.pkl; raw: such a file, to write the
    section again from it without flying."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    wall0 = time.monotonic()
    p = plan(quick)
    if raw is not None:
        cres = load_raw(Path(raw))
    else:
        cres = fly(p, quick, backend, workers, address, progress, budget_s, cache_dir)
        cres.wall_s = time.monotonic() - wall0
        save_raw(cres, out_dir / "flights_raw.pkl")
    if progress is not None:
        progress("flights", 1.0)
    got = sort_results(p, cres.flights)
    design = experiments.hinf_design()
    return write_section(out_dir, quick, [
        experiments.nominal(out_dir, got.nominal, design),
        experiments.stability(out_dir, got.stability),
        experiments.passive(out_dir, got.passive, got.nominal, quick),
        experiments.xu_sweep(out_dir, got.sweep, got.passive, quick, design, got.slow),
        experiments.fault_cases(out_dir, got.faults),
        experiments.margins(out_dir, cres, p["speeds"], quick),
        summary(p, cres, got, quick, workers, backend),
    ])


def fly(p: dict[str, Any], quick: bool, backend: str = "local", workers: int = 2,
        address: str | None = None, progress: Progress | None = None,
        budget_s: float | None = None, cache_dir: Path | None = None) -> CampaignResult:
    """Fly the plan on the named backend: the fixed flights, the margin searches and, in the
    full run, the oracle's ceilings, the validations of early verdicts, the fault-case
    flights taken as the probes they are, and the cells straddling the 90 % line refined."""
    flights = fixed_flights(p)
    done = _counter(progress, len(flights) + max_probes(p["bisections"]))
    reuse = offset(fault_case_flight(p["faults"]), len(flights) - len(p["faults"]))
    be = make_backend(backend, workers, address)
    try:
        return campaign(p["bisections"], be, flights,
                        ceiling=None if quick else oracle_ceiling(p["bisections"]),
                        validate=None if quick else early_validation(), done=done,
                        budget_s=budget_s, reuse=None if quick else reuse,
                        cache_dir=cache_dir,
                        refine=None if quick else refine_to_line(p["bisections"]))
    finally:
        be.close()


def _counter(progress: Progress | None, total: int) -> Callable[[], None]:
    """A callback for each finished job that reports the fraction done (at most 0.99)."""
    count = [0]

    def done() -> None:
        count[0] += 1
        if progress is not None:
            progress("flights", min(count[0] / total, 0.99))
    return done


def save_raw(cres: CampaignResult, path: Path) -> None:
    with path.open("wb") as f:
        pickle.dump(cres, f)


def load_raw(path: Path) -> CampaignResult:
    with path.open("rb") as f:
        return pickle.load(f)


def summary(p: dict[str, Any], cres: CampaignResult, got: Flown, quick: bool, workers: int,
            backend: str) -> Part:
    """What the section flew, where and how long it took; every fixed flight's metrics."""
    runs = {"flights": len(fixed_flights(p)),
            "margin_runs": sum(len(b.probes) for b in cres.bisections),
            "validation_runs": len(cres.validation), "jobs": cres.jobs_run}
    slim = tables.slim
    numbers = {
        "wall_s": cres.wall_s, "flights_wall_s": cres.wall_s, "workers": workers,
        "backend": backend, "runs": runs,
        "runs_detail": {
            "nominal": {c: slim(m) for c, m in got.nominal.items()},
            "stability": {n: slim(m) for n, m in got.stability.items()},
            "passive": {c: slim(m) for c, m in got.passive.items()},
            "xu_sweep": {str(v): {c: slim(m) for c, m in r.items()}
                         for v, r in got.sweep.items()},
            "hinf_slow": {n: slim(m) for n, m in got.slow.items()},
            "fault_cases": {str(k): {c: slim(m) for c, m in v.items()}
                            for k, v in got.faults.items()},
        }}
    numbers["jobs_cached"] = cres.jobs_cached
    return Part(numbers, tables.summary_md(runs, backend, workers, cres.wall_s, quick,
                                           cres.jobs_cached), [])


def write_section(out_dir: Path, quick: bool, parts: list[Part]) -> Section:
    """The parts in order, as one Section; their numbers also into out_dir/flights.json."""
    numbers: dict[str, Any] = {"quick": quick}
    md: list[str] = []
    files: list[str] = []
    for part in parts:
        numbers.update(part.numbers)
        md += part.md
        files += part.files
    (out_dir / "flights.json").write_text(json.dumps(numbers, indent=2, default=_json) + "\n")
    files.append("flights.json")
    return Section(TITLE, "\n".join(md), numbers, files)


def _json(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)
