"""The ground station's receive path (GroundStation._receive): clean UDP datagrams decoded by the
precomputed layouts, everything else by pymavlink's parser, the same messages either way.

A GroundStation listens on loopback (udpin, port 0); a plain socket sends it datagrams: several
frames in one, garbage, a bad CRC, a frame split over two datagrams, MAVLink 1. What it keeps
(the last message per type and source, STATUSTEXT, NAMED_VALUE_FLOAT) is what it was sent.
"""

from __future__ import annotations

import socket
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_tools.gcs import GroundStation


def _frames(sysid: int, compid: int, *msgs) -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return [m.pack(mav) for m in msgs]


def test_clean_odd_and_split_datagrams_all_arrive_as_pymavlink_parses_them():
    with GroundStation("udpin:127.0.0.1:0", heartbeat=False) as gs:
        addr = ("127.0.0.1", gs.conn.port.getsockname()[1])
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            with gs.subscribe(["ATTITUDE", "STATUSTEXT", "NAMED_VALUE_FLOAT",
                               "SYSTEM_TIME"]) as w:
                att = mavlink.MAVLink_attitude_message(1234, 0.1, -0.2, 3.0, 0.01, 0.02, 0.03)
                text = mavlink.MAVLink_statustext_message(4, b"FAULT Xu: 0.5")
                nvf = mavlink.MAVLink_named_value_float_message(1234, b"XU_EST", -0.25)
                # three frames in one datagram (the fast path)
                tx.sendto(b"".join(_frames(7, 1, att, text, nvf)), addr)
                # garbage, then a frame with a bad CRC: nothing, and nothing breaks
                tx.sendto(b"\x00garbage\xfe\x01", addr)
                bad = bytearray(_frames(7, 1, att)[0])
                bad[-1] ^= 0xFF
                tx.sendto(bytes(bad), addr)
                # one frame split over two datagrams (pymavlink's stream parser joins them)
                st = _frames(7, 1, mavlink.MAVLink_system_time_message(99, 5678))[0]
                tx.sendto(st[:7], addr)
                tx.sendto(st[7:], addr)
                got = [w.get(10.0) for _ in range(4)]
            assert [m.get_type() for m in got] == ["ATTITUDE", "STATUSTEXT",
                                                   "NAMED_VALUE_FLOAT", "SYSTEM_TIME"]
            a = got[0]
            assert (a.time_boot_ms, a.yaw, a.get_srcSystem(), a.get_srcComponent()) == \
                (1234, att.yaw, 7, 1)
            assert a.get_msgbuf() == _frames(7, 1, att)[0]
            assert got[3].time_unix_usec == 99 and got[3].time_boot_ms == 5678
            assert gs.last("ATTITUDE", system=7, component=1) is a
            assert gs.statustexts[-1][1:] == (7, 1, "FAULT Xu: 0.5")
            assert gs.vehicle(7).named_values[(1, "XU_EST")] == -0.25  # system 7, component 1
            # the slow path's stream is finished: a clean datagram decodes again
            with gs.subscribe(["HEARTBEAT"]) as w:
                tx.sendto(_frames(7, 1, mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_HELICOPTER, 0, 0, 0, 0, 3))[0], addr)
                hb = w.get(10.0)
            assert hb is not None and hb.type == mavlink.MAV_TYPE_HELICOPTER
            # the vehicle's HEARTBEAT reached pymavlink's bookkeeping as recv_match leaves it
            assert gs.conn.sysid_state[7].mav_type == mavlink.MAV_TYPE_HELICOPTER
            # and a udpin link answers whoever spoke last
            assert tx.getsockname()[1] in {c[1] for c in gs.conn.clients}
        finally:
            tx.close()


def test_a_message_in_flight_while_the_recording_stops_is_dropped_not_an_error(tmp_path):
    # The I/O thread takes the recording, then writes outside the state lock; stop() may close
    # the file in between. That write must neither raise (it would end the I/O thread) nor
    # write into a closed file; what was written before stays a whole tlog.
    from pymavlink import mavutil

    with GroundStation("udpin:127.0.0.1:0", heartbeat=False) as gs:
        rec = gs.telemetry.record(tmp_path / "x.tlog")
        hb = mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)
        _frames(1, 1, hb)  # packs hb (get_msgbuf needs a packed message)
        rec.write(hb)
        rec.stop()
        rec.write(hb)  # the late one, as the I/O thread would after taking rec
        assert rec.count == 1
    log = mavutil.mavlink_connection(str(tmp_path / "x.tlog"))
    assert log.recv_match(type="HEARTBEAT").type == 2
    assert log.recv_match(type="HEARTBEAT") is None


def test_the_udp_link_has_room_for_a_fleets_bursts():
    # three lockstep vehicles stream into one port; the kernel's default 208 KB (about 270
    # small datagrams) overflowed while the I/O thread waited for the CPU on a loaded machine
    # (an unprivileged process gets at most net.core.rmem_max; Linux reports twice what it set)
    cap = int(Path("/proc/sys/net/core/rmem_max").read_text())
    with GroundStation("udpin:127.0.0.1:0", heartbeat=False) as gs:
        assert gs.conn.port.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) >= \
            2 * min(1 << 22, cap)
