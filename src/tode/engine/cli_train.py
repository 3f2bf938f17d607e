"""``tode train --config CFG [--set KEY=VALUE ...] [--root NAME=PATH ...] [--resume auto|PATH]``."""

from __future__ import annotations

import argparse
import sys

from tode.cli_args import (
    EXIT_INTERNAL,
    EXIT_OK,
    add_no_progress_argument,
    add_renamed_argument,
)

#: how the done line names each ``trainer.monitor`` score
SCORE_NAMES = {"val/rmse": "val masked RMSE (m)", "val/mask_iou": "val mask IoU",
               "val/mask_ap": "val mask average precision"}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tode train``."""
    parser = argparse.ArgumentParser(
        prog="tode train", description="Train a depth-completion model from a YAML config "
        "on Lightning (see docs/training.md).")
    parser.add_argument("--config", required=True, help="YAML config (see configs/)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE",
                        help="override a config key, e.g. --set optim.lr=1e-4 (YAML value)")
    add_renamed_argument(parser, "--root", "--data", dest="roots", action="append", default=[],
                         metavar="NAME=PATH",
                         help="folder of a dataset root the config names (else the "
                              "environment variable TODE_<NAME>_ROOT); repeatable")
    parser.add_argument("--resume", metavar="auto|PATH",
                        help="'auto': continue from <run_dir>/checkpoints/last.ckpt when it "
                             "exists; or a checkpoint path")
    parser.add_argument("--run-dir", help="run folder (overrides run_dir of the config)")
    add_no_progress_argument(parser)
    return parser


def main(argv: list[str]) -> int:
    """Entry point of ``tode train``; returns the exit code."""
    args = build_parser().parse_args(argv)
    from tode.engine.config import load_config, parse_root_args, resolve_roots
    from tode.engine.train import TrainingError, print_rank_zero, train

    overrides = list(args.overrides)
    if args.run_dir:
        overrides.append(f"run_dir={args.run_dir}")
    config = load_config(args.config, overrides)
    roots = resolve_roots(config, parse_root_args(args.roots))
    try:
        result = train(config, roots, resume=args.resume, progress=not args.no_progress)
    except TrainingError as err:
        print(f"tode train: error: {err}", file=sys.stderr)
        return EXIT_INTERNAL
    best = (f"{result.best_checkpoint} ({SCORE_NAMES[result.monitor]} {result.best_score:.4f}, "
            f"protocol {config.eval.protocol})" if result.best_checkpoint else "none")
    print_rank_zero(f"done: epoch {result.epoch}, global step {result.global_step}\n"
                    f"  last checkpoint: {result.last_checkpoint}\n  best checkpoint: {best}\n"
                    f"  logs: {result.run_dir / 'tensorboard'} (tensorboard --logdir), "
                    f"{result.run_dir / 'csv'}")
    return EXIT_OK
