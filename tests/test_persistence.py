"""Persistence (issue 7): parameter and mission files are written atomically (write, fsync,
rename) with a last good copy beside them (``<file>.bak``, written before every save); a
truncated, garbage, binary or partially written file is reported and set aside, and the last
good copy or the defaults are used -- never a crash, in the library and in both processes."""

from __future__ import annotations

import os

import numpy as np
import pytest

from autopilot import ap_params
from autopilot.lib.atomic import backup_path
from autopilot.lib.params import ParamStore
from autopilot.mission_protocol import MissionServer, home_item
from autopilot.mission_store import MissionStore
from gcs_tools import mission_files
from sitl import sim_params

HOME = (28.0587, -82.4139, 10.0)
SETS = {"SIM_RATE_HZ": 400, "SIM_WIND_SPD": 3.5, "SIM_SEED": 42, "FLT_DLAT_MODE": 2}


def _damages(good: bytes) -> dict[str, bytes]:
    rng = np.random.default_rng(7)
    return {
        "truncated": good[: len(good) // 2],  # a write cut short (a non-atomic writer, a disk)
        "empty": b"",
        "binary": rng.bytes(300),
        "nul-filled": b"\x00" * len(good),  # what some filesystems leave after a power cut
        "garbage-tail": good + rng.bytes(40),
    }


@pytest.fixture
def saved(tmp_path):
    path = tmp_path / "sitl.parm"
    store = ParamStore(sim_params.TABLE, path)
    for name, value in SETS.items():
        assert store.set(name, value).ok
    return path


def test_every_save_is_write_fsync_rename_with_the_last_good_copy_first(tmp_path, monkeypatch):
    path = tmp_path / "p.parm"
    store = ParamStore(sim_params.TABLE, path)
    calls = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: (calls.append("fsync"), real_fsync(fd))[1])
    monkeypatch.setattr(os, "replace", lambda a, b: (calls.append(f"rename {os.path.basename(b)}"),
                                                     real_replace(a, b))[1])
    assert store.set("SIM_WIND_SPD", 2.0).ok
    # each file: data fsynced, renamed over the old one, the directory fsynced; .bak first
    assert calls == ["fsync", "rename p.parm.bak", "fsync", "fsync", "rename p.parm", "fsync"]
    assert path.read_bytes() == backup_path(path).read_bytes()
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_a_write_that_fails_leaves_the_old_file_and_refuses_the_set(saved, monkeypatch):
    good = saved.read_bytes()

    def fail(a, b):
        raise OSError(28, "No space left on device")

    store = ParamStore(sim_params.TABLE, saved)
    monkeypatch.setattr(os, "replace", fail)
    res = store.set("SIM_WIND_SPD", 9.0)
    assert not res.ok and "No space" in res.reason and store["SIM_WIND_SPD"] == 3.5
    assert saved.read_bytes() == good
    assert not [p for p in saved.parent.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.parametrize("kind", list(_damages(b"x" * 100)))
def test_a_damaged_parameter_file_falls_back_on_the_last_good_copy(saved, kind):
    bad = _damages(saved.read_bytes())[kind]
    saved.write_bytes(bad)
    store = ParamStore(sim_params.TABLE, saved)  # never raises
    assert {n: store[n] for n in SETS} == SETS  # every value: from the file or the copy
    assert any("last good copy" in w for w in store.load_warnings), store.load_warnings
    assert saved.with_name("sitl.parm.corrupt").read_bytes() == bad  # kept to look at
    assert store.set("SIM_SPEEDUP", 2.0).ok  # and it works on: the file is whole again
    again = ParamStore(sim_params.TABLE, saved)
    assert again.load_warnings == [] and again["SIM_WIND_SPD"] == 3.5


def test_without_a_sound_copy_the_defaults_are_used_and_said(saved):
    saved.write_bytes(b"SIM_WIND_SPD 3.5\nSIM_RATE_H")  # truncated
    backup_path(saved).write_bytes(b"\xff\xfe\x00garbage")
    store = ParamStore(sim_params.TABLE, saved)
    assert store["SIM_WIND_SPD"] == 3.5  # what the file still gives
    assert store["SIM_RATE_HZ"] == sim_params.TABLE["SIM_RATE_HZ"].default
    assert any("damaged too" in w for w in store.load_warnings)
    backup_path(saved).unlink()
    store = ParamStore(sim_params.TABLE, saved)
    assert any("no last good copy" in w for w in store.load_warnings)


# -- missions ----------------------------------------------------------------------------------


@pytest.fixture
def mission_path(tmp_path):
    path = tmp_path / "m.waypoints"
    items = [home_item(*HOME), *mission_files.double_circle(*HOME, speed_mps=2.0)[1:]]
    MissionStore(path).save(items)
    return path, items


def test_mission_saves_keep_a_last_good_copy(mission_path):
    path, _ = mission_path
    assert backup_path(path).read_bytes() == path.read_bytes()


@pytest.mark.parametrize("kind", list(_damages(b"x" * 100)))
def test_a_damaged_mission_file_is_replaced_by_the_last_good_copy(mission_path, kind):
    path, items = mission_path
    good = path.read_bytes()
    bad = _damages(good)[kind]
    path.write_bytes(bad)
    server = MissionServer(mavlink_obj(), path, HOME)  # never raises
    assert len(server.items) == len(items)
    assert [(i.command, i.x, i.y) for i in server.items[1:]] == \
        [(i.command, i.x, i.y) for i in items[1:]]
    assert any(".bak is used" in w for w in server.load_warnings), server.load_warnings
    assert path.read_bytes() == good  # restored
    assert path.with_name("m.waypoints.corrupt").read_bytes() == bad


def test_a_damaged_mission_without_a_sound_copy_starts_empty(mission_path):
    path, _ = mission_path
    path.write_bytes(path.read_bytes()[:50])
    backup_path(path).write_bytes(b"QGC WPL 110\n0\t1\t0\t16")  # truncated too
    server = MissionServer(mavlink_obj(), path, HOME)
    assert server.items == [home_item(*HOME)]
    assert any("damaged too" in w for w in server.load_warnings)


def mavlink_obj():
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    return mavlink.MAVLink(None, 1, 1)


# -- the processes -------------------------------------------------------------------------------


def test_both_processes_start_on_damaged_files_report_them_and_answer(stack, tmp_path):
    """heli-sitl and heli-autopilot started on truncated / binary files: they start, say so on
    stderr and by STATUSTEXT, answer with the last good values (or the defaults), hand out the
    last good mission, and fly."""
    sitl_parm, ap_parm = tmp_path / "sitl.parm", tmp_path / "ap.parm"
    mission = tmp_path / "ap.mission.waypoints"  # the autopilot's default, beside its params
    ParamStore(sim_params.TABLE, sitl_parm).set("SIM_WIND_SPD", 1.5)
    ap = ParamStore(ap_params.TABLE, ap_parm)
    ap.set("WPNAV_SPEED", 3.5)
    ap.set("FS_GCS_TIMEOUT", 9.0)
    items = mission_files.double_circle(*HOME, speed_mps=2.0)
    MissionStore(mission).save([home_item(*HOME), *items[1:]])
    sitl_parm.write_bytes(np.random.default_rng(3).bytes(200))  # garbage, with a good .bak
    ap_parm.write_bytes(ap_parm.read_bytes()[:-12])  # cut inside the last line
    mission.write_bytes(mission.read_bytes()[:-30])
    s = stack()  # the fixture's files are these (it writes none when given no params)
    gcs = s.gcs
    # told at start (so before now, most likely: the ground station keeps what it heard)
    for comp, what in ((25, "SIM: parameter file damaged"), (1, "parameter file damaged"),
                       (1, "mission file damaged")):
        if not any(c == comp and t.startswith(what) for _, _, c, t in gcs.statustexts):
            gcs.wait_message("STATUSTEXT", lambda m, w=what: m.text.startswith(w),
                             timeout_s=10, component=comp)
    assert any("sitl.parm" in line and "last good copy" in line for line in s.sitl.lines)
    assert any("ap.parm" in line and "last good copy" in line for line in s.autopilot.lines)
    assert gcs.param.get("SIM_WIND_SPD", component=25) == 1.5
    assert gcs.param.get("WPNAV_SPEED") == 3.5
    assert gcs.param.get("FS_GCS_TIMEOUT") == 9.0
    assert len(gcs.mission.download()) == len(items)
    gcs.action.arm()
    gcs.action.disarm()


# -- a mission survives a restart exactly as accepted (issue 17 part 6) ------------------------

def _fields(items):
    """Every field of each item as MISSION_ITEM_INT carries it (float32; NaN comparable)."""
    def f(v):
        return "nan" if v != v else float(np.float32(v))
    return [(it.seq, it.frame, it.command, f(it.param1), f(it.param2), f(it.param3),
             f(it.param4), it.x, it.y, f(it.z), it.autocontinue) for it in items]


def _px4_mission():
    """PX4's numbering (MAVSDK, QGC for a non-ArduPilot vehicle): seq 0 is a real item, here a
    waypoint at 0 m over home; 3 items, nothing of home on the wire."""
    from autopilot.lib.geodesy import deg_to_e7
    from autopilot.mission import CMD_LAND, CMD_WAYPOINT, FRAME_RELATIVE_ALT, MissionItem

    lat, lon = deg_to_e7(HOME[0]), deg_to_e7(HOME[1])
    return [MissionItem(0, FRAME_RELATIVE_ALT, CMD_WAYPOINT, param2=0.75, x=lat, y=lon, z=0.0),
            MissionItem(1, FRAME_RELATIVE_ALT, CMD_WAYPOINT, param1=1.25, x=lat + 450, y=lon,
                        z=6.5),
            MissionItem(2, FRAME_RELATIVE_ALT, CMD_LAND, x=lat, y=lon, z=0.0)]


def test_a_px4_numbered_mission_reloads_item_for_item(tmp_path):
    """In process: the file written for a PX4-numbered upload gives the same mission back to a
    new server (3 items on the wire, not 4), and an ArduPilot-numbered one stays ArduPilot's."""
    from tests.test_mission_protocol import Gcs

    path = tmp_path / "m.waypoints"
    for items, px4 in ((_px4_mission(), True),
                       ([home_item(*HOME), *mission_files.double_circle(*HOME)[1:6]], False)):
        first = MissionServer(mavlink_obj(), path, HOME)
        ack, _ = Gcs(first).upload(items)
        assert ack.type == 0 and first.px4_style is px4
        accepted = Gcs(first).download()
        again = MissionServer(mavlink_obj(), path, HOME)  # the restart
        assert again.load_warnings == [] and again.px4_style is px4
        assert _fields(Gcs(again).download()) == _fields(accepted)
        assert len(accepted) == (3 if px4 else 6)
        assert _fields(accepted) == _fields(items if px4 else [home_item(*HOME), *items[1:]])


def test_killed_right_after_mission_ack_the_mission_comes_back_as_accepted(stack):
    """heli-autopilot killed (SIGKILL) the moment MISSION_ACK arrives, restarted, three rounds
    alternating the numberings: every download equals the mission accepted, item for item."""
    import signal

    s = stack()
    gcs = s.gcs
    ardu = [home_item(*HOME), *mission_files.double_circle(*HOME)[1:5]]
    for items in (_px4_mission(), ardu, _px4_mission()):
        gcs.mission.upload(items)  # returns on MISSION_ACK ACCEPTED
        os.killpg(s.autopilot.popen.pid, signal.SIGKILL)
        s.autopilot.stop()
        s.start_autopilot()
        got = gcs.mission.download()
        assert len(got) == len(items)
        if items is ardu:  # ArduPilot's seq 0 is the vehicle's home, learnt from the plant's
            assert _fields(got)[1:] == _fields(items)[1:]  # fixes: a noise's width from ours
            assert abs(got[0].x - items[0].x) < 30 and abs(got[0].y - items[0].y) < 30  # 3 m
        else:
            assert _fields(got) == _fields(items)
