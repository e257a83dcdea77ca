"""Real time: where the wall-clock time between two control cycles went, so that a deadline
overrun can be told apart by its cause (``RtTrace``), and the wall-clock budget a cycle has
left (``RtTrace.budget_s``: the deadline-aware cycle, autopilot.vehicle.loop).

The loop marks its parts (:meth:`RtTrace.add`: the cycle before the command, FlightCore.step,
the work after the command, the ground stations' messages, housekeeping, the mission
protocol's timers) and its waits in select (:meth:`idle_begin` / :meth:`idle_end`). Two more
clocks come from the kernel and the interpreter:

- the time this thread spent ready but not running (waiting on a run queue: preempted, or
  woken late because the CPUs were taken), the second field of Linux's
  ``/proc/thread-self/schedstat`` (``sched_info``: run_delay, ns); absent elsewhere (0);
- the time the garbage collector ran (``gc.callbacks``).

An overrun (autopilot.vehicle.plant) is judged over the span since the cycle before it started
(:meth:`explain`): the largest share among preempted (run queue), gc, each part of the loop's
own work, and "plant late" (the loop waited in select and the states then came in a burst: the
plant, not this process, fell behind). The cause, and every figure, go to stderr; the exit
summary counts the causes (``causes``).
"""

from __future__ import annotations

import time
from collections import Counter, deque

from autopilot.lib import proc_hints

# rx: from the read to the cycle (decoding the batch, the older states taken in); guid: the
# land detector, navigation, guidance, the mission; pre: the rest before FlightCore.step;
# post: after the command (reports, telemetry, the flight view)
# model: the model update after them (autopilot.vehicle.loop)
PARTS = ("rx", "guid", "pre", "step", "post", "model", "gcs", "house", "missions")
SPEED_WINDOW = 100  # cycles over which the plant's speed (simulation per wall second) is taken


def blame(span: float, cpu: float, run_queue: float, idle: float, steal: float, gc_s: float,
          burst: float, parts: dict[str, float]) -> str:
    """The cause of an overrun from the wall span since the last cycle began and what it held
    (seconds): this thread's CPU time, its wait on the run queue, its wait in select (idle),
    the host's steal, the collector's time, the plant's burst (how much further the
    simulation moved than the wall clock allowed), and the wall time of each part of the loop.
    The largest share wins: "host stole the CPU" (the steal, or the wall time neither running
    as this machine sees it, nor on the run queue, nor asleep in select), "preempted" (the run
    queue), "gc", "plant late" (asleep in select, or the burst), "busy PART" (the CPU time
    less the collector's, shared among the parts by their wall time; "other": the loop
    itself)."""
    asleep = max(0.0, idle - run_queue)
    lost = max(0.0, span - cpu - run_queue - asleep)
    shares = {"host stole the CPU": max(steal, lost), "preempted": run_queue, "gc": gc_s,
              "plant late": max(asleep, burst)}
    other = max(0.0, span - sum(parts.values()) - idle)
    busy_wall = sum(parts.values()) + other
    scale = min(1.0, max(0.0, cpu - gc_s) / busy_wall) if busy_wall > 0.0 else 0.0
    shares.update({f"busy {k}": v * scale for k, v in parts.items()})
    shares["busy other"] = other * scale
    return max(shares, key=lambda k: shares[k])


class RtTrace:
    def __init__(self) -> None:
        self.clock = proc_hints.SchedClock()
        self.parts = dict.fromkeys(PARTS, 0.0)  # wall s since the last cycle began
        self.idle_s = 0.0
        self._gc0 = (0.0, 0)
        self.slowest = ("", 0.0)  # the slowest single message handled since the last cycle
        self._idle_t0: float | None = None
        self.rx_wall = 0.0  # when the last wait in select ended (what came was read then)
        self.cycle_wall: float | None = None  # when the last cycle began
        self._cycle_delay = 0.0  # run_delay then
        self._cycle_steal = 0.0  # the host's steal then
        self._cycle_cpu = 0.0  # this thread's CPU time then
        self.last_cycle: dict[str, float] = {}  # the last cycle's parts (pre, step, post)
        self.last_note = ""  # what its model update cost, if it made one
        self._points: deque[tuple[float, int]] = deque(maxlen=SPEED_WINDOW)
        self.causes: Counter[str] = Counter()
        self.deferred = 0  # cycles whose model update was deferred (defer_model)
        self._model_waits = 0  # ... in a row, now

    def close(self) -> None:
        self.clock.close()
    def add(self, part: str, wall_s: float, what: str = "") -> None:
        self.parts[part] += wall_s
        if what and wall_s > self.slowest[1]:
            self.slowest = (what, wall_s)

    def idle_begin(self) -> None:
        self._idle_t0 = time.perf_counter()

    def idle_end(self) -> float:
        """The wait in select is over: now (what came is timed from here)."""
        now = self.rx_wall = time.perf_counter()
        if self._idle_t0 is not None:
            self.idle_s += now - self._idle_t0
            self._idle_t0 = None
        return now

    def speed(self) -> float | None:
        """Simulation seconds per wall second over the last SPEED_WINDOW cycles (None until
        known)."""
        if len(self._points) < 10:
            return None
        (w0, t0), (w1, t1) = self._points[0], self._points[-1]
        return (t1 - t0) * 1e-6 / (w1 - w0) if w1 > w0 and t1 > t0 else None

    def budget_s(self, wall_begun: float, dt_us: int, now: float) -> float | None:
        """Wall seconds left of the control period for the cycle begun at wall_begun (None
        while the speed is not known)."""
        sp = self.speed()
        if sp is None:
            return None
        return dt_us * 1e-6 / sp - (now - wall_begun)

    def defer_model(self, now: float, dt_us: int, reserve_s: float, max_in_row: int) -> bool:
        """Whether the cycle begun at ``cycle_wall`` defers its model update (FlightCore.step's
        defer_model): less than reserve_s of the period left now, and not deferred max_in_row
        cycles in a row already (the update then runs, late); counted in ``deferred``."""
        left = self.budget_s(self.cycle_wall or now, dt_us, now)
        if left is None or left >= reserve_s or self._model_waits >= max_in_row:
            self._model_waits = 0
            return False
        self._model_waits += 1
        self.deferred += 1
        return True

    def short_of(self, now: float, dt_us: int, reserve_s: float) -> bool:
        """Less than reserve_s of the period of the cycle begun at ``cycle_wall`` left now
        (False while the speed is not known)."""
        left = self.budget_s(self.cycle_wall or now, dt_us, now)
        return left is not None and left < reserve_s

    def period_s(self, dt_us: int) -> float | None:
        """The control period in wall seconds (None while the speed is not known)."""
        sp = self.speed()
        return None if sp is None else dt_us * 1e-6 / sp

    def reset_speed(self) -> None:
        self._points.clear()

    def cycle_begins(self, wall: float, t_us: int) -> None:
        """A cycle begins on the measurement at t_us: the span to explain starts again."""
        self._points.append((wall, t_us))
        self.cycle_wall = wall
        self._cycle_delay = self.clock.run_delay_s()
        self._cycle_steal = self.clock.steal_s()
        self._cycle_cpu = time.thread_time()
        for k in self.parts:
            self.parts[k] = 0.0
        self.idle_s = 0.0
        self._gc0 = (self.clock.gc_s, self.clock.gc_n)
        self.slowest = ("", 0.0)

    def explain(self, now: float, dt_us: int, t_us: int | None = None) -> str:
        """The cause of an overrun found now on the measurement at t_us (the span since the
        last cycle began), and the figures, as one line; counted in ``causes``. "plant late":
        the loop slept in select (its wait less what it spent on the run queue), or the
        simulation moved on further since the last cycle than the wall clock did (times the
        speed): the states came in a burst. The loop's own parts share the CPU time this thread
        had in proportion to their wall time; the wall time neither running (as this machine
        sees it), nor on the run queue, nor asleep is the host's (a virtual CPU taken: the
        steal of /proc/stat counts it in 10 ms ticks only)."""
        if self.cycle_wall is None:
            return "first cycle"
        span = now - self.cycle_wall
        sp = self.speed()
        burst = 0.0
        if t_us is not None and sp is not None and self._points:
            burst = max(0.0, (t_us - self._points[-1][1]) * 1e-6 / sp - span)
        delay = self.clock.run_delay_s() - self._cycle_delay
        gc_s, gc_n = self.clock.gc_s - self._gc0[0], self.clock.gc_n - self._gc0[1]
        steal = self.clock.steal_s() - self._cycle_steal
        cpu = time.thread_time() - self._cycle_cpu
        own = sum(self.parts.values())
        other = max(0.0, span - own - self.idle_s)  # receiving, decoding, the loop itself
        lost = max(0.0, span - cpu - delay - max(0.0, self.idle_s - delay))
        cause = blame(span, cpu, delay, self.idle_s, steal, gc_s, burst, self.parts)
        self.causes[cause] += 1
        period = "?" if sp is None else f"{dt_us * 1e-3 / sp:.2f}"
        return (f"cause {cause}; {span * 1e3:.2f} ms wall since the last cycle began (period "
                f"{period} ms): CPU {cpu * 1e3:.2f}, run queue {delay * 1e3:.2f}, host steal "
                f"{steal * 1e3:.0f} (unseen {lost * 1e3:.2f}), gc "
                f"{gc_s * 1e3:.2f} ({gc_n}), idle {self.idle_s * 1e3:.2f}, burst "
                f"{burst * 1e3:.2f}, own work {own * 1e3:.2f} ("
                + ", ".join(f"{k} {v * 1e3:.2f}" for k, v in self.parts.items())
                + f", other {other * 1e3:.2f}"
                + (f"; slowest {self.slowest[0]} {self.slowest[1] * 1e3:.2f}"
                   if self.slowest[0] else "")
                + "; last cycle (ms) " + ", ".join(
                    f"{k} {v:g}" if k == "model updated" else f"{k} {v * 1e3:.2f}"
                    for k, v in self.last_cycle.items()) + self.last_note)

    def summary(self) -> str:
        return ", ".join(f"{k} {n}" for k, n in self.causes.most_common()) or "none"
