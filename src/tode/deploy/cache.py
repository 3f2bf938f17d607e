"""The cache of the ONNX engines: checkpoints exported once per size, so that a second
``tode complete`` on the same model skips the export. (OpenVINO's own compiled-network
cache is not used: with it, networks compiled at different precisions were mixed up.)

Folder: ``$TODE_CACHE_DIR``, else ``$XDG_CACHE_HOME/tode``, else ``~/.cache/tode``; safe to
delete at any time (it is rebuilt on demand).
"""

from __future__ import annotations

import hashlib
import os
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

    digest = hashlib.sha256()
    with checkpoint.open("rb") as f:
        for block in iter(lambda: f.read(HASH_BLOCK_BYTES), b""):
            digest.update(block)
    return (f"{digest.hexdigest()[:HASH_CHARS]}-{size[0]}x{size[1]}-{__version__}"
            f"-onnx{ONNX_FORMAT_VERSION}.onnx")

