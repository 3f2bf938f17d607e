"""The bundled pretrained model, measured: synthetic test splits, real captures, latency.

    python benchmarks/pretrained.py --data data/pre160            # the model card's figures
    python benchmarks/pretrained.py --data data/pre160 --checkpoint runs/pretrained/last.ckpt

1. Masked metrics (``transcg`` protocol) on the ``test_known`` and ``test_novel`` splits of a
   ``tode synth`` set, at the model's size, beside the raw depth (on its own pixels), the
   nearest fill and inpainting.
2. The real captures of ``../shared/real`` (its README): the D435 frame, which has ground
   truth, is scored on the mask where GT differs from the raw depth (closed 5x5), against
   the same floors, beside the model under ``--policy fill-missing`` (the raw depth
   kept wherever it is valid) and, for every completer, on the raw depth's own pixels
   (``@raw-pixels``). One frame is an anecdote, not a benchmark. Both frames get a
   picture: RGB | raw | completed (| GT | completed - GT).
   Every completer is ``DepthCompleter`` with its defaults: torch, float32, which is not
   the mode ``tode complete`` runs by default (docs/inference.md, Modes).
3. Latency per frame of ``DepthCompleter`` on the CPU (a 1280x720 frame in, resized to the
   model's size and back), median of warm calls.
4. The targets of issue #31, each MET or MISSED with its figure (:func:`target_table`): per
   simulated camera, mask IoU and the RMSE outside the mask against the raw depth's on
   ``test_novel_<camera>``, and the raw pixels kept bit for bit on the glass-free frames
   of ``test_known_<camera>`` (test_novel has no glass-free scene); on the real D435 frame
   mask IoU against the sensor's holes, masked RMSE against the floors and the RMSE
   outside the mask; on the D415 capture the share of the frame the mask marks and a
   picture of it over the RGB, for a person to judge.

Writes ``OUT/results.json`` and the pictures under ``OUT``, and its section of BENCHMARKS.md
(``--no-write`` to skip). ``--targets-only`` computes item 4 alone (checking a new
checkpoint): ``OUT/targets.json``, ``OUT/targets.md`` and the D415 overlay.

    python benchmarks/pretrained.py --data data/mix160 --targets-only --out /tmp/targets
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from bench_report import ROOT, command_line, machine_line, update_section

from tode.data import open_dataset
from tode.data.io import read_depth_png_units, read_intrinsics, read_rgb
from tode.deploy import DepthCompleter
from tode.deploy.modes import EXACT_MODE
from tode.engine.evaluate import Method, evaluate, fill_method, format_table, model_method
from tode.engine.fills import fill_batch
from tode.metrics import MASK_KEYS, MASK_THRESHOLD, compute_metrics, pooled_mask_scores, valid_gt
from tode.models import load_checkpoint
from tode.names import FILLS
from tode.pretrained import DEFAULT_PRETRAINED, pretrained_path
from tode.viz import colorize, depth_range, error_colorize, panel, save_png

PROTOCOL = "transcg"
SPLITS = ("test_known", "test_novel")
FLOORS = FILLS
REAL = ROOT.parent / "shared" / "real"
D435, D415 = "transcg-collector-d435", "d415-xiaomeng"
MM_PER_M = 1000.0
#: the real D435 frame's transparent mask: where GT differs from the raw depth, closed by this
MASK_CLOSE_PX = 5
#: the policy scored beside the default on the real frame (raw depth kept where valid)
FILL_MISSING = "fill-missing"
#: warm calls timed for the latency, after this many untimed ones
LATENCY_CALLS, LATENCY_WARMUP = 20, 3
#: colour range of the real-frame pictures (metres) and of their error maps
ERROR_SCALE_M = 0.05
SHOWN = ("rmse", "rel", "mae", "delta_105", "delta_110", "delta_125")
#: the committed fixture the tests recompute a model-card figure on (test_pretrained.py):
#: view 0 of the first test_novel scene of each sensor profile of the benchmark's set
FIXTURE = ROOT / "tests" / "fixtures" / "pretrained-card"
FIXTURE_SPLIT = "test_novel"
PROFILES = ("d435", "d415", "l515", "heuristic")


#: the completers scored: the bundled model under its default policy, and the one before it
NEW, OLD = "tode (default policy)", "before: stage 3, no head (default policy)"
#: the previous bundled weights (configs/pretrained-mix.yaml says how to extract them)
BEFORE = ROOT / "runs" / "pretrained-stage3" / "tode-synth-160-stage3.safetensors"


def _shown(path: Path) -> str:
    return str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path)


def sha256(path: Path) -> str:
    """Hex SHA-256 of a file (the shipped weights are tied to their figures by it)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_fixture(data: Path, out: Path = FIXTURE) -> Path:
    """Copy view 0 of the first ``test_novel`` scene of each profile of ``data`` (a
    ``tode synth --sensor mix`` set) into ``out``, a TransCG-layout set of its own."""
    meta = json.loads((data / "metadata.json").read_text())
    scenes = [meta[f"{FIXTURE_SPLIT}_{p}"][0] for p in PROFILES
              if meta.get(f"{FIXTURE_SPLIT}_{p}")]
    if out.exists():
        shutil.rmtree(out)
    (out / "camera_intrinsics").mkdir(parents=True)
    shutil.copy(data / "camera_intrinsics" / "1-camIntrinsics-D435.npy",
                out / "camera_intrinsics")
    for scene_id in scenes:
        src = data / f"scene{scene_id}"
        (out / src.name).mkdir()
        scene_meta = json.loads((src / "metadata.json").read_text())
        scene_meta["D435_valid_perspective_list"] = [0]
        (out / src.name / "metadata.json").write_text(json.dumps(scene_meta, indent=1))
        shutil.copytree(src / "0", out / src.name / "0")
    root = {"total_scenes": len(scenes), "perspective_num": 1, "train": [], "test": scenes,
            FIXTURE_SPLIT: scenes, "source": _shown(data.resolve()),
            "generator": meta["generator"]}
    (out / "metadata.json").write_text(json.dumps(root, indent=1))
    return out


def fixture_figures(checkpoint: Path, fixture: Path = FIXTURE) -> dict[str, float]:
    """The model's masked metrics on the committed fixture (what test_pretrained.py
    recomputes)."""
    model = load_checkpoint(checkpoint)
    dataset = open_dataset("transcg", fixture, FIXTURE_SPLIT,
                           preprocessing=model.preprocessing, limit_gt=False, camera="d435")
    method = model_method(model, "tode")
    summary = evaluate(method, dataset, PROTOCOL, batch_size=len(dataset),
                       progress=False).summary
    return {"frames": len(dataset),
            **{k: float(summary[k]) for k in (*SHOWN, *MASK_KEYS) if k in summary}}


#: targets of issue #20 (model card): mask IoU, RMSE outside the mask against the raw
#: depth's, and the L515 split's masked RMSE against the raw depth's
IOU_TARGET = 0.8
OUTSIDE_RATIO_TARGET = 1.1
L515_BELOW_RAW_TARGET = 0.4


def read_synth_frame(folder: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """rgb (H,W,3) uint8, raw (uint16 mm), GT (metres) and mask (bool) of a synth frame."""
    rgb = read_rgb(folder / "rgb1.png")
    raw_mm = read_depth_png_units(folder / "depth1.png")
    gt = read_depth_png_units(folder / "depth1-gt.png").astype(np.float32) / MM_PER_M
    mask = cv2.imread(str(folder / "depth1-gt-mask.png"), cv2.IMREAD_UNCHANGED) > 0
    return rgb, raw_mm, gt, mask


def synth_intrinsics(data: Path) -> np.ndarray:
    """The (3,3) float64 intrinsics (pixels) of a ``tode synth`` set's frames."""
    return np.load(data / "camera_intrinsics" / "1-camIntrinsics-D435.npy")


def has_glass(scene_meta: dict[str, Any]) -> bool:
    """Whether a ``tode synth`` scene (its metadata.json) holds a transparent object: its
    ``has_glass``, or for a set rendered before that key, any object ``transparent``."""
    if "has_glass" in scene_meta:
        return bool(scene_meta["has_glass"])
    return any(o.get("transparent", False) for o in scene_meta.get("objects", []))


def split_folders(data: Path, split: str, glass_free: bool = False) -> list[Path]:
    """The frame folders of ``split`` of a ``tode synth`` set ``data``, scene by scene (none
    where the set does not list the split); with ``glass_free``, only those of scenes
    without a transparent object."""
    meta = json.loads((data / "metadata.json").read_text())
    folders = []
    for scene_id in meta.get(split, []):
        scene = data / f"scene{scene_id}"
        if glass_free and has_glass(json.loads((scene / "metadata.json").read_text())):
            continue
        folders += [f for f in sorted(scene.iterdir()) if f.is_dir() and f.name.isdigit()]
    return folders


def _pooled_rmse(pred: np.ndarray, gt: np.ndarray, pixels: np.ndarray) -> float:
    return float(np.sqrt(np.mean((pred[pixels].astype(np.float64) - gt[pixels]) ** 2))) \
        if pixels.any() else float("nan")


def prob_mask_scores(prob: np.ndarray, mask: np.ndarray) -> dict[str, float]:
    """Pooled mask IoU, F1, precision and recall of ``prob >= MASK_THRESHOLD`` over every
    pixel (tode.metrics' arithmetic; its own pixel set is the protocol's valid GT)."""
    pred = prob >= MASK_THRESHOLD
    counts = torch.tensor([(pred & mask).sum(), (pred & ~mask).sum(), (~pred & mask).sum()])
    return pooled_mask_scores(counts)


def profile_split(completers: dict[str, DepthCompleter], data: Path, split: str
                  ) -> dict[str, Any]:
    """Every completer's default output on ``split`` of ``data`` (a mix set) against the
    raw depth: masked metrics, mask IoU / F1 (a completer with the head), and the pooled
    RMSE outside the mask where the raw depth is valid (in the model's range) and GT is
    scored by the protocol."""
    K = synth_intrinsics(data)
    frames = [read_synth_frame(f) for f in split_folders(data, split)]
    gts = np.stack([f[2] for f in frames])
    masks = np.stack([f[3] for f in frames])
    raws = np.stack([f[1] for f in frames]).astype(np.float32) / MM_PER_M
    lo, hi = next(iter(completers.values())).depth_range
    scored_gt = valid_gt(torch.from_numpy(gts), PROTOCOL).numpy()
    outside = ~masks & scored_gt & (raws >= lo) & (raws <= hi) & (raws > 0)
    raw_outside = _pooled_rmse(raws, gts, outside)
    rows: dict[str, Any] = {}
    raw_row = compute_metrics(raws, gts, masks & (raws > 0), PROTOCOL)
    raw_row["coverage"] = float(100 * (masks & (raws > 0) & scored_gt).sum()
                                / max((masks & scored_gt).sum(), 1))
    raw_row["outside_rmse"] = raw_outside
    rows["raw"] = raw_row
    for name, completer in completers.items():
        done = completer.complete_batch([f[0] for f in frames], [f[1] for f in frames],
                                        [K] * len(frames), depth_scale=MM_PER_M)
        depth = np.stack([c.depth for c in done])
        row: dict[str, Any] = compute_metrics(depth, gts, masks, PROTOCOL)
        row["outside_rmse"] = _pooled_rmse(depth, gts, outside)
        row["outside_vs_raw"] = row["outside_rmse"] / raw_outside
        if done[0].mask is not None:
            row.update(prob_mask_scores(np.stack([c.mask for c in done]), masks))
        rows[name] = row
    return {"frames": len(frames), "outside_pixels": int(outside.sum()), "methods": rows}


def synthetic_profiles(completers: dict[str, DepthCompleter], data: Path) -> dict[str, Any]:
    """:func:`profile_split` on each profile's novel-shape test split (``test_novel_P``)."""
    out = {}
    for profile in PROFILES:
        split = f"{FIXTURE_SPLIT}_{profile}"
        out[profile] = profile_split(completers, data, split)
        print(f"{split}: {out[profile]['frames']} frames")
        for name, row in out[profile]["methods"].items():
            extra = (f", mask IoU {row['mask_iou']:.3f} F1 {row['mask_f1']:.3f}"
                     if "mask_iou" in row else "")
            print(f"  {name}: masked RMSE {row['rmse']:.4f}, outside RMSE "
                  f"{row['outside_rmse']:.4f}{extra}")
    return out


def synthetic(checkpoint: Path, data: Path, batch_size: int) -> dict[str, Any]:
    """Masked metrics of the model and the floors on each test split of ``data``."""
    model = load_checkpoint(checkpoint)
    size = model.preprocessing.size
    out: dict[str, Any] = {}
    for split in SPLITS:
        # the input depth limited once, by the reader; GT left to the protocol
        dataset = open_dataset("transcg", data, split, preprocessing=model.preprocessing,
                               limit_gt=False, camera="d435")
        methods = {"tode": model_method(model, "tode")}
        methods.update({f: fill_method(f) for f in FLOORS})
        summaries = {name: evaluate(m, dataset, PROTOCOL, batch_size=batch_size,
                                    progress=False).summary for name, m in methods.items()}
        # the model scored on the raw depth's own pixels, beside the raw floor
        on_raw = Method("tode@raw-pixels", methods["tode"].predict, methods["raw"].scored)
        summaries[on_raw.name] = evaluate(on_raw, dataset, PROTOCOL, batch_size=batch_size,
                                          progress=False).summary
        print(f"{split}: {len(dataset)} frames at {size[0]}x{size[1]}")
        print(format_table(summaries, PROTOCOL))
        out[split] = {"frames": len(dataset), "methods": summaries}
    return out


def d435_mask(raw_mm: np.ndarray, gt_mm: np.ndarray) -> np.ndarray:
    """(H,W) bool: the real D435 frame's transparent mask from its raw and GT depth (uint16
    mm): where GT differs from the raw depth, closed MASK_CLOSE_PX x MASK_CLOSE_PX."""
    kernel = np.ones((MASK_CLOSE_PX, MASK_CLOSE_PX), np.uint8)
    differs = ((gt_mm > 0) & (gt_mm != raw_mm)).astype(np.uint8)
    return (cv2.morphologyEx(differs, cv2.MORPH_CLOSE, kernel) > 0) & (gt_mm > 0)


def _kept(completion: Any, depth_range: tuple[float, float]) -> dict[str, float]:
    """Where the raw depth is valid and in range: the share the completion keeps bit for
    bit, and how many pixels it changes outside the predicted mask (probability below the
    threshold; the policy's grown, feathered border lies there)."""
    raw, depth = completion.raw, completion.depth
    valid = (raw > 0) & (raw >= depth_range[0]) & (raw <= depth_range[1])
    changed = valid & (depth != raw)
    entry = {"raw_valid_pixels": int(valid.sum()),
             "kept_exactly_share": float(1 - changed.sum() / max(valid.sum(), 1))}
    if completion.mask is not None:
        outside = completion.mask < MASK_THRESHOLD
        entry["changed_outside_predicted_mask"] = int((changed & outside).sum())
        entry["raw_valid_outside_predicted_mask"] = int((valid & outside).sum())
    return entry


def real(completers: dict[str, DepthCompleter], out: Path) -> dict[str, Any]:
    """Complete both real captures with every completer, score the D435 frame, draw the
    pictures (the bundled model's)."""
    new = completers[NEW]
    results: dict[str, Any] = {}
    for name in (D435, D415):
        folder = REAL / name
        rgb = read_rgb(folder / "rgb.png")
        raw_mm = read_depth_png_units(folder / "depth.png")
        K, _ = read_intrinsics(folder / "intrinsics.json")
        done = {m: c.complete(rgb, raw_mm, K=K, depth_scale=MM_PER_M)
                for m, c in completers.items()}
        completion = done[NEW]
        raw = completion.raw
        vmin, vmax = depth_range([raw, completion.depth])
        tiles = [rgb, colorize(raw, vmin, vmax), colorize(completion.depth, vmin, vmax)]
        titles = ["RGB", "raw depth (black: missing)", "completed (bundled model)"]
        if completion.mask is not None:
            tiles.append(colorize(completion.mask.astype(np.float32), 0.0, 1.0))
            titles.append("transparency probability (0-1)")
        entry: dict[str, Any] = {"size": list(rgb.shape[1::-1]),
                                 "kept": {m: _kept(c, new.depth_range)
                                          for m, c in done.items()}}
        if (folder / "depth-gt.png").is_file():
            gt_mm = read_depth_png_units(folder / "depth-gt.png")
            gt = gt_mm.astype(np.float32) / MM_PER_M
            mask = d435_mask(raw_mm, gt_mm)
            scored = {m: compute_metrics(c.depth, gt, mask, PROTOCOL) for m, c in done.items()}
            for m, c in completers.items():
                kept = c.complete(rgb, raw_mm, K=K, depth_scale=MM_PER_M,
                                  policy=FILL_MISSING).depth
                scored[f"{m}, --policy {FILL_MISSING}"] = compute_metrics(kept, gt, mask,
                                                                          PROTOCOL)
            raw_t = torch.from_numpy(raw)[None, None]
            mask_t = torch.from_numpy(mask)[None, None]
            scored["raw"] = compute_metrics(raw, gt, mask & (raw > 0), PROTOCOL)
            # percent of the mask, as tode.engine.evaluate reports it
            scored["raw"]["coverage"] = float(100 * (mask & (raw > 0)).sum() / mask.sum())
            for fill in ("nearest", "inpaint"):
                filled = fill_batch(fill, raw_t, mask_t)[0, 0].numpy()
                scored[fill] = compute_metrics(filled, gt, mask, PROTOCOL)
            # every completer on the raw depth's own pixels too, beside the raw row
            for m, c in done.items():
                scored[f"{m} @raw-pixels"] = compute_metrics(c.depth, gt, mask & (raw > 0),
                                                             PROTOCOL)
            # outside the mask the GT is the raw depth itself (TransCG merges them)
            outside = ~mask & (gt > 0) & (raw > 0)
            entry["outside_rmse"] = {m: _pooled_rmse(c.depth, gt, outside)
                                     for m, c in done.items()}
            if completion.mask is not None:
                entry["mask_scores"] = prob_mask_scores(completion.mask, mask)
            entry.update({"mask_pixels": int(mask.sum()), "methods": scored})
            err = np.where(mask, completion.depth - gt, np.nan)
            tiles += [colorize(gt, vmin, vmax), error_colorize(err, ERROR_SCALE_M)]
            titles += ["ground truth", f"completed - GT on the mask (+-{ERROR_SCALE_M:g} m)"]
            print(f"{name}: {int(mask.sum())} mask pixels; outside-mask RMSE "
                  + ", ".join(f"{m} {v:.4f}" for m, v in entry["outside_rmse"].items()))
            print(format_table(scored, PROTOCOL))
        print(f"{name}: kept {entry['kept']}")
        image = panel(tiles, titles, colorbar=(vmin, vmax, "depth (m)"))
        path = out / f"real_{name}.png"
        save_png(path, image)
        entry["picture"] = _shown(path)
        results[name] = entry
    return results


# ---------------------------------------------------------------- the targets of issue #31
#: targets of issue #31 (item 4), reported per simulated camera and real frame as MET or
#: MISSED: pooled mask IoU on every camera's novel-shape test split (a fraction)
TARGET_MASK_IOU = 0.8
#: the completion's RMSE outside the GT mask at most this times the raw depth's there
#: (over the raw depth's valid pixels, GT valid), on every camera's novel-shape split
TARGET_OUTSIDE_RATIO = 1.1
#: the share of the valid raw pixels of glass-free frames the completion keeps bit for bit
TARGET_KEPT_SHARE = 0.99
#: the real D435 frame: predicted mask IoU at least this (a fraction) ...
TARGET_REAL_MASK_IOU = 0.6
#: ... and at least this times the IoU of the sensor's holes (raw == 0) taken as the mask
TARGET_REAL_IOU_OVER_HOLES = 2.0
#: the real D435 frame: completion RMSE - raw RMSE outside the mask at most this (metres)
TARGET_REAL_OUTSIDE_EXCESS_M = 0.003
#: the floors the real D435 frame's masked RMSE must be below
REAL_FLOORS = ("nearest", FILL_MISSING)
#: a row's verdict: the target met, missed, not judged for want of data, or left to a person
MET, MISSED, NO_DATA, BY_EYE = "MET", "MISSED", "NO DATA", "BY EYE"
#: the D415 capture's overlay: the predicted mask blended in this colour at this weight
OVERLAY_RGB = np.array([255, 0, 255], np.float32)
OVERLAY_ALPHA = 0.45
GLASS_FREE_NOTE = ("glass-free scenes occur only in the train and test_known splits, never "
                   "in test_novel: this target is judged on the glass-free frames of "
                   "`test_known_<camera>`")


@dataclass
class Target:
    """One row of the target table: what is asked, where, the figure measured (formatted,
    its unit named), the verdict (MET, MISSED, NO_DATA or BY_EYE) and the figure's number
    (None where there is none)."""

    target: str
    where: str
    figure: str
    verdict: str
    value: float | None = None


def _met(ok: bool) -> str:
    return MET if ok else MISSED


def mask_iou_target(prob: np.ndarray | None, gt_mask: np.ndarray, where: str) -> Target:
    """Mask IoU >= TARGET_MASK_IOU: ``prob`` (N,H,W) transparency probability in [0, 1]
    (None: a model without the head) against ``gt_mask`` (N,H,W) bool, pooled over every
    pixel of every frame."""
    target = f"mask IoU >= {TARGET_MASK_IOU}"
    if prob is None:
        return Target(target, where, "no mask head", MISSED)
    if not gt_mask.any():
        return Target(target, where, "no transparent pixel in the GT", NO_DATA)
    iou = prob_mask_scores(prob, gt_mask)["mask_iou"]
    return Target(target, where, f"IoU {iou:.3f}", _met(iou >= TARGET_MASK_IOU), iou)


def outside_rmse_target(depth: np.ndarray, raw: np.ndarray, gt: np.ndarray,
                        gt_mask: np.ndarray, where: str) -> Target:
    """Outside the GT mask, the completion's pooled RMSE within TARGET_OUTSIDE_RATIO x the
    raw depth's, over the raw depth's valid (> 0) pixels whose GT the protocol scores.
    ``depth``, ``raw``, ``gt``: (N,H,W) metres; ``gt_mask``: (N,H,W) bool."""
    target = f"RMSE outside the mask <= {TARGET_OUTSIDE_RATIO}x the raw depth's"
    outside = ~gt_mask & (raw > 0) & valid_gt(torch.from_numpy(gt), PROTOCOL).numpy()
    if not outside.any():
        return Target(target, where, "no valid raw pixel outside the mask", NO_DATA)
    done, base = _pooled_rmse(depth, gt, outside), _pooled_rmse(raw, gt, outside)
    ratio = done / base if base > 0 else (1.0 if done == 0 else math.inf)
    return Target(target, where, f"{ratio:.2f}x ({done:.4f} m against {base:.4f} m, "
                  f"{int(outside.sum())} pixels)",
                  _met(done <= TARGET_OUTSIDE_RATIO * base), ratio)


def kept_exactly_target(depth: np.ndarray, raw: np.ndarray, where: str) -> Target:
    """At least TARGET_KEPT_SHARE of the valid (> 0) raw pixels kept bit for bit:
    ``depth`` the completion and ``raw`` the raw depth it was given, (N,H,W) float32
    metres, of glass-free frames."""
    target = f">= {TARGET_KEPT_SHARE:.0%} of the valid raw pixels kept exactly"
    valid = raw > 0
    if not valid.any():
        return Target(target, where, "no valid raw pixel", NO_DATA)
    share = float((valid & (depth == raw)).sum() / valid.sum())
    return Target(target, where, f"{100 * share:.2f}% of {int(valid.sum())} pixels",
                  _met(share >= TARGET_KEPT_SHARE), share)


def real_mask_target(prob: np.ndarray | None, raw: np.ndarray, mask: np.ndarray,
                     where: str) -> Target:
    """Mask IoU >= TARGET_REAL_MASK_IOU and >= TARGET_REAL_IOU_OVER_HOLES x the IoU of the
    sensor's holes (``raw`` == 0, metres) taken as the mask: ``prob`` (H,W) probability
    (None: no head), ``mask`` (H,W) bool the frame's transparent mask."""
    target = (f"mask IoU >= {TARGET_REAL_MASK_IOU} and >= {TARGET_REAL_IOU_OVER_HOLES:g}x "
              "the sensor holes' IoU")
    holes = prob_mask_scores((raw == 0).astype(np.float32), mask)["mask_iou"]
    if prob is None:
        return Target(target, where, f"no mask head (holes' IoU {holes:.3f})", MISSED)
    iou = prob_mask_scores(prob, mask)["mask_iou"]
    ok = iou >= TARGET_REAL_MASK_IOU and iou >= TARGET_REAL_IOU_OVER_HOLES * holes
    return Target(target, where, f"IoU {iou:.3f}; holes (raw == 0) {holes:.3f}, "
                  f"{TARGET_REAL_IOU_OVER_HOLES:g}x: {TARGET_REAL_IOU_OVER_HOLES * holes:.3f}",
                  _met(ok), iou)


def real_masked_rmse_target(depth: np.ndarray, floors: dict[str, float], gt: np.ndarray,
                            mask: np.ndarray, where: str) -> Target:
    """Masked RMSE (``PROTOCOL``, metres) of the completion ``depth`` (H,W metres) against
    ``gt`` on ``mask`` below every floor of ``floors`` (name: its masked RMSE, metres)."""
    target = "masked RMSE below " + " and ".join(f"`{name}`" for name in floors)
    rmse = float(compute_metrics(depth, gt, mask, PROTOCOL)["rmse"])
    ok = all(rmse < floor for floor in floors.values())
    return Target(target, where, f"{rmse:.4f} m; " + ", ".join(
        f"{name} {floor:.4f} m" for name, floor in floors.items()), _met(ok), rmse)


def real_outside_target(depth: np.ndarray, raw: np.ndarray, gt: np.ndarray,
                        mask: np.ndarray, where: str) -> Target:
    """Outside ``mask`` (H,W bool), over the valid raw pixels with GT: the completion's
    RMSE minus the raw depth's at most TARGET_REAL_OUTSIDE_EXCESS_M (``depth``, ``raw``,
    ``gt``: (H,W) metres)."""
    target = (f"RMSE outside the mask <= the raw depth's + "
              f"{MM_PER_M * TARGET_REAL_OUTSIDE_EXCESS_M:g} mm")
    outside = ~mask & (gt > 0) & (raw > 0)
    if not outside.any():
        return Target(target, where, "no valid raw pixel outside the mask", NO_DATA)
    done, base = _pooled_rmse(depth, gt, outside), _pooled_rmse(raw, gt, outside)
    excess = done - base
    return Target(target, where, f"+{MM_PER_M * excess:.1f} mm ({MM_PER_M * done:.1f} mm "
                  f"against {MM_PER_M * base:.1f} mm)",
                  _met(excess <= TARGET_REAL_OUTSIDE_EXCESS_M), excess)


def mask_overlay(rgb: np.ndarray, prob: np.ndarray) -> np.ndarray:
    """(H,W,3) uint8: ``rgb`` (H,W,3) uint8 with the predicted mask (``prob`` >=
    MASK_THRESHOLD) blended in OVERLAY_RGB and outlined."""
    pred = prob >= MASK_THRESHOLD
    out = rgb.astype(np.float32)
    out[pred] = (1 - OVERLAY_ALPHA) * out[pred] + OVERLAY_ALPHA * OVERLAY_RGB
    out = out.round().astype(np.uint8)
    contours, _ = cv2.findContours(pred.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, tuple(int(c) for c in OVERLAY_RGB), 1)
    return out


def mask_share_target(prob: np.ndarray | None, where: str, picture: str) -> Target:
    """The share of the frame the predicted mask (``prob`` (H,W) >= MASK_THRESHOLD)
    marks, for a person to judge on ``picture`` (the overlay)."""
    target = "the predicted mask finds the clear bottle only (not the foil, mug, ball)"
    if prob is None:
        return Target(target, where, "no mask head", MISSED)
    share = float((prob >= MASK_THRESHOLD).mean())
    return Target(target, where, f"{100 * share:.1f}% of the frame marked; picture "
                  f"`{picture}`", BY_EYE, share)


def _complete_folders(completer: DepthCompleter, data: Path, folders: list[Path]
                      ) -> tuple[list[Any], np.ndarray, np.ndarray]:
    """The completions of synth frame folders with their (N,H,W) GT (metres) and mask."""
    frames = [read_synth_frame(f) for f in folders]
    done = completer.complete_batch([f[0] for f in frames], [f[1] for f in frames],
                                    [synth_intrinsics(data)] * len(frames),
                                    depth_scale=MM_PER_M)
    return done, np.stack([f[2] for f in frames]), np.stack([f[3] for f in frames])


def synthetic_targets(completer: DepthCompleter, data: Path) -> list[Target]:
    """Per camera of PROFILES: mask IoU and outside-mask RMSE on ``test_novel_<camera>``,
    raw pixels kept exactly on the glass-free frames of ``test_known_<camera>``; a row says
    NO_DATA where its split has no frames."""
    rows = []
    for camera in PROFILES:
        novel = f"{FIXTURE_SPLIT}_{camera}"
        folders = split_folders(data, novel)
        where = f"{camera}, `{novel}` ({len(folders)} frames)"
        if folders:
            done, gts, masks = _complete_folders(completer, data, folders)
            probs = None if done[0].mask is None else np.stack([c.mask for c in done])
            rows += [mask_iou_target(probs, masks, where),
                     outside_rmse_target(np.stack([c.depth for c in done]),
                                         np.stack([c.raw for c in done]), gts, masks, where)]
        else:
            rows += [Target(f"mask IoU >= {TARGET_MASK_IOU}", where, f"no frames in {novel}",
                            NO_DATA),
                     Target(f"RMSE outside the mask <= {TARGET_OUTSIDE_RATIO}x the raw "
                            "depth's", where, f"no frames in {novel}", NO_DATA)]
        known = f"test_known_{camera}"
        folders = split_folders(data, known, glass_free=True)
        where = f"{camera}, glass-free frames of `{known}` ({len(folders)} frames)"
        if folders:
            done, _, _ = _complete_folders(completer, data, folders)
            rows.append(kept_exactly_target(np.stack([c.depth for c in done]),
                                            np.stack([c.raw for c in done]), where))
        else:
            rows.append(Target(f">= {TARGET_KEPT_SHARE:.0%} of the valid raw pixels kept "
                               "exactly", where, f"no glass-free frames in {known}", NO_DATA))
    return rows


def real_targets(completer: DepthCompleter, out: Path) -> list[Target]:
    """The real D435 frame's three targets (its mask: :func:`d435_mask`; the floors
    computed on it) and the D415 capture's mask share, its overlay written to
    ``OUT/targets_d415_mask.png``."""
    folder = REAL / D435
    rgb = read_rgb(folder / "rgb.png")
    raw_mm = read_depth_png_units(folder / "depth.png")
    gt_mm = read_depth_png_units(folder / "depth-gt.png")
    K, _ = read_intrinsics(folder / "intrinsics.json")
    done = completer.complete(rgb, raw_mm, K=K, depth_scale=MM_PER_M)
    kept = completer.complete(rgb, raw_mm, K=K, depth_scale=MM_PER_M, policy=FILL_MISSING)
    gt, mask = gt_mm.astype(np.float32) / MM_PER_M, d435_mask(raw_mm, gt_mm)
    nearest = fill_batch("nearest", torch.from_numpy(done.raw)[None, None],
                         torch.from_numpy(mask)[None, None])[0, 0].numpy()
    floors = {name: float(compute_metrics(depth, gt, mask, PROTOCOL)["rmse"])
              for name, depth in zip(REAL_FLOORS, (nearest, kept.depth), strict=True)}
    where = f"real D435 `{D435}` ({int(mask.sum())} mask pixels)"
    rows = [real_mask_target(done.mask, done.raw, mask, where),
            real_masked_rmse_target(done.depth, floors, gt, mask, where),
            real_outside_target(done.depth, done.raw, gt, mask, where)]
    folder = REAL / D415
    rgb = read_rgb(folder / "rgb.png")
    K, _ = read_intrinsics(folder / "intrinsics.json")
    done = completer.complete(rgb, read_depth_png_units(folder / "depth.png"), K=K,
                              depth_scale=MM_PER_M)
    path = out / "targets_d415_mask.png"
    if done.mask is not None:
        share = 100 * float((done.mask >= MASK_THRESHOLD).mean())
        save_png(path, panel([rgb, mask_overlay(rgb, done.mask)],
                             ["RGB", f"predicted mask (p >= {MASK_THRESHOLD}): "
                                     f"{share:.1f}% of the frame"]))
    rows.append(mask_share_target(done.mask, f"real D415 `{D415}` (no GT)", _shown(path)))
    return rows


def target_table(completer: DepthCompleter, data: Path, out: Path) -> list[Target]:
    """Every row of issue #31's target table for ``completer`` (the synthetic splits of
    ``data``, then the real frames), printed as they come."""
    rows = synthetic_targets(completer, data) + real_targets(completer, out)
    for row in rows:
        print(f"{row.verdict:>7}  {row.where}: {row.target}: {row.figure}")
    return rows


def targets_markdown(rows: list[Target]) -> list[str]:
    """The target table (markdown lines)."""
    lines = ["Targets of issue #31 (item 4), the checkpoint's default output (policy "
             "`auto`), masks thresholded at 0.5 and pooled over every pixel; RMSE outside "
             "the mask over the raw depth's valid pixels whose GT is valid; the "
             f"kept-exactly target: {GLASS_FREE_NOTE}:", "",
             "| target | camera / frame | figure | verdict |", "|---|---|---|---|"]
    lines += [f"| {r.target} | {r.where} | {r.figure} | **{r.verdict}** |" for r in rows]
    return [*lines, ""]


def latency(checkpoint: Path) -> dict[str, float]:
    """Median seconds per 1280x720 frame through DepthCompleter (torch, CPU)."""
    completer = DepthCompleter.from_checkpoint(checkpoint, mode=EXACT_MODE.name)
    rgb = read_rgb(REAL / D435 / "rgb.png")
    raw_mm = read_depth_png_units(REAL / D435 / "depth.png")
    times = []
    for i in range(LATENCY_WARMUP + LATENCY_CALLS):
        start = time.perf_counter()
        completer(rgb, raw_mm, depth_scale=MM_PER_M)
        if i >= LATENCY_WARMUP:
            times.append(time.perf_counter() - start)
    return {"median_s": float(np.median(times)), "p90_s": float(np.percentile(times, 90)),
            "min_s": float(np.min(times)), "max_s": float(np.max(times)),
            "threads": torch.get_num_threads(), "size": list(completer.size)}


def _row(name: str, m: dict[str, Any]) -> str:
    values = " | ".join(f"{m[k]:.4f}" if k in ("rmse", "rel", "mae") else f"{m[k]:.1f}"
                        for k in SHOWN)
    note = f" ({m['coverage']:.0f}% of the mask)" if "coverage" in m else ""
    return f"| {name}{note} | {values} |"


def _verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def profile_markdown(profiles: dict[str, Any]) -> list[str]:
    """The per-profile table with the issue's targets."""
    lines = ["Per sensor profile, novel-shape test splits (`test_novel_<profile>`), each "
             "completer's default output (policy `auto` for the model with the head) at "
             "160x120: masked RMSE (m), mask IoU / F1 (threshold 0.5, pooled over pixels), "
             "and the pooled RMSE outside the mask where the raw depth is valid (in "
             "0.3-1.5 m) against the raw depth's there:", "",
             "| profile (frames) | method | masked RMSE | mask IoU | mask F1 | outside RMSE "
             "| outside / raw |", "|---|---|---|---|---|---|---|"]
    for profile, entry in profiles.items():
        for name, row in entry["methods"].items():
            iou = f"{row['mask_iou']:.3f}" if "mask_iou" in row else ""
            f1 = f"{row['mask_f1']:.3f}" if "mask_f1" in row else ""
            ratio = f"{row['outside_vs_raw']:.2f}x" if "outside_vs_raw" in row else "1x"
            shown = name if name != "raw" else f"raw ({row['coverage']:.0f}% of the mask)"
            lines.append(f"| {profile} ({entry['frames']}) | {shown} | {row['rmse']:.4f} | "
                         f"{iou} | {f1} | {row['outside_rmse']:.4f} | {ratio} |")
    lines.append("")
    new = {p: e["methods"][NEW] for p, e in profiles.items()}
    iou_ok = all(r.get("mask_iou", 0) >= IOU_TARGET for r in new.values())
    out_ok = all(r["outside_vs_raw"] <= OUTSIDE_RATIO_TARGET for r in new.values())
    l515 = profiles["l515"]["methods"]
    below = 1 - l515[NEW]["rmse"] / l515["raw"]["rmse"]
    lines += [f"Targets: mask IoU >= {IOU_TARGET} on every profile: "
              f"**{_verdict(iou_ok)}** (" + ", ".join(
                  f"{p} {r.get('mask_iou', float('nan')):.3f}" for p, r in new.items())
              + f"); outside RMSE within {OUTSIDE_RATIO_TARGET}x the raw depth's: "
              f"**{_verdict(out_ok)}** (" + ", ".join(
                  f"{p} {r['outside_vs_raw']:.2f}x" for p, r in new.items())
              + f"); l515 masked RMSE at least {L515_BELOW_RAW_TARGET:.0%} below the raw "
              f"depth's: **{_verdict(below >= L515_BELOW_RAW_TARGET)}** ({below:.0%} below).",
              ""]
    return lines


def markdown(results: dict[str, Any]) -> str:
    """The BENCHMARKS.md section."""
    lines = ["## Bundled pretrained model", "", f"`{command_line()}`", "",
             f"{machine_line()}. All through `DepthCompleter` with its defaults: torch, "
             "float32 (not `tode complete`'s default engine mode; BENCHMARKS' Speed section "
             "has what the other modes change).", "",
             f"Checkpoint: `{results['checkpoint']}` (SHA-256 "
             f"`{results['weights_sha256'][:16]}...`); before: `{results['before']}`"
             + "".join(f"; {label}: `{path}`" for label, path in results.get("also", {}).items())
             + ".", ""]
    lines += profile_markdown(results["profiles"])
    lines += targets_markdown([Target(**row) for row in results["targets"]])
    header = "| method | RMSE | REL | MAE | d1.05 | d1.10 | d1.25 |\n|---|---|---|---|---|---|---|"
    for split, entry in results["synthetic"].items():
        lines += [f"`tode synth` {split}, every profile ({entry['frames']} frames), the "
                  f"network's output (no policy), masked, protocol `{PROTOCOL}`:", "", header]
        lines += [_row(name, m) for name, m in entry["methods"].items()]
        lines.append("")
    d435 = results["real"][D435]
    lines += [f"Real D435 frame ({d435['mask_pixels']} mask pixels; one frame, an anecdote, "
              "not a benchmark):", "", header]
    lines += [_row(name, m) for name, m in d435["methods"].items()]
    lines += ["", "Outside the mask (GT = the raw depth there), RMSE against it: " + ", ".join(
        f"{m} {1000 * v:.1f} mm" for m, v in d435["outside_rmse"].items()) + "."]
    if "mask_scores" in d435:
        ms = d435["mask_scores"]
        lines.append(f"Predicted mask on it: IoU {ms['mask_iou']:.3f}, F1 {ms['mask_f1']:.3f} "
                     f"(precision {ms['mask_precision']:.3f}, recall {ms['mask_recall']:.3f}).")
    for name in (D435, D415):
        kept = results["real"][name]["kept"][NEW]
        extra = (f"; {kept['changed_outside_predicted_mask']} of the "
                 f"{kept['raw_valid_outside_predicted_mask']} such pixels outside the "
                 "predicted mask changed" if "changed_outside_predicted_mask" in kept else "")
        lines.append(f"{name}: the default completion keeps "
                     f"{100 * kept['kept_exactly_share']:.1f}% of the "
                     f"{kept['raw_valid_pixels']} valid raw pixels bit for bit{extra}.")
    fx = results["fixture"]
    lines += ["", f"Committed fixture `{fx['dir']}` ({fx['frames']} frames, "
              f"`tests/test_pretrained.py` recomputes it): masked RMSE {fx['rmse']:.4f} m "
              "(the network's output, no policy)"
              + (f", mask IoU {fx['mask_iou']:.4f}" if "mask_iou" in fx else "") + "."]
    lat = results["latency"]
    lines += ["", f"Latency (`DepthCompleter`, torch, CPU, {lat['threads']} threads, a "
              f"1280x720 frame at {lat['size'][0]}x{lat['size'][1]}, {LATENCY_CALLS} warm "
              f"calls): min {1000 * lat['min_s']:.0f} ms, median {1000 * lat['median_s']:.0f} "
              f"ms, max {1000 * lat['max_s']:.0f} ms per frame."]
    return "\n".join(lines)


def write_targets(rows: list[Target], checkpoint: Path, data: Path, out: Path) -> None:
    """``--targets-only``: the table of ``rows`` into ``OUT/targets.json`` and
    ``OUT/targets.md`` (and on stdout), with the checkpoint and data it was measured on."""
    results = {"checkpoint": _shown(checkpoint), "weights_sha256": sha256(checkpoint),
               "data": str(data), "targets": [asdict(row) for row in rows]}
    (out / "targets.json").write_text(json.dumps(results, indent=1) + "\n")
    text = "\n".join(["## Targets of issue #31", "", f"`{command_line()}`", "",
                      f"Checkpoint: `{results['checkpoint']}` (SHA-256 "
                      f"`{results['weights_sha256'][:16]}...`); data `{data}`.", "",
                      *targets_markdown(rows)])
    (out / "targets.md").write_text(text)
    print(text)


def _labelled(item: str) -> tuple[str, Path]:
    """``LABEL=PATH`` of ``--also``, the file checked."""
    label, sep, path = item.partition("=")
    if not sep or not label or not Path(path).is_file():
        raise SystemExit(f"--also {item!r}: expected LABEL=PATH with an existing file")
    return label, Path(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True,
                        help="a `tode synth --sensor mix` set")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help=f"default: the bundled {DEFAULT_PRETRAINED}")
    parser.add_argument("--before", type=Path, default=BEFORE,
                        help="the previous bundled weights, scored beside it where the file "
                        "exists (default: stage 3's, see configs/pretrained-mix.yaml)")
    parser.add_argument("--also", action="append", default=[], metavar="LABEL=PATH",
                        help="another checkpoint scored beside them under LABEL (repeatable)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/pretrained")
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--write-fixture", action="store_true",
                        help=f"(re)write the committed fixture {FIXTURE.relative_to(ROOT)}")
    parser.add_argument("--no-write", action="store_true", help="leave BENCHMARKS.md alone")
    parser.add_argument("--no-full-splits", action="store_true",
                        help="skip the whole test_known / test_novel tables (network output, "
                        "floors); the per-profile splits are always scored")
    parser.add_argument("--targets-only", action="store_true",
                        help="only issue #31's target table for the checkpoint (no --before "
                        "or --also): OUT/targets.json, OUT/targets.md and the D415 overlay, "
                        "BENCHMARKS.md and OUT/results.json left alone")
    args = parser.parse_args()
    checkpoint = args.checkpoint or pretrained_path()
    args.out.mkdir(parents=True, exist_ok=True)
    if args.write_fixture:
        write_fixture(args.data)
    completers = {NEW: DepthCompleter.from_checkpoint(checkpoint, mode=EXACT_MODE.name)}
    if args.targets_only:
        write_targets(target_table(completers[NEW], args.data, args.out), checkpoint,
                      args.data, args.out)
        return
    before = args.before if args.before is not None and args.before.is_file() else None
    if before is not None:
        completers[OLD] = DepthCompleter.from_checkpoint(before, mode=EXACT_MODE.name)
    also = dict(_labelled(item) for item in args.also)
    completers.update({label: DepthCompleter.from_checkpoint(path, mode=EXACT_MODE.name)
                       for label, path in also.items()})
    results = {"checkpoint": _shown(checkpoint), "weights_sha256": sha256(checkpoint),
               "before": None if before is None else _shown(before),
               "also": {label: _shown(path) for label, path in also.items()},
               "data": str(args.data),
               "profiles": synthetic_profiles(completers, args.data),
               "targets": [asdict(row) for row in target_table(completers[NEW], args.data,
                                                                 args.out)],
               "synthetic": ({} if args.no_full_splits
                             else synthetic(checkpoint, args.data, args.batch_size)),
               "real": real(completers, args.out), "latency": latency(checkpoint),
               "fixture": {"dir": str(FIXTURE.relative_to(ROOT)), "split": FIXTURE_SPLIT,
                           **fixture_figures(checkpoint)}}
    (args.out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    print(markdown(results))
    if not args.no_write:
        update_section("pretrained", markdown(results))


if __name__ == "__main__":
    main()
