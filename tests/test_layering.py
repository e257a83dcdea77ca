"""The house's layering: the flight software never needs the simulator.

    autopilot.lib   the foundation: imports nothing else of the project
    autopilot       the flight software: autopilot.lib and itself, never sitl or gcs_tools
    sitl            the simulator: autopilot.lib only (never the estimator, MPC or vehicle)
    gcs_tools       the ground tools: anything (they launch and drive the other two)

Checked two ways: statically over every import statement in the source (function-level ones
too), and by importing the vehicle and the autopilot's entry point in a fresh interpreter and
listing what got loaded.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every absolute import in a file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module))
    return out


def _allowed(package: str, module: str) -> bool:
    top = module.split(".")[0]
    if top not in ("autopilot", "sitl", "gcs_tools"):
        return True  # stdlib and third party
    if package == "autopilot.lib":
        return module == "autopilot.lib" or module.startswith("autopilot.lib.")
    if package == "autopilot":
        return top == "autopilot"
    if package == "sitl":
        return top == "sitl" or module == "autopilot" or module.startswith("autopilot.lib")
    return True


def _layer(path: Path) -> str:
    rel = path.relative_to(ROOT).parts
    if rel[:2] == ("autopilot", "lib"):
        return "autopilot.lib"
    return rel[0]


def _violations() -> list[str]:
    bad = []
    for pkg in ("autopilot", "sitl"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            layer = _layer(path)
            for line, module in _imports(path):
                if not _allowed(layer, module):
                    bad.append(f"{path.relative_to(ROOT)}:{line}: {layer} imports {module}")
    return bad


def test_no_import_crosses_a_layer_the_wrong_way():
    assert _violations() == []


@pytest.mark.parametrize(("layer", "module", "ok"), [
    ("autopilot", "sitl.plant", False),
    ("autopilot", "gcs_tools.gcs", False),
    ("autopilot.lib", "autopilot.core", False),
    ("autopilot.lib", "autopilot.lib.model", True),
    ("sitl", "autopilot.estimation", False),
    ("sitl", "autopilot.lib.frames", True),
    ("gcs_tools", "sitl.plant", True),
])
def test_the_rule_itself(layer, module, ok):
    # the checker would catch `from sitl.plant import Truth` inside the autopilot
    assert _allowed(layer, module) is ok


def test_the_vehicle_loads_no_simulator_module():
    code = ("import sys, autopilot.vehicle, autopilot.cli, autopilot.core\n"
            "print(' '.join(sorted(m for m in sys.modules "
            "if m.split('.')[0] in ('sitl', 'gcs_tools'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT, timeout=120)
    assert out.stdout.strip() == ""
