"""The threshold of a transparency head, chosen on a validation split and kept in its weights.

A head trained with binary cross-entropy on masks that cover a small part of the frame
tends to under-call the objects at probability 0.5. Every consumer (the mask metrics, policy
``auto``, ``<name>_mask.png``) thresholds at :data:`tode.metrics.MASK_THRESHOLD`, so rather
than carry a second threshold in the checkpoint, :func:`calibrate_mask_head` adds to the
head's output bias the shift of the logit that maximises the pooled mask IoU on a split
(a validation split: never a test split), which is the same as moving the threshold.

    from tode.data import open_dataset
    from tode.engine.calibrate import calibrate_mask_head
    val = open_dataset("transcg", "data/mix160", "val", preprocessing=model.preprocessing,
                       camera="d435", mask_policy="objects")
    shift, table = calibrate_mask_head(model, val)
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset

from tode.data import collate
from tode.metrics import mask_counts, pooled_mask_scores
from tode.models.common import split_output
from tode.models.tode_trans import mask_logit_conv

#: the shifts of the logit tried (logit units: +1 multiplies the odds by e), finest near 0
SHIFTS: tuple[float, ...] = tuple(round(0.1 * i, 1) for i in range(-30, 31))


def collect_mask_logits(model: nn.Module, dataset: Dataset, batch_size: int = 8
                        ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The transparency logits of ``model`` on every frame of ``dataset`` with the frames'
    masks and GT depths: three (N,1,H,W) tensors (float32 logits, bool masks, metres).
    ValueError for a model without the head."""
    model = model.eval()
    logits, masks, gts = [], [], []
    with torch.inference_mode():
        for batch in DataLoader(dataset, batch_size=batch_size, collate_fn=collate):
            _, logit = split_output(model(batch["rgb"], batch["depth"]))
            if logit is None:
                raise ValueError("the model has no transparency head (mask_head)")
            logits.append(logit.float())
            masks.append(batch["mask"].bool())
            gts.append(batch["depth_gt"])
    return torch.cat(logits), torch.cat(masks), torch.cat(gts)


def best_logit_shift(logits: torch.Tensor, masks: torch.Tensor, gts: torch.Tensor,
                     protocol: str = "transcg", shifts: Sequence[float] = SHIFTS
                     ) -> tuple[float, dict[float, float]]:
    """The shift added to ``logits`` (N,1,H,W) that maximises the mask IoU pooled over
    every frame (:func:`tode.metrics.mask_counts`' pixels: those whose GT ``protocol``
    scores), and the IoU of each shift tried. Ties go to the smallest shift in magnitude."""
    table = {float(s): float(pooled_mask_scores(mask_counts(logits + s, masks, gts,
                                                            protocol))["mask_iou"])
             for s in shifts}
    best = max(table, key=lambda s: (table[s], -abs(s)))
    return best, table


def calibrate_mask_head(model: nn.Module, dataset: Dataset, protocol: str = "transcg",
                        batch_size: int = 8) -> tuple[float, dict[float, float]]:
    """Add :func:`best_logit_shift` on ``dataset`` to the bias of the head's last layer
    (:func:`~tode.models.tode_trans.mask_logit_conv`), in place; returns the shift and
    the IoU table."""
    shift, table = best_logit_shift(*collect_mask_logits(model, dataset, batch_size),
                                    protocol)
    with torch.no_grad():
        mask_logit_conv(model).bias += shift
    return shift, table
