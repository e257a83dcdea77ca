"""The flight core's tuning reaches its parts: the joint filter's state process noise
(CoreConfig.q_x: None, the filter's default; CORE_STATE_NOISE, quieter velocities)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.core import CoreConfig, FlightCore
from autopilot.core_config import CORE_STATE_NOISE
from autopilot.estimation import DEFAULT_STATE_NOISE
from autopilot.lib import model


@pytest.mark.unit
def test_the_core_passes_its_state_process_noise_to_the_filter():
    nominal = model.load("hover")
    q = np.diag(FlightCore(nominal, CoreConfig(q_x=CORE_STATE_NOISE)).ekf._Q0)[:13]
    assert np.allclose(q, CORE_STATE_NOISE)
    assert np.allclose(q[:3], 1e-3) and np.allclose(q[3:], DEFAULT_STATE_NOISE[3:])
    # the default: the joint filter's own; a wrong length is refused
    q0 = np.diag(FlightCore(nominal, CoreConfig()).ekf._Q0)[:13]
    assert np.allclose(q0, DEFAULT_STATE_NOISE)
    with pytest.raises(ValueError, match="q_x"):
        FlightCore(nominal, CoreConfig(q_x=(1e-3,) * 12))


@pytest.mark.unit
def test_the_jump_bank_tests_the_hypotheses_asked_for_and_refuses_unknown_ones():
    nominal = model.load("hover")
    core = FlightCore(nominal, CoreConfig())
    assert core.jump is not None
    assert set(core.jump.names) == {
        "col", "Xu", "Ac", "Alon", "wind_n", "wind_e", "wind_d"}
    assert [h for h, a in zip(core.jump.names, core.jump.act, strict=True) if a] == [
        "Xu", "col"]
    assert core.jump.confirm_s["Xu"] == 0.5 and core.jump.confirm_s["col"] == 0.0
    assert FlightCore(nominal, CoreConfig(jump_hypotheses=())).jump is None  # off
    assert FlightCore(nominal, CoreConfig(controller="oracle")).jump is None  # told the truth
    with pytest.raises(ValueError, match="wind_x"):
        FlightCore(nominal, CoreConfig(jump_competitors=("wind_x",)))
    with pytest.raises(ValueError, match="Zw"):
        FlightCore(nominal, CoreConfig(jump_hypotheses=("Zw",)))
    with pytest.raises(ValueError, match="collective"):
        FlightCore(nominal, CoreConfig(jump_probe={"collective": 10.0}))
    for bad in ({"jump_probe": {"col": 0.0}}, {"jump_probe_hold_s": -1.0},
                {"jump_probe_amp": 1.5}, {"probe_max_tilt_rad": 0.0},
                {"probe_max_tilt_rad": math.nan}):
        with pytest.raises(ValueError, match="jump_probe|probe_max_tilt"):
            CoreConfig(**bad)


@pytest.mark.unit
def test_the_jump_banks_suspicion_of_the_collective_probes_the_collective_alone():
    # Given the bank's leading hypothesis the collective at a lambda above jump_probe's but
    # below the threshold, Then for jump_probe_hold_s the collective alone carries the probing
    # sines at jump_probe_amp, and after it nothing is probed
    core = FlightCore(model.load("hover"), CoreConfig())
    cfg = core.config
    core._jump_probe_until["col"] = 10.0 + cfg.jump_probe_hold_s
    mask = core._jump_probe_mask(11.0)
    assert mask is not None and mask.tolist() == [0.0, 0.0, 0.0, 1.0]
    assert core._jump_probe_mask(10.0 + cfg.jump_probe_hold_s) is None
    assert core._jump_probe_until == {}
    assert cfg.jump_probe["col"] < cfg.jump_threshold
    # its amplitude is its own, whatever EST_PROBE_AMP (0: the fault probe off) says
    quiet = FlightCore(model.load("hover"), CoreConfig(probe_amp=0.0))
    assert not quiet._probe(1.0).any()
    np.testing.assert_allclose(quiet._probe(1.0, cfg.jump_probe_amp),
                               core._probe(1.0) * (cfg.jump_probe_amp / cfg.probe_amp))


@pytest.mark.unit
def test_the_jump_bank_tests_only_what_the_filter_estimates():
    # EST_ may estimate fewer parameters (here Xu alone, as the bench's growth rows do): the
    # hypotheses whose parameters are not estimated are not tested, not an error
    nominal = model.load("hover")
    only_col = FlightCore(nominal, CoreConfig(theta_names=("Xu",), jump_hypotheses=("col",)))
    assert only_col.jump is None  # the collective is not estimated: nothing to detect a jump of
    xu = FlightCore(nominal, CoreConfig(theta_names=("Xu",)))
    assert xu.jump is not None and "Ac" not in xu.jump.names and "col" not in xu.jump.names
    assert [h for h, a in zip(xu.jump.names, xu.jump.act, strict=True) if a] == ["Xu"]
    no_wind = FlightCore(nominal, CoreConfig(wind_states=False))
    assert no_wind.jump is not None and "wind_n" not in no_wind.jump.names


def test_fault_case_1_is_reported_within_3_s_though_it_starts_at_nearly_zero_airspeed():
    """Xu -> 3.0 at 5 s, in the vertical climb: Xu acts on an airspeed of centimetres per
    second, and the filter's slow random walk reached the monitor's band only at 8.1 s (reported
    3.76 s after the onset). The jump bank finds it from the innovations, confirmed for 0.5 s
    (CoreConfig.jump_confirm_s), and moves Xu to where the jump puts it: reported within 3 s,
    Xu alone, the estimate within 20 % of the truth at once."""
    from gcs_tools import scenario

    scn = scenario.load("fault-case-1")
    box: dict = {}
    m = scenario.run_inproc(scn, on_core=lambda c: box.setdefault("core", c),
                            stop=lambda t, truth, out, pe: "enough" if t >= 9.0 else None)
    core = box["core"]
    assert m["stopped"] == "enough" and not m["crashed"]
    assert core.faults_raised == ["Xu"], core.faults_raised
    assert m["fault_detected_s"] is not None and 0.0 < m["fault_detected_s"] <= 3.0, m
    assert [j.name for j in core.jumps] == ["Xu"]
    # its size on two seconds at nearly zero airspeed (seed 1: 2.53 with its signature taken
    # where the jump puts the filter, 2.97 before; seeds 1-8: 2.3-3.3, and seed 4's -1.9)
    assert abs(core.jumps[0].nu - 3.0) < 0.25 * 3.0, core.jumps[0]
    xu = core.ekf.theta[core.ekf.idx["Xu"] - model.NX]
    assert abs(xu - 3.0) < 0.2 * 3.0, xu


def _margin_cell(xu: float, case: str = "fault-case-2", speed_mps: float = 1.0,
                 **core) -> tuple[bool, object]:
    """The report's margins cell, by default fault case 2 at 1 m/s (Xu steps at 20 s, in
    cruise), flown as the margins campaign flies it (its survival watch); the verdict and the
    core."""
    from gcs_tools import scenario
    from gcs_tools.report.flights.cases import MARGIN_MAX_PATH_M
    from gcs_tools.report.flights.jobs import Job, make_scenario
    from gcs_tools.report.flights.watch import SurvivalWatch, survived

    scn = make_scenario(Job(case, "fta-mpc", speed_mps=speed_mps, fault_value=xu,
                            core=tuple(core.items())))
    box: dict = {}
    m = scenario.run_inproc(scn, controller="fta-mpc", on_core=lambda c: box.setdefault("c", c),
                            stop=SurvivalWatch(scn, "fta-mpc", MARGIN_MAX_PATH_M))
    m["job"] = {"window_s": None}
    return survived(m), box["c"]


@pytest.mark.inproc
def test_a_vehicle_near_its_limit_is_not_probed_and_survives_the_oracles_margin():
    """Fault case 1 at 3 m/s with Xu 2.5 (the margins cell's oracle survives 2.5, fails 2.56):
    Xu is identified (2.50, its sd under probe_sigma), but the fault in force keeps the probing
    on, and with the pitch swinging +-45 deg on the unstable u mode the probe's kicks crashed it
    at 44.6 s. Probing waits while roll or pitch is beyond CoreConfig.probe_max_tilt_rad (15
    deg): the mission completes. Unlimited, it crashes as before."""
    ok, core = _margin_cell(2.5, "fault-case-1", 3.0)
    assert ok
    assert core.faults_raised == ["Xu"]
    assert not _margin_cell(2.5, "fault-case-1", 3.0, probe_max_tilt_rad=math.inf)[0]


def test_the_innovation_test_opens_xu_wide_within_0_05_s_and_the_cell_survives_xu_3():
    """Fault case 2 at 1 m/s with Xu stepping to 3.125 (the oracle survives 3.3125; 3.0 before
    the jerk-limited guidance, whose calmer cruise survives 3.0 even with the inflation
    alone): the monitor's
    band opens Xu 0.18 s after the step, u runs away on the +2.8 rad/s pole and the vehicle
    crashes. The u channel's innovation test (CoreConfig.innovation_open, window 2) opens it
    0.04 s after the step, with Xu's standard deviation raised to CoreConfig.innovation_open_sd
    (the x50 inflation alone leaves it at 0.28, which the filter's updates take a quarter of a
    second to cross): the cell survives. With the inflation alone it crashes."""
    ok, core = _margin_cell(3.125)
    assert ok
    assert len(core.innovation_opens) == 1 and 20.0 < core.innovation_opens[0] <= 20.05, (
        core.innovation_opens)
    narrow_ok, narrow = _margin_cell(3.125, innovation_open_sd=0.0)  # the inflation alone
    assert not narrow_ok and narrow.innovation_opens == core.innovation_opens


def _gusty_xu_step(**core) -> tuple[bool, object, list]:
    """Fault case 2 at 1.5 m/s in 2.5 m/s of wind from the west with 0.5 m/s of turbulence,
    seed 2, Xu stepping to 2.0 at 20 s (a cell of the report's wind sweep: the oracle
    survives it), flown to 30 s: whether it is still flying then, the core, and per cycle
    (t, the Xu estimate the cycle's solve used)."""
    from gcs_tools import scenario
    from gcs_tools.report.flights.jobs import Job, make_scenario

    wind = (("speed_mps", 2.5), ("from_deg", 270.0), ("turb_mps", 0.5))
    scn = make_scenario(Job("fault-case-2", "fta-mpc", speed_mps=1.5, fault_value=2.0, seed=2,
                            wind=wind, core=tuple(core.items())))
    box: dict = {}
    rows: list = []

    def stop(t, truth, out, pe):
        c = box["c"]
        rows.append((t, float(out.estimate.theta[c.config.theta_names.index("Xu")])))
        return "enough" if t >= 30.0 else None

    m = scenario.run_inproc(scn, seed=2, on_core=lambda c: box.setdefault("c", c), stop=stop)
    return m["stopped"] == "enough" and not m["crashed"], box["c"], rows


@pytest.mark.inproc
def test_an_xu_step_in_gusty_air_is_flown_from_the_cycle_the_innovation_test_finds_it():
    """In turbulence the innovation test runs with the higher bound
    (CoreConfig.innovation_gusty_threshold), and the update it fires on is made again with Xu
    opened (innovation_reupdate): that cycle's estimate, which its solve plans with, has Xu
    moved already (1.03 for the true 2.0, at its bound 5 the next cycle; without the
    re-update -0.01, moving only the next cycle), and the helicopter survives the step. The
    test shut in gusty air (the bound 0, as it was), the monitor's band opens Xu 0.16 s after
    the step and it crashes 1.3 s after it; without the re-update, Xu moves from
    the next update on, the model two cycles after the opening, and it crashes too."""
    ok, core, rows = _gusty_xu_step()
    assert ok
    assert len(core.innovation_opens) == 1 and 20.0 < core.innovation_opens[0] <= 20.1, (
        core.innovation_opens)
    xu_at = dict(rows)
    assert xu_at[core.innovation_opens[0]] > 0.5, rows
    gated_ok, gated, _ = _gusty_xu_step(innovation_gusty_threshold=0.0)
    assert not gated_ok and gated.innovation_opens == []
    late_ok, late, late_rows = _gusty_xu_step(innovation_reupdate=False)
    assert not late_ok and late.innovation_opens == core.innovation_opens
    assert dict(late_rows)[late.innovation_opens[0]] < 0.5


@pytest.mark.inproc
def test_the_innovation_test_waits_out_the_filters_start_up_when_airborne():
    """stability-2 starts airborne at u 6 ft/s. From a belief at rest its first innovations are
    the filter's start-up transient, not a step: opened on them at 0.02 s, with the re-update,
    the transient went into Xu and FAULT Xu was raised. Either guard keeps it out: the wide
    belief a core found airborne starts from (CoreConfig.airborne_start_wide: the first update
    sets u) or the test's warm-up (innovation_warmup_s)."""
    from gcs_tools import scenario

    for wide, warmup, opened in ((True, 2.0, False), (True, 0.0, False), (False, 2.0, False),
                                 (False, 0.0, True)):
        scn = scenario.load("stability-2")
        scn.core = {**scn.core, "innovation_warmup_s": warmup, "airborne_start_wide": wide}
        cores: list = []
        m = scenario.run_inproc(scn, on_core=cores.append)
        core = cores[0]
        assert bool(core.innovation_opens) == opened, (wide, warmup, core.innovation_opens)
        assert (core.faults_raised == []) == (not opened), (wide, warmup, core.faults_raised)
        assert not m["crashed"]


def test_a_core_found_airborne_does_not_read_the_unknown_state_as_a_fault():
    """stability-1 starts airborne with the yaw damper's state at -1 rad/s, a state no sensor
    measures. From the belief at rest (that state known to 0.01 rad/s) the filter explained the
    yaw rate it drives by Ncol, 3 -> 1.2 in half a second: a false FAULT Ncol and Ncol 2.5 at
    the end. Found airborne, the core starts from a wide belief of the states
    (JointEKF.open_states): no report, Ncol within 5 % of its truth, and the outputs brought
    closer to zero (final output error 0.31 -> 0.17)."""
    from gcs_tools import scenario

    got = {}
    for wide in (True, False):
        scn = scenario.load("stability-1")
        scn.core = {**scn.core, "airborne_start_wide": wide}
        cores: list = []
        m = scenario.run_inproc(scn, on_core=cores.append)
        assert not m["crashed"]
        got[wide] = (cores[0].faults_raised, m["params"]["Ncol"]["final"],
                     m["final_output_error"])
    raised, ncol, err = got[True]
    assert raised == [] and abs(ncol - 3.0) < 0.15 and err < 0.2, got
    raised, ncol, err = got[False]
    assert raised == ["Ncol"] and ncol < 2.8 and err > 0.25, got


@pytest.mark.unit
def test_the_innovation_test_is_built_only_when_asked_and_refuses_a_bad_window():
    nominal = model.load("hover")
    assert FlightCore(nominal, CoreConfig()).innovation is not None  # on by default
    assert FlightCore(nominal, CoreConfig(innovation_open=False)).innovation is None
    on = FlightCore(nominal, CoreConfig(innovation_open=True, innovation_window=6,
                                        innovation_threshold=4.0)).innovation
    assert on is not None and (on.window, on.threshold) == (6, 4.0)
    no_xu = CoreConfig(innovation_open=True, theta_names=("Ac", "Alon"))
    assert FlightCore(nominal, no_xu).innovation is None  # nothing to open
    for bad in ({"innovation_window": 0}, {"innovation_window": 2.0},
                {"innovation_threshold": -1.0}, {"innovation_threshold": math.nan},
                {"innovation_open_sd": -0.1}, {"innovation_open_sd": math.inf},
                {"innovation_gusty_threshold": -1.0}, {"innovation_gusty_threshold": math.inf},
                {"innovation_warmup_s": -1.0}, {"innovation_warmup_s": math.nan}):
        with pytest.raises(ValueError, match="innovation_"):
            CoreConfig(**bad)  # type: ignore[arg-type]


def test_the_innovation_test_leaves_a_low_airspeed_xu_fault_to_the_jump_bank():
    """Fault case 1's step comes in the vertical climb, at centimetres per second of airspeed:
    there a step of the u innovations is not Xu's to explain (opened by them at 6.6 s it was
    reported 0.1 s later than by the jump bank alone), so below
    CoreConfig.innovation_min_airspeed_fps the test is not run."""
    from gcs_tools import scenario

    scn = scenario.load("fault-case-1")
    scn.core = {**scn.core, "innovation_open": True}
    box: dict = {}
    m = scenario.run_inproc(scn, on_core=lambda c: box.setdefault("core", c),
                            stop=lambda t, truth, out, pe: "enough" if t >= 8.0 else None)
    core = box["core"]
    assert core.innovation is not None and core.innovation_opens == []
    assert core.faults_raised == ["Xu"] and [j.name for j in core.jumps] == ["Xu"]
    assert m["fault_detected_s"] is not None and m["fault_detected_s"] <= 2.5, m
    scn.core["innovation_min_airspeed_fps"] = 0.0  # (the gate off: it opens before the jump)
    box.clear()
    scenario.run_inproc(scn, on_core=lambda c: box.setdefault("core", c),
                        stop=lambda t, truth, out, pe: "enough" if t >= 8.0 else None)
    assert box["core"].innovation_opens and box["core"].innovation_opens[0] < 7.0


@pytest.mark.inproc
def test_resting_on_the_ground_the_cyclics_and_pedal_are_neutral_and_nothing_winds_up():
    # Given a core that has flown (a forward-speed setpoint, the MPC's disturbance estimate
    # taken up) and then rests on the ground (the land detector's landed) while guidance still
    # asks for 4 ft/s (over MAVLink, after a landing 2 m off its point): the model predicts the
    # vehicle moving, the ground holds it still, and the disturbance estimate wound the
    # cyclics to their stops within 2 s
    from autopilot.messages import Measurement, Setpoint

    core = FlightCore(model.load("hover"), CoreConfig())
    rng = np.random.default_rng(4)
    sp = Setpoint(0.0, 4.0, 0.0, 0.0, 0.0)
    t = 0.0
    for _ in range(100):  # flying: readings of a slow forward drift
        t += 0.02
        core.step(Measurement(t, np.array([0.5, 0.0, 0.0]) + 0.05 * rng.standard_normal(3),
                              np.zeros(3), np.zeros(3), np.array([t * 0.15, 0.0, -5.0])), sp)
    assert np.abs(core.mpc.d_hat).max() > 0.0
    outs = []
    for _ in range(150):  # three seconds at rest
        t += 0.02
        outs.append(core.step(Measurement(t, np.zeros(3), np.zeros(3), np.zeros(3),
                                          np.array([2.0, 0.0, 0.0])), sp, landed=True))
    # Then the cyclics and the pedal are at neutral from the first resting cycle on, and the
    # disturbance estimate is zero (the next take-off starts from none)
    u = np.array([o.command.u for o in outs])
    assert np.abs(u[:, :3]).max() == 0.0, np.abs(u[:, :3]).max()
    assert np.abs(core.mpc.d_hat).max() == 0.0
