"""How smooth a filled hole comes out: the bundled depth network with the push-pull fill it
trained with (``residual: filled``, coarse levels brought up nearest) against the same
weights with that fill brought up bilinearly (``residual: filled-smooth``).

    python benchmarks/hole_fill.py --data data/mix160 --splits val_d435 val_d415 val_l515

Every frame goes through ``DepthCompleter`` (torch float32, policy ``fill-missing``: the
network's depth exactly where the raw depth is missing, the raw depth elsewhere) at the
frame's own size. Over the raw depth's holes whose ground truth the ``transcg`` protocol
scores and that lie inside the model's depth range (what it can output) it reports the
RMSE, and over the hole pixels at least ``LARGE_HOLE_PX`` from any
raw reading (the ones the coarse pyramid levels fill) the RMSE and the roughness: the mean
absolute second difference of the depth along rows and columns, in millimetres, where the
3x3 neighbourhood is all such pixels and the ground truth itself is smooth there (its own
roughness, printed beside, is what a filled hole "as smooth as its surface" comes to).
The real D435 frame with ground truth is one frame: an anecdote. Writes
``OUT/hole_fill.json``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from bench_report import ROOT, command_line, machine_line
from mask_signal import check_split, scored_pixels
from pretrained import MM_PER_M, read_synth_frame, split_folders
from scipy import ndimage

from tode.data.io import read_depth_png_units, read_rgb
from tode.deploy import DepthCompleter
from tode.deploy.modes import EXACT_MODE
from tode.models import load_checkpoint, save_checkpoint
from tode.pretrained import pretrained_path

REAL_D435 = ROOT.parent / "shared" / "real" / "transcg-collector-d435"
#: a hole pixel at least this far (pixels, at the frame's size) from any raw reading is
#: filled from the coarse pyramid levels: where the squares showed
LARGE_HOLE_PX = 6
#: ground truth rougher than this (metres of second difference) is an edge, not a surface
GT_SMOOTH_M = 0.002
#: the fills compared: the ``residual`` option each variant runs the same weights with
VARIANTS = {"nearest (as trained)": "filled", "bilinear (filled-smooth)": "filled-smooth"}

Frame = tuple[np.ndarray, np.ndarray, np.ndarray]


def _second_difference(depth: np.ndarray) -> np.ndarray:
    """(H,W) metres -> (H,W) mean |second difference| along rows and columns (0 at the
    border)."""
    d = depth.astype(np.float64)
    out = np.zeros_like(d)
    out[1:-1, :] += np.abs(d[2:, :] - 2 * d[1:-1, :] + d[:-2, :])
    out[:, 1:-1] += np.abs(d[:, 2:] - 2 * d[:, 1:-1] + d[:, :-2])
    return out / 2


def _frames(data: Path, split: str) -> list[Frame]:
    check_split(data, split)
    return [(rgb, raw, gt) for rgb, raw, gt, _ in
            map(read_synth_frame, split_folders(data, split))]


def _scores(completer: DepthCompleter, frames: list[Frame]) -> dict[str, float]:
    """Pooled hole RMSE, large-hole RMSE and roughness of ``completer`` on ``frames``."""
    sq_all, sq_large, rough, rough_gt = [], [], [], []
    for rgb, raw_mm, gt in frames:
        out = completer.complete(rgb, raw_mm, depth_scale=MM_PER_M, policy="fill-missing")
        lo, hi = completer.depth_range
        hole = (raw_mm == 0) & scored_pixels(gt) & (gt >= lo) & (gt <= hi)
        large = hole & (ndimage.distance_transform_edt(raw_mm == 0) >= LARGE_HOLE_PX)
        sq_all.append((out.depth[hole].astype(np.float64) - gt[hole]) ** 2)
        sq_large.append((out.depth[large].astype(np.float64) - gt[large]) ** 2)
        inner = ndimage.binary_erosion(large, np.ones((3, 3), bool))
        gt_rough = _second_difference(gt)
        inner &= gt_rough < GT_SMOOTH_M
        rough.append(_second_difference(out.depth)[inner])
        rough_gt.append(gt_rough[inner])

    def rmse(parts: list[np.ndarray]) -> float:
        values = np.concatenate(parts)
        return float(np.sqrt(values.mean())) if values.size else float("nan")

    def mean_mm(parts: list[np.ndarray]) -> float:
        values = np.concatenate(parts)
        return float(values.mean() * MM_PER_M) if values.size else float("nan")

    return {"hole_rmse_m": rmse(sq_all), "large_hole_rmse_m": rmse(sq_large),
            "large_hole_roughness_mm": mean_mm(rough), "gt_roughness_mm": mean_mm(rough_gt),
            "hole_pixels": int(sum(p.size for p in sq_all)),
            "large_hole_pixels": int(sum(p.size for p in sq_large))}


def _completers(folder: Path) -> dict[str, DepthCompleter]:
    """A torch float32 completer of the bundled depth network per fill variant."""
    out = {}
    for label, residual in VARIANTS.items():
        model = load_checkpoint(pretrained_path("tode-synth-160"))
        model.residual = residual
        model.model_config = {**model.model_config, "residual": residual}
        path = folder / f"{residual}.safetensors"
        save_checkpoint(model, path)
        out[label] = DepthCompleter.from_checkpoint(path, mode=EXACT_MODE.name)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="a tode synth mix set")
    parser.add_argument("--splits", nargs="+", default=["val"])
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/hole_fill")
    args = parser.parse_args()
    sets = {split: _frames(args.data, split) for split in args.splits}
    if (REAL_D435 / "rgb.png").is_file():
        gt = cv2.imread(str(REAL_D435 / "depth-gt.png"), cv2.IMREAD_UNCHANGED)
        sets["real D435 (one frame)"] = [(read_rgb(REAL_D435 / "rgb.png"),
                                          read_depth_png_units(REAL_D435 / "depth.png"),
                                          gt.astype(np.float32) / MM_PER_M)]
    results: dict[str, Any] = {"command": command_line(), "machine": machine_line(),
                               "large_hole_px": LARGE_HOLE_PX, "sets": {}}
    with tempfile.TemporaryDirectory() as folder:
        completers = _completers(Path(folder))
        for name, frames in sets.items():
            rows = {label: _scores(c, frames) for label, c in completers.items()}
            results["sets"][name] = {"frames": len(frames), "fills": rows}
            for label, row in rows.items():
                print(f"{name} ({len(frames)} frames), {label}: hole RMSE "
                      f"{row['hole_rmse_m']:.4f} m, large holes {row['large_hole_rmse_m']:.4f}"
                      f" m, roughness {row['large_hole_roughness_mm']:.2f} mm (GT "
                      f"{row['gt_roughness_mm']:.2f})")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "hole_fill.json").write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
