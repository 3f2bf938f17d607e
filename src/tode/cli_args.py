"""What every ``tode`` command line shares: its exit codes and the parsers of its argument
forms (``WxH``, ``KIND:ROOT[:SPLIT]``, ``KEY=VALUE``, ``i/N``).

No torch here (nor YAML until a value is parsed), so ``tode --help`` and each command's
``--help`` stay fast. Every parser raises :class:`~tode.errors.InputError` with one line
that names the flag and the text it was given.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from tode.data.kinds import ON_ERROR_CHOICES
from tode.errors import InputError

#: the exit codes of every ``tode`` command (docs: the interface's "Exit codes")
EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_BAD_INPUT = 2
#: interrupted by Ctrl-C (128 + SIGINT, the shell's convention)
EXIT_INTERRUPTED = 130

#: older spellings of ``--on-error`` values, still accepted with a note -> what they mean
ON_ERROR_ALIASES = {"fail": "raise"}

#: the flag of a dataset option (``KEY=VALUE``, the reader's keyword arguments) in every
#: command that opens a dataset (``tode eval``, ``tode data check``), then its short form
#: and the older spelling of ``tode data check``, both still read
DATASET_OPTION_FLAG = "--dataset-option"
DATASET_OPTION_ALIASES = ("-o", "--option")

SIZE_SEPARATOR = "x"
SPEC_SEPARATOR = ":"
KEY_VALUE_SEPARATOR = "="


def parse_size(text: str, flag: str = "--size") -> tuple[int, int]:
    """``"320x240"`` -> (width, height) in pixels, both positive integers."""
    width, sep, height = text.lower().partition(SIZE_SEPARATOR)
    if not sep or not width.isdigit() or not height.isdigit() or not int(width) or not int(height):
        raise InputError(f"{flag} {text!r}: expected WIDTHxHEIGHT in positive pixels, "
                         "e.g. 320x240")
    return int(width), int(height)


#: the form of ``--shard`` (``tode synth``, ``tode complete --folder``): share i of N
SHARD_SEPARATOR = "/"
SHARD_METAVAR = "i/N"


def parse_shard(text: str) -> tuple[int, int]:
    """``"i/N"`` -> (i, N), 0 <= i < N: share i (0-based) of N, e.g. one task of a job
    array; anything else is an argparse usage error (an ``argparse`` ``type=``)."""
    try:
        i, n = (int(x) for x in text.split(SHARD_SEPARATOR))
    except ValueError:
        raise argparse.ArgumentTypeError(f"shard must look like i/N (e.g. 0/4), got {text!r}"
                                         ) from None
    if n < 1 or not 0 <= i < n:
        raise argparse.ArgumentTypeError(f"shard {text!r}: need 0 <= i < N")
    return i, n


def parse_dataset_spec(text: str, flag: str = "--dataset") -> tuple[str, Path, str | None]:
    """``"KIND:ROOT[:SPLIT]"`` -> (kind, root, split or None); the kind must be registered
    (:mod:`tode.data.kinds`).

    The part after the last colon is the split unless it holds a ``/`` or the whole
    ``ROOT:SPLIT`` is an existing folder, so a root may hold colons (``folder:/a:b/c``); a
    trailing colon means no split.
    """
    from tode.data.kinds import kind_names

    kind, sep, rest = text.partition(SPEC_SEPARATOR)
    if not sep or not kind or not rest:
        raise InputError(f"{flag} {text!r}: expected KIND:ROOT[:SPLIT], e.g. "
                         f"transcg:/data/transcg:test (kinds: {', '.join(kind_names())})")
    if kind not in kind_names():
        raise InputError(f"{flag} {text!r}: unknown dataset kind {kind!r} "
                         f"(choose from {', '.join(kind_names())})")
    root, sep, split = rest.rpartition(SPEC_SEPARATOR)
    if sep and root and "/" not in split and not Path(rest).is_dir():
        return kind, Path(root), split or None
    return kind, Path(rest), None


def parse_key_value(text: str, flag: str, example: str = "camera=d435",
                    yaml_value: bool = True) -> tuple[str, Any]:
    """``"KEY=VALUE"`` -> (key, value), the value parsed as YAML (``3`` -> 3, ``[1, 2]``
    -> [1, 2], nothing -> None), or kept as the text when ``yaml_value`` is
    False (paths). ``example`` shows the form in the error."""
    key, sep, value = text.partition(KEY_VALUE_SEPARATOR)
    if not sep or not key:
        raise InputError(f"{flag} {text!r}: expected KEY=VALUE, e.g. {example}")
    if not yaml_value:
        return key, value
    import yaml

    try:
        return key, yaml.safe_load(value)
    except yaml.YAMLError as err:
        first = str(err).strip().splitlines()[0]
        raise InputError(f"{flag} {text!r}: the value is not valid YAML ({first})") from err


def parse_on_error(text: str, flag: str = "--on-error") -> str:
    """An ``--on-error`` value -> one of :data:`~tode.data.kinds.ON_ERROR_CHOICES`
    (``raise``: stop at the first bad frame; ``skip``: note it and go on), the vocabulary
    of the datasets' ``on_error`` option and ``data.on_error`` in configs. An old spelling
    (:data:`ON_ERROR_ALIASES`) is accepted with a one-line note on stderr; anything else is
    an argparse usage error."""
    if text in ON_ERROR_ALIASES:
        new = ON_ERROR_ALIASES[text]
        print(f"note: {flag} {text} is deprecated; use {flag} {new}", file=sys.stderr)
        return new
    if text not in ON_ERROR_CHOICES:
        raise argparse.ArgumentTypeError(f"{text!r}: choose from {', '.join(ON_ERROR_CHOICES)}")
    return text


def add_dataset_option_argument(parser: argparse.ArgumentParser) -> None:
    """Add :data:`DATASET_OPTION_FLAG` (and its aliases) to ``parser``, repeatable, into
    ``args.dataset_option``; :func:`parse_dataset_options` reads what it collected."""
    parser.add_argument(DATASET_OPTION_FLAG, *DATASET_OPTION_ALIASES, dest="dataset_option",
                        action="append", default=[], metavar="KEY=VALUE",
                        help="a dataset option (YAML value), e.g. camera=d435; repeatable "
                             "(docs/data.md lists them)")


def parse_dataset_options(texts: list[str]) -> dict[str, Any]:
    """The ``KEY=VALUE`` texts of :data:`DATASET_OPTION_FLAG` -> the reader's keyword
    arguments (values parsed as YAML)."""
    return dict(parse_key_value(text, DATASET_OPTION_FLAG) for text in texts)
