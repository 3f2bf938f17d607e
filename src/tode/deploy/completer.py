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
3. The network runs on an engine (:mod:`tode.deploy.runners`: PyTorch, or ONNX Runtime or
   OpenVINO on an exported file), its output is clipped to the depth range and resized
   back to H x W bilinearly (it is dense and smooth; nearest would show blocks). At the
   network size nothing is resampled. A network with a mask head also gives the
   transparency logit, resized the same way and turned into the probability
   ``Completion.mask``.
4. The policy decides what to keep from the raw depth (:mod:`tode.deploy.policies`): by
   default ``auto`` for a network with a mask head (the network on the transparent objects
   it finds and where the raw depth is missing, the raw depth exactly elsewhere),
   ``replace`` (the network everywhere) for one without.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from tode.data.io import NonFinite, depth_to_metres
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
from tode.deploy.cache import cache_dir, export_name
from tode.deploy.policies import Policy, apply_policy, check_policy, default_policy
from tode.deploy.runners import (
    DEFAULT_ENGINE,
    DEFAULT_PRECISION,
    Engine,
    Runner,
    TorchRunner,
    check_engine,
    has_mask_head,
    output_channels,
)
from tode.errors import InputError
from tode.geometry import pointcloud_from_depth, scale_intrinsics

#: frames per forward pass in :meth:`DepthCompleter.complete_batch`
DEFAULT_BATCH_SIZE = 8
#: file name of the ONNX export made for an ONNX engine given a checkpoint and no file
_EXPORT_NAME = "model.onnx"


@dataclass
class Completion:
    """One completed frame.

    Attributes:
        depth: (H,W) float32 metres at the input size, after the policy.
        network_depth: (h,w) float32 metres, the network's output at its own size (clipped).
        raw: (H,W) float32 metres, the input depth as read (NaN/inf -> 0 if allowed).
        K: the input's 3x3 intrinsics (float64, pixels) or None.
        K_net: K scaled to the network size, or None.
        mask: (H,W) float32 in [0, 1] at the input size, the probability that each pixel
            belongs to a transparent object as the network's mask head predicts it; None
            for a network without the head. (Not the ``mask`` argument of
            :meth:`DepthCompleter.complete`, which the caller gives.)
    """

    depth: np.ndarray
    network_depth: np.ndarray
    raw: np.ndarray
    K: np.ndarray | None
    K_net: np.ndarray | None
    mask: np.ndarray | None = None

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


def _sigmoid(logit: np.ndarray) -> np.ndarray:
    """The probability of a logit, float32, without overflow for large negative logits."""
    return np.exp(-np.logaddexp(np.float32(0), -logit)).astype(np.float32)


def _check_count(name: str, value: int | None) -> None:
    """InputError unless ``value`` is None or a whole number >= 1."""
    if value is not None and (int(value) != value or value < 1):
        raise InputError(f"{name} must be a whole number >= 1, got {value!r}")


def _onnx_runner(engine: Engine, model: Any, checkpoint: Path,
                 onnx: str | os.PathLike[str] | None, size: tuple[int, int],
                 threads: int | None, precision: str) -> Runner:
    """``engine`` on the ``onnx`` file, or, without one, on an export of ``model`` (read
    from ``checkpoint``) at ``size`` (width, height) pixels, made once and kept in
    :func:`cache_dir` (written atomically; a temporary folder when the cache is not
    writable)."""
    if onnx is not None:
        path = Path(onnx)
        if not path.is_file():
            raise InputError(f"{path}: ONNX file not found")
        return engine.open_onnx(path, threads, precision)
    from tode.deploy.export import export_onnx

    def export_then_open(path: Path) -> Runner:
        export_onnx(model, path, size)
        return engine.open_onnx(path, threads, precision)

    path = cache_dir() / "onnx" / export_name(checkpoint, size)
    if path.is_file():
        return engine.open_onnx(path, threads, precision)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return export_then_open(path)
    except OSError:  # a read-only or full cache: export for this run only
        with tempfile.TemporaryDirectory(prefix="tode-export-") as folder:
            return export_then_open(Path(folder) / _EXPORT_NAME)


class DepthCompleter:
    """Completes (H,W) depth maps of any size with a depth-completion network.

    Build it with :meth:`from_checkpoint`. Call it on one frame (returns (H,W) float32
    metres), :meth:`complete` for the details of one frame, or :meth:`complete_batch` for
    many frames (any sizes; each batch runs as one forward pass).

    Args:
        runner: the engine, ``runner(rgb (N,3,h,w), depth (N,1,h,w)) -> (N,1,h,w)`` float32
            metres, or (N,2,h,w) depth and transparency logit when its ``mask_head`` is
            true (:mod:`tode.deploy.runners`).
        size: the network input size (width, height) in pixels.
        depth_range: valid depth (lo, hi) in metres: raw depth outside is missing and the
            output is clipped to it.
        policy: default policy of the calls (see :data:`tode.deploy.policies.POLICIES`);
            None: "auto" when the runner has a mask head, else "replace"
            (:func:`~tode.deploy.policies.default_policy`).
        model_config: the network's config, for information.
        rgb_resize: colour resizing, as the network was trained ("bilinear" or "area").
        batch_size: frames per forward pass of :meth:`complete_batch`.
    """

    def __init__(self, runner: Runner, size: tuple[int, int] = DEFAULT_SIZE,
                 depth_range: tuple[float, float] = DEFAULT_DEPTH_RANGE,
                 policy: Policy | None = None, model_config: dict[str, Any] | None = None,
                 rgb_resize: RgbResize = DEFAULT_RGB_RESIZE,
                 batch_size: int = DEFAULT_BATCH_SIZE) -> None:
        #: whether the network predicts the transparency mask (``Completion.mask``)
        self.mask_head = bool(getattr(runner, "mask_head", False))
        policy = check_policy(policy or default_policy(self.mask_head), mask_head=self.mask_head)
        _check_count("batch_size", batch_size)
        lo, hi = (float(v) for v in depth_range)
        if not (0 <= lo < hi):
            raise InputError(f"depth_range must be 0 <= lo < hi metres, got {depth_range}")
        try:
            self.rgb_resize = check_rgb_resize(rgb_resize)
        except ValueError as err:
            raise InputError(str(err)) from None
        self.runner = runner
        self.size = (int(size[0]), int(size[1]))
        self.depth_range = (lo, hi)
        self.policy = policy
        self.model_config = dict(model_config or {})
        self.batch_size = int(batch_size)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike[str], device: str = "cpu", *,
                        engine: str = DEFAULT_ENGINE, precision: str = DEFAULT_PRECISION,
                        policy: Policy | None = None, size: tuple[int, int] | None = None,
                        threads: int | None = None, onnx: str | os.PathLike[str] | None = None,
                        batch_size: int = DEFAULT_BATCH_SIZE) -> DepthCompleter:
        """A completer from any checkpoint ``tode eval`` takes, or from an exported ONNX file.

        Args:
            path: ``.safetensors`` / Lightning ``.ckpt`` / the authors' ``.tar``, or an
                ``.onnx`` written by ``tode export`` (run with ONNX Runtime unless
                ``engine="openvino"``).
            device: torch device for the PyTorch engine.
            engine: "torch", "onnxruntime" or "openvino" (see
                :data:`tode.deploy.runners.ENGINES`). The last two run an ONNX file:
                ``path`` itself, ``onnx``, or else the checkpoint exported at the network
                size once and kept in :func:`cache_dir` (no separate ``tode export``
                step; later calls on the same file and size reuse it).
            precision: compute precision, one the engine supports (see
                :mod:`tode.deploy.runners`; default "f32").
            policy: the default policy (see :data:`tode.deploy.policies.POLICIES`); None:
                "auto" for a network with a mask head, else "replace". "auto" for a
                network without the head raises InputError.
            size: network input size (width, height) in pixels; default the checkpoint's
                ``data["size"]``, else 320x240. An ONNX file fixes its own size.
            threads: CPU threads of ONNX Runtime / OpenVINO (default: their own choice).
            onnx: the .onnx file exported from this checkpoint, for the ONNX engines when
                ``path`` is not one (size and range then come from the checkpoint).
            batch_size: frames per forward pass of :meth:`complete_batch`.

        Bad arguments (unknown engine, a precision the engine lacks, ``onnx`` with the torch
        engine, threads < 1, ...) raise :class:`InputError`.
        """
        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: checkpoint not found")
        is_onnx = path.suffix.lower() == ".onnx"
        if is_onnx and engine == "torch":
            engine = "onnxruntime"
        spec = check_engine(engine, precision, device)
        if policy is not None:
            check_policy(policy)
        _check_count("threads", threads)
        _check_count("batch_size", batch_size)
        if onnx is not None and (is_onnx or not spec.runs_onnx):
            raise InputError("onnx=<file.onnx> goes with a checkpoint and engine "
                             "'onnxruntime' or 'openvino'")
        if is_onnx:
            runner: Runner = spec.open_onnx(path, threads, precision)
            data, config = dict(runner.data), runner.model_config
        else:
            from tode.models import load_checkpoint

            model = load_checkpoint(path, "cpu" if spec.runs_onnx else device)
            if policy is not None:  # before an export, which takes seconds
                check_policy(policy, mask_head=has_mask_head(model))
            data = dict(model.checkpoint_info.get("data") or {})
            config = model.model_config
            if spec.runs_onnx:
                net_size = tuple(size or Preprocessing.from_dict(data).size)
                runner = _onnx_runner(spec, model, path, onnx, net_size, threads, precision)
                data = {**data, **runner.data}
            else:
                runner = TorchRunner(model, device, precision)
        onnx_size = runner.data.get("size") if spec.runs_onnx else None
        if onnx_size and size and tuple(size) != tuple(onnx_size):
            raise InputError(f"{onnx or path}: exported for {onnx_size[0]}x{onnx_size[1]}, "
                             f"not {size[0]}x{size[1]}")
        recorded = Preprocessing.from_dict(data)
        return cls(runner, tuple(size or recorded.size), recorded.depth_range, policy, config,
                   recorded.rgb_resize, batch_size)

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
        check_policy(policy, mask is not None, self.mask_head)
        K_checked = None if K is None else _check_K(K)
        rgb_net, depth_net = network_inputs(rgb, raw, self.size, self.depth_range,
                                            self.rgb_resize)
        return rgb_net, depth_net, raw, mask, K_checked

    def _finish(self, out_net: np.ndarray, raw: np.ndarray, mask: np.ndarray | None,
                K: np.ndarray | None, policy: str) -> Completion:
        """One frame's :class:`Completion` from the runner's (C,h,w) output ``out_net``."""
        lo, hi = self.depth_range
        net = np.clip(out_net[0], lo, hi).astype(np.float32)
        height, width = raw.shape

        def resize(values: np.ndarray) -> np.ndarray:
            if values.shape == raw.shape:
                return values
            return cv2.resize(values, (width, height), interpolation=cv2.INTER_LINEAR)

        probability = None
        if self.mask_head:
            probability = _sigmoid(resize(out_net[1].astype(np.float32)))
        full = apply_policy(policy, resize(net), raw, mask, self._has_depth(raw), probability)
        K_net = None if K is None else scale_intrinsics(K, (width, height), self.size)
        return Completion(depth=full.astype(np.float32), network_depth=net, raw=raw, K=K,
                          K_net=K_net, mask=probability)

    def check(self, rgb: np.ndarray, depth: np.ndarray, K: Any = None, mask: Any = None,
              depth_scale: float | None = None, policy: Policy | None = None,
              nonfinite: NonFinite = "error") -> None:
        """Run every check of :meth:`complete` without the network; raises
        :class:`InputError` on the first problem."""
        policy = check_policy(policy or self.policy, mask_head=self.mask_head)
        self._prepare(rgb, depth, K, mask, depth_scale, policy, nonfinite)

    def complete(self, rgb: np.ndarray, depth: np.ndarray, K: Any = None, mask: Any = None,
                 depth_scale: float | None = None, policy: Policy | None = None,
                 nonfinite: NonFinite = "error") -> Completion:
        """Complete one frame and return the :class:`Completion` (depth, network_depth,
        raw, K, K_net, and for a network with a mask head the transparency probability
        ``mask`` (H,W) float32 in [0, 1]).

        Args:
            rgb: (H,W,3) uint8 RGB.
            depth: (H,W) integer depth with ``depth_scale``, or float metres.
            K: (3,3) intrinsics of the input in pixels, optional (for ``K_net`` and point
                clouds).
            mask: (H,W) bool / 0-1 / 0-255, e.g. the transparent objects; needed by
                "fill-mask" (the other policies do not use it; "auto" uses the network's
                own mask).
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
        """Completed (H,W) float32 depth in metres; arguments as :meth:`complete` (which
        also returns the predicted transparency mask of a network with a mask head)."""
        return self.complete(rgb, depth, K, mask, depth_scale, policy, nonfinite).depth

    def complete_batch(self, rgbs: Sequence[np.ndarray], depths: Sequence[np.ndarray],
                       Ks: Sequence[Any] | None = None, masks: Sequence[Any] | None = None,
                       depth_scale: float | None = None, policy: Policy | None = None,
                       nonfinite: NonFinite = "error", batch_size: int | None = None
                       ) -> list[Completion]:
        """Complete many frames (each may have its own size), ``batch_size`` per forward
        pass (default the completer's :attr:`batch_size`). Every frame is checked before
        the first forward pass. Returns one :class:`Completion` per frame, in order, each
        with its (H,W) transparency probability ``mask`` when the network has a mask head
        (else None)."""
        policy = check_policy(policy or self.policy, mask_head=self.mask_head)
        _check_count("batch_size", batch_size)
        batch_size = batch_size or self.batch_size
        n = len(rgbs)
        if len(depths) != n or (Ks is not None and len(Ks) != n) or (
                masks is not None and len(masks) != n):
            raise InputError("rgbs, depths, Ks and masks must have the same length")
        prepared = [self._prepare(rgbs[i], depths[i], None if Ks is None else Ks[i],
                                  None if masks is None else masks[i], depth_scale, policy,
                                  nonfinite) for i in range(n)]
        results: list[Completion] = []
        for start in range(0, n, batch_size):
            chunk = prepared[start:start + batch_size]
            out = self.runner(np.stack([p[0] for p in chunk]), np.stack([p[1] for p in chunk]))
            if out.shape[1] != output_channels(self.mask_head):
                raise InputError(f"the network gave {out.shape[1]} output channels, expected "
                                 f"{output_channels(self.mask_head)} (an ONNX file exported "
                                 "by an older tode? export it again)")
            for (_, _, raw, mask, K), pred in zip(chunk, out, strict=True):
                results.append(self._finish(pred, raw, mask, K, policy))
        return results
