"""Starting and stopping the project's processes (for the demo, scenarios and tests).

A process is started on port 0 (the OS picks a free port, no race) and reports the address it
bound on stderr ("listening on HOST:PORT"); ``start_sitl`` waits for that line, never a sleep.
``Proc`` is a context manager that stops its process (SIGTERM, then SIGKILL) however the block
ends.
"""

from __future__ import annotations

import contextlib
import os
import re
import select
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autopilot.lib.proc_hints import PARENT_ENV

_LISTEN_RE = re.compile(r"listening on ([\d.]+):(\d+)")
# heli-autopilot's flags for a lockstep vehicle that mostly waits on the ground (the test
# suite's stacks): disarmed, with home learnt, the simulation runs at most 2 x the wall clock
# instead of flat out while the ground station's exchanges and the 1 Hz (wall) heartbeats are
# waited for (flat out that was about 13 x at 0.4 of a core on a loaded 2-core machine; 2 x
# costs 0.13); armed, it flies flat out as before
IDLE_PACE = ("--idle-speedup", "2")


class Proc:
    """A child process whose stderr is collected (tail kept) and which is always stopped."""

    def __init__(self, argv: list[str], cwd: Path | None = None, env: dict | None = None):
        self.argv = argv
        # the child stops when this process is gone, however it dies (lib.proc_hints)
        env = {**(os.environ if env is None else env), PARENT_ENV: str(os.getpid())}
        self.popen = subprocess.Popen(
            argv, cwd=cwd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            # unbuffered bytes: select() on the pipe then sees every line not yet read (a text
            # reader may buffer two lines at once and select would then wait for a third)
            stderr=subprocess.PIPE, bufsize=0, env=env,
            start_new_session=True,
        )
        self.lines: deque[str] = deque(maxlen=400)
        self._ready = threading.Event()
        self._pattern: re.Pattern | None = None
        self.match: re.Match | None = None
        self._pump: threading.Thread | None = None

    def wait_for_line(self, pattern: re.Pattern, timeout_s: float = 30.0) -> re.Match:
        """Read stderr until a line matches; raise if the process exits or time runs out."""
        assert self.popen.stderr is not None
        deadline = time.monotonic() + timeout_s
        fd = self.popen.stderr
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"{self.argv[0]}: no line matching {pattern.pattern!r}; "
                                   f"stderr: {' | '.join(self.lines)}")
            r, _, _ = select.select([fd], [], [], left)
            if not r:
                continue
            line = fd.readline().decode(errors="replace")
            if not line:
                raise RuntimeError(f"{self.argv[0]} exited ({self.popen.wait()}): "
                                   f"{' | '.join(self.lines)}")
            self.lines.append(line.rstrip())
            m = pattern.search(line)
            if m:
                self._drain()
                return m

    def _drain(self) -> None:
        """Keep reading stderr in the background so the child never blocks on a full pipe."""
        def pump():
            assert self.popen.stderr is not None
            for line in self.popen.stderr:
                self.lines.append(line.decode(errors="replace").rstrip())

        self._pump = threading.Thread(target=pump, daemon=True)
        self._pump.start()

    def stop(self, timeout_s: float = 5.0) -> int:
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                self.popen.wait(timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait()
        if self._pump is not None:  # read to the end: the last lines (an exit summary) too
            self._pump.join(timeout_s)
        return self.popen.returncode

    def __enter__(self) -> Proc:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def start_sitl(*args: str, params: Path | None = None, cwd: Path | None = None,
               timeout_s: float = 30.0) -> tuple[Proc, int]:
    """Start ``heli-sitl --port 0 ...``; return the process and the port it bound."""
    argv = [sys.executable, "-m", "sitl.cli", "--port", "0", "--rerun", "off", *args]
    if params is not None:
        argv += ["--params", str(params)]
    proc = Proc(argv, cwd=cwd)
    try:
        m = proc.wait_for_line(_LISTEN_RE, timeout_s)
    except BaseException:
        proc.stop()
        raise
    return proc, int(m.group(2))


AHRS_HEALTHY = 1 << 21  # MAV_SYS_STATUS_AHRS


def resolve_rerun(rerun: str, workdir: Path) -> str:
    """'auto' (the launchers' default) -> spawn with a display, else save=<workdir>/flight.rrd;
    any other mode as given."""
    if rerun != "auto":
        return rerun
    from autopilot.lib.rerun_log import has_display

    return "spawn" if has_display() else f"save={Path(workdir) / 'flight.rrd'}"


def _rerun_args(rerun: str, rerun_id: str) -> tuple[list[str], list[str], Path | None]:
    """The --rerun flags of the plant and the autopilot; save=FILE: a part each, merged later."""
    from autopilot.lib.rerun_log import parse_mode, part_path

    mode = parse_mode(rerun)
    if mode.kind == "off":
        return ["--rerun", "off"], ["--rerun", "off"], None
    ident = ["--rerun-id", rerun_id]
    if mode.kind == "save":
        out = Path(mode.target).resolve()
        return (["--rerun", f"save={part_path(out, 'sitl')}", *ident],
                ["--rerun", f"save={part_path(out, 'autopilot')}", *ident], out)
    return ["--rerun", str(mode), *ident], ["--rerun", str(mode), *ident], None


@contextlib.contextmanager
def launch(workdir: Path, lockstep: bool = True, sitl_args: tuple[str, ...] = (),
           timeout_s: float = 30.0, rerun: str = "off", rerun_id: str | None = None,
           autopilot_args: tuple[str, ...] = ()):
    """The plant and the autopilot as subprocesses on free loopback ports, and a ground
    station connected to the autopilot and waiting until it is healthy (as MAVSDK waits before
    arming). Yields the GroundStation; both processes are stopped however the block ends.

    Parameter files: workdir/heli-sitl.parm and workdir/heli-autopilot.parm (written by the
    caller beforehand if it wants values other than the defaults).

    rerun: the flight view of both processes (autopilot.lib.rerun_log: spawn, connect[=URL],
    save=FILE.rrd, off), one recording (id rerun_id, default a new UUID). save=FILE: each
    process writes FILE's stem + .sitl.rrd / .autopilot.rrd, merged into FILE (one recording)
    once both have stopped; the parts are removed when the merge succeeds.
    autopilot_args: more heli-autopilot flags (e.g. ``--idle-speedup X``).
    """
    import uuid

    from gcs_tools.gcs import GroundStation

    rid = rerun_id or str(uuid.uuid4())
    rr_sitl, rr_ap, rr_out = _rerun_args(rerun, rid)
    step = ["--lockstep"] if lockstep else []
    try:
        with GroundStation("udpin:127.0.0.1:0") as gs:
            gport = gs.conn.port.getsockname()[1]
            with Proc([sys.executable, "-m", "sitl.cli", *step, *sitl_args, "--port", "0",
                       "--params", str(workdir / "heli-sitl.parm"), *rr_sitl]) as sitl:
                port = int(sitl.wait_for_line(_LISTEN_RE, timeout_s).group(2))
                with Proc([sys.executable, "-m", "autopilot.cli", *step, "--plant",
                           f"127.0.0.1:{port}", "--gcs", f"udpout:127.0.0.1:{gport}",
                           "--params", str(workdir / "heli-autopilot.parm"), *rr_ap,
                           *autopilot_args]) as ap:
                    ap.wait_for_line(re.compile("ready"), timeout_s)
                    gs.wait_vehicle(timeout_s=timeout_s)
                    gs.wait_message("SYS_STATUS",
                                    lambda m: m.onboard_control_sensors_health & AHRS_HEALTHY,
                                    timeout_s=timeout_s, component=1)
                    gs.processes = {"sitl": sitl, "autopilot": ap, "plant_port": port,
                                    "gcs_port": gport, "rerun_id": rid}
                    yield gs
    finally:
        if rr_out is not None:
            _merge_parts(rr_out)


MAX_VEHICLES = 32  # what one ground-station port and this machine are meant to carry


@dataclass
class Fleet:
    """N vehicles against one ground station (:func:`launch_fleet`)."""

    gs: Any  # the GroundStation owning the link (it targets vehicle 1)
    vehicles: dict[int, Any]  # system id -> GroundStation.vehicle(sysid)
    processes: dict[int, dict[str, Any]]  # system id -> {"sitl", "autopilot", "plant_port"}
    gcs_port: int

    def __getitem__(self, sysid: int) -> Any:
        return self.vehicles[sysid]


@contextlib.contextmanager
def launch_fleet(workdir: Path, n: int, lockstep: bool = True,
                 sitl_args: tuple[str, ...] = (), timeout_s: float = 30.0,
                 autopilot_args: tuple[str, ...] = ()):
    """N plant+autopilot pairs, system ids 1..N, each pair on its own free loopback ports, all
    reporting to one ground-station port, as ArduPilot's ``sim_vehicle.py -I N`` instances or
    PX4's multi-vehicle SITL report to one MAVProxy or QGroundControl. Each vehicle's files are
    in workdir/vehicle-N/ (heli-sitl.parm, heli-autopilot.parm: MAV_SYS_ID is written there;
    the rest as the caller left it). Yields a :class:`Fleet` once every vehicle is healthy;
    every process is stopped however the block ends. ValueError for n outside 1..MAX_VEHICLES,
    before anything starts. autopilot_args: more flags for every heli-autopilot."""
    from gcs_tools.gcs import GroundStation

    if not isinstance(n, int) or not 1 <= n <= MAX_VEHICLES:
        raise ValueError(f"vehicles: {n!r} out of range (1..{MAX_VEHICLES})")
    step = ["--lockstep"] if lockstep else []
    with contextlib.ExitStack() as stack:
        # a command's ACK waited for 3 s a try, not 1: N lockstep vehicles stream into this one
        # process as fast as their CPU allows, and on a loaded machine an ACK queued behind
        # their telemetry missed four 1 s tries (the arming of test_fleet's vehicle 2)
        gs = stack.enter_context(GroundStation("udpin:127.0.0.1:0", timeout_s=3.0))
        gport = gs.conn.port.getsockname()[1]
        procs: dict[int, dict[str, Any]] = {}
        for sysid in range(1, n + 1):
            d = Path(workdir) / f"vehicle-{sysid}"
            d.mkdir(parents=True, exist_ok=True)
            _set_param_line(d / "heli-autopilot.parm", "MAV_SYS_ID", sysid)
            sitl = stack.enter_context(Proc(
                [sys.executable, "-m", "sitl.cli", *step, *sitl_args, "--port", "0",
                 "--sysid", str(sysid), "--params", str(d / "heli-sitl.parm"),
                 "--rerun", "off"]))
            port = int(sitl.wait_for_line(_LISTEN_RE, timeout_s).group(2))
            ap = stack.enter_context(Proc(
                [sys.executable, "-m", "autopilot.cli", *step, "--plant", f"127.0.0.1:{port}",
                 "--gcs", f"udpout:127.0.0.1:{gport}", "--params",
                 str(d / "heli-autopilot.parm"), "--rerun", "off", *autopilot_args]))
            procs[sysid] = {"sitl": sitl, "autopilot": ap, "plant_port": port}
        vehicles = {}
        for sysid, p in procs.items():
            p["autopilot"].wait_for_line(re.compile("ready"), timeout_s)
            v = vehicles[sysid] = gs.vehicle(sysid)
            v.wait_message("SYS_STATUS",
                           lambda m: m.onboard_control_sensors_health & AHRS_HEALTHY,
                           timeout_s=timeout_s, component=1)
        gs.target_system = 1
        yield Fleet(gs, vehicles, procs, gport)


def _set_param_line(path: Path, name: str, value) -> None:
    """NAME VALUE in a .parm file (added, or its line replaced); the other lines kept."""
    lines = path.read_text().splitlines() if path.exists() else []
    lines = [ln for ln in lines if ln.split()[:1] != [name]] + [f"{name} {value}"]
    path.write_text("\n".join(lines) + "\n")


def _merge_parts(out: Path) -> None:
    from autopilot.lib.rerun_log import merge_rrd, part_path

    parts = [part_path(out, "sitl"), part_path(out, "autopilot")]
    if merge_rrd(parts, out):
        for p in parts:
            p.unlink(missing_ok=True)
