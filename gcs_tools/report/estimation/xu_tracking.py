"""Xu tracking on the cruise model (Tables 6-12, figures 37-48): :class:`JointEKF` and
:class:`JointUKF` estimating Xu alone, and a third filter that goes past the dissertation: the
same joint EKF with a windowed-NIS change detector that inflates the Xu covariance
(:meth:`JointEKF.inflate_theta`) when the innovations stop looking white. :func:`experiment`
runs it and writes its CSV files and figures."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gcs_tools.report import Progress
from gcs_tools.report.estimation.common import SEED, map_jobs, plt, write_csv

XU_TRUE = -0.122
XU_DT = 0.02  # s: 50 Hz measurements (the project's control rate); filter RK4, 1 step
XU_T_STEP = 5.0  # s: when the truth changes
# Measurement noise: the dissertation's R for [u v w p q r] (ft/s, rad/s); attitude [phi theta]
# (which our joint filter also measures) at the project's navigation noise, 0.002 rad.
XU_R = np.array([100.0, 100.0, 100.0, 3e-2, 3e-2, 3e-2, 0.002**2, 0.002**2])
XU_Q_THETA = 1e-3  # Xu random-walk spectral density, both dissertation filters
XU_P0 = 0.1**2  # initial Xu variance
# The adaptive EKF's change detector: the NIS summed over a sliding window of XU_WIN updates is
# chi-square with 8 * XU_WIN degrees of freedom when the filter is consistent; above its
# 1 - XU_ALPHA quantile the Xu variance is raised to at least XU_INFLATE_TO.
XU_WIN = 25
XU_ALPHA = 1e-4
XU_INFLATE_TO = 1.0**2

XU_CASES: tuple[tuple[str, float, float, str, dict[str, float] | None], ...] = (
    # key, initial estimate, value after the step, the dissertation's table/figure, its numbers
    ("init_-0.061", -0.061, XU_TRUE, "Table 6, Fig. 37",
     dict(ekf_rmse=0.0218895218742776, ekf_rmae=0.104069651011363,
          ukf_rmse=0.0259090409155798, ukf_rmae=0.13613440975281)),
    ("init_-0.183", -0.183, XU_TRUE, "Table 7, Fig. 38",
     dict(ekf_rmse=0.0210274279728388, ekf_rmae=0.101713516955333,
          ukf_rmse=0.0310201803077989, ukf_rmae=0.165126063672822)),
    ("step_0", XU_TRUE, 0.0, "Table 8, Fig. 39",
     dict(ekf_rmse=0.0236099865712331, ekf_rmae=0.09085880805346,
          ukf_rmse=0.0201290648298945, ukf_rmae=0.110209529260923)),
    ("step_-0.244", XU_TRUE, -0.244, "Table 9, Fig. 40",
     dict(ekf_rmse=0.0256160351945344, ekf_rmae=0.11648595078295,
          ukf_rmse=0.0246661803845061, ukf_rmae=0.130525724707613)),
    ("step_1", XU_TRUE, 1.0, "Table 10, Fig. 41",
     dict(ekf_rmse=0.606521236581858, ekf_rmae=0.631802091542201,
          ukf_rmse=0.435385429859299, ukf_rmae=0.47536013578397)),
    ("step_2", XU_TRUE, 2.0, "Table 11, Fig. 42",
     dict(ekf_rmse=1.00251427497877, ekf_rmae=0.755009947529238,
          ukf_rmse=0.679443476319661, ukf_rmae=0.514003734843681)),
    ("step_3", XU_TRUE, 3.0, "Table 12, Fig. 43",
     dict(ekf_rmse=1.34219238805557, ekf_rmae=0.82496449532556,
          ukf_rmse=0.884991339642728, ukf_rmae=0.541659062185965)),
    ("step_-3", XU_TRUE, -3.0, "Fig. 44-45 (no table)", None),
)
XU_FILTERS = ("ekf", "ukf", "aekf")
XU_FILTER_LABEL = {"ekf": "hybrid EKF", "ukf": "hybrid UKF",
                   "aekf": "EKF + NIS detector (ours)"}
XU_NOISE_FACTORS = (1e-10, 1e-2, 1.0)
XU_NOISE_CASE = "step_1"


def _xu_rig():
    """The test rig: the true cruise model, an LQR on the true state (the cruise model is
    open-loop unstable: a pole at +0.34) following a u reference, and its trim direction."""
    import scipy.linalg as sl

    from autopilot.lib import model

    p = model.load("cruise")
    A, B = model.system_matrices(p)
    Qc = np.diag([10.0, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 10, 10])
    X = sl.solve_continuous_are(A, B, Qc, np.eye(4))
    K = B.T @ X
    xs, us = model.trim(p, u_fps=1.0)
    return p, K, xs, us


def _xu_zoh(p, xu: float):
    """Exact zero-order-hold discretisation of the cruise model with Xu = xu."""
    import scipy.linalg as sl

    from autopilot.lib import model

    A, B = model.system_matrices(p.replace(Xu=xu))
    nx, nu = B.shape
    Mx = np.zeros((nx + nu, nx + nu))
    Mx[:nx, :nx], Mx[:nx, nx:] = A, B
    E = sl.expm(Mx * XU_DT)
    return E[:nx, :nx], E[:nx, nx:]


def _xu_excitation(t: float) -> tuple[float, np.ndarray]:
    """The u reference (ft/s) the rig follows and a small dither on the four inputs."""
    fade = 0.5 * (1.0 - math.cos(math.pi * min(t, 2.0) / 2.0))  # eased in over 2 s
    u_ref = 8.0 * fade * (math.sin(2 * math.pi * 0.12 * t)
                          + 0.5 * math.sin(2 * math.pi * 0.31 * t + 0.5))
    dither = 0.3 * np.array([
        0.05 * math.sin(2 * math.pi * 0.4 * t + 1.0),
        0.1 * math.sin(2 * math.pi * 0.2 * t) + 0.05 * math.sin(2 * math.pi * 0.9 * t),
        0.03 * math.sin(2 * math.pi * 0.5 * t),
        0.03 * math.sin(2 * math.pi * 0.3 * t),
    ])
    return u_ref, dither


def _xu_job(args) -> dict[str, Any]:
    """One Xu-tracking run: truth by exact ZOH, one filter; RMSE/MAE and the Xu trace."""
    from scipy.stats import chi2

    from autopilot.estimation import MEAS_INDEX, JointEKF, JointUKF

    case_key, filt, seed, T, noise_factor = args
    _, x0_est, xu_after, _, _ = next(c for c in XU_CASES if c[0] == case_key)
    p, K, xs, us = _xu_rig()
    Ds = {XU_TRUE: _xu_zoh(p, XU_TRUE), xu_after: _xu_zoh(p, xu_after)}
    R = XU_R * noise_factor
    rng = np.random.default_rng([SEED, 1000 + seed])  # the same draws scaled for every R factor
    cls = JointUKF if filt == "ukf" else JointEKF
    flt = cls(params=p, theta_names=("Xu",), theta0=[x0_est], R=R,
              q_theta={"Xu": XU_Q_THETA}, P0_theta={"Xu": XU_P0}, steps=1)
    thresh = float(chi2.ppf(1.0 - XU_ALPHA, 8 * XU_WIN))
    window: list[float] = []
    n = int(round(T / XU_DT))
    x = np.zeros(13)
    t_s = np.arange(1, n + 1) * XU_DT
    est = np.empty(n)
    truth = np.where(t_s < XU_T_STEP, XU_TRUE, xu_after)
    alarms: list[float] = []
    ok = True
    u_max = 0.0
    t0 = time.perf_counter()
    for k in range(n):
        t = k * XU_DT
        Ad, Bd = Ds[XU_TRUE if t < XU_T_STEP else xu_after]
        u_ref, dither = _xu_excitation(t)
        u_in = us * u_ref - K @ (x - xs * u_ref) + dither
        u_max = max(u_max, float(np.max(np.abs(u_in))))
        x = Ad @ x + Bd @ u_in
        y = x[MEAS_INDEX] + np.sqrt(R) * rng.standard_normal(8)
        try:
            flt.step(u_in, XU_DT, y)
        except (np.linalg.LinAlgError, ValueError):
            ok = False
            est[k:] = np.nan
            break
        est[k] = flt.theta[0]
        if filt == "aekf":
            window.append(flt.nis)
            if len(window) > XU_WIN:
                window.pop(0)
            if len(window) == XU_WIN and sum(window) > thresh:
                i = flt.idx["Xu"]
                pxx = float(flt.P[i, i])
                if pxx < XU_INFLATE_TO:
                    flt.inflate_theta("Xu", XU_INFLATE_TO / pxx)
                alarms.append(t + XU_DT)
                window.clear()  # hold off for a window: the next test uses fresh innovations
    err = est - truth
    ok = ok and bool(np.all(np.isfinite(err)))
    return dict(case=case_key, filt=filt, seed=seed, noise=noise_factor, t=t_s, est=est,
                truth=truth, rmse=float(np.sqrt(np.mean(err**2))) if ok else float("nan"),
                mae=float(np.mean(np.abs(err))) if ok else float("nan"),
                final=float(est[-1]), alarms=alarms, wall_s=time.perf_counter() - t0, ok=ok,
                u_max=u_max)


# -- the experiment ------------------------------------------------------------------------------

@dataclass
class Result:
    """The experiment's numbers (report.json's xu) and the files it wrote."""

    numbers: dict[str, Any]
    files: list[str] = field(default_factory=list)  # written, relative to out_dir
    wall_s: float = 0.0  # the runs


def make_jobs(T_xu: float, seeds: tuple[int, ...]) -> list[tuple]:
    """Every (case, filter, seed) at the nominal noise, and the noise-sensitivity runs
    (_xu_job's arguments), the UKF's first."""
    xjobs = [(ck[0], fl, s, T_xu, 1.0) for ck in XU_CASES for fl in XU_FILTERS for s in seeds]
    xjobs += [(XU_NOISE_CASE, fl, s, T_xu, nf) for nf in XU_NOISE_FACTORS if nf != 1.0
              for fl in ("ekf", "ukf") for s in seeds]
    xjobs.sort(key=lambda j: 0 if j[1] == "ukf" else 1)  # the UKF runs cost ~8x the EKF's
    return xjobs


def stat(rs: list[dict[str, Any]]) -> dict[str, Any]:
    """The runs of one (case, filter, noise factor), over the seeds."""
    rm = np.array([r["rmse"] for r in rs])
    ma = np.array([r["mae"] for r in rs])
    return dict(rmse=float(np.mean(rm)), mae=float(np.mean(ma)),
                rmse_runs=[float(v) for v in rm],
                final=float(np.mean([r["final"] for r in rs])),
                diverged=int(sum(not r["ok"] for r in rs)),
                alarms=[r["alarms"] for r in rs], u_max=max(r["u_max"] for r in rs),
                wall_s=float(np.mean([r["wall_s"] for r in rs])))


def fig_tracking(path: Path, by: dict) -> None:
    """Seed 0 of every case: the truth and the three filters' estimates."""
    pyplot = plt()
    fig, axs = pyplot.subplots(4, 2, figsize=(11, 12), sharex=True)
    for ax, ck in zip(axs.ravel(), XU_CASES, strict=True):
        r0 = {fl: by[(ck[0], fl, 1.0)][0] for fl in XU_FILTERS}
        ax.plot(r0["ekf"]["t"], r0["ekf"]["truth"], "k", lw=2, label="truth")
        for fl, ls in zip(XU_FILTERS, ("-", "--", ":"), strict=True):
            ax.plot(r0[fl]["t"], r0[fl]["est"], ls, label=XU_FILTER_LABEL[fl])
        ax.set_title(f"{ck[0]} ({ck[3]})", fontsize=9)
        ax.grid(True, alpha=0.3)
        lo, hi = min(XU_TRUE, ck[1], ck[2]), max(XU_TRUE, ck[1], ck[2])
        pad = max(0.1, 0.5 * (hi - lo))
        ax.set_ylim(lo - pad, hi + pad)
    axs[0, 0].legend(fontsize=8)
    for ax in axs[-1]:
        ax.set_xlabel("t (s)")
    fig.suptitle("Xu tracking on the cruise model (seed 0)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    pyplot.close(fig)


def fig_noise(path: Path, by: dict) -> None:
    """Seed 0 of the noise case at each R factor: the truth, the EKF's and the UKF's estimate."""
    pyplot = plt()
    fig, axs = pyplot.subplots(1, 3, figsize=(13, 4), sharey=True)
    for ax, nf in zip(axs, XU_NOISE_FACTORS, strict=True):
        r0 = {fl: by[(XU_NOISE_CASE, fl, nf)][0] for fl in ("ekf", "ukf")}
        ax.plot(r0["ekf"]["t"], r0["ekf"]["truth"], "k", lw=2, label="truth")
        for fl, ls in (("ekf", "-"), ("ukf", "--")):
            ax.plot(r0[fl]["t"], r0[fl]["est"], ls, label=XU_FILTER_LABEL[fl])
        ax.set_title(f"R x {nf:g} (cf. Fig. {46 + XU_NOISE_FACTORS.index(nf)})", fontsize=9)
        ax.set_xlabel("t (s)")
        ax.grid(True, alpha=0.3)
    axs[0].set_ylim(-1.0, 2.0)
    axs[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    pyplot.close(fig)


def experiment(out_dir: Path, quick: bool, workers: int, progress: Progress | None) -> Result:
    """Run every case, filter and seed; write the tables, the seed-0 traces and the figures."""
    T_xu = 20.0 if quick else 30.0
    seeds = (0,) if quick else (0, 1, 2, 3, 4)
    xjobs = make_jobs(T_xu, seeds)
    t_xu = time.monotonic()
    xres = map_jobs(_xu_job, xjobs, workers, progress, "Xu tracking", 0.5, 0.5)
    xu_wall = time.monotonic() - t_xu
    by: dict[tuple[str, str, float], list[dict[str, Any]]] = {}
    for r in xres:
        by.setdefault((r["case"], r["filt"], r["noise"]), []).append(r)

    xu_table = {ck[0]: {fl: stat(by[(ck[0], fl, 1.0)]) for fl in XU_FILTERS} for ck in XU_CASES}
    xu_noise = {f"{nf:g}": {fl: stat(by[(XU_NOISE_CASE, fl, nf)]) for fl in ("ekf", "ukf")}
                for nf in XU_NOISE_FACTORS}
    write_csv(out_dir / "xu_table.csv",
              ["case", "filter", "rmse", "mae", "final", "diverged_runs", "diss_rmse",
               "diss_rmae"],
              ((ck[0], fl, xu_table[ck[0]][fl]["rmse"], xu_table[ck[0]][fl]["mae"],
                xu_table[ck[0]][fl]["final"], xu_table[ck[0]][fl]["diverged"],
                (ck[4] or {}).get(f"{fl}_rmse", ""), (ck[4] or {}).get(f"{fl}_rmae", ""))
               for ck in XU_CASES for fl in XU_FILTERS))
    write_csv(out_dir / "xu_noise.csv", ["factor", "filter", "rmse", "mae", "final"],
              ((k, fl, v[fl]["rmse"], v[fl]["mae"], v[fl]["final"])
               for k, v in xu_noise.items() for fl in ("ekf", "ukf")))
    files = ["xu_table.csv", "xu_noise.csv"]
    # traces of seed 0
    tr_rows = []
    for ck in XU_CASES:
        r0 = {fl: by[(ck[0], fl, 1.0)][0] for fl in XU_FILTERS}
        for i in range(len(r0["ekf"]["t"])):
            tr_rows.append((ck[0], float(r0["ekf"]["t"][i]), float(r0["ekf"]["truth"][i]),
                            *[float(r0[fl]["est"][i]) for fl in XU_FILTERS]))
    write_csv(out_dir / "xu_traces.csv", ["case", "t_s", "truth", *XU_FILTERS], tr_rows)
    files.append("xu_traces.csv")
    fig_tracking(out_dir / "xu_tracking.png", by)
    files.append("xu_tracking.png")
    fig_noise(out_dir / "xu_noise.png", by)
    files.append("xu_noise.png")
    numbers = dict(duration_s=T_xu, dt_s=XU_DT, seeds=len(seeds), q_theta=XU_Q_THETA,
                   R=XU_R.tolist(), detector=dict(window=XU_WIN, alpha=XU_ALPHA,
                                                  inflate_to=XU_INFLATE_TO),
                   table=xu_table, noise=xu_noise)
    return Result(numbers, files, xu_wall)
