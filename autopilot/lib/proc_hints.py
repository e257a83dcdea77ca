"""Process hints for a loop with a deadline: the garbage collector settled after start-up, and a
scheduling priority asked for where the system grants it.

Garbage collector. Start-up (numpy, scipy, pymavlink's dialect, the model tables) leaves about
100,000 objects the cyclic collector walks again on every full collection; measured in the
autopilot over MAVLink, a generation-2 collection took 26-58 ms of CPU and a generation-1 one
up to 3.5 ms, where a control period at ``--speed 8`` is 2.5 ms. ``settle_gc`` collects once,
then moves everything alive into the permanent generation (``gc.freeze``, as CPython's docs
advise for a long-lived process after start-up): later collections only walk what the loop
itself allocated since, and the young generation's threshold is raised so that they come less
often (the loop allocates no reference cycles of its own to speak of).

Priority. ``raise_priority`` asks the kernel for a better nice value (``os.setpriority``; only
a privileged process may lower its nice value below 0, anyone may leave it as it is). Refused,
it changes nothing and says so: a hint, never a requirement.
"""

from __future__ import annotations

import gc
import os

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
