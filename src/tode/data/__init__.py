"""Dataset readers for ClearGrasp, Omniverse Object, TransCG and users' own captures.

``open_dataset(kind, root, split=None, **options)`` returns a ``torch.utils.data.Dataset``
of items (see :mod:`tode.data.sample`); the kinds are registered in :mod:`tode.data.kinds`;
``collate`` batches items; ``MixedDataset`` mixes datasets with sampling weights;
:mod:`tode.data.transforms` holds the augmentations. See docs/data.md.

The readers are imported on first use (module ``__getattr__``), so importing this package
or :mod:`tode.data.kinds` does not import torch.
"""

from __future__ import annotations

import importlib
from typing import Any

from tode.data.kinds import (
    COMMON_OPTIONS,
    get_kind,
    kind_names,
    kind_options,
    open_dataset,
    register_kind,
)

#: public name -> the module defining it, imported when the name is first read
_LAZY = {
    "DEFAULT_DEPTH_RANGE": "tode.data.preprocess",
    "Preprocessing": "tode.data.preprocess",
    "RGB_RESIZES": "tode.data.preprocess",
    "TENSOR_KEYS": "tode.data.sample",
    "Item": "tode.data.sample",
    "RawFrame": "tode.data.sample",
    "collate": "tode.data.sample",
    "FrameDataset": "tode.data.base",
    "MixedDataset": "tode.data.mixed",
    "ClearGraspReal": "tode.data.cleargrasp",
    "ClearGraspSynthetic": "tode.data.cleargrasp",
    "Folder": "tode.data.folder",
    "Omniverse": "tode.data.omniverse",
    "TransCG": "tode.data.transcg",
}


def __getattr__(name: str) -> Any:
    if name == "KINDS":
        # kind name -> reader class (imports every reader)
        return {kind: get_kind(kind).reader_class() for kind in kind_names()}
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'tode.data' has no attribute {name!r}")


__all__ = ["COMMON_OPTIONS", "KINDS", "get_kind", "kind_names", "kind_options", "open_dataset",
           "register_kind", *_LAZY]
