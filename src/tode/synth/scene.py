"""Random scenes and camera views, a pure function of (seed, scene index) and (seed, frame).

Nothing here touches the renderer, so the content of a dataset is fixed by its seed alone:
how many workers or machines render it never changes a pixel. Units: metres, degrees.

World frame: z up, the table top is the plane z = 0, objects stand on it near the origin,
four walls enclose the table at ``ROOM_HALF_SIZE`` (the room is open at the top so the
environment lights it; no camera ray can leave it, so ground truth has no holes).

Content: the scene's main objects are drawn from the split's shape families, the first
transparent (unless the scene is one of the ``NO_GLASS_SHARE`` scenes without glass), each
other one opaque with ``OPAQUE_SHARE`` (ceramic, painted, metal, plastic), so that "an object
on a table" is not "transparent"; ``THIN_PLASTIC_SHARE`` of the transparent bottles, cups,
tumblers and jars thin-walled clear plastic; beside them hard negatives (foil, mugs, balls, cloth,
screens) and primitives. Vessels get parts, each its own ``ObjectSpec`` whose ``part_of``
names the vessel: a liquid inside (transparent), a lid (glass or opaque), a label
(opaque). Lights: area panels, point lights, a window in a wall, an environment.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tode.synth import materials, shapes, textures

#: horizontal field of view of the camera (the D435 colour camera: 69.4 x 42.5 degrees)
FOV_X_DEG = 69.4
#: camera distance to the look-at point, metres, and elevation above the table, degrees
CAMERA_DISTANCE = (0.35, 1.0)
CAMERA_ELEVATION_DEG = (20.0, 88.0)
#: main objects (vessels and primitives of the split's families) and distractors (hard
#: negatives and primitives) per scene (inclusive ranges)
MAIN_COUNT = (1, 7)
DISTRACTOR_COUNT = (1, 4)
#: share of train / test_known scenes with no transparent object at all (test_novel scenes
#: always hold one, so 0.8 x 0.22 = about 18% of all scenes)
NO_GLASS_SHARE = 0.22
#: share of main objects after the first that are opaque (in a scene with glass)
OPAQUE_SHARE = 0.4
#: vessel parts: share of transparent vessels holding a liquid and its fill (share of the
#: cavity height); share of jars and bottles with a lid (cap), share of jar lids made of
#: glass (a vessel's own material when it is opaque: never); share of bottles and jars with
#: a label and its height as a share of the straight wall it sits on
LIQUID_SHARE = 0.3
LIQUID_FILL = (0.15, 0.85)
LID_SHARE = 0.5
LID_FAMILIES = ("jar", "bottle")
GLASS_LID_SHARE = 0.35
GLASS_LID_FAMILIES = ("jar",)
LABEL_SHARE = 0.35
LABEL_HEIGHT_SHARE = (0.35, 0.9)
#: share of the transparent vessels of shapes.THIN_WALL_FAMILIES made of thin plastic
#: (shapes.make_object's thin_wall, materials.sample_thin_plastic): clear PET bottles,
#: disposable cups, which barely change what is seen through them
THIN_PLASTIC_SHARE = 0.5
#: share of the bottles, cups, tumblers and jars (glass, plastic or opaque alike) lying on
#: their side, knocked over, as the clear bottle of the D415 capture lies (no liquid in
#: them: its flat surface would stand upright)
LYING_FAMILIES = ("bottle", "cup", "tumbler", "jar")
LYING_SHARE = 0.2
#: material finishes of opaque objects by family (the others: materials.PRIMITIVE_FINISHES)
FAMILY_FINISHES = {**{f: materials.VESSEL_FINISHES for f in shapes.VESSEL_FAMILIES},
                   "mug": materials.MUG_FINISHES, "ball": materials.BALL_FINISHES,
                   "foil": {"foil": 1.0}, "cloth": {"cloth": 1.0},
                   "screen": {"black_plastic": 1.0}}
#: main objects are placed on a disc of this radius around the origin, distractors on a
#: wider one (they may be large, a cloth, a screen), metres
PLACEMENT_RADIUS = 0.22
DISTRACTOR_PLACEMENT_RADIUS = 0.32
#: gap kept between the footprints of two objects, metres
PLACEMENT_GAP = 0.01
PLACEMENT_TRIES = 200
#: the room: walls at +-ROOM_HALF_SIZE, ROOM_HEIGHT tall, metres
ROOM_HALF_SIZE = 2.5
ROOM_HEIGHT = 2.5
#: texture repeats: one tile of the table texture spans this many metres
TABLE_TILE_M = (0.25, 0.8)
WALL_TILE_M = (0.5, 1.5)
#: lights: area panels (count, side, height above the table, radiance), point lights
#: (count, radiance), their colour between warm and cool white; a window (share of scenes):
#: an area emitter just inside a wall, width and height (metres), its centre's height and
#: its offset along the wall, radiance and its slightly blue daylight colour
AREA_LIGHT_COUNT = (1, 2)
AREA_LIGHT_SIZE_M = (0.4, 1.4)
AREA_LIGHT_HEIGHT_M = (1.4, 2.2)
AREA_LIGHT_RADIUS_M = (0.2, 1.2)
AREA_LIGHT_RADIANCE = (3.0, 12.0)
POINT_LIGHT_COUNT = (0, 1)
POINT_LIGHT_RADIUS_M = (0.3, 1.5)
POINT_LIGHT_HEIGHT_M = (0.5, 1.8)
POINT_LIGHT_INTENSITY = (0.5, 3.0)
WARM_WHITE = (1.0, 0.82, 0.64)
COOL_WHITE = (0.92, 0.97, 1.0)
WINDOW_SHARE = 0.5
WINDOW_WIDTH_M = (0.8, 1.8)
WINDOW_HEIGHT_M = (0.6, 1.3)
WINDOW_CENTRE_Z_M = (1.0, 1.5)
WINDOW_OFFSET_M = 1.2
WINDOW_INSET_M = 0.005
WINDOW_RADIANCE = (6.0, 20.0)
WINDOW_COLOUR = (0.85, 0.93, 1.0)
#: environment (the sky through the open top of the room): kind probabilities, strength,
#: and a tint per channel around white
ENV_KINDS = {"sky": 0.4, "overcast": 0.35, "warm": 0.25}
ENV_STRENGTH = (0.3, 1.5)
ENV_TINT = 0.1
#: share of shiny (rough plastic) tables
TABLE_SHINY_SHARE = 0.3
#: splits repeat with this period over scene indices (60% train, 20% + 20% test)
SPLIT_PATTERN = ("train", "test_known", "train", "test_novel", "train")
SPLITS = ("train", "test_known", "test_novel")

#: tags mixed into numpy SeedSequences so that independent streams never coincide
_TAG_SCENE = 1
_TAG_VIEW = 2
_TAG_RENDER = 3
_TAG_SENSOR = 4
_TAG_SMUDGE = 5
_TAG_PLASTIC = 6
_TAG_POSE = 7

#: the transparent finishes that take smudges (see ``_smudge``)
SMUDGED_FINISHES = ("clear", "thin_plastic")


def stream(seed: int, tag: int, index: int) -> np.random.Generator:
    """An independent random generator for (dataset seed, purpose tag, index)."""
    return np.random.default_rng(np.random.SeedSequence([seed, tag, index]))


def render_seed(seed: int, frame: int) -> int:
    """The renderer's sampler seed of a frame (31-bit)."""
    return int(np.random.SeedSequence([seed, _TAG_RENDER, frame]).generate_state(1)[0] >> 1)


def sensor_rng(seed: int, frame: int) -> np.random.Generator:
    """The sensor model's random generator of a frame."""
    return stream(seed, _TAG_SENSOR, frame)


@dataclass
class ObjectSpec:
    """One object on the table: ``mesh`` in world coordinates (metres) and its description."""

    name: str
    family: str
    transparent: bool
    material: dict[str, Any]
    mesh: shapes.Mesh
    position: tuple[float, float]
    yaw_deg: float
    #: the object this one is a part of (a liquid, lid, label, screen front), or None
    part_of: str | None = None
    #: lying on its side (a vessel of ``LYING_FAMILIES`` and its parts), else standing
    lying: bool = False

    def describe(self) -> dict[str, Any]:
        """JSON-able description for the scene metadata."""
        out = {"name": self.name, "family": self.family, "transparent": self.transparent,
               "material": self.material["type"], "finish": self.material.get("finish"),
               "position_m": list(self.position), "yaw_deg": self.yaw_deg,
               "lying": self.lying, "material_params": self.material}
        if self.part_of is not None:
            out["part_of"] = self.part_of
        elif self.family in shapes.ALL_FAMILIES:
            out["family_split"] = "novel" if self.family in shapes.NOVEL_FAMILIES else "known"
        if self.transparent:
            out["ior"] = self.material["ior"]
        return out


@dataclass
class Light:
    """An emitter: ``kind`` "area" (a square panel of side ``size_m`` facing down),
    "point" (``radiance`` is its intensity) or "window" (``size_m`` wide, ``height_m`` tall,
    just inside wall ``wall``, facing the room). ``position``: its centre, metres;
    ``colour``: linear RGB multiplier of ``radiance``."""

    kind: str
    position: tuple[float, float, float]
    size_m: float
    radiance: float
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    height_m: float = 0.0
    wall: int = 0

    def describe(self) -> dict[str, Any]:
        out = {"kind": self.kind, "position_m": list(self.position), "size_m": self.size_m,
               "radiance": self.radiance, "colour": list(self.colour)}
        if self.kind == "window":
            out.update(height_m=self.height_m, wall=self.wall)
        return out


@dataclass
class SceneSpec:
    """A whole scene: table, walls, objects, lights, environment."""

    index: int
    split: str
    objects: list[ObjectSpec]
    table_texture: tuple[str, int]
    table_tile_m: float
    table_shiny: bool
    wall_texture: tuple[str, int]
    wall_tile_m: float
    lights: list[Light]
    env_seed: int
    env_strength: float
    #: environment kind (see ``ENV_KINDS``) and its linear RGB tint
    env_kind: str = "sky"
    env_tint: tuple[float, float, float] = (1.0, 1.0, 1.0)

    @property
    def kind(self) -> str:
        """TransCG's scene type: "isolated" (one object alone, parts aside) or
        "cluttered"."""
        return "isolated" if sum(o.part_of is None for o in self.objects) == 1 else "cluttered"

    @property
    def has_glass(self) -> bool:
        """Whether any object is transparent."""
        return any(o.transparent for o in self.objects)

    def describe(self) -> dict[str, Any]:
        return {"objects": [o.describe() for o in self.objects], "has_glass": self.has_glass,
                "table": {"texture": self.table_texture[0], "tile_m": self.table_tile_m,
                          "shiny": self.table_shiny},
                "walls": {"texture": self.wall_texture[0], "tile_m": self.wall_tile_m},
                "lights": [lt.describe() for lt in self.lights],
                "environment_strength": self.env_strength,
                "environment": {"kind": self.env_kind, "strength": self.env_strength,
                                "tint": list(self.env_tint)}}


@dataclass
class View:
    """A camera pose: ``origin`` and ``target`` (metres, world), up is +z."""

    origin: np.ndarray
    target: np.ndarray
    fov_x_deg: float = FOV_X_DEG

    def world_to_camera(self) -> np.ndarray:
        """4x4 rigid transform from world to the OpenCV camera frame (x right, y down,
        z forward), the frame of the written depth, normals and intrinsics."""
        forward = self.target - self.origin
        forward = forward / np.linalg.norm(forward)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right = right / np.linalg.norm(right)
        down = np.cross(forward, right)
        R = np.stack([right, down, forward])
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = -R @ self.origin
        return T


def split_of(scene_index: int) -> str:
    """The split of a scene (0-based index), from ``SPLIT_PATTERN``."""
    return SPLIT_PATTERN[scene_index % len(SPLIT_PATTERN)]


def _place(rng: np.random.Generator, radius: float, placed: list[tuple[float, float, float]],
           area: float = PLACEMENT_RADIUS) -> tuple[float, float] | None:
    """A spot (x, y) metres on the disc of radius ``area`` for a footprint of ``radius``
    clear of the ``placed`` (x, y, radius) footprints; None when none is found."""
    for _ in range(PLACEMENT_TRIES):
        r = area * np.sqrt(rng.random())
        a = rng.uniform(0, 2 * np.pi)
        x, y = r * np.cos(a), r * np.sin(a)
        if all(np.hypot(x - px, y - py) > radius + pr + PLACEMENT_GAP for px, py, pr in placed):
            return float(x), float(y)
    return None


def _yaw(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _contents(split: str, no_glass: bool, rng: np.random.Generator) -> list[tuple[str, bool]]:
    """(family, transparent) of a scene's objects: main objects, then distractors.

    ``train`` / ``test_known``: known families only (novel ones never appear there, not
    even opaque, so their shape stays unseen); ``test_novel``: the first object a
    novel-family glass, the others from all families.
    """
    n_main = int(rng.integers(MAIN_COUNT[0], MAIN_COUNT[1] + 1))
    n_other = int(rng.integers(DISTRACTOR_COUNT[0], DISTRACTOR_COUNT[1] + 1))
    pool = shapes.ALL_FAMILIES if split == "test_novel" else shapes.KNOWN_FAMILIES
    out = []
    for i in range(n_main):
        first = split == "test_novel" and i == 0
        family = str(rng.choice(shapes.NOVEL_FAMILIES if first else pool))
        opaque = rng.random() < OPAQUE_SHARE
        out.append((family, not no_glass and (i == 0 or not opaque)))
    out += [(str(rng.choice(shapes.DISTRACTOR_FAMILIES)), False) for _ in range(n_other)]
    return out


def _opaque_material(family: str, rng: np.random.Generator) -> dict[str, Any]:
    finishes = FAMILY_FINISHES.get(family, materials.PRIMITIVE_FINISHES)
    return materials.sample_opaque(rng, finishes)


def _parts(name: str, family: str, transparent: bool, material: dict[str, Any],
           shape: shapes.Shape, rng: np.random.Generator, lying: bool = False
           ) -> list[tuple[str, bool, dict[str, Any], shapes.Mesh]]:
    """(family, transparent, material, object-frame mesh) of an object's parts: a liquid
    (transparent vessels standing up), a lid (glass on a glass jar with
    ``GLASS_LID_SHARE``, else opaque), a label (opaque), a screen's glossy front. ``name``
    is the object's name."""
    out = []
    if transparent and shape.cavity is not None and rng.random() < LIQUID_SHARE:
        # drawn for a lying vessel too, so that its other parts are what they would be
        fill, liquid_material = rng.uniform(*LIQUID_FILL), materials.sample_liquid(rng)
        if not lying:
            out.append(("liquid", True, liquid_material,
                        shapes.liquid(shape.cavity, shape.floor_z, fill)))
    if shape.rim is not None and family in LID_FAMILIES and rng.random() < LID_SHARE:
        glass_lid = (transparent and family in GLASS_LID_FAMILIES
                     and rng.random() < GLASS_LID_SHARE)
        lid_material = (dict(material) if glass_lid
                        else materials.sample_opaque(rng, materials.LID_FINISHES))
        out.append(("lid", glass_lid, lid_material, shapes.lid(shape.rim, rng)))
    if shape.band is not None and rng.random() < LABEL_SHARE:
        low, high, _ = shape.band
        height = rng.uniform(*LABEL_HEIGHT_SHARE) * (high - low)
        bottom = rng.uniform(low, high - height)
        out.append(("label", False, materials.sample_opaque(rng, materials.LABEL_FINISHES),
                    shapes.label(shape.band, bottom, bottom + height)))
    if shape.panel is not None:
        out.append(("screen_front", False, materials.sample_opaque(rng, {"screen": 1.0}),
                    shape.panel))
    return out


#: the turn that lays a vessel's axis (z) along y
_LYING_TURN = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _lying_pose(meshes: list[shapes.Mesh]) -> tuple[np.ndarray, np.ndarray]:
    """(R 3x3, t (3,) metres) that lay a vessel standing on z = 0 (``meshes[0]``, its parts
    after it) on its side: its axis along y, centred on the origin, the lowest point of it
    and its parts (a label stands off the wall) on z = 0."""
    height = float(meshes[0].vertices[:, 2].max())
    centre = np.array([0.0, height / 2, 0.0])
    low = min(float(m.transformed(_LYING_TURN, centre).vertices[:, 2].min()) for m in meshes)
    return _LYING_TURN, centre - np.array([0.0, 0.0, low])


def _objects(split: str, no_glass: bool, rng: np.random.Generator,
             plastic_rng: np.random.Generator, pose_rng: np.random.Generator
             ) -> list[ObjectSpec]:
    """The objects of a scene, each followed by its parts (see ``_parts``).

    Which transparent vessels are thin plastic, and their plastic, come from
    ``plastic_rng``, a stream of their own, so that the choice changes nothing else in a
    scene (and not a vessel's size and outline), but for the rare scene where the thin
    rim, less rounded than glass's and so up to about a millimetre wider, does not fit
    where the glass did (2 of 400 scenes of seed 0) and the objects placed after it move;
    which vessels lie on their side from ``pose_rng`` (``LYING_SHARE``): a lying vessel's
    wider footprint moves the objects placed after it."""
    objects: list[ObjectSpec] = []
    placed: list[tuple[float, float, float]] = []
    counts = {True: 0, False: 0}
    for family, transparent in _contents(split, no_glass, rng):
        thin = (transparent and family in shapes.THIN_WALL_FAMILIES
                and plastic_rng.random() < THIN_PLASTIC_SHARE)
        shape = shapes.make_object(family, np.random.default_rng(rng.integers(2 ** 63)),
                                   thin_wall=thin)
        main = family in shapes.ALL_FAMILIES
        lying = family in LYING_FAMILIES and pose_rng.random() < LYING_SHARE
        # the footprint's radius: the lift onto the table (below, with the parts) moves no
        # point sideways
        pose_R, pose_t = _lying_pose([shape.mesh]) if lying else (np.eye(3), np.zeros(3))
        radius = float(np.linalg.norm(shape.mesh.transformed(pose_R, pose_t).vertices[:, :2],
                                      axis=1).max())
        spot = _place(rng, radius, placed,
                      PLACEMENT_RADIUS if main else DISTRACTOR_PLACEMENT_RADIUS)
        if spot is None:
            continue
        yaw = float(rng.uniform(0, 360))
        placed.append((*spot, radius))
        material = (materials.sample_glass(rng) if transparent
                    else _opaque_material(family, rng))
        if thin:
            material = materials.sample_thin_plastic(plastic_rng)
        name = f"{'glass' if transparent else 'distractor'}{counts[transparent]}"
        counts[transparent] += 1
        parts = _parts(name, family, transparent, material, shape, rng, lying)
        if lying:
            pose_R, pose_t = _lying_pose([shape.mesh, *(p[3] for p in parts)])
        R = _yaw(yaw) @ pose_R
        t = _yaw(yaw) @ pose_t + np.array([spot[0], spot[1], 0.0])
        objects.append(ObjectSpec(name, family, transparent, material,
                                  shape.mesh.transformed(R, t), spot, yaw, lying=lying))
        for part, part_transparent, part_material, mesh in parts:
            objects.append(ObjectSpec(f"{name}_{part}", part, part_transparent, part_material,
                                      mesh.transformed(R, t), spot, yaw, part_of=name,
                                      lying=lying))
    return objects


def _light_colour(rng: np.random.Generator) -> tuple[float, float, float]:
    """A white between ``WARM_WHITE`` and ``COOL_WHITE`` (linear RGB)."""
    t = rng.random()
    return tuple(round(float((1 - t) * w + t * c), 3)  # type: ignore[return-value]
                 for w, c in zip(WARM_WHITE, COOL_WHITE, strict=True))


def _lights(rng: np.random.Generator) -> list[Light]:
    """Area panels over the table, point lights, and (``WINDOW_SHARE``) a window."""
    lights = []
    for _ in range(int(rng.integers(AREA_LIGHT_COUNT[0], AREA_LIGHT_COUNT[1] + 1))):
        a, r = rng.uniform(0, 2 * np.pi), rng.uniform(*AREA_LIGHT_RADIUS_M)
        lights.append(Light("area", (float(r * np.cos(a)), float(r * np.sin(a)),
                                     float(rng.uniform(*AREA_LIGHT_HEIGHT_M))),
                            float(rng.uniform(*AREA_LIGHT_SIZE_M)),
                            float(rng.uniform(*AREA_LIGHT_RADIANCE)), _light_colour(rng)))
    for _ in range(int(rng.integers(POINT_LIGHT_COUNT[0], POINT_LIGHT_COUNT[1] + 1))):
        a, r = rng.uniform(0, 2 * np.pi), rng.uniform(*POINT_LIGHT_RADIUS_M)
        lights.append(Light("point", (float(r * np.cos(a)), float(r * np.sin(a)),
                                      float(rng.uniform(*POINT_LIGHT_HEIGHT_M))), 0.0,
                            float(rng.uniform(*POINT_LIGHT_INTENSITY)), _light_colour(rng)))
    if rng.random() < WINDOW_SHARE:
        wall = int(rng.integers(4))
        width, height = rng.uniform(*WINDOW_WIDTH_M), rng.uniform(*WINDOW_HEIGHT_M)
        local = np.array([ROOM_HALF_SIZE - WINDOW_INSET_M,
                          rng.uniform(-WINDOW_OFFSET_M, WINDOW_OFFSET_M),
                          rng.uniform(*WINDOW_CENTRE_Z_M)])
        centre = _yaw(90.0 * wall) @ local
        lights.append(Light("window", tuple(float(c) for c in centre),  # type: ignore[arg-type]
                            float(width), float(rng.uniform(*WINDOW_RADIANCE)), WINDOW_COLOUR,
                            height_m=float(height), wall=wall))
    return lights


def _smudge(objects: list[ObjectSpec], rng: np.random.Generator) -> None:
    """Give ``materials.SMUDGE_PROBABILITY`` of the clear glass and thin plastic objects
    (vessels and glass lids; not liquids, not frosted glass) smudges, from a stream of
    their own, so the rest of a scene is what it was without them."""
    for obj in objects:
        if (obj.transparent and obj.material.get("finish") in SMUDGED_FINISHES
                and rng.random() < materials.SMUDGE_PROBABILITY):
            obj.material["smudge"] = materials.sample_smudge(rng, obj.mesh.vertices)


def sample_scene(seed: int, scene_index: int) -> SceneSpec:
    """The scene with 0-based ``scene_index`` of the dataset with ``seed``.

    ``train`` and ``test_known`` scenes use known shape families only, and
    ``NO_GLASS_SHARE`` of them hold no transparent object; a ``test_novel`` scene's first
    object is a novel-family glass, the others drawn from all families.
    """
    rng = stream(seed, _TAG_SCENE, scene_index)
    split = split_of(scene_index)
    no_glass = split != "test_novel" and rng.random() < NO_GLASS_SHARE
    objects = _objects(split, no_glass, rng, stream(seed, _TAG_PLASTIC, scene_index),
                       stream(seed, _TAG_POSE, scene_index))
    _smudge(objects, stream(seed, _TAG_SMUDGE, scene_index))
    lights = _lights(rng)
    env_kind = materials.pick(rng, ENV_KINDS)
    env_tint = tuple(round(float(t), 3) for t in 1.0 + rng.uniform(-ENV_TINT, ENV_TINT, 3))
    return SceneSpec(
        index=scene_index, split=split, objects=objects,
        table_texture=(str(rng.choice(textures.TABLE_KINDS)), int(rng.integers(2 ** 31))),
        table_tile_m=float(rng.uniform(*TABLE_TILE_M)),
        table_shiny=bool(rng.random() < TABLE_SHINY_SHARE),
        wall_texture=(str(rng.choice(textures.WALL_KINDS)), int(rng.integers(2 ** 31))),
        wall_tile_m=float(rng.uniform(*WALL_TILE_M)), lights=lights,
        env_seed=int(rng.integers(2 ** 31)), env_strength=float(rng.uniform(*ENV_STRENGTH)),
        env_kind=env_kind, env_tint=env_tint)  # type: ignore[arg-type]


def sample_view(seed: int, scene: SceneSpec, frame: int) -> View:
    """The camera of ``frame`` (global 0-based frame index) looking at ``scene``.

    The camera aims near the middle of the transparent objects (in a scene without glass:
    of the main objects, else of all objects), from 0.35-1.0 m away and 20-88 degrees above
    the table (88: nearly top-down, as many real captures), from any side.
    """
    rng = stream(seed, _TAG_VIEW, frame)
    top = [o for o in scene.objects if o.part_of is None]
    aim = ([o for o in top if o.transparent]
           or [o for o in top if o.family in shapes.ALL_FAMILIES] or top)
    centre = np.mean([o.position for o in aim], axis=0) if aim else np.zeros(2)
    target = np.array([*(centre + rng.normal(0, 0.03, 2)), rng.uniform(0.02, 0.08)])
    dist = rng.uniform(*CAMERA_DISTANCE)
    elev = np.radians(rng.uniform(*CAMERA_ELEVATION_DEG))
    azim = rng.uniform(0, 2 * np.pi)
    offset = dist * np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim),
                              np.sin(elev)])
    return View(origin=target + offset, target=target)


def intrinsics(width: int, height: int, fov_x_deg: float = FOV_X_DEG) -> np.ndarray:
    """K of the rendered camera: fx = fy = (W/2)/tan(fov_x/2), principal point
    ((W-1)/2, (H-1)/2) in pixel-index coordinates (checked against renders in the tests)."""
    f = (width / 2) / np.tan(np.radians(fov_x_deg) / 2)
    return np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]], np.float64)
