"""The rooms and their doors: imports flow one way (developers' guide, Architecture)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("companion", "guidance", "estimation", "obstacles", "sitl_harness")
# what each package may import from the project
ALLOWED = {
    "guidance": set(),
    "estimation": {"guidance"},
    "obstacles": {"guidance"},
    "sitl_harness": {"guidance", "estimation", "obstacles"},
    "companion": {"guidance", "estimation", "obstacles", "sitl_harness"},
}


def _project_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        found |= {n.split(".")[0] for n in names if n.split(".")[0] in PACKAGES}
    return found


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_flow_one_way(package):
    for path in (ROOT / package).rglob("*.py"):
        bad = _project_imports(path) - ALLOWED[package] - {package}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_sitl_models_do_not_depend_on_companion():
    for path in (ROOT / "sitl_harness" / "models").rglob("*.py"):
        assert "companion" not in _project_imports(path)


def test_no_eval_or_exec_in_the_code():
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                    assert node.func.id not in {"eval", "exec"}, path
