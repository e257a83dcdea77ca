"""The detection campaign's arithmetic (gcs_tools.report.detection, tests/bench/bench_detection.py):
what counts as a true or a false report, precision, recall, false alarms per hour, delays and
identification times, on hand-checked missions; the seeded plan; one short chain flown."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_tools.report import detection as det

CALM = ()
WIND = (("speed_mps", 3.0), ("from_deg", 270.0), ("turb_mps", 0.5))


def mission(spec, reports=(), sensor=(), flown_s=360.0, converged=None, chain="c", index=0):
    return det.MissionResult(chain, index, spec, outcome="completed", flown_s=flown_s,
                             reports=list(reports), sensor_reports=list(sensor),
                             converged_s=dict(converged or {}))


def hand_checked():
    """Four missions of 360 s (0.4 flight hours), scored by hand:

    - nominal, calm: FAULT Alon at 30 s (false);
    - Xu fault at 50 s, calm: Alon at 20 s (false: before the onset), Xu at 51.5 s (true,
      delay 1.5 s), Ncol at 60 s (false: not the faulted parameter); Xu within 10 % after 8 s;
    - col fault at 100 s, windy: Ncol at 103 s (true, delay 3 s), Zcol at 104 s (true); one
      sensor report (false: none injected); Zcol within 10 % after 30 s, Ncol never;
    - Ac fault at 40 s, windy: nothing reported (missed).

    Reports: 3 true of 6; precision 50 %. Faults detected 2 of 3; named right 1 (col).
    False fault reports 3 in 0.4 h: 7.5 per hour; in the nominal missions 1 in 0.1 h: 10 per h.
    Sensor reports 1 in 0.4 h: 2.5 per hour. Delays 1.5 and 3 s: median 2.25, max 3."""
    return [
        mission(det.MissionSpec(1.0, CALM), reports=[(30.0, "Alon")]),
        mission(det.MissionSpec(1.0, CALM, "Xu", 2.0, 50.0),
                reports=[(20.0, "Alon"), (51.5, "Xu"), (60.0, "Ncol")], converged={"Xu": 8.0}),
        mission(det.MissionSpec(2.0, WIND, "col", 0.3, 100.0),
                reports=[(103.0, "Ncol"), (104.0, "Zcol")], sensor=[200.0],
                converged={"Zcol": 30.0, "Ncol": None}),
        mission(det.MissionSpec(0.5, WIND, "Ac", 4.0, 40.0)),
    ]


@pytest.mark.unit
def test_a_false_report_counts_against_precision_and_the_false_alarm_rate():
    s = det.score(hand_checked())["all"]
    assert (s["true_reports"], s["false_reports"], s["fault_reports"]) == (3, 3, 6)
    assert s["precision"] == pytest.approx(0.5)
    assert (s["detected"], s["fault_missions"], s["named_right"]) == (2, 3, 1)
    assert s["recall"] == pytest.approx(2 / 3)
    assert s["flown_h"] == pytest.approx(0.4) and s["nominal_h"] == pytest.approx(0.1)
    assert s["false_per_h"] == pytest.approx(7.5)
    assert s["false_nominal"] == 1 and s["false_nominal_per_h"] == pytest.approx(10.0)
    assert s["sensor_reports"] == 1 and s["sensor_per_h"] == pytest.approx(2.5)
    assert s["delay_s"] == {"n": 2, "median": pytest.approx(2.25), "max": pytest.approx(3.0)}
    ident = s["identification_s"]
    assert ident["Xu"]["within_10s"] == 1 and ident["Xu"]["median"] == 8.0
    assert ident["Zcol"]["within_10s"] == 0 and ident["Zcol"]["max"] == 30.0
    assert ident["Ncol"]["never"] == 1 and ident["Ncol"]["n"] == 0
    assert s["per_kind"]["Ac"] == {"missions": 1, "detected": 0, "named_right": 0}


@pytest.mark.unit
def test_calm_and_windy_are_scored_apart():
    sc = det.score(hand_checked())
    calm, windy = sc["calm"], sc["windy"]
    assert (calm["missions"], windy["missions"]) == (2, 2)
    assert (calm["true_reports"], calm["false_reports"]) == (1, 3)
    assert (windy["true_reports"], windy["false_reports"]) == (2, 0)
    assert windy["precision"] == 1.0 and windy["recall"] == 0.5
    assert calm["sensor_reports"] == 0 and windy["sensor_reports"] == 1


@pytest.mark.unit
def test_a_report_before_the_onset_or_for_another_parameter_is_false():
    spec = det.MissionSpec(1.0, CALM, "col", 0.3, 10.0)
    assert det.is_true(spec, 10.0, "Zcol") and det.is_true(spec, 11.0, "Ncol")
    assert not det.is_true(spec, 9.9, "Zcol")
    assert not det.is_true(spec, 11.0, "Xu")
    assert not det.is_true(det.MissionSpec(1.0), 11.0, "Xu")


@pytest.mark.unit
def test_a_fault_the_plant_started_late_is_scored_from_when_it_started():
    # Given a MAVLink mission whose Xu fault, planned at 10 s, the plant started 1.5 s late
    # (its PARAM_SETs arrived after the onset), reported at 12 s and within 10 % at once
    spec = det.MissionSpec(1.0, CALM, "Xu", 2.0, 10.0)
    r = det.MissionResult("c01", 0, spec, transport="mavlink", outcome="completed",
                          flown_s=100.0, reports=[(12.0, "Xu")], onset_late_s=1.5)
    # Then its onset is 11.5 s, the delay 0.5 s, and a report at 11 s would have been false
    assert r.onset_s == 11.5
    sc = det.score([r])["all"]
    assert sc["precision"] == 1.0 and sc["delay_s"]["median"] == pytest.approx(0.5)
    early = det.MissionResult("c01", 0, spec, transport="mavlink", reports=[(11.0, "Xu")],
                              onset_late_s=1.5)
    assert det.score([early])["all"]["false_reports"] == 1
    # and in process (no lateness) the spec's onset is the onset
    assert det.MissionResult("c01", 0, spec).onset_s == 10.0
    assert det.from_json(det.to_json([r]))[0].onset_s == 11.5


@pytest.mark.unit
def test_the_plan_is_seeded_and_sized():
    a = det.plan(np.random.default_rng(5), 1200.0, 2)
    b = det.plan(np.random.default_rng(5), 1200.0, 2)
    assert a == b
    missions = [m for c in a for m in c.missions]
    nominal = [m for m in missions if m.fault_kind is None]
    assert sum(det.mission_length_s(m) for m in nominal) >= 1200.0
    for kind in det.KINDS:
        fs = [m for m in missions if m.fault_kind == kind]
        assert len(fs) == 2 and sum(m.windy for m in fs) == 1
        nom, full = det.MAGNITUDE[kind]
        for m in fs:
            assert 0.5 - 1e-3 <= abs(m.fault_value - nom) / abs(full - nom) <= 1.0 + 1e-3
            assert 5.0 <= m.onset_s <= 0.8 * det.mission_length_s(m)
    assert all(det.SPEEDS[0] <= m.speed_mps <= det.SPEEDS[1] for m in missions)
    assert all(1 <= len(c.missions) <= 4 for c in a)
    with pytest.raises(ValueError):
        det.plan(np.random.default_rng(5), -1.0, 2)


@pytest.mark.inproc
def test_a_short_chain_is_flown_and_scored():
    """An Ac fault (Ac 0.644 -> 4) on a small fast circle, then a nominal
    mission with the estimator carried over: the Ac fault is reported within 3 s of its onset,
    and the score counts exactly the reports the table marks false."""
    chain = det.Chain("t", (det.MissionSpec(3.0, CALM, "Ac", 4.0, 20.0, radius_m=5.0),
                            det.MissionSpec(3.0, CALM, radius_m=5.0)), seed=5)
    res = det.run_chain(chain)
    assert [r.outcome for r in res] == ["completed", "completed"]
    assert [r.index for r in res] == [0, 1]
    first_ac = [t for t, p in res[0].reports if p == "Ac"]
    assert first_ac and 20.0 <= first_ac[0] <= 23.0
    false = sum(not det.is_true(r.spec, t, p) for r in res for t, p in r.reports)
    s = det.score(res)["all"]
    assert s["false_reports"] == false
    assert s["true_reports"] + s["false_reports"] == sum(len(r.reports) for r in res)
    assert s["recall"] == 1.0
    assert s["delay_s"]["max"] == pytest.approx(first_ac[0] - 20.0)
    assert s["flown_h"] == pytest.approx(sum(r.flown_s for r in res) / 3600.0)
    table = "\n".join(det.mission_table(res)[1:])  # the rows, not the header
    assert table.count("*") == false


def test_a_chain_flies_over_mavlink_with_the_estimator_carried_over_and_the_wind_set():
    """The same kind of chain through heli-sitl and heli-autopilot (one launch; the
    campaign's --transport mavlink): an Ac fault found and identified in the first mission,
    then a mission in a wind the ground station set on the plant between the two (SIM_WIND_*)
    with the fault cleared: both complete near the path, the second with no report, and the
    autopilot's wind estimate in its cruise within 1 m/s of the wind set, where the first
    mission's (calm) is within 0.5 m/s of calm."""
    wind = (("speed_mps", 4.0), ("from_deg", 200.0), ("turb_mps", 0.3))
    chain = det.Chain("m", (det.MissionSpec(3.0, CALM, "Ac", 4.0, 20.0, radius_m=5.0),
                            det.MissionSpec(3.0, wind, radius_m=5.0)), seed=5)
    res = det.fly([chain], workers=1, transport="mavlink")
    assert [(r.transport, r.index, r.outcome) for r in res] == [
        ("mavlink", 0, "completed"), ("mavlink", 1, "completed")]
    first_ac = [t for t, p in res[0].reports if p == "Ac"]
    assert first_ac and 20.0 <= first_ac[0] <= 23.0, res[0].reports
    assert res[0].converged_s.get("Ac") is not None and res[0].converged_s["Ac"] <= 10.0
    assert res[1].reports == [] and res[1].sensor_reports == []
    assert all(r.rms_path_error_m is not None and r.rms_path_error_m < 1.0 for r in res)
    # blowing from 200 deg: towards 20 deg, north and a little east
    true_wind = 4.0 * np.array([np.cos(np.radians(20.0)), np.sin(np.radians(20.0))])
    w0, w1 = (np.array(r.wind_est_mps[:2]) for r in res)
    assert np.linalg.norm(w0) < 0.5 and np.linalg.norm(w1 - true_wind) < 1.0, (w0, w1)
    with pytest.raises(ValueError, match="in process"):
        det.run_mavlink_chain(det.Chain("x", chain.missions, 5, (("probe", False),)))


@pytest.mark.unit
def test_the_report_section_tabulates_the_numbers():
    sec = det.section(hand_checked(), "test", 1, "local", 0.0)
    assert sec.title == det.TITLE and sec.files == ["detection.json"]
    assert sec.numbers["score"]["all"]["precision"] == pytest.approx(0.5)
    md = sec.markdown
    assert "| precision (true / all fault reports) | 50 % (3/6) | 25 % (1/4) | 100 % (2/2) |" \
        in md
    assert "| recall | 67 % (2/3) | 100 % (1/1) | 50 % (1/2) |" in md
    assert "Alon@30.0*" in md and "Xu@51.5 " in md


WIND_49 = (("speed_mps", 4.9), ("from_deg", 194.0), ("turb_mps", 0.7))


@pytest.mark.inproc
@pytest.mark.parametrize("still", [False, True], ids=["repaired", "still-present"])
def test_a_fault_mission_then_a_windy_one_with_the_estimator_carried_over(still):
    """Given an Ac fault (0.644 -> 4 at 15 s) on a fast calm circle, When the same flight core
    arms again and flies the next mission in 4.9 m/s of wind with 0.7 m/s of turbulence (the
    estimator and the monitor carried over), the fault repaired in between or still there,
    Then the first mission reports Ac within 3 s and nothing else, and the second reports
    nothing at all: repaired, Ac clears within 10 s of the start; still there, it stays in
    force. (Before the wind's belief was re-opened at arming, the repaired case raised seven
    false reports: Alon, Xu, Ncol, Zcol.)"""
    second = (det.MissionSpec(1.0, WIND_49, "Ac", 4.0, 0.0, radius_m=5.0) if still
              else det.MissionSpec(1.0, WIND_49, radius_m=5.0))
    chain = det.Chain("carry", (det.MissionSpec(3.0, CALM, "Ac", 4.0, 15.0, radius_m=5.0),
                                second), seed=5)
    in_force: list[set[str]] = []
    res = det.run_chain(chain, lambda core, rec: in_force.append(set(core.monitor.active)))
    assert [r.outcome for r in res] == ["completed", "completed"]
    assert [p for _, p in res[0].reports] == ["Ac"]
    assert 15.0 <= res[0].reports[0][0] <= 18.0
    assert in_force[0] == {"Ac"}
    assert res[1].reports == [] and res[1].sensor_reports == []
    if still:
        assert res[1].clears == [] and in_force[1] == {"Ac"}
    else:
        assert [p for _, p in res[1].clears] == ["Ac"] and res[1].clears[0][0] < 10.0
        assert in_force[1] == set()


@pytest.mark.inproc
def test_a_velocity_bias_still_there_in_the_next_mission_is_flown_through_from_its_take_off():
    """Given a u reading biased 1.5 m/s from 20 s into a mission (found and corrected), When
    the same flight core lands, arms again and flies the next mission with the bias still
    there from its start, Then that mission completes on the path as the first did, with no
    new report. (On the ground the sensor check is reset every cycle; the second reset
    dropped the correction for good, and the next mission took off on the raw reading: timed
    out, 5.8 m rms off the path.)"""
    bias = ("U", "bias", 1.5)
    chain = det.Chain("sensor-carry",
                      (det.MissionSpec(2.0, CALM, radius_m=5.0, sensor_fault=(*bias, 20.0)),
                       det.MissionSpec(2.0, CALM, radius_m=5.0, sensor_fault=(*bias, 0.0))),
                      seed=5)
    named: list = []
    res = det.run_chain(chain, lambda core, rec: named.append(core.sensor_fault[:2]))
    assert [r.outcome for r in res] == ["completed", "completed"]
    assert named == [("U", "bias")] * 2
    assert len(res[0].sensor_reports) == 1 and res[1].sensor_reports == []
    assert res[0].reports == [] and res[1].reports == []
    first, second = (r.rms_path_error_m for r in res)
    assert first is not None and second is not None
    assert second < max(2.0 * first, 0.3), (first, second)


# A calm Xu fault in the mission after a windy one, on the same flight core:
# - c10 (the short campaign's, seed 13): a fast circle in 4.4 m/s of wind, then Xu 1.53 at
#   48 s at 1.08 m/s. The held wind goes back to its mean over the two seconds before the
#   fault, not to one sample of the free estimate (which wanders by 0.1 m/s in calm air: held
#   there, Xu was 8 % high for 18 s);
# - c33 (the full campaign's, seed 13): a mission in 3.7 m/s of wind (its wind estimate
#   4.5 m/s at the landing), then Xu 2.15 20 s after the start at 0.68 m/s. At arming the wind
#   starts again from zero (CoreConfig.arm_wind_zero): carried over, its convergence after the
#   take-off read as gusts (1.65 ft/s at the fault), the wind was held softly and traded with
#   Xu at this airspeed (1.84-2.03 to the end, never within 10 %).
CALM_XU_AFTER_WIND = {
    "c10": (det.Chain("c10", (det.MissionSpec(2.80, (("speed_mps", 4.4), ("from_deg", 134.0),
                                                      ("turb_mps", 0.3))),
                              det.MissionSpec(1.08, CALM, "Xu", 1.53, 48.0)), seed=67899168),
            51.0),
    "c33": (det.Chain("c33", (det.MissionSpec(1.14, (("speed_mps", 3.69), ("from_deg", 220.4),
                                                      ("turb_mps", 0.58))),
                              det.MissionSpec(0.68, CALM, "Xu", 2.1468, 20.5)), seed=613616276),
            23.5),
}


@pytest.mark.inproc
@pytest.mark.parametrize("name", sorted(CALM_XU_AFTER_WIND))
def test_a_calm_xu_fault_after_a_windy_mission_is_identified_within_10_s(name):
    """Given a windy mission, When the same flight core flies the next one in calm air and Xu
    steps (CALM_XU_AFTER_WIND), Then Xu alone is reported within 3 s of the onset and is within
    10 % of the truth within 10 s, to the end."""
    chain, report_by = CALM_XU_AFTER_WIND[name]
    res = det.run_chain(chain)
    assert [r.outcome for r in res] == ["completed", "completed"]
    assert res[0].reports == []
    assert [p for _, p in res[1].reports] == ["Xu"] and res[1].reports[0][0] <= report_by
    conv = res[1].converged_s["Xu"]
    assert conv is not None and conv <= 10.0, conv


@pytest.mark.inproc
def test_a_windy_alon_fault_is_named_alon_not_first_ac():
    """Given Alon stepping to 0.169 at 31 s at 2.55 m/s in 2.4 m/s of wind (the short
    campaign's chain c08, seed 13), Then Alon alone is reported, within 3 s. The joint filter
    puts the change on Ac first (0.65 -> 0.89 in 0.1 s), both hypotheses are significant at
    31.1 s, and a suspicion that opened only the parameter outside its own band (Ac) let the
    filter keep explaining the change by Ac until FAULT Ac at 31.6 s; Alon, then a second fault,
    waited 3 s more. Every parameter of a significant hypothesis is opened (suspect_pending)."""
    chain = det.Chain("c08", (det.MissionSpec(2.55, (("speed_mps", 2.41), ("from_deg", 192.4),
                                                      ("turb_mps", 0.46)), "Alon", 0.1687, 31.0),),
                      seed=901174897)
    res = det.run_chain(chain)
    assert res[0].outcome == "completed"
    assert [p for _, p in res[0].reports] == ["Alon"], res[0].reports
    assert res[0].reports[0][0] <= 34.0


@pytest.mark.inproc
def test_an_xu_fault_at_low_speed_in_turbulence_is_survived_where_the_oracle_survives():
    """Given a fast circle in 1 m/s of turbulence, When the same flight core flies the next
    mission at 0.76 m/s in 0.8 m/s of wind with 0.7 m/s of turbulence and Xu steps to 2.12 at
    78 s (the short campaign's chain c06, seed 13; the oracle completes it), Then Xu alone is
    reported, the mission completes, and Xu is within 10 % of the truth from some time on
    (9.1 s after the onset; at the end within 20 % whatever happens). The free wind
    estimate's gustiness there is 0.71 ft/s: held hard (the threshold was 0.8), the gusts it
    no longer followed swung Xu from 2.1 to 0.1 and the vehicle crashed."""
    chain = det.Chain("c06", (
        det.MissionSpec(2.85, (("speed_mps", 0.0), ("from_deg", 328.0), ("turb_mps", 1.0))),
        det.MissionSpec(0.76, (("speed_mps", 0.8), ("from_deg", 115.0), ("turb_mps", 0.7)),
                        "Xu", 2.12, 78.0)), seed=1066318520)
    xu: list[float] = []
    res = det.run_chain(chain, lambda core, rec: xu.append(dict(zip(
        core.config.theta_names, core.ekf.theta_belief()[0].tolist(), strict=True))["Xu"]))
    assert [r.outcome for r in res] == ["completed", "completed"]
    assert res[0].reports == []
    assert [p for _, p in res[1].reports] == ["Xu"] and res[1].reports[0][0] <= 81.0
    assert xu[1] == pytest.approx(2.12, rel=0.2), xu
    assert res[1].converged_s["Xu"] is not None, res[1].converged_s


@pytest.mark.inproc
def test_an_xu_fault_in_light_turbulence_is_survived_where_the_oracle_survives():
    """Given Xu stepping to 1.78 at 24.5 s at 1.63 m/s in 1 m/s of wind with 0.44 m/s of
    turbulence (the full campaign's chain c34, seed 13; the oracle completes it), Then Xu alone
    is reported, the mission completes and Xu is within 10 % of the truth within 10 s. The
    free wind estimate's gustiness there is 0.57 ft/s, just under the gusty line (0.6): held
    hard, the wind stood still while the air moved 4 ft/s over 20 s, Xu slid from 1.8 through
    0 to -3 and the vehicle crashed 35 s after the onset. The held wind's walk is graded with
    the gust power between calm air (0.45) and that line (FlightCore.held_wind_scale)."""
    chain = det.Chain("c34", (det.MissionSpec(1.63, (("speed_mps", 1.01), ("from_deg", 187.3),
                                                      ("turb_mps", 0.44)), "Xu", 1.7836, 24.5),),
                      seed=1818699425)
    (res,) = det.run_chain(chain)
    assert res.outcome == "completed"
    assert [p for _, p in res.reports] == ["Xu"], res.reports
    conv = res.converged_s["Xu"]
    assert conv is not None and conv <= 10.0, conv


C09_WIND = (("speed_mps", 1.97), ("from_deg", 87.6), ("turb_mps", 0.47))


@pytest.mark.inproc
@pytest.mark.parametrize("speed, wind, factor, onset, seed", [
    (2.71, CALM, 0.4033, 12.7, 3), (1.01, C09_WIND, 0.2949, 93.4, 1)], ids=["calm", "wind"])
def test_a_collective_loss_in_steady_flight_is_reported_within_3_s(speed, wind, factor, onset,
                                                                    seed):
    """Given the collective losing 60 % of its effectiveness 12.7 s into a calm circle at
    2.71 m/s (the full campaign's c02 mission 2), or 70 % at 93.4 s at 1.01 m/s in 2 m/s of
    wind with 0.47 m/s of turbulence (c09's), Then Zcol and Ncol alone are reported within 3 s
    of the onset and within 10 % of the truth within 10 s. In this linear model the loss acts
    on the collective's deviation from trim, which in steady flight is small: the jump bank's
    lambda climbs slowly, and these flights were reported 4.8 and 3.0 s after the onset (seed 4
    of the calm one: 3.5) until the bank's leading suspicion probed the collective
    (CoreConfig.jump_probe; now 1.2 and 1.0 s)."""
    spec = det.MissionSpec(speed, wind, "col", factor, onset)
    (res,) = det.run_chain(det.Chain("c02", (spec,), seed=seed))
    assert res.outcome == "completed"
    assert sorted(p for _, p in res.reports) == ["Ncol", "Zcol"], res.reports
    assert max(t for t, _ in res.reports) - spec.onset_s <= 3.0, res.reports
    for p in ("Zcol", "Ncol"):
        assert res.converged_s[p] is not None and res.converged_s[p] <= 10.0, res.converged_s


@pytest.mark.unit
def test_the_held_winds_walk_grows_with_the_gust_power_between_calm_and_gusty_air():
    from autopilot.core import CoreConfig, FlightCore
    from autopilot.lib import model

    cfg = CoreConfig()
    core = FlightCore(model.load("hover"), cfg)
    calm, ref, top = cfg.wind_gust_calm_fps, cfg.wind_gust_fps, cfg.wind_hold_gust_scale
    assert core.held_wind_scale(0.1) == core.held_wind_scale(calm) == 0.0
    assert core.held_wind_scale(ref) == core.held_wind_scale(3.0) == top  # (take-off's)
    mid = (calm * calm + ref * ref) / 2.0  # half the gust power between them: half the walk
    assert core.held_wind_scale(mid ** 0.5) == pytest.approx(top / 2.0)
    step = FlightCore(model.load("hover"), CoreConfig(wind_gust_calm_fps=ref))
    assert step.held_wind_scale(ref - 1e-3) == 0.0 and step.held_wind_scale(ref + 1e-3) == top


@pytest.mark.unit
def test_a_crashed_flights_identification_is_no_success():
    # Given an Xu fault survived (within 10 % after 4 s) and one that crashed 0.1 s after its
    # onset, its trace "within 10 % from the onset" (the short campaign's c08), the oracle
    # crashing it too
    ok = mission(det.MissionSpec(1.0, CALM, "Xu", 2.0, 50.0), reports=[(51.0, "Xu")],
                 converged={"Xu": 4.0})
    crashed = mission(det.MissionSpec(2.8, CALM, "Xu", 2.86, 60.0), converged={"Xu": 0.0})
    crashed.outcome, crashed.oracle = "crashed", "crashed"
    s = det.score([ok, crashed])["all"]
    # Then the crash is counted apart, not as an identification within 10 s
    assert s["identification_s"]["Xu"] == {"n": 1, "median": 4.0, "max": 4.0, "within_10s": 1,
                                           "never": 0, "crashed": 1}
    assert (s["crashed_fault"], s["oracle_flown"], s["oracle_crashed"]) == (1, 1, 1)
    assert s["per_kind"]["Xu"]["crashed"] == 1
    md = "\n".join(det.summary_md(det.score([ok, crashed])))
    assert "1/1 in 10 s (+1 crashed)" in md and "oracle crashes 1/1" in md
    assert "[oracle crashed]" in "\n".join(det.mission_table([crashed]))


def test_a_crashed_fault_mission_is_flown_again_by_the_oracle():
    # Given a chain whose Ac fault mission is recorded as crashed (a fault the oracle survives)
    chain = det.Chain("t", (det.MissionSpec(3.0, CALM, "Ac", 4.0, 20.0, radius_m=5.0),),
                      seed=5)
    r = det.MissionResult("t", 0, chain.missions[0], outcome="crashed")
    nominal = det.MissionResult("t", 1, det.MissionSpec(3.0, CALM), outcome="crashed")
    # When the oracle check runs, Then the oracle flies it to completion; a nominal crash is
    # not flown again (no fault to tell the oracle)
    det.oracle_check([r, nominal], [chain])
    assert r.oracle == "completed"
    assert nominal.oracle == ""


@pytest.mark.inproc
@pytest.mark.timeout(600)
def test_a_landing_leaves_nothing_wound_up_for_the_next_missions_take_off():
    """The short campaign's chain c09 (seed 13), its first two missions: a slow circle in
    3.7 m/s of wind, then the Ac fault (Ac 3.93 at 47.5 s) at 1.77 m/s in 2 m/s, the
    estimator carried over. Resting on the ground after the first landing, the MPC's
    disturbance estimate wound the cyclics to their stops, and the second mission's take-off
    carried that into the filter: FAULT Alon at 17.2 s and again at 45.0 s, both false (and in
    chain c08 a false FAULT Xu 3.7 s after a take-off). Resting, the cyclics are neutral and
    the estimate is forgotten: only the Ac fault is reported."""
    import dataclasses

    chain = det.plan(np.random.default_rng(13), *det.SIZES["short"], 4)[8]
    assert chain.name == "c09" and chain.missions[1].fault_kind == "Ac"
    res = det.run_chain(dataclasses.replace(chain, missions=chain.missions[:2]))
    assert [r.outcome for r in res] == ["completed", "completed"]
    assert res[0].reports == [], res[0].reports
    assert [p for _, p in res[1].reports] == ["Ac"], res[1].reports
    assert 47.5 <= res[1].reports[0][0] <= 47.5 + 3.0, res[1].reports
