"""The autopilot's cycle puts its command on the wire before anything else it sends, and the
process hints (lib.proc_hints) do what they say.

A Vehicle in process on real loopback sockets whose plant and ground station are one socket
here: what it sends arrives in the order it was sent, so the test reads the order off the wire.
"""

from __future__ import annotations

import socket
import subprocess
import sys

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import ap_params
from autopilot.lib import proc_hints
from autopilot.lib.mavlink.plant_link import LOCKSTEP_FLAG
from autopilot.lib.params import ParamStore
from autopilot.vehicle import Vehicle

HOME = (28.0587, -82.4139, 10.0)


def _state(t_us: int) -> mavlink.MAVLink_hil_state_quaternion_message:
    """The helicopter resting at home at t_us, as the plant sends it."""
    lat, lon, alt = HOME
    return mavlink.MAVLink_hil_state_quaternion_message(
        t_us, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(lat * 1e7), int(lon * 1e7),
        int(alt * 1000), 0, 0, 0, 0, 0, 0, 0, -1000)


def _received(sock: socket.socket) -> list:
    parser = mavlink.MAVLink(None)
    out = []
    while True:
        try:
            data = sock.recv(65535)
        except BlockingIOError:
            return out
        out += parser.parse_buffer(data) or []


@pytest.mark.inproc
@pytest.mark.parametrize("lockstep", [True, False])
def test_the_command_goes_out_before_the_cycles_telemetry(lockstep):
    wire = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the plant and the GCS at once
    wire.bind(("127.0.0.1", 0))
    wire.setblocking(False)
    port = wire.getsockname()[1]
    v = Vehicle(ParamStore(ap_params.TABLE, None), plant=("127.0.0.1", port),
                gcs_urls=(f"udpout:127.0.0.1:{port}",), lockstep=lockstep, mission_path=None,
                home=HOME, log=lambda s: None)
    try:
        v._from_plant(_state(0)) if lockstep else v._from_plant_rt(_state(0))
        # t = 0: every stream is due in this cycle, so the cycle sends telemetry too
        msgs = [m for m in _received(wire) if m.get_type() != "BAD_DATA"]
        kinds = [m.get_type() for m in msgs]
        assert "ATTITUDE" in kinds and "SYS_STATUS" in kinds and "ESTIMATES" not in kinds
        assert kinds[0] == "HIL_ACTUATOR_CONTROLS", kinds
        cmd = msgs[0]
        assert bool(cmd.flags & LOCKSTEP_FLAG) == lockstep
        assert cmd.time_usec == (v.dt_us if lockstep else 0)  # held until the next cycle
        assert kinds.count("HIL_ACTUATOR_CONTROLS") == 1
        assert v.cycles == 1
        if not lockstep:
            assert v._next_cycle_us == v.dt_us
    finally:
        for g in v.gcs:
            g.link.close()
        v.plant.close()
        wire.close()


def _python(code: str) -> str:
    """Run code in a fresh interpreter (the hints act on the whole process); its stdout."""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120, check=True)
    return r.stdout


def test_settle_gc_takes_start_up_out_of_the_collectors_walk():
    out = _python(
        "import gc, numpy, scipy.linalg, pymavlink.dialects.v20.ardupilotmega\n"
        "from autopilot.lib import proc_hints\n"
        "before = len(gc.get_objects())\n"
        "frozen = proc_hints.settle_gc()\n"
        "print(before, len(gc.get_objects()), frozen, gc.get_threshold()[0])\n")
    before, after, frozen, gen0 = map(int, out.split())
    assert before > 20_000  # what a full collection walked
    assert after < 1_000  # what it walks now
    assert frozen >= before - 1_000
    assert gen0 == proc_hints.GEN0_THRESHOLD


def test_raise_priority_is_granted_or_says_why_not_and_refuses_nonsense():
    out = _python(
        "import os\n"
        "from autopilot.lib import proc_hints\n"
        "ok, text = proc_hints.raise_priority(19)\n"  # worse than now: nothing to do
        "print(int(ok), os.getpriority(os.PRIO_PROCESS, 0), text)\n")
    ok, nice, text = out.split(maxsplit=2)
    assert ok == "1" and "already" in text and int(nice) <= 19
    out = _python(
        "import os\n"
        "from autopilot.lib import proc_hints\n"
        "before = os.getpriority(os.PRIO_PROCESS, 0)\n"
        "ok, text = proc_hints.raise_priority(min(before, 0) - 1)\n"
        "print(int(ok), before, os.getpriority(os.PRIO_PROCESS, 0), text)\n")
    ok, before, now, text = out.split(maxsplit=3)
    if ok == "1":  # privileged: granted
        assert int(now) == min(int(before), 0) - 1 and "nice" in text
    else:  # refused: nothing changed, and the log line says so
        assert now == before and "refused" in text
    with pytest.raises(ValueError, match="-20..19"):
        proc_hints.raise_priority(-21)
    with pytest.raises(ValueError, match="at least 1"):
        proc_hints.settle_gc(0)


def test_realtime_priority_is_fifo_or_the_nice_fallback_and_refuses_nonsense():
    out = _python(
        "import os\n"
        "from autopilot.lib import proc_hints\n"
        "ok, text = proc_hints.realtime_priority(3, fallback_nice=19)\n"
        "print(int(ok), os.sched_getscheduler(0) == os.SCHED_FIFO,\n"
        "      os.sched_getparam(0).sched_priority, text)\n")
    ok, fifo, prio, text = out.split(maxsplit=3)
    if fifo == "True":  # privileged: the real-time class at the priority asked
        assert ok == "1" and prio == "3" and text.strip() == "process priority: SCHED_FIFO 3"
    else:  # refused: the nice fallback (19: never worse than asked), and the log says why
        assert ok == "1" and "SCHED_FIFO refused" in text and "nice" in text
    for bad in (0, 100):
        with pytest.raises(ValueError, match="1..99"):
            proc_hints.realtime_priority(bad)


def test_command_latency_key_is_the_float32_the_wire_carries():
    from autopilot.vehicle.plant import CommandLatency

    rng = np.random.default_rng(14)
    for scale in (1e-40, 1e-3, 1.0, 1e30):  # subnormal, small, the travel, huge
        for u in rng.uniform(-1.5, 1.5, (500, 4)) * scale:
            assert CommandLatency._key(u) == tuple(float(np.float32(v)) for v in u)
    assert CommandLatency._key([0.1, 0.2, 0.3, 0.4]) == \
        tuple(float(v) for v in np.array([0.1, 0.2, 0.3, 0.4], dtype=np.float32))


def test_fifo_guard_returns_a_process_that_holds_its_cpu_to_the_ordinary_class():
    out = _python(
        "import os\n"
        "from autopilot.lib import proc_hints\n"
        "ok, _ = proc_hints.realtime_priority(2, fallback_nice=19)\n"
        "fifo = os.sched_getscheduler(0) == os.SCHED_FIFO\n"
        "g = proc_hints.FifoGuard(max_share=0.5, window_s=1.0, fallback_nice=19)\n"
        "quiet = [g.check(t, c) for t, c in ((0.0, 0.0), (0.5, 0.4), (1.0, 0.3))]\n"
        "busy = [g.check(t, c) for t, c in ((1.5, 0.7), (2.0, 1.2))]\n"
        "print(fifo, quiet == [None] * 3, busy[0] is None, g.demoted,\n"
        "      os.sched_getscheduler(0) == os.SCHED_FIFO, busy[1])\n")
    fifo, quiet, first, demoted, still, text = out.split(maxsplit=5)
    assert quiet == "True" and first == "True"  # 30 % of a CPU over the window: kept
    if fifo == "True":  # 90 % over the next window: back to the ordinary class, and said so
        assert demoted == "True" and still == "False"
        assert "90% of a CPU" in text and "ordinary class" in text
    else:  # not in SCHED_FIFO at all: inert
        assert demoted == "False" and text.strip() == "None"
    g = proc_hints.FifoGuard()  # this process is not in SCHED_FIFO: never acts
    assert g.check(0.0, 0.0) is None and g.check(10.0, 10.0) is None and not g.demoted
    with pytest.raises(ValueError, match="max_share"):
        proc_hints.FifoGuard(max_share=0.0)
