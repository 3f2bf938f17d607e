"""Non-learned fills, the floor every model must clear (baselines.md).

- ``raw``: the sensor depth as it is; holes stay 0, so it is scored only where it has a
  value (see :func:`raw_scored_mask`) and its coverage is reported beside its numbers.
- ``nearest``: every pixel of the fill region takes the depth of the nearest known pixel.
- ``inpaint``: OpenCV Telea inpainting of the fill region.

The fill region is the holes of the raw depth AND the transparent mask (whose raw values
are unreliable); the known pixels are the rest.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np
import torch
from scipy import ndimage

from tode.names import FILLS

#: neighbourhood radius of cv2.inpaint (pixels)
INPAINT_RADIUS_PX = 5
#: cv2.inpaint returns garbage for float32 depth, so it inpaints uint16 millimetres
MM_PER_M = 1000.0
UINT16_MAX = 65535


def fill_region(depth_hw: np.ndarray, mask_hw: np.ndarray) -> np.ndarray:
    """(H,W) bool: pixels to fill = raw holes (depth <= 0 or not finite) OR the mask."""
    return ~(np.isfinite(depth_hw) & (depth_hw > 0)) | mask_hw.astype(bool)


def nearest_fill(depth_hw: np.ndarray, mask_hw: np.ndarray) -> np.ndarray:
    """(H,W) float32 metres: the fill region takes its nearest known pixel's depth
    (Euclidean distance); all zeros when no pixel is known."""
    region = fill_region(depth_hw, mask_hw)
    if region.all():
        return np.zeros(depth_hw.shape, np.float32)
    # distance_transform_edt measures distance to the nearest zero, i.e. a known pixel
    _, (rows, cols) = ndimage.distance_transform_edt(region, return_indices=True)
    return np.asarray(depth_hw, np.float32)[rows, cols]


def inpaint_fill(depth_hw: np.ndarray, mask_hw: np.ndarray,
                 radius_px: int = INPAINT_RADIUS_PX) -> np.ndarray:
    """(H,W) float32 metres: Telea inpainting of the fill region, done on a uint16
    millimetre image (float input gives wrong values) and converted back; all zeros when
    no pixel is known. Depths above 65.535 m are clipped."""
    region = fill_region(depth_hw, mask_hw)
    if region.all():
        return np.zeros(depth_hw.shape, np.float32)
    known = np.where(region, 0.0, np.nan_to_num(depth_hw, nan=0.0))
    mm = np.clip(np.round(known * MM_PER_M), 0, UINT16_MAX).astype(np.uint16)
    filled = cv2.inpaint(mm, region.astype(np.uint8), radius_px, cv2.INPAINT_TELEA)
    return filled.astype(np.float32) / np.float32(MM_PER_M)


def raw_scored_mask(depth: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The pixels the raw floor is scored on: the mask where raw depth is valid (> 0)."""
    return mask.bool() & torch.isfinite(depth) & (depth > 0)


def _per_frame(fill: Callable[[np.ndarray, np.ndarray], np.ndarray]
               ) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    def batched(depth: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        out = [torch.from_numpy(fill(d[0].cpu().numpy(), m[0].cpu().numpy()))
               for d, m in zip(depth, mask, strict=True)]
        return torch.stack(out)[:, None].to(depth.device)
    return batched


def fill_batch(name: str, depth: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Apply fill ``name`` to a batch: depth (N,1,H,W) metres, mask (N,1,H,W) bool ->
    (N,1,H,W) float32 metres."""
    if name == "raw":
        return torch.nan_to_num(depth.float(), nan=0.0)
    if name == "nearest":
        return _per_frame(nearest_fill)(depth, mask)
    if name == "inpaint":
        return _per_frame(inpaint_fill)(depth, mask)
    raise ValueError(f"unknown fill {name!r}; choose from {', '.join(FILLS)}")
