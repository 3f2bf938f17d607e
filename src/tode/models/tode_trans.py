"""TODE-Trans: Swin encoder over RGB + raw depth, a parameter-free feature fusion chain,
a convolutional decoder with skips and a depth head (Chen et al.).

Module and parameter names follow the authors' checkpoints (``encoder.``,
``decoder.up{1..4}._net`` / ``.up_net``, ``final``) so their weights load by name.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal, get_args

import torch
import torch.nn.functional as F
from torch import nn

from tode.models.common import (
    STANDARD_BN_EPS,
    bn_epsilon,
    check_inputs,
    check_pad_mode,
    crop_to,
    fill_missing_depth,
    float32_layer,
    pad_to_multiple,
)
from tode.models.heads import MASK_HEAD, heads_for
from tode.models.mask_unet import MaskUNetHead
from tode.models.registry import register_model
from tode.models.swin import SwinEncoder, init_linear_and_norm

#: the last conv's weights are scaled by this when ``init_depth`` is set, so the network
#: starts as a near-constant map of ``init_depth`` metres
HEAD_INIT_SCALE = 1e-2
#: the paper's widths and depths (the defaults of :class:`TodeTrans`): the Swin encoder's
#: first-stage channels (doubled at each of its four stages), blocks and attention heads
#: per stage, the output channels of the four decoder blocks (deepest first) and the depth
#: head's hidden channels
EMBED_DIM = 24
SWIN_DEPTHS = (2, 2, 6, 2)
SWIN_HEADS = (3, 6, 12, 24)
DECODER_CHANNELS = (128, 128, 128, 64)
HEAD_CHANNELS = 64
#: stages of the encoder and blocks of the decoder (one skip per stage)
STAGES = 4
#: hidden channels of the transparency (mask) head
MASK_HEAD_CHANNELS = 32
#: the submodule holding the transparency head (its weights are the keys ``mask_final.*``)
MASK_HEAD_MODULE = "mask_final"

#: ``bn_eps``: as every model's (:data:`tode.models.common.BnEps`), or "official": the
#: authors' ``BatchNorm2d(C, C)`` slip, where the second argument (eps) is the channel count
BnEps = float | Literal["standard", "official"]
#: the ``residual`` option: off, add the raw depth (True or "raw"), or its hole-filled copy
Residual = bool | Literal["raw", "filled", "filled-smooth"]
RESIDUAL_MODES = (False, True, "raw", "filled", "filled-smooth")
#: residual modes that differ only in a parameter-free step, so the same weights run under
#: either (a network trained with one can start, or be fine-tuned, under the other)
SAME_WEIGHTS_RESIDUAL = {"filled-smooth": "filled"}
Inputs = Literal["rgbd", "rgb", "depth"]
INPUT_CHANNELS: dict[str, int] = {"rgbd": 4, "rgb": 3, "depth": 1}
#: the index of the raw depth in the network's input, for the inputs that have it
DEPTH_CHANNEL: dict[str, int] = {"rgbd": 3, "depth": 0}
#: what the transparency head reads: the decoder's last features, those with the
#: network's input (padded) and the depth head's correction beside them, or those with the
#: encoder's four stage features (:class:`MaskPyramidHead`); or a U-Net of its own on the
#: network's input, alone or with the encoder's stage features
#: (:class:`~tode.models.mask_unet.MaskUNetHead`)
MaskHeadInputs = Literal["features", "features+input", "pyramid", "pyramid+input", "unet",
                         "unet+features"]
MASK_HEAD_INPUTS: tuple[str, ...] = get_args(MaskHeadInputs)
#: channels of :class:`MaskPyramidHead`'s top-down path
PYRAMID_CHANNELS = 64
#: ``pyramid+input``: channels of the input branch's convs at full and at half size
INPUT_BRANCH_CHANNELS = (16, 32)
#: the ``head_stride`` option's values: the heads at the input's size (the paper's) or at
#: half of it
HEAD_STRIDES = (1, 2)


def _check_widths(embed_dim: int, depths: Sequence[int], num_heads: Sequence[int],
                  decoder_channels: Sequence[int], head_channels: int) -> None:
    """ValueError naming the first width or depth option that cannot build a network."""
    for name, values in (("depths", depths), ("num_heads", num_heads),
                         ("decoder_channels", decoder_channels)):
        if len(values) != STAGES or any(int(v) < 1 for v in values):
            raise ValueError(f"{name} must be {STAGES} positive integers, got {list(values)}")
    if embed_dim < 1 or head_channels < 1:
        raise ValueError(f"embed_dim and the head channels must be positive, got "
                         f"{embed_dim} and {head_channels}")
    for stage, heads in enumerate(num_heads):
        dim = embed_dim * 2**stage
        if dim % heads:
            raise ValueError(f"stage {stage + 1}'s {dim} channels (embed_dim {embed_dim} "
                             f"x {2**stage}) are not divisible by its {heads} heads")


def _eps(bn_eps: BnEps, slip_channels: int | None = None) -> float:
    """The epsilon of one BatchNorm. With "official", a BN the authors' slip hit (its
    channel count given as ``slip_channels``) gets that count, the others torch's default;
    otherwise every BN gets :func:`~tode.models.common.bn_epsilon` of ``bn_eps``."""
    if bn_eps == "official":
        return STANDARD_BN_EPS if slip_channels is None else float(slip_channels)
    try:
        return bn_epsilon(bn_eps)
    except ValueError:
        raise ValueError(f"bn_eps must be 'standard', 'official' or a positive number, got "
                         f"{bn_eps!r}") from None


class FusionGate(nn.Module):
    """One link of the feature fusion module: the channel mean of the higher-resolution
    feature, average-pooled by 2, multiplies the next lower-resolution feature.

    Parameter-free (the authors' code; the paper's squeeze-and-excitation wording has no
    counterpart there). ``ceil_mode`` keeps any size working; at even sizes it is a plain
    2x2 average.
    """

    def forward(self, high: torch.Tensor, low: torch.Tensor) -> torch.Tensor:
        """high (N,C_hi,h,w), low (N,C_lo,h/2,w/2) -> low gated, same shape as low."""
        gate = F.avg_pool2d(high.mean(dim=1, keepdim=True), kernel_size=2, ceil_mode=True)
        return gate[..., : low.shape[-2], : low.shape[-1]] * low


class DecoderBlock(nn.Module):
    """conv3x3-BN-LeakyReLU x2 with a residual add (channels kept), then a 2x
    transposed conv -> BN -> ReLU to ``out_channels``; with ``upsample=False`` a 1x1 conv
    in place of the transposed conv, so the block keeps its input's size."""

    def __init__(self, in_channels: int, out_channels: int, bn_eps: BnEps,
                 upsample: bool = True) -> None:
        super().__init__()
        self._net = nn.Sequential(
            nn.Conv2d(in_channels, in_channels, 3, padding=1),
            nn.BatchNorm2d(in_channels, eps=_eps(bn_eps)),
            nn.LeakyReLU(),
            nn.Conv2d(in_channels, in_channels, 3, padding=1),
            nn.BatchNorm2d(in_channels, eps=_eps(bn_eps)),
            nn.LeakyReLU(),
        )
        self.up_net = nn.Sequential(
            nn.ConvTranspose2d(in_channels, out_channels, kernel_size=2, stride=2)
            if upsample else nn.Conv2d(in_channels, out_channels, 1),
            nn.BatchNorm2d(out_channels, eps=_eps(bn_eps, slip_channels=out_channels)),
            nn.ReLU(),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N,C_in,h,w) -> (N,C_out,2h,2w), or (N,C_out,h,w) without ``upsample``."""
        return self.up_net(x + self._net(x))


class Decoder(nn.Module):
    """Four decoder blocks; skips are concatenated before blocks 2-4. With
    ``upsample_last=False`` the last block keeps the first stage's size (half the input)."""

    def __init__(self, encoder_dims: tuple[int, ...], bn_eps: BnEps,
                 channels: Sequence[int] = DECODER_CHANNELS, upsample_last: bool = True
                 ) -> None:
        super().__init__()
        c1, c2, c3, c4 = encoder_dims
        o1, o2, o3, o4 = channels
        self.up1 = DecoderBlock(c4, o1, bn_eps)
        self.up2 = DecoderBlock(o1 + c3, o2, bn_eps)
        self.up3 = DecoderBlock(o2 + c2, o3, bn_eps)
        self.up4 = DecoderBlock(o3 + c1, o4, bn_eps, upsample=upsample_last)

    def forward(self, f1: torch.Tensor, f2: torch.Tensor, f3: torch.Tensor, f4: torch.Tensor
                ) -> torch.Tensor:
        """Stage features (fused where fusion is on; f1 always unfused) -> (N,C,H,W), C
        the last block's channels (64 in the paper); (N,C,H/2,W/2) without
        ``upsample_last``."""
        x = self.up1(f4)
        x = self.up2(torch.cat([x, f3], dim=1))
        x = self.up3(torch.cat([x, f2], dim=1))
        return self.up4(torch.cat([x, f1], dim=1))


class MaskPyramidHead(nn.Module):
    """The transparency head of ``mask_head_inputs="pyramid"``: a feature-pyramid
    (top-down) path over the encoder's four stage features, so the head sees the deep,
    object-level features directly rather than only through the depth decoder.

    Each stage feature goes through a 1x1 conv to :data:`PYRAMID_CHANNELS`; from the
    deepest, each level is upsampled 2x (nearest) and added to the next; the result at the
    first stage's resolution (half the input) goes through conv3x3-BN-ReLU, is upsampled 2x
    (bilinear) and concatenated with the decoder's last features; conv3x3-BN-ReLU and a 1x1
    conv give the logit. timm's and torchvision's FPNs expect a backbone of their own, so the
    few layers are written here.
    """

    def __init__(self, encoder_dims: tuple[int, ...], bn_eps: BnEps,
                 input_channels: int = 0, decoder_channels: int = DECODER_CHANNELS[-1],
                 channels: int = MASK_HEAD_CHANNELS, stride: int = 1) -> None:
        super().__init__()
        eps = _eps(bn_eps)
        #: the decoder features' size is the input's / this (:class:`TodeTrans`'s
        #: ``head_stride``)
        self.stride = stride
        self.lateral = nn.ModuleList(nn.Conv2d(dim, PYRAMID_CHANNELS, 1) for dim in encoder_dims)
        # the optional input branch: colour and raw depth through convs of its own, at full
        # and half size, for the low-level cues (refraction, highlights, the raw depth's
        # holes) that features trained for depth may not keep
        full = half = 0
        self.branch_full: nn.Sequential | None = None
        self.branch_half: nn.Sequential | None = None
        if input_channels:
            full, half = INPUT_BRANCH_CHANNELS
            self.branch_full = nn.Sequential(_conv_bn_relu(input_channels, full, eps, 1),
                                             _conv_bn_relu(full, full, eps, 1))
            self.branch_half = nn.Sequential(_conv_bn_relu(full, half, eps, 2),
                                             _conv_bn_relu(half, half, eps, 1))
        self.mid = nn.Sequential(
            nn.Conv2d(PYRAMID_CHANNELS + half, channels, 3, padding=1),
            nn.BatchNorm2d(channels, eps=eps),
            nn.ReLU(),
        )
        self.fine = nn.Sequential(
            nn.Conv2d(channels + decoder_channels + full, channels, 3, padding=1),
            nn.BatchNorm2d(channels, eps=eps),
            nn.ReLU(),
            nn.Conv2d(channels, 1, 1),
        )

    @property
    def logit_conv(self) -> nn.Conv2d:
        """The last layer, whose output is the logit."""
        return self.fine[-1]

    def forward(self, features: torch.Tensor, stages: tuple[torch.Tensor, ...],
                x: torch.Tensor | None = None) -> torch.Tensor:
        """features (N,C,H,W) the decoder's last (``decoder_channels``); stages the
        encoder's (fused) stage features, (N,C_i,H/2^i,W/2^i) for i = 1..4; x (N,C,H,W) the
        network's input, read by the input branch (when built with ``input_channels``) ->
        the logit (N,1,H,W); with ``stride`` 2 the features and the logit are
        (N,C,H/2,W/2), and the branch's full-size features are averaged down to them."""
        top = self.lateral[-1](stages[-1])
        for lateral, stage in zip(self.lateral[-2::-1], stages[-2::-1], strict=True):
            top = lateral(stage) + F.interpolate(top, size=stage.shape[-2:], mode="nearest")
        fine_inputs = [features]
        if self.branch_full is not None and self.branch_half is not None:
            if x is None:
                raise ValueError("this transparency head reads the network's input: pass x")
            full = self.branch_full(x.to(features.dtype))
            half = self.branch_half(full)
            top = torch.cat([top, F.interpolate(half, size=top.shape[-2:], mode="nearest")],
                            dim=1)
            fine_inputs.append(_downsample(full, self.stride))
        mid = F.interpolate(self.mid(top), size=features.shape[-2:], mode="bilinear",
                            align_corners=False)
        hidden = self.fine[:-1](torch.cat([mid, *fine_inputs], dim=1))
        return float32_layer(self.logit_conv, hidden)


def _downsample(x: torch.Tensor, factor: int) -> torch.Tensor:
    """x (N,C,h,w) averaged over ``factor`` x ``factor`` blocks, (N,C,h/factor,w/factor)
    (sides are multiples of it: the input is padded to a multiple of 16); x itself for 1.
    A pooling of a fixed factor, not a resize to another tensor's size: the ONNX exporter
    cannot turn a traced size into a pooling's output size."""
    return x if factor == 1 else F.avg_pool2d(x, factor)


def _upsample(x: torch.Tensor, factor: int) -> torch.Tensor:
    """x (N,C,h,w) enlarged bilinearly by ``factor``, (N,C,h*factor,w*factor); x itself
    for 1 (the inverse of :func:`_downsample`'s sizes, chosen by the same static factor)."""
    return x if factor == 1 else F.interpolate(x, scale_factor=factor, mode="bilinear",
                                               align_corners=False)


def _conv_bn_relu(in_channels: int, out_channels: int, eps: float, stride: int
                  ) -> nn.Sequential:
    """conv3x3 (``stride``) - BatchNorm - ReLU."""
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=1),
        nn.BatchNorm2d(out_channels, eps=eps),
        nn.ReLU(),
    )


class TodeTrans(nn.Module):
    """The TODE-Trans network; see ``docs/model.md`` and the reference architecture note.

    Args:
        bn_eps: the epsilon of every BatchNorm: "standard" (torch's 1e-5) or a positive
            number, as for every model; or "official": the authors' eps = channels in the
            decoder's transposed-conv BNs and the head BN, 1e-5 in the others (their
            weights need it).
        fusion: use the feature fusion chain (False = the paper's "w/o FFM" ablation).
        inputs: "rgbd", or "rgb" / "depth" alone (the paper's modality ablation); the
            encoder's input channels follow.
        drop_path_rate: stochastic depth, linear over the Swin blocks.
        pad_mode: how inputs are padded (bottom/right) up to a multiple of 16 pixels:
            "replicate" (edges), "zeros", "reflect" or "circular" (``nn.Conv2d``'s names).
        init_depth: metres the untrained network outputs everywhere (the last conv's
            weights scaled by HEAD_INIT_SCALE, its bias set to this; 0 with ``residual``,
            so it starts as the raw depth). With the authors' init (None) the output starts
            at up to tens of metres with most pixels at the ReLU's zero, and small CPU runs
            collapse to an all-zero map that never recovers; the parameters (and weight
            import) are the same either way.
        residual: add a depth map to the head's output before its final ReLU, so the
            network predicts a correction to it. ``True`` / ``"raw"``: the raw input depth
            (where it is missing the network must supply the whole value); ``"filled"``:
            the raw depth with its holes filled from their surroundings
            (:func:`~tode.models.common.fill_missing_depth`), so the correction is small
            everywhere; ``"filled-smooth"``: the same fill with its coarse levels brought
            up bilinearly, so that a large hole is filled without the squares of the
            nearest-upsampled pyramid (the same weights run with either). Not in the
            paper (default off); these converge several times faster on small CPU
            budgets such as ``tode demo``. Needs the depth input.
        mask_head: add a transparency head beside the depth head (not in the paper; off,
            so the network and its parameters are the authors'): conv3x3-BN-ReLU-conv1x1
            on the decoder's last features, giving the logit of the probability that each
            pixel belongs to a transparent object. The output is then (N,2,H,W): depth
            in metres and that logit (:func:`~tode.models.common.split_output`).
        mask_head_inputs: what the transparency head reads: "features" (the decoder's
            last features) or "features+input": those, the network's input (colour and
            raw depth) and the depth head's output before the residual add, concatenated,
            so that a head trained on a frozen network sees the colour edges and where
            the depth head changes the raw depth; or "pyramid": a feature-pyramid path
            over the encoder's four stage features beside the decoder's last features
            (:class:`MaskPyramidHead`); or "pyramid+input": that head with an input branch
            of its own (two conv-BN-ReLU on the network's input at full size, two more at
            half size, concatenated into the head at those sizes); or "unet": a U-Net of
            its own on the network's input and the raw depth's validity, sharing no layer
            with the depth network (:class:`~tode.models.mask_unet.MaskUNetHead`); or
            "unet+features": that U-Net with the encoder's first three stage features
            added into its encoder.
        embed_dim, depths, num_heads: the Swin encoder's first-stage channels (doubled at
            each stage), and its blocks and attention heads per stage (four stages each;
            every stage's channels divisible by its heads). The defaults are the paper's;
            smaller ones make a faster student network (not in the paper; the authors'
            weights need the defaults).
        decoder_channels: the output channels of the four decoder blocks, deepest first;
            head_channels: the depth head's hidden channels. Defaults the paper's.
        mask_head_channels: the hidden channels of the "features" and "pyramid" heads
            (:data:`MASK_HEAD_CHANNELS` by default; the U-Net has its own widths).
        head_stride: 1 (the paper's): the last decoder block upsamples to the input's
            size and the heads run there; 2: that block keeps half the size (a 1x1 conv
            in place of its transposed conv), the depth head and the "features" and
            "pyramid" transparency heads run at half size, and their outputs (the depth
            correction before the residual add, the logit) are upsampled bilinearly to
            the input's size. Not in the paper: a quarter of the finest stage's cost, for
            fast student networks (the U-Net heads keep their own sizes).
    """

    #: input sides must be multiples of this (patch 2 x three patch mergings)
    SIZE_MULTIPLE = 16

    def __init__(self, bn_eps: BnEps = "standard", fusion: bool = True, inputs: Inputs = "rgbd",
                 drop_path_rate: float = 0.1, pad_mode: str = "replicate",
                 init_depth: float | None = 1.0, residual: Residual = False,
                 mask_head: bool = False, mask_head_inputs: MaskHeadInputs = "features",
                 embed_dim: int = EMBED_DIM, depths: Sequence[int] = SWIN_DEPTHS,
                 num_heads: Sequence[int] = SWIN_HEADS,
                 decoder_channels: Sequence[int] = DECODER_CHANNELS,
                 head_channels: int = HEAD_CHANNELS,
                 mask_head_channels: int = MASK_HEAD_CHANNELS, head_stride: int = 1) -> None:
        super().__init__()
        if head_stride not in HEAD_STRIDES:
            raise ValueError(f"head_stride must be one of {HEAD_STRIDES}, got {head_stride!r}")
        _check_widths(embed_dim, depths, num_heads, decoder_channels,
                      min(head_channels, mask_head_channels))
        decoder_channels = tuple(int(c) for c in decoder_channels)
        if residual not in RESIDUAL_MODES:
            raise ValueError(f"residual must be one of {RESIDUAL_MODES}, got {residual!r}")
        if inputs not in INPUT_CHANNELS:
            raise ValueError(f"inputs must be one of {sorted(INPUT_CHANNELS)}, got {inputs!r}")
        if mask_head_inputs not in MASK_HEAD_INPUTS:
            raise ValueError(f"mask_head_inputs must be one of {MASK_HEAD_INPUTS}, got "
                             f"{mask_head_inputs!r}")
        _eps(bn_eps)  # validates bn_eps before anything is built
        if residual and inputs == "rgb":
            raise ValueError(f"residual={residual!r} adds the raw depth, so it needs inputs "
                             "'rgbd' or 'depth', not 'rgb'")
        self.inputs = inputs
        self.residual = residual
        self.fusion = fusion
        self.pad_mode = check_pad_mode(pad_mode)
        self.encoder = SwinEncoder(in_chans=INPUT_CHANNELS[inputs], embed_dim=embed_dim,
                                   depths=tuple(depths), num_heads=tuple(num_heads),
                                   drop_path_rate=drop_path_rate)
        self.fuse = FusionGate()
        self.head_stride = head_stride
        self.decoder = Decoder(self.encoder.dims, bn_eps, decoder_channels,
                               upsample_last=head_stride == 1)
        self.final = nn.Sequential(
            nn.Conv2d(decoder_channels[-1], head_channels, 3, padding=1),
            nn.BatchNorm2d(head_channels, eps=_eps(bn_eps, slip_channels=head_channels)),
            nn.ReLU(),
            nn.Conv2d(head_channels, 1, 3, padding=1),
            nn.ReLU(),
        )
        #: the network's heads (:mod:`tode.models.heads`), declared once
        self.heads = heads_for(mask_head)
        self.mask_head_inputs = mask_head_inputs
        if self.mask_head and mask_head_inputs in ("unet", "unet+features"):
            stage_dims = self.encoder.dims[:3] if mask_head_inputs == "unet+features" else None
            self.mask_final = MaskUNetHead(INPUT_CHANNELS[inputs], _eps(bn_eps),
                                           depth_channel=DEPTH_CHANNEL.get(inputs),
                                           stage_dims=stage_dims)
        elif self.mask_head and mask_head_inputs in ("pyramid", "pyramid+input"):
            branch = INPUT_CHANNELS[inputs] if mask_head_inputs == "pyramid+input" else 0
            self.mask_final = MaskPyramidHead(self.encoder.dims, bn_eps, branch,
                                              decoder_channels[-1], mask_head_channels,
                                              head_stride)
        elif self.mask_head:
            # the input's channels and the one of the depth head's output
            extra = INPUT_CHANNELS[inputs] + 1 if mask_head_inputs == "features+input" else 0
            self.mask_final = nn.Sequential(
                nn.Conv2d(decoder_channels[-1] + extra, mask_head_channels, 3, padding=1),
                nn.BatchNorm2d(mask_head_channels, eps=_eps(bn_eps)),
                nn.ReLU(),
                nn.Conv2d(mask_head_channels, 1, 1),
            )
        self.apply(_init_weights)
        if init_depth is not None:
            head = self.final[3]
            with torch.no_grad():
                head.weight.mul_(HEAD_INIT_SCALE)
                head.bias.fill_(0.0 if residual else init_depth)

    def _network_input(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        if self.inputs == "rgb":
            return rgb
        if self.inputs == "depth":
            return depth
        return torch.cat([rgb, depth], dim=1)

    @property
    def mask_head(self) -> bool:
        """Whether the network has the transparency head (:attr:`heads`)."""
        return MASK_HEAD in self.heads

    @property
    def mask_head_reads_input_only(self) -> bool:
        """Whether the transparency head reads the network's input alone (``unet``), so
        that :meth:`mask_logit` can run it without the depth network."""
        return self.mask_head and self.mask_head_inputs == "unet"

    def mask_logit(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """The transparency logit (N,1,H,W) alone, without the depth network: for a head
        that reads the input only (:attr:`mask_head_reads_input_only`); the same values
        as the second channel of :meth:`forward`'s output. Inputs as for ``forward``."""
        if not self.mask_head_reads_input_only:
            raise ValueError("mask_logit needs a transparency head that reads the input "
                             "only (mask_head_inputs='unet')")
        check_inputs(rgb, depth)
        x, size = pad_to_multiple(self._network_input(rgb, depth), self.SIZE_MULTIPLE,
                                  self.pad_mode)
        return crop_to(self.mask_final(x), size)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """rgb (N,3,H,W) in [0,1], depth (N,1,H,W) metres (0 = missing) -> (N,1,H,W)
        metres, for any H, W >= 32; with ``mask_head`` (N,2,H,W): depth metres and the
        transparency logit."""
        check_inputs(rgb, depth)
        x, size = pad_to_multiple(self._network_input(rgb, depth), self.SIZE_MULTIPLE,
                                  self.pad_mode)
        f1, f2, f3, f4 = self.encoder(x)
        if self.fusion:
            f2 = self.fuse(f1, f2)
            f3 = self.fuse(f2, f3)
            f4 = self.fuse(f3, f4)
        features = self.decoder(f1, f2, f3, f4)
        hidden = self.final[:3](features)
        # the output conv, the residual add and the ReLU run in float32 under autocast
        head_out = float32_layer(self.final[3], hidden)
        correction = crop_to(_upsample(head_out, self.head_stride), size)
        if self.residual:
            base = depth
            if self.residual in ("filled", "filled-smooth"):
                base = fill_missing_depth(depth, interpolation="nearest"
                                          if self.residual == "filled" else "bilinear")
            correction = correction + base.to(correction.dtype)
        out = self.final[4](correction)
        if not self.mask_head:
            return out
        if isinstance(self.mask_final, MaskUNetHead):
            logit = crop_to(self.mask_final(x, (f1, f2, f3)), size)
            return torch.cat([out, logit], dim=1)
        if isinstance(self.mask_final, MaskPyramidHead):
            logit = self.mask_final(features, (f1, f2, f3, f4), x)
            return torch.cat([out, crop_to(_upsample(logit, self.head_stride), size)], dim=1)
        if self.mask_head_inputs == "features+input":
            features = torch.cat([features, _downsample(x.to(features.dtype), self.head_stride),
                                  head_out.to(features.dtype)], dim=1)
        logit = float32_layer(mask_logit_conv(self), self.mask_final[:-1](features))
        return torch.cat([out, crop_to(_upsample(logit, self.head_stride), size)], dim=1)


def mask_logit_conv(model: TodeTrans) -> nn.Conv2d:
    """The last layer of ``model``'s transparency head, whose output is the logit (its
    bias moves the threshold, :mod:`tode.engine.calibrate`). ValueError without the head."""
    head = getattr(model, MASK_HEAD_MODULE, None)
    if head is None:
        raise ValueError("the model has no transparency head (mask_head)")
    return head.logit_conv if isinstance(head, MaskPyramidHead | MaskUNetHead) else head[-1]


def _init_weights(module: nn.Module) -> None:
    """The authors' initialisation (see the reference note)."""
    if isinstance(module, nn.Conv2d):
        fan_out = module.kernel_size[0] * module.kernel_size[1] * module.out_channels
        nn.init.normal_(module.weight, 0.0, math.sqrt(2.0 / fan_out))
        if module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.BatchNorm2d):
        nn.init.ones_(module.weight)
        nn.init.zeros_(module.bias)
    else:
        init_linear_and_norm(module)


@register_model("tode")
def tode(**kwargs: Any) -> TodeTrans:
    """TODE-Trans with :class:`TodeTrans`'s options (``kwargs``); the defaults are the
    paper's network (4,679,267 parameters)."""
    return TodeTrans(**kwargs)
