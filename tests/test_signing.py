"""MAVLink 2 signing: a vehicle with a key obeys only signed commands, parameter sets and mission
uploads; everyone may still read. Real processes on loopback, real ground stations.

Also the plant link's loopback-only default, and the signing core (lib.mavlink.signing) alone.
"""

from __future__ import annotations

import contextlib
import re
import sys
import time
from types import SimpleNamespace

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.lib.mavlink.signing import (
    ALWAYS_UNSIGNED,
    READ_ONLY,
    SIGNING_ENV,
    Signing,
    load_signing_key,
    signing_key_from_text,
)
from gcs_tools import mission_files
from gcs_tools.gcs import GroundStation, LinkTimeout, MissionError
from gcs_tools.procs import Proc, start_sitl

HOME = (28.0587, -82.4139, 10.0)
PASSPHRASE = "correct horse battery staple"
AHRS = 1 << 21


def _fields(it) -> tuple:
    """Every field of an item as a number (NaN as None: 'unused', as uploaded)."""
    return tuple(None if v != v else round(float(v), 4) for v in (
        it.seq, it.frame, it.command, it.autocontinue, *it.params, it.x, it.y, it.z))


def _sign_rej(gs: GroundStation, at_least: int = 0, timeout_s: float = 10.0) -> int:
    m = gs.wait_message("NAMED_VALUE_INT",
                        lambda m: m.name == "SIGN_REJ" and m.value >= at_least,
                        timeout_s=timeout_s, component=1)
    return int(m.value)


# Nothing here flies: the tests wait on the wall clock (refusals answered by silence, 1 s
# timeouts; the 1 Hz SIGN_REJ count; the refusal STATUSTEXT at most every 10 s), so the stack
# runs in real time, where a vehicle on the ground costs little; in lockstep it ran its
# simulation flat out all the while (9-10 CPU s a test, against about 3)
REAL_TIME = ("--speed", "1")


@pytest.fixture
def signed(tmp_path):
    """heli-sitl + heli-autopilot --signing-key (real time) and three ground stations on their
    own GCS links: the right key, no key, a wrong key. Everything stopped at teardown."""
    keyfile = tmp_path / "signing.key"
    keyfile.write_text(PASSPHRASE + "\n")
    with contextlib.ExitStack() as stack:
        def station(key):
            gs = GroundStation("udpin:127.0.0.1:0", signing_key=key)
            stack.callback(gs.close)
            return gs

        good = station(signing_key_from_text(PASSPHRASE))
        nokey = station(None)
        wrong = station(signing_key_from_text("not the passphrase"))
        sitl, port = start_sitl(*REAL_TIME, params=tmp_path / "sitl.parm")
        stack.callback(sitl.stop)
        links = []
        for gs in (good, nokey, wrong):
            links += ["--gcs", f"udpout:127.0.0.1:{gs.conn.port.getsockname()[1]}"]
        ap = Proc([sys.executable, "-m", "autopilot.cli", "--rerun", "off",
                   "--plant", f"127.0.0.1:{port}", *links, "--params", str(tmp_path / "ap.parm"),
                   "--signing-key", str(keyfile)])
        stack.callback(ap.stop)
        ap.wait_for_line(re.compile("ready"))
        for gs in (good, nokey, wrong):
            gs.wait_vehicle(timeout_s=20)
        good.wait_message("SYS_STATUS", lambda m: m.onboard_control_sensors_health & AHRS,
                          timeout_s=30, component=1)
        yield SimpleNamespace(good=good, nokey=nokey, wrong=wrong, autopilot=ap, sitl=sitl)


def test_the_right_key_uploads_a_mission_sets_a_parameter_and_arms(signed):
    gs = signed.good
    items = mission_files.double_circle(*HOME, speed_mps=2.0)
    gs.mission.upload(items)
    back = gs.mission.download()
    assert [_fields(i) for i in back[1:]] == [_fields(i) for i in items[1:]]  # 0 is home
    assert gs.param.set("WPNAV_SPEED", 1.5) == 1.5
    assert gs.param.get("WPNAV_SPEED") == 1.5
    assert gs.param.set("SIM_WIND_SPD", 1.0, component=25) == 1.0  # routed to the plant
    gs.action.arm()
    gs.wait_message("HEARTBEAT", lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                    timeout_s=5, component=1)
    # what the vehicle sends is signed (readable by all; authenticated for the keyholder)
    hb = gs.wait_message("HEARTBEAT", timeout_s=5, component=1)
    assert hb.get_signed()
    assert _sign_rej(gs) == 0  # nothing refused: the counter is there and says so


@pytest.mark.parametrize("who", ["nokey", "wrong"])
def test_no_key_or_a_wrong_key_is_refused_but_can_read(signed, who):
    good, bad = signed.good, getattr(signed, who)
    items = mission_files.double_circle(*HOME, speed_mps=2.0)
    good.mission.upload(items)
    before = _sign_rej(good)
    started = time.monotonic()
    # a command: no answer at all (dropped, as ArduPilot drops it), the vehicle stays disarmed
    with pytest.raises(LinkTimeout):
        bad.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, retries=0, timeout_s=1.0)
    # a parameter set, on the autopilot and routed to the plant (fault injection)
    with pytest.raises(LinkTimeout):
        bad.param.set("WPNAV_SPEED", 1.7, retries=0, timeout_s=1.0)
    with pytest.raises(LinkTimeout):
        bad.param.set("FLT_XU_EN", 1, component=25, retries=0, timeout_s=1.0)
    # a mission upload (MISSION_COUNT dropped: never a request)
    with pytest.raises(MissionError, match="no answer"):
        bad.mission.upload(items[:4], retries=0, timeout_s=1.0)
    # the state is unchanged, as the keyholder sees it
    assert not good.telemetry.armed
    assert good.param.get("WPNAV_SPEED") == 2.0  # the default
    assert good.param.get("FLT_XU_EN", component=25) == 0
    assert len(good.mission.download()) == len(items)
    # ... and the refusals were counted (4 messages at least) and reported
    after = _sign_rej(good, at_least=before + 4)
    assert after >= before + 4
    # the refusal STATUSTEXT (at most every 10 s): the first, at the first refusal, is usually
    # already in; waiting for the next one cost 5 s
    def reported() -> bool:
        return any("signing:" in t and "refused" in t
                   for t in good.statustexts_since(started, component=1))

    if not reported():
        good.wait_message("STATUSTEXT", lambda m: "signing:" in m.text and "refused" in m.text,
                          timeout_s=15, component=1)
    assert reported()
    # reading stays open: telemetry arrives, read-only requests are answered
    assert bad.wait_message("ATTITUDE", timeout_s=5, component=1) is not None
    assert bad.param.get("MPC_HP") == 25
    assert bad.mission.download()[-1].command == items[-1].command
    # the exit summary says it too
    signed.autopilot.stop()
    summary = [line for line in signed.autopilot.lines if "stopped after" in line]
    assert summary and re.search(r"signing: (\d+) messages refused", summary[-1])
    assert int(re.search(r"signing: (\d+) messages refused", summary[-1]).group(1)) >= after


def test_strict_signing_refuses_unsigned_reads_too(tmp_path):
    key = tmp_path / "k"
    key.write_text("ab" * 32 + "\n")  # 64 hex digits: the key itself
    with contextlib.ExitStack() as stack:
        nokey = GroundStation("udpin:127.0.0.1:0")
        stack.callback(nokey.close)
        good = GroundStation("udpin:127.0.0.1:0", signing_key=bytes.fromhex("ab" * 32))
        stack.callback(good.close)
        sitl, port = start_sitl(*REAL_TIME, params=tmp_path / "sitl.parm")
        stack.callback(sitl.stop)
        ap = Proc([sys.executable, "-m", "autopilot.cli", "--rerun", "off",
                   "--plant", f"127.0.0.1:{port}",
                   "--gcs", f"udpout:127.0.0.1:{nokey.conn.port.getsockname()[1]}",
                   "--gcs", f"udpout:127.0.0.1:{good.conn.port.getsockname()[1]}",
                   "--params", str(tmp_path / "ap.parm"), "--signing-key", str(key),
                   "--signing-strict"])
        stack.callback(ap.stop)
        ap.wait_for_line(re.compile("ready"))
        nokey.wait_vehicle(timeout_s=20)
        good.wait_vehicle(timeout_s=20)
        with pytest.raises(LinkTimeout):
            nokey.param.get("MPC_HP", retries=0, timeout_s=1.0)
        assert good.param.get("MPC_HP") == 25
        assert nokey.wait_message("ATTITUDE", timeout_s=5, component=1) is not None


def test_the_plant_link_is_loopback_only_by_default_and_says_so_otherwise(tmp_path):
    proc, port = start_sitl("--lockstep", params=tmp_path / "a.parm")
    with proc:
        assert any(f"listening on 127.0.0.1:{port}" in line for line in proc.lines)
        assert not any("not loopback" in line for line in proc.lines)
    proc, port = start_sitl("--lockstep", "--bind", "0.0.0.0", params=tmp_path / "b.parm")
    with proc:
        assert any("not loopback only" in line for line in proc.lines)


# -- the signing core alone ------------------------------------------------------------------

def _frame(key: bytes | None, ts: int | None = None, link_id: int = 0, msg=None):
    """A packed frame from 255/190 (signed with key at timestamp ts, or unsigned), parsed."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = ts
    msg = msg or mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    buf = msg.pack(mav)
    return mavlink.MAVLink(None).parse_char(buf)


def test_signing_core_checks_signature_then_timestamp_per_stream():
    key = signing_key_from_text(PASSPHRASE)
    s = Signing(key, accept_unsigned=ALWAYS_UNSIGNED | READ_ONLY)
    now = s.timestamp
    assert s.check(_frame(key, now + 10)) == "ok"
    assert s.check(_frame(key, now + 10)) == "replay"  # the same timestamp again
    assert s.check(_frame(key, now + 11)) == "ok"
    assert s.check(_frame(None)) == "unsigned"
    # a wrong key with a timestamp far ahead must not lock the right key out (pymavlink's own
    # check records the timestamp before it checks the signature; the C library does not)
    assert s.check(_frame(signing_key_from_text("x"), now + 10**9)) == "bad_signature"
    assert s.check(_frame(key, now + 12)) == "ok"
    # a new stream more than a minute old is refused
    assert s.check(_frame(key, now - 7_000_000, link_id=3)) == "old_timestamp"
    # policy: a refused command is counted; an unsigned heartbeat (read-only) passes
    assert not s.accept(_frame(None))
    hb = mavlink.MAVLink(None).heartbeat_encode(6, 8, 0, 0, 0)
    assert s.accept(_frame(None, msg=hb))
    assert s.refused_total == 1 and s.refused_by_type["COMMAND_LONG"] == 1
    strict = Signing(key, accept_unsigned=ALWAYS_UNSIGNED)
    assert not strict.accept(_frame(None, msg=hb))


def test_signing_key_from_file_or_environment(tmp_path):
    hexkey = "0123456789abcdef" * 4
    f = tmp_path / "key"
    f.write_text(hexkey + "\n")
    assert load_signing_key(f, environ={})[0] == bytes.fromhex(hexkey)
    f.write_text("my passphrase\n")
    import hashlib

    assert load_signing_key(f, environ={})[0] == hashlib.sha256(b"my passphrase").digest()
    assert load_signing_key(None, environ={SIGNING_ENV: hexkey})[0] == bytes.fromhex(hexkey)
    assert load_signing_key(None, environ={}) is None
    f.write_text("\n")
    with pytest.raises(ValueError, match="empty"):
        load_signing_key(f, environ={})
