"""Depth-sensor profiles of ``tode synth --sensor``: one name per simulated camera.

| profile | camera | model |
|---|---|---|
| ``d435`` | RealSense D435 | active stereo, simulated physically (:mod:`tode.synth.stereo`) |
| ``d415`` | RealSense D415 | the same, its baseline, projector and depth field of view |
| ``l515`` | RealSense L515 | time of flight through the glass (:mod:`tode.synth.tof`) |
| ``heuristic`` | D435-like | the statistical model (:mod:`tode.synth.sensor`), the first one |
| ``mix`` | | one of the above drawn per scene (``MIX_WEIGHTS``): the training default |

Parameters and their sources are in docs/synth.md.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from tode.synth import scene as scenes
from tode.synth import sensor as heuristic_model
from tode.synth.stereo import StereoParams, simulate_stereo
from tode.synth.tof import TofParams, simulate_tof

if TYPE_CHECKING:
    from tode.synth.render import RenderResult, SceneRenderer

#: the simulated cameras and their parameters
PROFILES: dict[str, Any] = {
    "d435": StereoParams(),
    # D415: 55 mm baseline, a narrower projector, depth field of view (65 degrees) narrower
    # than the colour camera's, and no widened imagers: the left band without a match stays
    "d415": StereoParams(name="d415", baseline_m=0.055, projector_offset_m=0.0275,
                         projector_fov_deg=67.0, wide_fov=False, depth_fov_deg=65.0),
    "l515": TofParams(),
    "heuristic": heuristic_model.SensorParams(),
}
#: probabilities of the profiles under ``mix`` (drawn per scene)
MIX_WEIGHTS: dict[str, float] = {"d435": 0.25, "d415": 0.2, "l515": 0.3, "heuristic": 0.25}
MIX = "mix"
SENSOR_CHOICES = (*PROFILES, MIX)
#: the random stream of the per-scene profile draw (independent of the scene's content)
_TAG_PROFILE = 5


def check_sensor(sensor: str) -> str:
    """Return ``sensor`` if it is a profile name or ``mix``, else raise ``ValueError``."""
    if sensor not in SENSOR_CHOICES:
        raise ValueError(f"unknown sensor {sensor!r}; choose one of {', '.join(SENSOR_CHOICES)}")
    return sensor


def profile_of_scene(sensor: str, seed: int, scene_index: int) -> str:
    """The profile that renders scene ``scene_index`` of a dataset made with ``sensor``."""
    if check_sensor(sensor) != MIX:
        return sensor
    names = list(MIX_WEIGHTS)
    weights = np.array([MIX_WEIGHTS[n] for n in names])
    rng = scenes.stream(seed, _TAG_PROFILE, scene_index)
    return names[int(rng.choice(len(names), p=weights / weights.sum()))]


def needs_specular(profile: str) -> bool:
    """Whether a profile needs the renderer's specular-path scenes."""
    return isinstance(PROFILES[profile], StereoParams | TofParams)


def describe(sensor: str) -> dict[str, Any]:
    """JSON-able parameters of ``sensor`` (for the dataset's settings and metadata). The
    heuristic profile keeps the layout datasets made before the profiles have."""
    if sensor == "heuristic":
        return PROFILES["heuristic"].to_dict()
    used = list(MIX_WEIGHTS) if sensor == MIX else [sensor]
    out: dict[str, Any] = {"profile": sensor,
                           "profiles": {n: PROFILES[n].to_dict() for n in used}}
    if sensor == MIX:
        out["mix_weights"] = dict(MIX_WEIGHTS)
    return out


def simulate(profile: str, renderer: SceneRenderer, view: scenes.View, res: RenderResult,
             K: np.ndarray, seed: int, rng: np.random.Generator) -> np.ndarray:
    """Raw depth (H,W) float32 metres (0 = missing) of ``profile`` for one rendered view
    (``res``), aligned to its colour camera with intrinsics ``K``."""
    params = PROFILES[profile]
    h, w = res.depth.shape
    if isinstance(params, StereoParams):
        return simulate_stereo(renderer, view, res.radiance, w, h, params, seed, rng)
    if isinstance(params, TofParams):
        return simulate_tof(renderer, view, res.instance, w, h, params, seed, rng)
    return heuristic_model.simulate(res.depth, res.depth_behind, res.instance, res.normals,
                                    res.rgb, res.shiny, K[0, 0], rng, params)


#: what each profile's statistics (:func:`tode.synth.sensor.depth_statistics`) come to on
#: tode synth scenes: the ranges docs/synth.md states and the tests check on small renders
SIMULATED_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "heuristic": {"mask_missing": (0.2, 0.75), "mask_behind": (0.1, 0.6)},
    "d435": {"mask_missing": (0.0, 0.4), "mask_behind": (0.3, 1.0),
             "outside_median_abs_err_m": (0.0, 0.02)},
    "d415": {"mask_missing": (0.0, 0.4), "mask_behind": (0.3, 1.0),
             "outside_median_abs_err_m": (0.0, 0.02)},
    "l515": {"mask_missing": (0.0, 0.25), "mask_behind": (0.5, 1.0),
             "outside_median_abs_err_m": (0.0, 0.003)},
}
