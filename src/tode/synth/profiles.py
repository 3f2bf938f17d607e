"""Depth-sensor profiles of ``tode synth --sensor``: one registered entry per simulated camera.

| profile | camera | model |
|---|---|---|
| ``d435`` | RealSense D435 | active stereo, simulated physically (:mod:`tode.synth.stereo`) |
| ``d415`` | RealSense D415 | the same, its baseline, projector and stream widths (its left band) |
| ``l515`` | RealSense L515 | time of flight through the glass (:mod:`tode.synth.tof`) |
| ``heuristic`` | D435-like | the statistical model (:mod:`tode.synth.sensor`), the first one |
| ``mix`` | | one of the above drawn per scene (``MIX_WEIGHTS``): the training default |

A camera is ONE :class:`CameraProfile` (its parameters, simulator, the real ranges it is
compared with, the ranges its simulated statistics keep, its weight in ``mix``) passed to
:func:`register_profile`; ``PROFILES``, ``MIX_WEIGHTS`` and ``SENSOR_CHOICES`` are derived
from the registry. Adding a camera: write its simulator module (a parameter dataclass with
``to_dict()`` and a function of :data:`Simulator`'s signature) and add one
``register_profile(CameraProfile(...))`` line at the end of this file (docs/synth.md, "Adding a
camera"). Parameters and their sources are in docs/synth.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from tode.synth import scene as scenes
from tode.synth import sensor as heuristic_model
from tode.synth.stereo import StereoParams, simulate_stereo, stream_min_range_m
from tode.synth.tof import TofParams, simulate_tof

if TYPE_CHECKING:
    from tode.synth.render import RenderResult, SceneRenderer

#: a profile's simulator: (its parameters, the scene's renderer, the colour camera's view,
#: the view's renders, the intrinsics K (3,3) of the frame, the frame's sampler seed, the
#: frame's random generator) -> raw depth (H,W) float32 metres (0 = missing), aligned to
#: the colour camera
Simulator = Callable[[Any, "SceneRenderer", scenes.View, "RenderResult", np.ndarray, int,
                      np.random.Generator], np.ndarray]

MIX = "mix"
#: the random stream of the per-scene profile draw (independent of the scene's content)
_TAG_PROFILE = 5


@dataclass(frozen=True)
class CameraProfile:
    """One simulated camera, everything about it in one place."""

    name: str                      #: ``--sensor`` name
    camera: str                    #: what it simulates, in words
    params: Any                    #: its parameter dataclass (with ``to_dict()``)
    simulator: Simulator           #: turns one rendered view into raw depth
    mix_weight: float              #: probability weight under ``mix`` (0: not drawn)
    real_name: str                 #: the real camera its statistics stand beside
    #: the real statistics (:func:`tode.synth.sensor.depth_statistics` keys) of that camera
    real_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: what its statistics keep on small renders (the tests check them)
    simulated_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: the simulator needs the renderer's specular-path scenes (``specular=True``)
    specular: bool = False


#: the registered profiles by name, in registration order
REGISTRY: dict[str, CameraProfile] = {}


def register_profile(profile: CameraProfile) -> CameraProfile:
    """Add ``profile`` to the registry (``--sensor``, ``mix``, ``tode synth stats`` and
    :func:`describe` then know it); returns it. Raises ``ValueError`` on a taken name."""
    if profile.name in REGISTRY or profile.name == MIX:
        raise ValueError(f"sensor profile {profile.name!r} is already registered")
    if profile.mix_weight < 0:
        raise ValueError(f"sensor profile {profile.name!r}: negative mix weight")
    REGISTRY[profile.name] = profile
    return profile


def __getattr__(name: str) -> Any:
    """The registry's derived views, computed on each access so that profiles registered
    later appear: ``PROFILES`` (name -> parameters), ``MIX_WEIGHTS`` (name -> weight, the
    profiles ``mix`` draws), ``SENSOR_CHOICES`` (names and ``mix``), ``SIMULATED_RANGES``."""
    if name == "PROFILES":
        return {n: p.params for n, p in REGISTRY.items()}
    if name == "MIX_WEIGHTS":
        return _mix_weights()
    if name == "SENSOR_CHOICES":
        return (*REGISTRY, MIX)
    if name == "SIMULATED_RANGES":
        return {n: dict(p.simulated_ranges) for n, p in REGISTRY.items()}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def check_sensor(sensor: str) -> str:
    """Return ``sensor`` if it is a profile name or ``mix``, else raise ``ValueError``."""
    if sensor != MIX and sensor not in REGISTRY:
        raise ValueError(f"unknown sensor {sensor!r}; choose one of "
                         f"{', '.join((*REGISTRY, MIX))}")
    return sensor


def _mix_weights() -> dict[str, float]:
    """name -> weight of the profiles ``mix`` draws (those of positive weight)."""
    return {n: p.mix_weight for n, p in REGISTRY.items() if p.mix_weight > 0}


def profile_of_scene(sensor: str, seed: int, scene_index: int) -> str:
    """The profile that renders scene ``scene_index`` of a dataset made with ``sensor``."""
    if check_sensor(sensor) != MIX:
        return sensor
    weights = _mix_weights()
    names = list(weights)
    p = np.array([weights[n] for n in names])
    rng = scenes.stream(seed, _TAG_PROFILE, scene_index)
    return names[int(rng.choice(len(names), p=p / p.sum()))]


def needs_specular(profile: str) -> bool:
    """Whether a profile needs the renderer's specular-path scenes."""
    return REGISTRY[profile].specular


def describe(sensor: str) -> dict[str, Any]:
    """JSON-able parameters of ``sensor`` (for the dataset's settings and metadata). The
    heuristic profile keeps the layout datasets made before the profiles have."""
    if sensor == "heuristic":
        return REGISTRY["heuristic"].params.to_dict()
    weights = _mix_weights()
    used = list(weights) if sensor == MIX else [check_sensor(sensor)]
    out: dict[str, Any] = {"profile": sensor,
                           "profiles": {n: REGISTRY[n].params.to_dict() for n in used}}
    if sensor == MIX:
        out["mix_weights"] = weights
    return out


def simulate(profile: str, renderer: SceneRenderer, view: scenes.View, res: RenderResult,
             K: np.ndarray, seed: int, rng: np.random.Generator) -> np.ndarray:
    """Raw depth (H,W) float32 metres (0 = missing) of ``profile`` for one rendered view
    (``res``), aligned to its colour camera with intrinsics ``K`` (3,3)."""
    entry = REGISTRY[profile]
    return entry.simulator(entry.params, renderer, view, res, K, seed, rng)


# ---------------------------------------------------------------- the built-in cameras
def _stereo(p: StereoParams, renderer: SceneRenderer, view: scenes.View, res: RenderResult,
            K: np.ndarray, seed: int, rng: np.random.Generator) -> np.ndarray:
    h, w = res.depth.shape
    return simulate_stereo(renderer, view, res.radiance, w, h, p, seed, rng)


def _tof(p: TofParams, renderer: SceneRenderer, view: scenes.View, res: RenderResult,
         K: np.ndarray, seed: int, rng: np.random.Generator) -> np.ndarray:
    h, w = res.depth.shape
    return simulate_tof(renderer, view, res.instance, res.depth, w, h, p, seed, rng)


def _heuristic(p: heuristic_model.SensorParams, renderer: SceneRenderer, view: scenes.View,
               res: RenderResult, K: np.ndarray, seed: int, rng: np.random.Generator
               ) -> np.ndarray:
    return heuristic_model.simulate(res.depth, res.depth_behind, res.instance, res.normals,
                                    res.rgb, res.shiny, K[0, 0], rng, p)


#: what the physical stereo profiles' statistics keep on the tests' 16 small frames (96x72,
#: a few scenes: wider than docs/synth.md's per-frame spread of a 320x240 render)
_STEREO_SIMULATED = {"mask_missing": (0.03, 0.9), "mask_behind": (0.02, 0.8),
                     "outside_median_abs_err_m": (0.0, 0.006)}

register_profile(CameraProfile(
    "d435", "RealSense D435: active stereo, simulated physically", StereoParams(), _stereo,
    mix_weight=0.25, real_name="real D435", real_ranges=heuristic_model.REAL_D435_RANGES,
    simulated_ranges=_STEREO_SIMULATED, specular=True))
# D415: 55 mm baseline, a narrower projector and no widened imagers: the left band
# without a match stays, as wide as each scene's stream resolution makes it (a tenth of
# the width at 1280x720, a fifth at 640x480: stereo.stream_min_range_m). Its imagers see
# the whole colour view (the real D415 capture's depth stream: fx 443.9 px at 640 wide, 72
# degrees; it has depth up to its right edge), so no columns are cut on either side:
# Intel's 65-degree depth field of view is that view less the left band (61 + 579 columns
# of the capture: 579 span 66 degrees), which the band already leaves empty
D415_BASELINE_M = 0.055
#: Intel's depth field of view of the D415, degrees: only its MinZ per stream width uses it
D415_DEPTH_FOV_DEG = 65.0
#: the D415's depth stream widths a scene is drawn at: 1280x720 (its recommended mode, the
#: real D415 capture's), 848x480 and 640x480
D415_STREAM_WIDTHS_PX = (1280, 848, 640)
register_profile(CameraProfile(
    "d415", "RealSense D415: the D435's model with its baseline, projector and stream widths",
    StereoParams(name="d415", baseline_m=D415_BASELINE_M, projector_offset_m=0.0275,
                 projector_fov_deg=67.0, wide_fov=False,
                 stream_min_range_m=tuple(
                     stream_min_range_m(width, D415_DEPTH_FOV_DEG, D415_BASELINE_M)
                     for width in D415_STREAM_WIDTHS_PX)), _stereo,
    mix_weight=0.2, real_name="real D435 (no D415 ranges measured)",
    real_ranges=heuristic_model.REAL_D435_RANGES, simulated_ranges=_STEREO_SIMULATED,
    specular=True))
register_profile(CameraProfile(
    "l515", "RealSense L515: time of flight through the glass", TofParams(), _tof,
    mix_weight=0.3, real_name="real L515", real_ranges=heuristic_model.REAL_L515_RANGES,
    simulated_ranges={"mask_missing": (0.0, 0.25), "mask_median_abs_err_m": (0.005, 0.1),
                      "outside_median_abs_err_m": (0.0, 0.003)}, specular=True))
register_profile(CameraProfile(
    "heuristic", "D435-like statistical model", heuristic_model.SensorParams(), _heuristic,
    mix_weight=0.25, real_name="real D435", real_ranges=heuristic_model.REAL_D435_RANGES,
    simulated_ranges={"mask_missing": (0.2, 0.75), "mask_behind": (0.1, 0.6)}))
