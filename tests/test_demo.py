"""The README's main command: the demo flies and lands."""

import os
import subprocess
import sys
from pathlib import Path


def test_demo_flies_the_double_circle_and_lands(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "demo", "--workdir",
                        str(tmp_path)], capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "uploaded the double circle" in r.stdout
    assert any(line.startswith("landed") for line in r.stdout.splitlines())
    # headless: the flight view went to a file (one recording merged from both processes)
    saved = [line for line in r.stdout.splitlines() if line.startswith("flight view saved")]
    assert saved and Path(saved[0].split()[-1]).stat().st_size > 0


def test_hop_flies_the_plant_alone():
    r = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "demo", "--hop"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "landed" in r.stdout
