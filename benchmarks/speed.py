"""Speed of every registered network and of the inference engines for TODE-Trans.

For each model (``tode.models.list_models()``) and size: parameters, FLOPs
(``torch.utils.flop_counter.FlopCounterMode``, a multiply-add = 2), latency at batch 1,
throughput at batch 8 and peak memory. Then, for TODE-Trans at the first size and batch 1,
the engines: eager fp32, BatchNorm folded into the convolutions, channels-last,
``torch.compile``, bf16 autocast, ONNX Runtime (2 threads and 1 thread), OpenVINO (f32 and
bf16), each accepted only if within 1e-3 m of eager fp32, next to the authors' network (the
plain re-statement in ``tests/official_reference.py``, measured in the same run). Every
engine's output is compared with eager fp32 on the same input.

Timing: engines are timed in interleaved rounds (per round and engine, one untimed call then
one timed call, so each is timed warm, whatever ran before it) and the median is reported,
so that load from other processes hits all of them alike. Peak memory is measured in a
separate process whose allocator returns every large block to the OS (exact peaks); the
timing process keeps glibc's default allocator, as users have it (the exact-peak mode
makes eager PyTorch fault in fresh pages for every tensor and slows it by up to 1.7x). The
tables go into BENCHMARKS.md between ``<!-- speed:start -->`` and ``<!-- speed:end -->``;
the plot into docs/images/latency_vs_pixels.png.

    python benchmarks/speed.py                       # CPU, 2 threads, 320x240 and 640x480
    python benchmarks/speed.py --quick               # a smoke run (fewer repeats, no compile)
    python benchmarks/speed.py --device cuda         # eager, bf16 autocast, torch.compile
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import functools
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the authors' network, re-stated for the tests

from bench_report import cpu_name, update_section  # noqa: E402
from official_reference import OfficialTode  # noqa: E402

from tode.deploy.export import example_inputs, export_onnx, fold_batchnorm  # noqa: E402
from tode.deploy.runners import OPENVINO_PRECISIONS, OpenVinoRunner  # noqa: E402
from tode.errors import InputError  # noqa: E402
from tode.models import build_model, list_models, load_checkpoint  # noqa: E402

#: agreement every engine must reach with eager fp32, metres (the issue's bound)
TOLERANCE_M = 1e-3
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
#: rendered frames (besides the random input) on which every engine must agree with fp32
AGREEMENT_FRAMES = 5
AGREEMENT_SPP = 4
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
    ctx = (torch.autocast(device, dtype=torch.bfloat16) if mode == "bf16 autocast"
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
    modes = ["eager"] + (["bf16 autocast"] if autocast else [])
    jobs = [(s, n, m) for s in sizes for n in models for m in modes]
    peaks = memory_table(jobs, device, threads)
    for (size, name, mode), peak in zip(tqdm(jobs, desc="models", unit="run", file=sys.stderr),
                                        peaks, strict=True):
        model = models[name]
        params = sum(p.numel() for p in model.parameters())
        gflops = flops(model, size, device) / GIGA
        ctx = (torch.autocast(device, dtype=torch.bfloat16) if mode == "bf16 autocast"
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


def engine_table(size: tuple[int, int], device: str, rounds: int, compile_: bool,
                 threads: int, checkpoint: Path | None = None) -> tuple[list[str], str]:
    """Rows comparing the engines of TODE-Trans at ``size``, batch 1; and a summary line.
    With ``checkpoint``, our engines run its (trained) weights, else random ones."""
    import onnxruntime as ort

    torch.manual_seed(0)
    if checkpoint is None:
        model = build_model("tode").eval().to(device)
    else:
        model = load_checkpoint(checkpoint, device).eval()
    args = inputs(size, 1, device)
    engines: dict[str, Engine] = {"eager fp32": model}
    notes: dict[str, str] = {"eager fp32": "reference"}
    official = OfficialTode().eval().to(device)
    engines["authors' network (eager)"] = official
    notes["authors' network (eager)"] = "baseline (different weights; output not compared)"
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
    dtype_note = "bf16 autocast"
    engines[dtype_note] = _autocast(model, device)
    if compile_:
        for label, freezing in (("torch.compile (inductor), BN folded", False),
                                ("torch.compile (inductor, freezing), BN folded", True)):
            compiled, note = _compiled(folded, args, freezing)
            if compiled is not None:
                engines[label] = compiled
            notes[label] = note
    if device == "cpu":
        onnx_path = Path(tempfile.mkdtemp()) / "tode.onnx"
        export_onnx(model, onnx_path, size)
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
            engines[f"ONNX Runtime, {ort_threads} thread(s)"] = _numpy_engine(
                functools.partial(_ort_run, session))
        for precision in OPENVINO_PRECISIONS:
            runner = OpenVinoRunner(onnx_path, threads, precision)
            engines[f"OpenVINO {precision}, {threads} thread(s)"] = _numpy_engine(runner)
    diffs: dict[str, float] = {}
    with torch.inference_mode():
        for frame in [args, *scene_frames(size, device)]:
            reference = model(*frame).float()
            for name, engine in engines.items():
                if not name.startswith("authors"):
                    diff = float((engine(*frame).float() - reference).abs().max())
                    diffs[name] = max(diffs.get(name, 0.0), diff)
    times = time_rounds(engines, args, rounds, device)
    authors = times["authors' network (eager)"]
    accepted = {n: t for n, t in times.items()
                if not n.startswith("authors") and diffs[n] <= TOLERANCE_M}
    best = min(accepted, key=accepted.get)
    rows = []
    for name in engines:
        diff = "-" if name not in diffs else f"{diffs[name]:.1e}"
        verdict = notes.get(name, "")
        if name in diffs and diffs[name] > TOLERANCE_M:
            verdict = f"rejected: differs by more than {TOLERANCE_M:g} m"
        rows.append(f"| {name} | {times[name] * 1000:.0f} | {times[name] / authors:.2f} | "
                    f"{diff} | {verdict} |")
    for name, note in notes.items():
        if name not in engines:
            rows.append(f"| {name} | - | - | - | {note} |")
    summary = (f"Fastest accepted engine: **{best}**, {accepted[best] * 1000:.0f} ms per frame = "
               f"{accepted[best] / authors:.2f} x the authors' network measured in the same "
               f"run ({authors * 1000:.0f} ms); target <= 0.5 x: "
               f"{'met' if accepted[best] <= 0.5 * authors else 'NOT met'}.")
    return rows, summary


def scene_frames(size: tuple[int, int], device: str) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """:data:`AGREEMENT_FRAMES` rendered synthetic frames (tode.synth, sensor model included)
    at ``size``: real scene structure, where noise inputs would leave a trained network's
    output nearly flat and hide low-precision errors."""
    from tode.data import open_dataset
    from tode.synth import render_dataset

    with tempfile.TemporaryDirectory() as tmp:
        render_dataset(tmp, frames=AGREEMENT_FRAMES, width=size[0], height=size[1],
                       spp=AGREEMENT_SPP, seed=0, views_per_scene=1, progress=False)
        frames = []
        for split in ("train", "test_known", "test_novel"):
            try:
                dataset = open_dataset("transcg", tmp, split, camera="d435")
            except InputError:  # a split with no scene in so small a set
                continue
            for i in range(len(dataset)):
                item = dataset[i]
                frames.append((item["rgb"][None].to(device), item["depth"][None].to(device)))
        return frames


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
    return [tuple(int(v) for v in item.lower().split("x")) for item in text.split(",")]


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
    parser.add_argument("--checkpoint", type=Path,
                        help="a trained TODE-Trans checkpoint for the engine table: random "
                        "weights give small outputs and understate low-precision errors")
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
    engine_rows, summary = engine_table(sizes[0], args.device, rounds,
                                        not (args.quick or args.no_compile), args.threads,
                                        args.checkpoint)
    weights = (f"the trained weights of `{args.checkpoint.name}`" if args.checkpoint
               else "random weights (low-precision errors understated: pass --checkpoint)")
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
        f"Our engines run {weights}; agreement is the largest difference from eager fp32 over "
        f"one random input and {AGREEMENT_FRAMES} rendered synthetic frames.", "",
        "| engine | latency (ms) | x authors' network | max diff vs eager fp32 (m) | note |",
        "|---|---:|---:|---:|---|", *engine_rows, "", summary, "",
        f"![latency vs pixels](docs/images/{args.plot.name})",
    ])
    plot(points, args.plot, f"{args.device}, {args.threads} threads, batch 1 "
         f"(load avg {os.getloadavg()[0]:.1f})")
    update_section("speed", text, args.out)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
