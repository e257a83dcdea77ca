"""What goes wrong in flight, through the three real processes (lockstep, loopback): the
autopilot killed and restarted in the air, a storm of solver failures."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_tools import mission_files

HOME = (28.0587, -82.4139, 10.0)


def texts(s) -> list[str]:
    return [text for _, _, _, text in s.gcs.statustexts]


def on_ground(s, timeout_s=120.0):
    s.gcs.wait_message("EXTENDED_SYS_STATE",
                       lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND,
                       timeout_s=timeout_s, component=1)


@pytest.mark.timeout(300)
def test_autopilot_killed_in_the_air_restarts_armed_holding_and_resumes_the_mission(stack):
    """Killed mid-mission (SIGKILL: no goodbye), the plant waits (lockstep: no commands, no
    time); a new autopilot process finds it flying: arms itself, holds position, keeps the
    persisted mission; MISSION_START resumes it to the end."""
    s = stack()
    items = mission_files.double_circle(*HOME, speed_mps=2.0)
    s.gcs.mission.upload(items)
    s.gcs.action.arm()
    s.gcs.mission.start()
    s.gcs.wait_message("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 9000, timeout_s=120,
                       component=1)
    s.autopilot.popen.kill()
    s.autopilot.popen.wait()
    s.start_autopilot()  # returns once the new process is up and healthy
    hb = s.gcs.wait_message("HEARTBEAT", lambda m: m.base_mode & 128, timeout_s=10, component=1)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert any("in-air restart" in t for t in texts(s)), texts(s)  # said at its first state
    t0 = s.gcs.telemetry.vehicle_time_s()
    # holding: still flying 10 simulated seconds later, at about the same height
    pos = s.gcs.wait_message("GLOBAL_POSITION_INT",
                             lambda m: s.gcs.telemetry.vehicle_time_s() > t0 + 10.0, timeout_s=60,
                             component=1)
    assert pos.relative_alt > 7000, pos
    back = s.gcs.mission.download()  # the mission survived in the persisted file
    assert [(i.command, i.x, i.y) for i in back[1:]] == [(i.command, i.x, i.y)
                                                        for i in items[1:]]
    s.gcs.mission.start()
    s.gcs.mission.wait_complete(timeout_s=300, last_seq=len(items) - 1)
    on_ground(s)
    assert not any("CRASH" in t for t in texts(s)), texts(s)


@pytest.mark.timeout(300)
def test_a_solver_failure_storm_hands_over_to_the_baseline_and_the_flight_goes_on(stack):
    """Every OSQP solve stopped by a 1 us time limit: the MPC falls back on its shifted plan,
    then hands over to the baseline (announced); the helicopter keeps hovering and lands."""
    s = stack()
    s.gcs.action.arm()
    s.gcs.action.takeoff(8.0)
    s.gcs.wait_message("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 7500, timeout_s=60,
                       component=1)
    s.gcs.action.set_mode("AUTO.LOITER")
    # listening before the parameter goes up: the handover can come a few cycles after the
    # PARAM_VALUE, before a wait started on its return would listen (it failed so under load)
    with s.gcs.subscribe(["STATUSTEXT"],
                         lambda m: "baseline controller took over" in m.text) as w:
        assert s.gcs.param.set("MPC_TLIM_MS", 0.001) == pytest.approx(0.001)
        assert w.get(30.0) is not None, texts(s)
    t0 = s.gcs.telemetry.vehicle_time_s()
    pos = s.gcs.wait_message("GLOBAL_POSITION_INT",
                             lambda m: s.gcs.telemetry.vehicle_time_s() > t0 + 15.0, timeout_s=60,
                             component=1)
    assert 6000 < pos.relative_alt < 10000, pos  # mm: holding about 8 m
    s.gcs.action.land()
    on_ground(s)
    assert not any("CRASH" in t for t in texts(s)), texts(s)


def test_only_the_plant_may_speak_on_the_plant_link(stack):
    """A forged plant state (an earlier time would read as a plant restart and disarm the
    vehicle) sent to the autopilot's plant-link port from another socket is ignored, counted
    and reported; the flight goes on."""
    import re
    import socket

    s = stack()
    line = next(ln for ln in s.autopilot.lines if "from port" in ln)
    port = int(re.search(r"from port (\d+)", line).group(1))
    s.gcs.action.arm()
    s.gcs.action.takeoff(5.0)
    s.gcs.wait_message("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 4000, timeout_s=60,
                       component=1)
    forger = mavlink.MAVLink(None, srcSystem=1, srcComponent=25)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        msg = forger.hil_state_quaternion_encode(0, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, 0, 0, 0,
                                                 0, 0, 0, 0, 0)
        for _ in range(3):
            sock.sendto(msg.pack(forger), ("127.0.0.1", port))
    # the report goes out at once (it may arrive before a wait could start): the ground
    # station keeps every STATUSTEXT; two heartbeats later it has certainly arrived
    for _ in range(2):
        hb = s.gcs.wait_message("HEARTBEAT", timeout_s=10, component=1)
    assert any(t.startswith("plant link: ignored") for t in texts(s)), texts(s)
    assert not any("restarted" in t for t in texts(s)), texts(s)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # still flying, still armed
    s.gcs.action.land()
    on_ground(s)


def test_armed_on_the_ground_stays_landed_and_disarms(stack):
    """Altitude noise (0.1 m, 1 sigma) must not read as a lift-off: armed and idle on the
    ground for 30 simulated seconds the vehicle reports ON_GROUND throughout, then disarms."""
    s = stack()
    s.gcs.action.arm()
    t0 = s.gcs.telemetry.vehicle_time_s()
    states = []
    with s.gcs.subscribe(["EXTENDED_SYS_STATE"]) as w:
        while (s.gcs.telemetry.vehicle_time_s() or 0.0) < t0 + 30.0:
            m = w.get(10.0)
            assert m is not None
            if m.get_srcComponent() == 1:
                states.append(m.landed_state)
    assert len(states) > 20 and set(states) == {mavlink.MAV_LANDED_STATE_ON_GROUND}, states
    s.gcs.action.disarm()  # CommandFailed ("in the air") if the detector had been fooled
    s.gcs.wait_message("HEARTBEAT", lambda m: not m.base_mode & 128, timeout_s=10, component=1)
