"""The Swin Transformer encoder of TODE-Trans (patch size 2, four stages, from scratch).

Taken from timm: ``SwinTransformerBlock`` (norms, window attention with the relative
position bias, ReLU MLP, DropPath, parameter names identical to the authors'),
``PatchMerging`` (same sub-grid order and names as theirs), ``trunc_normal_``.

Our own: :class:`TodeSwinBlock._attn`. timm shifts first and pads after; the authors pad
to a multiple of the window first, roll the PADDED map and build the shifted-window mask
on the padded size (padded tokens are not masked out). Their released weights were trained
with that order, so it is reproduced exactly; the fused path of timm's attention
(``scaled_dot_product_attention``) is switched on.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from timm.layers import trunc_normal_
from timm.models.swin_transformer import (
    PatchMerging,
    SwinTransformerBlock,
    window_partition,
    window_reverse,
)
from torch import nn

#: the additive attention mask value between tokens of different shifted regions
MASK_VALUE = -100.0
#: timm only builds a block's mask from ``input_resolution`` when the mask is static; ours is
#: built per padded size in ``_attn``, so any placeholder resolution will do
_PLACEHOLDER_RESOLUTION = (7, 7)


def shifted_window_mask(height: int, width: int, window: int, shift: int,
                        device: torch.device) -> torch.Tensor:
    """Attention mask (num_windows, window^2, window^2) of 0 / MASK_VALUE for the shifted
    windows of a (height, width) map, both multiples of ``window``: tokens may attend only
    to tokens of the same region of the rolled map."""
    img = torch.zeros(1, height, width, 1, device=device)
    region = 0
    bounds = (slice(0, -window), slice(-window, -shift), slice(-shift, None))
    for hs in bounds:
        for ws in bounds:
            img[:, hs, ws, :] = region
            region += 1
    windows = window_partition(img, (window, window)).view(-1, window * window)
    diff = windows.unsqueeze(1) - windows.unsqueeze(2)
    return diff.masked_fill(diff != 0, MASK_VALUE)


class TodeSwinBlock(SwinTransformerBlock):
    """timm's Swin block with the authors' pad-then-shift window attention."""

    def __init__(self, dim: int, num_heads: int, window_size: int, shift_size: int,
                 mlp_ratio: float, drop_path: float) -> None:
        super().__init__(dim=dim, input_resolution=_PLACEHOLDER_RESOLUTION,
                         num_heads=num_heads, window_size=window_size, shift_size=shift_size,
                         always_partition=True, dynamic_mask=True, mlp_ratio=mlp_ratio,
                         qkv_bias=True, drop_path=drop_path, act_layer=nn.ReLU)
        self.attn.fused_attn = True
        self._mask_cache: dict[tuple[int, int, str], torch.Tensor] = {}

    def _mask(self, height: int, width: int, device: torch.device) -> torch.Tensor:
        key = (height, width, str(device))
        if key not in self._mask_cache:
            self._mask_cache[key] = shifted_window_mask(height, width, self.window_size[0],
                                                        self.shift_size[0], device)
        return self._mask_cache[key]

    def _attn(self, x: torch.Tensor) -> torch.Tensor:
        """Window attention of (B,H,W,C) features: pad, roll, attend, roll back, crop."""
        _, H, W, C = x.shape
        win = self.window_size[0]
        shift = self.shift_size[0]
        x = F.pad(x, (0, 0, 0, (-W) % win, 0, (-H) % win))
        _, Hp, Wp, _ = x.shape
        mask = None
        if shift:
            x = torch.roll(x, shifts=(-shift, -shift), dims=(1, 2))
            mask = self._mask(Hp, Wp, x.device).to(x.dtype)
        windows = window_partition(x, self.window_size).view(-1, win * win, C)
        windows = self.attn(windows, mask=mask).view(-1, win, win, C)
        x = window_reverse(windows, self.window_size, Hp, Wp)
        if shift:
            x = torch.roll(x, shifts=(shift, shift), dims=(1, 2))
        return x[:, :H, :W, :].contiguous()


class PatchEmbed(nn.Module):
    """Non-overlapping patch embedding: Conv2d(k = s = patch) then LayerNorm."""

    def __init__(self, in_chans: int, embed_dim: int, patch_size: int) -> None:
        super().__init__()
        self.proj = nn.Conv2d(in_chans, embed_dim, kernel_size=patch_size, stride=patch_size)
        self.norm = nn.LayerNorm(embed_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N,C,H,W) -> (N,H/p,W/p,embed_dim) channels-last tokens."""
        return self.norm(self.proj(x).permute(0, 2, 3, 1))


class SwinStage(nn.Module):
    """One encoder stage: optional patch merging at its START, then Swin blocks."""

    def __init__(self, in_dim: int, dim: int, depth: int, num_heads: int, window_size: int,
                 mlp_ratio: float, drop_path: Sequence[float], downsample: bool) -> None:
        super().__init__()
        self.downsample = PatchMerging(in_dim, out_dim=dim) if downsample else None
        self.blocks = nn.Sequential(*[
            TodeSwinBlock(dim, num_heads, window_size,
                          shift_size=0 if i % 2 == 0 else window_size // 2,
                          mlp_ratio=mlp_ratio, drop_path=drop_path[i])
            for i in range(depth)])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N,H,W,C_in) -> (N,H',W',C) channels-last."""
        if self.downsample is not None:
            x = self.downsample(x)
        return self.blocks(x)


class SwinEncoder(nn.Module):
    """Swin encoder returning the four stage outputs as (N,C,H,W) maps (no final norm).

    With the TODE defaults at 240x320 input: 24x120x160, 48x60x80, 96x30x40, 192x15x20.
    Input sides must be multiples of ``patch_size * 2**(len(depths) - 1)``;
    :class:`tode.models.tode_trans.TodeTrans` pads to that.
    """

    def __init__(self, in_chans: int = 4, patch_size: int = 2, embed_dim: int = 24,
                 depths: Sequence[int] = (2, 2, 6, 2), num_heads: Sequence[int] = (3, 6, 12, 24),
                 window_size: int = 7, mlp_ratio: float = 4.0, drop_path_rate: float = 0.1
                 ) -> None:
        super().__init__()
        self.patch_embed = PatchEmbed(in_chans, embed_dim, patch_size)
        rates = torch.linspace(0, drop_path_rate, sum(depths)).tolist()
        dims = [embed_dim * 2**i for i in range(len(depths))]
        self.dims = tuple(dims)
        self.layers = nn.ModuleList()
        start = 0
        for i, (depth, heads) in enumerate(zip(depths, num_heads, strict=True)):
            self.layers.append(SwinStage(dims[max(i - 1, 0)], dims[i], depth, heads, window_size,
                                         mlp_ratio, rates[start:start + depth],
                                         downsample=i > 0))
            start += depth

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        """(N,in_chans,H,W) -> four (N,C_i,H/(p 2^i),W/(p 2^i)) feature maps."""
        x = self.patch_embed(x)
        features = []
        for layer in self.layers:
            x = layer(x)
            features.append(x.permute(0, 3, 1, 2).contiguous())
        return features


def init_linear_and_norm(module: nn.Module) -> None:
    """The authors' init for the encoder: Linear trunc-normal(0.02) with zero bias,
    LayerNorm weight 1 and bias 0."""
    if isinstance(module, nn.Linear):
        trunc_normal_(module.weight, std=0.02)
        if module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.LayerNorm):
        nn.init.ones_(module.weight)
        nn.init.zeros_(module.bias)
