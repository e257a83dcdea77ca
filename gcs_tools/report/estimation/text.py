"""The estimation section's text: the falling body's tables and findings (with Table 4's cost
per call), the Xu-tracking tables and findings, and the run time."""

from __future__ import annotations

import numpy as np

from gcs_tools.report.estimation.common import fmt
from gcs_tools.report.estimation.falling_body import FB_DISS_TABLE4, FB_FILTERS, FB_METHODS
from gcs_tools.report.estimation.xu_tracking import (
    XU_ALPHA,
    XU_CASES,
    XU_DT,
    XU_INFLATE_TO,
    XU_NOISE_CASE,
    XU_NOISE_FACTORS,
    XU_P0,
    XU_T_STEP,
    XU_WIN,
)


def markdown(quick: bool, workers: int, numbers: dict, fb_rows, fig_links, wall: float,
             fb_wall: float, xu_wall: float) -> str:
    """The section's Markdown."""
    L = (falling_body_md(workers, numbers["falling_body"], fb_rows, fig_links)
         + xu_md(numbers["xu"]) + runtime_md(quick, workers, wall, fb_wall, xu_wall))
    return "\n".join(L) + "\n"


def falling_body_md(workers: int, fb: dict, fb_rows, fig_links) -> list[str]:
    """The falling body's error table and findings, and its cost per call beside Table 4."""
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
                     f"{fmt(e['final_abs_err'][0])} | {fmt(e['final_abs_err'][1])} | "
                     f"{fmt(e['final_abs_err'][2])} | {fmt(e['mean_abs_err_second_half'][0])} | "
                     f"{fmt(e['mean_abs_err_second_half'][2])} | {fmt(e['peak_abs_err'][0])} | "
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
            parts.append(f"{m.upper()}: late position error EKF {fmt(ek)} ft vs UKF {fmt(uk)} "
                         f"ft, x3 {fmt(ekb)} vs {fmt(ukb)}: {verdict}")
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
    return L


def xu_md(xu: dict) -> list[str]:
    """The Xu-tracking setup, its table beside Tables 6-12, the findings, the noise table."""
    L: list[str] = []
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
        L.append(f"| {ck[0]} | {ck[3]} | {fmt(t['ekf']['rmse'])} | {fmt(t['ekf']['mae'])} | "
                 f"{fmt(d.get('ekf_rmse'))} | {fmt(d.get('ekf_rmae'))} | "
                 f"{fmt(t['ukf']['rmse'])} | {fmt(t['ukf']['mae'])} | "
                 f"{fmt(d.get('ukf_rmse'))} | {fmt(d.get('ukf_rmae'))} | "
                 f"{fmt(t['aekf']['rmse'])} | {fmt(t['aekf']['mae'])} |")
    L += ["", "Figures: [Xu tracking, all eight cases (cf. Fig. 37-44)](xu_tracking.png); "
          "[noise sensitivity (cf. Fig. 46-48)](xu_noise.png).", ""]
    tb = xu["table"]
    small = [ck[0] for ck in XU_CASES[:4]]
    big = ["step_1", "step_2", "step_3"]
    ek_s = np.mean([tb[c]["ekf"]["rmse"] for c in small])
    uk_s = np.mean([tb[c]["ukf"]["rmse"] for c in small])
    ak_s = np.mean([tb[c]["aekf"]["rmse"] for c in small])
    L.append(f"- Small changes (Tables 6-9): mean RMSE EKF {fmt(ek_s)}, UKF {fmt(uk_s)}, "
             f"EKF+detector {fmt(ak_s)} (the dissertation: EKF 0.021-0.026, UKF 0.020-0.031).")
    L.append("- Large steps (Tables 10-12): RMSE EKF "
             + ", ".join(fmt(tb[c]["ekf"]["rmse"]) for c in big) + "; UKF "
             + ", ".join(fmt(tb[c]["ukf"]["rmse"]) for c in big) + "; EKF+detector "
             + ", ".join(fmt(tb[c]["aekf"]["rmse"]) for c in big)
             + " (to 1, 2, 3; the dissertation: EKF 0.61, 1.00, 1.34; UKF 0.44, 0.68, 0.88); "
             "final estimates EKF " + ", ".join(fmt(tb[c]["ekf"]["final"]) for c in big)
             + ", UKF " + ", ".join(fmt(tb[c]["ukf"]["final"]) for c in big)
             + ", EKF+detector " + ", ".join(fmt(tb[c]["aekf"]["final"]) for c in big)
             + ". With the small q that the small changes want, the plain filters' Xu variance "
             "is too small when a large step comes: they lag it, and on the largest steps the "
             "state estimate absorbs the error first and Xu can run away to its bound (+-5) "
             "before it recovers, if it does. The detector fires within a window or two of the "
             "step (alarm times in report.json) and the EKF then follows it; the price is some "
             "overshoot after the inflation (its RMSE on the step to 1 can exceed the plain "
             "EKF's while its MAE is lower). On this linear-in-x model the UKF and the EKF give "
             "nearly the same numbers: the only nonlinearity is the product Xu u.")
    m3 = tb["step_-3"]
    L.append(f"- Step to -3 (Fig. 44): final estimates EKF {fmt(m3['ekf']['final'])}, UKF "
             f"{fmt(m3['ukf']['final'])}, EKF+detector {fmt(m3['aekf']['final'])}.")
    nz = xu["noise"]
    L += ["", f"Noise sensitivity (figures 46-48), case {XU_NOISE_CASE}: truth noise and filter "
          "R both scaled by the factor.", "",
          "| R factor | diss. fig. | EKF RMSE | UKF RMSE | EKF MAE | UKF MAE |",
          "|---|---|---|---|---|---|"]
    for i, nf in enumerate(XU_NOISE_FACTORS):
        v = nz[f"{nf:g}"]
        L.append(f"| {nf:g} | {46 + i} | {fmt(v['ekf']['rmse'])} | {fmt(v['ukf']['rmse'])} | "
                 f"{fmt(v['ekf']['mae'])} | {fmt(v['ukf']['mae'])} |")
    L += ["", "The dissertation found the UKF more sensitive to measurement noise than the EKF "
          "(figures 46-48, no numbers).", ""]
    return L


def runtime_md(quick: bool, workers: int, wall: float, fb_wall: float,
               xu_wall: float) -> list[str]:
    """The section's run time, and the full run's."""
    L: list[str] = []
    L += [f"Run time: {wall:.0f} s for this section ({'--quick' if quick else 'full'}, "
          f"{workers} worker(s)): falling body {fb_wall:.0f} s, Xu tracking {xu_wall:.0f} s. "
          "The full run (50 Monte-Carlo runs at 1 Hz / 10 ms and 100 Hz / 1 ms, 6 at 0.1 ms, "
          "5 seeds of 30 s for Xu) takes about 15-20 minutes on 2 workers (about 35 CPU-minutes, "
          "half of them in the 0.1 ms case); --quick uses 5 runs (2 at 100 Hz), skips "
          "the 0.1 ms case and runs one 20 s seed for Xu."]
    return L
