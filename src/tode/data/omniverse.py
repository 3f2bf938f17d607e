"""Omniverse Object Dataset (OOD, NVIDIA; from the LIDF work): one HDF5 file per frame.

Keys (datasets.md): ``rgb_glass`` uint8 (H,W,3) RGB, ``depth`` float disparity
(depth = 0.01 / (disparity + 1e-8) metres), ``instance_seg`` and ``semantic_seg`` stacked
one-hot masks (C,H,W) with semantic class 2 = transparent, and ``camera/`` with
``focal_length``, ``horizontal_aperture``, ``vertical_aperture``.
"""

from __future__ import annotations

import zlib
from pathlib import Path
from typing import Any

import numpy as np

from tode.data.base import FrameDataset, FrameRef
from tode.data.io import clean_depth
from tode.data.sample import RawFrame
from tode.errors import InputError

#: depth_m = DISPARITY_NUMERATOR / (disparity + DISPARITY_EPS)
DISPARITY_NUMERATOR = 0.01
DISPARITY_EPS = 1e-8
TRANSPARENT_CLASS = 2
#: the reference split: first 90% of the sorted file list train, the rest validation
TRAIN_FRACTION = 0.9
SPLITS = ("train", "val")
#: the reference corruption zeroes a contiguous run of 30-70% of an object's pixels
CORRUPT_RUN_RANGE = (0.3, 0.7)
#: instances covering more of the image than this are background (floor, table), not objects
MAX_OBJECT_FRACTION = 0.25
_KEYS = ("rgb_glass", "depth", "semantic_seg")


def available_splits(root: str | Path) -> list[str]:
    """Split names of an Omniverse Object root: always :data:`SPLITS` (the file list is
    cut by :data:`TRAIN_FRACTION`)."""
    return list(SPLITS)


def disparity_to_depth(disparity: np.ndarray) -> np.ndarray:
    """Metres from OOD disparity: 0.01 / (disparity + 1e-8); NaN/inf -> 0."""
    disparity = np.asarray(disparity, dtype=np.float64)
    return clean_depth(DISPARITY_NUMERATOR / (disparity + DISPARITY_EPS))


def corrupt_opaque_objects(depth: np.ndarray, instances: np.ndarray, transparent: np.ndarray,
                           probability: float, rng: np.random.Generator) -> np.ndarray:
    """Zero, for each opaque object chosen with ``probability``, a contiguous run of 30-70%
    of its pixels (in raster order, from a random start), as the reference training does.

    An opaque object is an instance channel that is non-empty, less than half transparent
    and covers at most :data:`MAX_OBJECT_FRACTION` of the image. Returns a new array.
    """
    depth = depth.copy()
    flat = depth.reshape(-1)
    limit = MAX_OBJECT_FRACTION * depth.size
    for channel in instances:
        pixels = np.flatnonzero(channel.reshape(-1) > 0)
        if not 0 < pixels.size <= limit or transparent.reshape(-1)[pixels].mean() >= 0.5:
            continue
        if rng.random() >= probability:
            continue
        run = round(rng.uniform(*CORRUPT_RUN_RANGE) * pixels.size)
        start = int(rng.integers(0, pixels.size - run + 1))
        flat[pixels[start:start + run]] = 0.0
    return depth


def list_files(root: Path) -> list[Path]:
    """The sorted ``*/*.h5`` files under ``root`` (or ``*.h5`` when there are none)."""
    files = sorted(root.glob("*/*.h5")) or sorted(root.glob("*.h5"))
    return files


class Omniverse(FrameDataset):
    """OOD frames. ``root`` holds ``*/*.h5`` (or ``*.h5``); ``split`` ``"train"`` (first 90%
    of the sorted list), ``"val"`` (the rest) or None (all). The input is the GT with
    transparent pixels zeroed; ``corrupt_opaque=p`` also zeroes a contiguous 30-70% run of
    each opaque object with probability p (seeded by ``seed``, the epoch and the index).
    ``camera`` in ``meta`` is ``"omniverse"``."""

    kind = "omniverse"

    def __init__(self, root: str | Path, split: str | None = None, *,
                 corrupt_opaque: float = 0.0, seed: int = 0, **common: Any) -> None:
        if split not in (*SPLITS, None):
            raise InputError(f"omniverse split must be one of {', '.join(SPLITS)} or None, "
                             f"got {split!r}")
        if not 0.0 <= corrupt_opaque <= 1.0:
            raise InputError(f"corrupt_opaque must be a probability in [0, 1], "
                             f"got {corrupt_opaque!r}")
        root = Path(root)
        files = list_files(root)
        if not files:
            raise InputError(f"{root}: no Omniverse .h5 files (expected */*.h5 or *.h5)")
        n_train = int(len(files) * TRAIN_FRACTION)
        if split == "train":
            files = files[:n_train]
        elif split == "val":
            files = files[n_train:]
        if not files:
            raise InputError(f"{root}: the {split!r} split is empty ({n_train} train files "
                             f"of {len(list_files(root))})")
        self.corrupt_opaque = float(corrupt_opaque)
        self.seed = int(seed)
        frames = [FrameRef(frame=str(path.relative_to(root).with_suffix("")),
                           camera="omniverse", files={"h5": path}, extra={"split": split})
                  for path in files]
        super().__init__(root, frames, **common)

    def read_frame(self, ref: FrameRef) -> RawFrame:
        import h5py

        path = ref.files["h5"]
        if not path.is_file():
            raise InputError(f"{path}: file is missing")
        try:
            with h5py.File(path, "r") as h5:
                missing = [k for k in (*_KEYS, "camera") if k not in h5]
                if missing:
                    raise InputError(f"{path}: HDF5 lacks key(s) {', '.join(missing)}")
                rgb = np.asarray(h5["rgb_glass"])
                disparity = np.asarray(h5["depth"])
                semantic = np.asarray(h5["semantic_seg"])
                camera = h5["camera"]
                optics = [float(np.asarray(camera[k]).reshape(-1)[0]) for k in
                          ("focal_length", "horizontal_aperture", "vertical_aperture")]
                instances = (np.asarray(h5["instance_seg"])
                             if self.corrupt_opaque > 0 and "instance_seg" in h5 else None)
        except InputError:
            raise
        except (OSError, KeyError, ValueError, IndexError) as err:
            raise InputError(f"{path}: cannot read the Omniverse HDF5 ({err})") from err
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise InputError(f"{path}: rgb_glass is {rgb.dtype} {rgb.shape}, "
                             f"expected uint8 (H,W,3)")
        if semantic.ndim != 3 or semantic.shape[0] <= TRANSPARENT_CLASS:
            raise InputError(f"{path}: semantic_seg has shape {semantic.shape}, expected "
                             f"(C,H,W) with C > {TRANSPARENT_CLASS}")
        height, width = rgb.shape[:2]
        focal, h_aperture, v_aperture = optics
        if min(optics) <= 0:
            raise InputError(f"{path}: camera focal_length/apertures must be positive")
        K = np.array([[focal / h_aperture * width, 0, width // 2],
                      [0, focal / v_aperture * height, height // 2], [0, 0, 1]],
                     dtype=np.float64)
        gt = disparity_to_depth(disparity)
        mask = semantic[TRANSPARENT_CLASS] > 0
        raw = RawFrame(rgb, gt, gt, mask, K, {}, {name: str(path) for name in
                                                 ("rgb", "depth", "depth_gt", "mask")})
        raw.check_sizes()
        depth = np.where(mask, np.float32(0.0), gt)
        if instances is not None:
            key = [self.seed, self.epoch, zlib.crc32(ref.frame.encode())]
            depth = corrupt_opaque_objects(depth, instances, mask, self.corrupt_opaque,
                                           np.random.default_rng(key))
        raw.depth = depth
        return raw
