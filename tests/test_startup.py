"""Start-up: what the programs import, and the pieces written to keep it short.

Every test that starts the processes pays each program's imports once per process (about 150
autopilot starts in the suite). scipy.signal (with scipy.stats and scipy.interpolate behind it)
was most of an autopilot's start-up; tests/bench/bench_startup.py measures the programs from
their start to their first HEARTBEAT.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.signal import cont2discrete

from autopilot.hinf import HinfController, tustin
from autopilot.lib.model import load

HEAVY = ("scipy.signal", "scipy.stats", "scipy.interpolate", "scipy.optimize")


def _loaded_after(code: str) -> set[str]:
    """The heavy modules a fresh interpreter has loaded after running code."""
    probe = (f"{code}\nimport json, sys\n"
             f"print(json.dumps([m for m in {list(HEAVY)!r} if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True, timeout=120)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


@pytest.mark.parametrize("code", [
    # the autopilot as its entry point builds it, every controller type's core included
    "import autopilot.cli\n"
    "from autopilot.core import CoreConfig, FlightCore\n"
    "from autopilot.lib.model import load\n"
    "FlightCore(load('hover'), CoreConfig(controller='hinf'))",
    "import sitl.cli",
    "import gcs_tools.cli",
])
def test_the_programs_do_not_import_scipy_signal_stats_or_interpolate(code):
    assert _loaded_after(code) == set()


def test_tustin_is_scipys_bilinear_cont2discrete_on_the_hinf_design():
    k = HinfController(load("hover"), dt=0.02).design.K
    ours = tustin(k.A, k.B, k.C, k.D, 0.02)
    ref = cont2discrete((k.A, k.B, k.C, k.D), 0.02, method="bilinear")[:4]
    for a, b in zip(ours, ref, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(b).max()))


def test_tustin_is_scipys_on_random_systems():
    rng = np.random.default_rng(14)
    for n, m, p in ((1, 1, 1), (4, 2, 3), (9, 4, 4)):
        A, B = rng.normal(size=(n, n)), rng.normal(size=(n, m))
        C, D = rng.normal(size=(p, n)), rng.normal(size=(p, m))
        for dt in (0.001, 0.02, 0.5):
            ref = cont2discrete((A, B, C, D), dt, method="bilinear")[:4]
            for a, b in zip(tustin(A, B, C, D, dt), ref, strict=True):
                np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)
