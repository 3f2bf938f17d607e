"""The cache of the ONNX engines: checkpoints exported once per size (and quantized once,
for int8), and OpenVINO's compiled networks, so that a second ``tode complete`` on the
same model skips the export and the compile.

Compiled networks are kept with OpenVINO's export/import of a compiled model under a name
of our own (:func:`compiled_name`) rather than in OpenVINO's cache folder: OpenVINO's CPU
plugin recompiles an imported network at the precision of the import's configuration, not
the one it was exported at, and with its cache folder networks compiled at different
precisions were once mixed up (bf16 gave f16's output). The name holds everything the
compiled network depends on, and the runner checks the precision an import computes in
against the one recorded at compile time (``tests/test_deploy_modes.py`` holds a bf16 and
an f32 compile of one file apart).

Folder: ``$TODE_CACHE_DIR``, else ``$XDG_CACHE_HOME/tode``, else ``~/.cache/tode``; safe to
delete at any time (it is rebuilt on demand).
"""

from __future__ import annotations

import functools
import hashlib
import os
from collections.abc import Sequence
from pathlib import Path

from tode.deploy.onnx_format import ONNX_FORMAT_VERSION

#: the environment variable naming the cache folder (see :func:`cache_dir`)
CACHE_ENV = "TODE_CACHE_DIR"
#: hex digits of a checkpoint's SHA-256 in its export's cache name, and the read block
HASH_CHARS = 16
HASH_BLOCK_BYTES = 1 << 20


def cache_dir() -> Path:
    """Where exports of checkpoints for the ONNX engines are kept: ``$TODE_CACHE_DIR``,
    else ``$XDG_CACHE_HOME/tode``, else ``~/.cache/tode``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "tode"


def export_name(checkpoint: Path, size: tuple[int, int]) -> str:
    """The cache name of ``checkpoint``'s export at ``size``: its content hash, the size,
    the tode version (a new version may export differently) and the ONNX interface's
    version (:data:`~tode.deploy.onnx_format.ONNX_FORMAT_VERSION`: an export made before
    the mask output existed is not reused)."""
    from tode import __version__

    return (f"{file_digest(checkpoint)}-{size[0]}x{size[1]}-{__version__}"
            f"-onnx{ONNX_FORMAT_VERSION}.onnx")


def file_digest(path: Path) -> str:
    """The first :data:`HASH_CHARS` hex digits of the SHA-256 of ``path``'s content."""
    return _digest(Path(path).resolve(), Path(path).stat().st_mtime_ns)


@functools.lru_cache(maxsize=32)
def _digest(path: Path, mtime_ns: int) -> str:
    """(Memoised per file and modification time: an export is hashed for its name and
    for its compiled network's.)"""
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(HASH_BLOCK_BYTES), b""):
            digest.update(block)
    return digest.hexdigest()[:HASH_CHARS]


def _short(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:HASH_CHARS]


def compiled_name(onnx_path: Path, shapes: Sequence[Sequence[int]], precision: str,
                  threads: int | None, device: str = "CPU") -> str:
    """The cache name of OpenVINO's network compiled from ``onnx_path`` (its content hash)
    for the input ``shapes`` at ``precision`` with ``threads`` on ``device``, by this
    OpenVINO version for this CPU (model name and flags, :mod:`tode.deploy.cpu`: a cache
    folder shared by machines of one name with different units must not hand an AMX
    network to an AVX2 machine)."""
    import openvino

    from tode.deploy.cpu import current_cpu

    shape = "_".join("x".join(str(d) for d in s) for s in shapes)
    cpu = current_cpu()
    version = openvino.__version__.split("-")[0]
    return (f"{file_digest(onnx_path)}-{shape}-{precision}-{device}-t{threads or 'auto'}"
            f"-ov{version}-cpu{_short(repr((cpu.model, cpu.flags)))}.blob")

