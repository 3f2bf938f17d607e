"""Our ONNX files' interface: input and output names and the metadata keys, written by
:mod:`tode.deploy.export` and read by the ONNX runners (:mod:`tode.deploy.runners`).

Inputs ``rgb`` (N,3,H,W) float32 in [0, 1] and ``depth`` (N,1,H,W) float32 metres (0 =
missing); output ``depth_completed`` (N,1,H,W) metres (an ONNX graph cannot give its output
the name of an input). Metadata: ``tode.model`` (the network's config, JSON), ``tode.data``
(the preprocessing: size in pixels, depth range in metres, colour resizing; JSON) and
``tode.version``. No torch import.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from tode.errors import InputError

ONNX_INPUTS = ("rgb", "depth")
#: name of the ONNX output; an ONNX graph cannot reuse its input name "depth"
ONNX_OUTPUT = "depth_completed"
META_MODEL = "tode.model"
META_DATA = "tode.data"
META_VERSION = "tode.version"


def onnx_metadata(model_config: Mapping[str, Any], data: Mapping[str, Any],
                  size: tuple[int, int]) -> dict[str, str]:
    """The metadata entries of an export at ``size`` (width, height) pixels: the model
    config and the checkpoint's ``data`` with that size."""
    from tode import __version__

    return {META_MODEL: json.dumps(dict(model_config)),
            META_DATA: json.dumps({**data, "size": list(size)}),
            META_VERSION: __version__}


def read_onnx_info(path: Path, input_names: Sequence[str], metadata: Mapping[str, str]
                   ) -> tuple[dict[str, Any], dict[str, Any]]:
    """(model config, data) from an ONNX file's input names and metadata entries (as its
    engine read them); InputError naming ``path`` when the inputs are not ours."""
    names = tuple(input_names)
    if names != ONNX_INPUTS:
        raise InputError(f"{path}: ONNX inputs are {names}, expected {ONNX_INPUTS}")
    return json.loads(metadata.get(META_MODEL, "{}")), json.loads(metadata.get(META_DATA, "{}"))
