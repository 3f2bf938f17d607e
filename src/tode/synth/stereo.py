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
4. **Noise**: multiplicative Gamma speckle and Gaussian read noise (SAPIEN / ActiveZero's
   D435 model), then 8-bit quantisation.
5. **Matching**: OpenCV's ``StereoSGBM`` (census-free, the parameters of the sensors.md
   check, scaled to the image size) with its left-right consistency check
   (``disp12MaxDiff``) and speckle filter; depth = f * b / disparity, outside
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

#: the 8-bit infrared images' full scale
IR_WHITE = 255.0
#: disparities are found to 1/16 pixel by StereoSGBM (its fixed-point output)
SGBM_DISPARITY_SCALE = 16.0
#: the native image width the matcher's speckle window is given for (D4xx depth at 848 px)
NATIVE_WIDTH_PX = 848
#: distance at which the projector's irradiance is ``projector_level`` (inverse square)
PROJECTOR_REFERENCE_M = 0.5
#: a surface point is lit by the projector if it is at most this much (plus a share of its
#: distance) behind the shadow map's surface
SHADOW_BIAS_M = 0.004
SHADOW_BIAS_REL = 0.01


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
    uniqueness: int = 10
    disp12_max_diff: int = 1           #: left-right check, pixels
    speckle_window: int = 100          #: at NATIVE_WIDTH_PX, scaled with the image area
    speckle_range: int = 1
    min_range_m: float = 0.2
    max_range_m: float = 3.0
    quantisation_m: float = 0.001
    #: horizontal field of view of the depth (columns of the colour view outside it read
    #: nothing); None: it covers the colour view
    depth_fov_deg: float | None = None

    def to_dict(self) -> dict:
        """JSON-able parameters (for the dataset's metadata)."""
        return dataclasses.asdict(self)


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


def _downsample(image: np.ndarray, factor: int) -> np.ndarray:
    """Mean over ``factor`` x ``factor`` blocks of (H*f, W*f) -> (H, W)."""
    if factor == 1:
        return image
    h, w = image.shape[0] // factor, image.shape[1] // factor
    return image.reshape(h, factor, w, factor).mean(axis=(1, 3))


def infrared_image(renderer: SceneRenderer, view: View, width: int, height: int,
                   ambient: np.ndarray, projector: Projector, p: StereoParams, seed: int,
                   rng: np.random.Generator) -> np.ndarray:
    """The 8-bit infrared image (H,W) uint8 of one imager at ``view``: ``ambient`` (H,W)
    in IR full-scale units plus the projector's dots on the first opaque surfaces."""
    s = p.supersample
    hits = renderer.specular_hits(view, width * s, height * s, seed)
    dots = projector.irradiance(hits.position, hits.normal) * hits.albedo * hits.hit
    ir = _downsample(dots, s) + ambient
    ir = ir * rng.gamma(p.speckle_shape, 1.0 / p.speckle_shape, ir.shape)
    ir = ir * IR_WHITE + rng.normal(0.0, p.read_noise, ir.shape)
    return np.clip(np.round(ir), 0, IR_WHITE).astype(np.uint8)


def _disparities(fx: float, p: StereoParams) -> int:
    """StereoSGBM's disparity count (a multiple of 16) covering ``min_range_m``."""
    return int(np.ceil(fx * p.baseline_m / p.min_range_m / 16.0)) * 16


def match(left: np.ndarray, right: np.ndarray, fx: float, p: StereoParams) -> np.ndarray:
    """Depth (H,W) float64 metres (0 = no match) of a rectified 8-bit pair (right imager
    ``baseline_m`` to the right) by OpenCV's semi-global matcher with its left-right
    check; disparities below the working range's are dropped."""
    count = _disparities(fx, p)
    area = (left.shape[1] / NATIVE_WIDTH_PX) ** 2
    channels_block = p.block_size ** 2
    sgbm = cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=count, blockSize=p.block_size,
        P1=p.p1 * channels_block, P2=p.p2 * channels_block,
        disp12MaxDiff=p.disp12_max_diff, uniquenessRatio=p.uniqueness,
        speckleWindowSize=max(1, round(p.speckle_window * area)),
        speckleRange=p.speckle_range, mode=cv2.STEREO_SGBM_MODE_HH)
    disparity = sgbm.compute(left, right).astype(np.float64) / SGBM_DISPARITY_SCALE
    depth = np.where(disparity > 0, fx * p.baseline_m / np.maximum(disparity, 1e-9), 0.0)
    depth[(depth < p.min_range_m) | (depth > p.max_range_m)] = 0.0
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
    projector = Projector(renderer, left_view, w_wide, p, rng)
    left = infrared_image(renderer, left_view, w_wide, h_ir, ambient_left, projector, p,
                          seed + 3, rng)
    right = infrared_image(renderer, right_view, w_wide, h_ir, ambient_right, projector, p,
                           seed + 4, rng)
    depth = match(left, right, fx, p)[:, pad:pad + w_ir]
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
