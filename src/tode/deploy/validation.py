"""The verdict rule for a mode against float32 on a validation set (docs/inference.md,
INT8): pooled over every frame of the set (each simulated camera's ``val_<camera>`` split
of the bundled model's renders and the real D435 frame with ground truth), a mode keeps
the accuracy when

- its masked RMSE (``transcg`` protocol, averaged over the frames) is within
  :data:`~tode.deploy.modes.RMSE_CHANGE_PCT` = 1% of float32's,
- its delta 1.05 (percent of masked pixels, averaged over the frames) within
  :data:`~tode.deploy.modes.DELTA_105_CHANGE_PT` = 0.5 points (the bounds of every mode),
  and
- its mask IoU (prediction >= 0.5 against the transparent mask, pooled over every scored
  pixel of every frame) within :data:`MASK_IOU_CHANGE` = 0.01 of float32's (for a model with
  a mask head).

``benchmarks/int8.py`` applies it (:func:`judge`) to the scores :func:`pooled` makes from
per-frame values; the per-camera and real-frame rows are reported beside it, not judged
one by one (a verdict on one frame is noise either way).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tode.deploy.modes import is_accuracy_preserving

#: a mode keeps the accuracy when its pooled mask IoU moves by at most this much
MASK_IOU_CHANGE = 0.01
#: columns of :func:`tode.metrics.frame_metrics`' values used here
RMSE_COLUMN, DELTA_105_COLUMN = 0, 3


@dataclass(frozen=True)
class Scores:
    """Pooled scores of one mode on a set of frames: ``rmse`` (metres) and ``delta_105``
    (percent), averaged over the frames with scored pixels, ``mask_iou`` pooled over every
    pixel (None without a mask head), ``frames`` counted in the means."""

    rmse: float
    delta_105: float
    mask_iou: float | None
    frames: int


def pooled(values: np.ndarray, nonempty: np.ndarray, counts: np.ndarray | None = None
           ) -> Scores:
    """:class:`Scores` of (N,6) per-frame metrics ``values`` (:func:`tode.metrics.frame_metrics`'
    columns: rmse, rel, mae, delta_105, delta_110, delta_125), their (N,) ``nonempty`` flags
    (frames without scored pixels are left out of the means) and (N,3) mask confusion
    counts (true positives, false positives, false negatives in pixels; None: no mask)."""
    values = np.asarray(values, dtype=np.float64)
    keep = np.asarray(nonempty, dtype=bool)
    frames = int(keep.sum())
    rmse = float(values[keep, RMSE_COLUMN].mean()) if frames else math.nan
    delta = float(values[keep, DELTA_105_COLUMN].mean()) if frames else math.nan
    iou = None
    if counts is not None:
        import torch

        from tode.metrics import pooled_mask_scores

        iou = pooled_mask_scores(torch.as_tensor(np.asarray(counts, np.int64)))["mask_iou"]
    return Scores(rmse, delta, iou, frames)


@dataclass(frozen=True)
class Verdict:
    """A mode's pooled changes from float32 and whether it keeps the accuracy: masked RMSE
    in % of float32's, delta 1.05 in points, mask IoU (None without a mask head)."""

    rmse_change_pct: float
    delta_105_change_pt: float
    mask_iou_change: float | None
    passes: bool


def judge(candidate: Scores, reference: Scores) -> Verdict:
    """The verdict of ``candidate`` against float32's ``reference`` on the same frames:
    passes when the RMSE and delta 1.05 changes keep the accuracy by the rule of every mode
    (:func:`tode.deploy.modes.is_accuracy_preserving`: 1% and 0.5 points) and, where both
    have a mask, the IoU moved by at most :data:`MASK_IOU_CHANGE` (either way)."""
    rmse_change = 100.0 * (candidate.rmse - reference.rmse) / reference.rmse
    delta_change = candidate.delta_105 - reference.delta_105
    iou_change = (None if candidate.mask_iou is None or reference.mask_iou is None
                  else candidate.mask_iou - reference.mask_iou)
    passes = (is_accuracy_preserving(rmse_change, delta_change)
              and (iou_change is None or abs(iou_change) <= MASK_IOU_CHANGE))
    return Verdict(rmse_change, delta_change, iou_change, bool(passes))
