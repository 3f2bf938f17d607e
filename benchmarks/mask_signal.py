"""What carries the transparency mask's signal: the bundled model's mask with its colour
input zeroed, then its depth input zeroed, on synthetic splits and the real D435 frame.

    python benchmarks/mask_signal.py --data data/mix160 --splits val_d435 val_l515

For each input (both, colour only: depth all missing, depth only: colour black) it reports,
over the pixels whose ground truth the ``transcg`` protocol scores (as the model card's
mask scores), the pooled mask IoU at the model's threshold (:data:`tode.metrics.MASK_THRESHOLD`, the
bundled head's calibration kept in its logit bias) and the average precision over every
threshold (torchmetrics' ``binary_average_precision``), which is blind to the threshold's
calibration. The inputs are zeroed at the network's size, after the completer's own
preprocessing, so nothing else of the pipeline changes. The real frame is one frame: an
anecdote. Writes ``OUT/mask_signal.json``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from bench_report import ROOT, command_line, machine_line
from pretrained import MM_PER_M, PROTOCOL, d435_mask, read_synth_frame, split_folders
from torchmetrics.functional.classification import binary_average_precision

from tode.data.io import read_depth_png_units, read_rgb
from tode.deploy import DepthCompleter
from tode.deploy.modes import EXACT_MODE
from tode.metrics import MASK_THRESHOLD, valid_gt
from tode.pretrained import pretrained_path

REAL_D435 = ROOT.parent / "shared" / "real" / "transcg-collector-d435"
#: the inputs compared: which of the network's two inputs is kept
INPUTS = {"colour and depth": (True, True), "colour only (depth missing)": (True, False),
          "depth only (colour black)": (False, True)}


Frame = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _frames(data: Path, split: str) -> list[Frame]:
    """(rgb uint8, raw uint16 mm, mask bool, scored bool: GT the protocol scores) of
    every frame of ``split``."""
    check_split(data, split)
    return [(rgb, raw, mask, scored_pixels(gt)) for rgb, raw, gt, mask in
            map(read_synth_frame, split_folders(data, split))]


def check_split(data: Path, split: str) -> None:
    """Stop with a one-line message when the ``tode synth`` set ``data`` lists no
    ``split``."""
    meta = json.loads((data / "metadata.json").read_text())
    if split not in meta:
        raise SystemExit(f"{data}: no split {split!r} (has: {', '.join(sorted(meta))})")


def scored_pixels(gt_m: np.ndarray) -> np.ndarray:
    """(H,W) bool: the pixels of the (H,W) GT metres the protocol scores."""
    return valid_gt(torch.from_numpy(gt_m), PROTOCOL).numpy()


def _scores(completer: DepthCompleter, frames: list[Frame], keep_colour: bool,
            keep_depth: bool) -> dict[str, float]:
    """Pooled mask IoU and average precision of ``completer``'s mask on ``frames`` with
    the colour and/or depth input zeroed at the network's size."""
    probabilities, targets = [], []
    for rgb, raw_mm, mask, scored in frames:
        frame = completer.prepare(rgb, raw_mm, depth_scale=MM_PER_M)
        frame = replace(frame, rgb_net=frame.rgb_net if keep_colour else
                        np.zeros_like(frame.rgb_net),
                        depth_net=frame.depth_net if keep_depth else
                        np.zeros_like(frame.depth_net))
        (done,) = completer.complete_prepared([frame], policy="replace")
        probabilities.append(done.mask[scored])
        targets.append(mask[scored])
    p = torch.from_numpy(np.concatenate(probabilities))
    t = torch.from_numpy(np.concatenate(targets))
    predicted = p >= MASK_THRESHOLD
    union = int((predicted | t).sum())
    return {"iou": float((predicted & t).sum()) / union if union else float("nan"),
            "average_precision": float(binary_average_precision(p, t.long())),
            "positive_share": float(t.float().mean()), "pixels": int(t.numel())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="a tode synth mix set")
    parser.add_argument("--splits", nargs="+", default=["val"])
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/mask_signal")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="a model with a transparency head (default: the bundled one)")
    parser.add_argument("--inputs", nargs="+", choices=list(INPUTS), default=list(INPUTS),
                        help="which inputs to score (default: all three)")
    args = parser.parse_args()
    completer = (DepthCompleter.from_pretrained(mode=EXACT_MODE.name) if args.checkpoint is None
                 else DepthCompleter.from_checkpoint(args.checkpoint, mode=EXACT_MODE.name))
    sets = {split: _frames(args.data, split) for split in args.splits}
    if (REAL_D435 / "rgb.png").is_file():
        raw = read_depth_png_units(REAL_D435 / "depth.png")
        gt = cv2.imread(str(REAL_D435 / "depth-gt.png"), cv2.IMREAD_UNCHANGED)
        sets["real D435 (one frame)"] = [(read_rgb(REAL_D435 / "rgb.png"), raw,
                                          d435_mask(raw, gt),
                                          scored_pixels(gt.astype(np.float32) / MM_PER_M))]
    results: dict[str, Any] = {"command": command_line(), "machine": machine_line(),
                               "model": (args.checkpoint or pretrained_path()).name,
                               "sets": {}}
    for name, frames in sets.items():
        rows = {label: _scores(completer, frames, *INPUTS[label]) for label in args.inputs}
        results["sets"][name] = {"frames": len(frames), "inputs": rows}
        for label, row in rows.items():
            print(f"{name} ({len(frames)} frames), {label}: IoU {row['iou']:.3f}, "
                  f"AP {row['average_precision']:.3f} (positives {row['positive_share']:.1%})")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "mask_signal.json").write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
