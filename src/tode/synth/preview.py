"""Contact sheet of a synthetic (or any TransCG-layout) dataset: RGB, raw, GT, mask."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from tode.errors import InputError
from tode.fileio import atomic_path

#: frames shown at most, and the width of one tile in pixels
MAX_FRAMES = 8
TILE_WIDTH = 200
#: colour of missing depth in the sheet (RGB)
MISSING_RGB = (0, 0, 0)
COLUMNS = ("RGB", "raw depth", "GT depth", "mask")


def _colour_depth(depth_mm: np.ndarray, lo: float, hi: float) -> np.ndarray:
    import cv2

    t = np.clip((depth_mm.astype(np.float64) - lo) / max(hi - lo, 1.0), 0, 1)
    rgb = cv2.applyColorMap(np.round(t * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
    rgb = rgb.copy()
    rgb[depth_mm == 0] = MISSING_RGB
    return rgb


def find_frames(root: Path) -> list[Path]:
    """Frame folders (``sceneN/P`` holding ``rgb1.png``) sorted by scene, then view."""
    frames = [p.parent for p in root.glob("scene*/*/rgb1.png") if p.parent.name.isdigit()]

    def key(p: Path) -> tuple[int, int]:
        return int(p.parent.name[5:]) if p.parent.name[5:].isdigit() else 0, int(p.name)

    return sorted(frames, key=key)


def _read(path: Path, flags: int) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), flags)
    if img is None:
        raise InputError(f"{path}: missing or unreadable image")
    return img


def contact_sheet(root: str | os.PathLike[str], max_frames: int = MAX_FRAMES,
                  tile_width: int = TILE_WIDTH) -> np.ndarray:
    """One row per frame (RGB, raw depth, GT depth, mask), uint8 (H,W,3) RGB.

    Depths share one colour scale per frame (turbo, near = blue); missing depth is black.
    """
    import cv2

    root = Path(root)
    frames = find_frames(root)
    if not frames:
        raise InputError(f"{root}: no frames found (expected sceneN/P/rgb1.png)")
    frames = frames[:: max(1, len(frames) // max_frames)][:max_frames]
    rows = []
    for f in frames:
        rgb = _read(f / "rgb1.png", cv2.IMREAD_COLOR)[..., ::-1]
        raw = _read(f / "depth1.png", cv2.IMREAD_UNCHANGED)
        gt = _read(f / "depth1-gt.png", cv2.IMREAD_UNCHANGED)
        mask = _read(f / "depth1-gt-mask.png", cv2.IMREAD_UNCHANGED)
        valid = gt[gt > 0]
        lo, hi = (np.percentile(valid, [2, 98]) if valid.size else (0, 1))
        tint = rgb.astype(np.float64) * 0.4
        tint[mask > 0] = tint[mask > 0] * 0.5 + np.array([0, 255, 120]) * 0.5
        tiles = [rgb, _colour_depth(raw, lo, hi), _colour_depth(gt, lo, hi),
                 tint.astype(np.uint8)]
        h = round(rgb.shape[0] * tile_width / rgb.shape[1])
        rows.append(np.hstack([cv2.resize(np.ascontiguousarray(t), (tile_width, h),
                                          interpolation=cv2.INTER_AREA) for t in tiles]))
    header = np.full((22, rows[0].shape[1], 3), 255, np.uint8)
    for i, name in enumerate(COLUMNS):
        cv2.putText(header, name, (i * tile_width + 6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (0, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([header, *rows])


def write_contact_sheet(root: str | os.PathLike[str], out: str | os.PathLike[str],
                        max_frames: int = MAX_FRAMES, tile_width: int = TILE_WIDTH) -> Path:
    """Write ``contact_sheet(root)`` as a PNG at ``out`` (atomically); returns the path."""
    import cv2

    sheet = contact_sheet(root, max_frames, tile_width)
    out = Path(out)
    with atomic_path(out) as tmp:
        if not cv2.imwrite(str(tmp), sheet[..., ::-1]):
            raise InputError(f"{out}: could not write the contact sheet")
    return out
