"""Networks: TODE-Trans, the baselines, and checkpoint import/export.

The registry (:mod:`tode.models.registry`) imports every built-in network the first time a
model is listed or built; the names below are imported on first use (module
``__getattr__``), so importing this package (``tode convert --help``) does not import torch.
"""

from __future__ import annotations

import importlib
from typing import Any

#: public name -> the module defining it, imported when the name is first read
_LAZY = {
    "build_model": "tode.models.registry",
    "list_models": "tode.models.registry",
    "model_options": "tode.models.registry",
    "register_model": "tode.models.registry",
    "load_checkpoint": "tode.models.checkpoint",
    "load_official_checkpoint": "tode.models.checkpoint",
    "save_checkpoint": "tode.models.checkpoint",
    "split_output": "tode.models.common",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'tode.models' has no attribute {name!r}")


__all__ = sorted(_LAZY)
