"""A RealSense-D435-like depth sensor model (pure numpy): exact renders -> raw depth.

The model turns the exact first-surface depth (glass included), the depth behind the glass
(a second render without the transparent objects), the normals, the transparent-object
instances and the colour image into what an active-stereo camera would report. Parameters
live in ``SensorParams``; their defaults are calibrated so that the statistics of the
output (``depth_statistics``) land inside the ranges measured on real D435 frames of
transparent objects (ClearGrasp real-known; see docs/synth.md and ``REAL_D435_RANGES``).

Opaque surfaces:
- noise of a stereo camera: per-pixel Gaussian with sigma = z^2 * subpixel / (f * b) (the
  disparity error of ``subpixel`` pixels at the native focal length ``f`` and baseline
  ``b``), plus a smooth, spatially correlated "waviness" proportional to z;
- quantisation to 1 mm (the PNG unit);
- holes: at depth discontinuities (a band a few pixels wide, sometimes "flying pixels"
  between the two sides instead), in the stereo shadow of foreground objects (points the
  second imager cannot see, computed from the baseline), at grazing angles, on dark
  surfaces, in specular highlights and on shiny materials, outside the working range, and
  in random blobs (texture-less or low-signal regions).

Transparent objects, per object: a mode is drawn ("missing", "behind" or "mix") and with it
the share of the object's pixels that read nothing and the share that read the glass
itself; the rest read the surface behind it. Which pixels do what follows smooth random
fields (so holes and readings come in blobs, as in real frames), with specular highlights
and facing surfaces preferring holes and silhouettes preferring glass readings.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy.special import ndtr

#: the real ranges (fractions; errors in metres) measured on four real D435 frames of
#: transparent objects (ClearGrasp real-known), see datasets.md
REAL_D435_RANGES: dict[str, tuple[float, float]] = {
    "mask_missing": (0.22, 0.75),
    "mask_behind": (0.16, 0.47),
    "mask_close": (0.05, 0.36),
    "outside_median_abs_err_m": (0.001, 0.002),
    "outside_p95_abs_err_m": (0.004, 0.011),
    "outside_holes": (0.07, 0.45),
}
#: measured on three public ClearPose L515 frames (sensors.md): raw valid on 88-100% of the
#: transparent pixels, reading the table behind them, median |raw - GT| 3-5 cm there and
#: 63-94% of them more than 2 cm off
REAL_L515_RANGES: dict[str, tuple[float, float]] = {
    "mask_missing": (0.0, 0.12),
    "mask_median_abs_err_m": (0.03, 0.05),
    "mask_off_2cm": (0.63, 0.94),
}
#: "behind" = at least this much deeper than the truth; "close" = within it (metres)
CLOSE_TOLERANCE_M = 0.01
#: sensors.md's L515 figure: the share of valid glass pixels more than this far off (m)
OFF_TOLERANCE_M = 0.02
#: errors are compared after rounding to this many decimals of a metre (1 micrometre)
ERROR_DECIMALS = 6
#: the root of :func:`scene_stream`'s random streams (apart from the scene content's)
SCENE_STREAM_ROOT = 0x5E75
#: Rec. 601 luma weights used to judge dark and saturated pixels in the colour image
LUMA = np.array([0.299, 0.587, 0.114])


@dataclass(frozen=True)
class GlassMode:
    """How one transparent object reads: probability of the mode and the ranges from which
    its share of missing pixels and of pixels reading the glass surface are drawn."""

    probability: float
    missing: tuple[float, float]
    close: tuple[float, float]


@dataclass(frozen=True)
class SensorParams:
    """All parameters of the sensor model (lengths in metres, sizes in pixels at 1280 px
    width unless stated; they scale with the rendered width)."""

    baseline_m: float = 0.05           #: stereo baseline of the D435 (50 mm)
    native_focal_px: float = 640.0     #: focal length of the depth imagers at 1280 px
    subpixel: float = 0.1              #: disparity noise RMS, pixels
    waviness_m_per_m: float = 0.0009   #: RMS of the smooth correlated error at 1 m
    quantisation_m: float = 0.001      #: depth unit of the output
    min_range_m: float = 0.17          #: closer than this reads nothing
    max_range_m: float = 2.5           #: further than this reads nothing
    edge_jump_rel: float = 0.04        #: a neighbour this much (relative) deeper = an edge
    edge_band_px: float = 6.0          #: width of the band around edges (at 1280 px)
    edge_dropout: float = 0.55         #: chance an edge pixel reads nothing ...
    edge_flying: float = 0.15          #: ... or a value between the two sides
    shadow: bool = True                #: holes in the stereo shadow of foreground objects
    grazing_cos: float = 0.12          #: surfaces seen more obliquely than this drop out
    dark_luma: float = 0.06            #: colour luma (0-1, sRGB) below which ...
    dark_dropout: float = 0.6          #: ... this share of pixels reads nothing
    bright_luma: float = 0.97          #: saturated highlights ...
    bright_dropout: float = 0.7        #: ... drop out this often
    shiny_dropout: float = 0.45        #: share of metal / glossy pixels that read nothing
    blob_holes: tuple[float, float] = (0.01, 0.1)  #: per-frame share of random holes
    blob_cells: int = 12               #: random fields vary over ~width/blob_cells pixels
    #: transparent objects: the three modes
    glass_modes: tuple[GlassMode, ...] = field(default_factory=lambda: (
        GlassMode(0.3, missing=(0.45, 0.7), close=(0.05, 0.15)),
        GlassMode(0.3, missing=(0.1, 0.25), close=(0.1, 0.25)),
        GlassMode(0.4, missing=(0.2, 0.45), close=(0.15, 0.35)),
    ))
    glass_mode_names: tuple[str, ...] = ("missing", "behind", "mix")
    close_sigma_m: float = 0.003       #: noise of pixels that read the glass surface
    behind_sigma_m: float = 0.004      #: extra (refraction) noise of see-through readings
    behind_max_gap_m: float = 0.15     #: see-through readings this far behind read nothing
    highlight_weight: float = 0.6      #: how strongly highlights attract glass holes
    silhouette_px: float = 8.0         #: silhouette band preferring glass readings (1280 px)

    def to_dict(self) -> dict:
        """JSON-able parameters (for the dataset's metadata)."""
        return dataclasses.asdict(self)


def scene_stream(spec: Any, tag: int) -> np.random.Generator:
    """A random generator fixed per scene (``spec``: a :class:`tode.synth.scene.SceneSpec`)
    and purpose ``tag``: the same in every view of the scene, so that the failure modes a
    physical profile draws from it (dirty glass, thresholds) hold for the whole scene."""
    return np.random.default_rng(np.random.SeedSequence([SCENE_STREAM_ROOT, tag,
                                                         int(spec.env_seed),
                                                         int(spec.index)]))


def draw_range(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    """A value uniform in ``bounds`` (lo, hi); ``lo`` itself where lo == hi."""
    lo, hi = bounds
    return float(lo if hi <= lo else rng.uniform(lo, hi))


def draw_log_range(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    """A value log-uniform in ``bounds`` (lo, hi), both > 0; ``lo`` itself where lo == hi
    or lo <= 0 (a range (0, 0) switches an effect off)."""
    lo, hi = bounds
    if lo <= 0 or hi <= lo:
        return float(lo)
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def _px(value_at_1280: float, width: int) -> int:
    return max(1, round(value_at_1280 * width / 1280))


def smooth_field(rng: np.random.Generator, shape: tuple[int, int], cells: int) -> np.ndarray:
    """A smooth random field with standard normal marginals, (H,W) float64.

    A coarse Gaussian grid about ``cells`` cells across, upsampled bicubically (OpenCV),
    then re-standardised.
    """
    h, w = shape
    gh, gw = max(2, round(cells * h / w)) + 1, cells + 1
    grid = rng.standard_normal((gh, gw))
    f = cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
    return (f - f.mean()) / max(float(f.std()), 1e-9)


def _uniform_field(rng: np.random.Generator, shape: tuple[int, int], cells: int) -> np.ndarray:
    return ndtr(smooth_field(rng, shape, cells))


def _edges(depth: np.ndarray, rel: float) -> tuple[np.ndarray, np.ndarray]:
    """Pixels on the near and far side of a depth discontinuity, and the far depth there."""
    far = depth.copy()
    edge = np.zeros(depth.shape, bool)
    for axis in (0, 1):
        for shift in (1, -1):
            nb = np.roll(depth, shift, axis=axis)
            jump = np.abs(nb - depth) > rel * np.minimum(nb, depth)
            edge |= jump
            far = np.where(jump, np.maximum(far, nb), far)
    edge[0, :] = edge[-1, :] = edge[:, 0] = edge[:, -1] = False
    return edge, far


def stereo_shadow(depth: np.ndarray, fx: float, baseline_m: float) -> np.ndarray:
    """Pixels of the reference (left) imager hidden from the second imager, (H,W) bool.

    The second imager sits ``baseline_m`` to the right; pixel u appears at u - d(u) there
    with disparity d = fx * b / z. It is hidden when a pixel further right lands at or left
    of it (a foreground object covers it).
    """
    h, w = depth.shape
    x_right = np.arange(w)[None, :] - fx * baseline_m / np.maximum(depth, 1e-6)
    suffix_min = np.minimum.accumulate(x_right[:, ::-1], axis=1)[:, ::-1]
    right_of = np.concatenate([suffix_min[:, 1:], np.full((h, 1), np.inf)], axis=1)
    return right_of < x_right - 0.5


def simulate(depth_gt: np.ndarray, depth_behind: np.ndarray, instance: np.ndarray,
             normals: np.ndarray, rgb: np.ndarray, shiny: np.ndarray, fx: float,
             rng: np.random.Generator, params: SensorParams | None = None) -> np.ndarray:
    """Raw sensor depth of one frame.

    Args:
        depth_gt: (H,W) exact planar depth of the first surface (glass included), metres.
        depth_behind: (H,W) planar depth with the transparent objects removed, metres.
        instance: (H,W) int, 0 = not transparent, i > 0 = i-th transparent object.
        normals: (H,W,3) unit normals in the camera frame (x right, y down, z forward).
        rgb: (H,W,3) uint8 sRGB colour image.
        shiny: (H,W) bool, metal / glossy surfaces.
        fx: focal length of the rendered image, pixels.
        rng: the frame's random generator (the output is a function of it).
        params: model parameters (defaults: ``SensorParams()``).

    Returns:
        (H,W) float32 raw depth in metres quantised to ``quantisation_m``, 0 = missing.
    """
    p = params or SensorParams()
    h, w = depth_gt.shape
    shape = (h, w)
    luma = (rgb.astype(np.float64) / 255.0) @ LUMA
    glass = instance > 0
    missing = np.zeros(shape, bool)

    # transparent objects: per object a mode, then holes / glass readings / see-through
    sensed = depth_gt.astype(np.float64).copy()
    u_miss = _uniform_field(rng, shape, p.blob_cells * 2)
    u_close = _uniform_field(rng, shape, p.blob_cells * 2)
    inner = cv2.erode(glass.astype(np.uint8), np.ones((3, 3), np.uint8),
                      iterations=_px(p.silhouette_px, w)).astype(bool)
    bright = luma > p.bright_luma
    probs = np.array([m.probability for m in p.glass_modes])
    for obj in np.unique(instance[glass]):
        sel = instance == obj
        mode = p.glass_modes[rng.choice(len(probs), p=probs / probs.sum())]
        q_miss = rng.uniform(*mode.missing)
        q_close = rng.uniform(*mode.close)
        score_miss = u_miss[sel] + p.highlight_weight * bright[sel]
        cut_miss = np.quantile(score_miss, 1.0 - q_miss)
        hole = score_miss > cut_miss
        score_close = u_close[sel] + 0.5 * (~inner[sel])
        score_close[hole] = -np.inf
        rest = (~hole).sum()
        n_close = min(round(q_close * sel.sum()), rest)
        close = np.zeros(sel.sum(), bool)
        if n_close > 0:
            close[np.argsort(-score_close)[:n_close]] = True
        obj_depth = np.where(close, depth_gt[sel] + rng.normal(0, p.close_sigma_m, sel.sum()),
                             depth_behind[sel] + rng.normal(0, p.behind_sigma_m, sel.sum()))
        sensed[sel] = obj_depth
        too_far = ~close & (depth_behind[sel] - depth_gt[sel] > p.behind_max_gap_m)
        missing[sel] = hole | too_far

    # stereo noise: per-pixel disparity noise plus smooth waviness, both growing with z
    z = sensed
    sigma = z ** 2 * p.subpixel / (p.native_focal_px * p.baseline_m)
    noise = rng.standard_normal(shape) * sigma
    noise += smooth_field(rng, shape, p.blob_cells) * p.waviness_m_per_m * z
    raw = z + np.where(glass, 0.0, noise)

    # depth edges: a band of holes and flying pixels around discontinuities
    edge, far = _edges(z, p.edge_jump_rel)
    band = cv2.dilate(edge.astype(np.uint8), np.ones((3, 3), np.uint8),
                      iterations=_px(p.edge_band_px, w) // 2).astype(bool) | edge
    far = cv2.dilate(np.where(edge, far, 0.0).astype(np.float32), np.ones((3, 3), np.uint8),
                     iterations=_px(p.edge_band_px, w) // 2 + 1)
    u_edge = rng.random(shape)
    band &= ~glass  # transparent objects read as their mode says
    missing |= band & (u_edge < p.edge_dropout)
    flying = band & (u_edge >= p.edge_dropout) & (u_edge < p.edge_dropout + p.edge_flying)
    flying &= far > z
    raw = np.where(flying, z + (far - z) * rng.random(shape), raw)

    if p.shadow:
        missing |= stereo_shadow(z, fx, p.baseline_m)
    # grazing angles: |cos| between the normal and the viewing ray
    K_inv_rays = np.stack(np.meshgrid((np.arange(w) - (w - 1) / 2) / fx,
                                      (np.arange(h) - (h - 1) / 2) / fx), axis=-1)
    rays = np.concatenate([K_inv_rays, np.ones((h, w, 1))], axis=-1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    cos = np.abs(np.einsum("hwc,hwc->hw", rays, normals.astype(np.float64)))
    opaque = ~glass
    missing |= opaque & (cos < p.grazing_cos)
    u_spot = _uniform_field(rng, shape, p.blob_cells * 3)
    missing |= opaque & (luma < p.dark_luma) & (u_spot < p.dark_dropout)
    missing |= opaque & bright & (u_spot < p.bright_dropout)
    missing |= opaque & shiny & (u_spot < p.shiny_dropout)
    missing |= opaque & (_uniform_field(rng, shape, p.blob_cells) < rng.uniform(*p.blob_holes))
    missing |= (raw < p.min_range_m) | (raw > p.max_range_m)

    raw = np.round(raw / p.quantisation_m) * p.quantisation_m
    raw[missing] = 0.0
    return raw.astype(np.float32)


def depth_statistics(raw: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> dict[str, float]:
    """The statistics of datasets.md ("a real D435 on transparent objects") for one frame
    or a stack of frames: raw and GT depth in metres (0 = missing), mask = transparent.

    Returns fractions of the mask pixels that are missing / read at least 1 cm behind /
    within 1 cm / at least 1 cm in front; outside the mask the median and 95th percentile
    of |raw - GT| (metres, where both are valid) and the share of holes; over the mask
    pixels that have depth the RMSE and median |raw - GT| (metres) and the share more than
    2 cm off (sensors.md's L515 figures).
    """
    mask = mask.astype(bool) & (gt > 0)
    out = ~mask & (gt > 0)
    m_raw, m_gt = raw[mask], gt[mask]
    valid = m_raw > 0
    n = max(mask.sum(), 1)
    # rounded to micrometres so that millimetre-quantised inputs give exact multiples of 1 mm
    diff = np.round(m_raw[valid] - m_gt[valid], ERROR_DECIMALS)
    o_valid = out & (raw > 0)
    err = np.round(np.abs(raw[o_valid] - gt[o_valid]), ERROR_DECIMALS)
    return {
        "mask_missing": float((~valid).sum() / n),
        "mask_behind": float((diff >= CLOSE_TOLERANCE_M).sum() / n),
        "mask_close": float((np.abs(diff) < CLOSE_TOLERANCE_M).sum() / n),
        "mask_front": float((diff <= -CLOSE_TOLERANCE_M).sum() / n),
        "mask_rmse_m": float(np.sqrt(np.mean(diff ** 2))) if diff.size else 0.0,
        "mask_median_abs_err_m": float(np.median(np.abs(diff))) if diff.size else 0.0,
        "mask_off_2cm": float((np.abs(diff) > OFF_TOLERANCE_M).mean()) if diff.size else 0.0,
        "outside_median_abs_err_m": float(np.median(err)) if err.size else 0.0,
        "outside_p95_abs_err_m": float(np.percentile(err, 95)) if err.size else 0.0,
        "outside_holes": float(1.0 - o_valid.sum() / max(out.sum(), 1)),
    }


def _profile_of(scene_dir: Path) -> str:
    """The sensor profile a scene's metadata names (``heuristic`` before profiles)."""
    try:
        return str(json.loads((scene_dir / "metadata.json").read_text()).get("sensor",
                                                                             "heuristic"))
    except (OSError, ValueError):
        return "heuristic"


#: percentiles over frames that ``dataset_statistics`` reports per statistic (its spread)
SPREAD_PERCENTILES = (10.0, 50.0, 90.0)
#: a frame enters the spread of the inside-mask statistics with at least this many mask
#: pixels (fewer make its fractions meaningless)
MIN_MASK_PIXELS = 20
#: camera-to-objects distances (metres) of grasping views (``tode synth stats --grasping``)
GRASPING_DISTANCE_M = (0.3, 1.2)


@dataclass(frozen=True)
class ProfileStatistics:
    """``depth_statistics`` of one sensor profile's frames in a dataset."""

    frames: int                   #: frames read
    pooled: dict[str, float]      #: over all their pixels at once
    #: per statistic, its percentiles (SPREAD_PERCENTILES) over the frames (inside-mask
    #: statistics over frames with MIN_MASK_PIXELS mask pixels; NaN where none has)
    spread: dict[str, tuple[float, ...]]


def _camera_distance(frame_dir: Path) -> float | None:
    """Camera-to-target distance (metres) of a frame from its ``frame.json`` (the target
    is the objects' middle), None where it does not say."""
    try:
        meta = json.loads((frame_dir / "frame.json").read_text())
        return float(np.linalg.norm(np.subtract(meta["camera_origin_m"],
                                                meta["camera_target_m"])))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def dataset_statistics(root: str, max_frames: int = 1000,
                       distance_m: tuple[float, float] | None = None
                       ) -> dict[str, ProfileStatistics]:
    """``depth_statistics`` of the frames of a TransCG-layout folder (D435 files:
    ``depth1.png`` raw, ``depth1-gt.png`` GT, ``depth1-gt-mask.png``; millimetres), per
    sensor profile (the scenes' ``sensor`` metadata; ``heuristic`` where none), at most
    ``max_frames`` frames each: pooled and their spread over frames. ``distance_m``
    (lo, hi): only frames whose camera is that far (metres) from its target (frame.json;
    frames without one are left out), e.g. ``GRASPING_DISTANCE_M``."""
    from tode.errors import InputError

    paths = sorted(Path(root).glob("scene*/*/depth1.png"))
    if not paths:
        raise InputError(f"{root}: no frames found (expected sceneN/P/depth1.png)")
    groups: dict[str, list[Path]] = {}
    profiles: dict[Path, str] = {}
    for p in paths:
        if distance_m is not None:
            dist = _camera_distance(p.parent)
            if dist is None or not distance_m[0] <= dist <= distance_m[1]:
                continue
        scene_dir = p.parent.parent
        if scene_dir not in profiles:
            profiles[scene_dir] = _profile_of(scene_dir)
        group = groups.setdefault(profiles[scene_dir], [])
        if len(group) < max_frames:
            group.append(p)
    return {name: _profile_statistics(group) for name, group in sorted(groups.items())}


def _profile_statistics(paths: list[Path]) -> ProfileStatistics:
    from tode.data.io import _imread
    from tode.errors import InputError

    raws, gts, masks, per_frame = [], [], [], []
    for p in paths:
        imgs = [_imread(p.with_name(n), cv2.IMREAD_UNCHANGED)
                for n in ("depth1.png", "depth1-gt.png", "depth1-gt-mask.png")]
        if any(i is None for i in imgs):
            raise InputError(f"{p.parent}: missing or unreadable depth/GT/mask PNG")
        raw, gt, mask = imgs[0] / 1000.0, imgs[1] / 1000.0, imgs[2] > 0
        raws.append(raw.ravel())
        gts.append(gt.ravel())
        masks.append(mask.ravel())
        stats = depth_statistics(raw, gt, mask)
        if (mask & (gt > 0)).sum() < MIN_MASK_PIXELS:
            stats = {k: (np.nan if k.startswith("mask_") else v) for k, v in stats.items()}
        per_frame.append(stats)
    pooled = depth_statistics(np.concatenate(raws), np.concatenate(gts), np.concatenate(masks))
    spread = {}
    for key in pooled:
        values = np.array([f[key] for f in per_frame], np.float64)
        values = values[np.isfinite(values)]
        spread[key] = (tuple(float(v) for v in np.percentile(values, SPREAD_PERCENTILES))
                       if values.size else (np.nan,) * len(SPREAD_PERCENTILES))
    return ProfileStatistics(frames=len(paths), pooled=pooled, spread=spread)
