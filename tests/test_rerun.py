"""The flight view: a real short flight recorded headless to .rrd and read back with rerun's own
reader (rerun.chunk.RrdReader, rerun-sdk 0.46). No display needed."""

from __future__ import annotations

import argparse
import collections
import uuid
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from autopilot.lib import rerun_log
from autopilot.lib.rerun_log import FlightLog, RerunMode, parse_mode

RATE_HZ = 50  # CTRL_RATE_HZ default


def test_parse_mode():
    assert parse_mode("off") == RerunMode("off")
    assert parse_mode("spawn") == RerunMode("spawn")
    assert parse_mode("connect") == RerunMode("connect", rerun_log.DEFAULT_URL)
    url = "rerun+http://10.0.0.2:9876/proxy"
    assert parse_mode(f"connect={url}") == RerunMode("connect", url)
    assert parse_mode("save=a/b.rrd") == RerunMode("save", "a/b.rrd")
    assert str(parse_mode("save=x.rrd")) == "save=x.rrd"
    for bad in ("save", "save=", "on", "spawn=1", ""):
        with pytest.raises(ValueError):
            parse_mode(bad)


def test_default_mode_follows_the_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert rerun_log.default_mode(Path("w/heli-sitl.parm")) == RerunMode("save",
                                                                         "w/heli-sitl.rrd")
    monkeypatch.setenv("WAYLAND_DISPLAY", "wayland-0")
    assert rerun_log.default_mode(Path("heli-sitl.parm")) == RerunMode("spawn")


def test_cli_flags():
    ap = argparse.ArgumentParser()
    rerun_log.add_arguments(ap)
    a = ap.parse_args(["--rerun", "save=f.rrd", "--rerun-id", "abc"])
    assert a.rerun == RerunMode("save", "f.rrd") and a.rerun_id == "abc"
    assert ap.parse_args([]).rerun is None  # -> default_mode at start
    with pytest.raises(SystemExit):
        ap.parse_args(["--rerun", "bogus"])


def test_off_is_a_no_op():
    log = FlightLog(RerunMode("off"))
    assert not log.enabled
    log.event("x")
    log.cycle(None, None, None)  # returns before touching its arguments
    log.truth(None)
    log.close()
    assert log.failures == 0


def test_a_failing_sink_never_raises(tmp_path):
    log = FlightLog(RerunMode("save", str(tmp_path / "f.rrd")), role="autopilot",
                    log=lambda s: None)
    assert log.enabled

    class Broken:
        def __getattr__(self, name):
            def fail(*a, **k):
                raise RuntimeError("viewer gone")
            return fail

    log.rec = Broken()
    log.event("lost")
    log.home(0.0, 0.0, 0.0)
    log.close()
    assert log.failures == 3


def _read(path: Path):
    """(recording entries, blueprint count, {entity: rows}, {entity: [sim_time s]}, texts)."""
    import warnings

    import rerun.chunk as rc

    with warnings.catch_warnings():  # a live receiver's file has no footer: a full scan
        warnings.filterwarnings("ignore", message="RRD file has no footer")
        reader = rc.RrdReader(path)
    rows: dict[str, int] = collections.Counter()
    times: dict[str, list] = collections.defaultdict(list)
    texts: dict[str, list] = collections.defaultdict(list)
    for ch in reader.stream():
        if ch.is_static:
            rows.setdefault(ch.entity_path, 0)
            continue
        rows[ch.entity_path] += ch.num_rows
        rb = ch.to_record_batch()
        if rerun_log.TIMELINE in rb.column_names:
            ns = rb.column(rerun_log.TIMELINE).cast(pa.int64()).to_numpy(zero_copy_only=False)
            times[ch.entity_path].extend(ns * 1e-9)
        if "TextLog:text" in rb.column_names:
            for v in rb.column("TextLog:text").to_pylist():
                texts[ch.entity_path].extend(v)
    return reader.recordings(), len(reader.blueprints()), rows, times, texts


@pytest.mark.timeout(240)
def test_a_short_flight_records_one_recording_from_both_processes(tmp_path):
    from gcs_tools import mission_files
    from gcs_tools.procs import launch

    rid = str(uuid.uuid4())
    out = tmp_path / "flight.rrd"
    fly_s = 12.0
    with launch(tmp_path, rerun=f"save={out}", rerun_id=rid) as gs:
        assert gs.processes["rerun_id"] == rid
        items = mission_files.double_circle(*mission_files.DEFAULT_HOME, speed_mps=2.0)
        gs.mission.upload(items)
        gs.action.arm()
        gs.mission.start()
        t0 = gs.telemetry.vehicle_time_s()
        gs.faults.inject("xu", 3.0, at_s=t0 + 4.0)
        gs.wait_message("SYSTEM_TIME", lambda m: m.time_boot_ms * 1e-3 >= t0 + fly_s,
                        timeout_s=120, component=1)  # simulation time, on messages
        assert gs.telemetry.vehicle_time_s() >= t0 + fly_s
    # both processes wrote a part with the same recording id; launch merged them into one
    assert out.exists()
    assert not list(tmp_path.glob("flight.*.rrd")), "parts are removed once merged"
    recs, n_blueprints, rows, times, texts = _read(out)
    assert [(r.recording_id, r.application_id) for r in recs] == [(rid, rerun_log.APP_ID)]
    assert n_blueprints >= 1  # the default layout travels with the recording

    autopilot = ["/world/estimate/vehicle", "/world/estimate/path", "/world/mission",
                 "/world/home", "/ekf/nis", "/mpc/solve_ms", "/mpc/iterations", "/events"]
    autopilot += [f"/timeseries/{a}{s}" for a in "uvwr" for s in ("", "_sp")]
    autopilot += [f"/inputs/{n}" for n in rerun_log.INPUTS]
    autopilot += [f"/estimates/{n}{s}" for n in rerun_log.PARAM_NAMES for s in ("", "_hi", "_lo")]
    plant = ["/world/truth/vehicle", "/world/truth/path", "/events/plant"]
    plant += [f"/plant/inputs/{n}" for n in rerun_log.INPUTS]
    plant += [f"/estimates/{n}_truth" for n in rerun_log.PARAM_NAMES]
    plant += [f"/timeseries/{a}_truth" for a in "uvwr"]
    missing = [p for p in autopilot + plant if p not in rows]
    assert not missing, missing

    # scalars every cycle on the sim_time timeline: rows = span * rate (+1), no gaps
    t = np.sort(np.asarray(times["/estimates/Xu"]))
    span = t[-1] - t[0]
    assert span >= fly_s
    assert abs(rows["/estimates/Xu"] - (span * RATE_HZ + 1)) <= 2
    assert np.allclose(np.diff(t), 1.0 / RATE_HZ, atol=1e-6)
    for p in ("/timeseries/u", "/timeseries/u_sp", "/inputs/d_col", "/ekf/nis", "/mpc/solve_ms"):
        assert rows[p] == rows["/estimates/Xu"], p
    # 3-D at 10 Hz of simulation time, the bounds and the plant's truth parameters too
    for p in ("/world/estimate/vehicle", "/world/truth/vehicle", "/estimates/Xu_truth",
              "/estimates/Xu_hi", "/estimates/Alon_lo"):
        tt = np.asarray(times[p])
        expect = (tt.max() - tt.min()) * rerun_log.POSE_HZ + 1
        assert abs(rows[p] - expect) <= 2, (p, rows[p], expect)

    # the plant's fault at the moment it happens; the truth it logs shows the step
    onset = [s for s in texts["/events/plant"] if s.startswith("fault onset: Xu")]
    assert onset, texts["/events/plant"]
    assert "armed" in texts["/events"]
    assert any(s.startswith("mode AUTO.MISSION") for s in texts["/events"]), texts["/events"]


@pytest.mark.timeout(240)
@pytest.mark.parametrize("viewer", ["gone", "hung"])
def test_the_flight_goes_on_when_the_viewer_is_gone_or_hung(tmp_path, viewer):
    """connect= to a port nobody listens on, or to a TCP peer that accepts and never answers
    (a hung viewer): the mission flies at full lockstep pace and both processes stop cleanly."""
    import socket

    from gcs_tools import mission_files
    from gcs_tools.procs import launch

    with socket.socket() as sink:
        sink.bind(("127.0.0.1", 0))
        port = sink.getsockname()[1]
        if viewer == "hung":
            sink.listen(8)  # the kernel accepts; nobody ever reads or answers
        else:
            sink.close()  # nothing listens there any more
        fly_s = 15.0
        with launch(tmp_path, rerun=f"connect=rerun+http://127.0.0.1:{port}/proxy") as gs:
            procs = gs.processes
            gs.mission.upload(mission_files.double_circle(*mission_files.DEFAULT_HOME,
                                                          speed_mps=2.0))
            gs.action.arm()
            gs.mission.start()
            t0 = gs.telemetry.vehicle_time_s()
            gs.wait_message("SYSTEM_TIME", lambda m: m.time_boot_ms * 1e-3 >= t0 + fly_s,
                            timeout_s=120, component=1)  # simulation time, on messages
            assert gs.telemetry.vehicle_time_s() >= t0 + fly_s
            cur = gs.last("MISSION_CURRENT", component=1)
            assert cur is not None and cur.seq >= 2  # took off and is on its way round
            assert not any("CRASH" in t for _, _, _, t in gs.statustexts)
        for name in ("sitl", "autopilot"):
            p = procs[name]
            assert p.popen.returncode == 0, (name, p.popen.returncode, list(p.lines)[-5:])
            assert any("rerun connect" in line for line in p.lines), list(p.lines)[:5]


@pytest.mark.timeout(240)
def test_connect_streams_both_processes_live_into_one_recording(tmp_path):
    """--rerun connect=URL against rerun's own gRPC receiver (`rerun --port P --save FILE`,
    the viewer's server without a window): what arrives live is one recording holding both
    processes' entities."""
    import re
    import socket
    import sys

    from gcs_tools import mission_files
    from gcs_tools.procs import Proc, launch

    with socket.socket() as probe:  # a free port for the receiver
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    out = tmp_path / "live.rrd"
    rid = str(uuid.uuid4())
    with Proc([sys.executable, "-m", "rerun", "--port", str(port), "--save", str(out)]) as rx:
        rx.wait_for_line(re.compile("Listening for gRPC connections"), timeout_s=60)
        with launch(tmp_path, rerun=f"connect=rerun+http://127.0.0.1:{port}/proxy",
                    rerun_id=rid) as gs:
            gs.mission.upload(mission_files.double_circle(*mission_files.DEFAULT_HOME,
                                                          speed_mps=2.0))
            gs.action.arm()
            gs.mission.start()
            t0 = gs.telemetry.vehicle_time_s()
            gs.wait_message("SYSTEM_TIME", lambda m: m.time_boot_ms * 1e-3 >= t0 + 8.0,
                            timeout_s=120, component=1)  # simulation time, on messages
        # both processes flushed at exit; the receiver writes what it got when stopped
    assert out.exists() and out.stat().st_size > 0
    recs, _, rows, times, texts = _read(out)
    assert [r.recording_id for r in recs] == [rid]
    for p in ("/world/estimate/vehicle", "/world/truth/vehicle", "/estimates/Xu",
              "/estimates/Xu_truth", "/timeseries/u", "/timeseries/u_truth", "/ekf/nis"):
        assert rows.get(p, 0) > 0, (p, sorted(rows))
    t = np.asarray(times["/estimates/Xu"])
    assert t.max() - t.min() >= 8.0
    assert any(s.startswith("mode AUTO.MISSION") for s in texts["/events"]), texts["/events"]
