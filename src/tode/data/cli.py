"""``tode data``: dataset tools. ``tode data check KIND:ROOT[:SPLIT]`` validates a folder.

Imports stay light at module level so ``tode --help`` is fast.
"""

from __future__ import annotations

import argparse
from typing import Any

from tode.errors import InputError

EXIT_OK = 0
EXIT_BAD_INPUT = 2


def _parse_option(text: str) -> tuple[str, Any]:
    import yaml

    key, sep, value = text.partition("=")
    if not sep or not key:
        raise InputError(f"option {text!r} must be KEY=VALUE")
    try:
        parsed = yaml.safe_load(value)
    except yaml.YAMLError as err:
        raise InputError(f"option {text!r}: cannot parse the value ({err})") from err
    if isinstance(parsed, list):
        parsed = tuple(parsed)
    return key, parsed


def build_parser() -> argparse.ArgumentParser:
    """The ``tode data`` argument parser."""
    parser = argparse.ArgumentParser(prog="tode data", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    check = commands.add_parser(
        "check", help="read every frame of a dataset; report counts, problems, statistics",
        description="Read every frame of KIND:ROOT[:SPLIT] (kinds: cleargrasp-synthetic, "
                    "cleargrasp-real, omniverse, transcg, folder). Exit 0 when clean, 2 "
                    "when a file is missing or unreadable or no frame was found.")
    check.add_argument("spec", help="KIND:ROOT[:SPLIT], e.g. transcg:/data/transcg:test")
    check.add_argument("-o", "--option", action="append", default=[], metavar="KEY=VALUE",
                       help="a dataset option (YAML value), e.g. -o camera=d435; repeatable")
    check.add_argument("--limit", type=int, default=None, metavar="N",
                       help="read only the first N frames of each split")
    check.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return parser


def main(argv: list[str]) -> int:
    """Entry point of ``tode data``; returns the exit code."""
    args = build_parser().parse_args(argv)
    from tode.data.check import check_dataset

    options = dict(_parse_option(text) for text in args.option)
    report = check_dataset(args.spec, options, limit=args.limit, progress=not args.no_progress)
    print(report.format())
    return EXIT_OK if report.clean else EXIT_BAD_INPUT
