"""Deployment: complete users' captures and export networks (docs/inference.md).

Modules:

- :mod:`tode.deploy.completer`: :class:`DepthCompleter` and :class:`Completion`;
- :mod:`tode.deploy.loop`: the one frame loop of ``tode complete`` and ``tode live``
  (sources, the completer, sinks; the per-stage timer);
- :mod:`tode.deploy.files`: frames read from users' files and completions written to files;
- :mod:`tode.deploy.model_options`: the model flags of those commands and the completer they
  load;
- :mod:`tode.deploy.runners`: the engines (torch, onnxruntime, openvino) behind one
  interface, their registry and precisions;
- :mod:`tode.deploy.modes`: the measured modes per CPU family and this CPU's default;
- :mod:`tode.deploy.cpu`: what this CPU has units for;
- :mod:`tode.deploy.quantize`: the int8 precision (the export quantized);
- :mod:`tode.deploy.cache`: exports and compiled networks kept between runs;
- :mod:`tode.deploy.policies`: what a completion keeps from the raw depth;
- :mod:`tode.deploy.upsample`: enlarging the network's output to the capture's size;
- :mod:`tode.deploy.export`: ONNX / TorchScript export, ``fold_batchnorm``;
- :mod:`tode.deploy.onnx_format`: our ONNX files' interface (inputs, outputs, metadata);
- :mod:`tode.deploy.cli_complete`, :mod:`tode.deploy.cli_export`: ``tode complete`` and
  ``tode export``.

Names are loaded lazily so that importing this package does not import torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from tode.deploy.completer import Completion, DepthCompleter

__all__ = ["Completion", "DepthCompleter"]
#: public name -> the module that defines it
_LAZY = {"Completion": "tode.deploy.completer", "DepthCompleter": "tode.deploy.completer"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'tode.deploy' has no attribute {name!r}")
