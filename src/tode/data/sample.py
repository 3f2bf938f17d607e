"""The dataset item, its construction from decoded arrays, and batching.

An item is a plain ``dict`` (so DataLoader workers pickle it cheaply and transforms can add
keys):

- ``rgb``: (3,H,W) float32 in [0,1], RGB order
- ``depth``: (1,H,W) float32 metres, the raw input, 0 = missing
- ``depth_gt``: (1,H,W) float32 metres, 0 = invalid (NaN, out of range, no GT)
- ``mask``: (1,H,W) bool, True = transparent object
- ``K``: (3,3) float32 pinhole intrinsics in pixels of the returned image
- ``meta``: dict with at least ``source`` (path), ``kind``, ``camera``, ``frame``, ``index``
  (position in its dataset) and ``epoch``
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import torch

from tode.data.io import units_to_metres
from tode.errors import InputError
from tode.geometry import scale_intrinsics

Item = dict[str, Any]

#: the tensor keys every item carries
TENSOR_KEYS = ("rgb", "depth", "depth_gt", "mask", "K")
#: default valid depth range in metres (the TODE authors' loaders: [0, 10])
DEFAULT_DEPTH_RANGE = (0.0, 10.0)
_UINT8_MAX = 255.0


@dataclass
class RawFrame:
    """A decoded frame at its stored resolution (numpy, before resizing and tensors).

    rgb (H,W,3) uint8 RGB; depth and depth_gt (H,W) float32 metres (0 invalid); mask (H,W)
    bool; K (3,3) float64 for this resolution; ``files`` maps each array's name to the file
    it came from (so size errors can name them). With ``depth_scale`` set, depth and
    depth_gt are the PNGs' integers in units of 1/depth_scale metre instead: resizing
    picks those before the float conversion, which then touches only the returned pixels.
    """

    rgb: np.ndarray
    depth: np.ndarray
    depth_gt: np.ndarray
    mask: np.ndarray
    K: np.ndarray
    meta: dict[str, Any]
    files: dict[str, str] = field(default_factory=dict)
    depth_scale: float | None = None

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.rgb.shape[1], self.rgb.shape[0]

    def check_sizes(self) -> None:
        """InputError naming the files when the arrays of the frame differ in size."""
        height, width = self.rgb.shape[:2]
        for name in ("depth", "depth_gt", "mask"):
            shape = getattr(self, name).shape
            if shape != (height, width):
                raise InputError(
                    f"{self.files.get(name, name)}: image is {shape[1]}x{shape[0]} but the "
                    f"colour image {self.files.get('rgb', '')} is {width}x{height}")


def zero_out_of_range(depth: np.ndarray, depth_range: tuple[float, float] | None) -> np.ndarray:
    """Set values outside ``[lo, hi]`` metres (and NaN/inf) to 0; returns float32."""
    depth = np.asarray(depth, dtype=np.float32)
    if depth_range is None:
        keep = np.isfinite(depth)
    else:
        lo, hi = depth_range
        keep = (depth >= lo) & (depth <= hi)  # False for NaN
    if keep.all():
        return depth
    return np.where(keep, depth, np.float32(0.0))


def resize_rgb(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize (H,W,3) uint8 to ``size`` (width, height): area averaging when shrinking,
    bilinear when enlarging."""
    width, height = size
    if (rgb.shape[1], rgb.shape[0]) == (width, height):
        return rgb
    shrinking = width <= rgb.shape[1] and height <= rgb.shape[0]
    interpolation = cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR
    return cv2.resize(rgb, (width, height), interpolation=interpolation)


def resize_nearest_np(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize of an (H,W) array (OpenCV ``INTER_NEAREST``)."""
    if (image.shape[1], image.shape[0]) == tuple(size):
        return image
    if image.dtype == np.bool_:
        return cv2.resize(image.view(np.uint8), tuple(size),
                          interpolation=cv2.INTER_NEAREST).astype(bool)
    return cv2.resize(image, tuple(size), interpolation=cv2.INTER_NEAREST)


def finalize(raw: RawFrame, size: tuple[int, int] | None,
             depth_range: tuple[float, float] | None) -> Item:
    """Turn a decoded frame into an item: check sizes, zero out-of-range depth, resize
    (colour area/bilinear, depth/GT/mask nearest, K scaled exactly), make tensors."""
    raw.check_sizes()
    rgb, depth, depth_gt, mask, K = raw.rgb, raw.depth, raw.depth_gt, raw.mask, raw.K
    if size is not None and tuple(size) != raw.size:
        K = scale_intrinsics(K, raw.size, size)
        rgb = resize_rgb(rgb, size)
        depth = resize_nearest_np(depth, size)
        depth_gt = resize_nearest_np(depth_gt, size)
        mask = resize_nearest_np(mask, size)
    if raw.depth_scale is not None:
        depth = units_to_metres(depth, raw.depth_scale)
        depth_gt = units_to_metres(depth_gt, raw.depth_scale)
    # nearest resizing picks pixels, so limiting the range after it gives the same result
    depth = zero_out_of_range(depth, depth_range)
    depth_gt = zero_out_of_range(depth_gt, depth_range)
    rgb_t = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float()
    return {
        "rgb": rgb_t.mul_(1.0 / _UINT8_MAX),
        "depth": torch.from_numpy(np.ascontiguousarray(depth, dtype=np.float32))[None],
        "depth_gt": torch.from_numpy(np.ascontiguousarray(depth_gt, dtype=np.float32))[None],
        "mask": torch.from_numpy(np.ascontiguousarray(mask, dtype=bool))[None],
        "K": torch.from_numpy(np.asarray(K, dtype=np.float32)),
        "meta": dict(raw.meta),
    }


def collate(items: list[Item]) -> dict[str, Any]:
    """Batch items: tensors are stacked (N,...), ``meta`` becomes a list of dicts, and any
    other value a list. Raises ValueError naming the sources when sizes differ."""
    if not items:
        raise ValueError("cannot collate an empty list of items")
    batch: dict[str, Any] = {}
    for key in items[0]:
        values = [item[key] for item in items]
        if key == "meta" or not isinstance(values[0], torch.Tensor):
            batch[key] = values
            continue
        shapes = {tuple(v.shape) for v in values}
        if len(shapes) > 1:
            sources = [item.get("meta", {}).get("source", "?") for item in items]
            raise ValueError(f"cannot batch {key!r} of different shapes {sorted(shapes)} "
                             f"(frames {sources}); set size= or crop to one size")
        batch[key] = torch.stack(values)
    return batch
