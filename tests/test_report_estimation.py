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
    noise = s.numbers["xu"]["noise"]
    assert len(noise) == 3
    for v in noise.values():
        assert math.isfinite(v["ekf"]["rmse"]) and math.isfinite(v["ukf"]["rmse"])
    assert s.numbers["xu"]["measured"] == ["u", "v", "w", "p", "q", "r"]  # eq. 39
    assert "(xu_q_tradeoff.png)" in s.markdown


def _ratio(table, case, fl):
    diss = next(c[4] for c in est.XU_CASES if c[0] == case)
    return table[case][fl]["rmse"] / diss[f"{fl}_rmse"]


# The rows of Tables 6-12 each plain filter reproduces within a factor 1.5 of the
# dissertation's RMSE (quick: one seed). Measured ratios, Tables 6-12: EKF 1.07 1.41 1.80 1.31
# 0.49 0.55 0.70; UKF 0.90 0.97 2.13 1.35 0.68 0.81 1.06. The others (the step to 0 for both,
# the steps to 1 and 2 for the EKF) are outside for the reason the q sweep shows: no one
# fictitious noise gives the dissertation's small-step and large-step errors together.
IN_BAND = {
    "ekf": ("init_-0.061", "init_-0.183", "step_-0.244", "step_3"),
    "ukf": ("init_-0.061", "init_-0.183", "step_-0.244", "step_1", "step_2", "step_3"),
}


def test_plain_filters_reproduce_the_dissertation_within_a_factor_1_5(section):
    s, _ = section
    table = s.numbers["xu"]["table"]
    for fl, cases in IN_BAND.items():
        for case in cases:
            r = _ratio(table, case, fl)
            assert 1 / 1.5 <= r <= 1.5, (fl, case, r)
    for case, row in table.items():  # neither runs away: every final estimate near the truth
        truth = next(c[2] for c in est.XU_CASES if c[0] == case)
        for fl in ("ekf", "ukf"):
            assert abs(row[fl]["final"] - truth) < 0.25 * max(1.0, abs(truth)), (case, fl)


def test_no_single_q_reproduces_every_table(section):
    """The figure's claim, checked on its numbers: at every q of the sweep some table of the
    plain EKF is outside the band, and the step to 0 wants a larger q than the step to 1."""
    s, _ = section
    sweep = s.numbers["xu"]["q_sweep"]
    diss = {c[0]: c[4]["ekf_rmse"] for c in est.XU_CASES if c[4]}
    for q in (f"{v:g}" for v in est.XU_Q_SWEEP):
        ratios = [sweep[c][q] / diss[c] for c in diss]
        assert not all(1 / 1.5 <= r <= 1.5 for r in ratios), q
    in_band_8 = {q for q in sweep["step_0"] if sweep["step_0"][q] / diss["step_0"] <= 1.5}
    in_band_10 = {q for q in sweep["step_1"] if sweep["step_1"][q] / diss["step_1"] >= 1 / 1.5}
    assert not in_band_8 & in_band_10


def test_detector_halves_the_dissertation_on_large_steps(section):
    s, _ = section
    table = s.numbers["xu"]["table"]
    # measured (quick): 0.194, 0.308, 0.405 against the better of the dissertation's two,
    # 0.435, 0.679, 0.885 (0.45, 0.45, 0.46 of it; five seeds 0.42, 0.43, 0.46)
    for case in ("step_1", "step_2", "step_3"):
        diss = next(c[4] for c in est.XU_CASES if c[0] == case)
        best = min(diss["ekf_rmse"], diss["ukf_rmse"])
        row = table[case]
        assert row["aekf"]["rmse"] <= 0.5 * best, (case, row["aekf"]["rmse"], best)
        assert row["aekf"]["rmse"] < row["ekf"]["rmse"]
        assert any(row["aekf"]["alarms"]), case
    t3 = table["step_3"]
    assert abs(t3["aekf"]["final"] - 3.0) < 0.3
    # and it costs nothing where it sees nothing: on Tables 6-9 (a constant parameter, or a
    # change of 0.122) no alarm, and it is the plain EKF (the same q), error for error
    for case in ("init_-0.061", "init_-0.183", "step_0", "step_-0.244"):
        assert not any(table[case]["aekf"]["alarms"]), case
        assert table[case]["aekf"]["rmse"] == pytest.approx(table[case]["ekf"]["rmse"],
                                                            rel=1e-12), case


def test_the_tables_shape_is_why_no_setup_brings_tables_8_and_10_in_band(section):
    """The shape figure's claim on its numbers: the dissertation's error per unit of step is
    2.4-2.8 times larger on the step to 1 than on the step to 0; ours is below 1 at every q
    and every scaling of the rig's information, short of the factor 1.5 squared that would
    put Tables 8 and 10 both within 1.5 of the dissertation's."""
    s, out = section
    sh = s.numbers["xu"]["shape"]
    d = sh["dissertation"]
    assert 2.7 < d["ekf"]["big_over_small"] < 2.9 and 2.3 < d["ukf"]["big_over_small"] < 2.4
    ours = [v["big_over_small"] for v in sh["q_sweep"].values()] + list(sh["rig"].values())
    assert len(sh["q_sweep"]) == len(est.XU_Q_SWEEP) and len(sh["rig"]) == 6
    for fl in ("ekf", "ukf"):
        assert max(ours) < 1.0 < d[fl]["big_over_small"] / 1.5 ** 2, fl
    assert (out / "xu_step_shape.png").stat().st_size > 0


def test_small_changes_bound_is_reported(section):
    """The EKF told when Xu steps bounds what any detector gets on Tables 6-9; it is at least as
    good as the detector's (a check that the bound is one)."""
    s, _ = section
    told, table = s.numbers["xu"]["told"], s.numbers["xu"]["table"]
    assert set(told) == {"init_-0.061", "init_-0.183", "step_0", "step_-0.244"}
    for case, v in told.items():
        assert v["rmse"] <= table[case]["aekf"]["rmse"] * 1.1, case


# The joint filters' options the experiment uses (their defaults are today's filters, which
# tests/test_estimation.py pins).

def _rig_steps(n=40, seed=3):
    import numpy as np

    from autopilot.lib import model

    p = model.load("cruise")
    X, U = est.xu_truth(1.0, T=n * 0.02)
    rng = np.random.default_rng(seed)
    Y = X[:, [0, 1, 2, 3, 4, 5, 11, 12]] + rng.normal(0.0, 1.0, (n, 8))
    return p, U, Y


def test_measured_subset_is_the_update_with_those_rows_of_H():
    import numpy as np

    from autopilot.estimation import MEAS_INDEX, HybridEKF, JointEKF

    p, U, Y = _rig_steps(5)
    m6 = ("u", "v", "w", "p", "q", "r")
    R6 = np.array([100.0, 100, 100, 3e-2, 3e-2, 3e-2])
    f = JointEKF(params=p, measured=m6, R=R6)
    ref = JointEKF(params=p, R=np.ones(8))  # its core, updated by hand with the six rows
    H = np.zeros((6, f.n))
    H[np.arange(6), MEAS_INDEX[:6]] = 1.0
    for k in range(5):
        f.step(U[k], 0.02, Y[k])
        ref.predict(U[k], 0.02)
        HybridEKF.update(ref.core, Y[k, :6], None, H, R6)
        np.testing.assert_allclose(f.x, ref.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(f.P, ref.P, rtol=1e-9, atol=1e-12)
    assert f.R.shape == (6, 6) and f.core.y.shape == (6,)


def test_measured_subset_rejects_bad_input():
    import numpy as np

    from autopilot.estimation import JointEKF, JointUKF

    for bad in ((), ("u", "u"), ("u", "psi")):
        with pytest.raises(ValueError, match="measured"):
            JointEKF(measured=bad)
    with pytest.raises(ValueError, match="R"):
        JointUKF(measured=("u", "v"), R=np.ones(8))


def test_ukf_sigma_points_together_equal_one_by_one():
    import numpy as np

    from autopilot.estimation import JointUKF

    p, U, Y = _rig_steps(20)
    a = JointUKF(params=p, measured=("u", "v", "w", "p", "q", "r"),
                 R=np.array([100.0, 100, 100, 3e-2, 3e-2, 3e-2]))
    b = JointUKF(params=p, measured=("u", "v", "w", "p", "q", "r"),
                 R=np.array([100.0, 100, 100, 3e-2, 3e-2, 3e-2]), together=True)
    for k in range(20):
        a.step(U[k], 0.02, Y[k])
        b.step(U[k], 0.02, Y[k])
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(b.P, a.P, rtol=1e-8, atol=1e-14)
