"""What both estimation experiments use: the process pool, the CSV writer, the number format,
and matplotlib (Agg)."""

from __future__ import annotations

import csv
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from gcs_tools.report import Progress

SEED = 20080


def plt():
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as pyplot

    return pyplot


def map_jobs(fn, jobs: list, workers: int, progress: Progress | None, what: str,
             done0: float, span: float) -> list:
    """fn over jobs, in a process pool when workers > 1; results in job order."""
    out: list = [None] * len(jobs)
    if workers <= 1 or len(jobs) <= 1:
        for i, j in enumerate(jobs):
            out[i] = fn(j)
            if progress:
                progress(what, done0 + span * (i + 1) / len(jobs))
        return out
    with ProcessPoolExecutor(max_workers=workers) as ex:
        futs = {ex.submit(fn, j): i for i, j in enumerate(jobs)}
        from concurrent.futures import as_completed

        for n_done, fut in enumerate(as_completed(futs), 1):
            out[futs[fut]] = fut.result()
            if progress:
                progress(what, done0 + span * n_done / len(jobs))
    return out


def write_csv(path: Path, header: list[str], rows) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            w.writerow([f"{v:.9g}" if isinstance(v, float) else v for v in r])


def fmt(v: float | None, digits: int = 3) -> str:
    if v is None:
        return "-"
    if not np.isfinite(v):
        return "diverged"
    if v == 0 or 1e-3 <= abs(v) < 1e4:
        return f"{v:.{digits}g}" if abs(v) < 1 else f"{v:.{digits + 1}g}"
    return f"{v:.{digits}e}"

