"""Atomic writes: nothing half-written, nothing left behind, the usual file mode; staged
folders: all of a run's files or none; the one reader of our safetensors header."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tode.data.preprocess import Preprocessing, PreprocessingError
from tode.errors import InputError
from tode.fileio import (
    atomic_path,
    read_safetensors_header,
    staged_folder,
    write_text_atomic,
)
from tode.names import META_DATA, META_MODEL, META_VERSION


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


def _save(path: Path, metadata: dict[str, str]) -> None:
    import torch
    from safetensors.torch import save_file

    save_file({"w": torch.arange(6, dtype=torch.float32).reshape(2, 3)}, str(path),
              metadata=metadata)


def test_the_header_reader_reads_what_save_file_recorded(tmp_path: Path) -> None:
    config = {"name": "tode", "mask_head": True}
    recorded = Preprocessing(size=(96, 72), depth_range=(0.2, 3.0), rgb_resize="bilinear")
    weights = tmp_path / "m.safetensors"
    _save(weights, {META_MODEL: json.dumps(config), META_DATA: json.dumps(recorded.to_dict()),
                    META_VERSION: "0"})
    assert read_safetensors_header(weights) == (config, recorded)
    older = tmp_path / "older.safetensors"  # no preprocessing recorded: the package default
    _save(older, {META_MODEL: json.dumps(config)})
    assert read_safetensors_header(older) == (config, Preprocessing())
    foreign = tmp_path / "foreign.safetensors"  # not ours
    _save(foreign, {"format": "pt"})
    assert read_safetensors_header(foreign) is None
    bad = tmp_path / "bad.safetensors"
    _save(bad, {META_MODEL: json.dumps(config), META_DATA: '{"size": [0, 48]}'})
    with pytest.raises(PreprocessingError, match=r"bad\.safetensors: recorded preprocessing: "
                                                  "size must"):
        read_safetensors_header(bad)
    broken = tmp_path / "broken.safetensors"
    broken.write_bytes(b"\x08" + bytes(7) + b"not json")
    with pytest.raises(InputError, match=r"broken\.safetensors: not a readable safetensors"):
        read_safetensors_header(broken)


def test_the_header_reader_needs_no_torch(tmp_path: Path) -> None:
    weights = tmp_path / "m.safetensors"
    _save(weights, {META_MODEL: json.dumps({"name": "tode"})})
    code = ("import sys; from tode.fileio import read_safetensors_header as read; "
            f"config, _ = read({str(weights)!r}); "
            "assert config == {'name': 'tode'} and 'torch' not in sys.modules, config")
    subprocess.run([sys.executable, "-c", code], check=True)
