"""What a transparency mask follows on the real D415 capture: its colour or its depth.

    python benchmarks/mask_variants.py --model bundled=tode-synth-160-mask \
        --model run5=runs/mask-unet-r5/export/mask-unet-r5.safetensors

For each model, the capture of ``../shared/real/d415-xiaomeng`` (a clear bottle, the one
transparent object, beside foil, a steel mug, a ball and a translucent cup) is completed
through ``DepthCompleter`` (torch f32) four times: as captured; with the colour grey (its
luminance in all three channels); with the hue turned by :data:`HUE_TURN_DEG`; and with the
raw depth replaced by one flat plane at its median (no object stands out, no hole), so that
only the colour can say where an object is. The mask (probability >= 0.5) is drawn over
the colour that went in (as benchmarks/pretrained.py draws masks), with the share of the
frame it marks. A mask that does not move with the colour works from the depth; one that
keeps its marks on a flat depth works from the colour. The D415's depth is not registered
to its colour: marks made from the depth sit a few pixels off the objects, marks made from
the colour on them.

Writes ``OUT/d415_variants.png`` (one row per model) and ``OUT/d415_variants.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
from bench_report import ROOT, command_line, machine_line
from pretrained import D415, MM_PER_M, REAL, mask_overlay

from tode.data.io import read_depth_png_units, read_rgb
from tode.deploy import DepthCompleter
from tode.deploy.modes import EXACT_MODE
from tode.fileio import write_text_atomic
from tode.metrics import MASK_THRESHOLD
from tode.pretrained import checkpoint_path
from tode.viz import save_png

#: the hue rotation of the third variant (OpenCV's 8-bit hue runs 0..180 for 360 degrees)
HUE_TURN_DEG = 120
OPENCV_HUE_STEPS = 180
DEGREES = 360
#: each panel is shown at this width (pixels); a row label band of this height above it
PANEL_WIDTH = 320
LABEL_BAND_PX = 26
FONT = cv2.FONT_HERSHEY_SIMPLEX


def variants(rgb: np.ndarray, depth_mm: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The four (colour (H,W,3) uint8, depth (H,W) uint16 mm) inputs by name."""
    grey = np.repeat(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)[..., None], 3, axis=2)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    turn = HUE_TURN_DEG * OPENCV_HUE_STEPS // DEGREES
    hsv[..., 0] = ((hsv[..., 0].astype(np.int32) + turn) % OPENCV_HUE_STEPS).astype(np.uint8)
    flat = np.full_like(depth_mm, int(np.median(depth_mm[depth_mm > 0])))
    return {"as captured": (rgb, depth_mm), "grey": (grey, depth_mm),
            f"hue +{HUE_TURN_DEG} deg": (cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB), depth_mm),
            "depth flat": (rgb, flat)}


def panel(rgb: np.ndarray, prob: np.ndarray, title: str) -> np.ndarray:
    """``rgb`` with the mask of ``prob`` drawn as benchmarks/pretrained.py draws it
    (:func:`~pretrained.mask_overlay`), ``title`` written on it, at :data:`PANEL_WIDTH`."""
    image = mask_overlay(rgb, prob)
    cv2.putText(image, title, (8, 24), FONT, 0.7, (255, 255, 255), 2)
    height = round(image.shape[0] * PANEL_WIDTH / image.shape[1])
    return cv2.resize(image, (PANEL_WIDTH, height), interpolation=cv2.INTER_AREA)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", action="append", required=True, metavar="LABEL=CKPT",
                        help="a checkpoint file or a bundled model's name (repeatable)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/mask_variants")
    args = parser.parse_args()
    folder = REAL / D415
    rgb = read_rgb(folder / "rgb.png")
    depth_mm = read_depth_png_units(folder / "depth.png")
    rows, shares = [], {}
    for spec in args.model:
        label, _, path = spec.partition("=")
        completer = DepthCompleter.from_checkpoint(checkpoint_path(path), mode=EXACT_MODE.name)
        panels, shares[label] = [], {}
        for name, (colour, depth) in variants(rgb, depth_mm).items():
            prob = completer.complete(colour, depth, depth_scale=MM_PER_M).mask
            marked = prob >= MASK_THRESHOLD
            shares[label][name] = float(marked.mean())
            panels.append(panel(colour, prob, f"{name}: {100 * marked.mean():.1f}%"))
            print(f"{label}, {name}: {100 * marked.mean():.1f}% of the frame marked")
        strip = np.concatenate(panels, axis=1)
        band = np.full((LABEL_BAND_PX, strip.shape[1], 3), 255, np.uint8)
        cv2.putText(band, label, (6, 19), FONT, 0.6, (0, 0, 0), 2)
        rows.append(np.concatenate([band, strip], axis=0))
    args.out.mkdir(parents=True, exist_ok=True)
    save_png(args.out / "d415_variants.png", np.concatenate(rows, axis=0))
    record = {"command": command_line(), "machine": machine_line(), "models": args.model,
              "share_marked": shares}
    write_text_atomic(args.out / "d415_variants.json", json.dumps(record, indent=1) + "\n")
    print(f"wrote {args.out / 'd415_variants.png'}")


if __name__ == "__main__":
    main()
