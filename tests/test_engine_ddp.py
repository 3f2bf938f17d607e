"""DDP: the run folder's write check does not race between the processes of one run."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from tode.engine.train import check_writable

#: concurrent callers and calls each of the write-check race test
PROBERS = 4
PROBES_EACH = 200


def test_write_check_does_not_race_between_processes(tmp_path: Path) -> None:
    # several processes of one run probe the same folder at the same moment
    folder = tmp_path / "run"
    start = threading.Barrier(PROBERS)

    def probe(_: int) -> None:
        start.wait()
        for _ in range(PROBES_EACH):
            check_writable(folder)

    with ThreadPoolExecutor(PROBERS) as pool:
        list(pool.map(probe, range(PROBERS)))
    assert list(folder.iterdir()) == []
