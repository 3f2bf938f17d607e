"""Tests of the synthetic data generator (tode.synth): tiny renders, a few frames."""

from __future__ import annotations

import errno
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from test_synth_content import _closed_and_outward

from tode import viz
from tode.cli import main as tode_main
from tode.errors import InputError
from tode.synth import dataset, scene, sensor, shapes, textures
from tode.synth.scene import SceneSpec, View

W, H, SPP = 64, 48, 4


def _read(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert img is not None, path
    return img


def _frame_arrays(root: Path) -> dict[str, np.ndarray]:
    return {str(p.relative_to(root)): _read(p) for p in sorted(root.glob("scene*/*/*.png"))}


@pytest.fixture(scope="module")
def ds(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Six frames, two views per scene, one worker."""
    out = tmp_path_factory.mktemp("synth") / "a"
    summary = dataset.render_dataset(out, frames=6, width=W, height=H, spp=SPP, seed=3,
                                     views_per_scene=2, progress=False)
    assert summary["frames_rendered"] == 6 and summary["frames_skipped"] == 0
    return out


# ---------------------------------------------------------------- shapes and textures
@pytest.mark.parametrize("family", shapes.ALL_FAMILIES)
def test_meshes_are_closed_and_outward(family: str) -> None:
    mesh = shapes.make_family(family, np.random.default_rng(1))
    # closed and consistently oriented (every directed edge has its reverse exactly once),
    # with a positive volume
    assert _closed_and_outward(mesh)
    assert mesh.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-6)


def test_lathe_volume_matches_polygon_formula() -> None:
    r, h, n = 0.05, 0.1, 32
    mesh = shapes.lathe(np.array([(0, 0), (r, 0), (r, h), (0, h)]), segments=n)
    prism = 0.5 * n * np.sin(2 * np.pi / n) * r ** 2 * h  # area of the n-gon times height
    assert mesh.signed_volume() == pytest.approx(prism, rel=1e-5)


def test_vessels_have_real_wall_thickness() -> None:
    outer = np.array([(0.04, 0.0), (0.04, 0.1)])
    wall, bottom = 0.003, 0.006
    mesh = shapes.lathe(shapes.hollow_profile(outer, wall, bottom))
    solid = np.pi * 0.04 ** 2 * 0.1
    glass = solid - np.pi * (0.04 - wall) ** 2 * (0.1 - bottom)
    # rounded corners and the 48-gon change the volume by a few percent only
    assert mesh.signed_volume() == pytest.approx(glass, rel=0.08)


def test_textures_deterministic_and_in_range() -> None:
    for kind in textures.TEXTURE_KINDS:
        a = textures.make_texture(kind, 5, size=64)
        assert a.shape == (64, 64, 3) and a.dtype == np.float32
        assert a.min() >= 0.0 and a.max() <= 1.0 and a.std() > 0.005
        assert np.array_equal(a, textures.make_texture(kind, 5, size=64))
    assert textures.to_linear(np.array([0.0, 1.0, 0.5]))[2] == pytest.approx(0.21404, abs=1e-4)


# ---------------------------------------------------------------- scenes
def test_splits_and_families() -> None:
    seen = set()
    for s in range(15):
        spec = scene.sample_scene(0, s)
        assert spec.split == scene.SPLIT_PATTERN[s % 5]
        glass = [o.family for o in spec.objects if o.transparent and o.part_of is None]
        assert glass or spec.split != "test_novel"  # some scenes hold no glass (issue #31)
        if spec.split == "test_novel":
            assert glass[0] in shapes.NOVEL_FAMILIES
        else:
            assert set(glass) <= set(shapes.KNOWN_FAMILIES)
        for o in spec.objects:
            if o.transparent:
                assert scene.materials.IOR_RANGE[0] <= o.material["ior"] <= 1.6
        seen.add(spec.split)
    assert seen == set(scene.SPLITS)
    assert scene.sample_scene(0, 4).describe() == scene.sample_scene(0, 4).describe()


def test_views_in_range() -> None:
    spec = scene.sample_scene(1, 0)
    for k in range(20):
        v = scene.sample_view(1, spec, k)
        d = v.origin - v.target
        dist = np.linalg.norm(d)
        elev = np.degrees(np.arcsin(d[2] / dist))
        lo, hi = scene.CAMERA_DISTANCE
        assert lo <= dist <= hi and 20 <= elev <= 88
        T = v.world_to_camera()
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
        assert np.allclose(T[:3, :3] @ (v.target - v.origin) / dist, [0, 0, 1])


# ---------------------------------------------------------------- rendering geometry
def _plain_scene(objects: list) -> SceneSpec:
    return SceneSpec(index=0, split="train", objects=objects, table_texture=("stone", 1),
                     table_tile_m=0.5, table_shiny=False, wall_texture=("stone", 2),
                     wall_tile_m=1.0, lights=[scene.Light("area", (0, 0, 1.8), 0.6, 10.0)],
                     env_seed=0, env_strength=1.0)


def _backproject(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    v, u = np.mgrid[0:depth.shape[0], 0:depth.shape[1]]
    return np.stack([(u - K[0, 2]) * depth / K[0, 0], (v - K[1, 2]) * depth / K[1, 1], depth], -1)


def test_gt_depth_of_table_plane_backprojects_onto_it(tmp_path: Path) -> None:
    from tode.synth import render

    view = View(origin=np.array([0.3, -0.4, 0.6]), target=np.array([0.0, 0.0, 0.0]))
    res = render.SceneRenderer(_plain_scene([]), W, H).render(view, 1, 0)
    K = scene.intrinsics(W, H)
    cam_to_world = np.linalg.inv(view.world_to_camera())
    pts = _backproject(res.depth.astype(np.float64), K) @ cam_to_world[:3, :3].T
    pts += cam_to_world[:3, 3]
    # every pixel sees the table (z = 0) at this steep angle
    assert np.abs(pts[..., 2]).max() < 1e-4
    # and the PNG written by the dataset code round-trips in millimetres
    path = tmp_path / "d.png"
    cv2.imwrite(str(path), dataset.depth_to_png(res.depth))
    assert np.abs(_read(path) / 1000.0 - res.depth).max() <= 0.0005 + 1e-6
    # normals of the table point up (world +z) and towards the camera (negative z)
    n_world = res.normals @ cam_to_world[:3, :3].T
    assert np.allclose(n_world, [0, 0, 1], atol=1e-4)


def test_ground_truth_equals_mitsubas_aov_integrator() -> None:
    """The emitter-based GT gives the aov integrator's position, shading normal and shape on
    every pixel that sees a surface; pixels that see the open sky get depth 0 (invalid)."""
    from tode.synth import render

    mi = render.ensure_variant()
    aov = mi.load_dict({"type": "aov", "aovs": "pp:position,nn:sh_normal,si:shape_index"})
    spec = scene.sample_scene(5, 0)
    renderer = render.SceneRenderer(spec, W, H)
    glass = [o.name for o in spec.objects if o.transparent]
    shiny = [o.name for o in spec.objects
             if not o.transparent and o.material["type"] in render.materials.SHINY_KINDS]
    ids = [shape.id() for shape in renderer.scene.shapes()]
    instance_of = np.array([0] + [glass.index(i) + 1 if i in glass else 0 for i in ids])
    shiny_of = np.array([False] + [i in shiny for i in ids])
    seen = 0
    for k in range(3):
        view = scene.sample_view(5, spec, k)
        sensor_ = render._sensor(mi, view, W, H, gt=True, spp=1, seed=0)
        out = np.array(mi.render(renderer.scene, sensor=sensor_, integrator=aov, spp=1))
        T = view.world_to_camera()
        index = np.round(out[..., 6]).astype(int)
        hit = index > 0
        depth, normals, instance, is_shiny = renderer.ground_truth(view)
        expected_depth = out[..., :3].astype(np.float64) @ T[2, :3] + T[2, 3]
        expected_normals = out[..., 3:6].astype(np.float64) @ T[:3, :3].T
        expected_normals /= np.linalg.norm(expected_normals, axis=-1, keepdims=True).clip(1e-12)
        np.testing.assert_allclose(depth[hit], expected_depth[hit], atol=1e-4)
        np.testing.assert_allclose(normals[hit], expected_normals[hit], atol=1e-3)
        np.testing.assert_array_equal(instance, instance_of[index])
        np.testing.assert_array_equal(is_shiny, shiny_of[index])
        assert np.all(depth[~hit] == 0)
        seen += int((instance > 0).sum())
    assert seen > 0  # the views do see transparent objects


def test_mask_lands_where_the_object_projects() -> None:
    from tode.synth import render

    mesh = shapes.box(np.array([0.06, 0.06, 0.06])).transformed(np.eye(3),
                                                                np.array([0.1, 0.05, 0.0]))
    glass = scene.ObjectSpec("glass0", "box", True, {"type": "dielectric", "ior": 1.5,
                                                     "tint": [1, 1, 1]}, mesh, (0.1, 0.05), 0)
    view = View(origin=np.array([0.0, -0.5, 0.5]), target=np.array([0.0, 0.0, 0.0]))
    res = render.SceneRenderer(_plain_scene([glass]), W, H).render(view, 1, 0)
    K = scene.intrinsics(W, H)
    centre = view.world_to_camera() @ np.array([0.1, 0.05, 0.03, 1.0])
    u, v = K[0, 0] * centre[0] / centre[2] + K[0, 2], K[1, 1] * centre[1] / centre[2] + K[1, 2]
    mask = res.instance > 0
    rows, cols = np.nonzero(mask)
    assert mask[round(v), round(u)]
    assert abs(cols.mean() - u) < 2.0 and abs(rows.mean() - v) < 2.0
    # the object sits right of the image centre (world +x is the camera's right here)
    assert cols.mean() > W / 2
    # the background render sees through it: the table behind is deeper than the glass
    assert np.all(res.depth_behind[mask] > res.depth[mask])
    assert np.allclose(res.depth_behind[~mask], res.depth[~mask])


# ---------------------------------------------------------------- sensor model
def test_stereo_shadow_width_matches_disparity() -> None:
    depth = np.full((4, 200), 1.0)
    depth[:, 100:140] = 0.5
    fx, b = 300.0, 0.05
    shadow = sensor.stereo_shadow(depth, fx, b)
    expected = fx * b * (1 / 0.5 - 1 / 1.0)  # 15 pixels left of the near strip
    cols = np.nonzero(shadow[0])[0]
    assert cols.max() == 99 and abs(len(cols) - expected) <= 1
    assert not sensor.stereo_shadow(np.full((4, 200), 1.0), fx, b).any()


def test_sensor_on_a_plane_noise_and_quantisation() -> None:
    h, w = 120, 160
    depth = np.full((h, w), 0.7, np.float32)
    normals = np.zeros((h, w, 3), np.float32)
    normals[..., 2] = -1
    rgb = np.full((h, w, 3), 128, np.uint8)
    p = sensor.SensorParams(blob_holes=(0.0, 0.0))
    args = (depth, depth, np.zeros((h, w), np.int16), normals, rgb, np.zeros((h, w), bool), 200.0)
    raw = sensor.simulate(*args, np.random.default_rng(0), p)
    assert np.array_equal(raw, sensor.simulate(*args, np.random.default_rng(0), p))
    valid = raw > 0
    assert valid.mean() > 0.99
    mm = raw[valid] * 1000
    assert np.allclose(mm, np.round(mm), atol=1e-3)
    err = np.abs(raw[valid] - 0.7)
    sigma = 0.7 ** 2 * p.subpixel / (p.native_focal_px * p.baseline_m)
    total = np.hypot(sigma, p.waviness_m_per_m * 0.7)
    assert np.median(err) == pytest.approx(0.674 * total, rel=0.35)


def test_statistics_of_rendered_frames_match_real_d435(ds: Path) -> None:
    raws, gts, masks = [], [], []
    for f in sorted(ds.glob("scene*/*/depth1.png")):
        raws.append(_read(f) / 1000.0)
        gts.append(_read(f.with_name("depth1-gt.png")) / 1000.0)
        masks.append(_read(f.with_name("depth1-gt-mask.png")) > 0)
    more = ds.parent / "stats"
    dataset.render_dataset(more, frames=8, width=96, height=72, spp=2, seed=11,
                           views_per_scene=2, progress=False)
    for f in sorted(more.glob("scene*/*/depth1.png")):
        raws.append(_read(f) / 1000.0)
        gts.append(_read(f.with_name("depth1-gt.png")) / 1000.0)
        masks.append(_read(f.with_name("depth1-gt-mask.png")) > 0)
    stats = sensor.depth_statistics(np.concatenate([r.ravel() for r in raws]),
                                    np.concatenate([g.ravel() for g in gts]),
                                    np.concatenate([m.ravel() for m in masks]))
    for key, (lo, hi) in sensor.REAL_D435_RANGES.items():
        assert lo <= stats[key] <= hi, (key, stats[key], lo, hi)
    assert stats["mask_front"] < 0.02


def test_depth_statistics_hand_case() -> None:
    gt = np.array([1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0])
    raw = np.array([0.0, 1.005, 1.2, 0.95, 2.001, 0.0, 2.003, 2.010])
    mask = np.array([1, 1, 1, 1, 0, 0, 0, 0], bool)
    s = sensor.depth_statistics(raw, gt, mask)
    assert s["mask_missing"] == 0.25 and s["mask_close"] == 0.25
    assert s["mask_behind"] == 0.25 and s["mask_front"] == 0.25
    assert s["outside_holes"] == 0.25
    assert s["outside_median_abs_err_m"] == pytest.approx(0.003)


# ---------------------------------------------------------------- dataset layout
def test_layout_matches_transcg(ds: Path) -> None:
    root = json.loads((ds / "metadata.json").read_text())
    assert root["total_scenes"] == 3 and root["perspective_num"] == 2
    assert root["train"] == [1, 3] and root["test_known"] == [2] and root["test"] == [2]
    assert root["train_samples"] == 4 and root["test_samples"] == 2
    assert root["generator"]["seed"] == 3 and root["generator"]["sensor"]["baseline_m"] == 0.05
    K = np.load(ds / dataset.INTRINSICS_FILE)
    assert np.allclose(K, [[W / 2 / np.tan(np.radians(69.4) / 2), 0, (W - 1) / 2],
                           [0, W / 2 / np.tan(np.radians(69.4) / 2), (H - 1) / 2], [0, 0, 1]])
    meta = json.loads((ds / "scene2" / "metadata.json").read_text())
    assert meta["split"] == "test" and meta["D435_valid_perspective_list"] == [0, 1]
    assert meta["L515_valid_perspective_list"] == [] and meta["type"] in ("cluttered", "isolated")
    assert all(o["family"] in shapes.ALL_FAMILIES + shapes.HARD_NEGATIVE_FAMILIES
               or "part_of" in o for o in meta["objects"])
    frame = ds / "scene1" / "1"
    rgb, raw = _read(frame / "rgb1.png"), _read(frame / "depth1.png")
    gt = _read(frame / "depth1-gt.png")
    mask, sn = _read(frame / "depth1-gt-mask.png"), _read(frame / "depth1-gt-sn.png")
    assert rgb.shape == (H, W, 3) and rgb.dtype == np.uint8
    assert raw.dtype == gt.dtype == np.uint16 and raw.shape == gt.shape == (H, W)
    assert gt.min() > 0  # exact GT everywhere, no holes
    assert set(np.unique(mask)) <= {0, 1} and mask.any()
    assert (raw == 0).any() and ((raw > 0) & (mask == 0)).any()
    n = dataset.decode_normals(sn[..., ::-1])
    assert np.allclose(np.linalg.norm(n, axis=-1), 1, atol=1e-5)
    assert (n[..., 2] < 0).mean() > 0.95  # normals face the camera


def test_backproject_written_frame_onto_table(ds: Path) -> None:
    K = np.load(ds / dataset.INTRINSICS_FILE)
    frame = ds / "scene1" / "0"
    gt = _read(frame / "depth1-gt.png") / 1000.0
    pose = np.array(json.loads((frame / "frame.json").read_text())["world_to_camera"])
    inv = np.linalg.inv(pose)
    pts = _backproject(gt, K) @ inv[:3, :3].T + inv[:3, 3]
    # pixels that are not objects lie on the table (z = 0) or on a wall (|x| or |y| = 2.5 m)
    on_table = np.abs(pts[..., 2]) < 0.002
    on_wall = np.abs(np.maximum(np.abs(pts[..., 0]), np.abs(pts[..., 1])) - 2.5) < 0.01
    near_objects = np.hypot(pts[..., 0], pts[..., 1]) < 0.35
    assert np.all(on_table | on_wall | near_objects)
    assert on_table.mean() > 0.3


def test_workers_and_shards_give_identical_frames(ds: Path, tmp_path: Path) -> None:
    b = tmp_path / "b"
    s0 = dataset.render_dataset(b, frames=6, width=W, height=H, spp=SPP, seed=3,
                                views_per_scene=2, shard=(1, 2), workers=2, progress=False)
    assert s0["frames_rendered"] == 2  # scene index 1 only
    root = json.loads((b / "metadata.json").read_text())
    assert root["total_scenes"] == 1 and root["test_known"] == [2]
    dataset.render_dataset(b, frames=6, width=W, height=H, spp=SPP, seed=3, views_per_scene=2,
                           shard=(0, 2), progress=False)
    a_arrays, b_arrays = _frame_arrays(ds), _frame_arrays(b)
    assert a_arrays.keys() == b_arrays.keys() and len(a_arrays) == 30
    for k in a_arrays:
        assert np.array_equal(a_arrays[k], b_arrays[k]), k
    assert json.loads((b / "metadata.json").read_text())["train"] == [1, 3]


def test_rerun_skips_and_repairs(ds: Path, tmp_path: Path) -> None:
    c = tmp_path / "c"
    dataset.render_dataset(c, frames=2, width=W, height=H, spp=SPP, seed=3, views_per_scene=2,
                           progress=False)
    keep = (c / "scene1" / "0" / "rgb1.png").stat().st_mtime_ns
    again = dataset.render_dataset(c, frames=2, width=W, height=H, spp=SPP, seed=3,
                                   views_per_scene=2, progress=False)
    assert again["frames_rendered"] == 0 and again["frames_skipped"] == 2
    # a crashed run left a half-written temporary folder and lost frame 1
    for p in (c / "scene1" / "1").iterdir():
        p.unlink()
    (c / "scene1" / "1").rmdir()
    stale = c / "scene1" / f".1{dataset.TMP_MARK}999"
    stale.mkdir()
    (stale / "rgb1.png").write_bytes(b"half")
    fixed = dataset.render_dataset(c, frames=2, width=W, height=H, spp=SPP, seed=3,
                                   views_per_scene=2, progress=False)
    assert fixed["frames_rendered"] == 1 and not stale.exists()
    # a crash between a frame's rename and the scene metadata: the next run repairs it
    (c / "scene1" / "metadata.json").unlink()
    dataset.render_dataset(c, frames=2, width=W, height=H, spp=SPP, seed=3, views_per_scene=2,
                           progress=False)
    meta = json.loads((c / "scene1" / "metadata.json").read_text())
    assert meta["D435_valid_perspective_list"] == [0, 1]
    assert (c / "scene1" / "0" / "rgb1.png").stat().st_mtime_ns == keep
    assert np.array_equal(_read(c / "scene1" / "1" / "depth1.png"),
                          _read(ds / "scene1" / "1" / "depth1.png"))


def test_resume_refuses_a_dataset_of_another_renderer_version(tmp_path: Path) -> None:
    """A run resumed into a set made by another renderer version (or before the version was
    recorded) would mix two kinds of frames: a one-line error, nothing written."""
    from tode.synth.render import RENDERER_VERSION

    c = tmp_path / "c"
    dataset.render_dataset(c, frames=2, width=W, height=H, spp=SPP, seed=3, views_per_scene=2,
                           progress=False)
    marker = c / dataset.SETTINGS_FILE
    settings = json.loads(marker.read_text())
    assert settings["renderer_version"] == RENDERER_VERSION
    for old in (RENDERER_VERSION - 1, None):
        if old is None:
            del settings["renderer_version"]
        else:
            settings["renderer_version"] = old
        marker.write_text(json.dumps(settings))
        before = sorted(path.name for path in c.rglob("*"))
        with pytest.raises(InputError, match="renderer_version"):
            dataset.render_dataset(c, frames=4, width=W, height=H, spp=SPP, seed=3,
                                   views_per_scene=2, progress=False)
        assert sorted(path.name for path in c.rglob("*")) == before


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("kwargs", [{"frames": 0}, {"frames": 2, "width": 4},
                                    {"frames": 2, "height": 100000}, {"frames": 2, "spp": 0},
                                    {"frames": 2, "shard": (2, 2)}, {"frames": 2.5}])
def test_bad_arguments(tmp_path: Path, kwargs: dict) -> None:
    with pytest.raises(InputError):
        dataset.render_dataset(tmp_path / "x", progress=False, **kwargs)
    assert not (tmp_path / "x").exists()


def test_foreign_or_mismatched_folder_untouched(ds: Path, tmp_path: Path) -> None:
    foreign = tmp_path / "photos"
    foreign.mkdir()
    (foreign / "holiday.jpg").write_bytes(b"jpeg")
    with pytest.raises(InputError, match="not empty"):
        dataset.render_dataset(foreign, frames=1, width=W, height=H, progress=False)
    assert [p.name for p in foreign.iterdir()] == ["holiday.jpg"]
    before = _frame_arrays(ds)
    with pytest.raises(InputError, match="seed"):
        dataset.render_dataset(ds, frames=6, width=W, height=H, spp=SPP, seed=4,
                               views_per_scene=2, progress=False)
    assert _frame_arrays(ds).keys() == before.keys()
    afile = tmp_path / "file"
    afile.write_text("x")
    with pytest.raises(InputError, match="not a folder"):
        dataset.render_dataset(afile, frames=1, width=W, height=H, progress=False)


def test_full_disk_is_a_clear_error_and_keeps_frames(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "d"
    calls = {"n": 0}
    real = dataset._write_png

    def flaky(path: Path, image: np.ndarray) -> None:
        calls["n"] += 1
        if calls["n"] == 8:  # the third PNG of the second frame
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        real(path, image)

    monkeypatch.setattr(dataset, "_write_png", flaky)
    with pytest.raises(InputError, match="no space left"):
        dataset.render_dataset(out, frames=3, width=W, height=H, spp=1, seed=0,
                               views_per_scene=3, progress=False)
    scene_dir = out / "scene1"
    assert sorted(p.name for p in scene_dir.iterdir()) == ["0", "metadata.json"]
    assert sorted(p.name for p in (scene_dir / "0").iterdir()) == sorted(dataset.FRAME_FILES)
    monkeypatch.setattr(dataset, "_write_png", real)
    done = dataset.render_dataset(out, frames=3, width=W, height=H, spp=1, seed=0,
                                  views_per_scene=3, progress=False)
    assert done["frames_rendered"] == 2 and done["frames_skipped"] == 1


# ---------------------------------------------------------------- command line
def test_cli_render_preview_and_errors(ds: Path, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    assert tode_main(["synth", "--out", str(tmp_path / "z"), "--total-frames", "0"]) == 2
    assert "frames" in capsys.readouterr().err
    assert tode_main(["synth", "--out", str(tmp_path / "z"), "--total-frames", "1",
                      "--shard", "3/2"]) == 2
    sheet = tmp_path / "sheet.png"
    assert tode_main(["synth", "preview", str(ds), "--out", str(sheet), "--limit", "3"]) == 0
    img = _read(sheet)
    assert img.shape[1] == 4 * 200 + 3 * viz.TILE_GAP_PX and img.shape[0] > 3 * 150
    assert tode_main(["synth", "preview", str(tmp_path), "--out", str(sheet)]) == 2
    out = tmp_path / "cli"
    assert tode_main(["synth", "--out", str(out), "--total-frames", "1", "--size", "32x24",
                      "--spp", "1", "--no-progress"]) == 0
    assert "rendered 1 frames" in capsys.readouterr().out
    assert (out / "scene1" / "0" / "depth1.png").is_file()


def _frame_files(height: int = 4, width: int = 5) -> dict:
    return {"rgb": np.zeros((height, width, 3), np.uint8),
            "raw": np.full((height, width), 0.5), "gt": np.full((height, width), 0.5),
            "mask": np.zeros((height, width), bool),
            "normals": np.dstack([np.zeros((height, width, 2)), np.ones((height, width))]),
            "meta": {"frame": 0}}


def test_a_frame_written_meanwhile_by_another_process_is_a_named_error(tmp_path: Path) -> None:
    dataset._write_frame(tmp_path, 2, 2, _frame_files())
    first = (tmp_path / "scene2" / "0" / "rgb1.png").read_bytes()
    with pytest.raises(InputError, match=r"scene2/0: written by another process .* second "
                                         "tode synth"):
        dataset._write_frame(tmp_path, 2, 2, _frame_files())
    assert (tmp_path / "scene2" / "0" / "rgb1.png").read_bytes() == first
    assert [p.name for p in (tmp_path / "scene2").iterdir()] == ["0"]  # no temporary left


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_a_render_worker_ends_when_the_run_that_started_it_is_gone() -> None:
    import subprocess
    import sys
    import time

    # the run: starts a worker that watches it, prints the worker's pid and ends at once
    worker = ("import sys, time; from tode.synth.dataset import exit_with_parent; "
              "exit_with_parent(int(sys.argv[1]), 0.05); time.sleep(60)")
    run = ("import os, subprocess, sys; p = subprocess.Popen([sys.executable, '-c', "
           f"{worker!r}, str(os.getpid())], stdout=subprocess.DEVNULL, "
           "stderr=subprocess.DEVNULL); print(p.pid, flush=True)")
    pid = int(subprocess.run([sys.executable, "-c", run], capture_output=True, text=True,
                             check=True, timeout=60).stdout)
    stat = Path(f"/proc/{pid}/stat")
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        # gone, or a zombie its new parent has not reaped yet: it runs no more
        if not stat.exists() or stat.read_text().rsplit(")", 1)[1].split()[0] == "Z":
            return
        time.sleep(0.1)
    subprocess.run(["kill", "-9", str(pid)], check=False)
    pytest.fail("the orphaned worker kept running")


def test_smudge_weight_peaks_at_its_patches_and_fades_away() -> None:
    from tode.synth import materials

    vertices = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.2, 0.0, 0.0]])
    smudge = {"patches": [[0.0, 0.0, 0.0, 0.01, 0.8]], "alpha": 0.3}
    weight = materials.smudge_weight(smudge, vertices)
    np.testing.assert_allclose(weight, [0.8, 0.8 * np.exp(-0.5), 0.0], atol=1e-6)
    drawn = materials.sample_smudge(np.random.default_rng(0), vertices)
    lo, hi = materials.SMUDGE_PATCHES
    assert lo <= len(drawn["patches"]) <= hi
    for x, y, z, radius, strength in drawn["patches"]:
        assert [x, y, z] in vertices.round(3).tolist()
        assert materials.SMUDGE_RADIUS_M[0] <= radius <= materials.SMUDGE_RADIUS_M[1]
        assert materials.SMUDGE_STRENGTH[0] <= strength <= materials.SMUDGE_STRENGTH[1]
    bsdf = materials.to_mitsuba({"type": "dielectric", "ior": 1.5, "tint": [1, 1, 1],
                                 "finish": "clear", "smudge": smudge})
    assert bsdf["type"] == "blendbsdf"
    assert bsdf["weight"] == {"type": "mesh_attribute", "name": materials.SMUDGE_ATTRIBUTE}
    assert bsdf["bsdf_0"]["type"] == "dielectric"
    assert bsdf["bsdf_1"] == {**bsdf["bsdf_0"], "type": "roughdielectric",
                              "distribution": "ggx", "alpha": 0.3}


def test_smudges_mark_clear_glass_and_plastic_only_and_leave_the_rest(monkeypatch) -> None:
    from tode.synth import materials

    scenes = [scene.sample_scene(3, s) for s in range(40)]
    clear = [o for sc in scenes for o in sc.objects
             if o.transparent and o.material.get("finish") in ("clear", "thin_plastic")]
    smudged = [o for o in clear if "smudge" in o.material]
    # binomial, n ~ 100 clear objects: sd ~ 0.05
    assert 0.2 < len(smudged) / len(clear) < 0.5
    assert any("smudge" in o.material for o in clear
               if o.material["finish"] == "thin_plastic")
    assert not any("smudge" in o.material for sc in scenes for o in sc.objects
                   if not o.transparent
                   or o.material.get("finish") not in ("clear", "thin_plastic"))
    monkeypatch.setattr(materials, "SMUDGE_PROBABILITY", 0.0)
    for s, with_smudges in enumerate(scenes):
        without = scene.sample_scene(3, s).describe()
        described = with_smudges.describe()
        for obj in described["objects"]:
            obj["material_params"].pop("smudge", None)
        assert described == without


def test_a_smudged_glass_renders_hazier_with_the_same_ground_truth() -> None:
    from tode.synth import render

    mesh = shapes.sphere(0.05).transformed(np.eye(3), np.array([0.0, 0.0, 0.05]))
    clean = {"type": "dielectric", "ior": 1.5, "tint": [1, 1, 1], "finish": "clear"}
    smudged = {**clean, "smudge": {"patches": [[0.0, -0.05, 0.05, 0.05, 0.9]], "alpha": 0.4}}
    view = View(origin=np.array([0.0, -0.4, 0.3]), target=np.array([0.0, 0.0, 0.05]))
    results = [render.SceneRenderer(_plain_scene([scene.ObjectSpec(
        "glass0", "sphere", True, material, mesh, (0.0, 0.0), 0)]), W, H).render(view, 2, 0)
        for material in (clean, smudged)]
    a, b = results
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.instance, b.instance)
    glass = a.instance > 0
    assert glass.sum() > 20
    change = np.abs(a.radiance - b.radiance).mean(axis=-1)
    # the film changes the glass, and (nearly) nothing else
    assert change[glass].mean() > 10 * change[~glass].mean()
