"""The flight core: one control cycle of the FTA-MPC, as a pure function of the measurement.

    Measurement -> JointEKF -> StateEstimate -> FaultMonitor -> FaultReport
    Guidance -> Setpoint -> AdaptiveMPC (model from theta) -> (+ probing) -> ActuatorCommand

No sockets, no clocks: time comes in with the measurement. Its tuning, :class:`CoreConfig`
(every knob with the evidence for its default), is in :mod:`autopilot.core_config`. The
vehicle process (MAVLink) and the in-process scenarios both drive ``FlightCore.step``.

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
the stabilizer bar, Zcol and Ncol through the collective) can be identified; on the collective
alone while the jump bank's leading suspicion is the collective's loss (``jump_probe``), and
never while roll or pitch is beyond ``probe_max_tilt_rad`` (no room for the kicks).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from autopilot.baseline import BaselineController
from autopilot.core_config import (  # re-exported: autopilot.core.CoreConfig is the public name
    ADAPT_FLOOR,
    ARM_REOPEN_K,
    COL,
    COL_NOISE_FLOOR,
    COL_RATIO_REL,
    JUMP_PROBE_INPUTS,
    NAV_ROLLBACK_S,
    OPEN_AGAIN_S,
    PROBE_SINES,
    WIND_HOLD_AXES,
    WIND_HOLD_DEFAULT,
    CoreConfig,
)
from autopilot.estimation import DEFAULT_THETA_P0, DEFAULT_WIND_P0, JointEKF
from autopilot.estimation.joint import MEAS_INDEX, MEAS_STATES
from autopilot.fault_monitor import FaultMonitor
from autopilot.hinf import HinfController, LoopShape
from autopilot.innovation_test import InnovationStepTest
from autopilot.jump_glr import Jump, JumpGLR, directions_for
from autopilot.lib.fastnum import all_finite
from autopilot.lib.frames import body_to_ned
from autopilot.lib.model import ESTIMABLE, NU, NX, R50Params, S, system_matrices
from autopilot.lib.units import FT_TO_M, M_TO_FT
from autopilot.messages import ActuatorCommand, FaultReport, Measurement, Setpoint, StateEstimate
from autopilot.mpc import (
    DEFAULT_DISTURBANCE_GAIN,
    AdaptiveMPC,
    MPCResult,
    disturbance_gains,
)
from autopilot.nav_check import INTEGRAND, SENSORS, NavCheck, NavHealth
from autopilot.wind_hold import WindHold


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

# the readings the sensor check corrects (velocities and rates: their bias estimated from
# the fixes) rather than drops (positions and angles: integrated from the good rates)
_RECONSTRUCTED = frozenset(SENSORS[i] for i in INTEGRAND)
# the dropped readings the joint filter measures (the attitude: gravity couples it into the
# velocities' dynamics)
_DROPPED_ATTITUDE = frozenset(("PHI", "THE"))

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


def clip_command(u: np.ndarray, last: np.ndarray) -> np.ndarray:
    """u clipped to [-1, 1], or the last command (clipped, NaN as 0) when u is not finite:
    never a non-finite command. In plain floats (four values: numpy's per-call cost would be
    most of it), the same numbers as np.minimum(np.maximum(u, -1), 1) (tests/test_core_tuning)."""
    ul = [min(max(v, -1.0), 1.0) for v in u.tolist()]  # (NaN stays NaN, as np.minimum's)
    if all(map(math.isfinite, ul)):
        return np.array(ul)
    return np.clip(np.nan_to_num(last), -1.0, 1.0)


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
        self.nav = NavCheck(rearm_s=cfg.sensor_rearm_s) if cfg.nav_check else None
        self.jump = self._jump_bank()
        # the u channel's innovation test (CoreConfig.innovation_open): opens Xu on a step
        self.innovation = (InnovationStepTest(cfg.innovation_window, cfg.innovation_threshold,
                                              cfg.innovation_reference)
                           if cfg.innovation_open and "Xu" in names and "u" in self.ekf.measured
                           else None)
        self.innovation_opens: list[float] = []  # when it opened Xu
        self._innovation_t0: float | None = None  # the test's first update (its warm-up)
        self._u_row = self.ekf.measured.index("u") if self.innovation is not None else 0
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
        self._pending_since: float | None = None  # the sensor check's test on its way (since)
        self._unexplained_s: float | None = None  # the sensors last disagreed unexplained
        self._rearmed_s = -math.inf  # a reading found faulty was last trusted again
        self._probe_until = -math.inf
        # hypothesis -> until when its inputs are probed on the jump bank's suspicion
        self._jump_probe_until: dict[str, float] = {}
        self._rejected_run = 0
        self._last_used = cfg.controller
        # the wind a fault's identification holds, and the air's gustiness
        self.wind = WindHold(cfg, self.ekf.wind_noise() if cfg.wind_states else np.zeros(0))
        self._col = [n for n in COL if n in names]
        self._col_nominal = {n: getattr(nominal, n) for n in self._col}
        self._col_noise = False  # the relative effectiveness noise in force
        self._col_q0: dict[str, float] = {}  # ... and the noise it replaced
        self._opened: dict[str, float] = {}  # parameter -> when it was last opened (_open)
        self._suspected: set[str] = set()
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
                   set(cfg.jump_params_only) | set(cfg.jump_confirm_s) |
                   set(cfg.jump_probe)) - every
        if unknown:
            raise ValueError(f"jump_hypotheses / jump_competitors / jump_params_only / "
                             f"jump_confirm_s / jump_probe: {sorted(unknown)} not among "
                             f"{sorted(every)}")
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
        # a parameter acting on the airspeed (Xu) has its signature taken where its jump puts
        # the filter (JumpGLR's air), its size's prior sd a quarter of its bounds' span: an
        # Xu fault in the vertical climb, at nearly zero airspeed, makes u diverge, the wind
        # states take up the first of it, and at the filter's wind the airspeed's sign (and
        # the fitted jump's) was the wrong one (over MAVLink 6 of 13 first jumps)
        air = None
        self._air_params: tuple[str, ...] = ()
        if cfg.wind_states:
            on_air = np.abs(self.ekf.model.dA_vel).sum(axis=(1, 2)) > 0.0
            self._air_params = tuple(n for n, a in zip(cfg.theta_names, on_air, strict=True)
                                     if a)
            sd = {}
            for h, d in hyps:
                if h in dirs and len(d) == 1:
                    (p, scale), = d.items()
                    i = self.ekf.idx[p] - NX
                    if on_air[i]:
                        sd[h] = (self.ekf.hi[i] - self.ekf.lo[i]) / 4.0 / abs(scale)
            air = ([self.ekf.idx[p] for p in self._air_params], sd) if sd else None
            if air is None:
                self._air_params = ()
        return JumpGLR(self.ekf.n, MEAS_INDEX, dirs, floors, act=act,
                       threshold=cfg.jump_threshold, window_s=cfg.jump_window_s,
                       spacing_s=cfg.jump_spacing_s,
                       confirm_s={h: v for h, v in cfg.jump_confirm_s.items() if h in dirs},
                       air=air)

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

    def _correction_noise(self) -> tuple[int, float] | None:
        """Before the filter's update: a frozen velocity or rate reading, rebuilt by the
        sensor check, is fused with the variance of its correction added to its own (the bias
        filter's, NavCheck.correction_var: a frozen p rebuilt from the roll fixes, late, and
        fused as if measured, set the roll loop swinging, p at 7 rad/s). Returns (row,
        variance to restore after the update), or None when nothing was changed."""
        cv = None if self.nav is None else self.nav.correction_var()
        if cv is None:
            return None
        c, var = cv
        name = MEAS_STATES[c]
        if name not in self.ekf.measured:
            return None
        i = self.ekf.measured.index(name)
        scale = M_TO_FT if c < 3 else 1.0
        base = float(self.ekf.R[i, i])
        self.ekf.R[i, i] = base + var * scale * scale
        return i, base

    def vertical_speed_sd(self) -> float:
        """What a corrected velocity reading adds to the uncertainty of :meth:`navigation`'s
        vertical speed (m/s; 0 with sound readings or the check off): the land detector's
        allowance (:meth:`NavCheck.vertical_speed_sd`)."""
        return 0.0 if self.nav is None else self.nav.vertical_speed_sd()

    def arm(self) -> None:
        """A fresh arming (a new mission): the MPC gets its chance again, the fault monitor's
        timers restart, and the parameter belief is re-opened: every variance at least its
        prior (a belief narrowed over earlier flights must not turn the next take-off's
        transient into a fault), and a parameter in fault widened until nominal is within
        ARM_REOPEN_K of its standard deviations (the next flight decides whether the fault is
        still there), starting from nominal (CoreConfig.arm_reanchor, the default: the vehicle
        was most likely repaired; a faulted estimate carried into a sound vehicle's take-off
        is read as other faults). The wind is this flight's: its hold (a fault's
        identification on the last flight) ends and it starts again from zero with the prior's
        covariance, as a fresh core's (CoreConfig.arm_wind_zero; off: the last flight's,
        its variances at least the prior's again: a wind believed to centimetres per second
        at the last landing, held since, would make the next flight's wind look like changed
        derivatives)."""
        self.handed_over = False
        self.hinf.reset()  # its integrators start from zero on each flight
        self.monitor.rearm()
        self._pending_since = None
        if self.config.wind_states:
            self.wind.rearm()
            self.ekf.set_wind_noise(self.wind.q)
            if self.config.arm_wind_zero:  # this flight's air, learnt anew
                self.ekf.set_wind_belief(np.zeros(3), np.diag(DEFAULT_WIND_P0))
            else:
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
                if self.config.arm_reanchor:  # the next flight starts from nominal
                    theta[i] = getattr(self.nominal, n)
            if P[i, i] > 0.0 and want > P[i, i]:
                factors[i] = want / P[i, i]
        d = np.sqrt(factors)
        self.ekf.set_theta_belief(theta, P * np.outer(d, d))

    # -- the cycle -----------------------------------------------------------------------
    def step(self, meas: Measurement, setpoint: Setpoint, landed: bool = False,
             excite: bool = True, freeze_theta: bool = False,
             applied: list[tuple[float, np.ndarray]] | None = None,
             lead_s: float = 0.0, defer_model: bool = False) -> CycleOutput:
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
        in process;
        ``defer_model``: the controller's model is not updated this cycle (real time: the
        model in force stays valid; :meth:`update_model` makes the update after the command
        is out, or a later cycle does)."""
        cfg = self.config
        if self.t_prev is None and not landed and cfg.airborne_start_wide:
            self.ekf.open_states()  # found airborne: its state unknown (CoreConfig's comment)
        dt = cfg.dt if self.t_prev is None else max(1e-6, meas.t_s - self.t_prev)
        self.t_prev = meas.t_s
        nav = None
        held = False  # the sensors disagree, unexplained: the parameters are held
        if self.nav is not None:
            # resting, or touching down (the caller's freeze_theta): the ground's contact moves
            # the attitude and stops the descent without the rates and velocities saying so.
            # Touching down with a reading already found faulty, the check goes on: its
            # correction is what the filter flies by (reset every cycle of the landing's last
            # metre, a u biased 1.5 m/s went uncorrected there and the helicopter slid 2-3 m
            # off the landing point), and a check that has a fault raises no new one
            if landed or (freeze_theta and not self.nav.sensor):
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
            held = self._sensors_held(nav, meas.t_s)
            freeze_theta = freeze_theta or held
            if nav.inconsistent and self.first_sensor_fault_s is None:
                self.first_sensor_fault_s = meas.t_s
        finite = all_finite(meas.y)  # a non-finite sample is not fused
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
            R_row = self._correction_noise()  # a corrected reading: its correction's noise
            try:
                if rest > 1e-9:
                    est = self.ekf.step(self.u_prev, rest, meas if finite else None, gate=gate)
                else:
                    if finite:
                        self.ekf.update(meas, gate)
                    est = self.ekf.estimate()
            finally:  # (R as it was, whatever the update did)
                if R_row is not None:
                    self.ekf.R[R_row[0], R_row[0]] = R_row[1]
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
            if held:
                events = ()  # the parameters are held: nothing to judge
            else:
                events = tuple(self.monitor.update(est, self._sensor_pending(nav, meas.t_s)))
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
        if cfg.open_on_suspicion and not landed and not held:
            self._suspect(est)
        model_now = False  # the controller's model made before this cycle's solve
        if self.innovation is not None:
            again = self._innovation_step(meas, est, landed or freeze_theta or not finite or held)
            if again is not None:  # Xu opened and this measurement fused again
                est, model_now = again, True
        if cfg.wind_states:
            if cfg.wind_rollback_s > 0 and not landed:
                wb = self.ekf.wind_belief()
                assert wb is not None
                self.wind.record(meas.t_s, wb)
            if not landed and not any(self.wind.held):
                self.wind.gust_sample(meas.t_s, self.ekf.wind_belief)
            q_wind = self.wind.noise(meas.t_s)
            if q_wind is not None:
                self.ekf.set_wind_noise(q_wind)
        active = self.monitor.active
        if active:
            self._probe_until = max(self._probe_until, meas.t_s + cfg.probe_hold_s)
            if cfg.wind_states and cfg.wind_hold_while_active:
                self.wind.extend(sorted({a for p in active
                                         for a in WIND_HOLD_AXES.get(p, WIND_HOLD_DEFAULT)}),
                                 meas.t_s)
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
            if not defer_model or model_now:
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
        # (the tilt is judged only where a probe would run: most cycles have none)
        probing = cfg.probe and excite and not landed and (meas.t_s < self._probe_until or
                                                self._uncertain(est)) and self._room_to_probe(est)
        if probing:
            u = u + self._probe(meas.t_s)
        elif (self._jump_probe_until and cfg.probe and excite and not landed
              and self._room_to_probe(est)):
            mask = self._jump_probe_mask(meas.t_s)
            if mask is not None:
                u = u + self._probe(meas.t_s, cfg.jump_probe_amp) * mask
                probing = True
        if landed:
            # resting on the ground (the land detector's verdict: before the lift-off, and from
            # the landing's confirmation to the disarm) the cyclics and the pedal are neutral
            # and the MPC's disturbance estimate is forgotten, as ArduPilot and PX4 relax their
            # attitude loops and reset their integrators when landed: the ground holds still
            # what the model predicts moving, and the estimate wound the cyclics to their stops
            # within 2 s of a confirmed landing (and would carry that into the next take-off)
            u = np.array([0.0, 0.0, 0.0, float(u[3])])
            if used not in ("baseline", "hinf"):
                self.mpc.reset()
        u = clip_command(u, self.u_prev)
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
        fresh = self.wind.hold(axes, t_s, soft)
        if cfg.wind_states and fresh and roll_back and not soft:
            belief = self.ekf.wind_belief()
            rolled = (None if belief is None else
                      self.wind.rolled_back(t_s - cfg.wind_rollback_s, fresh, belief))
            if rolled is not None:
                self.ekf.set_wind_belief(*rolled)

    def held_wind_scale(self, gust_fps: float) -> float:
        """:meth:`autopilot.wind_hold.WindHold.held_scale` of this core's configuration."""
        return self.wind.held_scale(gust_fps)

    def gustiness(self, t_s: float | None = None) -> float:
        """The air's gustiness (ft/s), :meth:`autopilot.wind_hold.WindHold.gustiness`."""
        return self.wind.gustiness(t_s)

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
        dG = (self.ekf.param_column_sensitivity(self._air_params) if self._air_params
              else None)
        j = self.jump.update(t_s, c.F, dt, c.K if ok else None, c.S, c.y, dG=dG)
        lead = self.jump.leading
        if lead is not None and lead[1] > self.config.jump_probe.get(lead[0], math.inf):
            self._jump_probe_until[lead[0]] = t_s + self.config.jump_probe_hold_s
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
            self.monitor.evidence(j.name, j.since_s, t_s)
        for name, direction in self.monitor.hypotheses:
            if name == j.name:
                for p in direction:
                    if not hard:  # its wind held softly (jump_wind_scale), not rolled back
                        self._jumped[p] = t_s
                    self._open(p, t_s, inflate=False, roll_back=hard)
        return self.ekf.estimate()

    def _innovation_step(self, meas: Measurement, est: StateEstimate,
                         skip: bool) -> StateEstimate | None:
        """The u channel's innovation test (autopilot.innovation_test) on this update: a step
        of its mean opens Xu (``_open``) unless Xu is in force or was opened in the last
        OPEN_AGAIN_S. ``skip``: no update to judge (on the ground, the parameters held, nothing
        fused), and the window starts again; so too below CoreConfig.innovation_min_airspeed_fps
        of the estimated body-x airspeed, and in a wind above innovation_max_wind_fps (off by
        default); in gusty air (gustiness above innovation_max_gust_fps) its bound is
        innovation_gusty_threshold (0: the test shut there; the bound can also be scaled by
        the air's own spread, innovation_reference, off by default). With
        innovation_reupdate the update the test fired on is made again from its prior with Xu
        opened there, and the estimate returned (the caller makes the controller's model from
        it before this cycle's solve); None otherwise."""
        assert self.innovation is not None
        c = self.ekf.core
        t_s = meas.t_s
        if skip or self.ekf.rejected or c.y.size == 0:
            self.innovation.reset()
            return None
        if self._innovation_t0 is None:
            self._innovation_t0 = t_s
        if t_s - self._innovation_t0 < self.config.innovation_warmup_s:
            self.innovation.reset()  # (the filter's first updates: its start-up transient)
            return None
        u_air = float(est.x[0])
        wind = None if est.wind_ned_fps is None else est.wind_ned_fps.tolist()
        if wind is not None:  # the wind's body-x component off: body_to_ned's first column
            # (ct cp, ct sp, -st) . wind in plain floats, the products summed in order (the
            # same bits as body_to_ned(*euler)[:, 0] @ wind's dot)
            _, th, psi = meas.euler_rad.tolist()
            ct = math.cos(th)
            u_air -= ct * math.cos(psi) * wind[0] + ct * math.sin(psi) * wind[1] + \
                -math.sin(th) * wind[2]
        cfg = self.config
        slow = abs(u_air) < cfg.innovation_min_airspeed_fps
        windy = gusty = False
        if wind is not None:
            windy = math.hypot(wind[0], wind[1]) > cfg.innovation_max_wind_fps
            gusty = self.gustiness() > cfg.innovation_max_gust_fps
        if slow or windy or (gusty and not cfg.innovation_gusty_threshold > 0.0):
            self.innovation.reset()
            return None
        # (in gusty air the higher bound: CoreConfig.innovation_gusty_threshold)
        self.innovation.threshold = (cfg.innovation_gusty_threshold if gusty
                                     else cfg.innovation_threshold)
        i = self._u_row
        if not self.innovation.update(float(c.y[i]), float(c.S[i, i])):
            return None
        if "Xu" in self.monitor.active or t_s - self._opened.get("Xu", -math.inf) < OPEN_AGAIN_S:
            return None
        self.innovation_opens.append(t_s)
        again = cfg.innovation_reupdate and cfg.controller != "oracle"
        if again:  # (CoreConfig.innovation_reupdate) opened in the prior of this update
            self.ekf.restore_prior()
        self._open("Xu", t_s)
        k = self.ekf.idx["Xu"]
        var = float(self.ekf.core.P[k, k])
        floor = cfg.innovation_open_sd ** 2
        if cfg.controller != "oracle" and 0.0 < var < floor:  # (CoreConfig.innovation_open_sd)
            self.ekf.inflate_theta("Xu", floor / var)
        if not again:
            return None
        R_row = self._correction_noise()  # (as the first update had it)
        try:
            self.ekf.update(meas)  # (the test judged it fused: no gate)
        finally:
            if R_row is not None:
                self.ekf.R[R_row[0], R_row[0]] = R_row[1]
        return self.ekf.estimate()

    def _suspect(self, est: StateEstimate) -> None:
        """A parameter suspected: outside the monitor's one-parameter band (k_sigma of its
        standard deviation and its floor, FaultMonitor.threshold) before the monitor's hold
        has confirmed it; with CoreConfig.suspect_pending, also every parameter of a hypothesis
        the monitor holds significant (FaultMonitor.pending: two correlated ones, Ac and Alon,
        are then both free for the filter to tell apart). It is opened at once (``_open``); the
        monitor then decides what is reported. Plain floats: five comparisons a cycle."""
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
        if self.config.suspect_pending:
            pending = set(mon.pending)
            for h, direction in mon.hypotheses:
                if h not in pending:
                    continue
                for n in direction:
                    if n in active or n in now:
                        continue
                    now.add(n)
                    if n not in self._suspected:
                        self._open(n, est.t_s)
        self._suspected = now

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
        self.monitor.drop_pending()  # what the monitor was timing was the sensor's doing

    def _sensors_held(self, nav: NavHealth, t_s: float) -> bool:
        """The parameters are held (not learnt, not judged) while the sensor check finds the
        sensors inconsistent, unless the faulty reading is identified and corrected (or
        dropped) and the check's window has stayed below sensor_pending_ratio of its bound for
        CoreConfig.sensor_settle_s: the filter then fuses corrected readings, and a model fault
        must still be found (the check keeps its "inconsistent" while the reading is faulty:
        over MAVLink, a soak with seed 23 reported none of the model faults of the missions
        after a sensor fault until the simulation restarted). The window rising again (the
        fault changed or went: the correction is now wrong) is a new disagreement: the
        parameters go back to their belief before it and are held again, until the check
        trusts the reading again (CoreConfig.sensor_rearm_s) or the correction settles."""
        settle = self.config.sensor_settle_s
        if nav.identified and nav.inconsistent and not nav.changed and self._theta_hist:
            # renamed (a drift's shape, an attitude's hypotheses, a reading found frozen): the
            # correction the filter was fed until now was the wrong one, so what the parameters
            # learnt on it is undone (the oldest belief kept) and the settling starts again. A
            # w drift first named a height drift (the good height fix dropped, the drifting w
            # fused raw) taught Zcol for the 1.8 s to the rename: FAULT Zcol 1.3 s after it
            self._roll_back_theta(self._theta_hist[0][0])
            self._unexplained_s = t_s
            return True
        if nav.sensor in _DROPPED_ATTITUDE and not nav.cleared:
            # a dropped roll or pitch: dead-reckoned from the rates, its error a random walk
            # (0.006 rad a minute from a 0.005 rad/s gyro), which gravity puts on the
            # velocities: learnt from, a frozen theta taught Xu 0.03 over 55 s, then FAULT Xu
            # (theta 0.011 rad off). Held for as long as the reading stays dropped
            return True
        if nav.mode == "freeze" and nav.sensor in _RECONSTRUCTED:
            # a frozen velocity or rate: what the filter is fed in its place is rebuilt from
            # the position or attitude fixes (a fast-walking bias), lagged and noisy: learnt
            # from, a frozen u taught Xu 0.18-5.0 (four false FAULT Xu in one double circle)
            # and a frozen r Zcol and Ncol. Held for as long as the reading stays frozen
            return True
        if nav.cleared:
            # the reading is trusted again: the fault went up to a second or two ago, and since
            # then its correction was wrong; the filter's states were fed it (the parameters
            # held, or not yet). Back to the oldest belief kept, and held for sensor_settle_s
            # while the states settle on the raw readings (in process, u biased 1 m/s from 30 s
            # to 40 s at 1.5 m/s, trusted again at 41.3 s: FAULT Xu 0.6 s later, without this)
            self._roll_back_theta(t_s - 2 * NAV_ROLLBACK_S)
            self._rearmed_s = t_s
        if not nav.inconsistent:
            self._unexplained_s = None
            return t_s - self._rearmed_s < settle
        if not nav.sensor or self._unexplained_s is None:  # (identified at once: frozen)
            self._unexplained_s = t_s
            return True
        m = nav.mean_nis
        if math.isnan(m):  # the check's window restarted (a new flight): not yet known
            self._unexplained_s = t_s
        elif m > self.config.sensor_pending_ratio * nav.bound:
            if t_s - self._unexplained_s >= settle:  # explained until now: a new disagreement
                self._roll_back_theta(t_s - NAV_ROLLBACK_S)
            self._unexplained_s = t_s
        return t_s - self._unexplained_s < settle

    def _sensor_pending(self, nav: NavHealth | None, t_s: float) -> bool:
        """The sensor check's test is on its way to flagging (its window's mean NIS above
        CoreConfig.sensor_pending_ratio of its bound, for at most sensor_pending_max_s): a
        parameter fault raised now could be a sensor's bias read as a changed derivative."""
        cfg = self.config
        if nav is None or not (nav.mean_nis > cfg.sensor_pending_ratio * nav.bound
                               or nav.drift_pending):
            self._pending_since = None
            return False
        if self._pending_since is None:
            self._pending_since = t_s
        return t_s - self._pending_since < cfg.sensor_pending_max_s

    def update_model(self, est: StateEstimate) -> None:
        """The adaptive controller's model update from est alone: what a step with
        ``defer_model`` left out (nothing while the baseline or H-infinity flies)."""
        if self.config.controller not in ("hinf", "baseline") and not self.handed_over:
            self._update_model(est)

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

    def _room_to_probe(self, est: StateEstimate) -> bool:
        """Whether the vehicle has the room to be probed: roll and pitch (the estimate's)
        within CoreConfig.probe_max_tilt_rad (inf: always)."""
        lim = self.config.probe_max_tilt_rad
        if not math.isfinite(lim):
            return True
        x = est.x
        return abs(float(x[S.phi])) <= lim and abs(float(x[S.theta])) <= lim

    def _jump_probe_mask(self, t_s: float) -> np.ndarray | None:
        """The inputs probed now on the jump bank's suspicions (JUMP_PROBE_INPUTS of each
        hypothesis whose lambda passed CoreConfig.jump_probe in the last jump_probe_hold_s), as
        a 0/1 mask; None: none (the expired ones forgotten)."""
        live = [h for h, until in self._jump_probe_until.items() if t_s < until]
        if len(live) != len(self._jump_probe_until):
            self._jump_probe_until = {h: self._jump_probe_until[h] for h in live}
        if not live:
            return None
        mask = np.zeros(NU)
        for h in live:
            mask[list(JUMP_PROBE_INPUTS.get(h, range(NU)))] = 1.0
        return mask

    def _probe(self, t_s: float, amp: float | None = None) -> np.ndarray:
        """The probing sines at t_s (PROBE_SINES: one sum per input), at amplitude amp
        (default CoreConfig.probe_amp)."""
        amp = self.config.probe_amp if amp is None else amp
        return np.array([amp * sum([a * math.sin(w * t_s) for w, a in sines])
                         for sines in self._probe_w])
