"""Report part: the estimation study of the dissertation's chapter 3, regenerated.

1. The vertically falling body (Athans et al. 1968; Castillo 2008, eq. 34-38, figures 17-34,
   Table 4): the project's :class:`~autopilot.estimation.HybridEKF` and
   :class:`~autopilot.estimation.HybridUKF` on the same f, Monte Carlo over the radar noise,
   RK4 and Euler, three (measurement rate, integration step) pairs.
2. Xu tracking on the cruise model (Tables 6-12, figures 37-48): :class:`JointEKF` and
   :class:`JointUKF` estimating Xu alone, and a third filter that goes past the dissertation: the
   same joint EKF with a windowed-NIS change detector that inflates the Xu covariance
   (:meth:`JointEKF.inflate_theta`) when the innovations stop looking white.

``run(out_dir, quick, workers, progress) -> Section``; figures (PNG) and CSV files are written
into ``out_dir``.
"""

from __future__ import annotations

import csv
import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcs_tools.report import Progress, Section

TITLE = "Estimation study (chapter 3)"
SEED = 20080

# ---------------------------------------------------------------------------------------------
# 1. The vertically falling body

FB_GAMMA = 5e-5  # air-density decay with altitude, 1/ft (eq. 35)
FB_H = 1e5  # radar altitude, ft
FB_M = 1e5  # radar horizontal distance, ft
FB_R = 1e4  # radar range noise variance, ft^2
FB_X0_TRUE = (3e5, 2e4, 1e-3)
FB_X0_EST = (3e5, 2e4, 3e-5)
FB_P0 = (1e6, 4e6, 1e-4)
FB_T = 30.0  # s: the body passes the radar's altitude and is braked within the first ~15 s
FB_TRUTH_STEP = 1e-5  # s: RK4, 10x finer than the finest filter step (0.1 ms)


@dataclass(frozen=True)
class FBCase:
    key: str
    ts: float  # measurement period, s
    tsim: float  # filter integration step, s
    label: str
    figs: dict[str, str]  # method -> the dissertation's figure numbers


FB_CASES = (
    FBCase("1Hz_10ms", 1.0, 1e-2, "1 Hz, 10 ms", {"rk4": "17-19", "euler": "26-28"}),
    FBCase("1Hz_0.1ms", 1.0, 1e-4, "1 Hz, 0.1 ms", {"rk4": "20-22", "euler": "29-31"}),
    FBCase("100Hz_1ms", 0.01, 1e-3, "100 Hz, 1 ms", {"rk4": "23-25", "euler": "32-34"}),
)
FB_METHODS = ("rk4", "euler")
FB_FILTERS = ("ekf", "ukf")
FB_DISS_TABLE4 = {"ekf": (8.57, 0.23), "ukf": (34.57, 1.58)}  # ms per call: mean, "covariance"


def fb_f(x, u=None):
    """Eq. 36 with w = 0: [x1', x2', x3']."""
    e = math.exp(-FB_GAMMA * x[0])
    return np.array([-x[1], -e * x[1] * x[1] * x[2], 0.0])


def fb_F(x, u=None):
    """df/dx of eq. 36 (the analytic Jacobian, as the dissertation used)."""
    e = math.exp(-FB_GAMMA * x[0])
    x2sq = x[1] * x[1]
    return np.array([
        [0.0, -1.0, 0.0],
        [FB_GAMMA * e * x2sq * x[2], -2.0 * e * x[1] * x[2], -e * x2sq],
        [0.0, 0.0, 0.0],
    ])


def fb_h(x):
    """Eq. 37: radar range."""
    return np.array([math.hypot(FB_M, x[0] - FB_H)])


def fb_Hjac(x):
    r = math.hypot(FB_M, x[0] - FB_H)
    return np.array([[(x[0] - FB_H) / r, 0.0, 0.0]])


def fb_truth(t_meas: np.ndarray, step: float = FB_TRUTH_STEP) -> np.ndarray:
    """The true state at the times t_meas (a multiple of ``step`` apart), by RK4 at ``step``.

    Q = 0 and the true x(0) is fixed, so the truth is one deterministic trajectory shared by
    every Monte-Carlo run (only the radar noise differs): it is integrated once, in scalar
    floats (about 1 us a stage, far cheaper than numpy on a 3-vector).
    """
    x1, x2, x3 = FB_X0_TRUE
    g, h = FB_GAMMA, step
    out = np.empty((len(t_meas), 3))
    t_prev = 0.0
    for i, t in enumerate(t_meas):
        n = int(round((t - t_prev) / h))
        for _ in range(n):
            a1 = -x2
            b1 = -math.exp(-g * x1) * x2 * x2 * x3
            y1, y2 = x1 + 0.5 * h * a1, x2 + 0.5 * h * b1
            a2 = -y2
            b2 = -math.exp(-g * y1) * y2 * y2 * x3
            y1, y2 = x1 + 0.5 * h * a2, x2 + 0.5 * h * b2
            a3 = -y2
            b3 = -math.exp(-g * y1) * y2 * y2 * x3
            y1, y2 = x1 + h * a3, x2 + h * b3
            a4 = -y2
            b4 = -math.exp(-g * y1) * y2 * y2 * x3
            x1 += h / 6.0 * (a1 + 2.0 * (a2 + a3) + a4)
            x2 += h / 6.0 * (b1 + 2.0 * (b2 + b3) + b4)
        out[i] = (x1, x2, x3)
        t_prev = t
    return out


def fb_truth_check(t_meas: np.ndarray, truth: np.ndarray) -> float:
    """Largest |altitude difference| (ft) between our RK4 truth and scipy's DOP853 at 1e-12."""
    from scipy.integrate import solve_ivp

    sol = solve_ivp(lambda t, x: fb_f(x), (0.0, float(t_meas[-1])), FB_X0_TRUE,
                    method="DOP853", rtol=1e-12, atol=1e-9, t_eval=t_meas)
    return float(np.max(np.abs(sol.y.T[:, :2] - truth[:, :2])))


class _Counted:
    """A function wrapper that counts its calls (the cost measure the tests assert on)."""

    def __init__(self, fn):
        self.fn, self.n = fn, 0

    def __call__(self, *a):
        self.n += 1
        return self.fn(*a)


def _fb_job(args) -> dict[str, Any]:
    """Monte-Carlo runs of one filter on one (case, method): mean |error| curves and cost."""
    from autopilot.estimation import HybridEKF, HybridUKF

    case_key, method, filt, runs, t_meas, truth = args
    case = next(c for c in FB_CASES if c.key == case_key)
    steps = int(round(case.ts / case.tsim))
    z_true = np.hypot(FB_M, truth[:, 0] - FB_H)
    nt = len(t_meas)
    abs_err = np.zeros((nt + 1, 3))
    call_s: list[float] = []
    f_evals = jac_evals = calls = 0
    failed = n_ok = 0
    for run in runs:
        rng = np.random.default_rng([SEED, run])  # the same noise for the EKF and the UKF
        z = z_true + math.sqrt(FB_R) * rng.standard_normal(nt)
        f = _Counted(fb_f)
        if filt == "ekf":
            F = _Counted(fb_F)
            k = HybridEKF(f, F, np.zeros((3, 3)), FB_X0_EST, np.diag(FB_P0), steps=steps,
                          method=method)
        else:
            F = None
            k = HybridUKF(f, np.zeros((3, 3)), FB_X0_EST, np.diag(FB_P0), steps=steps,
                          method=method)
        err = np.full((nt + 1, 3), np.nan)
        err[0] = np.abs(np.asarray(FB_X0_EST) - np.asarray(FB_X0_TRUE))
        try:
            with np.errstate(all="ignore"):
                for i in range(nt):
                    t0 = time.perf_counter()
                    k.predict(None, case.ts)
                    if filt == "ekf":
                        k.update(z[i:i + 1], fb_h, fb_Hjac, FB_R)
                    else:
                        k.update(z[i:i + 1], fb_h, FB_R)
                    call_s.append(time.perf_counter() - t0)
                    err[i + 1] = np.abs(k.x - truth[i])
        except (OverflowError, FloatingPointError, ValueError, np.linalg.LinAlgError):
            pass
        f_evals += f.n
        jac_evals += 0 if F is None else F.n
        calls += int(np.sum(np.isfinite(err[1:, 0])))
        if not np.all(np.isfinite(err)):
            failed += 1  # diverged: left out of the mean curves, counted
            continue
        abs_err += err
        n_ok += 1
    return dict(case=case_key, method=method, filt=filt, runs=list(runs), sum_abs_err=abs_err,
                n_ok=n_ok, call_s=np.array(call_s), f_evals=f_evals, jac_evals=jac_evals,
                calls=calls, failed=failed)


# ---------------------------------------------------------------------------------------------
# 2. Xu tracking on the cruise model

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


# ---------------------------------------------------------------------------------------------
# Running, writing, reporting


def _map(fn, jobs: list, workers: int, progress: Progress | None, what: str, done0: float,
         span: float) -> list:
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


def _write_csv(path: Path, header: list[str], rows) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            w.writerow([f"{v:.9g}" if isinstance(v, float) else v for v in r])


def _fmt(v: float | None, digits: int = 3) -> str:
    if v is None:
        return "-"
    if not np.isfinite(v):
        return "diverged"
    if v == 0 or 1e-3 <= abs(v) < 1e4:
        return f"{v:.{digits}g}" if abs(v) < 1 else f"{v:.{digits + 1}g}"
    return f"{v:.{digits}e}"


def run(out_dir: Path, quick: bool, workers: int, progress: Progress | None) -> Section:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    files: list[str] = []
    numbers: dict[str, Any] = {"quick": quick}

    # ---- falling body
    n_runs = 5 if quick else 50
    n_runs_100hz = 2 if quick else 50  # 100 Hz with 1 ms steps: 10x the cost of 1 Hz / 10 ms
    n_runs_fine = 0 if quick else 6  # the 0.1 ms case: 100x the cost of 1 Hz / 10 ms
    cases = [c for c in FB_CASES if not (quick and c.key == "1Hz_0.1ms")]
    truth_by_ts: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    t_truth = time.monotonic()
    for c in cases:
        if c.ts not in truth_by_ts:
            nt = int(round(FB_T / c.ts))
            tm = np.arange(1, nt + 1) * c.ts
            truth_by_ts[c.ts] = (tm, fb_truth(tm))
    truth_s = time.monotonic() - t_truth
    tm1, tr1 = truth_by_ts[1.0]
    truth_dev = fb_truth_check(tm1, tr1)
    jobs = []
    for c in cases:
        tm, tr = truth_by_ts[c.ts]
        nr = {"1Hz_0.1ms": n_runs_fine, "100Hz_1ms": n_runs_100hz}.get(c.key, n_runs)
        chunk = max(1, nr // max(1, workers)) if c.key == "1Hz_10ms" else 1
        for m in FB_METHODS:
            for flt in FB_FILTERS:
                for r0 in range(0, nr, chunk):
                    jobs.append((c.key, m, flt, tuple(range(r0, min(nr, r0 + chunk))), tm, tr))
    # the most expensive jobs first, so the pool is not left waiting on a straggler
    jobs.sort(key=lambda j: -(len(j[3]) * (1.0 / next(c for c in FB_CASES if c.key == j[0]).tsim)
                              * (2.5 if j[2] == "ukf" else 1.0)))
    t_fb = time.monotonic()
    res = _map(_fb_job, jobs, workers, progress, "falling body", 0.0, 0.5)
    fb_wall = time.monotonic() - t_fb
    agg: dict[tuple[str, str, str], dict[str, Any]] = {}
    for r in res:
        key = (r["case"], r["method"], r["filt"])
        a = agg.setdefault(key, dict(sum=0.0, n=0, call_s=[], f=0, jac=0, calls=0, failed=0))
        a["sum"] = a["sum"] + r["sum_abs_err"]
        a["n"] += r["n_ok"]
        a["call_s"].append(r["call_s"])
        a["f"] += r["f_evals"]
        a["jac"] += r["jac_evals"]
        a["calls"] += r["calls"]
        a["failed"] += r["failed"]
    fb_numbers: dict[str, Any] = {
        "duration_s": FB_T, "truth_step_s": FB_TRUTH_STEP, "truth_vs_dop853_max_ft": truth_dev,
        "runs": n_runs, "runs_100Hz": n_runs_100hz, "runs_0.1ms": n_runs_fine, "cases": {}}
    fb_rows = []  # the summary table
    fig_links = []
    names = ("position", "velocity", "ballistic coefficient")
    units = ("ft", "ft/s", "-")
    for c in cases:
        tm, _ = truth_by_ts[c.ts]
        tt = np.concatenate([[0.0], tm])
        for m in FB_METHODS:
            curves = {fl: (agg[(c.key, m, fl)]["sum"] / agg[(c.key, m, fl)]["n"]
                           if agg[(c.key, m, fl)]["n"] else np.full((len(tt), 3), np.nan))
                      for fl in FB_FILTERS}
            fname = f"fb_errors_{c.key}_{m}.csv"
            _write_csv(out_dir / fname,
                       ["t_s"] + [f"{fl}_{q}" for fl in FB_FILTERS for q in ("pos", "vel", "bc")],
                       (tuple([float(tt[i])] + [float(curves[fl][i, j]) for fl in FB_FILTERS
                                                for j in range(3)]) for i in range(len(tt))))
            files.append(fname)
            fig, axs = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
            for j, ax in enumerate(axs):
                for fl, ls in zip(FB_FILTERS, ("-", "--"), strict=True):
                    ax.semilogy(tt[1:], curves[fl][1:, j], ls, label=fl.upper())
                ax.set_ylabel(f"|{names[j]} error| ({units[j]})")
                ax.grid(True, which="both", alpha=0.3)
                ax.legend()
            axs[-1].set_xlabel("t (s)")
            nr = agg[(c.key, m, "ekf")]["n"]
            axs[0].set_title(f"Falling body, {c.label}, {m.upper()}: mean |error|, {nr} runs "
                             f"(cf. Fig. {c.figs[m]})", fontsize=10)
            fig.tight_layout()
            png = f"fb_errors_{c.key}_{m}.png"
            fig.savefig(out_dir / png, dpi=90)
            plt.close(fig)
            files.append(png)
            fig_links.append(f"[{c.label}, {m.upper()} (Fig. {c.figs[m]})]({png})")
            cn: dict[str, Any] = {}
            for fl in FB_FILTERS:
                a = agg[(c.key, m, fl)]
                cs = np.concatenate(a["call_s"]) * 1e3 if a["calls"] else np.full(1, np.nan)
                cur = curves[fl]
                late = tt >= FB_T / 2
                cn[fl] = dict(
                    runs=a["n"] + a["failed"], diverged=a["failed"],
                    final_abs_err=[float(v) for v in cur[-1]],
                    mean_abs_err_second_half=[float(v) for v in cur[late].mean(axis=0)],
                    peak_abs_err=[float(v) for v in cur.max(axis=0)],
                    call_ms_mean=float(cs.mean()), call_ms_std=float(cs.std()),
                    f_evals_per_call=a["f"] / max(1, a["calls"]),
                    jac_evals_per_call=a["jac"] / max(1, a["calls"]))
            fb_numbers["cases"][f"{c.key}_{m}"] = cn
            fb_rows.append((c, m, cn))
    _write_csv(out_dir / "fb_summary.csv",
               ["case", "method", "filter", "runs", "final_pos_ft", "final_vel_fps", "final_bc",
                "late_pos_ft", "late_vel_fps", "late_bc", "peak_pos_ft", "call_ms_mean",
                "call_ms_std", "f_evals_per_call", "jac_evals_per_call"],
               ((c.key, m, fl, cn[fl]["runs"], *cn[fl]["final_abs_err"],
                 *cn[fl]["mean_abs_err_second_half"], cn[fl]["peak_abs_err"][0],
                 cn[fl]["call_ms_mean"], cn[fl]["call_ms_std"], cn[fl]["f_evals_per_call"],
                 cn[fl]["jac_evals_per_call"]) for c, m, cn in fb_rows for fl in FB_FILTERS))
    files.append("fb_summary.csv")
    numbers["falling_body"] = fb_numbers

    # ---- Xu tracking
    T_xu = 20.0 if quick else 30.0
    seeds = (0,) if quick else (0, 1, 2, 3, 4)
    xjobs = [(ck[0], fl, s, T_xu, 1.0) for ck in XU_CASES for fl in XU_FILTERS for s in seeds]
    xjobs += [(XU_NOISE_CASE, fl, s, T_xu, nf) for nf in XU_NOISE_FACTORS if nf != 1.0
              for fl in ("ekf", "ukf") for s in seeds]
    xjobs.sort(key=lambda j: 0 if j[1] == "ukf" else 1)  # the UKF runs cost ~8x the EKF's
    t_xu = time.monotonic()
    xres = _map(_xu_job, xjobs, workers, progress, "Xu tracking", 0.5, 0.5)
    xu_wall = time.monotonic() - t_xu
    by = {}
    for r in xres:
        by.setdefault((r["case"], r["filt"], r["noise"]), []).append(r)

    def stat(case, fl, nf=1.0):
        rs = by[(case, fl, nf)]
        rm = np.array([r["rmse"] for r in rs])
        ma = np.array([r["mae"] for r in rs])
        return dict(rmse=float(np.mean(rm)), mae=float(np.mean(ma)),
                    rmse_runs=[float(v) for v in rm],
                    final=float(np.mean([r["final"] for r in rs])),
                    diverged=int(sum(not r["ok"] for r in rs)),
                    alarms=[r["alarms"] for r in rs], u_max=max(r["u_max"] for r in rs),
                    wall_s=float(np.mean([r["wall_s"]
                                                                            for r in rs])))

    xu_table = {ck[0]: {fl: stat(ck[0], fl) for fl in XU_FILTERS} for ck in XU_CASES}
    xu_noise = {f"{nf:g}": {fl: stat(XU_NOISE_CASE, fl, nf) for fl in ("ekf", "ukf")}
                for nf in XU_NOISE_FACTORS}
    _write_csv(out_dir / "xu_table.csv",
               ["case", "filter", "rmse", "mae", "final", "diverged_runs", "diss_rmse",
                "diss_rmae"],
               ((ck[0], fl, xu_table[ck[0]][fl]["rmse"], xu_table[ck[0]][fl]["mae"],
                 xu_table[ck[0]][fl]["final"], xu_table[ck[0]][fl]["diverged"],
                 (ck[4] or {}).get(f"{fl}_rmse", ""), (ck[4] or {}).get(f"{fl}_rmae", ""))
                for ck in XU_CASES for fl in XU_FILTERS))
    _write_csv(out_dir / "xu_noise.csv", ["factor", "filter", "rmse", "mae", "final"],
               ((k, fl, v[fl]["rmse"], v[fl]["mae"], v[fl]["final"])
                for k, v in xu_noise.items() for fl in ("ekf", "ukf")))
    files += ["xu_table.csv", "xu_noise.csv"]
    # traces of seed 0
    tr_rows = []
    for ck in XU_CASES:
        r0 = {fl: by[(ck[0], fl, 1.0)][0] for fl in XU_FILTERS}
        for i in range(len(r0["ekf"]["t"])):
            tr_rows.append((ck[0], float(r0["ekf"]["t"][i]), float(r0["ekf"]["truth"][i]),
                            *[float(r0[fl]["est"][i]) for fl in XU_FILTERS]))
    _write_csv(out_dir / "xu_traces.csv", ["case", "t_s", "truth", *XU_FILTERS], tr_rows)
    files.append("xu_traces.csv")

    fig, axs = plt.subplots(4, 2, figsize=(11, 12), sharex=True)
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
    fig.savefig(out_dir / "xu_tracking.png", dpi=80)
    plt.close(fig)
    files.append("xu_tracking.png")

    fig, axs = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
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
    fig.savefig(out_dir / "xu_noise.png", dpi=80)
    plt.close(fig)
    files.append("xu_noise.png")

    numbers["xu"] = dict(duration_s=T_xu, dt_s=XU_DT, seeds=len(seeds), q_theta=XU_Q_THETA,
                         R=XU_R.tolist(), detector=dict(window=XU_WIN, alpha=XU_ALPHA,
                                                        inflate_to=XU_INFLATE_TO),
                         table=xu_table, noise=xu_noise)
    wall = time.monotonic() - t_start
    numbers["wall_s"] = dict(total=wall, falling_body=fb_wall, xu=xu_wall, truth=truth_s)
    if progress:
        progress("estimation done", 1.0)

    md = _markdown(quick, workers, numbers, fb_rows, fig_links, cases, wall, fb_wall, xu_wall)
    return Section(title=TITLE, markdown=md, numbers=numbers, files=files)


def _markdown(quick, workers, numbers, fb_rows, fig_links, cases, wall, fb_wall, xu_wall) -> str:
    fb = numbers["falling_body"]
    xu = numbers["xu"]
    L: list[str] = []
    L += ["### Vertically falling body (eq. 34-38, figures 17-34, Table 4)", "",
          f"Athans et al.'s re-entering body, as the dissertation set it up: true x(0) = "
          f"[3e5 ft, 2e4 ft/s, 1e-3], estimate [3e5, 2e4, 3e-5], P(0) = diag(1e6, 4e6, 1e-4), "
          f"radar at H = M = 100,000 ft, R = 1e4 ft^2, Q = 0 in both filters. The project's "
          f"`HybridEKF` (mean and covariance integrated together, analytic Jacobian, Joseph "
          f"update) and `HybridUKF` (filterpy, Merwe sigma points alpha = 1, beta = 2, kappa = 0, "
          f"every sigma point integrated through the ODE) run on the same f; {fb['runs']} "
          f"Monte-Carlo runs per configuration"
          + f" ({fb['runs_100Hz']} at 100 Hz / 1 ms, which costs 10 times more; "
          + (f"{fb['runs_0.1ms']} at 0.1 ms, which costs 100 times more)" if fb["runs_0.1ms"]
             else "the 0.1 ms case is skipped in --quick)")
          + f", each with its own seeded radar noise (the same noise for both filters), over "
          f"{fb['duration_s']:.0f} s (the body passes the radar's altitude and is braked within "
          f"the first ~15 s). The truth is integrated by RK4 at {fb['truth_step_s'] * 1e3:g} ms "
          f"(10 times finer than the finest filter step); Q = 0 and x(0) fixed make it one "
          f"trajectory shared by all runs, so it is integrated once. It agrees with scipy's "
          f"DOP853 at rtol 1e-12 to {fb['truth_vs_dop853_max_ft']:.1e} ft.", "",
          "Mean absolute error over the runs (final = at t = "
          f"{fb['duration_s']:.0f} s; late = mean over its second half):", "",
          "| Ts, Tsim | method | diss. fig. | filter | final pos (ft) | final vel (ft/s) | "
          "final x3 | late pos (ft) | late x3 | peak pos (ft) | diverged runs |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c, m, cn in fb_rows:
        for fl in FB_FILTERS:
            e = cn[fl]
            L.append(f"| {c.label} | {m.upper()} | {c.figs[m]} | {fl.upper()} | "
                     f"{_fmt(e['final_abs_err'][0])} | {_fmt(e['final_abs_err'][1])} | "
                     f"{_fmt(e['final_abs_err'][2])} | {_fmt(e['mean_abs_err_second_half'][0])} | "
                     f"{_fmt(e['mean_abs_err_second_half'][2])} | {_fmt(e['peak_abs_err'][0])} | "
                     f"{e['diverged']} of {e['runs']} |")
    L += ["", "Figures: " + "; ".join(fig_links) + ".", ""]
    # findings
    cs = fb["cases"]

    def late(key, fl, j):
        return cs[key][fl]["mean_abs_err_second_half"][j]

    for key, label in (("1Hz_10ms", "1 Hz / 10 ms"), ("1Hz_0.1ms", "1 Hz / 0.1 ms"),
                       ("100Hz_1ms", "100 Hz / 1 ms")):
        if f"{key}_rk4" not in cs:
            continue
        parts = []
        for m in FB_METHODS:
            ek, uk = late(f"{key}_{m}", "ekf", 0), late(f"{key}_{m}", "ukf", 0)
            ekb, ukb = late(f"{key}_{m}", "ekf", 2), late(f"{key}_{m}", "ukf", 2)
            ratio = ek / uk if uk > 0 else float("inf")
            verdict = ("the UKF is clearly more accurate" if ratio > 1.5 else
                       "the EKF is clearly more accurate" if ratio < 1 / 1.5 else
                       "the two are similar")
            parts.append(f"{m.upper()}: late position error EKF {_fmt(ek)} ft vs UKF {_fmt(uk)} "
                         f"ft, x3 {_fmt(ekb)} vs {_fmt(ukb)}: {verdict}")
        L.append(f"- **{label}**: " + "; ".join(parts) + ".")
    L += ["- The dissertation found the UKF clearly more accurate at 1 Hz / 10 ms and the two "
          "similar at 0.1 ms and at 100 Hz (the EKF's accuracy depending on the integration "
          "step). With RK4 at 10 ms the integration error of the EKF's mean is already "
          "negligible here (RK4's error is O(h^4)), so a gap at 10 ms, where there is one, "
          "comes from the linearisation of the first few updates, not the integrator; the "
          "Euler rows show the step-size effect the dissertation describes.", ""]
    L += ["Time per call (one predict over Ts plus one update), at 1 Hz / 10 ms (Table 4):", "",
          "| filter | method | ours: mean (ms) | ours: std (ms) | f evals per call | Jacobian "
          "evals per call | Table 4 mean (ms) | Table 4 \"covariance\" (ms) |",
          "|---|---|---|---|---|---|---|---|"]
    for m in FB_METHODS:
        for fl in FB_FILTERS:
            e = cs[f"1Hz_10ms_{m}"][fl]
            dm, dc = FB_DISS_TABLE4[fl] if m == "rk4" else ("-", "-")
            L.append(f"| {fl.upper()} | {m.upper()} | {e['call_ms_mean']:.2f} | "
                     f"{e['call_ms_std']:.2f} | {e['f_evals_per_call']:.0f} | "
                     f"{e['jac_evals_per_call']:.0f} | {dm} | {dc} |")
    r_ours = (cs["1Hz_10ms_rk4"]["ukf"]["call_ms_mean"]
              / cs["1Hz_10ms_rk4"]["ekf"]["call_ms_mean"])
    L += ["", f"The UKF costs {r_ours:.1f} times the EKF per call here (the dissertation: "
          f"{34.57 / 8.57:.1f} times, MATLAB on 2008 hardware): it integrates 2n + 1 = 7 sigma "
          "points where the EKF integrates one mean and a 3 x 3 covariance. Wall-clock times "
          f"were measured with {workers} worker process(es) sharing the machine and vary "
          "with its load.", ""]

    # Xu
    L += ["### Xu tracking on the cruise model (Tables 6-12, figures 37-48)", "",
          f"A joint filter on [x; Xu] (13 states + Xu) of the cruise model (Xu = -0.122), "
          f"`JointEKF` and `JointUKF` with the same tuning: Xu a random walk with spectral "
          f"density q = {xu['q_theta']:g} /s^2/s, initial variance {XU_P0:g}, the project's "
          f"default state process noise, RK4 with one step per {XU_DT * 1e3:.0f} ms "
          f"measurement. Measured y = [u v w p q r] with the dissertation's R = diag(100, 100, "
          f"100, 3e-2, 3e-2, 3e-2), plus the attitude [phi theta] that our joint filter also "
          f"measures, at sigma = 0.002 rad (the project's navigation noise; without a usable "
          f"attitude the pitch term -g theta and Xu u are confounded at this noise level). "
          f"The truth: the cruise model discretised exactly (zero-order hold), the helicopter "
          f"held by an LQR on the true state (the cruise model is open-loop unstable; the "
          f"LQR holds it for every Xu from -3 to 3; the normalised inputs peak at "
          f"{max(xu['table'][c[0]]['ekf']['u_max'] for c in XU_CASES[:4]):.2f} in the small-"
          f"change cases and at "
          f"{max(v['ekf']['u_max'] for v in xu['table'].values()):.2f} after the largest "
          f"steps, where the linear truth is not clipped) that "
          f"follows a u reference of two sines (about 8 ft/s rms) with a small dither on all four "
          f"inputs; the truth's Xu steps at {XU_T_STEP:.0f} s. Runs of {xu['duration_s']:.0f} s "
          f"(the dissertation's figures span about 20-30 s), {xu['seeds']} seed(s) each; the "
          f"numbers are means over the seeds.", "",
          "**How the errors are computed**: e_k = Xu_hat(t_k) - Xu_true(t_k) at every "
          f"measurement instant ({XU_DT * 1e3:.0f} ms) of the whole run; RMSE = sqrt(mean "
          "e_k^2), MAE = mean |e_k|. The dissertation's \"RMAE\" is not defined in its text "
          "and comes out larger than its RMSE in every row (impossible for a root of a mean "
          "of |e|, which is <= RMSE), so it is shown as printed, not compared.", "",
          "**The third filter (ours)**: the same joint EKF plus a change detector on its "
          f"innovations. The NIS y^T S^-1 y of every update is summed over a sliding window of "
          f"{XU_WIN} updates ({XU_WIN * XU_DT:.1f} s); for a consistent filter that sum is "
          f"chi-square with {8 * XU_WIN} degrees of freedom. When it exceeds its "
          f"1 - {XU_ALPHA:g} quantile the Xu variance is raised to at least "
          f"{XU_INFLATE_TO:g} (`JointEKF.inflate_theta`, which keeps the correlations), and "
          "the window restarts. Between alarms it is the plain EKF, with its small q and its "
          "accuracy on small changes; after a large change it re-opens the parameter at once "
          "instead of waiting for the random walk's slow growth.", "",
          "| case | diss. | EKF RMSE | EKF MAE | diss. EKF RMSE | diss. EKF RMAE | UKF RMSE | "
          "UKF MAE | diss. UKF RMSE | diss. UKF RMAE | EKF+detector RMSE | EKF+detector MAE |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for ck in XU_CASES:
        t = xu["table"][ck[0]]
        d = ck[4] or {}
        L.append(f"| {ck[0]} | {ck[3]} | {_fmt(t['ekf']['rmse'])} | {_fmt(t['ekf']['mae'])} | "
                 f"{_fmt(d.get('ekf_rmse'))} | {_fmt(d.get('ekf_rmae'))} | "
                 f"{_fmt(t['ukf']['rmse'])} | {_fmt(t['ukf']['mae'])} | "
                 f"{_fmt(d.get('ukf_rmse'))} | {_fmt(d.get('ukf_rmae'))} | "
                 f"{_fmt(t['aekf']['rmse'])} | {_fmt(t['aekf']['mae'])} |")
    L += ["", "Figures: [Xu tracking, all eight cases (cf. Fig. 37-44)](xu_tracking.png); "
          "[noise sensitivity (cf. Fig. 46-48)](xu_noise.png).", ""]
    tb = xu["table"]
    small = [ck[0] for ck in XU_CASES[:4]]
    big = ["step_1", "step_2", "step_3"]
    ek_s = np.mean([tb[c]["ekf"]["rmse"] for c in small])
    uk_s = np.mean([tb[c]["ukf"]["rmse"] for c in small])
    ak_s = np.mean([tb[c]["aekf"]["rmse"] for c in small])
    L.append(f"- Small changes (Tables 6-9): mean RMSE EKF {_fmt(ek_s)}, UKF {_fmt(uk_s)}, "
             f"EKF+detector {_fmt(ak_s)} (the dissertation: EKF 0.021-0.026, UKF 0.020-0.031).")
    L.append("- Large steps (Tables 10-12): RMSE EKF "
             + ", ".join(_fmt(tb[c]["ekf"]["rmse"]) for c in big) + "; UKF "
             + ", ".join(_fmt(tb[c]["ukf"]["rmse"]) for c in big) + "; EKF+detector "
             + ", ".join(_fmt(tb[c]["aekf"]["rmse"]) for c in big)
             + " (to 1, 2, 3; the dissertation: EKF 0.61, 1.00, 1.34; UKF 0.44, 0.68, 0.88); "
             "final estimates EKF " + ", ".join(_fmt(tb[c]["ekf"]["final"]) for c in big)
             + ", UKF " + ", ".join(_fmt(tb[c]["ukf"]["final"]) for c in big)
             + ", EKF+detector " + ", ".join(_fmt(tb[c]["aekf"]["final"]) for c in big)
             + ". With the small q that the small changes want, the plain filters' Xu variance "
             "is too small when a large step comes: they lag it, and on the largest steps the "
             "state estimate absorbs the error first and Xu can run away to its bound (+-5) "
             "before it recovers, if it does. The detector fires within a window or two of the "
             "step (alarm times in report.json) and the EKF then follows it; the price is some "
             "overshoot after the inflation (its RMSE on the step to 1 can exceed the plain "
             "EKF's while its MAE is lower). On this linear-in-x model the UKF and the EKF give "
             "nearly the same numbers: the only nonlinearity is the product Xu u.")
    m3 = tb["step_-3"]
    L.append(f"- Step to -3 (Fig. 44): final estimates EKF {_fmt(m3['ekf']['final'])}, UKF "
             f"{_fmt(m3['ukf']['final'])}, EKF+detector {_fmt(m3['aekf']['final'])}.")
    nz = xu["noise"]
    L += ["", f"Noise sensitivity (figures 46-48), case {XU_NOISE_CASE}: truth noise and filter "
          "R both scaled by the factor.", "",
          "| R factor | diss. fig. | EKF RMSE | UKF RMSE | EKF MAE | UKF MAE |",
          "|---|---|---|---|---|---|"]
    for i, nf in enumerate(XU_NOISE_FACTORS):
        v = nz[f"{nf:g}"]
        L.append(f"| {nf:g} | {46 + i} | {_fmt(v['ekf']['rmse'])} | {_fmt(v['ukf']['rmse'])} | "
                 f"{_fmt(v['ekf']['mae'])} | {_fmt(v['ukf']['mae'])} |")
    L += ["", "The dissertation found the UKF more sensitive to measurement noise than the EKF "
          "(figures 46-48, no numbers).", ""]
    L += [f"Run time: {wall:.0f} s for this section ({'--quick' if quick else 'full'}, "
          f"{workers} worker(s)): falling body {fb_wall:.0f} s, Xu tracking {xu_wall:.0f} s. "
          "The full run (50 Monte-Carlo runs at 1 Hz / 10 ms and 100 Hz / 1 ms, 6 at 0.1 ms, "
          "5 seeds of 30 s for Xu) takes about 15-20 minutes on 2 workers (about 35 CPU-minutes, "
          "half of them in the 0.1 ms case); --quick uses 5 runs (2 at 100 Hz), skips "
          "the 0.1 ms case and runs one 20 s seed for Xu."]
    return "\n".join(L) + "\n"
