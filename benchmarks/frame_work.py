"""The work outside the network for one frame, step by step (issue #34, item 3).

    python benchmarks/frame_work.py [--size 640x480] [--calls 60] [--write]

The D435 capture of ``../shared/real`` resized to ``--size`` (colour by area averaging,
depth by nearest neighbour), one recorded output of the bundled default model at its
network size (the network itself is not timed: ``benchmarks/speed.py`` times it), then
each step of ``DepthCompleter``'s path timed on its own, in one process, ``--calls``
calls each after one untimed call: the minimum and the median wall time in milliseconds.
The steps are the functions the completer calls (``tode.deploy.completer``,
``tode.deploy.upsample``, ``tode.deploy.policies``), with ``_finish`` (all of them for one
frame, the Completion included) under each policy. ``--write`` puts the table into
BENCHMARKS.md (section ``frame_work``) and the figures into
``benchmarks/results/frame_work.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from collections.abc import Callable

import cv2
import numpy as np
from bench_report import ROOT, command_line, machine_line, update_section
from pretrained import D435, MM_PER_M, REAL

from tode.cli_args import parse_size
from tode.data.io import read_depth_png_units, read_rgb
from tode.deploy import DepthCompleter
from tode.deploy import completer as completer_module
from tode.deploy.policies import AUTO_THRESHOLD, POLICIES, auto_weight, complete_by_policy
from tode.deploy.upsample import Upsampler
from tode.fileio import write_text_atomic

RESULTS = ROOT / "benchmarks" / "results" / "frame_work.json"
DEFAULT_CALLS = 60


def timed(step: Callable[[], object], calls: int) -> tuple[float, float]:
    """(minimum, median) wall time of ``step`` in milliseconds over ``calls`` calls, after
    one untimed call."""
    step()
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        step()
        times.append((time.perf_counter() - start) * 1e3)
    return min(times), statistics.median(times)


def frame(size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The real D435 capture at ``size`` (W, H): colour (H,W,3) uint8 and depth (H,W)
    uint16 millimetres."""
    folder = REAL / D435
    rgb = cv2.resize(read_rgb(folder / "rgb.png"), size, interpolation=cv2.INTER_AREA)
    depth = cv2.resize(read_depth_png_units(folder / "depth.png"), size,
                       interpolation=cv2.INTER_NEAREST)
    return rgb, depth


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="640x480", help="capture size WxH")
    parser.add_argument("--calls", type=int, default=DEFAULT_CALLS)
    parser.add_argument("--write", action="store_true",
                        help="write BENCHMARKS.md's section and the JSON results")
    args = parser.parse_args(argv)
    size = parse_size(args.size, "--size")
    completer = DepthCompleter.from_pretrained()
    rgb, depth = frame(size)
    prepared = completer.prepare(rgb, depth, depth_scale=MM_PER_M)
    output = completer.runner(prepared.rgb_net[None], prepared.depth_net[None])[0]
    lo, hi = completer.depth_range
    net = np.clip(output[0], lo, hi).astype(np.float32)
    logit = output[1].astype(np.float32)
    upsampler = Upsampler(completer.upsample, prepared.rgb, net.shape)
    logit_full = upsampler(logit)
    probability = completer_module._sigmoid(logit_full)
    weight = auto_weight(probability)
    depth_full = np.clip(upsampler.depth(net), lo, hi)
    raw = prepared.raw
    raw_valid = raw > 0
    # the mask policy fill-mask is given: the network's own, thresholded
    with_mask = dataclasses.replace(prepared, mask=probability >= AUTO_THRESHOLD)
    steps: dict[str, Callable[[], object]] = {
        "checks and resizing to the network (`prepare_metres`)":
            lambda: completer.prepare_metres(rgb, raw),
        "guided filter set up for the frame's colour (`Upsampler`)":
            lambda: Upsampler(completer.upsample, prepared.rgb, net.shape),
        "logit upsampled (guided, everywhere)": lambda: upsampler(logit),
        "sigmoid at the capture's size": lambda: completer_module._sigmoid(logit_full),
        "depth upsampled (guided near its steps)": lambda: upsampler.depth(net),
        "`auto`'s weight from the probability": lambda: auto_weight(probability),
        "policy `auto`: weight and blend": lambda: complete_by_policy(
            "auto", depth_full, raw, None, raw_valid, probability, completer.depth_range,
            weight),
    }
    for policy in POLICIES:
        steps[f"all of `_finish`, policy `{policy}`"] = (
            lambda policy=policy: completer._finish(
                output, with_mask if policy == "fill-mask" else prepared, policy))
    rows = {}
    for name, step in steps.items():
        rows[name] = timed(step, args.calls)
        print(f"{name}: min {rows[name][0]:.2f} ms, median {rows[name][1]:.2f} ms",
              file=sys.stderr, flush=True)
    table = "\n".join([
        f"Machine: {machine_line()}. Command: `{command_line()}`. Model: "
        f"`{completer.mode}` mode of the bundled default; frame: the real D435 capture at "
        f"{size[0]}x{size[1]} (`fill-mask` given the network's own mask, thresholded); "
        f"milliseconds of wall time over {args.calls} calls of each step alone.", "",
        "| step | min (ms) | median (ms) |", "|---|---:|---:|",
        *[f"| {name} | {low:.2f} | {mid:.2f} |" for name, (low, mid) in rows.items()]])
    print(table)
    if args.write:
        update_section("frame_work", "## The work outside the network "
                       "(`benchmarks/frame_work.py`)\n\n" + table)
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(RESULTS, json.dumps(
            {"command": command_line(), "machine": machine_line(), "size": size,
             "steps_ms": {k: {"min": v[0], "median": v[1]} for k, v in rows.items()}},
            indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
