"""Nothing a user has is overwritten: the rules of every output folder of ``tode complete``
and ``tode live --out``.

1. **Inputs are never outputs.** :func:`check_inputs_kept` refuses, before the model
   loads, any output path that is an input, resolves to one (links, ``..``), is the same
   file (hard links) or differs from one only in letter case (the same file on the
   case-insensitive file systems of macOS and Windows). ``--out`` may be the input
   folder where no name collides.
2. **Only tode's own files are ever replaced.** Each output folder holds a record,
   :data:`MANIFEST_NAME`, of the files tode wrote there: per file its SHA-256 and a digest
   of the settings that made it (:func:`settings_digest`: checkpoint, mode, policy,
   outputs). A file in the way that the record does not list, or whose content changed
   since, is the user's: the run is refused, naming it (:meth:`OutputRecord.plan`).
3. **Frames already written are skipped.** A frame whose every output is recorded with
   the same settings and unchanged is not completed again (a run that was stopped, or one
   that a folder's new frames extend, goes on where it was); with other settings the run
   is refused unless ``--overwrite`` asks to replace tode's own files. Nothing else is
   ever removed, and never the folder (it may hold the inputs).
4. **Several writers, one record.** Runs that publish frame by frame (``tode complete
   --shard K/N``, ``--executor ray``: several processes, possibly on several machines,
   writing into one folder) append one line per frame to :data:`JOURNAL_NAME` and move
   the frame's files into place (:meth:`OutputRecord.publish`), under an exclusive
   ``flock`` of :data:`LOCK_NAME`; reading the record replays the journal, and a run's
   end folds it into :data:`MANIFEST_NAME` under the same lock
   (:meth:`OutputRecord.compact`). Appending a line costs the same whatever the folder
   holds (rewriting the whole record per frame would grow with it), and no writer can
   lose another's entries.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tode.errors import InputError
from tode.fileio import write_text_atomic

#: the record of the files tode wrote into an output folder
MANIFEST_NAME = "tode-outputs.json"
MANIFEST_VERSION = 1
#: what the record keeps of each file
ENTRY_KEYS = ("sha256", "settings", "frame")
#: blocks in which output files are hashed
HASH_BLOCK_BYTES = 1 << 20
#: the record's journal: one JSON line per frame published since the last compaction
JOURNAL_NAME = "tode-outputs.journal"
#: locked (``flock``, exclusive) while the record or its journal is read or written
LOCK_NAME = ".tode-outputs.lock"


@contextlib.contextmanager
def record_lock(folder: Path) -> Iterator[None]:
    """Hold the exclusive lock of ``folder``'s record (``folder`` must exist): every
    writer of the record and its journal, on this machine or on another one sharing the
    file system (``flock`` on NFS needs lock support), takes it."""
    with open(Path(folder) / LOCK_NAME, "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _key(path: Path) -> str:
    """``path`` made absolute, links and ``..`` resolved, letter case folded: two paths
    with the same key may be one file."""
    return str(Path(path).resolve()).casefold()


def collides(a: Path, b: Path) -> bool:
    """Whether writing ``a`` may overwrite ``b``: the same path once resolved, the same
    path but for letter case, or the same existing file (a hard link)."""
    if _key(a) == _key(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist
        return False


def check_inputs_kept(inputs: Iterable[Path], outputs: Iterable[Path]) -> None:
    """InputError naming both files when an output path collides (:func:`collides`) with
    an input path; nothing is read or written."""
    given = [Path(p) for p in inputs]
    keys = {_key(p): p for p in given}
    for out in outputs:
        out = Path(out)
        hit = keys.get(_key(out)) or next((p for p in given if collides(out, p)), None)
        if hit is not None:
            raise InputError(f"{out}: would overwrite the input {hit} (choose another --out)")


def file_sha256(path: Path) -> str:
    """The hex SHA-256 of ``path``'s content."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(HASH_BLOCK_BYTES), b""):
            digest.update(block)
    return digest.hexdigest()


def settings_digest(settings: Mapping[str, Any]) -> str:
    """A short digest of the settings (JSON-able values) that made a run's outputs."""
    text = json.dumps(dict(settings), sort_keys=True, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


@dataclass
class OutputRecord:
    """The record (:data:`MANIFEST_NAME`) of the files tode wrote into ``folder``:
    ``files`` maps each file name to its ``sha256``, ``settings`` digest and ``frame``
    name."""

    folder: Path
    files: dict[str, dict[str, str]] = field(default_factory=dict)
    #: the folder's files by case-folded name, listed once (None: not yet)
    _present: dict[str, Path] | None = field(default=None, repr=False)
    #: :meth:`owns`' answers by file name, each file hashed once
    _owned: dict[str, bool] = field(default_factory=dict, repr=False)
    #: the recorded file names of each frame (None: not indexed yet)
    _by_frame: dict[str, set[str]] | None = field(default=None, repr=False)

    @property
    def path(self) -> Path:
        """The record's own file."""
        return self.folder / MANIFEST_NAME

    @property
    def journal(self) -> Path:
        """The record's journal (:data:`JOURNAL_NAME`)."""
        return self.folder / JOURNAL_NAME

    @classmethod
    def load(cls, folder: Path) -> OutputRecord:
        """The record of ``folder`` with its journal replayed (empty when there is
        none), read under the folder's lock when it exists; InputError when it is not one
        tode wrote. The lock is taken where a publishing run left its file (a run that
        publishes nothing frame by frame adds no file to the folder)."""
        folder = Path(folder)
        if not (folder / LOCK_NAME).is_file():
            return cls._read(folder)
        with record_lock(folder):
            return cls._read(folder)

    @classmethod
    def _read(cls, folder: Path) -> OutputRecord:
        """The record and its journal as they are on disk (the caller holds the lock)."""
        record = cls(folder)
        if record.path.is_file():
            record._read_manifest()
        if record.journal.is_file():
            record._replay()
        return record

    def _replay(self) -> None:
        """Apply the journal's lines in order; a line that does not parse is the torn
        last write of a killed run, whose files were never moved into place."""
        for line in self.journal.read_text(encoding="utf-8").splitlines():
            try:
                entry = json.loads(line)
                frame, settings, hashes = entry["frame"], entry["settings"], entry["files"]
            except (ValueError, KeyError, TypeError):
                continue
            for name in [n for n, e in self.files.items() if e["frame"] == frame]:
                del self.files[name]
            for name, sha in hashes.items():
                self.files[name] = {"sha256": sha, "settings": settings, "frame": frame}

    def _read_manifest(self) -> None:
        """Read :data:`MANIFEST_NAME` into :attr:`files`."""
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
            files = data["files"]
            if data.get("version") != MANIFEST_VERSION or not isinstance(files, dict):
                raise ValueError("unknown layout")
            self.files = {str(k): {key: str(v[key]) for key in ENTRY_KEYS}
                          for k, v in files.items()}
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as err:
            raise InputError(f"{self.path}: not a record of tode's outputs ({err}); move it "
                             "away or choose another --out") from None

    def owns(self, path: Path) -> bool:
        """Whether ``path`` (in the folder) is a file tode wrote, unchanged since (each
        file hashed once per record)."""
        name = Path(path).name
        if name not in self._owned:
            entry = self.files.get(name)
            self._owned[name] = entry is not None and Path(path).is_file() and \
                file_sha256(path) == entry["sha256"]
        return self._owned[name]

    def existing(self, names: Iterable[str]) -> list[Path]:
        """The files of the folder in the way of ``names`` (the same name but for letter
        case included), in the order of ``names``; the folder is listed once per record,
        so the files a run adds meanwhile are not in the way."""
        if self._present is None:
            self._present = ({p.name.casefold(): p for p in self.folder.iterdir()}
                             if self.folder.is_dir() else {})
        return [self._present[n.casefold()] for n in names if n.casefold() in self._present]

    def plan(self, paths: Iterable[Path], settings: str | None, overwrite: bool) -> bool:
        """Whether a frame whose outputs are ``paths`` is to be written (True) or was
        written already (False: each file recorded with ``settings`` and unchanged; a
        frame with some of them missing and the others so is written again).
        InputError naming the file when one in the way is not tode's (or was changed), or
        was written with other settings and ``overwrite`` is false. ``settings`` None:
        only the first check (before the model, and so the settings, are known)."""
        names = [Path(p).name for p in paths]
        existing = self.existing(names)
        if not existing:
            return True
        for path in existing:
            if path.name not in names or not self.owns(path):
                raise InputError(f"{path}: exists and is not an unchanged output of tode (it "
                                 "is kept: move it away or choose another --out)")
        if settings is None or overwrite:
            return True
        if all(self.files[p.name]["settings"] == settings for p in existing):
            # every output there: done; some missing (a run killed while it moved the
            # frame's files into place, or one removed since): written again
            return len(existing) != len(names)
        raise InputError(f"{existing[0]}: written by an earlier tode run with other settings "
                         "or outputs (--overwrite replaces tode's own outputs)")

    def add(self, frame: str, paths: Iterable[Path], settings: str,
            hashes: Mapping[str, str] | None = None) -> None:
        """Record the files ``paths`` (in the folder) as the outputs of ``frame`` written
        with ``settings`` (hashing them, unless ``hashes`` gives each name's SHA-256), and
        remove the frame's earlier outputs that this run did not write again (tode's own,
        unchanged: stale ones of other settings)."""
        paths = [Path(p) for p in paths]
        names = {p.name for p in paths}
        if self._by_frame is None:
            self._by_frame = {}
            for name, entry in self.files.items():
                self._by_frame.setdefault(entry["frame"], set()).add(name)
        earlier = self._by_frame.setdefault(frame, set())
        for name in sorted(earlier - names):
            stale = self.folder / name
            if self.owns(stale):
                stale.unlink()
            del self.files[name]
        earlier.clear()
        earlier.update(names)
        for path in paths:
            self._owned.pop(path.name, None)
            sha = hashes[path.name] if hashes is not None else file_sha256(path)
            self.files[path.name] = {"sha256": sha, "settings": settings, "frame": frame}

    def save(self) -> None:
        """Write the record atomically into the folder."""
        write_text_atomic(self.path, json.dumps({"version": MANIFEST_VERSION,
                                                 "files": self.files}, indent=1,
                                                sort_keys=True) + "\n")

    def publish(self, frame: str, staged: Iterable[Path], settings: str) -> None:
        """Publish one frame whose files ``staged`` were written whole into a folder on
        the record's folder's file system: under the folder's lock, a journal line with their
        hashes is appended and flushed, then each file is renamed into the folder and the
        frame's earlier outputs that it does not replace are removed (as :meth:`add`).
        A run killed before the line is whole leaves the frame unpublished; one killed
        between the renames leaves a frame whose record lists a file that is missing, which
        :meth:`plan` treats as not done, so the next run writes it again."""
        staged = [Path(p) for p in staged]
        hashes = {p.name: file_sha256(p) for p in staged}
        line = json.dumps({"frame": frame, "settings": settings, "files": hashes},
                          sort_keys=True) + "\n"
        with record_lock(self.folder):
            with self.journal.open("a+b") as journal:
                if journal.tell() and (journal.seek(-1, os.SEEK_END), journal.read(1))[1] \
                        != b"\n":  # a torn line of a killed run: keep it apart
                    journal.write(b"\n")
                journal.write(line.encode("utf-8"))
                journal.flush()
                os.fsync(journal.fileno())
            for path in staged:
                os.replace(path, self.folder / path.name)
            self.add(frame, [self.folder / p.name for p in staged], settings, hashes)

    def compact(self) -> None:
        """Fold the journal into :data:`MANIFEST_NAME` (every writer's entries, read again
        under the lock) and remove it; this record becomes what is on disk (nothing is
        done where there is no journal)."""
        if not self.journal.is_file():  # nothing published frame by frame: no lock file
            return
        with record_lock(self.folder):
            merged = self._read(self.folder)
            if self.journal.is_file():  # else another writer folded it meanwhile
                merged.save()
                self.journal.unlink()
        self.files = merged.files
        self._by_frame = None
        self._owned.clear()
