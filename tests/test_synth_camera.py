"""Photographic colour of ``tode synth`` (issue #31): denoising, the camera model, natural
textures, and the (default off) photometric training augmentation."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from tode.data import transforms as T
from tode.synth import camera, textures

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from render_noise import flat_noise

W, H = 96, 72


def _flat_linear(level: float = 0.2) -> np.ndarray:
    return np.full((H, W, 3), level, np.float32)


def test_camera_is_deterministic_per_seed_and_differs_between_seeds() -> None:
    linear = _flat_linear() * np.linspace(0.5, 1.5, W, dtype=np.float32)[None, :, None]
    a = camera.photograph(linear, camera.camera_rng(11))
    b = camera.photograph(linear, camera.camera_rng(11))
    c = camera.photograph(linear, camera.camera_rng(12))
    assert a.dtype == np.uint8 and a.shape == (H, W, 3)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_camera_noise_and_jpeg_are_visible_but_photographic() -> None:
    """A flat grey wall photographs with a little noise (a few grey levels, like the real
    captures' 0.6-1.1), not none and not Monte Carlo speckle."""
    noise = [flat_noise(camera.photograph(_flat_linear(), camera.camera_rng(s)), width=W)
             for s in range(6)]
    assert 0.1 < float(np.median(noise)) < 3.0


def test_camera_parameters_stay_in_their_ranges() -> None:
    for s in range(20):
        p = camera.sample_params(camera.camera_rng(s))
        assert camera.JPEG_QUALITY[0] <= p.jpeg_quality <= camera.JPEG_QUALITY[1]
        assert camera.VIGNETTE[0] <= p.vignette <= camera.VIGNETTE[1]
        assert camera.BLUR_SIGMA_PX[0] <= p.blur_sigma_px <= camera.BLUR_SIGMA_PX[1]
        assert p.wb_gains[1] == 1.0 and 0.7 < p.wb_gains[0] < 1.4 and 0.7 < p.wb_gains[2] < 1.4


def test_auto_exposure_ignores_the_overall_light_level() -> None:
    """Scaling the scene's light by 10 gives the same photo (up to the noise, which is
    drawn alike): the camera's exposure follows the light."""
    linear = _flat_linear(0.05) * np.linspace(0.3, 1.0, W, dtype=np.float32)[None, :, None]
    dim = camera.photograph(linear, camera.camera_rng(3)).astype(int)
    bright = camera.photograph(linear * 10, camera.camera_rng(3)).astype(int)
    assert np.abs(dim - bright).mean() < 1.0


def test_vignette_darkens_the_corners() -> None:
    gain = camera.vignette_gain(W, H, 0.3)
    assert gain[H // 2, W // 2] == pytest.approx(1.0, abs=1e-3)
    assert gain[0, 0] == pytest.approx(0.7, abs=0.02)


def test_textures_are_natural() -> None:
    """Albedos mostly in 0.1-0.7 (linear), muted colour (HSV saturation of the sRGB: wood,
    the most saturated kind, about 0.5-0.65 like oak or walnut), a falling spectrum."""
    for kind in textures.TEXTURE_KINDS:
        for seed in range(3):
            img = textures.make_texture(kind, seed, size=128)
            lum = textures.to_linear(img) @ np.array([0.2126, 0.7152, 0.0722])
            assert 0.04 < float(np.median(lum)) < 0.75, kind
            sat = (img.max(-1) - img.min(-1)) / np.maximum(img.max(-1), 1e-6)
            assert float(np.median(sat)) < 0.7, kind
    spec = np.abs(np.fft.fft2(textures.pink_noise(np.random.default_rng(0), 128)))
    assert spec[1:4, 1:4].mean() > 10 * spec[30:40, 30:40].mean()


def test_photometric_augmentation_off_is_the_identity() -> None:
    rng = np.random.default_rng(0)
    item = {"rgb": torch.rand(3, H, W), "depth": torch.rand(1, H, W),
            "mask": torch.zeros(1, H, W, dtype=torch.bool), "K": torch.eye(3),
            "meta": {"index": 0}}
    out = T.PhotometricAugment(0.0)(dict(item), rng)
    assert torch.equal(out["rgb"], item["rgb"])
    default = T.default_train_transform(seed=3)
    assert not any(isinstance(t, T.PhotometricAugment) for t in default.transforms)
    off = T.default_train_transform(seed=3, photometric=0.0)
    assert [type(t) for t in off.transforms] == [type(t) for t in default.transforms]
    a, b = default(dict(item)), off(dict(item))
    assert all(torch.equal(a[k], b[k]) for k in ("rgb", "depth", "mask", "K"))
    strong = T.PhotometricAugment(1.0)
    changed = [not torch.equal(strong(dict(item), np.random.default_rng(s))["rgb"],
                               item["rgb"]) for s in range(10)]
    assert sum(changed) >= 8
    again = strong(dict(item), np.random.default_rng(4))
    assert torch.equal(again["rgb"], strong(dict(item), np.random.default_rng(4))["rgb"])
    assert torch.equal(again["depth"], item["depth"])


@pytest.mark.slow
def test_denoised_render_has_no_monte_carlo_noise() -> None:
    """A 4-spp render carries many grey levels of sampling noise on flat regions; after
    clamping and OIDN only the texture detail is left (a few levels at 160x120)."""
    from tode.synth import render
    from tode.synth import scene as scenes

    render.ensure_variant()
    spec = scenes.sample_scene(3, 1)
    view = scenes.sample_view(3, spec, 1)
    r = render.SceneRenderer(spec, 160, 120)
    _, _, instance, _ = r.ground_truth(view)
    radiance, albedo, normal = r.guided_colour(view, 4, 7)
    clean = render.denoise(radiance, albedo, normal, instance > 0)
    raw_noise = flat_noise(render.to_srgb8(radiance), width=160)
    clean_noise = flat_noise(render.to_srgb8(clean), width=160)
    assert raw_noise > 5.0
    assert clean_noise < 3.0 and clean_noise < raw_noise / 5, (raw_noise, clean_noise)
    assert np.array_equal(clean, render.denoise(radiance, albedo, normal, instance > 0))
    res = r.render(view, 2, 7)
    assert res.rgb.dtype == np.uint8 and res.radiance.dtype == np.float32
    assert np.array_equal(res.rgb, r.render(view, 2, 7).rgb)


def test_the_glass_pass_resamples_only_the_glass_box_and_keeps_its_structure() -> None:
    """``SceneRenderer.glass_pass``: the transparent objects' bounding box rendered again at
    GLASS_SPP samples per pixel (deterministically), the rest of the frame untouched, and
    inside the box far less sampling noise than the few-sample pass (the structure seen
    through the glass is what the denoiser then keeps)."""
    from tode.synth import render
    from tode.synth import scene as scenes

    render.ensure_variant()
    spec = scenes.sample_scene(3, 1)
    assert any(o.transparent for o in spec.objects)
    view = scenes.sample_view(3, spec, 1)
    r = render.SceneRenderer(spec, 96, 72)
    glass = r.ground_truth(view)[2] > 0
    radiance = r.guided_colour(view, 4, 7)[0]
    again = r.guided_colour(view, 4, 8)[0]
    out = r.glass_pass(view, radiance, glass, 4, 7)
    assert np.array_equal(out, r.glass_pass(view, radiance, glass, 4, 7))
    left, top, width, height = render._bounding_box(glass)
    box = np.zeros(glass.shape, bool)
    box[top:top + height, left:left + width] = True
    assert np.array_equal(out[~box], radiance[~box]) and not np.array_equal(out[box], radiance[box])
    # two independent passes differ by their sampling noise: at GLASS_SPP (128) it is
    # about sqrt(32) times smaller than at 4 spp
    noise_4 = float(np.median(np.abs(radiance[glass] - again[glass])))
    other = r.glass_pass(view, again, glass, 4, 8)
    assert float(np.median(np.abs(out[glass] - other[glass]))) < 0.4 * noise_4
    assert np.array_equal(r.glass_pass(view, radiance, glass, render.GLASS_SPP, 7), radiance)
    assert np.array_equal(r.glass_pass(view, radiance, np.zeros_like(glass), 4, 7), radiance)
