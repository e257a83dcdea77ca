"""FaultMonitor (parameter change: k sigma, floors, persistence) and NisMonitor (consistency).

Given a stream of StateEstimates at the autopilot's 50 Hz, When the estimates move, Then the
events come at the right times with the right fields; noise within k sigma never raises. Random
numbers from a seeded numpy Generator.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from autopilot.fault_monitor import FaultMonitor, NisMonitor
from autopilot.lib import model
from autopilot.messages import StateEstimate

DT = 0.02
NAMES = ("Xu", "Zcol", "Ac")
NOMINAL = {n: getattr(model.load("hover"), n) for n in NAMES}


def estimate(t, values, std):
    """A StateEstimate with the given parameter values and standard deviations."""
    k = len(NAMES)
    P = np.zeros((model.NX + k, model.NX + k))
    P[model.NX:, model.NX:] = np.diag(np.asarray(std, dtype=float) ** 2)
    return StateEstimate(t_s=t, x=np.zeros(model.NX), theta=np.asarray(values, dtype=float),
                         theta_names=NAMES, P=P)


def run(mon, times, values_of_t, std_of_t):
    events = []
    for t in times:
        events += mon.update(estimate(t, values_of_t(t), std_of_t(t)))
    return events


def nominal_vec():
    return np.array([NOMINAL[n] for n in NAMES])


def test_raises_after_hold_not_before_with_the_right_fields():
    # Given a Zcol estimate that leaves nominal by 50 % at t = 1 s, sigma 2 % of nominal
    mon = FaultMonitor(NOMINAL, k_sigma=3.0, hold_s=1.0, clear_s=2.0)
    nom = nominal_vec()
    sigma = 0.02 * np.abs(nom)
    faulty = nom.copy()
    faulty[1] *= 1.5

    def values(t):
        return faulty if t >= 1.0 - 1e-9 else nom

    times = np.round(np.arange(0.0, 1.98 + 1e-9, DT), 9)
    # When it has been off for 0.98 s: nothing yet
    assert run(mon, times, values, lambda t: sigma) == []
    assert mon.active == {}
    # Then at 1.0 s off (t = 2.0) it raises, once
    events = mon.update(estimate(2.0, faulty, sigma))
    assert len(events) == 1
    ev = events[0]
    assert (ev.param, ev.active, ev.t_s) == ("Zcol", True, 2.0)
    assert ev.estimate == pytest.approx(faulty[1])
    assert ev.nominal == pytest.approx(nom[1])
    assert ev.sigma == pytest.approx(sigma[1])
    assert set(mon.active) == {"Zcol"}
    assert mon.update(estimate(2.02, faulty, sigma)) == []  # no repeat


def test_other_evidence_starts_the_hold_when_significant_within_hold_s_not_only_at_once():
    """A confirmed jump (autopilot.jump_glr) tells the monitor Xu has held since 0.6 s, at
    1.0 s. The estimate the jump leaves is just short of significant at first (its variance
    floored): the hold still counts from 0.6 s once an update within hold_s finds it, not from
    that update; evidence older than hold_s is not used."""
    nom = nominal_vec()
    sigma = 0.02 * np.abs(nom)
    faulty = nom.copy()
    faulty[0] *= 2.0
    for first_significant, raised_at in ((1.02, 1.1), (1.6, 2.1)):
        mon = FaultMonitor(NOMINAL, k_sigma=3.0, hold_s=0.5, clear_s=2.0)
        mon.evidence("Xu", 0.6, 1.0)
        times = np.round(np.arange(1.0, 3.0, DT), 9)
        events = run(mon, times, lambda t, f=first_significant: faulty if t >= f - 1e-9 else nom,
                     lambda t: sigma)
        assert [(e.param, e.active) for e in events] == [("Xu", True)]
        assert events[0].t_s == pytest.approx(raised_at)


def test_clears_after_clear_s_back_at_nominal():
    mon = FaultMonitor(NOMINAL, hold_s=1.0, clear_s=2.0)
    nom = nominal_vec()
    sigma = 0.02 * np.abs(nom)
    faulty = nom.copy()
    faulty[0] *= 2.0  # Xu doubles from 0 s to 5 s, then returns
    times = np.round(np.arange(0.0, 10.0, DT), 9)
    events = run(mon, times, lambda t: faulty if t < 5.0 else nom, lambda t: sigma)
    assert [(e.param, e.active) for e in events] == [("Xu", True), ("Xu", False)]
    assert events[0].t_s == pytest.approx(1.0)
    assert events[1].t_s == pytest.approx(7.0)  # back at 5.0 s, clear_s = 2 s
    assert events[1].estimate == pytest.approx(nom[0])
    assert mon.active == {}


def test_short_excursion_does_not_raise():
    mon = FaultMonitor(NOMINAL, hold_s=1.0)
    nom = nominal_vec()
    off = nom * 2.0
    times = np.round(np.arange(0.0, 5.0, DT), 9)
    assert run(mon, times, lambda t: off if 1.0 <= t < 1.9 else nom, lambda t: 0.01 * abs(nom)) \
        == []


def test_noise_within_k_sigma_never_raises():
    # Given estimates scattered about nominal with their own sigma (seeded), 100 s at 50 Hz
    rng = np.random.default_rng(42)
    mon = FaultMonitor(NOMINAL, k_sigma=3.0, hold_s=1.0, min_rel=0.0)
    nom = nominal_vec()
    sigma = 0.05 * np.abs(nom)
    times = np.round(np.arange(0.0, 100.0, DT), 9)
    events = run(mon, times, lambda t: nom + sigma * rng.standard_normal(3), lambda t: sigma)
    assert events == [] and mon.active == {}


def test_floor_guards_against_tiny_sigma():
    # A converged filter (sigma 1e-6 of nominal): a 5 % change is below the 10 % floor, 30 % not
    nom = nominal_vec()
    sigma = 1e-6 * np.abs(nom)
    times = np.round(np.arange(0.0, 10.0, DT), 9)  # one raise, then two more (hold_more_s)
    small = FaultMonitor(NOMINAL, min_rel=0.1)
    assert run(small, times, lambda t: nom * 1.05, lambda t: sigma) == []
    big = FaultMonitor(NOMINAL, min_rel=0.1)  # (the two more: above min_rel_more, 0.25)
    events = run(big, times, lambda t: nom * 1.3, lambda t: sigma)
    assert sorted(e.param for e in events) == sorted(NAMES)
    # an absolute floor per parameter works the same way
    absf = FaultMonitor(NOMINAL, min_rel=0.0, min_abs={"Xu": 1.0, "Zcol": 1e3, "Ac": 1.0})
    assert run(absf, times, lambda t: nom * 1.2, lambda t: sigma) == []


def test_unknown_names_and_non_finite_estimates_are_ignored():
    mon = FaultMonitor({"Xu": NOMINAL["Xu"]}, hold_s=0.5)
    nom = nominal_vec()
    bad = nom * 3.0
    bad[0] = np.nan
    times = np.round(np.arange(0.0, 3.0, DT), 9)
    assert run(mon, times, lambda t: bad, lambda t: 0.01 * abs(nom)) == []


def test_nis_monitor_consistent_window_is_not_flagged():
    # Given NIS samples from the chi-square law of a consistent 8-measurement filter, 60 s
    rng = np.random.default_rng(7)
    mon = NisMonitor(dof=8, window_s=2.0, threshold=0.999)
    flags = [mon.update(t, rng.chisquare(8)).inconsistent for t in np.arange(0.0, 60.0, DT)]
    assert not any(flags)
    # the bound is the chi-square quantile of the window's sum, per sample
    n = 100
    assert mon.bound(n) == pytest.approx(chi2.ppf(0.999, 8 * n) / n)
    assert 8.0 < mon.bound(n) < 10.0


def test_nis_monitor_flags_inflated_nis_within_a_window_and_recovers():
    rng = np.random.default_rng(8)
    mon = NisMonitor(dof=8, window_s=2.0, threshold=0.999)
    times = np.arange(0.0, 30.0, DT)
    raised, cleared = [], []
    for t in times:
        scale = 3.0 if 10.0 <= t < 20.0 else 1.0  # the innovations 1.7 times too large
        h = mon.update(t, scale * rng.chisquare(8))
        if h.changed:
            (raised if h.inconsistent else cleared).append(t)
    assert len(raised) == 1 and 10.0 < raised[0] < 12.0
    assert len(cleared) == 1 and 20.0 < cleared[0] < 22.0
    assert not mon.inconsistent


def test_nis_monitor_waits_for_samples_and_skips_nan():
    mon = NisMonitor(dof=4, window_s=1.0, min_samples=10)
    for k in range(9):
        h = mon.update(k * DT, 1e6)
        assert not h.inconsistent and np.isnan(h.mean_nis)
    assert mon.update(0.2, np.nan).n == 9  # no measurement update: skipped
    assert mon.update(0.22, 1e6).inconsistent


def test_invalid_arguments_are_refused():
    with pytest.raises(ValueError):
        NisMonitor(dof=0)
    with pytest.raises(ValueError):
        NisMonitor(dof=8, threshold=3.0)
    with pytest.raises(ValueError):
        FaultMonitor(NOMINAL, k_sigma=0.0)


# -- the hypotheses: which parameter changed ---------------------------------------------------

NAMES5 = ("Xu", "Zcol", "Ncol", "Ac", "Alon")
NOM5 = {n: getattr(model.load("hover"), n) for n in NAMES5}


def estimate5(t, values, P):
    k = len(NAMES5)
    Pa = np.zeros((model.NX + k, model.NX + k))
    Pa[model.NX:, model.NX:] = P
    return StateEstimate(t_s=t, x=np.zeros(model.NX), theta=np.asarray(values, dtype=float),
                         theta_names=NAMES5, P=Pa)


def feed(mon, times, values, P):
    events = []
    for t in times:
        events += mon.update(estimate5(t, values(t) if callable(values) else values, P))
    return events


def correlated_ac_alon():
    """sigma Ac 0.1, Alon 0.002, correlation 0.95: a step of Ac drags Alon with it."""
    sd = np.array([0.05, 1.0, 0.1, 0.1, 0.002])
    C = np.eye(5)
    C[3, 4] = C[4, 3] = 0.95
    P = C * np.outer(sd, sd)
    nom = np.array([NOM5[n] for n in NAMES5])
    off = nom.copy()
    off[3] += 1.0  # Ac +10 sigma
    off[4] += 0.95 * 10 * 0.002 + 0.0  # Alon where the correlation puts it: +9.5 sigma
    return P, nom, off


def test_a_parameter_dragged_by_a_correlated_one_is_not_reported():
    # Given Ac stepped at 0 s and Alon dragged along the joint covariance's correlation for
    # 2.5 s (9.5 sigma and 19 % of its nominal value off on its own), then back
    P, nom, off = correlated_ac_alon()
    ac_only = off.copy()
    ac_only[4] = nom[4]
    times = np.round(np.arange(0.0, 10.0, DT), 9)

    def values(t):
        return off if t < 2.5 else ac_only
    # When the hypotheses judge it: Ac alone, once; Alon (explained by Ac at first, then a
    # further hypothesis held for hold_more_s) never
    joint = FaultMonitor(NOM5, hold_s=0.5)
    events = feed(joint, times, values, P)
    assert [(e.param, e.active) for e in events] == [("Ac", True)]
    assert events[0].t_s == pytest.approx(0.5)
    # parameter by parameter with one hold (the k-sigma test), Alon as well
    alone = FaultMonitor(NOM5, hold_s=0.5, joint=False, hold_more_s=0.0, min_rel_more=0.1)
    assert sorted(e.param for e in feed(alone, times, values, P) if e.active) == ["Ac", "Alon"]


def test_collective_loss_names_zcol_and_ncol():
    sd = np.array([0.05, 1.0, 0.1, 0.1, 0.002])
    P = np.diag(sd ** 2)
    nom = np.array([NOM5[n] for n in NAMES5])
    off = nom.copy()
    off[1:3] *= 0.5  # the collective's effectiveness halved
    events = feed(FaultMonitor(NOM5, hold_s=0.5), np.round(np.arange(0.0, 2.0, DT), 9), off, P)
    assert sorted(e.param for e in events) == ["Ncol", "Zcol"]
    assert [e.t_s for e in events] == [pytest.approx(0.5)] * 2


def test_a_second_fault_waits_the_longer_hold_and_rearm_keeps_the_faults_in_force():
    sd = np.array([0.05, 1.0, 0.1, 0.1, 0.002])
    P = np.diag(sd ** 2)
    nom = np.array([NOM5[n] for n in NAMES5])
    xu = nom.copy()
    xu[0] = 2.0
    both = xu.copy()
    both[3] = 3.0
    mon = FaultMonitor(NOM5, hold_s=0.5, hold_more_s=3.0)
    times = np.round(np.arange(0.0, 20.0, DT), 9)
    events = feed(mon, times, lambda t: both if t >= 10.0 else xu, P)
    assert [(e.param, round(e.t_s, 2)) for e in events] == [("Xu", 0.5), ("Ac", 13.0)]
    mon.rearm()
    assert set(mon.active) == {"Xu", "Ac"}
    assert feed(mon, [20.0, 20.02], both, P) == []  # in force: not raised again


def test_while_a_fault_is_in_force_a_further_one_needs_the_larger_floor():
    # Given Xu in force (its wind held: the gusts it no longer follows drag the others), When
    # the collective then drifts 12 % off with a small sigma (fault-case-xu-wind's collective
    # during a gust), Then it is not reported; a 40 % loss, a fault of the monitor's sizes, is
    sd = np.array([0.05, 0.3, 0.02, 0.1, 0.002])
    P = np.diag(sd ** 2)
    nom = np.array([NOM5[n] for n in NAMES5])
    xu = nom.copy()
    xu[0] = 1.0
    drift, loss = xu.copy(), xu.copy()
    drift[1:3] *= 0.88
    loss[1:3] *= 0.6
    mon = FaultMonitor(NOM5, hold_s=0.5, hold_more_s=3.0)
    assert mon.threshold("Zcol", 0.0) == pytest.approx(0.1 * abs(NOM5["Zcol"]))
    times = np.round(np.arange(0.0, 30.0, DT), 9)
    events = feed(mon, times, lambda t: drift if t >= 10.0 else xu, P)
    assert [e.param for e in events] == ["Xu"]
    assert mon.threshold("Zcol", 0.0) == pytest.approx(0.25 * abs(NOM5["Zcol"]))  # in force
    events = feed(mon, np.round(np.arange(30.0, 40.0, DT), 9), loss, P)
    assert sorted(e.param for e in events) == ["Ncol", "Zcol"]
    # alone, the same 12 % drift is a fault (the floor is min_rel then)
    alone = nom.copy()
    alone[1:3] *= 0.88
    fresh = FaultMonitor(NOM5, hold_s=0.5, hold_more_s=3.0)
    assert sorted(e.param for e in feed(fresh, times[:100], alone, P)) == ["Ncol", "Zcol"]
    with pytest.raises(ValueError, match="min_rel_more"):
        FaultMonitor(NOM5, min_rel_more=-0.1)


# -- the flight core at arming ------------------------------------------------------------------

@pytest.mark.unit
def test_arming_reopens_the_parameter_belief_and_keeps_the_faults_in_force():
    # (with CoreConfig.arm_reanchor off: the values kept; on, the default, see below)
    from autopilot.core import ARM_REOPEN_K, CoreConfig, FlightCore
    from autopilot.estimation import DEFAULT_THETA_P0

    nominal = model.load("hover")
    core = FlightCore(nominal, CoreConfig(arm_reanchor=False))
    names = core.config.theta_names
    theta, P = core.ekf.theta_belief()
    i_xu = names.index("Xu")
    theta[i_xu] = 2.0  # an Xu fault learnt on the last flight, believed to 1e-4 ...
    P = P * 1e-4  # ... and every parameter narrowed by it
    core.ekf.set_theta_belief(theta, P)
    mon = core.monitor
    est = core.ekf.estimate()
    for t in np.round(np.arange(0.0, 1.1, DT), 9):
        mon.update(StateEstimate(t_s=t, x=est.x, theta=est.theta, theta_names=names, P=est.P))
    assert set(mon.active) == {"Xu"}
    core.handed_over = True
    core.arm()
    theta2, P2 = core.ekf.theta_belief()
    assert np.array_equal(theta2, theta)  # the values are kept: the data decides
    for i, n in enumerate(names):
        want = DEFAULT_THETA_P0[n]
        if n == "Xu":
            want = ((2.0 - nominal.Xu) / ARM_REOPEN_K) ** 2
        assert P2[i, i] == pytest.approx(want), n
    corr = P / np.sqrt(np.outer(np.diag(P), np.diag(P)))
    assert np.allclose(P2 / np.sqrt(np.outer(np.diag(P2), np.diag(P2))), corr)
    assert set(mon.active) == {"Xu"} and not core.handed_over


# -- the fast path against the reference formulas -----------------------------------------------

def direction_vector(mon, name):
    hyp = dict(mon.hypotheses)[name]
    return np.array([hyp.get(n, 0.0) for n in NAMES5])


def random_belief(rng, n=5):
    """Random correlated covariances with the joint filter's spread of scales (Zcol's variance
    ~1, Alon's ~1e-4), some correlations near +-1, and a deviation of a few sigma."""
    sd = np.array([0.1, 1.0, 0.1, 0.1, 0.01]) * np.exp(rng.uniform(-3.0, 1.0, n))
    A = rng.standard_normal((n, n + int(rng.integers(0, 3))))
    C = A @ A.T + rng.uniform(1e-4, 1.0) * np.eye(n)
    C /= np.sqrt(np.outer(np.diag(C), np.diag(C)))
    P = C * np.outer(sd, sd)
    d = sd * rng.normal(0.0, 4.0, n)
    return d, P


def test_the_fast_statistics_match_the_reference_formula():
    # Given 200 seeded random beliefs, and the faults in force none, one or two hypotheses
    from autopilot.fault_monitor import glr_reference

    rng = np.random.default_rng(14)
    names = [h for h, _ in FaultMonitor(NOM5).hypotheses]
    nom = np.array([NOM5[n] for n in NAMES5])
    worst = 0.0
    for trial in range(200):
        d, P = random_belief(rng)
        joint = trial % 5 != 4
        mon = FaultMonitor(NOM5, joint=joint)
        raised = list(rng.choice(names, size=int(rng.integers(0, 3)), replace=False))
        if "col" in raised:
            raised = [r for r in raised if r not in ("Zcol", "Ncol")]
        mon._raised = {r: [] for r in raised}  # the faults in force (their reports aside)
        # When the monitor's fast path computes every hypothesis's statistic
        stats = mon.statistics(estimate5(0.0, nom + d, P))
        # Then each the monitor judges equals the reference's (pseudo-inverse, solves) to
        # 1e-6 (a candidate whose parameters are in force already is not judged)
        in_force = {p for r in raised for p in dict(mon.hypotheses)[r]}
        for h in names:
            if h not in raised and in_force & set(dict(mon.hypotheses)[h]):
                continue
            base = [direction_vector(mon, r) for r in raised if r != h]
            ref = glr_reference(d, P, base, direction_vector(mon, h), joint=joint)
            got = stats[h]
            for g, r in zip(got, ref, strict=True):
                err = abs(g - r) / max(abs(r), 1e-6 * (1.0 + abs(r)), 1e-12)
                worst = max(worst, err)
                assert g == pytest.approx(r, rel=1e-6, abs=1e-9), (trial, h, raised, got, ref)
    assert worst < 1e-6


def test_the_fast_path_falls_back_to_the_reference_off_positive_definite():
    # A parameter known exactly (variance 0) and a covariance that is not positive definite
    from autopilot.fault_monitor import glr_reference

    nom = np.array([NOM5[n] for n in NAMES5])
    sd = np.array([0.05, 1.0, 0.1, 0.1, 0.002])
    d = 5.0 * sd
    mon = FaultMonitor(NOM5)
    known = np.diag(sd ** 2)
    known[4, 4] = 0.0
    stats = mon.statistics(estimate5(0.0, nom + d, known))
    assert stats["Alon"] == (0.0, 0.0)  # nothing to test on a parameter known exactly
    # the others are judged as without it (the reference's inf * 0 would blind them all)
    rest = glr_reference(d[:4], known[:4, :4], [], np.eye(4)[0])
    assert stats["Xu"] == pytest.approx(rest, rel=1e-9)
    indefinite = np.diag(sd ** 2)
    indefinite[0, 1] = indefinite[1, 0] = 2.0 * sd[0] * sd[1]  # correlation 2
    stats = mon.statistics(estimate5(0.0, nom + d, indefinite))
    for i, h in enumerate(NAMES5):
        assert stats[h] == pytest.approx(glr_reference(d, indefinite, [], np.eye(5)[i]),
                                         rel=1e-9, abs=1e-12)


@pytest.mark.unit
def test_arming_ends_the_wind_hold_and_starts_the_wind_again_from_zero():
    # Given a core whose horizontal wind was held after a fault (random walk 0, covariance
    # narrowed to 0.05 ft/s) until well after the landing
    from autopilot.core import CoreConfig, FlightCore
    from autopilot.estimation import DEFAULT_WIND_P0

    def held_core(**cfg):
        core = FlightCore(model.load("hover"), CoreConfig(**cfg))
        q = core.ekf.wind_noise()
        core.ekf.set_wind_belief(w, np.diag([0.05 ** 2, 0.05 ** 2, 0.3 ** 2]))
        core.ekf.set_wind_noise(q * np.array([0.0, 0.0, 1.0]))
        core.wind.held, core.wind.until = (True, True, True), [1e9] * 3
        return core, q

    w = np.array([3.0, -1.0, 0.2])
    core, q = held_core()
    fresh = FlightCore(model.load("hover")).ekf.wind_belief()
    # When it arms for the next flight
    core.arm()
    # Then the wind is the new flight's to learn, as a fresh core's: zero with the prior's
    # covariance (CoreConfig.arm_wind_zero), its noise back, and no hold pending
    w2, P2 = core.ekf.wind_belief()
    assert np.array_equal(w2, np.zeros(3)) and np.array_equal(w2, fresh[0])
    assert np.array_equal(P2, np.diag(DEFAULT_WIND_P0)) and np.array_equal(P2, fresh[1])
    assert np.array_equal(core.ekf.wind_noise(), q)
    assert not any(core.wind.held) and core.wind.until == [-np.inf] * 3
    # with arm_wind_zero off: the mean kept, the variances at least the prior's
    core, q = held_core(arm_wind_zero=False)
    core.arm()
    w2, P2 = core.ekf.wind_belief()
    assert np.array_equal(w2, w)
    assert np.allclose(np.diag(P2), DEFAULT_WIND_P0)
    assert np.array_equal(core.ekf.wind_noise(), q)
    # ... and a wind belief already wider than the prior is left as it is
    core.ekf.set_wind_belief(w, np.diag(4.0 * DEFAULT_WIND_P0))
    core.arm()
    assert np.allclose(np.diag(core.ekf.wind_belief()[1]), 4.0 * DEFAULT_WIND_P0)


def test_a_deferred_update_raises_nothing_and_the_raise_goes_out_once_it_is_not():
    # Given a Zcol 50 % off from t = 0, judged with the sensor check's decision pending
    mon = FaultMonitor(NOMINAL, k_sigma=3.0, hold_s=0.5)
    nom = nominal_vec()
    sigma = 0.02 * np.abs(nom)
    faulty = nom.copy()
    faulty[1] *= 1.5
    # When every update for 1 s (twice the hold) is deferred: nothing is raised
    for t in np.round(np.arange(0.0, 1.0 + 1e-9, DT), 9):
        assert mon.update(estimate(t, faulty, sigma), defer=True) == []
    assert mon.active == {}
    # Then the first update not deferred raises it (its hold ran meanwhile)
    assert [e.param for e in mon.update(estimate(1.02, faulty, sigma))] == ["Zcol"]
    # and once a pending raise is explained otherwise (drop_pending) its hold starts again
    mon2 = FaultMonitor(NOMINAL, k_sigma=3.0, hold_s=0.5)
    for t in np.round(np.arange(0.0, 1.0 + 1e-9, DT), 9):
        mon2.update(estimate(t, faulty, sigma), defer=True)
    mon2.drop_pending()
    assert mon2.update(estimate(1.02, faulty, sigma)) == []
    assert [e.param for e in mon2.update(estimate(1.52, faulty, sigma))] == ["Zcol"]


def test_a_smaller_u_bias_is_the_sensors_not_an_xu_fault():
    # Given sensor-bias-u with a 1 m/s bias (the soak's; over MAVLink, seed 23, it raised a
    # false FAULT Xu 0.6 s after the onset): the innovation test opens Xu within 0.04 s and the
    # monitor's 0.5 s hold ran out 0.02-0.1 s before the sensor check flagged
    import dataclasses

    from gcs_tools import scenario

    base = scenario.load("sensor-bias-u")
    scn = dataclasses.replace(base, faults=[dict(base.faults[0], value=1.0)], duration_s=30.0,
                              seed=1, criteria={})
    cores: list = []
    m = scenario.run_inproc(scn, on_core=cores.append)
    # When it is flown in process, Then the u reading is found biased within 1 s and no
    # parameter fault is reported
    core = cores[0]
    assert core.sensor_fault is not None and core.sensor_fault[:2] == ("U", "bias")
    assert core.sensor_fault[2] - 20.0 < 1.0
    assert core.faults_raised == [], m.get("faults_reported")


def test_a_model_fault_after_a_sensor_fault_is_still_found():
    # Given sensor-bias-u (u biased 1.5 m/s from 20 s, identified and corrected within 1 s; the
    # sensor check keeps the reading faulty for good) and the collective losing 70 % of its
    # effectiveness at 45 s: the parameters were held, and the monitor silent, for as long as
    # the check called the sensors inconsistent, i.e. for the rest of the flight (and over
    # MAVLink for every later mission of the process)
    import dataclasses

    from gcs_tools import scenario

    base = scenario.load("sensor-bias-u")
    scn = dataclasses.replace(base, faults=[*base.faults, {"param": "col", "value": 0.3,
                                                           "at_s": 45.0}],
                              duration_s=60.0, criteria={})
    cores: list = []
    scenario.run_inproc(scn, on_core=cores.append)
    # When it is flown in process, Then the collective's loss is reported within 3 s, and
    # nothing else
    core = cores[0]
    assert core.sensor_fault is not None and core.sensor_fault[:2] == ("U", "bias")
    assert sorted(core.faults_raised) == ["Ncol", "Zcol"]
    assert core.first_fault_s is not None and 45.0 < core.first_fault_s < 48.0


def fly_sensor_fault_cleared(at_s, clear_s, model_fault, until_s, speed=1.5, seed=3):
    """The double circle in process (the plant library and the flight core, lockstep, as
    gcs_tools.scenario.run_inproc flies it) with u biased 1 m/s from at_s to clear_s (the
    ground station clearing it, as the soak does) and a model fault; the flight core after."""
    from autopilot.core import FlightCore
    from autopilot.guidance import Guidance
    from autopilot.messages import Measurement
    from gcs_tools import scenario
    from sitl.faults import SENSOR_CHANNELS, ModelFault, SensorFault, SensorMode
    from sitl.plant import NavSensor, Plant, PlantConfig
    from sitl.sim_params import DEFAULT_NOISE

    scn = scenario.Scenario("cleared", mission={"name": "double_circle", "speed_mps": speed},
                            seed=seed)
    sched = scenario._schedule(scn)
    u = SENSOR_CHANNELS.index("U")
    sched.set_sensor_fault(SensorFault(u, SensorMode.BIAS, 1.0, int(at_s * 1e6)))
    sched.set_model_fault(ModelFault(*model_fault))
    s_rng, w_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    nominal = model.load("hover")
    home = scenario.HOME
    plant = Plant(nominal, PlantConfig(home_lat_deg=home[0], home_lon_deg=home[1],
                                       home_alt_m=home[2]), scenario._initial(scn), sched,
                  rng=w_rng)
    sensor = NavSensor(list(DEFAULT_NOISE.values()), sched, s_rng)
    mission = scenario.build_mission(scn)
    assert mission is not None
    guidance = Guidance(mission)
    assert guidance.start()[0]
    core = FlightCore(nominal)
    while plant.s.t_us < int(until_s * 1e6):
        truth = plant.truth()
        assert not truth.crashed
        if truth.t_s >= clear_s and u in sched.sensor:
            sched.set_sensor_fault(None, u)
        nav = sensor.measure(truth)
        meas = Measurement.from_si(truth.t_s, nav.vel_body_mps, nav.rates_radps,
                                   nav.euler_rad, nav.pos_ned_m)
        sp, status = guidance.update(truth.t_s, *core.navigation(meas), truth.on_ground)
        out = core.step(meas, sp, landed=truth.on_ground, excite=nav.pos_ned_m[2] < -3.0)
        plant.set_command(out.command.u, True)
        plant.advance(int(1e6 / core.config.rate_hz))
    return core


def test_a_sensor_fault_that_goes_away_is_no_model_fault_and_one_after_it_is_found():
    # Given u biased 1 m/s from 30 s, identified and corrected, the bias gone at 43 s (the
    # correction is then wrong by as much, until the check's bias estimate follows), and the
    # collective losing 70 % of its effectiveness at 70 s
    core = fly_sensor_fault_cleared(30.0, 43.0, ("col", 0.3, int(70e6)), 74.0)
    # Then the bias is identified, nothing is reported for the 27 s after it went (held while
    # the check disagrees again, the parameters rolled back), and the model fault is
    assert core.sensor_fault is not None and core.sensor_fault[:2] == ("U", "bias")
    assert "Xu" not in core.faults_raised
    assert core.first_fault_s is not None and 70.0 < core.first_fault_s < 73.0, (
        core.first_fault_s, core.faults_raised)


def test_arming_with_reanchor_starts_a_parameter_in_fault_from_nominal():
    # Given an Xu fault learnt and raised on the last flight (Xu 2.0, believed to 1e-4)
    from autopilot.core import ARM_REOPEN_K, FlightCore

    nominal = model.load("hover")
    core = FlightCore(nominal)  # (CoreConfig.arm_reanchor: the default)
    names = core.config.theta_names
    theta, P = core.ekf.theta_belief()
    i_xu = names.index("Xu")
    theta[i_xu] = 2.0
    core.ekf.set_theta_belief(theta, P * 1e-4)
    est = core.ekf.estimate()
    for t in np.arange(0.0, 1.0, DT):
        core.monitor.update(StateEstimate(t_s=t, x=est.x, theta=est.theta, theta_names=names,
                                          P=est.P))
    assert set(core.monitor.active) == {"Xu"}
    # When the next flight is armed
    core.arm()
    theta2, P2 = core.ekf.theta_belief()
    # Then Xu starts from nominal, its variance still wide enough to find the fault again,
    # and the other parameters keep their values
    assert theta2[i_xu] == pytest.approx(nominal.Xu)
    assert P2[i_xu, i_xu] >= ((2.0 - nominal.Xu) / ARM_REOPEN_K) ** 2 * (1 - 1e-9)
    others = [i for i in range(len(names)) if i != i_xu]
    assert np.array_equal(theta2[others], theta[others])
