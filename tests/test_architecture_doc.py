"""docs/architecture.md names real files: every ``module.py`` in its package table lies in
that row's package, every command it lists is dispatched by ``tode/cli.py``, its layers
picture names real packages; and the house has no import circle, as it says."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import networkx as nx  # a dependency of torch

from tode.cli import COMMANDS

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "architecture.md"
SRC = ROOT / "src" / "tode"


def _table_rows() -> list[tuple[list[str], str, str]]:
    """(packages, what it holds, commands) of each row of the package table."""
    rows = []
    for line in DOC.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("| `tode") and len(cells) == 3:
            rows.append((re.findall(r"`(tode[.\w]*)`", cells[0]), cells[1], cells[2]))
    return rows


def test_every_file_of_the_package_table_exists() -> None:
    rows = _table_rows()
    assert len(rows) >= 10
    for packages, holds, commands in rows:
        files = re.findall(r"`(\w+\.py)`", holds + commands)
        folders = [SRC / p.split(".", 1)[1].replace(".", "/") for p in packages if "." in p]
        for name in files:
            assert any((folder / name).is_file() for folder in folders), (packages, name)


def test_every_command_of_the_table_is_dispatched() -> None:
    named = {m for _, _, commands in _table_rows()
             for m in re.findall(r"`tode (\w+)", commands)}
    assert named == set(COMMANDS)


def _imports(tree: ast.Module) -> list[str]:
    """The tode modules ``tree`` imports anywhere (functions included), except under ``if
    TYPE_CHECKING:`` and ``if __name__ == "__main__":`` (neither runs on import)."""
    found: list[str] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and ast.unparse(node.test) in (
                "TYPE_CHECKING", "__name__ == '__main__'"):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            found.extend(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.extend([node.module] + [f"{node.module}.{a.name}" for a in node.names])
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return [name for name in found if name == "tode" or name.startswith("tode.")]


def test_the_house_has_no_import_circle() -> None:
    modules = {".".join(f.relative_to(SRC.parent).with_suffix("").parts).removesuffix(
        ".__init__"): f for f in SRC.rglob("*.py")}

    def module_of(name: str) -> str:
        while name not in modules:
            name = name.rsplit(".", 1)[0]
        return name

    edges = {m: {module_of(n) for n in _imports(ast.parse(f.read_text()))} - {m}
             for m, f in modules.items()}
    # a module's own package __init__ runs before it anyway: not an edge of a circle
    edges = {m: {t for t in targets if not m.startswith(t + ".")} for m, targets in edges.items()}
    graph = nx.DiGraph([(m, t) for m, targets in edges.items() for t in targets])
    circles = [sorted(c) for c in nx.strongly_connected_components(graph) if len(c) > 1]
    assert circles == []


def test_the_layers_picture_names_real_packages() -> None:
    text = DOC.read_text()
    picture = text.split("## The layers", 1)[1].split("```")[1]
    named = set(re.findall(r"\b(tode\.\w+)", picture))
    assert len(named) >= 15
    for name in named:
        part = name.split(".", 1)[1]
        assert (SRC / part).is_dir() or (SRC / f"{part}.py").is_file(), name
