"""``tode export``: a checkpoint as an ONNX or TorchScript file for deployment.

Both formats take ``rgb`` (N,3,H,W) float32 in [0, 1] and ``depth`` (N,1,H,W) float32
metres (0 = missing) and return (N,1,H,W) metres (ONNX output name ``depth_completed``:
an ONNX graph cannot give its output the name of an input). The batch is dynamic; H and W
are fixed at export time (``--size``, default the checkpoint's training size), because the
shifted-window attention masks are built for one padded size. The ONNX file carries the
model config and the preprocessing (size, depth range) in its metadata, so
``tode complete --engine onnxruntime --checkpoint model.onnx`` needs nothing else.

The ONNX path uses the TorchScript-based exporter (``dynamo=False``) on a copy of the network
with timm's unfused attention (``fused_attn = False``): the exported graph then holds plain
MatMul/Softmax nodes that every ONNX Runtime version runs.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import os
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from tode.errors import InputError
from tode.fileio import atomic_path

#: name of the ONNX output; an ONNX graph cannot reuse its input name "depth"
ONNX_OUTPUT = "depth_completed"
#: the ONNX operator set we export to
ONNX_OPSET = 17
#: batch used to trace; the batch axis is exported as dynamic
TRACE_BATCH = 2
DEFAULT_SIZE = (320, 240)
FORMATS = ("onnx", "torchscript")
SUFFIXES = {"onnx": ".onnx", "torchscript": ".pt"}


def parse_size(text: str) -> tuple[int, int]:
    """'320x240' -> (320, 240) (width, height); InputError when malformed."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"size must look like 320x240 (width x height), got {text!r}") from None
    if width < 1 or height < 1:
        raise InputError(f"size must be positive, got {text!r}")
    return width, height


def inference_copy(model: Any) -> Any:
    """An eval-mode copy of ``model`` on the CPU with every attention module's fused
    (scaled_dot_product_attention) path switched off, for tracing and export."""
    model = copy.deepcopy(model).cpu().eval()
    for module in model.modules():
        if hasattr(module, "fused_attn"):
            module.fused_attn = False
    return model


def example_inputs(size: tuple[int, int], batch: int = TRACE_BATCH, seed: int = 0
                   ) -> tuple[Any, Any]:
    """Random (rgb (N,3,H,W) in [0,1], depth (N,1,H,W) in 0.3-1.5 m with some holes) of
    ``size`` (width, height), for tracing and checks."""
    import torch

    generator = torch.Generator().manual_seed(seed)
    width, height = size
    rgb = torch.rand(batch, 3, height, width, generator=generator)
    depth = 0.3 + 1.2 * torch.rand(batch, 1, height, width, generator=generator)
    holes = torch.rand(batch, 1, height, width, generator=generator) < 0.2
    return rgb, depth.masked_fill(holes, 0.0)


@contextlib.contextmanager
def _quiet_tracing() -> Iterator[None]:
    """Silence the tracer's notes on Python-level branches (our padding decisions are fixed
    once H and W are) and torch.jit's deprecation notices, so the command prints one line."""
    import torch

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        warnings.simplefilter("ignore", FutureWarning)
        yield


def _metadata(model: Any, size: tuple[int, int]) -> dict[str, str]:
    from tode import __version__

    info = getattr(model, "checkpoint_info", None) or {}
    data = {**(info.get("data") or {}), "size": list(size)}
    return {"tode.model": json.dumps(getattr(model, "model_config", {})),
            "tode.data": json.dumps(data), "tode.version": __version__}


def export_onnx(model: Any, path: str | os.PathLike[str], size: tuple[int, int] = DEFAULT_SIZE,
                opset: int = ONNX_OPSET) -> None:
    """Export ``model`` (a tode network) to ONNX at ``size`` (width, height), batch dynamic.

    Inputs ``rgb`` (N,3,H,W) and ``depth`` (N,1,H,W), output ``depth_completed`` (N,1,H,W); the
    metadata holds ``tode.model`` (config) and ``tode.data`` (size, depth range). Written
    atomically.
    """
    import onnx
    import torch

    net = inference_copy(model)
    inputs = example_inputs(size)
    with atomic_path(path) as tmp:
        with torch.no_grad(), _quiet_tracing():
            torch.onnx.export(net, inputs, str(tmp), input_names=["rgb", "depth"],
                              output_names=[ONNX_OUTPUT], opset_version=opset,
                              dynamo=False, dynamic_axes={"rgb": {0: "batch"},
                                                          "depth": {0: "batch"},
                                                          ONNX_OUTPUT: {0: "batch"}})
        proto = onnx.load(str(tmp))
        for key, value in _metadata(model, size).items():
            entry = proto.metadata_props.add()
            entry.key, entry.value = key, value
        onnx.checker.check_model(proto)
        onnx.save(proto, str(tmp))


def export_torchscript(model: Any, path: str | os.PathLike[str],
                       size: tuple[int, int] = DEFAULT_SIZE) -> None:
    """Trace ``model`` at ``size`` (width, height) to TorchScript and save it atomically;
    the batch size may vary, H and W may not. The metadata is stored as the extra file
    ``tode.json`` (``torch.jit.load(path, _extra_files={"tode.json": ""})``)."""
    import torch

    net = inference_copy(model)
    inputs = example_inputs(size)
    with torch.no_grad(), _quiet_tracing():
        traced = torch.jit.trace(net, inputs, check_trace=False)
        extra = {"tode.json": json.dumps(_metadata(model, size))}
        with atomic_path(path) as tmp:
            torch.jit.save(traced, str(tmp), _extra_files=extra)


def main(argv: list[str]) -> int:
    """``tode export --checkpoint C --format onnx|torchscript [--size WxH] --out F``."""
    parser = argparse.ArgumentParser(prog="tode export", description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True, type=Path,
                        help="any checkpoint 'tode eval' takes")
    parser.add_argument("--format", required=True, choices=FORMATS)
    parser.add_argument("--size", default=None,
                        help="input width x height, e.g. 320x240 (default: the checkpoint's)")
    parser.add_argument("--out", required=True, type=Path, help="output file")
    args = parser.parse_args(argv)
    if args.out.is_dir():
        raise InputError(f"{args.out}: is a folder; give a file name "
                         f"(e.g. model{SUFFIXES[args.format]})")
    if args.out.parent.exists() and not args.out.parent.is_dir():
        raise InputError(f"{args.out.parent}: is a file, not a folder")
    from tode.models import load_checkpoint
    from tode.models.common import MIN_SIZE

    size = parse_size(args.size) if args.size else None
    model = load_checkpoint(args.checkpoint, "cpu")
    size = size or tuple(model.checkpoint_info.get("data", {}).get("size") or DEFAULT_SIZE)
    if min(size) < MIN_SIZE:
        raise InputError(f"size {size[0]}x{size[1]} is below the {MIN_SIZE}x{MIN_SIZE} minimum")
    if args.format == "onnx":
        export_onnx(model, args.out, size)
    else:
        export_torchscript(model, args.out, size)
    print(f"wrote {args.out} ({args.format}, {size[0]}x{size[1]}, dynamic batch)")
    return 0
