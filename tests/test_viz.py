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


def test_probability_colorize_is_grey_with_the_regions_outline() -> None:
    p = np.array([[0.0, 0.5, 1.0, np.nan, 2.0]], np.float32)
    out = viz.probability_colorize(p)
    np.testing.assert_array_equal(out[0, :, 0], [0, 128, 255, 0, 255])
    assert (out[..., 0] == out[..., 1]).all() and (out[..., 1] == out[..., 2]).all()
    region = np.zeros((240, 320), bool)
    region[60:180, 100:220] = True
    drawn = viz.probability_colorize(np.full(region.shape, 0.25, np.float32), region)
    outline = (drawn == viz.OUTLINE_RGB).all(axis=2)
    width = round(240 * viz.OUTLINE_FRACTION)  # 1 pixel per 240 of height
    border = region.copy()
    border[60 + width:180 - width, 100 + width:220 - width] = False
    np.testing.assert_array_equal(outline, border)  # the region's edge, inside it
    with pytest.raises(ValueError, match="differ in shape"):
        viz.probability_colorize(p, np.ones((2, 2), bool))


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


def test_save_png_levels_give_the_same_pixels_and_smaller_files_at_higher_levels(
        tmp_path) -> None:
    ramp = np.tile(np.arange(256, dtype=np.uint8), (64, 1))
    image = np.stack([ramp, ramp[:, ::-1], np.full_like(ramp, 7)], axis=-1)
    viz.save_png(tmp_path / "fast.png", image, viz.FAST_PNG_LEVEL)
    viz.save_png(tmp_path / "small.png", image)
    for name in ("fast.png", "small.png"):
        np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / name)), image)
    assert (tmp_path / "small.png").stat().st_size < (tmp_path / "fast.png").stat().st_size


def test_bundled_colormaps_equal_matplotlibs() -> None:
    with np.load(viz.BUNDLED_COLORMAPS_FILE) as tables:
        assert sorted(tables.files) == sorted(viz.BUNDLED_COLORMAPS)
        for name in viz.BUNDLED_COLORMAPS:
            expected = np.round(colormaps[name](np.linspace(0, 1, viz.LUT_SIZE))[:, :3] * 255)
            np.testing.assert_array_equal(tables[name], expected.astype(np.uint8))


def test_a_panel_with_the_bundled_colormaps_imports_no_matplotlib() -> None:
    import subprocess
    import sys

    code = ("import sys, numpy as np; from tode import viz; d = np.ones((8, 8), np.float32); "
            "viz.panel([viz.colorize(d, 0, 2), viz.error_colorize(d - 1, 0.1)], ['a', 'b'], "
            "colorbar=(0.0, 2.0, 'm')); print('matplotlib' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert done.stdout.strip() == "False"


def test_depth_range_uses_valid_pixels_only() -> None:
    a = np.array([[0.0, 0.5, np.nan]], np.float32)
    b = np.array([[2.0, 0.0, np.inf]], np.float32)
    assert viz.depth_range([a, b], percentile=100.0) == (0.5, 2.0)
    assert viz.depth_range([np.zeros((2, 2), np.float32)]) == (0.0, 1.0)


def test_frame_depth_range_is_the_robust_range_of_the_valid_gt() -> None:
    rng = np.random.default_rng(0)
    gt = rng.uniform(0.85, 0.95, (60, 80)).astype(np.float32)  # a scene at 0.9 m
    gt[:5] = 0.0
    gt[5, :3] = [np.nan, np.inf, -1.0]
    gt[6, 0], gt[6, 1] = 0.01, 9.0  # single stray pixels fall outside the 1-99 percentiles
    lo, hi = viz.frame_depth_range(gt)
    valid = gt[np.isfinite(gt) & (gt > 0)]
    assert (lo, hi) == pytest.approx(tuple(np.percentile(valid, viz.FRAME_RANGE_PERCENTILES)))
    assert 0.85 <= lo < 0.87 and 0.93 < hi <= 0.95
    colours = viz.colorize(gt, lo, hi)[7:]
    assert len(np.unique(colours.reshape(-1, 3), axis=0)) > viz.LUT_SIZE // 2  # not flat
    flat = np.full((4, 4), 0.9, np.float32)
    assert viz.frame_depth_range(flat) == pytest.approx((0.9, 0.9 + viz.MIN_DEPTH_SPAN_M))
    assert viz.frame_depth_range(np.zeros((4, 4), np.float32)) == viz.EMPTY_DEPTH_RANGE


def test_depth_error_colorize_marks_missing_predictions_as_errors() -> None:
    gt = np.array([[1.0, 1.0, 1.0, 1.0, 0.0, 1.0]], np.float32)
    pred = np.array([[1.0, 1.0 + viz.ERROR_RANGE_M, 0.0, -0.5, 1.2, np.nan]], np.float32)
    out = viz.depth_error_colorize(pred, gt)
    np.testing.assert_array_equal(out[0, :2], viz.error_colorize(
        np.array([[0.0, viz.ERROR_RANGE_M]], np.float32), viz.ERROR_RANGE_M)[0])
    for col in (2, 3, 5):  # GT valid, no predicted depth: an error, not "missing"
        np.testing.assert_array_equal(out[0, col], viz.NO_PREDICTION_RGB)
    np.testing.assert_array_equal(out[0, 4], viz.MISSING_RGB)  # no reference
    with pytest.raises(ValueError):
        viz.depth_error_colorize(pred, gt[:, :3])


def _sample(index: int, gt: np.ndarray, pred: np.ndarray):
    from tode.engine.evaluate import FrameSample

    h, w = gt.shape
    return FrameSample(index=index, frame=f"f{index}", rgb=np.zeros((h, w, 3), np.uint8),
                       raw=gt.copy(), gt=gt, mask=np.ones((h, w), bool), pred=pred,
                       K=np.eye(3))


def test_report_panels_use_each_frames_gt_range_and_a_fixed_error_range(
        tmp_path, monkeypatch) -> None:
    from tode.engine import report

    drawn = []
    real_panel = viz.panel

    def spy(images, titles, colorbar=None, cmap="turbo"):
        drawn.append((images, titles, colorbar))
        return real_panel(images, titles, colorbar=colorbar, cmap=cmap)

    monkeypatch.setattr(report.viz, "panel", spy)
    near = np.tile(np.linspace(0.85, 0.95, 40, dtype=np.float32), (30, 1))
    far = near + 2.0
    pred = near.copy()
    pred[:, :5] = 0.0  # the network gave no depth here, where the GT is valid
    samples = {"tode": {0: _sample(0, near, pred), 1: _sample(1, far, far + 0.01)}}
    summary = {"tode": {k: 0.0 for k in ("rmse", "rel", "mae", "delta_105", "delta_110",
                                          "delta_125", "frames", "empty_frames")}}
    page = report.write_report(tmp_path, summary, samples, "transcg").read_text()
    assert [d[2][:2] for d in drawn] == [viz.frame_depth_range(near), viz.frame_depth_range(far)]
    images, titles, _ = drawn[0]
    assert titles[-1] == "tode - GT, ±5 cm"
    scale = images[-1].shape[0] // near.shape[0]
    np.testing.assert_array_equal(images[-1][0, 0], viz.NO_PREDICTION_RGB)
    np.testing.assert_array_equal(
        images[-1][::scale, ::scale], viz.depth_error_colorize(pred, near, viz.ERROR_RANGE_M))
    assert f"[-{viz.ERROR_RANGE_M:g}, {viz.ERROR_RANGE_M:g}] m" in page


def test_report_panel_shows_the_mask_and_the_predicted_probability(monkeypatch) -> None:
    from dataclasses import replace

    from tode.engine import report

    drawn = []
    real_panel = viz.panel

    def spy(images, titles, colorbar=None, cmap="turbo"):
        drawn.append((images, titles))
        return real_panel(images, titles, colorbar=colorbar, cmap=cmap)

    monkeypatch.setattr(report.viz, "panel", spy)
    gt = np.full((30, 40), 0.9, np.float32)
    prob = np.tile(np.linspace(0.0, 1.0, 40, dtype=np.float32), (30, 1))
    plain = _sample(0, gt, gt)
    head = replace(plain, prob=prob, mask=prob > 0.5)
    tile = report.probability_tile(prob)
    assert tile.dtype == np.uint8 and (tile[0, 0], tile[0, -1]) == (0, report.GREY_MAX)
    report.frame_panel({"tode": plain})
    report.frame_panel({"tode": head})
    (_, plain_titles), (images, titles) = drawn
    assert "transparent mask" not in plain_titles  # without a probability: as before
    assert titles == [*plain_titles, "transparent mask", "tode P(transparent)"]
    scale = images[-1].shape[0] // prob.shape[0]
    np.testing.assert_array_equal(images[-1][::scale, ::scale], tile)
    np.testing.assert_array_equal(images[-2][::scale, ::scale],
                                  np.where(prob > 0.5, report.GREY_MAX, 0))


def test_contact_sheet_row_is_drawn_with_viz_on_the_frames_range(tmp_path, monkeypatch) -> None:
    import cv2

    from tode.synth import preview

    frame = tmp_path / "scene1" / "0"
    frame.mkdir(parents=True)
    rng = np.random.default_rng(0)
    gt_mm = np.tile(np.linspace(850, 950, 64), (48, 1)).astype(np.uint16)
    raw_mm = gt_mm.copy()
    raw_mm[10:20, 10:20] = 0
    mask = np.zeros((48, 64), np.uint8)
    mask[10:20, 10:20] = 1
    cv2.imwrite(str(frame / "rgb1.png"), rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    for name, image in (("depth1", raw_mm), ("depth1-gt", gt_mm), ("depth1-gt-mask", mask)):
        cv2.imwrite(str(frame / f"{name}.png"), image)
    drawn = []
    real_panel = viz.panel

    def spy(images, titles, colorbar=None, cmap="turbo"):
        drawn.append((images, titles, colorbar))
        return real_panel(images, titles, colorbar=colorbar, cmap=cmap)

    monkeypatch.setattr(preview.viz, "panel", spy)
    sheet = preview.contact_sheet(tmp_path, tile_width=128)
    (images, titles, colorbar), = drawn
    gt = gt_mm.astype(np.float32) / 1000
    lo, hi = viz.frame_depth_range(gt)
    assert colorbar == (lo, hi, "depth (m)") and titles[0].startswith("scene1/0")
    np.testing.assert_array_equal(images[2][::2, ::2], viz.colorize(gt, lo, hi))
    np.testing.assert_array_equal(images[1][20:40, 20:40], 0)  # missing raw depth: black
    assert sheet.shape[1] == 4 * 128 + 3 * viz.TILE_GAP_PX
