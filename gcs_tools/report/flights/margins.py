"""The fault margins: for each fault case, controller and mission speed, the largest fault
survived, found by bisection on the fault magnitude (:class:`Bisection`), and the campaign that
flies the searches and the fixed flights on a backend (:func:`campaign`).

:func:`campaign` keeps the backend's slots busy: the fixed flights first, then the margin probes
(each bisection proposes its next probe as soon as its last one is back), then the validation
runs; the results depend only on the jobs, not on the order they finish in, so both backends
give the same numbers (tests/test_report_margins.py). The oracle's search of a case and speed is
the ceiling of the others' (:func:`oracle_ceiling`); :func:`early_validation` flies an early
"survived" verdict again to the end; :func:`fault_case_flight` names the fault-case flight that
is a probe flown to the end, so it is not flown twice. :func:`line_verdict` says whether the
adaptive controller's margin is at least ``LINE`` of the oracle's in a cell, from the two
brackets, and :func:`refine_to_line` searches a cell further while its brackets straddle that
line.
"""

from __future__ import annotations

import hashlib
import math
import pickle
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from autopilot.lib.atomic import atomic_write
from gcs_tools import scenario
from gcs_tools.report.flights.backends import LocalBackend
from gcs_tools.report.flights.cases import (
    CASES,
    LINE,
    REFINE_TOL_FRACTION,
    VALIDATE_SPEEDS,
    fault_size,
)
from gcs_tools.report.flights.jobs import Job
from gcs_tools.report.flights.watch import survived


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
    # the flights' conditions beyond the case and speed (the wind sweep's): the scenario's wind
    # replaced, CoreConfig overrides, the seed (None: the scenario's)
    wind: tuple[tuple[str, float], ...] = ()
    core: tuple[tuple[str, Any], ...] = ()
    seed: int | None = None
    # seeded by a ceiling: search only up to its margin (is the ceiling's margin survived, and
    # if not, how far short), instead of probing its bracket
    capped: bool = False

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

    @property
    def cell(self) -> tuple:
        """The conditions it searches in (all but the controller): its ceiling's are the same."""
        return (self.case, self.speed_mps, self.wind, self.core, self.seed)

    def job(self, value: float) -> Job:
        return Job(CASES[self.case]["scenario"], self.controller, speed_mps=self.speed_mps,
                   fault_value=value, window_s=self.window_s, watch=self.window_s is None,
                   seed=self.seed, wind=self.wind, core=self.core)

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

    def reopen(self, tol: float) -> None:
        """Search on until the bracket is no wider than tol (a finished search refined)."""
        self.tol = tol
        self.steps = max(self.steps, self.halvings + 1)
        self.done = not self.bad_verified or self._narrow()

    def seed_from(self, ceiling: Bisection) -> None:
        """Probe the ceiling's (the oracle's) bracket next: its margin, then its first fail.

        capped: the ceiling's margin becomes this search's extreme (probed first; below it on
        a fail); nothing to fly when the ceiling survived no probe."""
        if self.capped:
            if ceiling.verified:
                self.bad = self.extreme = ceiling.ok
            else:
                self.done = True
            return
        g = [ceiling.ok] if ceiling.verified else []
        if ceiling.bad_verified:
            g.append(ceiling.bad)
        self.guesses = self.guesses + [v for v in g if v not in self.guesses]


@dataclass(frozen=True)
class LineVerdict:
    """Is the adaptive controller's margin at least `line` of the oracle's, from the brackets.

    Each true margin lies in [its search's largest survived, its smallest failed) (its ``ok``
    and ``bad``; a search that survived the extreme has the extreme at both ends: the range is
    the claim). lo and hi bound the ratio of the fault sizes (cases.fault_size): "met" when
    even the lowest ratio reaches the line, "short" when even the highest does not, "open"
    when the brackets straddle it."""

    verdict: str  # "met", "short" or "open"
    lo: float
    hi: float
    line: float = LINE


def _size_bracket(case: int, ok: float, bad: float, bad_verified: bool) -> tuple[float, float]:
    lo = fault_size(case, ok)
    return lo, (fault_size(case, bad) if bad_verified else lo)


def verdict_of(case: int, f: tuple[float, float, bool], o: tuple[float, float, bool],
               line: float = LINE) -> LineVerdict:
    """The verdict from two brackets, each (ok, bad, bad_verified): f the adaptive
    controller's, o the oracle's, in one cell of `case`."""
    f_lo, f_hi = _size_bracket(case, *f)
    o_lo, o_hi = _size_bracket(case, *o)
    lo = f_lo / o_hi if o_hi > 0 else math.inf
    hi = f_hi / o_lo if o_lo > 0 else math.inf
    if lo >= line:
        return LineVerdict("met", lo, hi, line)
    if f[2] and f_hi <= line * o_lo:
        return LineVerdict("short", lo, hi, line)
    return LineVerdict("open", lo, hi, line)


def line_verdict(f: Bisection, o: Bisection, line: float = LINE) -> LineVerdict:
    """The verdict of f (fta-mpc's search) against o (the oracle's, the same cell)."""
    return verdict_of(f.case, (f.ok, f.bad, f.bad_verified), (o.ok, o.bad, o.bad_verified),
                      line)


def refine_to_line(bis: list[Bisection], controller: str = "fta-mpc", line: float = LINE,
                   fraction: float = REFINE_TOL_FRACTION) -> Callable[[], None]:
    """A campaign's ``refine``: every cell whose `controller` and oracle searches have both
    finished and straddle the line (:func:`line_verdict` "open") is searched further, the wider
    of the two brackets (the oracle's scaled by the line, on the fault-size scale) halved once
    more, until the verdict is decided or both brackets are no wider than `fraction` of their
    case's tolerance. The choice depends only on the searches' results, so every backend
    refines the same way."""
    oracle = {b.cell: b for b in bis if b.controller == "oracle"}
    pairs = [(b, oracle[b.cell]) for b in bis if b.controller == controller and b.cell in oracle]

    def refine() -> None:
        for f, o in pairs:
            if not (f.done and o.done) or line_verdict(f, o, line).verdict != "open":
                continue
            cands = []
            for b, k in ((f, 1.0), (o, line)):
                lo, hi = _size_bracket(b.case, b.ok, b.bad, b.bad_verified)
                if b.tol is not None and b.bad_verified and \
                        b.width > fraction * CASES[b.case]["tol"] + 1e-12:
                    cands.append((k * (hi - lo), b))
            if cands:
                b = max(cands, key=lambda c: c[0])[1]
                b.reopen(0.5 * b.width)
    return refine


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
    jobs_cached: int = 0  # of the results, taken from the cache (an earlier run's)


class _Done:
    """A result at hand (from the cache), in place of a backend's handle."""

    def __init__(self, m: dict[str, Any], job: Job) -> None:
        self.m, self.job = m, job


class _Cached:
    """A backend's jobs, their results kept in cache_dir (one file per job) and taken from
    there when the same job comes again; no cache when cache_dir is None."""

    def __init__(self, backend, cache_dir: Path | None) -> None:
        self.backend, self.cache_dir = backend, cache_dir
        self.jobs_of: dict[Any, Job] = {}
        self.hits = 0  # results taken from the cache

    def _key(self, job: Job) -> Path:
        return Path(self.cache_dir) / (hashlib.sha1(repr(job).encode()).hexdigest() + ".pkl")

    def submit(self, job: Job):
        """The backend's handle, or a _Done when the result is kept already."""
        if self.cache_dir is not None and self._key(job).is_file():
            with self._key(job).open("rb") as f:
                done = _Done(pickle.load(f), job)
            self.hits += 1
            return done
        h = self.backend.submit(job)
        self.jobs_of[h] = job
        return h

    def result(self, h) -> dict[str, Any]:
        if isinstance(h, _Done):
            return h.m
        m = self.backend.result(h)
        job = self.jobs_of.pop(h)
        if self.cache_dir is not None:
            atomic_write(self._key(job), pickle.dumps(m))
        return m


def campaign(bis: list[Bisection], backend, flights: list[Job] = (),
             ceiling: Callable[[Bisection], Bisection | None] | None = None,
             validate: Callable[[Bisection], Job | None] | None = None,
             done: Callable[[], None] | None = None,
             budget_s: float | None = None,
             reuse: Callable[[Job], int | None] | None = None,
             cache_dir: Path | None = None,
             refine: Callable[[], None] | None = None) -> CampaignResult:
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
    refine(): called whenever results have come in; it may reopen finished bisections
    (:func:`refine_to_line`), whose further probes then come like any other's.
    """
    t0 = time.monotonic()
    cached = _Cached(backend, cache_dir)
    submit, result = cached.submit, cached.result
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
        if refine is not None:
            refine()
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
    return CampaignResult(f_res, bis, val, [b for b in bis if not b.done], n,
                          jobs_cached=cached.hits)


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


def fault_case_flight(faults: list[Job]) -> Callable[[Job], int | None]:
    """The index (in faults) of the fault-case flight that is this probe flown to the end."""
    def idx(job: Job) -> int | None:
        for i, f in enumerate(faults):
            scn = scenario.load(f.scenario)
            if (f.scenario, f.controller, f.seed) == (job.scenario, job.controller, job.seed) \
                    and scn.mission and job.speed_mps == scn.mission["speed_mps"] \
                    and job.fault_value == scn.faults[0]["value"] and job.window_s is None \
                    and (f.wind, f.core) == (job.wind, job.core):
                return i
        return None
    return idx


def oracle_ceiling(bis: list[Bisection]) -> Callable[[Bisection], Bisection | None]:
    """The oracle's bisection of the same cell (case, speed, wind, core settings, seed; None
    for the oracle's own)."""
    idx = {b.cell: b for b in bis if b.controller == "oracle"}
    return lambda b: None if b.controller == "oracle" else idx.get(b.cell)


def offset(f: Callable[[Job], int | None], n: int) -> Callable[[Job], int | None]:
    """f, its index shifted by n (an index into a longer list)."""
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


def max_probes(bis: list[Bisection]) -> int:
    """The most probes the searches can take (the progress bar's denominator; most end
    sooner)."""
    return sum(min(b.steps, math.ceil(math.log2(max(b.width / b.tol, 1.0))))
               if b.tol else b.steps for b in bis) + len(bis)
