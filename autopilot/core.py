"""The flight core: one control cycle of the FTA-MPC, as a pure function of the measurement.

    Measurement -> JointEKF -> StateEstimate -> FaultMonitor -> FaultReport
    Guidance -> Setpoint -> AdaptiveMPC (model from theta) -> (+ probing) -> ActuatorCommand

No sockets, no clocks: time comes in with the measurement. The vehicle process (MAVLink) and
the in-process scenarios both drive ``FlightCore.step``.

Controllers (CTRL_TYPE):

- ``fta-mpc``: the dissertation's system. The MPC's prediction model is rebuilt from the joint
  EKF's parameter estimates (pushed into the same OSQP problem) whenever they have moved by more
  than ``adapt_tol`` of their standard deviation (or 0.1 % of their value): a new model costs a
  Riccati solve, an unchanged one nothing.
- ``mpc``: the same MPC on the nominal model (the dissertation's "standard MPC").
- ``baseline``: the LQR-with-integral-action comparison controller (autopilot.baseline).
- ``hinf``: the dissertation's comparison controller, H-infinity loop shaping on the nominal
  model (autopilot.hinf).
- ``oracle``: the MPC and the filter given the true faulted parameters at the fault instant
  (``set_oracle``): the reference for how good adaptation can be. Scenarios only.

Whatever the controller, the joint EKF runs and the fault monitor watches its parameters. The
filter estimates the wind too (``CoreConfig.wind_states``, three NED random-walk states; the
model's aerodynamics act on the air-relative velocity, as the plant's do), so that a wind is not
read as a fault; the MPC's offset-free disturbance estimate absorbs the wind's steady force.
When a parameter leaves the monitor's one-parameter band (suspected) or the monitor raises it,
the parameter's covariance is inflated (so the filter follows a large step at once instead of
creeping towards it), the probing signal is switched on, and the wind that could explain the
change is held while it is identified (``CoreConfig.wind_hold_s``). The collective's loss of
effectiveness is one parameter while it is in force: Zcol and Ncol keep their nominal ratio
(``JointEKF.constrain_theta``) and their noise is relative to their value (``COL``).
A sudden loss of the collective is found from the heave and yaw innovations it leaves
(``CoreConfig.jump_hypotheses``, autopilot.jump_glr: a likelihood ratio on the filter's own
jump signatures), and the filter's belief is moved to where the jump puts it at once.

Persistent excitation (the dissertation's future work): a small multi-sine, bounded by
``probe_amp`` per input, added to the MPC's move while a fault is suspected or active and for
``probe_hold_s`` after, so that the parameters that only show in rarely-excited states (Ac through
the stabilizer bar, Zcol and Ncol through the collective) can be identified.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from autopilot.baseline import BaselineController
from autopilot.estimation import DEFAULT_STATE_NOISE, DEFAULT_THETA_P0, DEFAULT_WIND_P0, JointEKF
from autopilot.estimation.joint import MEAS_INDEX
from autopilot.fault_monitor import FaultMonitor
from autopilot.hinf import HinfController, LoopShape
from autopilot.jump_glr import Jump, JumpGLR, directions_for
from autopilot.lib.frames import body_to_ned
from autopilot.lib.model import ESTIMABLE, NU, NX, R50Params, system_matrices
from autopilot.lib.units import FT_TO_M
from autopilot.messages import ActuatorCommand, FaultReport, Measurement, Setpoint, StateEstimate
from autopilot.mpc import (
    DEFAULT_DISTURBANCE_GAIN,
    AdaptiveMPC,
    MPCResult,
    disturbance_gains,
)
from autopilot.nav_check import NavCheck, NavHealth

CONTROLLERS = ("fta-mpc", "mpc", "baseline", "oracle", "hinf")

# Probing multi-sine: per input, (frequency Hz, relative amplitude) pairs, incommensurate.
PROBE_SINES = (
    ((0.37, 0.6), (1.13, 0.4)),  # d_lat
    ((0.29, 0.6), (0.83, 0.4)),  # d_lon: excites a, c (Ac, Alon) and u (Xu)
    ((0.41, 0.5), (1.31, 0.5)),  # d_ped
    ((0.23, 0.6), (0.71, 0.4)),  # d_col: Zcol, Ncol
)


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
    # both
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
    # ... and while a parameter's standard deviation exceeds this (model units)
    probe_sigma: dict[str, float] = field(default_factory=lambda: dict(PROBE_SIGMA))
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
    # A parameter outside the monitor's one-parameter band is opened (inflated, probed, the
    # wind axes that could explain it held) at once, not half a second later when the
    # monitor's hold confirms it (fault case 1 in that cross wind crashed in that half second)
    open_on_suspicion: bool = True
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

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller {self.controller!r}: choose from {CONTROLLERS}")
        bad = set(self.theta_names) - set(ESTIMABLE)
        if bad:
            raise ValueError(f"theta_names: {sorted(bad)} not estimable ({ESTIMABLE})")

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class CycleOutput:
    t_s: float
    command: ActuatorCommand
    estimate: StateEstimate
    setpoint: Setpoint
    mpc: MPCResult | None
    fault_events: tuple[FaultReport, ...]
    controller: str  # the controller that produced the command this cycle
    probing: bool
    nav: NavHealth | None = None  # the sensors' kinematic consistency (None: check off)


SOLVE_TIMES_KEPT = 3000  # one minute at 50 Hz

# FlightCore.step's lead_s: at most this far ahead (a longer delay is a late cycle, not a
# delay to predict across), in RK4 sub-steps of at most LEAD_STEP_S
LEAD_MAX_S = 0.1
LEAD_STEP_S = 0.01


def predict_ahead(x: np.ndarray, u: np.ndarray, A: np.ndarray, B: np.ndarray,
                  dt_s: float) -> np.ndarray:
    """The state dt_s later under x' = A x + B u with u held (RK4, sub-steps of at most
    LEAD_STEP_S): where the vehicle will be when a command computed now takes effect."""
    n = max(1, math.ceil(dt_s / LEAD_STEP_S - 1e-9))
    h = dt_s / n
    bu = B @ np.asarray(u, dtype=float)
    x = np.array(x, dtype=float)
    for _ in range(n):
        k1 = A @ x + bu
        k2 = A @ (x + 0.5 * h * k1) + bu
        k3 = A @ (x + 0.5 * h * k2) + bu
        k4 = A @ (x + h * k3) + bu
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


@dataclass
class CoreStats:
    cycles: int = 0
    model_updates: int = 0
    model_skips: int = 0  # past adapt_tol, but not moving the first move (adapt_move_tol)
    mpc_fallbacks: int = 0
    handovers: int = 0
    gated: int = 0
    # the last SOLVE_TIMES_KEPT solve times only: a list of every one grew by 32 bytes a cycle
    # (7 MB per simulated hour in the soak, tests/bench/bench_soak.py)
    solve_time_s: deque[float] = field(default_factory=lambda: deque(maxlen=SOLVE_TIMES_KEPT))


class FlightCore:
    """Joint EKF + fault monitor + (adaptive) MPC for one vehicle."""

    def __init__(self, nominal: R50Params, config: CoreConfig | None = None) -> None:
        self.nominal = nominal
        self.config = cfg = config or CoreConfig()
        names = cfg.theta_names
        q_theta = {n: q for n, q in cfg.q_theta.items() if n in names}
        self.ekf = JointEKF(nominal, theta_names=names, q_theta=q_theta, wind=cfg.wind_states,
                            q_wind=cfg.q_wind if cfg.wind_states else None,
                            q_x=None if cfg.q_x is None else np.asarray(cfg.q_x, dtype=float))
        mpc_kw: dict[str, Any] = {}
        if cfg.q_weights is not None:
            mpc_kw["q_weights"] = cfg.q_weights
        if cfg.r_weights is not None:
            mpc_kw["r_weights"] = cfg.r_weights
        self.mpc = AdaptiveMPC(nominal, dt=cfg.dt, hp=cfg.hp, max_iter=cfg.max_iter,
                               time_limit_s=cfg.time_limit_s, blocks=cfg.blocks,
                               terminal_radius=cfg.terminal_radius,
                               disturbance_gain=disturbance_gains(cfg.disturbance_gain_xy),
                               **mpc_kw)
        self._d_gain = (cfg.disturbance_gain_xy, self.mpc.disturbance_gain)  # (_disturbance_gain)
        self.baseline = BaselineController(nominal, dt=cfg.dt)
        self.hinf = HinfController(nominal, dt=cfg.dt,
                                   shape=LoopShape().scaled(cfg.hinf_bandwidth))
        self.monitor = FaultMonitor({n: getattr(nominal, n) for n in names},
                                    k_sigma=cfg.fault_k_sigma, hold_s=cfg.fault_hold_s)
        self.nav = NavCheck() if cfg.nav_check else None
        self.jump = self._jump_bank()
        # the parameters the bank's jumps move (a fault of theirs in force does not stop it;
        # a jump_params_only hypothesis's does, as any other fault's: its size is then the
        # filter's to refine, and with its wind held hard the gusts would look like jumps)
        self._jump_params = {p for h, d in self.monitor.hypotheses
                             if h in cfg.jump_hypotheses and h not in cfg.jump_params_only
                             for p in d}
        self._jumped: dict[str, float] = {}  # parameter -> when a jump opened it (its fault's)
        self.jumps: list[Jump] = []  # the jumps applied, in order
        self.stats = CoreStats()
        self.u_prev = np.zeros(NU)
        self.t_prev: float | None = None
        self.mpc_theta = nominal.theta(names)
        self._adapt_floor = [ADAPT_FLOOR[n] for n in names]
        # this cycle's estimate's theta and standard deviations as plain floats (the gates
        # read five of each: numpy's call overhead would be most of their cost)
        self._floats: tuple[StateEstimate | None, list[float], list[float]] = (None, [], [])
        self._probe_w = [[(2.0 * math.pi * f, a) for f, a in sines] for sines in PROBE_SINES]
        self.oracle: R50Params | None = None
        self.handed_over = False
        self.first_fault_s: float | None = None
        self.faults_raised: list[str] = []  # parameters the monitor raised, in order
        self.first_sensor_fault_s: float | None = None  # the sensors first disagreed
        self.sensor_fault: tuple[str, str, float] | None = None  # (reading, mode, t) found
        self._theta_hist: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self._probe_until = -math.inf
        self._rejected_run = 0
        self._last_used = cfg.controller
        self._q_wind = self.ekf.wind_noise() if cfg.wind_states else np.zeros(0)
        self._wind_hold_until = [-math.inf] * 3  # north, east, down
        self._wind_held: tuple[bool, ...] = (False, False, False)
        self._wind_soft = [False] * 3  # a held axis held softly (CoreConfig.jump_wind_scale)
        self._wind_soft_in_force: tuple[bool, ...] = (False, False, False)
        # the air's gustiness as the free wind estimate shows it (GUST_SAMPLE_S increments of
        # the horizontal wind, their mean square over GUST_TAU_S, (ft/s)^2), sampled with time
        self._gust_ms = 0.0
        self._gust_last: tuple[float, np.ndarray, float] | None = None  # (t, wind, its var)
        self._gust_hist: deque[tuple[float, float]] = deque()
        self._wind_gusty = [False] * 3  # a held axis held in gusty air (wind_hold_gust_scale)
        self._wind_gusty_in_force: tuple[bool, ...] = (False, False, False)
        self._col = [n for n in COL if n in names]
        self._col_nominal = {n: getattr(nominal, n) for n in self._col}
        self._col_noise = False  # the relative effectiveness noise in force
        self._col_q0: dict[str, float] = {}  # ... and the noise it replaced
        self._opened: dict[str, float] = {}  # parameter -> when it was last opened (_open)
        self._suspected: set[str] = set()
        self._wind_hist: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self._lead_cache: tuple[R50Params, np.ndarray, np.ndarray] | None = None

    def _jump_bank(self) -> JumpGLR | None:
        cfg = self.config
        if not cfg.jump_hypotheses or cfg.controller == "oracle":
            return None
        mon = self.monitor
        wind_axes = ("wind_n", "wind_e", "wind_d") if cfg.wind_states else ()
        # a name that is no hypothesis at all is an error; one whose parameters this filter
        # does not estimate (EST_ chose fewer, or no wind states) is simply not tested
        every = set(ESTIMABLE) | {"col", "wind_n", "wind_e", "wind_d"}
        unknown = (set(cfg.jump_hypotheses) | set(cfg.jump_competitors) |
                   set(cfg.jump_params_only) | set(cfg.jump_confirm_s)) - every
        if unknown:
            raise ValueError(f"jump_hypotheses / jump_competitors / jump_params_only / "
                             f"jump_confirm_s: {sorted(unknown)} not among {sorted(every)}")
        want = set(cfg.jump_hypotheses) | set(cfg.jump_competitors)
        hyps = [h for h in mon.hypotheses if h[0] in want]
        dirs = directions_for(hyps, self.ekf.idx, self.ekf.n)
        floors = {h[0]: mon.floor(h) for h in hyps if h[0] in dirs}
        for i, w in enumerate(wind_axes):
            if w in want:
                dirs[w] = np.zeros(self.ekf.n)
                dirs[w][self.ekf.n - 3 + i] = 1.0
                floors[w] = 0.0
        act = [h for h in cfg.jump_hypotheses if h in dirs]
        if not act:
            return None
        return JumpGLR(self.ekf.n, MEAS_INDEX, dirs, floors, act=act,
                       threshold=cfg.jump_threshold, window_s=cfg.jump_window_s,
                       spacing_s=cfg.jump_spacing_s,
                       confirm_s={h: v for h, v in cfg.jump_confirm_s.items() if h in dirs})

    # -- configuration -------------------------------------------------------------------
    def set_oracle(self, truth: R50Params) -> None:
        """Oracle controller: from now on the MPC and the filter know the true parameters."""
        self.oracle = truth
        self.ekf.know_theta(truth.theta(self.config.theta_names))

    def _hold_on_ground(self, t_s: float) -> StateEstimate:
        """Resting on the ground the states are known (zero) and the rotor's response says
        nothing about the parameters: hold the states at zero, freeze the parameter belief."""
        self.ekf.hold_states(t_s)
        return self.ekf.estimate()

    def navigation(self, meas: Measurement) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What guidance steers by at meas.t_s, before this cycle's step: (position NED m,
        velocity NED m/s, euler rad), from the sensor check's filters (the position filtered,
        a faulty reading corrected or dropped); the raw readings with the check off."""
        vb, pqr, euler, pos = (meas.vel_body_fps * FT_TO_M, meas.rates_radps, meas.euler_rad,
                               meas.pos_ned_m)
        if self.nav is None:
            return pos, body_to_ned(*euler) @ vb, euler
        return self.nav.navigation(meas.t_s, vb, pqr, euler, pos)

    def arm(self) -> None:
        """A fresh arming (a new mission): the MPC gets its chance again, the fault monitor's
        timers restart, and the parameter belief is re-opened: every variance at least its
        prior (a belief narrowed over earlier flights must not turn the next take-off's
        transient into a fault), and a parameter in fault widened until nominal is within
        ARM_REOPEN_K of its standard deviations (the next flight decides whether the fault is
        still there). The wind is this flight's: its hold (a fault's identification on the last
        flight) ends and its variances are at least the prior's again (a wind believed to
        centimetres per second at the last landing, held since, would make the next flight's
        wind look like changed derivatives)."""
        self.handed_over = False
        self.hinf.reset()  # its integrators start from zero on each flight
        self.monitor.rearm()
        if self.config.wind_states:
            self._wind_hold_until = [-math.inf] * 3
            self._wind_held = (False, False, False)
            self._wind_soft = [False] * 3
            self._wind_gusty = [False] * 3
            self._gust_last = None  # (the last flight's wind sample is not this one's)
            self._wind_hist.clear()
            self.ekf.set_wind_noise(self._q_wind)
            wb = self.ekf.wind_belief()
            assert wb is not None
            w, P = wb
            d = np.sqrt(np.maximum(DEFAULT_WIND_P0 / np.maximum(np.diag(P), 1e-300), 1.0))
            self.ekf.set_wind_belief(w, P * np.outer(d, d))
        if self.config.controller == "oracle":
            return
        theta, P = self.ekf.theta_belief()
        names = self.config.theta_names
        factors = np.ones(len(names))
        for i, n in enumerate(names):
            want = DEFAULT_THETA_P0[n]
            if n in self.monitor.active:
                want = max(want, ((theta[i] - getattr(self.nominal, n)) / ARM_REOPEN_K) ** 2)
            if P[i, i] > 0.0 and want > P[i, i]:
                factors[i] = want / P[i, i]
        d = np.sqrt(factors)
        self.ekf.set_theta_belief(theta, P * np.outer(d, d))

    # -- the cycle -----------------------------------------------------------------------
    def step(self, meas: Measurement, setpoint: Setpoint, landed: bool = False,
             excite: bool = True, freeze_theta: bool = False,
             applied: list[tuple[float, np.ndarray]] | None = None,
             lead_s: float = 0.0) -> CycleOutput:
        """One cycle. ``landed``: the land detector says the vehicle rests on the ground;
        ``excite``: probing is allowed now (the caller forbids it near the ground);
        ``freeze_theta``: estimate the states but hold the parameters (touching down: the
        ground's reaction is not in the model and must not be read as a fault);
        ``applied``: what the plant says it held since the last cycle, as (until_s, u) in time
        order (real time: a command can be late or lost); the filter predicts with those
        pieces, and with the last command for what they do not cover. None: the last command
        held all along (lockstep, in process);
        ``lead_s``: how long after the measurement this cycle's command will take effect at
        the plant (real time: the computing and link delay the caller measured). The
        controller then plans from the estimate predicted to that time with its current model
        and the command in force meanwhile (``predict_ahead``), as PX4's estimator predicts to
        its output time; the returned estimate stays the one at the measurement. 0: lockstep,
        in process."""
        cfg = self.config
        dt = cfg.dt if self.t_prev is None else max(1e-6, meas.t_s - self.t_prev)
        self.t_prev = meas.t_s
        nav = None
        if self.nav is not None:
            # resting, or touching down (the caller's freeze_theta): the ground's contact moves
            # the attitude and stops the descent without the rates and velocities saying so
            if landed or freeze_theta:
                self.nav.reset()
            nav = self.nav.update(meas.t_s, meas.vel_body_fps * FT_TO_M, meas.rates_radps,
                                  meas.euler_rad, meas.pos_ned_m)
            if nav.identified:
                self.sensor_fault = (nav.sensor, nav.mode, meas.t_s)
            if self.nav.sensor:  # a faulty reading: the filter sees it corrected or dropped
                meas = Measurement.from_si(meas.t_s, *self.nav.correct(
                    meas.vel_body_fps * FT_TO_M, meas.rates_radps, meas.euler_rad,
                    meas.pos_ned_m))
            if nav.inconsistent and nav.changed:
                self._roll_back_theta(meas.t_s - NAV_ROLLBACK_S)
            freeze_theta = freeze_theta or nav.inconsistent
            if nav.inconsistent and self.first_sensor_fault_s is None:
                self.first_sensor_fault_s = meas.t_s
        finite = bool(np.isfinite(meas.y).all())  # a non-finite sample is not fused
        if landed:
            est = self._hold_on_ground(meas.t_s)
            events: tuple[FaultReport, ...] = ()
        else:
            # Innovation gate: one measurement far outside the filter's belief (touchdown,
            # a glitch) is not fused; a run of them is (the belief is what is wrong), and the
            # parameter covariance is opened so the filter can follow.
            force = cfg.gate_nis is None or self._rejected_run >= cfg.gate_max_rejects
            if freeze_theta:
                theta, P_tt = self.ekf.theta_belief()
            gate = None if force else cfg.gate_nis
            rest = dt  # what the plant's reports of held inputs leave to the last command
            for until, u_held in applied or ():
                start = meas.t_s - rest
                if start + 1e-9 < until <= meas.t_s + 1e-9:
                    self.ekf.predict(u_held, until - start)
                    rest = meas.t_s - until
            if rest > 1e-9:
                est = self.ekf.step(self.u_prev, rest, meas if finite else None, gate=gate)
            else:
                if finite:
                    self.ekf.update(meas, gate)
                est = self.ekf.estimate()
            if freeze_theta:
                self.ekf.set_theta_belief(theta, P_tt)
                est = self.ekf.estimate()
            inflated = False  # (the filter's theta covariance then is no longer est's)
            if self.ekf.rejected:
                self._rejected_run += 1
                self.stats.gated += 1
            else:
                if force and self._rejected_run and cfg.inflate_on_fault > 1.0:
                    self.ekf.inflate_theta(cfg.theta_names, cfg.inflate_on_fault)
                    inflated = True
                self._rejected_run = 0
            if self.jump is not None:
                if freeze_theta:
                    self.jump.reset()  # the parameter belief was replaced, not learnt
                else:
                    est = self._jump_step(meas.t_s, dt, finite, est)
            if nav is not None and nav.inconsistent:
                events = ()  # the parameters are held: nothing to judge
            else:
                events = tuple(self.monitor.update(est))
            if self.nav is not None:  # the belief a sensor fault can roll back to
                # (est's, the filter's belief now, in arrays that are est's own copies,
                # unless an inflation after gated readings has changed it since)
                nx = est.x.shape[0]
                self._theta_hist.append((meas.t_s, *self.ekf.theta_belief()) if inflated
                                        else (meas.t_s, est.theta, est.P[nx:, nx:]))
                while self._theta_hist[0][0] < meas.t_s - 2 * NAV_ROLLBACK_S:
                    self._theta_hist.popleft()
        for ev in events:
            if not ev.active:
                self._jumped.pop(ev.param, None)
            if ev.active:
                if self.first_fault_s is None:
                    self.first_fault_s = ev.t_s
                self.faults_raised.append(ev.param)
                self._open(ev.param, ev.t_s)
        for p in [p for p, tj in self._jumped.items()
                  if p not in self.monitor.active and meas.t_s - tj >= OPEN_AGAIN_S]:
            del self._jumped[p]  # a jump the monitor never raised: its wind is held again
        if cfg.open_on_suspicion and not landed and not (nav is not None and nav.inconsistent):
            self._suspect(est)
        if cfg.wind_states:
            if cfg.wind_rollback_s > 0 and not landed:
                wb = self.ekf.wind_belief()
                assert wb is not None
                self._wind_hist.append((meas.t_s, *wb))
                while self._wind_hist[0][0] < meas.t_s - 2 * cfg.wind_rollback_s:
                    self._wind_hist.popleft()
            if not landed and not any(self._wind_held):
                self._gust_sample(meas.t_s)
            hold = tuple(meas.t_s < h for h in self._wind_hold_until)
            soft = tuple(self._wind_soft)
            gusty = tuple(self._wind_gusty)
            if hold != self._wind_held or soft != self._wind_soft_in_force or (
                    gusty != self._wind_gusty_in_force):
                self._wind_held = hold
                self._wind_soft_in_force = soft
                self._wind_gusty_in_force = gusty
                scale = np.array([(cfg.jump_wind_scale if s else cfg.wind_hold_gust_scale if g
                                   else cfg.wind_hold_scale) if h else 1.0
                                  for h, s, g in zip(hold, soft, gusty, strict=True)])
                self.ekf.set_wind_noise(self._q_wind * scale)
        active = self.monitor.active
        if active:
            self._probe_until = max(self._probe_until, meas.t_s + cfg.probe_hold_s)
            if cfg.wind_states and cfg.wind_hold_while_active:
                for a in {a for p in active for a in WIND_HOLD_AXES.get(p, WIND_HOLD_DEFAULT)}:
                    if self._wind_held[a]:
                        self._wind_hold_until[a] = max(self._wind_hold_until[a],
                                                       meas.t_s + cfg.wind_hold_s)
        if not landed and cfg.controller != "oracle" and (
                self._col_noise or any(n in active for n in self._col)):
            self._effectiveness(active)

        sp = setpoint.vector
        res: MPCResult | None = None
        used = cfg.controller
        x_plan = est.x
        if lead_s > 0.0 and not landed and math.isfinite(lead_s):
            A, B = self._lead_model()
            x_plan = predict_ahead(est.x, self.u_prev, A, B, min(lead_s, LEAD_MAX_S))
        if cfg.controller == "hinf":
            if self._last_used != "hinf":  # switched over (CTRL_TYPE): bumpless
                self.hinf.reset(x_plan, self.u_prev, sp)
            res = self.hinf.solve(x_plan, self.u_prev, sp)
        elif cfg.controller == "baseline" or self.handed_over:
            if self._last_used != "baseline":  # switched over (CTRL_TYPE): bumpless
                self.baseline.reset(x_plan, self.u_prev, sp)
            res = self.baseline.solve(x_plan, self.u_prev, sp)
            used = "baseline"
        else:
            if self._last_used in ("baseline", "hinf"):  # back from them: no stale plan
                self.mpc.reset()
            self._update_model(est)
            self.mpc.disturbance_gain = self._disturbance_gain(
                bool(active) or meas.t_s < self._probe_until)
            res = self.mpc.solve(x_plan, self.u_prev, sp)
            self.stats.solve_time_s.append(res.solve_time_s)
            if res.from_fallback:
                self.stats.mpc_fallbacks += 1
            if res.handover:
                self.handed_over = True
                self.stats.handovers += 1
                self.baseline.reset(x_plan, self.u_prev, sp)
        self._last_used = used
        u = res.u
        probing = cfg.probe and excite and not landed and (meas.t_s < self._probe_until or
                                                self._uncertain(est))
        if probing:
            u = u + self._probe(meas.t_s)
        u = np.minimum(np.maximum(u, -1.0), 1.0)  # (np.clip's dispatch costs more, on 4 values)
        if not np.isfinite(u).all():  # never command a non-finite value
            u = np.clip(np.nan_to_num(self.u_prev), -1.0, 1.0)
        self.u_prev = u
        self.stats.cycles += 1
        cmd = ActuatorCommand(meas.t_s, u, source=used)
        return CycleOutput(meas.t_s, cmd, est, setpoint, res, events, used, probing, nav)

    def _disturbance_gain(self, fault: bool) -> float | np.ndarray:
        """The MPC's disturbance gain this cycle: CoreConfig.disturbance_gain_xy on the
        horizontal velocities' rows in nominal flight; the default on every row while a fault is
        suspected or in force (its probing window), where the gain is the fault's rejection."""
        xy = DEFAULT_DISTURBANCE_GAIN if fault else self.config.disturbance_gain_xy
        if xy != self._d_gain[0]:
            self._d_gain = (xy, disturbance_gains(xy))
        return self._d_gain[1]

    def _open(self, name: str, t_s: float, inflate: bool = True,
              roll_back: bool = True) -> None:
        """A parameter found (or suspected) in fault: its variance inflated (so the filter
        follows a step at once instead of creeping towards it), the probing on, and the wind
        axes that could explain it (WIND_HOLD_AXES) rolled back and held while it is
        identified. Once per episode: a parameter opened in the last OPEN_AGAIN_S is not
        inflated again (the suspicion opened it, the monitor's report half a second later
        must not open it a second time)."""
        cfg = self.config
        if inflate and t_s - self._opened.get(name, -math.inf) >= OPEN_AGAIN_S:
            if cfg.inflate_on_fault > 1.0 and cfg.controller != "oracle":
                self.ekf.inflate_theta([name], cfg.inflate_on_fault)
        self._opened[name] = t_s
        self._probe_until = max(self._probe_until, t_s + cfg.probe_hold_s)
        axes = WIND_HOLD_AXES.get(name, WIND_HOLD_DEFAULT)
        # a fault a jump found (until it clears, or OPEN_AGAIN_S if it is never raised): its
        # wind is separated already, held softly and not rolled back; another's holds hard
        soft = name in self._jumped
        fresh = [a for a in axes if t_s >= self._wind_hold_until[a]]
        gusty = self.gustiness(t_s - cfg.wind_rollback_s) > cfg.wind_gust_fps
        for a in axes:
            if fresh and a in fresh:
                self._wind_soft[a] = soft
                self._wind_gusty[a] = gusty
            elif not soft:
                self._wind_soft[a] = False
        roll_back = roll_back and not soft
        if cfg.wind_states and fresh and roll_back:
            self._roll_back_wind(t_s - cfg.wind_rollback_s, fresh)
        for a in axes:
            self._wind_hold_until[a] = max(self._wind_hold_until[a], t_s + cfg.wind_hold_s)

    def _gust_sample(self, t_s: float) -> None:
        """The free wind estimate's horizontal change over the last GUST_SAMPLE_S, into the
        mean square of such changes over GUST_TAU_S (a first-order average)."""
        if self._gust_last is not None and t_s - self._gust_last[0] < GUST_SAMPLE_S - 1e-9:
            return
        wb = self.ekf.wind_belief()
        assert wb is not None
        w = wb[0][:2].copy()
        var = float(wb[1][0, 0] + wb[1][1, 1])
        # (CoreConfig.gust_converging_ratio: a change over which the variance fell by more is
        # the estimate converging, not the air moving: it only starts the next sample)
        last = self._gust_last
        if last is not None and last[2] <= self.config.gust_converging_ratio * var:
            d = w - last[1]
            k = min(1.0, (t_s - last[0]) / GUST_TAU_S)
            self._gust_ms += k * (float(d @ d) - self._gust_ms)
        self._gust_last = (t_s, w, var)
        self._gust_hist.append((t_s, self._gust_ms))
        while self._gust_hist[0][0] < t_s - 2 * self.config.wind_rollback_s - GUST_SAMPLE_S:
            self._gust_hist.popleft()

    def gustiness(self, t_s: float | None = None) -> float:
        """The rms change of the free horizontal wind estimate per GUST_SAMPLE_S (ft/s), as
        it was at t_s (the latest sample not after it; None: now): about 0.1 in calm air (the
        estimate's own noise), several times that in turbulence."""
        if t_s is None or not self._gust_hist:
            return math.sqrt(self._gust_ms)
        past = [v for t, v in self._gust_hist if t <= t_s]
        return math.sqrt(past[-1] if past else self._gust_hist[0][1])

    def _jump_step(self, t_s: float, dt: float, fused: bool,
                   est: StateEstimate) -> StateEstimate:
        """The jump bank after the filter's update (autopilot.jump_glr); a jump found is
        applied to the filter (its parameters, and the wind and states that had taken it up)
        and its parameters are opened as a suspicion opens them, without a second inflation
        or the wind's roll-back (the jump has put both where they belong)."""
        assert self.jump is not None
        # while another fault is in force its wind is held, and the gusts the filter then
        # leaves in the innovations look like a jump (fault-case-xu-wind: false collective
        # jumps): a second fault is left to the monitor
        if any(p not in self._jump_params for p in self.monitor.active):
            self.jump.reset()
            return est
        c = self.ekf.core
        ok = fused and not self.ekf.rejected
        j = self.jump.update(t_s, c.F, dt, c.K if ok else None, c.S, c.y)
        if j is None:
            return est
        hard = j.name in self.config.jump_params_only
        params = next((tuple(d) for h, d in self.monitor.hypotheses if h == j.name), ())
        if hard and any(p in self._suspected or p in self.monitor.active for p in params):
            return est  # the filter has it already (opened): its size is the filter's to find
        self.jumps.append(j)
        e = j.direction
        if hard:
            e = e.copy()
            e[:NX] = 0.0
        var = j.var
        if hard:  # (see CoreConfig.jump_var_rel)
            var = max(var, (self.config.jump_var_rel * j.nu) ** 2)
        self.ekf.apply_jump(e, j.nu, var)
        if math.isfinite(j.since_s):  # confirmed for a while: the monitor's hold counts too
            self.monitor.evidence(j.name, j.since_s)
        for name, direction in self.monitor.hypotheses:
            if name == j.name:
                for p in direction:
                    if not hard:  # its wind held softly (jump_wind_scale), not rolled back
                        self._jumped[p] = t_s
                    self._open(p, t_s, inflate=False, roll_back=hard)
        return self.ekf.estimate()

    def _suspect(self, est: StateEstimate) -> None:
        """A parameter suspected: outside the monitor's one-parameter band (k_sigma of its
        standard deviation and its floor, FaultMonitor.threshold) before the monitor's hold
        has confirmed it. It is opened at once (``_open``); the monitor then decides what is
        reported. Plain floats: five comparisons a cycle."""
        mon = self.monitor
        active = mon.active
        now = set()
        theta, std = self._theta_floats(est)
        for n, v, sd in zip(est.theta_names, theta, std, strict=True):
            if n in active or n not in mon.nominal:
                continue
            if abs(v - mon.nominal[n]) > mon.threshold(n, sd):
                now.add(n)
                if n not in self._suspected:
                    self._open(n, est.t_s)
        self._suspected = now

    def _roll_back_wind(self, t_s: float, axes: list[int]) -> None:
        """A fault was raised: the wind on these axes (north, east, down: WIND_HOLD_AXES) back
        to its belief at t_s (before the fault moved it), held (its covariance scaled by
        wind_hold_p_scale, uncorrelated); the other axes kept as they are."""
        past = [h for h in self._wind_hist if h[0] <= t_s]
        belief = self.ekf.wind_belief()
        if not past or belief is None:
            return
        # the mean over wind_rollback_avg_s before t_s, not one noisy sample
        avg = [h for h in past if h[0] >= t_s - self.config.wind_rollback_avg_s] or past[-1:]
        w_then = np.mean([h[1] for h in avg], axis=0)
        P_then = past[-1][2]
        w, P = belief
        ax = np.array(sorted(axes))
        w[ax] = w_then[ax]
        P[ax, :] = 0.0
        P[:, ax] = 0.0
        P[np.ix_(ax, ax)] = P_then[np.ix_(ax, ax)] * self.config.wind_hold_p_scale
        self.ekf.set_wind_belief(w, P)

    def _effectiveness(self, active: dict[str, FaultReport]) -> None:
        """The collective in fault (COL): Zcol and Ncol one effectiveness, their noise relative
        to it; back to the core's noise when it clears."""
        col = [n for n in self._col if n in active]
        if not self._col_noise:  # the noise in force before (EST_ZCOL_Q / EST_NCOL_Q)
            q = self.ekf.theta_noise()
            self._col_q0 = {n: q[n] for n in self._col}
        q0 = self._col_q0
        if not col:
            self.ekf.set_theta_noise(q0)
            self._col_noise = False
            return
        self._col_noise = True
        theta = self.ekf.theta
        idx = self.ekf.idx
        k = {n: theta[idx[n] - NX] / self._col_nominal[n] for n in self._col}
        self.ekf.set_theta_noise({n: q0[n] * max(abs(k[n]), COL_NOISE_FLOOR) ** 2
                                  for n in col})
        if len(self._col) == 2 and "col" in self.monitor.active_hypotheses:
            z, n = self._col
            kk = max(abs(0.5 * (k[z] + k[n])), COL_NOISE_FLOOR)
            self.ekf.constrain_theta({z: 1.0 / self._col_nominal[z],
                                      n: -1.0 / self._col_nominal[n]},
                                     0.0, (COL_RATIO_REL * kk) ** 2)

    def _roll_back_theta(self, t_s: float) -> None:
        """The sensors were found to disagree: what the parameters learnt from the contaminated
        measurements before the check fired is undone (back to their belief at t_s)."""
        past = [h for h in self._theta_hist if h[0] <= t_s]
        if past:
            self.ekf.set_theta_belief(*past[-1][1:])

    def _update_model(self, est: StateEstimate) -> None:
        cfg = self.config
        if cfg.controller == "mpc":
            return
        if cfg.controller == "oracle":
            if self.oracle is not None and self.mpc.update_model(self.oracle):
                self.stats.model_updates += 1
            return
        # the gate in plain floats (five of them: numpy's call overhead would be most of it)
        theta, std = self._theta_floats(est)
        k = cfg.adapt_tol
        if any(abs(t - m) > max(k * s, f) for t, m, s, f in
               zip(theta, self.mpc_theta.tolist(), std, self._adapt_floor, strict=True)):
            if (cfg.adapt_move_tol > 0.0 and self.mpc.first_move_change(
                    theta, cfg.theta_names) <= cfg.adapt_move_tol):
                self.stats.model_skips += 1
                return
            self.mpc_theta = np.array(theta)
            if self.mpc.update_theta(theta, cfg.theta_names):
                self.stats.model_updates += 1

    def _lead_model(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) of the model the controller plans with now (for ``lead_s``), cached."""
        cfg = self.config
        if cfg.controller == "oracle" and self.oracle is not None:
            p = self.oracle
        elif cfg.controller in ("mpc", "baseline", "hinf") or self.handed_over:
            p = self.nominal
        else:
            p = self.nominal.replace(**{n: float(v) for n, v in zip(cfg.theta_names,
                                                                     self.mpc_theta,
                                                                     strict=True)})
        if self._lead_cache is None or self._lead_cache[0] != p:
            self._lead_cache = (p, *system_matrices(p))
        return self._lead_cache[1], self._lead_cache[2]

    def _theta_floats(self, est: StateEstimate) -> tuple[list[float], list[float]]:
        """est's theta and theta_std as lists of floats, once per estimate (the same
        values: sqrt of the variance floored at 0, NaN kept)."""
        if self._floats[0] is not est:
            var = est.P.diagonal()[est.x.shape[0]:].tolist()
            self._floats = (est, est.theta.tolist(),
                            [math.sqrt(v) if v > 0.0 else 0.0 if v <= 0.0 else v for v in var])
        return self._floats[1], self._floats[2]

    def _uncertain(self, est: StateEstimate) -> bool:
        lim = self.config.probe_sigma
        return any(s > lim.get(n, math.inf) for n, s in zip(est.theta_names,
                                                           self._theta_floats(est)[1],
                                                           strict=True))

    def _probe(self, t_s: float) -> np.ndarray:
        amp = self.config.probe_amp  # (one sum of sines per input, PROBE_SINES: NU rows)
        return np.array([amp * sum([a * math.sin(w * t_s) for w, a in sines])
                         for sines in self._probe_w])
