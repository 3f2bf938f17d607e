"""The bundled pretrained model, measured: synthetic test splits, real captures, latency.

    python benchmarks/pretrained.py --data data/pre160            # the model card's figures
    python benchmarks/pretrained.py --data data/pre160 --checkpoint runs/pretrained/last.ckpt

1. Masked metrics (``transcg`` protocol) on the ``test_known`` and ``test_novel`` splits of a
   ``tode synth`` set, at the model's size, beside the raw depth (on its own pixels), the
   nearest fill and inpainting.
2. The real captures of ``../shared/real`` (its README): the D435 frame, which has ground
   truth, is scored on the mask where GT differs from the raw depth (closed 5x5), against
   the same floors and beside the model under ``--policy fill-missing`` (the raw depth
   kept wherever it is valid). One frame is an anecdote, not a benchmark. Both frames get a picture:
   RGB | raw | completed (| GT | completed - GT).
3. Latency per frame of ``DepthCompleter`` on the CPU (a 1280x720 frame in, resized to the
   model's size and back), median of warm calls.

Writes ``OUT/results.json`` and the pictures under ``OUT``, and its section of BENCHMARKS.md
(``--no-write`` to skip).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from bench_report import ROOT, command_line, machine_line, update_section

from tode.data import open_dataset
from tode.data.io import read_depth_png_units, read_intrinsics, read_rgb
from tode.deploy import DepthCompleter
from tode.engine.evaluate import Method, evaluate, fill_method, format_table, model_method
from tode.engine.fills import fill_batch
from tode.engine.names import FILLS
from tode.metrics import compute_metrics
from tode.models import load_checkpoint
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


def synthetic(checkpoint: Path, data: Path, batch_size: int) -> dict[str, Any]:
    """Masked metrics of the model and the floors on each test split of ``data``."""
    model = load_checkpoint(checkpoint)
    info = model.checkpoint_info["data"]
    size, depth_range = tuple(info["size"]), tuple(info["depth_range"])
    out: dict[str, Any] = {}
    for split in SPLITS:
        dataset = open_dataset("transcg", data, split, size=size, depth_range=None,
                               rgb_resize=info.get("rgb_resize", "area"), camera="d435")
        methods = {"tode": model_method(model, "tode", depth_range=depth_range)}
        methods.update({f: fill_method(f, depth_range=depth_range) for f in FLOORS})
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


def _d435_mask(raw_mm: np.ndarray, gt_mm: np.ndarray) -> np.ndarray:
    kernel = np.ones((MASK_CLOSE_PX, MASK_CLOSE_PX), np.uint8)
    differs = ((gt_mm > 0) & (gt_mm != raw_mm)).astype(np.uint8)
    return (cv2.morphologyEx(differs, cv2.MORPH_CLOSE, kernel) > 0) & (gt_mm > 0)


def real(checkpoint: Path, out: Path) -> dict[str, Any]:
    """Complete both real captures, score the D435 frame, draw the pictures."""
    completer = DepthCompleter.from_checkpoint(checkpoint)
    results: dict[str, Any] = {}
    for name in (D435, D415):
        folder = REAL / name
        rgb = read_rgb(folder / "rgb.png")
        raw_mm = read_depth_png_units(folder / "depth.png")
        K, _ = read_intrinsics(folder / "intrinsics.json")
        completion = completer.complete(rgb, raw_mm, K=K, depth_scale=MM_PER_M)
        raw = raw_mm.astype(np.float32) / MM_PER_M
        vmin, vmax = depth_range([raw, completion.depth])
        tiles = [rgb, colorize(raw, vmin, vmax), colorize(completion.depth, vmin, vmax)]
        titles = ["RGB", "raw depth (black: missing)", "completed (bundled model)"]
        entry: dict[str, Any] = {"size": list(rgb.shape[1::-1])}
        if (folder / "depth-gt.png").is_file():
            gt_mm = read_depth_png_units(folder / "depth-gt.png")
            gt = gt_mm.astype(np.float32) / MM_PER_M
            mask = _d435_mask(raw_mm, gt_mm)
            kept = completer.complete(rgb, raw_mm, K=K, depth_scale=MM_PER_M,
                                      policy=FILL_MISSING).depth
            scored = {"tode": compute_metrics(completion.depth, gt, mask, PROTOCOL),
                      f"tode, --policy {FILL_MISSING}": compute_metrics(kept, gt, mask,
                                                                         PROTOCOL)}
            raw_t = torch.from_numpy(raw)[None, None]
            mask_t = torch.from_numpy(mask)[None, None]
            scored["raw"] = compute_metrics(raw, gt, mask & (raw > 0), PROTOCOL)
            # percent of the mask, as tode.engine.evaluate reports it
            scored["raw"]["coverage"] = float(100 * (mask & (raw > 0)).sum() / mask.sum())
            for fill in ("nearest", "inpaint"):
                filled = fill_batch(fill, raw_t, mask_t)[0, 0].numpy()
                scored[fill] = compute_metrics(filled, gt, mask, PROTOCOL)
            scored["tode@raw-pixels"] = compute_metrics(completion.depth, gt, mask & (raw > 0),
                                                        PROTOCOL)
            entry.update({"mask_pixels": int(mask.sum()), "methods": scored})
            err = np.where(mask, completion.depth - gt, np.nan)
            tiles += [colorize(gt, vmin, vmax), error_colorize(err, ERROR_SCALE_M)]
            titles += ["ground truth", f"completed - GT on the mask (+-{ERROR_SCALE_M:g} m)"]
            print(f"{name}: {int(mask.sum())} mask pixels")
            print(format_table(scored, PROTOCOL))
        image = panel(tiles, titles, colorbar=(vmin, vmax, "depth (m)"))
        path = out / f"real_{name}.png"
        save_png(path, image)
        entry["picture"] = str(path.relative_to(ROOT))
        results[name] = entry
    return results


def latency(checkpoint: Path) -> dict[str, float]:
    """Median seconds per 1280x720 frame through DepthCompleter (torch, CPU)."""
    completer = DepthCompleter.from_checkpoint(checkpoint)
    rgb = read_rgb(REAL / D435 / "rgb.png")
    raw_mm = read_depth_png_units(REAL / D435 / "depth.png")
    times = []
    for i in range(LATENCY_WARMUP + LATENCY_CALLS):
        start = time.perf_counter()
        completer(rgb, raw_mm, depth_scale=MM_PER_M)
        if i >= LATENCY_WARMUP:
            times.append(time.perf_counter() - start)
    return {"median_s": float(np.median(times)), "p90_s": float(np.percentile(times, 90)),
            "threads": torch.get_num_threads(), "size": list(completer.size)}


def _row(name: str, m: dict[str, Any]) -> str:
    values = " | ".join(f"{m[k]:.4f}" if k in ("rmse", "rel", "mae") else f"{m[k]:.1f}"
                        for k in SHOWN)
    note = f" ({m['coverage']:.0f}% of the mask)" if "coverage" in m else ""
    return f"| {name}{note} | {values} |"


def markdown(results: dict[str, Any]) -> str:
    """The BENCHMARKS.md section."""
    lines = ["## Bundled pretrained model", "", f"`{command_line()}`", "",
             f"{machine_line()}.", "", f"Checkpoint: `{results['checkpoint']}`.", ""]
    header = "| method | RMSE | REL | MAE | d1.05 | d1.10 | d1.25 |\n|---|---|---|---|---|---|---|"
    for split, entry in results["synthetic"].items():
        lines += [f"`tode synth` {split} ({entry['frames']} frames), masked, protocol "
                  f"`{PROTOCOL}`:", "", header]
        lines += [_row(name, m) for name, m in entry["methods"].items()]
        lines.append("")
    d435 = results["real"][D435]
    lines += [f"Real D435 frame ({d435['mask_pixels']} mask pixels; one frame, an anecdote, "
              "not a benchmark):", "", header]
    lines += [_row(name, m) for name, m in d435["methods"].items()]
    lat = results["latency"]
    lines += ["", f"Latency (`DepthCompleter`, torch, CPU, {lat['threads']} threads, a "
              f"1280x720 frame at {lat['size'][0]}x{lat['size'][1]}): median "
              f"{1000 * lat['median_s']:.0f} ms, p90 {1000 * lat['p90_s']:.0f} ms per frame."]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="a `tode synth` set")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help=f"default: the bundled {DEFAULT_PRETRAINED}")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/pretrained")
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--no-write", action="store_true", help="leave BENCHMARKS.md alone")
    args = parser.parse_args()
    checkpoint = args.checkpoint or pretrained_path()
    args.out.mkdir(parents=True, exist_ok=True)
    results = {"checkpoint": str(checkpoint.relative_to(ROOT) if checkpoint.is_relative_to(ROOT)
                                 else checkpoint),
               "data": str(args.data), "synthetic": synthetic(checkpoint, args.data,
                                                              args.batch_size),
               "real": real(checkpoint, args.out), "latency": latency(checkpoint)}
    (args.out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    print(markdown(results))
    if not args.no_write:
        update_section("pretrained", markdown(results))


if __name__ == "__main__":
    main()
