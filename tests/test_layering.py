"""The shared library (src/workcell) imports no component package.

workcell holds the ROS contract, records, conversions, metrics, dataset format, bags and the command; the
components (sim_bridge, dreamup3d_perception, apex_tracker, rearrange_planner, and any package added under
src/) depend on it, never the other way round. A static scan (ast) of every module checks that no ``import``
statement and no ``importlib.import_module`` / ``__import__`` call names a component. Components are reached
only through the two name registries, which import a module when its entry is used: ``COMMANDS`` of
workcell/cli/main.py (subcommands such as ``dataset generate`` in sim_bridge) and ``PIPELINES`` of
workcell/pipelines.py (perception models); and through entry points the components declare in their
setup.py (``workcell.object_symmetry``, read by bag evaluation; ``workcell.dataset_kinds``, read by the command).
"""

from __future__ import annotations

import ast
import importlib.util
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LIBRARY = REPO / "src" / "workcell" / "workcell"
COMPONENTS = sorted(p.name for p in (REPO / "src").iterdir() if (p / "setup.py").is_file() and p.name != "workcell")
REGISTRIES = {LIBRARY / "cli" / "main.py", LIBRARY / "pipelines.py"}
MODULES = sorted(LIBRARY.rglob("*.py"))
MODULE_NAME = re.compile(r"^(?P<top>[A-Za-z_]\w*)(\.\w+)*(:\w+(\.\w+)*)?$")


def _top(name: str) -> str:
    return name.split(".", 1)[0]


def _docstrings(tree: ast.AST) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                out.add(id(body[0].value))
    return out


def component_imports(path: Path) -> list[str]:
    """'line: what' for every import of a component in ``path`` (statements and dynamic imports)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            f = node.func
            fname = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            if fname in ("import_module", "__import__", "find_spec") and isinstance(node.args[0].value, str):
                names = [node.args[0].value]
        found += [(node.lineno, n) for n in names if _top(n) in COMPONENTS]
    return [f"{line}: {n}" for line, n in sorted(found)]


def component_names(path: Path) -> list[str]:
    """'line: string' for every string constant (docstrings aside) that names a component's module."""
    tree = ast.parse(path.read_text(), filename=str(path))
    skip = _docstrings(tree)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skip:
            m = MODULE_NAME.match(node.value)
            if m and m["top"] in COMPONENTS and "." in node.value.split(":")[0]:
                out.append((node.lineno, node.value))
    return [f"{line}: {v}" for line, v in sorted(out)]


def test_the_components_are_found() -> None:
    assert {"sim_bridge", "dreamup3d_perception", "apex_tracker", "rearrange_planner"} <= set(COMPONENTS)
    assert len(MODULES) > 50 and REGISTRIES <= set(MODULES)


@pytest.mark.parametrize("path", MODULES, ids=[str(p.relative_to(LIBRARY)) for p in MODULES])
def test_no_library_module_imports_a_component(path: Path) -> None:
    assert component_imports(path) == [], f"{path.relative_to(REPO)} imports a component package"
    if path not in REGISTRIES:
        assert component_names(path) == [], f"{path.relative_to(REPO)} names a component module outside the registries"


def test_the_scan_sees_imports_of_every_kind(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text(
        '"""Docstrings may mention sim_bridge.core.catalogue."""\n'
        "import sim_bridge.core\n"
        "from apex_tracker.pipeline import make_apex\n"
        "def f():\n"
        "    from rearrange_planner import demo\n"
        "    import importlib\n"
        "    return importlib.import_module('dreamup3d_perception.checkpoint')\n"
        "TARGET = 'sim_bridge.datasets.cli_generate'\n"
    )
    assert component_imports(bad) == [
        "2: sim_bridge.core",
        "3: apex_tracker.pipeline",
        "5: rearrange_planner",
        "7: dreamup3d_perception.checkpoint",
    ]
    assert component_names(bad) == ["7: dreamup3d_perception.checkpoint", "8: sim_bridge.datasets.cli_generate"]


def test_registry_entries_name_modules_that_exist() -> None:
    from workcell.cli.main import COMMANDS
    from workcell.pipelines import PIPELINES

    def modules(table: dict) -> list[str]:
        out = []
        for target, _ in table.values():
            out += modules(target) if isinstance(target, dict) else [str(target)]
        return out

    names = modules(COMMANDS) + [v.partition(":")[0] for v in PIPELINES.values()]
    leaves = [n for n in names if _top(n) in COMPONENTS]
    assert "sim_bridge.datasets.cli_generate" in leaves and "sim_bridge.datasets.bench" in leaves
    for name in names:
        assert importlib.util.find_spec(name) is not None, name
