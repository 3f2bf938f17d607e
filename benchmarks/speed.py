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
(``--data``, else frames rendered here) at the model's size and preprocessing, and on the
real D435 frame. A mode is *accuracy-preserving* by the verdict rule of docs/inference.md
(:mod:`tode.deploy.validation`, as ``benchmarks/int8.py`` applies it): pooled over each
simulated camera's ``val_<camera>`` split of ``--data`` and the real frame, its masked RMSE
within 1% of torch f32's, delta 1.05 within 0.5 points and mask IoU within 0.01 (a set
without validation splits: the test split and the real frame, each within the first two
bounds); the largest pixel difference is reported beside. Those verdicts go into
``src/tode/deploy/modes.json``, from which ``tode complete`` and ``DepthCompleter`` choose
this CPU's default mode.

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
from tode.deploy.cache import CACHE_ENV  # noqa: E402
from tode.deploy.cpu import current_cpu, describe, family_key, native_precisions  # noqa: E402
from tode.deploy.export import example_inputs, fold_batchnorm  # noqa: E402
from tode.deploy.modes import (  # noqa: E402
    DELTA_105_CHANGE_PT,
    EXACT_MODE,
    MODES_FILE,
    RMSE_CHANGE_PCT,
    Mode,
    default_mode,
    is_accuracy_preserving,
    measured_rows,
    row_cpu,
)
from tode.deploy.runners import ENGINE_REGISTRY, RunOptions  # noqa: E402
from tode.deploy.validation import MASK_IOU_CHANGE  # noqa: E402
from tode.errors import InputError  # noqa: E402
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
#: the mode every other is judged against
REFERENCE_MODE = EXACT_MODE
TORCH_BF16 = "bf16 autocast"
AUTHORS_ENGINE = "authors' network (eager)"
#: the targets: the fastest accuracy-preserving mode at or below this fraction of the
#: authors' latency at the first size (on a CPU without / with bf16 units), and at the
#: model's own size under this many milliseconds per frame
TARGET_X_AUTHORS = 0.5
TARGET_X_AUTHORS_BF16 = 0.2
TARGET_NETWORK_MS = 15.0
ACCURACY_PROTOCOL = "transcg"
ACCURACY_SPLIT = "test_novel"
#: which frames decided a mode's verdict (``verdict_rule`` of its record): the validation
#: set pooled (tode.deploy.validation), or, without validation splits in --data, the test
#: split and the real frame each on its own
RULE_VALIDATION = "validation set pooled (tode.deploy.validation)"
RULE_TEST_AND_REAL = "test_novel and the real frame, each within the bounds"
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


@dataclass(frozen=True)
class Timing:
    """Seconds per call over the timed rounds: fastest, median and slowest."""

    low: float
    median: float
    high: float

    @classmethod
    def of(cls, values: list[float]) -> Timing:
        return cls(min(values), statistics.median(values), max(values))

    def ms(self) -> str:
        """``"median (min-max)"`` in milliseconds, for a table cell."""
        return f"{self.median * 1000:.0f} ({self.low * 1000:.0f}-{self.high * 1000:.0f})"

    def record(self, key: str) -> dict[str, float]:
        """``{key: median, key_min: fastest, key_max: slowest}`` in milliseconds."""
        return {key: self.median * 1000, f"{key}_min": self.low * 1000,
                f"{key}_max": self.high * 1000}


def time_rounds(engines: dict[str, Engine], args: tuple[torch.Tensor, torch.Tensor],
                rounds: int, device: str, warmup: int = 1) -> dict[str, Timing]:
    """Seconds per call of each engine over interleaved rounds; in each round every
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
    return {name: Timing.of(values) for name, values in times.items()}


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
                                     throughput_rounds, device, warmup=0)[name].median
        if mode == "eager":
            points[name].append((size[0] * size[1], latency.median))
        label = name if name == AUTHORS else f"`{name}`"
        rows.append(f"| {label} | {mode} | {size[0]}x{size[1]} | {params:,} | {gflops:.1f} | "
                    f"{latency.ms()} | {THROUGHPUT_BATCH / batch_time:.2f} | "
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


def _torch_variants(model: torch.nn.Module, args: tuple[torch.Tensor, torch.Tensor],
                    compile_: bool) -> tuple[dict[str, Engine], dict[str, str]]:
    """Other PyTorch ways to run ``model`` than its modes (BatchNorm folded, channels-last,
    unfused attention, ``torch.compile``): rows of the table, not modes of ``tode
    complete``; and notes."""
    engines: dict[str, Engine] = {}
    notes: dict[str, str] = {}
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
    from tode.data.preprocess import preprocessing_of

    recorded = preprocessing_of(model)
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
        # the input depth limited by the reader; GT left to the protocol
        dataset = open_dataset("transcg", data, ACCURACY_SPLIT, preprocessing=recorded,
                               limit_gt=False, camera="d435")
        picks = np.unique(np.linspace(0, len(dataset) - 1, min(max_frames, len(dataset)))
                          .round().astype(int))
        frames = []
        for i in picks:
            item = dataset[int(i)]
            frames.append({"rgb": item["rgb"][None], "depth": item["depth"][None],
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


def registered_modes(device: str) -> list[Mode]:
    """Every mode of ``tode complete`` that runs on ``device``: on the CPU each registered
    engine at each of its precisions but the CUDA-only ones; on CUDA the engines that run
    the checkpoint (the ONNX engines run on the CPU)."""
    return [Mode(name, precision) for name, engine in ENGINE_REGISTRY.items()
            for precision in engine.precisions
            if (device == "cpu" and precision not in engine.cuda_only)
            or (device == "cuda" and not engine.runs_onnx)]


def mode_runners(checkpoint: Path, model: torch.nn.Module, modes: list[Mode],
                 size: tuple[int, int], threads: int, device: str
                 ) -> tuple[dict[str, Engine], dict[str, str], dict[str, str]]:
    """Each mode's shipped runner, built through the registry as ``tode complete`` builds
    it, at ``size`` (an export fixes H and W): engines by mode name, the precision each
    ran (its ``precision_ran``), and notes for modes that could not be built."""
    engines: dict[str, Engine] = {}
    ran: dict[str, str] = {}
    notes: dict[str, str] = {}
    for mode in modes:
        options = RunOptions(precision=mode.precision, device=device, threads=threads,
                             size=size)
        try:
            runner = ENGINE_REGISTRY[mode.engine].open(checkpoint, options, model)
        except InputError as err:  # e.g. int8 without a calibration beside the checkpoint
            notes[mode.name] = f"not run: {err}"
            continue
        engines[mode.name] = _numpy_engine(runner)
        ran[mode.name] = runner.precision_ran
    return engines, ran, notes


def real_frame_scores(engines: dict[str, Engine], size: tuple[int, int],
                      depth_range: tuple[float, float], rgb_resize: str
                      ) -> dict[str, dict[str, float]]:
    """Masked metrics of each engine (at the model's size) on the real D435 frame of
    ``../shared/real`` as ``tode complete`` completes it (1280x720 in, network output
    resized back) under policy ``replace`` (the network's depth everywhere, also for a
    model with the transparency head), on benchmarks/pretrained.py's transparent mask;
    empty when the frame is missing."""
    from pretrained import D435, MM_PER_M, REAL, d435_mask

    from tode.data.io import read_depth_png_units, read_rgb
    from tode.deploy.completer import DepthCompleter

    folder = REAL / D435
    if not (folder / "depth-gt.png").is_file():
        return {}
    rgb = read_rgb(folder / "rgb.png")
    raw_mm = read_depth_png_units(folder / "depth.png")
    gt_mm = read_depth_png_units(folder / "depth-gt.png")
    mask = d435_mask(raw_mm, gt_mm)
    gt = gt_mm.astype(np.float32) / MM_PER_M
    scores = {}
    for name, engine in engines.items():
        def runner(rgb_net: np.ndarray, depth_net: np.ndarray, engine: Engine = engine
                   ) -> np.ndarray:
            # the depth channel alone (policy replace), also for a model with the head:
            # the mode's accuracy is that of the network's depth
            out = engine(torch.from_numpy(rgb_net), torch.from_numpy(depth_net))
            return split_output(out)[0].numpy()

        runner.mask_head = False  # type: ignore[attr-defined]
        completer = DepthCompleter(runner, size, depth_range, rgb_resize=rgb_resize)
        depth = completer(rgb, raw_mm, depth_scale=MM_PER_M)
        scores[name] = compute_metrics(depth, gt, mask, ACCURACY_PROTOCOL)
    return scores


def validation_verdicts(engines: dict[str, Engine], model: torch.nn.Module,
                        data: Path | None) -> dict[str, dict[str, Any]] | None:
    """Each mode's scores and verdict by the rule of :mod:`tode.deploy.validation` (pooled
    over every frame of each simulated camera's ``val_<camera>`` split of ``data`` and the
    real D435 frame: masked RMSE within 1%, delta 1.05 within 0.5 points, mask IoU within
    0.01 of float32's), as ``benchmarks/int8.py`` applies it; None when ``data`` has no such
    splits (then the test split and the real frame decide, each on its own)."""
    from int8 import CAMERAS
    from int8 import accuracy as pooled_accuracy

    from tode.data.transcg import available_splits

    if data is None or not {f"val_{camera}" for camera in CAMERAS} <= set(
            available_splits(data)):
        return None

    def runner(engine: Engine) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        return lambda rgb, depth: engine(torch.from_numpy(rgb), torch.from_numpy(depth)).numpy()

    return pooled_accuracy({name: runner(engine) for name, engine in engines.items()},
                           model, data)


def engine_table(size: tuple[int, int], device: str, rounds: int, compile_: bool,
                 threads: int, checkpoint: Path, data: Path | None, max_frames: int,
                 modes: list[Mode], time_them: bool, variants: bool
                 ) -> tuple[list[str], list[str], str, dict[str, Any]]:
    """Rows comparing the modes of ``tode complete`` (each built through the engine
    registry) and, with ``variants``, other PyTorch variants, with the trained weights of
    ``checkpoint``: latency at batch 1 at ``size`` (beside the authors' network) and at the
    model's own size (skipped without ``time_them``), and the accuracy each loses on the
    novel-shape synthetic set and on the real D435 frame. Also the summary lines (the
    issue's targets), a description of the accuracy set and the per-mode records."""
    torch.manual_seed(0)
    model = load_checkpoint(checkpoint, device).eval()
    recorded = model.preprocessing
    acc = accuracy_set(model, data, max_frames)
    args = inputs(size, 1, device)
    own_args = inputs(acc.size, 1, device)
    own, ran, notes = mode_runners(checkpoint, model, modes, acc.size, threads, device)
    if REFERENCE_MODE.name not in own:
        raise SystemExit(f"the reference mode {REFERENCE_MODE.name} must be measured")
    engines = dict(own)
    if size != acc.size and time_them:
        engines, _, _ = mode_runners(checkpoint, model, [Mode.parse(n) for n in own], size,
                                     threads, device)
    if variants:
        extra, extra_notes = _torch_variants(model, args, compile_)
        engines.update(extra)
        own.update(extra)
        notes.update(extra_notes)
    times: dict[str, Timing | None] = dict.fromkeys(engines)
    own_times: dict[str, Timing | None] = dict.fromkeys(own)
    authors = None
    if time_them:
        authors_engine = OfficialTode().eval().to(device)
        times = dict(time_rounds({**engines, AUTHORS_ENGINE: authors_engine}, args, rounds,
                                 device))
        authors = times.pop(AUTHORS_ENGINE)
        own_times = dict(time_rounds(own, own_args, rounds, device))
    scores: dict[str, dict[str, float]] = {}
    preds: dict[str, torch.Tensor] = {}
    for name, engine in own.items():
        scores[name], preds[name] = accuracy(engine, acc.frames, device)
    real = real_frame_scores(own, acc.size, acc.depth_range, recorded.rgb_resize)
    validation = validation_verdicts(own, model, data)
    reference = scores[REFERENCE_MODE.name]
    rows, records = [], {}
    for name in own:
        rmse_change, delta_change, synthetic_ok = verdict(scores[name], reference)
        real_rmse = real_delta = None
        real_ok = True
        if real:
            real_rmse, real_delta, real_ok = verdict(real[name], real[REFERENCE_MODE.name])
        if validation is None:  # no validation splits: the test split and the real frame
            preserving, rule = synthetic_ok and real_ok, RULE_TEST_AND_REAL
        else:
            preserving, rule = validation[name]["verdict"]["passes"], RULE_VALIDATION
        max_diff = float((preds[name] - preds[REFERENCE_MODE.name]).abs().max())
        timing, own_timing = times.get(name), own_times.get(name)
        x_authors = (None if timing is None or authors is None
                     else timing.median / authors.median)
        latency = {"latency_ms": None} if timing is None else timing.record("latency_ms")
        own_latency = ({"own_size_latency_ms": None} if own_timing is None
                       else own_timing.record("own_size_latency_ms"))
        records[name] = {
            "precision_ran": ran.get(name), **latency, "x_authors": x_authors,
            **own_latency, "rmse": scores[name]["rmse"],
            "delta_105": scores[name]["delta_105"], "rmse_change_pct": rmse_change,
            "delta_105_change_pt": delta_change, "real_d435_rmse_change_pct": real_rmse,
            "real_d435_delta_105_change_pt": real_delta, "max_diff_m": max_diff,
            "verdict_rule": rule,
            "validation": None if validation is None else validation[name],
            "accuracy_preserving": preserving}
        verdict_text = notes.get(name) or ("accuracy-preserving" if preserving
                                           else "**loses accuracy**")
        asked = Mode.parse(name).precision if name in ran else None
        if asked is not None and ran[name] != asked:
            verdict_text += f" (ran as {ran[name]})"
        rows.append(f"| {name} | {ran.get(name, '-')} | {_ms(timing)} | {_ratio(x_authors)} | "
                    f"{_ms(own_timing)} | {scores[name]['rmse']:.4f} | {rmse_change:+.2f} | "
                    f"{delta_change:+.2f} | {_signed(real_rmse)} | {_signed(real_delta)} | "
                    f"{_validation_cell(validation, name)} | {max_diff:.1e} | {verdict_text} |")
    if authors is not None:
        rows.append(f"| {AUTHORS_ENGINE} | f32 | {authors.ms()} | 1.00 | - | - | - | - | "
                    "- | - | - | - | baseline (random weights: its speed, not its accuracy) |")
    for name, note in notes.items():
        if name not in own:
            rows.append(f"| {name} | - | - | - | - | - | - | - | - | - | - | - | {note} |")
    mode_records = {n: r for n, r in records.items() if n in {m.name for m in modes}}
    return rows, targets(mode_records, size, acc.size), acc.description, mode_records


def targets(records: dict[str, dict[str, Any]], size: tuple[int, int],
            own_size: tuple[int, int]) -> list[str]:
    """The issue's speed targets, met or missed, on this CPU: the fastest
    accuracy-preserving mode it runs natively at ``size`` against the authors' network
    (<= 0.5x on an AVX2-only CPU, <= 0.2x with bf16 units), and under 15 ms per frame at
    the model's size ``own_size``."""
    cpu = current_cpu()
    native = native_precisions(cpu)
    timed = {n: r for n, r in records.items()
             if r["accuracy_preserving"] and r["latency_ms"] is not None
             and r["precision_ran"] == Mode.parse(n).precision
             and Mode.parse(n).precision in native}
    if not timed:
        return ["Latency not measured in this run (--no-latency): targets not assessed."]
    bound = TARGET_X_AUTHORS_BF16 if "bf16" in native else TARGET_X_AUTHORS
    best = min(timed, key=lambda n: timed[n]["latency_ms"])
    fastest_own = min(timed, key=lambda n: timed[n]["own_size_latency_ms"])
    ratio = timed[best]["x_authors"]
    own_ms = timed[fastest_own]["own_size_latency_ms"]
    chosen = default_mode(cpu, merged_rows(records, cpu)).mode.name
    return [
        f"CPU: {describe(cpu)}. Fastest accuracy-preserving mode it runs natively at "
        f"{size[0]}x{size[1]}: **{best}**, {_spread(timed[best], 'latency_ms')} ms = {ratio:.2f} x "
        f"the authors' network in the same run; target <= {bound:g} x "
        f"({'bf16 units' if 'bf16' in native else 'no bf16 units'}): "
        f"{'met' if ratio <= bound else 'NOT met'}.",
        f"At the model's size {own_size[0]}x{own_size[1]}: **{fastest_own}**, "
        f"{_spread(timed[fastest_own], 'own_size_latency_ms')} ms; "
        f"target < {TARGET_NETWORK_MS:g} ms: {'met' if own_ms < TARGET_NETWORK_MS else 'NOT met'}.",
        f"`tode complete`'s default on this CPU from these rows: **{chosen}**."]


def _spread(record: dict[str, Any], key: str) -> str:
    """A record's ``key`` latency as ``"median (min-max)"`` ms."""
    return f"{record[key]:.1f} ({record[key + '_min']:.1f}-{record[key + '_max']:.1f})"


def _validation_cell(validation: dict[str, dict[str, Any]] | None, name: str) -> str:
    """The pooled validation changes of mode ``name``: RMSE %, delta 1.05 points, IoU."""
    if validation is None:
        return "-"
    judged = validation[name]["verdict"]
    iou = judged["mask_iou_change"]
    return (f"{judged['rmse_change_pct']:+.2f} / {judged['delta_105_change_pt']:+.2f} / "
            f"{'-' if iou is None else f'{iou:+.3f}'}")


def _ms(value: Timing | None) -> str:
    return "-" if value is None else value.ms()


def _ratio(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def _signed(value: float | None) -> str:
    return "-" if value is None else f"{value:+.2f}"


def _numpy_engine(runner: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> Engine:
    """An engine (torch tensors in and out) over a runner of numpy arrays."""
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


def merged_rows(records: dict[str, dict[str, Any]], cpu: Any, context: dict[str, Any] | None = None
                ) -> list[dict[str, Any]]:
    """``modes.json``'s rows with this run's ``records`` (by mode name) as the rows of
    ``cpu``'s family: they replace that family's rows of the same modes; ``context``: the
    fields every new row carries (command, threads, checkpoint, accuracy set)."""
    key = family_key(cpu)
    new = [{"mode": name, "cpu": cpu.to_dict(), **(context or {}), **record}
           for name, record in records.items()]
    kept = [row for row in measured_rows()
            if not (family_key(row_cpu(row)) == key and row["mode"] in records)]
    return kept + new


def write_modes(rows: list[dict[str, Any]]) -> None:
    """``rows`` into ``tode.deploy.modes.MODES_FILE`` (``tode complete`` chooses its default
    and its ``--help`` prints them)."""
    write_text_atomic(MODES_FILE, json.dumps({"rows": rows}, indent=2) + "\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    parser.add_argument("--sizes", default=DEFAULT_SIZES,
                        help="e.g. 320x240,640x480 (modes are timed at the first and at the "
                        "model's own size)")
    parser.add_argument("--models", default=",".join(list_models()),
                        help="networks of the per-model table ('none': skip the table)")
    parser.add_argument("--modes", default=None,
                        help="modes to measure, e.g. torch-f32,openvino-int8 (default: every "
                        "registered mode; torch-f32, the reference, is always measured)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads on the CPU")
    parser.add_argument("--rounds", type=int, default=None, help="timed rounds (default 5)")
    parser.add_argument("--quick", action="store_true",
                        help="3 rounds, first size only, no torch.compile")
    parser.add_argument("--no-compile", action="store_true")
    parser.add_argument("--variants", action="store_true",
                        help="also time PyTorch variants that are not modes (BatchNorm folded, "
                        "channels-last, unfused attention, torch.compile)")
    parser.add_argument("--no-latency", action="store_true",
                        help="accuracy only (on a loaded machine): rows get no latency")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="trained TODE-Trans weights for the engine table (default: the "
                        f"bundled {DEFAULT_PRETRAINED}); its recorded size and preprocessing "
                        "are used for the accuracy set")
    parser.add_argument("--data", type=Path, default=None,
                        help="a `tode synth` folder whose test_novel split is the accuracy set "
                        f"(default: render {ACCURACY_RENDER_FRAMES} frames here)")
    parser.add_argument("--accuracy-frames", type=int, default=DEFAULT_ACCURACY_FRAMES,
                        help="at most this many frames of that split (evenly spaced)")
    parser.add_argument("--no-write-modes", action="store_true",
                        help="leave src/tode/deploy/modes.json as it is")
    parser.add_argument("--out", type=Path, default=ROOT / "BENCHMARKS.md")
    parser.add_argument("--plot", type=Path,
                        default=ROOT / "docs" / "images" / "latency_vs_pixels.png")
    args = parser.parse_args(argv)
    if args.device == "cuda" and not torch.cuda.is_available():
        parser.error("--device cuda: no CUDA device here")
    torch.set_num_threads(args.threads)
    sizes = parse_sizes(args.sizes)
    names = [] if args.models == "none" else args.models.split(",")
    rounds = args.rounds or (3 if args.quick else 5)
    if args.quick:
        sizes = sizes[:1]
    available = registered_modes(args.device)
    modes = available if args.modes is None else [Mode.parse(n) for n in args.modes.split(",")]
    unknown = [m.name for m in modes if m not in available]
    if unknown:
        parser.error(f"--modes: {', '.join(unknown)} not among "
                     f"{', '.join(m.name for m in available)}")
    if REFERENCE_MODE not in modes:
        modes.insert(0, REFERENCE_MODE)
    info = machine(args.device, args.threads)
    command = "python benchmarks/speed.py " + " ".join(argv if argv is not None else sys.argv[1:])
    started = time.perf_counter()
    checkpoint = args.checkpoint or pretrained_path()
    sections = []
    with tempfile.TemporaryDirectory(prefix="tode-speed-cache-") as cache:
        os.environ[CACHE_ENV] = cache  # exports and compiles of this run only
        if names:
            rows, points = model_table(names, sizes, args.device, rounds,
                                       args.device == "cuda", args.threads)
            sections.append(model_section(rows, rounds, args.device))
            plot(points, args.plot, f"{args.device}, {args.threads} threads, batch 1 "
                 f"(load avg {os.getloadavg()[0]:.1f})")
            sections.append(f"![latency vs pixels](docs/images/{args.plot.name})")
        engine_rows, summary, described, records = engine_table(
            sizes[0], args.device, rounds, not (args.quick or args.no_compile), args.threads,
            checkpoint, args.data, args.accuracy_frames, modes, not args.no_latency,
            args.variants)
    elapsed = time.perf_counter() - started
    size = sizes[0]
    timing = ("not timed (--no-latency: accuracy only)" if args.no_latency else
              f"median (min-max) of {rounds} interleaved rounds, each call right after an untimed "
              "one")
    engines_text = "\n".join([
        f"### Modes of `tode complete` (TODE-Trans), {size[0]}x{size[1]}, batch 1, "
        f"{args.device}", "",
        f"Machine: {info}; load average {os.getloadavg()[0]:.1f} at the end.  ",
        f"Command: `{command.strip()}` ({elapsed / 60:.1f} min).  ",
        f"Each mode is the shipped runner, built through the engine registry as `tode complete` "
        f"builds it, with the trained weights of `{checkpoint.name}`; `ran` is the precision it "
        f"really computed in (its `precision_ran`). Latency: {timing}, at batch 1 at "
        f"{size[0]}x{size[1]} (beside the authors' network) and at the model's own size. "
        f"Accuracy on {described} and on the real D435 frame of ../shared/real (1280x720 in, "
        f"as `tode complete` completes it; its transparent mask as benchmarks/pretrained.py "
        f"makes it): masked metrics ({ACCURACY_PROTOCOL} protocol), change from "
        f"{REFERENCE_MODE.name}; max diff is the largest pixel difference from it on the "
        f"synthetic frames. The verdict: with validation splits in `--data`, the rule of "
        f"docs/inference.md (tode.deploy.validation; every frame of each camera's "
        f"`val_<camera>` split and the real frame, pooled: RMSE within {RMSE_CHANGE_PCT:g}% of "
        f"f32's, delta 1.05 within {DELTA_105_CHANGE_PT:g} points, mask IoU within "
        f"{MASK_IOU_CHANGE:g}; the validation column gives the three changes); without, the "
        f"test split and the real frame each within the first two bounds.", "",
        f"| mode | ran | latency {size[0]}x{size[1]} (ms) | x authors' network | "
        "latency at the model's size (ms) | RMSE (m) | RMSE change (%) | delta 1.05 change (pt) "
        "| real D435 RMSE change (%) | real D435 delta 1.05 change (pt) | validation, pooled: "
        "RMSE (%) / delta 1.05 (pt) / IoU change | max diff (m) | verdict |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|", *engine_rows, "",
        *[line + "  " for line in summary]])
    if sections:
        update_section("speed", "\n".join(["## Speed", "", *sections]), args.out)
    update_section("modes", engines_text, args.out)
    cpu = current_cpu()
    if args.device == "cpu" and not args.no_write_modes:
        context = {"threads": args.threads, "command": command.strip(),
                   "checkpoint": checkpoint.name, "accuracy_set": described}
        write_modes(merged_rows(records, cpu, context))
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(RESULTS, json.dumps({"command": command.strip(), "machine": info,
                                           "cpu": cpu.to_dict(), "checkpoint": checkpoint.name,
                                           "accuracy_set": described, "modes": records},
                                          indent=2) + "\n")
    print(engines_text)
    return 0


def model_section(rows: list[str], rounds: int, device: str) -> str:
    """The per-model table of BENCHMARKS.md's speed section."""
    memory_note = ("CUDA memory allocated during a batch-1 forward" if device == "cuda"
                   else "growth of the peak resident set during a batch-1 forward")
    return "\n".join([
        f"Latency: median (min-max) of {rounds} interleaved rounds, each call right after an "
        f"untimed one; throughput at batch {THROUGHPUT_BATCH} (median of up to "
        f"{THROUGHPUT_ROUNDS}); "
        f"memory: {memory_note} (measured in a separate process). "
        f"Random weights (speed does not depend on them). {AUTHORS}: the plain re-statement of "
        "the authors' network in tests/official_reference.py (their module, head included).",
        "",
        "| model | mode | size | parameters | GFLOPs | latency b=1 (ms) | "
        f"throughput b={THROUGHPUT_BATCH} (frames/s) | peak memory (MiB) |",
        "|---|---|---|---:|---:|---:|---:|---:|", *rows])


if __name__ == "__main__":
    sys.exit(main())
