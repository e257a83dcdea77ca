"""The README's main command: the demo flies and lands."""

import subprocess
import sys


def test_demo_flies_the_double_circle_and_lands():
    r = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "demo"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "uploaded the double circle" in r.stdout
    assert r.stdout.strip().splitlines()[-1].startswith("landed")


def test_hop_flies_the_plant_alone():
    r = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "demo", "--hop"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "landed" in r.stdout
