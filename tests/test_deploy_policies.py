"""tode.deploy.policies: the ``auto`` policy against expectations computed here (the distance
to a rectangle in closed form), and the completer's ``auto`` with a runner whose output is
known exactly."""

import numpy as np
import pytest

from tode.deploy import DepthCompleter
from tode.deploy.policies import (
    AUTO_FEATHER_PX,
    AUTO_GROW_PX,
    AUTO_REFERENCE_SIDE_PX,
    AUTO_THRESHOLD,
    apply_policy,
    auto_weight,
    check_policy,
    default_policy,
)
from tode.errors import InputError

#: a 320x240 capture: half the reference side, so the band is half the reference's
H, W = 240, 320
#: the transparent rectangle (rows, columns), end exclusive
TOP, BOTTOM, LEFT, RIGHT = 80, 150, 100, 190
DEPTH_RANGE = (0.1, 5.0)
NETWORK_M = 0.75


def _probability() -> np.ndarray:
    """(H,W): 0.9 in the rectangle, exactly the threshold at one corner pixel of it, 0.2
    elsewhere, and 0.49 (just below the threshold) on a ring just outside it."""
    p = np.full((H, W), 0.2, np.float32)
    p[TOP - 1:BOTTOM + 1, LEFT - 1:RIGHT + 1] = 0.49
    p[TOP:BOTTOM, LEFT:RIGHT] = 0.9
    p[TOP, LEFT] = AUTO_THRESHOLD
    return p


def _expected_weight() -> np.ndarray:
    """The network's weight from the rectangle: Euclidean distance to it in closed form,
    1 up to the grow distance, linear to 0 over the feather band (both scaled with the
    shorter side from the 480-pixel reference)."""
    rows, cols = np.mgrid[0:H, 0:W].astype(np.float64)
    dy = np.maximum.reduce([TOP - rows, np.zeros_like(rows), rows - (BOTTOM - 1)])
    dx = np.maximum.reduce([LEFT - cols, np.zeros_like(cols), cols - (RIGHT - 1)])
    distance = np.hypot(dy, dx)
    scale = min(H, W) / AUTO_REFERENCE_SIDE_PX
    grow, feather = AUTO_GROW_PX * scale, AUTO_FEATHER_PX * scale
    return np.clip((grow + feather - distance) / feather, 0, 1)


def _raw() -> np.ndarray:
    """(H,W) float32 metres as a reader decodes millimetres, with holes and far pixels
    outside the rectangle's band."""
    rng = np.random.default_rng(0)
    raw = rng.integers(300, 2000, (H, W)).astype(np.float32) / np.float32(1000.0)
    raw[10:20, 10:30] = 0  # a hole
    raw[200:210, 250:260] = 9.0  # beyond the 5 m range
    raw[30:35, 40:45] = 0.05  # nearer than the 0.1 m range
    return raw


def test_auto_weight_is_the_grown_and_feathered_region() -> None:
    expected = _expected_weight()
    got = auto_weight(_probability())
    assert got.dtype == np.float32 and got.shape == (H, W)
    np.testing.assert_allclose(got, expected, atol=1e-5)
    assert (got == 1).sum() > (BOTTOM - TOP) * (RIGHT - LEFT)  # grown beyond the rectangle
    band = (expected > 0) & (expected < 1)
    assert band.any() and ((got[band] > 0) & (got[band] < 1)).all()
    assert not auto_weight(np.full((H, W), 0.49, np.float32)).any()


def test_auto_keeps_the_raw_depth_bit_for_bit_outside_the_region() -> None:
    raw = _raw()
    network = np.full((H, W), NETWORK_M, np.float32)
    valid = (raw >= DEPTH_RANGE[0]) & (raw <= DEPTH_RANGE[1]) & (raw > 0)
    out = apply_policy("auto", network, raw, None, valid, _probability())
    weight = _expected_weight()
    outside = (weight == 0) & valid
    assert outside.sum() > H * W // 2
    assert np.array_equal(out[outside].view(np.uint32), raw[outside].view(np.uint32))
    inside = (weight == 1) | ~valid
    assert np.array_equal(out[inside], network[inside])
    assert (~valid & (weight == 0)).sum() > 100  # holes and out-of-range pixels, filled
    band = (weight > 0) & (weight < 1) & valid
    np.testing.assert_allclose(out[band], weight[band] * NETWORK_M + (1 - weight[band])
                               * raw[band], atol=1e-5)


def test_auto_needs_a_mask_head_and_is_its_default() -> None:
    assert default_policy(True) == "auto" and default_policy(False) == "replace"
    assert check_policy("auto", mask_head=True) == "auto"
    with pytest.raises(InputError, match="policy 'auto' needs a network with a mask head"):
        check_policy("auto", mask_head=False)


class _KnownRunner:
    """A runner with a mask head at the capture's own size: depth NETWORK_M everywhere, the
    logit +8 on the rectangle and -8 elsewhere."""

    def __init__(self) -> None:
        self.mask_head = True
        self.model_config: dict = {}

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        out = np.full((len(rgb), 2, H, W), NETWORK_M, np.float32)
        out[:, 1] = -8.0
        out[:, 1, TOP:BOTTOM, LEFT:RIGHT] = 8.0
        return out


def test_the_completer_applies_auto_by_default_to_a_mask_head_runner() -> None:
    completer = DepthCompleter(_KnownRunner(), (W, H), DEPTH_RANGE)
    assert completer.policy == "auto" and completer.mask_head
    rgb = np.zeros((H, W, 3), np.uint8)
    raw_mm = np.random.default_rng(1).integers(300, 2000, (H, W)).astype(np.uint16)
    raw_mm[10:20, 10:30] = 0
    raw_mm[200:210, 250:260] = 9000
    result = completer.complete(rgb, raw_mm, depth_scale=1000.0)
    raw = raw_mm.astype(np.float32) / np.float32(1000.0)  # what the reader decodes
    inside = np.zeros((H, W), bool)
    inside[TOP:BOTTOM, LEFT:RIGHT] = True
    np.testing.assert_allclose(result.mask[inside], 1 / (1 + np.exp(-8.0)), rtol=1e-6)
    np.testing.assert_allclose(result.mask[~inside], 1 / (1 + np.exp(8.0)), rtol=1e-6)
    weight = _expected_weight()
    keep = (weight == 0) & (raw_mm > 0) & (raw_mm <= 5000)
    assert np.array_equal(result.depth[keep].view(np.uint32), raw[keep].view(np.uint32))
    filled = (weight == 1) | (raw_mm == 0) | (raw_mm > 5000)
    assert (result.depth[filled] == NETWORK_M).all()
    replaced = completer.complete(rgb, raw_mm, depth_scale=1000.0, policy="replace")
    assert (replaced.depth == NETWORK_M).all()
