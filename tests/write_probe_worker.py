"""A process of tests/test_engine_ddp.py's race test, run as a separate interpreter
(``python write_probe_worker.py FOLDER PROBES GO_FILE``): wait until ``GO_FILE`` exists,
so that every process starts together, then probe one folder with
tode.fileio.check_writable many times. It imports no torch, so it starts in a fraction of a
second; an error ends it with a non-zero exit code."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from tode.fileio import check_writable

#: seconds between looks for the go file
POLL_S = 0.001


def probe(folder: Path, probes: int, go: Path) -> None:
    """Probe ``folder`` ``probes`` times once ``go`` exists."""
    while not go.exists():
        time.sleep(POLL_S)
    for _ in range(probes):
        check_writable(folder, "run folder")


if __name__ == "__main__":
    probe(Path(sys.argv[1]), int(sys.argv[2]), Path(sys.argv[3]))
