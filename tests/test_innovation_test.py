"""The u channel's innovation step test (autopilot.innovation_test), fed as the flight core feeds
it: one innovation and its variance per filter update."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.innovation_test import InnovationStepTest

pytestmark = pytest.mark.unit


def _fires(test: InnovationStepTest, e: np.ndarray, s: float) -> list[int]:
    return [k for k, ek in enumerate(e) if test.update(float(ek) * math.sqrt(s), s)]


@pytest.mark.parametrize(("window", "within", "share"), [(4, 3, 0.95), (2, 2, 0.9)])
def test_a_step_of_the_mean_fires_within_a_few_updates_of_it(window, within, share):
    # Given white innovations of variance 4 (ft/s)^2, whose mean steps by 3 sigma at update 500
    # (the flight core's window is 2: CoreConfig.innovation_window)
    rng = np.random.default_rng(16)
    delays = []
    early = 0
    for _ in range(200):
        t = InnovationStepTest(window=window, threshold=3.5)
        e = rng.standard_normal(600)
        e[500:] += 3.0
        # When the filter's updates are fed in
        fires = _fires(t, e, 4.0)
        after = [k - 500 for k in fires if k >= 500]
        delays.append(after[0] if after else math.inf)
        early += len(fires) - len(after)
    # Then it fires within the window's length of the step (z's mean is 3 sqrt(window) once
    # the window is all after the step), and before it no more often than
    # white noise does (the next test)
    delays_a = np.array(delays)
    assert np.mean(delays_a <= within) >= share, delays
    assert delays_a.max() <= 6, delays
    assert early <= 200 * 500 * math.erfc(3.5 / math.sqrt(2.0)), early


def test_white_innovations_fire_it_at_the_normal_tail_rate_only():
    # Given 200 000 white innovations (about 67 minutes of 50 Hz updates) of the same variance
    rng = np.random.default_rng(13)
    t = InnovationStepTest(window=4, threshold=3.5)
    e = rng.standard_normal(200_000)
    # When they are fed in, then the false fires are no more than the two-sided tail of a
    # standard normal beyond 3.5 per update (4.65e-4: 93 here; the windows overlap, so fewer)
    n = len(_fires(t, e, 0.25))
    tail = math.erfc(3.5 / math.sqrt(2.0))
    assert n <= tail * e.size, (n, tail * e.size)
    assert n >= 0.25 * tail * e.size  # (and it is a test of z, not of nothing)
    # and a higher threshold fires less: none at 5 (tail 5.7e-7 per update)
    quiet = InnovationStepTest(window=4, threshold=5.0)
    assert _fires(quiet, e, 0.25) == []


def test_the_window_must_be_full_and_starts_again_after_a_fire_or_a_reset():
    t = InnovationStepTest(window=4, threshold=3.5)
    assert [t.update(2.0, 1.0) for _ in range(4)] == [False, False, False, True]
    assert t.z == pytest.approx(4.0)  # (2 + 2 + 2 + 2) / sqrt(4)
    assert [t.update(2.0, 1.0) for _ in range(4)] == [False, False, False, True]
    t.update(2.0, 1.0)
    t.reset()
    assert t.z == 0.0
    assert [t.update(2.0, 1.0) for _ in range(4)] == [False, False, False, True]
    # signed: alternating large innovations cancel
    t.reset()
    assert not any(t.update(y, 1.0) for y in [5.0, -5.0] * 20)


def test_bad_input_is_refused_and_changes_nothing():
    for kw in ({"window": 0, "threshold": 3.5}, {"window": 2.5, "threshold": 3.5},
               {"window": True, "threshold": 3.5}, {"window": 4, "threshold": 0.0},
               {"window": 4, "threshold": math.inf},
               {"window": 2, "threshold": 3.5, "reference": -1.0},
               {"window": 2, "threshold": 3.5, "reference": math.nan},
               {"window": 2, "threshold": 3.5, "reference": True}):
        with pytest.raises(ValueError, match="window|threshold|reference"):
            InnovationStepTest(**kw)  # type: ignore[arg-type]
    t = InnovationStepTest(window=2, threshold=3.5)
    t.update(3.0, 1.0)
    for y, s in ((math.nan, 1.0), (1.0, 0.0), (1.0, -1.0), (1.0, math.inf)):
        with pytest.raises(ValueError, match="innovation"):
            t.update(y, s)
    assert t.update(3.0, 1.0) and t.z == pytest.approx(6.0 / math.sqrt(2.0))


def _gusty(rng: np.random.Generator, n: int, rho: float = 0.9) -> np.ndarray:
    """Innovations as turbulence leaves them: an AR(1) run (correlation rho per update) of unit
    variance, the filter's S still saying 1."""
    e = np.empty(n)
    e[0] = rng.standard_normal()
    k = math.sqrt(1.0 - rho * rho)
    for i in range(1, n):
        e[i] = rho * e[i - 1] + k * rng.standard_normal()
    return e


def test_in_gusts_the_cfar_bound_keeps_the_white_false_fire_rate_and_still_sees_a_step():
    # Given 60 000 correlated innovations (20 minutes of 50 Hz updates in turbulence: a run of
    # same-signed innovations is a gust; the window-2 sum then has variance 1.9, not 1)
    rng = np.random.default_rng(21)
    e = _gusty(rng, 60_000)
    tail = math.erfc(3.5 / math.sqrt(2.0))
    # When the fixed bound judges them, it fires on gusts far beyond the white tail rate
    fixed = len(_fires(InnovationStepTest(window=2, threshold=3.5), e, 1.0))
    assert fixed > 10 * tail * e.size, (fixed, tail * e.size)
    # and the CFAR bound (scaled by the rms of z over the last 250 updates) comes back to it
    cfar = InnovationStepTest(window=2, threshold=3.5, reference=250)
    n = len(_fires(cfar, e, 1.0))
    assert n <= 4 * tail * e.size, (n, tail * e.size)
    assert cfar.scale == pytest.approx(math.sqrt(1.9), rel=0.15)
    # Then a step of 8 sigma in the same gusts (an Xu fault in a wind: u' = Xu (u - wind)) is
    # still found within two updates, every time
    delays = []
    for _ in range(50):
        t = InnovationStepTest(window=2, threshold=3.5, reference=250)
        g = _gusty(rng, 1200)
        g[1000:] += 8.0
        after = [k - 1000 for k in _fires(t, g, 1.0) if k >= 1000]
        delays.append(after[0] if after else math.inf)
    assert max(delays) <= 2, delays


def test_white_innovations_leave_the_cfar_bound_at_the_fixed_one():
    rng = np.random.default_rng(5)
    e = rng.standard_normal(20_000)
    a = InnovationStepTest(window=2, threshold=3.5)
    b = InnovationStepTest(window=2, threshold=3.5, reference=250)
    fa, fb = _fires(a, e, 1.0), _fires(b, e, 1.0)
    assert set(fb) <= set(fa) and len(fb) >= 0.8 * len(fa), (len(fa), len(fb))
    assert b.scale < 1.15
