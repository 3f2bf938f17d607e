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
    lo, hi = proto.depth_range
    finite = torch.isfinite(gt64)
    gt_safe = torch.where(finite, gt64, torch.zeros_like(gt64))
    pixels = mask_t.bool() & finite & (gt_safe > 0) & (gt_safe >= lo) & (gt_safe <= hi)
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
