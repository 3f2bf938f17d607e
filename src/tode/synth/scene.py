"""Random scenes and camera views, a pure function of (seed, scene index) and (seed, frame).

Nothing here touches the renderer, so the content of a dataset is fixed by its seed alone:
how many workers or machines render it never changes a pixel. Units: metres, degrees.

World frame: z up, the table top is the plane z = 0, objects stand on it near the origin,
four walls enclose the table at ``ROOM_HALF_SIZE`` (the room is open at the top so the
environment lights it; no camera ray can leave it, so ground truth has no holes).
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
#: transparent objects and opaque distractors per scene (inclusive ranges)
GLASS_COUNT = (1, 6)
DISTRACTOR_COUNT = (0, 3)
#: objects are placed on a disc of this radius around the origin, metres
PLACEMENT_RADIUS = 0.22
#: gap kept between the footprints of two objects, metres
PLACEMENT_GAP = 0.01
PLACEMENT_TRIES = 200
#: the room: walls at +-ROOM_HALF_SIZE, ROOM_HEIGHT tall, metres
ROOM_HALF_SIZE = 2.5
ROOM_HEIGHT = 2.5
#: texture repeats: one tile of the table texture spans this many metres
TABLE_TILE_M = (0.25, 0.8)
WALL_TILE_M = (0.5, 1.5)
#: splits repeat with this period over scene indices (60% train, 20% + 20% test)
SPLIT_PATTERN = ("train", "test_known", "train", "test_novel", "train")
SPLITS = ("train", "test_known", "test_novel")

#: tags mixed into numpy SeedSequences so that independent streams never coincide
_TAG_SCENE = 1
_TAG_VIEW = 2
_TAG_RENDER = 3
_TAG_SENSOR = 4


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

    def describe(self) -> dict[str, Any]:
        """JSON-able description for the scene metadata."""
        out = {"name": self.name, "family": self.family, "transparent": self.transparent,
               "material": self.material["type"], "position_m": list(self.position),
               "yaw_deg": self.yaw_deg, "material_params": self.material}
        if self.transparent:
            out["family_split"] = "novel" if self.family in shapes.NOVEL_FAMILIES else "known"
            out["ior"] = self.material["ior"]
        return out


@dataclass
class Light:
    """An emitter: ``kind`` "area" (a square panel facing down) or "point"."""

    kind: str
    position: tuple[float, float, float]
    size_m: float
    radiance: float

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "position_m": list(self.position), "size_m": self.size_m,
                "radiance": self.radiance}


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

    @property
    def kind(self) -> str:
        """TransCG's scene type: "isolated" (one object alone) or "cluttered"."""
        return "isolated" if len(self.objects) == 1 else "cluttered"

    def describe(self) -> dict[str, Any]:
        return {"objects": [o.describe() for o in self.objects],
                "table": {"texture": self.table_texture[0], "tile_m": self.table_tile_m,
                          "shiny": self.table_shiny},
                "walls": {"texture": self.wall_texture[0], "tile_m": self.wall_tile_m},
                "lights": [lt.describe() for lt in self.lights],
                "environment_strength": self.env_strength}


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


def _place(rng: np.random.Generator, radius: float, placed: list[tuple[float, float, float]]
           ) -> tuple[float, float] | None:
    for _ in range(PLACEMENT_TRIES):
        r = PLACEMENT_RADIUS * np.sqrt(rng.random())
        a = rng.uniform(0, 2 * np.pi)
        x, y = r * np.cos(a), r * np.sin(a)
        if all(np.hypot(x - px, y - py) > radius + pr + PLACEMENT_GAP for px, py, pr in placed):
            return float(x), float(y)
    return None


def _yaw(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def sample_scene(seed: int, scene_index: int) -> SceneSpec:
    """The scene with 0-based ``scene_index`` of the dataset with ``seed``.

    ``train`` and ``test_known`` scenes use known shape families only; a ``test_novel``
    scene has at least one novel-family object (its first), the others drawn from all
    families.
    """
    rng = stream(seed, _TAG_SCENE, scene_index)
    split = split_of(scene_index)
    n_glass = int(rng.integers(GLASS_COUNT[0], GLASS_COUNT[1] + 1))
    n_opaque = int(rng.integers(DISTRACTOR_COUNT[0], DISTRACTOR_COUNT[1] + 1))
    families = []
    for i in range(n_glass):
        pool = shapes.KNOWN_FAMILIES
        if split == "test_novel":
            pool = shapes.NOVEL_FAMILIES if i == 0 else shapes.ALL_FAMILIES
        families.append((str(rng.choice(pool)), True))
    families += [(str(rng.choice(shapes.DISTRACTOR_FAMILIES)), False) for _ in range(n_opaque)]
    objects: list[ObjectSpec] = []
    placed: list[tuple[float, float, float]] = []
    for family, transparent in families:
        local = shapes.make_family(family, np.random.default_rng(rng.integers(2 ** 63)))
        radius = float(np.linalg.norm(local.vertices[:, :2], axis=1).max())
        spot = _place(rng, radius, placed)
        if spot is None:
            continue
        yaw = float(rng.uniform(0, 360))
        placed.append((*spot, radius))
        material = materials.sample_glass(rng) if transparent else materials.sample_opaque(rng)
        kind = "glass" if transparent else "distractor"
        name = f"{kind}{sum(o.transparent == transparent for o in objects)}"
        mesh = local.transformed(_yaw(yaw), np.array([spot[0], spot[1], 0.0]))
        objects.append(ObjectSpec(name, family, transparent, material, mesh, spot, yaw))
    lights = []
    for _ in range(int(rng.integers(1, 3))):
        a, r = rng.uniform(0, 2 * np.pi), rng.uniform(0.2, 1.2)
        lights.append(Light("area", (float(r * np.cos(a)), float(r * np.sin(a)),
                                     float(rng.uniform(1.4, 2.2))),
                            float(rng.uniform(0.3, 1.0)), float(rng.uniform(4.0, 15.0))))
    for _ in range(int(rng.integers(0, 3))):
        a, r = rng.uniform(0, 2 * np.pi), rng.uniform(0.3, 1.5)
        lights.append(Light("point", (float(r * np.cos(a)), float(r * np.sin(a)),
                                      float(rng.uniform(0.5, 1.8))), 0.0,
                            float(rng.uniform(0.5, 3.0))))
    return SceneSpec(
        index=scene_index, split=split, objects=objects,
        table_texture=(str(rng.choice(textures.TEXTURE_KINDS)), int(rng.integers(2 ** 31))),
        table_tile_m=float(rng.uniform(*TABLE_TILE_M)), table_shiny=bool(rng.random() < 0.3),
        wall_texture=(str(rng.choice(textures.TEXTURE_KINDS)), int(rng.integers(2 ** 31))),
        wall_tile_m=float(rng.uniform(*WALL_TILE_M)), lights=lights,
        env_seed=int(rng.integers(2 ** 31)), env_strength=float(rng.uniform(0.3, 1.5)))


def sample_view(seed: int, scene: SceneSpec, frame: int) -> View:
    """The camera of ``frame`` (global 0-based frame index) looking at ``scene``.

    The camera aims near the middle of the transparent objects, from 0.35-1.0 m away and
    20-88 degrees above the table (88: nearly top-down, as many real captures), from any
    side.
    """
    rng = stream(seed, _TAG_VIEW, frame)
    glass = [o for o in scene.objects if o.transparent] or scene.objects
    centre = np.mean([o.position for o in glass], axis=0) if glass else np.zeros(2)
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
