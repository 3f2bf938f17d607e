"""Depth-completion metrics under the protocols the literature uses.

Per frame, on a pixel set P: RMSE, REL, MAE (metres) and delta_t = 100 x fraction of P
with max(d/d*, d*/d) < t for t in 1.05, 1.10, 1.25; then the mean over frames. P is the
given mask (the transparent mask for the "masked" numbers tables report) AND finite GT > 0
inside the protocol's depth range. A prediction <= 0 (or NaN) is never a delta hit.
Everything is computed at the protocol's resolution: inputs of another size are resized
with OpenCV's nearest-neighbour rule first.

Frames whose P is empty are counted in ``empty_frames``. Under ``transcg`` and
``cleargrasp`` they are left out of the means; under ``tode`` they are scored as the
authors' metric code scores them (every sum divided by count + 1e-8: error 0 and delta 0%)
and counted in the means, so that protocol reproduces their published numbers.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torchmetrics import Metric

from tode.geometry import resize_nearest
from tode.protocols import PROTOCOLS, Protocol, get_protocol  # noqa: F401  (public here too)

METRIC_KEYS = ("rmse", "rel", "mae", "delta_105", "delta_110", "delta_125")
#: scores of a predicted transparency mask (fractions in [0, 1]), in :func:`mask_scores` order
MASK_KEYS = ("mask_iou", "mask_f1", "mask_precision", "mask_recall")
#: a pixel is predicted transparent where sigmoid(logit) >= this
MASK_THRESHOLD = 0.5
DELTA_THRESHOLDS = (1.05, 1.10, 1.25)
PERCENT = 100.0
#: the authors' metric code divides every per-frame sum by (pixel count + this)
AUTHORS_COUNT_EPS = 1e-8


def _as_batch(x: torch.Tensor | np.ndarray, name: str) -> torch.Tensor:
    t = torch.as_tensor(np.asarray(x) if not isinstance(x, torch.Tensor) else x)
    if t.dim() == 4:
        if t.shape[1] != 1:
            raise ValueError(f"{name} must be (N,1,H,W) or (N,H,W), got {tuple(t.shape)}")
        t = t[:, 0]
    if t.dim() == 2:
        t = t[None]
    if t.dim() != 3:
        raise ValueError(f"{name} must be (N,1,H,W) or (N,H,W), got {tuple(t.shape)}")
    return t


def valid_gt(gt: torch.Tensor, protocol: Protocol | str) -> torch.Tensor:
    """Bool, ``gt``'s shape: the GT depths (metres) ``protocol`` scores, finite, > 0 and
    inside its depth range."""
    proto = get_protocol(protocol) if isinstance(protocol, str) else protocol
    lo, hi = proto.depth_range
    finite = torch.isfinite(gt)
    safe = torch.where(finite, gt, torch.zeros_like(gt))
    return finite & (safe > 0) & (safe >= lo) & (safe <= hi)


def frame_metrics(pred: torch.Tensor | np.ndarray, gt: torch.Tensor | np.ndarray,
                  mask: torch.Tensor | np.ndarray, protocol: str = "transcg"
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-frame metrics.

    Args:
        pred, gt: (N,1,H,W) or (N,H,W) depth in metres (tensors or arrays).
        mask: same shape, bool (or 0/1): the pixels to score.
        protocol: a key of :data:`PROTOCOLS`.

    Returns:
        (N,6) float64 metrics in :data:`METRIC_KEYS` order and (N,) bool, True where the
        frame's pixel set is not empty. Empty frames' rows are NaN, or 0 under a protocol
        that scores them (``tode``).
    """
    proto = get_protocol(protocol)
    pred_t, gt_t, mask_t = (_as_batch(x, n) for x, n in ((pred, "pred"), (gt, "gt"),
                                                         (mask, "mask")))
    if not (pred_t.shape == gt_t.shape == mask_t.shape):
        raise ValueError(f"pred {tuple(pred_t.shape)}, gt {tuple(gt_t.shape)} and mask "
                         f"{tuple(mask_t.shape)} must have the same shape")
    pred_t, gt_t, mask_t = (resize_nearest(x, proto.size) for x in (pred_t, gt_t, mask_t))
    pred64 = pred_t.detach().to(torch.float64)
    gt64 = gt_t.detach().to(torch.float64)
    gt_safe = torch.where(torch.isfinite(gt64), gt64, torch.zeros_like(gt64))
    pixels = mask_t.bool() & valid_gt(gt64, proto)
    count = pixels.sum(dim=(1, 2)).to(torch.float64)
    nonempty = count > 0
    denom = count + AUTHORS_COUNT_EPS if proto.score_empty else count.clamp_min(1.0)
    gt_div = torch.where(pixels, gt_safe, torch.ones_like(gt_safe))
    err = torch.where(pixels, pred64 - gt_safe, torch.zeros_like(gt_safe))
    rmse = (err.square().sum(dim=(1, 2)) / denom).sqrt()
    mae = err.abs().sum(dim=(1, 2)) / denom
    rel = (err.abs() / gt_div).sum(dim=(1, 2)) / denom
    with torch.no_grad():
        # a prediction <= 0 (-0.0 included, whose ratio would be -inf) or NaN is no hit
        ratio = torch.maximum(pred64 / gt_div, gt_div / pred64)
        hits = pixels & (pred64 > 0)
    deltas = [PERCENT * (hits & (ratio < t)).sum(dim=(1, 2)).to(torch.float64) / denom
              for t in DELTA_THRESHOLDS]
    values = torch.stack([rmse, rel, mae, *deltas], dim=1)
    if not proto.score_empty:
        values[~nonempty] = math.nan
    return values, nonempty


def _summary(sums: torch.Tensor, frames: int, empty: int) -> dict[str, float | int]:
    out: dict[str, float | int] = {
        key: (float(sums[i]) / frames if frames else math.nan) for i, key in enumerate(METRIC_KEYS)}
    out["frames"] = int(frames)
    out["empty_frames"] = int(empty)
    return out


def compute_metrics(pred: torch.Tensor | np.ndarray, gt: torch.Tensor | np.ndarray,
                    mask: torch.Tensor | np.ndarray, protocol: str = "transcg"
                    ) -> dict[str, float | int]:
    """Frame-averaged metrics: ``rmse rel mae`` (metres), ``delta_105 delta_110
    delta_125`` (percent), ``frames`` (frames in the means) and ``empty_frames`` (frames
    whose pixel set was empty: left out of the means, or under ``tode`` scored as 0 and
    included). See :func:`frame_metrics` for the arguments."""
    return summarize(*frame_metrics(pred, gt, mask, protocol), protocol)


def summarize(values: torch.Tensor, nonempty: torch.Tensor, protocol: str = "transcg"
              ) -> dict[str, float | int]:
    """:func:`compute_metrics`'s dict from :func:`frame_metrics`'s per-frame (N,6) values
    and (N,) non-empty flags (e.g. gathered from several processes, in frame order)."""
    scored = _scored(nonempty, protocol)
    return _summary(values[scored].sum(dim=0), int(scored.sum()), int((~nonempty).sum()))


def _scored(nonempty: torch.Tensor, protocol: str) -> torch.Tensor:
    """The frames that count in the means: all under a protocol that scores empty frames,
    else the non-empty ones."""
    return torch.ones_like(nonempty) if get_protocol(protocol).score_empty else nonempty


class DepthMetrics(Metric):
    """Streaming :func:`compute_metrics` (a torchmetrics ``Metric``: its sums are
    all-reduced across processes under DDP). ``compute()`` returns the same dict."""

    full_state_update = False
    higher_is_better = None

    def __init__(self, protocol: str = "transcg", **kwargs: object) -> None:
        super().__init__(**kwargs)
        self.protocol = get_protocol(protocol).name
        self.add_state("sums", default=torch.zeros(len(METRIC_KEYS), dtype=torch.float64),
                       dist_reduce_fx="sum")
        self.add_state("frames", default=torch.zeros((), dtype=torch.int64), dist_reduce_fx="sum")
        self.add_state("empty_frames", default=torch.zeros((), dtype=torch.int64),
                       dist_reduce_fx="sum")

    def update(self, pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> None:
        """Add a batch: (N,1,H,W) or (N,H,W) pred and gt (metres) and mask (bool)."""
        values, nonempty = frame_metrics(pred, gt, mask, self.protocol)
        scored = _scored(nonempty, self.protocol)
        self.sums += values[scored].sum(dim=0).to(self.sums.device)
        self.frames += int(scored.sum())
        self.empty_frames += int((~nonempty).sum())

    def compute(self) -> dict[str, float | int]:
        """The frame-averaged metrics so far (see :func:`compute_metrics`)."""
        return _summary(self.sums.cpu(), int(self.frames), int(self.empty_frames))


def _scored_mask_pixels(prob: torch.Tensor, target: torch.Tensor | np.ndarray,
                        gt: torch.Tensor | np.ndarray, protocol: str
                        ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(N,H,W) ``prob`` (any dtype), target (bool) and the pixels ``protocol`` scores, all at
    the protocol's resolution (nearest)."""
    proto = get_protocol(protocol)
    prob_t = _as_batch(prob, "logit")
    target_t, gt_t = _as_batch(target, "target"), _as_batch(gt, "gt")
    if not (prob_t.shape == target_t.shape == gt_t.shape):
        raise ValueError(f"logit {tuple(prob_t.shape)}, target {tuple(target_t.shape)} and gt "
                         f"{tuple(gt_t.shape)} must have the same shape")
    prob_t, target_t, gt_t = (resize_nearest(x, proto.size) for x in (prob_t, target_t, gt_t))
    pixels = valid_gt(gt_t.detach().to(torch.float64), proto)
    return prob_t, target_t.bool(), pixels


def mask_counts(logit: torch.Tensor, target: torch.Tensor | np.ndarray,
                gt: torch.Tensor | np.ndarray, protocol: str = "transcg") -> torch.Tensor:
    """Per-frame confusion counts of a predicted transparency mask.

    Args:
        logit: (N,1,H,W) or (N,H,W) transparency logits; a pixel is predicted transparent
            where sigmoid(logit) >= :data:`MASK_THRESHOLD`.
        target: same shape, bool (or 0/1): the dataset's transparent mask.
        gt: same shape, GT depth in metres: only the pixels whose GT ``protocol`` scores
            (:func:`valid_gt`) count, at the protocol's resolution (nearest), as for the
            depth metrics.

    Returns:
        (N,3) int64: true positives, false positives, false negatives (pixels).
    """
    pred_t, target_b, pixels = _scored_mask_pixels(
        torch.sigmoid(logit.detach().float()) >= MASK_THRESHOLD, target, gt, protocol)
    pred_b, target_b = pred_t & pixels, target_b & pixels
    counts = [(pred_b & target_b), (pred_b & ~target_b), (~pred_b & target_b)]
    return torch.stack([c.sum(dim=(1, 2)) for c in counts], dim=1).to(torch.int64)


def scored_mask_probabilities(logit: torch.Tensor, target: torch.Tensor | np.ndarray,
                              gt: torch.Tensor | np.ndarray, protocol: str = "transcg"
                              ) -> tuple[torch.Tensor, torch.Tensor]:
    """The transparency probabilities and targets of the pixels :func:`mask_counts`
    scores (same arguments): two 1-D tensors, float32 sigmoid(logit) and bool, for
    threshold-free scores such as average precision."""
    prob_t, target_b, pixels = _scored_mask_pixels(torch.sigmoid(logit.detach().float()),
                                                   target, gt, protocol)
    return prob_t[pixels], target_b[pixels]


def mask_scores(counts: torch.Tensor) -> torch.Tensor:
    """(..., 3) true/false positive/false negative counts -> (..., 4) float64 IoU, F1,
    precision, recall (:data:`MASK_KEYS` order): tp / (tp + fp + fn), 2 tp / (2 tp + fp
    + fn), tp / (tp + fp), tp / (tp + fn); NaN where a denominator is 0."""
    tp, fp, fn = counts.to(torch.float64).unbind(dim=-1)
    pairs = ((tp, tp + fp + fn), (2 * tp, 2 * tp + fp + fn), (tp, tp + fp), (tp, tp + fn))
    return torch.stack([torch.where(d > 0, n / d.clamp_min(1.0), math.nan) for n, d in pairs],
                       dim=-1)


def pooled_mask_scores(counts: torch.Tensor) -> dict[str, float]:
    """The :data:`MASK_KEYS` scores of (N,3) per-frame counts pooled over every pixel of
    every frame (the counts summed first), NaN where undefined."""
    scores = mask_scores(counts.reshape(-1, 3).sum(dim=0))
    return {key: float(scores[k]) for k, key in enumerate(MASK_KEYS)}


class MaskMetrics(Metric):
    """Streaming :func:`pooled_mask_scores` of :func:`mask_counts` (summed across
    processes under DDP). ``compute()`` returns {"mask_iou", "mask_f1", "mask_precision",
    "mask_recall"}."""

    full_state_update = False
    higher_is_better = True

    def __init__(self, protocol: str = "transcg", **kwargs: object) -> None:
        super().__init__(**kwargs)
        self.protocol = get_protocol(protocol).name
        self.add_state("counts", default=torch.zeros(3, dtype=torch.int64),
                       dist_reduce_fx="sum")

    def update(self, logit: torch.Tensor, target: torch.Tensor, gt: torch.Tensor) -> None:
        """Add a batch: (N,1,H,W) logits, target mask (bool) and GT depth (metres)."""
        self.counts += mask_counts(logit, target, gt, self.protocol).sum(dim=0).to(
            self.counts.device)

    def compute(self) -> dict[str, float]:
        """The pooled scores so far."""
        return pooled_mask_scores(self.counts.cpu())
