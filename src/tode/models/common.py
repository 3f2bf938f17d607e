"""Pieces every network shares: input checks and padding to a size the network takes."""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

#: smallest height and width any registered model accepts, in pixels
MIN_SIZE = 32
#: BatchNorm epsilon of PyTorch's default: what ``bn_eps="standard"`` means for every model
STANDARD_BN_EPS = 1e-5
#: the ``bn_eps`` option every model takes: "standard" or a positive epsilon for all of its
#: BatchNorms (``tode`` adds "official", the authors' values)
BnEps = float | Literal["standard"]
#: ``pad_mode`` names (those of ``nn.Conv2d(padding_mode=...)``) -> ``F.pad`` modes
PAD_MODES: dict[str, str] = {"zeros": "constant", "reflect": "reflect",
                             "replicate": "replicate", "circular": "circular"}


def bn_epsilon(bn_eps: BnEps) -> float:
    """The BatchNorm epsilon a ``bn_eps`` option names: "standard" -> STANDARD_BN_EPS, a
    positive number -> itself; anything else raises ``ValueError``."""
    if bn_eps == "standard":
        return STANDARD_BN_EPS
    if isinstance(bn_eps, bool) or not isinstance(bn_eps, int | float) or not bn_eps > 0:
        raise ValueError(f"bn_eps must be 'standard' or a positive number, got {bn_eps!r}")
    return float(bn_eps)


def check_pad_mode(pad_mode: str) -> str:
    """Return ``pad_mode`` if it is one of PAD_MODES, else raise ``ValueError``."""
    if pad_mode not in PAD_MODES:
        raise ValueError(f"pad_mode must be one of {sorted(PAD_MODES)}, got {pad_mode!r}")
    return pad_mode


def _is_tracing() -> bool:
    return bool(torch.jit.is_tracing() or torch.jit.is_scripting()
                or torch.compiler.is_compiling() or torch.compiler.is_exporting())


def check_inputs(rgb: torch.Tensor, depth: torch.Tensor, *, check_finite: bool = True) -> None:
    """Raise ``ValueError`` naming the problem unless rgb is (N,3,H,W) and depth (N,1,H,W),
    both floating point, the same N, H and W, H and W >= MIN_SIZE, and (eagerly) finite.

    Skipped while tracing, compiling or exporting, where data-dependent checks cannot run.
    """
    if _is_tracing():
        return
    for name, tensor, channels in (("rgb", rgb, 3), ("depth", depth, 1)):
        if not isinstance(tensor, torch.Tensor):
            raise ValueError(f"{name} must be a torch.Tensor, got {type(tensor).__name__}")
        if tensor.dim() != 4 or tensor.shape[1] != channels:
            raise ValueError(f"{name} must be (N,{channels},H,W), got {tuple(tensor.shape)}")
        if not tensor.is_floating_point():
            raise ValueError(f"{name} must be a float tensor, got {tensor.dtype}")
    if rgb.shape[0] != depth.shape[0] or rgb.shape[2:] != depth.shape[2:]:
        raise ValueError(f"rgb {tuple(rgb.shape)} and depth {tuple(depth.shape)} differ in "
                         "batch or size")
    h, w = rgb.shape[2:]
    if h < MIN_SIZE or w < MIN_SIZE:
        raise ValueError(f"input is {w}x{h} pixels; at least {MIN_SIZE}x{MIN_SIZE} is needed")
    if check_finite:
        for name, tensor in (("rgb", rgb), ("depth", depth)):
            if not bool(torch.isfinite(tensor).all()):
                raise ValueError(f"{name} contains NaN or inf; readers must turn them into "
                                 "missing depth (0) first")


def pad_to_multiple(x: torch.Tensor, multiple: int, mode: str = "replicate"
                    ) -> tuple[torch.Tensor, tuple[int, int]]:
    """Pad (N,C,H,W) at the bottom and right up to multiples of ``multiple``; ``mode`` is
    one of PAD_MODES ("zeros", "reflect", "replicate", "circular").

    Returns the padded tensor and the original (H, W) for :func:`crop_to`.
    """
    h, w = x.shape[-2:]
    pad_h = (-h) % multiple
    pad_w = (-w) % multiple
    if pad_h or pad_w:
        x = F.pad(x, (0, pad_w, 0, pad_h), mode=PAD_MODES[check_pad_mode(mode)])
    return x, (h, w)


def float32_layer(layer: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """Run ``layer`` on ``x`` in float32 with autocast switched off.

    The last layer of every depth head goes through this: under bf16 autocast its output
    would be rounded to bf16, whose steps are 7.8 mm between 1 and 2 m (as large as the
    paper's MAE). Only the output layer and what follows it stay in float32.
    Outside autocast the layer runs in the input's own dtype, so a model moved to float64
    (gradient checks, parity tests) stays float64.
    """
    if not torch.is_autocast_enabled(x.device.type):
        return layer(x)
    with torch.autocast(x.device.type, enabled=False):
        return layer(x.float())


def crop_to(x: torch.Tensor, size_hw: tuple[int, int]) -> torch.Tensor:
    """Crop (N,C,H,W) back to its top-left ``size_hw`` (H, W)."""
    return x[..., : size_hw[0], : size_hw[1]]


#: pyramid levels of :func:`fill_missing_depth` (2^8 = 256: a hole up to that many pixels
#: across at the network size is filled from its surroundings)
FILL_LEVELS = 8


#: :func:`fill_missing_depth` weighs valid depths by depth^-power: holes on transparent
#: objects are closer than the surfaces around them, so nearer neighbours count more
FILL_DEPTH_POWER = 4.0


#: how :func:`fill_missing_depth` brings a coarse level up to the next finer one
FillInterpolation = Literal["nearest", "bilinear"]


def fill_missing_depth(depth: torch.Tensor, levels: int = FILL_LEVELS,
                       power: float = FILL_DEPTH_POWER,
                       interpolation: FillInterpolation = "nearest") -> torch.Tensor:
    """Fill the holes (0) of depth (N,1,H,W) metres by push-pull: valid values are averaged
    down an image pyramid (per level, the 2x2 mean of the valid pixels weighted by
    depth^-``power``), then each hole takes the value of the finest level that has valid
    pixels near it, blended by their share.
    ``interpolation`` brings each coarse level up: "nearest" (what ``residual="filled"``
    trained with) leaves a large hole as squares of a coarse level's cells, "bilinear"
    (``residual="filled-smooth"``) fills it with a surface that has no steps.
    Valid pixels are kept exactly; an all-missing map stays 0. No parameters, and
    traceable/exportable (pooling and nearest or bilinear resizing only).

    Written here because the libraries at hand (OpenCV's inpainting) run on numpy, outside
    the network and its export.
    """
    valid = (depth > 0).to(depth.dtype)
    weighted = valid * torch.where(valid > 0, depth, torch.ones_like(depth)).pow(-power)
    shares, sums, weights = [valid], [depth * weighted], [weighted]
    for _ in range(levels):
        if min(sums[-1].shape[-2:]) < 2:
            break
        shares.append(F.avg_pool2d(shares[-1], 2, ceil_mode=True))
        sums.append(F.avg_pool2d(sums[-1], 2, ceil_mode=True))
        weights.append(F.avg_pool2d(weights[-1], 2, ceil_mode=True))
    tiny = torch.finfo(depth.dtype).tiny
    filled = sums[-1] / weights[-1].clamp_min(tiny)
    for share, total, weight in zip(reversed(shares[:-1]), reversed(sums[:-1]),
                                    reversed(weights[:-1]), strict=True):
        coarse = (F.interpolate(filled, size=total.shape[-2:], mode="nearest")
                  if interpolation == "nearest" else
                  F.interpolate(filled, size=total.shape[-2:], mode="bilinear",
                                align_corners=False))
        filled = share * (total / weight.clamp_min(tiny)) + (1 - share) * coarse
    return torch.where(valid > 0, depth, filled)


def split_output(output: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
    """A network's output (N,1,H,W) depth, or (N,2,H,W) depth + transparency logit (a
    model with a mask head), -> (depth (N,1,H,W) metres, logit (N,1,H,W) or None).

    The logit is that of the probability that a pixel belongs to a transparent object
    (``torch.sigmoid`` gives the probability)."""
    if output.dim() != 4 or output.shape[1] not in (1, 2):
        raise ValueError(f"a depth network's output is (N,1,H,W) or (N,2,H,W), got "
                         f"{tuple(output.shape)}")
    if output.shape[1] == 1:
        return output, None
    return output[:, :1], output[:, 1:]
