"""Xu tracking on the cruise model (Tables 6-12, figures 37-48): :class:`JointEKF` and
:class:`JointUKF` estimating Xu alone, and a third filter that goes past the dissertation: the
same joint EKF with a change detector on its u innovations that inflates the Xu covariance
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
XU_DT = 0.02  # s: 50 Hz measurements (not stated in the dissertation); EKF exact ZOH, UKF RK4
XU_T_STEP = 5.0  # s: when the truth changes
XU_T = 20.0  # s: every run (quick and full; the full report runs more seeds)
# The dissertation's measurement set (eq. 39) and R, in the truth and in the filters.
XU_MEASURED = ("u", "v", "w", "p", "q", "r")
XU_R = np.array([100.0, 100.0, 100.0, 3e-2, 3e-2, 3e-2])
# The rig (not stated there): a u reference of two sines, XU_U_AMP ft/s (about 0.8 XU_U_AMP
# rms), followed by an LQR on the true state that is redesigned for the true Xu when it steps.
XU_U_AMP = 64.0
XU_LQR_Q = (100.0, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 10, 10)
# The filters' tuning: the fictitious Xu random walk (spectral density, per filter), the state
# process noise (u v w 10 (ft/s)^2/s: the project's 0.01 lets the 10 ft/s-noisy u estimate run
# away from the truth after a large step), the initial Xu variance, and no effective bound.
# The detector's filter has the plain EKF's q: between alarms it is that filter, so the detector
# only adds. (With 1e-4 it was slower than the plain EKF on the small changes of Tables 8-9,
# which no detector here sees: 2.01 / 1.60 times the better of the dissertation's two instead
# of the plain filter's 1.84 / 1.46, five seeds; Tables 10-12 0.42-0.46 times either way.)
XU_Q_THETA = {"ekf": 3e-4, "ukf": 3e-4, "aekf": 3e-4, "told": 1e-5}
XU_Q_X = np.array([10.0] * 3 + [1e-4] * 3 + [1e-6] * 5 + [1e-7] * 2)
XU_P0 = 0.1**2  # initial Xu variance
XU_BOUND = 50.0
# The adaptive EKF's change detector: the u channel's normalised innovation squared y_u^2 / S_uu
# (the only channel Xu acts on directly: u' = Xu u + ...) summed over a sliding window of
# XU_WIN updates is chi-square with XU_WIN degrees of freedom when the filter is consistent;
# above its 1 - XU_ALPHA quantile the Xu variance is raised to at least XU_INFLATE_TO.
XU_WIN = 25
XU_ALPHA = 1e-5  # tested ~1000 times a run: 1e-3 false-alarmed on the small changes (seeds 1-4)
XU_INFLATE_TO = 0.1
# A bound on what detection can give on the small changes: the EKF told when Xu steps ("told",
# q = 1e-5, its Xu variance raised to XU_TOLD_TO at the step; Tables 6-9 only).
XU_TOLD_TO = 0.01
# The tuning trade-off: the plain EKF at these q (seed 0), every table.
XU_Q_SWEEP = (3e-5, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2)
# The tables' shape against the information the rig gives: the plain EKF on the steps to 0 and
# to 1 with the reference's amplitude (ft/s) and the run's length (x XU_T) scaled
XU_RIG_AMPS = (32.0, 64.0, 128.0)
XU_RIG_T = (1.0, 2.0)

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
                   "aekf": "EKF + u-innovation detector (ours)"}
XU_NOISE_FACTORS = (1e-10, 1e-2, 1.0)
# The step cases (Tables 8-12) and the size of each step
XU_STEPS = {c[0]: abs(c[2] - XU_TRUE) for c in XU_CASES if c[4] and c[2] != XU_TRUE}
XU_NOISE_CASE = "step_1"


def _xu_lqr(p, xu: float):
    """The rig's LQR gain for the cruise model with Xu = xu (the cruise model is open-loop
    unstable: a pole at +0.34 at the nominal Xu, near +xu after a large step)."""
    import scipy.linalg as sl

    from autopilot.lib import model

    A, B = model.system_matrices(p.replace(Xu=xu))
    X = sl.solve_continuous_are(A, B, np.diag(XU_LQR_Q), np.eye(4))
    return B.T @ X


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


def _xu_excitation(t: float, amp: float = XU_U_AMP) -> tuple[float, np.ndarray]:
    """The u reference (ft/s, amplitude amp) the rig follows and a small dither on the four
    inputs."""
    fade = 0.5 * (1.0 - math.cos(math.pi * min(t, 2.0) / 2.0))  # eased in over 2 s
    u_ref = amp * fade * (math.sin(2 * math.pi * 0.12 * t)
                               + 0.5 * math.sin(2 * math.pi * 0.31 * t + 0.5))
    dither = 0.3 * np.array([
        0.05 * math.sin(2 * math.pi * 0.4 * t + 1.0),
        0.1 * math.sin(2 * math.pi * 0.2 * t) + 0.05 * math.sin(2 * math.pi * 0.9 * t),
        0.03 * math.sin(2 * math.pi * 0.5 * t),
        0.03 * math.sin(2 * math.pi * 0.3 * t),
    ])
    return u_ref, dither


def xu_truth(xu_after: float, T: float = XU_T,
             amp: float = XU_U_AMP) -> tuple[np.ndarray, np.ndarray]:
    """The true states (n, 13) after each step and the inputs (n, 4) held over it: the cruise
    model by exact ZOH, Xu stepping to xu_after at XU_T_STEP, the rig's LQR following the u
    reference. Deterministic (the noise is only on the measurements)."""
    from autopilot.lib import model

    p = model.load("cruise")
    xs, us = model.trim(p, u_fps=1.0)
    rig = {xu: (_xu_zoh(p, xu), _xu_lqr(p, xu)) for xu in {XU_TRUE, xu_after}}
    n = int(round(T / XU_DT))
    x = np.zeros(13)
    X, U = np.empty((n, 13)), np.empty((n, 4))
    for k in range(n):
        t = k * XU_DT
        (Ad, Bd), K = rig[XU_TRUE if t < XU_T_STEP else xu_after]
        u_ref, dither = _xu_excitation(t, amp)
        u_in = us * u_ref - K @ (x - xs * u_ref) + dither
        x = Ad @ x + Bd @ u_in
        X[k], U[k] = x, u_in
    return X, U


def _xu_job(args) -> dict[str, Any]:
    """One Xu-tracking run of one filter on the truth of one case: RMSE/MAE and the Xu trace."""
    from scipy.stats import chi2

    from autopilot.estimation import MEAS_INDEX, JointEKF, JointUKF
    from autopilot.lib import model

    case_key, filt, seed, T, noise_factor, q_theta, *rest = args
    amp = float(rest[0]) if rest else XU_U_AMP
    _, x0_est, xu_after, _, _ = next(c for c in XU_CASES if c[0] == case_key)
    p = model.load("cruise")
    X, U = xu_truth(xu_after, T, amp)
    R = XU_R * noise_factor
    rng = np.random.default_rng([SEED, 1000 + seed])  # the same draws scaled for every R factor
    kw: dict[str, Any] = dict(together=True) if filt == "ukf" else {}
    cls = JointUKF if filt == "ukf" else JointEKF
    flt = cls(params=p, theta_names=("Xu",), theta0=[x0_est], R=R, measured=XU_MEASURED,
              q_x=XU_Q_X, q_theta={"Xu": q_theta}, P0_theta={"Xu": XU_P0},
              bounds={"Xu": (-XU_BOUND, XU_BOUND)}, steps=1, **kw)
    nz = len(XU_MEASURED)
    thresh = float(chi2.ppf(1.0 - XU_ALPHA, XU_WIN))
    k_step = int(round(XU_T_STEP / XU_DT)) - 1 if xu_after != XU_TRUE else -1
    window: list[float] = []
    n = len(X)
    t_s = np.arange(1, n + 1) * XU_DT
    est = np.empty(n)
    truth = np.where(t_s < XU_T_STEP, XU_TRUE, xu_after)
    y = np.zeros(8)
    sel = MEAS_INDEX[:nz]
    noise = np.sqrt(R) * rng.standard_normal((n, nz))
    alarms: list[float] = []
    ok = True
    t0 = time.perf_counter()
    for k in range(n):
        if filt == "told" and k == k_step:
            flt.inflate_theta("Xu", XU_TOLD_TO / float(flt.P[flt.idx["Xu"], flt.idx["Xu"]]))
        y[:nz] = X[k, sel] + noise[k]
        try:
            flt.step(U[k], XU_DT, y)
        except (np.linalg.LinAlgError, ValueError):
            ok = False
            est[k:] = np.nan
            break
        est[k] = flt.theta[0]
        if filt == "aekf":
            c = flt.core
            window.append(float(c.y[0] ** 2 / c.S[0, 0]))
            if len(window) > XU_WIN:
                window.pop(0)
            if len(window) == XU_WIN and sum(window) > thresh:
                i = flt.idx["Xu"]
                pxx = float(flt.P[i, i])
                if pxx < XU_INFLATE_TO:
                    flt.inflate_theta("Xu", XU_INFLATE_TO / pxx)
                alarms.append(float(t_s[k]))
                window.clear()  # hold off for a window: the next test uses fresh innovations
    err = est - truth
    ok = ok and bool(np.all(np.isfinite(err)))
    return dict(case=case_key, filt=filt, seed=seed, noise=noise_factor, q=q_theta, t=t_s,
                amp=amp, T=T,
                est=est, truth=truth,
                rmse=float(np.sqrt(np.mean(err**2))) if ok else float("nan"),
                mae=float(np.mean(np.abs(err))) if ok else float("nan"),
                final=float(est[-1]), alarms=alarms, wall_s=time.perf_counter() - t0, ok=ok,
                u_max=float(np.max(np.abs(U))), u_rms=float(np.sqrt(np.mean(X[:, 0] ** 2))),
                theta_max=float(np.max(np.abs(X[:, 12]))))


# -- the experiment ------------------------------------------------------------------------------

@dataclass
class Result:
    """The experiment's numbers (report.json's xu) and the files it wrote."""

    numbers: dict[str, Any]
    files: list[str] = field(default_factory=list)  # written, relative to out_dir
    wall_s: float = 0.0  # the runs


def make_jobs(T_xu: float, seeds: tuple[int, ...]) -> list[tuple]:
    """Every (case, filter, seed) at the nominal noise and each filter's q, the
    noise-sensitivity runs and the plain EKF's q sweep (seed 0) (_xu_job's arguments), the UKF's
    first."""
    xjobs = [(ck[0], fl, s, T_xu, 1.0, XU_Q_THETA[fl]) for ck in XU_CASES for fl in XU_FILTERS
             for s in seeds]
    xjobs += [(XU_NOISE_CASE, fl, s, T_xu, nf, XU_Q_THETA[fl]) for nf in XU_NOISE_FACTORS
              if nf != 1.0 for fl in ("ekf", "ukf") for s in seeds]
    xjobs += [(ck[0], "ekf", 0, T_xu, 1.0, q) for ck in XU_CASES if ck[4]
              for q in XU_Q_SWEEP if q != XU_Q_THETA["ekf"]]
    xjobs += [(ck[0], "told", s, T_xu, 1.0, XU_Q_THETA["told"]) for ck in XU_CASES[:4]
              for s in seeds]
    xjobs += [(c, "ekf", s, T_xu * k, 1.0, XU_Q_THETA["ekf"], a) for c in ("step_0", "step_1")
              for a in XU_RIG_AMPS for k in XU_RIG_T if (a, k) != (XU_U_AMP, 1.0)
              for s in seeds[:2]]
    xjobs.sort(key=lambda j: 0 if j[1] == "ukf" else 1)  # the UKF runs cost ~5x the EKF's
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
                u_rms=max(r["u_rms"] for r in rs), theta_max=max(r["theta_max"] for r in rs),
                wall_s=float(np.mean([r["wall_s"] for r in rs])))


def fig_tracking(path: Path, by: dict) -> None:
    """Seed 0 of every case: the truth and the three filters' estimates."""
    pyplot = plt()
    fig, axs = pyplot.subplots(4, 2, figsize=(11, 12), sharex=True)
    for ax, ck in zip(axs.ravel(), XU_CASES, strict=True):
        r0 = {fl: by[(ck[0], fl, 1.0, XU_Q_THETA[fl])][0] for fl in XU_FILTERS}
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
        r0 = {fl: by[(XU_NOISE_CASE, fl, nf, XU_Q_THETA[fl])][0] for fl in ("ekf", "ukf")}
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


def fig_tradeoff(path: Path, sweep: dict[str, dict[float, float]]) -> None:
    """The plain EKF's RMSE over the dissertation's (seed 0) against its fictitious noise q,
    one line per table, the band of a factor 1.5 either way shaded: where no q puts every
    line in the band, the random walk cannot reproduce every table at once."""
    pyplot = plt()
    fig, ax = pyplot.subplots(figsize=(8, 5))
    for ck in XU_CASES:
        if not ck[4]:
            continue
        qs = sorted(sweep[ck[0]])
        ax.plot(qs, [sweep[ck[0]][q] / ck[4]["ekf_rmse"] for q in qs], "o-",
                label=f"{ck[3].split(',')[0]} ({ck[0]})")
    ax.axhspan(1 / 1.5, 1.5, color="g", alpha=0.12)
    ax.axvline(XU_Q_THETA["ekf"], color="k", ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("Xu random-walk spectral density q ((1/s)^2/s)")
    ax.set_ylabel("plain EKF RMSE / the dissertation's")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("One fictitious noise for every table (band: a factor 1.5 either way)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    pyplot.close(fig)


def step_shape(rmse: dict[str, float]) -> dict[str, float]:
    """The error per unit of step, RMSE / |step|, of each step case (Tables 8-12) given there,
    and "big_over_small": the step to 1's over the step to 0's (Table 10's over Table 8's).
    The shape of the tables, nearly independent of how much information the rig gives (a
    richer excitation, a faster sample rate or a longer run scale both steps' transients
    alike: the report's "rig" numbers)."""
    out = {c: rmse[c] / XU_STEPS[c] for c in XU_STEPS if c in rmse}
    out["big_over_small"] = out["step_1"] / out["step_0"]
    return out


def diss_shapes() -> dict[str, dict[str, float]]:
    """step_shape of the dissertation's EKF and UKF (Tables 8-12)."""
    return {fl: step_shape({c[0]: c[4][f"{fl}_rmse"] for c in XU_CASES if c[4]})
            for fl in ("ekf", "ukf")}


def fig_shape(path: Path, sweep: dict[str, dict[float, float]],
              table: dict[str, dict[str, Any]]) -> None:
    """RMSE / |step| against the step (Tables 8-12): the dissertation's two filters, the plain
    EKF at every q of the sweep (seed 0) and the three filters of the table."""
    pyplot = plt()
    fig, ax = pyplot.subplots(figsize=(8, 5))
    cases = [c for c in XU_STEPS if c != "step_-0.244"]  # (Table 9's step: a marker)
    x = [XU_STEPS[c] for c in cases]

    def draw(sh: dict[str, float], fmt: str, **kw) -> None:
        (line,) = ax.plot(x, [sh[c] for c in cases], fmt, **kw)
        ax.plot([XU_STEPS["step_-0.244"]], [sh["step_-0.244"]], fmt[0], color=line.get_color(),
                mfc="none")

    for fl, mk in (("ekf", "s-"), ("ukf", "D-")):
        draw(diss_shapes()[fl], mk, color="k", lw=2, label=f"dissertation {fl.upper()}")
    for q in sorted(next(iter(sweep.values()))):
        draw(step_shape({c: sweep[c][q] for c in XU_STEPS}), "o:", lw=1, alpha=0.7,
             label=f"ours, EKF q={q:g}")
    for fl, mk in (("ukf", "v--"), ("aekf", "^--")):
        draw(step_shape({c: table[c][fl]["rmse"] for c in XU_STEPS}), mk,
             label=f"ours, {XU_FILTER_LABEL[fl]}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(x, [f"{v:.3g}" for v in x])
    ax.tick_params(axis="x", which="minor", labelbottom=False)
    ax.set_xlabel("|step of Xu| (1/s): Tables 8 (open: 9), 10, 11, 12")
    ax.set_ylabel("RMSE / |step|")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title("Error per unit of step: the dissertation's grows with the step, ours does not")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    pyplot.close(fig)


def experiment(out_dir: Path, quick: bool, workers: int, progress: Progress | None) -> Result:
    """Run every case, filter and seed; write the tables, the seed-0 traces and the figures."""
    T_xu = XU_T
    seeds = (0,) if quick else (0, 1, 2, 3, 4)
    xjobs = make_jobs(T_xu, seeds)
    t_xu = time.monotonic()
    xres = map_jobs(_xu_job, xjobs, workers, progress, "Xu tracking", 0.5, 0.5)
    xu_wall = time.monotonic() - t_xu
    by: dict[tuple[str, str, float, float], list[dict[str, Any]]] = {}
    rig: dict[tuple[float, float], dict[str, list[float]]] = {}
    for r in xres:
        if r["amp"] != XU_U_AMP or r["T"] != T_xu:  # the rig's scaling
            rig.setdefault((r["amp"], r["T"] / T_xu), {}).setdefault(r["case"], []).append(
                r["rmse"])
            continue
        by.setdefault((r["case"], r["filt"], r["noise"], r["q"]), []).append(r)
    rig[(XU_U_AMP, 1.0)] = {c: [r["rmse"] for r in by[(c, "ekf", 1.0, XU_Q_THETA["ekf"])]
                                [:len(seeds[:2])]] for c in ("step_0", "step_1")}
    xu_table = {ck[0]: {fl: stat(by[(ck[0], fl, 1.0, XU_Q_THETA[fl])]) for fl in XU_FILTERS}
                for ck in XU_CASES}
    xu_noise = {f"{nf:g}": {fl: stat(by[(XU_NOISE_CASE, fl, nf, XU_Q_THETA[fl])])
                            for fl in ("ekf", "ukf")} for nf in XU_NOISE_FACTORS}
    sweep = {ck[0]: {q: by[(ck[0], "ekf", 1.0, q)][0]["rmse"] for q in XU_Q_SWEEP}
             for ck in XU_CASES if ck[4]}
    told = {ck[0]: stat(by[(ck[0], "told", 1.0, XU_Q_THETA["told"])]) for ck in XU_CASES[:4]}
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
        r0 = {fl: by[(ck[0], fl, 1.0, XU_Q_THETA[fl])][0] for fl in XU_FILTERS}
        for i in range(len(r0["ekf"]["t"])):
            tr_rows.append((ck[0], float(r0["ekf"]["t"][i]), float(r0["ekf"]["truth"][i]),
                            *[float(r0[fl]["est"][i]) for fl in XU_FILTERS]))
    write_csv(out_dir / "xu_traces.csv", ["case", "t_s", "truth", *XU_FILTERS], tr_rows)
    files.append("xu_traces.csv")
    fig_tracking(out_dir / "xu_tracking.png", by)
    files.append("xu_tracking.png")
    fig_noise(out_dir / "xu_noise.png", by)
    files.append("xu_noise.png")
    write_csv(out_dir / "xu_q_sweep.csv", ["case", "q", "ekf_rmse", "diss_ekf_rmse"],
              ((ck[0], q, sweep[ck[0]][q], ck[4]["ekf_rmse"]) for ck in XU_CASES if ck[4]
               for q in XU_Q_SWEEP))
    fig_tradeoff(out_dir / "xu_q_tradeoff.png", sweep)
    fig_shape(out_dir / "xu_step_shape.png", sweep, xu_table)
    files += ["xu_q_sweep.csv", "xu_q_tradeoff.png", "xu_step_shape.png"]
    shape = {"dissertation": diss_shapes(),
             "q_sweep": {f"{q:g}": step_shape({c: sweep[c][q] for c in XU_STEPS})
                         for q in XU_Q_SWEEP},
             "table": {fl: step_shape({c: xu_table[c][fl]["rmse"] for c in XU_STEPS})
                       for fl in XU_FILTERS},
             "rig": {f"{a:g} ft/s, {k * T_xu:g} s": step_shape(
                 {c: float(np.mean(v)) for c, v in d.items()})["big_over_small"]
                 for (a, k), d in sorted(rig.items())}}
    numbers = dict(duration_s=T_xu, dt_s=XU_DT, seeds=len(seeds), q_theta=dict(XU_Q_THETA),
                   q_x=XU_Q_X.tolist(), measured=list(XU_MEASURED), u_amp=XU_U_AMP,
                   q_sweep={c: {f"{q:g}": v for q, v in d.items()} for c, d in sweep.items()},
                   R=XU_R.tolist(), detector=dict(window=XU_WIN, alpha=XU_ALPHA,
                                                  inflate_to=XU_INFLATE_TO),
                   told=told, told_to=XU_TOLD_TO, table=xu_table, noise=xu_noise,
                   shape=shape)
    return Result(numbers, files, xu_wall)
