"""Tests of tode synth's scene content: opaque vessels, scenes without glass, hard
negatives, vessel parts (liquid, lid, label), windows and environment kinds (issue #31)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tode.synth import dataset, materials, profiles, scene, sensor, shapes
from tode.synth.scene import ObjectSpec, SceneSpec, View

W, H = 64, 48
#: scenes sampled for the share checks
N_SCENES = 400


def _closed_and_outward(mesh: shapes.Mesh) -> bool:
    key = np.round(mesh.vertices / 1e-6).astype(np.int64)
    _, merged = np.unique(key, axis=0, return_inverse=True)
    F = merged.reshape(-1)[mesh.faces.astype(np.int64)]
    edges = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    edges = edges[edges[:, 0] != edges[:, 1]]
    directed = {tuple(e) for e in edges}
    return (len(directed) == len(edges) and all((b, a) in directed for a, b in directed)
            and mesh.signed_volume() > 0)


@pytest.fixture(scope="module")
def scenes() -> list[SceneSpec]:
    return [scene.sample_scene(0, s) for s in range(N_SCENES)]


# ---------------------------------------------------------------- shapes
@pytest.mark.parametrize("family", shapes.HARD_NEGATIVE_FAMILIES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hard_negatives_are_closed_and_rest_on_the_table(family: str, seed: int) -> None:
    shape = shapes.make_object(family, np.random.default_rng(seed))
    for mesh in [shape.mesh] + ([shape.panel] if shape.panel is not None else []):
        assert _closed_and_outward(mesh)
        assert np.allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-5)
    assert shape.mesh.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("family", shapes.VESSEL_FAMILIES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_liquid_stays_inside_the_cavity(family: str, seed: int) -> None:
    shape = shapes.make_object(family, np.random.default_rng(seed))
    assert shape.cavity is not None
    for fill in (0.1, 0.5, 0.95):
        water = shapes.liquid(shape.cavity, shape.floor_z, fill)
        assert _closed_and_outward(water)
        r = np.linalg.norm(water.vertices[:, :2], axis=1)
        z = water.vertices[:, 2]
        wall = np.interp(z, shape.cavity[:, 1], shape.cavity[:, 0])
        # the liquid keeps (about) its gap to the inner wall and never reaches the rim
        assert (r <= wall - 0.9 * shapes.LIQUID_GAP_M + 1e-6).all()
        assert z.min() >= min(shape.floor_z, shape.cavity[0, 1]) + 0.9 * shapes.LIQUID_GAP_M
        assert z.max() < shape.cavity[-1, 1]


@pytest.mark.parametrize("family", ["bottle", "jar"])
def test_lid_and_label_stand_off_the_glass(family: str) -> None:
    rng = np.random.default_rng(4)
    shape = shapes.make_object(family, rng)
    assert shape.rim is not None and shape.band is not None
    cap = shapes.lid(shape.rim, rng)
    band = shapes.label(shape.band, shape.band[0], shape.band[1])
    for part in (cap, band):
        assert _closed_and_outward(part)
    outer = np.linalg.norm(shape.mesh.vertices[:, :2], axis=1)
    # the lid's inside is above the rim and outside its outer radius
    radius, top, _ = shape.rim
    assert cap.vertices[:, 2].max() > top
    low_cap = cap.vertices[cap.vertices[:, 2] <= top]
    assert (np.linalg.norm(low_cap[:, :2], axis=1) >= radius + shapes.LID_GAP_M - 1e-6).all()
    # the label is further out than the wall at its heights
    z = shape.mesh.vertices[:, 2]
    at_band = (z >= shape.band[0]) & (z <= shape.band[1])
    label_r = np.linalg.norm(band.vertices[:, :2], axis=1)
    assert label_r.min() >= outer[at_band].max() + 0.9 * shapes.LABEL_GAP_M


@pytest.mark.parametrize("family", shapes.THIN_WALL_FAMILIES)
@pytest.mark.parametrize("seed", range(6))
def test_thin_walled_vessel_keeps_the_outline_with_a_thin_wall(family: str, seed: int) -> None:
    thick = shapes.make_object(family, np.random.default_rng(seed))
    thin = shapes.make_object(family, np.random.default_rng(seed), thin_wall=True)
    assert _closed_and_outward(thin.mesh)
    assert thin.cavity is not None and thick.cavity is not None
    # the same size: height and widest radius (ribs only press in; the thick wall's rim
    # corner is rounded with a radius of up to 45% of its wall)
    for shape in (thin, thick):
        assert shape.mesh.vertices[:, 2].max() == pytest.approx(
            thick.mesh.vertices[:, 2].max(), abs=1e-6)
    radius = np.linalg.norm(thin.mesh.vertices[:, :2], axis=1)
    assert radius.max() == pytest.approx(
        np.linalg.norm(thick.mesh.vertices[:, :2], axis=1).max(), abs=2e-3)
    # the wall: outer radius minus the cavity's at the cavity's own heights (above the
    # floor's edge) lies in THIN_WALL_M, well under the thick vessel's 2 mm
    outer = thin.mesh.vertices[thin.mesh.vertices[:, 2] > thin.floor_z + 0.005]
    z_cavity, r_cavity = thin.cavity[1:, 1], thin.cavity[1:, 0]
    inner_r = np.interp(outer[:, 2], z_cavity, r_cavity)
    outside = np.linalg.norm(outer[:, :2], axis=1) > inner_r + 1e-6
    wall = np.linalg.norm(outer[outside, :2], axis=1) - inner_r[outside]
    assert wall.max() <= shapes.THIN_WALL_M[1] + 2e-4
    assert thin.floor_z <= shapes.THIN_BOTTOM_M[1]


def test_ribs_press_rings_into_the_straight_wall() -> None:
    ribbed = []
    for seed in range(20):
        shape = shapes.make_object("tumbler", np.random.default_rng(seed), thin_wall=True)
        plain = shapes.make_object("tumbler", np.random.default_rng(seed))
        # a tumbler's wall is linear in height, so the plain cavity's radius minus the thin
        # one's is the walls' difference (a constant) plus the ribs' grooves
        z = shape.cavity[1:, 1]
        dent = np.interp(z, plain.cavity[1:, 1], plain.cavity[1:, 0]) - shape.cavity[1:, 0]
        groove = dent.max() - dent.min()
        assert groove < 1e-6 or shapes.RIB_DEPTH_M[0] - 1e-4 < groove < shapes.RIB_DEPTH_M[1]
        ribbed.append(bool(groove > 1e-6))
        if ribbed[-1]:
            # each rib a groove of its own, drawn with RIB_POINTS or more profile points
            deep = dent - dent.min() > 0.5 * groove
            grooves = int((deep[1:] & ~deep[:-1]).sum())
            assert shapes.RIB_COUNT[0] <= grooves <= shapes.RIB_COUNT[1]
            span = (dent - dent.min() > 1e-7).sum()
            assert span >= shapes.RIB_POINTS * grooves
    assert 0.3 < np.mean(ribbed) < 0.9  # RIB_SHARE of 20 tumblers


def test_thin_wall_is_refused_for_other_families() -> None:
    with pytest.raises(ValueError, match="no thin-walled form"):
        shapes.make_object("bowl", np.random.default_rng(0), thin_wall=True)


def test_tube_and_mug_are_closed() -> None:
    path = np.stack([np.cos(np.linspace(0, 2, 8)), np.zeros(8), np.sin(np.linspace(0, 2, 8))], 1)
    assert _closed_and_outward(shapes.tube(path * 0.05, 0.004))
    assert _closed_and_outward(shapes.mug(np.random.default_rng(0)))


# ---------------------------------------------------------------- materials
@pytest.mark.parametrize("table", [materials.VESSEL_FINISHES, materials.PRIMITIVE_FINISHES,
                                   materials.MUG_FINISHES, materials.BALL_FINISHES,
                                   materials.LID_FINISHES, materials.LABEL_FINISHES,
                                   {"foil": 1.0}, {"cloth": 1.0}, {"screen": 1.0}])
def test_opaque_finishes_are_valid_mitsuba_materials(table: dict[str, float]) -> None:
    from tode.synth import render

    render.ensure_variant()
    import mitsuba as mi

    rng = np.random.default_rng(0)
    for _ in range(20):
        spec = materials.sample_opaque(rng, table)
        assert spec["finish"] in table and spec["type"] in ("diffuse", "plastic", "metal")
        assert 0.0 <= render.ir_albedo(spec) <= 1.0
        mi.load_dict(materials.to_mitsuba(spec))


def test_frosted_glass_and_liquid() -> None:
    rng = np.random.default_rng(1)
    specs = [materials.sample_glass(rng) for _ in range(400)]
    frosted = [s for s in specs if s["finish"] == "frosted"]
    assert 0.05 < len(frosted) / len(specs) < 0.16
    lo, hi = materials.FROSTED_ROUGHNESS
    assert all(s["type"] == "roughdielectric" and lo <= s["alpha"] <= hi for s in frosted)
    water = materials.sample_liquid(rng)
    assert water["ior"] == materials.LIQUID_IOR and water["type"] == "dielectric"


def test_thin_plastic_is_clear_smooth_plastic() -> None:
    from tode.synth import render

    render.ensure_variant()
    import mitsuba as mi

    rng = np.random.default_rng(2)
    specs = [materials.sample_thin_plastic(rng) for _ in range(200)]
    lo, hi = materials.PLASTIC_IOR
    assert all(s["type"] == "dielectric" and s["finish"] == "thin_plastic"
               and lo <= s["ior"] <= hi for s in specs)
    tinted = [s for s in specs if s["tint"] != [1.0, 1.0, 1.0]]
    assert 0.1 < len(tinted) / len(specs) < 0.4
    assert min(min(s["tint"]) for s in tinted) >= materials.PLASTIC_TINT_MIN
    mi.load_dict(materials.to_mitsuba(specs[0]))


# ---------------------------------------------------------------- scene content
def test_thin_plastic_vessels_share(scenes: list[SceneSpec]) -> None:
    vessels = [o for s in scenes for o in s.objects if o.part_of is None and o.transparent
               and o.family in shapes.THIN_WALL_FAMILIES]
    thin = [o for o in vessels if o.material["finish"] == "thin_plastic"]
    assert abs(len(thin) / len(vessels) - scene.THIN_PLASTIC_SHARE) < 0.07
    # never an opaque object, nor a family without a thin-walled form (a plastic jar's
    # plastic lid is its part)
    assert all(o.transparent and o.family in shapes.THIN_WALL_FAMILIES
               for s in scenes for o in s.objects
               if o.part_of is None and o.material.get("finish") == "thin_plastic")


def test_some_vessels_lie_on_their_side_on_the_table(scenes: list[SceneSpec]) -> None:
    vessels = [(s, o) for s in scenes for o in s.objects
               if o.part_of is None and o.family in scene.LYING_FAMILIES]
    lying = [(s, o) for s, o in vessels if o.lying]
    assert abs(len(lying) / len(vessels) - scene.LYING_SHARE) < 0.05
    assert not any(o.lying for s in scenes for o in s.objects
                   if o.part_of is None and o.family not in scene.LYING_FAMILIES)
    # glass and opaque alike, so that lying does not say "glass"
    assert {o.transparent for _, o in lying} == {True, False}
    for s, vessel in lying:
        group = [o for o in s.objects if vessel.name in (o.name, o.part_of)]
        assert all(o.lying for o in group)
        assert "liquid" not in {o.family for o in group}
        v = np.concatenate([o.mesh.vertices for o in group])
        # resting on the table, not in it
        assert v[:, 2].min() == pytest.approx(0.0, abs=1e-6)
        described = {d["name"]: d for d in s.describe()["objects"]}
        assert described[vessel.name]["lying"] is True
    upright = next(o for _, o in vessels if not o.lying)
    assert upright.mesh.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("family", scene.LYING_FAMILIES)
def test_lying_pose_lays_the_axis_along_y_on_the_table(family: str) -> None:
    shape = shapes.make_object(family, np.random.default_rng(5))
    height = shape.mesh.vertices[:, 2].max()
    widest = np.linalg.norm(shape.mesh.vertices[:, :2], axis=1).max()
    R, t = scene._lying_pose([shape.mesh])
    v = shape.mesh.transformed(R, t).vertices
    assert np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    # its length along y, centred; its width across z, resting on z = 0; x as it was
    assert v[:, 1].max() - v[:, 1].min() == pytest.approx(height, abs=1e-6)
    assert v[:, 1].max() + v[:, 1].min() == pytest.approx(0.0, abs=1e-6)
    assert v[:, 2].min() == pytest.approx(0.0, abs=1e-6)
    assert v[:, 2].max() == pytest.approx(2 * widest, rel=0.02)
    assert np.allclose(v[:, 0], shape.mesh.vertices[:, 0], atol=1e-6)


def test_thin_plastic_leaves_the_rest_of_the_scene(monkeypatch: pytest.MonkeyPatch) -> None:
    with_plastic = [scene.sample_scene(0, i) for i in range(40)]
    monkeypatch.setattr(scene, "THIN_PLASTIC_SHARE", 0.0)
    without = [scene.sample_scene(0, i) for i in range(40)]
    changed = 0
    for a, b in zip(with_plastic, without, strict=True):
        assert [(o.name, o.family, o.position, o.yaw_deg) for o in a.objects] == [
            (o.name, o.family, o.position, o.yaw_deg) for o in b.objects]
        assert (a.lights, a.table_texture, a.wall_texture) == (b.lights, b.table_texture,
                                                                b.wall_texture)
        for oa, ob in zip(a.objects, b.objects, strict=True):
            vessel = oa.part_of or oa.name
            if any(o.name == vessel and o.material.get("finish") == "thin_plastic"
                   for o in a.objects):
                changed += 1
                continue
            assert np.array_equal(oa.mesh.vertices, ob.mesh.vertices)
            assert {k: v for k, v in oa.material.items() if k != "smudge"} == {
                k: v for k, v in ob.material.items() if k != "smudge"}
    assert changed > 0


def test_no_glass_scenes_and_splits(scenes: list[SceneSpec]) -> None:
    without = [s for s in scenes if not s.has_glass]
    assert 0.12 < len(without) / len(scenes) < 0.24
    assert all(s.split != "test_novel" for s in without)
    for s in scenes:
        top = [o for o in s.objects if o.part_of is None]
        if s.split == "test_novel":
            assert top[0].transparent and top[0].family in shapes.NOVEL_FAMILIES
        else:
            # novel families never appear in train / test_known, not even opaque
            assert not {o.family for o in top} & set(shapes.NOVEL_FAMILIES)


def test_vessels_are_often_opaque(scenes: list[SceneSpec]) -> None:
    vessels = [o for s in scenes for o in s.objects
               if o.part_of is None and o.family in shapes.VESSEL_FAMILIES]
    opaque = [o for o in vessels if not o.transparent]
    assert 0.3 < len(opaque) / len(vessels) < 0.5
    finishes = {o.material["finish"] for o in opaque}
    assert {"ceramic", "steel", "aluminium", "plastic", "painted"} <= finishes
    for family in shapes.KNOWN_FAMILIES:
        of_family = [o for o in vessels if o.family == family]
        assert not of_family or any(not o.transparent for o in of_family)


def test_hard_negatives_and_parts(scenes: list[SceneSpec]) -> None:
    families = {o.family for s in scenes for o in s.objects}
    assert set(shapes.HARD_NEGATIVE_FAMILIES) <= families
    assert {"liquid", "lid", "label", "screen_front"} <= families
    for s in scenes:
        names = [o.name for o in s.objects]
        assert len(set(names)) == len(names)
        for i, o in enumerate(s.objects):
            if o.family in shapes.HARD_NEGATIVE_FAMILIES or o.family in ("label",
                                                                         "screen_front"):
                assert not o.transparent
            if o.part_of is None:
                continue
            parent = s.objects[names.index(o.part_of)]
            assert names.index(o.part_of) < i and parent.part_of is None
            if o.family == "liquid":
                assert o.transparent and parent.transparent
                assert o.material["ior"] == materials.LIQUID_IOR
            if o.family == "lid" and o.transparent:
                assert parent.transparent and parent.family in scene.GLASS_LID_FAMILIES


def test_describe_records_content(scenes: list[SceneSpec]) -> None:
    for s in scenes[:40]:
        d = json.loads(json.dumps(s.describe()))
        assert d["has_glass"] == s.has_glass
        assert d["environment"]["kind"] in scene.ENV_KINDS
        for o, od in zip(s.objects, d["objects"], strict=True):
            assert od["finish"] == o.material["finish"]
            assert od.get("part_of") == o.part_of
        for light in d["lights"]:
            assert len(light["colour"]) == 3
            if light["kind"] == "window":
                assert light["height_m"] > 0 and 0 <= light["wall"] < 4
    assert scene.sample_scene(0, 7).describe() == scene.sample_scene(0, 7).describe()
    kinds = {lt.kind for s in scenes for lt in s.lights}
    assert kinds == {"area", "point", "window"}


def test_kind_counts_top_level_objects() -> None:
    glass = _jar_with_label()
    spec = _scene(glass)
    assert len(spec.objects) == 3 and spec.kind == "isolated"


# ---------------------------------------------------------------- rendering
def _scene(objects: list[ObjectSpec], lights: list[scene.Light] | None = None) -> SceneSpec:
    return SceneSpec(index=0, split="train", objects=objects, table_texture=("wood", 1),
                     table_tile_m=0.5, table_shiny=False, wall_texture=("painted", 2),
                     wall_tile_m=1.0,
                     lights=lights or [scene.Light("area", (0, 0, 1.8), 0.6, 10.0)],
                     env_seed=0, env_strength=1.0, env_kind="overcast")


def _jar_with_label() -> list[ObjectSpec]:
    """A glass jar at the origin with a red label on its wall and water inside."""
    shape = shapes.make_object("jar", np.random.default_rng(2))
    glass = {"type": "dielectric", "ior": 1.5, "tint": [1.0, 1.0, 1.0]}
    paper = {"type": "diffuse", "colour": [0.7, 0.1, 0.1], "finish": "label"}
    low, high, _ = shape.band
    return [ObjectSpec("glass0", "jar", True, glass, shape.mesh, (0.0, 0.0), 0.0),
            ObjectSpec("glass0_liquid", "liquid", True,
                       materials.sample_liquid(np.random.default_rng(0)),
                       shapes.liquid(shape.cavity, shape.floor_z, 0.5), (0.0, 0.0), 0.0,
                       part_of="glass0"),
            ObjectSpec("glass0_label", "label", False, paper,
                       shapes.label(shape.band, low, high), (0.0, 0.0), 0.0, part_of="glass0")]


def test_label_is_opaque_and_liquid_is_transparent_in_the_mask() -> None:
    from tode.synth import render

    objects = _jar_with_label()
    shape_band = shapes.make_object("jar", np.random.default_rng(2)).band
    label_z = (shape_band[0] + shape_band[1]) / 2
    r = render.SceneRenderer(_scene(objects), W, H)
    # from the side at the label's height: the label, opaque, at its own radius
    side = View(origin=np.array([0.4, 0.0, label_z]), target=np.array([0.0, 0.0, label_z]))
    depth, _, instance, _ = r.ground_truth(side)
    cy, cx = H // 2, W // 2
    assert instance[cy, cx] == 0
    assert depth[cy, cx] == pytest.approx(0.4 - shape_band[2] - shapes.LABEL_GAP_M, abs=2e-3)
    # from above through the open mouth: the water's surface, transparent (the liquid is
    # the second transparent object)
    top = View(origin=np.array([0.0, -0.001, 0.5]), target=np.array([0.0, 0.0, 0.0]))
    depth, _, instance, _ = r.ground_truth(top)
    water_top = objects[1].mesh.vertices[:, 2].max()
    assert instance[cy, cx] == 2
    assert depth[cy, cx] == pytest.approx(0.5 - water_top, abs=2e-3)


def _first_no_glass_scene(seed: int) -> SceneSpec:
    for s in range(100):
        spec = scene.sample_scene(seed, s)
        if not spec.has_glass:
            return spec
    raise AssertionError("no scene without glass in 100")


def test_sample_view_without_glass_aims_at_the_main_objects() -> None:
    spec = _first_no_glass_scene(0)
    main = [o.position for o in spec.objects
            if o.part_of is None and o.family in shapes.ALL_FAMILIES]
    centre = np.mean(main, axis=0)
    for k in range(10):
        view = scene.sample_view(0, spec, k)
        assert np.linalg.norm(view.target[:2] - centre) < 0.15


def test_empty_table_view_aims_at_the_origin() -> None:
    view = scene.sample_view(0, _scene([]), 0)
    assert np.linalg.norm(view.target[:2]) < 0.15


@pytest.mark.parametrize("profile", list(profiles.PROFILES))
def test_scene_without_glass_renders_and_simulates(profile: str) -> None:
    from tode.synth import render

    spec = _first_no_glass_scene(0)
    r = render.SceneRenderer(spec, W, H, specular=profiles.needs_specular(profile))
    view = scene.sample_view(0, spec, 0)
    res = r.render(view, 2, 1)
    assert not (res.instance > 0).any()
    assert np.array_equal(res.depth_behind, res.depth)
    K = scene.intrinsics(W, H)
    raw = profiles.simulate(profile, r, view, res, K, 1, scene.sensor_rng(0, 0))
    assert raw.shape == (H, W) and np.isfinite(raw).all()
    stats = sensor.depth_statistics(raw, res.depth, res.instance > 0)
    assert stats["mask_missing"] == 0.0 and stats["mask_rmse_m"] == 0.0
    meta = dataset._scene_metadata(spec, [0], 0, profile)
    assert meta["model_list"] == [] and meta["has_glass"] is False
    json.dumps(meta)


def test_model_list_skips_parts() -> None:
    meta = dataset._scene_metadata(_scene(_jar_with_label()), [0], 0, "heuristic")
    assert meta["model_list"] == [shapes.ALL_FAMILIES.index("jar")]


def test_window_faces_the_room() -> None:
    from tode.synth import render

    mi = render.ensure_variant()
    rng = np.random.default_rng(0)
    windows = [lt for _ in range(50) for lt in scene._lights(rng) if lt.kind == "window"]
    assert windows
    for light in windows:
        d = render._light(mi, light)
        M = np.array(d["to_world"].matrix, dtype=np.float64)
        normal, centre = M[:3, 2] / np.linalg.norm(M[:3, 2]), M[:3, 3]
        assert np.dot(normal[:2], -centre[:2]) > 0  # towards the middle of the room
        assert np.max(np.abs(centre[:2])) == pytest.approx(
            scene.ROOM_HALF_SIZE - scene.WINDOW_INSET_M, abs=1e-6)
        half_height = np.linalg.norm(M[:3, 0])
        assert half_height == pytest.approx(light.height_m / 2)
        assert M[2, 0] == pytest.approx(half_height)  # local x is world up
        assert centre[2] - half_height > 0 and centre[2] + half_height < scene.ROOM_HEIGHT


@pytest.mark.parametrize("kind", list(scene.ENV_KINDS))
def test_environment_kinds(kind: str) -> None:
    from tode.synth import render

    mi = render.ensure_variant()
    env = render._environment(mi, 0, 1.0, kind, (1.0, 0.9, 1.1))
    img = np.array(env["bitmap"])
    assert (img >= 0).all() and img[: img.shape[0] // 2].min() > 0
    assert not img[img.shape[0] // 2:].any()
