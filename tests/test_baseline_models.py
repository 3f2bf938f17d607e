"""Tests of the two baseline networks, DFNet and RGBD-FCN."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.flop_counter import FlopCounterMode
from torchvision.models import resnet34

from tode.models.dfnet import DFNet, _downsample_nearest
from tode.models.registry import build_model
from tode.models.rgbd_fcn import RGBDFCN

#: DFNet's parameter count in the authors' release (baselines.md)
DFNET_AUTHORS_PARAMETERS = 1_251_197
#: DFNet's cost at 320x240 as the authors' network measures here (baselines.md), GFLOPs
DFNET_AUTHORS_GFLOPS = 22.3


def _conv(cin: int, cout: int, kernel: int, bias: bool = True) -> int:
    return cin * cout * kernel * kernel + (cout if bias else 0)


def _bn(channels: int) -> int:
    return 2 * channels  # weight and bias (running statistics are buffers)


def _dfnet_parameters_by_hand(hidden: int = 64, layers: int = 5, growth: int = 12) -> int:
    """DFNet's count from its description: every conv has a bias and (but the last) a BN."""
    def conv_bn(cin: int, cout: int, kernel: int) -> int:
        return _conv(cin, cout, kernel) + _bn(cout)

    dense = sum(conv_bn(hidden + 1 + i * growth, 4 * growth, 1) + conv_bn(4 * growth, growth, 3)
                for i in range(layers))
    encoder_unit = conv_bn(hidden, hidden, 3) + dense + conv_bn(growth, hidden, 3)
    stem = conv_bn(4, hidden, 3)
    encoder = 3 * 2 * encoder_unit  # three levels, skip + normal branch each
    bottleneck = encoder_unit
    duc = conv_bn(growth, hidden * 4, 3)
    decoder = (conv_bn(hidden, hidden, 3) + 3 * conv_bn(2 * hidden, hidden, 3)
               + 4 * (dense + duc))
    head = conv_bn(hidden, hidden, 3) + _conv(hidden, 1, 1)
    return stem + encoder + bottleneck + decoder + head


def _count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def _inputs(h: int, w: int, n: int = 1, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    rgb = torch.rand(n, 3, h, w, generator=gen)
    depth = 0.3 + 1.2 * torch.rand(n, 1, h, w, generator=gen)
    depth[torch.rand(n, 1, h, w, generator=gen) < 0.3] = 0.0  # holes
    return rgb, depth


@pytest.fixture(scope="module")
def dfnet() -> DFNet:
    torch.manual_seed(0)
    return DFNet().eval()


@pytest.fixture(scope="module")
def rgbd_fcn() -> RGBDFCN:
    torch.manual_seed(0)
    return RGBDFCN().eval()


def test_dfnet_parameter_count_matches_the_authors(dfnet: DFNet) -> None:
    assert _dfnet_parameters_by_hand() == DFNET_AUTHORS_PARAMETERS
    assert _count(dfnet) == DFNET_AUTHORS_PARAMETERS


def test_dfnet_width_options_change_the_count_as_computed() -> None:
    model = build_model("dfnet", hidden_channels=32, dense_layers=3, growth=8)
    assert _count(model) == _dfnet_parameters_by_hand(hidden=32, layers=3, growth=8)
    assert model.model_config == {"name": "dfnet", "hidden_channels": 32, "dense_layers": 3,
                                  "growth": 8}


def test_rgbd_fcn_encoder_is_resnet34_with_a_four_channel_stem(rgbd_fcn: RGBDFCN) -> None:
    fc = 512 * 1000 + 1000  # ResNet-34's classifier: 512 features -> 1000 classes, bias
    extra_stem_channel = 64 * 1 * 7 * 7  # conv1 7x7, 64 filters, one more input channel
    expected = _count(resnet34(weights=None)) - fc + extra_stem_channel
    assert expected == 21_287_808
    assert _count(rgbd_fcn.encoder) == expected


def test_rgbd_fcn_decoder_and_head_count(rgbd_fcn: RGBDFCN) -> None:
    def level(cin: int, cout: int) -> int:
        return (_conv(cin, cout, 3, bias=False) + _bn(cout)
                + _conv(cout, cout, 3, bias=False) + _bn(cout))

    decoder = (level(512 + 256, 256) + level(256 + 128, 128) + level(128 + 64, 64)
               + level(64 + 64, 64) + level(64 + 4, 32))
    head = _conv(32, 1, 3)
    assert _count(rgbd_fcn.decoder) == decoder
    assert _count(rgbd_fcn.head) == head
    assert _count(rgbd_fcn) == 21_287_808 + decoder + head


def test_dfnet_flops_and_shape_at_320x240(dfnet: DFNet) -> None:
    rgb, depth = _inputs(240, 320)
    counter = FlopCounterMode(display=False)
    with torch.no_grad(), counter:
        out = dfnet(rgb, depth)
    gflops = counter.get_total_flops() / 1e9
    print(f"DFNet at 320x240: {gflops:.2f} GFLOPs")
    assert out.shape == (1, 1, 240, 320)
    assert math.isclose(gflops, DFNET_AUTHORS_GFLOPS, rel_tol=0.01)


def test_rgbd_fcn_shape_at_320x240(rgbd_fcn: RGBDFCN) -> None:
    rgb, depth = _inputs(240, 320)
    with torch.no_grad():
        out = rgbd_fcn(rgb, depth)
    assert out.shape == (1, 1, 240, 320)


@pytest.mark.parametrize("name", ["dfnet", "rgbd-fcn"])
@pytest.mark.parametrize(("h", "w"), [(32, 32), (37, 53), (33, 64)])
def test_output_shape_and_sign_at_any_size(name: str, h: int, w: int,
                                           dfnet: DFNet, rgbd_fcn: RGBDFCN) -> None:
    model = dfnet if name == "dfnet" else rgbd_fcn
    rgb, depth = _inputs(h, w, n=2)
    with torch.no_grad():
        out = model(rgb, depth)
    assert out.shape == (2, 1, h, w)
    assert out.dtype == torch.float32
    assert bool((out >= 0).all())
    assert bool(torch.isfinite(out).all())


def test_build_model_registers_both() -> None:
    assert isinstance(build_model("dfnet", bn_eps=1e-3), DFNet)
    model = build_model("rgbd-fcn", decoder_channels=(64, 32, 32, 16, 16))
    assert isinstance(model, RGBDFCN)
    assert model.model_config["name"] == "rgbd-fcn"
    assert all(m.eps == 1e-3 for m in build_model("dfnet", bn_eps=1e-3).modules()
               if isinstance(m, nn.BatchNorm2d))


@pytest.mark.parametrize(("name", "options"), [
    ("dfnet", {"growth": 0}),
    ("rgbd-fcn", {"decoder_channels": (64, 32)}),
    ("dfnet", {"no_such_option": 1}),
])
def test_bad_options_raise_value_error(name: str, options: dict) -> None:
    with pytest.raises(ValueError):
        build_model(name, **options)


@pytest.mark.parametrize("name", ["dfnet", "rgbd-fcn"])
def test_gradients_reach_every_parameter(name: str) -> None:
    torch.manual_seed(0)
    model = build_model(name)
    # training mode (batch statistics): the backward runs and every parameter gets a grad;
    # 64 pixels keep ResNet's 1/32 scale above one value per channel for BatchNorm
    rgb, depth = _inputs(32, 64)
    model.train()
    model(rgb, depth).mean().backward()
    assert all(p.grad is not None and bool(torch.isfinite(p.grad).all())
               for p in model.parameters())
    # eval mode: with fixed statistics even biases in front of BN get a non-zero gradient
    model.zero_grad(set_to_none=True)
    model.eval()
    model(rgb, depth).mean().backward()
    dead = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.any()]
    assert dead == []


@pytest.mark.parametrize("name", ["dfnet", "rgbd-fcn"])
@pytest.mark.parametrize(("rgb_shape", "depth_shape", "dtype"), [
    ((1, 3, 32, 32), (1, 3, 32, 32), torch.float32),  # depth with three channels
    ((1, 3, 32, 32), (1, 1, 32, 40), torch.float32),  # sizes differ
    ((1, 3, 16, 32), (1, 1, 16, 32), torch.float32),  # below the minimum size
    ((1, 3, 32, 32), (1, 1, 32, 32), torch.int64),  # not floating point
])
def test_bad_inputs_raise_value_error(name: str, rgb_shape: tuple, depth_shape: tuple,
                                      dtype: torch.dtype, dfnet: DFNet,
                                      rgbd_fcn: RGBDFCN) -> None:
    model = dfnet if name == "dfnet" else rgbd_fcn
    with pytest.raises(ValueError):
        model(torch.zeros(rgb_shape, dtype=dtype), torch.zeros(depth_shape, dtype=dtype))


def test_nan_depth_raises_value_error(dfnet: DFNet) -> None:
    rgb, depth = _inputs(32, 32)
    depth[0, 0, 3, 4] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        dfnet(rgb, depth)


def test_dfnet_scales_of_every_unit(dfnet: DFNet) -> None:
    """Stem 1/2; level l skip at 1/2**l, normal at 1/2**(l+1); decoder back up to 1/1."""
    h, w = 64, 96
    shapes: dict[str, tuple[int, ...]] = {}

    def record(name: str):
        def hook(module: nn.Module, args: tuple, out: torch.Tensor) -> None:
            shapes[name] = (tuple(args[0].shape[1:]), tuple(out.shape[1:]))
        return hook

    units = {"stem": dfnet.stem, "bottleneck": dfnet.bottleneck}
    units |= {f"skip{i}": m for i, m in enumerate(dfnet.encoder_skip, start=1)}
    units |= {f"normal{i}": m for i, m in enumerate(dfnet.encoder_normal, start=1)}
    units |= {f"up{i}": m for i, m in enumerate(dfnet.decoder, start=1)}
    handles = [m.register_forward_hook(record(n)) for n, m in units.items()]
    try:
        with torch.no_grad():
            dfnet(*_inputs(h, w))
    finally:
        for handle in handles:
            handle.remove()

    def at(scale: int, channels: int = 64) -> tuple[int, int, int]:
        return (channels, h // 2**scale, w // 2**scale)

    assert shapes["stem"] == ((4, h, w), at(1))
    for level in (1, 2, 3):
        assert shapes[f"skip{level}"] == (at(level), at(level))
        assert shapes[f"normal{level}"] == (at(level), at(level + 1))
    assert shapes["bottleneck"] == (at(4), at(4))
    assert shapes["up1"] == (at(4), at(3))
    assert shapes["up2"] == (at(3, 128), at(2))
    assert shapes["up3"] == (at(2, 128), at(1))
    assert shapes["up4"] == (at(1, 128), at(0))


def test_depth_downsampling_is_nearest() -> None:
    depth = torch.rand(1, 1, 16, 24)
    expected = F.interpolate(depth, scale_factor=0.5, mode="nearest")
    assert torch.equal(_downsample_nearest(depth), expected)


@pytest.mark.parametrize("name", ["dfnet", "rgbd-fcn"])
def test_padding_does_not_mix_the_batch_and_output_depends_on_depth(
        name: str, dfnet: DFNet, rgbd_fcn: RGBDFCN) -> None:
    model = dfnet if name == "dfnet" else rgbd_fcn
    rgb, depth = _inputs(37, 53, n=2)
    with torch.no_grad():
        both = model(rgb, depth)
        first = model(rgb[:1], depth[:1])
        changed = model(rgb[:1], depth[:1] * 2.0)
    torch.testing.assert_close(both[:1], first, rtol=1e-4, atol=1e-5)
    assert not torch.allclose(first, changed)

