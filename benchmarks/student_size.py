"""Size of a fast student for TODE-Trans, before any training (issue #34 item 4).

The student's bar is at most a third of the default's FLOPs. This script builds the
shipped default (its model config read from the checkpoint's header) and candidate
students that change its widths and depths (``TodeTrans``'s ``embed_dim``,
``depths``, ``num_heads``, ``decoder_channels``, ``head_channels``,
``mask_head_channels``; two also its ``head_stride`` or ``mask_head_inputs``), and reports
for each: parameters, FLOPs at the network size
(``torch.utils.flop_counter.FlopCounterMode``, a multiply-add = 2) with their share of the
default's, and the latency at batch 1 in torch f32 and OpenVINO f32 (the default mode's
engine), each built through the engine registry as ``tode complete`` builds it, timed in
interleaved rounds (``speed.time_rounds``: one untimed call before each timed one; the
median with min-max). Weights are random: speed does not depend on them. Pause other work
on the machine while it runs; the CPU is named in the output.

    python benchmarks/student_size.py                      # 160x120, every candidate
    python benchmarks/student_size.py --size 320x240 --rounds 20

The record goes to benchmarks/results/student_size.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import torch

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))

from speed import _numpy_engine, flops, inputs, time_rounds  # noqa: E402

from tode.cli_args import parse_size  # noqa: E402
from tode.deploy.cpu import current_cpu, describe  # noqa: E402
from tode.deploy.runners import ENGINE_REGISTRY, RunOptions  # noqa: E402
from tode.fileio import read_safetensors_header, write_text_atomic  # noqa: E402
from tode.models import build_model, save_checkpoint  # noqa: E402
from tode.pretrained import DEFAULT_PRETRAINED, pretrained_path  # noqa: E402

#: the student bar of issue #34: at most this share of the default's FLOPs
FLOPS_BAR = 1 / 3


def widths(embed_dim: int, depths: list[int], num_heads: list[int], decoder: list[int],
           head: int, mask_head: int = 16) -> dict[str, Any]:
    """TodeTrans's width and depth options (docs/model.md) as one candidate's dict."""
    return {"embed_dim": embed_dim, "depths": depths, "num_heads": num_heads,
            "decoder_channels": decoder, "head_channels": head,
            "mask_head_channels": mask_head}


#: the decoder channels (deepest first) of the students with a narrowed decoder
NARROW_DECODER = [64, 64, 64, 32]
#: candidate students: width and depth options over the default's model config
CANDIDATES: dict[str, dict[str, Any]] = {
    "e16-d2222": widths(16, [2, 2, 2, 2], [2, 4, 8, 16], NARROW_DECODER, 32),
    "e16-d2242": widths(16, [2, 2, 4, 2], [2, 4, 8, 16], NARROW_DECODER, 32),
    "e24-d2222-narrow": widths(24, [2, 2, 2, 2], [3, 6, 12, 24], NARROW_DECODER, 32),
    "e12-d2222": widths(12, [2, 2, 2, 2], [2, 4, 6, 12], [48, 48, 48, 24], 24),
    # the teacher's encoder whole (configs/distill-fast-t24.yaml), the decoder narrowed
    "t24-d2262": widths(24, [2, 2, 6, 2], [3, 6, 12, 24], [128, 48, 32, 24], 24),
    # that encoder with the heads at half size and wider (configs/distill-fast-s2.yaml)
    "s2-d2262": widths(24, [2, 2, 6, 2], [3, 6, 12, 24], [128, 48, 32, 64], 64)
    | {"head_stride": 2},
    # the mask head's input branch dropped for a wider full-size depth path
    # (configs/distill-fast-w56.yaml)
    "w56-d2262": widths(24, [2, 2, 6, 2], [3, 6, 12, 24], [128, 48, 32, 32], 56, 8)
    | {"mask_head_inputs": "pyramid"},
}
DEFAULT_NAME = "default"
ENGINES = ("torch", "openvino")


def teacher_config(checkpoint: Path) -> dict[str, Any]:
    """The model config (``{"name": ..., options}``) a tode safetensors file records."""
    header = read_safetensors_header(checkpoint)
    if header is None:
        raise SystemExit(f"{checkpoint}: no tode model metadata in its header")
    return dict(header[0])


def measure(configs: dict[str, dict[str, Any]], size: tuple[int, int], rounds: int,
            threads: int, workdir: Path) -> dict[str, dict[str, float]]:
    """Parameters, FLOPs and each engine's latency (ms) of every config, timed together."""
    engines = {}
    record: dict[str, dict[str, float]] = {}
    for name, config in configs.items():
        torch.manual_seed(0)
        model = build_model(**config).eval()
        record[name] = {"parameters": sum(p.numel() for p in model.parameters()),
                        "gflops": flops(model, size, "cpu") / 1e9}
        path = workdir / f"{name}.safetensors"
        save_checkpoint(model, path)
        for engine in ENGINES:
            options = RunOptions(device="cpu", threads=threads, size=size, cache=False)
            runner = ENGINE_REGISTRY[engine].open(path, options, model)
            engines[f"{name}/{engine}"] = _numpy_engine(runner)
    timings = time_rounds(engines, inputs(size, 1, "cpu"), rounds, "cpu")
    for key, timing in timings.items():
        name, engine = key.split("/")
        record[name].update(timing.record(f"{engine}_ms"))
    return record


def table(record: dict[str, dict[str, float]]) -> str:
    """A markdown table of the record, each candidate's FLOPs and time against the default's."""
    base = record[DEFAULT_NAME]
    rows = ["| network | parameters (M) | GFLOP | share of default | torch f32 ms | "
            "OpenVINO f32 ms | OpenVINO speed-up |", "|---|---|---|---|---|---|---|"]
    for name, row in record.items():
        share = row["gflops"] / base["gflops"]
        mark = "" if name == DEFAULT_NAME or share <= FLOPS_BAR else " (over 1/3)"
        rows.append(
            f"| {name} | {row['parameters'] / 1e6:.2f} | {row['gflops']:.2f} | "
            f"{share:.3f}{mark} | {row['torch_ms']:.1f} ({row['torch_ms_min']:.1f}-"
            f"{row['torch_ms_max']:.1f}) | {row['openvino_ms']:.1f} "
            f"({row['openvino_ms_min']:.1f}-{row['openvino_ms_max']:.1f}) | "
            f"{base['openvino_ms'] / row['openvino_ms']:.2f}x |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=DEFAULT_PRETRAINED,
                        help="the default whose config the students shrink (a bundled name "
                             "or a path)")
    parser.add_argument("--size", type=parse_size, default=(160, 120), help="WxH pixels")
    parser.add_argument("--rounds", type=int, default=30)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--only", nargs="*", default=list(CANDIDATES),
                        choices=list(CANDIDATES), help="candidates to measure")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "student_size.json")
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    checkpoint = Path(args.checkpoint)
    if not checkpoint.exists():
        checkpoint = pretrained_path(args.checkpoint)
    base = teacher_config(checkpoint)
    configs = {DEFAULT_NAME: base} | {name: base | CANDIDATES[name] for name in args.only}
    with tempfile.TemporaryDirectory() as tmp:
        record = measure(configs, args.size, args.rounds, args.threads, Path(tmp))
    machine = (f"{describe(current_cpu())}, {args.threads} threads, torch {torch.__version__}, "
               f"load average {os.getloadavg()[0]:.1f} at the end")
    width, height = args.size
    print(f"{args.checkpoint} and its students at {width}x{height}, batch 1, random weights, "
          f"{args.rounds} rounds; {machine}\n")
    print(table(record))
    out = {"checkpoint": str(args.checkpoint), "size": [width, height], "rounds": args.rounds,
           "machine": machine, "candidates": {n: CANDIDATES[n] for n in args.only},
           "results": record}
    write_text_atomic(args.out, json.dumps(out, indent=2) + "\n")
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
