"""Speed of every registered network, and speed against accuracy of the engines for TODE-Trans.

For each model (``tode.models.list_models()``) and size: parameters, FLOPs
(``torch.utils.flop_counter.FlopCounterMode``, a multiply-add = 2), latency at batch 1,
throughput at batch 8 and peak memory (random weights: speed does not depend on them).

Then the engines for TODE-Trans with trained weights (the bundled model unless
``--checkpoint``): eager fp32, BatchNorm folded into the convolutions, channels-last,
``torch.compile``, bf16 autocast, ONNX Runtime (2 threads and 1 thread), OpenVINO (f32, bf16,
f16). Each is timed at batch 1 at the first size, next to the authors' network (the plain
re-statement in ``tests/official_reference.py``, measured in the same run), and at the
model's own size; and each is scored on the novel-shape test split of a ``tode synth`` set
(``--data``, else frames rendered here) at the model's size and preprocessing. An engine
whose masked RMSE moves by at most 1% of eager fp32's and whose delta 1.05 moves by at most
0.5 points is *accuracy-preserving*; the largest pixel difference is reported beside.

Timing: engines are timed in interleaved rounds (per round and engine, one untimed call then
one timed call, so each is timed warm, whatever ran before it) and the median is reported,
so that load from other processes hits all of them alike. Peak memory is measured in a
separate process whose allocator returns every large block to the OS (exact peaks); the
timing process keeps glibc's default allocator, as users have it (the exact-peak mode
makes eager PyTorch fault in fresh pages for every tensor and slows it by up to 1.7x). The
tables go into BENCHMARKS.md between ``<!-- speed:start -->`` and ``<!-- speed:end -->``,
the engine records into benchmarks/results/speed/engines.json, the plot into
docs/images/latency_vs_pixels.png.

    python benchmarks/speed.py --data data/pre160    # CPU, 2 threads, 320x240 and 640x480
    python benchmarks/speed.py --quick               # a smoke run (fewer repeats, no compile)
    python benchmarks/speed.py --device cuda         # eager, bf16 autocast, torch.compile
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import functools
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the authors' network, re-stated for the tests

from bench_report import cpu_name, update_section  # noqa: E402
from official_reference import OfficialTode  # noqa: E402

from tode.cli_args import parse_size  # noqa: E402
from tode.deploy.export import example_inputs, export_onnx, fold_batchnorm  # noqa: E402
from tode.deploy.modes import (  # noqa: E402
    DELTA_105_CHANGE_PT,
    MODES_FILE,
    RMSE_CHANGE_PCT,
    Mode,
    is_accuracy_preserving,
)
from tode.deploy.runners import (  # noqa: E402
    ENGINE_REGISTRY,
    OPENVINO_PRECISIONS,
    OpenVinoRunner,
)
from tode.fileio import write_text_atomic  # noqa: E402
from tode.metrics import compute_metrics  # noqa: E402
from tode.models import build_model, list_models, load_checkpoint, split_output  # noqa: E402
from tode.pretrained import DEFAULT_PRETRAINED, pretrained_path  # noqa: E402

THROUGHPUT_BATCH = 8
#: timed batch-8 calls (no warm-up: the batch-1 runs warmed the model)
THROUGHPUT_ROUNDS = 2
GIGA = 1e9
MIB = 2**20
KIB = 1024
DEFAULT_SIZES = "320x240,640x480"
#: glibc's mallopt parameter number and the threshold (its default start value, 128 KiB)
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_BYTES = 128 * KIB
AUTHORS = "authors' TODE-Trans"
REFERENCE = "eager fp32"
TORCH_BF16 = "bf16 autocast"
AUTHORS_ENGINE = "authors' network (eager)"
#: the target: an accuracy-preserving engine at or below this fraction of the authors' latency
TARGET_X_AUTHORS = 0.5
ACCURACY_PROTOCOL = "transcg"
ACCURACY_SPLIT = "test_novel"
#: frames of the accuracy split used (evenly spaced), and the set rendered without --data
DEFAULT_ACCURACY_FRAMES = 200
ACCURACY_RENDER_FRAMES = 100
ACCURACY_SPP = 8
ACCURACY_SEED = 1
ACCURACY_RENDER_WORKERS = 2
RESULTS = ROOT / "benchmarks" / "results" / "speed" / "engines.json"
Engine = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def machine(device: str, threads: int) -> str:
    """One line naming the CPU (and GPU), threads, library versions and the load."""
    import onnxruntime
    import openvino

    parts = [cpu_name(), f"{threads} torch threads ({os.cpu_count()} CPUs visible)",
             f"torch {torch.__version__}", f"onnxruntime {onnxruntime.__version__}",
             f"openvino {openvino.__version__.split('-')[0]}",
             f"load average {os.getloadavg()[0]:.1f} at start"]
    if device == "cuda":
        parts.insert(1, f"GPU {torch.cuda.get_device_name()}")
    return ", ".join(parts)


def exact_cpu_peaks() -> None:
    """Make glibc return every large block to the OS when freed (fixed mmap threshold), so
    the peak resident set measures each run's own tensors, not reused heap pages."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    if name and platform.system() == "Linux":
        ctypes.CDLL(name).mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)


def sync(device: str) -> None:
    if device == "cuda":
        torch.cuda.synchronize()


@contextlib.contextmanager
def peak_memory(device: str) -> Iterator[dict[str, float]]:
    """Peak memory of the block in MiB: CUDA allocated bytes, or on the CPU the growth of
    the process's peak resident set (Linux VmHWM, reset through /proc/self/clear_refs)."""
    result: dict[str, float] = {}
    if device == "cuda":
        torch.cuda.reset_peak_memory_stats()
        base = torch.cuda.memory_allocated()
        yield result
        result["mib"] = (torch.cuda.max_memory_allocated() - base) / MIB
        return
    status = Path("/proc/self/status")
    try:
        Path("/proc/self/clear_refs").write_text("5")
        base = _status_kib(status, "VmRSS")
    except OSError:
        base = None
    yield result
    result["mib"] = float("nan") if base is None else (_status_kib(status, "VmHWM") - base) / KIB


def _status_kib(status: Path, key: str) -> int:
    for line in status.read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    raise OSError(f"{key} not in {status}")


def inputs(size: tuple[int, int], batch: int, device: str) -> tuple[torch.Tensor, torch.Tensor]:
    rgb, depth = example_inputs(size, batch=batch)
    return rgb.to(device), depth.to(device)


def flops(model: torch.nn.Module, size: tuple[int, int], device: str) -> float:
    counter = FlopCounterMode(display=False)
    with torch.inference_mode(), counter:
        model(*inputs(size, 1, device))
    return counter.get_total_flops()


def time_rounds(engines: dict[str, Engine], args: tuple[torch.Tensor, torch.Tensor],
                rounds: int, device: str, warmup: int = 1) -> dict[str, float]:
    """Median seconds per call of each engine over interleaved rounds; in each round every
    engine gets one untimed call right before its timed one (skipped with ``warmup=0``)."""
    times: dict[str, list[float]] = {name: [] for name in engines}
    with torch.inference_mode():
        for _ in range(rounds):
            for name, engine in engines.items():
                for _ in range(warmup):
                    engine(*args)
                sync(device)
                start = time.perf_counter()
                engine(*args)
                sync(device)
                times[name].append(time.perf_counter() - start)
    return {name: statistics.median(values) for name, values in times.items()}


def _build(name: str, device: str) -> torch.nn.Module:
    model = OfficialTode() if name == AUTHORS else build_model(name)
    return model.eval().to(device)


def _peak_mib(name: str, size: tuple[int, int], device: str, mode: str, threads: int) -> float:
    """Peak memory (MiB) of one batch-1 forward of model ``name`` (see :func:`peak_memory`)."""
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    model = _build(name, device)
    ctx = (torch.autocast(device, dtype=torch.bfloat16) if mode == TORCH_BF16
           else contextlib.nullcontext())
    with ctx, torch.inference_mode(), peak_memory(device) as mem:
        model(*inputs(size, 1, device))
        sync(device)
    return mem["mib"]


def memory_table(jobs: list[tuple[tuple[int, int], str, str]], device: str,
                 threads: int) -> list[float]:
    """Peak MiB per (size, model, mode) job. On the CPU in one separate process with exact
    peaks (:func:`exact_cpu_peaks`), so that the timing process keeps the default allocator."""
    if device == "cuda":
        return [_peak_mib(name, size, device, mode, threads) for size, name, mode in jobs]
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(1, initializer=exact_cpu_peaks) as pool:
        return pool.starmap(_peak_mib, [(name, size, device, mode, threads)
                                        for size, name, mode in jobs])


def model_table(names: list[str], sizes: list[tuple[int, int]], device: str, rounds: int,
                autocast: bool, threads: int
                ) -> tuple[list[str], dict[str, list[tuple[int, float]]]]:
    """Rows of the per-model table, and (pixels, latency) points per model for the plot."""
    from tqdm import tqdm

    throughput_rounds = THROUGHPUT_ROUNDS if rounds > THROUGHPUT_ROUNDS + 1 else 1
    rows, points = [], {name: [] for name in [*names, AUTHORS]}
    torch.manual_seed(0)
    models = {name: _build(name, device) for name in [*names, AUTHORS]}
    modes = ["eager"] + ([TORCH_BF16] if autocast else [])
    jobs = [(s, n, m) for s in sizes for n in models for m in modes]
    peaks = memory_table(jobs, device, threads)
    for (size, name, mode), peak in zip(tqdm(jobs, desc="models", unit="run", file=sys.stderr),
                                        peaks, strict=True):
        model = models[name]
        params = sum(p.numel() for p in model.parameters())
        gflops = flops(model, size, device) / GIGA
        ctx = (torch.autocast(device, dtype=torch.bfloat16) if mode == TORCH_BF16
               else contextlib.nullcontext())
        with ctx:
            latency = time_rounds({name: model}, inputs(size, 1, device), rounds, device)[name]
            batch_time = time_rounds({name: model}, inputs(size, THROUGHPUT_BATCH, device),
                                     throughput_rounds, device, warmup=0)[name]
        if mode == "eager":
            points[name].append((size[0] * size[1], latency))
        label = name if name == AUTHORS else f"`{name}`"
        rows.append(f"| {label} | {mode} | {size[0]}x{size[1]} | {params:,} | {gflops:.1f} | "
                    f"{latency * 1000:.0f} | {THROUGHPUT_BATCH / batch_time:.2f} | "
                    f"{peak:.0f} |")
    return rows, points


def _compiled(model: torch.nn.Module, args: tuple[torch.Tensor, torch.Tensor],
              freezing: bool = False) -> tuple[Engine | None, str]:
    """``torch.compile`` of an inference model; ``freezing`` folds the weights into the
    graph as constants (inductor then prepacks them for oneDNN on the CPU)."""
    import torch._inductor.config as inductor_config

    try:
        start = time.perf_counter()
        with inductor_config.patch(freezing=freezing), torch.inference_mode():
            compiled = torch.compile(copy.deepcopy(model))
            compiled(*args)
        return compiled, f"compiled in {time.perf_counter() - start:.0f} s"
    except Exception as err:  # report any backend failure as a table note, not a crash
        return None, f"failed: {type(err).__name__}: {str(err).splitlines()[0][:80]}"


def _onnx_engines(model: torch.nn.Module, size: tuple[int, int], threads: int,
                  folder: Path) -> dict[str, Engine]:
    """ONNX Runtime (``threads`` and 1 thread) and OpenVINO (each precision) on an ONNX export
    of ``model`` at ``size`` (an export fixes H and W)."""
    import onnxruntime as ort

    onnx_path = folder / f"tode-{size[0]}x{size[1]}.onnx"
    export_onnx(model, onnx_path, size)
    engines: dict[str, Engine] = {}
    for ort_threads in sorted({threads, 1}, reverse=True):
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.intra_op_num_threads = ort_threads
        options.inter_op_num_threads = 1
        # ORT's idle threads spin after each run by default, stealing the cores from
        # whichever engine is timed next in the interleaved rounds
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        session = ort.InferenceSession(str(onnx_path), options,
                                       providers=["CPUExecutionProvider"])
        engines[engine_label(Mode("onnxruntime", "f32"), ort_threads)] = _numpy_engine(
            functools.partial(_ort_run, session))
    for precision in OPENVINO_PRECISIONS:
        runner = OpenVinoRunner(onnx_path, threads, precision)
        engines[engine_label(Mode("openvino", precision), threads)] = _numpy_engine(runner)
    return engines


def _torch_engines(model: torch.nn.Module, args: tuple[torch.Tensor, torch.Tensor],
                   device: str, compile_: bool) -> tuple[dict[str, Engine], dict[str, str]]:
    """The PyTorch ways to run ``model`` (eager first: the reference), and notes."""
    engines: dict[str, Engine] = {REFERENCE: model}
    notes: dict[str, str] = {REFERENCE: "reference"}
    folded = fold_batchnorm(model)
    engines["eager, BN folded"] = folded
    channels_last = copy.deepcopy(folded).to(memory_format=torch.channels_last)
    engines["eager, BN folded, channels-last"] = lambda r, d: channels_last(
        r.contiguous(memory_format=torch.channels_last),
        d.contiguous(memory_format=torch.channels_last))
    unfused = copy.deepcopy(model)
    for module in unfused.modules():
        if hasattr(module, "fused_attn"):
            module.fused_attn = False
    engines["eager, unfused attention"] = unfused
    engines[TORCH_BF16] = _autocast(model, device)
    if compile_:
        for label, freezing in (("torch.compile (inductor), BN folded", False),
                                ("torch.compile (inductor, freezing), BN folded", True)):
            compiled, note = _compiled(folded, args, freezing)
            if compiled is not None:
                engines[label] = compiled
            notes[label] = note
    return engines, notes


@dataclass
class AccuracySet:
    """Frames at the model's size and preprocessing: inputs, GT and transparent mask."""

    description: str
    frames: list[dict[str, torch.Tensor]]
    size: tuple[int, int]
    depth_range: tuple[float, float]


def accuracy_set(model: torch.nn.Module, data: Path | None, max_frames: int) -> AccuracySet:
    """The novel-shape test split of the ``tode synth`` set at ``data`` (at most
    ``max_frames``, evenly spaced), or, without ``data``, of a set rendered here; loaded at
    the model's recorded size and preprocessing, raw depth limited to its depth range."""
    from tode.data import open_dataset
    from tode.data.preprocess import Preprocessing, limit_depth

    recorded = Preprocessing.from_dict((getattr(model, "checkpoint_info", None) or {})
                                       .get("data") or {})
    with contextlib.ExitStack() as stack:
        if data is None:
            from tode.synth import render_dataset

            data = Path(stack.enter_context(tempfile.TemporaryDirectory()))
            render_dataset(data, frames=ACCURACY_RENDER_FRAMES, width=recorded.size[0],
                           height=recorded.size[1], spp=ACCURACY_SPP, seed=ACCURACY_SEED,
                           views_per_scene=1, workers=ACCURACY_RENDER_WORKERS,
                           progress=False)
            origin = (f"{ACCURACY_RENDER_FRAMES} frames rendered here (`tode synth` seed "
                      f"{ACCURACY_SEED}, {ACCURACY_SPP} spp)")
        else:
            origin = f"`{data}`"
        dataset = open_dataset("transcg", data, ACCURACY_SPLIT, size=recorded.size,
                               depth_range=None, rgb_resize=recorded.rgb_resize, camera="d435")
        picks = np.unique(np.linspace(0, len(dataset) - 1, min(max_frames, len(dataset)))
                          .round().astype(int))
        frames = []
        for i in picks:
            item = dataset[int(i)]
            depth = limit_depth(item["depth"].numpy(), recorded.depth_range)
            frames.append({"rgb": item["rgb"][None], "depth": torch.from_numpy(depth)[None],
                           "depth_gt": item["depth_gt"][None], "mask": item["mask"][None]})
    return AccuracySet(f"{len(frames)} frames of the {ACCURACY_SPLIT} split of {origin} at "
                       f"{recorded.size[0]}x{recorded.size[1]}", frames, recorded.size,
                       recorded.depth_range)


def accuracy(engine: Engine, frames: list[dict[str, torch.Tensor]], device: str
             ) -> tuple[dict[str, float], torch.Tensor]:
    """Masked metrics (:data:`ACCURACY_PROTOCOL`) of ``engine`` over ``frames``, and its
    depth predictions (N,1,H,W) on the CPU (a mask head's logit left out)."""
    with torch.inference_mode():
        preds = torch.cat([split_output(engine(f["rgb"].to(device), f["depth"].to(device)))[0]
                           .float().cpu() for f in frames])
    gt = torch.cat([f["depth_gt"] for f in frames])
    mask = torch.cat([f["mask"] for f in frames])
    return compute_metrics(preds, gt, mask, ACCURACY_PROTOCOL), preds


def verdict(metrics: dict[str, float], reference: dict[str, float]) -> tuple[float, float, bool]:
    """(RMSE change in % of the reference's RMSE, delta-1.05 change in points, whether
    both are within the accuracy-preserving bounds)."""
    rmse_change = 100 * (metrics["rmse"] - reference["rmse"]) / reference["rmse"]
    delta_change = metrics["delta_105"] - reference["delta_105"]
    return rmse_change, delta_change, is_accuracy_preserving(rmse_change, delta_change)


def engine_table(size: tuple[int, int], device: str, rounds: int, compile_: bool,
                 threads: int, checkpoint: Path, data: Path | None, max_frames: int
                 ) -> tuple[list[str], str, str, dict[str, Any]]:
    """Rows comparing the engines of TODE-Trans with the trained weights of ``checkpoint``:
    latency at batch 1 at ``size`` (beside the authors' network) and at the model's own
    size, and the accuracy each loses on the novel-shape synthetic set. Also a summary
    line, a description of the accuracy set and the per-engine records."""
    torch.manual_seed(0)
    model = load_checkpoint(checkpoint, device).eval()
    acc = accuracy_set(model, data, max_frames)
    args = inputs(size, 1, device)
    own_args = inputs(acc.size, 1, device)
    engines, notes = _torch_engines(model, args, device, compile_)
    own_engines = dict(engines)
    if device == "cpu":
        with tempfile.TemporaryDirectory() as tmp:
            engines.update(_onnx_engines(model, size, threads, Path(tmp)))
            own_engines.update(_onnx_engines(model, acc.size, threads, Path(tmp)))
    authors_engine = OfficialTode().eval().to(device)
    times = time_rounds({**engines, AUTHORS_ENGINE: authors_engine}, args, rounds, device)
    own_times = time_rounds(own_engines, own_args, rounds, device)
    authors = times[AUTHORS_ENGINE]
    scores: dict[str, dict[str, float]] = {}
    preds: dict[str, torch.Tensor] = {}
    for name, engine in own_engines.items():
        scores[name], preds[name] = accuracy(engine, acc.frames, device)
    reference = scores[REFERENCE]
    rows, records = [], {}
    for name in engines:
        rmse_change, delta_change, preserving = verdict(scores[name], reference)
        max_diff = float((preds[name] - preds[REFERENCE]).abs().max())
        note = notes.get(name) or ("accuracy-preserving" if preserving
                                   else "**loses accuracy**")
        records[name] = {"latency_ms": times[name] * 1000, "x_authors": times[name] / authors,
                         "own_size_latency_ms": own_times[name] * 1000,
                         "rmse": scores[name]["rmse"], "delta_105": scores[name]["delta_105"],
                         "rmse_change_pct": rmse_change, "delta_105_change_pt": delta_change,
                         "max_diff_m": max_diff, "accuracy_preserving": preserving}
        rows.append(f"| {name} | {times[name] * 1000:.0f} | {times[name] / authors:.2f} | "
                    f"{own_times[name] * 1000:.0f} | {scores[name]['rmse']:.4f} | "
                    f"{rmse_change:+.2f} | {scores[name]['delta_105']:.2f} | "
                    f"{delta_change:+.2f} | {max_diff:.1e} | {note} |")
    rows.append(f"| {AUTHORS_ENGINE} | {authors * 1000:.0f} | 1.00 | - | - | - | - | - | - | "
                "baseline (random weights: its speed, not its accuracy) |")
    for name, note in notes.items():
        if name not in engines:
            rows.append(f"| {name} | - | - | - | - | - | - | - | - | {note} |")
    preserving = {n: r["latency_ms"] for n, r in records.items() if r["accuracy_preserving"]}
    best = min(preserving, key=preserving.get)
    ratio = records[best]["x_authors"]
    summary = (f"Fastest accuracy-preserving engine: **{best}**, {preserving[best]:.0f} ms per "
               f"frame at {size[0]}x{size[1]} = {ratio:.2f} x the authors' network measured in "
               f"the same run ({authors * 1000:.0f} ms); target <= 0.5 x: "
               f"{'met' if ratio <= TARGET_X_AUTHORS else 'NOT met'}.")
    return rows, summary, acc.description, records


def _autocast(model: torch.nn.Module, device: str) -> Engine:
    def run(rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        with torch.autocast(device, dtype=torch.bfloat16):
            return model(rgb, depth)
    return run


def _ort_run(session: Any, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
    return session.run(None, {"rgb": rgb, "depth": depth})[0]


def _numpy_engine(runner: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> Engine:
    """An engine over a runner of numpy (rgb, depth) -> depth (ONNX Runtime, OpenVINO)."""
    def run(rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        return torch.from_numpy(runner(rgb.numpy(), depth.numpy()))
    return run


def plot(points: dict[str, list[tuple[int, float]]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    for name, values in points.items():
        pixels, seconds = zip(*sorted(values), strict=True)
        ax.plot(np.array(pixels) / 1e3, np.array(seconds) * 1000, marker="o", label=name)
    ax.set_xlabel("pixels per frame (thousands)")
    ax.set_ylabel("latency, batch 1 (ms)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    from tode.fileio import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def parse_sizes(text: str) -> list[tuple[int, int]]:
    """``"320x240,640x480"`` -> [(320, 240), (640, 480)]."""
    return [parse_size(item, "--sizes") for item in text.split(",")]


def registered_modes() -> list[Mode]:
    """Every mode of ``tode complete``: each registered engine at each of its precisions."""
    return [Mode(name, precision) for name, engine in ENGINE_REGISTRY.items()
            for precision in engine.precisions]


def engine_label(mode: Mode, threads: int) -> str | None:
    """The engine table's row label of ``mode`` (the torch precisions without a row here,
    CUDA-only, give None)."""
    if mode.engine == "torch":
        return {"f32": REFERENCE, "bf16": TORCH_BF16}.get(mode.precision)
    if mode.engine == "onnxruntime":
        return f"ONNX Runtime, {threads} thread(s)"
    return f"OpenVINO {mode.precision}, {threads} thread(s)"


def write_modes(records: dict[str, dict[str, Any]], command: str, machine_short: str,
                checkpoint: str, threads: int) -> None:
    """The records of the engines ``tode complete`` offers, by mode name, into
    ``tode.deploy.modes.MODES_FILE`` (its ``--help`` prints them)."""
    labels = {mode.name: engine_label(mode, threads) for mode in registered_modes()}
    modes = {name: records[label] for name, label in labels.items() if label in records}
    write_text_atomic(MODES_FILE, json.dumps(
        {"command": command, "machine_short": machine_short, "checkpoint": checkpoint,
         "modes": modes}, indent=2) + "\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    parser.add_argument("--sizes", default=DEFAULT_SIZES, help="e.g. 320x240,640x480")
    parser.add_argument("--models", default=",".join(list_models()))
    parser.add_argument("--threads", type=int, default=2, help="torch threads on the CPU")
    parser.add_argument("--rounds", type=int, default=None, help="timed rounds (default 5)")
    parser.add_argument("--quick", action="store_true",
                        help="3 rounds, first size only, no torch.compile")
    parser.add_argument("--no-compile", action="store_true")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="trained TODE-Trans weights for the engine table (default: the "
                        f"bundled {DEFAULT_PRETRAINED}); its recorded size and preprocessing "
                        "are used for the accuracy set")
    parser.add_argument("--data", type=Path, default=None,
                        help="a `tode synth` folder whose test_novel split is the accuracy set "
                        f"(default: render {ACCURACY_RENDER_FRAMES} frames here)")
    parser.add_argument("--accuracy-frames", type=int, default=DEFAULT_ACCURACY_FRAMES,
                        help="at most this many frames of that split (evenly spaced)")
    parser.add_argument("--out", type=Path, default=ROOT / "BENCHMARKS.md")
    parser.add_argument("--plot", type=Path,
                        default=ROOT / "docs" / "images" / "latency_vs_pixels.png")
    args = parser.parse_args(argv)
    if args.device == "cuda" and not torch.cuda.is_available():
        parser.error("--device cuda: no CUDA device here")
    torch.set_num_threads(args.threads)
    sizes = parse_sizes(args.sizes)
    names = args.models.split(",")
    rounds = args.rounds or (3 if args.quick else 5)
    if args.quick:
        sizes = sizes[:1]
    info = machine(args.device, args.threads)
    command = "python benchmarks/speed.py " + " ".join(argv if argv is not None else sys.argv[1:])
    started = time.perf_counter()
    rows, points = model_table(names, sizes, args.device, rounds, args.device == "cuda",
                               args.threads)
    checkpoint = args.checkpoint or pretrained_path()
    engine_rows, summary, described, records = engine_table(
        sizes[0], args.device, rounds, not (args.quick or args.no_compile), args.threads,
        checkpoint, args.data, args.accuracy_frames)
    elapsed = time.perf_counter() - started
    memory_note = ("CUDA memory allocated during a batch-1 forward" if args.device == "cuda"
                   else "growth of the peak resident set during a batch-1 forward")
    text = "\n".join([
        "## Speed", "",
        f"Machine: {info}; load average {os.getloadavg()[0]:.1f} at the end.  ",
        f"Command: `{command.strip()}` ({elapsed / 60:.1f} min).  ",
        f"Latency: median of {rounds} interleaved rounds, each call right after an untimed "
        f"one; throughput at batch {THROUGHPUT_BATCH} (median of up to {THROUGHPUT_ROUNDS}); "
        f"memory: {memory_note} (measured in a separate process). "
        f"Random weights (speed does not depend on them). {AUTHORS}: the plain re-statement of "
        "the authors' network in tests/official_reference.py (their module, head included).",
        "",
        "| model | mode | size | parameters | GFLOPs | latency b=1 (ms) | "
        f"throughput b={THROUGHPUT_BATCH} (frames/s) | peak memory (MiB) |",
        "|---|---|---|---:|---:|---:|---:|---:|", *rows, "",
        f"### Engines for TODE-Trans, {sizes[0][0]}x{sizes[0][1]}, batch 1, {args.device}", "",
        f"Our engines run the trained weights of `{checkpoint.name}`. Latency at batch 1 at "
        f"{sizes[0][0]}x{sizes[0][1]} (beside the authors' network) and at the model's own "
        f"size; accuracy on {described}: masked metrics ({ACCURACY_PROTOCOL} protocol) and "
        "their change from eager fp32; max diff is the largest pixel difference from eager "
        f"fp32 there. An engine is accuracy-preserving when its RMSE moves by at most "
        f"{RMSE_CHANGE_PCT:g}% of fp32's and its delta 1.05 by at most "
        f"{DELTA_105_CHANGE_PT:g} points.", "",
        f"| engine | latency {sizes[0][0]}x{sizes[0][1]} (ms) | x authors' network | "
        "latency at the model's size (ms) | RMSE (m) | RMSE change (%) | delta 1.05 (%) | "
        "delta 1.05 change (pt) | max diff (m) | note |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|", *engine_rows, "", summary, "",
        f"![latency vs pixels](docs/images/{args.plot.name})",
    ])
    plot(points, args.plot, f"{args.device}, {args.threads} threads, batch 1 "
         f"(load avg {os.getloadavg()[0]:.1f})")
    update_section("speed", text, args.out)
    if args.device == "cpu":
        write_modes(records, command.strip(), f"{cpu_name()}, {args.threads} threads",
                    checkpoint.name, args.threads)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(RESULTS, json.dumps({"command": command.strip(), "machine": info,
                                           "checkpoint": checkpoint.name,
                                           "accuracy_set": described, "engines": records},
                                          indent=2) + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
