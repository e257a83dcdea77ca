"""``heli-gcs report --budget-min``: one budget for the whole report, from its start."""

from __future__ import annotations

import sys
import textwrap

from gcs_tools import report


def test_the_budget_counts_from_the_reports_start_across_its_parts(tmp_path, monkeypatch):
    # Given a report of two parts whose first takes ten minutes (a clock of our own) and whose
    # second runs margin probes under a budget, and one that takes none
    clock = [1000.0]
    monkeypatch.setattr(report.time, "monotonic", lambda: clock[0])
    (tmp_path / "budget_parts.py").write_text(textwrap.dedent('''
        from gcs_tools.report import Section
        GOT = []
        CLOCK = None
        def first(out_dir, quick, workers, progress):
            CLOCK[0] += 600.0
            return Section("first", "ten minutes")
        def second(out_dir, quick, workers, progress, budget_s=None):
            GOT.append(budget_s)
            return Section("second", "probes")
    '''))
    monkeypatch.syspath_prepend(str(tmp_path))
    import budget_parts

    budget_parts.CLOCK = clock
    for name in ("first", "second"):  # each part a module whose run() is that function
        mod = type(sys)(f"budget_parts_{name}")
        mod.run = getattr(budget_parts, name)
        monkeypatch.setitem(sys.modules, mod.__name__, mod)
    parts = ("budget_parts_first", "budget_parts_second")
    # When the report is built with 25 minutes of budget, and then with none
    report.build(tmp_path / "a", parts=parts, budget_s=1500.0)
    report.build(tmp_path / "b", parts=parts)
    # Then the second part is left the 15 minutes the first did not use, and no limit without
    assert budget_parts.GOT == [900.0, None]
    # and a budget spent before a part begins leaves it none (it starts no probe), not a
    # negative one
    report.build(tmp_path / "c", parts=parts, budget_s=300.0)
    assert budget_parts.GOT[-1] == 0.0
