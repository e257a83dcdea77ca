"""``heli-gcs view``: a .tlog replayed into the flight view (gcs_tools.view), read back with
rerun's own reader. The tlogs here are written record by record as MAVProxy writes them (a
big-endian microsecond timestamp, then the MAVLink frame pymavlink packs); the interop tests
replay the tlog MAVProxy itself wrote during a flight."""

from __future__ import annotations

import collections
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib import rerun_log
from autopilot.lib.geodesy import lat_lon_e7
from autopilot.lib.mavlink import modes
from gcs_tools import mission_files, view
from gcs_tools.cli import main as gcs_main

HOME = mission_files.DEFAULT_HOME
# what a live flight's autopilot logs that its telemetry carries (tests/test_rerun.py flies one)
TELEMETRY_PATHS = (
    ["/world/estimate/vehicle", "/world/estimate/path", "/world/mission", "/world/home",
     "/ekf/nis", "/events"]
    + [f"/timeseries/{a}" for a in rerun_log.AXES]
    + [f"/estimates/{n}{s}" for n in rerun_log.PARAM_NAMES for s in ("", "_hi", "_lo")])


def read_paths(path: Path) -> tuple[dict[str, int], dict[str, list[str]], int]:
    """({entity: temporal rows}, {entity: texts}, blueprints) of an .rrd."""
    import rerun.chunk as rc

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="RRD file has no footer")
        reader = rc.RrdReader(path)
    rows: dict[str, int] = collections.Counter()
    texts: dict[str, list[str]] = collections.defaultdict(list)
    for ch in reader.stream():
        rows[ch.entity_path] += 0 if ch.is_static else ch.num_rows
        rb = ch.to_record_batch()
        if "TextLog:text" in rb.column_names:
            for v in rb.column("TextLog:text").to_pylist():
                texts[ch.entity_path].extend(v)
    return rows, texts, len(reader.blueprints())


def synthetic_flight(seconds: float = 6.0) -> list[bytes]:
    """The records of a short flight as the vehicle streams it (20 Hz): heartbeats, attitude,
    positions, home, estimates, a status text, and the mission downloaded (ArduPilot-style,
    home at seq 0)."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    out: list[bytes] = []

    def rec(t_s: float, msg, sender=mav) -> None:
        out.append(struct.pack(">Q", int(1.7e15 + t_s * 1e6)) + msg.pack(sender))

    rec(0.0, mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                               0, 0, 0, 3), gcs)
    items = mission_files.double_circle(*HOME, speed_mps=2.0)
    rec(0.0, mavlink.MAVLink_mission_count_message(255, 190, len(items), 0))
    for it in items:
        rec(0.0, it.to_msg(255, 190))
    mode = modes.encode("AUTO.MISSION")
    for k in range(int(seconds * 20)):
        t = k / 20.0
        ms = int(t * 1000)
        if k % 20 == 0:
            rec(t, mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_HELICOPTER, mavlink.MAV_AUTOPILOT_GENERIC,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                mode, mavlink.MAV_STATE_ACTIVE, 3))
            rec(t, mavlink.MAVLink_home_position_message(
                *lat_lon_e7(HOME[0], HOME[1]), int(HOME[2] * 1000), 0, 0, 0, [1, 0, 0, 0],
                0, 0, 0))
        rec(t, mavlink.MAVLink_attitude_message(ms, 0.01, -0.02, 0.3 * t, 0.0, 0.0, 0.3))
        rec(t, mavlink.MAVLink_local_position_ned_message(ms, 1.0 * t, 0.5 * t, -1.5 * t,
                                                          1.0, 0.5, -1.5))
        if k % 5 == 0:
            for key, v, sd in (("XU", -0.05, 0.1), ("ZCOL", -45.8, 0.9), ("NCOL", 3.0, 0.07),
                               ("AC", 0.64, 0.1), ("ALON", 0.1, 0.007)):
                rec(t, mavlink.MAVLink_named_value_float_message(ms, f"{key}_EST".encode(), v))
                rec(t, mavlink.MAVLink_named_value_float_message(ms, f"{key}_SD".encode(), sd))
            rec(t, mavlink.MAVLink_named_value_float_message(ms, b"EKF_NIS", 7.5))
        if k == 30:
            rec(t, mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_CRITICAL,
                                                      b"FAULT Xu: 1 (nominal -0.05)"))
    return out


def test_a_tlog_replays_onto_the_live_flights_entity_paths(tmp_path):
    tlog = tmp_path / "flight.tlog"
    tlog.write_bytes(b"".join(synthetic_flight()))
    out = tmp_path / "flight.rrd"
    s = view.replay(tlog, out)
    assert s.vehicle == (1, 1)  # the helicopter, not the ground station's heartbeat
    assert s.mission_items == len(mission_files.double_circle(*HOME, speed_mps=2.0))
    assert not s.truncated and s.span_s == pytest.approx(5.95)
    rows, texts, n_blueprints = read_paths(out)
    missing = [p for p in TELEMETRY_PATHS if p not in rows]
    assert not missing, missing
    assert n_blueprints >= 2  # the layout, then the layout framing the mission
    assert rows["/timeseries/u"] == 120  # every LOCAL_POSITION_NED
    assert rows["/estimates/Xu"] == rows["/estimates/Xu_hi"] == 24
    assert "FAULT Xu: 1 (nominal -0.05)" in texts["/events"]
    assert any(t.startswith("mode AUTO.MISSION, armed") for t in texts["/events"])


def test_a_truncated_tlog_replays_up_to_its_last_whole_message(tmp_path):
    records = synthetic_flight()
    whole = b"".join(records)
    tlog = tmp_path / "cut.tlog"
    tlog.write_bytes(whole[:len(whole) - len(records[-1]) // 2])  # the last record cut in two
    s = view.replay(tlog, tmp_path / "cut.rrd")
    assert s.truncated and s.messages == len(records) - 1
    assert "cut short" in s.text()
    rows, _, _ = read_paths(tmp_path / "cut.rrd")
    assert "/world/mission" in rows


def test_the_command_warns_of_a_truncated_tlog_and_replays_it(tmp_path, capsys):
    whole = b"".join(synthetic_flight(2.0))
    tlog = tmp_path / "cut.tlog"
    tlog.write_bytes(whole[:-5])
    assert gcs_main(["view", str(tlog), "--no-viewer"]) == 0
    out = capsys.readouterr()
    assert "ends inside a record" in out.err and (tmp_path / "cut.rrd").exists()


@pytest.mark.parametrize("content", ["random", "empty", "text"])
def test_not_a_tlog_is_refused_and_nothing_is_written(tmp_path, content, capsys):
    rng = np.random.default_rng(17)
    data = {"random": rng.integers(0, 256, 4096, dtype=np.uint8).tobytes(), "empty": b"",
            "text": b"QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t28.0\t-82.4\t10\t1\n" * 20}[content]
    bad = tmp_path / "bad.tlog"
    bad.write_bytes(data)
    with pytest.raises(view.TlogError, match="not a MAVLink telemetry log"):
        view.replay(bad, tmp_path / "bad.rrd")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.tlog"]
    assert gcs_main(["view", str(bad), "--no-viewer"]) == 2
    assert "not a MAVLink telemetry log" in capsys.readouterr().err
    assert gcs_main(["view", str(tmp_path / "missing.tlog"), "--no-viewer"]) == 2
    assert "no such file" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.tlog"]


def test_the_eye_frames_home_and_the_mission():
    pts = np.array([[0.0, 0.0, 0.0], [40.0, 0.0, -10.0], [40.0, 30.0, -20.0]])
    eye = rerun_log.mission_eye(pts)
    mid = np.array(eye["look_target"])
    assert np.allclose(mid, [20.0, 15.0, -10.0])
    pos = np.array(eye["position"])
    assert pos[0] < 0 and pos[1] < 0 and pos[2] < -20  # south-west of it, above it (z down)
    # far enough that the box around the points is inside a 60-degree cone from the eye
    d = mid - pos
    for p in pts:
        v = p - pos
        assert np.degrees(np.arccos(v @ d / np.linalg.norm(v) / np.linalg.norm(d))) < 30
