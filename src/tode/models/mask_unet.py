"""A small U-Net transparency head that reads the network's input (and optionally the
encoder's stage features): the "separate mask network" of ``mask_head_inputs="unet"`` and
``"unet+features"`` (:class:`tode.models.tode_trans.TodeTrans`).

With ``unet`` the head shares no layer with the depth network: trained beside a frozen
depth network it cannot change the depth, and it sees the colour, the raw depth and where
that depth is missing at full resolution (the cues of glass on a real camera: refraction,
highlights, the sensor's holes and see-through readings) rather than only what features
trained for depth kept. ``unet+features`` adds the (fused) encoder stage features at 1/2,
1/4 and 1/8 of the input size into the U-Net's encoder through 1x1 convs, so the head can
also use the depth network's object-level features.

Layers come from timm (``ConvNormAct``); the U-Net itself is a few lines, written here
because timm and torchvision ship segmentation models only with backbones of their own.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from timm.layers import ConvNormAct
from torch import nn

from tode.models.common import float32_layer

#: channels of the U-Net's four levels (full, 1/2, 1/4, 1/8 of the input size)
UNET_CHANNELS = (24, 48, 96, 160)


def _double_conv(in_channels: int, out_channels: int, eps: float, stride: int = 1
                 ) -> nn.Sequential:
    """conv3x3 (``stride``)-BN-ReLU, then conv3x3-BN-ReLU."""
    return nn.Sequential(
        ConvNormAct(in_channels, out_channels, 3, stride=stride, padding=1,
                    norm_kwargs={"eps": eps}),
        ConvNormAct(out_channels, out_channels, 3, padding=1, norm_kwargs={"eps": eps}),
    )


class MaskUNetHead(nn.Module):
    """U-Net over the network's input and the raw depth's validity -> transparency logit.

    Args:
        input_channels: channels of the network's input ``x`` (4 for colour + depth).
        eps: epsilon of every BatchNorm.
        depth_channel: index of the depth channel in ``x`` whose ``> 0`` is added as a
            validity channel (None: no depth input, no validity channel).
        stage_dims: channels of the encoder's stage features at 1/2, 1/4, 1/8 of the input
            size (``unet+features``); None reads the input alone (``unet``).
    """

    def __init__(self, input_channels: int, eps: float, depth_channel: int | None,
                 stage_dims: tuple[int, int, int] | None = None) -> None:
        super().__init__()
        self.depth_channel = depth_channel
        c0, c1, c2, c3 = UNET_CHANNELS
        first = input_channels + (1 if depth_channel is not None else 0)
        self.down = nn.ModuleList([
            _double_conv(first, c0, eps),
            _double_conv(c0, c1, eps, stride=2),
            _double_conv(c1, c2, eps, stride=2),
            _double_conv(c2, c3, eps, stride=2),
        ])
        self.lateral: nn.ModuleList | None = None
        if stage_dims is not None:
            self.lateral = nn.ModuleList(nn.Conv2d(dim, width, 1)
                                         for dim, width in zip(stage_dims, (c1, c2, c3),
                                                               strict=True))
        self.up = nn.ModuleList([
            _double_conv(c3 + c2, c2, eps),
            _double_conv(c2 + c1, c1, eps),
            _double_conv(c1 + c0, c0, eps),
        ])
        self.logit = nn.Conv2d(c0, 1, 1)

    @property
    def logit_conv(self) -> nn.Conv2d:
        """The last layer, whose output is the logit."""
        return self.logit

    def forward(self, x: torch.Tensor, stages: tuple[torch.Tensor, ...] | None = None
                ) -> torch.Tensor:
        """x (N,C,H,W) the network's input (H, W multiples of 8; depth in metres, 0 =
        missing); stages the encoder's first three stage features (N,C_i,H/2^i,W/2^i),
        read when built with ``stage_dims`` -> the logit (N,1,H,W), float32."""
        if self.depth_channel is not None:
            valid = (x[:, self.depth_channel:self.depth_channel + 1] > 0).to(x.dtype)
            x = torch.cat([x, valid], dim=1)
        skips = []
        for level, block in enumerate(self.down):
            x = block(x)
            if self.lateral is not None and level > 0:
                if stages is None:
                    raise ValueError("this transparency head reads the encoder's features")
                x = x + self.lateral[level - 1](stages[level - 1].to(x.dtype))
            skips.append(x)
        for block, skip in zip(self.up, skips[-2::-1], strict=True):
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = block(torch.cat([x, skip], dim=1))
        return float32_layer(self.logit, x)
