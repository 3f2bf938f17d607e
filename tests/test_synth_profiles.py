"""Tests of tode synth's sensor profiles: the specular-path renders, active stereo (d435 /
d415), time of flight (l515), the mix, and the dataset's per-profile splits."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from tode.synth import cli_synth, dataset, profiles, scene, sensor, shapes, stereo, tof
from tode.synth.scene import SceneSpec, View

W, H = 96, 72
#: a camera looking straight down at the table from 0.5 m (up vector +z is fine: the look
#: direction is not exactly vertical)
TOP_DOWN = View(origin=np.array([0.0, -0.02, 0.5]), target=np.array([0.0, 0.0, 0.0]))


def _plain_scene(objects: list) -> SceneSpec:
    return SceneSpec(index=0, split="train", objects=objects, table_texture=("noise", 1),
                     table_tile_m=0.5, table_shiny=False, wall_texture=("noise", 2),
                     wall_tile_m=1.0, lights=[scene.Light("area", (0, 0, 1.8), 0.6, 10.0)],
                     env_seed=0, env_strength=1.0)


def _thin_glass_box() -> scene.ObjectSpec:
    """A thin-walled glass box (8 cm) standing at the origin."""
    mesh = shapes.box(np.array([0.08, 0.08, 0.08])).transformed(np.eye(3), np.zeros(3))
    return scene.ObjectSpec("glass0", "box", True, {"type": "thindielectric", "ior": 1.5,
                                                    "tint": [1, 1, 1]}, mesh, (0.0, 0.0), 0)


@pytest.fixture(scope="module")
def glass_scene():
    from tode.synth import render

    r = render.SceneRenderer(_plain_scene([_thin_glass_box()]), W, H, specular=True)
    return r, r.render(TOP_DOWN, 4, 0)


@pytest.fixture(scope="module")
def plain_scene():
    from tode.synth import render

    r = render.SceneRenderer(_plain_scene([]), W, H, specular=True)
    return r, r.render(TOP_DOWN, 4, 0)


def _planar(points: np.ndarray, view: View) -> np.ndarray:
    T = view.world_to_camera()
    return points @ T[2, :3] + T[2, 3]


# ---------------------------------------------------------------- profiles
def test_profile_names_and_mix_draw() -> None:
    assert cli_synth.SENSOR_CHOICES == profiles.SENSOR_CHOICES
    assert profiles.profile_of_scene("l515", 0, 7) == "l515"
    with pytest.raises(ValueError, match="unknown sensor"):
        profiles.check_sensor("kinect")
    drawn = [profiles.profile_of_scene("mix", 0, s) for s in range(400)]
    assert drawn == [profiles.profile_of_scene("mix", 0, s) for s in range(400)]
    for name, weight in profiles.MIX_WEIGHTS.items():
        share = drawn.count(name) / len(drawn)
        assert abs(share - weight) < 0.07, (name, share, weight)
    # the draw does not disturb the scene's own content
    assert scene.sample_scene(0, 3).describe() == scene.sample_scene(0, 3).describe()


# ---------------------------------------------------------------- specular paths
def test_specular_hits_without_glass_are_the_first_surface(plain_scene) -> None:
    r, res = plain_scene
    hits = r.specular_hits(TOP_DOWN, W, H, seed=1)
    assert hits.hit.all()
    z = _planar(hits.position, TOP_DOWN)
    # one jittered ray per pixel against the pixel-centre GT on a plane seen at 0.5 m
    assert np.median(np.abs(z - res.depth)) < 2e-3
    assert np.allclose(hits.position[..., 2], 0.0, atol=1e-4)  # the table, z = 0
    assert np.allclose(hits.normal[..., 2], 1.0, atol=1e-3)
    expected = np.round(0.55 * 64) / 64  # the table's infrared albedo, as coded
    assert np.allclose(hits.albedo, expected)


def test_specular_hits_pass_through_thin_glass(glass_scene) -> None:
    r, res = glass_scene
    glass = res.instance > 0
    assert glass.sum() > 100
    hits = r.specular_hits(TOP_DOWN, W, H, seed=1)
    behind = hits.hit & glass
    # most rays refract through both walls and reach the table under the box
    assert behind.sum() > 0.8 * glass.sum()
    assert np.median(np.abs(hits.position[behind][:, 2])) < 1e-3


def test_projector_light_reaches_behind_the_glass(glass_scene, plain_scene) -> None:
    """The Mitsuba pitfall of sensors.md: dots must reach the table under the glass
    (attenuated by the glass transmission only), not leave a projector shadow."""
    p = profiles.PROFILES["d435"]
    dots = []
    for r, _ in (glass_scene, plain_scene):
        proj = stereo.Projector(r, TOP_DOWN, W * 2, p, np.random.default_rng(0))
        hits = r.specular_hits(TOP_DOWN, W, H, seed=1)
        dots.append(proj.irradiance(hits.position, hits.normal))
    under = glass_scene[1].instance > 0
    inner = under & np.roll(under, 3, 0) & np.roll(under, -3, 0) & np.roll(under, 3, 1) \
        & np.roll(under, -3, 1)
    ratio = dots[0][inner].mean() / dots[1][inner].mean()
    assert ratio == pytest.approx(p.glass_transmission, rel=0.1)


# ---------------------------------------------------------------- active stereo
def test_stereo_on_the_table_reads_its_depth(plain_scene) -> None:
    r, res = plain_scene
    p = profiles.PROFILES["d435"]
    raw = stereo.simulate_stereo(r, TOP_DOWN, res.radiance, W, H, p, 5,
                                 np.random.default_rng(2))
    again = stereo.simulate_stereo(r, TOP_DOWN, res.radiance, W, H, p, 5,
                                   np.random.default_rng(2))
    assert np.array_equal(raw, again)  # deterministic per seed
    valid = raw > 0
    assert valid.mean() > 0.9
    assert np.median(np.abs(raw[valid] - res.depth[valid])) < 0.01
    mm = raw[valid] * 1000
    assert np.allclose(mm, np.round(mm), atol=1e-3)


def test_stereo_reads_the_table_through_thin_glass(glass_scene) -> None:
    """A thin-walled glass object: the pair matches the surface behind it (sensors.md)."""
    r, res = glass_scene
    raw = stereo.simulate_stereo(r, TOP_DOWN, res.radiance, W, H, profiles.PROFILES["d435"],
                                 5, np.random.default_rng(2))
    glass = res.instance > 0
    read = glass & (raw > 0)
    assert read.sum() > 0.5 * glass.sum()
    near_behind = np.abs(raw[read] - res.depth_behind[read]) < 0.015
    assert near_behind.mean() > 0.8


def test_d415_leaves_the_colour_views_edges_empty(plain_scene) -> None:
    r, res = plain_scene
    p = profiles.PROFILES["d415"]
    raw = stereo.simulate_stereo(r, TOP_DOWN, res.radiance, W, H, p, 5,
                                 np.random.default_rng(2))
    f = scene.intrinsics(W, H)[0, 0]
    half = f * np.tan(np.radians(p.depth_fov_deg) / 2)
    outside = np.abs(np.arange(W) - (W - 1) / 2) > half
    assert outside.any() and not raw[:, outside].any()


# ---------------------------------------------------------------- time of flight
def test_tof_reads_behind_the_glass_with_few_holes(glass_scene) -> None:
    r, res = glass_scene
    p = profiles.PROFILES["l515"]
    raw = tof.simulate_tof(r, TOP_DOWN, res.instance, W, H, p, 5, np.random.default_rng(3))
    assert np.array_equal(raw, tof.simulate_tof(r, TOP_DOWN, res.instance, W, H, p, 5,
                                                 np.random.default_rng(3)))
    glass = res.instance > 0
    assert (raw[glass] > 0).mean() > 0.85
    read = glass & (raw > 0)
    assert np.median(raw[read] - res.depth[read]) > 0.05  # the table, 8 cm below the lid
    assert np.median(np.abs(raw[read] - res.depth_behind[read])) < 0.01
    opaque = ~glass & (raw > 0)
    assert np.median(np.abs(raw[opaque] - res.depth[opaque])) < 0.003


def test_tof_mixed_pixels_at_depth_edges() -> None:
    """An opaque block on the table: pixels on its outline read between its top and the
    table (the intensity-weighted mean of their beams), as a real lidar's do."""
    from tode.synth import render

    yaw = np.radians(30.0)  # edges across the pixel grid, not along it
    rotation = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0],
                         [0, 0, 1]])
    mesh = shapes.box(np.array([0.1, 0.1, 0.15])).transformed(rotation, np.zeros(3))
    block = scene.ObjectSpec("block0", "box", False, {"type": "diffuse",
                                                      "colour": [0.6, 0.6, 0.6]}, mesh,
                             (0.0, 0.0), 0)
    r = render.SceneRenderer(_plain_scene([block]), W, H, specular=True)
    res = r.render(TOP_DOWN, 1, 0)
    p = dataclasses.replace(profiles.PROFILES["l515"], supersample=4, noise_m=0.0,
                            noise_per_m=0.0)
    raw = tof.simulate_tof(r, TOP_DOWN, res.instance, W, H, p, 5, np.random.default_rng(3))
    top, table = 0.35, 0.5
    between = (raw > top + 0.02) & (raw < table - 0.02)
    assert between.sum() >= 20


# ---------------------------------------------------------------- the dataset
@pytest.fixture(scope="module")
def mixed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mix") / "m"
    dataset.render_dataset(out, frames=16, width=W, height=H, spp=2, seed=1,
                           views_per_scene=2, sensor="mix", progress=False)
    return out


def test_mix_dataset_records_profiles_and_splits(mixed: Path) -> None:
    meta = json.loads((mixed / "metadata.json").read_text())
    per_scene = {int(p.parent.name[5:]): json.loads(p.read_text())["sensor"]
                 for p in mixed.glob("scene*/metadata.json")}
    for scene_id, profile in per_scene.items():
        assert profile == profiles.profile_of_scene("mix", 1, scene_id - 1)
    assert sorted(meta["fit"] + meta["val"]) == meta["train"]
    assert not set(meta["val"]) & set(meta["test"])
    for key, ids in meta.items():
        for split in ("fit", "val", "test_known", "test_novel"):
            if key.startswith(split + "_"):
                profile = key[len(split) + 1:]
                assert all(per_scene[i] == profile for i in ids)
                assert set(ids) <= set(meta[split])
    assert meta["generator"]["sensor"]["profile"] == "mix"
    frame = json.loads(next(mixed.glob("scene1/0/frame.json")).read_text())
    assert frame["sensor"] == per_scene[1]


def test_mix_statistics_per_profile_in_documented_ranges(mixed: Path) -> None:
    stats = sensor.dataset_statistics(str(mixed))
    assert set(stats) <= set(profiles.PROFILES)
    for name, values in stats.items():
        for key, (lo, hi) in profiles.SIMULATED_RANGES[name].items():
            assert lo <= values[key] <= hi, (name, key, values[key], lo, hi)


def test_unknown_sensor_is_refused(tmp_path: Path) -> None:
    from tode.errors import InputError

    with pytest.raises(InputError, match="unknown sensor"):
        dataset.render_dataset(tmp_path / "x", frames=1, width=W, height=H, spp=1,
                               sensor="kinect", progress=False)
    assert not (tmp_path / "x").exists()
