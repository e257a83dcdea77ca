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
