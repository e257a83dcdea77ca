"""The vertically falling body (Athans et al. 1968; Castillo 2008, eq. 34-38, figures 17-34,
Table 4): the project's :class:`~autopilot.estimation.HybridEKF` and
:class:`~autopilot.estimation.HybridUKF` on the same f, Monte Carlo over the radar noise, RK4
and Euler, three (measurement rate, integration step) pairs. :func:`experiment` runs it and
writes its CSV files and figures."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gcs_tools.report import Progress
from gcs_tools.report.estimation.common import SEED, map_jobs, plt, write_csv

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


def fb_f_rows(X, u=None):
    """fb_f of every row of X (m, 3) at once (the UKF's sigma points, integrated together)."""
    e = np.exp(-FB_GAMMA * X[:, 0])
    out = np.zeros_like(X)
    out[:, 0] = -X[:, 1]
    out[:, 1] = -e * X[:, 1] * X[:, 1] * X[:, 2]
    return out


class _Counted:
    """A function wrapper that counts its evaluations (the cost measure the tests assert on):
    one per call, or one per row with ``rows`` (f of every sigma point at once)."""

    def __init__(self, fn, rows: bool = False):
        self.fn, self.n, self.rows = fn, 0, rows

    def __call__(self, *a):
        self.n += len(a[0]) if self.rows else 1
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
            f = _Counted(fb_f_rows, rows=True)  # the sigma points' f evaluations, counted
            k = HybridUKF(fb_f, np.zeros((3, 3)), FB_X0_EST, np.diag(FB_P0), f_rows=f,
                          steps=steps,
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


# -- the experiment ------------------------------------------------------------------------------

@dataclass
class Result:
    """The experiment's numbers (report.json's falling_body) and what the text needs."""

    numbers: dict[str, Any]
    rows: list[tuple[FBCase, str, dict[str, Any]]] = field(default_factory=list)  # the table
    fig_links: list[str] = field(default_factory=list)  # Markdown links to the figures
    files: list[str] = field(default_factory=list)  # written, relative to out_dir
    wall_s: float = 0.0  # the Monte-Carlo runs
    truth_s: float = 0.0  # the truth's integration


def truths(cases: list[FBCase]) -> dict[float, tuple[np.ndarray, np.ndarray]]:
    """Per measurement period: the measurement times and the true state at them. The finest
    period is integrated; a period that is a multiple of it is sampled from that trajectory
    (the same RK4 steps, so the same numbers as its own integration)."""
    truth_by_ts: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    periods = sorted({c.ts for c in cases})
    fine = periods[0]
    nt = int(round(FB_T / fine))
    tm_f = np.arange(1, nt + 1) * fine
    tr_f = fb_truth(tm_f)
    for ts in periods:
        k = int(round(ts / fine))
        if abs(k * fine - ts) < 1e-12 * ts:
            truth_by_ts[ts] = (np.arange(1, nt // k + 1) * ts, tr_f[k - 1::k].copy())
        else:
            tm = np.arange(1, int(round(FB_T / ts)) + 1) * ts
            truth_by_ts[ts] = (tm, fb_truth(tm))
    return truth_by_ts


def make_jobs(cases: list[FBCase], truth_by_ts, workers: int, n_runs: int, n_runs_100hz: int,
              n_runs_fine: int) -> list[tuple]:
    """The Monte-Carlo runs in chunks (_fb_job's arguments), the most expensive first."""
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
    return jobs


def aggregate(res: list[dict[str, Any]]) -> dict[tuple[str, str, str], dict[str, Any]]:
    """The chunks' sums, per (case, method, filter)."""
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
    return agg


def filter_numbers(a: dict[str, Any], cur: np.ndarray, tt: np.ndarray) -> dict[str, Any]:
    """One filter's numbers on one (case, method): its errors (cur: the mean |error| curve at
    the times tt) and its cost per call."""
    cs = np.concatenate(a["call_s"]) * 1e3 if a["calls"] else np.full(1, np.nan)
    late = tt >= FB_T / 2
    return dict(
        runs=a["n"] + a["failed"], diverged=a["failed"],
        final_abs_err=[float(v) for v in cur[-1]],
        mean_abs_err_second_half=[float(v) for v in cur[late].mean(axis=0)],
        peak_abs_err=[float(v) for v in cur.max(axis=0)],
        call_ms_mean=float(cs.mean()), call_ms_std=float(cs.std()),
        f_evals_per_call=a["f"] / max(1, a["calls"]),
        jac_evals_per_call=a["jac"] / max(1, a["calls"]))


def fig_errors(path: Path, c: FBCase, m: str, tt: np.ndarray, curves: dict[str, np.ndarray],
               nr: int) -> None:
    """The mean |error| of position, velocity and ballistic coefficient, EKF and UKF."""
    pyplot = plt()
    names = ("position", "velocity", "ballistic coefficient")
    units = ("ft", "ft/s", "-")
    fig, axs = pyplot.subplots(3, 1, figsize=(7, 8), sharex=True)
    for j, ax in enumerate(axs):
        for fl, ls in zip(FB_FILTERS, ("-", "--"), strict=True):
            ax.semilogy(tt[1:], curves[fl][1:, j], ls, label=fl.upper())
        ax.set_ylabel(f"|{names[j]} error| ({units[j]})")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    axs[-1].set_xlabel("t (s)")
    axs[0].set_title(f"Falling body, {c.label}, {m.upper()}: mean |error|, {nr} runs "
                     f"(cf. Fig. {c.figs[m]})", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    pyplot.close(fig)


def experiment(out_dir: Path, quick: bool, workers: int, progress: Progress | None) -> Result:
    """Run the Monte Carlo, write the error curves (CSV and PNG) and the summary CSV."""
    n_runs = 5 if quick else 50
    n_runs_100hz = 1 if quick else 50  # 100 Hz with 1 ms steps: 10x the cost of 1 Hz / 10 ms
    n_runs_fine = 0 if quick else 6  # the 0.1 ms case: 100x the cost of 1 Hz / 10 ms
    cases = [c for c in FB_CASES if not (quick and c.key == "1Hz_0.1ms")]
    t_truth = time.monotonic()
    truth_by_ts = truths(cases)
    truth_s = time.monotonic() - t_truth
    tm1, tr1 = truth_by_ts[1.0]
    truth_dev = fb_truth_check(tm1, tr1)
    jobs = make_jobs(cases, truth_by_ts, workers, n_runs, n_runs_100hz, n_runs_fine)
    t_fb = time.monotonic()
    res = map_jobs(_fb_job, jobs, workers, progress, "falling body", 0.0, 0.5)
    fb_wall = time.monotonic() - t_fb
    agg = aggregate(res)
    out = Result({"duration_s": FB_T, "truth_step_s": FB_TRUTH_STEP,
                  "truth_vs_dop853_max_ft": truth_dev, "runs": n_runs,
                  "runs_100Hz": n_runs_100hz, "runs_0.1ms": n_runs_fine, "cases": {}},
                 wall_s=fb_wall, truth_s=truth_s)
    for c in cases:
        tm, _ = truth_by_ts[c.ts]
        tt = np.concatenate([[0.0], tm])
        for m in FB_METHODS:
            curves = {fl: (agg[(c.key, m, fl)]["sum"] / agg[(c.key, m, fl)]["n"]
                           if agg[(c.key, m, fl)]["n"] else np.full((len(tt), 3), np.nan))
                      for fl in FB_FILTERS}
            fname = f"fb_errors_{c.key}_{m}.csv"
            write_csv(out_dir / fname,
                      ["t_s"] + [f"{fl}_{q}" for fl in FB_FILTERS for q in ("pos", "vel", "bc")],
                      (tuple([float(tt[i])] + [float(curves[fl][i, j]) for fl in FB_FILTERS
                                               for j in range(3)]) for i in range(len(tt))))
            out.files.append(fname)
            png = f"fb_errors_{c.key}_{m}.png"
            fig_errors(out_dir / png, c, m, tt, curves, agg[(c.key, m, "ekf")]["n"])
            out.files.append(png)
            out.fig_links.append(f"[{c.label}, {m.upper()} (Fig. {c.figs[m]})]({png})")
            cn = {fl: filter_numbers(agg[(c.key, m, fl)], curves[fl], tt) for fl in FB_FILTERS}
            out.numbers["cases"][f"{c.key}_{m}"] = cn
            out.rows.append((c, m, cn))
    write_csv(out_dir / "fb_summary.csv",
              ["case", "method", "filter", "runs", "final_pos_ft", "final_vel_fps", "final_bc",
               "late_pos_ft", "late_vel_fps", "late_bc", "peak_pos_ft", "call_ms_mean",
               "call_ms_std", "f_evals_per_call", "jac_evals_per_call"],
              ((c.key, m, fl, cn[fl]["runs"], *cn[fl]["final_abs_err"],
                *cn[fl]["mean_abs_err_second_half"], cn[fl]["peak_abs_err"][0],
                cn[fl]["call_ms_mean"], cn[fl]["call_ms_std"], cn[fl]["f_evals_per_call"],
                cn[fl]["jac_evals_per_call"]) for c, m, cn in out.rows for fl in FB_FILTERS))
    out.files.append("fb_summary.csv")
    return out
