"""Upsampling the network's output to the capture's size: bilinear against the colour-guided
filter (``tode.deploy.upsample``), at object borders and overall.

    python benchmarks/upsampling.py --data /tmp/deploy-up [/tmp/other-set ...] [--write]

Every frame of each ``tode synth`` folder (its ground-truth depth, colour and transparent
mask; e.g. ``tode synth --out /tmp/deploy-up --frames 12 --width 640 --height 480 --spp 4
--views 2 --workers 1 --seed 3``) is shrunk to the network size by nearest neighbour (as
the network sees depth and as its training targets are made) and enlarged back with each
method:

- depth: RMSE against the GT over the pixels within ``--band`` pixels of a transparent
  mask's border (inside or outside it), and over every pixel with GT; pooled over the
  frames, and the median over frames of each frame's change against bilinear;
- mask: a logit of +-MASK_LOGIT made of the network-size mask, enlarged like a mask head's
  logit and thresholded at 0 (probability 0.5): the share of the border band's pixels on
  the wrong side;
- CPU: this process's CPU time per frame of the resize (setup, depth and logit), one
  OpenCV thread.

Prints a markdown table and, with ``--write``, records it in BENCHMARKS.md (section
"Upsampling"). Synthetic frames only: never tuned on real ones.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from bench_report import command_line, cpu_name, update_section

from tode.cli_args import parse_size
from tode.data.io import read_depth_png_units, read_mask, read_rgb
from tode.deploy.upsample import (
    GUIDED_EPS,
    GUIDED_RADIUS_NET_PX,
    GUIDED_STATS_SCALE,
    GUIDED_STEP_REL,
    UPSAMPLERS,
    Upsampler,
)

#: the network size the GT is shrunk to (the bundled model's)
DEFAULT_NET_SIZE = "160x120"
#: half-width, in capture pixels, of the band around the transparent masks' borders
DEFAULT_BAND_PX = 4
#: units per metre of the GT depth PNGs of ``tode synth`` (millimetres, D435)
GT_DEPTH_SCALE = 1000.0
#: the magnitude of the stand-in logit made of the GT mask (+ inside, - outside)
MASK_LOGIT = 4.0


def frame_folders(root: Path) -> list[Path]:
    """The frame folders (``sceneN/P/``) of a ``tode synth`` set, in order."""
    return sorted(p.parent for p in root.glob("scene*/*/depth1-gt.png"))


def _generator(root: Path) -> dict[str, Any]:
    """The ``tode synth`` settings recorded in ``root``'s metadata ({} when none)."""
    metadata = root / "metadata.json"
    generator = (json.loads(metadata.read_text()).get("generator") or {}
                 if metadata.is_file() else {})
    return generator if generator.get("generator") == "tode.synth" else {}


def set_label(root: Path) -> str:
    """A short name of the set in the table: its seed, else its folder's name."""
    generator = _generator(root)
    return f"seed {generator['seed']}" if generator else root.name


def describe_set(root: Path) -> str:
    """``root`` with its ``tode synth`` settings (seed, size, spp) when its metadata says."""
    g = _generator(root)
    if not g:
        return f"`{root}`"
    return f"`{root}` (seed {g['seed']}, {g['width']}x{g['height']}, {g['spp']} spp)"


def border_band(mask: np.ndarray, band_px: int) -> np.ndarray:
    """(H,W) bool: pixels within ``band_px`` of the border of the (H,W) bool ``mask``
    (dilated minus eroded by a square of that half-width)."""
    kernel = np.ones((2 * band_px + 1, 2 * band_px + 1), np.uint8)
    m = mask.astype(np.uint8)
    return (cv2.dilate(m, kernel) > 0) & ~(cv2.erode(m, kernel) > 0)


def _rmse(err: np.ndarray) -> float:
    return float(np.sqrt(np.mean(err.astype(np.float64) ** 2)))


def measure(root: Path, net_size: tuple[int, int], band_px: int
            ) -> tuple[int, dict[str, dict[str, Any]]]:
    """(frames, per method: per-frame depth RMSE (metres) and pixel counts in the border
    band and overall, mask pixels wrong in the band and their total, CPU seconds)."""
    folders = frame_folders(root)
    if not folders:
        raise SystemExit(f"{root}: no tode synth frames (sceneN/P/depth1-gt.png)")
    frames: dict[str, dict[str, Any]] = {
        m: {"band": [], "band_n": [], "all": [], "all_n": [], "mask_wrong": 0, "mask_n": 0,
            "cpu_s": 0.0} for m in UPSAMPLERS}
    for folder in folders:
        rgb = read_rgb(folder / "rgb1.png")
        gt = read_depth_png_units(folder / "depth1-gt.png").astype(np.float32) / np.float32(
            GT_DEPTH_SCALE)
        mask = read_mask(folder / "depth1-gt-mask.png", "01")
        band = border_band(mask, band_px)
        valid = gt > 0
        low = cv2.resize(gt, net_size, interpolation=cv2.INTER_NEAREST)
        low_mask = cv2.resize(mask.astype(np.uint8), net_size, interpolation=cv2.INTER_NEAREST)
        logit = np.where(low_mask > 0, MASK_LOGIT, -MASK_LOGIT).astype(np.float32)
        for method in UPSAMPLERS:
            start = time.process_time()
            upsample = Upsampler(method, rgb, low.shape)
            depth, transparent = upsample.depth(low), upsample(logit) >= 0
            r = frames[method]
            r["cpu_s"] += time.process_time() - start
            r["band"].append(_rmse((depth - gt)[valid & band]))
            r["all"].append(_rmse((depth - gt)[valid]))
            r["band_n"].append(int((valid & band).sum()))
            r["all_n"].append(int(valid.sum()))
            r["mask_wrong"] += int((transparent != mask)[band].sum())
            r["mask_n"] += int(band.sum())
    return len(folders), frames


def _pooled(rmses: list[float], counts: list[int]) -> float:
    weights = np.asarray(counts, np.float64)
    return float(np.sqrt(np.sum(np.square(rmses) * weights) / weights.sum()))


def table(results: dict[Path, tuple[int, dict[str, dict[str, Any]]]]) -> list[str]:
    """The markdown rows: per set and method, the pooled RMSEs (and the median per-frame
    change against bilinear), the mask's wrong share of the band and the CPU time."""
    rows = ["| set | upsampling | depth RMSE, border band (m) | depth RMSE, all (m) | "
            "mask wrong in the band | CPU ms / frame |", "|---|---|---:|---:|---:|---:|"]
    for root, (count, frames) in results.items():
        base = frames["bilinear"]
        for method, r in frames.items():
            cells = []
            for key in ("band", "all"):
                pooled = _pooled(r[key], r[f"{key}_n"])
                change = np.median(np.asarray(r[key]) / np.asarray(base[key]) - 1) * 100
                cells.append(f"{pooled:.4f}" if method == "bilinear" else
                             f"{pooled:.4f} (median {change:+.1f}%)")
            rows.append(f"| {set_label(root)} ({count} frames) | {method} | {cells[0]} | "
                        f"{cells[1]} | {100 * r['mask_wrong'] / r['mask_n']:.1f}% | "
                        f"{1000 * r['cpu_s'] / count:.1f} |")
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, nargs="+", required=True,
                        help="tode synth folders")
    parser.add_argument("--net-size", type=parse_size, default=parse_size(DEFAULT_NET_SIZE),
                        help=f"network size WxH the GT is shrunk to (default {DEFAULT_NET_SIZE})")
    parser.add_argument("--band", type=int, default=DEFAULT_BAND_PX,
                        help=f"border band half-width, pixels (default {DEFAULT_BAND_PX})")
    parser.add_argument("--write", action="store_true", help="record it in BENCHMARKS.md")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    results = {root: measure(root, args.net_size, args.band) for root in args.data}
    body = "\n".join([
        "## Upsampling the network's output (`benchmarks/upsampling.py`)",
        "",
        f"Sets: {'; '.join(describe_set(root) for root in args.data)}. Each frame's GT "
        f"depth and transparent mask are shrunk to {args.net_size[0]}x{args.net_size[1]} "
        "by nearest neighbour (as the network sees depth and as its targets are made) and "
        "enlarged back. Depth RMSE over the pixels within "
        f"{args.band} px of a transparent mask's border and over all pixels with GT, pooled "
        "over the frames (in brackets: the median over frames of each frame's change "
        f"against bilinear); mask: a +-{MASK_LOGIT:g} logit of the mask enlarged and "
        "thresholded at 0, the share of the border band on the wrong side. guided: "
        f"colour-guided filter on the bilinear resize, radius {GUIDED_RADIUS_NET_PX:g} "
        f"network pixel, eps {GUIDED_EPS:g}, statistics at {GUIDED_STATS_SCALE}x the "
        f"network's resolution, depth refined at steps > {GUIDED_STEP_REL:g} of the depth "
        "(`tode.deploy.upsample`). CPU time of the whole resize (setup, depth and logit; "
        "one OpenCV thread) on this shared machine.",
        "",
        f"CPU: {cpu_name()}. Command: `{command_line()}`",
        "",
        *table(results),
    ])
    print(body)
    if args.write:
        update_section("upsampling", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
