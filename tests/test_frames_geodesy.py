"""The foundation's frames and geodesy: one of each, pinned to their definitions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.lib.frames import (
    body_to_ned,
    body_to_ned_many,
    euler_from_quaternion,
    quaternion_from_euler,
    quaternion_xyzw,
    wrap_pi,
)
from autopilot.lib.geodesy import (
    E7_INVALID,
    deg_to_e7,
    e7_to_deg,
    geodetic_to_ned,
    lat_lon_e7,
    ned_to_geodetic,
)
from autopilot.lib.model import ATT, RATES, VEL, VEL_RATES, S

rng = np.random.default_rng(12)
ANGLES = rng.uniform([-1.2, -1.2, -math.pi], [1.2, 1.2, math.pi], size=(50, 3))


def test_rotation_is_orthonormal_and_turns_the_nose_with_heading():
    for phi, theta, psi in ANGLES:
        R = body_to_ned(phi, theta, psi)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
    # flying level on heading east, the body x axis points east
    assert np.allclose(body_to_ned(0.0, 0.0, math.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    # nose up, forward flight climbs (down is negative)
    assert (body_to_ned(0.0, 0.2, 0.0) @ [1, 0, 0])[2] < 0


def test_the_vectorised_rotation_is_the_rotation():
    uvw = rng.normal(size=(50, 3))
    n, e, d = body_to_ned_many(ANGLES[:, 0], ANGLES[:, 1], ANGLES[:, 2], *uvw.T)
    expect = np.array([body_to_ned(*a) @ v for a, v in zip(ANGLES, uvw, strict=True)])
    assert np.allclose(np.column_stack([n, e, d]), expect, atol=1e-12)


def test_quaternion_round_trip_and_matches_the_matrix():
    for phi, theta, psi in ANGLES:
        q = quaternion_from_euler(phi, theta, psi)
        assert np.linalg.norm(q) == pytest.approx(1.0)
        assert np.allclose(euler_from_quaternion(q), [phi, theta, psi], atol=1e-9)
        w, x, y, z = q
        R = np.array([  # the rotation matrix of a unit quaternion
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ])
        assert np.allclose(R, body_to_ned(phi, theta, psi), atol=1e-12)
        assert quaternion_xyzw(phi, theta, psi) == [x, y, z, w]


def test_wrap_pi():
    assert wrap_pi(math.radians(350.0)) == pytest.approx(math.radians(-10.0))
    assert wrap_pi(math.pi) == pytest.approx(-math.pi)
    for a in rng.uniform(-50, 50, 100):
        w = wrap_pi(a)
        assert -math.pi <= w < math.pi and math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)


def test_geodetic_round_trip_and_scale():
    home = (28.0587, -82.4139, 10.0)
    for ned in rng.uniform(-5000, 5000, size=(20, 3)):
        lat, lon, alt = ned_to_geodetic(ned, *home)
        assert np.allclose(geodetic_to_ned(lat, lon, alt, *home), ned, atol=1e-6)
    lat, _, alt = ned_to_geodetic((111_319.49, 0.0, -5.0), *home)
    assert lat - home[0] == pytest.approx(1.0, abs=1e-6)  # a degree of latitude, WGS-84 radius
    assert alt == pytest.approx(15.0)


def test_one_degree_to_e7_rounding():
    assert deg_to_e7(28.05870004) == 280587000
    assert deg_to_e7(28.05870006) == 280587001  # rounded, not truncated
    assert deg_to_e7(-82.41390006) == -824139001
    assert deg_to_e7(math.nan) == E7_INVALID and deg_to_e7(math.inf) == E7_INVALID
    assert e7_to_deg(deg_to_e7(-82.4139)) == pytest.approx(-82.4139, abs=1e-9)
    assert lat_lon_e7(28.05870006, -82.41390006) == (280587001, -824139001)
    assert lat_lon_e7(95.0, -200.0) == (900_000_000, -1_800_000_000)  # clipped for telemetry
    assert lat_lon_e7(math.nan, 1.0) == (0, 10_000_000)


def test_state_indices_and_named_slices():
    assert [int(S.u), int(S.r), int(S.phi), int(S.theta)] == [0, 5, 11, 12]
    x = np.arange(13.0)
    assert list(x[VEL]) == [0, 1, 2] and list(x[RATES]) == [3, 4, 5]
    assert list(x[ATT]) == [11, 12] and list(x[VEL_RATES]) == [0, 1, 2, 3, 4, 5]
