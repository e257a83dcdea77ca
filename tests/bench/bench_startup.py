"""Start-up benchmark: each program from its start to its first HEARTBEAT, CPU and wall.

    python tests/bench/bench_startup.py [--repeat 5]

- heli-sitl: started as the launchers start it (``python -m sitl.cli --lockstep --port 0``);
  when it says where it listens, this script sends it a HEARTBEAT (it then takes us for its
  peer) and waits for its HEARTBEAT back.
- heli-autopilot: ``python -m autopilot.cli --lockstep --gcs udpout:<our socket>`` (no plant:
  its heartbeat to the GCS does not wait for one); the first HEARTBEAT on our socket.
- heli-gcs: ``python -m gcs_tools.cli --help`` to its exit (the command-line tool's imports and
  its parser; the ground station's link needs a vehicle).

For each, the child's CPU seconds (user + system, from /proc when the HEARTBEAT arrives, from
its rusage at exit for heli-gcs) and wall seconds; the median of ``--repeat`` runs. Prints
numbers; asserts nothing (tests/test_startup.py holds the imports to what they need).
"""

from __future__ import annotations

import autopilot  # noqa: F401  (first: one BLAS thread before numpy loads)

# isort: split
import argparse
import os
import resource
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_tools.bench import proc_cpu_s
from gcs_tools.procs import _LISTEN_RE, Proc


def _wait_heartbeat(sock: socket.socket, timeout_s: float = 60.0) -> tuple[str, int]:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        sock.settimeout(max(0.01, deadline - time.monotonic()))
        try:
            data, addr = sock.recvfrom(65535)
        except TimeoutError:
            break
        for m in parser.parse_buffer(data) or []:
            if m.get_type() == "HEARTBEAT":
                return addr
    raise TimeoutError("no HEARTBEAT")


def sitl_once(work: Path) -> tuple[float, float]:
    t0 = time.perf_counter()
    with Proc([sys.executable, "-m", "sitl.cli", "--lockstep", "--port", "0", "--rerun", "off",
               "--params", str(work / "heli-sitl.parm")]) as p:
        port = int(p.wait_for_line(_LISTEN_RE).group(2))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            hb = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
            s.sendto(hb.heartbeat_encode(mavlink.MAV_TYPE_HELICOPTER,
                                         mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 0).pack(hb),
                     ("127.0.0.1", port))
            _wait_heartbeat(s)
        wall = time.perf_counter() - t0
        cpu = proc_cpu_s(p.popen.pid)
    return (cpu if cpu is not None else float("nan")), wall


def autopilot_once(work: Path) -> tuple[float, float]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        t0 = time.perf_counter()
        # the plant at a port nothing listens on: the vehicle starts and heartbeats without it
        with Proc([sys.executable, "-m", "autopilot.cli", "--lockstep", "--plant",
                   "127.0.0.1:9", "--gcs", f"udpout:127.0.0.1:{port}", "--rerun", "off",
                   "--params", str(work / "heli-autopilot.parm")]) as p:
            _wait_heartbeat(s)
            wall = time.perf_counter() - t0
            cpu = proc_cpu_s(p.popen.pid)
    return (cpu if cpu is not None else float("nan")), wall


def gcs_once() -> tuple[float, float]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "gcs_tools.cli", "--help"], check=True,
                   stdout=subprocess.DEVNULL, env=os.environ.copy())
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, wall


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    rows: dict[str, list[tuple[float, float]]] = {"heli-sitl": [], "heli-autopilot": [],
                                                  "heli-gcs --help": []}
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        for _ in range(a.repeat):
            rows["heli-sitl"].append(sitl_once(work))
            rows["heli-autopilot"].append(autopilot_once(work))
            rows["heli-gcs --help"].append(gcs_once())
    med = statistics.median
    print(f"start-up to the first HEARTBEAT, median of {a.repeat}:      CPU s    wall s")
    for name, r in rows.items():
        print(f"  {name:28s} {med(c for c, _ in r):10.2f} {med(w for _, w in r):9.2f}")


if __name__ == "__main__":
    main()
