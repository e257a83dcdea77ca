"""The report's flight experiments (gcs_tools.report.flights), --quick: files and headline numbers.

One quick run a session (tests/conftest.py's ``quick_flights``, about 2 minutes on two cores)
feeds every test here and test_scenarios.py's checks of the same flights.
"""

from __future__ import annotations

import json

import pytest

from gcs_tools.report import Section, flights

# one worker runs the whole module (and test_scenarios.py's users of the same run): its quick
# report is built once, not once per worker; about 2 minutes on two idle cores, several times
# that when the machine is shared (hence the timeout)
pytestmark = [pytest.mark.xdist_group("report-flights"), pytest.mark.timeout(1200)]


@pytest.fixture(scope="module")
def section(quick_flights):
    out, s, _ = quick_flights
    return out, s


def test_files_exist_and_are_not_empty(section):
    out, s = section
    assert isinstance(s, Section)
    assert s.title == "Flight experiments (chapter 6)"
    assert s.files
    for f in s.files:
        assert (out / f).is_file(), f
        assert (out / f).stat().st_size > 0, f
    for f in ("flights_nominal_3d.png", "flights_stability.png", "flights_margins.png",
              "flights_margins.csv", "flights.json"):
        assert f in s.files
    data = json.loads((out / "flights.json").read_text())
    assert data["margins"] and data["fault_cases"]


def test_markdown_links_the_figures_and_cites_the_dissertation(section):
    out, s = section
    for f in s.files:
        if f.endswith(".png"):
            assert f"({f})" in s.markdown, f
    for ref in ("figures 52-56", "6.2", "figures 60-64", "6.4", "6.3"):
        assert ref in s.markdown


def test_nominal_and_stability(section):
    _, s = section
    for r in s.numbers["nominal"]:
        assert r["completed"] and not r["crashed"], r
    for r in s.numbers["stability"]:
        assert not r["crashed"] and r["final_output_error"] < 0.5, r


def test_fta_mpc_completes_its_fault_cases_and_mpc_crashes_case_3(section):
    _, s = section
    rows = s.numbers["fault_cases"]
    fta = [r for r in rows if r["controller"] == "fta-mpc"]
    assert fta
    for r in fta:
        assert r["completed"] and not r["crashed"], r
    mpc3 = [r for r in rows if r["controller"] == "mpc" and r["case"] == 3]
    assert mpc3 and mpc3[0]["crashed"]


def test_fta_mpc_margin_on_xu_at_low_speed_is_at_least_the_mpc(section):
    _, s = section
    m = {(r["controller"]): r for r in s.numbers["margins"] if r["case"] == 1}
    assert m["fta-mpc"]["speed_mps"] <= 0.5
    assert m["fta-mpc"]["margin"] >= m["mpc"]["margin"]
    assert m["fta-mpc"]["verified"]
    # the dissertation's case 1 (Xu to 3.0) is within fta-mpc's margin at this speed
    assert m["fta-mpc"]["margin"] >= 3.0


def test_a_margin_job_is_reproducible(section):
    _, s = section
    r = next(r for r in s.numbers["margins"] if r["case"] == 1 and r["controller"] == "fta-mpc")
    value, ok = json.loads(r["probes"])[0]
    b = flights.Bisection(1, "fta-mpc", r["speed_mps"], 0.0, 4.0, 0, r["window_s"])
    job = b.job(value)
    a, c = flights.run_jobs([job, job], workers=2)  # in two processes at once
    for m in (a, c):
        m.pop("wall_s")
    assert a == c
    assert flights.survived(a) == ok  # the same outcome as inside the bisection


def test_the_h_infinity_comparison_is_flown_and_its_design_stated(section):
    # Given the quick report's nominal, passive-robustness and Xu-sweep flights
    _, s = section
    d = s.numbers["hinf_design"]
    # Then the design's margin is stated in the text, beside the dissertation's finding
    assert 0.0 < d["epsilon"] < d["epsilon_max"] < 1.0
    assert f"epsilon_max = {d['epsilon_max']:.3f}" in s.markdown
    assert "LQI baseline stands in" not in s.markdown
    nom = {r["controller"]: r for r in s.numbers["nominal"]}
    assert {"hinf", "mpc", "baseline"} <= set(nom)
    # 6.1: the MPC tracks the double circle better than the H-infinity controller
    assert nom["mpc"]["rms_path_error_m"] < nom["hinf"]["rms_path_error_m"]
    # 6.3: the sweep has both controllers at every Xu, the passive flight's 0.3 first
    sweep = s.numbers["xu_sweep"]
    xus = sorted({r["xu"] for r in sweep})
    assert xus[0] == 0.3 and len(xus) >= 3
    for xu in xus:
        assert {r["controller"] for r in sweep if r["xu"] == xu} == {"mpc", "hinf"}
    assert "flights_xu_sweep.png" in s.files
