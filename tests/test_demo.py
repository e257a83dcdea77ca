"""The README's main command: the demo flies and lands."""

import subprocess
import sys


def test_demo_lands():
    r = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "demo"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "landed" in r.stdout
