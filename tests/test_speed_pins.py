"""Faster pieces of the in-process runner pinned to what they replaced."""

from __future__ import annotations

import numpy as np

from autopilot.mission import _point_to_polyline
from gcs_tools.scenario import build_mission, load, path_errors


def test_the_batched_path_errors_are_the_per_cycle_ones():
    """gcs_tools.scenario.path_errors (a chunk of positions per call, after the flight)
    against one _point_to_polyline call per position (what run_inproc did every cycle), on
    the double circle's polyline: equal to 1e-12 m, also across chunk edges."""
    mission = build_mission(load("fault-case-1"))
    assert mission is not None
    poly = mission.path_ned_m()
    assert len(poly) > 10
    rng = np.random.default_rng(4)
    pts = [poly[rng.integers(len(poly))] + rng.normal(0.0, 2.0, 3) for _ in range(1100)]
    got = path_errors(pts, poly, chunk=256)
    want = [float(_point_to_polyline(p[None, :], poly)[0]) for p in pts]
    assert len(got) == len(pts)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert max(want) > 1.0  # off the path, not only on it


def test_the_command_clip_in_floats_is_numpys():
    """autopilot.core.clip_command (plain floats) against np.minimum(np.maximum(u, -1), 1) and
    the non-finite fallback it replaced: bit for bit, signed zeros, infinities and NaN too."""
    from autopilot.core import clip_command

    rng = np.random.default_rng(11)
    specials = [0.0, -0.0, 1.0, -1.0, np.inf, -np.inf, np.nan, 1.0 + 1e-16, -1.0 - 1e-16]
    last = np.array([0.3, np.nan, -2.0, 0.1])
    for _ in range(2000):
        u = rng.normal(0.0, 1.0, 4) * rng.choice([1e-3, 1.0, 10.0])
        k = rng.integers(0, 3)
        u[rng.choice(4, k, replace=False)] = rng.choice(specials, k)
        want = np.minimum(np.maximum(u, -1.0), 1.0)
        if not np.isfinite(want).all():
            want = np.clip(np.nan_to_num(last), -1.0, 1.0)
        got = clip_command(u, last)
        assert got.dtype == want.dtype and got.shape == (4,)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(np.signbit(got), np.signbit(want))


def test_the_sensor_checks_prediction_and_window_sums_in_floats_are_numpys():
    """NavCheck's trapezoid prediction in plain floats (nav_check._predict_integrated) against
    ``s + dt * 0.5 * (rate_prev + rate_now)`` bit for bit; the window's per-channel NIS sums
    kept as lists against the arrays' running sums, over a flight."""
    from autopilot.nav_check import NavCheck, _predict_integrated

    rng = np.random.default_rng(12)
    for _ in range(2000):
        s, a, b = (rng.normal(0.0, 3.0, 6) * rng.choice([1e-3, 1.0, 100.0]) for _ in range(3))
        dt = float(rng.uniform(0.001, 0.2))
        np.testing.assert_array_equal(_predict_integrated(s, a, b, dt), s + dt * 0.5 * (a + b))
    nc = NavCheck()
    run = np.zeros(6)
    window: list[tuple[float, np.ndarray]] = []
    y = np.zeros(12)
    for k in range(400):
        t = 0.02 * k
        y[:6] = rng.normal(0.0, 0.05, 6)
        y[6:9] = rng.normal(0.0, 0.003, 3)
        y[9:] = rng.normal(0.0, 0.05, 3)
        nc.update(t, y[0:3], y[3:6], y[6:9], y[9:12])
        if nc._per_channel and (not window or nc._per_channel[-1][0] != window[-1][0]):
            window.append((t, np.array(nc._per_channel[-1][1])))
            run += window[-1][1]  # the arrays' running sum, as the check kept it
        while window and window[0][0] <= t - nc.monitor.window_s:
            run -= window.pop(0)[1]
        if not window:
            run[:] = 0.0
        np.testing.assert_array_equal(nc._per_sum, run)
    assert len(window) > 10
