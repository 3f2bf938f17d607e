"""Atomic file writing (nothing a user has is ever left half-written), the check that a
folder is writable, and the one reader of our safetensors weights' header."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tode.errors import InputError
from tode.names import META_DATA, META_MODEL

if TYPE_CHECKING:
    from tode.data.preprocess import Preprocessing

#: the mode ``open()`` creates files with, before the umask
_DEFAULT_MODE = 0o666


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def publish(tmp: str | os.PathLike[str], path: str | os.PathLike[str]) -> None:
    """Rename the finished temporary file ``tmp`` onto ``path`` (atomic on one file
    system), with the mode a plain ``open()`` would have given it (mkstemp makes files
    private, 0600)."""
    os.chmod(tmp, _DEFAULT_MODE & ~_current_umask())
    os.replace(tmp, path)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    The temporary file keeps ``path``'s suffix so libraries that pick a format from the
    extension (OpenCV, safetensors, Lightning) still work. On any exception the
    temporary file is removed and ``path`` is left untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f"{path.suffix}.part{path.suffix}",
                               dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        publish(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


@contextlib.contextmanager
def staged_folder(folder: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield an empty temporary folder on ``folder``'s file system for files meant for
    ``folder``; when the block ends without an exception every file in it is moved into
    ``folder`` (created with its parents if missing; files of the same names replaced).
    On any exception (Ctrl-C included) it is removed with what it holds and ``folder`` is
    left as it was (not even created), so a run gives all of its files or none."""
    folder = Path(folder)
    base = next(p for p in (folder, *folder.parents) if p.exists())  # the root always does
    stage = Path(tempfile.mkdtemp(prefix=".tode-staged-", dir=base))
    try:
        yield stage
        folder.mkdir(parents=True, exist_ok=True)
        for path in sorted(stage.iterdir()):
            os.replace(path, folder / path.name)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))


#: name prefix of the file :func:`check_writable` writes and removes
WRITE_PROBE_PREFIX = ".write-test."


def check_writable(folder: str | os.PathLike[str], what: str = "folder") -> None:
    """Create ``folder`` and prove a file can be written there, else
    :class:`~tode.errors.InputError` naming it as ``what`` (e.g. "run folder").

    Several processes may call this at once on the same folder (every process of a DDP
    run does), so each writes and removes a probe file of its own (a unique temporary
    name), never a shared one.
    """
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=WRITE_PROBE_PREFIX, dir=folder)
        try:
            with os.fdopen(fd, "wb") as handle:
                handle.write(b"ok")
        finally:
            os.unlink(probe)
    except OSError as err:
        raise InputError(f"{folder}: {what} is not writable ({err.strerror or err})") from err


def read_safetensors_header(path: str | os.PathLike[str]
                            ) -> tuple[dict[str, Any], Preprocessing] | None:
    """(model config, preprocessing) that our safetensors weights record in their metadata
    (keys :data:`tode.names.META_MODEL` and :data:`tode.names.META_DATA`, as
    :func:`tode.models.save_checkpoint` writes them), read from the file's header alone,
    without torch or the weights: the one reader of that header, for
    :func:`tode.models.load_checkpoint` and the ONNX engines. None for a file without
    :data:`~tode.names.META_MODEL`; a file safetensors cannot read raises
    :class:`~tode.errors.InputError`, a bad recorded preprocessing
    :class:`~tode.data.preprocess.PreprocessingError` naming the file (the package default
    for what the file does not record: :meth:`Preprocessing.from_dict
    <tode.data.preprocess.Preprocessing.from_dict>`)."""
    from safetensors import SafetensorError, safe_open

    from tode.data.preprocess import Preprocessing

    try:
        with safe_open(str(path), framework="numpy") as fh:
            metadata = fh.metadata() or {}
    except (SafetensorError, OSError, ValueError) as err:
        raise InputError(f"{path}: not a readable safetensors file ({err})") from err
    if META_MODEL not in metadata:
        return None
    return (json.loads(metadata[META_MODEL]),
            Preprocessing.from_dict(json.loads(metadata.get(META_DATA, "{}")), path))
