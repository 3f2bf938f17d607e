"""What every ``tode`` command line shares: its exit codes, the parsers of its argument
forms (``WxH``, ``KIND:ROOT[:SPLIT]``, ``KEY=VALUE``, ``i/N``) and the one flag of each
concept several commands have (:func:`add_size_argument`, :func:`add_limit_argument`,
:func:`add_no_progress_argument`, :func:`add_dataset_argument`,
:func:`add_dataset_option_argument`), with the older spellings still read for one release
(:func:`add_alias`, :func:`add_deprecated_argument`: one warning line on stderr naming the
new flag, the same behaviour).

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
#: command that opens a dataset (``tode eval``, ``tode data check``), and its older
#: spellings, still read with a warning
DATASET_OPTION_FLAG = "--dataset-option"
DATASET_OPTION_ALIASES = ("-o", "--option")
#: the flag of the dataset a command reads (``tode eval``, ``tode data check``)
DATASET_FLAG = "--dataset"
DATASET_METAVAR = "KIND:ROOT[:SPLIT]"
#: the flag of an image size, ``WxH`` pixels (``tode synth``, ``eval``, ``export``, ``live``)
SIZE_FLAG = "--size"
SIZE_METAVAR = "WxH"
#: the flag that stops after (or reads at most) N frames
LIMIT_FLAG = "--limit"
#: the flag that hides the progress bar
NO_PROGRESS_FLAG = "--no-progress"
#: the warning an older spelling prints (one line on stderr) before it does what the new
#: flag does
DEPRECATED_WARNING = "{prog}: warning: {old} is deprecated and will be removed; use {new}"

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
    """Add :data:`DATASET_OPTION_FLAG` to ``parser``, repeatable, into
    ``args.dataset_option`` (:data:`DATASET_OPTION_ALIASES` still read, with a warning);
    :func:`parse_dataset_options` reads what it collected."""
    action = parser.add_argument(DATASET_OPTION_FLAG, dest="dataset_option", action="append",
                                 default=[], metavar="KEY=VALUE",
                                 help="a dataset option (YAML value), e.g. camera=d435; "
                                      "repeatable (docs/data.md lists them)")
    for spelling in DATASET_OPTION_ALIASES:
        add_alias(parser, spelling, action)


def parse_dataset_options(texts: list[str]) -> dict[str, Any]:
    """The ``KEY=VALUE`` texts of :data:`DATASET_OPTION_FLAG` -> the reader's keyword
    arguments (values parsed as YAML)."""
    return dict(parse_key_value(text, DATASET_OPTION_FLAG) for text in texts)


def warn_deprecated(prog: str, old: str, new: str) -> None:
    """The one-line warning on stderr of an older spelling ``old`` of ``new``."""
    print(DEPRECATED_WARNING.format(prog=prog, old=old, new=new), file=sys.stderr)


class DeprecatedSpelling(argparse.Action):
    """A flag hidden from ``--help`` that warns (:func:`warn_deprecated`) and then does
    what ``target`` does (an alias), or stores its value into its own ``dest`` (a flag the
    command maps onto the new one itself)."""

    def __init__(self, option_strings: list[str], dest: str, new: str,
                 target: argparse.Action | None = None, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, **kwargs)
        self.new = new
        self.target = target

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        warn_deprecated(parser.prog, option_string or self.dest, self.new)
        if self.target is None:
            setattr(namespace, self.dest, values)
        else:
            self.target(parser, namespace, values, self.new)


def add_alias(container: argparse._ActionsContainer, old: str,
              target: argparse.Action) -> None:
    """Add ``old`` to ``container`` (a parser, group or mutually exclusive group: the one
    ``target`` is in) as an older spelling of ``target`` (what ``add_argument`` returned):
    hidden from ``--help``, the same values and effect, one warning line naming the new
    flag."""
    container.add_argument(old, action=DeprecatedSpelling, new=target.option_strings[0],
                           target=target, dest=target.dest, nargs=target.nargs,
                           const=target.const, type=target.type, choices=target.choices,
                           metavar=target.metavar, default=argparse.SUPPRESS)


def add_renamed_argument(container: argparse._ActionsContainer, new: str, old: str,
                         **kwargs: Any) -> argparse.Action:
    """Add the flag ``new`` (``add_argument`` keyword arguments ``kwargs``) and its older
    spelling ``old`` (:func:`add_alias`); a required one is required as either spelling
    (the two in a required mutually exclusive group)."""
    if kwargs.pop("required", False):
        container = container.add_mutually_exclusive_group(required=True)
    action = container.add_argument(new, **kwargs)
    add_alias(container, old, action)
    return action


def add_deprecated_argument(container: argparse._ActionsContainer, old: str, new: str,
                            **kwargs: Any) -> None:
    """Add the older flag ``old`` (``add_argument`` keyword arguments ``kwargs``; one
    value, default None) whose meaning the command maps onto ``new`` itself (e.g.
    ``--width`` onto ``--size``): hidden from ``--help``, one warning line naming
    ``new``."""
    container.add_argument(old, action=DeprecatedSpelling, new=new, default=None, **kwargs)


def add_size_argument(container: argparse._ActionsContainer, help: str,
                      default: str | None = None) -> argparse.Action:
    """:data:`SIZE_FLAG` ``WxH`` (kept as text, read with :func:`parse_size`)."""
    return container.add_argument(SIZE_FLAG, default=default, metavar=SIZE_METAVAR, help=help)


def add_limit_argument(container: argparse._ActionsContainer, help: str,
                       default: int | None = None,
                       old: tuple[str, ...] = ()) -> argparse.Action:
    """:data:`LIMIT_FLAG` ``N`` (an int into ``args.limit``), and its older spellings
    ``old`` (:func:`add_alias`)."""
    action = container.add_argument(LIMIT_FLAG, type=int, default=default, metavar="N",
                                    help=help)
    for spelling in old:
        add_alias(container, spelling, action)
    return action


def add_no_progress_argument(container: argparse._ActionsContainer,
                             old: tuple[str, ...] = ()) -> argparse.Action:
    """:data:`NO_PROGRESS_FLAG` (into ``args.no_progress``), and its older spellings
    ``old`` (:func:`add_alias`)."""
    action = container.add_argument(NO_PROGRESS_FLAG, action="store_true",
                                    help="hide the progress bar")
    for spelling in old:
        add_alias(container, spelling, action)
    return action


def add_dataset_argument(container: argparse._ActionsContainer, help: str,
                         required: bool = True) -> argparse.Action:
    """:data:`DATASET_FLAG` ``KIND:ROOT[:SPLIT]`` (text, read with
    :func:`parse_dataset_spec`)."""
    return container.add_argument(DATASET_FLAG, required=required, metavar=DATASET_METAVAR,
                                  help=help)
