"""What ``tode demo`` (:mod:`tode.engine.cli_demo`) runs: render a small synthetic set
(cached), train a small TODE-Trans on the CPU, evaluate it on held-out frames of novel
shapes against the raw depth and inpainting, and write a report, a point cloud and the
trained weights to ``demo-output/``."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tode.deploy.cache import cache_dir as tode_cache_dir

DEFAULT_OUT = "demo-output"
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
    """Where the rendered set of ``budget`` is cached: ``demo-<hash of the render
    settings>`` in tode's cache folder (:func:`tode.deploy.cache.cache_dir`:
    ``$TODE_CACHE_DIR``, else ``$XDG_CACHE_HOME/tode``, else ``~/.cache/tode``)."""
    from tode.synth.render import RENDERER_VERSION

    key = json.dumps({"frames": budget.frames, "w": budget.width, "h": budget.height,
                      "spp": budget.spp, "views": budget.views_per_scene, "seed": seed,
                      "renderer": RENDERER_VERSION}, sort_keys=True)
    digest = hashlib.sha256(key.encode()).hexdigest()[:12]
    return tode_cache_dir() / f"demo-{digest}"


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


def render_set(data_dir: Path, budget: Budget, seed: int, progress: bool) -> dict[str, Any]:
    """Render ``budget``'s frames into ``data_dir`` (frames already there are reused);
    :func:`tode.synth.render_dataset`'s summary."""
    from tode.synth import render_dataset

    return render_dataset(data_dir, frames=budget.frames, width=budget.width,
                          height=budget.height, spp=budget.spp, seed=seed,
                          views_per_scene=budget.views_per_scene, workers=RENDER_WORKERS,
                          progress=progress)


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


def evaluate_demo(checkpoint: Path, data_dir: Path, budget: Budget, progress: bool
                  ) -> tuple[dict[str, Any], dict[str, Any], list[Any]]:
    """Score ``checkpoint``, the model on the raw depth's pixels and the floors on the
    test split of ``data_dir``: (summaries, kept samples, results), each by method."""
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


def write_outputs(out: Path, checkpoint: Path, summaries: dict[str, Any],
                  samples: dict[str, Any], results: list[Any], budget: Budget,
                  timings: dict[str, float], data_dir: Path) -> list[Path]:
    """Write the metrics, the report, a point cloud of one frame and the weights (as
    safetensors) into ``out``; the paths written."""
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
    save_checkpoint(model, weights)
    return [out / "metrics.txt", out / "metrics.json", out / "frames.csv", report, ply, weights]
