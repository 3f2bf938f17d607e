"""ClearGrasp (Google, ICRA 2020): the synthetic object folders and the real D415/D435 sets.

Layouts (datasets.md):

- synthetic: ``<object>/rgb-imgs/NNNNNNNNN-rgb.jpg``,
  ``depth-imgs-rectified/NNNNNNNNN-depth-rectified.exr`` (half-float RGB layer, metres),
  ``segmentation-masks/NNNNNNNNN-segmentation-mask.png`` (0/255) and
  ``json-files/NNNNNNNNN-masks.json`` (camera field of view). No raw depth: the input is
  the GT with the transparent pixels zeroed.
- real: ``<camera>/NNNNNNNNN-transparent-rgb-img.jpg``, ``-transparent-depth-img.exr``
  (raw), ``-opaque-depth-img.exr`` (GT, NaN where missing), ``-mask.png`` (0/255) and
  ``camera_intrinsics.yaml`` (fx, fy, cx, cy, xres, yres).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from tode.data.base import FrameDataset, FrameRef
from tode.data.io import read_exr_depth, read_intrinsics, read_json, read_mask, read_rgb
from tode.data.sample import RawFrame
from tode.errors import InputError
from tode.geometry import intrinsics_from_fov, scale_intrinsics

#: field of view the reference code assumes when a frame's JSON does not state one (radians)
DEFAULT_FOV_X = 1.2112585306167603
DEFAULT_FOV_Y = 0.7428327202796936

SYNTH_RGB_DIR, SYNTH_RGB_SUFFIX = "rgb-imgs", "-rgb.jpg"
SYNTH_DEPTH_DIR, SYNTH_DEPTH_SUFFIX = "depth-imgs-rectified", "-depth-rectified.exr"
SYNTH_MASK_DIR, SYNTH_MASK_SUFFIX = "segmentation-masks", "-segmentation-mask.png"
SYNTH_JSON_DIR, SYNTH_JSON_SUFFIX = "json-files", "-masks.json"

REAL_CAMERAS = ("d415", "d435")
REAL_RGB_SUFFIX = "-transparent-rgb-img.jpg"
REAL_DEPTH_SUFFIX = "-transparent-depth-img.exr"
REAL_GT_SUFFIX = "-opaque-depth-img.exr"
REAL_MASK_SUFFIX = "-mask.png"
REAL_INTRINSICS = "camera_intrinsics.yaml"


def _prefixes(folder: Path, suffix: str) -> list[str]:
    return sorted(p.name[: -len(suffix)] for p in folder.glob(f"*{suffix}"))


def _no_split(kind: str, split: str | None) -> None:
    if split is not None:
        raise InputError(f"{kind} has no splits (got {split!r}): point the root at the "
                         f"folder of the split you want")


def fov_from_json(path: Path) -> tuple[float, float]:
    """The camera's (x, y) field of view in radians from a ``-masks.json``; the reference
    defaults when the file or the keys are absent."""
    if not path.is_file():
        return DEFAULT_FOV_X, DEFAULT_FOV_Y
    data = read_json(path)
    fov: Any = data.get("camera", {}).get("field_of_view", {}) if isinstance(data, dict) else {}
    try:
        return (float(fov.get("x_axis_rads", DEFAULT_FOV_X)),
                float(fov.get("y_axis_rads", DEFAULT_FOV_Y)))
    except (AttributeError, TypeError, ValueError) as err:
        raise InputError(f"{path}: camera field_of_view is not numeric ({err})") from err


class ClearGraspSynthetic(FrameDataset):
    """ClearGrasp synthetic frames. ``root`` holds object folders (the training root,
    ``synthetic-val`` or ``synthetic-test``) or is one object folder. The ``camera`` in
    ``meta`` is ``"synthetic"``; ``meta["object"]`` is the object folder's name."""

    kind = "cleargrasp-synthetic"

    def __init__(self, root: str | Path, split: str | None = None, **common: Any) -> None:
        _no_split(self.kind, split)
        root = Path(root)
        folders = ([root] if (root / SYNTH_RGB_DIR).is_dir()
                   else sorted(p for p in root.iterdir() if (p / SYNTH_RGB_DIR).is_dir()))
        frames = [
            FrameRef(frame=prefix, camera="synthetic", extra={"object": folder.name}, files={
                "rgb": folder / SYNTH_RGB_DIR / f"{prefix}{SYNTH_RGB_SUFFIX}",
                "depth_gt": folder / SYNTH_DEPTH_DIR / f"{prefix}{SYNTH_DEPTH_SUFFIX}",
                "mask": folder / SYNTH_MASK_DIR / f"{prefix}{SYNTH_MASK_SUFFIX}",
                "json": folder / SYNTH_JSON_DIR / f"{prefix}{SYNTH_JSON_SUFFIX}"})
            for folder in folders
            for prefix in _prefixes(folder / SYNTH_RGB_DIR, SYNTH_RGB_SUFFIX)]
        if not frames:
            raise InputError(f"{root}: no ClearGrasp synthetic frames (expected <object>/"
                             f"{SYNTH_RGB_DIR}/NNNNNNNNN{SYNTH_RGB_SUFFIX})")
        super().__init__(root, frames, **common)

    def read_frame(self, ref: FrameRef) -> RawFrame:
        rgb = read_rgb(ref.files["rgb"])
        gt = read_exr_depth(ref.files["depth_gt"])
        mask = read_mask(ref.files["mask"], "0255")
        fov_x, fov_y = fov_from_json(ref.files["json"])
        K = intrinsics_from_fov((rgb.shape[1], rgb.shape[0]), fov_x, fov_y)
        raw = RawFrame(rgb, gt, gt, mask, K, {}, {"depth": str(ref.files["depth_gt"])})
        raw.check_sizes()
        raw.depth = np.where(mask, np.float32(0.0), gt)
        return raw


class ClearGraspReal(FrameDataset):
    """ClearGrasp real frames. ``root`` is ``real-val``/``real-test`` (holding ``d415/``
    and ``d435/``) or one camera folder. ``camera``: ``"d415"``, ``"d435"`` or ``"both"``
    (default). K comes from each folder's ``camera_intrinsics.yaml``, rescaled when the
    stored images differ from its ``xres`` x ``yres``."""

    kind = "cleargrasp-real"

    def __init__(self, root: str | Path, split: str | None = None, *, camera: str = "both",
                 **common: Any) -> None:
        _no_split(self.kind, split)
        if camera not in (*REAL_CAMERAS, "both"):
            raise InputError(f"camera must be one of {', '.join(REAL_CAMERAS)}, both; "
                             f"got {camera!r}")
        root = Path(root)
        if _prefixes(root, REAL_RGB_SUFFIX) or (root / REAL_INTRINSICS).is_file():
            folders = [root]
        else:
            wanted = REAL_CAMERAS if camera == "both" else (camera,)
            folders = [root / name for name in wanted if (root / name).is_dir()]
        frames = []
        # per folder: (K, the size it states) or the error to raise for its frames
        self._intrinsics: dict[Path, tuple[np.ndarray, tuple[int, int] | None] | InputError] = {}
        for folder in folders:
            prefixes = _prefixes(folder, REAL_RGB_SUFFIX)
            if prefixes:
                try:
                    self._intrinsics[folder] = read_intrinsics(folder / REAL_INTRINSICS)
                except InputError as err:
                    if common.get("on_error", "raise") == "raise":
                        raise
                    self._intrinsics[folder] = err
            frames += [FrameRef(frame=prefix, camera=folder.name.lower(), files={
                "rgb": folder / f"{prefix}{REAL_RGB_SUFFIX}",
                "depth": folder / f"{prefix}{REAL_DEPTH_SUFFIX}",
                "depth_gt": folder / f"{prefix}{REAL_GT_SUFFIX}",
                "mask": folder / f"{prefix}{REAL_MASK_SUFFIX}"}) for prefix in prefixes]
        if not frames:
            raise InputError(f"{root}: no ClearGrasp real frames for camera {camera!r} "
                             f"(expected [d415|d435/]NNNNNNNNN{REAL_RGB_SUFFIX})")
        super().__init__(root, frames, **common)

    def read_frame(self, ref: FrameRef) -> RawFrame:
        rgb = read_rgb(ref.files["rgb"])
        depth = read_exr_depth(ref.files["depth"])
        gt = read_exr_depth(ref.files["depth_gt"])
        mask = read_mask(ref.files["mask"], "0255")
        intrinsics = self._intrinsics[ref.files["rgb"].parent]
        if isinstance(intrinsics, InputError):
            raise intrinsics
        K, stated = intrinsics
        size = (rgb.shape[1], rgb.shape[0])
        if stated is not None and stated != size:
            K = scale_intrinsics(K, stated, size)
        return RawFrame(rgb, depth, gt, mask, K, {})
