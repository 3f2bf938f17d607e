"""Active stereo (RealSense D415 / D435) simulated physically: two infrared views with the
projector's dots and ambient light, sensor noise, semi-global matching, depth.

Per frame (see docs/synth.md, "Sensor profiles"):
1. **Infrared views.** The left imager is the colour camera (the written depth is aligned
   to colour, as the RealSense SDK's ``align`` does); the right imager sits ``baseline_m``
   to its right, parallel (a rectified pair). For each imager one camera ray per
   sub-pixel (``supersample`` x ``supersample`` per pixel) follows the glass (reflection or
   refraction by Fresnel weight, :meth:`SceneRenderer.specular_hits`) to the first opaque
   surface, where the infrared radiance is ``albedo * (ambient + projector)``.
2. **Projector.** A pinhole between the imagers (``projector_offset_m`` right of the
   left one) with a random dot pattern. Whether a dot reaches a surface is decided against
   the scene *without* the glass (a shadow map from the projector), scaled by
   ``glass_transmission`` where the glass lies on the way: Mitsuba's ``path`` integrator
   would block the projector's light with every glass object (the pitfall noted in
   sensors.md), so dark "projector shadows" would appear behind glass that real cameras
   do not have. Refraction of the projector's light itself is not followed.
3. **Ambient** infrared: the colour render's luminance (left; a ``ambient_spp`` render for
   the right imager), scaled to ``ambient_level``.
4. **Glass** (:func:`through_glass`, per scene :class:`GlassConditions`, drawn from the
   profile's ranges or from the scene's :class:`GlassState`: clear, frosted, blind): where an
   imager's ray crossed glass, scattering by rough or dirty glass blurs what lies behind
   it the more, the farther behind, with a view-dependent intensity pattern; dirt on the
   glass scatters dots back at the glass's own depth; the projector glints off it.
5. **Noise**: multiplicative Gamma speckle and Gaussian read noise (SAPIEN / ActiveZero's
   D435 model), then 8-bit quantisation.
6. **Matching**: OpenCV's ``StereoSGBM`` (census-free, the parameters of the sensors.md
   check, scaled to the image size) with its left-right consistency check
   (``disp12MaxDiff``), a per-scene uniqueness ratio, speckle filter, texture and
   match-score thresholds; a match that found a rendered surface (within ``snap_px`` of
   its disparity) takes that surface's depth with the native camera's sub-pixel noise
   (:func:`snap_to_surfaces`); depth = f * b / disparity, outside
   ``[min_range_m, max_range_m]`` nothing.

Written here because no library simulates a RealSense on a Mitsuba scene; matching itself
is OpenCV's.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from tode.synth.render import LUMA, SceneRenderer
from tode.synth.scene import View, intrinsics
from tode.synth.sensor import draw_range, scene_stream

#: the 8-bit infrared images' full scale
IR_WHITE = 255.0
#: disparities are found to 1/16 pixel by StereoSGBM (its fixed-point output)
SGBM_DISPARITY_SCALE = 16.0
#: the native image width the matcher's speckle window is given for (D4xx depth at 848 px)
NATIVE_WIDTH_PX = 848
#: the D435's depth focal length at NATIVE_WIDTH_PX (SAPIEN's D435 preset, sensors.md)
NATIVE_FOCAL_PX = 430.14
#: disparities a D4xx vision processor searches at every stream resolution (Intel's D400
#: datasheet: 126), which sets a stream's nearest depth and its unmatched left band
D4XX_DISPARITY_SEARCH_PX = 126
#: distance at which the projector's irradiance is ``projector_level`` (inverse square)
PROJECTOR_REFERENCE_M = 0.5
#: a surface point is lit by the projector if it is at most this much (plus a share of its
#: distance) behind the shadow map's surface
SHADOW_BIAS_M = 0.004
SHADOW_BIAS_REL = 0.01
#: a camera ray crossed glass where the opaque surface it reached is this much farther
#: than the first surface (glass included) at its pixel centre ...
GLASS_GAP_M = 0.001
#: ... plus the footprint of this many pixels at the surface (a ray is jittered within its
#: pixel), widened by 1 / cos of the viewing angle down to MIN_FOOTPRINT_COS
FOOTPRINT_PX = 1.5
MIN_FOOTPRINT_COS = 0.1
#: Gaussian sigma (infrared pixels) of the haze that scattering glass spreads each dot over
SCATTER_SIGMA_PX = 2.0
#: correlation length (Gaussian sigma, infrared pixels) of the view-dependent intensity
#: pattern rough glass lays over the dots each imager sees through it
ROUGH_SIGMA_PX = 1.0
#: the random stream (per scene) of the glass and matcher conditions
_TAG_CONDITIONS = 1


@dataclass(frozen=True)
class GlassState:
    """A kind of scene glass, drawn per scene with ``probability``: the ranges it draws
    the glass and matcher failure modes from instead of :class:`StereoParams`' own (None:
    the profile's range). Real glass is anything from clean and read straight through,
    to smudged, frosted or dirty glass read as a surface, to glass a camera barely reads."""

    name: str
    probability: float
    haze_gap_m: tuple[float, float] | None = None
    roughness: tuple[float, float] | None = None
    surface_scatter: tuple[float, float] | None = None
    glint_level: tuple[float, float] | None = None
    score_threshold: tuple[float, float] | None = None


#: the default glass states (docs/synth.md, "The failure modes modelled"): in 45% of the
#: scenes the glass is at one of the two extremes real D4xx frames show, read cleanly
#: (``frosted``: frosted or dirty glass matched as a surface, what lies behind blurred
#: away) or barely read (``blind``: scattering, view-dependent glass and a strict match
#: score, almost all holes); in 25% it is clean glass the pair reads through (``clear``);
#: the other 30% draw from the profile's own ranges
DEFAULT_GLASS_STATES: tuple[GlassState, ...] = (
    GlassState("clear", 0.25, haze_gap_m=(1.0, 3.0), surface_scatter=(0.0, 0.05),
               glint_level=(0.0, 1.0), score_threshold=(0.0, 0.1)),
    GlassState("frosted", 0.25, haze_gap_m=(0.001, 0.005), roughness=(0.0, 0.3),
               surface_scatter=(1.0, 2.0), score_threshold=(0.3, 0.5)),
    GlassState("blind", 0.2, haze_gap_m=(0.002, 0.01), roughness=(2.0, 3.0),
               surface_scatter=(0.0, 0.0), glint_level=(1.5, 3.0),
               score_threshold=(0.2, 0.4)),
)


@dataclass(frozen=True)
class StereoParams:
    """One active-stereo camera (lengths in metres, angles in degrees)."""

    name: str = "d435"
    baseline_m: float = 0.050          #: between the two infrared imagers
    projector_offset_m: float = 0.025  #: projector position right of the left imager
    projector_fov_deg: float = 90.0    #: horizontal field of view of the dot pattern
    #: share of projector pixels that are dots (a real D435 has about 5,000 dots in 848x480,
    #: 1.2%; at a few hundred pixels across each pixel holds many of them)
    dot_density: float = 0.3
    dot_sigma_px: float = 0.6          #: dot radius (Gaussian sigma) in projector pixels
    #: projector pixels per infrared pixel at the same angle (dots per pixel spacing)
    projector_oversample: float = 1.0
    #: the projector's shadow maps have this many times fewer pixels across than its
    #: pattern (visibility changes slowly; the dots need the full resolution)
    shadow_map_step: int = 2
    projector_level: float = 1.2       #: a dot on albedo 1 at 0.5 m, in IR full scale
    ambient_level: float = 0.08        #: median ambient radiance, in IR full scale
    ambient_spp: int = 2               #: samples per pixel of the ambient renders
    #: the few-sample ambient renders are smoothed by a Gaussian of this sigma (pixels), so
    #: that their path-tracing noise, independent in the two views, is not matched
    ambient_blur_px: float = 1.0
    glass_transmission: float = 0.85   #: dot irradiance through the glass (two interfaces)
    speckle_shape: float = 1333.0      #: Gamma speckle (mean 1) of the IR intensity
    read_noise: float = 0.25           #: Gaussian read noise, 8-bit levels
    supersample: int = 1               #: camera rays per infrared pixel side
    #: infrared pixels per frame pixel side: the pair is rendered and matched at this
    #: multiple of the frame's size, the depth then reduced to it (2x2 median)
    ir_scale: int = 2
    #: widen both imagers by the disparity range so that the left band with no match falls
    #: outside the colour view (D435: its depth field of view is wider than the colour's)
    wide_fov: bool = True
    block_size: int = 7                #: StereoSGBM block, pixels
    p1: int = 8                        #: StereoSGBM smoothness, per block pixel
    p2: int = 32
    disp12_max_diff: int = 1           #: left-right check, pixels
    speckle_window: int = 100          #: at NATIVE_WIDTH_PX, scaled with the image area
    speckle_range: int = 1
    min_range_m: float = 0.2
    #: the nearest depth of each depth-stream width a scene may be streamed at, one drawn
    #: per scene (:func:`stream_min_range_m`); empty: ``min_range_m`` for every scene. A
    #: D4xx searches D4XX_DISPARITY_SEARCH_PX disparities at any resolution, so its
    #: nearest depth and the left band without a match (that many columns) are a share of
    #: the stream's width: a D415 at 1280x720 reads from 0.44 m with a tenth of the width
    #: unmatched (the real D415 capture: 61 of its 640 columns), at 640x480 from 0.22 m
    #: with a fifth (the ``d415`` profile's ``wide_fov=False`` keeps that band)
    stream_min_range_m: tuple[float, ...] = ()
    max_range_m: float = 3.0
    quantisation_m: float = 0.001
    #: horizontal field of view of the depth (columns of the colour view outside it read
    #: nothing); None: it covers the colour view
    depth_fov_deg: float | None = None
    #: disparity precision (RMS, pixels at the native NATIVE_FOCAL_PX) of a match that
    #: found a rendered surface, drawn per scene (Intel's D400 datasheet: 0.08 px at best;
    #: up to 0.4 here so that the opaque error spans the measured 1-2 mm median); (0, 0):
    #: keep StereoSGBM's own 1/16 px interpolation at our coarse size (5 mm at 320 px)
    subpixel_px: tuple[float, float] = (0.1, 0.4)
    #: a match within this many (infrared) pixels of a rendered surface's disparity found it
    snap_px: float = 0.75
    # the failure modes, drawn per scene uniformly in each range (GlassConditions); the
    # ranges are set so that the per-frame spread of docs/synth.md's statistics covers the
    # real D435 frames' (sensors.md), measured with ``tode synth stats``
    haze_gap_m: tuple[float, float] = (0.05, 3.0)      #: clean (3 m) to frosted (5 cm)
    roughness: tuple[float, float] = (0.2, 1.5)        #: log-intensity RMS
    surface_scatter: tuple[float, float] = (0.0, 0.5)  #: share of the dots, dirt on glass
    glint_level: tuple[float, float] = (0.0, 3.0)      #: IR full scale (3: saturated)
    glint_exponent: tuple[float, float] = (50.0, 400.0)  #: Phong lobe, ~8-3 degrees wide
    #: 8-bit RMS contrast of a block (the D4xx "texture count/difference" thresholds)
    texture_threshold: tuple[float, float] = (0.5, 5.0)
    score_threshold: tuple[float, float] = (0.0, 0.25)  #: least ZNCC of a match
    #: StereoSGBM's uniquenessRatio (the D4xx "second peak" threshold); sensors.md's
    #: check and SAPIEN use 10-15
    uniqueness_range: tuple[float, float] = (5.0, 25.0)
    #: kinds of scene glass that replace some of the ranges above in a share of the scenes
    #: (the rest, 1 - their probabilities, draws from the ranges above)
    glass_states: tuple[GlassState, ...] = DEFAULT_GLASS_STATES

    def to_dict(self) -> dict:
        """JSON-able parameters (for the dataset's metadata)."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class GlassConditions:
    """One scene's glass and matcher state, drawn from ``StereoParams``' ranges."""

    #: the gap (metres) between the glass and the surface behind it over which the dots
    #: seen through it lose 1 - 1/e of their contrast to scattering
    haze_gap_m: float
    roughness: float          #: RMS of the log intensity rough glass lays over them
    surface_scatter: float    #: dot irradiance the glass surface scatters back (dirt)
    glint_level: float        #: peak of the projector's specular glint, IR full scale
    glint_exponent: float     #: Phong exponent of that glint (its sharpness)
    texture_threshold: float  #: local IR contrast (8-bit levels RMS) needed to match
    uniqueness: int           #: StereoSGBM's uniquenessRatio, percent
    #: least normalised cross-correlation of the two blocks a match pairs (the D4xx's
    #: match-score threshold): the matcher's smoothness fills texture it cannot match
    #: with its neighbours' disparity, which this rejects
    score_threshold: float
    subpixel_px: float        #: disparity precision at NATIVE_FOCAL_PX, pixels RMS
    #: the nearest depth the matcher searches to, metres (it sets the disparity count and
    #: so the left band without a match); None: the profile's ``min_range_m``
    min_range_m: float | None = None


#: the fields a GlassState may replace, in the order they are drawn
_STATE_FIELDS = ("haze_gap_m", "roughness", "surface_scatter", "glint_level", "score_threshold")


def glass_state(p: StereoParams, u: float) -> GlassState | None:
    """The state of ``p.glass_states`` that a uniform ``u`` in [0, 1) picks by their
    probabilities, None for the rest (the profile's own ranges)."""
    edge = 0.0
    for state in p.glass_states:
        edge += state.probability
        if u < edge:
            return state
    return None


def draw_conditions(p: StereoParams, rng: np.random.Generator) -> GlassConditions:
    """The failure modes of one scene, each uniform in its ``p`` range, then the scene's
    glass state (:func:`glass_state`) and, for the fields it sets, uniform in its ranges."""
    c = draw_base_conditions(p, rng)
    state = glass_state(p, float(rng.random()))
    if state is not None:
        c = dataclasses.replace(c, **{k: draw_range(rng, getattr(state, k))
                                      for k in _STATE_FIELDS if getattr(state, k) is not None})
    if p.stream_min_range_m:  # drawn last: the draws above stay those of version 6
        c = dataclasses.replace(c, min_range_m=float(
            p.stream_min_range_m[int(rng.integers(len(p.stream_min_range_m)))]))
    return c


def draw_base_conditions(p: StereoParams, rng: np.random.Generator) -> GlassConditions:
    """The failure modes of one scene from ``p``'s own ranges (before its glass state)."""
    return GlassConditions(
        haze_gap_m=draw_range(rng, p.haze_gap_m), roughness=draw_range(rng, p.roughness),
        surface_scatter=draw_range(rng, p.surface_scatter),
        glint_level=draw_range(rng, p.glint_level),
        glint_exponent=draw_range(rng, p.glint_exponent),
        texture_threshold=draw_range(rng, p.texture_threshold),
        uniqueness=round(draw_range(rng, p.uniqueness_range)),
        score_threshold=draw_range(rng, p.score_threshold),
        subpixel_px=draw_range(rng, p.subpixel_px))


def shifted_view(view: View, right_m: float) -> View:
    """``view`` moved ``right_m`` metres along its own x axis (right), same orientation."""
    offset = view.world_to_camera()[0, :3] * right_m
    return View(origin=view.origin + offset, target=view.target + offset,
                fov_x_deg=view.fov_x_deg)


def widened(view: View, width: int, pad: int) -> tuple[View, int]:
    """The same camera with ``pad`` more pixels on each side at the same focal length."""
    f = (width / 2) / np.tan(np.radians(view.fov_x_deg) / 2)
    wide = width + 2 * pad
    fov = float(np.degrees(2 * np.arctan((wide / 2) / f)))
    return View(origin=view.origin, target=view.target, fov_x_deg=fov), wide


def dot_pattern(rng: np.random.Generator, width: int, height: int, density: float,
                sigma_px: float) -> np.ndarray:
    """A random dot pattern (H,W) float32 in [0,1]: ``density`` of the pixels are dots,
    blurred by a Gaussian of ``sigma_px`` and normalised to a peak of 1."""
    dots = (rng.random((height, width)) < density).astype(np.float32)
    if sigma_px > 0:
        dots = cv2.GaussianBlur(dots, (0, 0), sigma_px)
    return dots / max(float(dots.max()), 1e-6)


def _project(points: np.ndarray, T: np.ndarray, K: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World points (...,3) -> (u, v, z) in the camera of world->camera ``T`` and ``K``."""
    cam = points @ T[:3, :3].T + T[:3, 3]
    z = cam[..., 2]
    safe = np.where(z > 1e-9, z, 1e-9)
    return K[0, 0] * cam[..., 0] / safe + K[0, 2], K[1, 1] * cam[..., 1] / safe + K[1, 2], z


def _lookup(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear lookup of (H,W) ``image`` at pixel coordinates, 0 outside."""
    return cv2.remap(image.astype(np.float32), u.astype(np.float32), v.astype(np.float32),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)


def _nearest(image: np.ndarray, u: np.ndarray, v: np.ndarray, outside: float) -> np.ndarray:
    h, w = image.shape
    col, row = np.round(u).astype(np.int64), np.round(v).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    out = np.full(u.shape, outside, np.float64)
    out[inside] = image[row[inside], col[inside]]
    return out


class Projector:
    """The dot projector of one frame: its pose, pattern and shadow maps."""

    def __init__(self, renderer: SceneRenderer, view: View, width: int,
                 p: StereoParams, rng: np.random.Generator) -> None:
        ratio = np.tan(np.radians(p.projector_fov_deg) / 2) / np.tan(
            np.radians(view.fov_x_deg) / 2)
        self.width = max(8, round(width * ratio * p.projector_oversample))
        self.height = max(8, round(self.width * 3 / 4))
        shifted = shifted_view(view, p.projector_offset_m)
        self.view = View(origin=shifted.origin, target=shifted.target,
                         fov_x_deg=p.projector_fov_deg)
        self.T = self.view.world_to_camera()
        self.K = intrinsics(self.width, self.height, p.projector_fov_deg)
        self.pattern = dot_pattern(rng, self.width, self.height, p.dot_density, p.dot_sigma_px)
        step = p.shadow_map_step
        self.map_size = (max(8, self.width // step), max(8, self.height // step))
        self.map_K = intrinsics(*self.map_size, p.projector_fov_deg)
        free = renderer.surface(self.view, *self.map_size, glass=False)
        full = renderer.surface(self.view, *self.map_size, glass=True)
        self.z_free = np.nan_to_num(free @ self.T[2, :3] + self.T[2, 3], nan=np.inf)
        self.z_full = np.nan_to_num(full @ self.T[2, :3] + self.T[2, 3], nan=np.inf)
        self.p = p

    def irradiance(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Dot irradiance (...) in IR full-scale units at world ``points`` with unit
        ``normals`` (...,3): pattern x visibility (glass-free) x glass transmission x
        cosine x inverse square."""
        u, v, z = _project(points, self.T, self.K)
        mu, mv, _ = _project(points, self.T, self.map_K)
        z_free = _nearest(self.z_free, mu, mv, outside=-np.inf)
        lit = (z > 0) & (z <= z_free + SHADOW_BIAS_M + SHADOW_BIAS_REL * z)
        through_glass = _nearest(self.z_full, mu, mv, outside=np.inf) < z_free - SHADOW_BIAS_M
        to_projector = self.view.origin - points
        dist = np.linalg.norm(to_projector, axis=-1)
        cos = np.clip(np.einsum("...c,...c->...", normals, to_projector)
                      / np.maximum(dist, 1e-9), 0.0, 1.0)
        dots = _lookup(self.pattern, u, v)
        return (self.p.projector_level * dots * lit * cos
                * np.where(through_glass, self.p.glass_transmission, 1.0)
                * (PROJECTOR_REFERENCE_M / np.maximum(dist, 1e-3)) ** 2)

    def surface_irradiance(self, points: np.ndarray) -> np.ndarray:
        """Dot irradiance (...) in IR full-scale units at world ``points`` (...,3) on the
        glass surface itself: pattern x visibility (the scene with its glass) x inverse
        square (no cosine: dirt on the glass scatters about evenly)."""
        u, v, z = _project(points, self.T, self.K)
        mu, mv, _ = _project(points, self.T, self.map_K)
        z_full = _nearest(self.z_full, mu, mv, outside=-np.inf)
        lit = (z > 0) & (z <= z_full + SHADOW_BIAS_M + SHADOW_BIAS_REL * z)
        dist = np.linalg.norm(self.view.origin - points, axis=-1)
        return (self.p.projector_level * _lookup(self.pattern, u, v) * lit
                * (PROJECTOR_REFERENCE_M / np.maximum(dist, 1e-3)) ** 2)


def _downsample(image: np.ndarray, factor: int) -> np.ndarray:
    """Mean over ``factor`` x ``factor`` blocks of (H*f, W*f) -> (H, W)."""
    if factor == 1:
        return image
    h, w = image.shape[0] // factor, image.shape[1] // factor
    return image.reshape(h, factor, w, factor).mean(axis=(1, 3))


def _surface_normals(points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Unit normals (H,W,3) of a position map (H,W,3) (finite differences), facing
    ``origin``; 0 where the map has no surface."""
    du = np.gradient(points, axis=1)
    dv = np.gradient(points, axis=0)
    n = np.nan_to_num(np.cross(du, dv))
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    facing = np.einsum("hwc,hwc->hw", n, np.nan_to_num(origin - points)) < 0
    return np.where(facing[..., None], -n, n)


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], sigma_px: float
                  ) -> np.ndarray:
    """Gaussian noise (H,W) of unit RMS correlated over ``sigma_px`` pixels."""
    noise = cv2.GaussianBlur(rng.standard_normal(shape), (0, 0), sigma_px)
    return noise / max(float(noise.std()), 1e-9)


def through_glass(ir: np.ndarray, first: np.ndarray, through: np.ndarray, gap: np.ndarray,
               view: View, projector: Projector, c: GlassConditions,
               rng: np.random.Generator) -> np.ndarray:
    """What one imager sees (``ir`` (H,W), dots and ambient, in IR full scale) where its
    rays crossed glass (``through`` (H,W) bool; ``first`` (H,W,3) world position of the
    glass surface; ``gap`` (H,W) metres from it to the surface behind):

    - scattering by rough or dirty glass blurs the surface behind it the more, the farther
      it lies behind (a frosted sheet on a page is readable, a few cm above it is not): the
      image loses ``1 - exp(-gap / haze_gap_m)`` of their contrast to a blur of
      ``SCATTER_SIGMA_PX`` and carry, as much, a log-normal intensity pattern of RMS
      ``roughness``, independent in each imager (the scattering is view-dependent): the
      pair disagrees, matching fails there, on far-behind surfaces first;
    - dirt on the glass surface scatters ``surface_scatter`` of the dots landing on it back:
      texture at the glass's own depth, which the pair matches as the glass surface;
    - the projector's specular glint off the glass (Phong lobe around the mirror
      direction): saturated, texture-less patches.
    """
    haze = 1.0 - np.exp(-np.maximum(gap, 0.0) / c.haze_gap_m)
    seen = (1.0 - haze) * ir + haze * cv2.GaussianBlur(ir, (0, 0), SCATTER_SIGMA_PX)
    rough = c.roughness * haze
    seen *= np.exp(rough * _smooth_noise(rng, ir.shape, ROUGH_SIGMA_PX) - rough ** 2 / 2)
    surface = np.where(through[..., None], first, view.origin)
    seen += c.surface_scatter * projector.surface_irradiance(surface)
    if c.glint_level > 0:
        n = _surface_normals(surface, view.origin)
        half = (view.origin - surface) / np.maximum(
            np.linalg.norm(view.origin - surface, axis=-1, keepdims=True), 1e-9)
        half += (projector.view.origin - surface) / np.maximum(
            np.linalg.norm(projector.view.origin - surface, axis=-1, keepdims=True), 1e-9)
        half /= np.maximum(np.linalg.norm(half, axis=-1, keepdims=True), 1e-9)
        cos = np.clip(np.einsum("hwc,hwc->hw", n, half), 0.0, 1.0)
        seen += c.glint_level * cos ** c.glint_exponent
    return np.where(through, seen, ir)


def infrared_image(renderer: SceneRenderer, view: View, width: int, height: int,
                   ambient: np.ndarray, projector: Projector, p: StereoParams,
                   c: GlassConditions, seed: int, rng: np.random.Generator
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 8-bit infrared image (H,W) uint8 of one imager at ``view``: ``ambient`` (H,W)
    in IR full-scale units plus the projector's dots on the first opaque surfaces, seen
    through the glass as ``c`` says (:func:`through_glass`); with the planar depths (H,W)
    metres (inf: none) of the first surface (glass included) at its pixel centres and of
    the opaque surface its ray reached (through the glass)."""
    s = p.supersample
    hits = renderer.specular_hits(view, width * s, height * s, seed)
    dots = _downsample(projector.irradiance(hits.position, hits.normal) * hits.albedo
                       * hits.hit, s)
    position = np.stack([_downsample(hits.position[..., k], s) for k in range(3)], axis=-1)
    normal = np.stack([_downsample(hits.normal[..., k], s) for k in range(3)], axis=-1)
    hit = _downsample(hits.hit.astype(np.float64), s) > 0.5
    # the first surface at the pixel centres, glass included: where the (jittered) ray's
    # opaque surface lies farther from it than the pixel's footprint, the ray crossed glass
    first = renderer.surface(view, width, height, glass=True)
    first_m = np.linalg.norm(np.nan_to_num(first - view.origin), axis=-1)
    cos = np.abs(np.einsum("hwc,hwc->hw", normal, np.nan_to_num(first - view.origin))) / (
        np.maximum(first_m * np.linalg.norm(normal, axis=-1), 1e-9))
    fx = intrinsics(width, height, view.fov_x_deg)[0, 0]
    footprint = FOOTPRINT_PX * first_m / fx / np.maximum(cos, MIN_FOOTPRINT_COS)
    gap = np.linalg.norm(position - np.nan_to_num(first), axis=-1)
    through = hit & np.isfinite(first[..., 0]) & (gap > GLASS_GAP_M + footprint)
    ir = dots + ambient
    if through.any():
        ir = through_glass(ir, first, through, gap, view, projector, c, rng)
    ir = ir * rng.gamma(p.speckle_shape, 1.0 / p.speckle_shape, ir.shape)
    ir = ir * IR_WHITE + rng.normal(0.0, p.read_noise, ir.shape)
    T = view.world_to_camera()
    z_first = np.nan_to_num(first @ T[2, :3] + T[2, 3], nan=np.inf)
    z_hit = np.where(hit, position @ T[2, :3] + T[2, 3], np.inf)
    return np.clip(np.round(ir), 0, IR_WHITE).astype(np.uint8), z_first, z_hit


def snap_to_surfaces(depth: np.ndarray, surfaces: tuple[np.ndarray, ...], fx: float,
                     p: StereoParams, c: GlassConditions, rng: np.random.Generator
                     ) -> np.ndarray:
    """Depth (H,W) metres (0 = none) of matches that found a rendered surface (one of
    ``surfaces``, planar depths (H,W), within ``snap_px`` of its disparity at focal
    length ``fx``): that surface's depth with the native camera's disparity noise
    (``c.subpixel_px`` at NATIVE_FOCAL_PX), not our coarse pair's; other matches (through
    refraction, mismatches) keep the matcher's depth."""
    valid = depth > 0
    disparity = np.where(valid, fx * p.baseline_m / np.maximum(depth, 1e-9), 0.0)
    best = np.full(depth.shape, np.inf)
    found = np.zeros(depth.shape)
    for z in surfaces:
        gap = np.abs(fx * p.baseline_m / np.maximum(z, 1e-9) - disparity)
        closer = valid & np.isfinite(z) & (gap < np.minimum(best, p.snap_px))
        best = np.where(closer, gap, best)
        found = np.where(closer, z, found)
    snapped = found > 0
    noise = rng.standard_normal(depth.shape) * found ** 2 * c.subpixel_px / (
        NATIVE_FOCAL_PX * p.baseline_m)
    return np.where(snapped, found + noise, depth)


def _disparities(fx: float, p: StereoParams, min_range_m: float | None = None) -> int:
    """StereoSGBM's disparity count (a multiple of 16) covering ``min_range_m`` (None:
    the profile's)."""
    nearest = p.min_range_m if min_range_m is None else min_range_m
    return int(np.ceil(fx * p.baseline_m / nearest / 16.0)) * 16


def stream_min_range_m(width_px: float, depth_fov_deg: float, baseline_m: float) -> float:
    """The nearest depth (metres) of a D4xx depth stream ``width_px`` wide with horizontal
    field of view ``depth_fov_deg`` and stereo ``baseline_m``: its focal length times the
    baseline over the D4XX_DISPARITY_SEARCH_PX disparities it searches (Intel's MinZ)."""
    focal_px = (width_px / 2) / np.tan(np.radians(depth_fov_deg) / 2)
    return float(focal_px * baseline_m / D4XX_DISPARITY_SEARCH_PX)


def match_score(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, block: int
                ) -> np.ndarray:
    """Zero-mean normalised cross-correlation (H,W) in [-1, 1] of each left pixel's
    ``block`` x ``block`` window with the right image's at its ``disparity`` (H,W) px."""
    h, w = left.shape
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    a = left.astype(np.float32)
    b = cv2.remap(right.astype(np.float32), xs - np.maximum(disparity, 0.0).astype(np.float32),
                  ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    window = (block, block)
    ma, mb = cv2.blur(a, window), cv2.blur(b, window)
    cov = cv2.blur(a * b, window) - ma * mb
    var = (np.maximum(cv2.blur(a * a, window) - ma ** 2, 0.0)
           * np.maximum(cv2.blur(b * b, window) - mb ** 2, 0.0))
    return cov / np.sqrt(np.maximum(var, 1e-6))


def match(left: np.ndarray, right: np.ndarray, fx: float, p: StereoParams,
          c: GlassConditions) -> np.ndarray:
    """Depth (H,W) float64 metres (0 = no match) of a rectified 8-bit pair (right imager
    ``baseline_m`` to the right) by OpenCV's semi-global matcher with its left-right
    check (``c.uniqueness``); pixels whose left block has less contrast than
    ``c.texture_threshold`` (8-bit RMS) or matches the right one worse than
    ``c.score_threshold`` (:func:`match_score`), and disparities below the working
    range's, are dropped."""
    nearest = p.min_range_m if c.min_range_m is None else c.min_range_m
    count = _disparities(fx, p, nearest)
    area = (left.shape[1] / NATIVE_WIDTH_PX) ** 2
    channels_block = p.block_size ** 2
    sgbm = cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=count, blockSize=p.block_size,
        P1=p.p1 * channels_block, P2=p.p2 * channels_block,
        disp12MaxDiff=p.disp12_max_diff, uniquenessRatio=c.uniqueness,
        speckleWindowSize=max(1, round(p.speckle_window * area)),
        speckleRange=p.speckle_range, mode=cv2.STEREO_SGBM_MODE_HH)
    disparity = sgbm.compute(left, right).astype(np.float64) / SGBM_DISPARITY_SCALE
    window = (p.block_size, p.block_size)
    mean = cv2.blur(left.astype(np.float32), window)
    contrast = np.sqrt(np.maximum(cv2.blur(left.astype(np.float32) ** 2, window) - mean ** 2,
                                  0.0))
    disparity[contrast < c.texture_threshold] = 0.0
    disparity[match_score(left, right, disparity, p.block_size) < c.score_threshold] = 0.0
    depth = np.where(disparity > 0, fx * p.baseline_m / np.maximum(disparity, 1e-9), 0.0)
    depth[(depth < nearest) | (depth > p.max_range_m)] = 0.0
    return depth


def _ambient(radiance: np.ndarray, scale: float, size: tuple[int, int], blur_px: float
             ) -> np.ndarray:
    lum = np.asarray(radiance, np.float64) @ LUMA * scale
    if blur_px > 0:
        lum = cv2.GaussianBlur(lum, (0, 0), blur_px)
    return cv2.resize(lum, size, interpolation=cv2.INTER_LINEAR)


def simulate_stereo(renderer: SceneRenderer, view: View, radiance: np.ndarray,
                    width: int, height: int, p: StereoParams, seed: int,
                    rng: np.random.Generator) -> np.ndarray:
    """Raw depth (height, width) float32 metres (0 = missing), aligned to the colour
    camera ``view``, of an active-stereo camera ``p``.

    Args:
        renderer: the scene, loaded with ``specular=True``.
        view: the colour camera (= the left infrared imager).
        radiance: (height, width, 3) linear colour radiance of ``view`` (the ambient).
        width, height: the frame's size, pixels.
        p: the camera's parameters.
        seed: the frame's sampler seed (camera rays, right view's ambient).
        rng: the frame's random generator (pattern, noise).
    """
    w_ir, h_ir = width * p.ir_scale, height * p.ir_scale
    fx = intrinsics(w_ir, h_ir, view.fov_x_deg)[0, 0]
    pad = _disparities(fx, p) if p.wide_fov else 0
    left_view, w_wide = widened(view, w_ir, pad)
    right_view = shifted_view(left_view, p.baseline_m)
    scale = p.ambient_level / max(float(np.median(np.asarray(radiance) @ LUMA)), 1e-9)
    # the ambient is rendered at the frame's size (it is smooth) and resized to the pair's
    frame_wide = (w_wide // p.ir_scale, height)
    ambient_left = _ambient(radiance, scale, (w_ir, h_ir), p.ambient_blur_px)
    if pad:
        # the widened margins see what the colour camera does not: render them too
        wide_left = renderer.colour(left_view, p.ambient_spp, seed + 1, size=frame_wide)
        ambient_wide = _ambient(wide_left, scale, (w_wide, h_ir), p.ambient_blur_px)
        ambient_wide[:, pad:pad + w_ir] = ambient_left
        ambient_left = ambient_wide
    right_radiance = renderer.colour(right_view, p.ambient_spp, seed + 2, size=frame_wide)
    ambient_right = _ambient(right_radiance, scale, (w_wide, h_ir), p.ambient_blur_px)
    conditions = draw_conditions(p, scene_stream(renderer.spec, _TAG_CONDITIONS))
    projector = Projector(renderer, left_view, w_wide, p, rng)
    left, z_first, z_hit = infrared_image(renderer, left_view, w_wide, h_ir, ambient_left,
                                           projector, p, conditions, seed + 3, rng)
    right, _, _ = infrared_image(renderer, right_view, w_wide, h_ir, ambient_right,
                                 projector, p, conditions, seed + 4, rng)
    depth = match(left, right, fx, p, conditions)
    if p.subpixel_px[1] > 0:
        depth = snap_to_surfaces(depth, (z_first, z_hit), fx, p, conditions, rng)
    depth = depth[:, pad:pad + w_ir]
    if p.ir_scale > 1:
        depth = _downsample_depth(depth, p.ir_scale)
    if p.depth_fov_deg is not None:
        f = intrinsics(width, height, view.fov_x_deg)[0, 0]
        half = f * np.tan(np.radians(p.depth_fov_deg) / 2)
        outside = np.abs(np.arange(width) - (width - 1) / 2) > half
        depth[:, outside] = 0.0
    # the matcher's depth is along the left imager's axis = the colour camera's: planar z
    depth = np.round(depth / p.quantisation_m) * p.quantisation_m
    return depth.astype(np.float32)


def _downsample_depth(depth: np.ndarray, factor: int) -> np.ndarray:
    """(H*f, W*f) -> (H, W): the median of each block's valid depths where at least half
    of the block is valid, else 0."""
    h, w = depth.shape[0] // factor, depth.shape[1] // factor
    blocks = depth.reshape(h, factor, w, factor).transpose(0, 2, 1, 3).reshape(h, w, -1)
    valid = blocks > 0
    enough = valid.sum(axis=-1) * 2 >= factor * factor
    out = np.zeros((h, w))
    if enough.any():
        out[enough] = np.nanmedian(np.where(valid[enough], blocks[enough], np.nan), axis=-1)
    return out
