"""Shared test settings: deterministic, small thread count for the 2-core machines."""

import atexit
import os
import shutil
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
torch.set_num_threads(2)
# exports of checkpoints for the ONNX engines go to a folder of this run, not ~/.cache; the
# folder (about 330 MB after a full run) is removed when the run ends, or a machine that runs
# the suite again and again fills its disk
if "TODE_CACHE_DIR" not in os.environ:
    os.environ["TODE_CACHE_DIR"] = tempfile.mkdtemp(prefix="tode-test-cache-")
    atexit.register(shutil.rmtree, os.environ["TODE_CACHE_DIR"], ignore_errors=True)


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)


#: the stand-in network's input size (width, height), pixels
HALF_METRE_NETWORK_SIZE = (32, 24)


class HalfMetreNetwork:
    """A stand-in network: 0.5 m everywhere; counts the frames it completes (thread-safe)."""

    def __init__(self) -> None:
        self.model_config: dict = {}
        self.frames = 0
        self._lock = threading.Lock()

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        with self._lock:
            self.frames += len(rgb)
        return np.full_like(depth, 0.5)


@pytest.fixture
def network(monkeypatch: pytest.MonkeyPatch) -> HalfMetreNetwork:
    """``tode complete`` with :class:`HalfMetreNetwork` as its model (no weights loaded)."""
    from tode.deploy import model_options
    from tode.deploy.completer import DepthCompleter

    runner = HalfMetreNetwork()
    monkeypatch.setattr(model_options, "load_completer", lambda *_a, **_k: DepthCompleter(
        runner, HALF_METRE_NETWORK_SIZE, (0.1, 5.0)))
    return runner
