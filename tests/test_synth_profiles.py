"""Tests of tode synth's sensor profiles: the specular-path renders, active stereo (d435 /
d415), time of flight (l515), the mix, and the dataset's per-profile splits."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tode.synth import cli_synth, dataset, profiles, scene, sensor, shapes, stereo, tof
from tode.synth.scene import SceneSpec, View

W, H = 96, 72
#: a camera looking straight down at the table from 0.5 m (up vector +z is fine: the look
#: direction is not exactly vertical)
TOP_DOWN = View(origin=np.array([0.0, -0.02, 0.5]), target=np.array([0.0, 0.0, 0.0]))


def _plain_scene(objects: list) -> SceneSpec:
    return SceneSpec(index=0, split="train", objects=objects, table_texture=("stone", 1),
                     table_tile_m=0.5, table_shiny=False, wall_texture=("painted", 2),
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


def _clean(p: stereo.StereoParams, **failure_modes: tuple[float, float]
           ) -> stereo.StereoParams:
    """``p`` with clean, smooth glass and permissive thresholds (no per-scene failure
    modes, no glass states), except the ``failure_modes`` given."""
    clean = {"haze_gap_m": (1e3, 1e3), "roughness": (0.0, 0.0), "surface_scatter": (0.0, 0.0),
             "glint_level": (0.0, 0.0), "texture_threshold": (0.0, 0.0),
             "score_threshold": (0.0, 0.0), "uniqueness_range": (10.0, 10.0),
             "glass_states": ()}
    return dataclasses.replace(p, **{**clean, **failure_modes})


# ---------------------------------------------------------------- profiles
def test_profile_names_and_mix_draw() -> None:
    assert profiles.SENSOR_CHOICES == ("d435", "d415", "l515", "heuristic", "mix")
    assert set(profiles.PROFILES) == set(profiles.MIX_WEIGHTS) == set(profiles.REGISTRY)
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
    raw = stereo.simulate_stereo(r, TOP_DOWN, res.radiance, W, H,
                                 _clean(profiles.PROFILES["d435"]), 5, np.random.default_rng(2))
    glass = res.instance > 0
    read = glass & (raw > 0)
    assert read.sum() > 0.5 * glass.sum()
    near_behind = np.abs(raw[read] - res.depth_behind[read]) < 0.015
    assert near_behind.mean() > 0.8


def test_stereo_frosted_glass_leaves_holes_and_dirt_reads_the_glass(glass_scene) -> None:
    """The per-scene failure modes: glass that scatters what lies behind it (haze within
    1 cm, view-dependent roughness) is not matched there; dirt on the glass that scatters
    the dots back is matched at the glass's own depth (its lid, 8 cm above the table)."""
    r, res = glass_scene
    glass = res.instance > 0
    p = profiles.PROFILES["d435"]
    frosted = stereo.simulate_stereo(r, TOP_DOWN, res.radiance, W, H,
                                     _clean(p, haze_gap_m=(0.01, 0.01), roughness=(2.0, 2.0),
                                            score_threshold=(0.3, 0.3)),
                                     5, np.random.default_rng(2))
    assert (frosted[glass] == 0).mean() > 0.4  # clean glass: none (the test above)
    dirty = stereo.simulate_stereo(r, TOP_DOWN, res.radiance, W, H,
                                   _clean(p, haze_gap_m=(0.01, 0.01), roughness=(2.0, 2.0),
                                          surface_scatter=(0.5, 0.5)),
                                   5, np.random.default_rng(2))
    read = glass & (dirty > 0)
    assert read.sum() > 0.5 * glass.sum()
    assert (np.abs(dirty[read] - res.depth[read]) < 0.01).mean() > 0.3  # clean glass: 0


def test_stereo_opaque_error_is_the_native_cameras(plain_scene) -> None:
    """Matches that found the table take its depth with the native D435's sub-pixel noise
    (real frames: 1-2 mm median at 0.5 m), not the coarse pair's 1/16-pixel steps."""
    r, res = plain_scene
    p = _clean(profiles.PROFILES["d435"])
    errors = []
    for subpixel in ((0.2, 0.2), (0.0, 0.0)):
        raw = stereo.simulate_stereo(r, TOP_DOWN, res.radiance, W, H,
                                     dataclasses.replace(p, subpixel_px=subpixel), 5,
                                     np.random.default_rng(2))
        valid = raw > 0
        assert valid.mean() > 0.9
        errors.append(np.median(np.abs(raw[valid] - res.depth[valid])))
    native, coarse = errors
    assert native <= 0.0015 < 2 * native < coarse


def test_stereo_glass_states_are_drawn_per_scene_by_their_shares() -> None:
    """A scene's glass state replaces only the ranges it names; its other failure modes
    are what the profile's own ranges give (so a scene outside every state draws exactly
    what a profile without states draws), and the states come up at their shares."""
    p = profiles.PROFILES["d435"]
    assert p.glass_states and sum(s.probability for s in p.glass_states) < 1
    assert stereo.glass_state(p, 0.0) is p.glass_states[0]
    assert stereo.glass_state(p, 0.999) is None
    plain = dataclasses.replace(p, glass_states=())
    counts: dict[str, int] = {}
    n = 3000
    for i in range(n):
        c = stereo.draw_conditions(p, np.random.default_rng(i))
        base = stereo.draw_conditions(plain, np.random.default_rng(i))
        rng = np.random.default_rng(i)
        assert stereo.draw_base_conditions(p, rng) == base
        state = stereo.glass_state(p, float(rng.random()))
        name = "none" if state is None else state.name
        counts[name] = counts.get(name, 0) + 1
        for key in ("haze_gap_m", "roughness", "surface_scatter", "glint_level",
                    "score_threshold"):
            bounds = None if state is None else getattr(state, key)
            if bounds is None:
                assert getattr(c, key) == getattr(base, key), (name, key)
            else:
                assert bounds[0] <= getattr(c, key) <= bounds[1], (name, key)
        assert (c.texture_threshold, c.uniqueness, c.subpixel_px) == (
            base.texture_threshold, base.uniqueness, base.subpixel_px)
    for state in p.glass_states:
        assert abs(counts[state.name] / n - state.probability) < 0.03, (state.name, counts)


def test_d415_reads_to_the_colour_views_right_edge(plain_scene) -> None:
    """The D415's imagers see the whole colour view (the real capture has depth up to its
    right edge): only its left band is empty, no edge is cut by a depth field of view;
    a profile that sets ``depth_fov_deg`` loses the columns outside it on both sides."""
    r, res = plain_scene
    p = profiles.PROFILES["d415"]
    assert p.depth_fov_deg is None
    raw = stereo.simulate_stereo(r, TOP_DOWN, res.radiance, W, H, p, 5,
                                 np.random.default_rng(2))
    assert (raw[:, -2:] > 0).mean() > 0.5
    cut = dataclasses.replace(p, depth_fov_deg=60.0)
    raw = stereo.simulate_stereo(r, TOP_DOWN, res.radiance, W, H, cut, 5,
                                 np.random.default_rng(2))
    f = scene.intrinsics(W, H)[0, 0]
    half = f * np.tan(np.radians(60.0) / 2)
    outside = np.abs(np.arange(W) - (W - 1) / 2) > half
    assert outside[-1] and not raw[:, outside].any()
    assert (raw[:, ~outside][:, -2:] > 0).mean() > 0.5


def test_d415_stream_resolution_sets_its_nearest_depth_and_left_band(plain_scene) -> None:
    """A D4xx searches 126 disparities at any resolution: the D415's nearest depth is its
    focal length at the stream's width (65-degree depth FOV) times the 55 mm baseline over
    126 (0.44 m at 1280 px, 0.22 m at 640), one stream width drawn per scene after every
    other condition (so those stay what a profile without the choice draws), and the band
    without a match on the left is a tenth of the width at 1280 px, a fifth at 640."""
    p = profiles.PROFILES["d415"]
    expected = [(width / 2) / np.tan(np.radians(32.5)) * 0.055 / 126 for width in (1280, 848, 640)]
    np.testing.assert_allclose(p.stream_min_range_m, expected, rtol=1e-12)
    assert expected[0] == pytest.approx(0.4385, abs=1e-4)
    plain = dataclasses.replace(p, stream_min_range_m=())
    drawn = set()
    for i in range(60):
        c = stereo.draw_conditions(p, np.random.default_rng(i))
        assert dataclasses.replace(c, min_range_m=None) == stereo.draw_conditions(
            plain, np.random.default_rng(i))
        drawn.add(c.min_range_m)
    assert drawn == set(p.stream_min_range_m)
    assert stereo.draw_conditions(profiles.PROFILES["d435"],
                                  np.random.default_rng(0)).min_range_m is None
    r, res = plain_scene
    bands = []
    for nearest in (expected[0], expected[2]):
        one = dataclasses.replace(p, stream_min_range_m=(nearest,))
        raw = stereo.simulate_stereo(r, TOP_DOWN, res.radiance, W, H, one, 5,
                                     np.random.default_rng(2))
        bands.append(int(np.argmax((raw > 0).mean(axis=0) > 0.5)))  # first column read
    # the band is StereoSGBM's disparity count (a multiple of 16, at the infrared's
    # resolution) in frame pixels: at 320 px wide a tenth and a fifth of the width; at this
    # test's 96 px the rounding to 16 widens both
    fx_ir = scene.intrinsics(W * p.ir_scale, H * p.ir_scale)[0, 0]
    for band, nearest in zip(bands, (expected[0], expected[2]), strict=True):
        count = np.ceil(fx_ir * 0.055 / nearest / 16) * 16
        assert abs(band - count / p.ir_scale) <= 1, (band, count)
    assert bands[0] < bands[1]
    fx_320 = scene.intrinsics(640, 480)[0, 0]
    assert [np.ceil(fx_320 * 0.055 / m / 16) * 16 / 640 for m in expected] == [0.1, 0.15, 0.2]


# ---------------------------------------------------------------- time of flight
def test_tof_reads_behind_the_glass_with_few_holes(glass_scene) -> None:
    r, res = glass_scene
    p = dataclasses.replace(profiles.PROFILES["l515"], glass_return=(0.0, 0.0))
    raw = tof.simulate_tof(r, TOP_DOWN, res.instance, res.depth, W, H, p, 5,
                           np.random.default_rng(3))
    assert np.array_equal(raw, tof.simulate_tof(r, TOP_DOWN, res.instance, res.depth, W, H, p,
                                                 5, np.random.default_rng(3)))
    glass = res.instance > 0
    assert (raw[glass] > 0).mean() > 0.85
    read = glass & (raw > 0)
    assert np.median(raw[read] - res.depth[read]) > 0.05  # the table, 8 cm below the lid
    assert np.median(np.abs(raw[read] - res.depth_behind[read])) < 0.01
    opaque = ~glass & (raw > 0)
    assert np.median(np.abs(raw[opaque] - res.depth[opaque])) < 0.003


def test_tof_glass_return_mixes_the_glass_and_the_surface_behind(glass_scene) -> None:
    """With the glass surface's own return as strong as the table's, readings on the glass
    land between its lid and the table 8 cm below (sensors.md: real L515 glass pixels are
    a median 3-5 cm off), and the stronger the return the nearer the glass."""
    r, res = glass_scene
    glass = res.instance > 0
    medians = []
    for level in (0.1, 0.5):
        p = dataclasses.replace(profiles.PROFILES["l515"], glass_return=(level, level),
                                noise_m=0.0, noise_per_m=0.0)
        raw = tof.simulate_tof(r, TOP_DOWN, res.instance, res.depth, W, H, p, 5,
                               np.random.default_rng(3))
        read = glass & (raw > 0)
        assert read.sum() > 0.85 * glass.sum()
        off = raw[read] - res.depth[read]
        gap = res.depth_behind[read] - res.depth[read]
        assert (np.median(off) > 0.01) and (np.median(gap - off) > 0.01)
        medians.append(np.median(off))
    assert medians[1] < medians[0]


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
    raw = tof.simulate_tof(r, TOP_DOWN, res.instance, res.depth, W, H, p, 5,
                           np.random.default_rng(3))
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
            assert lo <= values.pooled[key] <= hi, (name, key, values.pooled[key], lo, hi)
        for key, spread in values.spread.items():  # per-frame percentiles, in order
            if np.isfinite(spread).all():
                assert spread == tuple(sorted(spread)), (name, key, spread)
    assert sum(v.frames for v in stats.values()) == 16
    near = sensor.dataset_statistics(str(mixed), distance_m=(0.0, 0.6))
    assert 0 < sum(v.frames for v in near.values()) < 16  # frame.json's camera distance


def test_a_registered_profile_is_everywhere(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    """One register_profile call makes a camera available to ``tode synth --sensor``, to
    ``mix``, to ``tode synth stats`` (with its real ranges) and to describe."""
    monkeypatch.setattr(profiles, "REGISTRY", dict(profiles.REGISTRY))

    @dataclasses.dataclass(frozen=True)
    class IdealParams:
        offset_m: float = 0.002

        def to_dict(self) -> dict:
            return dataclasses.asdict(self)

    def ideal(p: IdealParams, renderer: Any, view: View, res: Any, K: np.ndarray, seed: int,
              rng: np.random.Generator) -> np.ndarray:
        return np.where(res.instance > 0, 0.0, res.depth + p.offset_m).astype(np.float32)

    profiles.register_profile(profiles.CameraProfile(
        "ideal", "a perfect camera that never reads glass", IdealParams(), ideal,
        mix_weight=1000.0, real_name="nothing real",
        real_ranges={"mask_missing": (0.99, 1.0)}))
    with pytest.raises(ValueError, match="already registered"):
        profiles.register_profile(profiles.REGISTRY["ideal"])
    assert "ideal" in profiles.SENSOR_CHOICES and "ideal" in profiles.PROFILES
    assert profiles.describe("ideal") == {"profile": "ideal",
                                          "profiles": {"ideal": {"offset_m": 0.002}}}
    assert "ideal" in profiles.describe("mix")["profiles"]
    assert profiles.MIX_WEIGHTS["ideal"] == 1000.0
    drawn = {profiles.profile_of_scene("mix", 0, i) for i in range(20)}
    assert "ideal" in drawn
    out = tmp_path / "ideal"
    assert cli_synth.main(["--out", str(out), "--total-frames", "2", "--size", "32x24",
                           "--spp", "1", "--views", "1", "--sensor", "ideal",
                           "--no-progress"]) == 0
    frame = json.loads(next(out.glob("scene*/0/frame.json")).read_text())
    assert frame["sensor"] == "ideal"
    stats = sensor.dataset_statistics(str(out))
    assert stats["ideal"].pooled["outside_median_abs_err_m"] == pytest.approx(0.002)
    capsys.readouterr()
    assert cli_synth.main(["stats", str(out), "--grasping"]) == 0
    printed = capsys.readouterr().out
    assert "sensor profile ideal" in printed and "nothing real" in printed
    assert "p10" in printed and "p90" in printed


def test_unknown_sensor_is_refused(tmp_path: Path) -> None:
    from tode.errors import InputError

    with pytest.raises(InputError, match="unknown sensor"):
        dataset.render_dataset(tmp_path / "x", frames=1, width=W, height=H, spp=1,
                               sensor="kinect", progress=False)
    assert not (tmp_path / "x").exists()
