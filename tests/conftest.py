"""Shared fixtures: real processes on loopback, always stopped."""

from __future__ import annotations

import autopilot  # noqa: F401  (first: one BLAS thread before numpy loads)

# isort: split
import contextlib

import pytest

from gcs_tools.plant_link import PlantLink
from gcs_tools.procs import start_sitl


@pytest.fixture
def sitl(tmp_path):
    """Factory: start ``heli-sitl --lockstep`` (port chosen by the OS) and connect a PlantLink.

    Every process and link started through it is stopped at teardown, pass or fail.
    """
    stack = contextlib.ExitStack()

    def start(*args: str, params: dict | None = None, name: str = "sitl", lockstep=True):
        pfile = tmp_path / f"{name}.parm"
        if params:
            pfile.write_text("".join(f"{k} {v}\n" for k, v in params.items()))
        argv = (["--lockstep"] if lockstep else []) + list(args)
        proc, port = start_sitl(*argv, params=pfile)
        stack.callback(proc.stop)
        link = PlantLink(port)
        stack.callback(link.close)
        return proc, port, link

    with stack:
        yield start


@pytest.fixture
def stack(tmp_path):
    """Factory: heli-sitl + heli-autopilot (both lockstep) + a GroundStation, on free ports.

    Returns a Stack with .gcs (GroundStation), .sitl / .autopilot (Proc), .start_autopilot()
    and .start_sitl() to (re)start either process with the same files. All stopped at teardown.
    """
    import re
    import sys

    from gcs_tools.gcs import GroundStation
    from gcs_tools.procs import Proc

    stack = contextlib.ExitStack()

    class Stack:
        def __init__(self):
            self.gcs = GroundStation("udpin:127.0.0.1:0")
            stack.callback(self.gcs.close)
            self.gcs_port = self.gcs.conn.port.getsockname()[1]
            self.sitl = self.autopilot = None
            self.sitl_port = None
            self.speed: float | None = None  # None: lockstep; else real time at this factor

        def start_sitl(self, *args, params: dict | None = None):
            pfile = tmp_path / "sitl.parm"
            if params:
                pfile.write_text("".join(f"{k} {v}\n" for k, v in params.items()))
            port_args = () if self.sitl_port is None else ("--port", str(self.sitl_port))
            mode = ["--lockstep"] if self.speed is None else ["--speed", str(self.speed)]
            argv = [sys.executable, "-m", "sitl.cli", *mode, "--rerun", "off",
                    "--params", str(pfile),
                    *port_args, *args]
            if self.sitl_port is None:
                argv += ["--port", "0"]
            self.sitl = Proc(argv)
            stack.callback(self.sitl.stop)
            m = self.sitl.wait_for_line(re.compile(r"listening on [\d.]+:(\d+)"))
            self.sitl_port = int(m.group(1))
            return self.sitl

        def start_autopilot(self, *args, params: dict | None = None):
            pfile = tmp_path / "ap.parm"
            if params:
                pfile.write_text("".join(f"{k} {v}\n" for k, v in params.items()))
            mode = ["--lockstep"] if self.speed is None else []
            self.autopilot = Proc([sys.executable, "-m", "autopilot.cli", *mode, "--rerun", "off",
                                   "--plant", f"127.0.0.1:{self.sitl_port}",
                                   "--gcs", f"udpout:127.0.0.1:{self.gcs_port}",
                                   "--params", str(pfile), *args])
            stack.callback(self.autopilot.stop)
            self.autopilot.wait_for_line(re.compile("ready"))
            self.gcs.wait_vehicle(timeout_s=20)
            self.wait_ready()
            return self.autopilot

        def wait_ready(self):
            """Wait on health before arming (as MAVSDK does): the navigation solution flows
            and the AHRS health bit is set."""
            ahrs = 1 << 21  # MAV_SYS_STATUS_AHRS
            self.gcs.wait_message("SYS_STATUS", lambda m: m.onboard_control_sensors_health & ahrs,
                                  timeout_s=30, component=1)

    def start(sitl_params: dict | None = None, ap_params: dict | None = None,
              speed: float | None = None) -> Stack:
        s = Stack()
        s.speed = speed
        s.start_sitl(params=sitl_params)
        s.start_autopilot(params=ap_params)
        return s

    with stack:
        yield start
