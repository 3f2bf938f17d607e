"""Our ONNX files' interface: input and output names and the metadata keys, written by
:mod:`tode.deploy.export` and read by the ONNX runners (:mod:`tode.deploy.runners`).

Inputs ``rgb`` (N,3,H,W) float32 in [0, 1] and ``depth`` (N,1,H,W) float32 metres (0 =
missing); output ``depth_completed`` (N,1,H,W) metres (an ONNX graph cannot give its output
the name of an input), and for a network with a mask head a second output
``transparency_logit`` (N,1,H,W), the logit of the probability that a pixel belongs to a
transparent object. Metadata: ``tode.model`` (the network's config, JSON), ``tode.data``
(the network's :class:`~tode.data.preprocess.Preprocessing` at the export's size, as
:meth:`~tode.data.preprocess.Preprocessing.to_dict` writes it: size in pixels, depth range
in metres, colour resizing; JSON) and ``tode.version``, and in a quantized export
(:mod:`tode.deploy.quantize`) ``tode.precision`` = ``int8``. No torch import.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from tode.data.preprocess import Preprocessing
from tode.errors import InputError
from tode.names import META_DATA, META_MODEL, META_VERSION

ONNX_INPUTS = ("rgb", "depth")
#: name of the depth output; an ONNX graph cannot reuse its input name "depth"
ONNX_OUTPUT = "depth_completed"
#: name of the second output of a network with a mask head: the transparency logit
ONNX_MASK_OUTPUT = "transparency_logit"
#: the outputs of an export without / with the mask head, in order
ONNX_OUTPUTS = (ONNX_OUTPUT,)
ONNX_MASK_OUTPUTS = (ONNX_OUTPUT, ONNX_MASK_OUTPUT)
#: version of this interface, part of the cache name of exports (an export made before
#: the mask output existed is not reused)
ONNX_FORMAT_VERSION = 2
#: the compute precision of a quantized export ("int8"); absent in a float export
META_PRECISION = "tode.precision"


@dataclass(frozen=True)
class OnnxInfo:
    """What an ONNX file of ours says about its network: the model config, the
    preprocessing (:meth:`Preprocessing.from_dict` of its record) and whether it has the
    mask output."""

    model_config: dict[str, Any]
    preprocessing: Preprocessing
    mask_head: bool


def onnx_outputs(mask_head: bool) -> tuple[str, ...]:
    """The output names of an export of a network with (``mask_head``) or without the
    transparency head."""
    return ONNX_MASK_OUTPUTS if mask_head else ONNX_OUTPUTS


def onnx_metadata(model_config: Mapping[str, Any], preprocessing: Preprocessing,
                  size: tuple[int, int]) -> dict[str, str]:
    """The metadata entries of an export at ``size`` (width, height) pixels: the model
    config and the network's ``preprocessing`` with that size."""
    from tode import __version__

    return {META_MODEL: json.dumps(dict(model_config)),
            META_DATA: json.dumps(replace(preprocessing, size=size).to_dict()),
            META_VERSION: __version__}


def read_onnx_info(path: Path, input_names: Sequence[str], output_names: Sequence[str],
                   metadata: Mapping[str, str]) -> OnnxInfo:
    """The :class:`OnnxInfo` of an ONNX file from its input and output names and metadata
    entries (as its engine read them); InputError naming ``path`` when the inputs or the
    outputs are not ours."""
    names = tuple(input_names)
    if names != ONNX_INPUTS:
        raise InputError(f"{path}: ONNX inputs are {names}, expected {ONNX_INPUTS}")
    outputs = tuple(output_names)
    if outputs not in (ONNX_OUTPUTS, ONNX_MASK_OUTPUTS):
        raise InputError(f"{path}: ONNX outputs are {outputs}, expected {ONNX_OUTPUTS} or "
                         f"{ONNX_MASK_OUTPUTS}")
    return OnnxInfo(json.loads(metadata.get(META_MODEL, "{}")),
                    Preprocessing.from_dict(json.loads(metadata.get(META_DATA, "{}")), path),
                    outputs == ONNX_MASK_OUTPUTS)
