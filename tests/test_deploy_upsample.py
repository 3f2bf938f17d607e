"""tode.deploy.upsample: the colour-guided enlargement of the network's output against
expectations computed here (a constant, an ideal step), and its use by the completer."""

import cv2
import numpy as np
import pytest

from tode.deploy import DepthCompleter
from tode.deploy.upsample import (
    GUIDED_EPS,
    GuidedFilter,
    Upsampler,
    check_upsample,
    guided_filter_for,
)
from tode.errors import InputError

#: network and capture sizes (h, w): the capture is 4x the network
NET_SHAPE = (30, 40)
SHAPE = (120, 160)
#: the colour and depth edge: a capture column on a network pixel's border (network column
#: 16 starts there), so the network-size step of the ideal depth is aligned with it
EDGE_COL = 64
NEAR_M, FAR_M = 1.0, 2.0


def _step_frame() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(H,W,3) uint8 colour dark left of EDGE_COL and bright from it on, the ideal (H,W)
    depth on the same edge (NEAR_M left, FAR_M right), and that step at the network size
    (h,w)."""
    rgb = np.full((*SHAPE, 3), 50, np.uint8)
    rgb[:, EDGE_COL:] = 200
    depth = np.where(np.arange(SHAPE[1]) >= EDGE_COL, FAR_M, NEAR_M).astype(np.float32)
    scale = SHAPE[1] // NET_SHAPE[1]
    low = np.where(np.arange(NET_SHAPE[1]) >= EDGE_COL // scale, FAR_M, NEAR_M)
    return (rgb, np.repeat(depth[None], SHAPE[0], axis=0),
            np.repeat(low[None], NET_SHAPE[0], axis=0).astype(np.float32))


def test_a_constant_map_stays_that_constant() -> None:
    rgb = np.random.default_rng(1).integers(0, 256, (*SHAPE, 3), dtype=np.uint8)
    constant = np.full(NET_SHAPE, 1.2345, np.float32)
    upsampler = Upsampler("guided", rgb, NET_SHAPE)
    for out in (upsampler(constant), upsampler.depth(constant)):
        assert out.shape == SHAPE and out.dtype == np.float32
        np.testing.assert_allclose(out, 1.2345, rtol=0, atol=1e-6)
    full = GuidedFilter(rgb, radius=3)(np.full(SHAPE, -0.5, np.float32))  # the exact filter
    np.testing.assert_allclose(full, -0.5, rtol=0, atol=1e-6)


def test_a_step_on_a_colour_edge_stays_sharper_than_bilinear() -> None:
    rgb, truth, low = _step_frame()
    bilinear = Upsampler("bilinear", rgb, NET_SHAPE).depth(low)
    guided = Upsampler("guided", rgb, NET_SHAPE).depth(low)
    np.testing.assert_array_equal(bilinear, cv2.resize(low, SHAPE[::-1],
                                                       interpolation=cv2.INTER_LINEAR))
    step = FAR_M - NEAR_M
    # bilinear spreads the step over a network pixel (4 jumps of a quarter each); the
    # guided filter puts most of it between the two pixels of the colour edge
    assert np.diff(bilinear, axis=1).max() <= step / 4 + 1e-6
    jumps = np.diff(guided, axis=1)  # between each pixel and its right neighbour
    assert (jumps.argmax(axis=1) == EDGE_COL - 1).all()
    assert jumps[:, EDGE_COL - 1].min() > step / 2
    rmse = {name: float(np.sqrt(np.mean((d - truth) ** 2)))
            for name, d in (("bilinear", bilinear), ("guided", guided))}
    assert rmse["guided"] < 0.7 * rmse["bilinear"]
    for depth in (bilinear, guided):  # far from the edge both keep the two depths
        np.testing.assert_allclose(depth[:, :EDGE_COL - 24], NEAR_M, atol=1e-3)
        np.testing.assert_allclose(depth[:, EDGE_COL + 24:], FAR_M, atol=1e-3)


def test_smooth_depth_stays_bilinear_and_the_logit_follows_colour_edges() -> None:
    """A slanted plane (no depth step) under a textured colour image: the depth is the
    bilinear resize exactly (the filter would print the texture into it); a logit step on
    the colour edge is sharpened like the depth step above."""
    rgb, _, low_step = _step_frame()
    texture = np.random.default_rng(3).integers(0, 256, (*SHAPE, 3), dtype=np.uint8)
    plane = np.linspace(1.0, 1.05, NET_SHAPE[1], dtype=np.float32)[None].repeat(NET_SHAPE[0], 0)
    upsampler = Upsampler("guided", texture, NET_SHAPE)
    bilinear = cv2.resize(plane, SHAPE[::-1], interpolation=cv2.INTER_LINEAR)
    np.testing.assert_array_equal(upsampler.depth(plane), bilinear)
    assert np.abs(upsampler(plane) - bilinear).max() > 1e-4  # refined everywhere: texture
    logit = (low_step - 1.5) * 8  # -4 left of the edge, +4 right
    jumps = np.diff(Upsampler("guided", rgb, NET_SHAPE)(logit), axis=1)
    assert (jumps.argmax(axis=1) == EDGE_COL - 1).all() and jumps.max() > 4


def test_what_is_resampled() -> None:
    rgb = np.zeros((*NET_SHAPE, 3), np.uint8)
    values = np.random.default_rng(2).random(NET_SHAPE).astype(np.float32)
    same = Upsampler("guided", rgb, NET_SHAPE)
    assert same(values) is values and same.depth(values) is values  # the network's own size
    assert guided_filter_for(np.zeros((20, 60, 3), np.uint8), NET_SHAPE) is None  # a shrink
    grid = guided_filter_for(np.zeros((*SHAPE, 3), np.uint8), NET_SHAPE)
    assert grid.stats_shape == (60, 80) and grid.radius == 2  # 2x the network, 1 net px
    with pytest.raises(InputError, match="upsample must be one of guided, bilinear"):
        check_upsample("bicubic")
    assert GUIDED_EPS > 0


class _StepRunner:
    """A runner without a mask head whose depth is the network-size step of
    :func:`_step_frame`."""

    def __init__(self) -> None:
        self.model_config: dict = {}

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        return np.repeat(_step_frame()[2][None, None], len(rgb), axis=0)


def test_the_completer_upsamples_guided_by_default() -> None:
    rgb, truth, _ = _step_frame()
    raw_mm = np.full(SHAPE, 1500, np.uint16)
    runner = _StepRunner()
    size = NET_SHAPE[::-1]
    guided = DepthCompleter(runner, size, (0.1, 5.0)).complete(rgb, raw_mm, depth_scale=1e3)
    bilinear = DepthCompleter(runner, size, (0.1, 5.0), upsample="bilinear").complete(
        rgb, raw_mm, depth_scale=1e3)
    np.testing.assert_array_equal(bilinear.depth, cv2.resize(
        bilinear.network_depth, SHAPE[::-1], interpolation=cv2.INTER_LINEAR))
    np.testing.assert_array_equal(guided.depth, Upsampler("guided", rgb, NET_SHAPE).depth(
        guided.network_depth))
    assert np.sqrt(np.mean((guided.depth - truth) ** 2)) < np.sqrt(np.mean(
        (bilinear.depth - truth) ** 2))
    with pytest.raises(InputError, match="upsample must be one of"):
        DepthCompleter(runner, size, upsample="nearest")
