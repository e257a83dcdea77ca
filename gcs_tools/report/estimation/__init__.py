"""Report part: the estimation study of the dissertation's chapter 3, regenerated.

1. The vertically falling body (Athans et al. 1968; Castillo 2008, eq. 34-38, figures 17-34,
   Table 4): the project's :class:`~autopilot.estimation.HybridEKF` and
   :class:`~autopilot.estimation.HybridUKF` on the same f, Monte Carlo over the radar noise,
   RK4 and Euler, three (measurement rate, integration step) pairs.
2. Xu tracking on the cruise model (Tables 6-12, figures 37-48): :class:`JointEKF` and
   :class:`JointUKF` estimating Xu alone, and a third filter that goes past the dissertation: the
   same joint EKF with a change detector on its u innovations that inflates the Xu covariance
   (:meth:`JointEKF.inflate_theta`) when the innovations stop looking white.

``run(out_dir, quick, workers, progress) -> Section``; figures (PNG) and CSV files are written
into ``out_dir``.

The modules: ``falling_body`` and ``xu_tracking`` (each experiment: its model and settings, its
job, and ``experiment()``, which runs the jobs and writes the experiment's CSV files and
figures), ``text`` (the Markdown), ``common`` (the process pool, CSV, number format).
"""

from __future__ import annotations

import time
from pathlib import Path

from gcs_tools.report import Progress, Section
from gcs_tools.report.estimation import falling_body, text, xu_tracking
from gcs_tools.report.estimation.common import SEED
from gcs_tools.report.estimation.falling_body import (
    FB_CASES,
    FB_DISS_TABLE4,
    FB_FILTERS,
    FB_GAMMA,
    FB_H,
    FB_M,
    FB_METHODS,
    FB_P0,
    FB_R,
    FB_T,
    FB_TRUTH_STEP,
    FB_X0_EST,
    FB_X0_TRUE,
    FBCase,
    fb_F,
    fb_f,
    fb_h,
    fb_Hjac,
    fb_truth,
    fb_truth_check,
)
from gcs_tools.report.estimation.xu_tracking import (
    XU_ALPHA,
    XU_BOUND,
    XU_CASES,
    XU_DT,
    XU_FILTER_LABEL,
    XU_FILTERS,
    XU_INFLATE_TO,
    XU_MEASURED,
    XU_NOISE_CASE,
    XU_NOISE_FACTORS,
    XU_P0,
    XU_Q_SWEEP,
    XU_Q_THETA,
    XU_Q_X,
    XU_R,
    XU_T,
    XU_T_STEP,
    XU_TRUE,
    XU_U_AMP,
    XU_WIN,
    xu_truth,
)

TITLE = "Estimation study (chapter 3)"


def run(out_dir: Path, quick: bool, workers: int, progress: Progress | None) -> Section:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    fb = falling_body.experiment(out_dir, quick, workers, progress)
    xu = xu_tracking.experiment(out_dir, quick, workers, progress)
    wall = time.monotonic() - t_start
    numbers = {"quick": quick, "falling_body": fb.numbers, "xu": xu.numbers,
               "wall_s": dict(total=wall, falling_body=fb.wall_s, xu=xu.wall_s,
                              truth=fb.truth_s)}
    if progress:
        progress("estimation done", 1.0)
    md = text.markdown(quick, workers, numbers, fb.rows, fb.fig_links, wall, fb.wall_s,
                       xu.wall_s)
    return Section(title=TITLE, markdown=md, numbers=numbers, files=fb.files + xu.files)


__all__ = ["run", "TITLE", "SEED", "FBCase", "FB_CASES", "FB_DISS_TABLE4", "FB_FILTERS",
           "FB_GAMMA", "FB_H", "FB_M", "FB_METHODS", "FB_P0", "FB_R", "FB_T", "FB_TRUTH_STEP",
           "FB_X0_EST", "FB_X0_TRUE", "fb_f", "fb_F", "fb_h", "fb_Hjac", "fb_truth",
           "fb_truth_check", "XU_ALPHA", "XU_CASES", "XU_DT", "XU_FILTER_LABEL", "XU_FILTERS",
           "XU_INFLATE_TO", "XU_NOISE_CASE", "XU_NOISE_FACTORS", "XU_P0", "XU_Q_THETA", "XU_R",
           "XU_T_STEP", "XU_TRUE", "XU_WIN", "XU_BOUND", "XU_MEASURED", "XU_Q_SWEEP", "XU_Q_X",
           "XU_T", "XU_U_AMP", "xu_truth"]
