"""``heli-gcs report``: the dissertation's experiments regenerated, beside its numbers.

Each part of the report is a package or module (``estimation``, ``flights``, ``detection``,
``wind_sweep``)
whose ``run(out_dir, quick, workers, progress) -> Section`` writes its section; this package
assembles them into ``out_dir/report.md`` (Markdown with PNG figures) and
``out_dir/report.json`` (every number).
``--quick`` runs reduced versions fast enough for CI.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

Progress = Callable[[str, float], None]  # (what, fraction done in [0, 1])


@dataclass
class Section:
    title: str
    markdown: str  # the section's body (tables, figure links relative to out_dir)
    numbers: dict[str, Any] = field(default_factory=dict)  # written to report.json
    files: list[str] = field(default_factory=list)  # files written, relative to out_dir


PARTS = ("gcs_tools.report.estimation", "gcs_tools.report.flights", "gcs_tools.report.detection",
         "gcs_tools.report.wind_sweep")


class CacheMismatch(ValueError):
    """A --cache directory that belongs to other code than the checkout's."""


CACHE_FILE = "report-cache.json"  # in a cache directory: whose results they are, and the runs


def _open_cache(cache_dir: Path, source: dict[str, Any], quick: bool) -> dict[str, Any]:
    """The cache's record ({commit, quick, runs: [{started, duration_s}]}), made if new; a
    cache of another commit, or of a checkout with uncommitted changes, is refused (its
    results would not all be the same code's), before anything is flown or written."""
    if not source.get("commit") or source.get("dirty") is not False:
        raise CacheMismatch("--cache needs a git checkout without uncommitted changes: a "
                            "resumed report's results must all come from one commit")
    path = cache_dir / CACHE_FILE
    if path.is_file():
        rec = json.loads(path.read_text())
        if rec.get("commit") != source["commit"] or rec.get("quick") != quick:
            raise CacheMismatch(
                f"--cache {cache_dir}: its results are commit {rec.get('commit')}'s"
                f"{' (--quick)' if rec.get('quick') else ''}, this is {source['commit']}"
                f"{' (--quick)' if quick else ''}: use an empty directory")
        return rec
    return {"commit": source["commit"], "quick": quick, "runs": []}


def _save_cache(cache_dir: Path, rec: dict[str, Any]) -> None:
    from autopilot.lib.atomic import atomic_write

    atomic_write(cache_dir / CACHE_FILE, (json.dumps(rec, indent=1) + "\n").encode())


def build(out_dir: Path, quick: bool = False, workers: int = 2,
          progress: Progress | None = None, parts: tuple[str, ...] = PARTS,
          cache_dir: Path | None = None, **options: Any) -> Path:
    """Run every part, write report.md and report.json into out_dir; return report.md.

    options (backend, address, budget_s) go to the parts whose run() takes them; budget_s
    is the whole report's from its start (a part is given what is left of it). cache_dir:
    the margin searches' and the wind sweep's runs are kept there, one file each, and taken
    from there when the report is built again with it (a stopped report resumed: the other
    parts fly again); it belongs to one commit (:func:`_open_cache`), and the report's
    duration is then the sum of every run's on it."""
    import importlib
    import inspect

    from gcs_tools.bench import git_commit, machine

    t0 = time.monotonic()
    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    source = git_commit()  # the code that flew every number, taken before the first flight
    cache: dict[str, Any] | None = None
    if cache_dir is not None:
        cache_dir = Path(cache_dir)
        cache = _open_cache(cache_dir, source, quick)
        cache_dir.mkdir(parents=True, exist_ok=True)
        cache["runs"].append({"started": started, "duration_s": 0.0})
        _save_cache(cache_dir, cache)
        options["cache_dir"] = cache_dir
        shown = progress
        saved = [time.monotonic()]

        def progress(what: str, frac: float) -> None:  # (the run's time so far, every 30 s)
            if shown is not None:
                shown(what, frac)
            now = time.monotonic()
            if now - saved[0] >= 30.0:
                saved[0] = now
                cache["runs"][-1]["duration_s"] = round(now - t0, 1)
                _save_cache(cache_dir, cache)

    out_dir.mkdir(parents=True, exist_ok=True)
    sections: list[Section] = []
    budget_s = options.pop("budget_s", None)  # the whole report's, from its start
    for name in parts:
        mod = importlib.import_module(name)
        takes = inspect.signature(mod.run).parameters
        kw = {k: v for k, v in options.items() if k in takes}
        if budget_s is not None and "budget_s" in takes:  # what is left of it for this part
            kw["budget_s"] = max(0.0, budget_s - (time.monotonic() - t0))
        sections.append(mod.run(out_dir, quick=quick, workers=workers, progress=progress, **kw))
    duration_s = time.monotonic() - t0
    runs_s = [duration_s]
    if cache is not None and cache_dir is not None:
        cache["runs"][-1]["duration_s"] = round(duration_s, 1)
        _save_cache(cache_dir, cache)
        runs_s = [float(r["duration_s"]) for r in cache["runs"]]
        duration_s = sum(runs_s)
    host = machine()
    backend = options.get("backend", "local")
    commit = (source["commit"] or "unknown (not a git checkout)") + \
        (" with uncommitted changes" if source["dirty"] else "")
    if cache is not None and len(cache["runs"]) > 1:
        started = cache["runs"][0]["started"]
    provenance = {"commit": source["commit"], "dirty": source["dirty"], "started": started,
                  "duration_s": round(duration_s, 1), "runs_s": [round(r, 1) for r in runs_s],
                  "workers": workers, "backend": backend, "machine": host}
    resumed = "" if len(runs_s) == 1 else (
        f" over {len(runs_s)} runs resumed from one cache ("
        + " + ".join(f"{r:.0f}" for r in runs_s) + " s)")
    md = ["# Castillo (2008) reproduced", "",
          f"Generated by `heli-gcs report{' --quick' if quick else ''}` from commit {commit}, "
          f"started {started}, in {duration_s:.0f} s{resumed} on {workers} worker(s) "
          f"({backend} backend; {host['cpus']} CPUs, {host['cpu']}). Each table gives this "
          "project's number beside the dissertation's, with the dissertation's table or figure "
          "number.",
          ""]
    for s in sections:
        md += [f"## {s.title}", "", s.markdown.strip(), ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(md))
    (out_dir / "report.json").write_text(json.dumps(
        {"quick": quick, "provenance": provenance,
         "sections": {s.title: s.numbers for s in sections}}, indent=2,
        default=float) + "\n")
    return path
