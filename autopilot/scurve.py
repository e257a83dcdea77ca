"""Jerk-limited waypoint navigation's two pieces: blended corners and a jerk-limited command.

Pure functions and a small stateful shaper (no clock: time is an argument), used by
:mod:`autopilot.guidance`:

- :func:`corner_blend` / :func:`blend_reference`: a waypoint passed without stopping is not
  flown as a kink but as the circular arc tangent to both legs at ``d`` from the corner
  (ArduPilot's S-curve waypoint navigation and PX4's jerk-limited auto trajectory both blend
  the corner rather than turn on the spot). ``d`` is at most half of each leg, so on a densely
  sampled circle (the double circle: a waypoint every 15 degrees) consecutive arcs meet and the
  path is a circle again: the velocity command turns at a constant rate instead of stepping by
  2 v sin(7.5 deg) at every waypoint. The arc's radius r = d / tan(angle / 2) sets the speed
  through it, sqrt(corner_accel r) (ArduPilot's WPNAV_ACCEL_C).
- :class:`JerkShaper`: the velocity command after the guidance's path law, with its
  acceleration limited to ``accel`` and the acceleration's change to ``jerk`` (ArduPilot's
  WPNAV_JERK, PX4's MPC_JERK_AUTO). The target's own change is fed forward, so a command the
  limits allow is passed through unchanged (one cycle later than its change is known: none);
  what exceeds them (a step of the path law, a leg starting from a hover) is shaped, the
  remaining error closed by ArduPilot's sqrt controller on the velocity error
  (shape_vel_accel: the acceleration from which the jerk can still bring it to zero at zero
  error).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from autopilot.guidance import GuidanceConfig
    from autopilot.mission import Mission


def _norm(x: np.ndarray) -> float:
    """``float(np.linalg.norm(x))`` of a vector without its dispatch: the same sqrt(x . x)
    it computes (the same float), for the shaper's four norms a cycle."""
    return math.sqrt(float(x.dot(x)))


def _norm3(x: float, y: float, z: float) -> float:
    """:func:`_norm` of (x, y, z) in plain floats: BLAS's dot of a 3-vector sums the three
    products in order, without fused multiply-adds (the same float)."""
    return math.sqrt(x * x + y * y + z * z)


@dataclass(frozen=True)
class Blend:
    """The arc replacing the corner at ``corner`` between the unit leg directions t_in, t_out."""

    corner: tuple[float, float, float]
    t_in: np.ndarray  # (3,) unit, the incoming leg's direction
    t_out: np.ndarray  # (3,) unit, the outgoing leg's
    n: np.ndarray  # (3,) unit, in the legs' plane, normal to t_in, towards the turn
    center: np.ndarray  # (3,)
    radius_m: float
    angle_rad: float  # the turn, 0 < angle < pi
    d_m: float  # the arc starts d before the corner and ends d after it, along the legs


def corner_blend(a, b, c, d_max_m: float) -> Blend | None:
    """The blend of the corner b between legs a -> b and b -> c, tangent to both at
    d = min(d_max, |ab| / 2, |bc| / 2) from b; None when there is nothing to blend (a leg of
    zero length, legs in line, or a reversal)."""
    a, b, c = (np.asarray(x, dtype=float) for x in (a, b, c))
    li, lo = float(np.linalg.norm(b - a)), float(np.linalg.norm(c - b))
    if li < 1e-6 or lo < 1e-6:
        return None
    t_in, t_out = (b - a) / li, (c - b) / lo
    cosang = float(np.clip(t_in @ t_out, -1.0, 1.0))
    angle = math.acos(cosang)
    if angle < 1e-4 or angle > math.pi - 1e-3:
        return None
    d = min(d_max_m, 0.5 * li, 0.5 * lo)
    if d <= 1e-6:
        return None
    n = t_out - cosang * t_in
    n /= float(np.linalg.norm(n))
    r = d / math.tan(0.5 * angle)
    center = b - d * t_in + r * n
    return Blend(tuple(b.tolist()), t_in, t_out, n, center, r, angle, d)


def blend_reference(bl: Blend, pos) -> tuple[np.ndarray, np.ndarray] | None:
    """The arc's point nearest ``pos`` and the path's unit direction there, or None when the
    nearest point of its circle is outside the arc (the leg's straight part is the reference)."""
    ref = blend_reference_f(bl, *np.asarray(pos, dtype=float).tolist())
    return None if ref is None else (np.array(ref[0]), np.array(ref[1]))


def blend_reference_f(bl: Blend, px: float, py: float, pz: float
                      ) -> tuple[tuple[float, float, float], tuple[float, float, float]] | None:
    """:func:`blend_reference` of the position (px, py, pz) in plain floats (the guidance's
    every cycle in a corner): element by element its array expressions, the dot products of
    3-vectors summed in order as BLAS's are (the same numbers)."""
    (cx, cy, cz), (nx, ny, nz), (ix, iy, iz) = bl.center.tolist(), bl.n.tolist(), \
        bl.t_in.tolist()
    wx, wy, wz = px - cx, py - cy, pz - cz  # w = pos - center
    # in the legs' plane: the components along -n (the arc's start, seen from the centre) and t_in
    x, y = -(wx * nx + wy * ny + wz * nz), wx * ix + wy * iy + wz * iz
    phi = math.atan2(y, x)
    if not (0.0 <= phi <= bl.angle_rad) or math.hypot(x, y) < 1e-9:
        return None
    cp, sp = math.cos(phi), math.sin(phi)
    mcp, r = -cp, bl.radius_m
    # radial = -cp n + sp t_in (unit, centre to the arc's point); tangent = sp n + cp t_in
    rx, ry, rz = mcp * nx + sp * ix, mcp * ny + sp * iy, mcp * nz + sp * iz
    return ((cx + r * rx, cy + r * ry, cz + r * rz),
            (sp * nx + cp * ix, sp * ny + cp * iy, sp * nz + cp * iz))


#: a target's change faster than this many times the acceleration limit is not fed forward (at
#: 1 the double circle at 3 m/s, 0.9 m/s^2 of turn, lost it at times: rms path 0.08 -> 0.13 m)
FF_MAX = 2.0
#: 1/s: the shaper's velocity-error gain near zero error (the sqrt controller's linear part;
#: ArduPilot's jerk / accel, 1/s here, leaves a 0.5 m/s step 99 % done only after 5 s)
SHAPE_GAIN = 3.0


def sqrt_controller(err: float, k: float, accel: float) -> float:
    """ArduPilot's sqrt_controller: k * err near zero, sqrt(2 accel |err|) far, continuous."""
    if k <= 0.0:
        return math.copysign(math.sqrt(2.0 * accel * abs(err)), err)
    lin = accel / (k * k)
    if abs(err) <= lin:
        return k * err
    return math.copysign(math.sqrt(2.0 * accel * (abs(err) - 0.5 * lin)), err)


def limit_velocity(v: np.ndarray, vh_max: float, climb_max: float,
                   descent_max: float) -> np.ndarray:
    """Scale the whole NED vector (direction kept) so every limit holds."""
    scale = 1.0
    vh = math.hypot(v[0], v[1])
    if vh > vh_max:
        scale = min(scale, vh_max / vh)
    vz_max = climb_max if v[2] < 0.0 else descent_max
    if abs(v[2]) > vz_max:
        scale = min(scale, vz_max / abs(v[2]))
    return v * scale


def corner_speed(mission: Mission, j: int, incoming: np.ndarray, cruise_mps: float,
                 cfg: GuidanceConfig) -> float:
    """Speed allowed passing waypoint j, arriving along ``incoming`` (0: stop there): a stop
    before a hold, a non-waypoint or a jump, the cruise speed through corners up to
    corner_free_deg, none from corner_stop_deg, linear between; a blended corner
    (corner_blend_m) no faster than sqrt(corner_accel_mps2 * its arc's radius)."""
    wps = mission.waypoints
    wp = wps[j]
    if (wp.kind != "waypoint" or wp.hold_s > 0.0 or not mission.flows_on(j)
            or wps[j + 1].kind != "waypoint" or wps[j + 1].here):
        return 0.0
    b = np.asarray(wp.pos_ned_m, dtype=float)
    out = np.asarray(wps[j + 1].pos_ned_m) - b
    n_in, n_out = np.linalg.norm(incoming), np.linalg.norm(out)
    if n_in < 1e-6 or n_out < 1e-6:
        return cruise_mps
    cosang = float(np.clip(incoming @ out / (n_in * n_out), -1.0, 1.0))
    ang = math.degrees(math.acos(cosang))
    if ang >= cfg.corner_stop_deg:
        return 0.0
    v = cruise_mps
    if ang > cfg.corner_free_deg:
        v *= (cfg.corner_stop_deg - ang) / (cfg.corner_stop_deg - cfg.corner_free_deg)
    if cfg.corner_blend_m > 0.0 and cfg.corner_accel_mps2 > 0.0:
        bl = corner_blend(b - incoming, b, wps[j + 1].pos_ned_m, cfg.corner_blend_m)
        if bl is not None:
            v = min(v, math.sqrt(cfg.corner_accel_mps2 * bl.radius_m))
    return v


def pass_speed(mission: Mission, i: int, incoming: np.ndarray, cruise_mps: float,
               cfg: GuidanceConfig) -> float:
    """Speed allowed at waypoint i (reached along ``incoming``), looking ahead at the stops and
    corners after it within the distance needed to stop from cruise at accel_mps2."""
    wps = mission.waypoints
    a = cfg.accel_mps2
    horizon = cruise_mps**2 / (2.0 * a)
    v_allowed = math.inf
    dist = 0.0
    for j in range(i, len(wps)):
        vj = corner_speed(mission, j, incoming, cruise_mps, cfg)
        v_allowed = min(v_allowed, math.sqrt(vj * vj + 2.0 * a * dist))
        if vj <= 0.0 or v_allowed <= 0.0:
            break
        nxt = np.asarray(wps[j + 1].pos_ned_m)
        incoming = nxt - np.asarray(wps[j].pos_ned_m)
        dist += float(np.linalg.norm(incoming))
        if dist > horizon:
            break
    return v_allowed


class JerkShaper:
    """A velocity command (3,) limited in acceleration and jerk (vector limits, NED)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self, v=None, t_s: float | None = None) -> None:
        """Start again at v (None: at the next target, unshaped), with no acceleration."""
        self.v: np.ndarray | None = None if v is None else np.array(v, dtype=float)
        self.a = np.zeros(3)
        self._target: np.ndarray | None = None if self.v is None else self.v.copy()
        self.t_s = t_s

    def step(self, t_s: float, target, accel: float, jerk: float,
             free_xy: bool = False) -> np.ndarray:
        """The command at t_s for this target (accel, jerk > 0). The first call, one after a
        gap of more than 0.2 s or one going back in time starts at the target; a second call
        at the same time returns the same command.

        ``free_xy``: the horizontal target is a position hold's feedback, not a path: it is
        followed with its change limited to ``accel`` only (no jerk limit, nothing of it in the
        vertical's limits), as ArduPilot's position controller shapes the target's kinematic
        path (input_pos_vel_accel) and adds the position error's correction unshaped. A
        jerk-limited hold filtered the correction's noise, which near hover is much of the u
        excitation the parameter estimate has: fault case 1 (Xu steps in the vertical climb)
        was reported 4.98 s after the onset instead of 2.32 (jump_confirm_s 0.3)."""
        target = np.asarray(target, dtype=float)
        if self.v is None or self.t_s is None or self._target is None or not (
                0.0 <= t_s - self.t_s <= 0.2):
            self.reset(target, t_s)
            assert self.v is not None
            return self.v.copy()
        dt = t_s - self.t_s
        if dt == 0.0:
            return self.v.copy()
        # in plain floats, element by element the array expressions of the comments (the
        # same numbers: numpy's per-call cost on 3-vectors was most of the work; _norm3 is
        # _norm's sqrt(x . x) of the same three products)
        (tx, ty, tz), (px, py, pz), (vx, vy, vz), (ax, ay, az) = (
            x.tolist() for x in (target, self._target, self.v, self.a))
        # the target's change, fed forward, and the error left from before (what the limits
        # held back) closed at the sqrt controller's rate
        fx, fy, fz = (tx - px) / dt, (ty - py) / dt, (tz - pz) / dt  # (target - _target) / dt
        ex, ey, ez = px - vx, py - vy, pz - vz  # _target - v
        if free_xy:
            fx = fy = ex = ey = ax = ay = 0.0
        if _norm3(fx, fy, fz) > FF_MAX * accel:
            # far from a change the limits allow (a step, or a noisy target): not fed forward
            # but closed as an error, the shaper then a low-pass filter of the target
            fx = fy = fz = 0.0
            ex, ey, ez = tx - vx, ty - vy, tz - vz  # target - v
        e = _norm3(ex, ey, ez)
        if e > 1e-12:  # a_des = a_ff + err / e * min(...)
            k = min(sqrt_controller(e, SHAPE_GAIN, jerk), e / dt)
            fx, fy, fz = fx + ex / e * k, fy + ey / e * k, fz + ez / e * k
        na = _norm3(fx, fy, fz)
        if na > accel:  # a_des *= accel / na
            k = accel / na
            fx, fy, fz = fx * k, fy * k, fz * k
        dx, dy, dz = fx - ax, fy - ay, fz - az  # da = a_des - a
        nda = _norm3(dx, dy, dz)
        if nda > jerk * dt:  # da *= jerk dt / nda
            k = jerk * dt / nda
            dx, dy, dz = dx * k, dy * k, dz * k
        a1 = [ax + dx, ay + dy, az + dz]  # a + da
        v1 = [vx + a1[0] * dt, vy + a1[1] * dt, vz + a1[2] * dt]  # v + a dt
        if free_xy:
            dx, dy = tx - vx, ty - vy  # dv = target[:2] - v[:2]
            n = math.hypot(dx, dy)
            if n > accel * dt:  # dv *= accel dt / n
                k = accel * dt / n
                dx, dy = dx * k, dy * k
            v1[0], v1[1] = vx + dx, vy + dy
            a1[0], a1[1] = dx / dt, dy / dt
        self.a, self.v = np.array(a1), np.array(v1)
        self._target, self.t_s = target, t_s
        return self.v.copy()
