"""Sensor-fault detection: are the navigation channels kinematically consistent?

A pure core (time comes with the measurement). The joint filter cannot tell a biased velocity
sensor from a changed drag derivative: both make the measured u disagree with the model, and
the filter absorbs a 1.5 m/s bias on u into Xu (a false "FAULT Xu"). Kinematics can tell them
apart, because they do not depend on the model at all: whatever the aerodynamics, the position
is the integral of the velocity and the attitude the integral of the body rates. A fault of the
helicopter leaves the sensors consistent with each other; a fault of one sensor does not.

So six scalar Kalman filters, one per channel of s = [N, E, D, phi, theta, psi]:

    predict   s += dt * (rate(k-1) + rate(k)) / 2     rate = R(euler) v_body   (N, E, D)
                                                       rate = euler_rates(pqr)  (angles)
              P += (sigma_rate dt)^2 + q_walk dt
    update    y = z - s (angles wrapped),  S = P + sigma_z^2,  NIS_i = y^2 / S

with the inputs and the measurements both taken from the navigation solution. Consistent
sensors make the total NIS chi-square with 6 degrees of freedom; its mean over a window is
tested against the chi-square bound (autopilot.fault_monitor.NisMonitor) and a floor (a
mis-set noise figure must not read as a fault). A bias or drift on a velocity or rate channel,
or a freeze or bias on a position or attitude channel while the vehicle moves, shows as a
steady innovation on the channel it integrates into: the report names that channel's pair.

The noise figures are the plant's defaults (sitl.sim_params.DEFAULT_NOISE), inflated by
``margin`` for what the trapezoid misses within a step.

The same filters are the navigation solution guidance steers by (:meth:`NavCheck.predict`):
the position (and attitude) integrated from the velocities (rates) and corrected by the fixes
with a gain of a few percent, so the position noise (0.05 m) does not reach the velocity
setpoint, with no lag (the velocity carries the motion, the fix only its drift).

Which sensor, and flying through it. When the test flags, the faulty reading of the twelve
(``SENSORS``: u v w p q r phi theta psi N E D) is identified from the last ``HISTORY_S``:

1. a reading that has not moved for ``STUCK_N`` samples (by less than ``STUCK_FRAC`` of its
   noise) after moving like a noisy sensor (a mean step of ``LIVELY_FRAC`` of its noise) is
   frozen: a noisy sensor never repeats itself. This flags on its own, in 0.2 s, whether or
   not the vehicle moves (a frozen reading of a still vehicle is wrong too, only harmless);
2. else, within the pair the flagged channel accuses (velocity and position, or rates and
   attitude), the reading that jumped first: a velocity or rate reading by the step between
   the means of ``JUMP_N`` readings after and before, a position or angle reading by its
   filter's normalised innovation, each against ``JUMP_SIGMA``; a velocity or rate that jumps
   is biased (the step is the first bias estimate), a position or angle whose innovation leaps
   from below half the bound is biased, one that creeps up to it drifts. For the rates and
   the attitude only the flagged angle's own axis is searched (a manoeuvre steps the other
   axes' rates), and an angle whose innovation leaps past ``LEAP_SIGMA`` in one sample is the
   one, whatever rate stepped before it. A reading that stands still within
   ``RENAME_FROZEN_S`` of that naming (the test flagged before it had for ``STUCK_N``
   samples) is the one after all, frozen;
3. else the position or angle reading of the flagged channel drifts.

A drift test (``DRIFT_BOUND``) runs beside the NIS test while nothing is faulty: every
``DRIFT_EVERY_N`` samples (every sample while its statistic is above ``DRIFT_CLOSE`` of the
bound) it fits a bias-plus-drift of each velocity and rate reading, and a
drift of each position and angle, to the fixes' disagreement with their dead reckoning over
the last ``DRIFT_WINDOW_S``, and flags what the fit explains past its bound: a 0.3 m/s/s
drift on u in 0.8-1.0 s (the NIS test, whose filters follow a slow departure, took 2.2 s), a
0.01 rad/s/s drift on p in 1.2 s (4.4 s). What it flags is named from the fit of the onset
over the last ``SHAPE_S``: a drifting velocity makes the position a parabola, a drifting
position a line, a biased velocity a line from the onset; the reading's own step at the
fitted onset says biased (a rate's bias and an angle's drift are the same line to
kinematics). A position or angle named drifting is looked at again for ``RESHAPE_S``: a
velocity or rate drift the fit tells apart only later is renamed. A roll or pitch rate named
biased, or its angle named drifting, is looked at again too (``ATTITUDE_MARGIN``): the two are
the same line to the attitude's kinematics, but the angle the velocity readings are rotated
by decides the vertical speed they integrate to, which the height fixes measure. The fits
(the test's, the naming's, the attitude's) are :mod:`autopilot.nav_kinematics`.

A velocity or rate reading found faulty is corrected: a 4-state Kalman filter of the pair's
three integrated channels and that reading's bias (a random walk, fast for a frozen reading)
estimates the bias from the position or attitude fixes, and the reading minus the bias is used
from then on (by the integrators, the joint filter, guidance). A position or angle reading
found faulty is dropped: its channel is integrated from the (good) velocities or rates alone,
restarted from its estimate of ``REWIND_S`` before the flag (a drift the drift test named:
before its fitted onset, ``ONSET_MARGIN_S``). The identification is reported
in :class:`NavHealth` (``sensor``, ``mode``): the correction is what the vehicle flies on
(:meth:`NavCheck.correct`), until the fault goes.

Re-arming. While a reading is found faulty, the same check runs on the raw readings (a shadow
started at the identification). A sensor fault that goes (a bias or freeze cleared) leaves the
raw readings consistent again: once the shadow's window is below ``REARM_RATIO`` of its bound,
the reading not stuck, for ``REARM_S`` (or at once while this check's own window, fed the now
wrong correction, is above its bound), the reading is trusted again (``NavHealth.cleared``) and
the shadow's filters carry on as the check's. A later fault on any reading is then flagged and
named as the first was. A fault still there keeps the shadow above it (a 0.5 m/s bias on u: a
mean NIS near 20 against 9), a frozen reading is stuck, and a dropped position or angle must
also be back on its dead-reckoned estimate (``REARM_K``): a constant bias on it is consistent
with the velocities or rates, only its onset was not.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from autopilot.fault_monitor import NisMonitor
from autopilot.lib.fastnum import all_finite
from autopilot.lib.frames import body_to_ned, wrap_pi
from autopilot.nav_kinematics import (
    INTEGRAND,
    INTEGRATED,
    MEAS_SIGMA,
    RATE_SIGMA,
    TWO_PI,
    BiasFilter,
    attitude_hypotheses,
    drift_fit,
    drift_stats,
    rate_map,
)

CHANNELS = ("N", "E", "D", "PHI", "THE", "PSI")
# The readings, in the order [u v w | p q r | phi theta psi | N E D] (the plant's sensor channels)
SENSORS = ("U", "V", "W", "P", "Q", "R", "PHI", "THE", "PSI", "N", "E", "D")
SENSOR_SIGMA = np.array([0.05] * 3 + [0.005] * 3 + [0.002, 0.002, 0.005] + [0.05, 0.05, 0.1])
# The readings a fault is corrected on (their bias estimated); the others are dropped
SENSOR_FIXED = tuple(SENSORS[i] for i in INTEGRAND)
HISTORY_S = 2.0  # the readings searched for the identification's jumps
# ... and kept, for the shape of a drift's growth (_drift_shape): the parabola a drifting
# velocity makes of the position departs from a drifting position's line by its curvature
# times the window squared, so the evidence grows as the window's fifth power
SHAPE_S = 4.0
# a position or angle named drifting is looked at again every RESHAPE_EVERY_S for RESHAPE_S
# after the naming: a velocity or rate drift that the fit tells apart only later is renamed
RESHAPE_S = 4.0
RESHAPE_EVERY_S = 0.2
STUCK_N = 10  # samples a reading must not move to be frozen
# a reading named biased or drifting is renamed frozen if one stands still this soon after
RENAME_FROZEN_S = 0.5
STUCK_FRAC = 0.1  # "not moved": by less than this fraction of its noise
# ... and it moved before: its mean step (about 1.13 sigma for noise alone) was at least this
# fraction of its noise (a reading without noise, as in a noise-free simulation, is never frozen)
LIVELY_FRAC = 0.5
LIVELY_GAIN = 0.05  # the mean step's averaging gain per sample (about 1 s)
JUMP_SIGMA = 6.0  # a step (or innovation) this many sigma is a jump
LEAP_SIGMA = 2.0 * JUMP_SIGMA  # a position or angle innovation's leap: from below half the bound
JUMP_N = 5  # a velocity or rate step: the mean of the next JUMP_N readings less the last JUMP_N
# a velocity or rate drift is named over a position or angle drift only when its fit of the
# history (_drift_shape) is better by this much (weighted residual, in noise variances)
DRIFT_MARGIN = 25.0
# a velocity or rate that stepped this close to a position or angle drift's fitted onset is
# the one, biased
STEP_AT_ONSET_S = 0.3
STEP_MATCH = 0.5  # ... and would drift it at its fitted rate, within this fraction
# The drift test: while no reading is faulty, every DRIFT_EVERY_N samples the velocities' and
# rates' drift is fitted to the last DRIFT_WINDOW_S (nav_kinematics.drift_stats); the check
# flags when the fit explains more than DRIFT_BOUND (its generalised least-squares explained
# sum of squares: chi-square with 1 or 2 degrees of freedom under no fault, the largest of the
# twelve readings' in nominal flight 18-20). A drifting velocity makes the position a
# parabola the windowed NIS test sees late (a 0.3 m/s/s drift on u in 2.2 s, a 0.01 rad/s/s
# drift on p in 4.4 s: the filters follow a slow departure), and the joint filter reads it
# as a changed derivative first
DRIFT_EVERY_N = 10
DRIFT_WINDOW_S = 2.0
DRIFT_BOUND = 40.0
# ... and is on its way to flagging above this fraction of it (NavHealth.drift_pending: the
# fault monitor raises nothing meanwhile, as while the NIS test's window climbs)
DRIFT_PENDING = 0.8
# The drift test runs every sample, not every DRIFT_EVERY_N, while its last statistic is above
# this fraction of the bound: a drift's statistic grows with about the fourth or fifth power of
# its age, so from here to the bound takes the last quarter of it, and a drift is flagged when
# its statistic crosses the bound rather than up to DRIFT_EVERY_N samples later. Sensor bench,
# seeds 1 and 3, onset 20 s: u's 0.3 m/s/s drift 1.04 and 0.84 s -> 1.02 and 0.80; v's 1.04
# and 1.04 -> 0.96 and 0.90; q's 0.01 rad/s/s 1.24 and 1.24 -> 1.06 and 1.20; roll's 0.02 rad/s
# 0.64 and 0.44 -> 0.48 and 0.38. Nominal flight's statistics are seldom above it: the double
# circle makes 525 calls (0.3 ms each) instead of 477, calm or in 3 m/s of wind with 1 m/s of
# turbulence
DRIFT_CLOSE = 0.3
REWIND_S = 1.0  # a dropped position or angle restarts from its estimate this long before
# ... or, named drifting from the drift test's fit, from its estimate this long before the
# drift's fitted onset (a 0.1 s grid) when that is earlier: the estimate REWIND_S back had
# taken up the drift since the onset. A theta drift of 0.02 rad/s named 4.3 s after it (first
# named a q bias, then trusted again) restarted theta 0.05 rad off, and the joint filter read
# the gravity that put on u as Xu 1.2-2.0: FAULT Xu 3.4 s later
ONSET_MARGIN_S = 0.2
# A rate's bias and its angle's drift are the same line to the attitude's kinematics: a q bias
# named where the pitch reading drifts (or the other way round) trusts the wrong one, and the
# helicopter pitches away on it (a theta drift of 0.02 rad/s named a q bias: FAULT Xu, 42 m
# off). The velocities tell them apart: the pitch (roll) the velocity readings are rotated by
# decides the vertical speed they integrate to, which the height fixes measure. Every
# RESHAPE_EVERY_S for as long as the history reaches back to ATTITUDE_LOOK_S before the
# naming, the two hypotheses' height residuals (attitude_hypotheses) are compared, and the
# naming changes when the other one's is better by ATTITUDE_MARGIN (noise variances)
ATTITUDE_LOOK_S = REWIND_S
ATTITUDE_MARGIN = 25.0
# the ambiguous pairs: (rate reading, its angle reading, the angle's axis in [phi theta])
ATTITUDE_PAIRS = {"P": ("PHI", 0), "Q": ("THE", 1), "PHI": ("P", 0), "THE": ("Q", 1)}
# Re-arming: a reading found faulty is trusted again (no longer corrected or dropped) once the
# same check run on the raw readings (the shadow, started when the reading is identified) has
# had its window's mean NIS below REARM_RATIO of its bound, and the reading has not been stuck,
# for REARM_S: the fault cleared (over MAVLink the ground station clears it, FLT_SNS_MODE 0).
# Then a later fault, on it or another reading, is flagged and named as the first was.
REARM_S = 1.0
REARM_RATIO = 0.6
# A dropped position or angle must also be back within REARM_K sigma of its dead-reckoned
# estimate (a constant bias on it is consistent with the velocities or rates)
REARM_K = 3.0
# Bias random walk of a corrected reading per mode (units^2 / s): a bias holds, a drift moves, a
# frozen reading's "bias" is the whole motion of the true value
BIAS_WALK = {"bias": 1e-4, "drift": 0.05, "freeze": 5.0}
# ... and a drifting reading's bias rate, its own random walk (units^2 / s^3): the drift's
# bias follows the rate (BiasFilter's fifth state)
DRIFT_RATE_WALK = 1e-3
# Which sensors a steady innovation on a channel accuses: the integrated rate or the measurement.
SUSPECTS = {"N": "velocity or north position", "E": "velocity or east position",
            "D": "velocity or down position", "PHI": "rates or roll", "THE": "rates or pitch",
            "PSI": "rates or heading"}
# What the trapezoid and the quantisation of the MAVLink fields miss, per second (m^2, rad^2)
Q_WALK = np.array([1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-6])
_STILL_STEP = STUCK_FRAC * SENSOR_SIGMA  # a step below this has "not moved"
_LIVELY_STEP = LIVELY_FRAC * SENSOR_SIGMA
_STILL_STEP_L = _STILL_STEP.tolist()
_LIVELY_STEP_L = _LIVELY_STEP.tolist()




def _track_still(raw: np.ndarray, last: np.ndarray, stuck, step_avg,
                 lively) -> tuple[list[int], list[float], list[float]]:
    """The twelve readings' stillness bookkeeping for one new sample, in plain floats, element
    by element the array expressions

        step = |raw - last|;  lively = where(stuck == 0, step_avg, lively)
        stuck = where(step > _STILL_STEP, 0, stuck + 1);  step_avg += LIVELY_GAIN (step - step_avg)

    (the same numbers; tests/test_nav_check.py). stuck, step_avg, lively: lists (the state
    NavCheck keeps, so no conversion a sample) or arrays. Returns new (stuck, step_avg,
    lively), lists."""
    st, av, lv = [], [], []  # (built by appending: no index look-ups)
    g = LIVELY_GAIN
    for r, q, still, s, a, b in zip(raw.tolist(), last.tolist(), _STILL_STEP_L,
                                    stuck if isinstance(stuck, list) else stuck.tolist(),
                                    step_avg if isinstance(step_avg, list) else step_avg.tolist(),
                                    lively if isinstance(lively, list) else lively.tolist(),
                                    strict=True):
        d = abs(r - q)
        lv.append(a if s == 0 else b)  # (the average before this sample's step)
        st.append(0 if d > still else s + 1)
        av.append(a + g * (d - a))
    return st, av, lv


def _filter_step(z: np.ndarray | list[float], s_pred: np.ndarray | list[float], P: np.ndarray,
                 q_rate: np.ndarray, q_walk: np.ndarray, r: np.ndarray, dt: float):
    """The six scalar filters' predict (P) and update, in plain floats (six channels: numpy's
    per-call cost was most of the work), element by element the array expressions

        P += q_rate dt^2 + q_walk dt;  y = z - s (angles 3:6 wrapped);  S = P + r;  K = P / S
        s += K y (wrapped);  P = (1 - K) P;  nis = y^2 / S;  y / sqrt(S)

    so the same numbers (tests/test_nav_check.py). z and s_pred: arrays or lists of floats.
    Returns (s, P, nis, y / sqrt(S)), (6,)."""
    s_l, P_l, nis_l, yn_l = [], [], [], []
    for i, (zi, si, Pi, qr, qw, ri) in enumerate(zip(
            z if isinstance(z, list) else z.tolist(),
            s_pred if isinstance(s_pred, list) else s_pred.tolist(), P.tolist(),
            q_rate.tolist(), q_walk.tolist(), r.tolist(), strict=True)):
        Pi = Pi + qr * dt * dt + qw * dt
        yi = zi - si
        if i >= 3:
            yi = (yi + math.pi) % TWO_PI - math.pi  # wrap_pi
        Si = Pi + ri
        Ki = Pi / Si
        si = si + Ki * yi
        if i >= 3:
            si = (si + math.pi) % TWO_PI - math.pi
        s_l.append(si)
        P_l.append((1.0 - Ki) * Pi)
        nis_l.append(yi * yi / Si)
        yn_l.append(yi / math.sqrt(Si))
    return np.array(s_l), np.array(P_l), np.array(nis_l), np.array(yn_l)


def _predict_integrated(s: np.ndarray, rate_prev: np.ndarray, rate_now: np.ndarray,
                        dt: float) -> list[float]:
    """The six integrated channels carried over dt by the trapezoid, in plain floats: element by
    element ``s + dt * 0.5 * (rate_prev + rate_now)`` (the same numbers)."""
    c = dt * 0.5
    return [si + c * (a + b) for si, a, b in zip(s.tolist(), rate_prev.tolist(),
                                                 rate_now.tolist(), strict=True)]


@dataclass(frozen=True)
class NavHealth:
    t_s: float
    nis: float  # total NIS of this update (6 dof); nan on the first sample
    mean_nis: float  # over the window (nan until enough samples)
    bound: float  # what the mean must exceed to flag (chi-square bound or the floor)
    inconsistent: bool
    changed: bool  # the flag changed with this update
    worst: str  # the channel with the largest mean normalised innovation in the window
    sensor: str = ""  # the reading found faulty (SENSORS), "" while none is
    mode: str = ""  # its fault: freeze, bias or drift
    identified: bool = False  # the faulty reading was identified with this update
    bias: float = math.nan  # the corrected reading's estimated bias (SI), nan otherwise
    cleared: str = ""  # the reading trusted again with this update (its fault went), else ""
    # the drift test is on its way to flagging (above DRIFT_PENDING of its bound)
    drift_pending: bool = False


class _Held(NamedTuple):
    """A velocity or rate reading's correction held through a reset (NavCheck.reset), until it
    restarts: the bias itself is NavCheck._b0; a drift's rate, the last sample's time then,
    and its variances then (the bias's, the rate's) and the bias's walk per second."""

    rate: float
    t_s: float | None
    var_bias: float
    var_rate: float
    walk: float


def _drift_shape(group: int, hist, any_kind: bool = False
                 ) -> tuple[int, str, float, float] | None:
    """Which of a pair's six readings drifts (or, a velocity or rate, is biased), from the
    shape of the growth of the fixes' disagreement with their dead reckoning over the history
    (:func:`autopilot.nav_kinematics.drift_fit`): (a velocity or rate reading, "drift" or
    "bias", its bias now, the onset) when it explains the history better than any position's
    or angle's drift by DRIFT_MARGIN, else (any_kind) (the best position or angle, "drift",
    its drift now, the onset), or None."""
    if len(hist) < 4 * JUMP_N:
        return None
    x, b, t0 = drift_fit(np.array([h[0] for h in hist]), np.array([h[1] for h in hist]),
                          group, onsets=True)
    xv = np.maximum(x[0], x[2])
    if xv.max() > x[1].max() + DRIFT_MARGIN:
        kind = 0 if x[0].max() >= x[2].max() else 2
    elif any_kind:
        kind = 1
    else:
        return None
    i, j = np.unravel_index(int(np.argmax(x[kind])), x[kind].shape)
    return ((INTEGRATED if kind == 1 else INTEGRAND)[3 * group + int(j)],
            "bias" if kind == 2 else "drift", float(b[kind, i, j]), float(t0[i]))


class NavCheck:
    """Velocity against position, rates against attitude: six scalar Kalman filters and the
    windowed mean of their total NIS; the faulty reading identified and flown through."""

    def __init__(self, rate_sigma=RATE_SIGMA, meas_sigma=MEAS_SIGMA, margin: float = 2.0,
                 q_walk=Q_WALK, window_s: float = 1.0, threshold: float = 0.9999,
                 floor: float = 15.0, rearm_s: float | None = REARM_S,
                 rearm_ratio: float = REARM_RATIO, identify: bool = True) -> None:
        """margin: factor on the rate noise; q_walk: random-walk variance per second per
        channel (units^2 / s); window_s, threshold: the NIS test (NisMonitor); floor: the mean
        NIS (6 dof: about 6 when consistent) never flags below it; rearm_s, rearm_ratio: a
        reading found faulty is trusted again once the raw readings' check (the shadow) has
        stayed below rearm_ratio of its bound, the reading not stuck, for rearm_s (None: a
        reading found faulty stays so for good); identify: name the faulty reading when the
        test flags (False: the shadow, which only tests)."""
        for name, v in (("rearm_s", rearm_s), ("rearm_ratio", rearm_ratio)):
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v)
                                      and v > 0.0):
                raise ValueError(f"NavCheck: {name} must be a finite positive number, got {v!r}")
        if rearm_ratio >= 1.0:
            raise ValueError(f"NavCheck: rearm_ratio must be below 1, got {rearm_ratio!r}")
        self._args = dict(rate_sigma=rate_sigma, meas_sigma=meas_sigma, margin=margin,
                          q_walk=q_walk, window_s=window_s, threshold=threshold, floor=floor)
        self.q_rate = (margin * np.asarray(rate_sigma, dtype=float)) ** 2
        self.r = np.asarray(meas_sigma, dtype=float) ** 2
        self.q_walk = np.asarray(q_walk, dtype=float)
        self.floor = float(floor)
        self.rearm_s = None if rearm_s is None else float(rearm_s)
        self.rearm_ratio = float(rearm_ratio)
        self.identify = identify
        self.monitor = NisMonitor(dof=len(CHANNELS), window_s=window_s, threshold=threshold)
        self.sensor = ""  # the reading found faulty, kept until it agrees again (or reset())
        self._named_t = -math.inf  # when it was named
        self._onset: float | None = None  # a drift's fitted onset, for _start_fix
        self._drift_from = -math.inf  # the drift test's samples from (a fault's re-arming)
        self._reshape_t = -math.inf  # when a drift's naming is looked at again (RESHAPE_S)
        # a rate's bias or its angle's drift named: (the consistent start the two hypotheses
        # are fitted from, its estimate [N E D phi theta psi]) (ATTITUDE_PAIRS), else None
        self._attitude_from: tuple[float, np.ndarray] | None = None
        self._attitude_t = -math.inf  # ... looked at again from
        self.mode = ""
        self.cleared = ""  # the reading last trusted again (re-armed), "" before any
        self._shadow: NavCheck | None = None  # the raw readings' check while one is faulty
        self._shadow_t0 = math.inf  # ... started at
        self._agree_since: float | None = None  # ... agreeing since
        self.reset()

    def reset(self) -> None:
        """Forget the filters and the history (on the ground). A reading found faulty stays
        faulty (a sensor does not heal by landing); its correction restarts, and so does the
        check of the raw readings that re-arms it."""
        self._shadow = None  # (made again on the next sample)
        if not hasattr(self, "_dr_var"):
            self._dr_var = 0.0  # a dropped reading's dead-reckoned variance since the drop
        self._shadow_t0 = math.inf
        self._agree_since = None
        self._attitude_from = None  # (its history is gone: the attitude look with it)
        bias = getattr(self, "_bias", None)
        if bias is not None:
            # the correction in force is held (a drift carried on at its rate, _held_bias)
            # until it restarts: on the ground this is called every cycle, and a v drifting
            # for 80 s (24 m/s of bias) went uncorrected there once the first reset had
            # dropped the filter, until the controller, reading 79 ft/s, put the cyclic at its
            # stops and tipped the helicopter over on the ground
            drifting = bias.n == 5
            self._b0: float | None = float(bias.x[3])
            self._held: _Held | None = _Held(
                float(bias.x[4]) if drifting else 0.0, self.t_s, float(bias.P[3, 3]),
                float(bias.P[4, 4]) if drifting else 0.0, bias.q_b)
        elif not hasattr(self, "_b0"):
            self._b0, self._held = None, None
        self.monitor.reset()
        # the window's per-channel NIS and their sum, as lists of floats (six of them: the
        # same sums as arrays', without numpy's per-call cost)
        self._per_channel: deque[tuple[float, list[float]]] = deque()
        self._per_sum = [0.0] * len(CHANNELS)
        self.inconsistent = bool(self.sensor)
        if self.sensor in SENSORS and SENSORS.index(self.sensor) not in INTEGRAND and \
                getattr(self, "s", None) is not None:
            return  # a dropped reading: its integrator is all there is of it, and goes on
        self.s: np.ndarray | None = None
        self.P = self.r.copy()
        self.t_s: float | None = None
        self.rate_prev = np.zeros(len(CHANNELS))
        self._hist: deque[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = deque()
        # per reading, as lists (_track_still's plain floats): samples it has not moved for,
        self._stuck: list[int] = [0] * len(SENSORS)
        self._step_avg = [0.0] * len(SENSORS)  # mean |step| of each reading (noise + motion)
        self._lively = [0.0] * len(SENSORS)  # ... when its current run of stillness began
        self._last: np.ndarray | None = None
        self._bias: BiasFilter | None = None
        self._drift_n = 0  # samples since the drift test last ran
        self.drift_stat = 0.0  # its last statistic (what its fit explains)
        # ... and its (reading, mode, size, onset)
        self._drift_best: tuple[int, str, float, float] | None = None
        # the correction restarts with the next samples (every reset: after the second, a
        # faulty reading had gone uncorrected for good, the next mission's take-off included)
        self._pending = bool(self.sensor)

    # -- the navigation solution ---------------------------------------------------------
    def correct(self, vel_body_mps, rates_radps, euler_rad, pos_ned_m):
        """The readings with the faulty one corrected (a velocity or rate: minus its estimated
        bias; a position or angle: replaced by its integrated estimate, predicted to now from
        the last sample); unchanged while none is found faulty. SI, as update() takes them."""
        if not self.sensor:  # nothing to correct (copies, as the corrected readings are)
            return (np.array(vel_body_mps, dtype=float), np.array(rates_radps, dtype=float),
                    np.array(euler_rad, dtype=float), np.array(pos_ned_m, dtype=float))
        y = np.concatenate([np.asarray(vel_body_mps, dtype=float),
                            np.asarray(rates_radps, dtype=float),
                            np.asarray(euler_rad, dtype=float), np.asarray(pos_ned_m, dtype=float)])
        if np.all(np.isfinite(y)):
            y = self._corrected(y, None)
        return y[0:3], y[3:6], y[6:9], y[9:12]

    def predict(self, t_s: float, vel_body_mps, rates_radps, euler_rad, pos_ned_m) -> np.ndarray:
        """Filtered position (NED, m) at t_s for these readings: the last estimate carried to
        t_s with the (corrected) velocity, without the fix of t_s (update() fuses it); the
        corrected position reading itself before the first sample or after a gap."""
        vb, pqr, euler, pos = self.correct(vel_body_mps, rates_radps, euler_rad, pos_ned_m)
        if self.s is None or self.t_s is None or not (0.0 < t_s - self.t_s <= 0.2) or not (
                np.all(np.isfinite(vb)) and np.all(np.isfinite(euler))):
            return pos
        rate = body_to_ned(*euler) @ vb
        return self.s[:3] + (t_s - self.t_s) * 0.5 * (self.rate_prev[:3] + rate)

    def navigation(self, t_s: float, vel_body_mps, rates_radps, euler_rad, pos_ned_m
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What guidance steers by, in one pass: (:meth:`predict`'s filtered position, the
        corrected velocity in NED, the corrected attitude) for these readings (SI)."""
        vb, _, euler, pos = self.correct(vel_body_mps, rates_radps, euler_rad, pos_ned_m)
        vel = body_to_ned(*euler.tolist()) @ vb
        if self.s is None or self.t_s is None or not (0.0 < t_s - self.t_s <= 0.2) or not (
                np.isfinite(vb).all() and np.isfinite(euler).all()):
            return pos, vel, euler
        return self.s[:3] + (t_s - self.t_s) * 0.5 * (self.rate_prev[:3] + vel), vel, euler

    def _corrected(self, y: np.ndarray, s_pred: np.ndarray | None) -> np.ndarray:
        y = y.copy()
        c = SENSORS.index(self.sensor)
        if c in INTEGRAND:
            if self._bias is not None:
                y[c] -= self._bias.x[3]
            elif self._b0 is not None:  # (its correction restarting: the bias it had)
                y[c] -= self._held_bias()
        else:
            ch = INTEGRATED.index(c)
            if s_pred is not None:
                y[c] = s_pred[ch]
            elif self.s is not None and self.t_s is not None:
                y[c] = self.s[ch]  # the caller carries it to now (predict)
        return y

    def correction_var(self) -> tuple[int, float] | None:
        """(the frozen velocity or rate reading, as its index in SENSORS (0-5), the variance
        its correction adds: the bias filter's, SI units squared), or None while no velocity
        or rate reading is frozen and corrected by a running bias filter. Only a frozen one:
        it says nothing, and its "bias" walks with the whole motion of the true value. A
        biased or drifting reading still measures the motion; fused with its correction's
        variance too, a w drift raised false Zcol and Ncol faults (the model, then trusted
        over the reading, took up the drift's remainder)."""
        bf = self._bias
        if bf is None or not self.sensor or self.mode != "freeze":
            return None
        return 3 * bf.group + bf.k, max(float(bf.P[3, 3]), 0.0)

    def _attitude_start(self, t_s: float) -> tuple[float, np.ndarray] | None:
        """At a naming: the start the attitude hypotheses are fitted from (the history's last
        sample ATTITUDE_LOOK_S before it, the check's estimate then), for a rate's bias or an
        angle's drift of roll or pitch; None for any other naming."""
        pair = ATTITUDE_PAIRS.get(self.sensor)
        if pair is None or self.mode != ("bias" if self.sensor in ("P", "Q") else "drift"):
            return None
        old = [h for h in self._hist if h[0] <= t_s - ATTITUDE_LOOK_S]
        if not old:
            return None
        return old[-1][0], old[-1][3].copy()

    def _attitude_look(self, t_s: float) -> bool:
        """The attitude hypotheses fitted again (ATTITUDE_MARGIN): renamed (True) when the
        other reading of the pair is the faulty one after all."""
        assert self._attitude_from is not None
        t0, s0 = self._attitude_from
        rows = [h for h in self._hist if h[0] >= t0]
        if len(rows) < 10:
            return False
        t = np.array([h[0] for h in rows])
        raw = np.array([h[1] for h in rows])
        angle_name, axis = ATTITUDE_PAIRS[self.sensor]
        rate_named = self.sensor in ("P", "Q")
        sse_rate, sse_angle, bias = attitude_hypotheses(t, raw, s0, axis)
        if rate_named and sse_rate > sse_angle + ATTITUDE_MARGIN:
            # the angle drifts: dropped, restarted from before the start (_start_fix)
            self.sensor, self.mode = angle_name, "drift"
            self._onset = t0 + ONSET_MARGIN_S
        elif not rate_named and sse_angle > sse_rate + ATTITUDE_MARGIN:
            self.sensor, self.mode = angle_name, "bias"  # (angle_name: the rate, here)
            self._b0 = bias
        else:
            return False
        self._bias, self._held, self._pending = None, None, True
        if rate_named:
            self._b0 = None
        self._attitude_from = None  # (renamed once: the evidence decided)
        self._named_t = t_s
        return True

    def vertical_speed_sd(self) -> float:
        """The standard deviation the correction of a faulty velocity reading adds to the
        vertical speed (m/s; NED down, as :meth:`navigation` gives it): the bias filter's, along
        the reading's axis; 0 while no velocity reading is corrected. A frozen w is rebuilt
        from the height fixes alone (its "bias" walks fast: the whole motion of the true w),
        and reads 0.1-0.4 m/s of noise at rest: the land detector allows for it."""
        bf = self._bias
        if bf is None or bf.group != 0 or not self.sensor:
            return 0.0
        phi, theta = (self._last[6], self._last[7]) if self._last is not None else (0.0, 0.0)
        down = body_to_ned(phi, theta, 0.0)[2, bf.k]  # (the heading does not enter the row)
        return abs(float(down)) * math.sqrt(max(float(bf.P[3, 3]), 0.0))

    def _held_bias(self) -> float:
        """The bias of a velocity or rate reading whose correction is restarting (after a
        reset): the estimate it had, a drift carried to the last sample at its rate."""
        b = self._b0 if self._b0 is not None else 0.0
        held = self._held
        if held is not None and held.t_s is not None and self.t_s is not None:
            b += held.rate * (self.t_s - held.t_s)
        return b

    # -- the cycle -----------------------------------------------------------------------
    def update(self, t_s: float, vel_body_mps, rates_radps, euler_rad, pos_ned_m) -> NavHealth:
        """One navigation sample (SI). Non-finite samples are skipped (they say nothing)."""
        raw = np.concatenate((vel_body_mps, rates_radps, euler_rad, pos_ned_m), dtype=float)
        if raw.shape != (12,):
            raise ValueError(f"NavCheck.update: 12 readings (3 + 3 + 3 + 3), got {raw.shape}")
        if not all_finite(raw):
            return self._health(t_s, math.nan, False)
        h = self._update(t_s, raw)
        if self.sensor and not h.identified and self.rearm_s is not None:
            h = self._watch_clear(t_s, raw, h)
        return h

    def _watch_clear(self, t_s: float, raw: np.ndarray, h: NavHealth) -> NavHealth:
        """The faulty reading's re-arming (REARM_S): the shadow check of the raw readings steps
        with this sample; once it agrees (its mean NIS below rearm_ratio of its bound, the
        reading not stuck) for rearm_s, or at once while it agrees and this check's window,
        fed the correction, is above its bound (the fault went: the correction is now what is
        wrong), the reading is trusted again and the shadow's filters become this check's."""
        if self._shadow is None:
            self._shadow = NavCheck(**self._args, rearm_s=None, identify=False)
            self._shadow_t0 = t_s
        sh = self._shadow.update(t_s, raw[0:3], raw[3:6], raw[6:9], raw[9:12])
        c = SENSORS.index(self.sensor)
        # (the shadow's window full: a window of its first samples says little)
        agree = (t_s - self._shadow_t0 >= self.monitor.window_s and math.isfinite(sh.mean_nis)
                 and sh.mean_nis < self.rearm_ratio * sh.bound and self._stuck[c] < STUCK_N)
        if agree and c in INTEGRATED and self.s is not None:
            # a position or angle biased by a constant is consistent with the velocities or
            # rates (only its jump was not): the reading must also be back on the channel's
            # dead-reckoned estimate
            ch = INTEGRATED.index(c)
            y = raw[c] - self.s[ch]
            if ch >= 3:
                y = wrap_pi(y)
            agree = abs(y) < REARM_K * math.sqrt(self._dr_var + self.r[ch])
        if not agree:
            self._agree_since = None
            return h
        if self._agree_since is None:
            self._agree_since = t_s
        assert self.rearm_s is not None
        if t_s - self._agree_since < self.rearm_s and not h.mean_nis > h.bound:
            return h
        # re-armed: the shadow's filters, window and history (all of the raw readings) go on
        # as this check's; the stillness bookkeeping was of the raw readings already
        shadow = self._shadow
        self.s, self.P, self.t_s = shadow.s, shadow.P, shadow.t_s
        self.rate_prev, self._hist, self.monitor = shadow.rate_prev, shadow._hist, shadow.monitor
        self._per_channel, self._per_sum = shadow._per_channel, shadow._per_sum
        self.cleared, self.sensor, self.mode = self.sensor, "", ""
        self._drift_from = t_s  # (the history before is of the fault that went)
        self._bias, self._b0, self._held, self._pending = None, None, None, False
        self._attitude_from = None
        self._shadow, self._agree_since = None, None
        self.inconsistent = False
        return NavHealth(float(t_s), sh.nis, sh.mean_nis, sh.bound, False, h.inconsistent,
                         sh.worst, cleared=self.cleared)

    def _update(self, t_s: float, raw: np.ndarray) -> NavHealth:
        """update()'s check and correction of one finite sample."""
        if self._last is not None:
            self._stuck, self._step_avg, self._lively = _track_still(
                raw, self._last, self._stuck, self._step_avg, self._lively)
        self._last = raw
        first = self.s is None or self.t_s is None or t_s <= self.t_s
        dt = 0.0 if first or self.t_s is None else min(t_s - self.t_s, 1.0)
        if self._pending and not first:
            self._start_fix(raw)
        y12 = raw
        if self.sensor and self._bias is not None and not first:
            self._step_bias(dt, raw)
        s_pred: np.ndarray | list[float] | None = None
        rate_now = None
        if not first and self.s is not None:
            y_int = raw
            if self.sensor and SENSORS.index(self.sensor) in INTEGRAND and (
                    self._bias is not None or self._b0 is not None):
                y_int = raw.copy()
                y_int[SENSORS.index(self.sensor)] -= (
                    self._bias.x[3] if self._bias is not None else self._held_bias())
            rate_now = self._rates(y_int)
            if self.sensor:
                s_pred = self.s + dt * 0.5 * (self.rate_prev + rate_now)
            else:  # (the same numbers in plain floats: nothing here reads them as an array)
                s_pred = _predict_integrated(self.s, self.rate_prev, rate_now, dt)
        if self.sensor:
            y12 = self._corrected(raw, None if s_pred is None else np.asarray(s_pred))
        z = np.concatenate([y12[9:12], y12[6:9]])  # [pos; euler]
        if rate_now is not None and not self.sensor:
            rate = rate_now  # the same readings: the same rates
        else:
            rate = self._rates(y12)
        if first or s_pred is None:
            self.s, self.P = z.copy(), self.r.copy()  # (re)start on the first sample
            self.t_s, self.rate_prev = t_s, rate
            return self._health(t_s, math.nan, False)
        self.t_s = t_s
        self.rate_prev = rate
        self.s, self.P, nis_i, yn = _filter_step(z, s_pred, self.P, self.q_rate, self.q_walk,
                                                 self.r, dt)
        if self.sensor and not self._pending and SENSORS.index(self.sensor) in INTEGRATED:
            ch = INTEGRATED.index(SENSORS.index(self.sensor))  # dead-reckoned: its variance
            self._dr_var += self.q_rate[ch] * dt * dt + self.q_walk[ch] * dt
        self._hist.append((t_s, raw, yn, self.s.copy()))
        while self._hist and self._hist[0][0] < t_s - SHAPE_S:
            self._hist.popleft()
        self._drift_n += 1
        every = 1 if self.drift_stat > DRIFT_CLOSE * DRIFT_BOUND else DRIFT_EVERY_N
        if self.identify and not self.sensor and self._drift_n >= every:
            # (not in the shadow check of a faulty reading: it tests only its NIS)
            self._drift_n = 0
            self._drift_test(t_s)
        return self._health(t_s, float(nis_i.sum()), True, nis_i)

    def _drift_test(self, t_s: float) -> None:
        """The drift test (DRIFT_BOUND) on the last DRIFT_WINDOW_S of the history."""
        start = max(t_s - DRIFT_WINDOW_S, self._drift_from)  # (once, not per sample)
        hist = [h for h in self._hist if h[0] >= start]
        if len(hist) < 2 or hist[-1][0] - hist[0][0] < 0.9 * DRIFT_WINDOW_S:
            self.drift_stat, self._drift_best = 0.0, None
            return
        t = np.array([h[0] for h in hist])
        raw = np.array([h[1] for h in hist])
        x0, x1 = drift_stats(t, raw)
        stat = float(max(x0.max(), x1.max()))
        self.drift_stat, self._drift_best = stat, None
        if stat > DRIFT_BOUND:  # named from the fit of the onset (the history's last SHAPE_S)
            group = int(np.argmax(np.maximum(x0.max(axis=1), x1.max(axis=1))))
            self._drift_best = _drift_shape(group, list(self._hist), any_kind=True)

    @staticmethod
    def _rates(y: np.ndarray) -> np.ndarray:
        """[R(euler) v_body; euler_rates(pqr)] (6,): body_to_ned and euler_rates written out
        in plain floats (the same expressions; tests/test_nav_check.py pins them)."""
        u, v, w, p, q, r, phi, th, psi = y[:9].tolist()
        cf, sf = math.cos(phi), math.sin(phi)
        ct, st = math.cos(th), math.sin(th)
        cp, sp = math.cos(psi), math.sin(psi)
        cti = max(ct, 1e-3)
        return np.array([
            ct * cp * u + (sf * st * cp - cf * sp) * v + (cf * st * cp + sf * sp) * w,
            ct * sp * u + (sf * st * sp + cf * cp) * v + (cf * st * sp - sf * cp) * w,
            -st * u + sf * ct * v + cf * ct * w,
            p, q, (q * sf + r * cf) / cti])

    # -- identification and correction ---------------------------------------------------
    def _frozen(self) -> list[int]:
        """Readings that moved like noisy sensors and then stopped for STUCK_N samples."""
        if max(self._stuck) < STUCK_N:  # the common case, in one comparison
            return []
        return [i for i, (n, lv, lim) in enumerate(zip(self._stuck, self._lively, _LIVELY_STEP_L,
                                                       strict=True))
                if n >= STUCK_N and lv >= lim]

    def _identify(self, worst: str, hint: tuple[int, str, float, float] | None = None
                  ) -> tuple[str, str, float]:
        """(reading, mode, first bias estimate) from the history (see the module docstring);
        hint: the drift test's (reading, mode, size, onset) when it flagged, the one named if
        no reading froze or leapt (or, a position or angle drift, its velocity or rate reading
        stepped at the onset: that reading's bias)."""
        stuck = self._frozen()
        if stuck:
            return SENSORS[stuck[0]], "freeze", 0.0
        ch = CHANNELS.index(worst) if worst in CHANNELS else 0
        group = 0 if ch < 3 else 1
        hist = list(self._hist)
        shape_hist = hist
        hist = [h for h in hist if h[0] >= hist[-1][0] - HISTORY_S]
        n = JUMP_N
        first: tuple[int, int, str, float] | None = None  # (sample, reading, mode, step)
        leap: tuple[int, int] | None = None  # (sample, reading): a position or angle's leap
        # the rates and the attitude: the flagged angle's own axis only (its Euler rate is
        # nearly its body rate at these attitudes). A roll into a turn steps p by far more than
        # JUMP_SIGMA of the gyro's noise, and taken from all three axes, a q or r bias and an
        # angle's bias were named a p bias from a manoeuvre before the onset. (The velocities
        # go to the position through the heading: all three are the flagged position's.)
        axes = range(3) if group == 0 or worst not in CHANNELS else (ch - 3,)
        for j in axes:
            c_int = INTEGRAND[3 * group + j]
            c_meas = INTEGRATED[3 * group + j]
            vals = np.array([h[1][c_int] for h in hist])
            lim = JUMP_SIGMA * math.sqrt(2.0 / n) * SENSOR_SIGMA[c_int]
            for k in range(n, len(hist) - n + 1):
                step = vals[k:k + n].mean() - vals[k - n:k].mean()
                if abs(step) > lim:
                    # the window straddles the step: the largest of the next n is centred on it
                    ks = range(k, min(k + n, len(hist) - n + 1))
                    steps = [vals[i:i + n].mean() - vals[i - n:i].mean() for i in ks]
                    best = int(np.argmax(np.abs(steps)))
                    if first is None or k < first[0]:
                        first = (k, c_int, "bias", float(steps[best]))
                    break
            for k in range(len(hist)):
                if abs(hist[k][2][3 * group + j]) > JUMP_SIGMA:
                    jump = k > 0 and abs(hist[k - 1][2][3 * group + j]) < 0.5 * JUMP_SIGMA
                    if jump and abs(hist[k][2][3 * group + j]) > LEAP_SIGMA and (
                            leap is None or k < leap[0]):
                        leap = (k, c_meas)
                    if first is None or k < first[0]:
                        first = (k, c_meas, "bias" if jump else "drift", 0.0)
                    break
        if leap is not None:
            # a position or angle whose innovation leaps far past the bound in one sample is
            # biased, whatever stepped before it on its axis (the rate of a manoeuvre: a theta
            # bias of 0.1 rad was named a q bias). A biased velocity or rate moves its
            # integral's innovation gradually: it crosses JUMP_SIGMA from below half of it only
            # by the innovation's noise, never to LEAP_SIGMA
            return SENSORS[leap[1]], "bias", 0.0
        if hint is not None:  # the drift test's fit of the onset, over any step found
            # a rate's bias is an angle's drift to kinematics (so is a velocity's, a
            # position's, at a steady heading), and the drift of either fits a step's
            # first second: the reading's own step at the onset tells
            cands = ((hint[0],) if hint[0] in INTEGRAND else INTEGRAND[:3] if group == 0
                     else (INTEGRAND[INTEGRATED.index(hint[0])],))
            near = [k for k in range(n, len(hist) - n + 1)
                    if abs(hist[k][0] - hint[3]) <= STEP_AT_ONSET_S]
            if hint[0] in INTEGRATED:
                ch = INTEGRATED.index(hint[0])
                rate = hint[2] / max(hist[-1][0] - hint[3], 1e-3)  # the drift's, per second
                M = rate_map(group, hist[-1][1][6:9])
            for c in cands:
                vl = [float(h[1][c]) for h in hist]
                lim = JUMP_SIGMA * math.sqrt(2.0 / n) * SENSOR_SIGMA[c]
                steps = [sum(vl[k:k + n]) / n - sum(vl[k - n:k]) / n for k in near]
                big = [st for st in steps if abs(st) > lim]
                if hint[0] in INTEGRAND:
                    if big:
                        return SENSORS[c], "bias", max(big, key=abs)
                    continue
                # ... a step that makes that drift: a bias b on reading c drifts the channel
                # at -M[ch, c] b (a manoeuvre's step near the onset does not, but by chance;
                # the manoeuvre's own steps are on it too: the step that matches best)
                miss = [(abs(-M[ch % 3, c % 3] * st - rate), st) for st in big]
                if miss and min(miss)[0] <= STEP_MATCH * abs(rate):
                    return SENSORS[c], "bias", min(miss)[1]
            return SENSORS[hint[0]], hint[1], hint[2]
        if first is not None and not (first[2] == "drift" and first[1] in INTEGRATED):
            return SENSORS[first[1]], first[2], first[3]
        # a position or angle that creeps: or the velocity or rate it integrates, drifting
        # (the innovation grows either way; only the shape of its growth tells them apart)
        c_drift = first[1] if first is not None else INTEGRATED[ch]
        shape = _drift_shape(group, shape_hist)
        if shape is not None and shape[0] in INTEGRAND:
            return SENSORS[shape[0]], shape[1], shape[2]
        return SENSORS[c_drift], "drift", 0.0

    def _start_fix(self, raw: np.ndarray) -> None:
        """Begin (or, after a reset, restart) the correction of the faulty reading."""
        self._pending = False
        c = SENSORS.index(self.sensor)
        if c not in INTEGRAND:
            if self.s is not None and self._hist:
                # drop the reading: its channel restarts from its estimate REWIND_S ago (or
                # before a fitted drift's onset),
                # carried to now by the integrated rate (the samples in between were faulty)
                t_now = self._hist[-1][0]
                back = t_now - REWIND_S
                if self._onset is not None:  # (ONSET_MARGIN_S)
                    back = min(back, self._onset - ONSET_MARGIN_S)
                    self._onset = None
                old = [h for h in self._hist if h[0] <= back] or [self._hist[0]]
                t0, raw0, _, s0 = old[-1]
                ch = INTEGRATED.index(c)
                acc = s0[ch]
                # its variance: the dead reckoning's own over the samples it integrates (as
                # _filter_step predicts one, q_rate dt^2 + q_walk dt a sample), from the
                # estimate's at t0
                var = float(self.r[ch])
                prev = (t0, self._rates(raw0)[ch])  # (integrated from t0 on)
                for t, r, _, _ in self._hist:
                    if t <= t0:
                        continue
                    rate = self._rates(r)[ch]
                    dt = t - prev[0]
                    acc += dt * 0.5 * (prev[1] + rate)
                    var += self.q_rate[ch] * dt * dt + self.q_walk[ch] * dt
                    prev = (t, rate)
                self.s[ch] = acc
                self.P[ch] = self.r[ch]
                self._dr_var = var
            return
        group, k = divmod(c, 3)
        z = raw[[9, 10, 11]] if group == 0 else raw[[6, 7, 8]]
        chans = slice(0, 3) if group == 0 else slice(3, 6)
        b0 = self._held_bias()
        held = self._held
        rate0 = held.rate if held is not None and held.t_s is not None else 0.0
        p_b0 = 4.0 * SENSOR_SIGMA[c] ** 2 if self._b0 else (20.0 * SENSOR_SIGMA[c]) ** 2
        if held is not None and held.t_s is not None and self.t_s is not None:
            dt = self.t_s - held.t_s  # held since a reset: its variance as predicted
            p_b0 = max(p_b0, held.var_bias + held.var_rate * dt * dt + held.walk * dt)
        q = self.q_rate[chans] * 4e-4 + self.q_walk[chans] * 0.02  # per 20 ms sample
        scale = 1.0 if group == 0 else 1e-2
        if self.mode == "drift":  # a ramp: bias and rate, the rate a slow walk
            self._bias = BiasFilter(group, k, z.copy(), b0, p_b0, q, self.r[chans],
                                     BIAS_WALK["bias"] * scale, DRIFT_RATE_WALK * scale,
                                     (20.0 * SENSOR_SIGMA[c]) ** 2)
        else:
            self._bias = BiasFilter(group, k, z.copy(), b0, p_b0, q, self.r[chans],
                                     BIAS_WALK[self.mode] * scale)
        if self.mode == "drift":
            self._bias.x[4] = rate0  # (a drift's correction restarted: at the rate it had)
        self._b0, self._held = None, None
        self._bias_rate_prev: np.ndarray | None = None
        if self.s is not None:
            self.s[chans] = z  # the fixes are good: the integrators restart on them
            self.P[chans] = self.r[chans]

    def _step_bias(self, dt: float, raw: np.ndarray) -> None:
        bf = self._bias
        assert bf is not None
        euler = raw[6:9]
        M = rate_map(bf.group, euler)
        v = raw[0:3] if bf.group == 0 else raw[3:6]
        rate = M @ v
        prev = self._bias_rate_prev if self._bias_rate_prev is not None else rate
        self._bias_rate_prev = rate
        z = raw[[9, 10, 11]] if bf.group == 0 else raw[[6, 7, 8]]
        bf.step(dt, 0.5 * (prev + rate), M, z)

    def _health(self, t_s: float, nis: float, fused: bool,
                nis_i: np.ndarray | None = None) -> NavHealth:
        mon = self.monitor
        h = mon.update(t_s, nis)
        if nis_i is not None:
            nis_l = nis_i.tolist()
            self._per_channel.append((t_s, nis_l))
            self._per_sum = [a + b for a, b in zip(self._per_sum, nis_l, strict=True)]
        while self._per_channel and self._per_channel[0][0] <= t_s - mon.window_s:
            old = self._per_channel.popleft()[1]
            self._per_sum = [a - b for a, b in zip(self._per_sum, old, strict=True)]
        if not self._per_channel:
            self._per_sum = [0.0] * len(CHANNELS)  # no round-off carried into the next window
        before = self.inconsistent
        bound = max(h.bound, self.floor) if math.isfinite(h.bound) else math.nan
        if math.isfinite(h.mean_nis):
            self.inconsistent = h.mean_nis > bound or bool(self.sensor)
        if not self.inconsistent and fused and self._frozen():
            self.inconsistent = True  # a frozen reading needs no NIS to be a fault
        drifting = not self.sensor and self.drift_stat > DRIFT_BOUND and \
            self._drift_best is not None
        if drifting:
            self.inconsistent = True
        worst = ""
        if self._per_channel:  # the largest mean is the largest sum
            ps = self._per_sum  # (np.argmax's: the first of the largest)
            worst = CHANNELS[max(range(len(ps)), key=ps.__getitem__)]
        identified = False
        if self.identify and self.inconsistent and not self.sensor and self._hist:
            hint = self._drift_best if drifting else None
            if hint is not None:  # the drift test's pair, and axis (the angles')
                c = hint[0]
                worst = CHANNELS[INTEGRATED.index(c) if c in INTEGRATED else
                                 0 if c < 3 else c]
            self.sensor, self.mode, b0 = self._identify(worst, hint)
            self._b0, self._held = b0, None
            # a position or angle named drifting from the drift test's fit: its onset
            self._onset = hint[3] if hint is not None and self.mode == "drift" and \
                SENSORS.index(self.sensor) in INTEGRATED else None
            self._pending = True
            self._named_t = t_s
            self._attitude_from = self._attitude_start(t_s)
            identified = True
        elif self.identify and self.sensor and self.mode != "freeze" and \
                t_s - self._named_t <= RENAME_FROZEN_S and (stuck := self._frozen()):
            # named before a reading had stood still for STUCK_N samples (the test flagged
            # first): a frozen reading is unambiguous, and it is the one. A frozen p named a p
            # bias was corrected by a slow bias and the helicopter crashed; a frozen roll was
            # named a p bias
            self.sensor, self.mode = SENSORS[stuck[0]], "freeze"
            self._bias, self._b0, self._held, self._pending = None, None, None, True
            self._attitude_from = None
            self._named_t = t_s
            identified = True
        elif self.identify and self._attitude_from is not None and t_s >= self._attitude_t \
                and self._hist and self._hist[0][0] <= self._attitude_from[0]:
            self._attitude_t = t_s + RESHAPE_EVERY_S
            identified = self._attitude_look(t_s)
        elif self.identify and self.mode == "drift" and t_s >= self._reshape_t and \
                t_s - self._named_t <= RESHAPE_S and self.sensor in SENSORS and \
                SENSORS.index(self.sensor) in INTEGRATED and self._hist:
            # a position or angle named drifting: a velocity or rate drift reads the same over
            # the second the test takes, and the shape of the growth tells them apart as the
            # evidence accumulates (the raw readings' history: the correction is not in it). A
            # u drift named an N drift had its (good) north fix dropped and the position dead-
            # reckoned from the drifting u: the helicopter flew away
            self._reshape_t = t_s + RESHAPE_EVERY_S
            group = 0 if INTEGRATED.index(SENSORS.index(self.sensor)) < 3 else 1
            shape = _drift_shape(group, list(self._hist))
            if shape is not None and shape[0] in INTEGRAND:
                self.sensor, self.mode = SENSORS[shape[0]], shape[1]
                self._bias, self._b0, self._held, self._pending = None, shape[2], None, True
                self._named_t = t_s
                identified = True
        elif self.identify and self.mode == "bias" and t_s >= self._reshape_t and \
                t_s - self._named_t <= RESHAPE_S and self.sensor in SENSOR_FIXED and \
                len(self._hist) >= 4 * JUMP_N:
            # a velocity or rate named biased (its step at the naming was the noise's): a
            # drift is a bias to the jump search over the second the test takes, and the
            # growth's shape tells them apart as the history lengthens. A 0.3 m/s/s drift on
            # w named a bias was corrected by a bias's slow walk, which lagged the ramp: the
            # helicopter left the path by 4.7 m and did not complete its mission
            self._reshape_t = t_s + RESHAPE_EVERY_S
            group, k = divmod(SENSORS.index(self.sensor), 3)
            hist = list(self._hist)
            x, b, _ = drift_fit(np.array([h[0] for h in hist]), np.array([h[1] for h in hist]),
                                group, onsets=True)
            i = int(np.argmax(x[0][:, k]))
            if x[0][i, k] > x[2][:, k].max() + DRIFT_MARGIN:  # the ramp, by far
                self.mode = "drift"
                self._bias, self._b0, self._held, self._pending = (None, float(b[0, i, k]),
                                                                    None, True)
                self._named_t = t_s
                identified = True
        bias = self._bias.x[3] if self._bias is not None else math.nan
        return NavHealth(float(t_s), nis, h.mean_nis, bound, self.inconsistent,
                         self.inconsistent != before, worst, self.sensor, self.mode, identified,
                         float(bias), drift_pending=self.drift_stat > DRIFT_PENDING * DRIFT_BOUND)
