"""Models bundled with the package: found by name, no download (docs/pretrained.md).

Each bundled model is a safetensors file in this folder (package data), with its network
config and preprocessing in the file's metadata like any checkpoint of ours.
:func:`pretrained_path` turns a name into that file; ``DepthCompleter.from_pretrained``
and ``tode complete`` (without ``--checkpoint``, or with ``--checkpoint NAME``) use it, and
:func:`checkpoint_path` lets ``tode eval --checkpoint`` and ``model.init`` take a name too.
"""

from __future__ import annotations

from pathlib import Path

from tode.errors import InputError

#: name -> file in this folder, and what it is (shown by ``tode complete --help``)
BUNDLED: dict[str, tuple[str, str]] = {
    "tode-synth-160-mask": ("tode-synth-160-mask.safetensors",
                            "the default: tode-synth-160's network unchanged (its depth bit "
                            "for bit) with a transparency head trained on renders of every "
                            "simulated camera (D435, D415, L515, heuristic); policy auto by "
                            "default: the raw depth kept exactly outside the transparent "
                            "objects it finds (docs/pretrained.md)"),
    "tode-synth-160": ("tode-synth-160.safetensors",
                       "TODE-Trans (residual on the hole-filled raw depth), trained only on "
                       "`tode synth` renders at 160x120; no head, policy replace by default"),
}
#: what ``from_pretrained()`` and ``tode complete`` load when no name is given
DEFAULT_PRETRAINED = "tode-synth-160-mask"
FOLDER = Path(__file__).resolve().parent


def list_pretrained() -> list[str]:
    """Names of the bundled models, default first."""
    return sorted(BUNDLED, key=lambda name: (name != DEFAULT_PRETRAINED, name))


def pretrained_path(name: str | None = None) -> Path:
    """The safetensors file of bundled model ``name`` (None: the default); InputError
    naming the bundled names when there is no such model or its file is missing."""
    name = DEFAULT_PRETRAINED if name is None else name
    if name not in BUNDLED:
        raise InputError(f"no bundled model {name!r}; bundled: {', '.join(list_pretrained())}")
    path = FOLDER / BUNDLED[name][0]
    if not path.is_file():
        raise InputError(f"{path}: the bundled model {name!r} is missing from this install "
                         "(reinstall tode)")
    return path


def checkpoint_path(name_or_path: str | Path) -> Path:
    """A checkpoint argument as a file: a bundled model's name (when no file of that name
    exists) is that model's file (:func:`pretrained_path`), anything else the path as
    given (not checked here)."""
    if str(name_or_path) in BUNDLED and not Path(name_or_path).exists():
        return pretrained_path(str(name_or_path))
    return Path(name_or_path)
