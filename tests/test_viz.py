"""tode.viz: colour mapping, error maps, panels, PNG writing."""

import numpy as np
import pytest
from matplotlib import colormaps
from PIL import Image

from tode import viz


def _mpl(cmap: str, t: float) -> np.ndarray:
    return np.round(np.asarray(colormaps[cmap](t)[:3]) * 255).astype(np.uint8)


def test_colorize_ends_missing_and_clipping() -> None:
    depth = np.array([[0.5, 1.5, 0.0], [np.nan, np.inf, 9.0], [0.1, 1.0, -np.inf]], np.float32)
    out = viz.colorize(depth, 0.5, 1.5)
    assert out.shape == (3, 3, 3) and out.dtype == np.uint8
    np.testing.assert_array_equal(out[0, 0], _mpl("turbo", 0.0))
    np.testing.assert_array_equal(out[0, 1], _mpl("turbo", 1.0))
    np.testing.assert_array_equal(out[1, 2], _mpl("turbo", 1.0))  # above vmax: clipped
    np.testing.assert_array_equal(out[2, 0], _mpl("turbo", 0.0))  # below vmin: clipped
    for r, c in [(0, 2), (1, 0), (1, 1), (2, 2)]:
        np.testing.assert_array_equal(out[r, c], [0, 0, 0])
    middle = viz.colorize(np.array([[1.0]], np.float32), 0.5, 1.5, cmap="viridis")
    np.testing.assert_allclose(middle[0, 0], _mpl("viridis", 0.5), atol=2)


def test_error_colorize_is_signed_and_diverging() -> None:
    err = np.array([[0.0, 0.1, -0.1, np.nan, 0.5]], np.float32)
    out = viz.error_colorize(err, 0.1)
    np.testing.assert_allclose(out[0, 0], _mpl("RdBu_r", 0.5), atol=2)  # 0 -> near white
    assert out[0, 0].min() > 200
    red, blue = out[0, 1].astype(int), out[0, 2].astype(int)
    assert red[0] > red[2] + 50 and blue[2] > blue[0] + 50
    np.testing.assert_array_equal(out[0, 3], [0, 0, 0])
    np.testing.assert_array_equal(out[0, 4], out[0, 1])  # clipped at +vmax
    with pytest.raises(ValueError):
        viz.error_colorize(err, 0.0)


def test_panel_places_tiles_titles_and_colorbar() -> None:
    rng = np.random.default_rng(0)
    a = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
    b = rng.integers(0, 255, (120, 100, 3), dtype=np.uint8)  # resized to height 240
    plain = viz.panel([a, b], ["first", "second"])
    with_bar = viz.panel([a, b], ["first", "second"], colorbar=(0.3, 1.5, "depth (m)"))
    assert plain.dtype == np.uint8 and plain.ndim == 3
    assert plain.shape[1] == 320 + viz.TILE_GAP_PX + 200
    title_h = plain.shape[0] - 240
    assert title_h > 0
    np.testing.assert_array_equal(plain[title_h:, :320], a)  # first tile pasted unchanged
    np.testing.assert_array_equal(plain[title_h:, 324:326], np.repeat(np.repeat(
        b[:, :1], 2, axis=0), 2, axis=1))  # nearest x2 enlargement
    strip = plain[:title_h, :320]
    assert (strip < 128).any() and (strip == 255).mean() > 0.5  # dark text on white
    assert with_bar.shape[0] > plain.shape[0]
    np.testing.assert_array_equal(with_bar[: plain.shape[0]], plain)
    bar = with_bar[plain.shape[0]:]
    row = bar[viz.TILE_GAP_PX + 2]  # a row through the gradient
    coloured = row[(row != 255).any(axis=1)]
    np.testing.assert_allclose(coloured[0], _mpl("turbo", 0.0), atol=3)
    np.testing.assert_allclose(coloured[-1], _mpl("turbo", 1.0), atol=3)
    with pytest.raises(ValueError):
        viz.panel([a], ["x", "y"])
    with pytest.raises(ValueError):
        viz.panel([a], ["x"], colorbar=(1.0, 1.0, "bad"))


def test_save_png_round_trip_and_atomic(tmp_path) -> None:
    image = np.random.default_rng(1).integers(0, 255, (7, 9, 3), dtype=np.uint8)
    path = tmp_path / "sub" / "x.png"
    viz.save_png(path, image)
    np.testing.assert_array_equal(np.asarray(Image.open(path)), image)
    assert sorted(p.name for p in path.parent.iterdir()) == ["x.png"]
    with pytest.raises(ValueError):
        viz.save_png(tmp_path / "y.png", image.astype(np.float32))
    assert not (tmp_path / "y.png").exists()


def test_depth_range_uses_valid_pixels_only() -> None:
    a = np.array([[0.0, 0.5, np.nan]], np.float32)
    b = np.array([[2.0, 0.0, np.inf]], np.float32)
    assert viz.depth_range([a, b], percentile=100.0) == (0.5, 2.0)
    assert viz.depth_range([np.zeros((2, 2), np.float32)]) == (0.0, 1.0)
