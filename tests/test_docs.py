"""The READMEs point at things that exist.

Every relative Markdown link in the front README, the package READMEs, the generated
parameter pages and the published report (its figures and tables) resolves to a file in the
repository, and no document sends a reader to a file outside it.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ["README.md", "autopilot/README.md", "sitl/README.md", "gcs_tools/README.md",
        "autopilot/PARAMETERS.md", "sitl/PARAMETERS.md", "gcs_tools/docs/report/report.md"]
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _relative_links(text: str) -> list[str]:
    return [t for t in LINK.findall(text) if not re.match(r"[a-z][a-z0-9+.-]*:", t)
            and not t.startswith("#")]


@pytest.mark.parametrize("doc", DOCS)
def test_relative_links_resolve(doc):
    path = ROOT / doc
    missing = [t for t in _relative_links(path.read_text(encoding="utf-8"))
               if not (path.parent / t.split("#", 1)[0]).exists()]
    assert not missing, f"{doc} links to files that do not exist: {missing}"


@pytest.mark.parametrize("doc", DOCS)
def test_no_references_outside_the_repository(doc):
    text = (ROOT / doc).read_text(encoding="utf-8")
    for outside in ("ARCHITECTURE.md", "STYLE.md", "../shared"):
        assert outside not in text, f"{doc} mentions {outside}, which is not in the repository"


def test_the_package_readmes_are_linked_from_the_front_door():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    for doc in DOCS[1:]:
        assert f"]({doc})" in text, f"README.md does not link {doc}"
