"""A process started by the launcher (gcs_tools.procs) stops when the launcher dies, however it
dies: a killed test runner or demo leaves no plant or autopilot running on."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import textwrap

import pytest

from autopilot.lib import proc_hints

LAUNCHER = textwrap.dedent("""
    import re, sys
    from gcs_tools.procs import Proc
    p = Proc([sys.executable, "-m", {module!r}, "--lockstep", "--rerun", "off" {extra}])
    p.wait_for_line(re.compile({ready!r}))
    print(p.popen.pid, flush=True)
    sys.stdin.read()  # until killed
""")


def _wait_exit(pid: int, timeout_s: float) -> bool:
    """Block on a pidfd until pid exits (no polling, no sleep); False on timeout."""
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        return True
    try:
        return bool(select.select([fd], [], [], timeout_s)[0])
    finally:
        os.close(fd)


@pytest.mark.skipif(not hasattr(os, "pidfd_open"), reason="needs pidfd_open (Linux)")
@pytest.mark.parametrize("module", ["sitl.cli", "autopilot.cli"])
def test_a_child_stops_when_its_launcher_is_killed(module, tmp_path):
    if module == "autopilot.cli":  # a plant and a GCS at ports nobody listens on (discard)
        extra = ', "--plant", "127.0.0.1:9", "--gcs", "udpout:127.0.0.1:9", "--params", ' \
            f'{str(tmp_path / "ap.parm")!r}'
        ready = "ready"
    else:
        extra, ready = ', "--port", "0"', "listening on"
    code = LAUNCHER.format(module=module, extra=extra, ready=ready)
    launcher = subprocess.Popen([sys.executable, "-c", code],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    child = None
    try:
        assert launcher.stdout is not None
        child = int(launcher.stdout.readline())
        os.kill(launcher.pid, signal.SIGKILL)  # no chance to stop its children
        launcher.wait()
        assert _wait_exit(child, 20.0), f"{module} still running after its launcher died"
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
        if child is not None:
            try:
                os.killpg(child, signal.SIGKILL)
            except ProcessLookupError:
                pass


def test_no_launcher_named_no_watch():
    assert proc_hints.exit_with_parent({}) is None


def test_a_launcher_further_up_is_not_ours_to_watch():
    # the variable inherited through a process in between: that launcher is alive but is not
    # our parent; nothing is watched, nothing signalled
    assert proc_hints.exit_with_parent({proc_hints.PARENT_ENV: "1"}) is None


def test_a_malformed_launcher_pid_is_a_clear_error():
    with pytest.raises(ValueError, match="not a process id"):
        proc_hints.exit_with_parent({proc_hints.PARENT_ENV: "abc"})


def test_a_launcher_killed_but_not_yet_reaped_counts_as_gone():
    # the race CI hit: the launcher killed while the child was still starting; the child,
    # reparented, found the launcher a zombie (os.kill(pid, 0) succeeds on one) and took it for
    # a launcher further up, alive, so it watched nothing and flew on
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    try:
        os.waitid(os.P_PID, p.pid, os.WEXITED | os.WNOWAIT)  # exited, left a zombie
        os.kill(p.pid, 0)  # a zombie still answers
        assert proc_hints._exited(p.pid)
        assert not proc_hints._exited(os.getpid())
    finally:
        p.wait()
