"""Complete the depth of your own RGB-D captures in one call.

>>> completer = DepthCompleter.from_checkpoint("tode.safetensors")
>>> depth_m = completer(rgb_uint8_hw3, depth_uint16_hw, depth_scale=1000.0)

What happens to a frame (``DepthCompleter.complete``):

1. Checks: rgb is (H,W,3) uint8; depth is (H,W), integer with ``depth_scale`` (units per
   metre) or float metres; the same H, W; no NaN/inf (unless ``nonfinite="missing"``); at
   least one pixel inside the depth range. Failures raise :class:`tode.errors.InputError`.
2. Colour and raw depth become the network's inputs exactly as the training loaders make
   them (:func:`tode.data.preprocess.network_inputs`, with the checkpoint's recorded
   :class:`~tode.data.preprocess.Preprocessing`): resized to the network size (default
   320x240; aspect ratio NOT kept, as the public datasets' tools resize 1280x720 to
   320x240), colour bilinear or area-averaged as the network was trained, depth with
   nearest neighbour so that holes and edges are not blurred into fake depths, and raw
   depth outside the ``depth_range`` (default 0-10 m) set to 0 (missing). K is scaled to
   that size with :func:`tode.geometry.scale_intrinsics` (``Completion.K_net``).
4. The network runs (PyTorch, or ONNX Runtime or OpenVINO on an exported file), its
   output is clipped to the depth range and resized back to H x W bilinearly (it is dense
   and smooth; nearest would show blocks). At the network size nothing is resampled.
5. The policy decides what to keep from the raw depth (see :data:`POLICIES`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from tode.data.io import units_to_metres
from tode.data.preprocess import (
    DEFAULT_DEPTH_RANGE,
    DEFAULT_RGB_RESIZE,
    DEFAULT_SIZE,
    Preprocessing,
    RgbResize,
    check_rgb_resize,
    in_depth_range,
    network_inputs,
)
from tode.errors import InputError
from tode.geometry import pointcloud_from_depth, scale_intrinsics

#: frames per forward pass in :meth:`DepthCompleter.complete_batch`
DEFAULT_BATCH_SIZE = 8
#: what to keep from the raw depth:
#: - "replace": the network's output everywhere (what the paper evaluates; the default);
#: - "fill-mask": the network inside ``mask`` (e.g. the transparent objects), the raw depth
#:   exactly, holes included, outside it;
#: - "fill-missing": the raw depth where it is valid (inside the range), the network where
#:   it is missing.
POLICIES = ("replace", "fill-mask", "fill-missing")
Policy = Literal["replace", "fill-mask", "fill-missing"]
DEFAULT_POLICY: Policy = "replace"
#: what to do with NaN/inf in float depth: refuse ("error") or treat as missing ("missing")
NonFinite = Literal["error", "missing"]
#: inference engines: PyTorch on the checkpoint; ONNX Runtime or OpenVINO on an .onnx export
ENGINES = ("torch", "onnxruntime", "openvino")
#: compute precisions of the OpenVINO engine: "f32" (the default, outputs within ~1e-6 m of
#: PyTorch's) or "bf16" (on CPUs with AMX/AVX512-BF16 several times faster, but a trained
#: network's output moves by up to centimetres; the speed benchmark measures it)
OPENVINO_PRECISIONS = ("f32", "bf16", "f16")
#: metadata keys of our ONNX files (written by tode.export)
ONNX_META_MODEL = "tode.model"
ONNX_META_DATA = "tode.data"
ONNX_INPUTS = ("rgb", "depth")


@dataclass
class Completion:
    """One completed frame.

    Attributes:
        depth: (H,W) float32 metres at the input size, after the policy.
        network_depth: (h,w) float32 metres, the network's output at its own size (clipped).
        raw: (H,W) float32 metres, the input depth as read (NaN/inf -> 0 if allowed).
        K: the input's 3x3 intrinsics (float64) or None.
        K_net: K scaled to the network size, or None.
    """

    depth: np.ndarray
    network_depth: np.ndarray
    raw: np.ndarray
    K: np.ndarray | None
    K_net: np.ndarray | None

    def pointcloud(self, rgb: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """(M,3) float32 camera-frame points in metres of the completed depth's valid pixels
        (and their (M,3) uint8 colours from ``rgb``); needs K."""
        if self.K is None:
            raise InputError("a point cloud needs the camera intrinsics K")
        return pointcloud_from_depth(self.depth, self.K, rgb)


def _check_K(K: Any) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"intrinsics must be a finite 3x3 matrix with positive focal lengths, "
                         f"got shape {K.shape}")
    return K


def depth_to_metres(depth: np.ndarray, depth_scale: float | None,
                    nonfinite: NonFinite = "error", name: str = "depth") -> np.ndarray:
    """(H,W) depth as float32 metres: integer images are divided by ``depth_scale`` (units
    per metre, required for them), float images are metres (divided by ``depth_scale`` when
    given). Negative values become 0; NaN/inf raise :class:`InputError` unless
    ``nonfinite="missing"`` (then 0)."""
    depth = np.asarray(depth)
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[..., 0]
    if depth.ndim != 2:
        raise InputError(f"{name}: must be (H,W), got shape {depth.shape}")
    if depth_scale is not None and not (np.isfinite(depth_scale) and depth_scale > 0):
        raise InputError(f"{name}: depth scale must be a positive number, got {depth_scale}")
    if np.issubdtype(depth.dtype, np.integer):
        if depth_scale is None:
            raise InputError(f"{name}: {depth.dtype} depth needs a depth scale (units per metre, "
                             "e.g. 1000 for millimetres)")
        metres = units_to_metres(depth, depth_scale)
    elif np.issubdtype(depth.dtype, np.floating):
        metres = depth.astype(np.float32)
        if depth_scale is not None:
            metres = metres / np.float32(depth_scale)
    else:
        raise InputError(f"{name}: unsupported depth dtype {depth.dtype}")
    bad = ~np.isfinite(metres)
    if bad.any():
        if nonfinite != "missing":
            raise InputError(f"{name}: {int(bad.sum())} NaN/inf depth values (mark missing "
                             "depth with 0, or allow treating them as missing)")
        metres = np.where(bad, np.float32(0), metres)
    return np.maximum(metres, np.float32(0))


def fold_batchnorm(model: Any) -> Any:
    """A copy of an eval-mode network with every BatchNorm2d that directly follows a
    Conv2d / ConvTranspose2d inside an ``nn.Sequential`` folded into that convolution's
    weight and bias (the BN becomes Identity). Same outputs up to float rounding; fewer
    passes over the feature maps. Uses torch's ``fuse_conv_bn_eval``."""
    import copy

    from torch import nn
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


class _TorchRunner:
    """The network in PyTorch: (N,3,h,w), (N,1,h,w) float32 arrays -> (N,1,h,w)."""

    def __init__(self, model: Any, device: str) -> None:
        self.model = model
        self.device = device

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        import torch

        with torch.inference_mode():
            out = self.model(torch.from_numpy(rgb).to(self.device),
                             torch.from_numpy(depth).to(self.device))
        return out.float().cpu().numpy()


def _onnx_info(path: Path, input_names: Sequence[str], metadata: dict[str, str]
               ) -> tuple[dict[str, Any], dict[str, Any]]:
    """(model config, data info) from an ONNX file's input names and metadata (as its
    engine read them), InputError when the inputs are not ours."""
    names = tuple(input_names)
    if names != ONNX_INPUTS:
        raise InputError(f"{path}: ONNX inputs are {names}, expected {ONNX_INPUTS}")
    return (json.loads(metadata.get(ONNX_META_MODEL, "{}")),
            json.loads(metadata.get(ONNX_META_DATA, "{}")))


def _onnx_error(path: Path, err: Exception) -> InputError:
    return InputError(f"{path}: cannot load the ONNX model ({str(err).splitlines()[0]})")


class _OnnxRunner:
    """An exported ONNX file in ONNX Runtime (CPU), inputs ``rgb`` and ``depth``."""

    def __init__(self, path: Path, threads: int | None = None) -> None:
        import onnxruntime as ort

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
        self.model_config, self.data = _onnx_info(
            path, [i.name for i in self.session.get_inputs()],
            self.session.get_modelmeta().custom_metadata_map)

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        return self.session.run(None, {"rgb": rgb, "depth": depth})[0]


class OpenVinoRunner:
    """An exported ONNX file in OpenVINO on the CPU, compiled once per input shape (static
    shapes let OpenVINO plan its kernels and memory for that shape)."""

    def __init__(self, path: Path, threads: int | None = None, precision: str = "f32") -> None:
        import onnx
        import openvino

        if precision not in OPENVINO_PRECISIONS:
            raise ValueError(f"precision must be one of {OPENVINO_PRECISIONS}, got {precision!r}")
        self.core = openvino.Core()
        try:
            self.model = self.core.read_model(str(path))
            # OpenVINO does not expose the ONNX metadata: read the header with onnx,
            # skipping the weights
            proto = onnx.load(str(path), load_external_data=False)
        except Exception as err:  # OpenVINO and onnx raise error types of their own
            raise _onnx_error(path, err) from err
        self.model_config, self.data = _onnx_info(
            path, [i.name for i in proto.graph.input],
            {prop.key: prop.value for prop in proto.metadata_props})
        self.config: dict[str, Any] = {"INFERENCE_PRECISION_HINT": precision,
                                       "PERFORMANCE_HINT": "LATENCY"}
        if threads:
            self.config["INFERENCE_NUM_THREADS"] = int(threads)
        self._requests: dict[tuple[tuple[int, ...], tuple[int, ...]], Any] = {}

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        key = (rgb.shape, depth.shape)
        if key not in self._requests:
            model = self.model.clone()
            model.reshape({"rgb": list(rgb.shape), "depth": list(depth.shape)})
            compiled = self.core.compile_model(model, "CPU", self.config)
            self._requests[key] = compiled.create_infer_request()
        request = self._requests[key]
        request.infer({"rgb": rgb, "depth": depth})
        return np.array(request.get_output_tensor(0).data, dtype=np.float32)


class DepthCompleter:
    """Completes (H,W) depth maps of any size with a depth-completion network.

    Build it with :meth:`from_checkpoint`. Call it on one frame (returns (H,W) float32
    metres), :meth:`complete` for the details of one frame, or :meth:`complete_batch` for
    many frames (any sizes; each batch runs as one forward pass).

    Args:
        runner: the engine, ``runner(rgb (N,3,h,w), depth (N,1,h,w)) -> (N,1,h,w)`` float32.
        size: the network input size (width, height) in pixels.
        depth_range: valid depth (lo, hi) in metres: raw depth outside is missing and the
            output is clipped to it.
        policy: default policy of the calls (see :data:`POLICIES`).
        model_config: the network's config, for information.
        rgb_resize: colour resizing, as the network was trained ("bilinear" or "area").
    """

    def __init__(self, runner: Any, size: tuple[int, int] = DEFAULT_SIZE,
                 depth_range: tuple[float, float] = DEFAULT_DEPTH_RANGE,
                 policy: Policy = DEFAULT_POLICY, model_config: dict[str, Any] | None = None,
                 rgb_resize: RgbResize = DEFAULT_RGB_RESIZE) -> None:
        self._check_policy(policy)
        lo, hi = (float(v) for v in depth_range)
        if not (0 <= lo < hi):
            raise ValueError(f"depth_range must be 0 <= lo < hi metres, got {depth_range}")
        self.runner = runner
        self.size = (int(size[0]), int(size[1]))
        self.depth_range = (lo, hi)
        self.rgb_resize = check_rgb_resize(rgb_resize)
        self.policy = policy
        self.model_config = dict(model_config or {})

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike[str], device: str = "cpu", *,
                        engine: str = "torch", policy: Policy = DEFAULT_POLICY,
                        size: tuple[int, int] | None = None, threads: int | None = None,
                        onnx: str | os.PathLike[str] | None = None, precision: str = "f32"
                        ) -> DepthCompleter:
        """A completer from any checkpoint ``tode eval`` takes, or from an exported ONNX file.

        Args:
            path: ``.safetensors`` / Lightning ``.ckpt`` / the authors' ``.tar``, or an
                ``.onnx`` written by ``tode export`` (run with ONNX Runtime unless
                ``engine="openvino"``).
            device: torch device for the PyTorch engine.
            engine: "torch", "onnxruntime" or "openvino" (see :data:`ENGINES`); the last two
                run an .onnx file: ``path`` itself or ``onnx``. For backward compatibility
                ``engine`` may also be the path of an .onnx file (run with ONNX Runtime).
            policy: the default policy (see :data:`POLICIES`).
            size: network input size (width, height); default the checkpoint's
                ``data["size"]``, else 320x240. An ONNX file fixes its own size.
            threads: CPU threads of ONNX Runtime / OpenVINO (default: their own choice).
            onnx: the .onnx file exported from this checkpoint, for the ONNX engines when
                ``path`` is not one (size and range then come from the checkpoint).
            precision: OpenVINO compute precision (see :data:`OPENVINO_PRECISIONS`).
        """
        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: checkpoint not found")
        if engine not in ENGINES:
            onnx, engine = engine, "onnxruntime"
        if precision != "f32" and engine != "openvino":
            raise ValueError(f"precision {precision!r} needs engine='openvino'")
        onnx_path: Path | None = None
        if path.suffix.lower() == ".onnx":
            if engine == "torch":
                engine = "onnxruntime"
            if onnx is not None:
                raise ValueError("give either an .onnx checkpoint or onnx=<file.onnx>")
            onnx_path = path
        elif engine != "torch":
            if onnx is None:
                raise InputError(f"{path}: the {engine} engine runs an .onnx file; export one "
                                 "with 'tode export' and pass it")
            onnx_path = Path(onnx)
            if not onnx_path.is_file():
                raise InputError(f"{onnx_path}: ONNX file not found")
        elif onnx is not None:
            raise ValueError("onnx=<file.onnx> needs engine='onnxruntime' or 'openvino'")
        if onnx_path is not None:
            runner: Any = (OpenVinoRunner(onnx_path, threads, precision)
                           if engine == "openvino" else _OnnxRunner(onnx_path, threads))
            data, config = dict(runner.data), runner.model_config
            if path != onnx_path:
                from tode.models import load_checkpoint

                checkpoint = load_checkpoint(path, "cpu")
                data = {**checkpoint.checkpoint_info.get("data", {}), **data}
                config = checkpoint.model_config
            onnx_size = runner.data.get("size")
            if onnx_size and size and tuple(size) != tuple(onnx_size):
                raise InputError(f"{onnx_path}: exported for {onnx_size[0]}x{onnx_size[1]}, "
                                 f"not {size[0]}x{size[1]}")
        else:
            from tode.models import load_checkpoint

            model = load_checkpoint(path, device)
            runner = _TorchRunner(model, device)
            data, config = dict(model.checkpoint_info.get("data") or {}), model.model_config
        recorded = Preprocessing.from_dict(data)
        return cls(runner, tuple(size or recorded.size), recorded.depth_range, policy, config,
                   recorded.rgb_resize)

    @classmethod
    def from_pretrained(cls, name: str | None = None, device: str = "cpu", **options: Any
                        ) -> DepthCompleter:
        """A completer with a model bundled in the package (no download): ``name`` from
        :func:`tode.list_pretrained` (None: the default, docs/pretrained.md); ``options``
        as :meth:`from_checkpoint` takes them (``engine``, ``policy``, ``size``, ...)."""
        from tode.pretrained import pretrained_path

        return cls.from_checkpoint(pretrained_path(name), device, **options)

    def _has_depth(self, raw: np.ndarray) -> np.ndarray:
        """Bool (H,W): the raw depths (metres) the network is given, the training
        loaders' rule (inside the depth range, not missing)."""
        return in_depth_range(raw, self.depth_range) & (raw > 0)

    @staticmethod
    def _check_policy(policy: str) -> None:
        if policy not in POLICIES:
            raise ValueError(f"policy must be one of {', '.join(POLICIES)}, got {policy!r}")

    def _prepare(self, rgb: np.ndarray, depth: np.ndarray, K: Any, mask: Any,
                 depth_scale: float | None, policy: str, nonfinite: NonFinite
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None,
                            np.ndarray | None]:
        """Checked network inputs (3,h,w), (1,h,w) and the raw metres, mask, K."""
        rgb = np.asarray(rgb)
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise InputError(f"rgb must be (H,W,3) uint8 RGB, got {rgb.shape} {rgb.dtype}")
        raw = depth_to_metres(depth, depth_scale, nonfinite)
        if raw.shape != rgb.shape[:2]:
            raise InputError(f"colour is {rgb.shape[1]}x{rgb.shape[0]} but depth is "
                             f"{raw.shape[1]}x{raw.shape[0]} pixels")
        lo, hi = self.depth_range
        if not self._has_depth(raw).any():
            raise InputError(f"depth has no value inside {lo:g}-{hi:g} m (all zero, or a wrong "
                             "depth scale?)")
        if mask is not None:
            mask = np.asarray(mask)
            if mask.ndim == 3 and mask.shape[2] == 1:
                mask = mask[..., 0]
            if mask.shape != raw.shape:
                raise InputError(f"mask is {mask.shape[::-1]} (WxH) but depth is "
                                 f"{raw.shape[::-1]}")
            mask = mask.astype(bool)
        elif policy == "fill-mask":
            raise InputError("policy 'fill-mask' needs a mask")
        K_checked = None if K is None else _check_K(K)
        rgb_net, depth_net = network_inputs(rgb, raw, self.size, self.depth_range,
                                            self.rgb_resize)
        return rgb_net, depth_net, raw, mask, K_checked

    def _finish(self, out_net: np.ndarray, raw: np.ndarray, mask: np.ndarray | None,
                K: np.ndarray | None, policy: str) -> Completion:
        lo, hi = self.depth_range
        net = np.clip(out_net, lo, hi).astype(np.float32)
        height, width = raw.shape
        full = net if net.shape == raw.shape else cv2.resize(net, (width, height),
                                                             interpolation=cv2.INTER_LINEAR)
        if policy == "fill-mask":
            full = np.where(mask, full, raw)
        elif policy == "fill-missing":
            full = np.where(self._has_depth(raw), raw, full)
        K_net = None if K is None else scale_intrinsics(K, (width, height), self.size)
        return Completion(depth=full.astype(np.float32), network_depth=net, raw=raw, K=K,
                          K_net=K_net)

    def check(self, rgb: np.ndarray, depth: np.ndarray, K: Any = None, mask: Any = None,
              depth_scale: float | None = None, policy: Policy | None = None,
              nonfinite: NonFinite = "error") -> None:
        """Run every check of :meth:`complete` without the network; raises
        :class:`InputError` on the first problem."""
        policy = policy or self.policy
        self._check_policy(policy)
        self._prepare(rgb, depth, K, mask, depth_scale, policy, nonfinite)

    def complete(self, rgb: np.ndarray, depth: np.ndarray, K: Any = None, mask: Any = None,
                 depth_scale: float | None = None, policy: Policy | None = None,
                 nonfinite: NonFinite = "error") -> Completion:
        """Complete one frame and return the :class:`Completion` (depth, raw, K, K_net).

        Args:
            rgb: (H,W,3) uint8 RGB.
            depth: (H,W) integer depth with ``depth_scale``, or float metres.
            K: (3,3) intrinsics of the input in pixels, optional (for ``K_net`` and point
                clouds).
            mask: (H,W) bool / 0-1 / 0-255, e.g. the transparent objects; needed by
                "fill-mask".
            depth_scale: units per metre of integer depth (1000 = millimetres).
            policy: overrides the completer's policy for this call.
            nonfinite: "error" (NaN/inf raise InputError) or "missing" (treated as 0).
        """
        return self.complete_batch([rgb], [depth], None if K is None else [K],
                                   None if mask is None else [mask], depth_scale, policy,
                                   nonfinite)[0]

    def __call__(self, rgb: np.ndarray, depth: np.ndarray, K: Any = None, mask: Any = None,
                 depth_scale: float | None = None, policy: Policy | None = None,
                 nonfinite: NonFinite = "error") -> np.ndarray:
        """Completed (H,W) float32 depth in metres; arguments as :meth:`complete`."""
        return self.complete(rgb, depth, K, mask, depth_scale, policy, nonfinite).depth

    def complete_batch(self, rgbs: Sequence[np.ndarray], depths: Sequence[np.ndarray],
                       Ks: Sequence[Any] | None = None, masks: Sequence[Any] | None = None,
                       depth_scale: float | None = None, policy: Policy | None = None,
                       nonfinite: NonFinite = "error", batch_size: int = DEFAULT_BATCH_SIZE
                       ) -> list[Completion]:
        """Complete many frames (each may have its own size), ``batch_size`` per forward
        pass. Every frame is checked before the first forward pass. Returns one
        :class:`Completion` per frame, in order."""
        policy = policy or self.policy
        self._check_policy(policy)
        n = len(rgbs)
        if len(depths) != n or (Ks is not None and len(Ks) != n) or (
                masks is not None and len(masks) != n):
            raise ValueError("rgbs, depths, Ks and masks must have the same length")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        prepared = [self._prepare(rgbs[i], depths[i], None if Ks is None else Ks[i],
                                  None if masks is None else masks[i], depth_scale, policy,
                                  nonfinite) for i in range(n)]
        results: list[Completion] = []
        for start in range(0, n, batch_size):
            chunk = prepared[start:start + batch_size]
            out = self.runner(np.stack([p[0] for p in chunk]), np.stack([p[1] for p in chunk]))
            for (_, _, raw, mask, K), pred in zip(chunk, out, strict=True):
                results.append(self._finish(pred[0], raw, mask, K, policy))
        return results
