"""``tode demo``: render a small synthetic set (cached), train a small TODE-Trans on the
CPU, evaluate it on held-out frames of novel shapes against the raw depth and inpainting,
and write a report, a point cloud and the trained weights to ``demo-output/``."""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tode.cli_args import EXIT_OK

DEFAULT_OUT = "demo-output"
CACHE_ENV = "TODE_CACHE_DIR"
PROTOCOL = "transcg"
DEPTH_RANGE = (0.3, 1.5)
#: shown in the report (evenly spaced over the test frames)
REPORT_FRAMES = 6
RENDER_WORKERS = 2
TRAIN_SPLIT, VAL_SPLIT, TEST_SPLIT = "train", "test_known", "test_novel"
#: the synthetic renders hold one camera (TransCG's D435 slot)
CAMERA = "d435"
SYNTH_ROOT = "synthetic"
#: the model scored on the raw floor's pixels (where the sensor returned depth)
LIKE_RAW = "tode@raw-pixels"
#: scenes cycle train, test_known, train, test_novel, train: 5 scenes give every split one
MIN_SCENES = 5


@dataclass(frozen=True)
class Budget:
    """How much the demo renders and trains."""

    frames: int
    width: int
    height: int
    spp: int
    views_per_scene: int
    epochs: int
    milestones: tuple[int, ...]
    batch_size: int
    lr: float


#: the default: about 10 minutes on 2 CPU cores. Small frames buy many optimiser steps,
#: which matter more than pixels for a network trained from scratch in minutes.
FULL = Budget(frames=320, width=64, height=48, spp=8, views_per_scene=2, epochs=52,
              milestones=(42, 48), batch_size=8, lr=1e-3)
#: the demo's network: TODE-Trans predicting a correction to the hole-filled raw depth
#: (``residual="filled"``), which converges several times faster than the paper's head on
#: a CPU budget (docs/experiments.md)
DEMO_MODEL: dict[str, Any] = {"name": "tode", "options": {"residual": "filled"}}
#: the loss on each image's masked RMSE, the very figure the demo reports (it beat the
#: authors' pooled L1 and the paper's pooled L2 at the same budget, docs/experiments.md;
#: the normal term as the authors')
DEMO_LOSS: dict[str, Any] = {"depth_loss": "rmse", "beta": 0.1}
#: validation (on known shapes) every N epochs, to keep the budget for training
VAL_EVERY = 4
#: ``--quick`` (the tests): seconds, proves the pipeline, not the model
QUICK = Budget(frames=10, width=64, height=48, spp=1, views_per_scene=2, epochs=1, milestones=(1,),
               batch_size=4, lr=1e-3)


def cache_dir(budget: Budget, seed: int) -> Path:
    """Where the rendered set of ``budget`` is cached: ``$TODE_CACHE_DIR`` or
    ``~/.cache/tode``, then ``demo-<hash of the render settings>``."""
    from tode.synth.render import RENDERER_VERSION

    key = json.dumps({"frames": budget.frames, "w": budget.width, "h": budget.height,
                      "spp": budget.spp, "views": budget.views_per_scene, "seed": seed,
                      "renderer": RENDERER_VERSION}, sort_keys=True)
    digest = hashlib.sha256(key.encode()).hexdigest()[:12]
    base = Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "tode")
    return base / f"demo-{digest}"


def demo_config(budget: Budget, run_dir: Path, seed: int = 0) -> Any:
    """The training config of the demo (configs/cpu_small.yaml with the budget's sizes)."""
    from tode.engine.config import config_from_dict

    def source(split: str) -> dict[str, Any]:
        return {"kind": "transcg", "root": SYNTH_ROOT, "split": split,
                "options": {"camera": CAMERA}}

    return config_from_dict({
        "run_dir": str(run_dir), "seed": seed,
        "model": DEMO_MODEL, "loss": DEMO_LOSS,
        "data": {"train": [source(TRAIN_SPLIT)], "val": [source(VAL_SPLIT)],
                 "size": [budget.width, budget.height], "depth_range": list(DEPTH_RANGE),
                 "augment": True, "batch_size": budget.batch_size, "workers": 0},
        "optim": {"lr": budget.lr, "weight_decay": 0.05},
        "schedule": {"milestones": list(budget.milestones), "gamma": 0.1},
        "trainer": {"epochs": budget.epochs, "accelerator": "cpu", "devices": 1,
                    "log_every_n_steps": 5, "val_every_n_epochs": min(VAL_EVERY, budget.epochs)},
        "eval": {"protocol": PROTOCOL},
    })


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tode demo``."""
    parser = argparse.ArgumentParser(
        prog="tode demo", description="Render a small synthetic set, train TODE-Trans on "
        "the CPU, evaluate it against raw depth and inpainting, and write a report.")
    parser.add_argument("--out", default=DEFAULT_OUT, help=f"output folder ({DEFAULT_OUT})")
    parser.add_argument("--data-dir", help="rendered-set folder (default: a cache folder "
                        f"under ${CACHE_ENV} or ~/.cache/tode, reused by the next run)")
    parser.add_argument("--quick", action="store_true",
                        help="tiny run in seconds (checks the pipeline; the model is untrained)")
    parser.add_argument("--frames", type=int, help="frames to render")
    parser.add_argument("--epochs", type=int, help="training epochs")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-progress", action="store_true")
    return parser


def _render(data_dir: Path, budget: Budget, seed: int, progress: bool) -> dict[str, Any]:
    from tode.synth import render_dataset

    return render_dataset(data_dir, frames=budget.frames, width=budget.width,
                          height=budget.height, spp=budget.spp, seed=seed,
                          views_per_scene=budget.views_per_scene, workers=RENDER_WORKERS,
                          progress=progress)


def main(argv: list[str]) -> int:
    """Entry point of ``tode demo``; returns the exit code."""
    args = build_parser().parse_args(argv)
    from dataclasses import replace

    from tode.errors import InputError

    budget = QUICK if args.quick else FULL
    if args.frames is not None:
        if args.frames < MIN_SCENES * budget.views_per_scene:
            raise InputError(f"--frames must be at least {MIN_SCENES * budget.views_per_scene}"
                             f" ({MIN_SCENES} scenes, so every split has one), got "
                             f"{args.frames}")
        budget = replace(budget, frames=args.frames)
    if args.epochs is not None:
        if args.epochs < 1:
            raise InputError(f"--epochs must be >= 1, got {args.epochs}")
        budget = replace(budget, epochs=args.epochs,
                         milestones=tuple(m for m in budget.milestones if m < args.epochs)
                         or (args.epochs,))
    out = Path(args.out)
    data_dir = Path(args.data_dir) if args.data_dir else cache_dir(budget, args.seed)
    progress = not args.no_progress
    started = time.monotonic()
    timings: dict[str, float] = {}

    print(f"[1/4] rendering {budget.frames} synthetic frames at {budget.width}x{budget.height}"
          f", {budget.spp} spp into {data_dir} (cached: frames already there are reused)",
          flush=True)
    t0 = time.monotonic()
    rendered = _render(data_dir, budget, args.seed, progress)
    timings["render_s"] = time.monotonic() - t0
    print(f"      {rendered['frames_rendered']} rendered, {rendered['frames_skipped']} reused; "
          f"splits {rendered['samples']}", flush=True)
    if any(rendered["samples"].get(s, 0) == 0 for s in (TRAIN_SPLIT, VAL_SPLIT, TEST_SPLIT)):
        raise InputError(f"{data_dir}: the rendered set lacks a {TRAIN_SPLIT}, {VAL_SPLIT} or "
                         f"{TEST_SPLIT} frame ({rendered['samples']}); render more --frames")

    from tode.engine.train import train

    print(f"[2/4] training TODE-Trans for {budget.epochs} epochs on the CPU "
          f"(batch {budget.batch_size}, AdamW lr {budget.lr:g}); run folder {out / 'run'}",
          flush=True)
    t0 = time.monotonic()
    config = demo_config(budget, out / "run", args.seed)
    result = train(config, {SYNTH_ROOT: data_dir}, progress=progress)
    timings["train_s"] = time.monotonic() - t0
    checkpoint = result.best_checkpoint or result.last_checkpoint

    print(f"[3/4] evaluating {checkpoint.name} and the floors on the {TEST_SPLIT} split "
          "(shapes never seen in training)", flush=True)
    t0 = time.monotonic()
    summaries, samples, results = _evaluate(checkpoint, data_dir, budget, progress)
    timings["eval_s"] = time.monotonic() - t0

    print(f"[4/4] writing {out}", flush=True)
    timings["total_s"] = time.monotonic() - started
    written = _write_outputs(out, checkpoint, summaries, samples, results, budget, timings,
                             data_dir)
    from tode.engine.evaluate import format_table

    print(format_table(summaries, PROTOCOL))
    for line in verdict_lines(summaries):
        print(line)
    print(f"{timings['total_s']:.0f} s in all")
    for path in written:
        print(f"  {path}")
    return EXIT_OK


def verdict_lines(summaries: dict[str, Any]) -> list[str]:
    """TODE-Trans against each floor on the same pixels, as measured."""
    def verdict(ours: float, floor: float) -> str:
        return "beaten" if ours < floor else "NOT beaten"

    tode, like_raw = summaries["tode"]["rmse"], summaries[LIKE_RAW]["rmse"]
    raw, inpaint = summaries["raw"]["rmse"], summaries["inpaint"]["rmse"]
    return [f"All masked pixels: TODE-Trans RMSE {tode:.4f} m, inpainting {inpaint:.4f} m "
            f"({verdict(tode, inpaint)}).",
            f"Masked pixels where the sensor returned depth ({summaries['raw']['coverage']:.1f}%"
            f"): TODE-Trans {like_raw:.4f} m, raw depth {raw:.4f} m ({verdict(like_raw, raw)}).",
            f"All masked pixels against the raw depth on its own pixels: TODE-Trans {tode:.4f} m"
            f", raw depth {raw:.4f} m ({verdict(tode, raw)}; the raw depth has no value on the "
            f"other {100 - summaries['raw']['coverage']:.1f}%)."]


def _evaluate(checkpoint: Path, data_dir: Path, budget: Budget, progress: bool
              ) -> tuple[dict[str, Any], dict[str, Any], list[Any]]:
    from tode.data import open_dataset
    from tode.engine.evaluate import Method, evaluate, fill_method, model_method
    from tode.models import load_checkpoint

    dataset = open_dataset("transcg", data_dir, TEST_SPLIT, size=(budget.width, budget.height),
                           depth_range=None, camera=CAMERA)
    count = min(REPORT_FRAMES, len(dataset))
    keep = {round(i * (len(dataset) - 1) / max(count - 1, 1)) for i in range(count)}
    model = load_checkpoint(checkpoint)
    tode = model_method(model, "tode", depth_range=DEPTH_RANGE)
    raw = fill_method("raw", depth_range=DEPTH_RANGE)
    # the raw floor can only be scored where the sensor returned depth: score the model on
    # exactly those pixels too, for a like-for-like comparison
    like_raw = Method(LIKE_RAW, tode.predict, raw.scored, reports_coverage=True)
    methods = [tode, like_raw, raw, fill_method("inpaint", depth_range=DEPTH_RANGE)]
    results = [evaluate(m, dataset, PROTOCOL, keep=keep, progress=progress) for m in methods]
    summaries = {r.method: r.summary for r in results}
    samples = {r.method: r.samples for r in results}
    return summaries, samples, results


def _write_outputs(out: Path, checkpoint: Path, summaries: dict[str, Any],
                   samples: dict[str, Any], results: list[Any], budget: Budget,
                   timings: dict[str, float], data_dir: Path) -> list[Path]:
    from tode.engine.evaluate import format_table, write_frames_csv, write_metrics_json
    from tode.engine.report import write_report
    from tode.fileio import write_text_atomic
    from tode.geometry import pointcloud_from_depth, write_ply
    from tode.models import load_checkpoint, save_checkpoint

    write_metrics_json(out / "metrics.json", PROTOCOL, summaries, {
        "split": TEST_SPLIT, "data_dir": str(data_dir), "checkpoint": str(checkpoint),
        "budget": budget.__dict__, "timings_s": {k: round(v, 1) for k, v in timings.items()}})
    table = format_table(summaries, PROTOCOL)
    write_text_atomic(out / "metrics.txt", table + "\n")
    write_frames_csv(out / "frames.csv", results)
    notes = [f"TODE-Trans trained {budget.epochs} epochs on {budget.width}x{budget.height} "
             f"synthetic frames (CPU); tested on the {TEST_SPLIT} split (novel shapes). "
             f"Wall time {timings['total_s']:.0f} s (render {timings['render_s']:.0f} s, "
             f"train {timings['train_s']:.0f} s, eval {timings['eval_s']:.0f} s).",
             *verdict_lines(summaries)]
    report = write_report(out, {k: summaries[k] for k in ("tode", LIKE_RAW, "inpaint", "raw")},
                          {k: samples[k] for k in ("tode", "inpaint")}, PROTOCOL,
                          title="tode demo: TODE-Trans vs raw depth and inpainting",
                          notes=notes)
    frame = samples["tode"][min(samples["tode"])]
    points, colors = pointcloud_from_depth(frame.pred, frame.K, frame.rgb)
    ply = out / "completed_frame.ply"
    write_ply(ply, points, colors)
    weights = out / "tode-demo.safetensors"
    model = load_checkpoint(checkpoint)
    save_checkpoint(model, weights, data=model.checkpoint_info["data"])
    return [out / "metrics.txt", out / "metrics.json", out / "frames.csv", report, ply, weights]
