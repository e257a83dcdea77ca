"""Shared fixtures: real processes on loopback, always stopped."""

from __future__ import annotations

import contextlib
import os

# Small matrices: multithreaded BLAS only costs on a shared 2-core machine (also for children).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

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
