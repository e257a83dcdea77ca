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


def test_the_jump_banks_air_slots_as_one_view_are_the_masked_ones():
    """JumpGLR.update's air slots (their signatures taken where the jump puts the filter) as a
    view of their block once every one has its onset, against the boolean mask it took before
    (forced on a copy of the bank): the signatures, sums and jumps bit for bit over 400 steps
    of a flight's Jacobian with random gains and innovations; and the padded update
    dt (vstack(v, 0) + dt/2 F v) it replaced by one array written in place, equal bit for bit."""
    import copy

    from autopilot.core import FlightCore
    from autopilot.core_config import CoreConfig
    from autopilot.lib import model
    from autopilot.messages import Measurement

    core = FlightCore(model.load("hover"), CoreConfig())
    assert core.jump is not None and core.jump._held_slice is not None
    core.ekf.step(np.zeros(4), 0.02, Measurement.from_si(0.02, np.array([1.0, 0.2, 0.0]),
                                                         np.zeros(3), np.zeros(3), np.zeros(3)))
    F = core.ekf.core.F.copy()
    n = F.shape[0]
    assert np.abs(F).max() > 0.0
    view, masked = copy.deepcopy(core.jump), copy.deepcopy(core.jump)
    masked._held_slice = None  # never one block: the mask every step
    rng = np.random.default_rng(21)
    m = len(view.meas_index)
    used_view = False
    for k in range(400):
        A = rng.normal(0.0, 1.0, (m, m))
        S = A @ A.T + m * np.eye(m)
        K = rng.normal(0.0, 0.05, (n, m))
        y = rng.normal(0.0, 1.0, m)
        dG = rng.normal(0.0, 0.1, (1, 13, n))
        fused = k % 7 != 3
        args = (0.02 * (k + 1), F, 0.02, K if fused else None, S, y)
        jv = view.update(*args, dG=dG)
        jm = masked.update(*args, dG=dG)
        used_view |= view._held_full
        for a, b in ((view.E, masked.E), (view.a, masked.a), (view.b, masked.b)):
            np.testing.assert_array_equal(a, b)
        assert (jv is None) == (jm is None)
        if jv is not None:
            assert (jv.name, jv.nu, jv.onset_s) == (jm.name, jm.nu, jm.onset_s)
    assert used_view and not masked._held_full
    for _ in range(200):
        mm, c, dt = 13, 12, float(rng.uniform(0.001, 0.05))
        v = rng.normal(0.0, 1.0, (mm, c))
        Fm = rng.normal(0.0, 10.0, (n, mm))
        Fv = Fm @ v
        want = dt * (np.vstack((v, np.zeros((n - mm, c)))) + (0.5 * dt) * Fv)
        T = (0.5 * dt) * Fv
        T[:mm] += v
        T *= dt
        np.testing.assert_array_equal(T, want)


def test_the_shapers_norm_and_the_nis_windows_sum_are_numpys_and_fsums():
    """scurve._norm against float(np.linalg.norm(x)) bit for bit (zeros, tiny and huge
    vectors); NisMonitor's mean from its values' own deque against math.fsum over the window's
    (t, nis) pairs it replaced, NaN samples and the window's edge included."""
    import math

    from autopilot.fault_monitor import NisMonitor
    from autopilot.scurve import _norm

    rng = np.random.default_rng(13)
    for _ in range(3000):
        x = rng.normal(0.0, 1.0, 3) * rng.choice([0.0, 1e-160, 1e-8, 1.0, 1e150])
        assert _norm(x) == float(np.linalg.norm(x))
    mon = NisMonitor(8, window_s=2.0)
    window: list[tuple[float, float]] = []
    for k in range(600):
        t = 0.02 * k
        nis = math.nan if k % 11 == 5 else float(rng.chisquare(8) * rng.choice([1.0, 3.0]))
        h = mon.update(t, nis)
        if not math.isnan(nis):
            window.append((t, nis))
        window = [(s, v) for s, v in window if s > t - 2.0]
        if len(window) >= mon.min_samples:
            assert h.mean_nis == math.fsum(v for _, v in window) / len(window)
            assert h.n == len(window)


def test_all_finite_by_one_dot_is_isfinite_all():
    """autopilot.lib.fastnum.all_finite (a . 0 == 0) against np.isfinite(a).all(): random
    vectors of the hot path's lengths, with the largest finite values, and with one NaN, +inf
    or -inf anywhere."""
    from autopilot.lib.fastnum import all_finite

    rng = np.random.default_rng(9)
    for n in (4, 8, 12, 32):
        for _ in range(200):
            a = rng.normal(0.0, 10.0 ** rng.uniform(-3, 300), n)
            if rng.random() < 0.3:
                a[rng.integers(n)] = np.finfo(float).max * rng.choice([-1.0, 1.0])
            if rng.random() < 0.5:
                a[rng.integers(n)] = rng.choice([np.nan, np.inf, -np.inf])
            with np.errstate(invalid="ignore"):  # (inf times 0's flag: the case under test)
                got = all_finite(a)
            assert got == bool(np.isfinite(a).all()), a
