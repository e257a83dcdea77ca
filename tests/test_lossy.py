"""Lossy links: ``heli-gcs relay`` (a real process, real UDP on loopback) between the ground
station and the autopilot, or between the autopilot and the plant.

- 20 % loss each way on the GCS link (plus duplicates, reordering, delay), real time: the
  mission upload and a parameter set succeed through the protocols' retries, and the mission
  read back is the one sent.
- 5 % loss each way on the plant link, real time: the full double circle is flown and landed.

Plus the relay's pure decision core (seeded: the same seed, the same fates).
"""

from __future__ import annotations

import contextlib
import json
import re
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_tools import mission_files
from gcs_tools.gcs import GroundStation
from gcs_tools.procs import Proc, start_sitl
from gcs_tools.relay import Channel, LinkImpairment

HOME = (28.0587, -82.4139, 10.0)
AHRS = 1 << 21
_LISTEN = re.compile(r"listening on ([\d.]+):(\d+)")


def _fields(it) -> tuple:
    """Every field of an item as a number (NaN as None: 'unused', as uploaded)."""
    return tuple(None if v != v else round(float(v), 4) for v in (
        it.seq, it.frame, it.command, it.autocontinue, *it.params, it.x, it.y, it.z))


@contextlib.contextmanager
def lossy_stack(tmp_path, gcs_link: dict | None = None, plant_link: dict | None = None,
                speed: float | None = None, seed: int = 1, ap_args: tuple[str, ...] = ()):
    """Plant + autopilot (lockstep, or real time at ``speed``; more flags in ``ap_args``) + a
    GroundStation, with a ``heli-gcs relay`` process on the GCS link and/or the plant link
    (its flags as a dict). Yields a namespace (gcs, autopilot, sitl, relays, stats()); all
    stopped at the end."""
    with contextlib.ExitStack() as stack:
        relays: dict[str, tuple[Proc, object]] = {}

        def relay(name: str, to_port: int, flags: dict) -> int:
            stats = tmp_path / f"relay-{name}.json"
            argv = [sys.executable, "-m", "gcs_tools.cli", "relay", "--listen", "0",
                    "--to", f"127.0.0.1:{to_port}", "--seed", str(seed), "--stats", str(stats)]
            for k, v in flags.items():
                argv += [f"--{k.replace('_', '-')}", str(v)]
            p = Proc(argv)
            stack.callback(p.stop)
            port = int(p.wait_for_line(_LISTEN).group(2))
            relays[name] = (p, stats)
            return port

        gs = GroundStation("udpin:127.0.0.1:0")
        stack.callback(gs.close)
        gport = gs.conn.port.getsockname()[1]
        mode = ["--lockstep"] if speed is None else ["--speed", str(speed)]
        sitl, pport = start_sitl(*mode, params=tmp_path / "sitl.parm")
        stack.callback(sitl.stop)
        if gcs_link is not None:
            gport = relay("gcs", gport, gcs_link)
        if plant_link is not None:
            pport = relay("plant", pport, plant_link)
        ap = Proc([sys.executable, "-m", "autopilot.cli", *(["--lockstep"] if speed is None
                                                           else []),
                   "--rerun", "off", "--plant", f"127.0.0.1:{pport}",
                   "--gcs", f"udpout:127.0.0.1:{gport}", "--params", str(tmp_path / "ap.parm"),
                   *ap_args])
        stack.callback(ap.stop)
        ap.wait_for_line(re.compile("ready"))
        gs.wait_vehicle(timeout_s=30)
        gs.wait_message("SYS_STATUS", lambda m: m.onboard_control_sensors_health & AHRS,
                        timeout_s=60, component=1)

        def stats(name: str) -> dict:
            """Stop that relay (it writes its counts on exit) and read them."""
            p, path = relays[name]
            p.stop()
            return json.loads(path.read_text())

        yield SimpleNamespace(gcs=gs, autopilot=ap, sitl=sitl, stats=stats)


# The lossy GCS link's exchanges wait out each lost datagram: about 30 of the 52-item mission's
# steps up and as many down at 20 % loss each way. At both ends' default timeouts (0.5 s; 1 s for
# a parameter) that was 33 wall seconds of a 41 s test; here both ends retry after 0.1 s (the
# vehicle's --mission-timeout, the ground station's timeout_s), with as many tries for the same
# 8 s of silence before giving up: the same retries, a fifth of the wait. Loopback answers in
# milliseconds, so an early retry only adds a duplicate, which both ends must handle anyway.
RETRY_S = 0.1
RETRIES = 80  # 8 s of silence


def test_mission_upload_and_parameter_set_survive_20_percent_loss_on_the_gcs_link(tmp_path):
    impair = {"loss": 0.2, "dup": 0.01, "reorder": 0.05, "delay_ms": 5}
    # in real time: the vehicle stays on the ground while both ends wait out the lost datagrams,
    # and in lockstep it would run the simulation flat out meanwhile (22 CPU s here, against a
    # few in real time)
    retry = {"timeout_s": RETRY_S, "retries": RETRIES}
    with lossy_stack(tmp_path, gcs_link=impair, speed=1.0, seed=7,
                     ap_args=("--mission-timeout", str(RETRY_S))) as s:
        gs = s.gcs
        items = mission_files.double_circle(*HOME, speed_mps=2.0)
        gs.mission.upload(items, **retry)
        back = gs.mission.download(**retry)
        assert len(back) == len(items)
        assert [_fields(i) for i in back[1:]] == [_fields(i) for i in items[1:]]  # 0 is home
        assert gs.param.set("WPNAV_SPEED", 1.5, **retry) == 1.5
        assert gs.param.get("WPNAV_SPEED", **retry) == 1.5
        assert gs.param.set("SIM_WIND_SPD", 0.5, component=25, **retry) == 0.5  # the plant's
        assert gs.param.get("SIM_WIND_SPD", component=25, **retry) == 0.5
        resends = dict(gs.resends)
        st = s.stats("gcs")
    # the loss really happened, both ways, at about the rate asked for ...
    for way in ("up", "down"):
        d = st[way]
        assert d["received"] > 100
        assert 0.12 < d["dropped"] / d["received"] < 0.28, st
        assert d["forwarded"] > 0 and d["reordered"] > 0
    # ... and the protocols recovered by retrying (the ground station's re-sends counted)
    assert sum(resends.values()) > 0, resends


@pytest.mark.xdist_group("realtime")
def test_double_circle_in_real_time_with_5_percent_loss_on_the_plant_link(tmp_path):
    impair = {"loss": 0.05}
    with lossy_stack(tmp_path, plant_link=impair, speed=REALTIME_SPEED, seed=3) as s:
        gs = s.gcs
        items = mission_files.double_circle(*HOME, speed_mps=2.0)  # the full double circle
        gs.mission.upload(items)
        gs.action.arm()
        gs.mission.start()
        def no_crash(seq, dist):  # noqa: ARG001 - fail at once, not at the timeout
            texts = [t for _, _, _, t in gs.statustexts]
            assert not any("CRASH" in t for t in texts), texts

        gs.mission.wait_complete(timeout_s=400, progress=no_crash)
        assert gs.last("MISSION_ITEM_REACHED", component=1).seq == len(items) - 1
        assert gs.last("EXTENDED_SYS_STATE", component=1).landed_state == \
            mavlink.MAV_LANDED_STATE_ON_GROUND
        texts = [t for _, _, _, t in gs.statustexts]
        assert not any("CRASH" in t for t in texts), texts
        st = s.stats("plant")
        s.autopilot.stop()
    for way in ("up", "down"):
        d = st[way]
        assert d["received"] > 1000
        assert 0.03 < d["dropped"] / d["received"] < 0.07, st


# Real time at this factor (simulated seconds per wall second): the double circle at 2 m/s is
# about 100 simulated seconds, so about 27 wall seconds at x4 (55 at x2, 107 at x1). A command
# that reaches the plant after its next integration step is held one sensor period late, and a
# lost one not at all; the plant reports what it held (APPLIED_FLAG echoes) and the filter
# predicts with that (EST_APPLIED, tests/test_input_timing.py). Measured with 5 % loss at x1: 12
# false FAULT reports without the echoes, none with them. x2 crashed at about 25 s before the
# cycle got shorter and the command went first (the controller then ran half a period late);
# x4 now flies it with 20 overruns in 4,943 cycles at load 6 (x2 passed at load 9), and the loss
# per exchange is the same at any factor: x4 halves the wait and tests the same handling.
# Lockstep is no stand-in: it holds no command late (what the echoes are for), and each lost
# exchange waits the autopilot's 0.25 s resend, so the same 5 % would cost about as many wall
# seconds. The flight uses a fraction of a core: tests/durations.json starts it among the first,
# beside the CPU-bound blocks on the other workers, so that it never runs alone at the end.
REALTIME_SPEED = 4.0


def test_relay_core_is_seeded_and_applies_its_rates():
    imp = LinkImpairment(loss=0.2, dup=0.01, reorder=0.05, delay_ms=5.0)

    def run(seed: int) -> tuple[list[int], Channel]:
        ch = Channel(imp, np.random.default_rng(seed))
        out: list[int] = []
        t = 0.0
        for i in range(20000):
            ch.push(i.to_bytes(4, "big"), None, t)
            t += 1e-3
            out += [int.from_bytes(d, "big") for d, _ in ch.due(t)]
        out += [int.from_bytes(d, "big") for d, _ in ch.due(t + 1.0)]
        return out, ch

    a, ch = run(5)
    b, _ = run(5)
    c, _ = run(6)
    assert a == b and a != c  # the same seed, the same fates
    st = ch.stats
    assert st.received == 20000
    assert st.dropped / st.received == pytest.approx(0.2, abs=0.015)
    assert st.duplicated / st.received == pytest.approx(0.01 * 0.8, abs=0.004)
    assert st.forwarded == st.received - st.dropped + st.duplicated == len(a)
    # reordered datagrams arrive after their successor; nothing else is out of order
    late = sum(1 for x, y in zip(a, a[1:], strict=False) if y < x)
    assert late >= 0.8 * st.reordered
    # the delay: nothing is delivered before delay_ms has passed
    ch2 = Channel(LinkImpairment(delay_ms=5.0), np.random.default_rng(1))
    ch2.push(b"x", None, 0.0)
    assert ch2.due(0.0049) == [] and ch2.due(0.0051) == [(b"x", None)]
    # a reordered datagram waits for the next one (at most hold_ms) and goes out after it
    ch3 = Channel(LinkImpairment(reorder=1.0), np.random.default_rng(1))
    ch3.push(b"a", None, 0.0)
    assert ch3.due(0.01) == []
    ch3.cfg = LinkImpairment()
    ch3.push(b"b", None, 0.01)
    assert [d for d, _ in ch3.due(0.02)] == [b"b", b"a"]


def test_the_mission_timeout_option_takes_seconds_in_range_and_refuses_the_rest(capsys):
    from autopilot.cli import build_parser
    from autopilot.vehicle.loop import MISSION_TIMEOUT_S

    parse = build_parser().parse_args
    assert parse([]).mission_timeout is None  # the vehicle's own default, 0.5 s
    assert MISSION_TIMEOUT_S == 0.5
    assert parse(["--mission-timeout", "0.1"]).mission_timeout == 0.1
    for bad in ("0", "-1", "nan", "inf", "5.5", "soon"):
        with pytest.raises(SystemExit) as e:
            parse(["--mission-timeout", bad])
        assert e.value.code == 2
        assert "--mission-timeout" in capsys.readouterr().err
