"""Pictures of depth maps: colour mapping, error maps, titled panels with a colour bar.

Every function takes and returns numpy arrays; images are (H,W,3) uint8 RGB. Depth is in
metres with 0 (or NaN/inf) meaning missing, which is drawn black so holes stand out.
Text is drawn with PIL using the DejaVu Sans font that matplotlib ships, so nothing depends
on the system's fonts. The colormaps the package draws with (:data:`BUNDLED_COLORMAPS`) are
read from ``colormaps.npz`` beside this module, matplotlib's own tables stored once
(tests/test_viz.py checks that they equal matplotlib's), so that a picture costs no
matplotlib import (a third of a second of ``tode complete``'s start); other colormaps come
from matplotlib.

The conventions of the pictures drawn against a ground truth (the ``tode synth preview``
contact sheet, the ``tode eval`` / ``tode demo`` report):

* depth is coloured on each frame's own scale, :func:`frame_depth_range` of its ground
  truth (a scene at 0.9 m gets the whole colormap, not a sliver of a fixed 0.4-3 m scale);
* signed errors (prediction - GT) are coloured on the fixed symmetric range
  ``[-ERROR_RANGE_M, ERROR_RANGE_M]`` (:func:`depth_error_colorize`), stated on the picture;
* a prediction <= 0 where the GT is valid is an error, drawn NO_PREDICTION_RGB, not the
  black of "no reference".
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from functools import lru_cache
from importlib.util import find_spec
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from tode.fileio import atomic_path

#: entries of the colour look-up tables taken from matplotlib's colormaps
LUT_SIZE = 256
#: matplotlib's colormaps stored with the package, (LUT_SIZE, 3) uint8 each, by name
BUNDLED_COLORMAPS_FILE = Path(__file__).with_name("colormaps.npz")
BUNDLED_COLORMAPS = ("turbo", "RdBu_r")
#: matplotlib's copy of DejaVu Sans, relative to its package folder
MATPLOTLIB_FONT = Path("mpl-data", "fonts", "ttf", "DejaVuSans.ttf")
#: zlib level of :func:`save_png`: 6 (PIL's default, smallest files) for figures kept in
#: docs and reports; FAST_PNG_LEVEL for per-frame outputs, where the encoding of a
#: full-size panel was the largest stage of ``tode complete`` (benchmarks/cold_start.py):
#: several times faster for somewhat larger files
PNG_LEVEL = 6
FAST_PNG_LEVEL = 1
#: diverging colormap of :func:`error_colorize` (blue = negative, white = 0, red = positive)
ERROR_CMAP = "RdBu_r"
#: colour of missing / non-finite pixels
MISSING_RGB = (0, 0, 0)
#: colour, in error maps, of pixels whose GT is valid but whose prediction is not (<= 0 or
#: non-finite): magenta, which neither the diverging map nor "missing" black uses
NO_PREDICTION_RGB = (255, 0, 255)
#: percentiles of a frame's valid GT that bound its depth colour scale (robust to a few
#: stray near or far pixels)
FRAME_RANGE_PERCENTILES = (1.0, 99.0)
#: narrowest depth colour scale, in metres (a flat frame still gets a valid range)
MIN_DEPTH_SPAN_M = 1e-3
#: colour scale of an empty frame (no valid GT), in metres
EMPTY_DEPTH_RANGE = (0.0, 1.0)
#: the fixed limit of signed error maps, in metres: errors are coloured on [-0.05, 0.05] m
#: (blue = prediction nearer than GT, red = farther), larger magnitudes clipped
ERROR_RANGE_M = 0.05
BACKGROUND_RGB = (255, 255, 255)
TEXT_RGB = (0, 0, 0)
#: title font height as a fraction of the tile height, and its bounds in pixels
TITLE_FONT_FRACTION = 0.06
MIN_FONT_PX = 11
MAX_FONT_PX = 28
#: smallest font a title is shrunk to so that it fits its tile
MIN_FIT_FONT_PX = 8
#: gap between tiles, in pixels
TILE_GAP_PX = 4
#: grey level of probability 1 in the 8-bit form of a probability (:func:`probability_grey`)
PROBABILITY_GREY_MAX = np.iinfo(np.uint8).max
#: colour of the outline a probability tile draws around a region (e.g. where the ``auto``
#: policy used the network), and its width as a fraction of the tile height (at least 1 px)
OUTLINE_RGB = (0, 220, 0)
OUTLINE_FRACTION = 1 / 240
#: colour bar: height of the gradient strip (fraction of the tile height, at least the
#: font size), number of tick labels, tick mark length in pixels
COLORBAR_FRACTION = 0.07
COLORBAR_TICKS = 5
TICK_LENGTH_PX = 4


def matplotlib_lut(cmap: str) -> np.ndarray:
    """(LUT_SIZE, 3) uint8 colours of a matplotlib colormap, computed by matplotlib."""
    from matplotlib import colormaps

    colors = colormaps[cmap](np.linspace(0.0, 1.0, LUT_SIZE))[:, :3]
    return np.round(colors * 255).astype(np.uint8)


@lru_cache(maxsize=8)
def _lut(cmap: str) -> np.ndarray:
    """(LUT_SIZE, 3) uint8 colours of a matplotlib colormap (the bundled copy when it is
    one of :data:`BUNDLED_COLORMAPS`)."""
    if cmap in BUNDLED_COLORMAPS:
        with np.load(BUNDLED_COLORMAPS_FILE) as tables:
            return tables[cmap]
    return matplotlib_lut(cmap)


def _font_file() -> str:
    """Path of matplotlib's DejaVu Sans, found without importing matplotlib."""
    spec = find_spec("matplotlib")
    if spec is not None and spec.origin is not None:
        path = Path(spec.origin).parent / MATPLOTLIB_FONT
        if path.is_file():
            return str(path)
    from matplotlib import font_manager

    return font_manager.findfont("DejaVu Sans")


@lru_cache(maxsize=8)
def _font(size_px: int) -> ImageFont.FreeTypeFont:
    return ImageFont.truetype(_font_file(), size_px)


def _map(values: np.ndarray, lo: float, hi: float, cmap: str, valid: np.ndarray) -> np.ndarray:
    if not hi > lo:
        raise ValueError(f"colour range must have vmax > vmin, got [{lo}, {hi}]")
    t = np.clip((np.nan_to_num(values, nan=lo, posinf=hi, neginf=lo) - lo) / (hi - lo), 0.0, 1.0)
    out = _lut(cmap)[np.round(t * (LUT_SIZE - 1)).astype(np.intp)]
    out[~valid] = MISSING_RGB
    return out


def colorize(depth_hw: np.ndarray, vmin: float, vmax: float, cmap: str = "turbo") -> np.ndarray:
    """Colour an (H,W) depth map in metres: ``vmin`` -> the colormap's first colour, ``vmax``
    -> its last (values outside are clipped); 0 and non-finite pixels are black.

    Returns (H,W,3) uint8 RGB.
    """
    depth = np.asarray(depth_hw, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H,W), got shape {depth.shape}")
    valid = np.isfinite(depth) & (depth != 0)
    return _map(depth, vmin, vmax, cmap, valid)


def error_colorize(err_hw: np.ndarray, vmax: float) -> np.ndarray:
    """Colour an (H,W) signed error map (metres) with a diverging map over [-vmax, vmax]:
    blue = negative (e.g. prediction nearer than the reference), white = 0, red = positive;
    larger magnitudes are clipped. An absolute error map (all >= 0) shows white -> red.
    Non-finite pixels (NaN = "no reference here") are black; 0 is a valid, white value.

    Returns (H,W,3) uint8 RGB.
    """
    err = np.asarray(err_hw, dtype=np.float32)
    if err.ndim != 2:
        raise ValueError(f"error map must be (H,W), got shape {err.shape}")
    if not vmax > 0:
        raise ValueError(f"vmax must be positive, got {vmax}")
    return _map(err, -vmax, vmax, ERROR_CMAP, np.isfinite(err))


def depth_error_colorize(pred_hw: np.ndarray, gt_hw: np.ndarray,
                         vmax: float = ERROR_RANGE_M) -> np.ndarray:
    """Colour the signed error ``pred - gt`` of two (H,W) depth maps in metres with
    :func:`error_colorize` over [-vmax, vmax]. Where the GT is invalid (<= 0 or non-finite)
    there is no reference: black. Where the GT is valid but the prediction is not (<= 0 or
    non-finite) the network gave no depth, which is an error: NO_PREDICTION_RGB.

    Returns (H,W,3) uint8 RGB.
    """
    pred = np.asarray(pred_hw, dtype=np.float32)
    gt = np.asarray(gt_hw, dtype=np.float32)
    if pred.shape != gt.shape or pred.ndim != 2:
        raise ValueError(f"prediction and GT must be (H,W) of one size, got {pred.shape} and "
                         f"{gt.shape}")
    reference = np.isfinite(gt) & (gt > 0)
    predicted = np.isfinite(pred) & (pred > 0)
    out = error_colorize(np.where(reference & predicted, pred - gt, np.nan), vmax)
    out[reference & ~predicted] = NO_PREDICTION_RGB
    return out


def probability_grey(probability_hw: np.ndarray) -> np.ndarray:
    """An (H,W) probability in [0, 1] (or a bool mask) as (H,W) uint8 grey: the probability
    times PROBABILITY_GREY_MAX, rounded (0 black, 1 white; NaN black, values outside [0, 1]
    clipped). The one 8-bit form of a transparency probability: ``tode complete``'s
    ``<name>_mask.png``, the robots' mask images, the report's and the picture's tiles."""
    probability = np.nan_to_num(np.asarray(probability_hw, dtype=np.float32), nan=0.0)
    return np.round(np.clip(probability, 0.0, 1.0) * PROBABILITY_GREY_MAX).astype(np.uint8)


def probability_colorize(probability_hw: np.ndarray,
                         region_hw: np.ndarray | None = None) -> np.ndarray:
    """Draw an (H,W) probability in [0, 1] in grey (0 black, 1 white; NaN black) and, if
    given, the border of the (H,W) bool ``region`` in OUTLINE_RGB (inside its edge,
    OUTLINE_FRACTION of the height wide).

    Returns (H,W,3) uint8 RGB.
    """
    probability = np.asarray(probability_hw, dtype=np.float32)
    if probability.ndim != 2:
        raise ValueError(f"probability must be (H,W), got shape {probability.shape}")
    out = np.repeat(probability_grey(probability)[..., None], 3, axis=2)
    if region_hw is not None:
        region = np.asarray(region_hw, dtype=bool)
        if region.shape != probability.shape:
            raise ValueError(f"region {region.shape} and probability {probability.shape} "
                             "differ in shape")
        import cv2

        width = max(1, round(probability.shape[0] * OUTLINE_FRACTION))
        # the region shrunk by a square of 2 width + 1 (the minimum over it, the image's
        # edge repeated: PIL's MinFilter, which was ten times slower at 640x480)
        inner = cv2.erode(region.astype(np.uint8), np.ones((2 * width + 1,) * 2, np.uint8),
                          borderType=cv2.BORDER_REPLICATE)
        out[region & (inner == 0)] = OUTLINE_RGB
    return out


def _fit_height(image: np.ndarray, height: int) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"panel tiles must be (H,W,3) uint8, got {image.shape} {image.dtype}")
    if image.shape[0] == height:
        return image
    width = max(1, round(image.shape[1] * height / image.shape[0]))
    return np.asarray(Image.fromarray(image).resize((width, height), Image.NEAREST))


def _fitted_title(draw: ImageDraw.ImageDraw, text: str, width: int, size_px: int
                  ) -> tuple[str, ImageFont.FreeTypeFont]:
    """The largest font up to ``size_px`` (down to MIN_FIT_FONT_PX) in which ``text`` fits
    ``width`` pixels; at the smallest size the text is cut and ends with an ellipsis."""
    for size in range(size_px, MIN_FIT_FONT_PX - 1, -1):
        font = _font(size)
        if draw.textlength(text, font=font) <= width:
            return text, font
    while len(text) > 1 and draw.textlength(text + "…", font=font) > width:
        text = text[:-1]
    return text + "…", font


def _text_centered(draw: ImageDraw.ImageDraw, text: str, centre_x: float, top: int,
                   font: ImageFont.FreeTypeFont) -> None:
    width = draw.textlength(text, font=font)
    draw.text((centre_x - width / 2, top), text, fill=TEXT_RGB, font=font)


def _colorbar(width: int, tile_height: int, font: ImageFont.FreeTypeFont, font_px: int,
              vmin: float, vmax: float, label: str, cmap: str) -> np.ndarray:
    """A horizontal colour bar strip: gradient, tick marks, tick labels, then the label."""
    margin = font_px * 3
    bar_h = max(font_px, round(tile_height * COLORBAR_FRACTION))
    bar_w = max(1, width - 2 * margin)
    height = TILE_GAP_PX + bar_h + TICK_LENGTH_PX + 2 * round(font_px * 1.3) + TILE_GAP_PX
    strip = Image.new("RGB", (width, height), BACKGROUND_RGB)
    gradient = _lut(cmap)[np.round(np.linspace(0, LUT_SIZE - 1, bar_w)).astype(np.intp)]
    strip.paste(Image.fromarray(np.repeat(gradient[None], bar_h, axis=0)),
                (margin, TILE_GAP_PX))
    draw = ImageDraw.Draw(strip)
    tick_top = TILE_GAP_PX + bar_h
    for value in np.linspace(vmin, vmax, COLORBAR_TICKS):
        x = margin + (value - vmin) / (vmax - vmin) * (bar_w - 1)
        draw.line([(x, tick_top), (x, tick_top + TICK_LENGTH_PX)], fill=TEXT_RGB)
        _text_centered(draw, f"{value:.3g}", x, tick_top + TICK_LENGTH_PX, font)
    _text_centered(draw, label, width / 2, tick_top + TICK_LENGTH_PX + round(font_px * 1.3),
                   font)
    return np.asarray(strip)


def panel(images: list[np.ndarray], titles: list[str],
          colorbar: tuple[float, float, str] | None = None, cmap: str = "turbo") -> np.ndarray:
    """Tile images side by side, each under a title, with an optional colour bar below.

    Args:
        images: (H_i,W_i,3) uint8 RGB tiles (or (H,W) uint8 grey); all are resized
            (nearest, aspect kept) to the first tile's height.
        titles: one title per tile.
        colorbar: ``(vmin, vmax, label)``, e.g. ``(0.3, 1.5, "depth (m)")``: a bar of
            ``cmap`` with COLORBAR_TICKS labelled ticks from vmin to vmax.
        cmap: the colormap the colour bar shows (the one the tiles were colorized with).

    Returns:
        (H,W,3) uint8 RGB on a white background.
    """
    if not images or len(images) != len(titles):
        raise ValueError(f"need one title per image, got {len(images)} images and "
                         f"{len(titles)} titles")
    height = np.asarray(images[0]).shape[0]
    tiles = [_fit_height(image, height) for image in images]
    font_px = int(np.clip(round(height * TITLE_FONT_FRACTION), MIN_FONT_PX, MAX_FONT_PX))
    font = _font(font_px)
    title_h = round(font_px * 1.6)
    width = sum(t.shape[1] for t in tiles) + TILE_GAP_PX * (len(tiles) - 1)
    canvas = Image.new("RGB", (width, title_h + height), BACKGROUND_RGB)
    draw = ImageDraw.Draw(canvas)
    x = 0
    for tile, title in zip(tiles, titles, strict=True):
        canvas.paste(Image.fromarray(tile), (x, title_h))
        title, title_font = _fitted_title(draw, title, tile.shape[1] - TILE_GAP_PX, font_px)
        _text_centered(draw, title, x + tile.shape[1] / 2,
                       round(font_px * 0.25 + (font_px - title_font.size) / 2), title_font)
        x += tile.shape[1] + TILE_GAP_PX
    out = np.asarray(canvas)
    if colorbar is not None:
        vmin, vmax, label = colorbar
        if not vmax > vmin:
            raise ValueError(f"colour bar needs vmax > vmin, got [{vmin}, {vmax}]")
        out = np.concatenate([out, _colorbar(width, height, font, font_px, float(vmin),
                                             float(vmax), label, cmap)], axis=0)
    return np.ascontiguousarray(out)


def save_png(path: str | os.PathLike[str], image_rgb_uint8: np.ndarray,
             level: int = PNG_LEVEL) -> None:
    """Write an (H,W,3) uint8 RGB image (or (H,W) grey) as PNG, atomically, compressed at
    zlib ``level`` (0-9)."""
    image = np.asarray(image_rgb_uint8)
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise ValueError(f"expected (H,W,3) or (H,W) uint8, got {image.shape} {image.dtype}")
    with atomic_path(path) as tmp:
        Image.fromarray(image).save(tmp, format="PNG", compress_level=level)


def depth_range(depths: Sequence[np.ndarray], percentile: float = 99.0) -> tuple[float, float]:
    """A shared colour range (metres) for several depth maps: from the smallest valid value
    to the ``percentile``-th valid value over all of them (robust to a few far outliers).
    Falls back to EMPTY_DEPTH_RANGE when no pixel is valid. For a frame with ground truth,
    :func:`frame_depth_range` is the scale to use."""
    valid = [d[np.isfinite(d) & (d > 0)] for d in (np.asarray(x, np.float32) for x in depths)]
    values = np.concatenate([v.ravel() for v in valid]) if valid else np.empty(0)
    if values.size == 0:
        return EMPTY_DEPTH_RANGE
    lo, hi = float(values.min()), float(np.percentile(values, percentile))
    return (lo, hi) if hi > lo else (lo, lo + MIN_DEPTH_SPAN_M)


def frame_depth_range(gt_hw: np.ndarray,
                      percentiles: tuple[float, float] = FRAME_RANGE_PERCENTILES
                      ) -> tuple[float, float]:
    """The depth colour scale (metres) of one frame: the ``percentiles`` (by default the 1st
    and 99th) of its valid ground truth (finite, > 0), any shape. A frame whose valid GT
    spans less than MIN_DEPTH_SPAN_M gets that span from its low end; a frame without
    valid GT gets EMPTY_DEPTH_RANGE. Returns (vmin, vmax) with vmax > vmin.
    """
    gt = np.asarray(gt_hw, dtype=np.float32)
    values = gt[np.isfinite(gt) & (gt > 0)]
    if values.size == 0:
        return EMPTY_DEPTH_RANGE
    lo, hi = (float(v) for v in np.percentile(values, percentiles))
    return (lo, hi) if hi - lo >= MIN_DEPTH_SPAN_M else (lo, lo + MIN_DEPTH_SPAN_M)
