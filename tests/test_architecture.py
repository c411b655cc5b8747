"""The rooms and their doors: imports flow one way (docs/architecture.md).

Enforced here, on the source text (no import is executed):

* between the packages, and between ``companion``'s sub-packages, only the imports
  that :data:`ALLOWED` and :data:`COMPANION_ALLOWED` list;
* no cycle among the project's modules (module-level imports);
* no function-level import of a project module, except :data:`LAZY_OK` (each says why);
* every package and sub-package states its public names (``__all__``);
* small modules and functions: no library file over :data:`MAX_FILE_LINES` lines, no
  function over :data:`MAX_FUNCTION_LINES`.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

import pytest
from helpers.paths import ROOT

PACKAGES = ("companion", "guidance", "estimation", "obstacles", "sitl_harness")
# what each package may import from the project (besides itself)
ALLOWED = {
    "guidance": set(),
    "estimation": {"guidance"},
    "obstacles": {"guidance"},
    "sitl_harness": {"guidance", "estimation", "obstacles"},
    "companion": {"guidance", "estimation", "obstacles", "sitl_harness"},
}
# companion's sub-packages, bottom to top: what each may import of the others
COMPANION_ALLOWED = {
    "mission": set(),
    "mavlink": set(),
    "navigation": {"mission"},
    "link": {"mission", "mavlink"},
    "sim": {"mission", "navigation"},
    "campaign": {"mission", "navigation", "sim"},
    "daemon": {"mission", "navigation", "mavlink", "link"},
    "cli": {"mission", "navigation", "mavlink", "link", "sim", "campaign", "daemon"},
}
# function-level imports of project modules that are there on purpose
LAZY_OK = {
    # mavsdk loads its C library on import: only when that backend is asked for
    ("companion/link/factory.py", "companion.link.mavsdk_backend"),
}
MAX_FILE_LINES = 500
MAX_FUNCTION_LINES = 80


def _library_files() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


@cache
def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


def _imported(node: ast.AST) -> list[str]:
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
        # "from pkg import sub" may name a module: count both
        return [node.module] + [f"{node.module}.{a.name}" for a in node.names]
    return []


def _project(names: list[str]) -> list[str]:
    return [n for n in names if n.split(".")[0] in PACKAGES]


def _module_level_imports(path: Path) -> set[str]:
    """Project modules imported at module level (including ``if`` and ``try`` blocks)."""
    found: set[str] = set()
    todo: list[ast.stmt] = list(_tree(path).body)
    while todo:
        node = todo.pop()
        found |= set(_project(_imported(node)))
        if isinstance(node, ast.If | ast.Try):
            todo += node.body + node.orelse + getattr(node, "finalbody", [])
            todo += [s for h in getattr(node, "handlers", []) for s in h.body]
    return found


def _function_level_imports(path: Path) -> set[str]:
    found: set[str] = set()
    for fn in ast.walk(_tree(path)):
        if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
            for node in ast.walk(fn):
                found |= set(_project(_imported(node)))
    return found


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in _library_files()}


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_flow_one_way_between_packages(package):
    for path in (ROOT / package).rglob("*.py"):
        names = _module_level_imports(path) | _function_level_imports(path)
        used = {n.split(".")[0] for n in names}
        bad = used - ALLOWED[package] - {package}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_companion_sub_packages_are_the_listed_ones():
    subs = {p.name for p in (ROOT / "companion").iterdir() if (p / "__init__.py").is_file()}
    assert subs == set(COMPANION_ALLOWED)
    loose = sorted(p.name for p in (ROOT / "companion").glob("*.py") if p.name != "__init__.py")
    assert not loose, f"companion/ holds only sub-packages, found {loose}"


@pytest.mark.parametrize("sub", sorted(COMPANION_ALLOWED))
def test_imports_flow_one_way_inside_companion(sub):
    for path in (ROOT / "companion" / sub).rglob("*.py"):
        names = _module_level_imports(path) | _function_level_imports(path)
        used = {n.split(".")[1] for n in names if n.startswith("companion.") and n.count(".") >= 1}
        bad = used - COMPANION_ALLOWED[sub] - {sub}
        assert not bad, f"{path.relative_to(ROOT)} imports companion.{sorted(bad)}"


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` (a path that returns to its start), or None."""
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*stack[stack.index(nxt):], nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def _import_graph() -> dict[str, set[str]]:
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        edges = set()
        for imported in _module_level_imports(path) | _function_level_imports(path):
            # "from pkg.mod import name" also lists "pkg.mod.name": keep real modules
            if imported in modules and imported != name and not name.startswith(imported + "."):
                edges.add(imported)
        graph[name] = edges
    return graph


def test_no_module_cycle():
    graph = _import_graph()
    # a package's __init__ re-exporting its modules is not a cycle of the modules
    inits = {n for n, p in _modules().items() if p.name == "__init__.py"}
    graph = {n: {m for m in e if m not in inits} for n, e in graph.items() if n not in inits}
    assert _cycle(graph) is None, " -> ".join(_cycle(graph) or [])


def test_the_cycle_check_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_no_function_level_import_of_a_project_module():
    bad = []
    for path in _library_files():
        rel = str(path.relative_to(ROOT))
        for name in sorted(_function_level_imports(path)):
            if (rel, name) not in LAZY_OK and not any(
                    (rel, m) in LAZY_OK for m in _modules() if name.startswith(m)):
                bad.append(f"{rel}: {name}")
    assert not bad, bad


def test_every_package_states_its_public_names():
    inits = [ROOT / pkg / "__init__.py" for pkg in PACKAGES]
    inits += sorted((ROOT / "companion").glob("*/__init__.py"))
    missing = []
    for init in inits:
        names = {t.id for node in _tree(init).body if isinstance(node, ast.Assign)
                 for t in node.targets if isinstance(t, ast.Name)}
        if "__all__" not in names:
            missing.append(str(init.relative_to(ROOT)))
    assert not missing, f"no __all__ in {missing}"


def test_sitl_models_do_not_depend_on_companion():
    for path in (ROOT / "sitl_harness" / "models").rglob("*.py"):
        assert not any(n.startswith("companion") for n in _module_level_imports(path))


def test_no_eval_or_exec_in_the_code():
    for path in _library_files():
        for node in ast.walk(_tree(path)):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                assert node.func.id not in {"eval", "exec"}, path


def test_library_files_are_small():
    big = {str(p.relative_to(ROOT)): n for p in _library_files()
           if (n := len(p.read_text().splitlines())) > MAX_FILE_LINES}
    assert not big, f"over {MAX_FILE_LINES} lines: {big}"


def test_library_functions_are_short():
    long = []
    for path in _library_files():
        for node in ast.walk(_tree(path)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = (node.end_lineno or node.lineno) - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({n})")
    assert not long, f"over {MAX_FUNCTION_LINES} lines: {long}"
