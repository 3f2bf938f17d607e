"""Accuracy benchmark: every model trained with the same budget on one seeded synthetic set.

Trains each model (TODE-Trans, DFNet, RGBD-FCN; optionally the TODE-Trans ablations) on
the training scenes of a fixed synthetic dataset (known shape families only), with the same
resolution, epochs, batch size, optimiser and seeds, then scores it on held-out scenes of
known and of novel shape families, beside the non-learned floors (raw depth, nearest fill,
inpainting). Masked metrics, ``transcg`` protocol; mean and spread over the seeds.

    python benchmarks/accuracy.py                 # the default: about 20 minutes on 2 CPU cores
    python benchmarks/accuracy.py --quick         # minutes: proves the pipeline only
    python benchmarks/accuracy.py --size 320x240 --frames 4000 --epochs 40 --device gpu

Writes ``OUT/results.json``, ``OUT/accuracy.png`` (bar chart), and its section of
BENCHMARKS.md (``--no-write`` to skip). The rendered set is cached under ``--cache``.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from bench_report import ROOT, command_line, machine_line, update_section

from tode.cli_args import parse_size
from tode.names import FILLS

PROTOCOL = "transcg"
DEPTH_RANGE = (0.3, 1.5)
#: the benchmark's own dataset seed: the same scenes for every model and every run
DATA_SEED = 2024
TEST_SPLITS = ("test_known", "test_novel")
MODELS = ("tode", "dfnet", "rgbd-fcn")
#: our faster-converging variant (raw depth added to the head's output), always run beside
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "tode residual": ("tode", {"residual": True}),
}
#: TODE-Trans ablations (the paper's "w/o FFM" and modality studies), with --ablations
ABLATIONS: dict[str, dict[str, Any]] = {
    "tode w/o FFM": {"fusion": False},
    "tode rgb only": {"inputs": "rgb"},
    "tode depth only": {"inputs": "depth"},
}
SHOWN_KEYS = ("rmse", "rel", "mae", "delta_105", "delta_110", "delta_125")
TITLES = ("RMSE", "REL", "MAE", "d1.05", "d1.10", "d1.25")


@dataclass(frozen=True)
class Budget:
    """Data and training budget shared by every model."""

    frames: int
    width: int
    height: int
    spp: int
    epochs: int
    batch_size: int
    lr: float
    seeds: tuple[int, ...]


#: the default fits in about 20 minutes on 2 CPU cores (four networks x three seeds); scale
#: it up with --size/--frames/--epochs (and --device gpu) for conclusions that hold
DEFAULT = Budget(frames=320, width=64, height=48, spp=8, epochs=6, batch_size=8, lr=1e-3,
                 seeds=(0, 1, 2))
QUICK = Budget(frames=24, width=64, height=48, spp=2, epochs=1, batch_size=4, lr=1e-3,
               seeds=(0,))


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a tiny run (minutes)")
    parser.add_argument("--frames", type=int)
    parser.add_argument("--size", help="WxH, e.g. 128x96")
    parser.add_argument("--spp", type=int)
    parser.add_argument("--epochs", type=int)
    parser.add_argument("--batch-size", type=int)
    parser.add_argument("--seeds", type=int, nargs="+")
    parser.add_argument("--models", nargs="+", default=list(MODELS))
    parser.add_argument("--ablations", action="store_true",
                        help="also train the TODE-Trans ablations (w/o FFM, RGB only, depth only)")
    parser.add_argument("--device", default="cpu", choices=("cpu", "gpu"),
                        help="Lightning accelerator for training")
    parser.add_argument("--precision", default="32")
    parser.add_argument("--workers", type=int, default=2, help="render and loader processes")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "accuracy")
    parser.add_argument("--cache", type=Path, default=ROOT / ".cache" / "bench")
    parser.add_argument("--no-write", action="store_true", help="leave BENCHMARKS.md alone")
    return parser.parse_args(argv)


def budget_from(args: argparse.Namespace) -> Budget:
    base = QUICK if args.quick else DEFAULT
    width, height = parse_size(args.size) if args.size else (base.width, base.height)
    return Budget(frames=args.frames or base.frames, width=width, height=height,
                  spp=args.spp or base.spp, epochs=args.epochs or base.epochs,
                  batch_size=args.batch_size or base.batch_size, lr=base.lr,
                  seeds=tuple(args.seeds) if args.seeds else base.seeds)


def render(budget: Budget, cache: Path, workers: int) -> Path:
    """The benchmark's dataset (rendered once, then reused)."""
    from tode.synth import render_dataset

    root = cache / (f"accuracy-{budget.frames}f-{budget.width}x{budget.height}-"
                    f"{budget.spp}spp-s{DATA_SEED}")
    summary = render_dataset(root, frames=budget.frames, width=budget.width,
                             height=budget.height, spp=budget.spp, seed=DATA_SEED,
                             workers=workers, progress=True)
    print(f"data: {root} ({summary['samples']})", flush=True)
    return root


def train_config(model: str, options: dict[str, Any], budget: Budget, seed: int, run_dir: Path,
                 args: argparse.Namespace) -> Any:
    from tode.engine.config import config_from_dict

    def source(split: str, max_frames: int | None = None) -> dict[str, Any]:
        return {"kind": "transcg", "root": "synthetic", "split": split,
                "options": {"camera": "d435"}, "max_frames": max_frames}

    milestones = [max(1, round(budget.epochs * 0.7)), max(1, round(budget.epochs * 0.9))]
    return config_from_dict({
        "run_dir": str(run_dir), "seed": seed,
        "model": {"name": model, "options": options},
        # validation only tracks progress: a few known-shape frames, never the novel split
        "data": {"train": [source("train")], "val": [source("test_known", 16)],
                 "size": [budget.width, budget.height], "depth_range": list(DEPTH_RANGE),
                 "augment": True, "batch_size": budget.batch_size, "workers": args.workers},
        "optim": {"lr": budget.lr, "weight_decay": 0.05},
        "schedule": {"milestones": sorted(set(milestones)), "gamma": 0.1},
        "trainer": {"epochs": budget.epochs, "accelerator": args.device, "devices": 1,
                    "precision": args.precision, "log_every_n_steps": 10},
        "eval": {"protocol": PROTOCOL},
    })


def test_sets(root: Path, budget: Budget) -> dict[str, Any]:
    from tode.data import open_dataset

    return {split: open_dataset("transcg", root, split, camera="d435",
                                size=(budget.width, budget.height), depth_range=DEPTH_RANGE)
            for split in TEST_SPLITS}


def run_model(label: str, model: str, options: dict[str, Any], budget: Budget, root: Path,
              sets: dict[str, Any], args: argparse.Namespace) -> list[dict[str, Any]]:
    """Train ``model`` once per seed and score the LAST checkpoint on every test split (the
    validation-best one would have been picked on test scenes)."""
    from tode.engine.evaluate import evaluate, model_method
    from tode.engine.train import train
    from tode.models import load_checkpoint

    runs = []
    for seed in budget.seeds:
        run_dir = args.out / "runs" / f"{label.replace(' ', '_').replace('/', '')}-seed{seed}"
        if run_dir.exists():
            shutil.rmtree(run_dir)
        start = time.perf_counter()
        result = train(train_config(model, options, budget, seed, run_dir, args),
                       {"synthetic": root}, progress=False)
        seconds = time.perf_counter() - start
        net = load_checkpoint(result.last_checkpoint)
        scores = {split: evaluate(model_method(net, label, depth_range=DEPTH_RANGE), ds,
                                  PROTOCOL, progress=False).summary
                  for split, ds in sets.items()}
        print(f"{label} seed {seed}: {seconds:.0f} s, novel RMSE "
              f"{scores['test_novel']['rmse']:.4f}", flush=True)
        runs.append({"seed": seed, "train_seconds": seconds, "steps": result.global_step,
                     "scores": scores})
    return runs


def run_floor(fill: str, sets: dict[str, Any]) -> list[dict[str, Any]]:
    from tode.engine.evaluate import evaluate, fill_method

    scores = {split: evaluate(fill_method(fill, depth_range=DEPTH_RANGE), ds, PROTOCOL,
                              progress=False).summary for split, ds in sets.items()}
    return [{"seed": None, "train_seconds": 0.0, "steps": 0, "scores": scores}]


def aggregate(runs: list[dict[str, Any]], split: str) -> dict[str, tuple[float, float]]:
    """Mean and standard deviation over seeds of each metric on ``split``."""
    out = {}
    for key in SHOWN_KEYS:
        values = np.array([r["scores"][split][key] for r in runs], dtype=np.float64)
        spread = float(values.std(ddof=1)) if len(values) > 1 else 0.0
        out[key] = (float(values.mean()), spread)
    return out


def fmt(mean: float, spread: float, key: str) -> str:
    if math.isnan(mean):
        return "n/a"
    digits = 2 if key.startswith("delta") else 4
    return f"{mean:.{digits}f} ± {spread:.{digits}f}" if spread else f"{mean:.{digits}f}"


def table(results: dict[str, list[dict[str, Any]]], split: str) -> str:
    lines = [f"| method | {' | '.join(TITLES)} |", "|---" * (len(TITLES) + 1) + "|"]
    for label, runs in results.items():
        agg = aggregate(runs, split)
        lines.append(f"| {label} | " + " | ".join(fmt(*agg[k], k) for k in SHOWN_KEYS) + " |")
    return "\n".join(lines)


def verdict(results: dict[str, list[dict[str, Any]]]) -> list[str]:
    """The issue's targets on the novel split, stated as measured."""
    def rmse(label: str) -> float:
        return aggregate(results[label], "test_novel")["rmse"][0]

    if "tode" not in results:
        return []
    lines = []
    ours = rmse("tode")
    for other, factor, target in (("dfnet", 0.9, "10% lower"), ("rgbd-fcn", 0.9, "10% lower"),
                                  ("inpaint", 0.5, "2x lower")):
        if other in results:
            ok = ours <= factor * rmse(other)
            lines.append(f"- TODE-Trans vs {other}: novel masked RMSE {ours:.4f} vs "
                         f"{rmse(other):.4f} m (target {target}): "
                         f"{'met' if ok else 'NOT met'}")
    return lines


def bar_chart(results: dict[str, list[dict[str, Any]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(results)
    x = np.arange(len(labels))
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(labels)), 3.6), dpi=120)
    for offset, split, color in ((-0.2, "test_known", "#4c78a8"),
                                 (0.2, "test_novel", "#f58518")):
        agg = [aggregate(results[label], split)["rmse"] for label in labels]
        ax.bar(x + offset, [m for m, _ in agg], 0.4, yerr=[s for _, s in agg], capsize=3,
               color=color, label=split.replace("test_", "") + " shapes")
    ax.set_xticks(x, labels, rotation=20, ha="right")
    ax.set_ylabel("masked RMSE (m), lower is better")
    ax.set_title(f"Synthetic benchmark, {PROTOCOL} protocol (mean ± sd over seeds)")
    ax.legend()
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def shown_path(path: Path) -> Path:
    """``path`` relative to the repository when it is inside it (for BENCHMARKS.md links)."""
    return path.relative_to(ROOT) if path.resolve().is_relative_to(ROOT) else path


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    budget = budget_from(args)
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    root = render(budget, args.cache, args.workers)
    sets = test_sets(root, budget)
    results: dict[str, list[dict[str, Any]]] = {}
    jobs = [(name, name, {}) for name in args.models]
    jobs += [(label, model, options) for label, (model, options) in VARIANTS.items()
             if model in args.models]
    if args.ablations:
        jobs += [(label, "tode", options) for label, options in ABLATIONS.items()]
    for label, model, options in jobs:
        results[label] = run_model(label, model, options, budget, root, sets, args)
    for fill in FILLS:
        results[fill] = run_floor(fill, sets)
    minutes = (time.perf_counter() - start) / 60
    (args.out / "results.json").write_text(json.dumps(
        {"budget": budget.__dict__, "protocol": PROTOCOL, "results": results}, indent=1))
    chart = args.out / "accuracy.png"
    bar_chart(results, chart)
    sample_counts = {split: len(ds) for split, ds in sets.items()}
    body = "\n".join([
        "## Accuracy on the synthetic benchmark (`benchmarks/accuracy.py`)", "",
        f"Dataset: `tode synth` seed {DATA_SEED}, {budget.frames} frames at "
        f"{budget.width}x{budget.height}, {budget.spp} spp; training on `train` (known shape "
        f"families), testing on {sample_counts['test_known']} `test_known` and "
        f"{sample_counts['test_novel']} `test_novel` frames. Every model: {budget.epochs} "
        f"epochs, batch {budget.batch_size}, AdamW lr {budget.lr}, weight decay 0.05, "
        f"MultiStepLR, the default augmentation, the same loss (L1 + 0.1 x normal), the last "
        f"checkpoint scored; seeds {', '.join(map(str, budget.seeds))} (mean ± sd). "
        f"Masked metrics, `{PROTOCOL}` protocol (320x240, GT in [0.3, 1.5] m). "
        f"The raw floor is scored on the mask pixels that have depth.", "",
        f"Machine: {machine_line('cuda' if args.device == 'gpu' else 'cpu')}. "
        f"Wall time {minutes:.0f} min.", "",
        f"Command: `{command_line()}`", "",
        "Novel shapes:", "", table(results, "test_novel"), "",
        "Known shapes:", "", table(results, "test_known"), "",
        *verdict(results), "",
        f"![masked RMSE per method]({shown_path(chart)})",
    ])
    print(body)
    if not args.no_write:
        update_section("accuracy", body)


if __name__ == "__main__":
    main()
