"""Variants of the ``auto`` policy that trust the raw depth more, measured on a validation
split (where a policy is chosen), never tuned on real frames.

    python benchmarks/auto_variants.py --data data/mix160 [--splits val test_novel] [--write]

The network's depth and transparency probability (``DepthCompleter`` with its defaults,
torch float32, the bundled default model unless ``--checkpoint``) are combined with the raw
depth by each variant; every variant keeps ``auto``'s weight (``tode.deploy.policies``) and
changes one thing:

- ``auto``: the shipped policy;
- ``anchored sigma=S``: the network's depth is first moved by the raw - network residual
  of the pixels ``auto`` keeps (weight 0, raw valid), averaged by a Gaussian of S network
  pixels (normalised convolution, ``tode.deploy.policies.anchor_to_raw``), so that a bias
  of the network against the raw depth around the objects is taken out before it fills
  them; S = 8 is the opt-in policy ``auto-anchored``;
- ``gated tau=T``: inside the region, a valid raw depth within T x its depth of the
  network's is kept (the network's weight ramps back to 1 at 2T), the raw reading taken
  for right where the network agrees with it.

Scored per sensor profile on each of ``--splits`` of a ``tode synth --sensor mix`` set
(the profile from each scene's metadata; a choice is made on ``val`` only): RMSE on the
transparent mask (GT in the model's depth range) and outside it where the raw depth is
valid, against the raw depth's there; and on the glass-free frames (no transparent object
in the scene) the share of valid raw pixels kept exactly.
The real D435 frame of ``../shared/real`` is completed too, as an anecdote (scored as
``benchmarks/pretrained.py`` does); it decides nothing.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from bench_report import command_line, machine_line, update_section
from pretrained import D435, MM_PER_M, REAL, d435_mask, read_synth_frame

from tode.data.io import read_depth_png_units, read_intrinsics, read_rgb
from tode.deploy import DepthCompleter
from tode.deploy.modes import EXACT_MODE
from tode.deploy.policies import (
    ANCHOR_SIGMA_PX,
    AUTO_REFERENCE_SIDE_PX,
    anchor_to_raw,
    apply_policy,
    blend_by_weight,
    keep_out_of_range,
    network_weight,
    out_of_range,
)
from tode.pretrained import DEFAULT_PRETRAINED, checkpoint_path

#: anchored variants: the residual's Gaussian, in pixels of a 160x120 network (scaled to
#: the capture); the policy ``auto-anchored`` is the one of ANCHOR_SIGMA_PX
NET_SIDE_PX = 120
SIGMAS_NET_PX = (4.0,)
#: gated variants: the agreement tolerance, a share of the raw depth
TAUS = (0.02, 0.04)
PROFILES = ("d435", "d415", "l515", "heuristic")


def gated(weight: np.ndarray, network: np.ndarray, raw: np.ndarray, valid: np.ndarray,
          tau: float) -> np.ndarray:
    """``weight`` lowered to 0 where the valid raw depth is within ``tau`` x its depth of
    ``network``, ramping back over the next ``tau``."""
    tolerance = tau * np.maximum(raw, 1e-6)
    ramp = np.clip((np.abs(raw - network) - tolerance) / tolerance, 0, 1)
    return np.where(valid, weight * ramp, weight)


def combine(network: np.ndarray, raw: np.ndarray, probability: np.ndarray,
            variant: dict[str, Any], scale: float, depth_range: tuple[float, float]
            ) -> np.ndarray:
    """(H,W) metres: one variant of ``auto`` (``variant``: a shipped policy, or sigma or
    tau) on the raw readings (valid where > 0, at any range, as the completer's policies
    take them; ``depth_range`` the model's); ``scale`` capture pixels per network pixel."""
    valid = raw > 0
    if "policy" in variant:
        return apply_policy(variant["policy"], network, raw, None, valid, probability,
                            depth_range)
    weight = keep_out_of_range(network_weight(probability, valid), network, raw, depth_range)
    if "sigma" in variant:
        kept = valid & (weight <= 0) & ~out_of_range(raw, depth_range)
        network = anchor_to_raw(network, raw, kept, variant["sigma"] * scale)
    if "tau" in variant:
        weight = gated(weight, network, raw, valid, variant["tau"])
    return blend_by_weight(network, raw, weight)


VARIANTS: dict[str, dict[str, Any]] = {
    "auto": {"policy": "auto"},
    f"auto-anchored (sigma={ANCHOR_SIGMA_PX * NET_SIDE_PX / AUTO_REFERENCE_SIDE_PX:g})":
        {"policy": "auto-anchored"},
    **{f"anchored sigma={s:g}": {"sigma": s} for s in SIGMAS_NET_PX},
    **{f"gated tau={t:g}": {"tau": t} for t in TAUS},
}


def _sse(pred: np.ndarray, gt: np.ndarray, pixels: np.ndarray) -> tuple[float, int]:
    return float(((pred[pixels].astype(np.float64) - gt[pixels]) ** 2).sum()), int(pixels.sum())


def _rmse(total: tuple[float, int]) -> float:
    return float(np.sqrt(total[0] / total[1])) if total[1] else float("nan")


def profile_scores(completer: DepthCompleter, data: Path, split: str) -> dict[str, Any]:
    """Per profile: masked and outside RMSE of every variant and the raw depth."""
    meta = json.loads((data / "metadata.json").read_text())
    K = np.load(data / "camera_intrinsics" / "1-camIntrinsics-D435.npy")
    lo, hi = completer.depth_range
    frames: dict[str, list] = {p: [] for p in PROFILES}
    for scene_id in meta[split]:
        scene = data / f"scene{scene_id}"
        sensor = json.loads((scene / "metadata.json").read_text())["sensor"]
        frames[sensor] += [read_synth_frame(f) for f in sorted(scene.iterdir())
                           if f.is_dir() and f.name.isdigit()]
    out: dict[str, Any] = {}
    for profile, items in frames.items():
        if not items:
            continue
        done = completer.complete_batch([f[0] for f in items], [f[1] for f in items],
                                        [K] * len(items), depth_scale=MM_PER_M,
                                        policy="replace")
        sums = {name: [(0.0, 0), (0.0, 0)] for name in ("raw", *VARIANTS)}
        # glass-free frames: valid raw pixels (any range) kept bit for bit, and their count
        kept = dict.fromkeys(("raw", *VARIANTS), 0)
        glass_free = [0, 0]
        for (_, _, gt, mask), completion in zip(items, done, strict=True):
            raw = completion.raw
            valid = (raw > 0) & (raw >= lo) & (raw <= hi)
            scored = (gt >= lo) & (gt <= hi)
            inside, outside = mask & scored, ~mask & scored & valid
            preds = {"raw": raw, **{name: combine(completion.depth, raw, completion.mask, v,
                                                  1.0, (lo, hi))
                                    for name, v in VARIANTS.items()}}
            if not mask.any():
                glass_free[0] += 1
                glass_free[1] += int((raw > 0).sum())
            for name, pred in preds.items():
                pixels = (inside & valid) if name == "raw" else inside
                for k, region in enumerate((pixels, outside)):
                    s, n = _sse(pred, gt, region)
                    sums[name][k] = (sums[name][k][0] + s, sums[name][k][1] + n)
                if not mask.any():
                    kept[name] += int(((pred == raw) & (raw > 0)).sum())
        raw_outside = _rmse(sums["raw"][1])
        out[profile] = {"frames": len(items), "glass_free_frames": glass_free[0], **{
            name: {"masked_rmse": _rmse(m), "outside_rmse": _rmse(o),
                   "outside_vs_raw": _rmse(o) / raw_outside,
                   "kept_exactly": kept[name] / glass_free[1] if glass_free[1] else None}
            for name, (m, o) in sums.items()}}
    return out


def real_d435(completer: DepthCompleter) -> dict[str, Any]:
    """Every variant on the real D435 frame: masked RMSE and RMSE outside the mask."""
    folder = REAL / D435
    raw_mm = read_depth_png_units(folder / "depth.png")
    gt_mm = read_depth_png_units(folder / "depth-gt.png")
    gt, mask = gt_mm.astype(np.float32) / MM_PER_M, d435_mask(raw_mm, gt_mm)
    K, _ = read_intrinsics(folder / "intrinsics.json")
    completion = completer.complete(read_rgb(folder / "rgb.png"), raw_mm, K=K,
                                    depth_scale=MM_PER_M, policy="replace")
    raw = completion.raw
    lo, hi = completer.depth_range
    scale = min(raw.shape) / min(completer.size)
    inside, outside = mask & (gt >= lo) & (gt <= hi), ~mask & (gt > 0) & (raw > 0)
    out = {}
    for name, variant in VARIANTS.items():
        pred = combine(completion.depth, raw, completion.mask, variant, scale, (lo, hi))
        out[name] = {"masked_rmse": _rmse(_sse(pred, gt, inside)),
                     "outside_rmse": _rmse(_sse(pred, gt, outside))}
    return out


#: the split a policy is chosen on (the others are reported, not chosen on)
CHOOSING_SPLIT = "val"


def table(split: str, scores: dict[str, Any]) -> list[str]:
    """Markdown lines: every profile's and variant's figures on ``split``."""
    role = "where the policy is chosen" if split == CHOOSING_SPLIT else "reported only"
    lines = [f"Split `{split}` ({role}):", "",
             "| profile (frames; glass-free) | variant | masked RMSE | outside RMSE | "
             "outside / raw | valid raw kept exactly, glass-free frames |",
             "|---|---|---:|---:|---:|---:|"]
    for profile, entry in scores.items():
        for name in ("raw", *VARIANTS):
            row = entry[name]
            kept = "-" if row["kept_exactly"] is None else f"{100 * row['kept_exactly']:.1f}%"
            lines.append(f"| {profile} ({entry['frames']}; {entry['glass_free_frames']}) | "
                         f"{name} | {row['masked_rmse']:.4f} | {row['outside_rmse']:.4f} | "
                         f"{row['outside_vs_raw']:.2f}x | {kept} |")
    return [*lines, ""]


def report(data: Path, tables: list[str], real: dict[str, Any], checkpoint: str) -> str:
    """The section's markdown: machine, command, the split tables, the real anecdote."""
    lines = [f"{machine_line()}. Command: `{command_line()}`. Model: `{checkpoint}`, "
             f"`DepthCompleter` defaults (torch f32), on `{data}`: RMSE (m) on the "
             "transparent mask (GT in the model's range) and outside it where the raw depth "
             "is valid (the raw row: on its own valid mask pixels); sigma in pixels of the "
             "160x120 network, tau a share of the depth.", "", *tables,
             f"Real D435 frame ({D435}; an anecdote, decides nothing): " + "; ".join(
                 f"{name} {r['masked_rmse']:.4f} m masked, "
                 f"{MM_PER_M * r['outside_rmse']:.1f} mm outside" for name, r in real.items())
             + "."]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="a tode synth --sensor mix set")
    parser.add_argument("--splits", nargs="+", default=[CHOOSING_SPLIT],
                        help=f"the splits scored (default {CHOOSING_SPLIT})")
    parser.add_argument("--checkpoint", default=None,
                        help="a checkpoint or bundled model with a mask head (default: the "
                             "bundled default)")
    parser.add_argument("--write", action="store_true", help="record it in BENCHMARKS.md")
    args = parser.parse_args()
    name = args.checkpoint or DEFAULT_PRETRAINED
    completer = DepthCompleter.from_checkpoint(checkpoint_path(name), mode=EXACT_MODE.name)
    if not completer.mask_head:
        parser.error(f"{name} has no mask head: the auto policy needs one")
    tables = [line for split in args.splits
              for line in table(split, profile_scores(completer, args.data, split))]
    body = report(args.data, tables, real_d435(completer), name)
    print(body)
    if args.write:
        update_section("auto_variants", "## Variants of the `auto` policy "
                       "(`benchmarks/auto_variants.py`)\n\n" + body + "\n")


if __name__ == "__main__":
    main()
