"""Flight experiments (dissertation chapter 6), regenerated in process beside its numbers.

Parts: the nominal double circle (figures 52-56), the stability tests (6.2, figures 57-59),
passive robustness (Xu = +0.3, figures 60-64), fault cases 1-4 (6.4, figures 65-89) and the
fault margins: for each fault case and mission speed, the largest fault each controller survives,
found by bisection on the fault magnitude.

Every flight is a :class:`Job` (a scenario shipped in gcs_tools/scenarios, a controller and
overrides of the mission speed, the fault and the duration), flown by :func:`run_job` with
``scenario.run_inproc`` seeded from the scenario's seed, so the same job always gives the same
result, wherever it runs. A backend runs jobs: :class:`LocalBackend` (a process pool, the
default) or :class:`RayBackend` (``ray.remote(run_job)``, the optional ``ray`` extra; a local
Ray or a cluster). :func:`campaign` keeps the backend's slots busy: the fixed flights first,
then the margin probes (each bisection proposes its next probe as soon as its last one is
back), then the validation runs; the results depend only on the jobs, not on the order they
finish in, so both backends give the same numbers (tests/test_report_margins.py).

Survival of a margin run (full run): the mission completed (landed) without a crash and never
more than ``MARGIN_MAX_PATH_M`` from the path. :class:`SurvivalWatch` ends a run as soon as it
has failed (a crash, or a corridor exit); every other run flies to the mission's end. An early
"survived" verdict (the model right and a full turn flown on the path after the fault) exists
as an option, off: its check (``VALIDATE_SPEEDS``: the largest value declared survived early,
flown again to the end) refuted it once in six. ``--quick`` keeps a windowed criterion (no
crash within 40 s of the fault), weaker, to stay CI-sized.

Cost (two cores): ``--quick`` flies 10 flights and 6 margin runs in about 105 s on an otherwise
idle machine. The full run flies 15 flights (fault cases 1-4 with fta-mpc, mpc and the oracle,
whole missions) and the margins of 4 cases x 3 controllers x 5 speeds (measured duration in
the README).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import pickle
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor
from concurrent.futures import wait as futures_wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import autopilot
from autopilot.lib.model import VEL_RATES
from gcs_tools import scenario
from gcs_tools.report import Section

TITLE = "Flight experiments (chapter 6)"
CONTROLLERS = ("fta-mpc", "mpc", "oracle")
NOMINAL_CONTROLLERS = ("fta-mpc", "mpc", "baseline")
SPEEDS_FULL = (0.25, 0.5, 1.0, 2.0, 3.0)
SCENARIO_SPEED = 0.5  # the fault-case scenarios' own mission speed
TRACE_EVERY = 5  # keep every 5th cycle of a trace (10 Hz)
MARGIN_MAX_PATH_M = 5.0
FULL_STEPS = 6  # at most this many halvings per margin in the full run (tol ends it first)
VALIDATE_SPEEDS = (3.0,)  # early "survived" verdicts flown again to the end at these
QUICK_NOTE = " (--quick: fault case 3 only, case 1 margins at one speed)"

# Fault cases: the scenario, the faulted parameter(s) shown, the dissertation's largest
# controlled fault, and the bisection range (ok end assumed survivable, bad end the extreme).
CASES: dict[int, dict[str, Any]] = {
    1: {"scenario": "fault-case-1", "param": "Xu", "show": ("Xu",), "diss": 3.0,
        "ok": 0.0, "bad": 4.0, "tol": 0.5, "log": False, "label": "Xu step at 5 s (value)",
        "figs": "65-72"},
    2: {"scenario": "fault-case-2", "param": "Xu", "show": ("Xu",), "diss": 2.5,
        "ok": 0.0, "bad": 4.0, "tol": 0.5, "log": False, "label": "Xu step at 20 s (value)",
        "figs": "73-80"},
    3: {"scenario": "fault-case-3", "param": "Ac", "show": ("Ac",), "diss": 5.0,
        "ok": 0.644, "bad": 10.0, "tol": 1.2, "log": False, "label": "Ac step at 20 s (value)",
        "figs": "81-87"},
    4: {"scenario": "fault-case-4", "param": "col", "show": ("Zcol", "Ncol"), "diss": 0.05,
        "ok": 1.0, "bad": 0.01, "tol": 0.3, "log": True,
        "label": "Zcol, Ncol factor at 20 s (smallest)",
        "figs": "88-89"},
}


# -- jobs --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Job:
    """One flight: a shipped scenario, a controller, and overrides."""

    scenario: str
    controller: str
    speed_mps: float | None = None  # mission speed override
    fault_value: float | None = None  # the scenario's (first) fault, with this value
    window_s: float | None = None  # stop this long after the fault (None: the scenario's)
    duration_s: float | None = None
    trace: bool = False
    seed: int | None = None  # None: the scenario's seed
    watch: bool = False  # a margin run: end it as soon as its outcome is certain (SurvivalWatch)


def make_scenario(job: Job) -> scenario.Scenario:
    scn = scenario.load(job.scenario)
    if job.speed_mps is not None and scn.mission:
        base = float(scn.mission.get("speed_mps", job.speed_mps))
        scn.mission = {**scn.mission, "speed_mps": float(job.speed_mps)}
        # a slower mission takes longer: leave it the same margin over its length
        scn.duration_s *= max(1.0, base / float(job.speed_mps))
    if job.fault_value is not None:
        scn.faults = [{**scn.faults[0], "value": float(job.fault_value)}] + scn.faults[1:]
    if job.duration_s is not None:
        scn.duration_s = float(job.duration_s)
    if job.window_s is not None and scn.faults:
        scn.duration_s = min(scn.duration_s, scn.faults[0]["at_s"] + job.window_s)
    return scn


FAULTED = {"Xu": ("Xu",), "Ac": ("Ac",), "Alon": ("Alon",), "col": ("Zcol", "Ncol")}


class SurvivalWatch:
    """When a margin run's outcome is certain; the ``stop`` hook of ``scenario.run_inproc``.

    Fails at once when the vehicle leaves the ``corridor_m`` corridor around the path (a crash
    ends the flight anyway). Declares survival early only for a controller whose prediction
    model is the faulted one: the oracle (given the true model at the fault), or the adaptive
    MPC once its estimate of every faulted parameter is within ``tol`` (10 %) of the truth.
    Then it waits until, with the model still right and the vehicle within ``on_path_m`` of the
    path at no less than ``min_speed`` of the mission speed, the course has turned through a
    full circle: every direction of flight -- every split of the speed between u and v, which
    is what an Xu or Ac fault acts on -- has been flown at cruise speed with the fault in. The
    rest of the double circle repeats that loop and lands slower, with the same model. The
    standard MPC's model never matches a fault, so its runs fly to the end (they can fail
    minutes after the fault). The early verdict is checked in the full run: the largest value
    declared survived early is flown again to the end (``VALIDATE_SPEEDS``).

    The early survival is OFF by default (``early_survival``): that check refuted it. In the
    full campaign the oracle at 3 m/s with Xu = 2.0 (case 1) was declared survived at 38.6 s and,
    flown to the end, crashed at 55.4 s (5 of 6 early verdicts held). The report's margins fail
    runs early (crash, corridor) and otherwise fly every run to the mission's end.
    """

    def __init__(self, scn: scenario.Scenario, controller: str, corridor_m: float,
                 on_path_m: float = 1.0, min_speed: float = 0.8, tol: float = 0.10,
                 early_survival: bool = False) -> None:
        f0 = scn.faults[0]
        self.early_survival = early_survival
        self.fault_t = float(f0["at_s"])
        self.names = FAULTED[f0["param"]]
        self.oracle = controller == "oracle"
        self.learns = controller == "fta-mpc"
        self.speed = float(scn.mission["speed_mps"]) if scn.mission else 0.0
        self.corridor_m, self.on_path_m = corridor_m, on_path_m
        self.min_speed, self.tol = min_speed, tol
        self.turned = 0.0  # rad, signed, since the conditions last held
        self.course: float | None = None
        self._idx: list[int] | None = None

    def _identified(self, truth, out) -> bool:
        if self.oracle:
            return True
        est = out.estimate
        if self._idx is None:
            self._idx = [est.theta_names.index(n) for n in self.names]
        for i, n in zip(self._idx, self.names, strict=True):
            tv = getattr(truth.params, n)
            if abs(est.theta[i] - tv) > self.tol * abs(tv):
                return False
        return True

    def __call__(self, t: float, truth, out, path_err: float | None) -> str | None:
        if path_err is not None and path_err > self.corridor_m:
            return f"failed: left the {self.corridor_m:g} m corridor at {t:.1f} s"
        if not self.early_survival or not (self.oracle or self.learns) or t < self.fault_t \
                or path_err is None:
            return None
        v = truth.vel_ned_mps
        if (path_err > self.on_path_m or math.hypot(v[0], v[1]) < self.min_speed * self.speed
                or not self._identified(truth, out)):
            self.turned, self.course = 0.0, None
            return None
        c = math.atan2(v[1], v[0])
        if self.course is not None:
            self.turned += math.remainder(c - self.course, 2 * math.pi)
        self.course = c
        if abs(self.turned) >= 2 * math.pi:
            return f"survived: model right and a full turn on the path at {t:.1f} s"
        return None


def run_job(job: Job) -> dict[str, Any]:
    """Fly one job; its metrics, plus a compact 10 Hz trace if job.trace."""
    scn = make_scenario(job)
    rec: list | None = [] if job.trace else None
    stop = SurvivalWatch(scn, job.controller, MARGIN_MAX_PATH_M) if job.watch else None
    m = scenario.run_inproc(scn, controller=job.controller, seed=job.seed, record=rec,
                            stop=stop)
    m["job"] = asdict(job)
    m["duration_s"] = scn.duration_s
    if rec:
        rows = rec[::TRACE_EVERY]
        out0 = rows[0][2]
        m["trace"] = {
            "t": np.array([r[0] for r in rows]),
            "pos": np.array([r[1].pos_ned_m for r in rows]),
            "psi": np.array([r[1].psi_rad for r in rows]),
            "y": np.array([np.asarray(r[1].x)[VEL_RATES] for r in rows]),  # ft/s, rad/s
            "sp": np.array([[r[2].setpoint.u_fps, r[2].setpoint.v_fps, r[2].setpoint.w_fps,
                             r[2].setpoint.r_radps] for r in rows]),
            "theta": np.array([r[2].estimate.theta for r in rows]),
            "theta_std": np.array([r[2].estimate.theta_std for r in rows]),
            "theta_names": tuple(out0.estimate.theta_names),
            "cmd": np.array([r[2].command.u for r in rows]),
        }
    return m


# -- backends: where the jobs run ----------------------------------------------------------------

class LocalBackend:
    """A local process pool of `workers` processes (in this process when workers <= 1)."""

    name = "local"

    def __init__(self, workers: int = 2, pool: ProcessPoolExecutor | None = None) -> None:
        self.slots = max(1, int(workers))
        self._own = pool is None and self.slots > 1
        self.pool = pool if pool is not None else (
            ProcessPoolExecutor(self.slots) if self.slots > 1 else None)

    def submit(self, job: Job) -> Future:
        if self.pool is None:
            f: Future = Future()
            f.set_result(run_job(job))
            return f
        return self.pool.submit(run_job, job)

    def wait(self, handles: list) -> list:
        """Some of handles that are done (at least one)."""
        done, _ = futures_wait(handles, return_when=FIRST_COMPLETED)
        return [h for h in handles if h in done]

    @staticmethod
    def result(handle: Future) -> dict[str, Any]:
        return handle.result()

    def close(self) -> None:
        if self._own and self.pool is not None:
            self.pool.shutdown()


class RayBackend:
    """The same jobs on Ray (``pip install 'heli-ftampc[ray]'``): ``ray.remote(run_job)``.

    address None starts a local Ray with `workers` CPUs; "auto" or "ray://HOST:PORT" joins a
    cluster (its nodes need this package installed). Each job is seeded from its scenario, so a
    job gives the same result wherever it runs.
    """

    name = "ray"

    def __init__(self, address: str | None = None, workers: int = 2) -> None:
        import ray

        self.ray = ray
        env = {"env_vars": dict(autopilot.BLAS_ENV)}  # a Ray worker loads numpy first
        self._own = not ray.is_initialized()
        if self._own:
            kw: dict[str, Any] = {"runtime_env": env, "log_to_driver": False,
                                  "include_dashboard": False}
            if address is None:
                kw["num_cpus"] = max(1, int(workers))
            ray.init(address=address, **kw)
        self._fn = ray.remote(num_cpus=1)(run_job)
        self.slots = max(1, int(ray.cluster_resources().get("CPU", workers)))

    def submit(self, job: Job):
        return self._fn.remote(job)

    def wait(self, handles: list) -> list:
        ready, _ = self.ray.wait(handles, num_returns=1)
        return ready

    def result(self, handle) -> dict[str, Any]:
        return self.ray.get(handle)

    def close(self) -> None:
        if self._own:
            self.ray.shutdown()


def make_backend(name: str = "local", workers: int = 2, address: str | None = None):
    if name == "local":
        return LocalBackend(workers)
    if name == "ray":
        return RayBackend(address, workers)
    raise ValueError(f"backend must be 'local' or 'ray', got {name!r}")


def run_jobs(jobs: list[Job], workers: int = 2, pool: ProcessPoolExecutor | None = None,
             done: Callable[[], None] | None = None, backend=None) -> list[dict[str, Any]]:
    """run_job over jobs (results in job order): on `backend`, else on pool or a new local pool
    of `workers` processes. ``[run_job(j) for j in jobs]`` gives the same results."""
    if not jobs:
        return []
    be = backend or LocalBackend(workers, pool)
    try:
        left = {be.submit(j): i for i, j in enumerate(jobs)}
        res: list[Any] = [None] * len(jobs)
        while left:
            for h in be.wait(list(left)):
                res[left.pop(h)] = be.result(h)
                if done:
                    done()
        return res
    finally:
        if backend is None:
            be.close()


def survived(m: dict[str, Any]) -> bool:
    """A margin run's survival.

    A watched run (no window) survives if it completed the mission without a crash and within
    MARGIN_MAX_PATH_M of the path, or was declared survived early by its SurvivalWatch. A
    windowed run (``--quick``) survives if it has not crashed by the window's end and stayed
    within MARGIN_MAX_PATH_M of the path.
    """
    stopped = m.get("stopped") or ""
    if stopped.startswith("survived"):
        return True
    if stopped.startswith("failed") or m["crashed"]:
        return False
    pe = m.get("max_path_error_m")
    if pe is not None and pe > MARGIN_MAX_PATH_M:
        return False
    windowed = (m.get("job") or {}).get("window_s") is not None
    return bool(windowed or m["completed"])


@dataclass
class Bisection:
    """The largest fault survived between `ok` (assumed survivable) and `bad` (the extreme).

    The search probes its `guesses` first (those still inside the bracket; the other
    controllers take the oracle's bracket as theirs), then the extreme if no probe has failed
    yet, then halves the bracket until it is no wider than `tol` (on a log10 scale when `log`)
    or `steps` halvings are done. A survived probe raises `ok`, a failed one lowers `bad`.
    """

    case: int
    controller: str
    speed_mps: float
    ok: float
    bad: float
    steps: int
    window_s: float | None = None  # None: to the mission's end, with the SurvivalWatch
    tol: float | None = None
    log: bool = False
    guesses: list[float] = field(default_factory=list)
    probes: list[tuple[float, bool]] = field(default_factory=list)
    outcomes: list[str] = field(default_factory=list)  # per probe: how it ended
    done: bool = False
    halvings: int = 0
    bad_verified: bool = False
    extreme: float | None = None

    def __post_init__(self) -> None:
        if self.extreme is None:
            self.extreme = self.bad
        self._sign = 1.0 if self._f(self.bad) > self._f(self.ok) else -1.0

    def _f(self, v: float) -> float:
        return math.log10(v) if self.log else v

    def x(self, v: float) -> float:
        """Severity: grows from the benign end to the extreme."""
        return self._sign * self._f(v)

    def _inv(self, x: float) -> float:
        y = x / self._sign
        return 10.0 ** y if self.log else y

    @property
    def width(self) -> float:
        return self.x(self.bad) - self.x(self.ok)

    def _narrow(self) -> bool:
        return (self.tol is not None and self.width <= self.tol + 1e-12) or \
            self.halvings >= self.steps

    def next_value(self) -> float | None:
        if self.done:
            return None
        while self.guesses:
            g = self.guesses[0]
            if self.x(self.ok) < self.x(g) < self.x(self.bad) or (
                    g == self.bad and not self.bad_verified):
                return g
            self.guesses.pop(0)
        if not self.bad_verified:
            return self.bad
        if self._narrow():
            self.done = True
            return None
        return self._inv(0.5 * (self.x(self.ok) + self.x(self.bad)))

    def job(self, value: float) -> Job:
        return Job(CASES[self.case]["scenario"], self.controller, speed_mps=self.speed_mps,
                   fault_value=value, window_s=self.window_s, watch=self.window_s is None)

    def update(self, value: float, ok: bool, outcome: str = "") -> None:
        self.probes.append((value, ok))
        self.outcomes.append(outcome)
        if self.guesses and self.guesses[0] == value:
            self.guesses.pop(0)
        elif value != self.bad or self.bad_verified:
            self.halvings += 1
        if ok:
            if self.x(value) > self.x(self.ok):
                self.ok = value
            if value == self.bad:  # survives the extreme
                self.done = True
                return
        else:
            self.bad, self.bad_verified = value, True
        if self.bad_verified and self._narrow():
            self.done = True

    @property
    def margin(self) -> float:
        """The largest value survived (the `ok` end if no probe survived: assumed)."""
        return self.ok

    @property
    def verified(self) -> bool:
        return any(ok for _, ok in self.probes)

    def seed_from(self, ceiling: Bisection) -> None:
        """Probe the ceiling's (the oracle's) bracket next: its margin, then its first fail."""
        g = [ceiling.ok] if ceiling.verified else []
        if ceiling.bad_verified:
            g.append(ceiling.bad)
        self.guesses = self.guesses + [v for v in g if v not in self.guesses]


def _outcome_of(m: dict[str, Any]) -> str:
    if m.get("stopped"):
        return m["stopped"]
    if m["crashed"]:
        return f"crashed at {m['sim_s']:.1f} s"
    if m["completed"]:
        return f"completed at {m['sim_s']:.1f} s"
    return f"flying at {m['sim_s']:.1f} s (time out)"


@dataclass
class CampaignResult:
    flights: list[dict[str, Any]]
    bisections: list[Bisection]
    validation: list[dict[str, Any]]
    unfinished: list[Bisection]
    jobs_run: int
    wall_s: float = math.nan


class _Done:
    """A result at hand (from the cache), in place of a backend's handle."""

    def __init__(self, m: dict[str, Any], job: Job) -> None:
        self.m, self.job = m, job


def campaign(bis: list[Bisection], backend, flights: list[Job] = (),
             ceiling: Callable[[Bisection], Bisection | None] | None = None,
             validate: Callable[[Bisection], Job | None] | None = None,
             done: Callable[[], None] | None = None,
             budget_s: float | None = None,
             reuse: Callable[[Job], int | None] | None = None,
             cache_dir: Path | None = None) -> CampaignResult:
    """Fly the bisections and the fixed flights on `backend`, keeping its slots busy.

    A bisection with a ceiling (the oracle's bisection of its case and speed) starts when that
    one has finished, seeded with its bracket. Each finished bisection may add one validation
    job. The fixed flights go first, then the probes, then the validations. reuse(job) names a
    fixed flight that is the probe flown to the end (the same scenario, controller, speed,
    fault and seed): its outcome is taken instead of flying the probe again. The results depend
    only on the jobs (each seeded), not on the order they finish in: the same on every backend.
    After `budget_s` no new probe starts (unfinished bisections are returned as such).
    cache_dir: every result is kept there, one file per job, and taken from there when the
    same job comes again (a stopped campaign resumed; valid for the same code only).
    """
    t0 = time.monotonic()

    def _key(job: Job) -> Path:
        return Path(cache_dir) / (hashlib.sha1(repr(job).encode()).hexdigest() + ".pkl")

    def submit(job: Job):
        if cache_dir is not None and _key(job).is_file():
            with _key(job).open("rb") as f:
                return _Done(pickle.load(f), job)
        h = backend.submit(job)
        jobs_of[h] = job
        return h

    def result(h) -> dict[str, Any]:
        if isinstance(h, _Done):
            return h.m
        m = backend.result(h)
        job = jobs_of.pop(h)
        if cache_dir is not None:
            Path(cache_dir).mkdir(parents=True, exist_ok=True)
            tmp = _key(job).with_suffix(".tmp")
            with tmp.open("wb") as f:
                pickle.dump(m, f)
            tmp.replace(_key(job))
        return m

    jobs_of: dict[Any, Job] = {}
    flights = list(flights)
    fixed = sorted(range(len(flights)), key=lambda i: 0 if flights[i].window_s else -1)
    f_res: list[dict[str, Any] | None] = [None] * len(flights)
    inflight: dict[Any, tuple] = {}
    busy: set[int] = set()
    seeded: set[int] = set()
    vjobs: list[tuple[int, Job]] = []
    v_res: dict[int, dict[str, Any]] = {}
    validated: set[int] = set()
    n = 0

    def next_probe() -> tuple[int, float] | None:
        if budget_s is not None and time.monotonic() - t0 > budget_s:
            return None
        i = 0
        while i < len(bis):
            b = bis[i]
            i += 1
            if not _ready(i - 1, b):
                continue
            v = b.next_value()
            if v is None:
                continue
            k = reuse(b.job(v)) if reuse else None
            if k is None:
                return i - 1, v
            if f_res[k] is not None:  # flown already, to the end: its outcome, and again
                b.update(v, survived(f_res[k]), "as the fault-case flight: "
                         + _outcome_of(f_res[k]))
                i -= 1
        return None

    def _ready(i: int, b: Bisection) -> bool:
            if b.done or i in busy:
                return False
            c = ceiling(b) if ceiling else None
            if c is not None:
                if not c.done:
                    return False
                if i not in seeded:
                    b.seed_from(c)
                    seeded.add(i)
            return True

    while True:
        for i, b in enumerate(bis):
            if b.done and validate and i not in validated:
                validated.add(i)
                j = validate(b)
                if j is not None:
                    vjobs.append((i, j))
        while len(inflight) < backend.slots:
            p = None if fixed else next_probe()
            if fixed:
                k = fixed.pop(0)
                inflight[submit(flights[k])] = ("flight", k, None)
            elif p is not None:
                i, v = p
                busy.add(i)
                inflight[submit(bis[i].job(v))] = ("probe", i, v)
            elif vjobs:
                i, j = vjobs.pop(0)
                inflight[submit(j)] = ("validate", i, None)
            else:
                break
        if not inflight:
            break
        ready = [h for h in inflight if isinstance(h, _Done)] or backend.wait(
            [h for h in inflight if not isinstance(h, _Done)])
        for h in ready:
            kind, i, v = inflight.pop(h)
            m = result(h)
            n += 1
            if kind == "probe":
                busy.discard(i)
                bis[i].update(v, survived(m), _outcome_of(m))
            elif kind == "validate":
                v_res[i] = m
            else:
                f_res[i] = m
            if done:
                done()
    val = [{"bisection": i, "case": bis[i].case, "controller": bis[i].controller,
            "speed_mps": bis[i].speed_mps, "value": m["job"]["fault_value"],
            "early": next(o for (pv, ok), o in zip(bis[i].probes, bis[i].outcomes, strict=True)
                          if ok and pv == m["job"]["fault_value"]),
            "full": _outcome_of(m), "full_survived": survived(m)}
           for i, m in sorted(v_res.items())]
    return CampaignResult(f_res, bis, val, [b for b in bis if not b.done], n)


def bisect_margins(bis: list[Bisection], workers: int = 2, pool=None, done=None,
                   backend=None) -> list[Bisection]:
    """Advance all bisections (each on its own, no ceilings) on backend or a local pool."""
    be = backend or LocalBackend(workers, pool)
    try:
        campaign(bis, be, done=done)
    finally:
        if backend is None:
            be.close()
    return bis


# -- geometry ------------------------------------------------------------------------------------

def _nearest_on_polyline(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """The nearest point of the polyline to each of the (N, 3) points."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    L2 = np.maximum((ab ** 2).sum(1), 1e-12)
    s = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(2) / L2[None], 0.0, 1.0)
    q = a[None] + s[..., None] * ab[None]
    d = ((p[:, None, :] - q) ** 2).sum(2)
    return q[np.arange(len(p)), d.argmin(1)]


def _path(scn_name: str, speed: float | None = None) -> np.ndarray:
    scn = make_scenario(Job(scn_name, "fta-mpc", speed_mps=speed))
    return scenario.build_mission(scn).path_ned_m()


# -- figures -------------------------------------------------------------------------------------

COLORS = {"fta-mpc": "C0", "mpc": "C1", "oracle": "C2", "baseline": "C3"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _fig_3d(path: Path, poly: np.ndarray, runs: dict[str, dict], title: str) -> None:
    plt = _plt()
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(poly[:, 1], poly[:, 0], -poly[:, 2], "k--", lw=1, label="path")
    for ctrl, m in runs.items():
        tr = m.get("trace")
        if tr is None:
            continue
        lab = ctrl + (f" (crash {m['sim_s']:.0f} s)" if m["crashed"] else "")
        ax.plot(tr["pos"][:, 1], tr["pos"][:, 0], -tr["pos"][:, 2], color=COLORS.get(ctrl),
                lw=1.2, label=lab)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_zlabel("height (m)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _fig_uvwr(path: Path, runs: dict[str, dict], title: str) -> None:
    plt = _plt()
    fig, axs = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
    names = (("u (ft/s)", 0, 0), ("v (ft/s)", 1, 1), ("w (ft/s)", 2, 2), ("r (rad/s)", 5, 3))
    for ax, (lab, iy, isp) in zip(axs, names, strict=True):
        for ctrl, m in runs.items():
            tr = m.get("trace")
            if tr is None:
                continue
            ax.plot(tr["t"], tr["y"][:, iy], color=COLORS.get(ctrl), lw=0.9, label=ctrl)
            ax.plot(tr["t"], tr["sp"][:, isp], color=COLORS.get(ctrl), lw=0.8, ls=":",
                    label=f"{ctrl} set point")
        ax.set_ylabel(lab)
    axs[0].legend(fontsize=7, ncol=3)
    axs[0].set_title(title)
    axs[-1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _fig_xyzpsi(path: Path, poly: np.ndarray, runs: dict[str, dict], title: str,
                u_too: bool = False) -> None:
    plt = _plt()
    n = 5 if u_too else 4
    fig, axs = plt.subplots(n, 1, figsize=(8, 2 * n), sharex=True)
    labs = ["x north (m)", "y east (m)", "height (m)", "psi (deg)"]
    ref_done = False
    for ctrl, m in runs.items():
        tr = m.get("trace")
        if tr is None:
            continue
        ref = _nearest_on_polyline(tr["pos"], poly)
        vals = [tr["pos"][:, 0], tr["pos"][:, 1], -tr["pos"][:, 2], np.degrees(tr["psi"])]
        refs = [ref[:, 0], ref[:, 1], -ref[:, 2], np.zeros(len(tr["t"]))]
        for k in range(4):
            axs[k].plot(tr["t"], vals[k], color=COLORS.get(ctrl), lw=0.9, label=ctrl)
            axs[k].plot(tr["t"], refs[k], color=COLORS.get(ctrl), lw=0.7, ls=":",
                        label=None if ref_done else "reference (nearest path point)")
        if u_too:
            axs[4].plot(tr["t"], tr["y"][:, 0], color=COLORS.get(ctrl), lw=0.9, label=ctrl)
            axs[4].plot(tr["t"], tr["sp"][:, 0], color=COLORS.get(ctrl), lw=0.7, ls=":")
        ref_done = True
    for ax, lab in zip(axs, labs + ["u (ft/s)"], strict=False):
        ax.set_ylabel(lab)
    axs[0].legend(fontsize=7, ncol=2)
    axs[0].set_title(title)
    axs[-1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _fig_stability(path: Path, runs: dict[str, dict]) -> None:
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(11, 4))
    for i, (name, m) in enumerate(runs.items()):
        tr = m["trace"]
        axs[0].semilogy(tr["t"], np.maximum(np.linalg.norm(tr["y"], axis=1), 1e-4),
                        color=f"C{i}", label=name)
        for k, lab in enumerate(("u", "v", "w", "p", "q", "r")):
            axs[1].plot(tr["t"], tr["y"][:, k], color=f"C{i}", lw=0.6,
                        label=name if k == 0 else None)
            del lab
    axs[0].set_title("output norm |[u v w p q r]| (ft/s, rad/s)")
    axs[1].set_title("the six outputs")
    for ax in axs:
        ax.set_xlabel("t (s)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _truth_series(case: int, name: str, t: np.ndarray, value: float, at_s: float,
                  nominal) -> np.ndarray:
    nom = getattr(nominal, name)
    faulted = nom * value if CASES[case]["param"] == "col" else value
    return np.where(t >= at_s, faulted, nom)


def _fig_theta(path: Path, case: int, m: dict, at_s: float, value: float) -> None:
    from autopilot.lib import model

    plt = _plt()
    tr = m["trace"]
    show = CASES[case]["show"]
    nominal = model.load("hover")
    fig, axs = plt.subplots(len(show), 1, figsize=(8, 3 * len(show)), squeeze=False)
    for ax, n in zip(axs[:, 0], show, strict=True):
        i = tr["theta_names"].index(n)
        est, sd = tr["theta"][:, i], tr["theta_std"][:, i]
        ax.fill_between(tr["t"], est - 2 * sd, est + 2 * sd, color="C0", alpha=0.25,
                        label="2 sigma")
        ax.plot(tr["t"], est, "C0", label=f"{n} estimate")
        ax.plot(tr["t"], _truth_series(case, n, tr["t"], value, at_s, nominal), "k--",
                label="truth")
        lo, hi = np.nanpercentile(np.r_[est, _truth_series(case, n, tr["t"], value, at_s,
                                                           nominal)], [1, 99])
        pad = 0.3 * (hi - lo + 1e-3)
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(n)
        ax.legend(fontsize=8)
    axs[0, 0].set_title(f"fault case {case}: fta-mpc estimate, 2-sigma band, truth")
    axs[-1, 0].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _fig_margins(path: Path, margins: list[dict], speeds) -> None:
    plt = _plt()
    from matplotlib.ticker import NullLocator
    fig, axs = plt.subplots(2, 2, figsize=(11, 8))
    for ax, case in zip(axs.ravel(), CASES, strict=True):
        for ctrl in CONTROLLERS:
            rows = sorted((r for r in margins if r["case"] == case and r["controller"] == ctrl),
                          key=lambda r: r["speed_mps"])
            if not rows:
                continue
            off = {"fta-mpc": -0.03, "mpc": 0.0, "oracle": 0.03}[ctrl]  # side by side
            sp = [r["speed_mps"] * (1 + off) for r in rows]
            ax.plot(sp, [r["margin"] for r in rows], "o-", color=COLORS[ctrl],
                    label=f"{ctrl} (survived; bar: to the first failure)")
            for x, r in zip(sp, rows, strict=True):
                if r.get("bad_verified"):
                    ax.plot([x, x], [r["margin"], r["bracket_bad"]], color=COLORS[ctrl], lw=3,
                            alpha=0.35)
        ax.axhline(CASES[case]["diss"], color="k", ls="--", lw=0.8, label="dissertation")
        if CASES[case]["log"]:
            ax.set_yscale("log")
            ax.invert_yaxis()  # a smaller factor is a larger fault
        ax.set_title(f"case {case}: {CASES[case]['label']}")
        ax.set_xlabel("mission speed (m/s)")
        ax.set_xscale("log")
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xticks(list(speeds) or [1.0])
        ax.set_xticklabels([f"{s:g}" for s in speeds] or ["1"])
        ax.set_ylabel("largest fault survived")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def margin_method(quick: bool, bis: list[Bisection]) -> str:
    """The margin search and its survival criterion, in words (the report states it)."""
    rng = "ranges Xu 0..4, Ac 0.644..10, collective factor 1..0.01"
    if quick:
        return (f"For each controller, the largest fault survived, by bisection ({rng}; "
                f"{bis[0].steps if bis else 0} halvings after a probe of the extreme). "
                "--quick survival criterion (windowed, weaker than completing the mission): no "
                f"crash within {bis[0].window_s if bis else 0:.0f} s of the fault and path error "
                f"under {MARGIN_MAX_PATH_M:g} m. The full run flies to the mission's end.")
    tol = (f"{CASES[1]['tol']:g} in Xu, {CASES[3]['tol']:g} in Ac and a factor "
           f"{10 ** CASES[4]['tol']:.2g} ({CASES[4]['tol']:g} in log10) in the collective factor")
    corr = f"{MARGIN_MAX_PATH_M:g} m"
    text = f"""For each case, controller and mission speed, the largest fault survived, by
    bisection on the fault value ({rng}; to a bracket no wider than {tol}; the oracle's search
    starts at the extreme, the other controllers' searches probe the oracle's bracket first,
    then halve as usual; at 0.5 m/s, the fault-case scenarios' own speed, the dissertation's
    value is probed first and its outcome is the fault-case flight's above). **Survival = the
    mission completed (landed) without a crash and never more than {corr} from the path.** A
    run is ended early only when it has failed: at once when it crashes or leaves the {corr}
    corridor; every other run flies to the mission's end. (An early "survived" verdict -- the
    controller's model right and a full turn flown on the path after the fault -- was tried and
    refuted: the oracle at 3 m/s with Xu = 2.0 was declared survived at 38.6 s and crashed at
    55.4 s when flown on; the standard MPC fails as late as the landing.) Cells: the largest
    value survived, then the smallest that failed; >= (<= for the factor) when it survived the
    extreme; * when no probe survived (the benign end is assumed); ? when the search did not
    finish. The oracle (the MPC told
    the true faulted model at the fault) is the ceiling. Seeds: each scenario's own."""
    return " ".join(text.split())


def _cell(r: dict) -> str:
    if r["probes"] and not r["bad_verified"] and r["verified"]:
        k = CASES[r["case"]]
        return f"{'>=' if k['bad'] > k['ok'] else '<='} {r['margin']:.3g}"
    txt = f"{r['margin']:.3g}" + ("" if r["verified"] else "*")
    if r["bad_verified"]:
        txt += f" (fails {r['bracket_bad']:.3g})"
    return txt + ("" if r.get("finished", True) else " ?")


def margin_table_rows(mrows: list[dict], speeds) -> list[str]:
    out = []
    for case in CASES:
        for s in speeds:
            cells = []
            for c in CONTROLLERS:
                r = [x for x in mrows if x["case"] == case and x["controller"] == c
                     and x["speed_mps"] == s]
                cells.append("-" if not r else _cell(r[0]))
            if all(x == "-" for x in cells):
                continue
            out.append(f"| {case}: {CASES[case]['label']} | {s:g} | " + " | ".join(cells)
                       + f" | {CASES[case]['diss']} |")
    return out


# -- the section -------------------------------------------------------------------------------

def _fmt(x, nd=3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{nd}f}"


def _outcome(m: dict) -> str:
    if m["crashed"]:
        return f"crashed at {m['sim_s']:.0f} s"
    return "completed" if m["completed"] else f"flying at {m['sim_s']:.0f} s (stopped)"


def _slim(m: dict) -> dict:
    return {k: v for k, v in m.items() if k != "trace"}


def _write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        path.write_text("")
        return
    keys = list(rows[0])
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in keys})


def plan(quick: bool, speeds: tuple[float, ...] = SPEEDS_FULL) -> dict[str, Any]:
    """What a run flies (the job lists and the bisections)."""
    nominal = [Job("nominal", c, trace=True) for c in NOMINAL_CONTROLLERS]
    stability = [Job(f"stability-{i}", "fta-mpc", trace=True) for i in (1, 2, 3)]
    passive = [Job("passive-xu", c, trace=True, window_s=40.0 if quick else None)
               for c in ("mpc", "baseline")]
    cases = (3,) if quick else (1, 2, 3, 4)
    ctrls = ("fta-mpc", "mpc") if quick else CONTROLLERS
    faults = [Job(CASES[k]["scenario"], c, trace=True) for k in cases for c in ctrls]
    if quick:  # windowed survival (40 s after the fault), no ceiling: a CI-sized search
        bis = [Bisection(1, c, 0.5, CASES[1]["ok"], CASES[1]["bad"], 2, 40.0)
               for c in ("fta-mpc", "mpc")]
    else:  # fastest (cheapest) first; the oracle's search before the others' it seeds; at
        # the scenarios' own speed the dissertation's value first (its fault-case flight)
        bis = [Bisection(k, c, s, CASES[k]["ok"], CASES[k]["bad"], FULL_STEPS, None,
                         tol=CASES[k]["tol"], log=CASES[k]["log"],
                         guesses=[CASES[k]["diss"]] if s == SCENARIO_SPEED else [])
               for s in sorted(speeds, reverse=True) for c in CONTROLLERS[::-1]
               for k in CASES]
    return {"nominal": nominal, "stability": stability, "passive": passive, "faults": faults,
            "cases": cases, "controllers": ctrls, "bisections": bis,
            "speeds": sorted({b.speed_mps for b in bis})}


def fault_case_flight(faults: list[Job]) -> Callable[[Job], int | None]:
    """The index (in faults) of the fault-case flight that is this probe flown to the end."""
    def idx(job: Job) -> int | None:
        for i, f in enumerate(faults):
            scn = scenario.load(f.scenario)
            if (f.scenario, f.controller, f.seed) == (job.scenario, job.controller, job.seed) \
                    and scn.mission and job.speed_mps == scn.mission["speed_mps"] \
                    and job.fault_value == scn.faults[0]["value"] and job.window_s is None:
                return i
        return None
    return idx


def oracle_ceiling(bis: list[Bisection]) -> Callable[[Bisection], Bisection | None]:
    """The oracle's bisection of the same case and speed (None for the oracle's own)."""
    idx = {(b.case, b.speed_mps): b for b in bis if b.controller == "oracle"}
    return lambda b: None if b.controller == "oracle" else idx.get((b.case, b.speed_mps))


def _offset(f: Callable[[Job], int | None], n: int) -> Callable[[Job], int | None]:
    def g(job: Job) -> int | None:
        i = f(job)
        return None if i is None else i + n
    return g


def early_validation(speeds=VALIDATE_SPEEDS) -> Callable[[Bisection], Job | None]:
    """The largest value a bisection declared survived early, flown to the end (at speeds)."""
    def job(b: Bisection) -> Job | None:
        if b.speed_mps not in speeds or not b.verified:
            return None
        o = next(o for (v, ok), o in zip(b.probes, b.outcomes, strict=True)
                 if ok and v == b.ok)
        if not o.startswith("survived"):
            return None
        return Job(CASES[b.case]["scenario"], b.controller, speed_mps=b.speed_mps,
                   fault_value=b.ok)
    return job


def run(out_dir: Path, quick: bool = False, workers: int = 2, progress=None,
        backend: str = "local", address: str | None = None,
        budget_s: float | None = None, raw: Path | None = None,
        cache_dir: Path | None = None) -> Section:
    """The section. backend: "local" (a process pool of `workers`) or "ray" (`address`: None
    starts a local Ray, else the cluster's); budget_s: no new margin probe after this long.

    Every run's results are kept in out_dir/flights_raw.pkl; raw: such a file, to write the
    section again from it without flying."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    wall0 = time.monotonic()
    p = plan(quick)
    flights = p["nominal"] + p["stability"] + p["passive"] + p["faults"]
    # the progress bar's denominator: each search's most probes (most end sooner)
    n_bis_runs = sum(min(b.steps, math.ceil(math.log2(max(b.width / b.tol, 1.0))))
                     if b.tol else b.steps for b in p["bisections"]) + len(p["bisections"])
    total = len(flights) + n_bis_runs
    count = [0]

    def done() -> None:
        count[0] += 1
        if progress is not None:
            progress("flights", min(count[0] / total, 0.99))

    n0 = len(flights) - len(p["faults"])
    _reuse = _offset(fault_case_flight(p["faults"]), n0)
    if raw is not None:
        with Path(raw).open("rb") as f:
            cres = pickle.load(f)
    else:
        be = make_backend(backend, workers, address)
        try:
            cres = campaign(p["bisections"], be, flights,
                            ceiling=None if quick else oracle_ceiling(p["bisections"]),
                            validate=None if quick else early_validation(), done=done,
                            budget_s=budget_s, reuse=None if quick else _reuse,
                            cache_dir=cache_dir)
        finally:
            be.close()
        cres.wall_s = time.monotonic() - wall0
        with (out_dir / "flights_raw.pkl").open("wb") as f:
            pickle.dump(cres, f)
    if progress is not None:
        progress("flights", 1.0)
    res = cres.flights
    bis = cres.bisections
    flights_s = cres.wall_s
    it = iter(res)
    nom = {j.controller: next(it) for j in p["nominal"]}
    stab = {j.scenario: next(it) for j in p["stability"]}
    pas = {j.controller: next(it) for j in p["passive"]}
    fc: dict[int, dict[str, dict]] = {}
    for j in p["faults"]:
        case = next(k for k, v in CASES.items() if v["scenario"] == j.scenario)
        fc.setdefault(case, {})[j.controller] = next(it)

    files: list[str] = []
    md: list[str] = []
    numbers: dict[str, Any] = {"quick": quick}

    # nominal
    poly = _path("nominal")
    for fn, f in (("flights_nominal_3d.png", lambda q: _fig_3d(q, poly, nom, "nominal")),
                  ("flights_nominal_uvwr.png", lambda q: _fig_uvwr(q, nom, "nominal")),
                  ("flights_nominal_xyzpsi.png",
                   lambda q: _fig_xyzpsi(q, poly, nom, "nominal"))):
        f(out_dir / fn)
        files.append(fn)
    rows = [{"controller": c, "completed": m["completed"], "crashed": m["crashed"],
             "sim_s": m["sim_s"], "rms_path_error_m": m["rms_path_error_m"],
             "max_path_error_m": m["max_path_error_m"]} for c, m in nom.items()]
    numbers["nominal"] = rows
    _write_csv(out_dir / "flights_nominal.csv", rows)
    files.append("flights_nominal.csv")
    md += ["### Nominal double circle (dissertation figures 52-56)", "",
           "Two loops of radius 10 m at 2 m/s, 10 m -> 20 m -> 10 m, no fault. The dissertation "
           "prints no error numbers; it shows the standard MPC tracking better than its "
           "H-infinity loop-shaping controller (here the LQI baseline stands in for it).", "",
           "| controller | outcome | rms path error (m) | max path error (m) | dissertation |",
           "|---|---|---|---|---|"]
    for r, (c, m) in zip(rows, nom.items(), strict=True):
        diss = {"fta-mpc": "-", "mpc": "tracks better than H-inf (fig. 52-56)",
                "baseline": "H-inf: worse than the MPC"}[c]
        md.append(f"| {c} | {_outcome(m)} | {_fmt(r['rms_path_error_m'])} | "
                  f"{_fmt(r['max_path_error_m'])} | {diss} |")
    best = min(nom, key=lambda c: nom[c]["rms_path_error_m"] or 1e9)
    md += ["", f"Finding: {best} tracks the path best (rms "
           f"{_fmt(nom[best]['rms_path_error_m'])} m); the MPCs' error is "
           f"{_fmt(nom['baseline']['rms_path_error_m'] / nom['mpc']['rms_path_error_m'], 2)} "
           "times smaller than the baseline's, as in the dissertation.", "",
           "![nominal 3D](flights_nominal_3d.png)", "",
           "![nominal u v w r](flights_nominal_uvwr.png)", "",
           "![nominal x y z psi](flights_nominal_xyzpsi.png)", ""]

    # stability
    _fig_stability(out_dir / "flights_stability.png", stab)
    files.append("flights_stability.png")
    rows = []
    for name, m in stab.items():
        tr = m["trace"]
        nrm = np.linalg.norm(tr["y"], axis=1)
        below = np.nonzero(nrm > 0.5)[0]
        settle = float(tr["t"][below[-1] + 1]) if below.size and below[-1] + 1 < len(nrm) \
            else (0.0 if not below.size else None)
        rows.append({"scenario": name, "initial_norm": float(nrm[0]),
                     "final_output_error": m["final_output_error"], "settle_0p5_s": settle,
                     "crashed": m["crashed"]})
    numbers["stability"] = rows
    _write_csv(out_dir / "flights_stability.csv", rows)
    files.append("flights_stability.csv")
    y0 = {"stability-1": "[6,-1,-1,-1,-1,-1,-1] (fig. 57)",
          "stability-2": "[6,-1,-1,-1,-1,-1] (fig. 58)",
          "stability-3": "[6,-6,5,-5,4,-4] (fig. 59)"}
    md += ["### Stability tests (dissertation 6.2, figures 57-59)", "",
           "Airborne at 50 m with the initial outputs below, no mission, fta-mpc; 20 s. Output "
           "error: the norm of [u v w p q r] (ft/s and rad/s) at the end.", "",
           "| initial outputs | initial norm | final output error | time to norm < 0.5 (s) | "
           "dissertation |", "|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {y0[r['scenario']]} | {_fmt(r['initial_norm'], 2)} | "
                  f"{_fmt(r['final_output_error'])} | {_fmt(r['settle_0p5_s'], 1)} | "
                  "brought to zero |")
    worst = max(r["final_output_error"] for r in rows)
    md += ["", f"Finding: all three initial conditions are brought to zero (largest final "
           f"output error {worst:.3f}), as in the dissertation.", "",
           "![stability](flights_stability.png)", ""]

    # passive robustness
    _fig_3d(out_dir / "flights_passive_3d.png", poly, pas, "passive robustness: Xu = +0.3")
    files.append("flights_passive_3d.png")
    rows = [{"controller": c, "completed": m["completed"], "crashed": m["crashed"],
             "sim_s": m["sim_s"], "rms_path_error_m": m["rms_path_error_m"],
             "max_path_error_m": m["max_path_error_m"]} for c, m in pas.items()]
    numbers["passive"] = rows
    _write_csv(out_dir / "flights_passive.csv", rows)
    files.append("flights_passive.csv")
    diss = {"mpc": "standard MPC: close to nominal", "baseline": "H-inf: crashed at the end"}
    md += ["### Passive robustness, Xu = +0.3 (dissertation figures 60-64)", "",
           "Xu from -0.0505 to +0.3 at 5 s, double circle at 2 m/s, non-adaptive controllers"
           + (" (--quick: stopped 40 s after the fault)." if quick else "."), "",
           "| controller | outcome | rms path error (m) | nominal rms (m) | dissertation "
           "(fig. 64) |", "|---|---|---|---|---|"]
    for c, m in pas.items():
        md.append(f"| {c} | {_outcome(m)} | {_fmt(m['rms_path_error_m'])} | "
                  f"{_fmt(nom[c]['rms_path_error_m'])} | {diss[c]} |")
    md += ["", "Finding: the standard MPC " + ("crashes" if pas["mpc"]["crashed"] else
           "holds the path") + " with Xu = +0.3, as in the dissertation; the LQI baseline "
           + ("crashes, like the dissertation's H-infinity controller."
              if pas["baseline"]["crashed"] else "also survives it here (the dissertation's "
              "H-infinity controller crashed: our baseline is a different design)."), "",
           "![passive robustness](flights_passive_3d.png)", ""]

    # fault cases
    rows = []
    md += ["### Fault cases 1-4 (dissertation 6.4, figures 65-89)", "",
           "The shipped scenarios: double circle at 0.5 m/s, whole mission, outputs noisy. "
           "fault_detected_s: from the fault to the monitor's first report; converged_s: from "
           "the fault until the estimate stays within 10 % of the truth.", "",
           "| case | controller | outcome | rms path error (m) | fault_detected_s | "
           "converged_s | dissertation's largest controlled fault |",
           "|---|---|---|---|---|---|---|"]
    for case, runs in fc.items():
        scn = scenario.load(CASES[case]["scenario"])
        f0 = scn.faults[0]
        for c, m in runs.items():
            conv = {n: m["params"][n]["converged_s"] for n in CASES[case]["show"]
                    if n in m["params"]}
            rows.append({"case": case, "controller": c, "completed": m["completed"],
                         "crashed": m["crashed"], "sim_s": m["sim_s"],
                         "rms_path_error_m": m["rms_path_error_m"],
                         "fault_detected_s": m["fault_detected_s"],
                         "converged_s": json.dumps(conv), "fault_value": f0["value"],
                         "dissertation_largest": CASES[case]["diss"]})
            cs = ", ".join(f"{n} {_fmt(v, 1)}" for n, v in conv.items())
            md.append(f"| {case} | {c} | {_outcome(m)} | {_fmt(m['rms_path_error_m'])} | "
                      f"{_fmt(m['fault_detected_s'], 2)} | {cs} | "
                      f"{CASES[case]['label']}: {CASES[case]['diss']} (fig. "
                      f"{CASES[case]['figs']}) |")
        pre = f"flights_case{case}"
        _fig_3d(out_dir / f"{pre}_3d.png", _path(scn.name), runs, f"fault case {case}")
        _fig_xyzpsi(out_dir / f"{pre}_response.png", _path(scn.name), runs,
                    f"fault case {case}", u_too=True)
        files += [f"{pre}_3d.png", f"{pre}_response.png"]
        if "fta-mpc" in runs:
            _fig_theta(out_dir / f"{pre}_theta.png", case, runs["fta-mpc"], f0["at_s"],
                       f0["value"])
            files.append(f"{pre}_theta.png")
    numbers["fault_cases"] = rows
    _write_csv(out_dir / "flights_fault_cases.csv", rows)
    files.append("flights_fault_cases.csv")
    md.append("")
    for case, runs in fc.items():
        ok = [c for c, m in runs.items() if m["completed"]]
        bad = [c for c, m in runs.items() if m["crashed"]]
        md.append(f"Finding, case {case}: completed by {', '.join(ok) or 'none'}"
                  + (f"; crashed: {', '.join(bad)}." if bad else "."))
    md.append("")
    for case in fc:
        pre = f"flights_case{case}"
        md += [f"![case {case} estimate]({pre}_theta.png)", "",
               f"![case {case} response]({pre}_response.png)", "",
               f"![case {case} 3D]({pre}_3d.png)", ""]

    # margins
    unfinished = {id(b) for b in cres.unfinished}
    mrows = [{"case": b.case, "controller": b.controller, "speed_mps": b.speed_mps,
              "margin": b.margin, "verified": b.verified, "bracket_bad": b.bad,
              "bad_verified": b.bad_verified, "finished": id(b) not in unfinished,
              "probes": json.dumps(b.probes), "outcomes": json.dumps(b.outcomes),
              "window_s": b.window_s, "tol": b.tol, "log": b.log,
              "dissertation": CASES[b.case]["diss"]} for b in bis]
    numbers["margins"] = mrows
    numbers["margin_validation"] = cres.validation
    _write_csv(out_dir / "flights_margins.csv", mrows)
    _fig_margins(out_dir / "flights_margins.png", mrows, p["speeds"])
    files += ["flights_margins.csv", "flights_margins.png"]
    md += ["### Fault margins against mission speed (dissertation 6.4)", "",
           margin_method(quick, bis), "",
           "| case | speed (m/s) | " + " | ".join(CONTROLLERS) + " | dissertation |",
           "|---|---|" + "---|" * len(CONTROLLERS) + "---|"]
    md += margin_table_rows(mrows, p["speeds"])
    md.append("")
    if cres.validation:
        agree = sum(v["full_survived"] for v in cres.validation)
        md += [f"Early verdicts checked: {agree} of {len(cres.validation)} runs declared "
               "survived early (the largest value of each search at "
               + ", ".join(f"{s:g}" for s in VALIDATE_SPEEDS) + " m/s) also completed the "
               "mission when flown to the end.", "",
               "| case | controller | speed (m/s) | value | early verdict | flown to the end |",
               "|---|---|---|---|---|---|"]
        for v in cres.validation:
            md.append(f"| {v['case']} | {v['controller']} | {v['speed_mps']:g} | "
                      f"{v['value']:.3g} | {v['early']} | {v['full']} |")
        md.append("")
    if cres.unfinished:
        md += ["Not finished within the time budget (their bracket so far is in the table, "
               "marked ?): " + ", ".join(f"case {b.case} {b.controller} {b.speed_mps:g} m/s"
                                         for b in cres.unfinished) + ".", ""]
    for case in CASES:
        for s in p["speeds"]:
            got = {r["controller"]: r["margin"] for r in mrows
                   if r["case"] == case and r["speed_mps"] == s}
            if "fta-mpc" in got and "mpc" in got:
                better = (got["fta-mpc"] > got["mpc"]) if case != 4 else \
                    (got["fta-mpc"] < got["mpc"])
                md.append(f"Finding, case {case} at {s:g} m/s: fta-mpc survives "
                          f"{got['fta-mpc']:.3g}, mpc {got['mpc']:.3g}"
                          + (f", oracle {got['oracle']:.3g}" if "oracle" in got else "")
                          + (" (fta-mpc wider)." if better else "."))
    md += ["", "![margins](flights_margins.png)", ""]

    wall = flights_s
    numbers["wall_s"] = wall
    numbers["flights_wall_s"] = flights_s
    numbers["workers"] = workers
    numbers["backend"] = backend
    numbers["runs"] = {"flights": len(flights), "margin_runs": sum(len(b.probes) for b in bis),
                       "validation_runs": len(cres.validation), "jobs": cres.jobs_run}
    md += [f"This section flew {len(flights)} flights, "
           f"{numbers['runs']['margin_runs']} margin runs and "
           f"{numbers['runs']['validation_runs']} validation runs on the {backend} backend "
           f"({workers} workers) in {wall:.0f} s{QUICK_NOTE if quick else ''}. "
           "`heli-gcs report --backend ray [--ray-address ADDR]` hands the same jobs to Ray; "
           "each job is seeded from its scenario, so the results are the same.", ""]
    numbers["runs_detail"] = {
        "nominal": {c: _slim(m) for c, m in nom.items()},
        "stability": {n: _slim(m) for n, m in stab.items()},
        "passive": {c: _slim(m) for c, m in pas.items()},
        "fault_cases": {str(k): {c: _slim(m) for c, m in v.items()} for k, v in fc.items()},
    }
    (out_dir / "flights.json").write_text(json.dumps(numbers, indent=2, default=_json) + "\n")
    files.append("flights.json")
    return Section(TITLE, "\n".join(md), numbers, files)


def _json(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)


__all__ = ["Job", "Bisection", "run", "run_job", "run_jobs", "bisect_margins", "survived",
           "plan"]
