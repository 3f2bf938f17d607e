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

import numpy as np
import torch

from tode.data.preprocess import Preprocessing, prepare_depth, resize_nearest_np
from tode.errors import InputError
from tode.geometry import scale_intrinsics

Item = dict[str, Any]

#: the tensor keys every item carries
TENSOR_KEYS = ("rgb", "depth", "depth_gt", "mask", "K")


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


def finalize(raw: RawFrame, preprocessing: Preprocessing, *, native: bool = False,
             limit: bool = True, limit_gt: bool = True) -> Item:
    """Turn a decoded frame into an item: check sizes, then colour and raw depth through
    :meth:`Preprocessing.network_inputs <tode.data.preprocess.Preprocessing.network_inputs>`
    at ``preprocessing.size`` (the frame's own with ``native``), GT and mask
    nearest-resized the same way (GT range-limited like the depth when ``limit_gt``, else
    only its non-finite values are 0), K scaled exactly; make tensors. ``limit=False``
    keeps every finite depth, raw and GT (a reader opened with ``depth_range=None``)."""
    raw.check_sizes()
    size = raw.size if native else preprocessing.size
    rgb, depth = preprocessing.network_inputs(raw.rgb, raw.depth, size,
                                              depth_scale=raw.depth_scale, limit=limit)
    depth_gt = prepare_depth(raw.depth_gt, size,
                             preprocessing.depth_range if limit and limit_gt else None,
                             raw.depth_scale)
    mask, K = raw.mask, raw.K
    if size != raw.size:
        K = scale_intrinsics(K, raw.size, size)
        mask = resize_nearest_np(mask, size)
    return {
        "rgb": torch.from_numpy(rgb),
        "depth": torch.from_numpy(depth),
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
