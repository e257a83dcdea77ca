"""The report says which code made it: the commit (and whether the checkout had uncommitted
changes), when it started, how long it took, on how many workers and which backend."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from gcs_tools import report

REPO = Path(__file__).resolve().parents[1]


def _head() -> str | None:
    r = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True,
                       text=True)
    return r.stdout.strip() if r.returncode == 0 else None


def test_the_report_names_its_commit_duration_workers_and_backend(tmp_path):
    head = _head()
    if head is None:
        pytest.skip("not a git checkout")
    md = report.build(tmp_path, quick=True, workers=3, parts=(), backend="local")
    prov = json.loads((tmp_path / "report.json").read_text())["provenance"]
    assert prov["commit"] == head and isinstance(prov["dirty"], bool)
    assert prov["workers"] == 3 and prov["backend"] == "local"
    assert prov["duration_s"] >= 0 and prov["started"].endswith("UTC")
    assert prov["machine"]["cpus"] >= 1
    text = md.read_text()
    assert f"from commit {head}" in text and "on 3 worker(s) (local backend" in text
