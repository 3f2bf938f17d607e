"""Pieces every network shares: input checks and padding to a size the network takes."""

from __future__ import annotations

import torch
import torch.nn.functional as F

#: smallest height and width any registered model accepts, in pixels
MIN_SIZE = 32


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
    """Pad (N,C,H,W) at the bottom and right up to multiples of ``multiple``.

    Returns the padded tensor and the original (H, W) for :func:`crop_to`.
    """
    h, w = x.shape[-2:]
    pad_h = (-h) % multiple
    pad_w = (-w) % multiple
    if pad_h or pad_w:
        x = F.pad(x, (0, pad_w, 0, pad_h), mode=mode)
    return x, (h, w)


def crop_to(x: torch.Tensor, size_hw: tuple[int, int]) -> torch.Tensor:
    """Crop (N,C,H,W) back to its top-left ``size_hw`` (H, W)."""
    return x[..., : size_hw[0], : size_hw[1]]
