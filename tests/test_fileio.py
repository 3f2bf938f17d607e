"""Atomic writes: nothing half-written, nothing left behind, the usual file mode; staged
folders: all of a run's files or none."""

import os
from pathlib import Path

import pytest

from tode.fileio import atomic_path, staged_folder, write_text_atomic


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


def test_a_staged_folder_gives_all_of_its_files_or_none(tmp_path: Path) -> None:
    out = tmp_path / "new" / "out"
    with pytest.raises(KeyboardInterrupt), staged_folder(out) as stage:
        write_text_atomic(stage / "a.txt", "a")
        raise KeyboardInterrupt
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # not even the parent
    with staged_folder(out) as stage:
        write_text_atomic(stage / "a.txt", "a")
        write_text_atomic(stage / "b.txt", "b")
        assert not out.exists()  # nothing is there before the end
    assert {p.name: p.read_text() for p in out.iterdir()} == {"a.txt": "a", "b.txt": "b"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new"]
    with staged_folder(out) as stage:  # an existing folder: its files stay, names replaced
        write_text_atomic(stage / "b.txt", "b2")
    assert {p.name: p.read_text() for p in out.iterdir()} == {"a.txt": "a", "b.txt": "b2"}
