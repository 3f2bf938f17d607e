"""A network as an ONNX or TorchScript file for deployment, and deployment copies of it.

Both formats take ``rgb`` (N,3,H,W) float32 in [0, 1] and ``depth`` (N,1,H,W) float32
metres (0 = missing) and return (N,1,H,W) metres; for a network with a mask head the ONNX
file has a second output, the (N,1,H,W) transparency logit, and the TorchScript module
returns the network's (N,2,H,W) (names and metadata: :mod:`tode.deploy.onnx_format`).
The batch is dynamic; H and W are fixed at export time, because the shifted-window
attention masks are built for one padded size. The ONNX file
carries the model config and the network's preprocessing (``model.preprocessing`` at the
export's size: size, depth range, colour resizing) in its metadata, so
``tode complete --checkpoint model.onnx`` needs nothing else.

The ONNX path uses the TorchScript-based exporter (``dynamo=False``) on a copy of the network
with timm's unfused attention (``fused_attn = False``): the exported graph then holds plain
MatMul/Softmax nodes that every ONNX Runtime version runs.
"""

from __future__ import annotations

import contextlib
import copy
import json
import os
import warnings
from collections.abc import Iterator
from typing import Any

import torch
from torch import nn

from tode.data.preprocess import preprocessing_of
from tode.deploy.onnx_format import ONNX_INPUTS, onnx_metadata, onnx_outputs
from tode.errors import InputError
from tode.fileio import atomic_path
from tode.models.common import MIN_SIZE, split_output
from tode.models.heads import has_mask_head

#: the ONNX operator set we export to
ONNX_OPSET = 17
#: batch used to trace; the batch axis is exported as dynamic
TRACE_BATCH = 2
#: example depth of :func:`example_inputs`: metres, uniform in [near, near + span]
EXAMPLE_NEAR_M = 0.3
EXAMPLE_SPAN_M = 1.2
#: fraction of the example depth's pixels that are holes (0 = missing)
EXAMPLE_HOLE_FRACTION = 0.2
FORMATS = ("onnx", "torchscript")
SUFFIXES = {"onnx": ".onnx", "torchscript": ".pt"}
#: the extra file of a TorchScript export that holds the metadata
TORCHSCRIPT_METADATA = "tode.json"


def check_size(size: tuple[int, int]) -> tuple[int, int]:
    """``size`` (width, height) pixels as ints, InputError below the networks' minimum."""
    width, height = int(size[0]), int(size[1])
    if min(width, height) < MIN_SIZE:
        raise InputError(f"size {width}x{height} is below the {MIN_SIZE}x{MIN_SIZE} minimum")
    return width, height


def inference_copy(model: Any) -> Any:
    """An eval-mode copy of ``model`` on the CPU with every attention module's fused
    (scaled_dot_product_attention) path switched off, for tracing and export."""
    model = copy.deepcopy(model).cpu().eval()
    for module in model.modules():
        if hasattr(module, "fused_attn"):
            module.fused_attn = False
    return model


def fold_batchnorm(model: Any) -> Any:
    """A copy of an eval-mode network with every BatchNorm2d that directly follows a
    Conv2d / ConvTranspose2d inside an ``nn.Sequential`` folded into that convolution's
    weight and bias (the BN becomes Identity). Same outputs up to float rounding (about
    1e-6 m); fewer passes over the feature maps. Uses torch's ``fuse_conv_bn_eval``."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    model = copy.deepcopy(model).eval()
    for module in model.modules():
        if not isinstance(module, nn.Sequential):
            continue
        children = list(module)
        for i in range(len(children) - 1):
            conv, bn = children[i], children[i + 1]
            if isinstance(conv, nn.Conv2d | nn.ConvTranspose2d) and isinstance(
                    bn, nn.BatchNorm2d) and bn.track_running_stats:
                module[i] = fuse_conv_bn_eval(conv, bn,
                                              transpose=isinstance(conv, nn.ConvTranspose2d))
                module[i + 1] = nn.Identity()
    return model


def example_inputs(size: tuple[int, int], batch: int = TRACE_BATCH, seed: int = 0
                   ) -> tuple[Any, Any]:
    """Random (rgb (N,3,H,W) in [0,1], depth (N,1,H,W) in 0.3-1.5 m with some holes) of
    ``size`` (width, height) pixels, for tracing and checks."""
    generator = torch.Generator().manual_seed(seed)
    width, height = size
    rgb = torch.rand(batch, 3, height, width, generator=generator)
    depth = EXAMPLE_NEAR_M + EXAMPLE_SPAN_M * torch.rand(batch, 1, height, width,
                                                         generator=generator)
    holes = torch.rand(batch, 1, height, width, generator=generator) < EXAMPLE_HOLE_FRACTION
    return rgb, depth.masked_fill(holes, 0.0)


@contextlib.contextmanager
def _quiet_tracing() -> Iterator[None]:
    """Silence the tracer's notes on Python-level branches (our padding decisions are fixed
    once H and W are) and torch.jit's deprecation notices, so the command prints one line."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        warnings.simplefilter("ignore", FutureWarning)
        yield


#: what :class:`SplitOutputs` puts before the network's node names in an ONNX export
#: (``/net/encoder/...``), as its attribute ``net``
SPLIT_OUTPUTS_PREFIX = "/net"


class SplitOutputs(nn.Module):
    """A network with a mask head, its (N,2,H,W) output split into the two ONNX outputs
    (depth (N,1,H,W) metres, transparency logit (N,1,H,W)) by
    :func:`tode.models.split_output`. Its node names start with
    :data:`SPLIT_OUTPUTS_PREFIX`."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor | None]:
        return split_output(self.net(rgb, depth))


def _metadata(model: Any, size: tuple[int, int]) -> dict[str, str]:
    return onnx_metadata(getattr(model, "model_config", {}), preprocessing_of(model), size)


def export_onnx(model: Any, path: str | os.PathLike[str], size: tuple[int, int] | None = None,
                opset: int = ONNX_OPSET) -> None:
    """Export ``model`` (a tode network) to ONNX at ``size`` (width, height) pixels (None:
    its ``preprocessing``'s), batch dynamic.

    Inputs ``rgb`` (N,3,H,W) and ``depth`` (N,1,H,W), output ``depth_completed`` (N,1,H,W)
    metres, and for a network with a mask head (:func:`has_mask_head`) a second output
    ``transparency_logit`` (N,1,H,W); the metadata holds the config and the preprocessing
    (see :mod:`tode.deploy.onnx_format`). Written atomically; InputError for a size below
    the networks' minimum.
    """
    import onnx

    size = check_size(size or preprocessing_of(model).size)
    net = inference_copy(model)
    outputs = onnx_outputs(has_mask_head(model))
    if has_mask_head(model):
        net = SplitOutputs(net).eval()
    inputs = example_inputs(size)
    with atomic_path(path) as tmp:
        with torch.no_grad(), _quiet_tracing():
            torch.onnx.export(net, inputs, str(tmp), input_names=list(ONNX_INPUTS),
                              output_names=list(outputs), opset_version=opset,
                              dynamo=False, dynamic_axes={name: {0: "batch"}
                                                          for name in (*ONNX_INPUTS, *outputs)})
        proto = onnx.load(str(tmp))
        for key, value in _metadata(model, size).items():
            entry = proto.metadata_props.add()
            entry.key, entry.value = key, value
        onnx.checker.check_model(proto)
        onnx.save(proto, str(tmp))


def export_torchscript(model: Any, path: str | os.PathLike[str],
                       size: tuple[int, int] | None = None) -> None:
    """Trace ``model`` at ``size`` (width, height) pixels (None: its ``preprocessing``'s)
    to TorchScript and save it atomically; the batch size may vary, H and W may not. The
    metadata is stored as the extra file ``tode.json``
    (``torch.jit.load(path, _extra_files={"tode.json": ""})``)."""
    size = check_size(size or preprocessing_of(model).size)
    net = inference_copy(model)
    inputs = example_inputs(size)
    with torch.no_grad(), _quiet_tracing():
        traced = torch.jit.trace(net, inputs, check_trace=False)
        extra = {TORCHSCRIPT_METADATA: json.dumps(_metadata(model, size))}
        with atomic_path(path) as tmp:
            torch.jit.save(traced, str(tmp), _extra_files=extra)
