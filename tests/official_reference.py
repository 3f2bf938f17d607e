"""An independent, plain-PyTorch re-statement of the authors' TODE-Trans network, written
from the reference note (not from timm and not from tode.models), used as the oracle for
checkpoint import. It keeps their module names, their persistent relative position index,
their unused final norm and 1000-class head, their pad-then-shift window attention and their
``BatchNorm2d(C, C)`` eps slip.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

WINDOW = 7


def partition(x: torch.Tensor, w: int) -> torch.Tensor:
    b, h, ww, c = x.shape
    x = x.view(b, h // w, w, ww // w, w, c).permute(0, 1, 3, 2, 4, 5)
    return x.reshape(-1, w * w, c)


def unpartition(x: torch.Tensor, w: int, b: int, h: int, ww: int) -> torch.Tensor:
    x = x.view(b, h // w, ww // w, w, w, -1).permute(0, 1, 3, 2, 4, 5)
    return x.reshape(b, h, ww, -1)


class Attention(nn.Module):
    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.scale = (dim // heads) ** -0.5
        self.relative_position_bias_table = nn.Parameter(
            torch.randn((2 * WINDOW - 1) ** 2, heads) * 0.02)
        coords = torch.stack(torch.meshgrid(torch.arange(WINDOW), torch.arange(WINDOW),
                                            indexing="ij")).flatten(1)
        rel = (coords[:, :, None] - coords[:, None, :]).permute(1, 2, 0) + (WINDOW - 1)
        index = rel[..., 0] * (2 * WINDOW - 1) + rel[..., 1]
        self.register_buffer("relative_position_index", index)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        b, n, c = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, c // self.heads).permute(2, 0, 3, 1, 4)
        attn = (q * self.scale) @ k.transpose(-2, -1)
        bias = self.relative_position_bias_table[self.relative_position_index.view(-1)]
        attn = attn + bias.view(n, n, -1).permute(2, 0, 1).unsqueeze(0)
        if mask is not None:
            nw = mask.shape[0]
            attn = attn.view(b // nw, nw, self.heads, n, n) + mask[None, :, None]
            attn = attn.view(b, self.heads, n, n)
        out = attn.softmax(-1) @ v
        return self.proj(out.transpose(1, 2).reshape(b, n, c))


class Mlp(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, 4 * dim)
        self.fc2 = nn.Linear(4 * dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.relu(self.fc1(x)))


class Block(nn.Module):
    def __init__(self, dim: int, heads: int, shift: int) -> None:
        super().__init__()
        self.shift = shift
        self.norm1 = nn.LayerNorm(dim)
        self.attn = Attention(dim, heads)
        self.norm2 = nn.LayerNorm(dim)
        self.mlp = Mlp(dim)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        b, h, w, _ = x.shape
        y = self.norm1(x)
        y = F.pad(y, (0, 0, 0, (-w) % WINDOW, 0, (-h) % WINDOW))
        hp, wp = y.shape[1:3]
        if self.shift:
            y = torch.roll(y, (-self.shift, -self.shift), (1, 2))
        y = self.attn(partition(y, WINDOW), mask if self.shift else None)
        y = unpartition(y, WINDOW, b, hp, wp)
        if self.shift:
            y = torch.roll(y, (self.shift, self.shift), (1, 2))
        x = x + y[:, :h, :w]
        return x + self.mlp(self.norm2(x))


def shift_mask(hp: int, wp: int, shift: int) -> torch.Tensor:
    img = torch.zeros(1, hp, wp, 1)
    cnt = 0
    for hs in (slice(0, -WINDOW), slice(-WINDOW, -shift), slice(-shift, None)):
        for ws in (slice(0, -WINDOW), slice(-WINDOW, -shift), slice(-shift, None)):
            img[:, hs, ws] = cnt
            cnt += 1
    win = partition(img, WINDOW).squeeze(-1)
    m = win[:, None, :] - win[:, :, None]
    return m.masked_fill(m != 0, -100.0).masked_fill(m == 0, 0.0)


class Merge(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(4 * dim)
        self.reduction = nn.Linear(4 * dim, 2 * dim, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = torch.cat([x[:, 0::2, 0::2], x[:, 1::2, 0::2], x[:, 0::2, 1::2], x[:, 1::2, 1::2]], -1)
        return self.reduction(self.norm(x))


class Layer(nn.Module):
    def __init__(self, dim: int, depth: int, heads: int, merge: bool) -> None:
        super().__init__()
        self.downsample = Merge(dim // 2) if merge else None
        self.blocks = nn.ModuleList(Block(dim, heads, 0 if i % 2 == 0 else WINDOW // 2)
                                    for i in range(depth))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.downsample is not None:
            x = self.downsample(x)
        hp = -(-x.shape[1] // WINDOW) * WINDOW
        wp = -(-x.shape[2] // WINDOW) * WINDOW
        mask = shift_mask(hp, wp, WINDOW // 2)
        for blk in self.blocks:
            x = blk(x, mask)
        return x


class PatchEmbed(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.proj = nn.Conv2d(4, 24, 2, 2)
        self.norm = nn.LayerNorm(24)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(self.proj(x).permute(0, 2, 3, 1))


class Swin(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.patch_embed = PatchEmbed()
        self.layers = nn.ModuleList(Layer(24 * 2**i, d, h, i > 0)
                                    for i, (d, h) in enumerate(zip((2, 2, 6, 2), (3, 6, 12, 24),
                                                                   strict=True)))
        self.norm = nn.LayerNorm(192)
        self.head = nn.Linear(192, 1000)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.patch_embed(x)
        outs = []
        for layer in self.layers:
            x = layer(x)
            outs.append(x.permute(0, 3, 1, 2))
        return outs


class Up(nn.Module):
    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self._net = nn.Sequential(nn.Conv2d(cin, cin, 3, 1, 1), nn.BatchNorm2d(cin), nn.LeakyReLU(),
                                  nn.Conv2d(cin, cin, 3, 1, 1), nn.BatchNorm2d(cin), nn.LeakyReLU())
        self.up_net = nn.Sequential(nn.ConvTranspose2d(cin, cout, 2, 2),
                                    nn.BatchNorm2d(cout, cout), nn.ReLU())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.up_net(self._net(x) + x)


class Decoder(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.up1 = Up(192, 128)
        self.up2 = Up(224, 128)
        self.up3 = Up(176, 128)
        self.up4 = Up(152, 64)


class OfficialTode(nn.Module):
    """Their network at 240x320 (their pools are hard-coded to that size)."""

    def __init__(self) -> None:
        super().__init__()
        self.encoder = Swin()
        self.decoder = Decoder()
        self.final = nn.Sequential(nn.Conv2d(64, 64, 3, 1, 1), nn.BatchNorm2d(64, 64), nn.ReLU(),
                                   nn.Conv2d(64, 1, 3, 1, 1), nn.ReLU())
        self.pools = [nn.AvgPool2d(2) for _ in range(3)]

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        f1, f2, f3, f4 = self.encoder(torch.cat([rgb, depth], 1))
        f2 = self.pools[0](f1.mean(1, keepdim=True)) * f2
        f3 = self.pools[1](f2.mean(1, keepdim=True)) * f3
        f4 = self.pools[2](f3.mean(1, keepdim=True)) * f4
        x = self.decoder.up1(f4)
        x = self.decoder.up2(torch.cat([x, f3], 1))
        x = self.decoder.up3(torch.cat([x, f2], 1))
        x = self.decoder.up4(torch.cat([x, f1], 1))
        return self.final(x)


def randomise(model: nn.Module, seed: int = 0) -> nn.Module:
    """Give every parameter and BN statistic random, well-scaled values."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in model.named_parameters():
            scale = 0.5 / max(p.shape[-1], 1) ** 0.5 if p.dim() > 1 else 0.1
            offset = 1.0 if name.endswith("norm1.weight") else 0.0
            p.copy_(torch.randn(p.shape, generator=gen) * scale + offset)
        for mod in model.modules():
            if isinstance(mod, nn.BatchNorm2d):
                mod.running_mean.copy_(torch.randn(mod.running_mean.shape, generator=gen) * 0.1)
                mod.running_var.copy_(torch.rand(mod.running_var.shape, generator=gen) + 0.5)
    return model
