"""`heli-gcs report --cache DIR`: a stopped report resumed, its results all one commit's."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcs_tools import report
from gcs_tools.bench import git_commit
from gcs_tools.report import CACHE_FILE, CacheMismatch, Section, _open_cache

A = {"commit": "a" * 40, "dirty": False}
B = {"commit": "b" * 40, "dirty": False}


def test_a_cache_belongs_to_one_commit(tmp_path):
    """A new cache starts a record of its commit; another commit's cache, a quick cache for a
    full report, and a checkout with uncommitted changes (or none) are refused, naming why."""
    rec = _open_cache(tmp_path, A, quick=False)
    assert rec == {"commit": A["commit"], "quick": False, "runs": []}
    (tmp_path / CACHE_FILE).write_text(json.dumps(rec))
    assert _open_cache(tmp_path, A, quick=False) == rec  # the same commit: resumed
    with pytest.raises(CacheMismatch, match=f"{A['commit']}.*{B['commit']}"):
        _open_cache(tmp_path, B, quick=False)
    with pytest.raises(CacheMismatch, match="--quick"):
        _open_cache(tmp_path, A, quick=True)
    for source in ({**A, "dirty": True}, {"commit": None, "dirty": None}):
        with pytest.raises(CacheMismatch, match="uncommitted"):
            _open_cache(tmp_path / "new", source, quick=False)
    assert not (tmp_path / "new").exists()


CALLS: list[Path | None] = []


def run(out_dir: Path, quick: bool = False, workers: int = 2, progress=None,
        cache_dir: Path | None = None) -> Section:
    """A report part for the test below (build() imports parts by module name)."""
    CALLS.append(cache_dir)
    return Section("Part", "text", {"x": 1})


def test_a_resumed_report_counts_every_runs_time(tmp_path):
    """Built twice on one cache (as after a stop), the parts get the cache directory, the cache
    records both runs, and the report's duration is their sum, said in report.md and
    report.json. Another commit's cache is refused before any part runs."""
    if not git_commit()["commit"] or git_commit()["dirty"]:
        pytest.skip("needs a clean checkout (as CI's): a cache belongs to one commit")
    cache, out = tmp_path / "cache", tmp_path / "out"
    CALLS.clear()
    for _ in range(2):
        report.build(out, quick=True, workers=1, parts=(__name__,), cache_dir=cache)
    assert CALLS == [cache, cache]
    rec = json.loads((cache / CACHE_FILE).read_text())
    assert rec["commit"] == git_commit()["commit"] and len(rec["runs"]) == 2
    prov = json.loads((out / "report.json").read_text())["provenance"]
    assert len(prov["runs_s"]) == 2
    assert prov["duration_s"] == pytest.approx(sum(prov["runs_s"]), abs=0.2)
    assert "over 2 runs resumed from one cache" in (out / "report.md").read_text()
    (cache / CACHE_FILE).write_text(json.dumps({**rec, "commit": B["commit"]}))
    with pytest.raises(CacheMismatch):
        report.build(tmp_path / "out2", quick=True, workers=1, parts=(__name__,),
                     cache_dir=cache)
    assert len(CALLS) == 2 and not (tmp_path / "out2").exists()
