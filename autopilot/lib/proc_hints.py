"""Process hints for a loop with a deadline: the garbage collector settled after start-up, and a
scheduling priority asked for where the system grants it.

Garbage collector. Start-up (numpy, scipy, pymavlink's dialect, the model tables) leaves about
100,000 objects the cyclic collector walks again on every full collection; measured in the
autopilot over MAVLink (a 30 s lockstep flight, start-up included), a generation-2 collection
took 26-58 ms of CPU and a generation-1 one up to 3.5 ms, where a control period at
``--speed 8`` is 2.5 ms; settled, the same processes made no collection at all in a 20 s
flight at ``--speed 8``. ``settle_gc`` collects once,
then moves everything alive into the permanent generation (``gc.freeze``, as CPython's docs
advise for a long-lived process after start-up): later collections only walk what the loop
itself allocated since, and the young generation's threshold is raised so that they come less
often (the loop allocates no reference cycles of its own to speak of).

Priority. ``realtime_priority`` asks for the real-time class (SCHED_FIFO at a given priority,
as ArduPilot's Linux HAL runs its main loop): such a process runs as soon as it is ready,
before any ordinary one, whatever the machine's load (the kernel still keeps 5 % of each CPU
for ordinary processes, ``sched_rt_runtime_us``; the loops block in select between cycles, so
they take only what their work needs). Refused (not privileged, or a container without the
capability), it falls back to ``raise_priority``, a better nice value (``os.setpriority``); and
refused again, it changes nothing and says so: a hint, never a requirement. Measured on the
project's 2-core machine under a load of 20-28 (other engineers' test runs): at ``--speed 8``
the autopilot at nice -10 still lost the CPU 407 times in 147 cycles and the flight crashed.

Launcher. A process started by a launcher (``gcs_tools.procs``: the demo, scenarios, tests) runs
in its own session, so a terminal's Ctrl-C or a killed test runner would leave it flying on.
The launcher names itself in the environment (:data:`PARENT_ENV`); ``exit_with_parent`` then
stops the process, through its own SIGTERM handler, when that launcher is gone, however it died.
"""

from __future__ import annotations

import gc
import os
import select
import signal
import threading
import time

GEN0_THRESHOLD = 10_000  # young objects between collections (CPython's default: 700)


def settle_gc(gen0_threshold: int = GEN0_THRESHOLD) -> int:
    """Collect, freeze what is alive, raise the young generation's threshold; returns the
    number of objects frozen."""
    if gen0_threshold < 1:
        raise ValueError(f"gen0_threshold={gen0_threshold}: must be at least 1")
    gc.collect()
    gc.freeze()
    _, g1, g2 = gc.get_threshold()
    gc.set_threshold(gen0_threshold, g1, g2)
    return gc.get_freeze_count()


PARENT_ENV = "HELI_PARENT_PID"  # set by the launcher: the pid whose death ends this process


def exit_with_parent(environ: dict[str, str] | None = None,
                     poll_s: float = 0.5) -> threading.Thread | None:
    """If the environment names a launcher (:data:`PARENT_ENV`), send this process SIGTERM when
    the launcher exits; returns the watching (daemon) thread, None when no launcher is named.

    The watch blocks on a pidfd of the launcher (Linux), else polls ``os.getppid`` every
    poll_s. (Not PR_SET_PDEATHSIG: it fires when the launcher's *thread* that started us ends,
    which a launcher's worker thread does long before the launcher.) A launcher already gone
    when this is called signals at once; one alive that is not our parent (the variable
    inherited through a process in between) is not ours to watch."""
    raw = (os.environ if environ is None else environ).get(PARENT_ENV)
    if not raw:
        return None
    try:
        parent = int(raw)
    except ValueError:
        raise ValueError(f"{PARENT_ENV}={raw!r}: not a process id") from None

    def gone() -> None:
        os.kill(os.getpid(), signal.SIGTERM)

    if os.getppid() != parent:
        if _exited(parent):  # the launcher died before we looked: orphaned already
            gone()
        return None  # else named by a launcher further up (inherited through another process)
    pidfd = None
    if hasattr(os, "pidfd_open"):
        try:
            pidfd = os.pidfd_open(parent)
        except OSError:
            pidfd = None

    def watch() -> None:
        if pidfd is not None:
            select.select([pidfd], [], [])  # readable once the launcher has exited
        else:
            while os.getppid() == parent:
                time.sleep(poll_s)
        gone()

    t = threading.Thread(target=watch, name="exit-with-parent", daemon=True)
    t.start()
    return t


def _exited(pid: int) -> bool:
    """Whether pid has exited, a zombie not yet reaped by its parent included (``os.kill(pid,
    0)`` succeeds on a zombie: a launcher killed a moment ago still answers it)."""
    if hasattr(os, "pidfd_open"):
        try:
            fd = os.pidfd_open(pid)
        except ProcessLookupError:
            return True
        except OSError:
            fd = None
        if fd is not None:
            try:
                return bool(select.select([fd], [], [], 0)[0])  # readable once it has exited
            finally:
                os.close(fd)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        pass
    return False


def raise_priority(nice: int) -> tuple[bool, str]:
    """Ask for the nice value ``nice`` (-20 best .. 19 worst) for this process; (granted, what
    happened) for the log. Already at it or better: nothing to do."""
    if not -20 <= nice <= 19:
        raise ValueError(f"nice={nice}: must be in -20..19")
    if not hasattr(os, "setpriority"):
        return False, "process priority: not available on this system"
    try:
        now = os.getpriority(os.PRIO_PROCESS, 0)
        if now <= nice:
            return True, f"process priority: nice {now} already"
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except OSError as e:
        return False, f"process priority: nice {nice} refused ({e.strerror or e})"
    return True, f"process priority: nice {nice}"


def realtime_priority(fifo_priority: int, fallback_nice: int = -10) -> tuple[bool, str]:
    """SCHED_FIFO at fifo_priority (1..99) for this process, else the nice value fallback_nice
    (``raise_priority``); (granted, what happened) for the log."""
    if not 1 <= fifo_priority <= 99:
        raise ValueError(f"fifo_priority={fifo_priority}: must be in 1..99")
    why = "not available on this system"
    if hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))
            return True, f"process priority: SCHED_FIFO {fifo_priority}"
        except OSError as e:
            why = f"refused ({e.strerror or e})"
    ok, text = raise_priority(fallback_nice)
    return ok, f"{text}; SCHED_FIFO {why}"


class FifoGuard:
    """The real-time class's safety valve: a process in SCHED_FIFO whose work has outgrown its
    CPU (the plant at a speed factor it cannot keep up with) would leave ordinary processes
    only the kernel's 5 % reserve for as long as it runs; ``check``, called about once a
    second, puts it back in the ordinary class (at fallback_nice) once its CPU share over the
    last window_s passed max_share. Inert in a process that is not in SCHED_FIFO."""

    def __init__(self, max_share: float = 0.9, window_s: float = 2.0,
                 fallback_nice: int = -10) -> None:
        if not 0.0 < max_share <= 1.0 or window_s <= 0.0:
            raise ValueError(f"FifoGuard: 0 < max_share={max_share} <= 1, "
                             f"window_s={window_s} > 0")
        self.max_share = max_share
        self.window_s = window_s
        self.fallback_nice = fallback_nice
        self._start: tuple[float, float] | None = None
        self._fifo: bool | None = None  # in SCHED_FIFO at the first check (else inert)
        self.demoted = False

    def check(self, wall_s: float, cpu_s: float) -> str | None:
        """At wall time wall_s (monotonic) with cpu_s of CPU used so far: the log line when
        this demoted the process, else None."""
        if self._fifo is None:
            self._fifo = hasattr(os, "sched_getscheduler") and \
                os.sched_getscheduler(0) == os.SCHED_FIFO
        if self.demoted or not self._fifo:
            return None
        if self._start is None or wall_s < self._start[0]:
            self._start = (wall_s, cpu_s)
            return None
        w0, c0 = self._start
        if wall_s - w0 < self.window_s:
            return None
        self._start = (wall_s, cpu_s)
        share = (cpu_s - c0) / (wall_s - w0)
        if share <= self.max_share:
            return None
        self.demoted = True
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError as e:
            return f"process priority: {share:.0%} of a CPU, SCHED_FIFO kept ({e})"
        return (f"process priority: {share:.0%} of a CPU over {wall_s - w0:.1f} s in SCHED_FIFO:"
                f" back to the ordinary class ({raise_priority(self.fallback_nice)[1]})")


class SchedClock:
    """Two clocks of this thread for a loop with a deadline, to tell why it was late: the time
    it spent ready but not running (waiting on a run queue: preempted, or woken late because
    the CPUs were taken; the second field of Linux's ``/proc/thread-self/schedstat``, ns; 0
    where there is none), and the time the garbage collector ran (``gc.callbacks``), with the
    number of collections; and the time the machine's virtual CPUs were taken by the host
    (steal, /proc/stat, in clock ticks of 10 ms: a stall no process on the machine can see
    otherwise). ``close`` stops counting."""

    def __init__(self) -> None:
        try:
            self._fd: int | None = os.open("/proc/thread-self/schedstat", os.O_RDONLY)
        except OSError:
            self._fd = None
        try:
            self._stat: int | None = os.open("/proc/stat", os.O_RDONLY)
            self._tick_s = 1.0 / os.sysconf("SC_CLK_TCK")
        except (OSError, ValueError, AttributeError):
            self._stat = None
        self.gc_s = 0.0
        self.gc_n = 0
        self._gc_t0 = 0.0
        gc.callbacks.append(self._on_gc)

    def _on_gc(self, phase: str, info: dict) -> None:  # noqa: ARG002
        if phase == "start":
            self._gc_t0 = time.perf_counter()
        else:
            self.gc_s += time.perf_counter() - self._gc_t0
            self.gc_n += 1

    def run_delay_s(self) -> float:
        """Seconds this thread has waited on a run queue so far (0 where not known)."""
        if self._fd is None:
            return 0.0
        try:
            return int(os.pread(self._fd, 128, 0).split()[1]) * 1e-9
        except (OSError, IndexError, ValueError):
            return 0.0

    def steal_s(self) -> float:
        """CPU seconds the host has taken from this machine's CPUs so far (0 where unknown)."""
        if self._stat is None:
            return 0.0
        try:
            return int(os.pread(self._stat, 256, 0).split(b"\n", 1)[0].split()[8]) * \
                self._tick_s
        except (OSError, IndexError, ValueError):
            return 0.0

    def close(self) -> None:
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)
        for fd in (self._fd, self._stat):
            if fd is not None:
                os.close(fd)
        self._fd = self._stat = None
