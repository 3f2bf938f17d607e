"""TransCG (SJTU, RA-L 2022), and the output of ``tode synth`` (same layout).

Layout (datasets.md): ``metadata.json`` (split lists of scene ids),
``camera_intrinsics/{1-camIntrinsics-D435,2-camIntrinsics-L515}.npy`` (3x3 K for the images
as stored), and ``scene{N}/metadata.json`` (``type``, ``{D435,L515}_valid_perspective_list``)
with frames ``scene{N}/{perspective}/rgb{c}.png``, ``depth{c}.png`` (raw, uint16),
``depth{c}-gt.png`` (GT, uint16) and ``depth{c}-gt-mask.png`` (0/1), c = 1 (D435) or 2 (L515).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from tode.data.base import FrameDataset, FrameRef
from tode.data.io import read_depth_png_units, read_intrinsics, read_json, read_mask, read_rgb
from tode.data.sample import RawFrame
from tode.errors import InputError
from tode.names import MASK_POLICIES, MASK_POLICY_REFERENCE


class TransCGCamera:
    """One TransCG camera: its number in file names, depth scale (units per metre) and the
    names of its intrinsics file and perspective list."""

    def __init__(self, name: str, number: int, depth_scale: float, model: str) -> None:
        self.name = name
        self.number = number
        self.depth_scale = depth_scale
        self.intrinsics_file = f"camera_intrinsics/{number}-camIntrinsics-{model}.npy"
        self.perspective_key = f"{model}_valid_perspective_list"


#: D435 depth PNGs are millimetres, L515 quarter-millimetres (datasets.md)
CAMERAS = {
    "d435": TransCGCamera("d435", 1, 1000.0, "D435"),
    "l515": TransCGCamera("l515", 2, 4000.0, "L515"),
}
CAMERA_CHOICES = (*CAMERAS, "both")
ROOT_METADATA = "metadata.json"


def available_splits(root: str | Path) -> list[str]:
    """Split names of a TransCG root: every key of ``metadata.json`` whose value is a list
    of scene ids (``train``, ``test``, and e.g. ``test_known`` from ``tode synth``)."""
    metadata = read_json(Path(root) / ROOT_METADATA)
    if not isinstance(metadata, dict):
        raise InputError(f"{Path(root) / ROOT_METADATA}: expected a JSON object")
    return [key for key, value in metadata.items()
            if isinstance(value, list) and value
            and all(isinstance(v, int) and not isinstance(v, bool) for v in value)]


def _scene_ids(root: Path, split: str | None) -> list[int]:
    metadata = read_json(root / ROOT_METADATA)
    splits = available_splits(root)
    if split is None:
        return sorted({scene for name in splits for scene in metadata[name]})
    if split not in splits:
        raise InputError(f"{root / ROOT_METADATA}: no split {split!r} (available: "
                         f"{', '.join(splits) or 'none'})")
    return list(metadata[split])


class TransCG(FrameDataset):
    """TransCG frames (and ``tode synth`` output).

    Options: ``camera`` ``"d435"``, ``"l515"`` or ``"both"`` (default); ``mask_policy``
    ``"reference"`` (default: the rule TransCG's and TODE's training and published test
    numbers use, so results compare) or ``"objects"`` (the annotated gt-mask as stored,
    also in isolated scenes). The npy K applies to the images as stored and is rescaled
    with ``size``. ``split=None`` takes every scene named in any split list.
    ``meta`` adds ``scene``, ``scene_type`` and ``perspective``.
    """

    kind = "transcg"

    def __init__(self, root: str | Path, split: str | None = None, *, camera: str = "both",
                 mask_policy: str = MASK_POLICY_REFERENCE, **common: Any) -> None:
        if camera not in CAMERA_CHOICES:
            raise InputError(f"camera must be one of {', '.join(CAMERA_CHOICES)}, "
                             f"got {camera!r}")
        if mask_policy not in MASK_POLICIES:
            raise InputError(f"mask_policy must be one of {', '.join(MASK_POLICIES)}, "
                             f"got {mask_policy!r}")
        root = Path(root)
        self.mask_policy = mask_policy
        self.split = split
        cameras = list(CAMERAS.values()) if camera == "both" else [CAMERAS[camera]]
        frames = []
        for scene in _scene_ids(root, split):
            scene_dir = root / f"scene{scene}"
            scene_meta = read_json(scene_dir / ROOT_METADATA)
            scene_type = scene_meta.get("type", "cluttered")
            for cam in cameras:
                for perspective in scene_meta.get(cam.perspective_key, []):
                    folder = scene_dir / str(int(perspective))
                    c = cam.number
                    frames.append(FrameRef(
                        frame=f"scene{scene}/{int(perspective)}/{c}", camera=cam.name,
                        extra={"scene": int(scene), "scene_type": scene_type,
                               "perspective": int(perspective), "split": split},
                        files={"rgb": folder / f"rgb{c}.png", "depth": folder / f"depth{c}.png",
                               "depth_gt": folder / f"depth{c}-gt.png",
                               "mask": folder / f"depth{c}-gt-mask.png"}))
        # intrinsics are needed only for the cameras that have frames (a dataset from
        # `tode synth` holds the D435 alone)
        used = {ref.camera for ref in frames} if camera == "both" else {camera}
        self._K: dict[str, np.ndarray | InputError] = {}
        for cam in cameras:
            if cam.name not in used:
                continue
            try:
                self._K[cam.name], _ = read_intrinsics(root / cam.intrinsics_file)
            except InputError as err:
                if common.get("on_error", "raise") == "raise":
                    raise
                self._K[cam.name] = err
        if not frames:
            raise InputError(f"{root}: no TransCG frames for split {split!r}, camera {camera!r}")
        super().__init__(root, frames, **common)

    def read_frame(self, ref: FrameRef) -> RawFrame:
        cam = CAMERAS[ref.camera]
        K = self._K[cam.name]
        if isinstance(K, InputError):
            raise K
        rgb = read_rgb(ref.files["rgb"])
        depth = read_depth_png_units(ref.files["depth"])
        gt = read_depth_png_units(ref.files["depth_gt"])
        if self.mask_policy == MASK_POLICY_REFERENCE and ref.extra["scene_type"] == "isolated":
            # the rule needs only valid GT here; finalize() ANDs with the range-limited GT
            mask = np.ones(gt.shape, dtype=bool)
        else:
            mask = read_mask(ref.files["mask"], "01")
        return RawFrame(rgb, depth, gt, mask, K, {}, depth_scale=cam.depth_scale)

    def load(self, index: int) -> dict[str, Any]:
        item = super().load(index)
        if self.mask_policy == MASK_POLICY_REFERENCE:
            item["mask"] &= item["depth_gt"] > 0
        return item
