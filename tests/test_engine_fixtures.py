"""A tiny TransCG-layout dataset for the engine tests (written with numpy + cv2), and a
check that our reader sees it as written.

Every frame is a plane at ``PLANE_M`` metres with one rectangular object at ``OBJECT_M``
(the transparent mask). The raw depth equals the GT outside the object; inside it, the
left half of the object reads ``OBJECT_M + RAW_ERROR_M`` and the right half is missing.
So the non-learned floors have hand-computable scores (see test_engine_eval.py).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

SIZE = (64, 48)  # width, height
PLANE_M = 0.8
OBJECT_M = 0.6
RAW_ERROR_M = 0.1
MM_PER_M = 1000.0
FOCAL_PX = 60.0


def object_box(index: int, size: tuple[int, int] = SIZE) -> tuple[int, int, int, int]:
    """(left, top, right, bottom) pixel bounds (exclusive right/bottom) of frame ``index``'s
    object; widths are even so the raw depth's left half is exactly half the object."""
    width, height = size
    left = 8 + (index * 7) % (width // 2)
    top = 6 + (index * 5) % (height // 2)
    return left, top, left + 16, top + 12


def frame_arrays(index: int, size: tuple[int, int] = SIZE
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """RGB (H,W,3) uint8, raw depth and GT (H,W) float metres, mask (H,W) bool."""
    width, height = size
    rng = np.random.default_rng(index)
    gt = np.full((height, width), PLANE_M)
    mask = np.zeros((height, width), bool)
    left, top, right, bottom = object_box(index, size)
    gt[top:bottom, left:right] = OBJECT_M
    mask[top:bottom, left:right] = True
    raw = gt.copy()
    middle = (left + right) // 2
    raw[top:bottom, left:middle] = OBJECT_M + RAW_ERROR_M
    raw[top:bottom, middle:right] = 0.0
    rgb = rng.integers(60, 120, (height, width, 3), dtype=np.uint8)
    rgb[mask] = (200, 220, 240)
    return rgb, raw, gt, mask


def write_transcg(root: Path, splits: dict[str, list[int]] | None = None,
                  frames_per_scene: int = 4, size: tuple[int, int] = SIZE) -> Path:
    """Write a TransCG-layout dataset (D435 frames only) under ``root``; returns root.
    ``splits`` maps split names to scene ids (default: train 1-2, test 3)."""
    splits = splits or {"train": [1, 2], "test": [3]}
    width, height = size
    K = np.array([[FOCAL_PX, 0, width / 2], [0, FOCAL_PX, height / 2], [0, 0, 1]])
    (root / "camera_intrinsics").mkdir(parents=True, exist_ok=True)
    np.save(root / "camera_intrinsics" / "1-camIntrinsics-D435.npy", K)
    np.save(root / "camera_intrinsics" / "2-camIntrinsics-L515.npy", K)
    (root / "metadata.json").write_text(json.dumps(splits))
    for scene in sorted({s for ids in splits.values() for s in ids}):
        scene_dir = root / f"scene{scene}"
        scene_dir.mkdir(exist_ok=True)
        (scene_dir / "metadata.json").write_text(json.dumps({
            "type": "cluttered", "D435_valid_perspective_list": list(range(frames_per_scene)),
            "L515_valid_perspective_list": []}))
        for p in range(frames_per_scene):
            folder = scene_dir / str(p)
            folder.mkdir(exist_ok=True)
            rgb, raw, gt, mask = frame_arrays(scene * 100 + p, size)
            cv2.imwrite(str(folder / "rgb1.png"), rgb[..., ::-1])
            cv2.imwrite(str(folder / "depth1.png"), np.round(raw * MM_PER_M).astype(np.uint16))
            cv2.imwrite(str(folder / "depth1-gt.png"), np.round(gt * MM_PER_M).astype(np.uint16))
            cv2.imwrite(str(folder / "depth1-gt-mask.png"), mask.astype(np.uint8))
    return root


def test_fixture_reads_back_as_written(tmp_path: Path) -> None:
    from tode.data import open_dataset

    root = write_transcg(tmp_path / "ds")
    ds = open_dataset("transcg", root, "test", camera="d435")
    assert len(ds) == 4
    item = ds[1]
    _, raw, gt, mask = frame_arrays(301)
    np.testing.assert_allclose(item["depth_gt"][0].numpy(), gt, atol=1e-6)
    np.testing.assert_allclose(item["depth"][0].numpy(), raw, atol=1e-6)
    assert np.array_equal(item["mask"][0].numpy(), mask)
