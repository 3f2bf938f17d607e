"""``tode demo [--quick] [--out DIR] [--data-dir DIR] [--total-frames N] [--epochs E]``: the main
job on the embedded default (:mod:`tode.engine.demo` holds what it runs)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from tode.cli_args import EXIT_OK, add_no_progress_argument, add_renamed_argument
from tode.deploy.cache import CACHE_ENV
from tode.engine.demo import (
    DEFAULT_OUT,
    FULL,
    MIN_SCENES,
    PROTOCOL,
    QUICK,
    SYNTH_ROOT,
    TEST_SPLIT,
    TRAIN_SPLIT,
    VAL_SPLIT,
    cache_dir,
    demo_config,
    evaluate_demo,
    render_set,
    verdict_lines,
    write_outputs,
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tode demo``."""
    parser = argparse.ArgumentParser(
        prog="tode demo", description="Render a small synthetic set, train TODE-Trans on "
        "the CPU, evaluate it against raw depth and inpainting, and write a report.")
    parser.add_argument("--out", default=DEFAULT_OUT, help=f"output folder ({DEFAULT_OUT})")
    parser.add_argument("--data-dir", help="rendered-set folder (default: a folder in "
                        f"${CACHE_ENV}, else $XDG_CACHE_HOME/tode, else ~/.cache/tode, reused "
                        "by the next run)")
    parser.add_argument("--quick", action="store_true",
                        help="tiny run in seconds (checks the pipeline; the model is untrained)")
    add_renamed_argument(parser, "--total-frames", "--frames", type=int, metavar="N",
                         help="frames to render (the whole synthetic set)")
    parser.add_argument("--epochs", type=int, help="training epochs")
    parser.add_argument("--seed", type=int, default=0)
    add_no_progress_argument(parser)
    return parser


def main(argv: list[str]) -> int:
    """Entry point of ``tode demo``; returns the exit code."""
    args = build_parser().parse_args(argv)
    from dataclasses import replace

    from tode.errors import InputError

    budget = QUICK if args.quick else FULL
    if args.total_frames is not None:
        if args.total_frames < MIN_SCENES * budget.views_per_scene:
            raise InputError(f"--total-frames must be at least "
                             f"{MIN_SCENES * budget.views_per_scene} ({MIN_SCENES} scenes, so "
                             f"every split has one), got {args.total_frames}")
        budget = replace(budget, frames=args.total_frames)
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
    rendered = render_set(data_dir, budget, args.seed, progress)
    timings["render_s"] = time.monotonic() - t0
    print(f"      {rendered['frames_rendered']} rendered, {rendered['frames_skipped']} reused; "
          f"splits {rendered['samples']}", flush=True)
    if any(rendered["samples"].get(s, 0) == 0 for s in (TRAIN_SPLIT, VAL_SPLIT, TEST_SPLIT)):
        raise InputError(f"{data_dir}: the rendered set lacks a {TRAIN_SPLIT}, {VAL_SPLIT} or "
                         f"{TEST_SPLIT} frame ({rendered['samples']}); render more --total-frames")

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
    summaries, samples, results = evaluate_demo(checkpoint, data_dir, budget, progress)
    timings["eval_s"] = time.monotonic() - t0

    print(f"[4/4] writing {out}", flush=True)
    timings["total_s"] = time.monotonic() - started
    written = write_outputs(out, checkpoint, summaries, samples, results, budget, timings,
                            data_dir)
    from tode.engine.evaluate import format_table

    print(format_table(summaries, PROTOCOL))
    for line in verdict_lines(summaries):
        print(line)
    print(f"{timings['total_s']:.0f} s in all")
    for path in written:
        print(f"  {path}")
    return EXIT_OK
