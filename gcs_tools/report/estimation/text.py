"""The estimation section's text: the falling body's tables and findings (with Table 4's cost
per call), the Xu-tracking tables and findings, and the run time."""

from __future__ import annotations

from gcs_tools.report.estimation.common import fmt
from gcs_tools.report.estimation.falling_body import FB_DISS_TABLE4, FB_FILTERS, FB_METHODS
from gcs_tools.report.estimation.xu_tracking import (
    XU_ALPHA,
    XU_BOUND,
    XU_CASES,
    XU_DT,
    XU_INFLATE_TO,
    XU_MEASURED,
    XU_NOISE_CASE,
    XU_NOISE_FACTORS,
    XU_P0,
    XU_Q_SWEEP,
    XU_STEPS,
    XU_T_STEP,
    XU_U_AMP,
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
    """The Xu-tracking setup, why the first version differed, its table beside Tables 6-12,
    the findings, the noise table."""
    L: list[str] = []
    qt = xu["q_theta"]
    tb0 = xu["table"]
    L += ["### Xu tracking on the cruise model (Tables 6-12, figures 37-48)", "",
          "**The dissertation's stated setup, as run here**: a joint filter on [x; Xu] (13 states "
          "+ Xu) of the cruise model (Xu = -0.122), `JointEKF` and `JointUKF`; Xu a random walk "
          "whose fictitious noise is the tuning knob; measured y = ["
          + " ".join(XU_MEASURED) + "] (eq. 39, `measured=` of the joint filters) with R = "
          "diag(100, 100, 100, 3e-2, 3e-2, 3e-2) in the truth and in both filters; the "
          f"truth's Xu steps at {XU_T_STEP:.0f} s; RK4 for the UKF's sigma points, one step per "
          "measurement (the EKF's default propagation, the exact zero-order hold of the "
          "mean, which the module's tests pin to RK4 of many substeps; the two filters' "
          "numbers agree to about 1 % in every row, so the integration is not what differs "
          "from the dissertation); no bound on Xu (a "
          f"+-{XU_BOUND:g} one that is never reached).", "",
          "**What the dissertation does not state, and our choices**: the sample rate "
          f"({1 / XU_DT:.0f} Hz), the run length ({xu['duration_s']:.0f} s), the state process "
          "noise (u v w " + f"{xu['q_x'][0]:g}" + " (ft/s)^2/s, the rest the project's "
          f"default), the initial Xu variance ({XU_P0:g}), the fictitious noise q (EKF "
          f"{qt['ekf']:g}, UKF {qt['ukf']:g} (1/s)^2/s, chosen from the sweep below), and the "
          "flight: the helicopter held by an LQR on the true state (the cruise model is "
          "open-loop unstable), redesigned for the true Xu when it steps (a pilot who adapts; "
          "the filters are given its inputs), following a u reference of two sines of amplitude "
          f"{XU_U_AMP:g} ft/s (u rms {max(v['ekf']['u_rms'] for v in tb0.values()):.0f} ft/s) "
          "with a small dither on all four inputs. The truth is the cruise model discretised "
          "exactly (zero-order hold), linear and not clipped: its states are perturbations, "
          "and after the step to 3 its pitch reaches "
          f"{max(v['ekf']['theta_max'] for v in tb0.values()):.1f} rad (holding u with "
          "Xu = 3 takes a pitch of Xu u / g). The amplitude is what sets the information "
          "against the 10 ft/s noise: on a linear truth, a reference 8 times smaller with every "
          "noise 8 times smaller is the same experiment. With 8 ft/s (our first rig) even the "
          "EKF told when Xu steps (below) has 1.6-5.2 times the better of the dissertation's "
          "two errors on Tables 6-9, so its rig must have moved u far more than its 10 ft/s "
          "noise; at 64 ft/s the plain filters' Tables 6-7 come out at 0.9-1.4 times the "
          "dissertation's. "
          f"{xu['seeds']} seed(s) per row, the numbers are means over the seeds.", "",
          "**Why the first version differed (Tables 10-12 at 5-8 times the dissertation's)**: "
          "(1) it measured the attitude [phi theta] too, at 0.002 rad, which the dissertation "
          "does not: with an exact pitch, the small changes were found faster than the "
          "dissertation's and the large steps were found or lost within a second or two; "
          "(2) its rig followed an 8 ft/s reference with the LQR designed for the nominal Xu "
          "only, so that after the step to 2 or 3 the pitch swung to 1.4-2.7 rad and the "
          "inputs to 2-3 times their range; (3) the state noise of u was the project's "
          "0.01 (ft/s)^2/s, tuned for a 0.16 ft/s navigation noise, not the dissertation's "
          "10 ft/s: the filter trusted its model of u over the measurement, and after a large "
          "step (model error Xu u of 20-60 ft/s^2) its u estimate ran off to the mirror "
          "solution (u of the wrong sign: +24 ft/s against a true -24 ft/s, 1 s after the "
          "step to 3), which the 10 ft/s-noisy u measurement corrects only slowly; Xu then "
          "followed it with the wrong sign to the -5 bound. The bound, the integration and "
          "P(0) were not the cause; the sample rate only scales the information (100 Hz "
          "lowers the small-change errors by up to 40 % and leaves the runaway: the steps to 2 "
          "and 3 at 3.6 and 4.5 times). With a u state "
          "noise that lets u follow its measurement (10 (ft/s)^2/s; 3 still runs away on the "
          "step to 3) and the pilot's LQR redesigned for the true Xu, neither filter runs "
          "away.", "",
          "**How the errors are computed**: e_k = Xu_hat(t_k) - Xu_true(t_k) at every "
          f"measurement instant ({XU_DT * 1e3:.0f} ms) of the whole run; RMSE = sqrt(mean "
          "e_k^2), MAE = mean |e_k|. The dissertation's \"RMAE\" is not defined in its text "
          "and is larger than its RMSE in every row, impossible for a root of a mean of e^2 "
          "over |e|; it is consistent in every row with sqrt(MAE) (the root of the mean "
          "absolute error: then its MAE = RMAE^2 <= RMSE everywhere), which the table shows "
          "as \"diss. MAE = RMAE^2\".", "",
          "**The third filter (ours)**: the same joint EKF plus a change detector on its "
          "innovations. The normalised innovation squared of the u channel, y_u^2 / S_uu (Xu "
          "acts on u' alone), is summed over a sliding window of "
          f"{XU_WIN} updates ({XU_WIN * XU_DT:.1f} s); for a consistent filter that sum is "
          f"chi-square with {XU_WIN} degrees of freedom (the six-channel NIS dilutes the change "
          "in five channels it does not reach). When it exceeds "
          f"its 1 - {XU_ALPHA:g} quantile the Xu variance is raised to at least "
          f"{XU_INFLATE_TO:g} (`JointEKF.inflate_theta`, which keeps the correlations), and "
          f"the window restarts; its q is {qt['aekf']:g}, the plain EKF's: between alarms it "
          "is the plain EKF, so the detector only adds (after a large change it re-opens the "
          "parameter at once instead of waiting for the random walk's slow growth). With a "
          "third of that q (1e-4, the first version) it was worse than the plain EKF on "
          "Tables 8-9 (2.01 and 1.60 times the better of the dissertation's two, five seeds, "
          "against the plain filter's 1.84 and 1.46): the detector does not fire on a change "
          "of 0.122 (no alarm in any seed; nor does the flight core's jump detector, "
          "autopilot/jump_glr.py, at a threshold of 20 on these runs), and no alarm fires on "
          "the constant parameter of Tables 6-7 either, so there it was only a slower random "
          "walk.", "",
          "| case | diss. | EKF RMSE | x diss. | EKF MAE | diss. EKF RMSE | diss. EKF MAE = "
          "RMAE^2 | UKF RMSE | x diss. | UKF MAE | diss. UKF RMSE | diss. UKF MAE = RMAE^2 | "
          "EKF+detector RMSE | x better diss. | EKF+detector MAE |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def ratio(v, d):
        return "-" if not d else f"{v / d:.2f}"

    for ck in XU_CASES:
        t = xu["table"][ck[0]]
        d = ck[4] or {}
        best = min(d["ekf_rmse"], d["ukf_rmse"]) if d else None
        L.append(f"| {ck[0]} | {ck[3]} | {fmt(t['ekf']['rmse'])} | "
                 f"{ratio(t['ekf']['rmse'], d.get('ekf_rmse'))} | {fmt(t['ekf']['mae'])} | "
                 f"{fmt(d.get('ekf_rmse'))} | "
                 f"{fmt(d['ekf_rmae'] ** 2 if d else None)} | {fmt(t['ukf']['rmse'])} | "
                 f"{ratio(t['ukf']['rmse'], d.get('ukf_rmse'))} | {fmt(t['ukf']['mae'])} | "
                 f"{fmt(d.get('ukf_rmse'))} | {fmt(d['ukf_rmae'] ** 2 if d else None)} | "
                 f"{fmt(t['aekf']['rmse'])} | {ratio(t['aekf']['rmse'], best)} | "
                 f"{fmt(t['aekf']['mae'])} |")
    L += ["", "Figures: [Xu tracking, all eight cases (cf. Fig. 37-44)](xu_tracking.png); "
          "[noise sensitivity (cf. Fig. 46-48)](xu_noise.png); [the plain EKF against its "
          "fictitious noise, every table](xu_q_tradeoff.png).", ""]
    sw = xu["q_sweep"]
    diss = {ck[0]: ck[4] for ck in XU_CASES if ck[4]}

    def inband(c, q):
        r = sw[c][f"{q:g}"] / diss[c]["ekf_rmse"]
        return 1 / 1.5 <= r <= 1.5

    full = [q for q in XU_Q_SWEEP if all(inband(c, q) for c in sw)]
    L.append("- **The tuning trade-off** ([figure](xu_q_tradeoff.png), seed 0): the plain "
             "EKF's RMSE over the dissertation's at q = "
             + ", ".join(f"{q:g}" for q in XU_Q_SWEEP) + ": "
             + "; ".join(f"{c} " + "/".join(f"{sw[c][f'{q:g}'] / diss[c]['ekf_rmse']:.2f}"
                                           for q in XU_Q_SWEEP) for c in sw) + ". "
             + ("Every table is within a factor 1.5 at q = " + ", ".join(f"{q:g}" for q in full)
                + "." if full else
                "No q puts every table within a factor 1.5: the step to 0 (Table 8) wants a "
                "larger q than the large steps (Tables 10-11) allow. The dissertation's RMSE "
                "grows 26 times from the step of 0.122 (Table 8) to the step of 1.122 (Table "
                "10), nine times larger; a random walk's tracking error grows about in "
                "proportion to the step (ours "
                + f"{tb0['step_1']['ekf']['rmse'] / tb0['step_0']['ekf']['rmse']:.1f} times, "
                "EKF), so its large steps look slower, "
                "relative to its small ones, than any one q of a plain random walk gives on "
                "this rig. Those rows are left outside the band rather than fitted with a "
                "different rig per table."))
    sh = xu["shape"]
    dsh = sh["dissertation"]
    qs = sh["q_sweep"]
    L.append("- **Why no setup brings every row in band: the tables' shape** ([figure]"
             "(xu_step_shape.png)). The error per unit of step, RMSE / |step|, of the steps to "
             "0 and -0.244 (0.122), 1, 2 and 3 (Tables 8-12): the dissertation's EKF "
             + ", ".join(f"{dsh['ekf'][c]:.2f}" for c in XU_STEPS) + ", its UKF "
             + ", ".join(f"{dsh['ukf'][c]:.2f}" for c in XU_STEPS)
             + ": it tracked the small steps with about the error of Table 6's initial error "
             "and the large ones 2-3 times slower per unit (Table 10's over Table 8's: EKF "
             f"{dsh['ekf']['big_over_small']:.2f}, UKF {dsh['ukf']['big_over_small']:.2f}). "
             "Ours is flat: the plain EKF at q = "
             + ", ".join(f"{q}: {v['big_over_small']:.2f}" for q, v in qs.items())
             + " (seed 0), the UKF and the detector's filter "
             f"{sh['table']['ukf']['big_over_small']:.2f} and "
             f"{sh['table']['aekf']['big_over_small']:.2f}. A linear random-walk filter follows "
             "a step of any size in about the same time (Xu enters u' = Xu u linearly; only the "
             "product with u makes the filter nonlinear), so its error grows in proportion to "
             "the step. The information the rig gives (the excitation's amplitude, the sample "
             "rate, the run's length) scales both steps' transients alike and leaves this "
             "ratio (the plain EKF with the u reference's amplitude and the run's length "
             "scaled: " + "; ".join(f"{k} {v:.2f}" for k, v in sh["rig"].items())
             + "); q moves it the wrong way (a larger q helps the small step less than the "
             "large one). For Tables 8 and 10 to be within a factor 1.5 each, the ratio must "
             f"be within a factor 2.25 of the dissertation's, at least "
             f"{dsh['ekf']['big_over_small'] / 2.25:.2f} for the EKF (its Tables 8 and 10 out "
             "of band, opposite ways: 8 too large, 10-11 too small) and "
             f"{dsh['ukf']['big_over_small'] / 2.25:.2f} for the UKF (its Table 8 too large). "
             "The text gives no per-table setting (for Table 8: \"the settings that were used "
             "in past simulation were maintained\"); it says its EKF was sensitive to a "
             "cross-covariance term between Xu and u that its UKF ignored, whose value it does "
             "not give, and its EKF and UKF differ on the large steps by 1.4-1.5 times where "
             "ours, with the same q, agree to 1 %: its two filters were tuned apart in a way "
             "we cannot recover from the text.")
    tb = xu["table"]
    small = [ck[0] for ck in XU_CASES[:4]]
    big = ["step_1", "step_2", "step_3"]

    def within(fl):
        return [ck[3].split(",")[0] for ck in XU_CASES if ck[4]
                and 1 / 1.5 <= tb[ck[0]][fl]["rmse"] / ck[4][f"{fl}_rmse"] <= 1.5]

    for fl, name in (("ekf", "EKF"), ("ukf", "UKF")):
        w = within(fl)
        L.append(f"- **Plain {name}**, within a factor 1.5 of the dissertation's RMSE on "
                 f"{len(w)} of 7 tables ({', '.join(w) or 'none'}); ratios "
                 + ", ".join(f"{tb[ck[0]][fl]['rmse'] / ck[4][f'{fl}_rmse']:.2f}"
                             for ck in XU_CASES if ck[4]) + " (Tables 6-12).")
    L.append("- Large steps (Tables 10-12): RMSE EKF "
             + ", ".join(fmt(tb[c]["ekf"]["rmse"]) for c in big) + "; UKF "
             + ", ".join(fmt(tb[c]["ukf"]["rmse"]) for c in big) + "; EKF+detector "
             + ", ".join(fmt(tb[c]["aekf"]["rmse"]) for c in big)
             + " (to 1, 2, 3; the dissertation: EKF 0.61, 1.00, 1.34; UKF 0.44, 0.68, 0.88; "
             "half the better of the two: 0.22, 0.34, 0.44); final estimates EKF "
             + ", ".join(fmt(tb[c]["ekf"]["final"]) for c in big)
             + ", UKF " + ", ".join(fmt(tb[c]["ukf"]["final"]) for c in big)
             + ", EKF+detector " + ", ".join(fmt(tb[c]["aekf"]["final"]) for c in big)
             + ". No filter runs away. The dissertation's UKF tracked the large positive steps "
             "faster than its EKF; ours, with the same q, give nearly the same numbers (the "
             "only nonlinearity of this model is the product Xu u), so ours sit nearer the "
             "dissertation's UKF than its EKF.")
    L.append("- Small changes (Tables 6-9): RMSE EKF "
             + ", ".join(fmt(tb[c]["ekf"]["rmse"]) for c in small) + "; UKF "
             + ", ".join(fmt(tb[c]["ukf"]["rmse"]) for c in small) + "; EKF+detector "
             + ", ".join(fmt(tb[c]["aekf"]["rmse"]) for c in small)
             + " (the dissertation: EKF 0.022, 0.021, 0.024, 0.026; UKF 0.026, 0.031, 0.020, "
             "0.025). A bound on what a detector can give here: the EKF *told* when Xu steps "
             f"(q {qt['told']:g}, its Xu variance raised to {xu['told_to']:g} at the step) "
             "gets " + ", ".join(fmt(xu["told"][c]["rmse"]) for c in small)
             + ": where that is above the better of the dissertation's two, no detector on "
             "this rig reaches it; the information the rig's excitation and the 10 ft/s noise "
             "give sets the floor, and a richer excitation would lower every row at once "
             "(and speed up the large steps further, away from the dissertation's plain "
             "filters).")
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
          "5 seeds of 20 s for Xu) takes about 15-20 minutes on 2 workers (about 35 CPU-minutes, "
          "half of them in the 0.1 ms case); --quick uses 5 runs (1 at 100 Hz), skips "
          "the 0.1 ms case and runs one seed for Xu."]
    return L
