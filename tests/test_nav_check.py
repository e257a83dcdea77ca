"""Sensor faults told apart from helicopter faults: the kinematic consistency check
(autopilot.nav_check) on synthetic data, then in flight (in process and through the processes)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from autopilot import nav_check, nav_kinematics
from autopilot.core_config import CoreConfig
from autopilot.lib.frames import body_to_ned
from autopilot.nav_check import CHANNELS, SENSORS, NavCheck
from gcs_tools import scenario

DT = 0.02


def _flight(rng: np.random.Generator, seconds: float, fault=None, after=None):
    """A helicopter on a turning, climbing path (exact kinematics) read by noisy sensors
    (the plant's default noise). fault(t, y) may alter the readings
    [u v w p q r phi th psi N E D]; after(nc) is called after every update."""
    pos = np.zeros(3)
    psi = 3.0  # near the wrap at +-pi: the heading crosses it
    nc = NavCheck()
    out = []
    sig = np.array([0.05] * 3 + [0.005] * 3 + [0.002, 0.002, 0.005] + [0.05, 0.05, 0.1])
    for k in range(int(seconds / DT)):
        t = k * DT
        vb = np.array([2.0 + math.sin(0.3 * t), 0.3 * math.cos(0.5 * t), -0.5])
        # the plant's kinematics: phi' = p, theta' = q (Mettler's linearisation), and
        # psi' = (q sin phi + r cos phi) / cos theta
        phi, th = 0.2 * math.sin(0.5 * t), 0.03 * math.cos(0.1 * t)
        pqr = np.array([0.1 * math.cos(0.5 * t), -0.003 * math.sin(0.1 * t), 0.2])
        psi_dot = (pqr[1] * math.sin(phi) + pqr[2] * math.cos(phi)) / math.cos(th)
        y = np.concatenate([vb, pqr, [phi, th, psi], pos]) + sig * rng.standard_normal(12)
        if fault is not None:
            y = fault(t, y)
        y[8] = (y[8] + math.pi) % (2 * math.pi) - math.pi
        out.append(nc.update(t, y[0:3], y[3:6], y[6:9], y[9:12]))
        if after is not None:
            after(nc)
        # exact kinematics to the next sample (fine sub-steps)
        for _ in range(20):
            pos = pos + DT / 20 * (body_to_ned(phi, th, psi) @ vb)
            psi += DT / 20 * psi_dot
    return out


def test_consistent_sensors_are_not_flagged_and_the_heading_wraps():
    hs = _flight(np.random.default_rng(1), 120.0)
    assert not any(h.inconsistent for h in hs)
    means = np.array([h.mean_nis for h in hs if math.isfinite(h.mean_nis)])
    assert 4.0 < means.mean() < 8.0  # chi-square, 6 dof (a little under: noise margin)


@pytest.mark.parametrize("channel,mode,value,worst", [
    (0, "bias", 1.5, {"N", "E"}),  # u reading +1.5 m/s
    (0, "bias", 0.5, {"N", "E"}),
    (9, "freeze", 0.0, {"N"}),  # north position stuck while moving
    (11, "drift", 1.0, {"D"}),  # down position drifting 1 m/s
    (6, "freeze", 0.0, {"PHI"}),  # roll reading stuck while it changes
])
def test_sensor_faults_are_flagged_within_two_seconds(channel, mode, value, worst):
    frozen = {}

    def fault(t, y):
        if t < 10.0:
            return y
        y = y.copy()
        if mode == "bias":
            y[channel] += value
        elif mode == "drift":
            y[channel] += value * (t - 10.0)
        else:
            y[channel] = frozen.setdefault(channel, y[channel])
        return y

    hs = _flight(np.random.default_rng(2), 30.0, fault)
    assert not any(h.inconsistent for h in hs if h.t_s < 10.0)
    first = next(h for h in hs if h.inconsistent)
    assert 10.0 <= first.t_s <= 12.0, first
    # the pair accused, or (a frozen reading flags before its innovation grows) the reading
    assert first.changed and (first.worst in worst or first.sensor == SENSORS[channel]), first
    assert first.worst in CHANNELS


@pytest.mark.parametrize("channel,mode,value,sensor,found", [
    (0, "bias", 1.5, "U", "bias"),
    (0, "bias", 0.5, "U", "bias"),
    (1, "bias", 0.8, "V", "bias"),
    (5, "bias", 0.05, "R", "bias"),
    (9, "freeze", 0.0, "N", "freeze"),
    (0, "freeze", 0.0, "U", "freeze"),
    (6, "freeze", 0.0, "PHI", "freeze"),
    (10, "bias", 1.0, "E", "bias"),
    (11, "drift", 1.0, "D", "drift"),
])
def test_the_faulty_reading_is_named_and_flown_through(channel, mode, value, sensor, found):
    """The check names the reading (of the twelve) and how it fails; after that the corrected
    readings are consistent again (the mean NIS back near its 6 dof) and a bias is estimated."""
    frozen = {}

    def fault(t, y):
        if t < 10.0:
            return y
        y = y.copy()
        if mode == "bias":
            y[channel] += value
        elif mode == "drift":
            y[channel] += value * (t - 10.0)
        else:
            y[channel] = frozen.setdefault(channel, y[channel])
        return y

    hs = _flight(np.random.default_rng(2), 30.0, fault)
    named = [h for h in hs if h.identified]
    assert len(named) == 1, named  # once, when the check first flags
    first = next(h for h in hs if h.inconsistent)
    assert named[0] is first and first.t_s <= 11.5, first
    assert (first.sensor, first.mode) == (sensor, found)
    assert SENSORS[channel] == sensor
    late = [h.mean_nis for h in hs if h.t_s > 25.0]
    assert np.mean(late) < 10.0, np.mean(late)  # flown on the corrected readings
    if channel in (0, 1, 5) and mode == "bias":
        assert hs[-1].bias == pytest.approx(value, abs=0.1 * value)
    assert all(h.inconsistent and h.sensor == sensor for h in hs if h.t_s >= first.t_s)


@pytest.mark.parametrize("attitude", [(0.0, 0.0, 0.0), (0.2, -0.15, 2.0)])
def test_the_drift_tests_statistics_are_chi_square_when_nothing_drifts(attitude):
    """Under no fault the drift test's fit (nav_kinematics.drift_stats) explains what
    chi-square allows: 2 degrees of freedom for each velocity's or rate's bias and drift, 1 for
    each position's or angle's drift, so that DRIFT_BOUND is a false-alarm rate. The fixes'
    disagreement with their dead reckoning carries the rate readings' noise integrated (a
    random walk) beside the fixes' own: weighted as if it were white, a still vehicle's roll
    and pitch drifts explained 3.5 times their share on average, the largest of the twelve
    reached 69 in 3,000 windows of noise (the bound was 75; it is 40 now), and in the
    detection campaign a nominal flight at 2.9 m/s raised a false pitch drift. Windows of 2 s
    at 50 Hz, the plant's default noise, level and banked-pitched-turned."""
    rng = np.random.default_rng(21)
    k, n = 101, 1000
    t = np.arange(k) * 0.02
    x0s, x1s = [], []
    for _ in range(n):
        raw = nav_check.SENSOR_SIGMA * rng.standard_normal((k, 12))
        raw[:, 6:9] += attitude  # (the velocities and rates zero: a constant attitude)
        x0, x1 = nav_kinematics.drift_stats(t, raw)
        x0s.append(x0)
        x1s.append(x1)
    m0, m1 = np.mean(x0s, axis=0), np.mean(x1s, axis=0)
    se0, se1 = 2.0 / math.sqrt(n), math.sqrt(2.0 / n)  # chi-square's sd over sqrt(n)
    assert np.all(np.abs(m0 - 2.0) < 5 * se0), m0
    assert np.all(np.abs(m1 - 1.0) < 5 * se1), m1
    worst = np.maximum(np.max(x0s, axis=(1, 2)), np.max(x1s, axis=(1, 2)))
    assert worst.max() < 0.75 * nav_check.DRIFT_BOUND, worst.max()


def test_no_drift_test_at_the_bound_flags_a_drift_before_its_information_floor():
    """nav_kinematics.drift_information is what an ideal test (told the onset and the shape,
    fitting the rate alone) knows of a drift; drift_floor_s the first time it reaches a
    bound: a floor under any test's delay at that bound, which the sensor bench prints beside
    each drift's delay (tests/bench/bench_sensor_faults.py). The drift test fits more (a bias,
    the drift, an offset, the onset unknown), so of a noiseless drift, at any time since its
    onset, it explains no more than the ideal; of a velocity's or rate's drift a second or
    more old it explains at least half of it (its delay is near the floor: it is the noise
    that keeps the 0.3 m/s/s w and the 0.01 rad/s/s p, q, r drifts of the failure-injection
    table from being flagged within 1 s at DRIFT_BOUND, not the test)."""
    n = int(round(nav_check.DRIFT_WINDOW_S / 0.02)) + 1
    for j, reading in enumerate(nav_check.SENSORS):
        rate = 0.3 if j < 3 else 0.01 if j < 6 else 0.02 if j < 9 else 1.0
        for since in (0.3, 0.5, 1.0, 1.5, 2.0):
            t = np.arange(n) * 0.02 - (n - 1) * 0.02 + since  # the onset at t = 0
            raw = np.zeros((n, 12))
            raw[:, j] = rate * np.maximum(t, 0.0)
            x0, x1 = nav_kinematics.drift_stats(t, raw)
            c = j if j < 6 else nav_kinematics.INTEGRATED.index(j)
            stat = (x0 if j < 6 else x1)[c // 3, c % 3]
            ideal = nav_kinematics.drift_information(j, rate, since)
            assert stat <= ideal * (1.0 + 1e-9), (reading, since, stat, ideal)
            if j < 6 and since >= 1.0:
                assert stat >= 0.5 * ideal, (reading, since, stat, ideal)
    bound = nav_check.DRIFT_BOUND
    for j, rate in ((0, 0.3), (2, 0.3), (3, 0.01), (5, 0.01), (7, 0.02)):
        f = nav_kinematics.drift_floor_s(j, rate, bound)
        assert nav_kinematics.drift_information(j, rate, f) + 1.0 >= bound
        assert nav_kinematics.drift_information(j, rate, f - 0.02) + 1.0 < bound
    # the failure-injection table's drifts: u's floor under 1 s, w's, p's and r's over it
    floors = [nav_kinematics.drift_floor_s(j, r, bound) for j, r in
              ((0, 0.3), (2, 0.3), (3, 0.01), (5, 0.01))]
    assert floors[0] < 1.0 < min(floors[1:]), floors


def _explained(W, blocks, extra) -> float:
    """The whitened least-squares fit's explained sum of squares beyond the offsets: blocks
    [(channel, y)], each with an offset of its own and its extra columns (extra, per block)."""
    n = W.shape[1]
    y = np.concatenate([W[c] @ yc for c, yc in blocks])
    base = np.zeros((len(y), len(blocks)))
    for i, (c, _) in enumerate(blocks):
        base[i * n:(i + 1) * n, i] = W[c] @ np.ones(n)
    full = np.hstack([base, np.vstack([np.column_stack([W[c] @ v for v in vs])
                                       for (c, _), vs in zip(blocks, extra, strict=True)])])
    r0 = y - base @ np.linalg.lstsq(base, y, rcond=None)[0]
    r1 = y - full @ np.linalg.lstsq(full, y, rcond=None)[0]
    return float(r0 @ r0 - r1 @ r1)


def test_the_drift_tests_statistics_are_the_generalised_least_squares_fits():
    """drift_stats (every product at once, the offsets partialled out of a Gram matrix) against
    the fits written out: per reading, the whitened design of its pair's three channels (an
    offset each, and the reading's two regressors) solved by np.linalg.lstsq, its explained sum
    of squares beyond the offsets'; per position or angle, its channel's offset and drift. The
    same to 1e-8, with and without a drift in the window."""
    rng = np.random.default_rng(22)
    for k in range(12):
        n_s = int(rng.integers(60, 102))
        t = 40.0 + 0.02 * np.arange(n_s)
        raw = nav_check.SENSOR_SIGMA * rng.standard_normal((n_s, 12))
        raw[:, 6:9] += rng.normal(0.0, 0.2, 3)
        if k % 2:
            raw[:, k % 6] += 0.2 * np.maximum(t - t[n_s // 2], 0.0)
        x0, x1 = nav_kinematics.drift_stats(t, raw)
        rates, M = nav_kinematics.kinematics(raw)
        z = raw[:, list(nav_kinematics.INTEGRATED)]
        h = 0.5 * np.diff(t)[:, None]
        e = z - z[0] - np.vstack([np.zeros(6), np.cumsum(h * (rates[1:] + rates[:-1]), 0)])
        tau = t - t[-1]
        V = np.concatenate([np.zeros((1, 2, 3, 3)),
                            np.cumsum(h[:, :, None, None] * (M[1:] + M[:-1]), 0)])
        Mt = M * tau[:, None, None, None]
        U = np.concatenate([np.zeros((1, 2, 3, 3)),
                            np.cumsum(h[:, :, None, None] * (Mt[1:] + Mt[:-1]), 0)])
        n = n_s - 1
        W = nav_kinematics._whitener(n, float(t[-1] - t[0]) / n)

        for p in range(2):
            for j in range(3):
                chans = [3 * p + c for c in range(3)]
                want = _explained(W, [(c, e[1:, c]) for c in chans],
                                 [(V[1:, p, c % 3, j], U[1:, p, c % 3, j]) for c in chans])
                assert x0[p, j] == pytest.approx(want, rel=1e-8, abs=1e-8)
                c = 3 * p + j
                assert x1[p, j] == pytest.approx(_explained(W, [(c, e[1:, c])], [(tau[1:],)]),
                                                 rel=1e-8, abs=1e-8)


@pytest.mark.unit
def test_the_whitener_is_the_inverse_cholesky_factor_and_a_jittered_step_reuses_it():
    """The drift test's whitener is, per channel, the inverse of the Cholesky factor of its
    disagreement covariance (to 1e-12), made for the window's step rounded to WHITEN_DT_S. In
    real time the samples' spacing jitters, and each window's mean step differs in its last
    digits: those windows share one whitener instead of making it again (about 3 ms at 100
    samples, the busy steps of x8 real time)."""
    k = 100
    for dt in (0.02, 0.0203, 0.01):
        W = nav_kinematics._whitener(k, dt)
        dtq = round(dt / nav_kinematics.WHITEN_DT_S) * nav_kinematics.WHITEN_DT_S
        for c in range(6):
            ref = np.linalg.inv(np.linalg.cholesky(nav_kinematics._disagreement_cov(c, k, dtq)))
            assert np.allclose(W[c], ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max()), (dt, c)
            assert not np.triu(W[c], 1).any()
    base = nav_kinematics._whitener(k, 2.0 / 100)
    jittered = [(2.0 + d) / 100 for d in (1e-12, -3e-12, 0.002)]  # spans off by a bit, 2 ms
    assert all(nav_kinematics._whitener(k, dt) is base for dt in jittered)
    assert nav_kinematics._whitener(k, 0.0201) is not base  # a tenth of a millisecond: made


@pytest.mark.parametrize("channel,value", [(0, 0.3), (1, 0.3), (3, 0.02), (4, 0.02)])
def test_a_drifting_velocity_or_rate_is_found_within_about_a_second_and_named(channel, value):
    """A drifting velocity or rate makes a parabola of the position or angle its integral
    departs from: the drift test (a fit of it to the fixes' disagreement with their dead
    reckoning) flags it within about a second, and the shape of the growth names the reading
    within RESHAPE_S (a drifting position or angle makes a line). Before the test, a u drift
    of 0.3 m/s/s was flagged after 2.2 s and named a north position drift: the good north fix
    was dropped and the helicopter, dead-reckoning on the drifting u, flew away."""

    def fault(t, y):
        if t < 10.0:
            return y
        y = y.copy()
        y[channel] += value * (t - 10.0)
        return y

    hs = _flight(np.random.default_rng(2), 30.0, fault)
    assert not any(h.inconsistent for h in hs if h.t_s < 10.0)
    first = next(h for h in hs if h.inconsistent)
    assert 10.0 <= first.t_s <= 11.25, first
    named = [h for h in hs if h.identified]
    assert (named[-1].sensor, named[-1].mode) == (SENSORS[channel], "drift"), named
    assert named[-1].t_s <= first.t_s + nav_check.RESHAPE_S
    late = [h.mean_nis for h in hs if h.t_s > 25.0]
    assert np.mean(late) < 10.0, np.mean(late)  # flown on the corrected reading



def test_a_drift_close_to_the_bound_is_tested_every_sample_and_flagged_as_it_crosses():
    """The drift test runs every DRIFT_EVERY_N samples, and every sample once its statistic is
    above DRIFT_CLOSE of its bound: a drift is flagged at the sample its statistic crosses the
    bound, not up to DRIFT_EVERY_N samples later (a 0.3 m/s/s v drift in the sensor bench: 1.04
    s -> 0.90-0.96). A u drift of 0.3 m/s/s from 10 s: far below DRIFT_CLOSE the statistic is
    taken every DRIFT_EVERY_N samples, above it every sample, and the sample that flags is the
    first whose statistic is past the bound."""
    stats: list[tuple[float, float, bool]] = []

    def after(nc):
        stats.append((nc.t_s, nc.drift_stat, nc.inconsistent))

    def fault(t, y):
        if t < 10.0:
            return y
        y = y.copy()
        y[0] += 0.3 * (t - 10.0)
        return y

    _flight(np.random.default_rng(2), 12.0, fault, after)
    bound, close = nav_check.DRIFT_BOUND, nav_check.DRIFT_CLOSE * nav_check.DRIFT_BOUND
    k_flag = next(k for k, (_, _, bad) in enumerate(stats) if bad)
    assert 10.0 < stats[k_flag][0] < 11.25, stats[k_flag]
    assert stats[k_flag][1] > bound and stats[k_flag - 1][1] <= bound, stats[k_flag - 1:k_flag + 1]
    # the statistic's updates: every sample just before the flag, every DRIFT_EVERY_N well below
    changed = [k for k in range(1, k_flag) if stats[k][1] != stats[k - 1][1]]
    low = [k for k in changed if stats[k - 1][1] < 0.5 * close]
    high = [k for k in changed if stats[k - 1][1] > close]
    assert high and all(b - a == 1 for a, b in zip(high, high[1:], strict=False)), high
    gaps = [b - a for a, b in zip(low, low[1:], strict=False) if stats[a][1] < 0.5 * close]
    assert len(gaps) > 10 and set(gaps) == {nav_check.DRIFT_EVERY_N}, gaps


@pytest.mark.parametrize("value", [0.006, 0.01])
def test_a_drifting_angle_restarts_from_before_the_drifts_onset(value):
    """A pitch reading drifting slowly (rad/s) is dropped and the pitch dead-reckoned from the
    rates, restarted from its estimate before the drift test's fitted onset: trusted again
    after a while (its NIS stays low) and named again, it was restarted from its estimate
    REWIND_S back, which had taken up seconds of the drift (0.034-0.052 rad off the truth; the
    joint filter reads that as gravity on u, a false Xu). Within 0.02 rad of the truth."""

    def fault(t, y):
        if t < 10.0:
            return y
        y = y.copy()
        y[7] += value * (t - 10.0)
        return y

    err: list[float] = []

    def after(nc):
        if nc.t_s is not None and nc.t_s > 15.0 and nc.s is not None:
            err.append(abs(float(nc.s[4]) - 0.03 * math.cos(0.1 * nc.t_s)))  # (_flight's theta)

    hs = _flight(np.random.default_rng(2), 20.0, fault, after)
    named = [h for h in hs if h.identified]
    assert named and all((h.sensor, h.mode) == ("THE", "drift") for h in named), named
    assert named[0].t_s <= 11.5 and len(err) > 200
    assert max(err) < 0.02, max(err)


@pytest.mark.parametrize("channel,value", [(6, 0.02), (7, 0.02), (9, 0.3)])
def test_a_dropped_reading_that_stays_biased_is_not_trusted_again(channel, value):
    """A position or angle that jumps by a constant is consistent with the velocities or rates
    afterwards; it is trusted again only once back within REARM_K sigma of its dead-reckoned
    estimate, whose variance is the dead reckoning's since the estimate it restarted from.
    That variance was once taken as REWIND_S x the rate noise per second, 50 times the
    integrated rate noise of a second at 50 Hz: a roll or pitch reading 0.02 rad off (ten times
    its noise; gravity on u or v, which the joint filter reads as a changed derivative) was
    trusted again 2 s after it was dropped (a north fix 0.3 m off after 12 s). Here: still
    dropped 10 s on."""

    def fault(t, y):
        if t < 10.0:
            return y
        y = y.copy()
        y[channel] += value
        return y

    hs = _flight(np.random.default_rng(2), 20.0, fault)
    named = [h for h in hs if h.identified]
    assert named and named[0].t_s <= 10.5, named[:1]
    since = [h for h in hs if h.t_s >= named[0].t_s]
    assert all(h.sensor == SENSORS[channel] for h in since), \
        next((h.t_s, h.sensor) for h in since if h.sensor != SENSORS[channel])


@pytest.mark.parametrize("channel,mode,value", [(0, "drift", 0.3), (1, "bias", 1.5),
                                                (3, "drift", 0.01)])
def test_a_corrected_reading_stays_corrected_through_a_landing_and_after_it(channel, mode,
                                                                           value):
    """On the ground the check is reset every cycle (the ground's contact is not in its
    kinematics). A reading found faulty stays corrected meanwhile, by the bias it had (a drift
    carried on at its rate), and its correction restarts once the resets stop (the next
    take-off). Before, the second reset dropped the correction for good: a v drifting for
    80 s went uncorrected on the ground (79 ft/s read), the controller put the cyclic at its
    stops and the helicopter tipped over; a next mission would have flown on the raw reading."""
    last: dict = {}

    def fault(t, y):
        if t >= 10.0:
            y = y.copy()
            y[channel] += value * (t - 10.0) if mode == "drift" else value
        last["t"], last["y"] = t, y.copy()
        return y

    truth = {0: lambda t: 2.0 + math.sin(0.3 * t), 1: lambda t: 0.3 * math.cos(0.5 * t),
             3: lambda t: 0.1 * math.cos(0.5 * t)}[channel]
    err: list[tuple[float, float]] = []

    def after(nc):
        t, y = last["t"], last["y"]
        vb, pqr, _, _ = nc.correct(y[0:3], y[3:6], y[6:9], y[9:12])
        err.append((t, float(np.concatenate([vb, pqr])[channel]) - truth(t)))
        if 20.0 <= t < 23.0:
            nc.reset()  # landed: before every update, as FlightCore.step does

    hs = _flight(np.random.default_rng(2), 30.0, fault, after)
    assert hs[-1].sensor == SENSORS[channel], [(h.t_s, h.sensor) for h in hs if h.identified]
    e = np.array(err)
    sig = nav_check.SENSOR_SIGMA[channel]
    before = np.abs(e[(e[:, 0] >= 15.0) & (e[:, 0] < 20.0), 1]).max()
    for a, b in ((20.0, 23.0), (23.0, 24.0), (24.0, 30.0)):  # on the ground, lifting, flying
        worst = np.abs(e[(e[:, 0] >= a) & (e[:, 0] < b), 1]).max()
        assert worst < max(1.5 * before, 5.0 * sig), (a, b, worst, before)
    assert hs[-1].bias == pytest.approx(value * 20.0 if mode == "drift" else value, rel=0.1)


def test_a_frozen_vertical_velocity_tells_the_land_detector_how_uncertain_its_correction_is():
    """The correction of a frozen w comes from the height fixes alone: vertical_speed_sd says
    how noisy (what the land detector allows for); 0 while the readings are sound and for a
    fault that is not a velocity's."""
    sd: list[tuple[float, float]] = []

    def freeze_w(t, y):
        if t >= 10.0:
            y = y.copy()
            y[2] = -0.5
        return y

    _flight(np.random.default_rng(3), 20.0, freeze_w,
            lambda nc: sd.append((nc.t_s, nc.vertical_speed_sd())))
    before = [v for t, v in sd if t < 10.0]
    after = [v for t, v in sd if t > 12.0]
    assert max(before) == 0.0
    assert 0.05 < min(after) and max(after) < 1.0, (min(after), max(after))
    sd.clear()

    def bias_r(t, y):
        if t >= 10.0:
            y = y.copy()
            y[5] += 0.1
        return y

    hs = _flight(np.random.default_rng(3), 15.0, bias_r,
                 lambda nc: sd.append((nc.t_s, nc.vertical_speed_sd())))
    assert hs[-1].sensor == "R" and max(v for _, v in sd) == 0.0


def _faults(spec):
    """fault(t, y) for _flight from (reading, mode, value, onset_s, cleared_s) tuples."""
    frozen = {}

    def fault(t, y):
        y = y.copy()
        for ch, mode, value, t0, t1 in spec:
            if t0 <= t < t1:
                if mode == "bias":
                    y[ch] += value
                elif mode == "drift":
                    y[ch] += value * (t - t0)
                else:
                    y[ch] = frozen.setdefault((ch, t0), y[ch])
        return y
    return fault


@pytest.mark.parametrize("first,second", [
    ((0, "bias", 1.0), (9, "freeze", 0.0)),  # u biased, then the north position frozen
    ((9, "freeze", 0.0), (1, "bias", 0.8)),  # north frozen, then v biased
    ((11, "drift", 1.0), (0, "bias", 0.5)),  # height drifting, then u biased
    ((6, "freeze", 0.0), (5, "bias", 0.05)),  # roll frozen, then r biased
    ((0, "bias", 1.0), (0, "bias", -1.0)),  # the same reading twice
    ((10, "bias", 1.0), (10, "freeze", 0.0)),  # east biased (dropped), then frozen
])
def test_a_reading_is_trusted_again_once_its_fault_goes_and_a_later_one_is_found(first, second):
    # Given a first sensor fault from 10 to 20 s and a second from 30 to 40 s
    hs = _flight(np.random.default_rng(2), 50.0, _faults([(*first, 10.0, 20.0),
                                                            (*second, 30.0, 40.0)]))
    named = [h for h in hs if h.identified]
    cleared = [h for h in hs if h.cleared]
    # Then each is named when it begins, as fast as on a fresh check (1.5 s: a 0.5 m/s bias
    # on u takes 1.2), and nothing else is
    assert [(h.sensor, h.mode) for h in named] == [
        (SENSORS[first[0]], "drift" if first[1] == "drift" else first[1]),
        (SENSORS[second[0]], second[1])], named
    assert 10.0 <= named[0].t_s <= 11.5 and 30.0 <= named[1].t_s <= 31.5, named
    # and each reading is trusted again within 5 s of its fault going, not before
    assert [h.cleared for h in cleared] == [SENSORS[first[0]], SENSORS[second[0]]], cleared
    assert 20.0 < cleared[0].t_s < 25.0 and 40.0 < cleared[1].t_s < 45.0, cleared
    assert all(h.changed and not h.inconsistent and not h.sensor for h in cleared)
    # and while the reading is faulty the check flies the correction; after, the raw readings
    assert all(h.sensor for h in hs if named[0].t_s <= h.t_s < cleared[0].t_s)
    assert not any(h.inconsistent for h in hs if cleared[0].t_s <= h.t_s < 30.0)
    assert not any(h.inconsistent for h in hs if h.t_s >= cleared[1].t_s)


@pytest.mark.parametrize("fault", [(0, "bias", 0.5), (10, "bias", 1.0), (9, "freeze", 0.0),
                                   (5, "bias", 0.05), (11, "drift", 0.5)])
def test_a_fault_that_stays_is_never_trusted_again(fault):
    # Given a sensor fault from 10 s to the end (a constant bias on a position too: kinematically
    # consistent after its onset, but not back on the dead-reckoned estimate)
    hs = _flight(np.random.default_rng(3), 60.0, _faults([(*fault, 10.0, math.inf)]))
    # Then the reading stays faulty
    first = next(h for h in hs if h.identified)
    assert first.sensor == SENSORS[fault[0]]
    assert not any(h.cleared for h in hs)
    assert all(h.sensor == first.sensor for h in hs if h.t_s >= first.t_s)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, "1"])
def test_a_bad_rearm_time_is_refused(bad):
    with pytest.raises(ValueError, match="rearm_s"):
        NavCheck(rearm_s=bad)
    with pytest.raises(ValueError, match="sensor_rearm_s"):
        CoreConfig(sensor_rearm_s=bad)


def test_the_running_window_sums_equal_the_window_recomputed():
    # Given a flight whose u reading freezes at 10 s (found, then corrected), and one whose
    # north position drifts (found, then dropped)
    worst = []

    def check(nc):
        # Then after every update the running per-channel NIS sum is the window's sum, so the
        # worst channel is the one of the window's mean (as recomputed from the window) ...
        if nc._per_channel:
            window = np.array([v for _, v in nc._per_channel])
            np.testing.assert_allclose(nc._per_sum, window.sum(axis=0), rtol=1e-9, atol=1e-9)
            worst.append(CHANNELS[int(np.argmax(window.mean(axis=0)))] == CHANNELS[int(
                np.argmax(nc._per_sum))])
        # ... and the frozen readings are those of the per-reading test
        ref = [i for i in range(len(SENSORS)) if nc._stuck[i] >= 10
               and nc._lively[i] >= 0.5 * nc_sigma[i]]
        assert nc._frozen() == ref

    nc_sigma = np.array([0.05] * 3 + [0.005] * 3 + [0.002, 0.002, 0.005] + [0.05, 0.05, 0.1])
    frozen = {}

    def freeze_u(t, y):
        if t >= 10.0:
            y = y.copy()
            y[0] = frozen.setdefault(0, y[0])
        return y

    def drift_n(t, y):
        if t >= 10.0:
            y = y.copy()
            y[9] += 1.0 * (t - 10.0)
        return y

    for fault in (freeze_u, drift_n):
        hs = _flight(np.random.default_rng(5), 20.0, fault, after=check)
        assert any(h.sensor for h in hs)  # the fault paths ran
    assert len(worst) > 1500 and all(worst)


def test_the_position_guidance_reads_is_filtered():
    """NavCheck.predict: the position carried by the velocity and corrected by the fixes has a
    fraction of the fixes' noise (0.05 m) and no lag."""
    rng = np.random.default_rng(5)
    nc = NavCheck()
    err_raw, err_f = [], []
    pos = np.zeros(3)
    v = np.array([2.0, 0.5, -0.3])
    for k in range(3000):
        t = k * DT
        vb = v + 0.05 * rng.standard_normal(3)
        z = pos + np.array([0.05, 0.05, 0.1]) * rng.standard_normal(3)
        euler = 0.002 * rng.standard_normal(3)
        f = nc.predict(t, vb, np.zeros(3), euler, z)
        nc.update(t, vb, np.zeros(3), euler, z)
        if k > 100:
            err_raw.append(z - pos)
            err_f.append(f - pos)
        pos = pos + DT * v
    rms = lambda e: np.sqrt(np.mean(np.square(e), axis=0))  # noqa: E731
    assert np.all(rms(err_f) < 0.4 * rms(err_raw)), (rms(err_f), rms(err_raw))
    assert np.all(np.abs(np.mean(err_f, axis=0)) < 0.01)  # no lag at 2 m/s


def test_non_finite_readings_are_skipped():
    nc = NavCheck()
    nan3 = [math.nan] * 3
    for k in range(100):
        h = nc.update(k * DT, [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0])
        bad = nc.update(k * DT + 0.01, nan3, [0, 0, 0], [0, 0, 0], [0, 0, 0])
        assert math.isnan(bad.nis) and not bad.inconsistent
    assert not h.inconsistent and math.isfinite(h.mean_nis)


@pytest.mark.timeout(300)
def test_a_velocity_bias_is_flown_through_not_read_as_an_xu_fault():
    """In flight: the u reading's 1.5 m/s bias is flagged within a second, the u reading named,
    its bias estimated and removed: the mission completes within 3 m of the path (the
    scenario's criterion; flown 0.17-0.31 m, seeds 1-8) and no parameter fault is reported;
    without the check, the same flight reports a (false) Xu fault. The landing's last metre
    too flies on the corrected reading: when the check restarted there every cycle, the
    helicopter slid 2.2-2.4 m off the landing point on the raw one."""
    scn = scenario.load("sensor-bias-u")
    m = scenario.run_inproc(scn)
    assert m["passed"], m["failures"]
    assert m["completed"] and m["max_path_error_m"] < 1.0, m["max_path_error_m"]
    assert 0.0 <= m["sensor_fault_detected_s"] <= 1.0
    assert m["sensor_fault"] == ["U", "bias"]
    assert m["faults_reported"] == []
    assert abs(m["params"]["Xu"]["final"] - m["params"]["Xu"]["truth"]) < 0.1

    blind = dataclasses.replace(scn, duration_s=60.0, core={**scn.core, "nav_check": False})
    b = scenario.run_inproc(blind)
    assert b["sensor_fault_first_s"] is None
    assert "Xu" in b["faults_reported"], b["faults_reported"]


@pytest.mark.timeout(300)
def test_a_drift_first_named_a_bias_is_renamed_and_flown_through():
    """The sensor bench's w drift (0.3 m/s/s from 20 s into sensor-bias-u's double circle at
    2 m/s, seed 1): flagged 1.44 s after the onset and named a w bias (the jump search's step
    was the noise's), it was corrected by a bias's slow walk, which lagged the ramp: 4.7 m off
    the path, the mission not completed. Looked at again, the growth's shape is a ramp's: the
    reading is renamed drifting, corrected as a ramp, and the mission completes close to the
    path with no parameter fault."""
    scn = dataclasses.replace(scenario.load("sensor-bias-u"), name="W-drift",
                              faults=[{"sensor": "W", "mode": "drift", "value": 0.3,
                                       "at_s": 20.0}], criteria={})
    m = scenario.run_inproc(scn, seed=1)
    assert m["sensor_fault"] == ["W", "drift"], m["sensor_fault"]
    assert m["completed"] and not m["crashed"], m
    assert m["max_path_error_m"] < 1.5, m["max_path_error_m"]
    assert m["faults_reported"] == [], m["faults_reported"]


@pytest.mark.timeout(300)
def test_what_the_parameters_learnt_on_a_wrong_correction_is_undone_at_the_rename():
    """The sensor bench's w drift with seed 2 (0.3 m/s/s from 20 s, the double circle at
    2 m/s): flagged at 1.0 s and named a height drift, the good height fix dropped and the
    drifting w fused raw, it is renamed a w drift 1.8 s later. Zcol had learnt from the raw w
    meanwhile: a false FAULT Zcol 1.3 s after the rename. At the rename the parameters go
    back to their belief before and settle again: no parameter fault, the mission completed."""
    scn = dataclasses.replace(scenario.load("sensor-bias-u"), name="W-drift",
                              faults=[{"sensor": "W", "mode": "drift", "value": 0.3,
                                       "at_s": 20.0}], criteria={})
    m = scenario.run_inproc(scn, seed=2)
    assert m["sensor_fault"] == ["W", "drift"], m["sensor_fault"]
    assert m["sensor_fault_detected_s"] <= 1.0 + 1e-9
    assert m["faults_reported"] == [], m["faults_reported"]
    assert m["completed"] and m["max_path_error_m"] < 3.0, m["max_path_error_m"]


@pytest.mark.timeout(300)
def test_a_frozen_position_reading_is_dropped_and_the_mission_completes():
    m = scenario.run_inproc(scenario.load("sensor-freeze-n"))
    assert m["passed"], m["failures"]
    assert m["completed"] and m["max_path_error_m"] < 3.0, m["max_path_error_m"]
    assert 0.0 <= m["sensor_fault_detected_s"] <= 1.0
    assert m["sensor_fault"] == ["N", "freeze"]


@pytest.mark.timeout(300)
def test_a_drifting_height_reading_is_dropped_and_the_mission_completes():
    """A barometer-like drift: the down position reading drifts 1 m/s from 20 s (a slower
    drift takes longer to show: 0.5 m/s is flagged after 1.4 s)."""
    scn = dataclasses.replace(scenario.load("sensor-freeze-n"), name="sensor-drift-d", faults=[
        {"sensor": "D", "mode": "drift", "value": 1.0, "at_s": 20.0}],
        criteria={"completed": True, "crashed": False, "max_path_error_m": 3.0,
                  "sensor_detected_s_max": 1.0, "faults_reported": [],
                  "sensor_fault": ["D", "drift"]})
    m = scenario.run_inproc(scn)
    assert m["passed"], m["failures"]


@pytest.mark.timeout(300)
def test_a_velocity_bias_injected_over_mavlink_is_reported_and_named():
    """The same through heli-sitl and heli-autopilot: the bias set by PARAM_SET (FLT_SU_*)
    through the routing; the vehicle says so by STATUSTEXT, naming the u reading, flies on the
    corrected reading and reports no parameter fault."""
    scn = scenario.load("sensor-bias-u")
    m = scenario.run_mavlink(scn)
    assert not m["crashed"], m["crash_reason"]
    assert m["sensor_fault_detected_s"] is not None
    assert 0.0 <= m["sensor_fault_detected_s"] <= 1.0, m["sensor_fault_detected_s"]
    assert m["sensor_fault"] == ["U", "bias"], m["sensor_fault"]
    assert m["faults_reported"] == [], m["faults_reported"]
    # (flown 0.47-0.92 m: the onset lands late when the ground station lags, fault_late_s)
    assert m["completed"] and m["max_path_error_m"] < 3.0, (m["max_path_error_m"],
                                                           m.get("sensor_fault_late_s"))


def test_the_plain_float_pieces_equal_the_numpy_ones_they_replace():
    """NavCheck._rates (body_to_ned and euler_rates written out in floats), the six filters'
    step and the stillness bookkeeping in floats (bit for bit the array expressions) and
    navigation() (predict, correct and
    the rotation in one pass) against the expressions they replace, over a flight with a bias
    found and corrected: equal to 1e-15 of the products' size (the same expressions; some sums
    in another order)."""
    from autopilot.lib.frames import wrap_pi
    from autopilot.nav_check import _STILL_STEP, LIVELY_GAIN, _filter_step, _track_still
    from autopilot.nav_kinematics import euler_rates

    rng = np.random.default_rng(8)
    for _ in range(2000):
        y = rng.normal(0.0, 2.0, 12) * rng.choice([1e-3, 1.0, 50.0])
        e = y[6:9]
        ref = np.concatenate([body_to_ned(*e) @ y[0:3], euler_rates(e[0], e[1], y[3:6])])
        scale = 1.0 + float(np.abs(y).max()) ** 2  # the products' size: the round-off's
        np.testing.assert_allclose(NavCheck._rates(y), ref, rtol=0, atol=1e-15 * scale)
        # the filters' step against the array expressions it replaced
        P, sp, z = rng.uniform(1e-4, 1.0, 6), rng.normal(0.0, 3.0, 6), rng.normal(0.0, 3.0, 6)
        qr, qw, r = rng.uniform(0, 1e-2, 6), rng.uniform(0, 1e-4, 6), rng.uniform(1e-6, 1e-2, 6)
        dt = float(rng.uniform(0.005, 0.05))
        Pp = P + qr * dt * dt + qw * dt
        yy = z - sp
        yy[3:] = [wrap_pi(a) for a in yy[3:]]
        S = Pp + r
        K = Pp / S
        s_ref = sp + K * yy
        s_ref[3:] = [wrap_pi(a) for a in s_ref[3:]]
        # the stillness bookkeeping against its array expressions (some readings repeated)
        raw, last = rng.normal(0.0, 0.01, 12), rng.normal(0.0, 0.01, 12)
        rep = rng.random(12) < 0.4  # these did not move
        raw[rep] = last[rep]
        stuck = rng.integers(0, 3, 12)
        avg, lively = rng.uniform(0, 0.01, 12), rng.uniform(0, 0.01, 12)
        step = np.abs(raw - last)
        want = (np.where(step > _STILL_STEP, 0, stuck + 1), avg + LIVELY_GAIN * (step - avg),
                np.where(stuck == 0, avg, lively))
        for g, w_ in zip(_track_still(raw, last, stuck, avg, lively), want, strict=True):
            np.testing.assert_array_equal(g, w_)
        got = _filter_step(z, sp, P, qr, qw, r, dt)
        for g, w_ in zip(got, (s_ref, (1.0 - K) * Pp, yy * yy / S, yy / np.sqrt(S)),
                         strict=True):
            np.testing.assert_array_equal(g, w_)
    seen = []

    def after(nc: NavCheck) -> None:
        r = rng.normal(0.0, 1.0, 12)
        t = (nc.t_s or 0.0) + DT
        got = nc.navigation(t, r[0:3], r[3:6], r[6:9], r[9:12])
        vb, _, eul, _ = nc.correct(r[0:3], r[3:6], r[6:9], r[9:12])
        want = (nc.predict(t, r[0:3], r[3:6], r[6:9], r[9:12]), body_to_ned(*eul) @ vb, eul)
        for g, w_ in zip(got, want, strict=True):
            np.testing.assert_allclose(g, w_, rtol=1e-14, atol=1e-14)
        seen.append(nc.sensor)

    def bias(t, y):
        y = y.copy()
        if t >= 5.0:
            y[0] += 0.5
        return y

    _flight(np.random.default_rng(4), 12.0, bias, after)
    assert seen[0] == "" and seen[-1] == "U"  # before and after the reading was corrected


def _fly_sensor_faults(faults, rearm_s=1.0, speed=1.5, seed=3):
    """The double circle in process (scenario.plant_and_sensor's plant and sensor, the flight
    core, lockstep, as run_inproc flies it) with sensor faults (reading, mode, value, onset_s,
    cleared_s) set and cleared by the ground station (as the soak does). Returns (the
    identifications and re-armings [(t, sensor, mode, cleared)], the true position's distance
    to the path each cycle [(t, m)], the core, completed (False: crashed or out of time))."""
    from autopilot.core import FlightCore
    from autopilot.guidance import Guidance
    from autopilot.messages import Measurement
    from autopilot.mission import _point_to_polyline
    from sitl.faults import SENSOR_CHANNELS, SensorFault, SensorMode

    scn = scenario.Scenario("two-sensor-faults",
                            mission={"name": "double_circle", "speed_mps": speed}, seed=seed)
    nominal, plant, sensor = scenario.plant_and_sensor(scn)
    sched = plant.faults
    core = FlightCore(nominal, CoreConfig(sensor_rearm_s=rearm_s))
    mission = scenario.build_mission(scn)
    assert mission is not None
    poly = mission.path_ned_m()
    guidance = Guidance(mission)
    assert guidance.start()[0]
    todo = sorted(faults, key=lambda f: f[3])
    live: dict[int, float] = {}  # channel -> cleared at
    events, err = [], []
    completed = False
    while plant.s.t_us < int(400e6) and not completed:
        truth = plant.truth()
        if truth.crashed:
            break
        t = truth.t_s
        while todo and t >= todo[0][3]:
            name, mode, value, t0, t1 = todo.pop(0)
            ch = SENSOR_CHANNELS.index(name)
            sched.set_sensor_fault(SensorFault(ch, SensorMode[mode.upper()], value,
                                               int(round(t * 1e6))))
            live[ch] = t1
        for ch, t1 in list(live.items()):
            if t >= t1:
                sched.set_sensor_fault(None, ch)
                del live[ch]
        nav = sensor.measure(truth)
        meas = Measurement.from_si(t, nav.vel_body_mps, nav.rates_radps, nav.euler_rad,
                                   nav.pos_ned_m)
        sp, status = guidance.update(t, *core.navigation(meas), truth.on_ground)
        completed = status.mission_state == "complete"
        out = core.step(meas, sp, landed=truth.on_ground, excite=nav.pos_ned_m[2] < -3.0)
        h = out.nav
        if h is not None and (h.identified or h.cleared):
            events.append((t, h.sensor, h.mode, h.cleared))
        err.append((t, float(_point_to_polyline(truth.pos_ned_m[None, :], poly)[0])))
        plant.set_command(out.command.u, True)
        plant.advance(int(1e6 / core.config.rate_hz))
    return events, err, core, completed


@pytest.mark.timeout(900)
def test_two_sensor_faults_in_sequence_are_each_found_and_flown_through():
    """In flight, in process: u biased 1 m/s from 30 s to 40 s (the ground station clears it),
    then the north position frozen from 60 s to 75 s: each is named within a second of its
    onset and flown through (the true position within 3 m of the path all along), the u reading
    trusted again between them, and no parameter fault reported. Before the check re-armed
    (sensor_rearm_s None), u stayed "faulty" for the flight and its now wrong correction was
    flown: the freeze was never named, and the vehicle crashed."""
    faults = [("U", "bias", 1.0, 30.0, 40.0), ("N", "freeze", 0.0, 60.0, 75.0)]
    events, err, core, completed = _fly_sensor_faults(faults)
    named = [(round(t, 2), s, m) for t, s, m, c in events if not c]
    cleared = [(round(t, 2), c) for t, s, m, c in events if c]
    assert [(s, m) for _, s, m in named] == [("U", "bias"), ("N", "freeze")], events
    assert 30.0 <= named[0][0] <= 31.0 and 60.0 <= named[1][0] <= 61.0, events
    assert [c for _, c in cleared][:1] == ["U"] and 40.0 < cleared[0][0] < 45.0, events
    assert completed
    worst = max(e for _, e in err)
    assert worst < 3.0, worst
    assert core.faults_raised == [], core.faults_raised

    events, err, core, completed = _fly_sensor_faults(faults, rearm_s=None)
    assert not completed or [(s, m) for t, s, m, c in events] == [("U", "bias")], events


def _sensor_flight(sensor: str, mode: str, value: float, duration_s: float) -> dict:
    """sensor-bias-u's flight (the double circle at 2 m/s, seed 3) with this sensor fault at
    20 s instead, for duration_s, in process: its metrics."""
    scn = dataclasses.replace(scenario.load("sensor-bias-u"), name=f"sensor-{mode}-{sensor}",
                              faults=[{"sensor": sensor, "mode": mode, "value": value,
                                       "at_s": 20.0}], duration_s=duration_s, criteria={})
    return scenario.run_inproc(scn, seed=3)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("sensor,value", [("THE", 0.1), ("R", 0.1)])
def test_a_gyro_or_attitude_bias_in_flight_is_named_on_its_own_axis(sensor, value):
    """The double circle's manoeuvres step the body rates by far more than the gyro's noise:
    identified from all three axes, the reading that stepped first, a theta bias of 0.1 rad
    was named a q bias (with a false FAULT Xu) and an r bias a p bias. Named from the flagged
    angle's own axis (and an angle whose innovation leaps, before its rate's step), both are
    named right, and flown through with no parameter fault."""
    m = _sensor_flight(sensor, "bias", value, 35.0)
    assert m["sensor_fault"] == [sensor, "bias"], m["sensor_fault"]
    assert 0.0 <= m["sensor_fault_detected_s"] <= 1.0
    assert m["faults_reported"] == [], m["faults_reported"]
    assert not m["crashed"] and m["max_path_error_m"] < 1.0, m["max_path_error_m"]


@pytest.mark.timeout(300)
@pytest.mark.parametrize("sensor", ["U", "P", "R"])
def test_a_frozen_velocity_or_rate_in_flight_teaches_the_parameters_nothing(sensor):
    """A frozen velocity or rate is flown on a reading rebuilt from the fixes (a fast-walking
    bias), lagged and noisy: learnt from, a frozen u raised FAULT Xu 2.7 s after the onset
    (and three more in the flight, Xu once at its bound 5.0) and a frozen r FAULT Zcol and
    Ncol 3.3 s after it. The parameters are held while it stays frozen, and the rebuilt
    reading is fused with its own noise (the bias filter's variance added to the sensor's):
    fused as if measured, a frozen p rebuilt from the roll fixes, late, set the roll loop
    swinging within a second (p to 7 rad/s, 6 m off the path by 35 s)."""
    m = _sensor_flight(sensor, "freeze", 0.0, 35.0)
    assert m["sensor_fault"] == [sensor, "freeze"], m["sensor_fault"]
    assert 0.0 <= m["sensor_fault_detected_s"] <= 1.0
    assert m["faults_reported"] == [], m["faults_reported"]
    assert not m["crashed"] and m["max_path_error_m"] < 1.0, m["max_path_error_m"]


@pytest.mark.timeout(300)
def test_a_dropped_pitch_reading_in_flight_teaches_the_parameters_nothing():
    """A pitch reading found faulty is dropped and the pitch dead-reckoned from q: its error a
    random walk that gravity puts on u. Learnt from, a frozen theta taught Xu 0.03 over 55 s,
    then FAULT Xu (seed 2 of the sensor bench); here Xu moved by 0.05 within 15 s. The
    parameters are held while it stays dropped, and the flight goes on."""
    scn = dataclasses.replace(scenario.load("sensor-bias-u"), name="sensor-freeze-THE",
                              faults=[{"sensor": "THE", "mode": "freeze", "value": 0.0,
                                       "at_s": 20.0}], duration_s=35.0, criteria={})
    rec: list = []
    m = scenario.run_inproc(scn, seed=2, record=rec)
    assert m["sensor_fault"] == ["THE", "freeze"] and m["faults_reported"] == []
    named = next(t for t, _, out in rec if out.nav is not None and out.nav.identified)
    theta = [out.estimate.theta for t, _, out in rec if t > named + 0.1]
    assert np.ptp(np.array(theta), axis=0).max() < 1e-9, np.ptp(np.array(theta), axis=0)
    assert not m["crashed"] and m["max_path_error_m"] < 1.0, m["max_path_error_m"]


def test_the_velocities_tell_a_pitch_drift_from_a_pitch_rate_bias():
    """A q bias and a pitch drift are the same line to the attitude's kinematics; the pitch
    the velocity readings are rotated by decides the vertical speed they integrate to, which
    the height fixes measure (at 2 m/s forward, 0.02 rad/s for 3 s). Each hypothesis's height
    residual is small where it holds and large where it does not, and the rate-bias one's
    slope is the bias."""
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 3.0, DT)
    theta = 0.03 * np.sin(0.7 * t)
    q = 0.03 * 0.7 * np.cos(0.7 * t)
    vb = np.column_stack([np.full_like(t, 2.0), np.zeros_like(t), 0.1 * np.sin(t)])
    down = np.concatenate([[0.0], np.cumsum(0.5 * DT * ((-np.sin(theta) * vb[:, 0] + np.cos(
        theta) * vb[:, 2])[1:] + (-np.sin(theta) * vb[:, 0] + np.cos(theta) * vb[:, 2])[:-1]))])
    sig = nav_check.SENSOR_SIGMA

    def readings(theta_read, q_read):
        raw = np.zeros((len(t), 12))
        raw[:, 0:3], raw[:, 4], raw[:, 7], raw[:, 11] = vb, q_read, theta_read, down
        return raw + sig * rng.standard_normal(raw.shape)

    s0 = np.array([0.0, 0.0, 0.0, 0.0, theta[0], 0.0])
    drift = nav_kinematics.attitude_hypotheses(t, readings(theta + 0.02 * t, q), s0, 1)
    bias = nav_kinematics.attitude_hypotheses(t, readings(theta, q + 0.02), s0, 1)
    assert drift[0] > drift[1] + nav_check.ATTITUDE_MARGIN, drift  # the angle drifts
    assert bias[1] > bias[0] + nav_check.ATTITUDE_MARGIN, bias  # the rate is biased
    assert bias[2] == pytest.approx(0.02, abs=0.003)
    for sse in (drift[1], bias[0]):  # where each holds: the noise's chi-square (150 samples)
        assert sse < 300.0


@pytest.mark.timeout(300)
def test_a_pitch_drift_first_named_a_q_bias_is_renamed_and_flown_through():
    """A pitch reading drifting 0.02 rad/s in the double circle: the closed loop steps the
    true q at the onset, and the reading that stepped first named a q bias. Trusted, the
    drifting pitch tilted the helicopter: FAULT Xu, and 42 m off the path by the landing
    (sensor bench seed 2). The velocities and the height fixes rename it within seconds."""
    scn = dataclasses.replace(scenario.load("sensor-bias-u"), name="sensor-drift-THE",
                              faults=[{"sensor": "THE", "mode": "drift", "value": 0.02,
                                       "at_s": 20.0}], duration_s=35.0, criteria={})
    rec: list = []
    m = scenario.run_inproc(scn, seed=2, record=rec)
    named = [(out.nav.sensor, out.nav.mode) for _, _, out in rec
             if out.nav is not None and out.nav.identified]
    assert named == [("Q", "bias"), ("THE", "drift")], named
    assert m["sensor_fault"] == ["THE", "drift"], m["sensor_fault"]
    assert m["faults_reported"] == [], m["faults_reported"]
    assert not m["crashed"] and m["max_path_error_m"] < 1.0, m["max_path_error_m"]


@pytest.mark.timeout(300)
def test_a_drifting_height_rate_in_flight_is_followed_without_a_false_zcol():
    """A w reading drifting 0.3 m/s/s from 20 s: found within 1.6 s and named a w drift (the
    NIS test alone named it a w bias after 2.4 s), and corrected by a bias and its rate: a
    random-walk bias lagged the ramp by enough that the joint filter read the remainder as a
    changed Zcol and Ncol (FAULT Zcol, Ncol 6.7 s after the onset, and again and again)."""
    m = _sensor_flight("W", "drift", 0.3, 35.0)
    assert m["sensor_fault"] == ["W", "drift"], m["sensor_fault"]
    assert 0.0 <= m["sensor_fault_detected_s"] <= 1.6
    assert m["faults_reported"] == [], m["faults_reported"]
    assert not m["crashed"] and m["max_path_error_m"] < 2.0, m["max_path_error_m"]


@pytest.mark.timeout(300)
@pytest.mark.parametrize("sensor", ["P", "PHI"])
def test_a_reading_named_before_it_had_stood_still_is_renamed_frozen(sensor):
    """A frozen p or roll angle is flagged (0.18 s) before it has stood still for STUCK_N
    samples, and was named a p bias: the p reading was then corrected by a slow bias and the
    helicopter crashed (frozen p), or the roll was flown on a 'corrected' p (frozen roll). A
    reading that stands still within RENAME_FROZEN_S of the naming is the one, frozen."""
    m = _sensor_flight(sensor, "freeze", 0.0, 24.0)
    assert m["sensor_fault"] == [sensor, "freeze"], m["sensor_fault"]
    assert 0.0 <= m["sensor_fault_detected_s"] <= 1.0
    assert not m["crashed"]
