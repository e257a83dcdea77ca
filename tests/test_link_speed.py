"""The link's faster pieces, each pinned to what it replaced or to the behaviour it must keep.

- plain-float rotations (autopilot.lib.frames: ``ned_to_body``, ``body_to_ned_vec``,
  ``euler_angles``) against the rotation matrix and the array form;
- the vehicle's caches (the streams' intervals, the FENCE_ parameters): a parameter or a
  SET_MESSAGE_INTERVAL set in flight still takes effect at the next cycle. The plant server
  and the Vehicle run in this process over real loopback UDP, stepped in turn (lockstep).
"""

from __future__ import annotations

import math
import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import ap_params
from autopilot.lib.frames import (
    body_to_ned,
    body_to_ned_vec,
    euler_angles,
    euler_from_quaternion,
    ned_to_body,
    quaternion_from_euler,
)
from autopilot.lib.mavlink import wire
from autopilot.lib.params import ParamStore
from autopilot.vehicle import Vehicle
from sitl import sim_params
from sitl.server import PlantServer


def test_plain_float_rotations_are_the_matrix_products():
    rng = np.random.default_rng(14)
    for _ in range(200):
        ang = rng.uniform(-math.pi, math.pi, 3) * (1.0, 0.5, 1.0)
        vec = rng.normal(scale=20.0, size=3)
        R = body_to_ned(*ang)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        np.testing.assert_allclose(ned_to_body(*ang, *vec), R.T @ vec, rtol=0, atol=1e-12)
        np.testing.assert_allclose(body_to_ned_vec(*ang, *vec), R @ vec, rtol=0, atol=1e-12)
        q = quaternion_from_euler(*ang)
        assert euler_angles(q) == tuple(euler_from_quaternion(q))
        np.testing.assert_allclose(euler_angles(q), ang, atol=1e-9)


class _Lockstep:
    """A PlantServer and a Vehicle over loopback UDP, stepped in turn; a GCS socket counts
    what the vehicle streams."""

    def __init__(self, tmp_path, **ap) -> None:
        self.srv = PlantServer(ParamStore(sim_params.TABLE, None), bind=("127.0.0.1", 0),
                               lockstep=True, log=lambda s: None)
        self.gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs.bind(("127.0.0.1", 0))
        self.gcs.setblocking(False)
        store = ParamStore(ap_params.TABLE, None)
        for k, val in ap.items():
            store.set(k, val)
        self.v = Vehicle(store, plant=self.srv.link.address,
                         gcs_urls=(f"udpout:127.0.0.1:{self.gcs.getsockname()[1]}",),
                         lockstep=True, mission_path=tmp_path / "m.waypoints",
                         log=lambda s: None)
        self.v._housekeeping()  # its heartbeat: the plant takes it for its peer

    def step(self, n: int = 1) -> list:
        """n lockstep exchanges; the messages the GCS socket received meanwhile."""
        got = []
        for _ in range(n):
            t0 = self.v.t_us
            while self.v.t_us == t0:  # the plant answers before the vehicle reads on
                for m, a in self.srv.link.recv(timeout_s=1.0):
                    self.srv.handle(m, a)
                for m, a in self.v.plant.recv(timeout_s=1.0):
                    if (a[0], a[1]) == self.v._plant_peer:
                        self.v._from_plant(m)
            while True:
                try:
                    data, _ = self.gcs.recvfrom(65535)
                except BlockingIOError:
                    break
                got += wire.decode_datagram(data) or []
        return got

    def close(self) -> None:
        self.v.plant.close()
        for g in self.v.gcs:
            g.link.close()
        self.srv.link.close()
        self.gcs.close()


@pytest.fixture
def lockstep(tmp_path):
    made = []

    def make(**ap):
        made.append(_Lockstep(tmp_path, **ap))
        return made[-1]

    yield make
    for ls in made:
        ls.close()


def _count(msgs, name: str) -> int:
    return sum(m.get_type() == name for m in msgs)


def test_stream_rates_set_in_flight_take_effect_at_once(lockstep):
    ls = lockstep()
    ls.step(60)  # 1.2 s: every stream has started
    assert _count(ls.step(50), "ATTITUDE") == 10  # MAV_RATE_ATT 10 Hz, 1 s
    assert ls.v.store.set("MAV_RATE_ATT", 25.0).ok
    assert _count(ls.step(50), "ATTITUDE") == 25
    ok, _ = ls.v._set_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, -1)  # SET_MESSAGE_INTERVAL off
    assert ok
    assert _count(ls.step(50), "ATTITUDE") == 0
    ls.v._set_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 0)  # back to MAV_RATE_ATT
    assert _count(ls.step(50), "ATTITUDE") == 25


def test_a_fence_parameter_set_in_flight_takes_effect_at_the_next_cycle(lockstep):
    ls = lockstep(FENCE_ALT_MAX=5.0, FENCE_TYPE=1, FENCE_ACTION=0)
    ls.step(60)  # home learnt
    assert ls.v.arm(True, force=True)[0]
    assert ls.v.takeoff(10.0)[0]
    for _ in range(40):  # climbing through 5 m with the fence off: no breach
        ls.step(25)
        if -ls.v.meas.pos_ned_m[2] > 6.0:
            break
    assert -ls.v.meas.pos_ned_m[2] > 6.0
    assert ls.v.commander.fence_breached == ()
    assert ls.v.store.set("FENCE_ENABLE", 1).ok
    ls.step(1)
    assert ls.v.commander.fence_breached == ("altitude",)


def test_a_link_that_blocks_on_receive_reads_one_datagram_a_call_and_times_out_empty():
    from autopilot.lib.mavlink.udp import MavUdp

    rx = MavUdp(("127.0.0.1", 0), 1, 25)
    tx = MavUdp(("127.0.0.1", 0), 1, 1)
    try:
        assert rx.block_on_receive(0.05)
        assert rx.recv_next() == []  # nothing came: back after the kernel's timeout
        for k in range(2):
            tx.send(tx.mav.heartbeat_encode(mavlink.MAV_TYPE_HELICOPTER,
                                            mavlink.MAV_AUTOPILOT_GENERIC, 0, k, 0), rx.address)
        rx.sock.sendto(b"\xfd garbage", rx.address)
        first, second = rx.recv_next(), rx.recv_next()
        assert [m.custom_mode for m, _ in first + second] == [0, 1]  # one datagram each
        assert first[0][1] == tx.address
        assert rx.recv_next() == [] and rx.stats.dropped == 1  # the garbage: counted, dropped
        assert rx.recv() == []  # the draining receive does not wait on a blocking socket
        rx.send(rx.mav.heartbeat_encode(0, 0, 0, 0, 0), tx.address)  # sends still go out
        assert [m.get_type() for m, _ in tx.recv(timeout_s=5.0)] == ["HEARTBEAT"]
    finally:
        rx.close()
        tx.close()
