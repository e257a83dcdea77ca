"""heli-autopilot as a MAVLink vehicle: three real processes on loopback, a real ground station.

Flights run in lockstep, in simulation time; waits are on events (messages), never sleeps.
"""

from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mission import MissionItem
from gcs_tools import mission_files
from gcs_tools.gcs import CommandFailed, MissionError, ParamRefused
from gcs_tools.procs import IDLE_PACE

HOME = (28.0587, -82.4139, 10.0)


def texts(s) -> list[str]:
    return [text for _, _, _, text in s.gcs.statustexts]


def test_identity_heartbeat_and_autopilot_version(stack):
    s = stack()
    hb = s.gcs.last("HEARTBEAT", component=1)
    assert hb.type == mavlink.MAV_TYPE_HELICOPTER and hb.get_srcComponent() == 1
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert s.gcs.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE,
                              mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == \
        mavlink.MAV_RESULT_ACCEPTED
    v = s.gcs.last("AUTOPILOT_VERSION")  # sent before the ACK
    assert v.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert v.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    # unknown commands are UNSUPPORTED, bad parameters DENIED
    assert s.gcs.command_long(31999) == mavlink.MAV_RESULT_UNSUPPORTED
    assert s.gcs.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 7) == \
        mavlink.MAV_RESULT_DENIED
    assert not s.gcs.telemetry.armed


def test_fault_case_1_injected_from_the_gcs_is_survived_and_identified(stack):
    # the injection, the report and the estimate's stream over MAVLink are under test here;
    # tests/test_scenarios.py flies the case as shipped (its double circle at 0.5 m/s, 280
    # simulated seconds). At 1 m/s it takes 160. Xu -> 3.0 5 s after the mission start, in
    # the vertical climb at nearly zero airspeed: the wind states take up the first of u's
    # divergence, and the jump bank's Xu signature is taken where its jump puts the filter
    # (JumpGLR's air); at the filter's own wind, the airspeed's sign and the jump's were wrong
    # in 6 of 13 first jumps over MAVLink (SIM_SEED 1-16) and 2 of those 16 flights crashed in
    # the climb (FAULT Xu -1.84, -1.89); now 3 of 16 (SIM_SEED 1-12, and 0 four times: -6.1
    # and -10.2 there, Xu held at its bound until the filter turns it), none crashed, each
    # reporting Xu alone and right-signed, 2.4-8.1 s after the onset (issue 13). Not at 2 m/s:
    # there Xu 3.0 is near the physical limit (in process Xu 3.5 crashes the oracle in 4 of
    # 12 seeds, at the double circle's reversal)
    s = stack()
    s.gcs.mission.upload(mission_files.double_circle(*HOME, speed_mps=1.0))
    s.gcs.action.arm()
    s.gcs.mission.start()
    # "Xu to 3.0 at 5 s after mission start": the plant's FLT_ parameters, set through the
    # autopilot's routing (component 25), with the onset in simulation time
    t0 = s.gcs.telemetry.vehicle_time_s()
    s.gcs.faults.inject("xu", 3.0, at_s=t0 + 5.0)
    assert s.gcs.param.get("FLT_XU_EN", component=25) == 1
    # the estimate as the last item, the landing, begins: the vertical descent and the ground
    # carry nothing about Xu, and its random walk drifts there (over MAVLink, SIM_SEED 1-12:
    # 2.83-3.09 20 s before the touchdown, 2.69-3.04 at the end)
    items = s.gcs.mission.count
    at_landing: list[float] = []

    def progress(seq: int, _dist: float | None) -> None:
        xu_now = s.gcs.named_values.get((1, "XU_EST"))
        if seq == items - 1 and not at_landing and xu_now is not None:
            at_landing.append(xu_now)

    s.gcs.mission.wait_complete(timeout_s=600, progress=progress)
    assert not any("CRASH" in t for t in texts(s))
    reports = [t for t in texts(s) if t.startswith("FAULT")]
    assert reports and all(t.startswith("FAULT Xu") for t in reports), reports
    assert at_landing and at_landing[0] == pytest.approx(3.0, rel=0.1), at_landing
    xu = s.gcs.named_values.get((1, "XU_EST"))
    assert xu is not None and xu == pytest.approx(3.0, rel=0.2)  # streamed to the end


def test_parameters_own_and_routed_refusals_and_persistence(stack):
    s = stack()
    assert s.gcs.param.get("MPC_HP") == 25
    assert s.gcs.param.set("WPNAV_SPEED", 1.5) == 1.5
    with pytest.raises(ParamRefused, match="out of range"):
        s.gcs.param.set("WPNAV_SPEED", 99.0)
    with pytest.raises(KeyError):
        s.gcs.param.get("NO_SUCH_PARAM")
    # a plant parameter through the autopilot's router
    assert s.gcs.param.set("SIM_WIND_SPD", 2.5, component=25) == 2.5
    # restart the autopilot on the ground: its parameters and mission survive
    items = mission_files.double_circle(*HOME, speed_mps=2.0)
    s.gcs.mission.upload(items)
    s.autopilot.stop()
    s.start_autopilot()
    assert s.gcs.param.get("WPNAV_SPEED") == 1.5
    assert len(s.gcs.mission.download()) == len(items)


def test_bad_mission_is_refused_and_the_old_one_kept(stack):
    s = stack()
    good = mission_files.double_circle(*HOME, speed_mps=2.0)
    s.gcs.mission.upload(good)
    bad = list(good)
    bad[5] = MissionItem(5, 99, mavlink.MAV_CMD_NAV_WAYPOINT, x=bad[5].x, y=bad[5].y, z=10.0)
    with pytest.raises(MissionError, match="UNSUPPORTED_FRAME"):
        s.gcs.mission.upload(bad)
    assert len(s.gcs.mission.download()) == len(good)


def test_takeoff_hold_and_land_by_command(stack):
    s = stack()
    with pytest.raises(CommandFailed):
        s.gcs.action.takeoff(10.0)  # not armed
    s.gcs.action.arm()
    s.gcs.action.takeoff(8.0)
    vz = []  # cm/s, down

    def climbed(m) -> bool:
        vz.append(m.vz)
        return m.relative_alt > 7500

    s.gcs.wait_message("GLOBAL_POSITION_INT", climbed, timeout_s=60)
    # a smooth lift-off: the climb never much faster than guidance's 1 m/s (with the states
    # held at zero until the lift-off was confirmed it reached 4.7 m/s, the collective at its
    # stop)
    assert -min(vz) < 160, min(vz)
    s.gcs.action.set_mode("AUTO.LOITER")
    # MPC_ and EST_ changes take effect in flight, without a restart
    assert s.gcs.param.set("MPC_HP", 30) == 30
    assert s.gcs.param.set("EST_XU_Q", 0.01) == pytest.approx(0.01)
    assert s.gcs.param.set("CTRL_TYPE", 2) == 2  # the baseline flies now ...
    assert "controller: baseline" in texts(s)  # announced before the PARAM_VALUE
    assert s.gcs.param.set("CTRL_TYPE", 0) == 0  # ... and the adaptive MPC again
    s.gcs.action.land()
    s.gcs.wait_message("EXTENDED_SYS_STATE",
                       lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND,
                       timeout_s=120)
    assert not any("CRASH" in t for t in texts(s))


def test_plant_restart_mid_flight_is_reported_and_the_autopilot_resynchronises(stack):
    s = stack()
    s.gcs.action.arm()
    s.gcs.action.takeoff(5.0)
    s.gcs.wait_message("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 3000, timeout_s=60)
    s.sitl.stop()
    s.gcs.wait_message("STATUSTEXT", lambda m: "plant link lost" in m.text, timeout_s=30)
    s.start_sitl()
    s.gcs.wait_message("STATUSTEXT", lambda m: "restarted" in m.text, timeout_s=30)
    # the new plant starts on the ground; the autopilot disarmed and is ready again
    s.gcs.wait_message("HEARTBEAT", lambda m: not m.base_mode & 128, timeout_s=10)
    s.wait_ready()
    s.gcs.action.arm()
    assert math.isfinite(s.gcs.telemetry.vehicle_time_s())


def test_gcs_link_loss_holds_then_returns_and_lands(stack):
    # 3 s of silence (wall clock: it is the link's liveness); shorter trips on a loaded machine
    # when the ground station's own heartbeat thread is late
    s = stack(ap_params={"FS_GCS_TIMEOUT": 3.0, "FS_GCS_HOLD": 3.0})
    s.gcs.action.arm()
    s.gcs.action.takeoff(6.0)
    s.gcs.wait_message("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 5000, timeout_s=60)
    assert not any("GCS link lost" in t for t in texts(s))
    # a vehicle that never heard a GCS heartbeat is flown by a script and has no GCS failsafe:
    # make sure it heard one (the flight so far may have taken less than a wall second)
    s.gcs.send("heartbeat", mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    s.gcs._heartbeat = False  # then the ground station goes silent (its link is "lost")
    s.gcs.wait_message("STATUSTEXT", lambda m: "GCS link lost: holding" in m.text,
                       timeout_s=30)
    s.gcs.wait_message("STATUSTEXT", lambda m: "returning to launch" in m.text, timeout_s=60)
    s.gcs.wait_message("EXTENDED_SYS_STATE",
                       lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND,
                       timeout_s=120, component=1)
    assert not any("CRASH" in t for t in texts(s))


def test_real_time_mode_flies_against_the_wall_clock(stack):
    # both processes on the wall clock: the same loop, no lockstep; at x2 (simulated seconds
    # per wall second), as test_lossy's real-time flight: half the wall time
    s = stack(speed=2.0)
    s.gcs.action.arm()
    s.gcs.action.takeoff(5.0)
    s.gcs.wait_message("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 4500, timeout_s=60,
                       component=1)
    t_end = s.gcs.telemetry.vehicle_time_s() + 4.0  # hover 4 seconds
    m = s.gcs.wait_message("GLOBAL_POSITION_INT", lambda m: m.time_boot_ms > t_end * 1000,
                           timeout_s=60, component=1)
    assert abs(m.relative_alt - 5000) < 1000
    # (not asserted: no FAULT report. On a loaded machine the cycle's latency shifts the
    # input timing the filter assumes and the monitor can raise a false fault on an input gain.)
    assert not any("CRASH" in t for t in texts(s))
    s.autopilot.stop()
    assert any("overruns" in line for line in s.autopilot.lines)


def test_mission_protocol_error_paths_through_the_vehicle_keep_the_old_mission(stack):
    """The refusals a ground station meets, from the real process, each leaving the old
    mission intact (the pure state machine's full list is in test_mission_protocol.py)."""
    s = stack()
    good = mission_files.double_circle(*HOME, speed_mps=2.0)
    s.gcs.mission.upload(good)
    R = mavlink

    def count(n: int, conn=None):
        (conn or s.gcs.conn.mav).mission_count_send(1, 1, n, R.MAV_MISSION_TYPE_MISSION)

    # too many items: NO_SPACE at once
    with s.gcs.subscribe(["MISSION_ACK"]) as w:
        with s.gcs._send_lock:
            count(100_000 % 65535)
        m = w.get(10)
    assert m is not None and m.type == R.MAV_MISSION_NO_SPACE
    # an unsupported command at seq 3: UNSUPPORTED
    with s.gcs.subscribe(["MISSION_REQUEST", "MISSION_ACK"]) as w:
        with s.gcs._send_lock:
            count(5)
        result = None
        while result is None:
            m = w.get(10)
            assert m is not None, "no answer"
            if m.get_type() == "MISSION_ACK":
                result = m.type
                break
            item = good[m.seq] if m.seq != 3 else MissionItem(
                3, R.MAV_FRAME_GLOBAL_RELATIVE_ALT, 31999, x=good[3].x, y=good[3].y, z=10.0)
            with s.gcs._send_lock:
                s.gcs.conn.mav.send(item.to_msg(1, 1))
    assert result == R.MAV_MISSION_UNSUPPORTED
    # a sequence beyond the one asked for: INVALID_SEQUENCE
    with s.gcs.subscribe(["MISSION_REQUEST", "MISSION_ACK"]) as w:
        with s.gcs._send_lock:
            count(5)
        m = w.get(10)
        assert m.get_type() == "MISSION_REQUEST" and m.seq == 0  # as ArduPilot asks
        with s.gcs._send_lock:
            s.gcs.conn.mav.send(good[4].to_msg(1, 1))  # seq 4 while 0 is wanted
        while (m := w.get(10)) is not None and m.get_type() != "MISSION_ACK":
            pass
    assert m is not None and m.type == R.MAV_MISSION_INVALID_SEQUENCE
    # a second uploader mid-transfer: DENIED, and the first transfer completes
    other = mavlink.MAVLink(None, srcSystem=254, srcComponent=190)
    with s.gcs.subscribe(["MISSION_REQUEST", "MISSION_ACK"]) as w:
        with s.gcs._send_lock:
            count(len(good))
        m = w.get(10)
        assert m.get_type() == "MISSION_REQUEST" and m.seq == 0  # as ArduPilot asks
        for dest in list(s.gcs.conn.clients):  # the vehicle's link (pymavlink udpin peers)
            s.gcs.conn.port.sendto(other.mission_count_encode(1, 1, 3, 0).pack(other), dest)
        denied = done = None
        with s.gcs._send_lock:
            s.gcs.conn.mav.send(good[0].to_msg(1, 1))
        while done is None:
            m = w.get(10)
            assert m is not None, "transfer stalled"
            if m.get_type() == "MISSION_ACK":
                if m.target_system == 254:
                    denied = m.type
                else:
                    done = m.type
            elif m.target_system == 255:
                with s.gcs._send_lock:
                    s.gcs.conn.mav.send(good[m.seq].to_msg(1, 1))
    assert denied == R.MAV_MISSION_DENIED and done == R.MAV_MISSION_ACCEPTED
    # after all that, the mission is the good one
    assert [(i.command, i.x, i.y) for i in s.gcs.mission.download()[1:]] == \
        [(i.command, i.x, i.y) for i in good[1:]]


def test_lockstep_waits_on_the_ground_at_the_idle_speedup_and_flies_flat_out(stack):
    # the stack fixture's autopilot runs with IDLE_PACE (--idle-speedup 2): on the ground,
    # disarmed, simulation time runs at most twice the wall clock (flat out it was about 13 x
    # on a loaded 2-core machine); armed, nothing holds the steps back
    cap = float(IDLE_PACE[1])
    s = stack()
    gs = s.gcs

    def sim_rate(until_sim_s: float, pred=lambda m: True) -> float:
        v0, w0 = gs.telemetry.vehicle_time_s(), time.monotonic()
        gs.wait_message("GLOBAL_POSITION_INT",
                        lambda m: m.time_boot_ms * 1e-3 >= v0 + until_sim_s and pred(m),
                        timeout_s=60, component=1)
        return (gs.telemetry.vehicle_time_s() - v0) / (time.monotonic() - w0)

    ground = sim_rate(3.0)
    assert 0.5 * cap < ground <= 1.1 * cap, ground
    gs.action.arm()
    gs.action.takeoff(5.0)
    air = sim_rate(3.0, lambda m: m.relative_alt > 4500)
    assert air > 1.1 * cap, air  # (lockstep flies at 4-10 x even on a machine at load 7)
    assert not any("CRASH" in t for t in texts(s))


def test_idle_pacing_holds_each_step_until_its_wall_time_and_restarts_when_behind():
    from autopilot.vehicle.loop import idle_due

    origin = (10.0, 1_000_000)  # wall s, simulation us
    due, kept = idle_due(origin, 1_020_000, 2.0, now=10.0)  # 20 ms of simulation at x2
    assert due == pytest.approx(10.01) and kept == origin
    due, kept = idle_due(origin, 3_000_000, 2.0, now=10.5)  # 2 s at x2: due at 11
    assert due == pytest.approx(11.0) and kept == origin
    # the simulation fell behind (slower than x2, or disarmed just now): from now, not late
    due, kept = idle_due(origin, 1_020_000, 2.0, now=12.0)
    assert due == 12.0 and kept == (12.0, 1_020_000)


def test_the_idle_speedup_option_is_lockstep_only_and_refuses_bad_factors(capsys):
    from autopilot.cli import build_parser, main

    parse = build_parser().parse_args
    assert parse(["--lockstep"]).idle_speedup is None  # flat out, armed or not
    assert parse(["--lockstep", "--idle-speedup", "2"]).idle_speedup == 2.0
    for bad in ("0", "-1", "nan", "inf", "1001", "fast"):
        with pytest.raises(SystemExit) as e:
            parse(["--lockstep", "--idle-speedup", bad])
        assert e.value.code == 2 and "--idle-speedup" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:  # real time is paced by the plant already
        main(["--idle-speedup", "2"])
    assert e.value.code == 2 and "lockstep only" in capsys.readouterr().err
    from autopilot.vehicle import Vehicle

    with pytest.raises(ValueError, match="lockstep only"):
        Vehicle(None, lockstep=False, idle_speedup=2.0)  # type: ignore[arg-type]
