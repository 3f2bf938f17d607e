"""docs/architecture.md names real files: every ``module.py`` in its package table lies in
that row's package, and every command it lists is dispatched by ``tode/cli.py``."""

from __future__ import annotations

import re
from pathlib import Path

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
