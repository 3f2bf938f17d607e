"""The push-pull hole fill under the network's residual: its coarse levels brought up
nearest (``residual="filled"``, squares in a large hole) or bilinearly
(``residual="filled-smooth"``, a surface without steps)."""

from __future__ import annotations

import pytest
import torch

from tode.models import build_model
from tode.models.common import fill_missing_depth

#: a depth ramp across the frame, metres: the surface a filled hole should continue
RAMP_M = (0.5, 1.5)


def _ramp_with_hole() -> tuple[torch.Tensor, torch.Tensor]:
    """(raw with an 80x80 hole, the ramp itself) (1,1,120,160) metres."""
    ramp = torch.linspace(*RAMP_M, 160).view(1, 1, 1, 160).expand(1, 1, 120, 160).clone()
    raw = ramp.clone()
    raw[..., 20:100, 30:110] = 0.0
    return raw, ramp


def _roughness_mm(depth: torch.Tensor, where: torch.Tensor) -> float:
    """Mean |second difference| along the rows of ``depth`` over ``where``, millimetres."""
    d2 = (depth[..., 2:] - 2 * depth[..., 1:-1] + depth[..., :-2]).abs()
    return float(d2[where[..., 1:-1]].mean()) * 1000


@pytest.mark.parametrize("interpolation", ["nearest", "bilinear"])
def test_fill_keeps_every_valid_pixel_and_an_empty_map_stays_empty(interpolation: str) -> None:
    raw, _ = _ramp_with_hole()
    filled = fill_missing_depth(raw, interpolation=interpolation)
    valid = raw > 0
    assert torch.equal(filled[valid], raw[valid])
    assert (filled[~valid] > 0).all()
    empty = torch.zeros(1, 1, 24, 32)
    assert torch.equal(fill_missing_depth(empty, interpolation=interpolation), empty)


def test_bilinear_fill_of_a_large_hole_has_no_steps() -> None:
    raw, ramp = _ramp_with_hole()
    hole = raw == 0
    nearest = fill_missing_depth(raw, interpolation="nearest")
    smooth = fill_missing_depth(raw, interpolation="bilinear")
    # the ramp's own second difference is 0: the squares of the nearest fill step by
    # millimetres, the bilinear fill stays within a fraction of one
    assert _roughness_mm(nearest, hole) > 5.0
    assert _roughness_mm(smooth, hole) < 1.0
    err_nearest = (nearest - ramp)[hole].abs().mean()
    err_smooth = (smooth - ramp)[hole].abs().mean()
    assert err_smooth < 0.5 * err_nearest


def test_filled_smooth_runs_the_same_weights_and_differs_only_through_the_holes() -> None:
    torch.manual_seed(2)
    blocky = build_model("tode", residual="filled").eval()
    smooth = build_model("tode", residual="filled-smooth").eval()
    smooth.load_state_dict(blocky.state_dict())
    rgb = torch.rand(1, 3, 48, 64)
    full = torch.rand(1, 1, 48, 64) + 0.5
    with torch.no_grad():
        torch.testing.assert_close(smooth(rgb, full), blocky(rgb, full), rtol=0, atol=0)
        holed = full.clone()
        holed[..., 8:40, 8:56] = 0.0
        assert not torch.equal(smooth(rgb, holed), blocky(rgb, holed))


def test_bilinear_fill_traces() -> None:
    raw, _ = _ramp_with_hole()
    traced = torch.jit.trace(lambda d: fill_missing_depth(d, interpolation="bilinear"), raw)
    torch.testing.assert_close(traced(raw), fill_missing_depth(raw, interpolation="bilinear"))
