"""Contact sheet of a synthetic (or any TransCG-layout) dataset: RGB, raw, GT, mask.

Drawn with :mod:`tode.viz`: one titled row per frame, its depths on the frame's own scale
(:func:`tode.viz.frame_depth_range` of its GT) with that scale's colour bar under it.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from tode import viz
from tode.data.io import read_depth_png, read_mask, read_rgb
from tode.data.transcg import CAMERAS
from tode.errors import InputError

#: frames shown at most, and the width of one tile in pixels
MAX_FRAMES = 8
TILE_WIDTH = 200
COLUMNS = ("RGB", "raw depth", "GT depth", "mask")
#: the camera whose files (``rgb1.png``, ``depth1*.png``) the sheet shows
CAMERA = CAMERAS["d435"]
#: mask tile: the colour image darkened to this factor, the mask blended in this colour
#: with this weight
MASK_BACKGROUND_GAIN = 0.4
MASK_RGB = (0, 255, 120)
MASK_WEIGHT = 0.5


def find_frames(root: Path) -> list[Path]:
    """Frame folders (``sceneN/P`` holding ``rgb1.png``) sorted by scene, then view."""
    frames = [p.parent for p in root.glob("scene*/*/rgb1.png") if p.parent.name.isdigit()]

    def key(p: Path) -> tuple[int, int]:
        return int(p.parent.name[5:]) if p.parent.name[5:].isdigit() else 0, int(p.name)

    return sorted(frames, key=key)


def _mask_tile(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The colour image darkened, with the (H,W) bool mask blended in MASK_RGB."""
    tint = rgb.astype(np.float64) * MASK_BACKGROUND_GAIN
    tint[mask] = tint[mask] * (1 - MASK_WEIGHT) + np.array(MASK_RGB) * MASK_WEIGHT
    return tint.astype(np.uint8)


def frame_row(frame: Path, tile_width: int = TILE_WIDTH) -> np.ndarray:
    """One frame's row: RGB | raw depth | GT depth | mask, tiles ``tile_width`` pixels wide
    (colour resized by area, depth and mask by nearest), titled, the depths on
    :func:`tode.viz.frame_depth_range` of the GT with its colour bar. (H,W,3) uint8 RGB."""
    rgb = read_rgb(frame / "rgb1.png")
    raw = read_depth_png(frame / "depth1.png", CAMERA.depth_scale)
    gt = read_depth_png(frame / "depth1-gt.png", CAMERA.depth_scale)
    mask = read_mask(frame / "depth1-gt-mask.png", "01")
    lo, hi = viz.frame_depth_range(gt)
    size = (tile_width, round(rgb.shape[0] * tile_width / rgb.shape[1]))
    tiles = [cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)]
    tiles += [cv2.resize(viz.colorize(depth, lo, hi), size, interpolation=cv2.INTER_NEAREST)
              for depth in (raw, gt)]
    tiles.append(cv2.resize(_mask_tile(rgb, mask), size, interpolation=cv2.INTER_NEAREST))
    name = f"{frame.parent.name}/{frame.name}"
    titles = [f"{name} {COLUMNS[0]}", *COLUMNS[1:]]
    return viz.panel(tiles, titles, colorbar=(lo, hi, "depth (m)"))


def contact_sheet(root: str | os.PathLike[str], max_frames: int = MAX_FRAMES,
                  tile_width: int = TILE_WIDTH) -> np.ndarray:
    """Up to ``max_frames`` evenly spaced frames, one :func:`frame_row` each, stacked;
    (H,W,3) uint8 RGB. Depths use the turbo colormap (near = blue), missing depth is black.
    """
    root = Path(root)
    frames = find_frames(root)
    if not frames:
        raise InputError(f"{root}: no frames found (expected sceneN/P/rgb1.png)")
    frames = frames[:: max(1, len(frames) // max_frames)][:max_frames]
    return np.vstack([frame_row(f, tile_width) for f in frames])  # rows share one width


def write_contact_sheet(root: str | os.PathLike[str], out: str | os.PathLike[str],
                        max_frames: int = MAX_FRAMES, tile_width: int = TILE_WIDTH) -> Path:
    """Write ``contact_sheet(root)`` as a PNG at ``out`` (atomically); returns the path."""
    out = Path(out)
    viz.save_png(out, contact_sheet(root, max_frames, tile_width))
    return out
