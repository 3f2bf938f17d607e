"""Complete the depth of your own RGB-D captures in one call.

>>> completer = DepthCompleter.from_checkpoint("tode.safetensors")
>>> depth_m = completer(rgb_uint8_hw3, depth_uint16_hw, depth_scale=1000.0)
>>> completer.mode  # this CPU's default, tode complete's (e.g. on an AVX2-only AMD EPYC)
'openvino-f32'
>>> completer.mode_description.split(";")[0]
'mode openvino-f32 (default: the fastest accuracy-preserving mode measured on this CPU'

The mode (an engine at a precision, :mod:`tode.deploy.modes`) is by default the one ``tode
complete`` picks on this CPU; ``mode="torch-f32"`` (:data:`tode.deploy.modes.EXACT_MODE`)
gives the checkpoint's exact float32 arithmetic.

What happens to a frame (``DepthCompleter.complete``; :meth:`DepthCompleter.prepare` is
steps 1-2, :meth:`DepthCompleter.complete_prepared` steps 3-4):

1. Checks: rgb is (H,W,3) uint8; depth is (H,W), integer with ``depth_scale`` (units per
   metre) or float metres; the same H, W; no NaN/inf (unless ``nonfinite="missing"``); at
   least one valid (> 0) depth. Failures raise :class:`tode.errors.InputError`.
2. Colour and raw depth become the network's inputs exactly as the training loaders make
   them (:meth:`Preprocessing.network_inputs
   <tode.data.preprocess.Preprocessing.network_inputs>` of the runner's
   :class:`~tode.data.preprocess.Preprocessing`, the one the checkpoint or export
   records: :attr:`DepthCompleter.preprocessing`): resized to the network size (default
   320x240; aspect ratio NOT kept, as the public datasets' tools resize 1280x720 to
   320x240), colour bilinear or area-averaged as the network was trained, depth with
   nearest neighbour so that holes and edges are not blurred into fake depths, and raw
   depth outside the model's ``depth_range`` (default 0-10 m) set to 0 (missing) in the
   network's input only. K is scaled to that size with
   :func:`tode.geometry.scale_intrinsics` (``Completion.K_net``).
3. The network runs on an engine (:mod:`tode.deploy.runners`: PyTorch, or ONNX Runtime or
   OpenVINO on an exported file), its output is clipped to the depth range and resized
   back to H x W (:mod:`tode.deploy.upsample`): by default bilinearly and then refined by
   a guided filter on the capture's colour image, which moves depth steps onto the colour
   edges (``upsample="bilinear"``: the bilinear resize alone; nearest would show blocks),
   and clipped again. At the network size nothing is resampled. A network with a mask
   head also gives the transparency logit, resized the same way and turned into the
   probability ``Completion.mask``.
4. The policy decides what to keep from the raw depth (:mod:`tode.deploy.policies`): by
   default ``auto`` for a network with a mask head (the network on the transparent objects
   it finds and where the raw depth is missing, the raw depth exactly elsewhere, at any
   range), ``replace`` (the network everywhere) for one without. A raw reading is valid
   where it is > 0, also outside the model's depth range (the camera's range is not the
   model's). A frame with no raw depth inside the model's range is passed through: its
   completed depth is the raw depth itself (``Completion.passed_through``).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from tode.data.io import NonFinite, depth_to_metres
from tode.data.preprocess import (
    RgbResize,
    in_depth_range,
    preprocessing_of,
)
from tode.deploy.modes import ModeChoice, choose_mode
from tode.deploy.policies import (
    MASK_HEAD_POLICIES,
    Policy,
    auto_weight,
    check_mask_given,
    check_policy,
    complete_by_policy,
    default_policy,
)
from tode.deploy.runners import (
    Runner,
    RunOptions,
    check_engine,
    checkpoint_header,
    either,
    engine_for_file,
    is_onnx_file,
    onnx_engines,
    output_channels,
)
from tode.deploy.upsample import DEFAULT_UPSAMPLE, Upsample, Upsampler, check_upsample
from tode.errors import InputError
from tode.geometry import pointcloud_from_depth, scale_intrinsics
from tode.models.heads import has_mask_head

#: frames per forward pass, of the library (:class:`DepthCompleter`) and of ``tode complete
#: --batch-size`` alike: one, because on the CPU a larger batch did not raise the
#: throughput (BENCHMARKS.md, Speed, benchmarks/speed.py on the 2-core Xeon: TODE-Trans
#: eager at 320x240 completes 1/0.279 s = 3.6 frames/s one at a time, median latency, and
#: 1.90 frames/s in batches of 8) and the engine modes are measured at batch 1; on a GPU a
#: larger ``batch_size`` may pay
DEFAULT_BATCH_SIZE = 1
#: the largest focal length or principal point (pixels) taken as intrinsics: a million
#: pixels is far beyond any camera's, and larger values overflow the point cloud
MAX_INTRINSICS_PX = 1e6


@dataclass
class PreparedFrame:
    """One checked frame, as :meth:`DepthCompleter.prepare` makes it: the network inputs
    ``rgb_net`` (3,h,w) float32 in [0, 1] and ``depth_net`` (1,h,w) float32 metres at the
    network size, the capture's ``rgb`` (H,W,3) uint8, ``raw`` (H,W) float32 metres,
    ``mask`` (H,W) bool (the caller's, or None) and ``K`` (3,3) float64 pixels (or None)."""

    rgb_net: np.ndarray
    depth_net: np.ndarray
    rgb: np.ndarray
    raw: np.ndarray
    mask: np.ndarray | None
    K: np.ndarray | None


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
        weight: (H,W) float32 in [0, 1], the network's share of each pixel of ``depth``
            under the policy (0: the raw depth exactly, 1: the network's), or None.
        passed_through: True when the frame had no raw depth inside the model's range:
            ``depth`` is then the raw depth itself and ``weight`` is 0 everywhere.
        raw_valid: (H,W) bool, the raw readings (``raw`` > 0, at any range), as the policy
            took them.
        auto_weight: (H,W) float32 in [0, 1], the weight the ``auto`` policy gives the
            network from ``mask`` alone (:func:`tode.deploy.policies.auto_weight`: the
            transparent region grown and feathered), worked out once for the policy and
            the picture of ``tode complete``; None for a network without the head or a
            policy that does not use it.
    """

    depth: np.ndarray
    network_depth: np.ndarray
    raw: np.ndarray
    K: np.ndarray | None
    K_net: np.ndarray | None
    mask: np.ndarray | None = None
    weight: np.ndarray | None = None
    passed_through: bool = False
    raw_valid: np.ndarray | None = None
    auto_weight: np.ndarray | None = None

    def pointcloud(self, rgb: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """(M,3) float32 camera-frame points in metres of the completed depth's valid pixels
        (and their (M,3) uint8 colours from ``rgb``); needs K."""
        if self.K is None:
            raise InputError("a point cloud needs the camera intrinsics K")
        return pointcloud_from_depth(self.depth, self.K, rgb)


def _check_K(K: Any) -> np.ndarray:
    """K as a float64 (3,3) array; InputError unless it is a finite 3x3 matrix of numbers
    (not complex, strings or ragged lists) with positive focal lengths."""
    try:
        K = np.asarray(K)
    except (TypeError, ValueError) as err:  # ragged nested sequences
        raise InputError(f"intrinsics must be a finite 3x3 matrix, got {err}") from None
    if K.dtype.kind in "iuf":
        K = K.astype(np.float64)
    if K.dtype != np.float64 or K.shape != (3, 3) or not np.all(np.isfinite(K)) \
            or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"intrinsics must be a finite 3x3 matrix with positive focal lengths, "
                         f"got {K.dtype} of shape {K.shape}")
    if np.abs(K).max() > MAX_INTRINSICS_PX:
        raise InputError(f"intrinsics hold {np.abs(K).max():.3g} pixels, beyond any camera's "
                         f"(at most {MAX_INTRINSICS_PX:g})")
    return K


def _checked_rgb(rgb: Any) -> np.ndarray:
    """``rgb`` as an array; InputError unless it is (H,W,3) uint8."""
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise InputError(f"rgb must be (H,W,3) uint8 RGB, got {rgb.shape} {rgb.dtype}")
    return rgb


def _check_mask_type(mask: Any) -> None:
    """InputError unless ``mask`` is None or (H,W) / (H,W,1) of bools or numbers."""
    if mask is not None and (np.ndim(mask) not in (2, 3)
                             or np.asarray(mask).dtype.kind not in "biuf"):
        raise InputError(f"mask must be (H,W) bool or numbers, got shape "
                         f"{np.shape(mask)} {np.asarray(mask).dtype}")


#: logits are clipped to +-this before the sigmoid: exp(80) is finite in float32 (5.5e34),
#: its probability 1.8e-35 a normal float (no denormals), and the probability of a logit
#: above 17 is 1 in float32 already
SIGMOID_LOGIT_LIMIT = 80.0


def _sigmoid(logit: np.ndarray) -> np.ndarray:
    """The probability 1 / (1 + exp(-logit)) of a logit, float32, in place on a copy.
    The logit is clipped first (:data:`SIGMOID_LOGIT_LIMIT`) so that exp never overflows;
    numpy's logaddexp form took 4.8 ms a 640x480 frame against 0.6 ms for this one (2
    cores of an AMD EPYC, family 25 model 1)."""
    out = np.clip(np.asarray(logit, np.float32), -SIGMOID_LOGIT_LIMIT, SIGMOID_LOGIT_LIMIT)
    np.negative(out, out=out)
    np.exp(out, out=out)
    out += np.float32(1)
    return np.reciprocal(out, out=out)


def _check_count(name: str, value: int | None) -> None:
    """InputError unless ``value`` is None or a whole number >= 1."""
    if value is not None and (int(value) != value or value < 1):
        raise InputError(f"{name} must be a whole number >= 1, got {value!r}")


class DepthCompleter:
    """Completes (H,W) depth maps of any size with a depth-completion network.

    Build it with :meth:`from_checkpoint`. Call it on one frame (returns (H,W) float32
    metres), :meth:`complete` for the details of one frame, :meth:`complete_batch` for
    many frames (any sizes; each batch runs as one forward pass), or :meth:`prepare` each
    frame as it is read and :meth:`complete_prepared` the stream of them (``tode
    complete``: each frame decoded and resized once).

    Threads: one completer may be shared by several threads. Its calls change no state of
    the completer, and every runner of :mod:`tode.deploy.runners` is safe to call from
    several threads at once (OpenVINO through a pool of inference requests), so each call
    gives, bit for bit, what it gives alone (``tests/test_deploy_threads.py``). A runner of
    your own must be thread-safe too; a generator of :meth:`complete_prepared` is for one
    thread at a time; setting the completer's attributes while other threads call it is
    not safe.

    Args:
        runner: the engine, ``runner(rgb (N,3,h,w), depth (N,1,h,w)) -> (N,1,h,w)`` float32
            metres, or (N,2,h,w) depth and transparency logit when its ``mask_head`` is
            true (:mod:`tode.deploy.runners`); its ``preprocessing`` (the package default
            when it has none) is the completer's, but for what the next three arguments
            give instead.
        size: the network input size (width, height) in pixels (None: the runner's).
        depth_range: the model's depth (lo, hi) in metres: the network is given the raw
            depth inside it only and its output is clipped to it (None: the runner's);
            what a policy keeps of the raw readings outside it:
            :mod:`tode.deploy.policies`.
        policy: default policy of the calls (see :data:`tode.deploy.policies.POLICIES`);
            None: "auto" when the runner has a mask head, else "replace"
            (:func:`~tode.deploy.policies.default_policy`).
        model_config: the network's config, for information.
        rgb_resize: colour resizing, as the network was trained ("bilinear" or "area";
            None: the runner's).
        batch_size: frames per forward pass of :meth:`complete_batch` and
            :meth:`complete_prepared` (default :data:`DEFAULT_BATCH_SIZE`).
        upsample: how the network's output is enlarged to the capture's size, "guided"
            (default) or "bilinear" (:mod:`tode.deploy.upsample`).
    """

    def __init__(self, runner: Runner, size: tuple[int, int] | None = None,
                 depth_range: tuple[float, float] | None = None,
                 policy: Policy | None = None, model_config: dict[str, Any] | None = None,
                 rgb_resize: RgbResize | None = None,
                 batch_size: int = DEFAULT_BATCH_SIZE,
                 upsample: Upsample = DEFAULT_UPSAMPLE) -> None:
        #: whether the network predicts the transparency mask (``Completion.mask``)
        self.mask_head = has_mask_head(runner)
        policy = check_policy(policy or default_policy(self.mask_head), mask_head=self.mask_head)
        _check_count("batch_size", batch_size)
        given = {"size": size, "depth_range": depth_range, "rgb_resize": rgb_resize}
        #: what a frame goes through on its way to the network: the runner's, with the
        #: arguments given (not None) over it (the one override rule,
        #: :meth:`~tode.data.preprocess.Preprocessing.override`)
        self.preprocessing = preprocessing_of(runner).override(
            **{k: v for k, v in given.items() if v is not None})
        self.runner = runner
        self.policy = policy
        self.model_config = dict(model_config or {})
        self.batch_size = int(batch_size)
        self.upsample = check_upsample(upsample)
        #: the mode the runner runs and why (:meth:`from_checkpoint` sets it; None for a
        #: runner given directly)
        self.mode_choice: ModeChoice | None = None

    @property
    def mode(self) -> str | None:
        """The mode that runs, ``engine-precision`` (e.g. ``openvino-f32``; None for a
        runner given directly)."""
        return None if self.mode_choice is None else self.mode_choice.mode.name

    @property
    def mode_description(self) -> str | None:
        """One line naming the mode, why it was chosen and the precision the engine really
        computes in (``runner.precision_ran``): the line ``tode complete`` prints on
        stderr; None for a runner given directly."""
        if self.mode_choice is None:
            return None
        ran = getattr(self.runner, "precision_ran", self.mode_choice.mode.precision)
        return self.mode_choice.describe(ran)

    @property
    def size(self) -> tuple[int, int]:
        """The network input size (width, height) in pixels."""
        return self.preprocessing.size

    @property
    def depth_range(self) -> tuple[float, float]:
        """The model's depth range (lo, hi) in metres: the network sees the raw depth
        inside it, and its output is clipped to it."""
        return self.preprocessing.depth_range

    @property
    def rgb_resize(self) -> RgbResize:
        """The colour resizing ("bilinear" or "area")."""
        return self.preprocessing.rgb_resize

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike[str], device: str = "cpu", *,
                        mode: str | None = None, engine: str | None = None,
                        precision: str | None = None, policy: Policy | None = None,
                        size: tuple[int, int] | None = None,
                        threads: int | None = None, onnx: str | os.PathLike[str] | None = None,
                        batch_size: int = DEFAULT_BATCH_SIZE,
                        upsample: Upsample = DEFAULT_UPSAMPLE) -> DepthCompleter:
        """A completer from any checkpoint ``tode eval`` takes, or from an exported ONNX file.

        Args:
            path: ``.safetensors`` / Lightning ``.ckpt`` / the authors' ``.tar``, or an
                ``.onnx`` written by ``tode export`` (run with ONNX Runtime unless
                ``engine="openvino"``).
            device: torch device for the PyTorch engine.
            mode: ``engine-precision`` (:func:`tode.deploy.modes.mode_names`), e.g.
                ``"torch-f32"``, the exact float32 arithmetic of the checkpoint
                (:data:`tode.deploy.modes.EXACT_MODE`). Default (no mode, engine or
                precision): the mode ``tode complete`` runs on this CPU, the fastest
                accuracy-preserving one measured (:func:`tode.deploy.modes.choose_mode`;
                torch f32 on a CUDA device). :attr:`mode` and :attr:`mode_description` say
                which ran.
            engine: instead of ``mode``: a registered engine, "torch", "onnxruntime" or
                "openvino" (:func:`tode.deploy.runners.engine_names`). The last two run an
                ONNX file:
                ``path`` itself, ``onnx``, or else the checkpoint exported at the network
                size once and kept in :func:`tode.deploy.cache.cache_dir` (no separate
                ``tode export`` step; later calls on the same file and size reuse it).
                Each is built through its registry entry
                (:meth:`tode.deploy.runners.Engine.open`).
            precision: compute precision, one the engine supports (see
                :mod:`tode.deploy.runners`; default "f32" with ``engine``, else the default
                mode's; with no engine, the default mode's engine); "int8" needs the
                checkpoint's
                calibration beside it, :mod:`tode.deploy.quantize`). What really ran is
                ``completer.runner.precision_ran``.
            policy: the default policy (see :data:`tode.deploy.policies.POLICIES`); None:
                "auto" for a network with a mask head, else "replace". "auto" for a
                network without the head raises InputError.
            size: network input size (width, height) in pixels; default the size of the
                runner's preprocessing (the checkpoint's or export's record, else
                320x240). An ONNX file fixes its own size.
            threads: CPU threads of ONNX Runtime / OpenVINO (default: their own choice).
            onnx: the .onnx file exported from this checkpoint, for the ONNX engines when
                ``path`` is not one (the preprocessing then comes from the file, which
                recorded the checkpoint's when it was exported).
            batch_size: frames per forward pass of :meth:`complete_batch` and
                :meth:`complete_prepared` (default :data:`DEFAULT_BATCH_SIZE`).
            upsample: "guided" (default) or "bilinear", see :mod:`tode.deploy.upsample`.

        Bad arguments (unknown mode or engine, a precision the engine lacks, ``onnx`` with
        the torch engine, threads < 1, ...) raise :class:`InputError`.
        """
        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: checkpoint not found")
        choice = choose_mode(mode, engine, precision, device, checkpoint=path)
        is_onnx = is_onnx_file(path)
        # an ONNX file given to the torch engine runs in ONNX Runtime
        choice = replace(choice, mode=replace(choice.mode,
                                              engine=engine_for_file(choice.mode.engine, path)))
        engine, precision = choice.mode.engine, choice.mode.precision
        spec = check_engine(engine, precision, device)
        _check_count("threads", threads)
        _check_count("batch_size", batch_size)
        check_upsample(upsample)
        if onnx is not None and (is_onnx or not spec.runs_onnx):
            raise InputError("onnx=<file.onnx> goes with a checkpoint and engine "
                             f"{either(onnx_engines())}")
        options = RunOptions(precision=precision, device=device, threads=threads,
                             size=None if size is None else (int(size[0]), int(size[1])),
                             onnx=None if onnx is None else Path(onnx))
        model = None
        # the ONNX engines read a safetensors checkpoint's header only: with its export
        # cached, neither torch nor the weights are loaded
        header = checkpoint_header(path) if spec.runs_onnx and not is_onnx else None
        if header is not None:
            config = header[0]
            mask_head = has_mask_head(config)
        elif not is_onnx:
            from tode.models import load_checkpoint

            model = load_checkpoint(path, "cpu" if spec.runs_onnx else device)
            config = model.model_config
            mask_head = has_mask_head(model)
        if policy is not None and spec.runs_onnx and not is_onnx:  # before an export (seconds)
            check_policy(policy, mask_head=mask_head)
        runner = spec.build(path, options, model)  # engine and precision checked above
        if is_onnx:
            config = runner.model_config
        onnx_size = runner.preprocessing.size if spec.runs_onnx else None
        if onnx_size and size and tuple(size) != onnx_size:
            raise InputError(f"{onnx or path}: exported for {onnx_size[0]}x{onnx_size[1]}, "
                             f"not {size[0]}x{size[1]}")
        completer = cls(runner, size, None, policy, config, None, batch_size, upsample)
        completer.mode_choice = choice
        return completer

    @classmethod
    def from_pretrained(cls, name: str | None = None, device: str = "cpu", **options: Any
                        ) -> DepthCompleter:
        """A completer with a model bundled in the package (no download): ``name`` from
        :func:`tode.list_pretrained` (None: the default, docs/pretrained.md); ``options``
        as :meth:`from_checkpoint` takes them (``mode``, ``policy``, ``size``, ...): by
        default the mode ``tode complete`` runs on this CPU, ``mode="torch-f32"`` for exact
        float32."""
        from tode.pretrained import pretrained_path

        return cls.from_checkpoint(pretrained_path(name), device, **options)

    def in_model_range(self, raw: np.ndarray) -> np.ndarray:
        """Bool (H,W): the raw depths (H,W) metres the network is given, the training
        loaders' rule (inside the model's depth range, not missing)."""
        return in_depth_range(raw, self.depth_range) & (raw > 0)

    def _call_policy(self, policy: Policy | None) -> Policy:
        """The policy of one call: the completer's (checked when it was built) when
        ``policy`` is None, else ``policy`` checked against this network."""
        if policy is None:
            return self.policy
        return check_policy(policy, mask_head=self.mask_head)

    def prepare(self, rgb: np.ndarray, depth: np.ndarray, K: Any = None, mask: Any = None,
                depth_scale: float | None = None, nonfinite: NonFinite = "error"
                ) -> PreparedFrame:
        """Check one frame and make its network inputs (steps 1-2 of the module's list):
        every check of :meth:`complete` but the policy's, the one place the sizes of
        colour, depth and mask are compared. Arguments as :meth:`complete`; bad input
        raises :class:`InputError`. :meth:`complete_prepared` completes the result."""
        rgb = _checked_rgb(rgb)
        _check_mask_type(mask)
        return self._prepare(rgb, depth_to_metres(depth, depth_scale, nonfinite), K, mask)

    def prepare_metres(self, rgb: np.ndarray, depth: np.ndarray, K: Any = None,
                       mask: Any = None) -> PreparedFrame:
        """:meth:`prepare` of a frame whose depth a source has already converted once:
        ``depth`` (H,W) float32 metres, 0 = missing, no NaN/inf
        (:func:`tode.data.io.depth_to_metres` as the file readers and the robot sources
        apply it), used as it is; the other checks as :meth:`prepare`."""
        rgb = _checked_rgb(rgb)
        _check_mask_type(mask)
        if not isinstance(depth, np.ndarray) or depth.dtype != np.float32 or depth.ndim != 2:
            raise InputError(f"depth in metres must be an (H,W) float32 array, got "
                             f"{np.shape(depth)} {getattr(depth, 'dtype', type(depth))}")
        return self._prepare(rgb, depth, K, mask)

    def _prepare(self, rgb: np.ndarray, raw: np.ndarray, K: Any, mask: Any) -> PreparedFrame:
        """The checks of :meth:`prepare` on the depth ``raw`` (H,W) float32 metres, and the
        network inputs."""
        if raw.shape != rgb.shape[:2]:
            raise InputError(f"colour is {rgb.shape[1]}x{rgb.shape[0]} but depth is "
                             f"{raw.shape[1]}x{raw.shape[0]} pixels")
        if not (raw > 0).any():
            raise InputError("depth has no valid value (every pixel is 0: missing)")
        if mask is not None:
            mask = np.asarray(mask)
            if mask.ndim == 3 and mask.shape[2] == 1:
                mask = mask[..., 0]
            if mask.shape != raw.shape:
                raise InputError(f"mask is {mask.shape[1]}x{mask.shape[0]} but depth is "
                                 f"{raw.shape[1]}x{raw.shape[0]} pixels")
            mask = mask.astype(bool)
        K_checked = None if K is None else _check_K(K)
        rgb_net, depth_net = self.preprocessing.network_inputs(rgb, raw)
        return PreparedFrame(rgb_net, depth_net, rgb, raw, mask, K_checked)

    def _finish(self, out_net: np.ndarray, frame: PreparedFrame, policy: Policy
                ) -> Completion:
        """One frame's :class:`Completion` from the runner's (C,h,w) output ``out_net``."""
        lo, hi = self.depth_range
        net = np.clip(out_net[0], lo, hi).astype(np.float32)
        raw = frame.raw
        raw_valid = raw > 0
        resize = Upsampler(self.upsample, frame.rgb, net.shape)
        probability = auto = None
        if self.mask_head:
            probability = _sigmoid(resize(out_net[1].astype(np.float32)))
            if policy in MASK_HEAD_POLICIES:  # only the policies that use it pay for it
                auto = auto_weight(probability)
        passed_through = not self.in_model_range(raw).any()
        if passed_through:  # nothing anchors the network: the user's depth as it is
            full, weight = raw.copy(), np.zeros(raw.shape, np.float32)
        else:
            full, weight = complete_by_policy(policy, np.clip(resize.depth(net), lo, hi), raw,
                                              frame.mask, raw_valid, probability,
                                              self.depth_range, auto)
        K_net = None if frame.K is None else scale_intrinsics(frame.K, raw.shape[::-1],
                                                              self.size)
        return Completion(depth=full.astype(np.float32), network_depth=net, raw=raw,
                          K=frame.K, K_net=K_net, mask=probability, weight=weight,
                          passed_through=passed_through, raw_valid=raw_valid,
                          auto_weight=auto)

    def check(self, rgb: np.ndarray, depth: np.ndarray, K: Any = None, mask: Any = None,
              depth_scale: float | None = None, policy: Policy | None = None,
              nonfinite: NonFinite = "error") -> None:
        """Run every check of :meth:`complete` without the network; raises
        :class:`InputError` on the first problem."""
        policy = self._call_policy(policy)
        check_mask_given(policy, mask is not None)
        self.prepare(rgb, depth, K, mask, depth_scale, nonfinite)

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
        n = len(rgbs)
        if len(depths) != n or (Ks is not None and len(Ks) != n) or (
                masks is not None and len(masks) != n):
            raise InputError("rgbs, depths, Ks and masks must have the same length")
        policy = self._call_policy(policy)
        _check_count("batch_size", batch_size)
        prepared = [self.prepare(rgbs[i], depths[i], None if Ks is None else Ks[i],
                                 None if masks is None else masks[i], depth_scale, nonfinite)
                    for i in range(n)]
        return list(self._complete(prepared, policy, batch_size or self.batch_size))

    def complete_prepared(self, frames: Iterable[PreparedFrame], policy: Policy | None = None,
                          batch_size: int | None = None) -> Iterator[Completion]:
        """Complete frames made by :meth:`prepare` as they come: ``frames`` may be a
        generator that reads each frame only when the previous batch is done. Yields one
        :class:`Completion` per frame, in order, after the forward pass of its batch of
        ``batch_size`` (default the completer's :attr:`batch_size`). The policy and the
        batch size are checked before the first frame is taken."""
        policy = self._call_policy(policy)
        _check_count("batch_size", batch_size)
        return self._complete(frames, policy, batch_size or self.batch_size)

    def _complete(self, frames: Iterable[PreparedFrame], policy: Policy, batch_size: int
                  ) -> Iterator[Completion]:
        """The one loop over batches of :meth:`complete_batch` and
        :meth:`complete_prepared`."""
        chunk: list[PreparedFrame] = []
        for frame in frames:
            check_mask_given(policy, frame.mask is not None)
            chunk.append(frame)
            if len(chunk) == batch_size:
                yield from self._run(chunk, policy)
                chunk = []
        if chunk:
            yield from self._run(chunk, policy)

    def _run(self, chunk: Sequence[PreparedFrame], policy: Policy) -> list[Completion]:
        """One forward pass over ``chunk`` and each frame's :class:`Completion`."""
        out = self.runner(np.stack([p.rgb_net for p in chunk]),
                          np.stack([p.depth_net for p in chunk]))
        if out.shape[1] != output_channels(self.mask_head):
            raise InputError(f"the network gave {out.shape[1]} output channels, expected "
                             f"{output_channels(self.mask_head)} (an ONNX file exported "
                             "by an older tode? export it again)")
        return [self._finish(pred, frame, policy) for frame, pred in zip(chunk, out,
                                                                           strict=True)]
