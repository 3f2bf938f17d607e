"""``tode data``: dataset tools; ``tode data check --dataset KIND:ROOT[:SPLIT]`` checks one.

Imports stay light at module level so ``tode --help`` is fast.
"""

from __future__ import annotations

import argparse

from tode.cli_args import (
    DATASET_FLAG,
    DATASET_METAVAR,
    EXIT_BAD_INPUT,
    EXIT_OK,
    add_dataset_argument,
    add_dataset_option_argument,
    add_limit_argument,
    add_no_progress_argument,
    parse_dataset_options,
    warn_deprecated,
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
    which = check.add_mutually_exclusive_group(required=True)
    add_dataset_argument(which, "the dataset to check, e.g. transcg:/data/transcg:test",
                         required=False)
    # the older form: the spec as the first argument
    which.add_argument("spec", nargs="?", default=None, help=argparse.SUPPRESS)
    add_dataset_option_argument(check)
    add_limit_argument(check, "read only the first N frames of each split")
    add_no_progress_argument(check)
    return parser


def main(argv: list[str]) -> int:
    """Entry point of ``tode data``; returns the exit code."""
    args = build_parser().parse_args(argv)
    if args.spec is not None:
        warn_deprecated("tode data check", f"the positional {DATASET_METAVAR}",
                        f"{DATASET_FLAG} {DATASET_METAVAR}")
    from tode.data.check import check_dataset

    report = check_dataset(args.dataset or args.spec,
                           parse_dataset_options(args.dataset_option),
                           limit=args.limit, progress=not args.no_progress)
    print(report.format())
    return EXIT_OK if report.clean else EXIT_BAD_INPUT
