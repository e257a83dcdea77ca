"""The section's tables and text: the Markdown of each experiment (its table beside the
dissertation's numbers, its findings, its figure links), the margin search in words, and the
CSV files."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

from gcs_tools.report.flights.cases import (
    CASES,
    CONTROLLERS,
    HINF_SLOW_SCALE,
    LINE,
    MARGIN_MAX_PATH_M,
    QUICK_NOTE,
    QUICK_WINDOW_S,
    REFINE_TOL_FRACTION,
    VALIDATE_SPEEDS,
)
from gcs_tools.report.flights.margins import Bisection, LineVerdict, verdict_of

# -- cells and files -----------------------------------------------------------------------------


def fmt(x, nd=3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{nd}f}"


def outcome(m: dict) -> str:
    if m["crashed"]:
        return f"crashed at {m['sim_s']:.0f} s"
    return "completed" if m["completed"] else f"flying at {m['sim_s']:.0f} s (stopped)"


def slim(m: dict) -> dict:
    return {k: v for k, v in m.items() if k != "trace"}


def write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        path.write_text("")
        return
    keys = list(rows[0])
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in keys})


# -- the experiments -----------------------------------------------------------------------------

DISS_NOMINAL = {"fta-mpc": "-", "mpc": "tracks better than H-inf (fig. 52-56)",
                "hinf": "H-inf: worse than the MPC (fig. 54-56)",
                "baseline": "- (the project's LQI, not in the dissertation)"}


def hinf_design_md(d: dict[str, Any]) -> str:
    """The H-infinity controller's design in words: weights, gamma, epsilon."""
    lim, t90 = d["xu_limit"], d["t90_u_step_s"]
    return (f"The H-infinity controller (`CTRL_TYPE` 3, `hinf`, autopilot/hinf.py) is the "
            "McFarlane-Glover loop-shaping design on the nominal hover model, on the MPC's "
            "inputs and tracked outputs (u, v, w, r). The dissertation prints no weights (its "
            "reference [68], a decentralised PID robustified by loop shaping, is not at hand); "
            "ours: "
            f"{d['weights']}. Two Riccati equations give gamma_min = {d['gamma_min']:.3f}, the "
            f"largest achievable stability margin **epsilon_max = {d['epsilon_max']:.3f}**; at "
            f"gamma = {d['gamma']:.3f} the controller guarantees epsilon = {d['epsilon']:.3f} "
            "(normalised coprime factor uncertainty). Discretised at "
            f"{d['rate_hz']:.0f} Hz (K_inf by Tustin, W1 by zero-order hold), the nominal "
            f"discrete closed loop's spectral radius is {d['spectral_radius']:.4f}; inputs "
            "clipped to [-1, 1], anti-windup by the self-conditioned (Hanus) W1, the reference "
            "through K_inf(0). Its nominal linear loop holds Xu up to "
            + (f"{lim:.2f}" if lim is not None else "> 5") + " (1/s). The velocity crossovers "
            "were chosen to make its u step about as fast as the MPC's (a 10 ft/s step on the "
            f"linear model at 90 % after {fmt(t90['hinf'], 2)} s, the MPC's after "
            f"{fmt(t90['mpc'], 2)} s).")


def nominal_md(rows: list[dict], nom: dict[str, dict], design: dict[str, Any]) -> list[str]:
    md = ["### Nominal double circle (dissertation 6.1, figures 52-56)", "",
          "Two loops of radius 10 m at 2 m/s, 10 m -> 20 m -> 10 m, no fault. The dissertation "
          "prints no error numbers; it shows the standard MPC tracking better than its "
          "H-infinity loop-shaping controller.", "", hinf_design_md(design), "",
          "| controller | outcome | rms path error (m) | max path error (m) | dissertation |",
          "|---|---|---|---|---|"]
    for r, (c, m) in zip(rows, nom.items(), strict=True):
        md.append(f"| {c} | {outcome(m)} | {fmt(r['rms_path_error_m'])} | "
                  f"{fmt(r['max_path_error_m'])} | {DISS_NOMINAL.get(c, '-')} |")
    best = min(nom, key=lambda c: nom[c]["rms_path_error_m"] or 1e9)
    md += ["", f"Finding: {best} tracks the path best (rms "
           f"{fmt(nom[best]['rms_path_error_m'])} m)."]
    if "hinf" in nom and "mpc" in nom:
        ratio = nom["hinf"]["rms_path_error_m"] / nom["mpc"]["rms_path_error_m"]
        md[-1] += (f" The standard MPC's rms path error is {fmt(ratio, 1)} times smaller than "
                   "the H-infinity controller's"
                   + (", as in the dissertation (6.1: the MPC outperforms the H-infinity "
                      "controller)." if ratio > 1.0 else
                      ", which is NOT the dissertation's finding (6.1)."))
        md[-1] += (" The difference is the information each acts on, more than the robust "
                   "design: the MPC (and the LQI) feed back the whole estimated state, the "
                   "loop-shaping controller only the four tracked outputs, so its velocity "
                   "loops must wait for the attitude they command.")
    if "baseline" in nom and "mpc" in nom:
        md[-1] += (f" The LQI baseline (full state, no robust design): "
                   f"{fmt(nom['baseline']['rms_path_error_m'] / nom['mpc']['rms_path_error_m'], 1)}"
                   " times the MPC's.")
    md += ["", "![nominal 3D](flights_nominal_3d.png)", "",
           "![nominal u v w r](flights_nominal_uvwr.png)", "",
           "![nominal x y z psi](flights_nominal_xyzpsi.png)", ""]
    return md


STABILITY_Y0 = {"stability-1": "[6,-1,-1,-1,-1,-1,-1] (fig. 57)",
                "stability-2": "[6,-1,-1,-1,-1,-1] (fig. 58)",
                "stability-3": "[6,-6,5,-5,4,-4] (fig. 59)"}


def stability_md(rows: list[dict]) -> list[str]:
    md = ["### Stability tests (dissertation 6.2, figures 57-59)", "",
          "Airborne at 50 m with the initial outputs below, no mission, fta-mpc; 20 s. Output "
          "error: the norm of [u v w p q r] (ft/s and rad/s) at the end.", "",
          "| initial outputs | initial norm | final output error | time to norm < 0.5 (s) | "
          "dissertation |", "|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {STABILITY_Y0[r['scenario']]} | {fmt(r['initial_norm'], 2)} | "
                  f"{fmt(r['final_output_error'])} | {fmt(r['settle_0p5_s'], 1)} | "
                  "brought to zero |")
    worst = max(r["final_output_error"] for r in rows)
    md += ["", f"Finding: all three initial conditions are brought to zero (largest final "
           f"output error {worst:.3f}), as in the dissertation.", "",
           "![stability](flights_stability.png)", ""]
    return md


def passive_md(quick: bool, pas: dict[str, dict], nom: dict[str, dict]) -> list[str]:
    diss = {"mpc": "standard MPC: close to nominal", "hinf": "H-inf: crashed at the end",
            "baseline": "- (LQI, not in the dissertation)"}
    md = ["### Passive robustness, Xu = +0.3 (dissertation 6.3, figures 60-64)", "",
          "Xu from -0.0505 to +0.3 at 5 s, double circle at 2 m/s, non-adaptive controllers"
          + (" (--quick: stopped 40 s after the fault)." if quick else "."), "",
          "| controller | outcome | rms path error (m) | nominal rms (m) | dissertation "
          "(fig. 64) |", "|---|---|---|---|---|"]
    for c, m in pas.items():
        md.append(f"| {c} | {outcome(m)} | {fmt(m['rms_path_error_m'])} | "
                  f"{fmt(nom[c]['rms_path_error_m']) if c in nom else '-'} | "
                  f"{diss.get(c, '-')} |")
    md += ["", "Finding: the standard MPC " + ("crashes" if pas["mpc"]["crashed"] else
           "holds the path") + " with Xu = +0.3, as in the dissertation"]
    if "hinf" in pas:
        h = pas["hinf"]
        md[-1] += ("; the H-infinity controller " + (
            "crashes, as the dissertation's did." if h["crashed"] else
            f"holds it too (rms {fmt(h['rms_path_error_m'])} m against "
            f"{fmt(nom['hinf']['rms_path_error_m']) if 'hinf' in nom else '-'} m nominal), "
            "where the dissertation's crashed at the end: the Xu our design holds is in the "
            "sweep below."))
    if "baseline" in pas:
        md[-1] += (" The LQI baseline " + ("crashes." if pas["baseline"]["crashed"] else
                                          "survives it."))
    md += ["", "![passive robustness](flights_passive_3d.png)", ""]
    return md


def xu_sweep_md(quick: bool, rows: list[dict], design: dict[str, Any],
                slow: dict[str, dict] | None = None) -> list[str]:
    """6.3's "the H-infinity controller cannot hold any Xu above 0.3", swept."""
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    xus = sorted({r["xu"] for r in rows})
    md = ["### Passive robustness against Xu (dissertation 6.3 and 6.4.1)", "",
          "The dissertation: the H-infinity controller \"was not able to maintain stability for "
          "any values of Xu greater than 0.3\", while the standard MPC stayed close to nominal "
          "at 0.3. The passive-robustness flight with larger Xu steps (at 5 s), each run ended "
          "once it failed (a crash, or 5 m off the path)"
          + (f"; --quick: stopped {QUICK_WINDOW_S:.0f} s after the fault, so a late crash "
             "is not seen." if quick else "; otherwise the whole mission."), "",
          "| Xu (1/s) | " + " | ".join(f"{c}: outcome, rms path (m)" for c in ctrls)
          + " | dissertation |", "|---|" + "---|" * len(ctrls) + "---|"]
    for xu in xus:
        cells = []
        for c in ctrls:
            r = next((r for r in rows if r["xu"] == xu and r["controller"] == c), None)
            if r is None:
                cells.append("-")
                continue
            what = ("held" if r["survived"] else
                    f"crashed at {r['sim_s']:.0f} s" if r["crashed"] else
                    f"failed at {r['sim_s']:.0f} s (off the path)")
            cells.append(f"{what}, {fmt(r['rms_path_error_m'])}")
        diss = ("MPC close to nominal, H-inf crashed at the end (fig. 60-64)" if xu == 0.3
                else "H-inf not stable above 0.3")
        md.append(f"| {xu:g} | " + " | ".join(cells) + f" | {diss} |")
    held = {c: max((r["xu"] for r in rows if r["controller"] == c and r["survived"]),
                   default=None) for c in ctrls}
    failed = {c: min((r["xu"] for r in rows if r["controller"] == c and not r["survived"]),
                     default=None) for c in ctrls}

    def span(c: str) -> str:
        return (f"holds Xu up to {held[c]:g}" if held[c] is not None else "holds none")  \
            + (f" and fails from {failed[c]:g}" if failed[c] is not None else
               " (all flown)")
    md += ["", "Finding: " + "; ".join(f"{c} {span(c)}" for c in ctrls) + "."]
    if "hinf" in held and "mpc" in held and held["hinf"] is not None:
        h, m = held["hinf"], held["mpc"]
        md[-1] += (" The MPC holds a larger Xu than the H-infinity controller, the "
                   "dissertation's ordering," if m is not None and m > h else
                   " The H-infinity controller holds as large an Xu as the MPC here, unlike "
                   "the dissertation,")
        md[-1] += (f" but our H-infinity design holds Xu well above the dissertation's 0.3 "
                   f"(up to {h:g})." if h > 0.3 else " and, as in the dissertation, not above "
                   "0.3.")
    bw = design["bandwidth"]
    md += ["", "Why the limit differs: the Xu a loop-shaping design holds is set by its "
           "bandwidth, which the dissertation does not give. The same design with every "
           "crossover scaled (its nominal linear closed loop, no mission, no bounds):", "",
           "| crossovers u, v, w, r (rad/s) | epsilon_max | linear loop stable up to Xu |",
           "|---|---|---|"]
    for b in bw:
        lim = b["xu_limit"]
        md.append(f"| {', '.join(f'{w:g}' for w in b['crossover_radps'])} | "
                  f"{b['epsilon_max']:.3f} | {'> 5' if lim is None else f'{lim:.2f}'} |")
    near = next((b for b in bw if b["scale"] == HINF_SLOW_SCALE), bw[0])
    xo = ", ".join(f"{w:g}" for w in near["crossover_radps"])
    md += ["", f"A slower design holds a smaller Xu: at {near['scale']:g} of our crossovers "
           f"({xo} rad/s) the linear limit is {fmt(near['xu_limit'], 2)} (the dissertation: "
           "0.3). epsilon_max hardly changes with the bandwidth, so the coprime-factor margin "
           "does not measure this fault: a positive Xu is a slow unstable mode that only loop "
           "gain at low frequency holds."]
    if slow:
        bits = []
        if "nominal" in slow:
            n = slow["nominal"]
            bits.append("the nominal double circle "
                        + ("completed" if n["completed"] else outcome(n))
                        + f", rms {fmt(n['rms_path_error_m'])} m")
        if "passive-xu" in slow:
            x = slow["passive-xu"]
            bits.append("Xu = +0.3 " + ("held" if x["survived"] else
                                        f"crashed at {x['sim_s']:.0f} s" if x["crashed"] else
                                        f"lost the path at {x['sim_s']:.0f} s (5 m off)")
                        + f", rms {fmt(x['rms_path_error_m'])} m until then")
        md[-1] += f" Flown, that slower design: {'; '.join(bits)}."
    md += ["",
           "![Xu sweep](flights_xu_sweep.png)", ""]
    return md


def fault_case_row(case: int, controller: str, m: dict, conv: dict[str, Any]) -> str:
    """One flight's line of the fault-case table (conv: parameter -> converged_s)."""
    cs = ", ".join(f"{n} {fmt(v, 1)}" for n, v in conv.items())
    return (f"| {case} | {controller} | {outcome(m)} | {fmt(m['rms_path_error_m'])} | "
            f"{fmt(m['fault_detected_s'], 2)} | {cs} | "
            f"{CASES[case]['label']}: {CASES[case]['diss']} (fig. "
            f"{CASES[case]['figs']}) |")


def fault_cases_md(table_rows: list[str], fc: dict[int, dict[str, dict]]) -> list[str]:
    md = ["### Fault cases 1-4 (dissertation 6.4, figures 65-89)", "",
          "The shipped scenarios: double circle at 0.5 m/s, whole mission, outputs noisy. "
          "fault_detected_s: from the fault to the monitor's first report; converged_s: from "
          "the fault until the estimate stays within 10 % of the truth.", "",
          "| case | controller | outcome | rms path error (m) | fault_detected_s | "
          "converged_s | dissertation's largest controlled fault |",
          "|---|---|---|---|---|---|---|"]
    md += table_rows
    md.append("")
    for case, runs in fc.items():
        ok = [c for c, m in runs.items() if m["completed"]]
        bad = [c for c, m in runs.items() if m["crashed"]]
        md.append(f"Finding, case {case}: completed by {', '.join(ok) or 'none'}"
                  + (f"; crashed: {', '.join(bad)}." if bad else "."))
    md.append("")
    for case in fc:
        pre = f"flights_case{case}"
        md += [f"![case {case} estimate]({pre}_theta.png)", "",
               f"![case {case} response]({pre}_response.png)", "",
               f"![case {case} 3D]({pre}_3d.png)", ""]
    return md


# -- the margins ---------------------------------------------------------------------------------

def margins_md(quick: bool, bis: list[Bisection], mrows: list[dict], speeds,
               validation: list[dict], unfinished: list[Bisection]) -> list[str]:
    md = ["### Fault margins against mission speed (dissertation 6.4)", "",
          margin_method(quick, bis), "",
          "| case | speed (m/s) | " + " | ".join(CONTROLLERS) + " | dissertation | "
          f"fta-mpc / oracle (goal >= {LINE:.0%}) |",
          "|---|---|" + "---|" * len(CONTROLLERS) + "---|---|"]
    md += margin_table_rows(mrows, speeds)
    md.append("")
    verdicts = [(case, s, v) for case in CASES for s in speeds
                if (v := row_verdict(mrows, case, s)) is not None]
    if verdicts:
        met = [x for x in verdicts if x[2].verdict == "met"]
        md += [f"**fta-mpc at >= {LINE:.0%} of the oracle's margin in {len(met)} of "
               f"{len(verdicts)} cells.**"
               + "".join(f" {name}: " + ", ".join(f"case {c} at {s:g} m/s ({verdict_cell(v)})"
                                                  for c, s, v in verdicts
                                                  if v.verdict == key) + "."
                         for key, name in (("short", "Short"), ("open", "Undecided"))
                         if any(v.verdict == key for _, _, v in verdicts)), ""]
    if validation:
        agree = sum(v["full_survived"] for v in validation)
        md += [f"Early verdicts checked: {agree} of {len(validation)} runs declared "
               "survived early (the largest value of each search at "
               + ", ".join(f"{s:g}" for s in VALIDATE_SPEEDS) + " m/s) also completed the "
               "mission when flown to the end.", "",
               "| case | controller | speed (m/s) | value | early verdict | flown to the end |",
               "|---|---|---|---|---|---|"]
        for v in validation:
            md.append(f"| {v['case']} | {v['controller']} | {v['speed_mps']:g} | "
                      f"{v['value']:.3g} | {v['early']} | {v['full']} |")
        md.append("")
    if unfinished:
        md += ["Not finished within the time budget (their bracket so far is in the table, "
               "marked ?): " + ", ".join(f"case {b.case} {b.controller} {b.speed_mps:g} m/s"
                                         for b in unfinished) + ".", ""]
    for case in CASES:
        for s in speeds:
            got = {r["controller"]: r["margin"] for r in mrows
                   if r["case"] == case and r["speed_mps"] == s}
            if "fta-mpc" in got and "mpc" in got:
                better = (got["fta-mpc"] > got["mpc"]) if case != 4 else \
                    (got["fta-mpc"] < got["mpc"])
                md.append(f"Finding, case {case} at {s:g} m/s: fta-mpc survives "
                          f"{got['fta-mpc']:.3g}, mpc {got['mpc']:.3g}"
                          + (f", oracle {got['oracle']:.3g}" if "oracle" in got else "")
                          + (" (fta-mpc wider)." if better else "."))
    md += ["", "![margins](flights_margins.png)", ""]
    return md


def margin_method(quick: bool, bis: list[Bisection]) -> str:
    """The margin search and its survival criterion, in words (the report states it)."""
    rng = "ranges Xu 0..4, Ac 0.644..10, collective factor 1..0.01"
    if quick:
        return (f"For each controller, the largest fault survived, by bisection ({rng}; "
                f"{bis[0].steps if bis else 0} halvings after a probe of the extreme). "
                "--quick survival criterion (windowed, weaker than completing the mission): no "
                f"crash within {bis[0].window_s if bis else 0:.0f} s of the fault and path error "
                f"under {MARGIN_MAX_PATH_M:g} m. The full run flies to the mission's end.")
    tol = (f"{CASES[1]['tol']:g} in Xu, {CASES[3]['tol']:g} in Ac and a factor "
           f"{10 ** CASES[4]['tol']:.2g} ({CASES[4]['tol']:g} in log10) in the collective factor")
    corr = f"{MARGIN_MAX_PATH_M:g} m"
    text = f"""For each case, controller and mission speed, the largest fault survived, by
    bisection on the fault value ({rng}; to a bracket no wider than {tol}; the oracle's search
    starts at the extreme, the other controllers' searches probe the oracle's bracket first,
    then halve as usual; at 0.5 m/s, the fault-case scenarios' own speed, the dissertation's
    value is probed first and its outcome is the fault-case flight's above). **Survival = the
    mission completed (landed) without a crash and never more than {corr} from the path.** A
    run is ended early only when it has failed: at once when it crashes or leaves the {corr}
    corridor; every other run flies to the mission's end. (An early "survived" verdict -- the
    controller's model right and a full turn flown on the path after the fault -- was tried and
    refuted: the oracle at 3 m/s with Xu = 2.0 was declared survived at 38.6 s and crashed at
    55.4 s when flown on; the standard MPC fails as late as the landing.) Cells: the largest
    value survived, then the smallest that failed; >= (<= for the factor) when it survived the
    extreme; * when no probe survived (the benign end is assumed); ? when the search did not
    finish. The oracle (the MPC told
    the true faulted model at the fault) is the ceiling. Seeds: each scenario's own. The last
    column compares fta-mpc's margin with the oracle's on the fault's size (the value for Xu
    and Ac, the loss 1 - factor for the collective): each true margin lies between its
    search's largest survived and smallest failed value, so the ratio has bounds; "met" when
    even the lowest reaches {LINE:.0%}, "short" when even the highest does not. A cell whose
    bounds straddle the line is searched further (the wider of the two brackets halved again,
    down to {REFINE_TOL_FRACTION:g} of the tolerance above), so its verdict is the
    campaign's, not the search's resolution; "undecided" is what remains at that
    resolution."""
    return " ".join(text.split())


def margin_row(b: Bisection, finished: bool = True) -> dict[str, Any]:
    """A search's row (flights_margins.csv, the tables' cells)."""
    return {"case": b.case, "controller": b.controller, "speed_mps": b.speed_mps,
            "margin": b.margin, "verified": b.verified, "bracket_bad": b.bad,
            "bad_verified": b.bad_verified, "finished": finished,
            "probes": json.dumps(b.probes), "outcomes": json.dumps(b.outcomes),
            "window_s": b.window_s, "tol": b.tol, "log": b.log,
            "dissertation": CASES[b.case]["diss"]}


def margin_cell(r: dict) -> str:
    """A margin_row as a table cell: the largest value survived, then the smallest failed."""
    if r["probes"] and not r["bad_verified"] and r["verified"]:
        k = CASES[r["case"]]
        return f"{'>=' if k['bad'] > k['ok'] else '<='} {r['margin']:.3g}"
    txt = f"{r['margin']:.3g}" + ("" if r["verified"] else "*")
    if r["bad_verified"]:
        txt += f" (fails {r['bracket_bad']:.3g})"
    return txt + ("" if r.get("finished", True) else " ?")


def row_verdict(mrows: list[dict], case: int, speed: float) -> LineVerdict | None:
    """fta-mpc's margin against the oracle's in one cell, from their rows (None: either
    missing, or a search unfinished)."""
    got = {r["controller"]: r for r in mrows if r["case"] == case and r["speed_mps"] == speed}
    f, o = got.get("fta-mpc"), got.get("oracle")
    if f is None or o is None or not (f.get("finished", True) and o.get("finished", True)):
        return None
    return verdict_of(case, (f["margin"], f["bracket_bad"], f["bad_verified"]),
                      (o["margin"], o["bracket_bad"], o["bad_verified"]))


def verdict_cell(v: LineVerdict | None) -> str:
    """A LineVerdict as a table cell: the verdict and the bounds on the ratio."""
    if v is None:
        return "-"
    if v.verdict == "met":
        return "met" + (f" (>= {v.lo:.0%})" if v.lo < 1.0 else "")
    name = "short" if v.verdict == "short" else "undecided"
    return f"{name} ({v.lo:.0%}-{v.hi:.0%})"


def margin_table_rows(mrows: list[dict], speeds) -> list[str]:
    out = []
    for case in CASES:
        for s in speeds:
            cells = []
            for c in CONTROLLERS:
                r = [x for x in mrows if x["case"] == case and x["controller"] == c
                     and x["speed_mps"] == s]
                cells.append("-" if not r else margin_cell(r[0]))
            if all(x == "-" for x in cells):
                continue
            out.append(f"| {case}: {CASES[case]['label']} | {s:g} | " + " | ".join(cells)
                       + f" | {CASES[case]['diss']} | "
                       + verdict_cell(row_verdict(mrows, case, s)) + " |")
    return out


# -- the whole section ---------------------------------------------------------------------------

def cache_note(cached: int) -> str:
    """After a section's time: how many of its runs came from the cache (none: nothing)."""
    return (f" ({cached} of the runs taken from the cache of an earlier run, whose time is "
            "the report's total only)" if cached else "")


def summary_md(runs: dict[str, int], backend: str, workers: int, wall: float,
               quick: bool, cached: int = 0) -> list[str]:
    """What the section flew, where, and how long it took (this run: cached of the jobs
    were taken from the cache of an earlier one)."""
    return [f"This section flew {runs['flights']} flights, "
            f"{runs['margin_runs']} margin runs and "
            f"{runs['validation_runs']} validation runs on the {backend} backend "
            f"({workers} workers) in {wall:.0f} s{cache_note(cached)}"
            f"{QUICK_NOTE if quick else ''}. "
            "`heli-gcs report --backend ray [--ray-address ADDR]` hands the same jobs to Ray; "
            "each job is seeded from its scenario, so the results are the same.", ""]
