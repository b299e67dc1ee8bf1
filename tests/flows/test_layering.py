"""The layering rule of DESIGN.md: the library never imports Prefect, ``tasks`` or ``flows``
(only the command line may import ``flows``, lazily inside a command)."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _imports(path: Path) -> list[tuple[str, bool]]:
    """(imported top-level module, imported inside a function) for every import in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: list[tuple[str, bool]] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            if isinstance(child, ast.Import):
                found.extend((alias.name.split(".")[0], in_function) for alias in child.names)
            elif isinstance(child, ast.ImportFrom) and child.module and child.level == 0:
                found.append((child.module.split(".")[0], in_function))
            visit(child, inner)

    visit(tree, False)
    return found


def test_library_never_imports_prefect_tasks_or_flows():
    offenders = []
    for path in sorted((REPO / "fragtrack").rglob("*.py")):
        relative = path.relative_to(REPO).as_posix()
        command_line = relative == "fragtrack/cli.py" or relative.startswith("fragtrack/commands/")
        for module, in_function in _imports(path):
            if module in ("prefect", "prefect_dask", "tasks"):
                offenders.append(f"{relative} imports {module}")
            elif module == "flows" and not (command_line and in_function):
                offenders.append(f"{relative} imports flows outside a command function")
    assert offenders == []


def test_tasks_do_not_import_flows():
    offenders = [
        f"{path.relative_to(REPO)} imports flows"
        for path in sorted((REPO / "tasks").rglob("*.py"))
        for module, _ in _imports(path)
        if module == "flows"
    ]
    assert offenders == []
