"""The plant: the R-50 linear model flying in 3-D, with actuators, sensors, faults, wind, ground.

Pure library (no sockets, no clocks): ``Plant.advance(dt_us)`` integrates the truth forward,
``Plant.truth()`` reads it, ``NavSensor.measure(truth)`` gives the noisy navigation solution. The
MAVLink process (sitl.server) and the in-process scenarios both drive this class.

Dynamics, in the model's units (ft, s, rad):

    x' = A(theta(t)) (x - [w_b; 0]) + B(theta(t)) u_eff + e_w g rotor_off

x holds the 13 model states with u, v, w the velocity over the ground in body axes; the
aerodynamic derivatives act on the velocity relative to the air (x - wind in body axes), gravity
and inertia on the ground velocity. ``rotor_off`` (disarmed in the air) removes the lift.

- The linear part is discretised exactly (zero-order hold, scipy.linalg.expm) at the physics step
  h = 1 / SIM_RATE_HZ, with inputs held over each step. A whole stretch of n steps (one control
  period, say) is one matrix product with precomputed stacked transition matrices.
- The kinematics, NED position and heading, use the full body-to-inertial rotation of Castillo's
  eq. 43-44 and psi' = (q sin phi + r cos phi) / cos theta, integrated with RK4. Their right-hand
  side depends on the linear states only (not on position or heading), so RK4 here is Simpson's
  rule over each step, with the midpoint states computed exactly at half steps.
- Ground: resting on the ground the airframe is held still; it leaves the ground only when it
  climbs. Touching down faster than ``crash_vz_mps``, tilting past ``crash_angle_rad`` or a
  diverging state is a crash; a crash is latched and freezes the vehicle.
"""

from __future__ import annotations

import contextlib
import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import expm

from autopilot.lib import model
from autopilot.lib.frames import body_to_ned
from autopilot.lib.geodesy import DEFAULT_HOME, ned_to_geodetic
from autopilot.lib.model import ATT, NU, NX, RATES, VEL, R50Params, S, U
from autopilot.lib.units import FT_TO_M, M_TO_FT
from sitl.faults import SENSOR_CHANNELS, FaultSchedule
from sitl.wind import Wind, WindConfig

# Extended input: [d_lat d_lon d_ped d_col | rotor_off | wind_u wind_v wind_w (ft/s, body)]
_NE = NU + 1 + 3
MAX_STRETCH = 50  # physics steps integrated by one matrix product (bounds the matrix size)
MAX_SPEED_FPS = 200.0  # beyond this the linear model means nothing: a divergence
_G_FPS2 = model.load("hover").g  # the accelerometer's gravity (ft/s^2)


def _ned_velocity(cf, sf, ct, st, cp, sp, u, v, w, out: np.ndarray) -> None:
    """``frames.body_to_ned_many`` with the angles' cosines and sines already at hand, as the
    three rotations it is made of (roll, pitch, yaw: R = Rz(psi) Ry(theta) Rx(phi), about half
    the products of the expanded matrix; equal to it to round-off, tests/test_plant.py): NED
    velocity rows into out (n, 3)."""
    m = sf * v + cf * w  # Rx(phi) v = [u, y, m]
    y = cf * v - sf * w
    x = ct * u + st * m  # Ry(theta) [u, y, m] = [x, y, ct m - st u]
    out[:, 0] = cp * x - sp * y
    out[:, 1] = sp * x + cp * y
    out[:, 2] = ct * m - st * u


@dataclass(frozen=True)
class PlantConfig:
    rate_hz: int = 1000  # physics rate; 1e6 / rate_hz must be a whole number of microseconds
    crash_vz_mps: float = 1.5  # touchdown faster than this (down) is a crash
    crash_angle_rad: float = math.radians(60.0)
    act_rate_per_s: float = 0.0  # actuator slew limit, normalised units per second; 0 = none
    home_lat_deg: float = DEFAULT_HOME[0]  # University of South Florida, Tampa
    home_lon_deg: float = DEFAULT_HOME[1]
    home_alt_m: float = DEFAULT_HOME[2]  # ground altitude at home, AMSL
    # an input held over a whole stretch (no slew limit, actuator fault or turbulence) is
    # integrated with its summed matrix (_Stretch.M_held); False: always the per-step one
    held_fast: bool = True

    def __post_init__(self) -> None:
        if self.rate_hz <= 0 or 1_000_000 % self.rate_hz:
            raise ValueError(f"rate_hz={self.rate_hz}: 1e6 / rate_hz must be an integer (us)")

    @property
    def step_us(self) -> int:
        return 1_000_000 // self.rate_hz


@dataclass(frozen=True)
class InitialCondition:
    """Where the flight starts. Default: resting on the ground at home."""

    alt_m: float = 0.0  # height above home; > 0 starts airborne
    north_m: float = 0.0
    east_m: float = 0.0
    psi_rad: float = 0.0
    x: tuple[float, ...] = ()  # optional 13 model states (model units); empty = zeros

    @staticmethod
    def airborne(alt_m: float, uvw_fps=(0.0, 0.0, 0.0), pqr_radps=(0.0, 0.0, 0.0),
                 psi_rad: float = 0.0) -> InitialCondition:
        x = np.zeros(NX)
        x[VEL] = uvw_fps
        x[RATES] = pqr_radps
        return InitialCondition(alt_m=alt_m, psi_rad=psi_rad, x=tuple(x))

    @staticmethod
    def trimmed(p: R50Params, alt_m: float, uvw_fps: Sequence[float] = (0.0, 0.0, 0.0),
                r_radps: float = 0.0, psi_rad: float = 0.0) -> InitialCondition:
        """Airborne in the steady state of the given body velocities and yaw rate.

        Hold ``autopilot.lib.model.trim(p, ...)[1]`` on the inputs and the vehicle stays in it.
        """
        u, v, w = uvw_fps
        x, _ = model.trim(p, u, v, w, r_radps)
        return InitialCondition(alt_m=alt_m, psi_rad=psi_rad, x=tuple(x))


@dataclass(frozen=True)
class Truth:
    """Ground truth at one instant. Never mixed into the measurements."""

    t_us: int
    x: np.ndarray  # (13,) model states, model units (u v w over the ground, body axes)
    pos_ned_m: np.ndarray  # (3,) from home; down is negative above the ground
    psi_rad: float
    u_applied: np.ndarray  # (4,) inputs the rotor received
    params: R50Params  # the truth model's derivatives in force (faults included)
    wind_ned_mps: np.ndarray
    xdot: np.ndarray  # (13,) derivative of x, model units
    on_ground: bool
    armed: bool
    crashed: bool
    crash_reason: str

    @property
    def euler_rad(self) -> np.ndarray:
        return np.array([self.x[S.phi], self.x[S.theta], self.psi_rad])

    @property
    def vel_body_mps(self) -> np.ndarray:
        return self.x[VEL] * FT_TO_M

    @property
    def vel_ned_mps(self) -> np.ndarray:
        return body_to_ned(*self.euler_rad) @ self.vel_body_mps

    @property
    def alt_m(self) -> float:
        return -float(self.pos_ned_m[2])

    @property
    def t_s(self) -> float:
        return self.t_us * 1e-6


class _Stretch:
    """Stacked transition matrices for n physics steps of h seconds, evaluated at half steps.

    With z = [x0; e_0; ...; e_{n-1}] (e_j the extended input of step j), ``M @ z`` gives the
    states at the 2n half-step nodes t0 + h/2, t0 + h, ..., t0 + n h (row-major, (2n, 13)).
    """

    def __init__(self, A: np.ndarray, Bext: np.ndarray, h_s: float, n: int) -> None:
        half = h_s / 2.0
        aug = np.zeros((NX + _NE, NX + _NE))
        aug[:NX, :NX], aug[:NX, NX:] = A, Bext
        E = expm(aug * half)
        Ad2, Bd2 = E[:NX, :NX], E[:NX, NX:]
        M = np.zeros((2 * n, NX, NX + n * _NE))
        prev = np.zeros((NX, NX + n * _NE))
        prev[:, :NX] = np.eye(NX)
        for i in range(2 * n):
            cur = Ad2 @ prev
            j = i // 2
            cur[:, NX + j * _NE: NX + (j + 1) * _NE] += Bd2
            M[i] = cur
            prev = cur
        self.n = n
        self.M = M.reshape(2 * n * NX, NX + n * _NE)
        # the same map for an input held over the whole stretch (no slew limit, actuator fault
        # or turbulence: every e_j equal), z = [x0; e]: the input columns summed, a matrix a
        # seventh the size (the nodes agree with M's to round-off; tests/test_plant.py)
        self.M_held = np.hstack([self.M[:, :NX],
                                 self.M[:, NX:].reshape(2 * n * NX, n, _NE).sum(axis=1)])
        self.z_held = np.zeros(NX + _NE)
        # buffers of Plant._fly (one stretch is flown at a time; nothing escapes uncopied)
        self.z = np.zeros(NX + n * _NE)
        self.ext = self.z[NX:].reshape(n, _NE)
        self.nodes = np.zeros((2 * n + 1, NX))
        self.flat = self.nodes[1:].reshape(-1)
        self.psi_full = np.zeros(n + 1)
        self.psi = np.zeros(2 * n + 1)
        self.vel = np.zeros((2 * n + 1, 3))
        self.pos = np.zeros((n + 1, 3))


@dataclass
class _State:
    t_us: int = 0
    x: np.ndarray = field(default_factory=lambda: np.zeros(NX))
    pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    psi: float = 0.0
    u_applied: np.ndarray = field(default_factory=lambda: np.zeros(NU))
    xdot: np.ndarray = field(default_factory=lambda: np.zeros(NX))
    on_ground: bool = True
    crashed: bool = False
    crash_reason: str = ""


class Plant:
    """The helicopter: truth model, actuators, faults, wind and ground, advanced in steps."""

    def __init__(
        self,
        params: R50Params | None = None,
        config: PlantConfig | None = None,
        initial: InitialCondition | None = None,
        faults: FaultSchedule | None = None,
        wind: WindConfig | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.nominal = params if params is not None else model.load("hover")
        self.config = config or PlantConfig()
        self.faults = faults if faults is not None else FaultSchedule()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.wind = Wind(wind or WindConfig(), self.rng)
        self._stretches: OrderedDict[tuple, _Stretch] = OrderedDict()
        self._mats: OrderedDict[R50Params, tuple[np.ndarray, np.ndarray]] = OrderedDict()
        # the last entry of each cache, found by identity
        self._last_mats: tuple[R50Params, tuple[np.ndarray, np.ndarray]] | None = None
        self._last_stretch: tuple[R50Params, int, int, _Stretch] | None = None
        self.u_cmd = np.zeros(NU)
        self.armed = False
        self.rejected_commands = 0
        self.reset(initial or InitialCondition())

    # -- commands ------------------------------------------------------------------------
    def reset(self, initial: InitialCondition) -> None:
        """Start over from an initial condition at t = 0 (faults and commands kept)."""
        s = _State()
        s.pos = np.array([initial.north_m, initial.east_m, -initial.alt_m])
        s.psi = initial.psi_rad
        if initial.x:
            s.x = np.array(initial.x, dtype=float)
            if s.x.shape != (NX,):
                raise ValueError(f"initial x: expected {NX} states, got {s.x.shape}")
        s.on_ground = initial.alt_m <= 0.0
        if s.on_ground:
            s.x[:] = 0.0
            s.pos[2] = 0.0
        self.s = s
        self._update_xdot()

    def set_command(self, u, armed: bool) -> bool:
        """Command the four inputs. Clamped to [-1, 1]; a non-finite command is rejected."""
        vals: list[float] = []
        if isinstance(u, np.ndarray) and u.shape == (NU,) and u.dtype == np.float64:
            vals = u.tolist()
        elif not isinstance(u, np.ndarray) or u.shape == (NU,):
            with contextlib.suppress(TypeError, ValueError):
                vals = [float(v) for v in u]
        if len(vals) != NU or not all(math.isfinite(v) for v in vals):
            self.rejected_commands += 1
            return False
        self.u_cmd = np.array([-1.0 if v < -1.0 else 1.0 if v > 1.0 else v for v in vals])
        self.armed = bool(armed)
        return True

    # -- integration ---------------------------------------------------------------------
    def advance(self, dt_us: int) -> None:
        """Integrate the truth forward by dt_us microseconds (in physics steps)."""
        if dt_us < 0:
            raise ValueError(f"advance: dt_us={dt_us} < 0")
        t_end = self.s.t_us + int(dt_us)
        step = self.config.step_us
        while self.s.t_us < t_end:
            t = self.s.t_us
            if self.s.crashed:
                self.s.t_us = t_end
                break
            # a stretch ends at t_end, at the next fault boundary (on the physics grid), or
            # after the ground handling takes over
            stop = t_end
            nb = self.faults.next_boundary_us(t)
            if nb is not None:
                nb = -(-nb // step) * step  # round up to the physics grid
                stop = min(stop, max(nb, t + step))
            n_full, rem = divmod(stop - t, step)
            if n_full > MAX_STRETCH:
                n_full, rem = MAX_STRETCH, 0
            if self.s.on_ground:
                self._ground_steps(n_full + (1 if rem else 0), step, stop)
                continue
            if n_full:
                self._fly(n_full, step)
            if rem and not self.s.on_ground and not self.s.crashed and self.s.t_us < stop:
                self._fly(1, stop - self.s.t_us)
        self._update_xdot()

    def _matrices(self, p: R50Params) -> tuple[np.ndarray, np.ndarray]:
        last = self._last_mats
        if last is not None and last[0] is p:  # the same object (FaultSchedule.true_params
            return last[1]  # hands back one per model): no hash of its 40 fields
        hit = self._mats.get(p)
        if hit is None:
            A, B = model.system_matrices(p)
            Bext = np.zeros((NX, _NE))
            Bext[:, :NU] = B
            Bext[S.w, NU] = p.g  # rotor off: the lift is gone, the vehicle falls
            Bext[:, NU + 1:] = -A[:, VEL]  # aerodynamics see the air-relative velocity
            hit = (A, Bext)
            self._mats[p] = hit
            if len(self._mats) > 8:
                self._mats.popitem(last=False)
        self._last_mats = (p, hit)
        return hit

    def _stretch(self, p: R50Params, h_us: int, n: int) -> _Stretch:
        last = self._last_stretch
        if last is not None and last[0] is p and last[1] == h_us and last[2] == n:
            return last[3]  # (as _matrices)
        key = (p, h_us, n)
        st = self._stretches.get(key)
        if st is None:
            A, Bext = self._matrices(p)
            st = _Stretch(A, Bext, h_us * 1e-6, n)
            self._stretches[key] = st
            if len(self._stretches) > 16:
                self._stretches.popitem(last=False)
        else:
            self._stretches.move_to_end(key)
        self._last_stretch = (p, h_us, n, st)
        return st

    def _inputs(self, n: int, h_s: float) -> np.ndarray:
        """(n, 4) applied inputs over the next n steps: slew limit, then actuator faults."""
        s = self.s
        target = self.u_cmd if self.armed else np.zeros(NU)
        rate = self.config.act_rate_per_s
        if rate > 0.0:
            k = np.arange(1, n + 1)[:, None] * (rate * h_s)
            u = s.u_applied + np.clip(target - s.u_applied, -k, k)
        else:
            u = np.broadcast_to(target, (n, NU)).copy()
        if self.faults.actuator:
            for j in range(n):  # faults are constant over a stretch (it ends at onsets)
                u[j] = self.faults.actuators(u[j], s.u_applied if j == 0 else u[j - 1], s.t_us)
        return u

    def _fly(self, n: int, h_us: int) -> None:
        s = self.s
        h = h_us * 1e-6
        p = self.faults.true_params(self.nominal, s.t_us)
        st = self._stretch(p, h_us, n)
        x0 = s.x
        phi0, th0 = x0[S.phi], x0[S.theta]
        wcfg = self.wind.config
        held = (self.config.held_fast and self.config.act_rate_per_s <= 0.0
                and not self.faults.actuator and wcfg.turb_mps <= 0.0)
        nodes = st.nodes  # the stretch's buffers, reused every call
        if held:
            u = self.u_cmd if self.armed else np.zeros(NU)
            zh = st.z_held
            zh[:NX] = x0
            zh[NX:NX + NU] = u
            zh[NX + NU] = 0.0 if self.armed else 1.0
            if wcfg.enabled:  # steady: the same body-axes wind on every step
                zh[NX + NU + 1:] = self.wind.steady_ned @ body_to_ned(phi0, th0, s.psi) \
                    * M_TO_FT
            else:
                zh[NX + NU + 1:] = 0.0
            np.matmul(st.M_held, zh, out=st.flat)
        else:
            u = self._inputs(n, h)
            z, ext = st.z, st.ext
            z[:NX] = x0
            ext[:, :NU] = u
            ext[:, NU] = 0.0 if self.armed else 1.0
            if wcfg.enabled:
                vair = float(np.linalg.norm(x0[VEL])) * FT_TO_M
                wind_ned = self.wind.sample(n, h, vair)
                # (n, 3): R^T w per row
                ext[:, NU + 1:] = wind_ned @ body_to_ned(phi0, th0, s.psi) * M_TO_FT
            else:
                ext[:, NU + 1:] = 0.0
            np.matmul(st.M, z, out=st.flat)  # the 2n half-step nodes after t0
        nodes[0] = x0
        # nodes: (2n + 1, 13): t0, t0 + h/2, ..., t0 + n h
        att = nodes[:, S.phi:S.theta + 1]
        catt, satt = np.cos(att), np.sin(att)
        cphi, cth, sphi, sth = catt[:, 0], catt[:, 1], satt[:, 0], satt[:, 1]
        g = (nodes[:, S.q] * sphi + nodes[:, S.r] * cphi) / cth
        gk, gm, gk1 = g[0:-1:2], g[1::2], g[2::2]
        psi_full = st.psi_full
        psi_full[0] = 0.0
        # (np.add.accumulate: what np.cumsum calls, without its dispatch layers)
        np.add.accumulate(h / 6.0 * (gk + 4 * gm + gk1), out=psi_full[1:])
        psi_full += s.psi
        psi_mid = psi_full[:-1] + h / 24.0 * (5 * gk + 8 * gm - gk1)
        psi = st.psi
        psi[0::2], psi[1::2] = psi_full, psi_mid
        vel = st.vel
        _ned_velocity(cphi, sphi, cth, sth, np.cos(psi), np.sin(psi), nodes[:, S.u],
                      nodes[:, S.v], nodes[:, S.w], vel)
        vel *= FT_TO_M
        incr = h / 6.0 * (vel[0:-1:2] + 4 * vel[1::2] + vel[2::2])
        pos = st.pos
        pos[0] = 0.0
        np.add.accumulate(incr, axis=0, out=pos[1:])  # (np.cumsum's, as above)
        pos += s.pos  # (n + 1, 3)
        vd = vel[:, 2]

        full = nodes[2::2]
        bad = self._first_divergence(full)
        touch = np.nonzero(pos[1:, 2] >= 0.0)[0]
        k_end = n
        event: tuple[str, Any] | None = None
        if touch.size and (bad is None or touch[0] <= bad[0]):
            k_end, event = int(touch[0]) + 1, ("touch", float(vd[2 * (int(touch[0]) + 1)]))
        elif bad is not None:
            k_end, event = bad[0] + 1, ("diverge", bad[1])
        s.x = full[k_end - 1].copy()
        s.pos = pos[k_end].copy()
        s.psi = float(psi_full[k_end])
        s.u_applied = u.copy() if held else u[k_end - 1].copy()
        s.t_us += k_end * h_us
        if event is None:
            return
        kind, info = event
        if kind == "diverge":
            self._crash(info)
        elif info > self.config.crash_vz_mps:
            self._crash(f"touched down at {info:.2f} m/s (limit {self.config.crash_vz_mps:g})")
        else:
            tilt = max(abs(s.x[S.phi]), abs(s.x[S.theta]))
            if tilt > math.radians(30.0):
                self._crash(f"touched down tilted {math.degrees(tilt):.0f} deg")
            else:
                self._land()

    def _first_divergence(self, full: np.ndarray) -> tuple[int, str] | None:
        lim = self.config.crash_angle_rad
        a = np.abs(full)  # the usual case first: all finite (NaN fails every comparison)
        if a.max() < math.inf and a[:, ATT].max() <= lim and a[:, VEL].max() <= MAX_SPEED_FPS:
            return None
        finite = np.isfinite(full).all(axis=1)
        tilt = np.maximum(np.abs(full[:, S.phi]), np.abs(full[:, S.theta]))
        speed = np.abs(full[:, VEL]).max(axis=1)
        bad = ~finite | (tilt > lim) | (speed > MAX_SPEED_FPS)
        idx = np.nonzero(bad)[0]
        if not idx.size:
            return None
        k = int(idx[0])
        if not finite[k]:
            return k, "state not finite"
        if tilt[k] > lim:
            return k, f"attitude {math.degrees(tilt[k]):.0f} deg beyond {math.degrees(lim):.0f}"
        return k, f"speed {speed[k] * FT_TO_M:.0f} m/s beyond the model's range"

    def _ground_steps(self, n: int, step_us: int, stop_us: int) -> None:
        """Resting on the ground: held still; climbs away when the collective lifts it."""
        s = self.s
        p = self.faults.true_params(self.nominal, s.t_us)
        while n > 0 and s.t_us < stop_us:
            h_us = min(step_us, stop_us - s.t_us)
            h = h_us * 1e-6
            u = self._inputs(1, h)[0]
            s.u_applied = u
            lift_off = self.armed and p.Zcol * u[U.d_col] < 0.0  # Zcol < 0: up is negative w
            if not lift_off:
                s.t_us += h_us
                n -= 1
                continue
            s.on_ground = False  # the caller flies on from here
            return

    def _land(self) -> None:
        s = self.s
        s.on_ground = True
        s.x[:] = 0.0
        s.pos[2] = 0.0

    def _crash(self, reason: str) -> None:
        s = self.s
        s.crashed = True
        s.crash_reason = reason
        s.x[:] = np.where(np.isfinite(s.x), s.x, 0.0)
        s.x[VEL] = 0.0
        s.x[RATES] = 0.0
        s.pos = np.where(np.isfinite(s.pos), s.pos, 0.0)
        s.pos[2] = min(s.pos[2], 0.0)

    def _update_xdot(self) -> None:
        s = self.s
        if s.on_ground or s.crashed:
            s.xdot = np.zeros(NX)
            return
        A, Bext = self._matrices(self.faults.true_params(self.nominal, s.t_us))
        ext = np.zeros(_NE)
        ext[:NU] = s.u_applied
        ext[NU] = 0.0 if self.armed else 1.0
        s.xdot = A @ s.x + Bext @ ext

    # -- reading -------------------------------------------------------------------------
    def truth(self) -> Truth:
        s = self.s
        return Truth(
            t_us=s.t_us, x=s.x.copy(), pos_ned_m=s.pos.copy(), psi_rad=s.psi,
            u_applied=s.u_applied.copy(),
            params=self.faults.true_params(self.nominal, s.t_us),
            wind_ned_mps=self.wind.steady_ned + self.wind.gust_ned, xdot=s.xdot.copy(),
            on_ground=s.on_ground, armed=self.armed, crashed=s.crashed,
            crash_reason=s.crash_reason,
        )

    def geodetic(self, pos_ned_m: np.ndarray) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m AMSL) of a NED position (flat earth around home)."""
        return ned_to_geodetic(pos_ned_m, self.config.home_lat_deg, self.config.home_lon_deg,
                               self.config.home_alt_m)


# -- sensors -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class NavSolution:
    """The noisy navigation solution, SI: what leaves the plant as HIL_STATE_QUATERNION."""

    t_us: int
    vel_body_mps: np.ndarray  # (3,) u v w
    rates_radps: np.ndarray  # (3,) p q r
    euler_rad: np.ndarray  # (3,) phi theta psi
    pos_ned_m: np.ndarray  # (3,)
    accel_body_mps2: np.ndarray  # (3,) specific force, body axes

    @property
    def vel_ned_mps(self) -> np.ndarray:
        return body_to_ned(*self.euler_rad) @ self.vel_body_mps


class NavSensor:
    """Per-channel Gaussian noise (SENSOR_CHANNELS order, SI std devs) plus sensor faults.

    One noise draw per sample time: the state read again at the same time (a lockstep retry's
    answer, the plant's idle re-send) is the same reading, so how often the peer asks, which
    the wall clock decides, never shifts the random stream: the same seed flies the same
    trajectory."""

    def __init__(self, noise_std, faults: FaultSchedule, rng: np.random.Generator) -> None:
        self.noise_std = np.asarray(noise_std, dtype=float)
        if self.noise_std.shape != (len(SENSOR_CHANNELS),):
            raise ValueError(f"noise_std: expected {len(SENSOR_CHANNELS)} channels, "
                             f"got {self.noise_std.shape}")
        self.faults = faults
        self.rng = rng
        self._draw: tuple[int, np.ndarray] | None = None  # (t_us, its standard normals)

    def measure(self, truth: Truth) -> NavSolution:
        x = truth.x
        y = np.empty(12)  # [u v w (m/s) | p q r | phi theta psi | N E D]
        np.multiply(x[VEL], FT_TO_M, out=y[0:3])
        y[3:6] = x[RATES]
        y[6:8] = x[S.phi:S.theta + 1]
        y[8] = truth.psi_rad
        y[9:12] = truth.pos_ned_m
        if self._draw is None or self._draw[0] != truth.t_us:
            self._draw = (truth.t_us, self.rng.standard_normal(y.shape))
        y += self.noise_std * self._draw[1]
        y = self.faults.sensors(y, truth.t_us)
        phi, th = float(x[S.phi]), float(x[S.theta])
        ct = math.cos(th)
        g_body = _G_FPS2 * np.array([-math.sin(th), math.sin(phi) * ct, math.cos(phi) * ct])
        accel = (truth.xdot[VEL] - g_body) * FT_TO_M
        if truth.on_ground:
            accel = -g_body * FT_TO_M
        return NavSolution(truth.t_us, y[0:3], y[3:6], y[6:9], y[9:12], accel)
