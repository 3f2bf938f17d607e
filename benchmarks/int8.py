"""INT8 against float32 for the bundled model, judged on a validation set, and timed.

    python benchmarks/int8.py --data data/mix160 --nncf-calibration runs/int8/nncf.json \\
        [--nncf-calibration-320 runs/int8/nncf-320.json] [--rounds 30]

Modes (each a QDQ ONNX file of the export at the model's size, run in OpenVINO like
``tode complete --engine openvino``), against torch f32 (the exact mode):

- ``openvino-f32``: the float export;
- ``openvino-int8 (onnxruntime)``: the int8 mode so far, ONNX Runtime's quantizer on the
  decoder's first three stages with the checkpoint's shipped calibration;
- ``openvino-int8 (nncf)``: NNCF's int8 of the whole network from the QDQ record
  ``--nncf-calibration`` (``python -m tode.deploy.quantize CHECKPOINT DATA --method nncf``).

Accuracy: every frame of each simulated camera's ``val_<camera>`` split of ``--data`` at
the model's size and preprocessing, and the real D435 frame of ``../shared/real``
(1280x720 in, completed as ``DepthCompleter`` completes it, policy ``replace`` so that
the depth is the network's everywhere; its transparent mask as benchmarks/pretrained.py
makes it): masked RMSE, delta 1.05 and mask IoU per camera, real and pooled, and the
verdict of :func:`tode.deploy.validation.judge` on the pooled scores.

Speed: the OpenVINO modes at 160x120 and 320x240 (the 320x240 NNCF file from
``--nncf-calibration-320``, a record made with ``--size 320x240``; skipped without),
batch 1, 2 threads, interleaved rounds (one untimed call before each timed one), median,
quartiles, min and max. Writes ``--out`` (JSON) and prints Markdown tables.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from bench_report import ROOT, command_line, cpu_name

from tode.data import open_dataset
from tode.deploy.completer import DepthCompleter
from tode.deploy.export import export_onnx
from tode.deploy.quantize import calibration_path, quantize_onnx
from tode.deploy.runners import OpenVinoRunner, TorchRunner
from tode.deploy.validation import Scores, judge, pooled
from tode.metrics import frame_metrics, mask_counts
from tode.models import load_checkpoint
from tode.pretrained import pretrained_path

CAMERAS = ("d435", "d415", "l515", "heuristic")
REAL = "real D435"
REFERENCE = "torch-f32"
THREADS = 2
OUT = ROOT / "benchmarks" / "results" / "int8" / "results.json"
Runner = Callable[[np.ndarray, np.ndarray], np.ndarray]


def val_frames(model: Any, data: Path) -> dict[str, dict[str, torch.Tensor]]:
    """Every frame of each camera's ``val_<camera>`` split, at the model's preprocessing:
    inputs, GT depth and transparent mask, stacked (N,C,h,w)."""
    sets = {}
    for camera in CAMERAS:
        dataset = open_dataset("transcg", data, f"val_{camera}",
                               preprocessing=model.preprocessing, limit_gt=False, camera="d435")
        items = [dataset[i] for i in range(len(dataset))]
        sets[camera] = {key: torch.stack([item[key] for item in items])
                        for key in ("rgb", "depth", "depth_gt", "mask")}
    return sets


def score_synthetic(runner: Runner, frames: dict[str, torch.Tensor]
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-frame metrics (N,6), non-empty flags (N,) and mask counts (N,3) of ``runner``."""
    out = torch.from_numpy(np.concatenate([
        runner(frames["rgb"][i:i + 1].numpy(), frames["depth"][i:i + 1].numpy())
        for i in range(len(frames["rgb"]))]))
    values, nonempty = frame_metrics(out[:, :1], frames["depth_gt"], frames["mask"])
    counts = mask_counts(out[:, 1:], frames["mask"], frames["depth_gt"])
    return values.numpy(), nonempty.numpy(), counts.numpy()


def score_real(runner: Runner, preprocessing: Any) -> tuple[np.ndarray, np.ndarray,
                                                            np.ndarray] | None:
    """The real D435 frame's metrics (1,6), flag (1,) and mask counts (1,3) under
    ``runner`` (None when the frame is missing)."""
    from pretrained import D435, MM_PER_M, d435_mask
    from pretrained import REAL as REAL_DIR

    from tode.data.io import read_depth_png_units, read_rgb

    folder = REAL_DIR / D435
    if not (folder / "depth-gt.png").is_file():
        return None
    rgb = read_rgb(folder / "rgb.png")
    raw_mm = read_depth_png_units(folder / "depth.png")
    gt_mm = read_depth_png_units(folder / "depth-gt.png")
    mask = d435_mask(raw_mm, gt_mm)
    gt = torch.from_numpy(gt_mm.astype(np.float32) / MM_PER_M)[None, None]
    runner.mask_head = True  # type: ignore[attr-defined]
    completer = DepthCompleter(runner, preprocessing.size, preprocessing.depth_range,  # type: ignore[arg-type]
                               policy="replace", rgb_resize=preprocessing.rgb_resize)
    done = completer.complete(rgb, raw_mm, depth_scale=MM_PER_M)
    mask_t = torch.from_numpy(mask)[None, None]
    values, nonempty = frame_metrics(torch.from_numpy(done.depth)[None, None], gt, mask_t)
    logit = torch.logit(torch.from_numpy(done.mask.astype(np.float32)), eps=1e-6)[None, None]
    counts = mask_counts(logit, mask_t, gt)
    return values.numpy(), nonempty.numpy(), counts.numpy()


def _row(scores: Scores) -> dict[str, Any]:
    return {"rmse": scores.rmse, "delta_105": scores.delta_105, "mask_iou": scores.mask_iou,
            "frames": scores.frames}


def accuracy(runners: dict[str, Runner], model: Any, data: Path) -> dict[str, Any]:
    """Per mode: scores per camera, on the real frame and pooled, and the pooled verdict
    against :data:`REFERENCE`."""
    sets = val_frames(model, data)
    results: dict[str, Any] = {}
    pooled_scores: dict[str, Scores] = {}
    for name, runner in runners.items():
        parts = {camera: score_synthetic(runner, frames) for camera, frames in sets.items()}
        real = score_real(runner, model.preprocessing)
        if real is not None:
            parts[REAL] = real
        rows = {part: _row(pooled(*values)) for part, values in parts.items()}
        everything = [np.concatenate([p[k] for p in parts.values()]) for k in range(3)]
        pooled_scores[name] = pooled(*everything)
        rows["pooled"] = _row(pooled_scores[name])
        results[name] = {"scores": rows}
        print(f"{name}: pooled {rows['pooled']}", file=sys.stderr, flush=True)
    for name in runners:
        verdict = judge(pooled_scores[name], pooled_scores[REFERENCE])
        results[name]["verdict"] = verdict.__dict__
    return results


def time_rounds(runners: dict[str, Runner], size: tuple[int, int], rounds: int
                ) -> dict[str, dict[str, float]]:
    """ms per batch-1 call of each runner at ``size`` (width, height) over interleaved
    rounds (one untimed call right before each timed one): median, quartiles, min, max."""
    rng = np.random.default_rng(0)
    rgb = rng.random((1, 3, size[1], size[0]), dtype=np.float32)
    depth = (0.3 + 1.2 * rng.random((1, 1, size[1], size[0]), dtype=np.float32))
    times: dict[str, list[float]] = {name: [] for name in runners}
    for _ in range(rounds):
        for name, runner in runners.items():
            runner(rgb, depth)
            start = time.perf_counter()
            runner(rgb, depth)
            times[name].append(1000 * (time.perf_counter() - start))
    out = {}
    for name, values in times.items():
        q1, median, q3 = statistics.quantiles(values, n=4)
        out[name] = {"median_ms": statistics.median(values), "q1_ms": q1, "q3_ms": q3,
                     "min_ms": min(values), "max_ms": max(values), "rounds": len(values)}
        del median
    return out


def quantized_files(checkpoint: Path, model: Any, size: tuple[int, int], folder: Path,
                    nncf_record: Path | None) -> dict[str, Path]:
    """The float export at ``size`` and its int8 files: ONNX Runtime's method from the
    checkpoint's calibration, NNCF's from ``nncf_record`` (left out when None)."""
    f32 = folder / f"f32-{size[0]}x{size[1]}.onnx"
    export_onnx(model, f32, size)
    files = {"openvino-f32": f32}
    ort = folder / f"int8-ort-{size[0]}x{size[1]}.onnx"
    quantize_onnx(f32, ort, calibration_path(checkpoint))
    files["openvino-int8 (onnxruntime)"] = ort
    if nncf_record is not None:
        nncf = folder / f"int8-nncf-{size[0]}x{size[1]}.onnx"
        quantize_onnx(f32, nncf, nncf_record)
        files["openvino-int8 (nncf)"] = nncf
    return files


def _openvino(path: Path, name: str) -> Runner:
    return OpenVinoRunner(path, THREADS, "int8" if "int8" in name else "f32")


def markdown(results: dict[str, Any], speed: dict[str, Any]) -> str:
    """The accuracy table (per camera, real, pooled; verdict) and the speed table."""
    parts = [*CAMERAS, REAL, "pooled"]
    lines = ["| mode | " + " | ".join(f"{p} RMSE (m) / IoU" for p in parts)
             + " | RMSE change | delta 1.05 change | IoU change | verdict |",
             "|---|" + "---:|" * len(parts) + "---:|---:|---:|---|"]
    for name, result in results.items():
        cells = []
        for part in parts:
            row = result["scores"].get(part)
            cells.append("-" if row is None else
                         f"{row['rmse']:.4f} / {row['mask_iou']:.3f} ({row['frames']})")
        v = result["verdict"]
        verdict = ("reference" if name == REFERENCE else
                   "keeps the accuracy" if v["passes"] else "**loses accuracy**")
        lines.append(f"| {name} | " + " | ".join(cells)
                     + f" | {v['rmse_change_pct']:+.2f}% | {v['delta_105_change_pt']:+.2f} pt | "
                     f"{v['mask_iou_change']:+.3f} | {verdict} |")
    lines += ["", "| mode | size | median (ms) | quartiles (ms) | min-max (ms) | rounds |",
              "|---|---|---:|---:|---:|---:|"]
    for size, rows in speed.items():
        for name, t in rows.items():
            lines.append(f"| {name} | {size} | {t['median_ms']:.1f} | {t['q1_ms']:.1f}-"
                         f"{t['q3_ms']:.1f} | {t['min_ms']:.1f}-{t['max_ms']:.1f} | "
                         f"{t['rounds']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True,
                        help="a `tode synth --sensor mix` set with val_<camera> splits")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="default: the bundled model (its shipped onnxruntime calibration)")
    parser.add_argument("--nncf-calibration", type=Path, default=None,
                        help="NNCF QDQ record at the model's size")
    parser.add_argument("--nncf-calibration-320", type=Path, default=None,
                        help="NNCF QDQ record at 320x240 (speed only)")
    parser.add_argument("--rounds", type=int, default=30)
    parser.add_argument("--no-accuracy", action="store_true")
    parser.add_argument("--no-speed", action="store_true")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    torch.set_num_threads(THREADS)
    checkpoint = args.checkpoint or pretrained_path()
    model = load_checkpoint(checkpoint, "cpu").eval()
    size = tuple(model.preprocessing.size)
    started = time.perf_counter()
    record: dict[str, Any] = {"command": command_line(), "cpu": cpu_name(),
                              "load_average_start": os.getloadavg()[0],
                              "checkpoint": checkpoint.name}
    with tempfile.TemporaryDirectory(prefix="tode-int8-") as folder:
        files = quantized_files(checkpoint, model, size, Path(folder), args.nncf_calibration)
        runners: dict[str, Runner] = {REFERENCE: TorchRunner(model)}
        runners.update({name: _openvino(path, name) for name, path in files.items()})
        results = {} if args.no_accuracy else accuracy(runners, model, args.data)
        speed: dict[str, Any] = {}
        if not args.no_speed:
            own = {name: r for name, r in runners.items() if name != REFERENCE}
            speed[f"{size[0]}x{size[1]}"] = time_rounds(own, size, args.rounds)
            big = (320, 240)
            big_files = quantized_files(checkpoint, model, big, Path(folder),
                                        args.nncf_calibration_320)
            speed["320x240"] = time_rounds({n: _openvino(p, n) for n, p in big_files.items()},
                                           big, args.rounds)
    record.update({"accuracy": results, "speed": speed,
                   "load_average_end": os.getloadavg()[0],
                   "minutes": (time.perf_counter() - started) / 60})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2) + "\n")
    print(f"CPU: {record['cpu']}; load average {record['load_average_start']:.1f} at start, "
          f"{record['load_average_end']:.1f} at end; {record['minutes']:.1f} min")
    if results or speed:
        print(markdown(results, speed) if results else json.dumps(speed, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
