"""The engines that run a network, behind one small interface (:class:`Runner`), and
their registry (:data:`ENGINE_REGISTRY`).

A runner is called on a batch: ``rgb`` (N,3,h,w) float32 in [0, 1] and ``depth``
(N,1,h,w) float32 metres (0 = missing) -> (N,1,h,w) float32 metres, at the network size
h x w pixels, or, for a network with a mask head (``mask_head``), (N,2,h,w): channel 0
depth in metres, channel 1 the logit of the probability that the pixel belongs to a
transparent object (the network's own layout, :func:`tode.models.split_output`). It
carries the network's ``model_config``, its preprocessing ``data`` (size, depth range,
colour resizing) as the checkpoint or ONNX file recorded them, and ``mask_head``.

Engines and their precisions:

- ``torch``: the checkpoint in PyTorch; "f32", "bf16" (``torch.autocast`` bfloat16 on CPU
  or CUDA), "f16" (autocast float16, CUDA only); the output is cast to float32.
- ``onnxruntime``: an exported ONNX file in ONNX Runtime on the CPU; "f32".
- ``openvino``: an exported ONNX file in OpenVINO on the CPU; "f32", "bf16", "f16" (its
  ``INFERENCE_PRECISION_HINT``). bf16 is several times faster on CPUs with AMX/AVX512-BF16
  and moves a trained network's output by up to about a centimetre at single pixels while
  keeping its masked metrics (``benchmarks/speed.py`` measures it; ``tode.deploy.modes``
  holds what it measured and ``tode complete``'s default mode).

The Python API defaults to torch f32 (exact); ``tode complete`` to the fastest
accuracy-preserving mode (``tode.deploy.modes.DEFAULT_MODE``).

This module imports neither torch nor the engines at import time: each runner imports its
engine when it is built.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from tode.deploy.onnx_format import ONNX_INPUTS, onnx_outputs, read_onnx_info
from tode.errors import InputError

TORCH_PRECISIONS = ("f32", "bf16", "f16")
#: torch precisions that need a CUDA device
CUDA_ONLY_PRECISIONS = ("f16",)
ONNXRUNTIME_PRECISIONS = ("f32",)
OPENVINO_PRECISIONS = ("f32", "bf16", "f16")
DEFAULT_PRECISION = "f32"
DEFAULT_ENGINE = "torch"


#: output channels of a runner: depth, and the transparency logit of a mask head
DEPTH_CHANNELS = 1
MASK_HEAD_CHANNELS = 2


class Runner(Protocol):
    """The interface of every engine: ``runner(rgb (N,3,h,w), depth (N,1,h,w))`` float32
    (colour in [0, 1], depth in metres) -> (N,1,h,w) float32 metres, or (N,2,h,w) depth and
    transparency logit when ``mask_head`` (a runner without the attribute has no head)."""

    model_config: dict[str, Any]
    data: dict[str, Any]
    mask_head: bool

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray: ...


def has_mask_head(model: Any) -> bool:
    """Whether the network ``model`` outputs (N,2,H,W), depth and the transparency logit
    (TODE-Trans built with ``mask_head=True``), rather than (N,1,H,W) depth."""
    return bool(getattr(model, "mask_head", False))


def output_channels(mask_head: bool) -> int:
    """Channels of a runner's output: 2 with a mask head (depth, logit), else 1."""
    return MASK_HEAD_CHANNELS if mask_head else DEPTH_CHANNELS


class TorchRunner:
    """A network (an ``nn.Module``) in PyTorch on ``device`` at ``precision`` (see
    :data:`TORCH_PRECISIONS`)."""

    def __init__(self, model: Any, device: str = "cpu", precision: str = DEFAULT_PRECISION
                 ) -> None:
        check_engine("torch", precision, device)
        self.model = model
        self.device = device
        self.precision = precision
        self.model_config: dict[str, Any] = dict(getattr(model, "model_config", {}) or {})
        info = getattr(model, "checkpoint_info", None) or {}
        self.data: dict[str, Any] = dict(info.get("data") or {})
        self.mask_head = has_mask_head(model)

    def _autocast(self) -> contextlib.AbstractContextManager[Any]:
        import torch

        dtypes = {"bf16": torch.bfloat16, "f16": torch.float16}
        if self.precision not in dtypes:
            return contextlib.nullcontext()
        return torch.autocast(torch.device(self.device).type, dtype=dtypes[self.precision])

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        import torch

        with torch.inference_mode(), self._autocast():
            out = self.model(torch.from_numpy(rgb).to(self.device),
                             torch.from_numpy(depth).to(self.device))
        return out.float().cpu().numpy()


def _onnx_error(path: Path, err: Exception) -> InputError:
    return InputError(f"{path}: cannot load the ONNX model ({str(err).splitlines()[0]})")


class OnnxRuntimeRunner:
    """An exported ONNX file in ONNX Runtime on the CPU, inputs ``rgb`` and ``depth``;
    ``threads``: intra-op threads (None: its own choice)."""

    def __init__(self, path: Path, threads: int | None = None,
                 precision: str = DEFAULT_PRECISION) -> None:
        import onnxruntime as ort

        check_engine("onnxruntime", precision)
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        if threads:
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(path), options,
                                                providers=["CPUExecutionProvider"])
        except Exception as err:  # ORT raises its own Fail/InvalidGraph types
            raise _onnx_error(path, err) from err
        info = read_onnx_info(path, [i.name for i in self.session.get_inputs()],
                              [o.name for o in self.session.get_outputs()],
                              self.session.get_modelmeta().custom_metadata_map)
        self.model_config, self.data, self.mask_head = info.model_config, info.data, info.mask_head

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        outputs = self.session.run(None, dict(zip(ONNX_INPUTS, (rgb, depth), strict=True)))
        return np.concatenate(outputs, axis=1) if len(outputs) > 1 else outputs[0]


class OpenVinoRunner:
    """An exported ONNX file in OpenVINO on the CPU at ``precision`` (see
    :data:`OPENVINO_PRECISIONS`), compiled once per input shape (static shapes let
    OpenVINO plan its kernels and memory for that shape); ``threads``: inference threads
    (None: its own choice)."""

    def __init__(self, path: Path, threads: int | None = None,
                 precision: str = DEFAULT_PRECISION) -> None:
        import onnx
        import openvino

        check_engine("openvino", precision)
        self.core = openvino.Core()
        try:
            self.model = self.core.read_model(str(path))
            # OpenVINO does not expose the ONNX metadata: read the header with onnx,
            # skipping the weights
            proto = onnx.load(str(path), load_external_data=False)
        except Exception as err:  # OpenVINO and onnx raise error types of their own
            raise _onnx_error(path, err) from err
        info = read_onnx_info(path, [i.name for i in proto.graph.input],
                              [o.name for o in proto.graph.output],
                              {prop.key: prop.value for prop in proto.metadata_props})
        self.model_config, self.data, self.mask_head = info.model_config, info.data, info.mask_head
        self.config: dict[str, Any] = {"INFERENCE_PRECISION_HINT": precision,
                                       "PERFORMANCE_HINT": "LATENCY"}
        if threads:
            self.config["INFERENCE_NUM_THREADS"] = int(threads)
        self._requests: dict[tuple[tuple[int, ...], tuple[int, ...]], Any] = {}

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        key = (rgb.shape, depth.shape)
        if key not in self._requests:
            model = self.model.clone()
            model.reshape({name: list(a.shape)
                           for name, a in zip(ONNX_INPUTS, (rgb, depth), strict=True)})
            compiled = self.core.compile_model(model, "CPU", self.config)
            self._requests[key] = compiled.create_infer_request()
        request = self._requests[key]
        request.infer(dict(zip(ONNX_INPUTS, (rgb, depth), strict=True)))
        return np.concatenate([np.array(request.get_output_tensor(i).data, dtype=np.float32)
                               for i in range(len(onnx_outputs(self.mask_head)))], axis=1)


@dataclass(frozen=True)
class Engine:
    """One registered engine: its name, the precisions it supports, and for the engines
    that run an exported ONNX file the runner's constructor ``(path, threads, precision)``
    (None for ``torch``, which runs the checkpoint)."""

    name: str
    precisions: tuple[str, ...]
    onnx_runner: Callable[[Path, int | None, str], Runner] | None = None

    @property
    def runs_onnx(self) -> bool:
        """Whether the engine runs an ONNX file rather than the checkpoint."""
        return self.onnx_runner is not None

    def open_onnx(self, path: Path, threads: int | None = None,
                  precision: str = DEFAULT_PRECISION) -> Runner:
        """This engine's runner on the ONNX file ``path``."""
        if self.onnx_runner is None:
            raise InputError(f"{path}: the {self.name} engine runs checkpoints, not ONNX files")
        return self.onnx_runner(path, threads, precision)


#: engine name -> :class:`Engine`
ENGINE_REGISTRY: dict[str, Engine] = {
    "torch": Engine("torch", TORCH_PRECISIONS),
    "onnxruntime": Engine("onnxruntime", ONNXRUNTIME_PRECISIONS, OnnxRuntimeRunner),
    "openvino": Engine("openvino", OPENVINO_PRECISIONS, OpenVinoRunner),
}
ENGINES = tuple(ENGINE_REGISTRY)
#: every precision some engine supports, in order
PRECISIONS = tuple(dict.fromkeys(p for e in ENGINE_REGISTRY.values() for p in e.precisions))


def check_engine(engine: str, precision: str = DEFAULT_PRECISION, device: str | None = None
                 ) -> Engine:
    """The registered ``engine`` if it supports ``precision`` (on ``device``, for the
    CUDA-only torch precisions); InputError naming the choices otherwise."""
    if engine not in ENGINE_REGISTRY:
        raise InputError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    spec = ENGINE_REGISTRY[engine]
    if precision not in spec.precisions:
        raise InputError(f"precision {precision!r} is not supported by the {engine} engine "
                         f"(choose from {', '.join(spec.precisions)})")
    if (engine == "torch" and precision in CUDA_ONLY_PRECISIONS and device is not None
            and not str(device).startswith("cuda")):
        raise InputError(f"precision {precision!r} of the torch engine needs a CUDA device, "
                         f"got device {device!r}")
    return spec
