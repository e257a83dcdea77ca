"""Loiter circles and heading targets for guidance: pure functions of positions and angles.

:mod:`autopilot.guidance` flies NAV_LOITER_TURNS with :func:`circle_entry` and
:func:`circle_command`, and points the nose with :func:`roi_heading` (DO_SET_ROI_LOCATION) and
:func:`yaw_error` (CONDITION_YAW's direction). NED metres, radians, m/s; no state is kept here
(the caller keeps the angle swept so far).

The circle is ArduCopter's AC_Circle seen through this vehicle's velocity interface: the MPC
tracks body velocities and a yaw rate, so a circle is a velocity command along the tangent at
the circle's speed, a radial correction towards the radius (gain ``pos_gain``), and the height
held. The speed is the cruise speed, capped so that the centripetal acceleration v^2 / r stays
within ``accel_mps2`` (AC_Circle caps its angular rate the same way). Clockwise is seen from
above (north -> east -> south -> west), as MAVLink's loiter radius sign says (positive
clockwise).
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.lib.frames import wrap_pi

ROI_MIN_DIST_M = 1.0  # closer than this (horizontally) to the ROI the heading is kept
YAW_REACHED_RAD = math.radians(2.0)  # CONDITION_YAW is done within this (ArduCopter: 2 deg)


def circle_entry(center_ne: np.ndarray, radius_m: float, pos_ne: np.ndarray) -> np.ndarray:
    """The point of the circle nearest pos (ArduCopter flies to the edge first); from the
    centre itself, the point north of it."""
    d = np.asarray(pos_ne, dtype=float) - np.asarray(center_ne, dtype=float)
    n = float(np.hypot(d[0], d[1]))
    unit = d / n if n > 1e-3 else np.array([1.0, 0.0])
    return np.asarray(center_ne, dtype=float) + radius_m * unit


def circle_angle(center_ne: np.ndarray, pos_ne: np.ndarray) -> float:
    """Bearing of pos from the centre, rad (0 north, pi/2 east)."""
    d = np.asarray(pos_ne, dtype=float) - np.asarray(center_ne, dtype=float)
    return math.atan2(d[1], d[0])


def swept(prev_angle: float, angle: float, ccw: bool) -> float:
    """The angle moved round the circle from prev_angle to angle in the circle's direction
    (negative when going backwards), rad."""
    step = wrap_pi(angle - prev_angle)
    return -step if ccw else step


def circle_speed(radius_m: float, cruise_mps: float, accel_mps2: float) -> float:
    """The circle's speed: the cruise speed, v^2 / r at most accel_mps2."""
    return min(cruise_mps, math.sqrt(max(accel_mps2, 1e-6) * radius_m))


def circle_command(center_ned: np.ndarray, radius_m: float, ccw: bool, speed_mps: float,
                   pos_ned: np.ndarray, pos_gain: float) -> np.ndarray:
    """NED velocity command on the circle (centre (3,) with the height to hold as its down).

    Tangent at ``speed_mps`` plus ``pos_gain`` times the radial error (towards the radius) and
    the height error; the caller limits and slews it as every guidance command.
    """
    c = np.asarray(center_ned, dtype=float)
    p = np.asarray(pos_ned, dtype=float)
    d = p[:2] - c[:2]
    r = float(np.hypot(d[0], d[1]))
    out = d / r if r > 1e-3 else np.array([1.0, 0.0])
    tangent = np.array([-out[1], out[0]])  # clockwise from above: north -> east
    if ccw:
        tangent = -tangent
    v = np.zeros(3)
    v[:2] = speed_mps * tangent + pos_gain * (radius_m - r) * out
    v[2] = pos_gain * (c[2] - p[2])
    return v


def roi_heading(pos_ned: np.ndarray, roi_ned: np.ndarray) -> float | None:
    """The heading that points the nose at the region of interest; None when it is within
    ROI_MIN_DIST_M horizontally (the heading is then kept, as ArduCopter's auto-yaw does)."""
    dn, de = roi_ned[0] - pos_ned[0], roi_ned[1] - pos_ned[1]
    if math.hypot(dn, de) < ROI_MIN_DIST_M:
        return None
    return math.atan2(de, dn)


def bearing_rate(pos_ned: np.ndarray, roi_ned: np.ndarray, vel_ned: np.ndarray) -> float:
    """How fast the bearing to the ROI turns at velocity vel_ned, rad/s (the heading's
    feed-forward, so that the nose stays on a region of interest it flies past)."""
    dn, de = roi_ned[0] - pos_ned[0], roi_ned[1] - pos_ned[1]
    r2 = dn * dn + de * de
    if r2 < ROI_MIN_DIST_M**2:
        return 0.0
    return float((de * vel_ned[0] - dn * vel_ned[1]) / r2)


def yaw_error(target_rad: float, psi_rad: float, direction: int) -> float:
    """Heading error to turn through: the shorter way (direction 0), or the way asked for
    (1 clockwise, -1 counter-clockwise) until within 5 degrees of the target, where the
    shorter way takes over (so it settles rather than going round again)."""
    e = wrap_pi(target_rad - psi_rad)
    if direction and abs(e) > math.radians(5.0) and math.copysign(1.0, e) != direction:
        e += direction * 2.0 * math.pi
    return e


def fixed_yaw_target(angle_rad: float, relative: bool, direction: int,
                     current_ref_rad: float) -> tuple[float, int]:
    """CONDITION_YAW's heading target and the direction to turn: an absolute heading (the
    direction as given), or a turn of angle_rad from the current heading target (clockwise
    unless direction is -1, as ArduCopter reads a relative turn)."""
    if not relative:
        return wrap_pi(angle_rad), direction
    d = -1 if direction == -1 else 1
    return wrap_pi(current_ref_rad + d * angle_rad), d if angle_rad > math.radians(5.0) else 0
