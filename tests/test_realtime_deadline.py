"""Real time's deadline: what an overrun is made of (autopilot.vehicle.rt_trace), the work kept
off the control loop (autopilot.vehicle.storage, the ground stations' messages in the period's
spare time) and the model update deferred when the period's budget is short."""

from __future__ import annotations

import gc

import numpy as np
import pytest

from autopilot import ap_params
from autopilot.core import CoreConfig, FlightCore
from autopilot.guidance import Guidance
from autopilot.lib import proc_hints
from autopilot.lib.atomic import backup_path
from autopilot.messages import Measurement
from autopilot.mission_store import MissionStore
from autopilot.vehicle.rt_trace import PARTS, RtTrace, blame
from autopilot.vehicle.storage import BackgroundWriter, DeferredMissionStore
from gcs_tools import mission_files
from gcs_tools import scenario as sc

DT_US = 20_000  # 50 Hz


def _trace_at(speed: float, cycles: int = 20) -> RtTrace:
    """An RtTrace that has seen `cycles` cycles of a plant running `speed` times the wall."""
    rt = RtTrace()
    for k in range(cycles):
        rt.cycle_begins(100.0 + k * DT_US * 1e-6 / speed, k * DT_US)
    return rt


def test_the_plant_speed_and_the_period_budget_come_from_the_cycles():
    rt = RtTrace()
    assert rt.speed() is None and rt.budget_s(0.0, DT_US, 0.0) is None
    rt = _trace_at(8.0)
    assert rt.speed() == pytest.approx(8.0)
    assert rt.period_s(DT_US) == pytest.approx(2.5e-3)
    begun = rt.cycle_wall
    assert begun is not None
    assert rt.budget_s(begun, DT_US, begun + 1e-3) == pytest.approx(1.5e-3)
    rt.reset_speed()  # a restarted plant: not known until cycles come again
    assert rt.speed() is None
    rt.close()


def test_an_overrun_is_blamed_on_the_largest_part_of_the_span():
    ms = 1e-3
    parts = dict.fromkeys(PARTS, 0.0)
    gcs = {**parts, "step": 0.4 * ms, "gcs": 4.5 * ms}  # a 4.5 ms message, all of it CPU
    assert blame(5.2 * ms, 5.0 * ms, 0.1 * ms, 0.1 * ms, 0.0, 0.0, 0.0, gcs) == "busy gcs"
    # the same wall time, 1 ms of CPU and nothing else: the host took the virtual CPU
    assert blame(5.2 * ms, 1.0 * ms, 0.1 * ms, 0.1 * ms, 0.0, 0.0, 0.0, gcs) == \
        "host stole the CPU"
    # 8 ms on the run queue (inside the wait in select: woken, not run)
    assert blame(10 * ms, 1.0 * ms, 8.0 * ms, 8.5 * ms, 0.0, 0.0, 0.0,
                 {**parts, "step": 1.0 * ms}) == "preempted"
    # asleep in select while no state came, or a burst of states: the plant
    assert blame(9 * ms, 1.0 * ms, 0.0, 7.5 * ms, 0.0, 0.0, 0.0,
                 {**parts, "step": 1.0 * ms}) == "plant late"
    assert blame(1.2 * ms, 1.0 * ms, 0.0, 0.0, 0.0, 0.0, 6.0 * ms,
                 {**parts, "step": 1.0 * ms}) == "plant late"
    assert blame(9 * ms, 8.5 * ms, 0.0, 0.0, 0.0, 7.0 * ms, 0.0,
                 {**parts, "post": 8.5 * ms}) == "gc"


def test_an_overrun_line_names_its_cause_and_the_causes_are_counted():
    rt = _trace_at(8.0)
    begun = rt.cycle_wall
    assert begun is not None
    rt.add("gcs", 1e-3, "MISSION_ITEM_INT")
    # the next state 3 periods on, 1 ms of wall later: the plant sent a burst (it had stalled)
    line = rt.explain(begun + 1e-3, DT_US, 22 * DT_US)
    assert line.startswith("cause plant late;")
    assert "slowest MISSION_ITEM_INT 1.00" in line and "(period 2.50 ms)" in line
    rt.cycle_begins(begun + 1e-3, 22 * DT_US)
    rt.explain(begun + 2e-3, DT_US, 25 * DT_US)
    assert rt.causes == {"plant late": 2} and rt.summary() == "plant late 2"
    rt.close()


def test_garbage_collections_are_timed():
    clock = proc_hints.SchedClock()
    try:
        n0 = clock.gc_n
        junk = [[i] for i in range(20_000)]
        junk.append(junk)  # a cycle for the collector
        del junk
        gc.collect()
        assert clock.gc_n > n0 and clock.gc_s > 0.0
    finally:
        clock.close()
    assert clock._on_gc not in gc.callbacks


def test_the_model_update_is_deferred_only_when_the_budget_is_short_and_not_forever():
    rt = _trace_at(8.0)  # period 2.5 ms
    begun = rt.cycle_wall
    assert begun is not None
    assert not rt.defer_model(begun + 0.3e-3, DT_US, 1.5e-3, 3)  # 2.2 ms left
    late = [rt.defer_model(begun + 1.5e-3, DT_US, 1.5e-3, 3) for _ in range(5)]  # 1 ms left
    assert late == [True, True, True, False, True]  # three in a row, then it runs late
    assert rt.deferred == 4
    rt.close()
    unknown = RtTrace()  # before the speed is known: never deferred
    assert not unknown.defer_model(0.0, DT_US, 1.5e-3, 3)
    unknown.close()


def _fly(defer_every: int, seconds: float = 20.0, after: bool = False) -> FlightCore:
    """Fault case 1 in process (Xu steps at 5 s), the model update deferred on every
    defer_every-th cycle (0: never); after: made after the command (FlightCore.update_model),
    as the vehicle does in real time. 20 s: this loop steers by the raw position, and Xu is
    found 3.7-4.9 s after its onset and settles by about 15 s; at 12 s the variants were still
    in that transient (Xu in the model 2.4-3.5, 2.9-3.0 at 20 s)."""
    scn = sc.load("fault-case-1")
    nominal, plant, sensor = sc.plant_and_sensor(scn)
    core = FlightCore(nominal, CoreConfig(rate_hz=50))
    guidance = Guidance(sc.build_mission(scn))
    guidance.start()
    k = 0
    while plant.s.t_us < seconds * 1e6:
        truth = plant.truth()
        assert not truth.crashed, truth.crash_reason
        nav = sensor.measure(truth)
        meas = Measurement.from_si(truth.t_s, nav.vel_body_mps, nav.rates_radps, nav.euler_rad,
                                   nav.pos_ned_m)
        sp, _ = guidance.update(truth.t_s, nav.pos_ned_m, nav.vel_ned_mps, nav.euler_rad,
                                truth.on_ground)
        out = core.step(meas, sp, landed=truth.on_ground, excite=-nav.pos_ned_m[2] > 3.0,
                        defer_model=defer_every > 0 and k % defer_every == 0)
        plant.set_command(out.command.u, True)
        if after:
            core.update_model(out.estimate)
        plant.advance(20_000)
        k += 1
    return core


def test_a_deferred_model_update_comes_on_a_later_cycle():
    always = _fly(1)  # deferred every cycle: the model in force never moves
    assert always.stats.model_updates == 0
    assert np.array_equal(always.mpc_theta, always.nominal.theta(always.config.theta_names))
    never, every_other = _fly(0), _fly(2)
    assert never.stats.model_updates > 0
    # half the cycles may not update: the updates still come, on the cycles that may
    assert every_other.stats.model_updates > 0
    assert np.allclose(every_other.mpc_theta, never.mpc_theta, rtol=0.1, atol=0.05)


def test_the_model_update_after_the_command_tracks_the_one_in_the_step():
    """Real time's order (the step without the update, the command out, then the update) flies
    fault case 1 with the model following the estimate as the step's own update does."""
    inline, after = _fly(0), _fly(1, after=True)
    xu0 = inline.nominal.theta(inline.config.theta_names)[0]
    assert inline.mpc_theta[0] - xu0 > 2.0  # Xu's step (to 3.5) is in the model
    assert after.stats.model_updates > 0.5 * inline.stats.model_updates
    assert np.allclose(after.mpc_theta, inline.mpc_theta, rtol=0.1, atol=0.05)


def test_background_writes_land_in_order_and_failures_are_told(tmp_path):
    w = BackgroundWriter()
    target = tmp_path / "f.txt"
    for i in range(50):
        w.write(target, f"version {i}\n".encode(), "test file")
    (tmp_path / "a-file").write_text("")
    w.write(tmp_path / "a-file" / "g.txt", b"x", "test file g")  # its directory is a file
    w.close()
    assert target.read_text() == "version 49\n"
    errs = w.errors()
    assert len(errs) == 1 and errs[0].startswith("test file g not saved:")
    assert w.errors() == []  # told once


def test_a_deferred_mission_store_writes_what_the_mission_store_writes(tmp_path):
    items = mission_files.double_circle(*mission_files.DEFAULT_HOME, speed_mps=2.0)
    MissionStore(tmp_path / "a.waypoints").save(items, px4_numbering=True)
    w = BackgroundWriter()
    DeferredMissionStore(tmp_path / "b.waypoints", w).save(items, px4_numbering=True)
    w.close()
    for p in (lambda n: tmp_path / n, lambda n: backup_path(tmp_path / n)):
        assert p("b.waypoints").read_bytes() == p("a.waypoints").read_bytes()
    loaded, warnings = MissionStore(tmp_path / "b.waypoints").load()
    assert warnings == [] and loaded is not None and len(loaded) == len(items)


@pytest.mark.timeout(300)
def test_real_time_parameter_list_and_mission_upload(stack, tmp_path):
    """In real time at x4: the whole parameter list arrives (spread over cycles, in index
    order), a mission upload is accepted and its file is on disk once the autopilot stops."""
    s = stack(speed=4)
    got = s.gcs.param.get_all(timeout_s=30)
    assert list(got) == [d.name for d in ap_params.TABLE]
    items = mission_files.double_circle(*mission_files.DEFAULT_HOME, speed_mps=2.0)
    s.gcs.mission.upload(items)
    assert len(s.gcs.mission.download()) == len(items)
    assert s.autopilot.stop() == 0  # its writes done before it exits (storage.close)
    loaded, warnings = MissionStore(tmp_path / "ap.mission.waypoints").load()
    assert warnings == [] and loaded is not None and len(loaded) == len(items)
    assert any("overrun causes:" in ln for ln in s.autopilot.lines)


@pytest.mark.timeout(120)
def test_a_stalled_plant_pauses_its_world_rather_than_replaying_the_stall(sitl):
    """heli-sitl in real time stopped for 0.2 s (SIGSTOP: the CPU taken from it): it then
    sends the next state and goes on from there, the simulation paused for the stall, where
    it used to replay the stall as a burst of states an autopilot would count as its own
    missed cycles; the exit summary says how long it paused."""
    import os
    import signal
    import time

    proc, _, link = sitl("--speed", "1", params={"SIM_SENS_HZ": 100}, lockstep=False)
    link.hello()
    for _ in range(10):
        link._recv({"HIL_STATE_QUATERNION"})
    t0, w0 = link._recv({"HIL_STATE_QUATERNION"}).time_usec, time.monotonic()
    os.kill(proc.popen.pid, signal.SIGSTOP)
    try:
        time.sleep(0.2)  # the stall itself (not a wait for an event)
    finally:
        os.kill(proc.popen.pid, signal.SIGCONT)
    times = [link._recv({"HIL_STATE_QUATERNION"}).time_usec for _ in range(20)]
    wall = time.monotonic() - w0
    assert np.all(np.diff([t0, *times]) == 10_000)  # every state, none skipped
    assert (times[-1] - t0) * 1e-6 < wall - 0.15  # the world paused for the stall
    assert proc.stop() == 0
    line = next(ln for ln in proc.lines if "sensor period late" in ln)
    paused_ms = float(line.split("paused ")[1].split(" ms")[0])
    assert paused_ms >= 150.0
