"""Shared test settings: deterministic, small thread count for the 2-core machines."""

import os
import sys
import tempfile
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
torch.set_num_threads(2)
# exports of checkpoints for the ONNX engines go to a folder of this run, not ~/.cache
os.environ.setdefault("TODE_CACHE_DIR", tempfile.mkdtemp(prefix="tode-test-cache-"))


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)
