"""Dataset readers for ClearGrasp, Omniverse Object, TransCG and users' own captures.

``open_dataset(kind, root, split=None, **options)`` returns a ``torch.utils.data.Dataset``
of items (see :mod:`tode.data.sample`); ``collate`` batches them; ``MixedDataset`` mixes
datasets with sampling weights; :mod:`tode.data.transforms` holds the augmentations.
See docs/data.md.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

from tode.data.base import FrameDataset
from tode.data.cleargrasp import ClearGraspReal, ClearGraspSynthetic
from tode.data.folder import Folder
from tode.data.mixed import MixedDataset
from tode.data.omniverse import Omniverse
from tode.data.preprocess import DEFAULT_DEPTH_RANGE, RGB_RESIZES
from tode.data.sample import TENSOR_KEYS, Item, RawFrame, collate
from tode.data.transcg import TransCG
from tode.errors import InputError

#: kind name -> reader class
KINDS: dict[str, type[FrameDataset]] = {
    "cleargrasp-synthetic": ClearGraspSynthetic,
    "cleargrasp-real": ClearGraspReal,
    "omniverse": Omniverse,
    "transcg": TransCG,
    "folder": Folder,
}
#: options every kind takes (see FrameDataset)
COMMON_OPTIONS = ("size", "depth_range", "rgb_resize", "transform", "on_error")


def kind_options(kind: str) -> tuple[str, ...]:
    """Names of the options ``kind`` accepts: the common ones, then its own."""
    cls = _reader(kind)
    own = [name for name, p in inspect.signature(cls.__init__).parameters.items()
           if p.kind is inspect.Parameter.KEYWORD_ONLY]
    return (*COMMON_OPTIONS, *own)


def _reader(kind: str) -> type[FrameDataset]:
    if kind not in KINDS:
        raise InputError(f"unknown dataset kind {kind!r} (choose from {', '.join(KINDS)})")
    return KINDS[kind]


def open_dataset(kind: str, root: str | Path, split: str | None = None,
                 **options: Any) -> FrameDataset:
    """Open a dataset folder as a ``torch.utils.data.Dataset`` of items.

    Args:
        kind: ``cleargrasp-synthetic``, ``cleargrasp-real``, ``omniverse``, ``transcg`` or
            ``folder``.
        root: the dataset folder (see docs/data.md for each kind's layout).
        split: ``omniverse``: ``train``/``val``; ``transcg``: any split list of its
            metadata.json (``train``, ``test``, ...); None = everything.
        options: common ``size=(width, height)`` (None = native), ``depth_range=(lo, hi)``
            metres (default (0, 10); None = keep all finite), ``rgb_resize``
            (``"bilinear"``, the authors' loaders, or ``"area"``, the default; see
            :mod:`tode.data.preprocess`), ``transform`` (callable on items), ``on_error``
            (``"raise"`` or ``"skip"``), plus the kind's own (for
            example ``camera``, ``mask_policy``, ``depth_scale``).

    Raises:
        InputError: missing or empty root, unknown kind or option, bad files.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: dataset root does not exist or is not a folder")
    if next(root.iterdir(), None) is None:
        raise InputError(f"{root}: dataset root is empty")
    cls = _reader(kind)
    known = kind_options(kind)
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise InputError(f"unknown option(s) {', '.join(unknown)} for dataset kind {kind!r} "
                         f"(known: {', '.join(known)})")
    return cls(root, split, **options)


__all__ = [
    "DEFAULT_DEPTH_RANGE",
    "KINDS",
    "RGB_RESIZES",
    "TENSOR_KEYS",
    "ClearGraspReal",
    "ClearGraspSynthetic",
    "Folder",
    "FrameDataset",
    "Item",
    "MixedDataset",
    "Omniverse",
    "RawFrame",
    "TransCG",
    "collate",
    "kind_options",
    "open_dataset",
]
