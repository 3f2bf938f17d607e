"""Resizing the network's output (depth, transparency logit) from the network size to the
capture's size. No torch import.

- ``guided`` (the default): the bilinear resize, refined by a guided filter (He, Sun and
  Tang, "Guided Image Filtering", TPAMI 2013) whose guide is the capture's colour image:
  in each window the output is an affine function of the colour, so a depth step that
  the bilinear resize smeared over a network pixel is pulled onto the colour edge beside
  it. The colour version of the filter (a 3x3 colour covariance per window), window
  radius :data:`GUIDED_RADIUS_NET_PX` network pixels, regularisation :data:`GUIDED_EPS`,
  its statistics computed at :data:`GUIDED_STATS_SCALE` times the network's resolution and
  enlarged bilinearly (the "fast guided filter", He and Sun, arXiv:1505.00996, 2015: the
  same result at borders for a quarter of the work at 640x480). Depth is refined only near
  its steps (:data:`GUIDED_STEP_REL`): on smooth and slanted surfaces the bilinear resize
  is already right, and the filter would copy the colour's texture into the depth; the
  transparency logit, flat away from object borders, is refined everywhere.
  ``benchmarks/upsampling.py`` measured it against ``bilinear`` on ``tode synth`` frames
  (BENCHMARKS.md, Upsampling).
- ``bilinear``: OpenCV's bilinear resize alone.

Both leave an output at the capture's own size untouched, and a capture smaller than the
network (a shrink, not an enlargement) is resized bilinearly by both.
"""

from __future__ import annotations

from typing import Literal, get_args

import cv2
import numpy as np

from tode.errors import InputError

Upsample = Literal["guided", "bilinear"]
UPSAMPLERS: tuple[Upsample, ...] = get_args(Upsample)
DEFAULT_UPSAMPLE: Upsample = "guided"
#: the guided filter's window radius in network pixels (one network pixel is the width
#: over which the bilinear resize blurs a step)
GUIDED_RADIUS_NET_PX = 1.0
#: the guided filter's regularisation, a colour variance (colour in [0, 1]): edges of
#: smaller contrast than about its square root (0.03) are smoothed over, not followed
GUIDED_EPS = 1e-3
#: the guided filter's statistics are computed at this many times the network's resolution
#: (at most the capture's), then enlarged bilinearly to the capture's size
GUIDED_STATS_SCALE = 2
#: depth steps (where ``guided`` refines the depth): at the network's size, pixels whose 3x3
#: neighbourhood spans more than this fraction of its nearest depth (an object in front of
#: another, not a slanted surface)
GUIDED_STEP_REL = 0.1
#: the guide's colour is centred on this value (in [0, 1]) before the filter, so that the
#: float32 covariances do not lose digits to a large mean (the filter is unchanged by it)
GUIDE_CENTRE = 0.5


def check_upsample(method: str) -> Upsample:
    """``method`` if it is one of :data:`UPSAMPLERS`, else InputError."""
    if method not in UPSAMPLERS:
        raise InputError(f"upsample must be one of {', '.join(UPSAMPLERS)}, got {method!r}")
    return method  # type: ignore[return-value]


def _box(values: np.ndarray, radius: int) -> np.ndarray:
    """The mean over the (2 radius + 1)^2 window around each pixel (borders reflected)."""
    size = 2 * radius + 1
    return cv2.boxFilter(values, -1, (size, size), normalize=True,
                         borderType=cv2.BORDER_REFLECT)


def _resize(values: np.ndarray, shape: tuple[int, int], interpolation: int) -> np.ndarray:
    return cv2.resize(values, (shape[1], shape[0]), interpolation=interpolation)


class GuidedFilter:
    """He et al.'s guided filter with an (H,W,3) colour guide, set up once per guide and
    applied to any number of maps; its statistics (window means, the inverse of each
    window's colour covariance) at ``stats_shape`` (the fast guided filter; the guide's
    shape: the exact filter).

    Written here with OpenCV box filters and numpy: opencv-python-headless has no
    ``cv2.ximgproc`` (that is in the contrib build).

    Args:
        guide: (H,W,3) uint8 RGB, the capture's colour image.
        radius: window radius in pixels at ``stats_shape`` (>= 1).
        eps: regularisation, a colour variance with colour in [0, 1].
        stats_shape: (h', w') <= (H, W) where the statistics are computed; None: (H, W).
    """

    def __init__(self, guide: np.ndarray, radius: int = 1, eps: float = GUIDED_EPS,
                 stats_shape: tuple[int, int] | None = None) -> None:
        if radius < 1:
            raise ValueError(f"radius must be >= 1 pixel, got {radius}")
        self.radius = int(radius)
        self.shape = guide.shape[:2]
        self.stats_shape = tuple(stats_shape or self.shape)
        # colour in 0-255 (eps scaled to match), one contiguous plane per channel
        self.full = [np.asarray(c, np.float32) for c in cv2.split(np.ascontiguousarray(guide))]
        centre = np.float32(GUIDE_CENTRE * 255)
        self.small = [self._shrink(c) - centre for c in self.full]
        self.mean = [_box(g, self.radius) for g in self.small]
        scaled_eps = np.float32(eps * 255 ** 2)
        cov = {(i, j): _box(self.small[i] * self.small[j], self.radius)
               - self.mean[i] * self.mean[j] + (scaled_eps if i == j else np.float32(0))
               for i in range(3) for j in range(3) if i <= j}
        # the inverse of each symmetric 3x3 (covariance + eps I) by its adjugate
        rr, rg, rb, gg, gb, bb = (cov[0, 0], cov[0, 1], cov[0, 2], cov[1, 1], cov[1, 2],
                                  cov[2, 2])
        adj = {(0, 0): gg * bb - gb * gb, (0, 1): gb * rb - rg * bb, (0, 2): rg * gb - gg * rb,
               (1, 1): rr * bb - rb * rb, (1, 2): rb * rg - rr * gb, (2, 2): rr * gg - rg * rg}
        det = adj[0, 0] * rr + adj[0, 1] * rg + adj[0, 2] * rb
        self.inverse = {key: value / det for key, value in adj.items()}

    def _shrink(self, values: np.ndarray) -> np.ndarray:
        """``values`` at the statistics' shape: area-averaged from a larger map, bilinear
        from a smaller one."""
        if values.shape[:2] == self.stats_shape:
            return values
        larger = values.shape[0] >= self.stats_shape[0]
        return _resize(values, self.stats_shape, cv2.INTER_AREA if larger else cv2.INTER_LINEAR)

    def __call__(self, values: np.ndarray) -> np.ndarray:
        """(H,W) float32: the map ``values`` (of any size, e.g. the network's (h,w); it is
        resized to the statistics' shape) filtered, same units. It is centred on its mean
        first (the filter commutes with adding a constant), so a constant map comes back
        exactly."""
        offset = np.float32(values.mean())
        p = self._shrink((values - offset).astype(np.float32))
        mean_p = _box(p, self.radius)
        cov_gp = [_box(g * p, self.radius) - m * mean_p for g, m in zip(self.small, self.mean,
                                                                         strict=True)]
        inv = self.inverse
        a = [sum(inv[min(i, j), max(i, j)] * cov_gp[j] for j in range(3)) for i in range(3)]
        mean_a = [_box(a_c, self.radius) for a_c in a]
        # q = sum_c A_c (I_c - centre) + B = sum_c A_c I_c + (B - centre sum_c A_c), with the
        # constant part at the statistics' shape (enlarging is linear)
        b = mean_p - sum(a[c] * self.mean[c] for c in range(3))
        constant = _box(b, self.radius) - np.float32(GUIDE_CENTRE * 255) * sum(mean_a)
        out = self._enlarge(constant + offset)
        for c in range(3):
            out += self._enlarge(mean_a[c]) * self.full[c]
        return out

    def _enlarge(self, values: np.ndarray) -> np.ndarray:
        if values.shape == self.shape:
            return values
        return _resize(values, self.shape, cv2.INTER_LINEAR)


def guided_filter_for(rgb: np.ndarray, net_shape: tuple[int, int]) -> GuidedFilter | None:
    """The guided filter that refines the bilinear enlargement of a (h,w) = ``net_shape``
    network output to the capture of colour ``rgb`` (H,W,3) uint8: statistics at
    GUIDED_STATS_SCALE x the network's resolution (at most the capture's), radius
    GUIDED_RADIUS_NET_PX network pixels there. None when the capture is not larger than the
    network (nothing to refine)."""
    shape = rgb.shape[:2]
    if shape[0] <= net_shape[0] or shape[1] <= net_shape[1]:
        return None
    stats_shape = (min(shape[0], GUIDED_STATS_SCALE * net_shape[0]),
                   min(shape[1], GUIDED_STATS_SCALE * net_shape[1]))
    radius = max(1, round(GUIDED_RADIUS_NET_PX * stats_shape[0] / net_shape[0]))
    return GuidedFilter(rgb, radius, GUIDED_EPS, stats_shape)


def depth_steps(depth: np.ndarray) -> np.ndarray:
    """(h,w) float32, 1 at the depth steps of the (h,w) depth in metres (a 3x3
    neighbourhood spanning more than GUIDED_STEP_REL of its nearest depth), else 0."""
    kernel = np.ones((3, 3), np.uint8)
    nearest = cv2.erode(depth, kernel)
    return (cv2.dilate(depth, kernel) - nearest > GUIDED_STEP_REL * nearest).astype(np.float32)


class Upsampler:
    """Resizes (h,w) maps of the network to one capture's (H,W) by ``method``, the guided
    filter (if any) set up once for the capture's colour image ``rgb`` (H,W,3) uint8 and
    shared by the maps of that frame (depth, logit)."""

    def __init__(self, method: Upsample, rgb: np.ndarray, net_shape: tuple[int, int]) -> None:
        self.shape = rgb.shape[:2]
        self.filter = guided_filter_for(rgb, net_shape) if method == "guided" else None

    def _bilinear(self, values: np.ndarray) -> np.ndarray:
        return _resize(values, self.shape, cv2.INTER_LINEAR)

    def __call__(self, values: np.ndarray) -> np.ndarray:
        """(h,w) float32 -> (H,W) float32, same units, refined everywhere (for maps that
        are flat away from edges, such as the transparency logit)."""
        if values.shape == self.shape:
            return values
        return self._bilinear(values) if self.filter is None else self.filter(values)

    def depth(self, depth: np.ndarray) -> np.ndarray:
        """(h,w) float32 metres -> (H,W) float32 metres, refined near the depth steps
        (:func:`depth_steps`, enlarged bilinearly into a 0-1 weight) and bilinear
        elsewhere."""
        if depth.shape == self.shape:
            return depth
        resized = self._bilinear(depth)
        if self.filter is None:
            return resized
        steps = depth_steps(depth)
        if not steps.any():
            return resized
        weight = self._bilinear(steps)
        return resized + weight * (self.filter(depth) - resized)
