"""Rotations between the body (FRD) and the inertial (NED) frame, quaternions, angle wrapping.

One of each, used by the plant, the autopilot and the tools alike. Euler angles are the ZYX
(yaw psi, pitch theta, roll phi) sequence of Castillo's eq. 43-44; quaternions are [w, x, y, z]
as MAVLink orders them (:func:`quaternion_xyzw` reorders for Rerun and scipy).
"""

from __future__ import annotations

import math

import numpy as np


def body_to_ned(phi: float, theta: float, psi: float) -> np.ndarray:
    """T_b^i of Castillo's eq. 44: the transpose of the inertial-to-body rotation of eq. 43."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    sfst, cfst = sf * st, cf * st
    # eq. 43's T_i^b, written column by column: its transpose, row-major (one flat array is
    # a third cheaper to build than nested lists transposed, on every call of every cycle)
    return np.array((ct * cp, sfst * cp - cf * sp, cfst * cp + sf * sp,
                     ct * sp, sfst * sp + cf * cp, cfst * sp - sf * cp,
                     -st, sf * ct, cf * ct)).reshape(3, 3)


def body_to_ned_vec(phi: float, theta: float, psi: float, u: float, v: float,
                    w: float) -> tuple[float, float, float]:
    """A body vector in NED axes, ``body_to_ned(phi, theta, psi) @ (u, v, w)`` in plain
    floats (the plant's per-state conversion)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    sfst, cfst = sf * st, cf * st
    return (ct * cp * u + (sfst * cp - cf * sp) * v + (cfst * cp + sf * sp) * w,
            ct * sp * u + (sfst * sp + cf * cp) * v + (cfst * sp - sf * cp) * w,
            -st * u + sf * ct * v + cf * ct * w)


def ned_to_body(phi: float, theta: float, psi: float, n: float, e: float,
                d: float) -> tuple[float, float, float]:
    """A NED vector in body axes, ``body_to_ned(phi, theta, psi).T @ (n, e, d)`` in plain
    floats (eq. 43's T_i^b applied): the autopilot's per-measurement conversion, where numpy's
    call overhead on a 3-vector would be most of the cost."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    sfst, cfst = sf * st, cf * st
    return (ct * cp * n + ct * sp * e - st * d,
            (sfst * cp - cf * sp) * n + (sfst * sp + cf * cp) * e + sf * ct * d,
            (cfst * cp + sf * sp) * n + (cfst * sp - sf * cp) * e + cf * ct * d)


def body_to_ned_many(phi, theta, psi, u, v, w):
    """:func:`body_to_ned` applied to many body vectors at once (arrays of angles and of
    components, the plant's integration nodes): returns (n, e, d) arrays."""
    cf, sf, ct, st, cp, sp = (np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta),
                              np.cos(psi), np.sin(psi))
    vn = ct * cp * u + (sf * st * cp - cf * sp) * v + (cf * st * cp + sf * sp) * w
    ve = ct * sp * u + (sf * st * sp + cf * cp) * v + (cf * st * sp - sf * cp) * w
    vd = -st * u + sf * ct * v + cf * ct * w
    return vn, ve, vd


def quaternion_from_euler(phi: float, theta: float, psi: float) -> list[float]:
    """[w, x, y, z] of the ZYX (yaw, pitch, roll) rotation body -> NED (MAVLink's order)."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def quaternion_xyzw(phi: float, theta: float, psi: float) -> list[float]:
    """The same rotation as :func:`quaternion_from_euler`, ordered [x, y, z, w] (Rerun, scipy)."""
    w, x, y, z = quaternion_from_euler(phi, theta, psi)
    return [x, y, z, w]


def euler_angles(q) -> tuple[float, float, float]:
    """(phi, theta, psi) of a [w, x, y, z] quaternion (the inverse of quaternion_from_euler),
    as plain floats."""
    w, x, y, z = q
    return (math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
            math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))),
            math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def euler_from_quaternion(q) -> np.ndarray:
    """[phi, theta, psi] of a [w, x, y, z] quaternion (:func:`euler_angles` as an array)."""
    return np.array(euler_angles(q))


def wrap_pi(a: float) -> float:
    """An angle wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
