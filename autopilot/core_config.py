"""The flight core's tuning: :class:`CoreConfig` (every knob of one vehicle's control cycle,
with the evidence for its default beside it) and the constants it and the core share.

Kept apart from :mod:`autopilot.core`, the cycle itself: the defaults carry their measurements
(the fault cases, the campaigns, the knob sweeps), which are read on their own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from autopilot.estimation import DEFAULT_STATE_NOISE
from autopilot.lib.model import ESTIMABLE
from autopilot.mpc import DEFAULT_DISTURBANCE_GAIN

#: the smooth setting of the horizontal disturbance estimate's gain per cycle in nominal flight
#: (CoreConfig.disturbance_gain_xy, MPC_DIST_GAIN_XY), opt-in. With the corners blended and the
#: command jerk-limited (autopilot.scurve) the velocity noise through this estimate is most of
#: what is left of the cyclics' chatter: the nominal double circle calm, airborne rms change
#: per cycle of d_lat/d_lon (tests/bench/bench_smoothness.py, WPNAV_JERK 2): 2 m/s 0.015/0.018
#: at 0.2, 0.008/0.009 at 0.03, 0.007/0.008 at 0.02; 3 m/s 0.016/0.019 at 0.2, 0.009/0.009 at
#: 0.02. Not the default: against 0.2 (the same guidance), at 0.02 fault case 1's report came
#: 2.20 -> 2.92 s after the onset and its Xu within 10 % after 8.2 -> 14.1 s, case 4's
#: Zcol/Ncol 8.1 -> 9.2 s, and the nominal
#: double circle at 0.5 m/s in 3 m/s of wind (0.5 m/s turbulence, seed 1) reported Zcol and
#: Ncol falsely (at 0.05 too; at 0.2 none)
SMOOTH_DISTURBANCE_GAIN_XY = 0.02

CONTROLLERS = ("fta-mpc", "mpc", "baseline", "oracle", "hinf")

# Probing multi-sine: per input, (frequency Hz, relative amplitude) pairs, incommensurate.
PROBE_SINES = (
    ((0.37, 0.6), (1.13, 0.4)),  # d_lat
    ((0.29, 0.6), (0.83, 0.4)),  # d_lon: excites a, c (Ac, Alon) and u (Xu)
    ((0.41, 0.5), (1.31, 0.5)),  # d_ped
    ((0.23, 0.6), (0.71, 0.4)),  # d_col: Zcol, Ncol
)
#: the inputs (indices of PROBE_SINES' rows) a jump hypothesis's suspicion probes
#: (CoreConfig.jump_probe): the collective's loss acts on its deviation from trim alone
JUMP_PROBE_INPUTS = {"col": (3,), "Xu": (1,)}


# The core's filter can run Xu with far less random-walk noise than a free-running joint filter
# (JointEKF's default 0.03 follows a step unaided): the fault monitor opens the covariance when
# Xu moves, and between faults the small noise keeps the estimate still when the flight gives
# little information about it (hover, vertical flight). On fault-case-1 q = 0.03 wanders out of
# 10 % of the truth at low speed, and of the smaller values tried 0.0005 converges fastest.
CORE_THETA_NOISE = {"Xu": 0.0005}

# The collective's loss of effectiveness (the fault monitor's "col" hypothesis) scales Zcol and
# Ncol alike: one effectiveness k, Zcol = k Zcol_0, Ncol = k Ncol_0. While the collective is in
# fault:
# - their noise is relative, q_i = q_i0 (theta_i / nominal_i)^2 (at least COL_NOISE_FLOOR^2 of
#   it): a random walk on the effectiveness' logarithm, which at 5 % of nominal leaves the
#   estimate still enough to sit within 10 % of it (absolute noise kept it +-0.9 about -2.3);
# - the ratio is held: the pseudo-measurement Zcol / Zcol_0 - Ncol / Ncol_0 = 0 every cycle,
#   its standard deviation COL_RATIO_REL of the effectiveness (JointEKF.constrain_theta), so
#   the two columns are one parameter, seen through w' and r' both;
# - the vertical wind is held (WIND_HOLD_AXES): at a near-constant collective the wind-down
#   state's column is nearly collinear with Zcol's, and its random walk absorbed the fault.
# Before a fault the two keep JointEKF's small noise. With 20 times it (s = 10 % of nominal in
# 30 s) fault case 4 was reported 3.6-3.9 s after the onset instead of 8.6 s and both were
# within 10 % of the truth after 8.1 s, but in turbulence Zcol wandered: a false Zcol report in
# fault-case-xu-wind within 45 s, and Zcol and Ncol reported in fault-case-1-wind, which then
# crashed at 134 s. Finding the loss fast without that needs a detection on the collective's
# own evidence (the w and r innovations against d_col), not a freer random walk.
COL = ("Zcol", "Ncol")
COL_NOISE_FLOOR = 0.02
COL_RATIO_REL = 0.01

# The wind axes (north, east, down) a fault holds while it is identified: an Xu fault (and
# the others) the horizontal wind, the collective's the vertical one.
WIND_HOLD_AXES: dict[str, tuple[int, ...]] = {"Zcol": (2,), "Ncol": (2,)}
WIND_HOLD_DEFAULT = (0, 1)

# A parameter opened (FlightCore._open) is not inflated again within this
OPEN_AGAIN_S = 5.0

# Quieter velocities for the core's filter, tried for smooth commands and NOT the default: u v w
# with a tenth of JointEKF's process noise (0.001 instead of 0.01 (ft/s)^2/s) halves the
# commands' chatter (nominal double circle at 0.5 m/s, tests/bench/bench_smoothness.py: the rms
# change per cycle of d_lat / d_lon 0.014 / 0.017 -> 0.008 / 0.009 of the travel, calm and wind,
# path error 0.19 m unchanged), but fault case 1 then crashes at 11 s and fault case 2's largest
# path error doubles (0.40 -> 0.78 m; tests/bench/bench_fault_cases.py --core): the velocity
# noise is what Xu competes with. CoreConfig(q_x=CORE_STATE_NOISE) flies it.
CORE_STATE_NOISE = (1e-3, 1e-3, 1e-3) + tuple(float(q) for q in DEFAULT_STATE_NOISE[3:])

# The prototype's tuning beside the innovation test (CoreConfig.innovation_open): u v w with ten
# times JointEKF's process noise, 0.1 (ft/s)^2/s, and inflate_on_fault 500. With both, fault
# case 2 at 1 m/s survives Xu 3.0 (today's defaults: 2.75); but for the whole flight they slow
# the other faults' identification: fault case 1's Xu within 10 % after 24.2 s instead of 8.1
# (reported 11.5 s after the onset instead of 2.3), fault case 4's Zcol and Ncol after 188 s
# instead of 6.1. Raised only from the test's opening (the noise for 2 s, the velocities'
# variances x10-1000, Xu's inflation 500), the cell crashed at 3.0: the noise must be in force
# before the step. CoreConfig(q_x=FAST_XU_STATE_NOISE, inflate_on_fault=500) flies it. Why it
# helped (fault case 2 at 1 m/s, Xu 2.875, per cycle): with u's noise x10 the filter knows Xu
# less well before the step (sd 0.083 instead of 0.040), and x500 of that opens Xu to sd 1.9
# where the default's x50 gives 0.28: Xu was within 10 % 0.04 s after the opening instead of
# 0.26 s. The same noise is what slows fault case 1 (u's noise competes with Xu at nearly zero
# airspeed). CoreConfig.innovation_open_sd takes the first without the second
FAST_XU_STATE_NOISE = (0.1, 0.1, 0.1) + tuple(float(q) for q in DEFAULT_STATE_NOISE[3:])

# The air's gustiness (FlightCore.gustiness): the free wind estimate's horizontal change over
# GUST_SAMPLE_S, its mean square averaged over GUST_TAU_S
GUST_SAMPLE_S = 1.0
GUST_TAU_S = 10.0

# When the sensors are found inconsistent (autopilot.nav_check, a 1 s window), the parameters go
# back to their belief this long before: what they learnt from the faulty readings is undone.
NAV_ROLLBACK_S = 1.5

# At arming a parameter in fault gets a standard deviation of at least its distance from
# nominal over this (FlightCore.arm).
ARM_REOPEN_K = 2.0

# Smallest parameter change worth a new prediction model (model units): ~2 % of the nominal
# value, or 0.02 1/s for Xu, whose nominal value is close to zero.
ADAPT_FLOOR = {"Xu": 0.02, "Zcol": 1.0, "Ncol": 0.06, "Ac": 0.02, "Alon": 0.002}

# Probe while a parameter's standard deviation is above this: about a tenth of the fault it must
# see (Xu, Ac), or a few percent of the nominal value (Alon, Zcol, Ncol).
PROBE_SIGMA = {"Xu": 0.3, "Ac": 0.5, "Alon": 0.02, "Zcol": 3.0, "Ncol": 0.3}


@dataclass
class CoreConfig:
    controller: str = "fta-mpc"
    rate_hz: float = 50.0
    theta_names: tuple[str, ...] = ESTIMABLE
    # MPC
    hp: int = 25
    # MPC move blocking (AdaptiveMPC's blocks): "auto" (mpc.auto_blocks: 8 free inputs at Hp 25,
    # 32 QP variables instead of 100, the MPC 2-3x cheaper, whole flights 15-20 % less CPU);
    # None, every step free (the unconstrained MPC is then the terminal LQR); or explicit
    # lengths. Measured in process, whole scenarios, every step free -> auto: rms path error
    # fault cases 1-4 0.1972/0.1963/0.1966/0.1915 -> 0.1954/0.1949/0.1948/0.1909 m; to within
    # 10 % Xu 4.18 -> 3.30 s, Xu 7.76 -> 7.08 s, Ac 0.74 -> 0.68 s, Zcol/Ncol 8.06 -> 6.14 s
    # (the jump detector: detected 2.40 -> 2.58 s); nominal 0.0378 -> 0.0397 m (+5.0 %),
    # passive-xu 0.0477 -> 0.0483 m; stability 1-3's final output error 0.335/0.161/0.161 ->
    # 0.306/0.167/0.170 (their criterion: 0.5)
    blocks: tuple[int, ...] | str | None = "auto"
    q_weights: tuple[float, ...] | None = None
    r_weights: tuple[float, ...] | None = None
    # the gain of the MPC's offset-free disturbance estimate on the horizontal velocities' rows
    # in nominal flight (mpc.disturbance_gains, MPC_DIST_GAIN_XY; the other rows, and every row
    # while a fault is suspected or in force, keep the default): lower is smoother cyclics (the
    # estimated velocities' noise passes into the target at this gain) but a slower answer to a
    # model error before it is identified (held low through fault-case-1-wind, the vehicle left
    # the path by 4.1 m); tests/bench/bench_smoothness.py and the fault-case scenarios measure
    # both (SMOOTH_DISTURBANCE_GAIN_XY: the smooth setting, opt-in; see there)
    disturbance_gain_xy: float = DEFAULT_DISTURBANCE_GAIN
    max_iter: int = 400
    time_limit_s: float = 1e10  # wall clock: off in lockstep (results must not depend on load)
    # rebuild the prediction model when theta has moved by more than adapt_tol sigma and more
    # than ADAPT_FLOOR (changes below it move the prediction by less than the noise)
    adapt_tol: float = 0.5
    # ... and, when adapt_move_tol > 0, only when that would move the first move by more than
    # it (in the [-1, 1] units of the inputs, predicted from the MPC's sensitivities at the last
    # solve's data: AdaptiveMPC.first_move_change); else the update waits until the change adds
    # up to it. Off (0) by default: at 1e-3 (OSQP's own tolerance; the first move is within
    # 7e-4 of the exact QP's, median) it skipped 14-43 % of the updates of fault cases 1-4 and
    # changed nothing in their table, but the gate costs what it saves (fault case 1: 15.03 s
    # CPU off, 15.08 s at 1e-3), and a sensitivity build (2.7-4.8 ms, twice a flight) is longer
    # than the 2.5 ms period at x8 real time. Larger tolerances slowed the identification: fault
    # case 1's Xu within 10 % after 3.3 s off and at 1e-3, 8.2 s at 2e-3, 11.4 s at 5e-3
    # (probably as the MPC's disturbance estimate takes up a stale model's error, and the plan
    # then excites the fault less)
    adapt_move_tol: float = 0.0
    # the MPC's terminal cost kept while the model stays within this fraction of each
    # parameter's size of the one whose DARE it solves (AdaptiveMPC.terminal_radius; 0: solved
    # on every update). At 0.1 the kept cost is within 7 % of the exact one and its gain
    # stabilises (tests/test_mpc.py); fault cases 1-4, nominal, passive-xu and stability 1-3
    # flew the same to 1e-4 m of rms path error, the same detection and convergence times,
    # and a model update's median went from 0.71 to 0.57 ms of CPU (the warm Riccati solve
    # 0.28 -> 0.05 ms median; 30 s of fault case 1, blocks auto)
    terminal_radius: float = 0.1
    # Fault monitor
    fault_k_sigma: float = 3.0
    fault_hold_s: float = 0.5
    inflate_on_fault: float = 50.0
    # Probing
    probe: bool = True
    # per input, of the [-1, 1] travel: with the guidance on filtered positions the commands no
    # longer carry the position noise, and 0.03 then took fault case 1's Xu 11.5 s (0.05: 8.4 s)
    probe_amp: float = 0.05
    probe_hold_s: float = 15.0
    # ... but not while roll or pitch (the estimate's) is beyond this (rad; inf: no limit): a
    # vehicle near its limit has no room for the kicks. The margins cell fault case 1 at 3 m/s
    # (the oracle survives Xu 2.5, fails 2.56): fta-mpc had Xu at 2.50 (sd under probe_sigma),
    # but the fault in force kept the probe on while the pitch swung +-45 deg on the unstable u
    # mode, and it crashed at 44.6 s; probing off, it completes. At 15 deg it completes (20
    # deg: crashes at 56.9 s), and of the full wind sweep's 20 shortfalls flown again at the
    # oracle's margin 7 now survive (all Xu steps in fault case 1; none did before). Fault
    # cases 1-4 fly as before but case 2's maximum path error (0.174 -> 0.169 m; its Xu within
    # 10 % after 7.76 s instead of 7.72); the full detection campaign scores the same
    probe_max_tilt_rad: float = 0.26
    # ... and while a parameter's standard deviation exceeds this (model units)
    probe_sigma: dict[str, float] = field(default_factory=lambda: dict(PROBE_SIGMA))
    # Found airborne (the core's first cycle not landed: the stability flights, an autopilot
    # restarted in the air) the vehicle's state is unknown: the filter's state belief starts
    # wide (JointEKF.open_states, AIRBORNE_STATE_P0) instead of at rest's, and its first updates
    # set what the sensors measure. From rest's belief (the unmeasured yaw damper known to 0.01
    # rad/s) stability-1 (rfb -1 at t = 0) explained the damper's transient by Ncol: 3 -> 1.2 in
    # 0.5 s, a false FAULT Ncol at 0.68 s, Ncol 2.52 at the end; wide, no report and Ncol 3.04
    # at the end, final output errors 0.306 / 0.168 / 0.170 -> 0.174 / 0.175 / 0.174
    # (stability 1 / 2 / 3). A vehicle starting on the ground is landed then: unchanged
    airborne_start_wide: bool = True
    # parameter random-walk noise (JointEKF's q_theta), overriding its defaults per name
    q_theta: dict[str, float] = field(default_factory=lambda: dict(CORE_THETA_NOISE))
    # the joint filter's state process noise, 13 spectral densities in model units (JointEKF's
    # q_x; None: its DEFAULT_STATE_NOISE; CORE_STATE_NOISE: quieter velocities, see there)
    q_x: tuple[float, ...] | None = None
    # Innovation gate (off by default): a measurement whose NIS exceeds gate_nis is not fused,
    # unless gate_max_rejects in a row were not (then it is, and theta's covariance is opened).
    # chi-square(8) at 1 - 1e-6 is 45. Off, because a large fault (Ac -> 5) makes innovations of
    # that size for a few cycles, and those are exactly the ones the filter must fuse.
    gate_nis: float | None = None
    gate_max_rejects: int = 10
    # Sensor faults (autopilot.nav_check): while the navigation channels disagree with each
    # other kinematically, the parameters are held (a sensor bias is not a changed derivative)
    nav_check: bool = True
    # ... and while its test is on its way to flagging (the window's mean NIS above
    # sensor_pending_ratio of its bound), the fault monitor raises nothing (FaultMonitor.update's
    # defer), for at most sensor_pending_max_s: a 1 m/s bias on u opened Xu within 0.04 s (the
    # innovation test) and the monitor raised FAULT Xu 0.5 s after the onset, 0.02-0.1 s before
    # the check flagged (sensor-bias-u at 1 m/s of bias, seeds 1-3; over MAVLink, the soak's seed
    # 23). The check's mean crosses 0.6 of its bound 0.16-0.22 s before it flags; in the
    # fault-case table's flights (calm and windy) it never exceeded 0.51 of it. inf: off
    sensor_pending_ratio: float = 0.6
    sensor_pending_max_s: float = 1.0
    # A reading identified faulty is corrected (or dropped) (autopilot.nav_check); from
    # sensor_settle_s after that, while the check's window is below sensor_pending_ratio of
    # its bound, the parameters are learnt and judged again (FlightCore._sensors_held)
    sensor_settle_s: float = 2.0
    # ... until the fault goes: the reading is trusted again once the check run on the raw
    # readings has agreed for sensor_rearm_s (NavCheck's rearm_s), so a later sensor fault, on
    # it or another reading, is found and flown through as the first was. Before, a reading
    # found faulty stayed so for good: over MAVLink (bench_soak.py --seed 23) only the first
    # sensor fault was reported, the later N/E freezes neither named nor flown through.
    # None: for good
    sensor_rearm_s: float | None = 1.0
    # At arming, a parameter in fault starts the flight from its nominal value (its variance
    # widened as before, so a fault still there is found again) instead of from the last
    # flight's faulted estimate: a vehicle is re-armed after a landing, most often repaired,
    # and a faulted estimate carried into a sound vehicle's take-off is read against the data
    # as other faults. The full detection campaign (bench_detection.py --size full --seed 13):
    # chain c12's windy nominal mission after a calm Xu 1.88 fault mission raised 3 false
    # reports (Xu, Zcol, Xu) with it off, none with it on; the other 80 missions' reports the
    # same (a fault still there is found again: kept on, Xu is re-reported 5.02 s after the
    # onset, 5.08 without). ArduPilot's and PX4's estimators re-learn what they can on each
    # flight likewise: EKF3 zeroes the wind states' learning on the ground and re-initialises
    # them when it starts again, and redoes the in-flight magnetic field initialisation for
    # each take-off (NavEKF3_core::setWindMagStateLearningMode); PX4's EKF2 resets the wind to
    # zero with its initial variance (Ekf::resetWindToZero, resetWindCov) when wind
    # estimation starts. False: the last flight's estimate, widened (FlightCore.arm)
    arm_reanchor: bool = True
    # ... and the wind likewise (the two estimators' resets above): at arming it starts again
    # from zero with its prior covariance (DEFAULT_WIND_P0), as a fresh core's. Off (the
    # last flight's wind, widened to at least the prior), the wind estimate converged after
    # the take-off from the last flight's air to this one's, and the gust measure
    # (FlightCore.gustiness) counted that convergence as gusts: the full campaign's chain c33
    # (a calm Xu 2.15 fault at 0.68 m/s after a mission in 3.7 m/s of wind, its estimate
    # 4.5 m/s at the landing) measured 1.65 ft/s at the fault, 20 s after the take-off in
    # calm air (the same mission flown first: 0.33), so the wind was held softly and traded
    # with Xu at the low airspeed: 1.84-2.03 from 50 s after the onset, never within 10 %
    # to the end (the same mission first: 2.11-2.17)
    arm_wind_zero: bool = True
    # Wind: the joint filter estimates the NED wind (three random-walk states) and its model's
    # aerodynamics act on the air-relative velocity, as the plant's do; off, the filter has no
    # wind and explains a wind by changed derivatives (false faults in wind)
    wind_states: bool = True
    # the wind's random-walk spectral density, (ft/s)^2/s, north east down (None: JointEKF's)
    q_wind: tuple[float, float, float] | None = None
    # While a fault is being identified the wind that could explain it is held: when a
    # parameter is opened (suspected or raised, FlightCore._open), the wind on its
    # WIND_HOLD_AXES (Xu and the others: north and east; Zcol, Ncol: down) goes back to its
    # belief wind_rollback_s before (what it took of the fault before it was seen is undone),
    # its covariance scaled by wind_hold_p_scale, and for wind_hold_s (renewed while the fault
    # is in force, wind_hold_while_active) its random walk by wind_hold_scale. A fault is a
    # fast change of the dynamics, the wind a slow one, and at low speed the two are nearly
    # interchangeable (u' = Xu (u - wind): with u nearly steady, an Xu error looks like a
    # wind). Released 10 s after the opening instead, the wind and Xu trade in calm air and Xu
    # drifts off (fault case 1: 2.32 for 3.0 at the end, case 2: 1.82 for 2.5); renewed, a
    # turbulent wind is not followed and its gusts bias the faulted parameter by about 10 %
    # (fault case 1 in 3 m/s from the west, 0.5 m/s turbulence: Xu 3.37 at 30 s; released
    # after 10 s: 3.19).
    wind_hold_s: float = 30.0
    wind_hold_scale: float = 0.0
    wind_rollback_s: float = 3.0
    # ... to its mean belief over this long before then (0: one sample, which in calm air is
    # up to 0.1 m/s off: the short campaign's calm Xu 1.53 after a windy mission, chain c10,
    # within 10 % after 18.5 s from one sample, 1.4 / 1.1 / 1.3 s from the 1 / 2 / 3 s mean)
    wind_rollback_avg_s: float = 2.0
    wind_hold_p_scale: float = 0.01
    wind_hold_while_active: bool = True
    # ... but in gusty air (FlightCore.gustiness above wind_gust_fps when the hold begins, as
    # it was wind_rollback_s before; inf: never) the held wind's random walk is scaled by
    # wind_hold_gust_scale instead. Held hard, the gusts it no longer follows are read as the
    # fault's size and as other faults: fault-case-xu-wind's Xu ended 1.26 for 1.0 (within 10 %
    # after 0.3 s and staying, with 0.05), and fault case 1 at 3 m/s in 3 m/s from the right
    # with 0.5 m/s of turbulence crashed at Xu 2.0 (the oracle flies it; with 0.05 fta-mpc
    # does too, 0.74 m from the path at most). Held softly in calm air, a few cm/s of wind
    # error at low speed is an Xu error of 10 % (fault case 2 with 0.02: 2.23 for 2.5): the
    # calm-air estimate's gustiness is 0.3-0.5 ft/s. 0.6, not 0.8: the campaign's Xu 2.12 at
    # 0.76 m/s in 0.7 m/s of turbulence (chain c06) measured 0.71; held hard, Xu swung from
    # 2.1 to 0.1 and it crashed (the oracle flies it); held softly, it completes. Its Xu
    # within 10 % after (s), wind_hold_gust_scale 0.05 / 0.1 / 0.15 / 0.2: never (2.28-2.41
    # for 2.12) / 10.0 / 9.1 / 8.6; fault-case-1-wind's: never (3.38 for 3) / 24.2 / 21.0 /
    # 18.0; fault-case-xu-wind's 0.32 at each
    wind_gust_fps: float = 0.6
    # The gust measure counts the wind estimate's convergence after take-off as gusts (4.5
    # ft/s in nominal-wind, 1.3 at 60 s; fault-case-xu-wind's 1.3 at its fault is all of it).
    # A change over which the wind's variance fell by more than this ratio is not counted
    # (inf: off). At 4 nominal-wind reads 0.3-0.5 in its first 5 s, but fault-case-xu-wind
    # then holds hard and its Xu ends 1.17 for 1.0 (within 10 % after 0.3 s with it off)
    gust_converging_ratio: float = math.inf
    wind_hold_gust_scale: float = 0.15
    # ... graded between calm and gusty air (FlightCore.held_wind_scale): from 0 at this
    # gustiness to wind_hold_gust_scale at wind_gust_fps, in proportion to the gust power above
    # it (at or above wind_gust_fps: the step there). The two airs overlap on the measure
    # (nominal missions, 10th-90th percentile and max, 0.5-3 m/s: calm 0.26-0.45, max 0.53;
    # 2 m/s of wind with 0.25 m/s of turbulence 0.35-0.62; with 0.5 m/s 0.47-0.75), and a
    # step put the full campaign's c34 (Xu 1.78 at 1.63 m/s in 1 m/s of wind with 0.44 m/s
    # of turbulence: 0.57) on the calm side: held hard, Xu slid from 1.8 to -3 with the gusts
    # and it crashed (the oracle completes; graded, 0.12: completed, Xu within 10 % in 7 s).
    # So did c24 (Alon 0.022 at 0.58 m/s in 3.1 m/s with 0.6): a false Xu 22 s into the
    # fault; graded, Alon alone. The full campaign (seed 13): precision 98 -> 100 %, no
    # crash the oracle survives
    wind_gust_calm_fps: float = 0.45
    # A parameter outside the monitor's one-parameter band is opened (inflated, probed, the
    # wind axes that could explain it held) at once, not half a second later when the
    # monitor's hold confirms it (fault case 1 in that cross wind crashed in that half second)
    open_on_suspicion: bool = True
    # ... and so is every parameter of a hypothesis the monitor finds significant (its hold
    # running), not only one outside its own band: correlated parameters are then told apart
    # by the filter before the monitor decides. The short campaign's c08 (Alon 0.169 at 31 s,
    # 2.55 m/s, 2.4 m/s of wind): the filter put the change on Ac first, only Ac was opened,
    # and FAULT Ac came at 31.6 s, Alon 3.4 s later (a second fault waits hold_more_s); with
    # this, Alon alone at 31.6 s. Short campaign (seed 13): precision 94 -> 100 %, max delay
    # 4.0 -> 2.2 s; fault-case table the same but case 3's Ac/Alon within 10 % 0.90/2.02 ->
    # 1.20/2.20 s
    suspect_pending: bool = True
    # the H-infinity controller's crossovers (autopilot.hinf.LoopShape) scaled by this: the
    # report flies a slower design beside the default (1.0)
    hinf_bandwidth: float = 1.0
    # A jump of the parameters found from the innovations (autopilot.jump_glr: Willsky and
    # Jones' likelihood ratio on the joint filter's own signatures), for these fault
    # hypotheses (FaultMonitor's names: "col", "Xu", ...; empty: off): the filter's belief is
    # moved to where the jump puts it (the parameters, and the wind and states that had taken
    # it up; for jump_params_only, the parameters), and the monitor then decides what is
    # reported. The random walks are slow, so
    # without it the collective's 95 % loss was explained by a vertical wind and Zcol crept
    # after it for minutes.
    jump_hypotheses: tuple[str, ...] = ("col", "Xu")
    # ... and the explanations they must beat (a jump is applied only when its likelihood
    # ratio is the largest): other parameters, and a step of the wind on each axis ("wind_n",
    # "wind_e", "wind_d": a gust, which the filter does not follow while the wind is held)
    jump_competitors: tuple[str, ...] = ("Xu", "Ac", "Alon", "wind_n", "wind_e", "wind_d")
    jump_threshold: float = 30.0  # on the likelihood ratio (chi-square, one dof)
    jump_window_s: float = 3.0  # onsets tried this far back, every jump_spacing_s
    jump_spacing_s: float = 0.25
    # A fault found by a jump has its wind and its size separated already: its wind axes are
    # held softly, their random walk scaled by jump_wind_scale instead of wind_hold_scale, and
    # not rolled back. Held (0), the gusts the wind no longer follows are read as changes of
    # the fault's size (a 50 % collective loss in 3 m/s of wind with 0.5 m/s of turbulence
    # ended 28 % off); free (1), in calm air the vertical wind and the loss trade slowly at a
    # steady collective (fault case 4 ended 14 % off after 400 s; 0.1: within 10 % only after
    # 51 s; 0.02: after 8 s, and fault-case-4-wind's within 0.9 s)
    jump_wind_scale: float = 0.02
    # the hypotheses among jump_hypotheses whose jump moves their parameters only, not the
    # states, and whose wind is rolled back and held hard, as a suspicion's (_open). On little
    # information the jump's linear signature puts the states where they are not: fault case
    # 1's Xu jump at nearly zero airspeed moved the u estimate by 5 of its sigmas, and the
    # measurements pulling it back pulled Xu with it (2.6 -> 1.9 for 3.0). Tried and worse
    # there: only opening the parameter instead of moving it (reported 4.3 s after the onset,
    # the estimate 20 % low at 13 s), or inflating it after the jump (Xu swung to -3.7)
    jump_params_only: tuple[str, ...] = ("Xu",)
    # per hypothesis, how long its jump must stay the significant best before it is applied
    # (JumpGLR's confirm_s: at the first crossing the size is the one the noise favoured; fault
    # case 1's Xu: 5.7 then, for 3.0), and the monitor's hold counts from the first crossing
    # (FaultMonitor.evidence). Fault case 1 (Xu -> 3 at 5 s, in the vertical climb at nearly
    # zero airspeed): the jump at 7.38 s, 2.64; reported 2.38 s after the onset instead of 3.76
    # (the filter alone crept to the band at 8.1 s), Xu within 10 % after 8.2 s instead of 4.1
    # (the jump leaves it 12-18 % low until the circle's airspeed informs it), rms path error
    # 0.1985 m instead of 0.1975 (confirmed 0.3 s or 0.7 s: 11.8 and 11.5 s; but see
    # jump_var_rel). A jump of a hypothesis the filter has opened already (suspected, or in force)
    # is not applied: fault case 2's Xu (at cruise) is found by the filter in 1.1 s, and its
    # jump, 4.6 for 2.5, took the estimate's convergence from 7.8 to 9.5 s
    jump_confirm_s: dict[str, float] = field(default_factory=lambda: {"Xu": 0.5})
    # a jump_params_only jump's size variance at least (jump_var_rel nu)^2: the bank's 1 / b
    # is too small where the linear signature is wrong (fault case 1: u diverges, the size
    # wanders 6.2 -> 1.6 while confirmed, sd 1.1 -> 0.3), and the filter crept off a wrong
    # size for 10 s. Fault case 1's Xu within 10 % after (s), jump_confirm_s 0/0.3/0.5/0.7/1:
    # no floor 11.7/11.8/2.3/11.6/11.6; 0.25: 6.4/7.8/8.1/8.6/11.3; 0.35: 7.8/8.1/8.1/8.3/8.2
    # (detected 2.3-2.8 s, as without); 0.5: 7.9-8.2, detected 2.8-5.1 s after the onset
    jump_var_rel: float = 0.35
    # Active diagnosis: while the jump bank's leading reportable hypothesis (JumpGLR.leading,
    # the one no competitor explains as well) has a lambda above jump_probe[name], well below
    # jump_threshold, its inputs (JUMP_PROBE_INPUTS) are probed for jump_probe_hold_s. In
    # this linear model the collective's loss of effectiveness acts on the collective's
    # deviation from trim only, so in steady flight it hardly shows: the full detection
    # campaign's c05 mission 3 (0.51 at 1.07 m/s, 0.6 m/s of turbulence) had lambda 10 a
    # second after the onset and 12 for the next two, and was reported 8.4 s after it. Over
    # the same campaign's nominal missions the collective's leading lambda reached 14 at most
    # (above 10 in 7 of 81 missions): the probe then runs a few seconds for nothing. With the
    # probe at 0.05 / 0.1 / 0.15 of the travel, c05 was reported 4.7 / 3.1 / 2.7 s after the
    # onset (a trigger at 6 instead of 10: 3.1 at 0.1); at 0.15 the full campaign's maximum
    # delay is 3.0 s (from 8.4; c02's 3.4 -> 2.0), Zcol and Ncol within 10 % in 10 s in 8 of 8
    # (from 7), precision and recall as before (100 %), no false report; fault case 4 is
    # reported after 1.98 s instead of 2.72, Zcol within 10 % after 7.3 s instead of 8.1, rms
    # path error 0.048 -> 0.047 m; fault cases 1-3 fly as before (the probe never runs there).
    # At 0.15 its sines change the collective by at most 0.008 of the travel a cycle
    jump_probe: dict[str, float] = field(default_factory=lambda: {"col": 10.0})
    jump_probe_hold_s: float = 3.0
    jump_probe_amp: float = 0.15  # (probe_amp's sines, this amplitude)
    # Xu opened (FlightCore._open: inflated, probed, its wind held) from the u channel's
    # innovations (autopilot.innovation_test: the signed sum of the last innovation_window
    # normalised u innovations over sqrt(window), |z| above innovation_threshold), when Xu
    # is not in force and was not opened in the last OPEN_AGAIN_S. The monitor's band opens
    # it only when the random walk has taken the step up: fault case 2 at 1 m/s 0.18 s after
    # the step, and with the Xu pole at about +2.8 rad/s u has run too far by then (the oracle
    # told the truth 0.1 s late survives Xu 2.8125, 0.2 s late it does not). With window 4
    # the test fired 0.06-0.08 s after the step; with 2, 0.04 s (the first two updates after
    # it, at 2.3 and 2.9 sigma, 1 m/s, Xu 3.0). On (window 4, no innovation_open_sd), against
    # off: the margins cell
    # fault case 2 at 1 m/s survives Xu 2.8125 (fails 2.875; off 2.75 / 2.8125; the oracle
    # 3.3125: 85 %), at 2 m/s 1.75 (fails 1.8125; off 1.6875 / 1.75; oracle 1.9375: 90 %); the
    # shipped fault cases 1-4, nominal, nominal-wind, fault-case-xu-wind, fault-case-1-wind
    # and sensor-bias-u flew with the same detections, identifications and reports, rms path
    # within 1e-4 m (sensor-bias-u 0.402 -> 0.397 m); the short detection campaign (seed 13) kept
    # precision and recall 100 %, no false report, delays median / max 0.8 / 1.3 -> 0.7 /
    # 1.3 s. Window 2 and innovation_open_sd 1.5 (below) take both cells past 90 %
    innovation_open: bool = True
    innovation_window: int = 2
    innovation_threshold: float = 3.5
    # ... while the estimated airspeed along the body x axis is at least this (ft/s): the u
    # innovation an Xu step makes grows with it (u' = Xu (u - wind)), so below it a u step is
    # not Xu's to explain (a gust, a manoeuvre), and the jump bank finds a low-airspeed Xu
    # fault (fault case 1, in the vertical climb: opened by the test at 6.6 s, with u -0.2
    # ft/s, it was reported 2.42 s after the onset instead of 2.32)
    innovation_min_airspeed_fps: float = 1.0
    # ... and from this long after the core's first update on (s): a filter started with the
    # vehicle airborne and moving (the stability tests: u 6 ft/s at t = 0 against a belief at
    # rest) has innovations far from white in its first updates, and with
    # innovation_reupdate the test's opening at 0.02 s put that transient into Xu: a false
    # FAULT Xu in stability-2 (none with the re-update off, nor with the gates of 867deb6).
    # airborne_start_wide keeps that transient out too (either guard suffices; both are kept:
    # this one also covers an airborne start with the wide belief turned off). A vehicle
    # starting on the ground is landed then (the test not run)
    innovation_warmup_s: float = 2.0
    # ... with the bound innovation_gusty_threshold instead in gusty air: FlightCore.gustiness
    # above this (ft/s). A gust is a step of the u innovations' mean too: in
    # fault-case-xu-wind (0.5 m/s of turbulence) the bound of 3.5 opened Xu at 3.54 s (z 4.04,
    # gustiness 1.08), before the fault at 5 s, the wind was rolled back and held from then on,
    # and Xu ended 1.12 for 1.0 (never within 10 %; 1.00 without). The bound there was first a
    # gate (the test shut in gusty air: innovation_gusty_threshold 0), which left every Xu step
    # in turbulence to the monitor's band, 0.1-0.2 s late: the wind sweep's fault case 2 cells
    # that crash 1.2-1.3 s after the step where the oracle survives (below)
    innovation_max_gust_fps: float = 0.6
    innovation_gusty_threshold: float = 4.5
    # ... and in a horizontal wind estimate of at most this (ft/s; inf: any; the test shut
    # above it). It was 3.0: in chain c09 of the short detection campaign (seed 13; 0.59 m/s in
    # 3.7 m/s of wind with 0.6 m/s of turbulence) the test without it opened Xu falsely and 5
    # false reports followed. No longer: on 867deb6 the largest |z| of nominal double circles
    # in 2.5-5 m/s of wind with 0.5-1 m/s of turbulence at 0.5-3 m/s (six flights, seeds 1-2,
    # c09's own wind among them) was 3.28-3.47, and the short campaign with both gates off had
    # precision and recall 100 % and no false report, as with them on
    innovation_max_wind_fps: float = math.inf
    # ... and the Xu it opens has a standard deviation of at least this (model units, 1/s; 0:
    # the inflation alone): inflate_on_fault multiplies Xu's variance, and at cruise its sd is
    # about 0.04 before a step, so x50 gives 0.28, which the filter's updates take 0.26 s to
    # cross to an Xu of 3 (the margins cell fault case 2 at 1 m/s). FAST_XU_STATE_NOISE helped
    # that cell for this reason only: its noisier velocities leave Xu's sd at 0.083, and x500
    # then gives 1.9, so Xu is within 10 % 0.04 s after the opening. A floor on the opened sd
    # does that without the noise (fault case 1 and the collective's identification keep the
    # default's speed). Scaled as inflate_theta scales (its correlations kept). The margins
    # campaign's cells, fta-mpc survives / fails against the oracle's: fault case 2 at 1 m/s
    # 3.0625 / 3.125 against 3.25 / 3.375 (91-96 %; window 4 without the floor 2.8125 / 2.875,
    # with it 3.0 / 3.125; window 2 without it crashes at 3.0), at 2 m/s 1.8125 / 1.875 against
    # 1.875 / 2.0 (91-100 %; window 4: fails 1.8125 with or without the floor; window 2 alone
    # survives it): the floor is what 1 m/s needs, the 0.02-0.04 s the shorter window gains is
    # what 2 m/s needs. The shorter window also stopped the two false openings the window of 4
    # had in the shipped scenarios (fault-case-3 at 166 s, sensor-bias-u's bias): a small
    # lasting offset grows z as sqrt(window). The whole margins table (the report's campaign,
    # fault cases 1-4 at 0.25-3 m/s, fta-mpc and the oracle, refined to the line): every cell
    # at least 90 % (the lowest 0.90-1.25, case 1 at 3 m/s, as before). The fault-case table
    # (cases 1-4, nominal, nominal-wind, fault-case-xu-wind, fault-case-1-wind): the same
    # detections, identifications and reports, rms path within 2e-4 m (fault-case-4 0.1906 ->
    # 0.1908, fault-case-3 0.1954 -> 0.1953); sensor-bias-u 0.3968 -> 0.4024 m
    # (its false opening gone: as with the test off). The short detection campaign (seed 13):
    # precision and recall 100 %, no false report, delays 0.7 / 1.3 s, Xu within 10 % 3/3
    innovation_open_sd: float = 1.5
    # ... and its bound scaled CFAR-wise (InnovationStepTest's reference: by the rms of z over
    # about this many updates before, when above 1; 0: the fixed bound): in turbulence the u
    # innovations come in same-signed runs and z spreads wider than white noise, so the bound
    # widens with the air's own spread instead of the test being shut off in wind (the gates
    # above). In a wind an Xu step pushes hardest, u' = Xu (u - wind): fault case 1 at 1 m/s
    # in 3 m/s from behind with 0.5 m/s of turbulence, Xu -> 1.5 in the climb (9 ft/s of
    # airspeed), gated, was opened by the monitor's band 0.1 s after the step and crashed 1.3 s
    # after it (the oracle flies it); with the CFAR bound at 250 updates (5 s at 50 Hz) and
    # both gates off (inf) it completes (tests/test_scenario_wind.py), and the medium wind
    # sweep's 1 m/s cells go from 3 shortfalls of 6 to 2; the fault-case table is unchanged.
    # OFF by default: so set, the short detection campaign (seed 13) had 6 false reports in
    # chain c09's nominal mission (0.59 m/s in 3.7 m/s of wind, 0.6 m/s of turbulence: the
    # one the wind gate was made for), precision 71 % instead of 100 %: the spread of z there
    # is not what opens Xu falsely, a slow gust's run is (the bound needs the wind's own
    # evidence, e.g. the jump bank's wind hypotheses, not z's spread alone)
    innovation_reference: float = 0.0
    # ... and the update that fired it made again from its prior with Xu opened there, the
    # controller's model made from that estimate before this cycle's solve (True), instead of
    # Xu moving from the next update on and the model following after that cycle's command
    # (False, as before): the step is flown from the cycle the test finds it in, two cycles
    # sooner (one more filter update and one model update in that cycle). Why it matters: the
    # wind sweep's fault case 2 shortfalls are cells at the oracle's very edge, where the
    # oracle told the truth 1-3 cycles late crashes too (1.5 m/s calm, seed 2, Xu 2.5: told
    # one cycle late it crashes; 0.5 m/s in 2.5 m/s from 0 deg, seed 1, Xu 1.5: three), and
    # the test fires on the 2nd-4th update after the step. Of ten such cells (867deb6's
    # shortfalls), flown 60 s: the gated test saves none; the wind gate off, the gust bound
    # 4.5 and this, three; the test ungated at 3.5 and this, five (at fault-case-xu-wind's cost
    # above). The fault-case table (cases 1-4, nominal, nominal-wind, fault-case-xu-wind,
    # fault-case-1-wind, fault-case-4-wind, sensor-bias-u, sensor-freeze-n) is unchanged but
    # for the two windy Xu cases: fault-case-xu-wind found in 0.64 s for 0.68, rms path
    # 0.0532 -> 0.0525 m; fault-case-1-wind 0.80 s for 0.90, its Xu within 10 % after 15.3 s
    # for 18.0, max path 0.209 -> 0.162 m. The short detection campaign (seed 13): precision
    # and recall 100 %, no false report, delays 0.7 / 1.9 s, as before. The full report at
    # c59e20d (these three changes): the wind sweep's shortfalls 15 -> 11 of 216, the margins
    # table's case 2 at 2 and 3 m/s 1.75 -> 1.81 and 1.28 -> 1.31 (the oracle 1.88, 1.38), the
    # full detection campaign as before (precision and recall 100 %, no false report)
    innovation_reupdate: bool = True

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller {self.controller!r}: choose from {CONTROLLERS}")
        if isinstance(self.innovation_window, bool) or not isinstance(
                self.innovation_window, int) or self.innovation_window < 1:
            raise ValueError(f"innovation_window {self.innovation_window!r}: an integer >= 1")
        if not (math.isfinite(self.innovation_threshold) and self.innovation_threshold > 0):
            raise ValueError(f"innovation_threshold {self.innovation_threshold!r}: finite > 0")
        if not (math.isfinite(self.innovation_open_sd) and self.innovation_open_sd >= 0):
            raise ValueError(f"innovation_open_sd {self.innovation_open_sd!r}: finite >= 0")
        if not (math.isfinite(self.innovation_warmup_s) and self.innovation_warmup_s >= 0):
            raise ValueError(f"innovation_warmup_s {self.innovation_warmup_s!r}: finite >= 0")
        if not (math.isfinite(self.innovation_gusty_threshold)
                and self.innovation_gusty_threshold >= 0):
            raise ValueError(f"innovation_gusty_threshold {self.innovation_gusty_threshold!r}: "
                             "finite >= 0 (0: the test shut in gusty air)")
        if not (math.isfinite(self.innovation_reference) and self.innovation_reference >= 0):
            raise ValueError(f"innovation_reference {self.innovation_reference!r}: finite >= 0 "
                             "(0: off)")
        if not (self.sensor_pending_ratio > 0 and self.sensor_pending_max_s >= 0
                and math.isfinite(self.sensor_pending_max_s) and self.sensor_settle_s >= 0):
            raise ValueError(f"sensor_pending_ratio {self.sensor_pending_ratio!r}: > 0 (inf: "
                             f"off); sensor_pending_max_s {self.sensor_pending_max_s!r}: "
                             f"finite >= 0; sensor_settle_s {self.sensor_settle_s!r}: >= 0 "
                             "(inf: held for good)")
        r = self.sensor_rearm_s
        if r is not None and (isinstance(r, bool) or not isinstance(r, (int, float))
                              or not (math.isfinite(r) and r > 0)):
            raise ValueError(f"sensor_rearm_s {r!r}: finite > 0, or None (a reading found "
                             "faulty stays so for good)")
        bad = set(self.theta_names) - set(ESTIMABLE)
        if bad:
            raise ValueError(f"theta_names: {sorted(bad)} not estimable ({ESTIMABLE})")
        if any(not v > 0.0 for v in self.jump_probe.values()) or not (
                self.jump_probe_hold_s >= 0.0 and 0.0 <= self.jump_probe_amp <= 1.0):
            raise ValueError(f"jump_probe {self.jump_probe} (lambdas > 0), jump_probe_hold_s "
                             f"{self.jump_probe_hold_s} (>= 0), jump_probe_amp "
                             f"{self.jump_probe_amp} (0..1)")
        if not self.probe_max_tilt_rad > 0.0:
            raise ValueError(f"probe_max_tilt_rad {self.probe_max_tilt_rad!r}: > 0 (inf: no "
                             "limit)")

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz
