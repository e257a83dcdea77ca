"""The margin search of the report (gcs_tools.report.flights): the bisection, the early verdicts
of a margin run, and the same campaign on the local pool and on Ray (if installed)."""

from __future__ import annotations

import pytest

from gcs_tools.report import flights


def _search(b: flights.Bisection, survives) -> flights.Bisection:
    """Run a bisection against an outcome rule (the campaign's loop without the flights)."""
    while (v := b.next_value()) is not None:
        b.update(v, survives(v))
    return b


def test_bisection_brackets_the_threshold_to_its_tolerance():
    b = _search(flights.Bisection(1, "oracle", 1.0, 0.0, 4.0, 10, None, tol=0.25),
                lambda v: v <= 2.6)
    assert b.done and b.verified and b.bad_verified
    assert b.margin <= 2.6 < b.bad
    assert b.bad - b.margin <= 0.25
    assert b.probes[0] == (4.0, False)  # the extreme first


def test_bisection_that_survives_the_extreme_stops_there():
    b = _search(flights.Bisection(3, "oracle", 1.0, 0.644, 10.0, 10, None, tol=0.6),
                lambda v: True)
    assert b.probes == [(10.0, True)] and b.margin == 10.0 and not b.bad_verified


def test_log_scale_bisection_on_a_loss_of_effectiveness_factor():
    # smaller is worse: survives down to 0.03
    b = _search(flights.Bisection(4, "oracle", 1.0, 1.0, 0.01, 10, None, tol=0.15, log=True),
                lambda v: v >= 0.03)
    assert b.margin >= 0.03 > b.bad
    assert b.margin / b.bad <= 10 ** 0.15 + 1e-9


def test_a_search_seeded_with_the_ceiling_needs_two_probes_when_it_matches_it():
    rule = lambda v: v <= 2.6  # noqa: E731
    oracle = _search(flights.Bisection(1, "oracle", 1.0, 0.0, 4.0, 10, None, tol=0.25), rule)
    b = flights.Bisection(1, "fta-mpc", 1.0, 0.0, 4.0, 10, None, tol=0.25)
    b.seed_from(oracle)
    _search(b, rule)
    assert (b.margin, b.bad) == (oracle.margin, oracle.bad)
    assert len(b.probes) == 2 < len(oracle.probes)
    # and one that is worse than the ceiling still finds its own margin
    w = flights.Bisection(1, "mpc", 1.0, 0.0, 4.0, 10, None, tol=0.25)
    w.seed_from(oracle)
    _search(w, lambda v: v <= 1.1)
    assert w.margin <= 1.1 < w.bad and w.bad - w.margin <= 0.25


def _cell(rule_o, rule_f, case=2, tol=0.5, ok=0.0, bad=4.0, log=False):
    """One cell's oracle and fta-mpc searches to their tolerance (the fta-mpc's seeded with the
    oracle's bracket, as the campaign's), then refined by refine_to_line as the campaign does:
    refine() between rounds, each unfinished search advanced one probe by its rule."""
    from gcs_tools.report.flights.margins import refine_to_line

    o = _search(flights.Bisection(case, "oracle", 1.0, ok, bad, 6, None, tol=tol, log=log),
                rule_o)
    f = flights.Bisection(case, "fta-mpc", 1.0, ok, bad, 6, None, tol=tol, log=log)
    f.seed_from(o)
    _search(f, rule_f)
    refine = refine_to_line([o, f])
    before = (o.probes[:], f.probes[:])
    for _ in range(50):
        refine()
        moved = False
        for b, rule in ((o, rule_o), (f, rule_f)):
            if (v := b.next_value()) is not None:
                b.update(v, rule(v))
                moved = True
        if not moved:
            break
    return o, f, before


@pytest.mark.unit
def test_a_cell_straddling_the_line_is_searched_until_its_verdict_is_decided():
    from gcs_tools.report.flights.margins import line_verdict

    # fault case 2 at 1 m/s as flown (seed 1, steps of 1/16): the oracle survives Xu 3.3125
    # and crashes at 3.375, fta-mpc survives 2.75 and crashes at 2.8125. At the campaign's
    # 0.5 the brackets were 3.0-3.5 and 2.625-3.0: 75-114 %, either side of 90 %.
    rule_o, rule_f = (lambda v: v <= 3.3125), (lambda v: v <= 2.75)
    o, f, (o0, f0) = _cell(rule_o, rule_f)
    assert line_verdict(f, o).verdict == "short"
    assert o.probes[:len(o0)] == o0 and f.probes[:len(f0)] == f0  # refined, not redone
    assert len(o.probes) + len(f.probes) > len(o0) + len(f0)
    v = line_verdict(f, o)
    assert v.lo <= 2.75 / 3.3125 <= v.hi < 0.9  # the true ratio, 83 %, inside the bounds


@pytest.mark.unit
def test_equal_margins_are_refined_to_met_and_a_decided_cell_is_left_alone():
    from gcs_tools.report.flights.margins import line_verdict

    o, f, (o0, f0) = _cell(lambda v: v <= 2.6, lambda v: v <= 2.6)
    assert line_verdict(f, o).verdict == "met"
    assert f.bad - f.margin < 0.5 or o.bad - o.margin < 0.5  # at 0.5 it was open: 83-120 %
    # both survive the extreme: met at once, nothing flown beyond the two probes of 4.0
    o, f, (o0, f0) = _cell(lambda v: True, lambda v: True)
    assert (o.probes, f.probes) == ([(4.0, True)], [(4.0, True)])
    assert line_verdict(f, o).verdict == "met"
    # far short: decided by the first brackets, no further probe
    o, f, (o0, f0) = _cell(lambda v: v <= 3.9, lambda v: v <= 1.1)
    assert (o.probes, f.probes) == (o0, f0) and line_verdict(f, o).verdict == "short"


@pytest.mark.unit
def test_refinement_stops_at_its_finest_step_and_the_loss_factor_compares_losses():
    from gcs_tools.report.flights.cases import REFINE_TOL_FRACTION
    from gcs_tools.report.flights.margins import line_verdict, verdict_of

    # exactly on the line (2.7 = 90 % of 3.0): undecidable at any resolution; both brackets
    # refined down to REFINE_TOL_FRACTION of the tolerance, and no finer
    o, f, _ = _cell(lambda v: v <= 3.0, lambda v: v <= 2.7)
    assert line_verdict(f, o).verdict == "open"
    for b in (o, f):
        assert REFINE_TOL_FRACTION * 0.5 / 2 < b.width <= REFINE_TOL_FRACTION * 0.5 + 1e-12
    # the collective (case 4, smaller is worse): a factor 0.1 is a 90 % loss, 0.01 a 99 % one
    assert verdict_of(4, (0.1, 0.05, True), (0.01, 0.01, False)).verdict == "met"
    assert verdict_of(4, (0.5, 0.4, True), (0.01, 0.01, False)).verdict == "short"


def test_margin_runs_end_when_their_outcome_is_certain():
    # case 1 at 3 m/s: the oracle completes Xu = 0.5 (a watched run flies it to the end, the
    # same flight as an unwatched one) and crashes Xu = 4; the standard MPC leaves the 5 m
    # corridor with Xu = 1.2 and is failed there, before it crashes (with probing held back
    # beyond 15 deg of tilt, CoreConfig.probe_max_tilt_rad: at 1.3-1.5 and 1.8 it crashes first
    # inside the corridor, at 1.6 it leaves it; before, 1.3 left it; which way a run near the
    # edge goes moves with any change of the filter or the controller)
    jobs = [flights.Job("fault-case-1", "oracle", speed_mps=3.0, fault_value=0.5, watch=True),
            flights.Job("fault-case-1", "oracle", speed_mps=3.0, fault_value=0.5),
            flights.Job("fault-case-1", "oracle", speed_mps=3.0, fault_value=4.0, watch=True),
            flights.Job("fault-case-1", "mpc", speed_mps=3.0, fault_value=1.2, watch=True)]
    watched, full, crash, left = flights.run_jobs(jobs, workers=2)
    assert watched["stopped"] is None and watched["completed"] and flights.survived(watched)
    assert (watched["sim_s"], watched["rms_path_error_m"]) == (full["sim_s"],
                                                               full["rms_path_error_m"])
    assert crash["crashed"] and not flights.survived(crash)
    assert left["stopped"].startswith("failed: left the 5 m corridor")
    assert not left["crashed"] and not flights.survived(left)


def _tiny_campaign():
    jobs = [flights.Job("stability-1", "fta-mpc", duration_s=4.0),
            flights.Job("fault-case-1", "oracle", speed_mps=3.0, fault_value=4.0, watch=True)]
    bis = [flights.Bisection(1, c, 3.0, 0.0, 4.0, 1, 2.0) for c in ("oracle", "mpc")]
    return jobs, bis


def _strip(m: dict) -> dict:
    return {k: v for k, v in m.items() if k != "wall_s"}


def test_the_campaign_on_ray_gives_the_local_results():
    pytest.importorskip("ray")
    results = {}
    for name in ("local", "ray"):
        jobs, bis = _tiny_campaign()
        be = flights.make_backend(name, workers=2)
        try:
            assert be.name == name
            res = flights.campaign(bis, be, jobs, ceiling=flights.oracle_ceiling(bis))
        finally:
            be.close()
        results[name] = ([_strip(m) for m in res.flights],
                         [(b.probes, b.outcomes, b.margin) for b in res.bisections])
    assert results["ray"] == results["local"]
    flown, searches = results["local"]
    assert flown[1]["crashed"] and len(searches) == 2


def test_report_command_offers_the_backends():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "report", "--help"],
                         capture_output=True, text=True, check=True).stdout
    for opt in ("--backend", "{local,ray}", "--ray-address", "--budget-min", "--quick"):
        assert opt in out


@pytest.mark.unit
def test_the_margins_part_tabulates_hand_run_searches(tmp_path):
    from gcs_tools.report.flights import experiments

    rule = {"oracle": 2.6, "fta-mpc": 2.6, "mpc": 1.1}
    bis = [flights.Bisection(1, c, 1.0, 0.0, 4.0, 10, None, tol=0.5) for c in rule]
    for b in bis:
        _search(b, lambda v, c=b.controller: v <= rule[c])
    part = experiments.margins(tmp_path, flights.CampaignResult([], bis, [], [], 0), [1.0], False)
    rows = {r["controller"]: r for r in part.numbers["margins"]}
    assert rows["mpc"]["margin"] <= 1.1 < rows["mpc"]["bracket_bad"]
    (line,) = [x for x in part.md if x.startswith("| 1: ")]
    cells = [c.strip() for c in line.split("|")[3:8]]  # fta-mpc, mpc, oracle, diss., ratio
    assert cells[1] == f"{rows['mpc']['margin']:.3g} (fails {rows['mpc']['bracket_bad']:.3g})"
    # fta-mpc's bracket is the oracle's (2.5, fails 3.0): 83-120 %, straddling the line
    assert cells[4] == "undecided (83%-120%)"
    assert any("at >= 90% of the oracle's margin in 0 of 1 cells" in x for x in part.md)
    assert (tmp_path / "flights_margins.csv").stat().st_size > 0
