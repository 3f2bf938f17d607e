"""DFNet, the Depth Filler Network of TransCG (Fang et al., RA-L 2022), as a baseline.

Our own implementation from the published description (docs/models-baselines.md). The
network is a small dense-block U-Net over RGB + raw depth:

==========  =====================================================  =================
part        layers                                                 scale (of input)
==========  =====================================================  =================
stem        conv3x3 stride 2, 4 -> 64, BN, ReLU                    1/2
level l     skip: conv3x3 64->64 -> dense[feat, depth_l] ->        skip 1/2^l
(l=1..3)    conv3x3 k->64; normal: the same, last conv stride 2    normal 1/2^(l+1)
bottleneck  conv3x3 64->64 -> dense[feat, depth_4] -> conv3x3 k->64  1/16
up level j  conv3x3 (64, or 128 with the matching skip) -> 64 ->   1/2^(5-j) ->
(j=1..4)    dense[feat, depth] -> DUC (conv3x3 k->256, BN, ReLU,   1/2^(4-j)
            PixelShuffle x2)
head        conv3x3 64->64, BN, ReLU, conv1x1 64->1                1
==========  =====================================================  =================

Every conv3x3 / conv1x1 above except the last is followed by BN and ReLU; a dense block
has L = 5 layers of growth k = 12, each conv1x1 -> 4k -> BN -> ReLU -> conv3x3 -> k -> BN
-> ReLU, layer i seeing 64 + 1 + i*k channels (block input = features + the raw depth
nearest-downsampled to that scale) and the block returning only its last layer's k
channels. ``depth_l`` is the raw depth at scale 1/2^l.

What the description leaves open, and how it is decided here:

* Biases and BN placement. With a bias on every convolution (even those followed by BN)
  and BN after every convolution but the last, the count is exactly the authors'
  1,251,197 parameters (and 22.29 GFLOPs at 320x240, their 22.3). The biases in front of
  BN are redundant but kept so the layout and count match theirs; without them the count
  would be 1,245,593.
* Input scaling. The authors' inference script clips, hole-fills and min-max normalises
  the depth before the network; that is pre-processing, not part of the network. Our
  loaders deliver depth in metres already in a working range, so the network takes
  rgb in [0, 1] and depth in metres as they are (BN right after the stem absorbs the
  scale) and predicts the completed depth directly in metres, not a residual: a residual
  on raw depth would have to invent the whole value in holes, where raw depth is 0.
* Output sign. The description ends with conv1x1 -> 1; to guarantee non-negative depth
  we apply softplus (smooth, so gradients never vanish as they would behind a ReLU clamp).
* Odd sizes. The network needs H and W divisible by 16 (stem + three stride-2 levels);
  other sizes are padded by edge replication at the bottom/right and cropped back.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from tode.models.common import (
    BnEps,
    bn_epsilon,
    check_inputs,
    crop_to,
    float32_layer,
    pad_to_multiple,
)
from tode.models.heads import DEPTH_ONLY
from tode.models.registry import register_model

#: channels of the RGB input
RGB_CHANNELS = 3
#: channels of the raw depth, concatenated to the stem's and every dense block's input
DEPTH_CHANNELS = 1
#: default width of the feature maps between dense blocks
DEFAULT_HIDDEN_CHANNELS = 64
#: default number of layers per dense block (L)
DEFAULT_DENSE_LAYERS = 5
#: default growth rate of a dense block (k)
DEFAULT_GROWTH = 12
#: a dense layer's conv1x1 widens to this many times the growth rate
DENSE_BOTTLENECK_FACTOR = 4
#: encoder levels, each with a stride-2 "normal" branch
ENCODER_LEVELS = 3
#: decoder levels: one more than the encoder, undoing the stem's stride as well
DECODER_LEVELS = ENCODER_LEVELS + 1
#: downsampling of the stem and of each level; the decoder's pixel-shuffle factor
SCALE_STEP = 2
#: H and W the network itself needs to be multiples of: stem plus three levels, 2**4
SIZE_MULTIPLE = SCALE_STEP ** DECODER_LEVELS


def _conv_bn_relu(in_channels: int, out_channels: int, kernel_size: int, bn_eps: float,
                  stride: int = 1) -> nn.Sequential:
    """conv (with bias, as the authors' count needs) -> BN -> ReLU, 'same' padding."""
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, kernel_size, stride=stride,
                  padding=kernel_size // 2, bias=True),
        nn.BatchNorm2d(out_channels, eps=bn_eps),
        nn.ReLU(inplace=True),
    )


class DenseBlock(nn.Module):
    """L densely connected layers; returns only the last layer's ``growth`` channels.

    Input (N, in_channels, h, w) -> output (N, growth, h, w); layer i sees the block input
    and the outputs of layers 0..i-1 (in_channels + i * growth channels).
    """

    def __init__(self, in_channels: int, layers: int, growth: int, bn_eps: float) -> None:
        super().__init__()
        width = DENSE_BOTTLENECK_FACTOR * growth
        self.layers = nn.ModuleList(
            nn.Sequential(_conv_bn_relu(in_channels + i * growth, width, 1, bn_eps),
                          _conv_bn_relu(width, growth, 3, bn_eps))
            for i in range(layers)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        features = [x]
        out = x
        for layer in self.layers:
            out = layer(torch.cat(features, dim=1))
            features.append(out)
        return out


class DepthDenseUnit(nn.Module):
    """conv3x3 -> dense block on [features, depth at this scale] -> an exit module.

    The exit is conv3x3 k -> hidden (stride 1 or 2) in the encoder and bottleneck, and a
    dense upsampling convolution in the decoder.
    """

    def __init__(self, in_channels: int, hidden_channels: int, layers: int, growth: int,
                 exit_module: nn.Module, bn_eps: float) -> None:
        super().__init__()
        self.entry = _conv_bn_relu(in_channels, hidden_channels, 3, bn_eps)
        self.dense = DenseBlock(hidden_channels + DEPTH_CHANNELS, layers, growth, bn_eps)
        self.exit = exit_module

    def forward(self, x: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """x (N, in_channels, h, w), depth (N, 1, h, w) metres -> the exit's output."""
        return self.exit(self.dense(torch.cat([self.entry(x), depth], dim=1)))


def _dense_upsampling(in_channels: int, out_channels: int, bn_eps: float) -> nn.Sequential:
    """DUC: conv3x3 -> out * 4 -> BN -> ReLU -> PixelShuffle x2 (h, w -> 2h, 2w)."""
    return nn.Sequential(_conv_bn_relu(in_channels, out_channels * SCALE_STEP ** 2, 3, bn_eps),
                         nn.PixelShuffle(SCALE_STEP))


def _downsample_nearest(depth: torch.Tensor) -> torch.Tensor:
    """Nearest downsampling by 2 of an even-sized map: keeps the top-left pixel of each 2x2
    block, which is what ``F.interpolate(scale_factor=0.5, mode="nearest")`` picks."""
    return depth[..., ::SCALE_STEP, ::SCALE_STEP]


class DFNet(nn.Module):
    """TransCG's Depth Filler Network: rgb + raw depth -> completed depth (metres).

    Args:
        hidden_channels: width between blocks (64 in the paper).
        dense_layers: layers per dense block, L (5).
        growth: growth rate of the dense blocks, k (12).
        bn_eps: the epsilon of every BatchNorm: "standard" (PyTorch's 1e-5) or a
            positive number.
    """

    #: the network's heads (:mod:`tode.models.heads`)
    heads = DEPTH_ONLY

    def __init__(self, hidden_channels: int = DEFAULT_HIDDEN_CHANNELS,
                 dense_layers: int = DEFAULT_DENSE_LAYERS, growth: int = DEFAULT_GROWTH,
                 bn_eps: BnEps = "standard") -> None:
        super().__init__()
        if min(hidden_channels, dense_layers, growth) < 1:
            raise ValueError("hidden_channels, dense_layers and growth must be positive, got "
                             f"{hidden_channels}, {dense_layers}, {growth}")
        hidden = hidden_channels
        eps = bn_epsilon(bn_eps)

        def unit(in_channels: int, exit_module: nn.Module) -> DepthDenseUnit:
            return DepthDenseUnit(in_channels, hidden, dense_layers, growth, exit_module, eps)

        self.stem = _conv_bn_relu(RGB_CHANNELS + DEPTH_CHANNELS, hidden, 3, eps,
                                  stride=SCALE_STEP)
        self.encoder_skip = nn.ModuleList(
            unit(hidden, _conv_bn_relu(growth, hidden, 3, eps)) for _ in range(ENCODER_LEVELS))
        self.encoder_normal = nn.ModuleList(
            unit(hidden, _conv_bn_relu(growth, hidden, 3, eps, stride=SCALE_STEP))
            for _ in range(ENCODER_LEVELS))
        self.bottleneck = unit(hidden, _conv_bn_relu(growth, hidden, 3, eps))
        self.decoder = nn.ModuleList(
            unit(hidden if level == 0 else 2 * hidden, _dense_upsampling(growth, hidden, eps))
            for level in range(DECODER_LEVELS))
        self.head = nn.Sequential(_conv_bn_relu(hidden, hidden, 3, eps),
                                  nn.Conv2d(hidden, 1, kernel_size=1))

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """rgb (N,3,H,W) in [0,1], depth (N,1,H,W) metres (0 = missing) -> (N,1,H,W) metres,
        non-negative; any H, W >= 32."""
        check_inputs(rgb, depth)
        rgb, size_hw = pad_to_multiple(rgb, SIZE_MULTIPLE)
        depth, _ = pad_to_multiple(depth, SIZE_MULTIPLE)
        # depths[s] is the raw depth at scale 1/2**s, s = 0 .. DECODER_LEVELS
        depths = [depth]
        for _ in range(DECODER_LEVELS):
            depths.append(_downsample_nearest(depths[-1]))

        x = self.stem(torch.cat([rgb, depth], dim=1))  # scale 1/2
        skips = []
        for scale, (skip, normal) in enumerate(zip(self.encoder_skip, self.encoder_normal,
                                                   strict=True), start=1):
            skips.append(skip(x, depths[scale]))  # scale 1/2**scale
            x = normal(x, depths[scale])  # scale 1/2**(scale + 1)
        x = self.bottleneck(x, depths[DECODER_LEVELS])  # scale 1/16
        for level, up in enumerate(self.decoder):
            scale = DECODER_LEVELS - level  # this level works at 1/2**scale, returns 2x that
            if level > 0:
                x = torch.cat([x, skips[scale - 1]], dim=1)
            x = up(x, depths[scale])
        return crop_to(F.softplus(float32_layer(self.head[1], self.head[0](x))), size_hw)


@register_model("dfnet")
def build_dfnet(**kwargs: Any) -> DFNet:
    """Build DFNet with :class:`DFNet`'s options (``kwargs``); the defaults are the paper's
    network (1,251,197 parameters)."""
    return DFNet(**kwargs)
