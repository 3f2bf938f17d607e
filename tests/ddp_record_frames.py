"""``python tests/ddp_record_frames.py train ...``: ``tode`` (``tode.cli.main``) with the
frames of every training step appended, per process, to
``$TODE_TEST_FRAMES_DIR/rank<R>.jsonl`` as ``{"epoch", "step", "frames"}`` lines.

Lightning's DDP launcher starts the other processes by re-running this script, so they
record too. Used by test_engine_ddp.py to see which frames each process trained on.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any

import torch

from tode.cli import main
from tode.engine.module import TodeModule

RECORD_DIR_VAR = "TODE_TEST_FRAMES_DIR"
_training_step = TodeModule.training_step


def recording_training_step(self: TodeModule, batch: dict[str, Any],
                            batch_idx: int) -> torch.Tensor:
    """:meth:`TodeModule.training_step`, after appending the batch's frame names."""
    line = {"epoch": self.current_epoch, "step": self.global_step,
            "frames": [meta["frame"] for meta in batch["meta"]]}
    record = Path(os.environ[RECORD_DIR_VAR]) / f"rank{self.global_rank}.jsonl"
    with record.open("a", encoding="utf-8") as handle:
        handle.write(json.dumps(line) + "\n")
    return _training_step(self, batch, batch_idx)


if __name__ == "__main__":
    TodeModule.training_step = recording_training_step  # type: ignore[method-assign]
    sys.exit(main())
