"""Atomic writes: nothing half-written, nothing left behind, the usual file mode."""

import os
from pathlib import Path

import pytest

from tode.fileio import atomic_path, write_text_atomic


def test_atomic_writes_leave_no_temp_file_and_follow_the_umask(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    write_text_atomic(target, "old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("disk full")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]
    mask = os.umask(0o022)
    try:
        write_text_atomic(target, "new")
    finally:
        os.umask(mask)
    assert target.read_text() == "new"
    assert target.stat().st_mode & 0o777 == 0o644
