"""``heli-gcs bench``: the project's speed, each number beside its floor measured in the same run.

Absolute times on a shared machine are noise; ratios measured side by side in one run are not.
Sections (keys of the JSON):

- ``lockstep``: real-time factor (simulated s per wall s) of the three-process lockstep flight of
  the double circle (heli-sitl + heli-autopilot + this ground station, CTRL_RATE_HZ 50,
  SIM_RATE_HZ 1000), from MISSION_START to the landing, beside its floor: a bare pymavlink
  request/response ping-pong between two processes over loopback (HIL_ACTUATOR_CONTROLS ->
  HIL_STATE_QUATERNION, nothing else), one exchange per control period, so floor RTF =
  exchanges per s / 50. The ping-pong runs before and after the flight (mean of both).
  ``per_step_ms``: per 20 ms step of the same span, the wall time and each process's CPU time
  (heli-sitl and heli-autopilot from /proc, this ground station's own), the autopilot's split
  into its flight core (``FlightCore.step``, from its exit log) and the rest;
  ``sim_s_per_cpu_s``: simulated seconds per CPU second of each process (sitl, autopilot, gcs),
  the figure the machine's other load moves least.
- ``cycle``: the autopilot's cycle in process (plant library + flight core on fault case 1:
  takeoff, the Xu fault at 5 s, adaptation), per part: the sensor check (``NavCheck.update``),
  joint-EKF step, fault monitor, the MPC's first-move gate (``AdaptiveMPC.first_move_change``,
  when the estimate has moved past CoreConfig.adapt_tol), MPC model update (when one is made;
  and its parts,
  ``AdaptiveMPC.update_cost_s``: discretisation, warm Riccati solve, target map, condensation,
  OSQP's refactorisation of the new P), MPC solve
  (``AdaptiveMPC.solve``: the disturbance estimate, q, l, u and the OSQP solve), OSQP solve (the
  ``AdaptiveMPC._osqp_solve`` call inside it), telemetry (the vehicle's own stream encoder
  ``Vehicle._telemetry``, at its default rates, sent over loopback UDP), the whole cycle
  (``FlightCore.step`` + telemetry); in ``hp25_every_part`` also the step's other parts
  (STEP_PARTS: the jump bank, the suspicion, the innovation test, the gust sample, the
  collective's effectiveness, the adaptation ``FlightCore._update_model`` holding the gate and
  the update, the probing signal) with ``step_other``, what none of them took
  (``per_cycle_mean_ms``, every part's mean over all cycles: these add up to the step's; each
  part's clock costs its step about 2 us, so the other rows time only the parts they always
  have); median / p99 / max in ms of CPU time
  (``process_time``: on a shared machine the wall time of a 0.3 ms part is mostly the other
  processes'). Beside the bare OSQP solve of the identical QP: every ``CAPTURE_EVERY``-th
  cycle's P, q, A, l, u (``AdaptiveMPC.qp``) are captured and solved, after the flight, by a
  fresh ``osqp.OSQP`` with the MPC's settings, warm-started from the previous cycle's solution.
  ``cycle_over_bare_solve`` = median cycle / median bare solve: how much the project adds
  around the solver. ``model_updates_per_1000`` and ``model_skips_per_1000`` (per 1000 cycles:
  the updates made, and those the gate found not to move the first move), ``update_skip_rate``
  (skips over both) and ``sensitivity_builds`` (the gate's sensitivities taken by differences).
  At MPC_HP 25 (the default), 20 and 40, and at 25 with the other move blocking than
  CoreConfig's default (``hp25_auto_blocks``, blocks="auto", or ``hp25_every_step_free``), and
  at 25 with the first-move gate on at ``GATE_TOL`` (``hp25_move_gate``), and at 25 with
  every part timed (``hp25_every_part``) and with none (``hp25_step_only``: only the step and
  the telemetry, the whole cycle without the parts' clocks).
- ``realtime``: overruns per thousand cycles of heli-autopilot in real-time mode (the plant
  against the wall clock, streaming at SIM_SENS_HZ = twice the control rate) at 50 and
  100 Hz at 1x, and at 50 Hz at the speed factors SPEEDS (SIM_SPEEDUP: 2, 4, 8) and once more
  at BURN_SPEED with a CPU-burning process on the machine's last CPU beside it (``--quick``:
  at idle priority, burner_policy "idle", so that it does not take a CPU from other work), each with
  crashed / completed; from the autopilot's exit summary ("stopped after N cycles, M
  overruns": its whole run, startup and landing included), with their causes (the
  autopilot's "overrun causes" line: autopilot.vehicle.rt_trace), the states the plant sent a
  sensor period late or more (sitl.server) and the cycles whose model update was deferred for
  the period's budget (autopilot.vehicle.loop, MODEL_RESERVE_S). The full run flies the whole
  mission (about 100 wall s at 1x, 13 s at 8x); ``--quick`` a short segment after
  MISSION_START.
- ``scenarios``: in-process speed (simulated s per wall s, and per CPU s of this process: the
  figure a loaded machine does not move) of fault cases 1-4 (``scenario.run_inproc``), beside
  the lockstep section's floor when it ran; ``--quick`` flies the first seconds of each.
- ``campaign``: a reduced margin search of the report (``report.flights.bisect_margins``) on 1
  and on 2 worker processes, its wall time and the speed-up (and whether the margins agree).
- ``growth``: median cycle and bare OSQP solve against the prediction horizon (10, 20, 25, 40,
  60) and against the number of estimated parameters (1..5 of Xu, Zcol, Ncol, Ac, Alon).

Every run appends one line (date, git commit, machine, load, results) to a history file,
by default ``tests/bench/history.jsonl`` of the checkout, so a regression is a number that moved.

Not a section here: the soak (an hour of simulated missions with random faults: memory growth,
overruns, outcomes; 15-25 wall minutes) is ``python3 tests/bench/bench_soak.py``.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import multiprocessing as mp
import os
import platform
import re
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

from gcs_tools import mission_files

CTRL_HZ = 50
CAPTURE_EVERY = 10
# a model update's parts (AdaptiveMPC.update_cost_s): the discretisation, the warm Riccati solve,
# the target map, the condensation, OSQP's refactorisation of the new P
GATE_TOL = 1e-3  # the cycle section's row with the first-move gate on (CoreConfig.adapt_move_tol)
#: the step's parts that do not overlap (their sum and step_other, the rest, are the step):
#: "adapt" (FlightCore._update_model) holds the first-move gate and the model update
STEP_PARTS = ("nav_check", "ekf", "jump", "monitor", "suspect", "innovation", "gust",
              "effectiveness", "adapt", "mpc_solve", "probe")
UPDATE_PARTS = ("update_discretise", "update_riccati", "update_target", "update_condense",
                "update_osqp")
# the cycle section's clock: CPU time of this process (the other processes on a shared machine
# are not in it)
_cpu = time.process_time
REPO = Path(__file__).resolve().parents[1]
DEFAULT_HISTORY = REPO / "tests" / "bench" / "history.jsonl"
MISSION_TIMEOUT_S = 400.0  # simulated s; the double circle at 2 m/s takes about 100
RT_TIMEOUT_S = 250.0  # real time: given up after this (wall = simulated s at 1x)
_SUMMARY_RE = re.compile(r"stopped after (\d+) cycles, (\d+) overruns")
_LATE_RE = re.compile(r"heli-sitl: (\d+) states sent a sensor period late or more; the "
                      r"simulation paused ([\d.]+) ms")
_CAUSES_RE = re.compile(r"overrun causes: (.*); model updates deferred (\d+)")
_CORE_RE = re.compile(r"flight core ([\d.]+) s CPU in (\d+) cycles")


def plan(quick: bool) -> dict[str, Any]:
    """How much each section measures (the full run: about 15 minutes on two cores)."""
    if quick:
        # the burner at idle priority: in the test suite it would take the other worker's
        # core (tests run two at once on two cores); the full run's burner competes
        return {"exchanges": 400, "lockstep_segment_s": 6.0, "realtime_segment_s": 3.0,
                "burner_idle": True, "cycle_sim_s": 5.5, "scenario_sim_s": 6.0, "campaign_steps": 1,
                "campaign_window_s": 3.0, "campaign_cases": (1,)}
    return {"exchanges": 3000, "lockstep_segment_s": None, "realtime_segment_s": None,
            "burner_idle": False, "cycle_sim_s": 30.0, "scenario_sim_s": None, "campaign_steps": 2,
            "campaign_window_s": 30.0, "campaign_cases": (1, 3)}


# -- statistics -----------------------------------------------------------------------------

def stats_ms(seconds) -> dict[str, float]:
    """median / p99 / max (ms) and the count of a list of durations in seconds."""
    v = np.asarray(seconds, dtype=float) * 1e3
    if v.size == 0:
        return {"n": 0}
    return {"n": int(v.size), "median_ms": float(np.median(v)),
            "p99_ms": float(np.percentile(v, 99)), "max_ms": float(v.max())}


# -- 1. lockstep flight against the ping-pong floor ----------------------------------------

def _echo(port_q) -> None:
    """The ping-pong's far end: answer each HIL_ACTUATOR_CONTROLS with a HIL_STATE_QUATERNION."""
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="ardupilotmega")
    port_q.put(conn.port.getsockname()[1])
    while True:
        m = conn.recv_match(type=["HIL_ACTUATOR_CONTROLS"], blocking=True, timeout=5)
        if m is None:
            return
        conn.mav.hil_state_quaternion_send(m.time_usec, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, 0, 0,
                                           0, 0, 0, 0, 0, 0)


def pingpong_rate(n: int) -> float:
    """Exchanges per wall second of a bare pymavlink request/response between two processes
    over loopback: the same two messages as a lockstep step, and nothing else."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    child = ctx.Process(target=_echo, args=(q,), daemon=True)
    child.start()
    conn = None
    try:
        port = q.get(timeout=60)
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", dialect="ardupilotmega")
        t0 = time.perf_counter()
        for k in range(n):
            conn.mav.hil_actuator_controls_send((k + 1) * 20_000, [0.0] * 16, 128, 1)
            while conn.recv_match(type="HIL_STATE_QUATERNION", blocking=True,
                                  timeout=5) is None:
                pass
        return n / (time.perf_counter() - t0)
    finally:
        if conn is not None:
            conn.close()
        child.terminate()
        child.join()


def proc_cpu_s(pid: int) -> float | None:
    """CPU seconds (user + system) a process has used so far; None where /proc is not."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def proc_preemptions(pid: int) -> int | None:
    """How often the kernel has taken the CPU from a process against its will so far
    (nonvoluntary_ctxt_switches of its main thread); None where /proc is not."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("nonvoluntary_ctxt_switches:"):
                return int(line.split()[1])
    except (OSError, ValueError):
        return None
    return None


_NICE_RE = re.compile(r"process priority: (.*)$")


def fly_double_circle(workdir: Path, lockstep: bool = True, rate_hz: int = CTRL_HZ,
                      segment_s: float | None = None, speed_mps: float = 2.0,
                      sitl_params: dict[str, float] | None = None,
                      timeout_s: float = MISSION_TIMEOUT_S,
                      sitl_args: tuple[str, ...] = ()) -> dict[str, Any]:
    """Fly the double circle with heli-sitl + heli-autopilot (gcs_tools.procs.launch).

    segment_s None: the whole mission, MISSION_START to the landing (given up after timeout_s
    simulated seconds: ``completed`` False); else that many simulated seconds after
    MISSION_START. Returns simulated and wall seconds of that span and the autopilot's cycles
    and overruns from its exit summary (its whole run).
    """
    from gcs_tools.gcs import LinkTimeout, MissionError
    from gcs_tools.procs import launch

    workdir.mkdir(parents=True, exist_ok=True)
    if rate_hz != CTRL_HZ:
        (workdir / "heli-autopilot.parm").write_text(f"CTRL_RATE_HZ {rate_hz}\n")
    if sitl_params:
        (workdir / "heli-sitl.parm").write_text(
            "".join(f"{k} {v}\n" for k, v in sitl_params.items()))
    items = mission_files.double_circle(*mission_files.DEFAULT_HOME, speed_mps=speed_mps)
    error = None
    with launch(workdir, lockstep=lockstep, sitl_args=sitl_args) as gs:
        ap = gs.processes["autopilot"]
        sitl = gs.processes["sitl"]
        pids = {"sitl": gs.processes["sitl"].popen.pid, "autopilot": ap.popen.pid}
        gs.mission.upload(items)
        gs.action.arm()
        sim0, wall0 = gs.telemetry.vehicle_time_s() or 0.0, time.perf_counter()
        cpu0 = {k: proc_cpu_s(pid) for k, pid in pids.items()}
        cpu0["gcs"] = time.process_time()
        pre0 = {k: proc_preemptions(pid) for k, pid in pids.items()}
        gs.mission.start()
        try:
            if segment_s is None:
                gs.mission.wait_complete(timeout_s=timeout_s, last_seq=len(items) - 1)
            else:
                end_ms = (sim0 + segment_s) * 1e3
                gs.wait_message("ATTITUDE", lambda m: m.time_boot_ms >= end_ms,
                                timeout_s=30 + 5 * segment_s, component=1)
        except (LinkTimeout, MissionError) as e:
            error = str(e)
        sim1, wall1 = gs.telemetry.vehicle_time_s() or 0.0, time.perf_counter()
        cpu1 = {k: proc_cpu_s(pid) for k, pid in pids.items()}
        cpu1["gcs"] = time.process_time()
        pre1 = {k: proc_preemptions(pid) for k, pid in pids.items()}
        crashed = any("CRASH" in t for _, _, _, t in gs.statustexts)
    out: dict[str, Any] = {"sim_s": sim1 - sim0, "wall_s": wall1 - wall0,
                           "whole_mission": segment_s is None, "crashed": crashed,
                           "completed": error is None and not crashed, "error": error}
    if all(v is not None for v in (*cpu0.values(), *cpu1.values())):
        out["cpu_s"] = {k: cpu1[k] - cpu0[k] for k in cpu0}
    pre = {k: b - a for k, a in pre0.items() if a is not None and (b := pre1[k]) is not None}
    if len(pre) == len(pre0):
        out["preemptions"] = pre
    nice = [m for m in map(_NICE_RE.search, ap.lines) if m]
    if nice:  # real time: what the autopilot's priority hint got (lib.proc_hints)
        out["priority"] = nice[-1].group(1)
    summary = [m for m in map(_SUMMARY_RE.search, ap.lines) if m]
    if summary:
        out["cycles"], out["overruns"] = int(summary[-1].group(1)), int(summary[-1].group(2))
    causes = [m for m in map(_CAUSES_RE.search, ap.lines) if m]
    if causes:  # real time: what the overruns were (autopilot.vehicle.rt_trace)
        out["overrun_causes"] = causes[-1].group(1)
        out["models_deferred"] = int(causes[-1].group(2))
        out["overrun_lines"] = [ln for ln in ap.lines if "overrun at" in ln][:10]
    late = [m for m in map(_LATE_RE.search, sitl.lines) if m]
    if late:  # real time: the plant's own lateness (sitl.server), the "plant late" overruns
        out["plant_late_states"] = int(late[-1].group(1))
        out["plant_paused_ms"] = float(late[-1].group(2))
        out["plant_late_lines"] = [ln for ln in sitl.lines if "ms late" in ln][:10]
    core = [m for m in map(_CORE_RE.search, ap.lines) if m]
    if core and int(core[-1].group(2)):
        out["core_cpu_ms_per_cycle"] = 1e3 * float(core[-1].group(1)) / int(core[-1].group(2))
    return out


def bench_lockstep(p: dict, work: Path, log: Callable[[str], None]) -> dict[str, Any]:
    log("lockstep: ping-pong floor")
    before = pingpong_rate(p["exchanges"])
    log("lockstep: three-process flight of the double circle")
    fl = fly_double_circle(work / "lockstep", lockstep=True, segment_s=p["lockstep_segment_s"])
    after = pingpong_rate(p["exchanges"])
    floor = 0.5 * (before + after)
    rtf = fl["sim_s"] / fl["wall_s"]
    steps = max(1.0, fl["sim_s"] * CTRL_HZ)
    split: dict[str, float] = {"wall": 1e3 * fl["wall_s"] / steps}
    per_cpu_s: dict[str, float] = {}  # simulated s per CPU s of each process (load-proof)
    for k, v in fl.get("cpu_s", {}).items():
        split[f"cpu_{k}"] = 1e3 * v / steps
        if v > 0:
            per_cpu_s[k] = fl["sim_s"] / v
    for k, v in fl.get("preemptions", {}).items():
        split[f"preempted_{k}"] = v / steps  # times a step the process lost the CPU
    if "core_cpu_ms_per_cycle" in fl and "cpu_autopilot" in split:
        split["cpu_autopilot_core"] = fl["core_cpu_ms_per_cycle"]
        split["cpu_autopilot_rest"] = split["cpu_autopilot"] - fl["core_cpu_ms_per_cycle"]
    return {"per_step_ms": split, "sim_s_per_cpu_s": per_cpu_s,
            "flight_sim_s": fl["sim_s"], "flight_wall_s": fl["wall_s"],
            "whole_mission": fl["whole_mission"], "crashed": fl["crashed"],
            "completed": fl["completed"], "error": fl["error"],
            "flight_rtf": rtf, "flight_exchanges_per_s": rtf * CTRL_HZ,
            "floor_exchanges_per_s": floor, "floor_exchanges_per_s_before": before,
            "floor_exchanges_per_s_after": after, "floor_rtf": floor / CTRL_HZ,
            "floor_over_flight": floor / CTRL_HZ / rtf,
            "flight_over_floor": rtf * CTRL_HZ / floor}  # issue 14's goal: at least 0.15


# -- 2. the autopilot cycle, part by part -------------------------------------------------

class _Telemetry:
    """The vehicle's telemetry path in process: a Vehicle (its sockets on loopback, no plant)
    whose ``_telemetry()`` encodes and sends every stream due at its default rate."""

    def __init__(self, work: Path) -> None:
        from autopilot import ap_params
        from autopilot.lib.params import ParamStore
        from autopilot.vehicle import Vehicle

        self.sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sink.bind(("127.0.0.1", 0))
        self.sink.setblocking(False)
        port = self.sink.getsockname()[1]
        store = ParamStore(ap_params.TABLE, work / "telemetry.parm")
        self.vehicle = Vehicle(store, plant=("127.0.0.1", port),
                               gcs_urls=(f"udpout:127.0.0.1:{port}",),
                               mission_path=work / "telemetry.waypoints", log=lambda s: None)
        self.datagrams = 0

    def time(self, meas, est) -> float:
        v = self.vehicle
        v.meas, v.t_us, v._last_est = meas, int(round(meas.t_s * 1e6)), est
        t0 = _cpu()
        v._telemetry()
        dt = _cpu() - t0
        with contextlib.suppress(BlockingIOError):
            while True:
                self.sink.recv(4096)
                self.datagrams += 1
        return dt

    def close(self) -> None:
        for g in self.vehicle.gcs:
            g.link.close()
        self.vehicle.plant.close()
        self.sink.close()


def _capture(mpc, prev) -> dict[str, Any]:
    """The QP the MPC has just handed OSQP (``AdaptiveMPC.qp``), its settings and warm start."""
    return {**mpc.qp(), "settings": dict(mpc._settings), "warm": prev}


def bare_solves(captures: list[dict]) -> tuple[list[float], list[int]]:
    """Solve each captured QP with a fresh OSQP (same settings, warm-started from the previous
    cycle's primal and dual solution as the MPC's solver is); CPU time of solve() alone."""
    import osqp

    times, iters = [], []
    for c in captures:
        s = osqp.OSQP()
        s.setup(c["P"], c["q"], c["A"], c["l"], c["u"], **c["settings"])
        if c["warm"] is not None:
            s.warm_start(x=c["warm"][0], y=c["warm"][1])
        t0 = _cpu()
        r = s.solve(raise_error=False)
        times.append(_cpu() - t0)
        iters.append(int(r.info.iter))
    return times, iters


def cycle_profile(work: Path, sim_s: float, hp: int = 25,
                  theta_names: tuple[str, ...] | None = None,
                  scenario_name: str = "fault-case-1",
                  blocks: Any = "default", core: dict[str, Any] | None = None,
                  every_part: bool = False, step_only: bool = False) -> dict[str, Any]:
    """Fly the scenario's first sim_s seconds in process and time the cycle's parts
    (``blocks``: the MPC's move blocking, CoreConfig.blocks; "default": CoreConfig's own;
    ``core``: other CoreConfig fields; ``every_part``: every part of the step timed, STEP_PARTS
    and step_other, the rest, so they add up to the step; each part's clock costs about 2 us
    of CPU a call, which the step then carries: off, the parts the history has always had;
    ``step_only``: no part timed, only the step and the telemetry, so no part's clock is in
    the whole cycle)."""
    from autopilot.lib.model import ESTIMABLE
    from gcs_tools import scenario

    names = tuple(theta_names or ESTIMABLE)
    scn = scenario.load(scenario_name)
    scn.duration_s = float(sim_s)
    scn.core = {**scn.core, "hp": int(hp), "theta_names": names}
    if blocks != "default":
        scn.core["blocks"] = blocks
    scn.core.update(core or {})
    parts = ("cycle", "step", "nav_check", "ekf", "monitor", "model_gate", "model_update",
             *UPDATE_PARTS,
             "mpc_solve", "osqp_solve", "telemetry", *STEP_PARTS, "step_other")
    rec: dict[str, list[float]] = {k: [] for k in parts}
    live_iters: list[int] = []
    captures: list[dict] = []
    telem = _Telemetry(work)

    seen: dict[str, Any] = {}

    def on_core(core) -> None:
        seen["blocks"] = core.mpc.blocks
        seen["core"] = core
        cur: dict[str, float] = {}
        mpc = core.mpc
        state: dict[str, Any] = {"prev": None, "solves": 0}
        ekf_step, update_model, step = core.ekf.step, mpc.update_model, core.step
        osqp_solve = mpc._osqp_solve

        def timed(name, f):
            def g(*a, **k):
                t0 = _cpu()
                try:
                    return f(*a, **k)
                finally:
                    cur[name] = cur.get(name, 0.0) + _cpu() - t0
            return g

        def p_solve():
            t0 = _cpu()
            info, sol = osqp_solve()
            cur["osqp_solve"] = cur.get("osqp_solve", 0.0) + _cpu() - t0
            live_iters.append(int(info.iter))
            state["solves"] += 1
            if state["solves"] % CAPTURE_EVERY == 0:
                captures.append(_capture(mpc, state["prev"]))
            state["prev"] = (np.array(sol.x), np.array(sol.y))
            return info, sol

        def model_update(params):
            t0 = _cpu()
            changed = update_model(params)
            if changed:
                cur["model_update"] = _cpu() - t0
                for k, v in mpc.update_cost_s.items():
                    cur[f"update_{k}"] = v
            return changed

        def flush() -> None:  # the cycle's record, once its deferred model update is in
            if state.get("out") is None:
                return
            meas, out = state.pop("meas"), state.pop("out")
            state["out"] = None
            if every_part:  # what no named part took (the step's own code, the clocks' cost)
                cur["step_other"] = max(0.0, cur["step"] - sum(cur.get(p, 0.0)
                                                               for p in STEP_PARTS))
            cur["telemetry"] = telem.time(meas, out.estimate)
            cur["cycle"] = cur["step"] + cur["telemetry"]
            for name, v in cur.items():
                rec[name].append(v)

        def cycle(meas, *a, **k):
            flush()
            cur.clear()
            t0 = _cpu()
            out = step(meas, *a, **k)
            cur["step"] = _cpu() - t0
            state["meas"], state["out"] = meas, out
            return out

        def deferred_update(est):  # after the command (run_inproc): still the cycle's step
            t0 = _cpu()
            try:
                return core_update(est)
            finally:
                cur["step"] = cur.get("step", 0.0) + _cpu() - t0
                flush()

        core_update = core.update_model
        seen["flush"] = flush
        core.step = cycle
        core.update_model = deferred_update
        if step_only:
            return
        core.ekf.step = timed("ekf", ekf_step)
        for name, attr in (("jump", "_jump_step"), ("innovation", "_innovation_step"),
                           ("suspect", "_suspect"),
                           ("effectiveness", "_effectiveness"), ("adapt", "_update_model"),
                           ("probe", "_probe")) if every_part else ():
            setattr(core, attr, timed(name, getattr(core, attr)))
        if every_part:
            core.wind.gust_sample = timed("gust", core.wind.gust_sample)
        core.monitor.update = timed("monitor", core.monitor.update)
        if core.nav is not None:
            core.nav.update = timed("nav_check", core.nav.update)
        mpc.solve = timed("mpc_solve", mpc.solve)
        mpc.first_move_change = timed("model_gate", mpc.first_move_change)
        mpc.update_model = model_update
        mpc._osqp_solve = p_solve

    try:
        wall0 = time.perf_counter()
        m = scenario.run_inproc(scn, on_core=on_core)
        seen["flush"]()  # the last cycle
        wall = time.perf_counter() - wall0
    finally:
        telem.close()
    bare, bare_iters = bare_solves(captures)
    out: dict[str, Any] = {k: stats_ms(v) for k, v in rec.items()}
    # means over every cycle (a part not run in a cycle took 0 there): these add up, the step's
    # to the sum of STEP_PARTS' and step_other's
    n_cyc = max(1, len(rec["step"]))
    out["per_cycle_mean_ms"] = {k: 1e3 * math.fsum(v) / n_cyc for k, v in rec.items() if v}
    out["every_part"], out["step_only"] = every_part, step_only
    out["bare_osqp_solve"] = stats_ms(bare)
    out["osqp_iterations_live"] = float(np.median(live_iters)) if live_iters else 0.0
    out["osqp_iterations_bare"] = float(np.median(bare_iters)) if bare_iters else 0.0
    out["captured_qps"] = len(captures)
    out["hp"], out["theta"], out["sim_s"], out["wall_s"] = hp, list(names), m["sim_s"], wall
    out["blocks"] = list(seen.get("blocks", ()))
    out["crashed"] = m["crashed"]
    out["telemetry_datagrams"] = telem.datagrams
    core = seen.get("core")
    if core is not None:  # the model updates made, and those the first-move gate skipped
        upd, skip = core.stats.model_updates, core.stats.model_skips
        cycles = max(1, out["cycle"]["n"])
        out["model_updates_per_1000"] = 1000.0 * upd / cycles
        out["model_skips_per_1000"] = 1000.0 * skip / cycles
        out["update_skip_rate"] = skip / max(1, upd + skip)
        out["sensitivity_builds"] = core.mpc.sensitivity_builds
    if bare:
        out["cycle_over_bare_solve"] = out["cycle"]["median_ms"] / out["bare_osqp_solve"][
            "median_ms"]
        out["live_solve_over_bare_solve"] = out["osqp_solve"]["median_ms"] / out[
            "bare_osqp_solve"]["median_ms"]
    return out


def bench_cycle_and_growth(p: dict, work: Path, log) -> tuple[dict, dict]:
    from autopilot.core import CoreConfig
    from autopilot.lib.model import ESTIMABLE

    runs: dict[tuple[int, int], dict] = {}
    for hp in (25, 20, 40, 10, 60):
        log(f"cycle: MPC_HP {hp}")
        runs[(hp, len(ESTIMABLE))] = cycle_profile(work, p["cycle_sim_s"], hp=hp)
    for n in range(1, len(ESTIMABLE)):
        log(f"cycle: {n} estimated parameter(s)")
        runs[(25, n)] = cycle_profile(work, p["cycle_sim_s"], hp=25,
                                      theta_names=ESTIMABLE[:n])
    cycle = {f"hp{hp}": runs[(hp, len(ESTIMABLE))] for hp in (25, 20, 40)}
    # beside the default, the other way of blocking the moves
    if CoreConfig().blocks is None:
        log("cycle: MPC_HP 25, move blocking (blocks=\"auto\")")
        cycle["hp25_auto_blocks"] = cycle_profile(work, p["cycle_sim_s"], hp=25, blocks="auto")
    else:
        log("cycle: MPC_HP 25, every step free (blocks=None)")
        cycle["hp25_every_step_free"] = cycle_profile(work, p["cycle_sim_s"], hp=25, blocks=None)
    # and the first-move gate (off by default) at OSQP's tolerance: what it skips, what it costs
    log("cycle: MPC_HP 25, the first-move gate at 1e-3 (adapt_move_tol)")
    cycle["hp25_move_gate"] = cycle_profile(work, p["cycle_sim_s"], hp=25,
                                            core={"adapt_move_tol": GATE_TOL})
    # the default once more with every part of the step named (their clocks cost the step a
    # little, so the rows above, comparable with the history, do not carry them)
    log("cycle: MPC_HP 25, every part of the step timed")
    cycle["hp25_every_part"] = cycle_profile(work, p["cycle_sim_s"], hp=25, every_part=True)
    # and with no part timed: the whole cycle without any part's clock in it
    log("cycle: MPC_HP 25, the step alone timed")
    cycle["hp25_step_only"] = cycle_profile(work, p["cycle_sim_s"], hp=25, step_only=True)

    def row(r: dict) -> dict[str, float]:
        return {"cycle_median_ms": r["cycle"]["median_ms"], "cycle_p99_ms": r["cycle"]["p99_ms"],
                "bare_osqp_median_ms": r["bare_osqp_solve"]["median_ms"],
                "ekf_median_ms": r["ekf"]["median_ms"],
                "model_updates_per_1000": 1000.0 * r["model_update"]["n"] / max(1, r["cycle"]["n"])}

    growth = {
        "by_horizon": {str(hp): row(runs[(hp, len(ESTIMABLE))]) for hp in (10, 20, 25, 40, 60)},
        "by_parameters": {str(n): {**row(runs[(25, n)]), "theta": list(ESTIMABLE[:n])}
                          for n in range(1, len(ESTIMABLE) + 1)},
    }
    return cycle, growth


# -- 3. real-time deadlines ----------------------------------------------------------------

SPEEDS = (2, 4, 8)  # real-time speed factors (SIM_SPEEDUP) flown at 50 Hz
BURN_SPEED = 8  # ... and this one again with a CPU-burning process beside it


def _burn() -> None:
    """Other work beside the flight: spin on the machine's last CPU until terminated."""
    with contextlib.suppress(AttributeError, OSError):
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[-1]})
    x = 0
    while True:
        x += 1


@contextlib.contextmanager
def cpu_burner(idle: bool = False):
    """A process burning one CPU (the last one) for the duration of the block (idle: at
    idle priority, see _burn)."""
    ctx = mp.get_context("spawn")
    proc = ctx.Process(target=_burn, daemon=True)
    proc.start()
    if idle:  # SCHED_IDLE (Linux): it runs only when nothing else wants that CPU
        with contextlib.suppress(AttributeError, OSError):
            os.sched_setscheduler(proc.pid, os.SCHED_IDLE, os.sched_param(0))
    try:
        yield proc
    finally:
        proc.terminate()
        proc.join(10)


def _rt_row(fl: dict[str, Any], **extra) -> dict[str, Any]:
    cycles, overruns = fl.get("cycles", 0), fl.get("overruns", 0)
    return {"cycles": cycles, "overruns": overruns,
            "overruns_per_1000": 1000.0 * overruns / max(cycles, 1),
            "mission_sim_s": fl["sim_s"], "mission_wall_s": fl["wall_s"],
            "crashed": fl["crashed"], "completed": fl["completed"], "error": fl["error"],
            "summary_read": "cycles" in fl,
            "preempted_per_1000": {k: 1000.0 * v / max(cycles, 1)
                                   for k, v in fl.get("preemptions", {}).items()},
            "priority": fl.get("priority"), "overrun_causes": fl.get("overrun_causes"),
            "models_deferred": fl.get("models_deferred"),
            "plant_late_states": fl.get("plant_late_states"),
            "plant_paused_ms": fl.get("plant_paused_ms"),
            "overrun_lines": fl.get("overrun_lines", []),
            "plant_late_lines": fl.get("plant_late_lines", []), **extra}


def _rt_why(x: dict[str, Any]) -> str:
    """A real-time row's overrun causes (autopilot.vehicle.rt_trace), the states the plant
    sent late (sitl.server) and the cycles whose model update waited, where known."""
    out = ""
    if x.get("overruns") and x.get("overrun_causes"):
        out += f"; causes: {x['overrun_causes']}"
    if x.get("plant_late_states"):
        out += (f"; plant late {x['plant_late_states']} states (paused "
                f"{x.get('plant_paused_ms') or 0:.0f} ms)")
    if x.get("models_deferred"):
        out += f"; model update deferred in {x['models_deferred']} cycles"
    return out


def bench_realtime(p: dict, work: Path, log) -> dict[str, Any]:
    out: dict[str, Any] = {"whole_mission": p["realtime_segment_s"] is None,
                           "counted_over": "the autopilot's whole run (startup, upload, "
                                           "mission, landing), from its exit summary"}
    for hz in (50, 100):
        log(f"real time: {hz} Hz" + ("" if p["realtime_segment_s"] is None else
                                      f", {p['realtime_segment_s']:g} s segment"))
        fl = fly_double_circle(work / f"rt{hz}", lockstep=False, rate_hz=hz,
                               segment_s=p["realtime_segment_s"],
                               sitl_params={"SIM_SENS_HZ": 2 * hz}, timeout_s=RT_TIMEOUT_S)
        out[f"hz{hz}"] = _rt_row(fl, sim_sens_hz=2 * hz)
    runs = [(x, False) for x in SPEEDS] + [(BURN_SPEED, True)]
    for speed, burn in runs:
        key = f"x{speed}" + ("_burn" if burn else "")
        log(f"real time: x{speed}, 50 Hz" + (", a CPU burner beside it" if burn else "")
            + ("" if p["realtime_segment_s"] is None else
               f", {p['realtime_segment_s']:g} s segment"))
        with cpu_burner(p["burner_idle"]) if burn else contextlib.nullcontext():
            fl = fly_double_circle(work / f"rt-{key}", lockstep=False, rate_hz=CTRL_HZ,
                                   segment_s=p["realtime_segment_s"],
                                   sitl_params={"SIM_SENS_HZ": 2 * CTRL_HZ,
                                                "SIM_SPEEDUP": speed},
                                   timeout_s=RT_TIMEOUT_S)
        out[key] = _rt_row(fl, speed=speed, cpu_burner=burn, sim_sens_hz=2 * CTRL_HZ,
                           **({"burner_policy": "idle" if p["burner_idle"] else "normal"}
                              if burn else {}))
    return out


# -- 4. in-process scenarios ---------------------------------------------------------------

def bench_scenarios(p: dict, log) -> dict[str, Any]:
    from gcs_tools import scenario

    out: dict[str, Any] = {"whole_scenario": p["scenario_sim_s"] is None}
    for k in range(1, 5):
        name = f"fault-case-{k}"
        log(f"scenario: {name}")
        scn = scenario.load(name)
        if p["scenario_sim_s"] is not None:
            scn.duration_s = p["scenario_sim_s"]
        t0, c0 = time.perf_counter(), _cpu()
        m = scenario.run_inproc(scn)
        wall, cpu = time.perf_counter() - t0, _cpu() - c0
        out[name] = {"sim_s": m["sim_s"], "wall_s": wall, "rtf": m["sim_s"] / wall,
                     "cpu_s": cpu, "rtf_cpu": m["sim_s"] / cpu,
                     "completed": m["completed"], "crashed": m["crashed"]}
    return out


# -- 5. a campaign on 1 and 2 workers ------------------------------------------------------

def _bisections(p: dict) -> list:
    from gcs_tools.report.flights import CASES, Bisection

    return [Bisection(k, c, 0.5, CASES[k]["ok"], CASES[k]["bad"], p["campaign_steps"],
                      p["campaign_window_s"])
            for k in p["campaign_cases"] for c in ("fta-mpc", "mpc")]


def bench_campaign(p: dict, log) -> dict[str, Any]:
    from gcs_tools.report.flights import bisect_margins

    out: dict[str, Any] = {}
    margins = {}
    for workers in (1, 2):
        log(f"campaign: margin search on {workers} worker(s)")
        t0 = time.perf_counter()
        bis = bisect_margins(_bisections(p), workers)
        wall = time.perf_counter() - t0
        margins[workers] = [round(b.margin, 6) for b in bis]
        out[f"workers{workers}"] = {"wall_s": wall, "jobs": sum(len(b.probes) for b in bis)}
    out["speedup"] = out["workers1"]["wall_s"] / out["workers2"]["wall_s"]
    out["same_margins"] = margins[1] == margins[2]
    out["margins"] = [{"case": b.case, "controller": b.controller, "margin": b.margin}
                      for b in bis]
    out["bisections"] = len(bis)
    out["window_s"], out["halvings"] = p["campaign_window_s"], p["campaign_steps"]
    return out


# -- history and machine -----------------------------------------------------------------

def machine() -> dict[str, Any]:
    cpu = platform.processor()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    import osqp
    import scipy

    return {"host": platform.node(), "cpu": cpu, "cpus": os.cpu_count(),
            "python": platform.python_version(), "platform": platform.platform(),
            "numpy": np.__version__, "scipy": scipy.__version__, "osqp": osqp.__version__,
            "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS")}


def git_commit() -> dict[str, Any]:
    def git(*args: str) -> str | None:
        try:
            r = subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True,
                               timeout=10)
        except (OSError, subprocess.SubprocessError):
            return None
        return r.stdout.strip() if r.returncode == 0 else None

    dirty = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": git("rev-parse", "HEAD"), "dirty": bool(dirty) if dirty is not None
            else None}


def append_history(path: Path, entry: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as f:
        f.write(json.dumps(entry, sort_keys=True, default=_json) + "\n")


def read_history(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _json(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON: {type(o)}")


# -- the run -----------------------------------------------------------------------------

SECTIONS = ("lockstep", "cycle", "realtime", "scenarios", "campaign", "growth")


def run(quick: bool = False, log: Callable[[str], None] | None = None,
        sections: tuple[str, ...] = SECTIONS, note: str = "") -> dict[str, Any]:
    """Measure every section; return the history entry (results under "results")."""
    log = log or (lambda s: None)
    p = plan(quick)
    load0 = os.getloadavg()
    date = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")  # the start
    wall0 = time.perf_counter()
    res: dict[str, Any] = {}

    def measure(names: tuple[str, ...], f: Callable[[], Any]) -> None:
        """One section (or two measured together); a failure is recorded, the run goes on."""
        if not set(names) & set(sections):
            return
        try:
            out = f()
        except Exception as e:  # a benchmark reports what failed and measures the rest
            log(f"{'/'.join(names)} FAILED: {type(e).__name__}: {e}")
            out = ({"failed": f"{type(e).__name__}: {e}"},) * len(names)
        for name, r in zip(names, out if len(names) > 1 else (out,), strict=True):
            res[name] = r

    with tempfile.TemporaryDirectory(prefix="heli-bench-") as tmp:
        work = Path(tmp)
        measure(("lockstep",), lambda: bench_lockstep(p, work, log))
        measure(("cycle", "growth"), lambda: bench_cycle_and_growth(p, work, log))
        measure(("realtime",), lambda: bench_realtime(p, work, log))
        measure(("scenarios",), lambda: bench_scenarios(p, log))
        measure(("campaign",), lambda: bench_campaign(p, log))
    load1 = os.getloadavg()
    entry = {"date": date,
             **git_commit(), "mode": "quick" if quick else "full",
             "machine": machine(), "load_start": list(load0), "load_end": list(load1),
             "wall_s": time.perf_counter() - wall0, "note": note, "results": res}
    return entry


def table(entry: dict[str, Any]) -> str:
    """The short table printed after a run."""
    r = entry["results"]
    lines = [f"heli-gcs bench ({entry['mode']}), commit {str(entry.get('commit'))[:10]}"
             f"{'+dirty' if entry.get('dirty') else ''}, {entry['machine']['cpus']} CPUs, load "
             f"{entry['load_start'][0]:.1f} -> {entry['load_end'][0]:.1f}, "
             f"{entry['wall_s']:.0f} s"]

    def f(x, nd=2):
        return "n/a" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"

    failed = {k: v["failed"] for k, v in r.items() if "failed" in v}
    r = {k: v for k, v in r.items() if k not in failed}
    for k, e in failed.items():
        lines.append(f"{k}: FAILED ({e})")
    if "lockstep" in r:
        s = r["lockstep"]
        span = "whole mission" if s["whole_mission"] else f"{s['flight_sim_s']:.0f} s segment"
        lines += ["", "lockstep flight (sim s per wall s)          measured    floor   ratio",
                  f"  double circle, 3 processes ({span:>13s}) {s['flight_rtf']:8.1f} "
                  f"{s['floor_rtf']:8.1f} {s['flight_rtf'] / s['floor_rtf']:7.3f}"
                  f"   (floor: pymavlink ping-pong, {s['floor_exchanges_per_s']:.0f}/s / 50)"]
        ps = s.get("per_step_ms", {})
        if "cpu_sitl" in ps:
            core = (f" (flight core {ps['cpu_autopilot_core']:.3f}, the rest "
                    f"{ps['cpu_autopilot_rest']:.3f})" if "cpu_autopilot_core" in ps else "")
            lines.append(f"  per 20 ms step, ms: wall {ps['wall']:.3f}; CPU heli-sitl "
                         f"{ps['cpu_sitl']:.3f}, heli-autopilot {ps['cpu_autopilot']:.3f}{core}, "
                         f"ground station {ps['cpu_gcs']:.3f}")
        pc = s.get("sim_s_per_cpu_s", {})
        if {"sitl", "autopilot", "gcs"} <= set(pc):
            lines.append(f"  sim s per CPU s: heli-sitl {pc['sitl']:.1f}, heli-autopilot "
                         f"{pc['autopilot']:.1f}, ground station {pc['gcs']:.1f}")
        if "preempted_sitl" in ps:
            lines.append(f"  preempted per step (the CPU taken by other work): heli-sitl "
                         f"{ps['preempted_sitl']:.2f}, heli-autopilot "
                         f"{ps['preempted_autopilot']:.2f}")
    if "cycle" in r:
        lines += ["", "autopilot cycle, CPU ms: median / p99 / max (n)"]
        for key, c in r["cycle"].items():
            nb = len(c.get("blocks") or ())
            free = "" if not nb else (", every step free" if nb == c["hp"] else
                                      f", {nb} move blocks")
            if key == "hp25_move_gate":
                free += f", the first-move gate at {GATE_TOL:g}"
            if c.get("every_part"):
                free += ", every part of the step timed"
            if c.get("step_only"):
                free += ", the step alone timed (no part's clock in it)"
            lines.append(f"  MPC_HP {c['hp']}{free}  (cycle / bare OSQP solve of the same QP = "
                         f"{f(c.get('cycle_over_bare_solve'), 1)} x; in-loop solve / bare = "
                         f"{f(c.get('live_solve_over_bare_solve'), 2)} x)")
            for part, label in (("nav_check", "sensor check"), ("ekf", "EKF step"),
                                ("jump", "jump bank"), ("monitor", "fault monitor"),
                                ("suspect", "suspicion"), ("innovation", "innovation test"),
                                ("gust", "gust sample"), ("effectiveness", "col effectiveness"),
                                ("adapt", "adaptation (all of it)"),
                                ("model_gate", "  first-move gate"),
                                ("model_update", "  MPC model update"),
                                ("update_discretise", "  discretise (expm)"),
                                ("update_riccati", "  Riccati (warm)"),
                                ("update_target", "  target map"),
                                ("update_condense", "  condensation"),
                                ("update_osqp", "  OSQP refactorisation"),
                                ("mpc_solve", "MPC solve (all of it)"),
                                ("osqp_solve", "OSQP solve (in loop)"),
                                ("bare_osqp_solve", "bare OSQP solve"),
                                ("probe", "probing signal"), ("step_other", "the step's rest"),
                                ("step", "flight core step"),
                                ("telemetry", "telemetry"), ("cycle", "whole cycle")):
                st = c.get(part, {})
                if st.get("n"):
                    lines.append(f"    {label:22s} {st['median_ms']:7.3f} {st['p99_ms']:7.3f} "
                                 f"{st['max_ms']:7.2f}  ({st['n']})")
            pm = c.get("per_cycle_mean_ms")
            if pm and c.get("every_part") and "step" in pm:
                named = sorted(((pm[k], k) for k in (*STEP_PARTS, "step_other") if k in pm),
                               reverse=True)
                lines.append(f"    mean per cycle: step {pm['step']:.3f} ms = "
                             + " + ".join(f"{k} {v:.3f}" for v, k in named))
            if "model_skips_per_1000" in c:
                lines.append(f"    model updates per 1000 cycles {c['model_updates_per_1000']:.0f}"
                             f", skipped by the first-move gate {c['model_skips_per_1000']:.0f} "
                             f"(skip rate {100 * c['update_skip_rate']:.0f} %; sensitivities "
                             f"taken {c['sensitivity_builds']} times)")
            del key
    if "growth" in r:
        g = r["growth"]
        lines += ["", "cost growth, median CPU ms  cycle  bare OSQP    EKF  model updates/1000"]
        rows = [(f"Hp {hp:>3s}, 5 parameters ", row) for hp, row in g["by_horizon"].items()]
        rows += [(f"Hp  25, {n} parameter(s)", row) for n, row in g["by_parameters"].items()]
        for label, row in rows:
            lines.append(f"  {label} {row['cycle_median_ms']:7.3f} "
                         f"{row['bare_osqp_median_ms']:9.3f} {row['ekf_median_ms']:6.3f} "
                         f"{f(row.get('model_updates_per_1000'), 0):>8s}")
    if "realtime" in r:
        s = r["realtime"]
        span = "whole mission" if s["whole_mission"] else "short segment (--quick)"
        lines += ["", f"real time, {span}: overruns per 1000 cycles (at 1x unless a speed "
                      "factor is given)"]
        for hz in (50, 100):
            x = s[f"hz{hz}"]
            lines.append(f"  {hz:3d} Hz  {x['overruns_per_1000']:7.2f}  ({x['overruns']} of "
                         f"{x['cycles']} cycles{', CRASHED' if x['crashed'] else ''}"
                         f"{'' if x['completed'] else ', mission NOT completed'})"
                         + _rt_why(x))
        for key, x in s.items():
            if not (isinstance(x, dict) and "speed" in x):
                continue
            label = f"x{x['speed']} 50 Hz" + (" + CPU burner" if x["cpu_burner"] else "") + (
                " (idle priority)" if x.get("burner_policy") == "idle" else "")
            pre = x.get("preempted_per_1000") or {}
            lines.append(f"  {label:21s} {x['overruns_per_1000']:7.2f}  ({x['overruns']} of "
                         f"{x['cycles']} cycles{', CRASHED' if x['crashed'] else ''}"
                         f"{'' if x['completed'] else ', mission NOT completed'})"
                         + (f"; preempted per 1000 cycles: autopilot "
                            f"{pre['autopilot']:.0f}, sitl {pre['sitl']:.0f}"
                            if "autopilot" in pre else "")
                         + (f"; {x['priority']}" if x.get("priority") else "")
                         + _rt_why(x))
            del key
    if "scenarios" in r:
        s = r["scenarios"]
        span = "whole scenarios" if s["whole_scenario"] else "first seconds (--quick)"
        floor = r.get("lockstep", {}).get("floor_rtf")
        lines += ["", f"in-process scenarios, {span}: sim s per wall s, per CPU s"
                      + (", and the wall figure over the lockstep section's floor" if floor
                         else "")]
        for name, x in s.items():
            if isinstance(x, dict):
                cpu = (f"{x['rtf_cpu']:7.1f}" if "rtf_cpu" in x else "    n/a")
                of = f" {x['rtf'] / floor:6.3f}" if floor else ""
                lines.append(f"  {name:14s} {x['rtf']:7.1f} {cpu}{of}  ({x['sim_s']:.0f} sim s "
                             f"in {x['wall_s']:.1f} wall s)")
    if "campaign" in r:
        s = r["campaign"]
        lines += ["", f"campaign: {s['bisections']} margin bisections, {s['workers1']['jobs']} "
                  f"flights of <= {s['window_s']:g} s after the fault",
                  f"  1 worker {s['workers1']['wall_s']:6.1f} s, 2 workers "
                  f"{s['workers2']['wall_s']:6.1f} s: speed-up {s['speedup']:.2f}"
                  f"{'' if s['same_margins'] else ' (MARGINS DIFFER)'}"]
    return "\n".join(lines)


def main(quick: bool, json_path: Path | None, history: Path | None, note: str = "",
         sections: tuple[str, ...] = SECTIONS, out=sys.stdout) -> int:
    def log(s: str) -> None:
        print(f"  bench: {s}", file=sys.stderr, flush=True)

    entry = run(quick=quick, log=log, sections=sections, note=note)
    print(table(entry), file=out)
    if json_path is not None:
        json_path.write_text(json.dumps(entry, indent=2, default=_json) + "\n")
    if history is not None:
        append_history(history, entry)
        print(f"history: appended to {history}", file=out)
    return 1 if any("failed" in v for v in entry["results"].values()) else 0
