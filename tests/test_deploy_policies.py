"""tode.deploy.policies: the ``auto`` policy against expectations computed here (the distance
to a rectangle in closed form), ``auto-anchored`` against offsets it must take out exactly,
and the completer's ``auto`` and ``auto-anchored`` with a runner whose output is known
exactly."""

import cv2
import numpy as np
import pytest

from tode.deploy import DepthCompleter
from tode.deploy.policies import (
    ANCHOR_FULL_SIZE_SIGMA_PX,
    ANCHOR_MIN_PIXELS,
    ANCHOR_PRIOR_SHARE,
    ANCHOR_SIGMA_PX,
    AUTO_FEATHER_PX,
    AUTO_GROW_PX,
    AUTO_REFERENCE_SIDE_PX,
    AUTO_THRESHOLD,
    RANGE_LIMIT_TOLERANCE,
    anchor_sigma_px,
    anchor_to_raw,
    apply_policy,
    auto_weight,
    check_policy,
    default_policy,
    policy_weight,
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
    """Off the region every valid raw reading is kept exactly, those outside the model's
    range (9 m beyond 5 m, 5 cm nearer than 10 cm) too; only the holes are filled."""
    raw = _raw()
    network = np.full((H, W), NETWORK_M, np.float32)
    valid = raw > 0
    out = apply_policy("auto", network, raw, None, valid, _probability(), DEPTH_RANGE)
    weight = _expected_weight()
    outside = (weight == 0) & valid
    assert outside.sum() > H * W // 2
    assert np.array_equal(out[outside].view(np.uint32), raw[outside].view(np.uint32))
    far, near = raw > DEPTH_RANGE[1], (raw > 0) & (raw < DEPTH_RANGE[0])
    assert (far & outside).sum() == 100 and (near & outside).sum() == 25
    inside = (weight == 1) | ~valid
    assert np.array_equal(out[inside], network[inside])
    assert (~valid & (weight == 0)).sum() == 200  # the hole, filled
    band = (weight > 0) & (weight < 1) & valid
    np.testing.assert_allclose(out[band], weight[band] * NETWORK_M + (1 - weight[band])
                               * raw[band], atol=1e-5)


def _out_of_range_raw() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(raw, far, near): 0.8 m everywhere, 9 m (beyond the 5 m range) on the upper half
    of the rectangle's left half and the band around it, 5 cm (nearer than 0.1 m) on the
    upper half of its right half and the band around it; far and near mark those pixels
    (the band below the rectangle stays at 0.8 m)."""
    raw = np.full((H, W), 0.8, np.float32)
    middle, centre = (LEFT + RIGHT) // 2, (TOP + BOTTOM) // 2
    raw[TOP - 12:centre, LEFT - 12:middle] = 9.0
    raw[TOP - 12:centre, middle:RIGHT + 12] = 0.05
    return raw, raw == np.float32(9.0), raw == np.float32(0.05)


def test_auto_replaces_out_of_range_raw_only_inside_the_grown_region() -> None:
    """A raw reading outside the model's range is never blended: inside the grown region
    (weight 1) the network replaces it (see-through depth behind glass), in the feather
    band and beyond it is kept exactly."""
    raw, far, near = _out_of_range_raw()
    network = np.full((H, W), NETWORK_M, np.float32)
    out = apply_policy("auto", network, raw, None, raw > 0, _probability(), DEPTH_RANGE)
    weight = _expected_weight()
    for beyond in (far, near):
        core, rest = beyond & (weight == 1), beyond & (weight < 1)
        assert core.sum() > 1000 and ((weight > 0) & rest).sum() > 50
        assert (out[core] == NETWORK_M).all()
        assert np.array_equal(out[rest], raw[rest])
    band = (weight > 0) & (weight < 1) & ~far & ~near
    assert band.any() and ((out[band] > NETWORK_M) & (out[band] < 0.8)).all()


def test_auto_keeps_out_of_range_raw_where_the_network_sits_at_its_limit() -> None:
    """Where the network's output is at its range limit on the raw reading's side (within
    RANGE_LIMIT_TOLERANCE), the network saw something beyond its range: the raw reading
    is kept; at the other limit, or inside the range, the network still wins."""
    raw, far, near = _out_of_range_raw()
    lo, hi = DEPTH_RANGE
    weight = _expected_weight()
    at_hi = np.full((H, W), hi * (1 - RANGE_LIMIT_TOLERANCE / 2), np.float32)
    at_lo = np.full((H, W), lo * (1 + RANGE_LIMIT_TOLERANCE / 2), np.float32)
    inside = np.full((H, W), hi * (1 - 2 * RANGE_LIMIT_TOLERANCE), np.float32)
    core = weight == 1
    for network, kept, replaced in ((at_hi, far, near), (at_lo, near, far),
                                    (inside, far & ~far, far | near)):
        out = apply_policy("auto", network, raw, None, raw > 0, _probability(), DEPTH_RANGE)
        assert np.array_equal(out[kept], raw[kept])
        assert (out[replaced & core] == network[replaced & core]).all()


def test_fill_missing_keeps_every_valid_raw_value_at_any_range() -> None:
    raw = _raw()
    network = np.full((H, W), NETWORK_M, np.float32)
    out = apply_policy("fill-missing", network, raw, None, raw > 0, None, DEPTH_RANGE)
    valid = raw > 0
    assert np.array_equal(out[valid].view(np.uint32), raw[valid].view(np.uint32))
    assert (out[~valid] == NETWORK_M).all()
    weight = policy_weight("fill-missing", network, raw, None, valid, None, DEPTH_RANGE)
    assert np.array_equal(weight, (~valid).astype(np.float32))


def test_auto_anchored_leaves_out_of_range_raw_out_of_its_residual() -> None:
    """Out-of-range readings kept by auto-anchored (off the region) are kept exactly but
    do not move the network: the anchored network equals the one anchored on the in-range
    kept pixels alone."""
    raw, far, near = _out_of_range_raw()
    network = np.full((H, W), NETWORK_M, np.float32)
    weight = _expected_weight()
    out = apply_policy("auto-anchored", network, raw, None, raw > 0, _probability(),
                       DEPTH_RANGE)
    kept = (weight <= 0) & ~far & ~near
    expected = anchor_to_raw(network, raw, kept, anchor_sigma_px(raw.shape))
    core = (weight == 1) & ~far & ~near
    np.testing.assert_array_equal(out[core], expected[core])
    rest = (far | near) & (weight < 1)
    assert np.array_equal(out[rest], raw[rest])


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
    keep = (weight == 0) & (raw_mm > 0)  # the 9 m pixels beyond the 5 m range included
    assert (keep & (raw_mm > 5000)).sum() == 100
    assert np.array_equal(result.depth[keep].view(np.uint32), raw[keep].view(np.uint32))
    filled = (weight == 1) | (raw_mm == 0)
    assert (result.depth[filled] == NETWORK_M).all()
    np.testing.assert_allclose(result.weight, np.where(raw_mm > 0, weight, 1), atol=1e-5)
    replaced = completer.complete(rgb, raw_mm, depth_scale=1000.0, policy="replace")
    assert (replaced.depth == NETWORK_M).all()


def _plane() -> np.ndarray:
    """(H,W) float32 metres: a slanted plane, 0.6 m at the top to about 0.9 m at the
    bottom, with a hole outside the rectangle's band."""
    rows = np.arange(H, dtype=np.float32)[:, None] * np.ones((1, W), np.float32)
    plane = (np.float32(0.6) + rows * np.float32(0.3 / H)).astype(np.float32)
    plane[10:20, 10:30] = 0
    return plane


def test_anchor_to_raw_takes_out_a_constant_offset_and_keeps_its_span() -> None:
    raw = _plane()
    kept = raw > 0
    kept[TOP:BOTTOM, LEFT:RIGHT] = False  # the transparent region keeps nothing
    network = np.where(raw > 0, raw, np.float32(0.7)) + np.float32(0.04)
    got = anchor_to_raw(network, raw, kept, sigma_px=6.0)
    # the kept pixels' residual is -0.04 everywhere: the network moves by exactly that
    np.testing.assert_allclose(got, network - 0.04, atol=1e-5)
    assert got.dtype == np.float32
    # fewer kept pixels than ANCHOR_MIN_PIXELS: the network is left as it is
    few = np.zeros((H, W), bool)
    few[0, :ANCHOR_MIN_PIXELS - 1] = True
    assert np.array_equal(anchor_to_raw(network, raw, few, 6.0), network)
    # the shift never leaves the span of the network's and the kept raw depths
    wild = raw.copy()
    wild[kept] = np.where(np.arange(kept.sum()) % 2, 0.3, 1.5)
    moved = anchor_to_raw(network, wild, kept, 6.0)
    assert moved.min() >= min(network.min(), 0.3) - 1e-6
    assert moved.max() <= max(network.max(), 1.5) + 1e-6


def test_anchor_to_raw_is_local() -> None:
    """Two halves with different offsets: each half's pixels move by their own offset when
    the Gaussian is small against the distance to the other half."""
    raw = np.full((H, W), 0.8, np.float32)
    network = raw.copy()
    network[:, : W // 2] += np.float32(0.02)
    network[:, W // 2:] += np.float32(0.06)
    kept = np.ones((H, W), bool)
    kept[TOP:BOTTOM, LEFT:RIGHT] = False
    got = anchor_to_raw(network, raw, kept, sigma_px=4.0)
    columns = np.arange(W)[None, :] * np.ones((H, 1), int)
    far = kept & (np.abs(columns - W // 2) > 20)  # more than 5 sigma from the other half
    np.testing.assert_allclose(got[far], 0.8, atol=1e-5)
    # across the middle the shift goes from one offset to the other, within their span
    assert (got >= 0.8 - 1e-5).all() and (got <= 0.84 + 1e-5).all()


def test_auto_anchored_fills_with_the_anchored_network_and_keeps_raw_outside() -> None:
    raw = _plane()
    valid = raw > 0
    network = np.where(valid, raw, np.float32(0.65)) + np.float32(0.03)
    out = apply_policy("auto-anchored", network, raw, None, valid, _probability())
    weight = _expected_weight()
    outside = (weight == 0) & valid
    assert np.array_equal(out[outside].view(np.uint32), raw[outside].view(np.uint32))
    # inside the region the network moved by the kept pixels' offset: the plane itself
    inside = (weight == 1) & valid
    np.testing.assert_allclose(out[inside], raw[inside], atol=1e-5)
    # the hole (raw missing) is filled with the moved network: 0.65 m
    np.testing.assert_allclose(out[10:20, 10:30], 0.65, atol=1e-5)
    # plain auto fills the region with the network's own depth, 3 cm off
    plain = apply_policy("auto", network, raw, None, valid, _probability())
    np.testing.assert_allclose(plain[inside], raw[inside] + 0.03, atol=1e-5)


def test_auto_anchored_needs_a_mask_head_and_scales_its_sigma() -> None:
    assert check_policy("auto-anchored", mask_head=True) == "auto-anchored"
    with pytest.raises(InputError, match="policy 'auto-anchored' needs a network with a mask"):
        check_policy("auto-anchored", mask_head=False)
    assert anchor_sigma_px((AUTO_REFERENCE_SIDE_PX, 640)) == ANCHOR_SIGMA_PX
    assert anchor_sigma_px((720, 1280)) == ANCHOR_SIGMA_PX * 720 / AUTO_REFERENCE_SIDE_PX


def test_the_completer_applies_auto_anchored_when_asked() -> None:
    """The known runner's depth is 0.75 m everywhere; the camera reads 0.8 m: inside the
    rectangle (and in the hole) auto-anchored gives the camera's 0.8 m, auto 0.75 m."""
    completer = DepthCompleter(_KnownRunner(), (W, H), DEPTH_RANGE)
    rgb = np.zeros((H, W, 3), np.uint8)
    raw_mm = np.full((H, W), 800, np.uint16)
    raw_mm[10:20, 10:30] = 0
    anchored = completer.complete(rgb, raw_mm, depth_scale=1000.0, policy="auto-anchored")
    inside = np.zeros((H, W), bool)
    inside[TOP:BOTTOM, LEFT:RIGHT] = True
    np.testing.assert_allclose(anchored.depth[inside], 0.8, atol=1e-5)
    np.testing.assert_allclose(anchored.depth[10:20, 10:30], 0.8, atol=1e-5)
    keep = (_expected_weight() == 0) & (raw_mm > 0)
    assert (anchored.depth[keep] == np.float32(800) / np.float32(1000.0)).all()
    plain = completer.complete(rgb, raw_mm, depth_scale=1000.0)
    assert (plain.depth[inside] == NETWORK_M).all()


def test_anchor_to_raw_at_a_reduced_size_matches_the_full_size_average() -> None:
    """A large sigma is averaged at a reduced size: on a smoothly varying offset it agrees
    with the normalised convolution computed here at full size to a fraction of a mm."""
    sigma = 4 * ANCHOR_FULL_SIZE_SIGMA_PX  # averaged at a quarter of the size
    columns = np.arange(W, dtype=np.float32)[None, :] * np.ones((H, 1), np.float32)
    raw = np.full((H, W), 0.8, np.float32)
    network = raw + np.float32(0.02) + np.float32(0.02) * np.sin(columns / 50).astype(np.float32)
    kept = np.ones((H, W), bool)
    kept[TOP:BOTTOM, LEFT:RIGHT] = False
    residual = np.where(kept, raw - network, 0).astype(np.float32)
    prior = np.median(residual[kept]) * ANCHOR_PRIOR_SHARE
    blur = cv2.GaussianBlur(residual, (0, 0), sigma)
    share = cv2.GaussianBlur(kept.astype(np.float32), (0, 0), sigma)
    expected = np.clip(network + (blur + prior) / (share + ANCHOR_PRIOR_SHARE),
                       min(network.min(), raw[kept].min()), max(network.max(), raw[kept].max()))
    got = anchor_to_raw(network, raw, kept, sigma)
    np.testing.assert_allclose(got, expected, atol=5e-4)
    # and the offset is mostly taken out inside the region (it was 2-4 cm)
    assert np.abs(got[TOP:BOTTOM, LEFT:RIGHT] - 0.8).max() < 0.01
