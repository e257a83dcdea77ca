"""The kinematics the sensor check (:mod:`autopilot.nav_check`) reasons with: what the readings
integrate to, the fits that tell a faulty reading's kind and onset, and the filter that
corrects a velocity or rate reading found faulty.

Pure functions of the readings: ``t`` (K,) in seconds and ``raw`` (K, 12) in the order of
:data:`autopilot.nav_check.SENSORS`, [u v w | p q r | phi theta psi | N E D], SI. Two pairs:
the velocities integrate (through R(euler)) into the position, the rates (through the Euler
kinematics) into the attitude; :data:`INTEGRAND` and :data:`INTEGRATED` index them.

- :func:`euler_rates`, :func:`rate_map`: one sample's integrated rates and their map;
  :func:`kinematics` the same for K samples at once;
- :func:`drift_stats`: the drift test's statistics (what a drift of each reading explains of
  the fixes' disagreement with their dead reckoning);
- :func:`drift_fit`: the naming's fit of a drift's or bias's shape and onset;
- :func:`attitude_hypotheses`: a roll or pitch rate's bias told from its angle's drift by the
  height fixes;
- :class:`BiasFilter`: a corrected reading's bias, estimated from its pair's fixes.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lapack

from autopilot.lib.frames import body_to_ned, wrap_pi

# The integrated readings (velocity, rates) and the integrating ones (position, attitude) of the
# two pairs, as indices into SENSORS, by filter channel
INTEGRAND = (0, 1, 2, 3, 4, 5)
INTEGRATED = (9, 10, 11, 6, 7, 8)
# The plant's default noise, SI (sitl.sim_params.DEFAULT_NOISE), per channel: the fixes' and
# the integrands' (the velocity readings' rotated into N E D, the rates' into the Euler rates:
# integrated, the dead reckoning's random walk)
MEAS_SIGMA = np.array([0.05, 0.05, 0.1, 0.002, 0.002, 0.005])  # of N E D (m), phi theta psi
RATE_SIGMA = np.array([0.05, 0.05, 0.05, 0.005, 0.005, 0.005])  # of v_ned (m/s), euler rates
DRIFT_BLOCK = 5  # the fit's samples averaged in blocks of this many (0.1 s at 50 Hz)
TWO_PI = 2.0 * math.pi


def euler_rates(phi: float, theta: float, pqr) -> np.ndarray:
    """d/dt [phi theta psi] from body rates, as the plant's model has them: Mettler's model
    linearises phi' = p and theta' = q about hover (they are states of the 13-state model);
    the heading follows psi' = (q sin phi + r cos phi) / cos theta (Castillo eq. 43-44). A real
    airframe's check would use the full Euler kinematics for all three."""
    p, q, r = pqr
    ct = max(math.cos(theta), 1e-3)
    return np.array([p, q, (q * math.sin(phi) + r * math.cos(phi)) / ct])


def rate_map(group: int, euler: np.ndarray) -> np.ndarray:
    """d(integrated channels)/d(readings) of a pair: R(euler) for the velocities, the Euler
    kinematics of euler_rates for the rates (linear in pqr)."""
    if group == 0:
        return body_to_ned(*euler)
    ct = max(math.cos(euler[1]), 1e-3)
    return np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0],
                     [0.0, math.sin(euler[0]) / ct, math.cos(euler[0]) / ct]])


class BiasFilter:
    """The pair's three integrated channels and one reading's bias: x = [s0 s1 s2 b], and for
    a drifting reading its rate, x = [s0 s1 s2 b b'] (a ramp followed without lag: a random
    walk lagged a 0.3 m/s/s drift on w by enough that the joint filter read the remainder as a
    changed Zcol and Ncol, again and again over the flight).

    predict  s += dt M (v - b e_k),  b += dt b' (drift),  b (or b') random walk;
    update   with the pair's three fixes."""

    def __init__(self, group: int, k: int, s0: np.ndarray, b0: float, p_b0: float,
                 q: np.ndarray, r: np.ndarray, q_b: float, q_rate: float | None = None,
                 p_rate0: float = 0.0) -> None:
        self.group, self.k = group, k
        self.n = 5 if q_rate is not None else 4
        self.x = np.concatenate([s0, [b0], [0.0] * (self.n - 4)])
        self.P = np.diag(np.concatenate([r, [p_b0], [p_rate0] * (self.n - 4)]))
        self.q, self.r, self.q_b, self.q_rate = q, r, q_b, q_rate

    def step(self, dt: float, rate: np.ndarray, M: np.ndarray, z: np.ndarray) -> None:
        """rate: the pair's integrated rate from the raw readings (trapezoid)."""
        n = self.n
        F = np.eye(n)
        F[:3, 3] = -dt * M[:, self.k]
        x = self.x.copy()
        x[:3] += dt * rate - dt * M[:, self.k] * x[3]
        if n == 5:
            F[:3, 4] = -0.5 * dt * dt * M[:, self.k]
            F[3, 4] = dt
            x[:3] -= 0.5 * dt * dt * M[:, self.k] * x[4]
            x[3] += dt * x[4]
        P = F @ self.P @ F.T
        P[np.diag_indices(3)] += self.q
        P[3, 3] += self.q_b * dt
        if n == 5:
            assert self.q_rate is not None
            P[4, 4] += self.q_rate * dt
        y = z - x[:3]
        if self.group == 1:
            y = np.array([wrap_pi(v) for v in y])
        S = P[:3, :3] + np.diag(self.r)
        K = P[:, :3] @ np.linalg.inv(S)
        self.x = x + K @ y
        self.P = P - K @ S @ K.T


def kinematics(raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For readings raw (K, 12): the pairs' integrated rates (K, 6) (:meth:`NavCheck._rates`
    of each sample) and their maps d(rates)/d(readings) (K, 2, 3, 3) (:func:`rate_map`), in
    whole-array expressions (the same numbers)."""
    phi, th, psi = raw[:, 6], raw[:, 7], raw[:, 8]
    cf, sf, ct, st, cp, sp = (np.cos(phi), np.sin(phi), np.cos(th), np.sin(th), np.cos(psi),
                              np.sin(psi))
    K = raw.shape[0]
    M = np.zeros((K, 2, 3, 3))
    R = M[:, 0]
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = -st, sf * ct, cf * ct
    cti = np.maximum(ct, 1e-3)
    E = M[:, 1]
    E[:, 0, 0] = E[:, 1, 1] = 1.0
    E[:, 2, 1], E[:, 2, 2] = sf / cti, cf / cti
    rates = np.concatenate([np.einsum("kij,kj->ki", R, raw[:, 0:3]),
                            np.einsum("kij,kj->ki", E, raw[:, 3:6])], axis=1)
    return rates, M


def drift_information(reading: int, rate: float, since_s: float, dt: float = 0.02) -> float:
    """What an ideal test knows of a drift of ``rate`` (SI per second) on reading ``reading``
    (an index into SENSORS) ``since_s`` after its onset, with the plant's default noise: the
    noncentrality s' C^-1 s of the drift's signature s on the channel its pair's fixes measure,
    C the covariance of that channel's disagreement with its dead reckoning (:func:`_whitener`'s:
    the fixes' white noise and the rate readings' random walk), one sample per ``dt``.

    The test is ideal in that it is told the onset and the shape and fits one number, the rate:
    a velocity or rate drifting at r makes the channel r t^2 / 2 (a level, unrotated flight: a
    rotation shares it between channels of equal noise), a position or angle drifting makes
    it r t. No test that fits more (the drift test fits a bias, a drift and an offset, the onset
    unknown) explains more of the same signal, so the first ``since_s`` at which this reaches
    a test's bound less its degree of freedom (its statistic's mean then reaches the bound) is
    a floor under that test's detection delay: the sensors' noise, not the test, sets it.
    """
    k = int(round(since_s / dt))
    if k < 1:
        return 0.0
    ch = reading if reading < 6 else INTEGRATED.index(reading)  # (INTEGRAND[c] is c)
    tk = np.arange(1, k + 1) * dt
    s = 0.5 * rate * tk * tk if reading < 6 else rate * tk
    return float(s @ np.linalg.solve(_disagreement_cov(ch, k, dt), s))


def drift_floor_s(reading: int, rate: float, bound: float, dof: int = 1, dt: float = 0.02,
                  limit_s: float = 10.0) -> float:
    """The first time after a drift's onset at which :func:`drift_information` plus ``dof``
    reaches ``bound``, to ``dt`` (inf if not within ``limit_s``): no test at that bound flags
    that drift, on average, sooner (the information grows with the time: bisected)."""
    def reached(k: int) -> bool:
        return drift_information(reading, rate, k * dt, dt) + dof >= bound

    hi = int(round(limit_s / dt))
    if not reached(hi):
        return math.inf
    lo = 0  # (not reached: no sample yet)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if reached(mid) else (mid, hi)
    return hi * dt


def drift_fit(t: np.ndarray, raw: np.ndarray, group: int, onsets: bool = False):
    """The weighted least-squares fit of a drift to the disagreement of a pair's fixes with
    their dead reckoning over the samples (t (K,), raw (K, 12)):

        e(t) = z(t) - z(t_0) - integral of the pair's rates from the readings

    A velocity or rate reading j drifting at r from t0 (its bias r (t - t0)+) makes it
    a - r integral M(tau) e_j (tau - t0)+ (M = R(euler) or the Euler-rate map: a ramp on the
    velocity is a parabola on the position); a position or angle drifting at r makes it
    a + r e_j (t - t0)+. a (per channel) and r are fitted for every onset t0 on a grid of
    DRIFT_BLOCK samples over the samples and their span before them, on the means of blocks of
    DRIFT_BLOCK samples (the same fit, to the noise's averaging, at a fifth of the cost). With
    U(t) and V(t) the integrals of M tau and of M, the velocity's term is
    -r ((U(t) - U(t0)) - t0 (V(t) - V(t0))) after t0: every onset from two running sums.
    A velocity or rate bias r from t0 makes it a - r integral M(tau) e_j after t0.
    Returns (explained, size), each (3 kinds, n_t0, 3 readings): the weighted sum of squares
    (in noise variances) the fit explains, and the fault's size now (the reading's bias at
    t[-1], with its sign: r (t[-1] - t0) for a drift, r for a bias), kind 0 the velocities'
    or rates' drift, kind 1 the positions' or angles' drift, kind 2 the velocities' or rates'
    bias."""
    rates_all, M_all = kinematics(raw)
    g = slice(3 * group, 3 * group + 3)
    z = raw[:, list(INTEGRATED[3 * group:3 * group + 3])]
    rates, M = rates_all[:, g], M_all[:, group]
    dt = np.diff(t)
    h = 0.5 * dt[:, None]
    dr = np.zeros_like(z)
    dr[1:] = np.cumsum(h * (rates[1:] + rates[:-1]), axis=0)
    e = z - z[0] - dr
    if group == 1:
        e = (e + math.pi) % TWO_PI - math.pi
    Mt = M * t[:, None, None]
    U = np.zeros_like(M)
    V = np.zeros_like(M)
    U[1:] = np.cumsum(h[:, :, None] * (Mt[1:] + Mt[:-1]), axis=0)
    V[1:] = np.cumsum(h[:, :, None] * (M[1:] + M[:-1]), axis=0)
    n = DRIFT_BLOCK
    nb = len(t) // n
    k0 = len(t) - nb * n  # the oldest samples that fill no block are left out
    tb = t[k0:].reshape(nb, n).mean(axis=1)
    eb = e[k0:].reshape(nb, n, 3).mean(axis=1)
    Ub = U[k0:].reshape(nb, n, 3, 3).mean(axis=1)
    Vb = V[k0:].reshape(nb, n, 3, 3).mean(axis=1)
    # the onsets: every block's first sample (but the last two), and the span before them
    ts = t[k0::n][:nb - 2]
    span = t[-1] - t[k0]
    step = ts[1] - ts[0] if len(ts) > 1 else span
    before = ts[0] - step * np.arange(int(span / step), 0, -1)
    t0 = np.concatenate([before, ts])
    b0 = np.concatenate([np.zeros(len(before), dtype=int), np.arange(len(ts))])
    U0 = np.concatenate([np.repeat(U[k0:k0 + 1], len(before), axis=0), U[k0::n][:nb - 2]])
    V0 = np.concatenate([np.repeat(V[k0:k0 + 1], len(before), axis=0), V[k0::n][:nb - 2]])
    after = (np.arange(nb)[None, :] >= b0[:, None]).astype(float)  # (n_t0, nb)
    B0 = -((Ub[None] - U0[:, None]) - t0[:, None, None, None] * (Vb[None] - V0[:, None]))
    B0 *= after[:, :, None, None]
    ramp = np.maximum(tb[None, :] - t0[:, None], 0.0) * after
    B1 = ramp[:, :, None, None] * np.eye(3)[None, None]
    B2 = -(Vb[None] - V0[:, None]) * after[:, :, None, None]  # a velocity or rate bias
    w = (n / MEAS_SIGMA[g] ** 2)[None, None, :, None]
    ec = (eb - eb.mean(axis=0))[None, :, :, None]
    out_x, out_b = [], []
    for k, B in enumerate((B0, B1, B2)):
        Bc = B - B.mean(axis=1, keepdims=True)
        wBc = w * Bc
        den = (wBc * Bc).sum(axis=(1, 2))
        num = (wBc * ec).sum(axis=(1, 2))
        r = np.divide(num, den, out=np.zeros_like(num), where=den > 0.0)
        out_x.append(r * num)
        out_b.append(r if k == 2 else r * (t[-1] - t0)[:, None])
    if onsets:
        return np.array(out_x), np.array(out_b), t0
    return np.array(out_x), np.array(out_b)


def _whitener(k: int, dt: float) -> np.ndarray:
    """(6, k, k): per channel [N E D phi theta psi], the inverse Cholesky factor of the
    covariance of the fixes' disagreement with their dead reckoning at samples 1..k of a window
    (e is 0 at sample 0, its origin), under no fault:

        C = sigma_z^2 I + (sigma_r dt)^2 (min(i, j) - 1/4 - delta_ij / 4)

    the fix's white noise (MEAS_SIGMA) and the dead reckoning's random walk, the rate
    readings' white noise (RATE_SIGMA) integrated by the trapezoid. Made once per window length
    and step, the step rounded to WHITEN_DT_S (and made for the rounded step): the windows of a
    flight in lockstep have one step, but in real time the samples' spacing jitters and each
    window's mean step differed, and made again for each (about 3 ms at the 100 samples of a 2 s
    window), the test put busy steps of 4-5 ms into x8 real time's 2.5 ms cycle (18 overruns in
    a double circle). Channels with the same two sigmas (N and E; phi and theta) share their
    factor; its inverse is LAPACK's triangular one (trtri)."""
    q = int(round(dt / WHITEN_DT_S))
    key = (k, q)
    W = _WHITEN.get(key)
    if W is None:
        W = np.empty((6, k, k))
        made: dict[tuple[float, float], int] = {}
        for c in range(6):
            pair = (float(MEAS_SIGMA[c]), float(RATE_SIGMA[c]))
            if pair in made:
                W[c] = W[made[pair]]
                continue
            L = np.linalg.cholesky(_disagreement_cov(c, k, q * WHITEN_DT_S))
            W[c], info = _trtri(L, lower=1)  # (L's upper triangle is zero: so is W's)
            if info != 0:
                raise np.linalg.LinAlgError(f"_whitener: trtri info {info}")
            made[pair] = c
        if len(_WHITEN) >= _WHITEN_MAX:
            _WHITEN.clear()
        _WHITEN[key] = W
    return W


def _disagreement_cov(c: int, k: int, dt: float) -> np.ndarray:
    """(k, k): :func:`_whitener`'s C of channel c, samples 1..k, ``dt`` apart."""
    i = np.arange(1, k + 1, dtype=float)
    rw = np.minimum.outer(i, i) - 0.25 - 0.25 * np.eye(k)
    return MEAS_SIGMA[c] ** 2 * np.eye(k) + (RATE_SIGMA[c] * dt) ** 2 * rw


_WHITEN: dict[tuple[int, int], np.ndarray] = {}
WHITEN_DT_S = 1e-4  # the whitener's step resolution (s): 0.5 % of the 20 ms cycle
# ... and how many it keeps (in real time the windows' lengths and steps vary by a sample
# and a tenth of a millisecond or two: a handful of keys; 0.5 MB each at 100 samples)
_WHITEN_MAX = 16
_READINGS = np.arange(3)
_trtri = lapack.dtrtri


def drift_stats(t: np.ndarray, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The drift test's statistics over the samples (t (K,), raw (K, 12)): what a fault of
    each reading explains of the fixes' disagreement with their dead reckoning (e(t) of
    :func:`drift_fit`, both pairs), as the generalised least-squares fit's explained sum of
    squares: under no fault chi-square with 2 (x0) and 1 (x1) degrees of freedom.

    Per velocity or rate reading j (x0 (2 pairs, 3)): an error affine in time, bias + drift
    tau, integrated: e = a - integral M(tau) e_j (alpha + beta tau) (two parameters, the
    onset's kink left out: the test's, not the naming's, fit). Per position or angle (x1
    (2, 3)): a drift, e_j = a + beta tau (one). e's noise is the fix's (white) and the dead
    reckoning's (a random walk: the rate readings' noise integrated), whitened per channel
    (:func:`_whitener`); weighted as if white by the fixes' noise alone, a still vehicle's
    roll and pitch readings explained 3.5 times what chi-square allows on average, and a
    nominal flight's noise reached the bound now and then (a false pitch drift at 2.9 m/s in
    the detection campaign). The samples are taken as evenly spaced (their mean step)."""
    rates, M = kinematics(raw)  # (K, 6), (K, 2, 3, 3)
    z = raw[:, list(INTEGRATED)]  # [N E D phi theta psi]
    tau = t - t[-1]
    h = (0.5 * np.diff(t))[:, None]
    e = np.empty_like(z)
    e[0] = 0.0
    np.cumsum(h * (rates[1:] + rates[:-1]), axis=0, out=e[1:])
    e = z - z[0] - e
    e[:, 3:] = (e[:, 3:] + math.pi) % TWO_PI - math.pi
    h4 = h[:, :, None, None]
    V = np.zeros_like(M)
    U = np.zeros_like(M)
    np.cumsum(h4 * (M[1:] + M[:-1]), axis=0, out=V[1:])
    Mt = M * tau[:, None, None, None]
    np.cumsum(h4 * (Mt[1:] + Mt[:-1]), axis=0, out=U[1:])
    n = len(t) - 1
    W = _whitener(n, float(t[-1] - t[0]) / n)  # (6, n, n)
    # whitened per channel (samples 1..K-1), channel-major (6, n, 9): the disagreement e, the
    # offset's column, tau, and the readings' regressors V and U (3 readings each); every
    # product of two of them in one batched product, the offset partialled out of each
    # (x.y - (o.x)(o.y) / (o.o): the fit with a free offset per channel)
    cols = np.empty((6, n, 9))
    cols[:, :, 0] = e[1:].T
    cols[:, :, 1] = 1.0
    cols[:, :, 2] = tau[1:]
    cols[:, :, 3:6] = V[1:].reshape(n, 6, 3).transpose(1, 0, 2)
    cols[:, :, 6:9] = U[1:].reshape(n, 6, 3).transpose(1, 0, 2)
    Xw = W @ cols
    G = Xw.transpose(0, 2, 1) @ Xw  # (6, 9, 9)
    g1 = G[:, :, 1]
    G -= g1[:, :, None] * g1[:, None, :] / G[:, 1, 1][:, None, None]
    # x0: the pair's three channels share alpha and beta (each its own offset)
    Gp = G.reshape(2, 3, 9, 9).sum(axis=1)
    j = _READINGS
    gvv, guu, guv = Gp[:, 3 + j, 3 + j], Gp[:, 6 + j, 6 + j], Gp[:, 3 + j, 6 + j]
    bv, bu = Gp[:, 0, 3 + j], Gp[:, 0, 6 + j]
    det = gvv * guu - guv * guv
    with np.errstate(invalid="ignore", divide="ignore"):
        x0 = np.where(det > 0.0, (guu * bv * bv - 2.0 * guv * bv * bu + gvv * bu * bu) / det,
                      0.0)
    x1 = (G[:, 0, 2] ** 2 / G[:, 2, 2]).reshape(2, 3)
    return x0, x1


def attitude_hypotheses(t: np.ndarray, raw: np.ndarray, s0: np.ndarray, axis: int
                         ) -> tuple[float, float, float]:
    """Is the rate or the angle of an attitude axis (0 roll, 1 pitch) the faulty reading,
    from the samples since a consistent start (t (K,), raw (K, 12) from t[0], s0 the check's
    estimate [N E D phi theta psi] then)? Under "the angle drifts" the angle is dead-reckoned
    from s0 by its rate reading; under "the rate is biased" it is the angle reading. Each
    rotates the velocity readings into a vertical speed, integrated from s0's height and
    compared with the height fixes (an offset fitted). Returns (the rate-bias hypothesis's
    weighted sum of squared residuals, the angle-drift one's, in noise variances; the rate's
    bias the rate-bias hypothesis implies, the least-squares slope of the dead-reckoned angle
    less the reading's: a bias b on the rate dead-reckons the angle away at +b)."""
    h = 0.5 * np.diff(t)
    ang_read = raw[:, 6 + axis]
    rate = raw[:, 3 + axis]
    ang_dr = np.empty_like(ang_read)
    ang_dr[0] = s0[3 + axis]
    np.cumsum(h * (rate[1:] + rate[:-1]), out=ang_dr[1:])
    ang_dr[1:] += s0[3 + axis]
    out = []
    for ang in (ang_read, ang_dr):
        hyp = raw.copy()
        hyp[:, 6 + axis] = ang
        vd = kinematics(hyp)[0][:, 2]  # the velocity readings' down component, so rotated
        d = np.empty_like(vd)
        d[0] = s0[2]
        np.cumsum(h * (vd[1:] + vd[:-1]), out=d[1:])
        d[1:] += s0[2]
        e = raw[:, 11] - d
        e -= e.mean()
        out.append(float(e @ e) / float(MEAS_SIGMA[2]) ** 2)
    tc = t - t.mean()
    den = float(tc @ tc)
    slope = float(tc @ (ang_dr - ang_read)) / den if den > 0.0 else 0.0
    return out[0], out[1], slope
