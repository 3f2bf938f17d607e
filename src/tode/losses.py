"""The TODE-Trans training loss: a masked depth term plus a surface-normal term, and for a
network with a transparency head (``mask_head``) an optional segmentation term.

    loss = D(mask & valid) + w * D(valid) + beta * (Nrm(mask & valid') + w * Nrm(valid'))
           [+ mask_weight * BCE(logit, mask; valid)]

with D the mean L1 (the authors' configs) or L2 (the paper) depth error in metres, or
(``"rmse"``) each image's root mean squared error averaged over the batch, which is what
the metrics report per frame; Nrm the mean (1 - cosine) between normals of the
back-projected prediction and ground truth, ``w`` = :data:`UNMASKED_WEIGHT`, ``valid`` =
GT >= :data:`MIN_GT_DEPTH` and ``valid'`` the pixels whose 3x3 cross holds no invalid GT
inside the image (pixels beyond the border do not count as invalid). These are the
authors' pixel sets exactly (``NOT cv2.dilate(gt < 0.01, cross)``; the transparent mask
itself is not dilated), so ``TodeLoss("l1", beta=0.1)`` is their objective. Means over an
empty set are 0, so the loss stays finite on frames with no transparent pixel or no valid
GT. BCE is the mean binary cross-entropy of the transparency logit against the mask over
the valid pixels (not in the paper; off with ``mask_weight`` 0, the default, which leaves
the other terms exactly as they are).

:class:`DistillLoss` is the same loss with a teacher network's outputs as the targets
(knowledge distillation of a smaller student; not in the paper).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from tode.geometry import dilate_cross, normals_from_depth
from tode.names import DEPTH_LOSSES, DepthLoss

#: weight of the all-valid-pixels terms relative to the transparent-mask terms
UNMASKED_WEIGHT = 0.01
#: GT below this (metres) is treated as invalid, as in the authors' code
MIN_GT_DEPTH = 0.01
#: normal-term weight of the authors' code (the paper writes 0.01: ``beta=0.01``)
DEFAULT_BETA = 0.1
#: added to each image's mean squared error before its square root (m^2), so the "rmse"
#: loss has a finite gradient when an image's error is zero
RMSE_EPS = 1e-8


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``values`` over ``mask`` (same shape), 0 when the mask is empty."""
    mask = mask.to(values.dtype)
    return (values * mask).sum() / mask.sum().clamp_min(1.0)


#: smoothing of the soft Dice term: a frame with no positive pixel and no predicted one
#: scores a Dice of 1 (no loss), not 0/0
DICE_SMOOTH = 1.0


def soft_dice_loss(prob: torch.Tensor, target: torch.Tensor, valid: torch.Tensor
                   ) -> torch.Tensor:
    """1 - soft Dice of ``prob`` against ``target`` (N,1,H,W in [0,1]) over ``valid``
    (N,1,H,W bool), per image (smoothed by :data:`DICE_SMOOTH`), averaged over the batch."""
    w = valid.to(prob.dtype)
    inter = (prob * target * w).sum(dim=(1, 2, 3))
    total = ((prob + target) * w).sum(dim=(1, 2, 3))
    return (1.0 - (2.0 * inter + DICE_SMOOTH) / (total + DICE_SMOOTH)).mean()


def mean_image_rmse(sq_err: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Per-image RMSE over ``mask`` of ``sq_err`` (N,1,H,W squared errors), averaged over
    the images whose mask is not empty; 0 when every mask is empty."""
    mask = mask.to(sq_err.dtype)
    count = mask.sum(dim=(1, 2, 3))
    mse = (sq_err * mask).sum(dim=(1, 2, 3)) / count.clamp_min(1.0)
    scored = (count > 0).to(sq_err.dtype)
    return ((mse + RMSE_EPS).sqrt() * scored).sum() / scored.sum().clamp_min(1.0)


class TodeLoss(nn.Module):
    """Depth + surface-normal loss.

    Args:
        depth_loss: "l1" (authors' configs), "l2" (the paper) or "rmse" (per-image RMSE,
            the metric itself; the demo's choice).
        beta: weight of the normal term (0.1 authors' code, 0.01 the paper; 0 disables).
        unmasked_weight: weight of the terms over all valid pixels.
        mask_weight: weight of the segmentation term, the mean binary cross-entropy of the
            transparency logit against the mask over the pixels with valid GT (0 = off;
            > 0 needs the logit of a network with ``mask_head``).
        dice_weight: weight of a soft Dice term (1 - Dice of the probability against the
            mask over the valid pixels, per image, averaged over the batch) beside the
            cross-entropy, for masks whose positives are rare (glass is a few per cent of
            a frame, and no pixel of a glass-free frame); 0 = off.
    """

    def __init__(self, depth_loss: DepthLoss = "l1", beta: float = DEFAULT_BETA,
                 unmasked_weight: float = UNMASKED_WEIGHT, mask_weight: float = 0.0,
                 dice_weight: float = 0.0) -> None:
        super().__init__()
        if depth_loss not in DEPTH_LOSSES:
            raise ValueError(f"depth_loss must be one of {DEPTH_LOSSES}, got {depth_loss!r}")
        if not mask_weight >= 0:
            raise ValueError(f"mask_weight must be >= 0, got {mask_weight!r}")
        if not dice_weight >= 0:
            raise ValueError(f"dice_weight must be >= 0, got {dice_weight!r}")
        self.depth_loss = depth_loss
        self.beta = beta
        self.unmasked_weight = unmasked_weight
        self.mask_weight = mask_weight
        self.dice_weight = dice_weight

    def forward(self, pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor,
                K: torch.Tensor, logit: torch.Tensor | None = None
                ) -> dict[str, torch.Tensor]:
        """pred, gt (N,1,H,W) metres; mask (N,1,H,W) bool, True = transparent; K (N,3,3)
        pixels, for the given resolution; logit (N,1,H,W) the transparency logit of a
        network with a mask head (needed when ``mask_weight`` > 0, else unused). Returns
        {"loss", "depth", "normal", "mask"} (scalars; "mask" the unweighted segmentation
        term, 0 when off); inputs are not modified."""
        gt = torch.nan_to_num(gt, nan=0.0, posinf=0.0, neginf=0.0)
        valid = gt >= MIN_GT_DEPTH
        masked = mask.bool() & valid
        diff = pred - gt
        if self.depth_loss == "rmse":
            sq_err = diff.square()
            depth = (mean_image_rmse(sq_err, masked)
                     + self.unmasked_weight * mean_image_rmse(sq_err, valid))
        else:
            err = diff.abs() if self.depth_loss == "l1" else diff.square()
            depth = masked_mean(err, masked) + self.unmasked_weight * masked_mean(err, valid)
        loss = depth
        normal = torch.zeros((), device=pred.device, dtype=pred.dtype)
        if self.beta:
            # the authors' sets: the valid GT eroded by a cross, where the image border
            # does not erode (OpenCV's dilation of the invalid set ignores the outside)
            valid_n = ~dilate_cross(~valid)
            masked_n = mask.bool() & valid_n
            n_pred = normals_from_depth(pred, K)
            n_gt = normals_from_depth(gt, K)
            cos_err = 1.0 - (n_pred * n_gt).sum(dim=1, keepdim=True)
            normal = (masked_mean(cos_err, masked_n)
                      + self.unmasked_weight * masked_mean(cos_err, valid_n))
            loss = depth + self.beta * normal
        seg = torch.zeros((), device=pred.device, dtype=pred.dtype)
        if self.mask_weight or self.dice_weight:
            if logit is None:
                raise ValueError("mask_weight or dice_weight > 0 needs the transparency "
                                 "logit (a network with mask_head)")
            weighted, seg = self._segmentation(logit, mask, valid)
            loss = loss + weighted
        return {"loss": loss, "depth": depth.detach(), "normal": normal.detach(),
                "mask": seg.detach()}

    def segmentation(self, logit: torch.Tensor, mask: torch.Tensor, gt: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor]:
        """The segmentation terms alone: logit (N,1,H,W) the transparency logit, mask
        (N,1,H,W) bool, or probabilities in [0, 1] as soft targets (a teacher's), gt
        (N,1,H,W) metres (its valid pixels are the ones scored) ->
        (the term added to the loss, ``mask_weight`` x BCE + ``dice_weight`` x (1 - Dice);
        the same terms unweighted, BCE [+ (1 - Dice)], for logging)."""
        valid = torch.nan_to_num(gt, nan=0.0, posinf=0.0, neginf=0.0) >= MIN_GT_DEPTH
        return self._segmentation(logit, mask, valid)

    def _segmentation(self, logit: torch.Tensor, mask: torch.Tensor, valid: torch.Tensor
                      ) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`segmentation` over the pixels ``valid`` (N,1,H,W bool)."""
        target = mask.to(logit.dtype)
        bce = masked_mean(F.binary_cross_entropy_with_logits(logit, target, reduction="none"),
                          valid)
        weighted = self.mask_weight * bce
        plain = bce
        if self.dice_weight:
            dice = soft_dice_loss(torch.sigmoid(logit), target, valid)
            weighted = weighted + self.dice_weight * dice
            plain = plain + dice
        return weighted, plain


class DistillLoss(nn.Module):
    """A student network's loss against a teacher's outputs on the same input:

        loss = depth_weight * (D_t + beta * Nrm_t)
               + mask_weight * BCE(logit, sigmoid(teacher_logit)) [+ dice_weight * (1 - Dice)]

    with D_t and Nrm_t :class:`TodeLoss`'s depth and normal terms with the teacher's depth
    as the target (its transparent-mask terms over the frame's mask, the rest over every
    pixel the teacher predicts), and the segmentation terms against the teacher's
    probability as a soft target over the pixels with valid GT, as the label's are. The
    gradient of each term vanishes where the student matches the teacher.

    Args:
        depth_loss, beta: as :class:`TodeLoss`'s.
        depth_weight: weight of the depth and normal terms.
        mask_weight, dice_weight: weights of the soft-target cross-entropy and soft Dice
            (0 = off; > 0 needs both networks' transparency logits).
    """

    def __init__(self, depth_loss: DepthLoss = "rmse", beta: float = DEFAULT_BETA,
                 depth_weight: float = 1.0, mask_weight: float = 1.0,
                 dice_weight: float = 0.0) -> None:
        super().__init__()
        if not depth_weight >= 0:
            raise ValueError(f"depth_weight must be >= 0, got {depth_weight!r}")
        self.depth_weight = depth_weight
        self.depth_terms = TodeLoss(depth_loss, beta)
        self.mask_terms = TodeLoss(depth_loss, beta, mask_weight=mask_weight,
                                   dice_weight=dice_weight)

    @property
    def uses_mask(self) -> bool:
        """Whether a segmentation term is on (the logits are then needed)."""
        return bool(self.mask_terms.mask_weight or self.mask_terms.dice_weight)

    def forward(self, pred: torch.Tensor, logit: torch.Tensor | None,
                teacher_depth: torch.Tensor, teacher_logit: torch.Tensor | None,
                mask: torch.Tensor, gt: torch.Tensor, K: torch.Tensor
                ) -> dict[str, torch.Tensor]:
        """pred, teacher_depth (N,1,H,W) metres; logit, teacher_logit (N,1,H,W) or None;
        mask (N,1,H,W) bool, the frame's transparent mask; gt (N,1,H,W) metres, the
        frame's GT (its valid pixels are the ones the segmentation terms score); K (N,3,3)
        pixels. Returns {"loss", "depth", "normal", "mask"} (scalars; "depth", "normal"
        and "mask" unweighted, "mask" 0 when off)."""
        terms = self.depth_terms(pred, teacher_depth.detach(), mask, K)
        loss = self.depth_weight * terms["loss"]
        seg = torch.zeros((), device=pred.device, dtype=pred.dtype)
        if self.uses_mask:
            if logit is None or teacher_logit is None:
                raise ValueError("the mask terms of distillation need the transparency "
                                 "logits of both the student and the teacher")
            weighted, seg = self.mask_terms.segmentation(
                logit, torch.sigmoid(teacher_logit.detach()), gt)
            loss = loss + weighted
        return {"loss": loss, "depth": terms["depth"], "normal": terms["normal"],
                "mask": seg.detach()}
