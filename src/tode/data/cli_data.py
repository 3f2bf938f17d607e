"""``tode data``: dataset tools. ``tode data check KIND:ROOT[:SPLIT]`` validates a folder.

Imports stay light at module level so ``tode --help`` is fast.
"""

from __future__ import annotations

import argparse

from tode.cli_args import (
    EXIT_BAD_INPUT,
    EXIT_OK,
    add_dataset_option_argument,
    parse_dataset_options,
)
from tode.data.kinds import kind_names


def build_parser() -> argparse.ArgumentParser:
    """The ``tode data`` argument parser."""
    parser = argparse.ArgumentParser(prog="tode data", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    check = commands.add_parser(
        "check", help="read every frame of a dataset; report counts, problems, statistics",
        description=f"Read every frame of KIND:ROOT[:SPLIT] (kinds: {', '.join(kind_names())}"
                    "); without a split, of every split the kind has there. Exit 0 when "
                    "clean, 2 when a file is missing or unreadable or no frame was found.")
    check.add_argument("spec", help="KIND:ROOT[:SPLIT], e.g. transcg:/data/transcg:test")
    add_dataset_option_argument(check)
    check.add_argument("--limit", type=int, default=None, metavar="N",
                       help="read only the first N frames of each split")
    check.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return parser


def main(argv: list[str]) -> int:
    """Entry point of ``tode data``; returns the exit code."""
    args = build_parser().parse_args(argv)
    from tode.data.check import check_dataset

    report = check_dataset(args.spec, parse_dataset_options(args.dataset_option),
                           limit=args.limit, progress=not args.no_progress)
    print(report.format())
    return EXIT_OK if report.clean else EXIT_BAD_INPUT
