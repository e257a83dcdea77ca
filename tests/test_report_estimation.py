"""The estimation part of the report (gcs_tools.report.estimation), in --quick mode.

One quick run (module-scoped) and checks on its files and headline numbers. Assertions are on
errors and evaluation counts only, never on wall-clock times.
"""

from __future__ import annotations

import math

import pytest

from gcs_tools.report import Section
from gcs_tools.report import estimation as est

# one worker runs the whole module: its quick report is built once, not once per worker
pytestmark = pytest.mark.xdist_group("report-estimation")


@pytest.fixture(scope="module")
def section(tmp_path_factory) -> tuple[Section, object]:
    out = tmp_path_factory.mktemp("report_estimation")
    return est.run(out, quick=True, workers=2, progress=None), out


def test_section_and_files(section):
    s, out = section
    assert s.title == "Estimation study (chapter 3)"
    assert s.files
    for name in s.files:
        f = out / name
        assert f.exists() and f.stat().st_size > 0, name
    pngs = [n for n in s.files if n.endswith(".png")]
    csvs = [n for n in s.files if n.endswith(".csv")]
    assert len(pngs) >= 6 and len(csvs) >= 6
    assert "fb_errors_1Hz_10ms_rk4.png" in pngs and "xu_tracking.png" in pngs
    for n in pngs:  # every figure is linked from the text
        assert f"({n})" in s.markdown
    assert "Table 4" in s.markdown and "Table 12" in s.markdown
    assert "RMSE" in s.markdown and "MAE" in s.markdown


def test_falling_body_converges(section):
    s, _ = section
    cn = s.numbers["falling_body"]["cases"]["1Hz_10ms_rk4"]
    init_pos_err = 0.0  # x1(0) estimate equals the truth; the error grows first, then falls
    init_bc_err = abs(est.FB_X0_EST[2] - est.FB_X0_TRUE[2])  # 9.7e-4
    for fl in ("ekf", "ukf"):
        e = cn[fl]
        assert e["diverged"] == 0
        pos, vel, bc = e["final_abs_err"]
        # measured: final position error 40-100 ft, peak 500-600 ft
        assert pos < 0.5 * e["peak_abs_err"][0] and pos < 300.0
        assert e["peak_abs_err"][0] > init_pos_err
        assert vel < 30.0
        # the ballistic coefficient converges towards 1e-3 (measured: |error| 3e-6 ... 2e-5)
        assert bc < 0.1 * init_bc_err
        assert e["mean_abs_err_second_half"][2] < 0.1 * init_bc_err


def test_ukf_costs_more_evaluations(section):
    s, _ = section
    cn = s.numbers["falling_body"]["cases"]["1Hz_10ms_rk4"]
    # per call: the EKF integrates one mean (+ its Jacobian), the UKF 2n + 1 = 7 sigma points
    assert cn["ukf"]["f_evals_per_call"] > 2 * cn["ekf"]["f_evals_per_call"]
    assert cn["ekf"]["jac_evals_per_call"] > 0


def test_xu_tables_complete(section):
    s, _ = section
    table = s.numbers["xu"]["table"]
    assert len(table) == 8
    for case, row in table.items():
        assert set(row) == {"ekf", "ukf", "aekf"}, case
        for fl, v in row.items():
            assert math.isfinite(v["rmse"]) and v["rmse"] >= 0, (case, fl)
            assert math.isfinite(v["mae"]) and v["mae"] <= v["rmse"] + 1e-12, (case, fl)
    # small changes are tracked to a few hundredths (measured 0.018-0.031)
    for case in ("init_-0.061", "init_-0.183", "step_0", "step_-0.244"):
        assert table[case]["ekf"]["rmse"] < 0.1, case
    noise = s.numbers["xu"]["noise"]
    assert len(noise) == 3
    for v in noise.values():
        assert math.isfinite(v["ekf"]["rmse"]) and math.isfinite(v["ukf"]["rmse"])


def test_detector_tracks_large_step(section):
    s, _ = section
    t3 = s.numbers["xu"]["table"]["step_3"]
    # measured: plain EKF 6.6 (runs away before recovering), EKF + detector 0.6
    assert t3["aekf"]["rmse"] < t3["ekf"]["rmse"]
    assert t3["aekf"]["rmse"] < 1.0
    assert abs(t3["aekf"]["final"] - 3.0) < 0.3
    assert any(t3["aekf"]["alarms"])
    # and it costs nothing on the small changes
    small = s.numbers["xu"]["table"]["init_-0.061"]
    assert small["aekf"]["rmse"] < 1.5 * small["ekf"]["rmse"] + 0.01
