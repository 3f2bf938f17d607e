"""A colour camera applied to rendered linear radiance: what turns a render into a photo.

In the order light meets them: the lens (vignetting, slight blur / defocus), the sensor
(auto exposure with a random bias, shot and read noise at the rendered size), the image
processor (a white-balance error, a highlight shoulder and contrast curve, sRGB encoding
with a gamma error, 8-bit quantisation) and JPEG compression (OpenCV's encoder, 4:2:0).
Every parameter is drawn per frame from the frame's own random stream (``camera_rng``), so
a frame's photo depends only on (dataset seed, frame) like the rest of the frame.

The ranges were set by looking at real RealSense D415 / D435 captures (``../shared/real``)
and by the flat-region noise statistic of ``benchmarks/render_noise.py`` (see
docs/synth.md, "Photographic colour").
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

from tode.synth import textures

#: tag mixed into the frame's render seed to give the camera its own random stream
CAMERA_STREAM_TAG = 7
#: Rec. 709 luminance weights of linear RGB
LUMA = np.array([0.2126, 0.7152, 0.0722], np.float32)
#: auto exposure maps the mean linear luminance (highlights above the 99th percentile
#: ignored, as a metering camera does) to this value, before the tone curve (0.18: grey card)
EXPOSURE_KEY = 0.18
#: exposure bias in EV (stops) added to auto exposure: indoor auto exposure errs about
#: half a stop either way, a little more often towards bright (white table cloths)
EXPOSURE_BIAS_EV = (-0.6, 0.8)
#: auto exposure never scales radiance by more than this (a black scene stays dark)
EXPOSURE_MAX = 200.0
#: white-balance error: log gain of red and of blue relative to green, normal with this
#: standard deviation (0.06: the tint left by auto white balance under indoor light)
WB_LOG_SIGMA = 0.06
#: warm (or, negative, cool) bias of the white balance: red gain exp(+t), blue exp(-t)
#: with t uniform here (tungsten-lit rooms come out warm, daylight rooms slightly cool)
WB_WARMTH = (-0.04, 0.1)
#: vignetting: relative brightness loss at the image corners (cos^4-like, as r^2)
VIGNETTE = (0.05, 0.35)
#: lens blur / defocus: Gaussian standard deviation in pixels of the rendered image
#: (renders are twice the training size, so at most about half a training pixel)
BLUR_SIGMA_PX = (0.25, 0.9)
#: shot noise: variance per unit of exposed signal (1 = white), i.e. 1 / the electrons at
#: white (about 500-5000 e- for small colour-camera pixels at indoor gains)
SHOT_NOISE = (2e-4, 2e-3)
#: read / dark noise standard deviation in units of white
READ_NOISE = (0.001, 0.006)
#: highlight shoulder: exposed linear value that the curve maps to white (values above
#: clip); larger keeps highlights harder
WHITE_POINT = (1.5, 4.0)
#: contrast: blend weight of a smoothstep S-curve on the encoded values (0 = plain sRGB)
CONTRAST = (0.0, 0.4)
#: gamma error: the sRGB-encoded values are raised to this power
GAMMA = (0.85, 1.15)
#: JPEG quality (OpenCV, 4:2:0 chroma subsampling): phone and webcam streams 70-95
JPEG_QUALITY = (70, 95)


@dataclass(frozen=True)
class CameraParams:
    """One frame's camera (see the module constants for the units and ranges)."""

    exposure_bias_ev: float
    wb_gains: tuple[float, float, float]
    vignette: float
    blur_sigma_px: float
    shot_noise: float
    read_noise: float
    white_point: float
    contrast: float
    gamma: float
    jpeg_quality: int

    def describe(self) -> dict[str, Any]:
        """The parameters as a JSON-ready dict."""
        return asdict(self)


def camera_rng(render_seed: int) -> np.random.Generator:
    """The camera's random generator of the frame whose render seed is ``render_seed``."""
    return np.random.default_rng(np.random.SeedSequence([render_seed, CAMERA_STREAM_TAG]))


def sample_params(rng: np.random.Generator) -> CameraParams:
    """Draw one frame's camera parameters from ``rng``."""
    warmth = rng.uniform(*WB_WARMTH)
    red, blue = np.exp(rng.normal(0.0, WB_LOG_SIGMA, 2) + np.array([warmth, -warmth]))
    return CameraParams(
        exposure_bias_ev=float(rng.uniform(*EXPOSURE_BIAS_EV)),
        wb_gains=(float(red), 1.0, float(blue)),
        vignette=float(rng.uniform(*VIGNETTE)),
        blur_sigma_px=float(rng.uniform(*BLUR_SIGMA_PX)),
        shot_noise=float(np.exp(rng.uniform(*np.log(SHOT_NOISE)))),
        read_noise=float(np.exp(rng.uniform(*np.log(READ_NOISE)))),
        white_point=float(rng.uniform(*WHITE_POINT)),
        contrast=float(rng.uniform(*CONTRAST)),
        gamma=float(rng.uniform(*GAMMA)),
        jpeg_quality=int(rng.integers(JPEG_QUALITY[0], JPEG_QUALITY[1] + 1)))


def exposure_scale(linear: np.ndarray, bias_ev: float = 0.0) -> float:
    """Auto exposure of a linear (H,W,3) image: the factor that maps its metered luminance
    (mean below the 99th percentile) to ``EXPOSURE_KEY``, times 2**``bias_ev``."""
    lum = linear @ LUMA
    metered = float(np.mean(np.minimum(lum, np.percentile(lum, 99))))
    return min(EXPOSURE_KEY / max(metered, 1e-6), EXPOSURE_MAX) * 2.0 ** bias_ev


def vignette_gain(width: int, height: int, strength: float) -> np.ndarray:
    """(H,W) float32 brightness factor 1 - ``strength`` * r^2, r = 1 at the corners."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    r2 = (((u - (width - 1) / 2) / (width / 2)) ** 2
          + ((v - (height - 1) / 2) / (height / 2)) ** 2) / 2
    return (1.0 - strength * r2).astype(np.float32)


def tone(exposed: np.ndarray, p: CameraParams) -> np.ndarray:
    """Exposed linear values (1 = nominal white) -> display values in [0, 1] (float32):
    extended-Reinhard highlight shoulder reaching 1 at ``white_point``, sRGB encoding, an
    S-curve blend ``contrast`` and the gamma error."""
    x = np.maximum(exposed, 0.0)
    # slope 1 at black, 1 at x = white_point (clipped above)
    y = textures.to_srgb(x * (1.0 + x / p.white_point ** 2) / (1.0 + x))
    y = (1.0 - p.contrast) * y + p.contrast * y * y * (3.0 - 2.0 * y)
    return np.clip(y, 0.0, 1.0) ** p.gamma


def jpeg(rgb8: np.ndarray, quality: int) -> np.ndarray:
    """JPEG-compress and decode an (H,W,3) uint8 RGB image at ``quality`` (OpenCV)."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb8, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def photograph(linear: np.ndarray, rng: np.random.Generator,
               params: CameraParams | None = None) -> np.ndarray:
    """The camera's 8-bit sRGB photo (H,W,3) uint8 of linear radiance ``linear`` (H,W,3),
    noise drawn from ``rng`` (parameters too, unless ``params`` is given)."""
    p = params or sample_params(rng)
    height, width = linear.shape[:2]
    img = np.nan_to_num(linear.astype(np.float32)) * vignette_gain(width, height,
                                                                    p.vignette)[..., None]
    img = cv2.GaussianBlur(img, (0, 0), p.blur_sigma_px, borderType=cv2.BORDER_REFLECT)
    img *= np.float32(exposure_scale(img, p.exposure_bias_ev))
    signal = np.clip(img, 0.0, None)
    sigma = np.sqrt(p.shot_noise * signal + p.read_noise ** 2)
    img = img + sigma * rng.standard_normal(img.shape, dtype=np.float32)
    img *= np.asarray(p.wb_gains, np.float32)
    rgb8 = np.round(tone(img, p) * 255.0).astype(np.uint8)
    return jpeg(rgb8, p.jpeg_quality)
