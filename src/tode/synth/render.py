"""Mitsuba 3 rendering of a ``SceneSpec``: colour, exact ground truth, and the background.

Three renders per view:
1. colour: the ``path`` integrator (linear radiance, Gaussian pixel filter), auto-exposed
   and encoded to 8-bit sRGB as a camera would;
2. ground truth: the ``aov`` integrator at one sample exactly at each pixel centre (box
   filter, un-jittered stratified sampler): world ``position`` of the first hit (glass
   included) -> planar depth in the camera frame, ``sh_normal`` -> camera-frame normals,
   ``shape_index`` -> which object each pixel sees;
3. background: the same AOVs with the transparent objects removed (what a depth camera
   "sees through" the glass).

Mitsuba is imported inside functions so that importing ``tode.synth`` stays light; each
process selects the variant itself (``ensure_variant``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tode.synth import materials, textures
from tode.synth.scene import ROOM_HALF_SIZE, ROOM_HEIGHT, SceneSpec, View

#: the CPU variant that works on every machine (llvm_ad_rgb fails with old system LLVMs)
VARIANT = "scalar_rgb"
#: path length of the colour render (glass needs many bounces: 2 interfaces per wall)
MAX_DEPTH = 12
#: Russian roulette from the first bounce on: paths through clear glass keep their
#: throughput and survive, diffuse inter-reflections in the closed room end early (about
#: 2x faster at 16 spp with no visible change at this sample count)
RR_DEPTH = 1
NEAR_CLIP_M = 0.01
FAR_CLIP_M = 100.0
#: auto exposure: the median linear luminance is mapped to this value before sRGB encoding
EXPOSURE_KEY = 0.22
#: exposure never scales radiance by more than this (a black scene stays dark)
EXPOSURE_MAX = 50.0
#: size of the procedural environment map (latitude-longitude), pixels
ENV_SIZE = (64, 32)
#: Rec. 709 luminance weights of linear RGB
LUMA = np.array([0.2126, 0.7152, 0.0722])


def ensure_variant() -> Any:
    """Import mitsuba with ``VARIANT`` selected (once per process) and return the module."""
    import mitsuba as mi

    if mi.variant() != VARIANT:
        mi.set_variant(VARIANT)
    return mi


def set_single_thread() -> None:
    """Make Mitsuba/Dr.Jit render on the calling thread only (one core per worker)."""
    import drjit as dr

    dr.set_thread_count(1)


@dataclass
class RenderResult:
    """One view. Depths are planar z in metres; normals unit vectors in the OpenCV camera
    frame (x right, y down, z forward); all arrays (H,W[,3])."""

    rgb: np.ndarray            #: uint8 sRGB (H,W,3)
    depth: np.ndarray          #: float32 first-surface depth, glass included
    depth_behind: np.ndarray   #: float32 depth with the transparent objects removed
    normals: np.ndarray        #: float32 (H,W,3) normals of the first surface
    instance: np.ndarray       #: int16: 0 = not transparent, i = i-th transparent object
    shiny: np.ndarray          #: bool: metal / plastic distractors (sensor dropout)


def _texture(mi: Any, kind_seed: tuple[str, int], repeats: float) -> dict[str, Any]:
    tex = textures.to_linear(textures.make_texture(*kind_seed))
    return {"type": "bitmap", "bitmap": mi.Bitmap(tex), "raw": True, "filter_type": "bilinear",
            "to_uv": mi.ScalarTransform4f().scale([repeats, repeats, 1.0])}


def _environment(mi: Any, seed: int, strength: float) -> dict[str, Any]:
    """A sky-like latitude-longitude map: bright zenith, darker horizon, soft blobs."""
    rng = np.random.default_rng(seed)
    w, h = ENV_SIZE
    elev = np.linspace(1.0, -1.0, h)[:, None, None]
    sky = np.array([0.6, 0.7, 0.9]) * np.clip(elev, 0.05, 1) + np.array([0.3, 0.28, 0.25])
    blobs = textures.value_noise(rng, w, octaves=2, base_cells=2)[:h, :, None]
    img = (sky * (0.6 + 0.8 * blobs) * strength).astype(np.float32)
    return {"type": "envmap", "bitmap": mi.Bitmap(np.ascontiguousarray(img))}


def _mesh(mi: Any, name: str, mesh: Any, bsdf: dict[str, Any]) -> Any:
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    m = mi.Mesh(name, vertex_count=len(mesh.vertices), face_count=len(mesh.faces), props=props,
                has_vertex_normals=True, has_vertex_texcoords=False)
    params = mi.traverse(m)
    for key, arr in (("vertex_positions", mesh.vertices), ("vertex_normals", mesh.normals),
                     ("faces", mesh.faces)):
        params[key] = type(params[key])(np.ascontiguousarray(arr).ravel())
    params.update()
    return m


def _scene_dict(mi: Any, spec: SceneSpec, with_glass: bool) -> dict[str, Any]:
    T = mi.ScalarTransform4f
    L = ROOM_HALF_SIZE
    table_tex = _texture(mi, spec.table_texture, 2 * L / spec.table_tile_m)
    table_bsdf: dict[str, Any] = {"type": "diffuse", "reflectance": table_tex}
    if spec.table_shiny:
        table_bsdf = {"type": "roughplastic", "distribution": "ggx", "alpha": 0.08,
                      "diffuse_reflectance": table_tex}
    d: dict[str, Any] = {
        "type": "scene",
        "table": {"type": "rectangle", "to_world": T().scale([L, L, 1.0]), "bsdf": table_bsdf},
        "env": _environment(mi, spec.env_seed, spec.env_strength),
    }
    wall_bsdf = {"type": "twosided", "bsdf": {
        "type": "diffuse",
        "reflectance": _texture(mi, spec.wall_texture, 2 * L / spec.wall_tile_m)}}
    for i in range(4):
        d[f"wall{i}"] = {"type": "rectangle", "bsdf": wall_bsdf,
                         "to_world": T().rotate([0, 0, 1], 90 * i).translate(
                             [L, 0, ROOM_HEIGHT / 2]).rotate([0, 1, 0], -90).scale(
                             [ROOM_HEIGHT / 2, L, 1.0])}
    for i, light in enumerate(spec.lights):
        if light.kind == "area":
            d[f"light{i}"] = {"type": "rectangle",
                              "to_world": T().translate(list(light.position)).rotate(
                                  [1, 0, 0], 180).scale([light.size_m / 2] * 2 + [1.0]),
                              "emitter": {"type": "area", "radiance": {
                                  "type": "rgb", "value": [light.radiance] * 3}}}
        else:
            d[f"light{i}"] = {"type": "point", "position": list(light.position),
                              "intensity": {"type": "rgb", "value": [light.radiance] * 3}}
    for obj in spec.objects:
        if obj.transparent and not with_glass:
            continue
        d[obj.name] = _mesh(mi, obj.name, obj.mesh, materials.to_mitsuba(obj.material))
    return d


def _sensor(mi: Any, view: View, width: int, height: int, gt: bool, spp: int, seed: int
            ) -> Any:
    sampler = ({"type": "stratified", "sample_count": 1, "jitter": False} if gt
               else {"type": "independent", "sample_count": spp, "seed": seed})
    return mi.load_dict({
        "type": "perspective", "fov": view.fov_x_deg, "fov_axis": "x",
        "near_clip": NEAR_CLIP_M, "far_clip": FAR_CLIP_M,
        "to_world": mi.ScalarTransform4f().look_at(origin=view.origin.tolist(),
                                                   target=view.target.tolist(), up=[0, 0, 1]),
        "film": {"type": "hdrfilm", "width": width, "height": height, "pixel_format": "rgb",
                 "rfilter": {"type": "box" if gt else "gaussian"}},
        "sampler": sampler})


def to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Auto-exposed 8-bit sRGB of a linear (H,W,3) radiance image."""
    lum = linear @ LUMA
    scale = min(EXPOSURE_KEY / max(float(np.median(lum)), 1e-6), EXPOSURE_MAX)
    c = np.clip(linear * scale, 0.0, 1.0)
    srgb = np.where(c <= textures.SRGB_LINEAR_LIMIT / textures.SRGB_SLOPE, c * textures.SRGB_SLOPE,
                    (1 + textures.SRGB_OFFSET) * c ** (1 / textures.SRGB_GAMMA)
                    - textures.SRGB_OFFSET)
    return np.round(srgb * 255).astype(np.uint8)


class SceneRenderer:
    """Loads a scene once (with and without its glass) and renders views of it."""

    def __init__(self, spec: SceneSpec, width: int, height: int) -> None:
        self.mi = ensure_variant()
        self.spec = spec
        self.width, self.height = width, height
        self.scene = self.mi.load_dict(_scene_dict(self.mi, spec, with_glass=True))
        self.background = self.mi.load_dict(_scene_dict(self.mi, spec, with_glass=False))
        self.path = self.mi.load_dict({"type": "path", "max_depth": MAX_DEPTH,
                                       "rr_depth": RR_DEPTH})
        self.aov = self.mi.load_dict({"type": "aov",
                                      "aovs": "pp:position,nn:sh_normal,si:shape_index"})
        glass = [o.name for o in spec.objects if o.transparent]
        shiny = {o.name for o in spec.objects
                 if not o.transparent and o.material["type"] in materials.SHINY_KINDS}
        ids = [s.id() for s in self.scene.shapes()]
        # the shape_index AOV is 0 where nothing is hit and i + 1 on scene.shapes()[i]
        self._instance_lut = np.array([0] + [glass.index(i) + 1 if i in glass else 0
                                             for i in ids], np.int16)
        self._shiny_lut = np.array([False] + [i in shiny for i in ids])

    def _aov(self, scene: Any, view: View) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sensor = _sensor(self.mi, view, self.width, self.height, gt=True, spp=1, seed=0)
        out = np.array(self.mi.render(scene, sensor=sensor, integrator=self.aov, spp=1))
        T = view.world_to_camera()
        pos = out[..., 0:3].astype(np.float64)
        cam = pos @ T[:3, :3].T + T[:3, 3]
        normals = out[..., 3:6].astype(np.float64) @ T[:3, :3].T
        normals /= np.maximum(np.linalg.norm(normals, axis=-1, keepdims=True), 1e-12)
        index = np.clip(np.round(out[..., 6]).astype(np.int64), 0, len(self._instance_lut) - 1)
        return cam[..., 2].astype(np.float32), normals.astype(np.float32), index

    def render(self, view: View, spp: int, seed: int) -> RenderResult:
        """Render ``view`` with ``spp`` samples per pixel and sampler ``seed``."""
        sensor = _sensor(self.mi, view, self.width, self.height, gt=False, spp=spp, seed=seed)
        linear = np.array(self.mi.render(self.scene, sensor=sensor, integrator=self.path,
                                         spp=spp, seed=seed))[..., :3]
        depth, normals, index = self._aov(self.scene, view)
        behind, _, _ = self._aov(self.background, view)
        return RenderResult(rgb=to_srgb8(np.nan_to_num(linear)), depth=depth, depth_behind=behind,
                            normals=normals, instance=self._instance_lut[index],
                            shiny=self._shiny_lut[index])
