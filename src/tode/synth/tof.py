"""Time of flight (RealSense L515) simulated physically: the first diffuse surface along
the beam through the glass, dropout where the return is weak, mixed pixels at depth edges.

Per frame (see docs/synth.md, "Sensor profiles"): ``supersample`` x ``supersample`` beams
per pixel follow the glass (reflection or refraction by Fresnel weight,
:meth:`SceneRenderer.specular_hits`) to the first opaque surface. Each returns the range
of that surface (its straight-line distance from the camera: the longer optical path
inside the glass is not modelled) with the intensity ``albedo * cos / range^2``, times
``glass_transmission`` squared where the beam crossed glass on the way out and back.
A beam on glass also gets the glass surface's own return (Fresnel reflection, dirt and
scratches: ``glass_return`` of an albedo-1 surface at the glass's range, drawn per scene).
A pixel reports the intensity-weighted mean range of its beams' returns (so a pixel that
straddles a depth edge, or sees the glass and the surface behind it, reads a value between
them: the mixed pixels and multipath of real lidars) along its own ray, with Gaussian
range noise, and nothing where its total return is below a threshold drawn per pixel
around ``dropout_level`` (itself drawn per scene), or outside the working range.

Written here because no library simulates an L515 on a Mitsuba scene.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from tode.synth.scene import View, intrinsics
from tode.synth.sensor import draw_log_range, scene_stream

if TYPE_CHECKING:
    from tode.synth.render import SceneRenderer

#: intensities are relative to an albedo-1 surface facing the camera at this range
INTENSITY_REFERENCE_M = 1.0
#: the random stream (per scene) of the glass return and dropout
_TAG_CONDITIONS = 2


@dataclass(frozen=True)
class TofParams:
    """The L515 time-of-flight camera (lengths in metres)."""

    name: str = "l515"
    supersample: int = 2               #: beams per pixel side
    glass_transmission: float = 0.85   #: one pass through a glass object (two interfaces)
    #: median return below which a pixel reads nothing, drawn per scene (log-uniform)
    dropout_level: tuple[float, float] = (0.005, 0.15)
    dropout_spread: float = 0.5        #: log-normal spread of that threshold per pixel
    #: the glass surface's own return (Fresnel reflection, dirt and scratches scattering
    #: the beam back) relative to an albedo-1 surface at the same range, drawn per scene
    #: (log-uniform): the pixel mixes it with the return from behind the glass
    glass_return: tuple[float, float] = (0.003, 0.7)
    noise_m: float = 0.0015            #: range noise RMS at 1 m ...
    noise_per_m: float = 0.001         #: ... growing by this per metre
    min_range_m: float = 0.25
    max_range_m: float = 9.0
    quantisation_m: float = 0.001

    def to_dict(self) -> dict:
        """JSON-able parameters (for the dataset's metadata)."""
        return dataclasses.asdict(self)


def _pixel_rays(width: int, height: int, fov_x_deg: float) -> np.ndarray:
    """Unit camera-frame ray directions (H,W,3) of the pixel centres."""
    K = intrinsics(width, height, fov_x_deg)
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def simulate_tof(renderer: SceneRenderer, view: View, instance: np.ndarray,
                 depth: np.ndarray, width: int, height: int, p: TofParams, seed: int,
                 rng: np.random.Generator) -> np.ndarray:
    """Raw depth (height, width) float32 metres (0 = missing) of a time-of-flight camera at
    the colour camera ``view``.

    Args:
        renderer: the scene, loaded with ``specular=True``.
        view: the camera (the colour camera; the depth is aligned to it).
        instance: (height, width) int transparent-object instances of the frame (> 0 on
            glass), to know which beams crossed glass.
        depth: (height, width) planar metres, the frame's first surface (glass included):
            where the glass surface's own return comes from.
        width, height: the frame's size, pixels.
        p: the camera's parameters.
        seed: the frame's sampler seed (beam positions).
        rng: the frame's random generator (noise, dropout thresholds).
    """
    s = p.supersample
    scene_rng = scene_stream(renderer.spec, _TAG_CONDITIONS)
    dropout_level = draw_log_range(scene_rng, p.dropout_level)
    glass_return = draw_log_range(scene_rng, p.glass_return)
    hits = renderer.specular_hits(view, width * s, height * s, seed)
    rng_m = np.linalg.norm(hits.position - view.origin, axis=-1)
    beam = hits.position - view.origin
    cos = np.abs(np.einsum("hwc,hwc->hw", hits.normal, beam)) / np.maximum(rng_m, 1e-9)
    glass = cv2.resize(instance.astype(np.uint8), (width * s, height * s),
                       interpolation=cv2.INTER_NEAREST) > 0
    intensity = (hits.albedo * cos * (INTENSITY_REFERENCE_M / np.maximum(rng_m, 1e-3)) ** 2
                 * np.where(glass, p.glass_transmission ** 2, 1.0) * hits.hit)
    # the glass surface's own return, from the range of the pixel's first surface
    rays_z = _pixel_rays(width, height, view.fov_x_deg)[..., 2]
    glass_m = np.repeat(np.repeat(depth / rays_z, s, axis=0), s, axis=1)
    echo = np.where(glass & (glass_m > 0), glass_return * (
        INTENSITY_REFERENCE_M / np.maximum(glass_m, 1e-3)) ** 2, 0.0)
    blocks = (height, s, width, s)
    weight = (intensity + echo).reshape(blocks).sum(axis=(1, 3))
    mixed = (intensity * rng_m + echo * glass_m).reshape(blocks).sum(axis=(1, 3)) / np.maximum(
        weight, 1e-12)
    level = weight / (s * s)
    threshold = dropout_level * np.exp(rng.normal(0.0, p.dropout_spread, level.shape))
    sigma = p.noise_m + p.noise_per_m * np.maximum(mixed - 1.0, 0.0)
    measured = mixed + rng.normal(0.0, 1.0, mixed.shape) * sigma
    valid = (level >= threshold) & (measured >= p.min_range_m) & (measured <= p.max_range_m)
    # range along the pixel's ray -> planar depth (the camera's z axis)
    z = measured * rays_z
    z = np.where(valid, np.round(z / p.quantisation_m) * p.quantisation_m, 0.0)
    return z.astype(np.float32)
