"""RGBD-FCN: a ResNet-34 encoder-decoder that regresses completed depth from RGB-D.

The published baseline is only described as "a ResNet-34 encoder-decoder regressing depth
from RGB-D"; this is our concrete version of it:

* Encoder: torchvision's ResNet-34 (randomly initialised, nothing downloaded) with its
  first convolution widened to 4 input channels (RGB + depth), its average pool and fully
  connected classifier dropped. Features are taken after the stem (64 ch, 1/2 scale) and
  after each of the four stages (64, 128, 256, 512 ch at 1/4 .. 1/32).
* Decoder (U-Net style): five levels, each bilinear x2 upsampling, concatenation with the
  encoder features of the same scale (the 4-channel input itself at full scale), then two
  conv3x3 -> BN -> ReLU.
* Head: conv3x3 -> 1 channel and softplus, so the predicted depth (metres, predicted
  directly, not as a residual) is non-negative and gradients never vanish at the output.

Inputs go in unnormalised (rgb in [0, 1], depth in metres); with no pretrained weights
there is no ImageNet statistic to match, and the BN after the stem absorbs the scale.
H and W are padded by edge replication to multiples of 32 and cropped back. In training
mode BatchNorm needs more than one value per channel at 1/32 scale, so a batch of one
needs H or W padded to at least 64 pixels.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.models import resnet34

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

#: channels of the network input: RGB + depth
INPUT_CHANNELS = 4
#: channels of the encoder features at scales 1/2 (stem), 1/4, 1/8, 1/16, 1/32 (stages)
ENCODER_CHANNELS = (64, 64, 128, 256, 512)
#: ResNet-34's stem convolution: 7x7, stride 2, padding 3, no bias
STEM_KERNEL = 7
STEM_STRIDE = 2
#: decoder widths, from the 1/16-scale level up to full resolution
DEFAULT_DECODER_CHANNELS = (256, 128, 64, 64, 32)
#: each decoder level doubles the resolution
UPSAMPLE_FACTOR = 2
#: H and W the network needs to be multiples of: ResNet's total stride
SIZE_MULTIPLE = 32


class ResNet34Encoder(nn.Module):
    """torchvision's ResNet-34 trunk with a 4-channel stem; returns the five feature maps.

    (N, 4, H, W) with H, W multiples of 32 -> [stem 1/2, layer1 1/4, layer2 1/8,
    layer3 1/16, layer4 1/32], channels :data:`ENCODER_CHANNELS`.
    """

    def __init__(self, bn_eps: float) -> None:
        super().__init__()
        net = resnet34(weights=None, norm_layer=partial(nn.BatchNorm2d, eps=bn_eps))
        stem_channels = ENCODER_CHANNELS[0]
        self.conv1 = nn.Conv2d(INPUT_CHANNELS, stem_channels, STEM_KERNEL, stride=STEM_STRIDE,
                               padding=STEM_KERNEL // 2, bias=False)
        nn.init.kaiming_normal_(self.conv1.weight, mode="fan_out", nonlinearity="relu")
        self.bn1 = net.bn1
        self.relu = net.relu
        self.maxpool = net.maxpool
        self.stages = nn.ModuleList([net.layer1, net.layer2, net.layer3, net.layer4])

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.relu(self.bn1(self.conv1(x)))
        features = [x]
        x = self.maxpool(x)
        for stage in self.stages:
            x = stage(x)
            features.append(x)
        return features


def _conv_bn_relu(in_channels: int, out_channels: int, bn_eps: float) -> nn.Sequential:
    """conv3x3 (no bias: BN follows) -> BN -> ReLU."""
    return nn.Sequential(nn.Conv2d(in_channels, out_channels, 3, padding=1, bias=False),
                         nn.BatchNorm2d(out_channels, eps=bn_eps),
                         nn.ReLU(inplace=True))


class DecoderLevel(nn.Module):
    """Upsample x2 (bilinear), concatenate the skip, two conv3x3 -> BN -> ReLU."""

    def __init__(self, in_channels: int, skip_channels: int, out_channels: int,
                 bn_eps: float) -> None:
        super().__init__()
        self.convs = nn.Sequential(_conv_bn_relu(in_channels + skip_channels, out_channels,
                                                 bn_eps),
                                   _conv_bn_relu(out_channels, out_channels, bn_eps))

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        """x (N, in, h, w), skip (N, skip, 2h, 2w) -> (N, out, 2h, 2w)."""
        x = F.interpolate(x, scale_factor=UPSAMPLE_FACTOR, mode="bilinear", align_corners=False)
        return self.convs(torch.cat([x, skip], dim=1))


class RGBDFCN(nn.Module):
    """ResNet-34 U-Net: rgb + raw depth -> completed depth (metres).

    Args:
        decoder_channels: widths of the five decoder levels, 1/16 scale first.
        bn_eps: the epsilon of every BatchNorm (encoder and decoder): "standard"
            (PyTorch's 1e-5) or a positive number.
    """

    #: the network's heads (:mod:`tode.models.heads`)
    heads = DEPTH_ONLY

    def __init__(self, decoder_channels: Sequence[int] = DEFAULT_DECODER_CHANNELS,
                 bn_eps: BnEps = "standard") -> None:
        super().__init__()
        decoder_channels = tuple(decoder_channels)
        if len(decoder_channels) != len(ENCODER_CHANNELS) or min(decoder_channels) < 1:
            raise ValueError(f"decoder_channels must be {len(ENCODER_CHANNELS)} positive "
                             f"widths, got {decoder_channels}")
        eps = bn_epsilon(bn_eps)
        self.encoder = ResNet34Encoder(eps)
        # skips from the 1/16 features down to the input itself at full scale
        skip_channels = (*ENCODER_CHANNELS[-2::-1], INPUT_CHANNELS)
        in_channels = (ENCODER_CHANNELS[-1], *decoder_channels[:-1])
        self.decoder = nn.ModuleList(
            DecoderLevel(cin, cskip, cout, eps)
            for cin, cskip, cout in zip(in_channels, skip_channels, decoder_channels,
                                        strict=True))
        self.head = nn.Conv2d(decoder_channels[-1], 1, kernel_size=3, padding=1)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """rgb (N,3,H,W) in [0,1], depth (N,1,H,W) metres (0 = missing) -> (N,1,H,W) metres,
        non-negative; any H, W >= 32."""
        check_inputs(rgb, depth)
        x, size_hw = pad_to_multiple(torch.cat([rgb, depth], dim=1), SIZE_MULTIPLE)
        features = self.encoder(x)
        skips = [*features[-2::-1], x]
        y = features[-1]
        for level, skip in zip(self.decoder, skips, strict=True):
            y = level(y, skip)
        return crop_to(F.softplus(float32_layer(self.head, y)), size_hw)


@register_model("rgbd-fcn")
def build_rgbd_fcn(**kwargs: Any) -> RGBDFCN:
    """Build the RGBD-FCN baseline (ResNet-34 encoder, U-Net decoder, random init) with
    :class:`RGBDFCN`'s options (``kwargs``)."""
    return RGBDFCN(**kwargs)
