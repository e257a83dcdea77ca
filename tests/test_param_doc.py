"""The committed parameter reference is the one the ParamDef tables generate.

A ParamDef changed (added, renamed, a new range or meaning) without running
``python3 -m gcs_tools.param_doc`` fails here, so autopilot/PARAMETERS.md and sitl/PARAMETERS.md
never drift from what the processes actually hold.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from autopilot import ap_params
from gcs_tools import param_doc
from sitl import sim_params

ROOT = Path(__file__).resolve().parents[1]
PAGES = param_doc.generate()


@pytest.mark.parametrize("rel", sorted(PAGES))
def test_committed_reference_is_generated(rel):
    committed = (ROOT / rel).read_text(encoding="utf-8")
    assert committed == PAGES[rel], (f"{rel} differs from the ParamDef tables: "
                                     "run python3 -m gcs_tools.param_doc and commit the result")


@pytest.mark.parametrize(("rel", "table"), [("autopilot/PARAMETERS.md", ap_params.TABLE),
                                            ("sitl/PARAMETERS.md", sim_params.TABLE)])
def test_every_parameter_has_one_row(rel, table):
    rows = [line for line in PAGES[rel].splitlines() if line.startswith("| `")]
    assert [r.split("`")[1] for r in rows] == table.names()


def test_check_flags_a_stale_tree(tmp_path, capsys):
    assert param_doc.main(["--check", "--root", str(tmp_path)]) == 1  # nothing there yet
    assert "out of date" in capsys.readouterr().err
    for rel in PAGES:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
    assert param_doc.main(["--root", str(tmp_path)]) == 0  # writes both pages
    assert param_doc.main(["--check", "--root", str(tmp_path)]) == 0
    assert param_doc.main(["--check"]) == 0  # this checkout is up to date


def test_cells_escape_the_table_syntax():
    assert param_doc._cell("a | b") == "a \\| b"
