"""Users' own captures: colour and depth files paired by a file-name pattern.

A pattern is a path relative to the root whose file name holds ``{id}`` (the frame id,
shared by the partners), e.g. ``color/{id}.png`` and ``depth/{id}.png``. Depth files are
uint16 PNG/TIFF divided by ``depth_scale`` (units per metre; 1000 = millimetres, RealSense
L515 exports use 4000), or float TIFF/EXR/.npy in metres
(:func:`tode.data.io.read_depth_file`).

The pairing (:func:`find_pairs`), the decoding of one capture (:func:`decode_capture`;
:func:`read_capture` also compares the sizes, for the dataset kind) and the fitting of
intrinsics to the images (:func:`fit_intrinsics`) live in the torch-free
:mod:`tode.data.capture` (re-exported here) and serve both the ``folder`` dataset kind
(:class:`Folder`) and ``tode complete``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from tode.data.base import FrameDataset, FrameRef
from tode.data.capture import (  # noqa: F401  (re-exported)
    ASPECT_TOLERANCE,
    DEFAULT_PATTERNS,
    ID,
    INTRINSICS_EXTENSIONS,
    INTRINSICS_NAMES,
    Capture,
    Intrinsics,
    Pairs,
    _natural_key,
    decode_capture,
    fill_pattern,
    find_intrinsics,
    find_pairs,
    fit_intrinsics,
    match_ids,
    read_capture,
)
from tode.data.io import NONFINITE, NonFinite, read_depth_file, read_intrinsics
from tode.data.sample import RawFrame
from tode.errors import InputError

log = logging.getLogger("tode.data")

class Folder(FrameDataset):
    """Pairs of colour and depth files in a folder.

    Options: ``rgb`` and ``depth`` patterns (default: the first of
    :data:`DEFAULT_PATTERNS` that pairs a frame; colour files without a depth partner are
    left out, logged and listed in :attr:`unpaired`); ``depth_scale`` (integer depth units
    per metre; default 1000 for uint16, 8-bit depth needs it); ``nonfinite``: NaN/inf in
    the raw depth are holes (``"missing"``, the default) or refused (``"error"``);
    ``intrinsics``: a file (yaml/json/npy/txt) or a per-frame pattern with ``{id}``,
    relative to the root or absolute (default: an ``intrinsics.*``/``camera_intrinsics.*``
    in the root; required; a stated size of another aspect ratio than the images' is
    refused); optional ``depth_gt`` and ``mask`` patterns (without them GT is all 0 =
    invalid and the mask all False; masks may be 0/1 or 0/255; NaN GT is invalid);
    ``camera`` (a name for ``meta``, default ``"folder"``).
    """

    kind = "folder"

    def __init__(self, root: str | Path, split: str | None = None, *, rgb: str | None = None,
                 depth: str | None = None, depth_gt: str | None = None,
                 mask: str | None = None, intrinsics: str | Path | None = None,
                 depth_scale: float | None = None, nonfinite: NonFinite = "missing",
                 camera: str = "folder", **common: Any) -> None:
        root = Path(root)
        if split is not None:
            raise InputError(f"folder datasets have no splits (got {split!r})")
        if depth_scale is not None and not depth_scale > 0:
            raise InputError(f"depth_scale must be positive (units per metre), "
                             f"got {depth_scale!r}")
        if nonfinite not in NONFINITE:
            raise InputError(f"nonfinite must be one of {', '.join(NONFINITE)}, "
                             f"got {nonfinite!r}")
        pairs = find_pairs(root, rgb, depth)
        if pairs.unpaired:
            log.warning("%s: %d colour file(s) without a depth partner (%s + %s) left out",
                        root, len(pairs.unpaired), pairs.rgb_pattern, pairs.depth_pattern)
        self.unpaired = pairs.unpaired
        self.depth_scale = depth_scale
        self.nonfinite = nonfinite
        self.patterns = {"rgb": pairs.rgb_pattern, "depth": pairs.depth_pattern,
                         "depth_gt": depth_gt, "mask": mask}
        self.has_masks = mask is not None
        intrinsics_pattern = self._intrinsics_pattern(root, intrinsics)
        self._shared_K: Intrinsics | None = None
        if ID not in intrinsics_pattern:
            self._shared_K = read_intrinsics(intrinsics_pattern)
        frames = []
        for frame_id in pairs.ids:
            files = {name: root / fill_pattern(pattern, frame_id)
                     for name, pattern in self.patterns.items() if pattern is not None}
            files["intrinsics"] = Path(fill_pattern(intrinsics_pattern, frame_id))
            frames.append(FrameRef(frame=frame_id, camera=camera, files=files))
        super().__init__(root, frames, **common)

    @staticmethod
    def _intrinsics_pattern(root: Path, intrinsics: str | Path | None) -> str:
        if intrinsics is None:
            found = find_intrinsics(root)
            if found is None:
                names = ", ".join(f"{n}{e}" for n in INTRINSICS_NAMES[:2]
                                  for e in INTRINSICS_EXTENSIONS)
                raise InputError(f"{root}: no intrinsics file found (looked for {names}); "
                                 f"pass intrinsics=FILE")
            return str(found)
        path = Path(intrinsics)
        return str(path if path.is_absolute() else root / path)

    def read_frame(self, ref: FrameRef) -> RawFrame:
        files = ref.files
        capture = read_capture(files["rgb"], files["depth"], files.get("mask"),
                               self._shared_K or read_intrinsics(files["intrinsics"]),
                               files["intrinsics"], self.depth_scale, self.nonfinite)
        shape = capture.depth.shape
        gt = (read_depth_file(files["depth_gt"], self.depth_scale, "missing")[0]
              if "depth_gt" in files else np.zeros(shape, dtype=np.float32))
        mask = capture.mask if capture.mask is not None else np.zeros(shape, dtype=bool)
        return RawFrame(capture.rgb, capture.depth, gt, mask, capture.K, {},
                        files={name: str(path) for name, path in files.items()})
