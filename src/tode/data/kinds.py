"""The dataset kinds: one registry that ``open_dataset``, ``tode data check`` and the
training config all read, so no code branches on a kind's name.

A kind is a name, its reader (a :class:`~tode.data.base.FrameDataset` subclass) and how to
list its splits at a root. The built-in kinds are registered below by reference
(``"module:attribute"``), imported on first use, so listing or checking kind names does not
import torch; :func:`register_kind` also takes the objects themselves.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tode.errors import InputError

if TYPE_CHECKING:
    from tode.data.base import FrameDataset

#: ``splits(root)`` -> the split names a kind has at ``root``
SplitLister = Callable[[Path], list[str]]
#: options every kind takes (see :class:`~tode.data.base.FrameDataset`)
COMMON_OPTIONS = ("preprocessing", "size", "depth_range", "rgb_resize", "limit_gt", "transform",
                  "raw_transform", "on_error")
#: values of the common ``on_error`` option: a bad frame raises, or is logged and skipped
ON_ERROR_CHOICES = ("raise", "skip")
REFERENCE_SEPARATOR = ":"


def _resolve(reference: Any) -> Any:
    """``"package.module:attribute"`` -> that attribute (imported now); anything else as is."""
    if not isinstance(reference, str):
        return reference
    module, _, attribute = reference.partition(REFERENCE_SEPARATOR)
    return getattr(importlib.import_module(module), attribute)


@dataclass(frozen=True)
class DatasetKind:
    """A registered dataset kind.

    Attributes:
        name: the kind's name (``transcg``), as configs and ``KIND:ROOT[:SPLIT]`` write it.
        reader: its reader class, or ``"module:Class"`` naming it.
        splits: ``splits(root) -> list[str]`` (or ``"module:function"`` naming it) giving the
            splits the kind has at a root; None when the kind has no splits (its root is
            one split's folder).
    """

    name: str
    reader: type[FrameDataset] | str
    splits: SplitLister | str | None = None

    def reader_class(self) -> type[FrameDataset]:
        """The reader class (imports its module)."""
        return _resolve(self.reader)

    def splits_at(self, root: str | Path) -> list[str] | None:
        """The split names the kind has at ``root``; None when the kind has no splits.
        InputError when the root's split list cannot be read."""
        if self.splits is None:
            return None
        return list(_resolve(self.splits)(Path(root)))

    def options(self) -> tuple[str, ...]:
        """Names of the options the kind accepts: the common ones, then its reader's own
        keyword-only arguments."""
        own = [name for name, p in inspect.signature(self.reader_class().__init__)
               .parameters.items() if p.kind is inspect.Parameter.KEYWORD_ONLY]
        return (*COMMON_OPTIONS, *own)


_REGISTRY: dict[str, DatasetKind] = {}


def register_kind(name: str, reader: type[FrameDataset] | str,
                  splits: SplitLister | str | None = None) -> DatasetKind:
    """Register dataset kind ``name`` read by ``reader``, with its ``splits`` lister (None:
    no splits); ValueError when the name is taken. Returns the registered kind."""
    if name in _REGISTRY:
        raise ValueError(f"dataset kind {name!r} is already registered")
    _REGISTRY[name] = kind = DatasetKind(name, reader, splits)
    return kind


def kind_names() -> tuple[str, ...]:
    """Names of the registered kinds, in registration order."""
    return tuple(_REGISTRY)


def get_kind(name: str) -> DatasetKind:
    """The registered kind ``name``; InputError listing the kinds otherwise."""
    if name not in _REGISTRY:
        raise InputError(f"unknown dataset kind {name!r} (choose from "
                         f"{', '.join(_REGISTRY)})")
    return _REGISTRY[name]


def kind_options(kind: str) -> tuple[str, ...]:
    """Names of the options ``kind`` accepts: the common ones, then its own."""
    return get_kind(kind).options()


def open_dataset(kind: str, root: str | Path, split: str | None = None,
                 **options: Any) -> FrameDataset:
    """Open a dataset folder as a ``torch.utils.data.Dataset`` of items.

    Args:
        kind: a registered kind (:func:`kind_names`): ``cleargrasp-synthetic``,
            ``cleargrasp-real``, ``omniverse``, ``transcg`` or ``folder``.
        root: the dataset folder (see docs/data.md for each kind's layout).
        split: one of the kind's splits (:meth:`DatasetKind.splits_at`): ``omniverse``
            ``train``/``val``; ``transcg`` any split list of its metadata.json (``train``,
            ``test``, ...); None = everything.
        options: common ``preprocessing`` (a :class:`~tode.data.preprocess.Preprocessing`,
            e.g. a network's ``model.preprocessing``), or instead of it ``size=(width,
            height)`` (None = native), ``depth_range=(lo, hi)`` metres (default (0, 10);
            None = keep all finite) and ``rgb_resize`` (``"bilinear"``, the authors'
            loaders, or ``"area"``, the default; see :mod:`tode.data.preprocess`);
            ``limit_gt`` (default True: GT outside the depth range is 0 too; False for
            evaluation, where the protocol decides), ``transform`` (callable on items),
            ``raw_transform`` (callable on each decoded frame before the resize, e.g.
            :class:`~tode.data.transforms.RandomZoom`),
            ``on_error`` (one of :data:`ON_ERROR_CHOICES`), plus the kind's own (for
            example ``camera``, ``mask_policy``, ``depth_scale``).

    Raises:
        InputError: missing or empty root, unknown kind or option, bad files.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: dataset root does not exist or is not a folder")
    if next(root.iterdir(), None) is None:
        raise InputError(f"{root}: dataset root is empty")
    registered = get_kind(kind)
    known = registered.options()
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise InputError(f"unknown option(s) {', '.join(unknown)} for dataset kind {kind!r} "
                         f"(known: {', '.join(known)})")
    return registered.reader_class()(root, split, **options)


register_kind("cleargrasp-synthetic", "tode.data.cleargrasp:ClearGraspSynthetic")
register_kind("cleargrasp-real", "tode.data.cleargrasp:ClearGraspReal")
register_kind("omniverse", "tode.data.omniverse:Omniverse",
              splits="tode.data.omniverse:available_splits")
register_kind("transcg", "tode.data.transcg:TransCG", splits="tode.data.transcg:available_splits")
register_kind("folder", "tode.data.folder:Folder")
