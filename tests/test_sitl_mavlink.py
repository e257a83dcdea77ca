"""heli-sitl over real UDP with a real pymavlink client: lockstep, determinism, kinematics,
faults, ground, parameters, bad input."""

from __future__ import annotations

import math
import struct
import subprocess
import sys

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib import model
from autopilot.lib.frames import body_to_ned
from autopilot.lib.mavlink.plant_link import PLANT_COMPID
from autopilot.lib.units import FT_TO_M
from gcs_tools.plant_link import NavState

HOVER = model.load("hover")
HOME = (28.0587, -82.4139, 10.0)


def test_help_documents_the_flags():
    out = subprocess.run([sys.executable, "-m", "sitl.cli", "--help"], capture_output=True,
                         text=True, check=True).stdout
    for flag in ("--model", "--lockstep", "--speed", "--bind", "--port", "--seed", "--params"):
        assert flag in out


def test_lockstep_advances_exactly_dt_per_exchange(sitl):
    _, _, link = sitl()
    s = link.hello()
    assert s.t_us == 0
    times = [link.step([0, 0, 0, 0.1], 20_000).t_us for _ in range(50)]
    assert np.all(np.diff([0, *times]) == 20_000)
    assert link.step([0, 0, 0, 0.1], 7_000).t_us == 1_007_000  # off the physics grid too
    # a retry of the same target (a lost reply) does not advance
    link.send_controls([0, 0, 0, 0.1], True, 1_007_000)
    assert link._recv({"HIL_STATE_QUATERNION"}).time_usec == 1_007_000
    # a stale target is answered with the current time, not obeyed
    link.send_controls([0, 0, 0, 0.1], True, 500_000)
    assert link._recv({"HIL_STATE_QUATERNION"}).time_usec == 1_007_000
    # a jump over 1 s is refused with an explanation
    link.send_controls([0, 0, 0, 0.1], True, 5_000_000)
    assert link._recv({"HIL_STATE_QUATERNION"}).time_usec == 1_007_000
    assert any("refused" in t for t in link.statustexts)


def _flight(link, n=150, dt=20_000):
    link.hello()
    rng = np.random.default_rng(11)
    out = []
    for k in range(n):
        u = [0.0, 0.0, 0.0, 0.3] if k < 50 else list(rng.uniform(-0.05, 0.05, 4))
        link.step(u, dt)
        out.append(link.last)
    return out


def _as_array(states: list[NavState]) -> np.ndarray:
    return np.array([[s.t_us, *s.euler_rad, *s.rates_radps, *s.vel_ned_mps, s.lat_deg,
                      s.lon_deg, s.alt_m] for s in states])


def test_same_seed_gives_a_bit_identical_trajectory(sitl):
    windy = {"SIM_WIND_TURB": 0.5, "SIM_WIND_SPD": 2.0}
    runs = []
    for i, seed in enumerate((5, 5, 6)):
        proc, _, link = sitl("--seed", str(seed), params=windy, name=f"run{i}")
        runs.append(_as_array(_flight(link)))
        proc.stop()
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


def test_a_step_crossing_the_plants_idle_resend_still_advances(sitl):
    # While nothing arrives the plant re-sends its state once a second. A step asked just as
    # that re-send is queued must not take it for the answer (it failed the determinism test
    # above once under load in CI: two rows at the same time).
    import select

    _, _, link = sitl()
    link.hello()
    t0 = link.step([0, 0, 0, 0.1], 20_000).t_us
    ready, _, _ = select.select([link.conn.port], [], [], 5.0)  # the re-send, unread
    assert ready, "the plant did not re-send its state while idle"
    assert link.step([0, 0, 0, 0.1], 20_000).t_us == t0 + 20_000
    assert link.step([0, 0, 0, 0.1], 20_000).t_us == t0 + 40_000


def test_the_idle_resend_does_not_change_the_seeded_trajectory(sitl):
    # the re-sent state is the same reading (one noise draw per sample time), so a pause that
    # lets the plant re-send, which the wall clock decides, leaves the same seed's flight as it
    # was (it shifted the noise stream and failed the determinism test once in CI)
    import select

    runs = []
    for i, pause in enumerate((False, True)):
        proc, _, link = sitl("--seed", "5", name=f"idle{i}")
        link.hello()
        out = [link.step([0, 0, 0, 0.3], 20_000)]
        if pause:
            assert select.select([link.conn.port], [], [], 5.0)[0], "no idle re-send"
        out += [link.step([0, 0, 0, 0.3], 20_000) for _ in range(5)]
        runs.append(_as_array(out))
        proc.stop()
    np.testing.assert_array_equal(runs[0], runs[1])


def test_straight_flight_at_10_fps_heading_90_ends_east_by_the_expected_distance(sitl):
    u_fps = 10.0
    _, _, link = sitl(params={"SIM_IC_ALT": 50, "SIM_IC_U": u_fps * FT_TO_M, "SIM_IC_TRIM": 1,
                              "SIM_IC_PSI": 90})
    x_ss, u_ss = model.trim(HOVER, u_fps)
    link.hello()
    for _ in range(500):  # 10 s
        link.step(u_ss, 20_000)
    pos = link.last.pos_ned(HOME)
    v_ned = body_to_ned(x_ss[model.S.phi], x_ss[model.S.theta], math.pi / 2) @ \
        (x_ss[:3] * FT_TO_M)
    assert v_ned[1] == pytest.approx(3.048, rel=1e-3)
    np.testing.assert_allclose(pos, [0.0, 0.0, -50.0] + 10.0 * v_ned, atol=0.5)
    assert pos[1] == pytest.approx(30.48, abs=0.5)


def test_a_fault_set_by_parameter_changes_the_dynamics_at_its_time(sitl):
    params = {"SIM_IC_ALT": 50, "SIM_IC_U": 1.0, "SIM_IC_TRIM": 1}
    _, u_ss = model.trim(HOVER, 1.0 / FT_TO_M)
    runs = []
    for i, fault in enumerate((False, True)):
        proc, _, link = sitl("--seed", "3", params=params, name=f"f{i}")
        link.hello()
        if fault:
            assert link.param_set("FLT_XU_VAL", 3.0) == pytest.approx(3.0)
            assert link.param_set("FLT_XU_T", 1.0) == 1.0
            assert link.param_set("FLT_XU_EN", 1) == 1
        states = [link.step(u_ss, 20_000) for _ in range(100)]
        runs.append(_as_array(states))
        proc.stop()
    clean, faulty = runs
    t = clean[:, 0]
    before, after = t <= 1_000_000, t > 1_040_000
    np.testing.assert_array_equal(clean[before], faulty[before])
    diff = np.abs(clean[after, 7:10] - faulty[after, 7:10]).max(axis=1)  # NED velocity
    assert np.all(diff > 0) and diff[-1] > 0.1


def test_starts_on_the_ground_at_home_and_climbs_with_collective(sitl):
    _, _, link = sitl(params={"SIM_NSE_N": 0, "SIM_NSE_E": 0, "SIM_NSE_D": 0})
    s = link.hello()
    assert (s.lat_deg, s.lon_deg, s.alt_m) == pytest.approx(HOME, abs=1e-6)
    for _ in range(50):
        link.step([0, 0, 0, 0], 20_000)
    assert link.last.alt_m == pytest.approx(HOME[2])
    for _ in range(100):
        link.step([0, 0, 0, 0.3], 20_000)
    assert link.last.alt_m > HOME[2] + 2.0


def test_hard_touchdown_is_a_reported_and_latched_crash(sitl):
    _, _, link = sitl(params={"SIM_IC_ALT": 1.0, "SIM_IC_W": 3.0, "SIM_IC_TRIM": 1})
    _, u_ss = model.trim(HOVER, 0, 0, 3.0 / FT_TO_M)
    link.hello()
    for _ in range(100):
        link.step(u_ss, 20_000)
    assert any("CRASH" in t for t in link.statustexts)
    hb = link._recv({"HEARTBEAT"}, timeout_s=5)
    while hb.get_srcComponent() != PLANT_COMPID:
        hb = link._recv({"HEARTBEAT"}, timeout_s=5)
    assert hb.system_status == mavlink.MAV_STATE_FLIGHT_TERMINATION
    alt = link.last.alt_m
    for _ in range(20):
        link.step([0, 0, 0, 1.0], 20_000)
    assert link.last.alt_m == pytest.approx(alt, abs=0.5)  # latched: full collective, no climb


def test_truth_leaves_only_as_sim_state_at_its_rate(sitl):
    _, _, link = sitl(params={"SIM_TRUTH_HZ": 10, "SIM_IC_ALT": 20})
    link.hello()
    truths = []
    for _ in range(50):
        link.step([0, 0, 0, 0], 20_000)
        if link.truth is not None:
            truths.append(link.truth)
            link.truth = None
    assert 9 <= len(truths) <= 11  # 1 s of simulation at 10 Hz
    # the measurement is noisy: it differs from the truth
    assert link.last.euler_rad[0] != truths[-1].roll


def test_parameter_protocol_list_read_set_refuse_and_persist(sitl, tmp_path):
    proc, port, link = sitl()
    link.hello()
    conn = link.conn
    conn.mav.param_request_list_send(1, PLANT_COMPID)
    seen = {}
    while True:
        m = link._recv({"PARAM_VALUE"})
        seen[m.param_index] = m
        if len(seen) == m.param_count:
            break
    names = {m.param_id for m in seen.values()}
    assert {"SIM_RATE_HZ", "FLT_XU_EN", "SIM_NSE_U", "SIM_WIND_TURB"} <= names
    assert sorted(seen) == list(range(len(seen)))
    idx = next(i for i, m in seen.items() if m.param_id == "SIM_SEED")
    conn.mav.param_request_read_send(1, PLANT_COMPID, b"", idx)
    assert link._recv({"PARAM_VALUE"}).param_id == "SIM_SEED"
    # refusals: the answer is the value still held, an explanation, and PARAM_ERROR
    link.statustexts.clear()
    assert link.param_set("SIM_RATE_HZ", 5e6) == 1000
    assert "out of range" in link.wait_statustext("SIM_RATE_HZ")
    assert link.param_set("SIM_NSE_U", float("nan")) == pytest.approx(0.05)
    with pytest.raises(KeyError):
        link.param_set("SIM_NO_SUCH", 1.0)
    # accepted values persist across a restart
    assert link.param_set("SIM_WIND_SPD", 3.5) == 3.5
    proc.stop()
    _, _, link2 = sitl(name="sitl")  # same parameter file
    link2.hello()
    assert link2.param_get("SIM_WIND_SPD") == 3.5
    assert link2.param_get("SIM_RATE_HZ") == 1000


def test_garbage_is_counted_and_dropped_and_the_plant_keeps_running(sitl):
    _, port, link = sitl(params={"SIM_TRUTH_HZ": 50})
    link.hello()
    sock = link.conn.port
    addr = ("127.0.0.1", port)
    rng = np.random.default_rng(2)
    good = mavlink.MAVLink(None, 1, 1).heartbeat_encode(2, 0, 0, 0, 0).pack(
        mavlink.MAVLink(None, 1, 1))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    unknown = bytearray(good)
    unknown[7:10] = struct.pack("<I", 0xFFFFF)[:3]  # an id nobody defines
    datagrams = [rng.bytes(40), bytes(good[:7]), bytes(bad_crc), bytes(unknown), b"\xfd"]
    for d in datagrams:
        sock.sendto(d, addr)
    link.step([0, 0, 0, 0], 20_000)
    for _ in range(3):
        link.step([0, 0, 0, 0], 20_000)
    drops = None
    while drops is None:
        m = link._recv({"NAMED_VALUE_INT"})
        if m.name == "SIM_DROP":
            drops = m.value
    assert drops == len(datagrams)
    assert link.last.t_us == 80_000


def test_non_finite_commands_are_rejected_and_reported(sitl):
    _, _, link = sitl()
    link.hello()
    link.send_controls([float("nan"), 0, 0, 0], True, 20_000)
    s = link._recv({"HIL_STATE_QUATERNION"})
    assert s.time_usec == 0  # not integrated
    assert any("non-finite" in t for t in link.statustexts)
    assert link.step([0, 0, 0, 0], 20_000).t_us == 20_000


def test_real_time_mode_streams_at_the_sensor_rate_in_simulation_time(sitl):
    _, _, link = sitl("--speed", "20", params={"SIM_SENS_HZ": 50}, lockstep=False)
    link.hello()
    times = [link._recv({"HIL_STATE_QUATERNION"}).time_usec for _ in range(40)]
    steps = np.diff(times)
    assert np.all(steps[steps > 0] % 20_000 == 0)
    assert times[-1] > times[0]
